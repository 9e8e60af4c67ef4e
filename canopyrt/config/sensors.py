"""The ``[[sensors]]`` entries: each is parsed by its kind's class in :mod:`canopyrt.sensors`
(registered in :data:`canopyrt.sensors.SENSOR_KINDS`); this module checks what every entry
shares, its kind and its name."""

from __future__ import annotations

import re

from ..sensors import SENSOR_KINDS
from .reader import Node

IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def parse_sensor(node: Node, index: int, plot, taken: set):
    kind = node.str("kind", choices=tuple(SENSOR_KINDS))
    name = node.str("name", f"{kind}{index}")
    if not IDENT.match(name):
        raise node.error("name", f"{name!r} cannot name result variables: use letters, digits and "
                                 "'_', starting with a letter")
    if name in taken:
        raise node.error("name", f"{name!r} is already used by another sensor: give each a unique name")
    taken.add(name)
    return SENSOR_KINDS[kind].parse(node, name, plot)


__all__ = ["parse_sensor"]
