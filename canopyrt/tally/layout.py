"""Named blocks of a tally row.

Invariant: every tally of a pass lives in one flat float64 row per tally atom, and every part
of that row belongs to exactly one named :class:`Block`, laid out in the order the blocks were
added, without gaps or overlaps; the last axis of every block is the band. The engine reads the
blocks' offsets, the results read the blocks by name (:meth:`TallyLayout.view`); nobody counts
columns.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Block:
    """``size`` consecutive entries of the row from ``offset``, shaped ``shape`` (band last)."""

    name: str
    offset: int
    shape: tuple

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    def index(self, *cell) -> int:
        """Row offset of the bands of ``cell`` (indices of the leading axes): the first band."""
        if len(cell) != len(self.shape) - 1:
            raise IndexError(f"block {self.name!r} of shape {self.shape} takes {len(self.shape) - 1} "
                             f"indices before the band, got {len(cell)}")
        o = 0
        for i, n in zip(cell, self.shape[:-1]):
            if not 0 <= i < n:
                raise IndexError(f"index {i} outside block {self.name!r} of shape {self.shape}")
            o = o * n + int(i)
        return self.offset + o * self.shape[-1]


class TallyLayout:
    """The blocks of a row of ``nb`` bands. ``add(name, *dims)`` appends a block of shape
    ``dims + (nb,)``; ``view(vec, name)`` is that block of ``vec`` (last axis = row), shaped
    ``vec.shape[:-1] + block.shape``."""

    def __init__(self, nb: int):
        if nb < 1:
            raise ValueError(f"a tally row needs at least one band, got {nb}")
        self.nb = int(nb)
        self._blocks: dict[str, Block] = {}
        self.length = 0

    def add(self, name: str, *dims: int) -> Block:
        if name in self._blocks:
            raise ValueError(f"tally block {name!r} is already in the layout")
        shape = tuple(int(d) for d in dims) + (self.nb,)
        if any(d < 0 for d in shape):
            raise ValueError(f"tally block {name!r} has a negative dimension: {shape}")
        b = Block(name, self.length, shape)
        self._blocks[name] = b
        self.length += b.size
        return b

    def __contains__(self, name: str) -> bool:
        return name in self._blocks

    def __getitem__(self, name: str) -> Block:
        try:
            return self._blocks[name]
        except KeyError:
            raise KeyError(f"no tally block {name!r}; the layout has {', '.join(self._blocks) or 'none'}") from None

    def blocks(self) -> list[Block]:
        return list(self._blocks.values())

    def view(self, vec: np.ndarray, name: str) -> np.ndarray:
        b = self[name]
        return vec[..., b.offset:b.offset + b.size].reshape(vec.shape[:-1] + b.shape)

    def offsets(self, names) -> np.ndarray:
        """The offsets of blocks ``names``, in that order (int64), for a kernel."""
        return np.asarray([self[n].offset for n in names], dtype=np.int64)

    def signature(self) -> str:
        """A digest of the blocks' names, offsets and shapes: two rows with the same signature
        hold the same tallies in the same places (a checkpoint is resumed only then)."""
        text = ";".join(f"{b.name}@{b.offset}:{'x'.join(map(str, b.shape))}" for b in self._blocks.values())
        return hashlib.sha256(text.encode()).hexdigest()[:16]
