"""``quantum``: a horizontal, upward-facing cosine sensor (a quantum or pyranometer head).

One disk of ``radius`` m at ``(x, y, height)``: the downward flux through it (its collecting
area in the simulation: larger disks average more photons), blocks ``<name>/down`` and
``<name>/direct`` of one element (:mod:`canopyrt.sensors.points`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..config.reader import Node
from ..tally import crossings
from .base import Sensor, register
from .points import (add_element_blocks, element_offsets, parse_height_above, parse_point, put_element_ppfd,
                     put_element_variables)


@register
@dataclass(frozen=True)
class Quantum(Sensor):
    """A disk of ``radius`` m at ``(x, y, height)`` m, facing up."""

    name: str
    x: float
    y: float
    height: float
    radius: float
    kind: ClassVar[str] = "quantum"
    element_dims: ClassVar[tuple] = ()

    @classmethod
    def parse(cls, node: Node, name: str, plot) -> "Quantum":
        node.allow("kind", "name", "position", "height", "radius", context="a quantum sensor")
        x, y = parse_point(node, "position", plot)
        h = parse_height_above(node)
        r = node.float("radius", 0.05, lo=0.0, lo_open=True, unit="m", hint="collecting disk radius, metres")
        if 2 * r > min(plot):
            raise node.error("radius", f"{r:g} m is too large for the {plot[0]:g} x {plot[1]:g} m plot")
        return cls(name, x, y, h, r)

    @property
    def top(self) -> float:
        return self.height

    def element_area(self) -> np.ndarray:
        return np.array([math.pi * self.radius ** 2])

    def tally(self, layout) -> None:
        add_element_blocks(self, layout, 1)

    def crossings(self, layout) -> list:
        (down, direct), = element_offsets(self, layout, 1)
        return [crossings.disk(self.height, self.x, self.y, self.radius, down, direct=direct)]

    def variables(self, res) -> None:
        put_element_variables(res, self, f"on the quantum sensor at ({self.x:g}, {self.y:g}, {self.height:g}) m")

    def ppfd_variables(self, res, q) -> None:
        put_element_ppfd(res, self, q)

    def describe(self) -> str:
        return f"quantum '{self.name}' at {self.height:g} m (1 element(s))"
