"""How tally atoms become the statistical blocks, in an order fixed by the photon count alone.

Photons are grouped in *units* of :data:`UNIT_ATOMS` tally atoms (:data:`~canopyrt.trace.plan.ATOM`
photons each). Atoms are dealt to the statistical blocks in turn (atom ``a`` to block
``a mod nblocks``), so every unit feeds every block alike and any prefix of units is itself a
run whose blocks are all filled: a checkpoint's partial result, or a run that stops once its
targets are met (:mod:`canopyrt.trace.targets`), has standard errors from all its blocks. A
unit's atoms are summed per block in atom order starting from zero (:func:`unit_partials`), and
the units' partial sums are added to the blocks in unit order (:meth:`BlockSums.merge`). Whoever traces a unit (a local thread or a Dask worker) and however
its photons were batched, the additions are the same, so the result is bitwise the same. The
merged state (a prefix of units) is what a checkpoint stores.
"""

from __future__ import annotations

import numpy as np

from . import kernels as K
from .plan import ATOM, STAT_BLOCKS

UNIT_ATOMS = 128
"""Atoms per unit (32,768 photons): the grain of scheduling, merging and checkpoints."""


def atoms_and_blocks(photons: int) -> tuple[int, int]:
    """Tally atoms of a run of ``photons`` photons, and the statistical blocks they fall into."""
    natoms = -(-int(photons) // ATOM)
    return natoms, min(STAT_BLOCKS, natoms)


def unit_range(photons: int, unit: int) -> tuple[int, int]:
    """First photon and photon count of ``unit``."""
    first = unit * UNIT_ATOMS * ATOM
    return first, min(UNIT_ATOMS * ATOM, int(photons) - first)


class BlockSums:
    """Block sums of every tally for a run of ``photons`` photons with rows of length ``L``;
    ``units_done`` units merged so far (always a prefix)."""

    def __init__(self, photons: int, L: int):
        self.photons = int(photons)
        self.natoms, self.nblocks = atoms_and_blocks(self.photons)
        self.blocks = np.zeros((self.nblocks, L))
        self.sizes = np.zeros(self.nblocks)
        self.counters = np.zeros(K.NCOUNTERS, np.int64)
        self.units_done = 0
        self.elements = None     # canopyrt.tally.elements.ElementSums, with per-leaf tallies
        self.element_state = None  # their state read from a checkpoint, until they are made

    @property
    def nunits(self) -> int:
        return -(-self.natoms // UNIT_ATOMS)

    @property
    def photons_done(self) -> int:
        return min(self.photons, self.units_done * UNIT_ATOMS * ATOM)

    def unit_partials(self, unit: int, acc: np.ndarray) -> list:
        """``[(block, row sum, photons)]`` of the unit's atom rows ``acc`` (in atom order)."""
        return unit_partials(unit, acc, self.photons)

    def merge(self, unit: int, partials: list, counters=None, elements=None) -> None:
        """Add unit ``unit``'s partial sums (units must arrive in order), and its per-element
        partial (:class:`canopyrt.tally.elements.UnitPartial`) with per-element tallies."""
        if unit != self.units_done:
            raise RuntimeError(f"unit {unit} merged out of order (expected {self.units_done})")
        if (elements is None) != (self.elements is None):
            raise RuntimeError(f"unit {unit}: per-element tallies {'missing' if elements is None else 'unexpected'}")
        if elements is not None:
            self.elements.merge(elements)
        for blk, row, n in partials:
            self.blocks[blk] += row
            self.sizes[blk] += n
        if counters is not None:
            self.counters += counters
        self.units_done += 1


def unit_partials(unit: int, acc: np.ndarray, photons: int) -> list:
    """The in-order per-block sums of one unit's atom rows in a run of ``photons`` photons (see
    the module docstring): atom ``a`` belongs to block ``a mod nblocks``."""
    natoms, nblocks = atoms_and_blocks(photons)
    a0 = unit * UNIT_ATOMS
    rows, sizes = {}, {}
    for j in range(acc.shape[0]):
        atom = a0 + j
        blk = atom % nblocks
        if blk not in rows:
            rows[blk], sizes[blk] = np.zeros(acc.shape[1]), 0
        rows[blk] += acc[j]
        sizes[blk] += min(ATOM, photons - atom * ATOM)
    return [(b, rows[b], sizes[b]) for b in sorted(rows)]
