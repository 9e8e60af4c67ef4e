"""``plane_map``: the light crossing a horizontal plane above the ground, per square cell.

Blocks ``<name>/down``, ``<name>/up`` and ``<name>/direct`` (cells x bands): the flux crossing
the plane downward, upward, and the downward sunlight that met nothing on its way: what a grid
of upward (downward) facing cosine sensors at that height would read.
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
class PlaneMap(Sensor):
    """Irradiance crossing the horizontal plane at ``height`` (m) downward (and upward), on a
    grid of square ``cell`` x ``cell`` m cells."""

    name: str
    cell: float
    nx: int
    ny: int
    height: float
    thresholds: tuple = (0.1, 0.25, 0.5)
    kind: ClassVar[str] = "plane_map"
    par_statistics: ClassVar[bool] = True

    @property
    def grid(self) -> tuple:
        return self.cell, self.nx, self.ny

    @classmethod
    def parse(cls, node: Node, name: str, plot) -> "PlaneMap":
        node.allow("kind", "name", "cell", "height", "thresholds", context="a plane_map sensor")
        h = node.float("height", unit="m", hint="height of the sensor plane above the ground")
        if h <= 0.0:
            raise node.error("height", f"{h:g} m is not above the ground: give a height > 0 m "
                                       "(for the ground itself use kind = \"ground_map\")")
        return cls(name, *parse_grid(node, plot), height=h, thresholds=parse_thresholds(node))

    @property
    def top(self) -> float:
        return self.height

    def tally(self, layout) -> None:
        for part in ("down", "up", "direct"):
            layout.add(f"{self.name}/{part}", self.ny, self.nx)

    def crossings(self, layout) -> list:
        o = {p: layout[f"{self.name}/{p}"].offset for p in ("down", "up", "direct")}
        return [crossings.grid(self.height, self.cell, self.nx, self.ny, o["down"], o["up"], o["direct"])]

    def variables(self, res) -> None:
        what = f"each {self.cell:g} m cell of the plane at {self.height:g} m over the incident irradiance"
        put_cells(res, self, "down", "irradiance", f"irradiance downward {what}")
        put_cells(res, self, "up", "irradiance_up", f"irradiance upward {what}")
        put_cells(res, self, "direct", "irradiance_direct", f"irradiance downward uncollided sunlight {what}")
        put_diffuse_cells(res, self, "down", "direct")
        add_grid_coords(res, self)

    def ppfd_variables(self, res, q) -> None:
        for block, quantity, what in (("down", "ppfd", "downward PPFD"),
                                      ("direct", "ppfd_direct", "downward PPFD of uncollided sunlight")):
            put_ppfd_cells(res, self, block, quantity, q, f"{what} per cell (plane at {self.height:g} m)")

    def describe(self) -> str:
        return f"plane_map '{self.name}' (plane at {self.height:g} m, down and up, {self.nx} x {self.ny} cells)"

    def summary(self) -> str:
        return (f"{self.name} [plane_map]: plane at {self.height:g} m, {self.cell:g} m cells, "
                f"{self.nx} x {self.ny}, downward and upward")
