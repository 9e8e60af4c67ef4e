"""A memory-coherent order for a batch of rays: direction octant, then Morton order of origins.

Embree's traversal of a canopy of 1e5-1e6 small leaves is memory-bound: its BVH outgrows the
caches, and rays taken in photon order (random positions over the plot) fetch a different
part of it for every ray. Handed to Embree in this order instead, neighbouring rays start in
the same part of the canopy and travel into the same octant, so they walk mostly the same
nodes, which are then in cache. Only the order of the queries changes: every ray's answer is
its own, so results are bitwise those of photon order (:mod:`canopyrt.trace.embree` scatters
them back). ``benchmarks/trace_throughput.py`` replays the tracer's rays in both orders.

The key of a ray is ``octant << 30 | morton(qx, qy, qz)``: ``octant`` = the signs of the
direction's three components (3 bits; one shared direction gives one octant), and the origin
quantised to 10 bits per axis over the batch's bounding box, bits interleaved x, y, z (the
Z-order curve of Morton 1966). :func:`coherent_order` sorts the keys with an LSD radix sort of
three 11-bit digits (stable, linear in the number of rays).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["coherent_order", "coherent_order_into", "ray_keys", "KEY_BITS"]

KEY_BITS = 33
"""Bits of a key: 3 for the direction octant, 30 for the Morton code of the origin."""

_DIGIT = 11
_RADIX = 1 << _DIGIT


@njit(cache=True, nogil=True)
def _spread10(v):
    """The 10 low bits of ``v`` moved to bit positions 0, 3, 6, ..., 27."""
    x = v & 0x3FF
    x = (x | (x << 16)) & 0x030000FF
    x = (x | (x << 8)) & 0x0300F00F
    x = (x | (x << 4)) & 0x030C30C3
    x = (x | (x << 2)) & 0x09249249
    return x


@njit(cache=True, nogil=True)
def ray_keys(origins, directions, n, keys):
    """``keys[:n]`` (int64): the sort key of each of the first ``n`` rays (module docstring).
    ``directions`` is (n, 3) or (1, 3) (one direction for every ray)."""
    lo0 = lo1 = lo2 = np.inf
    hi0 = hi1 = hi2 = -np.inf
    for i in range(n):
        x, y, z = origins[i, 0], origins[i, 1], origins[i, 2]
        lo0 = min(lo0, x)
        hi0 = max(hi0, x)
        lo1 = min(lo1, y)
        hi1 = max(hi1, y)
        lo2 = min(lo2, z)
        hi2 = max(hi2, z)
    s0 = 1023.0 / (hi0 - lo0) if hi0 > lo0 else 0.0
    s1 = 1023.0 / (hi1 - lo1) if hi1 > lo1 else 0.0
    s2 = 1023.0 / (hi2 - lo2) if hi2 > lo2 else 0.0
    shared = directions.shape[0] == 1
    for i in range(n):
        j = 0 if shared else i
        octant = ((directions[j, 0] < 0.0) * 1 + (directions[j, 1] < 0.0) * 2 + (directions[j, 2] < 0.0) * 4)
        qx = min(int((origins[i, 0] - lo0) * s0), 1023)
        qy = min(int((origins[i, 1] - lo1) * s1), 1023)
        qz = min(int((origins[i, 2] - lo2) * s2), 1023)
        keys[i] = (np.int64(octant) << 30) | np.int64(_spread10(qx) | (_spread10(qy) << 1) | (_spread10(qz) << 2))


@njit(cache=True, nogil=True)
def _radix_argsort(keys, n, order, scratch):
    """``order[:n]``: the stable ascending order of ``keys[:n]`` (keys < 2**33)."""
    for i in range(n):
        order[i] = i
    count = np.empty(_RADIX + 1, np.int64)
    for d in range(3):
        # even passes read order and write scratch, odd passes the other way round
        src = order if d % 2 == 0 else scratch
        dst = scratch if d % 2 == 0 else order
        shift = d * _DIGIT
        count[:] = 0
        for i in range(n):
            count[((keys[src[i]] >> shift) & (_RADIX - 1)) + 1] += 1
        for r in range(_RADIX):
            count[r + 1] += count[r]
        for i in range(n):
            k = (keys[src[i]] >> shift) & (_RADIX - 1)
            dst[count[k]] = src[i]
            count[k] += 1
    for i in range(n):            # three passes end in scratch
        order[i] = scratch[i]


@njit(cache=True, nogil=True)
def coherent_order_into(origins, directions, n, keys, order, scratch):
    """``order[:n]``: the coherent order of the first ``n`` rays (``directions`` (n, 3) or
    (1, 3)), with ``keys`` and ``scratch`` (int64, at least ``n`` each) as work space; callable
    from numba kernels."""
    ray_keys(origins, directions, n, keys)
    _radix_argsort(keys, n, order, scratch)


def coherent_order(origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """The order (int64 indices, a permutation of ``range(n)``) in which to hand the rays
    ``origins`` (n, 3) with ``directions`` (n, 3) or (3,) to Embree (module docstring)."""
    n = origins.shape[0]
    d = directions.reshape(1, 3) if directions.shape == (3,) else directions
    order = np.empty(n, np.int64)
    coherent_order_into(origins, d, n, np.empty(n, np.int64), order, np.empty(n, np.int64))
    return order
