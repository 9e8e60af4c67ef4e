"""Means and standard errors of tallies from independent photon blocks.

Invariant: a run's photons fall into ``k`` blocks, each traced independently, and every tally
is summed per block; the per-photon mean is the total over the photon count, and its standard
error the spread of the block sums around their expected share of that mean (blocks of unequal
size weighted by their photon counts). Fewer than two blocks give NaN errors, never zero.
"""

from __future__ import annotations

import numpy as np


def block_stats(blocks: np.ndarray, sizes: np.ndarray, photons: int):
    """Per-photon mean and its standard error from the spread of independent blocks: ``blocks``
    (k, ...) block sums, ``sizes`` (k,) photons per block; NaN errors for fewer than 2 blocks."""
    mean = blocks.sum(axis=0) / photons
    k = blocks.shape[0]
    if k < 2:
        return mean, np.full_like(mean, np.nan)
    dev = blocks - sizes.reshape((k,) + (1,) * (blocks.ndim - 1)) * mean[None]
    return mean, np.sqrt(k / (k - 1) * (dev ** 2).sum(axis=0)) / photons
