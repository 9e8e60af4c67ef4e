"""``ground_map``: the light reaching the ground, per square cell of a grid over the plot.

Blocks ``<name>/all`` and ``<name>/direct`` (cells x bands): every arrival at the ground, and
the sunlight among them that met nothing on its way. Counted where photons reach the ground
(a ground grid of :mod:`canopyrt.tally.crossings`), so the cells sum to ``ground_irradiance``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from ..config.reader import Node
from ..tally import crossings
from .base import Sensor, register
from .grid import add_grid_coords, parse_grid, parse_thresholds, put_cells, put_diffuse_cells, put_ppfd_cells


@register
@dataclass(frozen=True)
class GroundMap(Sensor):
    """Irradiance reaching the ground on a grid of square ``cell`` x ``cell`` m cells."""

    name: str
    cell: float
    nx: int
    ny: int
    thresholds: tuple = (0.1, 0.25, 0.5)
    kind: ClassVar[str] = "ground_map"
    par_statistics: ClassVar[bool] = True

    @property
    def grid(self) -> tuple:
        return self.cell, self.nx, self.ny

    @classmethod
    def parse(cls, node: Node, name: str, plot) -> "GroundMap":
        node.allow("kind", "name", "cell", "thresholds", context="a ground_map sensor")
        return cls(name, *parse_grid(node, plot), thresholds=parse_thresholds(node))

    def tally(self, layout) -> None:
        layout.add(f"{self.name}/all", self.ny, self.nx)
        layout.add(f"{self.name}/direct", self.ny, self.nx)

    def crossings(self, layout) -> list:
        return [crossings.grid(0.0, self.cell, self.nx, self.ny, layout[f"{self.name}/all"].offset,
                               direct=layout[f"{self.name}/direct"].offset, ground=True)]

    def variables(self, res) -> None:
        what = f"each {self.cell:g} m ground cell over the incident irradiance"
        put_cells(res, self, "all", "irradiance", f"irradiance reaching {what}")
        put_cells(res, self, "direct", "irradiance_direct", f"irradiance of uncollided sunlight reaching {what}")
        put_diffuse_cells(res, self, "all", "direct")
        add_grid_coords(res, self)

    def ppfd_variables(self, res, q) -> None:
        for block, quantity, what in (("all", "ppfd", "PPFD"), ("direct", "ppfd_direct", "PPFD of uncollided sunlight")):
            put_ppfd_cells(res, self, block, quantity, q, f"{what} per cell (ground)")

    def describe(self) -> str:
        return f"ground_map '{self.name}' (ground, {self.nx} x {self.ny} cells)"

    def summary(self) -> str:
        return f"{self.name} [ground_map]: {self.cell:g} m cells, {self.nx} x {self.ny}"
