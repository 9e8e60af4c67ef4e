"""The horizontal shapes whose crossings the event kernel counts, as one record per shape.

A sensor that measures flux through a horizontal surface shows the kernel that surface as
:data:`CROSSING_DTYPE` records; the kernel knows shapes, never sensor kinds. Invariant: a
photon's weight is added, per band, to the row at ``down`` (``up``) each time its path crosses
the shape's plane downward (upward) inside the shape, and also at ``direct`` when it crosses
downward still uncollided sunlight; an offset of -1 counts nothing. A shape on the ground
(``ground = 1``, height 0) is counted where photons reach the ground, every arrival being a
downward crossing.

Shapes (``form``), positions in metres in the plot, the plot repeating sideways:

* :data:`GRID`: ``nx x ny`` square cells of side ``cell`` from the plot's corner; a crossing
  counts in its cell, at ``offset + (iy * nx + ix) * nb``.
* :data:`DISK`: radius ``radius`` around ``(cx, cy)`` (nearest periodic image).
* :data:`RECT`: ``half_length`` along the unit vector ``(ux, uy)`` and ``half_width`` across
  it, around ``(cx, cy)`` (nearest periodic image).
"""

from __future__ import annotations

import numpy as np

GRID = 0
DISK = 1
RECT = 2

CROSSING_DTYPE = np.dtype([
    ("height", np.float64), ("form", np.int64), ("ground", np.int64),
    ("cell", np.float64), ("nx", np.int64), ("ny", np.int64),
    ("cx", np.float64), ("cy", np.float64), ("ux", np.float64), ("uy", np.float64),
    ("half_length", np.float64), ("half_width", np.float64), ("radius", np.float64),
    ("down", np.int64), ("up", np.int64), ("direct", np.int64),
])


def _record(height, form, down, up=-1, direct=-1, ground=False, **geometry):
    r = np.zeros((), CROSSING_DTYPE)
    r["height"] = height
    r["form"] = form
    r["ground"] = int(ground)
    r["down"], r["up"], r["direct"] = down, up, direct
    for k, v in geometry.items():
        r[k] = v
    return r


def grid(height: float, cell: float, nx: int, ny: int, down: int, up: int = -1, direct: int = -1,
         ground: bool = False):
    """A grid of cells at ``height`` (on the ground with ``ground``)."""
    if ground and height != 0.0:
        raise ValueError(f"a ground grid lies at height 0, not {height:g} m")
    if not ground and height <= 0.0:
        raise ValueError(f"a crossing plane above the ground needs a height > 0, not {height:g} m")
    if cell <= 0.0 or nx < 1 or ny < 1:
        raise ValueError(f"a grid needs cells of positive size and at least one per side, got "
                         f"{cell:g} m, {nx} x {ny}")
    return _record(height, GRID, down, up, direct, ground, cell=cell, nx=nx, ny=ny)


def disk(height: float, cx: float, cy: float, radius: float, down: int, up: int = -1, direct: int = -1):
    """A disk at ``height`` > 0."""
    if height <= 0.0 or radius <= 0.0:
        raise ValueError(f"a disk needs a height > 0 and a radius > 0, got {height:g} m, {radius:g} m")
    return _record(height, DISK, down, up, direct, cx=cx, cy=cy, radius=radius)


def rect(height: float, cx: float, cy: float, ux: float, uy: float, half_length: float, half_width: float,
         down: int, up: int = -1, direct: int = -1):
    """A rectangle at ``height`` > 0, its length along the unit vector ``(ux, uy)``."""
    if height <= 0.0 or half_length <= 0.0 or half_width <= 0.0:
        raise ValueError("a rectangle needs a height > 0 and positive half length and width")
    if abs(ux * ux + uy * uy - 1.0) > 1e-9:
        raise ValueError(f"a rectangle's direction ({ux:g}, {uy:g}) is not a unit vector")
    return _record(height, RECT, down, up, direct, cx=cx, cy=cy, ux=ux, uy=uy,
                   half_length=half_length, half_width=half_width)


def table(records) -> np.ndarray:
    """The kernel's table of ``records`` (an empty table when there are none)."""
    out = np.zeros(len(records), CROSSING_DTYPE)
    for k, r in enumerate(records):
        out[k] = r
    return out
