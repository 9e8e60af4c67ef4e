"""Visibility through the periodic canopy: does a ray from a point reach the top of the scene?

Used by the shadow rays of the peel-off sensors (from inside the batch kernel) and by the
hemispherical sensors. Each round runs one Embree occlusion query per live ray, limited to the
extended plot box (the plot's periodic neighbours are instances in the Embree scene); rays that
reach a wall continue from the opposite side, those that reach the top plane are visible. Rays must point upward (``dz > 0``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import kernels as K
from .embree import occluded_batch

MAX_ROUNDS = 100_000
"""Wall crossings after which a (near-horizontal) ray counts as blocked."""


@njit(cache=True, nogil=True)
def _advance(pos, dirn, n, tfar, endkind, hit, lx, ly, halo, visible, idx):
    """After a query: mark visible rays, move the wall crossers to the opposite side and keep
    them at the front of the arrays (in order). Returns the number still live."""
    j = 0
    for i in range(n):
        k = idx[i]
        if hit[i]:
            continue
        if endkind[i] == K.END_TOP:
            visible[k] = True
            continue
        if endkind[i] == K.END_GROUND:
            continue
        t = tfar[i]
        x = pos[i, 0] + t * dirn[i, 0]
        y = pos[i, 1] + t * dirn[i, 1]
        z = pos[i, 2] + t * dirn[i, 2]
        x, y = K.opposite_wall(x, y, dirn[i, 0], dirn[i, 1], endkind[i], lx, ly, halo)
        pos[j, 0] = x
        pos[j, 1] = y
        pos[j, 2] = z
        for c in range(3):
            dirn[j, c] = dirn[i, c]
        idx[j] = k
        j += 1
    return j


@njit(cache=True, nogil=True)
def visible_kernel(occluded4, handle, offset, origins, directions, m, lx, ly, halo, z_top, out):
    """``out[:m]``: whether each of the first ``m`` rays reaches the top (see :func:`visible`);
    from inside numba, querying the scene ``handle`` through ``occluded4`` (``rtcOccluded4``;
    ``handle`` 0: no triangles)."""
    for i in range(m):
        out[i] = False
    if m == 0:
        return
    pos = origins[:m].copy()
    dirn = directions[:m].copy()
    idx = np.arange(m)
    tfar = np.empty(m)
    endkind = np.empty(m, np.int64)
    hit = np.empty(m, np.bool_)
    keys = np.empty(m, np.int64)
    order = np.empty(m, np.int64)
    scratch = np.empty(m, np.int64)
    live = m
    for _ in range(MAX_ROUNDS):
        K.segment_limits(pos, dirn, live, lx, ly, z_top, halo, tfar, endkind)
        occluded_batch(occluded4, handle, offset, pos, dirn, tfar, live, hit, keys, order, scratch)
        live = _advance(pos, dirn, live, tfar, endkind, hit, lx, ly, halo, out, idx)
        if live == 0:
            break


def visible(origins, directions, embree, plot, halo: float, z_top: float) -> np.ndarray:
    """Whether each ray (origins (n, 3) inside the plot, m; unit upward directions (n, 3))
    reaches the plane ``z = z_top`` without meeting a triangle; ``embree`` (an
    :class:`~canopyrt.trace.embree.EmbreeScene`, or ``None`` for no triangles) holds the scene
    with its periodic instances, rays travelling ``halo`` (m) past the walls. Returns a bool array (n,)."""
    n = origins.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    if n == 0:
        return out
    if embree is None:
        from .embree_lib import embree_library
        lib = embree_library()
        occluded4, handle, offset = lib.rtcOccluded4, 0, np.zeros(3)
    else:
        _, occluded4, handle, offset, _ = embree.kernel_args()
    visible_kernel(occluded4, handle, offset, np.ascontiguousarray(origins, dtype=np.float64),
                   np.ascontiguousarray(directions, dtype=np.float64), n, float(plot[0]), float(plot[1]),
                   float(halo), float(z_top), out)
    return out
