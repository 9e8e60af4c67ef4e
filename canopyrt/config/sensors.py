"""The ``[[sensors]]`` entries. Each kind registers a parser in :data:`SENSOR_KINDS`."""

from __future__ import annotations

import re
from dataclasses import dataclass

from .reader import Node

IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class GroundMap:
    """Irradiance reaching the ground on a grid of square ``cell`` x ``cell`` m cells."""

    name: str
    cell: float
    nx: int
    ny: int
    kind: str = "ground_map"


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


def _ground_map(node: Node, name: str, plot) -> GroundMap:
    node.allow("kind", "name", "cell", context="a ground_map sensor")
    return GroundMap(name, *_grid(node, plot))


def _plane_map(node: Node, name: str, plot) -> PlaneMap:
    node.allow("kind", "name", "cell", "height", context="a plane_map sensor")
    h = node.float("height", unit="m", hint="height of the sensor plane above the ground")
    if h <= 0.0:
        raise node.error("height", f"{h:g} m is not above the ground: give a height > 0 m "
                                   "(for the ground itself use kind = \"ground_map\")")
    return PlaneMap(name, *_grid(node, plot), height=h)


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
    x, y = node.floats("position", length=2, unit="m", hint="position = [x, y] inside the plot, metres")
    for v, side, axis in ((x, plot[0], "x"), (y, plot[1], "y")):
        if not 0.0 <= v <= side:
            raise node.error("position", f"{axis} = {v:g} m is outside the plot [0, {side:g}] m: "
                                         "give a position inside it")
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


SENSOR_KINDS = {"ground_map": _ground_map, "plane_map": _plane_map, "hemispherical": _hemispherical}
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


__all__ = ["GroundMap", "PlaneMap", "Hemispherical", "LAI2200_RINGS", "SENSOR_KINDS", "parse_sensor"]
