"""``line``: a row of ``count`` upward-facing sensors from ``start`` to ``end`` at ``height``
(a ceptometer bar), each a ``width``-wide rectangle of the segment's length over ``count``.

Blocks ``<name>/down`` and ``<name>/direct`` of ``count`` elements
(:mod:`canopyrt.sensors.points`); results over ``<name>_position``, the distance of each
sensor along the line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..config.reader import Node
from ..tally import crossings
from .base import Sensor, register
from .grid import parse_thresholds
from .points import (add_element_blocks, element_offsets, parse_height_above, parse_point, put_element_ppfd,
                     put_element_variables)


@register
@dataclass(frozen=True)
class Line(Sensor):
    """``count`` rectangles of ``width`` m along the segment ``start`` -> ``end`` (x, y in m)."""

    name: str
    start: tuple
    end: tuple
    height: float
    count: int
    width: float
    thresholds: tuple = (0.1, 0.25, 0.5)
    kind: ClassVar[str] = "line"
    par_statistics: ClassVar[bool] = True

    @classmethod
    def parse(cls, node: Node, name: str, plot) -> "Line":
        node.allow("kind", "name", "start", "end", "height", "count", "width", "thresholds",
                   context="a line sensor")
        a = parse_point(node, "start", plot)
        b = parse_point(node, "end", plot)
        if a == b:
            raise node.error("end", "is the same point as start: give a line of some length")
        h = parse_height_above(node)
        count = node.int("count", 80, lo=1, hi=100_000, hint="number of sensors along the line")
        width = node.float("width", 0.02, lo=0.0, lo_open=True, unit="m", hint="width of each sensor, metres")
        return cls(name, a, b, h, count, width, thresholds=parse_thresholds(node))

    @property
    def length(self) -> float:
        return float(np.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]))

    @property
    def top(self) -> float:
        return self.height

    @property
    def element_dims(self) -> tuple:
        return (f"{self.name}_position",)

    def elements(self) -> list:
        """``(cx, cy, ux, uy, half_length, half_width)`` of each sensor rectangle."""
        (x0, y0), (x1, y1) = self.start, self.end
        ux, uy = (x1 - x0) / self.length, (y1 - y0) / self.length
        step = self.length / self.count
        return [(x0 + (i + 0.5) * step * ux, y0 + (i + 0.5) * step * uy, ux, uy, step / 2, self.width / 2)
                for i in range(self.count)]

    def element_area(self) -> np.ndarray:
        return np.array([4 * e[4] * e[5] for e in self.elements()])

    def tally(self, layout) -> None:
        add_element_blocks(self, layout, self.count)

    def crossings(self, layout) -> list:
        return [crossings.rect(self.height, *e, down, direct=direct)
                for e, (down, direct) in zip(self.elements(), element_offsets(self, layout, self.count))]

    def variables(self, res) -> None:
        dim = self.element_dims[0]
        res.coords[dim] = (dim, (np.arange(self.count) + 0.5) * self.length / self.count,
                           {"units": "m", "long_name": "distance of each sensor along the line"})
        put_element_variables(res, self, f"on each sensor of the line at {self.height:g} m")

    def ppfd_variables(self, res, q) -> None:
        put_element_ppfd(res, self, q)

    def describe(self) -> str:
        return f"line '{self.name}' at {self.height:g} m ({self.count} element(s))"
