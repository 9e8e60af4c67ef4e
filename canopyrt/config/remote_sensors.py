"""Sensors that look at the canopy from outside: ``brf`` (reflectance factor in view
directions) and ``lidar`` (waveforms of laser pulses). Both are computed by next-event
estimation: at every scattering event a shadow ray toward the sensor adds what the surface's
BSDF sends that way.

Directions: a view (or the sun) at zenith ``theta`` and azimuth ``phi`` (degrees clockwise from
north, +y) lies toward ``(sin theta sin phi, sin theta cos phi, cos theta)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..constants import LIGHT_SPEED
from .reader import Node

PLANES = ("principal", "orthogonal")
MAX_VIEW_ZENITH = 89.0
"""Largest view zenith (degrees): grazing views need ever longer shadow rays."""


def direction(zenith_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector toward zenith, azimuth (degrees, azimuth clockwise from +y)."""
    t, p = math.radians(zenith_deg), math.radians(azimuth_deg)
    return np.array([math.sin(t) * math.sin(p), math.sin(t) * math.cos(p), math.cos(t)])


@dataclass(frozen=True)
class Brf:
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
    kind: str = "brf"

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


def _zenith_list(node: Node) -> tuple:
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


def _brf(node: Node, name: str, plot) -> Brf:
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
    zen = _zenith_list(node) if planes else ()
    pairs = []
    for i, v in enumerate(views or []):
        sub = Node({"v": v}, f"{node.key('views')}[{i}]", node.base_dir)
        z, a = sub.floats("v", length=2, unit="degrees", hint="[zenith, azimuth] in degrees")
        if not 0.0 <= z <= MAX_VIEW_ZENITH:
            raise sub.error(None, f"view zenith {z:g} degrees: give 0 to {MAX_VIEW_ZENITH:g} degrees")
        pairs.append((z, a))
    return Brf(name, tuple(dict.fromkeys(planes)), zen, tuple(pairs))


@dataclass(frozen=True)
class Lidar:
    """A pulsed laser and a co-located receiver above the canopy.

    ``pulses``: per pulse ``(x, y, z, dx, dy, dz)``, the laser position (m) and unit beam
    direction; ``divergence``:
    full beam angle at 1/e^2 of a Gaussian far-field profile (rad); ``pulse_fwhm`` (ns, 0: delta
    pulse); ``wavelengths`` (nm, among the scene's bands); ``receiver_radius`` (m);
    ``fov``: full field-of-view angle of the receiver (rad), centred on the beam; ``bin`` (ns);
    ``photons``: photons traced per pulse; ``window``: ``(start, end)`` in ns since emission, or
    ``None`` for the span from the canopy top to past the ground.
    """

    name: str
    pulses: tuple
    divergence: float
    pulse_fwhm: float
    wavelengths: tuple
    receiver_radius: float
    fov: float
    bin: float
    photons: int
    window: tuple | None
    kind: str = "lidar"

    @property
    def receiver_area(self) -> float:
        """Collecting area of the receiver, m^2."""
        return math.pi * self.receiver_radius ** 2

    def pulse_array(self) -> np.ndarray:
        """(P, 6): laser position (m) and unit beam direction per pulse."""
        return np.asarray(self.pulses, dtype=np.float64).reshape(-1, 6)

    def time_window(self, z_top: float) -> tuple[float, int]:
        """``(t0, nt)``: the first bin edge (ns, a multiple of the bin) and the bin count, for a
        scene whose top is at ``z_top`` m. Without a ``window`` the span runs from the earliest
        arrival from the scene top (less four pulse widths) to the latest ground return plus a
        second pass through the scene height (multiple scattering) and four pulse widths."""
        step = self.bin
        if self.window is not None:
            a, b = self.window
        else:
            p = self.pulse_array()
            down = -p[:, 5]
            first = 2.0 * (p[:, 2] - z_top) / down / LIGHT_SPEED
            last = (2.0 * p[:, 2] / down + 2.0 * z_top / down) / LIGHT_SPEED
            pad = 4.0 * self.pulse_fwhm + 2.0 * step
            a, b = max(0.0, float(first.min()) - pad), float(last.max()) + pad
        t0 = math.floor(a / step) * step
        return t0, max(1, int(math.ceil((b - t0) / step)))


def _unit(node: Node, key: str, default) -> np.ndarray:
    d = np.asarray(node.floats(key, default, length=3, hint=f"{key} = [dx, dy, dz]"), dtype=np.float64)
    n = float(np.linalg.norm(d))
    if n == 0.0:
        raise node.error(key, "is the zero vector: give a direction such as [0, 0, -1]")
    d = d / n
    if d[2] >= -1e-6:
        raise node.error(key, f"{list(np.round(d, 6))} does not point down: the laser looks down "
                              "at the canopy from above (dz < 0)")
    return d


def _scan(node: Node, position: np.ndarray, beam: np.ndarray) -> np.ndarray:
    """Pulse positions and directions of the ``scan`` table: a ``line`` of ``count`` pulses from
    the position to ``end``, or a ``grid`` of ``count = [nx, ny]`` pulses ``spacing = [dx, dy]``
    m apart starting at the position (a flight pattern; the beam keeps its direction)."""
    s = node.table("scan", None)
    if s is None:
        return np.concatenate([position, beam])[None, :]
    kind = s.str("kind", choices=("line", "grid"))
    if kind == "line":
        s.allow("kind", "end", "count", context="a line scan")
        end = np.asarray(s.floats("end", length=3, unit="m", hint="end = [x, y, z] of the line, m"))
        count = s.int("count", lo=1, hi=1_000_000, hint="pulses along the line")
        f = np.linspace(0.0, 1.0, count) if count > 1 else np.zeros(1)
        pos = position[None, :] + f[:, None] * (end - position)[None, :]
    else:
        s.allow("kind", "spacing", "count", context="a grid scan")
        dx, dy = s.floats("spacing", length=2, lo=0.0, lo_open=True, unit="m",
                          hint="spacing = [dx, dy] between pulses, m")
        raw = s.raw("count")
        if not isinstance(raw, list) or len(raw) != 2:
            raise s.error("count", "must be [nx, ny], the pulses along x and y")
        sub = Node({"nx": raw[0], "ny": raw[1]}, s.key("count"), s.base_dir)
        nx = sub.int("nx", lo=1, hi=10_000)
        ny = sub.int("ny", lo=1, hi=10_000)
        if nx * ny > 1_000_000:
            raise s.error("count", f"{nx} x {ny} pulses are too many: at most 1,000,000")
        jj, ii = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
        pos = np.column_stack([position[0] + ii.ravel() * dx, position[1] + jj.ravel() * dy,
                               np.full(nx * ny, position[2])])
    return np.column_stack([pos, np.tile(beam, (pos.shape[0], 1))])


def _lidar(node: Node, name: str, plot) -> Lidar:
    node.allow("kind", "name", "position", "direction", "divergence", "pulse_fwhm", "wavelengths",
               "receiver_radius", "fov", "bin", "photons", "window", "scan", context="a lidar sensor")
    position = np.asarray(node.floats("position", length=3, unit="m",
                                      hint="position = [x, y, z] of the laser, metres"))
    beam = _unit(node, "direction", [0.0, 0.0, -1.0])
    div = node.float("divergence", 0.5e-3, lo=0.0, hi=0.5, unit="rad",
                     hint="full beam angle at 1/e^2 (0 for an ideal thin beam)")
    fwhm = node.float("pulse_fwhm", 4.0, lo=0.0, hi=1000.0, unit="ns", hint="0 for a delta pulse")
    lam = node.floats("wavelengths", lo=0.0, lo_open=True, unit="nm", hint="laser wavelengths, nm")
    if not lam:
        raise node.error("wavelengths", "give at least one wavelength, nm")
    rr = node.float("receiver_radius", 0.1, lo=0.0, lo_open=True, unit="m")
    fov = node.float("fov", 1.0e-3, lo=0.0, lo_open=True, hi=1.0, unit="rad",
                     hint="full field-of-view angle of the receiver")
    if fov < div:
        raise node.error("fov", f"{fov:g} rad is narrower than the beam divergence {div:g} rad: the "
                                "receiver would not see its own footprint; give fov >= divergence")
    step = node.float("bin", 0.5, lo=0.0, lo_open=True, unit="ns", hint="time bin of the waveform")
    photons = node.int("photons", 20_000, lo=1, hi=10**10, hint="photons traced per pulse")
    window = node.raw("window", None)
    if window is not None:
        a, b = node.floats("window", length=2, lo=0.0, unit="ns",
                           hint="[start, end] of the recorded time, ns since emission")
        if b <= a + step:
            raise node.error("window", f"[{a:g}, {b:g}] ns holds no whole bin of {step:g} ns")
        if (b - a) / step > 200_000:
            raise node.error("window", "holds more than 200,000 bins: use a wider bin or a shorter window")
        window = (a, b)
    pulses = tuple(tuple(float(v) for v in row) for row in _scan(node, position, beam))
    return Lidar(name, pulses, div, fwhm, tuple(lam), rr, fov, step,
                 photons, window)


REMOTE_SENSOR_KINDS = {"brf": _brf, "lidar": _lidar}

__all__ = ["Brf", "Lidar", "PLANES", "REMOTE_SENSOR_KINDS", "direction"]
