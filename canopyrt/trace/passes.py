"""A pass: one run of the engine from one photon source, with its own seed and block sums.

A scene's sun and sky photons are one pass; every pulse of a lidar is another (its laser is the
source, :mod:`canopyrt.trace.lidar`). Passes are traced locally (:func:`canopyrt.trace.engine.trace`)
or together on a Dask cluster (:func:`canopyrt.trace.distributed.trace_passes`); either way each
pass's units are merged in unit order into its ``sums``, so its result depends on its seed and
photon count only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass
class Pass:
    """``photons`` photons traced with ``seed`` into ``sums`` (a
    :class:`~canopyrt.trace.reduce.BlockSums`, possibly resumed); ``lidar``: ``(sensor index,
    pulse index)`` of a lidar pulse's pass, None for the sun and sky; ``on_unit(sums)``: called
    after every merged unit (checkpoints); ``stop(sums)``: called after that, a true answer ends
    the pass there (:mod:`canopyrt.trace.targets`); ``units``: trace only up to the end of that
    many units (None: all; a lidar's rounds)."""

    seed: int
    photons: int
    sums: object
    lidar: tuple | None = None
    on_unit: Callable | None = None
    stop: Callable | None = None
    units: int | None = None

    @property
    def end_unit(self) -> int:
        """The unit count this pass traces to."""
        return self.sums.nunits if self.units is None else min(self.sums.nunits, int(self.units))

    @property
    def tag(self) -> str:
        """A short name: ``sun``, or ``lidar<sensor>-<pulse>``."""
        return "sun" if self.lidar is None else f"lidar{self.lidar[0]}-{self.lidar[1]}"
