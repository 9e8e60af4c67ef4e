"""The ``[[sensors]]`` entries. Each kind registers a parser in :data:`SENSOR_KINDS`."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .reader import Node
from .remote_sensors import REMOTE_SENSOR_KINDS

IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class GroundMap:
    """Irradiance reaching the ground on a grid of square ``cell`` x ``cell`` m cells."""

    name: str
    cell: float
    nx: int
    ny: int
    kind: str = "ground_map"
    thresholds: tuple = (0.1, 0.25, 0.5)


@dataclass(frozen=True)
class PlaneMap:
    """Irradiance crossing the horizontal plane at ``height`` (m) downward (and upward), on a
    grid of square ``cell`` x ``cell`` m cells: what a grid of upward (downward) facing
    cosine sensors at that height would read."""

    name: str
    cell: float
    nx: int
    ny: int
    height: float
    kind: str = "plane_map"
    thresholds: tuple = (0.1, 0.25, 0.5)


def _grid(node: Node, plot) -> tuple[float, int, int]:
    cell = node.float("cell", lo=0.0, lo_open=True, unit="m", hint="side of the square cells")
    n = []
    for side in plot:
        k = side / cell
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
            divisors = [side / m for m in range(1, 11) if side / m >= 1e-3][:4]
            raise node.error("cell", f"{cell:g} m does not divide the plot side {side:g} m into "
                                     f"whole cells: use a divisor such as "
                                     f"{', '.join(f'{d:g}' for d in divisors)} m")
        n.append(int(round(k)))
    if n[0] * n[1] > 4_000_000:
        raise node.error("cell", f"{cell:g} m gives {n[0] * n[1]} cells: use a larger cell")
    return cell, n[0], n[1]


def _thresholds(node: Node) -> tuple:
    """Sunfleck thresholds: shares of the incident PAR (sorted, > 0)."""
    t = node.floats("thresholds", [0.1, 0.25, 0.5], lo=0.0, lo_open=True,
                    hint="shares of the incident PAR, e.g. [0.1, 0.25, 0.5]")
    if not t:
        raise node.error("thresholds", "give at least one share of the incident PAR")
    return tuple(sorted(set(t)))


def _ground_map(node: Node, name: str, plot) -> GroundMap:
    node.allow("kind", "name", "cell", "thresholds", context="a ground_map sensor")
    return GroundMap(name, *_grid(node, plot), thresholds=_thresholds(node))


def _plane_map(node: Node, name: str, plot) -> PlaneMap:
    node.allow("kind", "name", "cell", "height", "thresholds", context="a plane_map sensor")
    h = node.float("height", unit="m", hint="height of the sensor plane above the ground")
    if h <= 0.0:
        raise node.error("height", f"{h:g} m is not above the ground: give a height > 0 m "
                                   "(for the ground itself use kind = \"ground_map\")")
    return PlaneMap(name, *_grid(node, plot), height=h, thresholds=_thresholds(node))


@dataclass(frozen=True)
class Quantum:
    """A horizontal, upward-facing cosine sensor (a quantum or pyranometer head) at
    ``(x, y, height)`` m: the downward flux through a disk of ``radius`` m (its collecting
    area in the simulation: larger disks average more photons)."""

    name: str
    x: float
    y: float
    height: float
    radius: float
    kind: str = "quantum"

    def elements(self):
        """``(height, cx, cy, ux, uy, half_length, half_width, radius)`` rows."""
        return [(self.height, self.x, self.y, 1.0, 0.0, 0.0, 0.0, self.radius)]


@dataclass(frozen=True)
class Line:
    """A line of ``count`` upward-facing sensors from ``start`` to ``end`` (x, y in m) at
    ``height`` (a ceptometer bar): each a ``width``-wide rectangle of the segment's length over
    ``count``."""

    name: str
    start: tuple
    end: tuple
    height: float
    count: int
    width: float
    kind: str = "line"
    thresholds: tuple = (0.1, 0.25, 0.5)

    @property
    def length(self) -> float:
        return float(np.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]))

    def elements(self):
        (x0, y0), (x1, y1) = self.start, self.end
        ux, uy = (x1 - x0) / self.length, (y1 - y0) / self.length
        step = self.length / self.count
        return [(self.height, x0 + (i + 0.5) * step * ux, y0 + (i + 0.5) * step * uy, ux, uy,
                 step / 2, self.width / 2, 0.0) for i in range(self.count)]


def _point(node: Node, key: str, plot) -> tuple:
    x, y = node.floats(key, length=2, unit="m", hint=f"{key} = [x, y] inside the plot, metres")
    for v, side, axis in ((x, plot[0], "x"), (y, plot[1], "y")):
        if not 0.0 <= v <= side:
            raise node.error(key, f"{axis} = {v:g} m is outside the plot [0, {side:g}] m: "
                                  "give a position inside it")
    return x, y


def _height_above(node: Node) -> float:
    h = node.float("height", unit="m", hint="height of the sensor above the ground, metres")
    if h <= 0.0:
        raise node.error("height", f"{h:g} m is not above the ground: give a height > 0 m")
    return h


def _quantum(node: Node, name: str, plot) -> Quantum:
    node.allow("kind", "name", "position", "height", "radius", context="a quantum sensor")
    x, y = _point(node, "position", plot)
    h = _height_above(node)
    r = node.float("radius", 0.05, lo=0.0, lo_open=True, unit="m", hint="collecting disk radius, metres")
    if 2 * r > min(plot):
        raise node.error("radius", f"{r:g} m is too large for the {plot[0]:g} x {plot[1]:g} m plot")
    return Quantum(name, x, y, h, r)


def _line(node: Node, name: str, plot) -> Line:
    node.allow("kind", "name", "start", "end", "height", "count", "width", "thresholds",
               context="a line sensor")
    a = _point(node, "start", plot)
    b = _point(node, "end", plot)
    if a == b:
        raise node.error("end", "is the same point as start: give a line of some length")
    h = _height_above(node)
    count = node.int("count", 80, lo=1, hi=100_000, hint="number of sensors along the line")
    width = node.float("width", 0.02, lo=0.0, lo_open=True, unit="m", hint="width of each sensor, metres")
    return Line(name, a, b, h, count, width, thresholds=_thresholds(node))


LAI2200_RINGS = ((0.0, 13.0), (16.0, 28.0), (32.0, 43.0), (47.0, 58.0), (61.0, 74.0))
"""View-zenith rings (degrees) of the LI-COR LAI-2000/2200 optical sensor."""


@dataclass(frozen=True)
class Hemispherical:
    """An upward view from ``(x, y, height)`` (m): the gap fraction (share of lines of sight that
    reach the sky) per view-zenith ring, from ``rays`` visibility rays spread evenly over the
    rings' solid angle; no scattering."""

    name: str
    x: float
    y: float
    height: float
    rays: int
    rings: tuple
    kind: str = "hemispherical"


def _hemispherical(node: Node, name: str, plot) -> Hemispherical:
    node.allow("kind", "name", "position", "height", "rays", "rings", context="a hemispherical sensor")
    x, y = _point(node, "position", plot)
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
    return Hemispherical(name, x, y, h, rays, tuple(rings))


SENSOR_KINDS = {"ground_map": _ground_map, "plane_map": _plane_map, "hemispherical": _hemispherical,
                "quantum": _quantum, "line": _line, **REMOTE_SENSOR_KINDS}
"""Sensor kind -> ``parser(node, name, plot) -> sensor``."""


def parse_sensor(node: Node, index: int, plot, taken: set):
    kind = node.str("kind", choices=tuple(SENSOR_KINDS))
    name = node.str("name", f"{kind}{index}")
    if not IDENT.match(name):
        raise node.error("name", f"{name!r} cannot name result variables: use letters, digits and "
                                 "'_', starting with a letter")
    if name in taken:
        raise node.error("name", f"{name!r} is already used by another sensor: give each a unique name")
    taken.add(name)
    return SENSOR_KINDS[kind](node, name, plot)


__all__ = ["GroundMap", "PlaneMap", "Hemispherical", "Quantum", "Line", "LAI2200_RINGS", "SENSOR_KINDS", "parse_sensor"]
