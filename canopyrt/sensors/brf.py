"""``brf``: the bidirectional reflectance factor of the scene toward view directions.

Computed by next-event estimation: at every scattering event of the sun/sky pass a shadow ray
toward each view adds what the surface's BSDF sends that way (:mod:`canopyrt.trace.peel`). The
block ``<name>/brf`` (views x 3 parts x bands) holds per view the single scattering by the
canopy, the single scattering by the ground and the multiple scattering.

Directions: a view (or the sun) at zenith ``theta`` and azimuth ``phi`` (degrees clockwise from
north, +y) lies toward ``(sin theta sin phi, sin theta cos phi, cos theta)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..config.reader import Node
from .base import Sensor, register

PLANES = ("principal", "orthogonal")
MAX_VIEW_ZENITH = 89.0
"""Largest view zenith (degrees): grazing views need ever longer shadow rays."""


def direction(zenith_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector toward zenith, azimuth (degrees, azimuth clockwise from +y)."""
    t, p = math.radians(zenith_deg), math.radians(azimuth_deg)
    return np.array([math.sin(t) * math.sin(p), math.sin(t) * math.cos(p), math.cos(t)])


def zenith_list(node: Node) -> tuple:
    if node.has("zeniths") and node.has("zenith_range"):
        raise node.error("zeniths", "give either zeniths (a list) or zenith_range, not both")
    if node.has("zeniths"):
        z = node.floats("zeniths", lo=-MAX_VIEW_ZENITH, hi=MAX_VIEW_ZENITH, unit="degrees",
                        hint="signed view zeniths in the planes, degrees")
    else:
        a, b, step = node.floats("zenith_range", [-75.0, 75.0, 5.0], length=3, unit="degrees",
                                 hint="[from, to, step] of signed view zeniths, degrees")
        if step <= 0 or b < a:
            raise node.error("zenith_range", f"[{a:g}, {b:g}, {step:g}] is not a range: give from "
                                             "<= to and a step > 0")
        if max(abs(a), abs(b)) > MAX_VIEW_ZENITH:
            raise node.error("zenith_range", f"views beyond {MAX_VIEW_ZENITH:g} degrees zenith are "
                                             "not supported: narrow the range")
        n = int(math.floor((b - a) / step + 1e-9)) + 1
        z = [a + i * step for i in range(n)]
    if not z:
        raise node.error("zeniths", "give at least one view zenith")
    return tuple(round(v, 10) for v in z)


@register
@dataclass(frozen=True)
class Brf(Sensor):
    """Bidirectional reflectance factor of the scene toward view directions (per band), and
    its parts: single scattering by the canopy, single scattering by the ground, multiple
    scattering (RAMI's brf, brf_sgl_cnpy, brf_sgl_soil, brf_mlt).

    ``planes``: view planes through the sun (``principal``: the sun's azimuth; ``orthogonal``:
    90 degrees clockwise from it) sampled at the signed ``zeniths`` (degrees; positive toward the
    sun's side in the principal plane, so the hotspot is at +sun zenith, and toward sun azimuth
    + 90 in the orthogonal plane); ``views``: further ``(zenith, azimuth)`` pairs in degrees.
    Under a sky with a diffuse fraction the result is the HDRF of that illumination.
    """

    name: str
    planes: tuple
    zeniths: tuple
    views: tuple
    kind: ClassVar[str] = "brf"

    def directions(self, sun_azimuth: float):
        """``(plane, signed_zenith, zenith, azimuth)`` per view, degrees: the planes' views
        first, in the given order, then the listed views (plane ``"view"``)."""
        out = []
        for plane in self.planes:
            base = sun_azimuth + (0.0 if plane == "principal" else 90.0)
            for z in self.zeniths:
                az = base if z >= 0 else base + 180.0
                out.append((plane, float(z), abs(float(z)), az % 360.0))
        for z, a in self.views:
            out.append(("view", float(z), float(z), float(a) % 360.0))
        return out

    @classmethod
    def parse(cls, node: Node, name: str, plot) -> "Brf":
        node.allow("kind", "name", "planes", "zeniths", "zenith_range", "views", context="a brf sensor")
        planes = node.raw("planes", None)
        views = node.raw("views", None)
        if planes is None and views is None:
            planes = list(PLANES)
        if planes is None:
            planes = []
        if isinstance(planes, str):
            planes = [planes]
        if not isinstance(planes, list) or any(p not in PLANES for p in planes):
            raise node.error("planes", f"must be a list of {PLANES[0]!r} and/or {PLANES[1]!r}, got {planes!r}")
        if views is not None and not isinstance(views, list):
            raise node.error("views", f"must be a list of [zenith, azimuth] pairs in degrees, got {views!r}")
        zen = zenith_list(node) if planes else ()
        pairs = []
        for i, v in enumerate(views or []):
            sub = Node({"v": v}, f"{node.key('views')}[{i}]", node.base_dir)
            z, a = sub.floats("v", length=2, unit="degrees", hint="[zenith, azimuth] in degrees")
            if not 0.0 <= z <= MAX_VIEW_ZENITH:
                raise sub.error(None, f"view zenith {z:g} degrees: give 0 to {MAX_VIEW_ZENITH:g} degrees")
            pairs.append((z, a))
        return cls(name, tuple(dict.fromkeys(planes)), zen, tuple(pairs))

    def tally(self, layout) -> None:
        layout.add(f"{self.name}/brf", len(self.directions(0.0)), 3)   # the count needs no azimuth

    def peel_views(self, layout, sun_azimuth: float):
        """``(directions (V, 3), row offsets (V,))``: unit vectors toward the viewer under a sun at
        ``sun_azimuth`` (degrees) and where each view's three parts start (:mod:`canopyrt.trace.peel`
        adds to them)."""
        b = layout[f"{self.name}/brf"]
        dirs = [direction(z, a) for _, _, z, a in self.directions(sun_azimuth)]
        return (np.asarray(dirs, dtype=np.float64).reshape(-1, 3),
                np.asarray([b.index(v, 0) for v in range(len(dirs))], dtype=np.int64))

    def variables(self, res) -> None:
        """``<name>_brf`` (``wavelength``, ``<name>_view``) and its parts ``<name>_brf_single_canopy``,
        ``_single_ground``, ``_multiple`` with standard errors, and the view coordinates."""
        il = res.scene.illumination
        what = "HDRF" if il.diffuse_fraction > 0 else "BRF"
        views = self.directions(il.sun_azimuth)
        dim = f"{self.name}_view"
        res.coords[dim] = (dim, np.arange(len(views)), {"long_name": f"view index of brf sensor '{self.name}'"})
        res.coords[f"{self.name}_plane"] = (dim, np.array([v[0] for v in views], dtype=object),
                                            {"long_name": "view plane: principal, orthogonal, or a listed view"})
        res.coords[f"{self.name}_signed_zenith"] = (dim, np.array([v[1] for v in views]), {
            "units": "degree", "long_name": "view zenith in its plane, positive on the sun's side "
                                            "(principal) or toward sun azimuth + 90 (orthogonal)"})
        res.coords[f"{self.name}_view_zenith"] = (dim, np.array([v[2] for v in views]), {
            "units": "degree", "long_name": "view zenith angle"})
        res.coords[f"{self.name}_view_azimuth"] = (dim, np.array([v[3] for v in views]), {
            "units": "degree", "long_name": "view azimuth, clockwise from north (+y)"})
        attrs = {"units": "1", "quantity": what, "comment": "reflectance factor: pi times the radiance toward "
                                                               "the view over the incident horizontal irradiance"}
        lay, block = res.layout, f"{self.name}/brf"

        def put(name, m, s, desc):
            std = ({"standard_name": "surface_bidirectional_reflectance"}
                   if what == "BRF" and name == self.var("brf") else {})
            res.data[name] = (("wavelength", dim), m.T, {**attrs, **std, "long_name": desc})
            res.data[f"{name}_stderr"] = (("wavelength", dim), s.T, {**attrs, "long_name": f"Monte Carlo standard "
                                                                                             f"error of {name}"})

        m, s = res.stats(lambda v: sum(lay.view(v, block)[..., p, :] for p in range(3)))
        put(self.var("brf"), m, s, f"{what}: pi L / E toward each view")
        for part, p, desc in BRF_PARTS:
            m, s = res.stats(lambda v, p=p: lay.view(v, block)[..., p, :])
            put(self.var(f"brf_{part}"), m, s, f"{what} part from {desc}")

    def summary(self) -> str:
        views = self.directions(0.0)
        planes = ", ".join(self.planes) + " plane(s)" if self.planes else ""
        listed = f"{len(self.views)} listed view(s)" if self.views else ""
        return f"{self.name} [brf]: {len(views)} views ({'; '.join(x for x in (planes, listed) if x)})"


BRF_PARTS = (("single_canopy", 0, "single scattering by the canopy (leaves, wood)"),
             ("single_ground", 1, "single scattering by the ground"),
             ("multiple", 2, "multiple scattering"))
