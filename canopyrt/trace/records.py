"""The records the kernels pass between them: photons in flight, and the scattering events the
peel-off sensors send shadow rays from.

Invariant: everything the tracer knows about a photon in flight is one :data:`PHOTON_DTYPE`
record, plus its row of per-band weights ``w`` (the band count is a run-time size, so the
weights are a separate ``(n, bands)`` matrix kept in the same row order); a live photon's
position lies inside the plot, its direction is a unit vector. Compaction moves whole records.
A scattering event is one :data:`EVENT_DTYPE` record plus the weights it had before the event.
"""

from __future__ import annotations

import numpy as np
from numba import njit

UNCOLLIDED = 1
"""Photon flag: not scattered yet (with :data:`SKY` unset: direct sunlight)."""
SKY = 2
"""Photon flag: started as diffuse skylight."""

PHOTON_DTYPE = np.dtype([
    ("pos", np.float64, (3,)),     # m, inside the plot
    ("dir", np.float64, (3,)),     # unit vector of travel
    ("dist", np.float64),          # m travelled from the source (time of flight)
    ("shift", np.float64, (2,)),   # m: offset of the plot copy it is in, in the unrolled canopy
    ("photon", np.int64),          # index in the run: the RNG key, and its tally atom
    ("event", np.int64),           # the RNG event of its next scattering
    ("order", np.int64),           # scattering events so far
    ("flags", np.int64),           # UNCOLLIDED | SKY
    ("walls", np.int64),           # wall crossings since its last event
    ("alive", np.int64),
])

HIT_LEAF = 0
HIT_WOOD = 1
HIT_GROUND = 2

EVENT_DTYPE = np.dtype([
    ("point", np.float64, (3,)),   # m, in the plot
    ("normal", np.float64, (3,)),  # unit surface normal (the ground: +z)
    ("spin", np.float64),          # the leaf's midrib about the normal (kernels.leaf_frame); NaN: none
    ("wi", np.float64, (3,)),      # unit vector toward where the light came from
    ("dist", np.float64),          # m of path from the source
    ("shift", np.float64, (2,)),   # m: offset into the unrolled canopy
    ("atom", np.int64),            # tally atom of the photon
    ("material", np.int64),        # -1: the ground
    ("order", np.int64),           # scattering order of this event (1 = first)
    ("hit", np.int64),             # HIT_LEAF, HIT_WOOD or HIT_GROUND
])


def new_photons(count: int, first: int, sky) -> np.ndarray:
    """``count`` photon records of photons ``first ..``, alive, uncollided, at their first
    event (``sky``: bool per photon; positions and directions to be filled by a source)."""
    ph = np.zeros(count, PHOTON_DTYPE)
    ph["photon"] = np.arange(first, first + count, dtype=np.int64)
    ph["event"] = 1
    ph["flags"] = UNCOLLIDED | np.where(sky, SKY, 0)
    ph["alive"] = 1
    return ph


@njit(cache=True, nogil=True)
def compact(n, ph, w):
    """Move the live photons of rows ``0..n-1`` (records and weights) to the front, keeping
    their order; returns their count."""
    j = 0
    for i in range(n):
        if ph[i].alive:
            if j != i:
                ph[j] = ph[i]
                for b in range(w.shape[1]):
                    w[j, b] = w[i, b]
            j += 1
    return j
