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


SENSOR_KINDS = {"ground_map": _ground_map, "plane_map": _plane_map}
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


__all__ = ["GroundMap", "PlaneMap", "SENSOR_KINDS", "parse_sensor"]
