"""``hemispherical``: an LAI-2000/2200-style sensor: gap fraction per zenith ring from visibility
rays, and the effective LAI by Miller's integral.

A sensor at ``(x, y, height)`` looks up. For each ring ``[a, b]`` (degrees of view zenith) it
casts rays spread evenly over the ring's solid angle (``cos theta`` uniform in
``[cos b, cos a]``, azimuth uniform) through the periodic canopy to the top of the scene; the
gap fraction is the share that meet no triangle. Effective LAI (Miller 1967):
``L_e = 2 int_0^{pi/2} -ln P(theta) cos(theta) sin(theta) d theta``, here a quadrature over the
rings whose cells split the hemisphere at the midpoints between rings (first from 0, last to 90
deg), so that a canopy with spherical leaves and Beer-Lambert gaps gives ``L_e = LAI``.

No tallies: the sensor casts its own rays after the photon passes (:meth:`Hemispherical.measure`),
so a scene with only hemispherical sensors needs no photons. The rays go in chunks of
:data:`CHUNK` per ring, each from its own random stream, so a target on the sensor's outputs
(:mod:`canopyrt.trace.targets`) can stop them after any chunk, ``rays`` being the cap.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..config.reader import Node
from .base import Sensor, register
from .points import parse_point


def ring_cells(rings) -> np.ndarray:
    """Quadrature cells (deg): ``(n, 2)`` bounds splitting 0-90 deg at the midpoints between rings."""
    r = np.asarray(rings, dtype=np.float64)
    edges = np.concatenate([[0.0], 0.5 * (r[1:, 0] + r[:-1, 1]), [90.0]])
    return np.column_stack([edges[:-1], edges[1:]])


def miller_lai(gap: np.ndarray, rings, gap_se: np.ndarray | None = None):
    """Effective LAI from ring gap fractions and its standard error (delta method)."""
    r = np.asarray(rings, dtype=np.float64)
    centre = np.radians(r.mean(axis=1))
    cells = np.radians(ring_cells(rings))
    weight = np.cos(cells[:, 0]) - np.cos(cells[:, 1])           # integral of sin over the cell
    p = np.clip(np.asarray(gap, dtype=np.float64), 1e-12, 1.0)
    lai = float(2.0 * np.sum(-np.log(p) * np.cos(centre) * weight))
    if gap_se is None:
        return lai
    se = float(2.0 * math.sqrt(np.sum((np.cos(centre) * weight * np.asarray(gap_se) / p) ** 2)))
    return lai, se


CHUNK = 1024
"""Visibility rays per ring in one chunk: each chunk of each ring draws from its own random
stream, so the first ``k`` chunks are the same rays whatever the ray count (a run with a target
adds chunks until it holds)."""


def _cast(sensor, embree, plot, halo: float, z_top: float, eps: float, seed: int, chunks: range, per: int):
    """``(open, cast)`` per ring of the chunks ``chunks`` of ``sensor`` (``per`` rays per ring
    in all; chunk ``c`` holds ``min(CHUNK, per - c CHUNK)`` rays): the rays that reach the sky
    and the rays cast, one visibility query per ring."""
    from ..trace.visibility import visible

    rings = np.radians(np.asarray(sensor.rings, dtype=np.float64))
    key = zlib.crc32(sensor.name.encode("utf-8"))
    opened, cast = np.zeros(len(rings)), np.zeros(len(rings))
    for r, (a, b) in enumerate(rings):
        # each chunk's stream follows from the sensor's name by a fixed hash (Python's hash() of
        # a str changes from process to process), so results repeat across runs and machines;
        # the rows of one draw are a prefix of a longer draw's
        u = np.concatenate([np.random.default_rng([int(seed), 0x4E4D, key, r, c]).random((min(CHUNK, per - c * CHUNK), 2))
                            for c in chunks])
        mu = math.cos(b) + (math.cos(a) - math.cos(b)) * u[:, 0]
        phi = 2.0 * math.pi * u[:, 1]
        st = np.sqrt(np.maximum(0.0, 1.0 - mu * mu))
        d = np.column_stack([st * np.cos(phi), st * np.sin(phi), mu])
        pos = np.tile([sensor.x, sensor.y, min(sensor.height + eps, z_top)], (len(u), 1))
        opened[r] = float(np.count_nonzero(visible(pos, d, embree, plot, halo, z_top)))
        cast[r] = float(len(u))
    return opened, cast


def gap_fractions(sensor, embree, plot, halo: float, z_top: float, eps: float, seed: int, judge=None):
    """``(gap, n_rays)`` per ring of ``sensor`` (a :class:`Hemispherical`) through the scene in
    ``embree`` (rays travelling up to ``halo`` m past the plot walls): ``rays / rings`` rays per
    ring, drawn in chunks of :data:`CHUNK`; with ``judge(gap, n_rays) -> bool`` (targets) they
    are cast a chunk at a time and stop once it is true, ``rays`` being the cap."""
    per = max(sensor.rays // len(sensor.rings), 1)
    nchunks = -(-per // CHUNK)
    if judge is None:
        opened, cast = _cast(sensor, embree, plot, halo, z_top, eps, seed, range(nchunks), per)
        return opened / cast, cast
    opened, cast = np.zeros(len(sensor.rings)), np.zeros(len(sensor.rings))
    for c in range(nchunks):
        o, n = _cast(sensor, embree, plot, halo, z_top, eps, seed, range(c, c + 1), per)
        opened += o
        cast += n
        if judge(opened / cast, cast):
            break
    return opened / cast, cast


LAI2200_RINGS = ((0.0, 13.0), (16.0, 28.0), (32.0, 43.0), (47.0, 58.0), (61.0, 74.0))
"""View-zenith rings (degrees) of the LI-COR LAI-2000/2200 optical sensor."""


@register
@dataclass(frozen=True)
class Hemispherical(Sensor):
    """An upward view from ``(x, y, height)`` (m): the gap fraction (share of lines of sight that
    reach the sky) per view-zenith ring, from ``rays`` visibility rays spread evenly over the
    rings' solid angle; no scattering."""

    name: str
    x: float
    y: float
    height: float
    rays: int
    rings: tuple
    kind: ClassVar[str] = "hemispherical"
    sun_photons: ClassVar[bool] = False

    @classmethod
    def parse(cls, node: Node, name: str, plot) -> "Hemispherical":
        node.allow("kind", "name", "position", "height", "rays", "rings", context="a hemispherical sensor")
        x, y = parse_point(node, "position", plot)
        h = node.float("height", 0.0, unit="m", hint="height above the ground, metres")
        if h < 0.0:
            raise node.error("height", f"{h:g} m is below the ground: give a height >= 0 m")
        rays = node.int("rays", 20_000, lo=100, hi=100_000_000)
        rings = LAI2200_RINGS
        if node.has("rings"):
            raw = node.raw("rings")
            if not isinstance(raw, list) or not raw:
                raise node.error("rings", "must be a list of [from, to] zenith pairs in degrees")
            rings = []
            for i, r in enumerate(raw):
                sub = Node({"r": r}, f"{node.key('rings')}[{i}]", node.base_dir)
                a, b = sub.floats("r", length=2, lo=0.0, unit="degrees")
                if not a < b <= 90.0:
                    raise sub.error(None, f"[{a:g}, {b:g}] is not a zenith ring: give from < to <= 90 degrees")
                rings.append((a, b))
            rings = tuple(sorted(rings))
            for (a0, b0), (a1, b1) in zip(rings, rings[1:]):
                if a1 < b0:
                    raise node.error("rings", f"rings [{a0:g}, {b0:g}] and [{a1:g}, {b1:g}] overlap")
        return cls(name, x, y, h, rays, tuple(rings))

    def measure(self, ds, rays, judge=None) -> None:
        """Cast the rays through ``rays`` (a :class:`~canopyrt.sensors.base.SceneRays`) and add
        ``<name>_gap_fraction`` (over ``<name>_ring``, binomial standard error) and
        ``<name>_lai_effective`` (Miller's integral) to ``ds`` in place. With a ``judge`` (a
        :class:`~canopyrt.trace.targets.Judge` of these outputs) the rays stop once it holds."""
        def verdict(gap, n):
            import xarray as xr
            part = xr.Dataset()
            self._variables(part, gap, n)
            return judge(part)

        gap, n = gap_fractions(self, rays.embree, rays.plot, rays.halo, rays.z_top, rays.eps, rays.seed,
                               verdict if judge is not None else None)
        self._variables(ds, gap, n)

    def outputs(self) -> list[str]:
        """The result variables with a standard error (what a target can name)."""
        return [self.var("gap_fraction"), self.var("lai_effective")]

    @property
    def ray_grain(self) -> int:
        """Rays added at a time under a target: a chunk of every ring."""
        return CHUNK * len(self.rings)

    def _variables(self, ds, gap, n) -> None:
        rings = np.asarray(self.rings, dtype=np.float64)
        dim = f"{self.name}_ring"
        se = np.sqrt(gap * (1.0 - gap) / n)
        ds.coords[dim] = (dim, rings.mean(axis=1), {"units": "degree", "long_name": "ring centre view zenith"})
        ds.coords[f"{dim}_from"] = (dim, rings[:, 0], {"units": "degree", "long_name": "ring's smallest view zenith"})
        ds.coords[f"{dim}_to"] = (dim, rings[:, 1], {"units": "degree", "long_name": "ring's largest view zenith"})
        ds[self.var("gap_fraction")] = (dim, gap, {
            "units": "1", "long_name": f"gap fraction per view-zenith ring seen from ({self.x:g}, {self.y:g}, "
                                        f"{self.height:g}) m", "rays_per_ring": int(n[0])})
        ds[self.var("gap_fraction") + "_stderr"] = (dim, se, {"units": "1", "long_name": "binomial standard error"})
        lai, lai_se = miller_lai(gap, rings, se)
        ds[self.var("lai_effective")] = ((), lai, {"units": "m2 m-2", "long_name":
                                                        "effective LAI by Miller's integral over the rings"})
        ds[self.var("lai_effective") + "_stderr"] = ((), lai_se, {"units": "m2 m-2", "long_name": "standard error of the "
                                                                  "effective LAI (from the rings' binomial errors)"})
