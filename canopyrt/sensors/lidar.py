"""``lidar``: a pulsed laser and a co-located receiver above the canopy.

Each pulse is its own pass of the engine, with the laser as the photon source and peel-off
toward the receiver binned in time of flight (:mod:`canopyrt.trace.lidar`); the waveform
variables come from :mod:`canopyrt.results.remote`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..config.reader import Node
from ..constants import LIGHT_SPEED
from .base import Sensor, register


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


@register
@dataclass(frozen=True)
class Lidar(Sensor):
    """A pulsed laser and a co-located receiver above the canopy.

    ``pulses``: per pulse ``(x, y, z, dx, dy, dz)``, the laser position (m) and unit beam
    direction; ``divergence``:
    full beam angle at 1/e^2 of a Gaussian far-field profile (rad); ``pulse_fwhm`` (ns, 0: delta
    pulse); ``wavelengths`` (nm, among the scene's bands); ``receiver_radius`` (m);
    ``fov``: full field-of-view angle of the receiver (rad), centred on the beam; ``bin`` (ns);
    ``photons``: photons traced per pulse; ``window``: ``(start, end)`` in ns since emission, or
    ``None`` for the span from the canopy top to past the ground; ``detection_threshold``: the
    weakest peak a discrete return is made of, as a fraction of the waveform's strongest bin
    (LAS export, :func:`~canopyrt.sensors.waveform.returns_table`); ``pulse_rate``: pulses per
    second of the scan (Hz), which times the returns (LAS ``gps_time``).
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
    detection_threshold: float = 1e-3
    pulse_rate: float = 100_000.0
    kind: ClassVar[str] = "lidar"
    sun_photons: ClassVar[bool] = False
    own_passes: ClassVar[bool] = True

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

    @classmethod
    def parse(cls, node: Node, name: str, plot) -> "Lidar":
        node.allow("kind", "name", "position", "direction", "divergence", "pulse_fwhm", "wavelengths",
                   "receiver_radius", "fov", "bin", "photons", "window", "scan", "detection_threshold",
                   "pulse_rate", context="a lidar sensor")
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
        threshold = node.float("detection_threshold", 1e-3, lo=0.0, lo_open=True, hi=1.0, hi_open=True,
                               hint="the weakest return peak, as a fraction of the waveform's strongest bin")
        rate = node.float("pulse_rate", 100_000.0, lo=0.0, lo_open=True, hi=1e9, unit="Hz",
                          hint="pulses per second of the scan (100 kHz is a typical airborne scanner)")
        pulses = tuple(tuple(float(v) for v in row) for row in _scan(node, position, beam))
        return cls(name, pulses, div, fwhm, tuple(lam), rr, fov, step,
                   photons, window, threshold, rate)

    def check_bands(self, node, wavelengths) -> None:
        """The lidar's wavelengths must be bands of the scene (its materials are resolved there)."""
        for w in self.wavelengths:
            if not np.any(np.isclose(wavelengths, w, rtol=0.0, atol=1e-6)):
                near = wavelengths[np.argmin(np.abs(wavelengths - w))]
                raise node.error("wavelengths", f"{w:g} nm is not a band of the scene (nearest {near:g} nm): "
                                                f"add {w:g} to [spectral] bands")

    def effect(self) -> str:
        return (f"lidar '{self.name}': its own pass per pulse ({len(self.pulses)} pulse(s) x "
                f"{self.photons} photons from the laser, {', '.join(f'{w:g}' for w in self.wavelengths)} nm), "
                "peel-off toward the receiver binned in time of flight")

    def summary(self) -> str:
        return (f"{self.name} [lidar]: {len(self.pulses)} pulse(s) x {self.photons:,} photons at "
                f"{', '.join(f'{w:g}' for w in self.wavelengths)} nm, divergence {self.divergence:g} rad, "
                f"fov {self.fov:g} rad, pulse {self.pulse_fwhm:g} ns, bins {self.bin:g} ns")

