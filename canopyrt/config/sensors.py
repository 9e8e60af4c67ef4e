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


def _ground_map(node: Node, name: str, plot) -> GroundMap:
    node.allow("kind", "name", "cell", context="a ground_map sensor")
    cell = node.float("cell", lo=0.0, lo_open=True, unit="m", hint="side of the square ground cells")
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
    return GroundMap(name, cell, n[0], n[1])


SENSOR_KINDS = {"ground_map": _ground_map}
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


__all__ = ["GroundMap", "SENSOR_KINDS", "parse_sensor"]
