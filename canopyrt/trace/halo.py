"""Copies of the triangles near the plot walls, so rays cross walls without stopping.

The Embree scene holds the plot's triangles plus, for each of the eight neighbouring copies of
the plot, those triangles that reach into a band of width ``h`` around it. A ray that starts
inside the plot can then travel to the edge of the extended box ``[-h, Lx + h] x [-h, Ly + h]``
and see exactly the geometry of the periodic canopy; only there does it stop and continue from
the opposite side. A hit on a copy is a hit on the original (``prim_map``).
"""

from __future__ import annotations

import numpy as np

HALO_FRACTION = 0.2
"""Widest halo as a fraction of the shorter plot side: at most (1 + 2 x 0.2)^2 = 1.96 times the
triangles in Embree, and single wraps always bring a point back into the plot."""


def halo_width(plot: tuple[float, float], z_top: float) -> float:
    """Halo width (m): the canopy height (rays at up to 45 deg cross it within one flight),
    capped at :data:`HALO_FRACTION` of the shorter plot side."""
    return float(min(z_top, HALO_FRACTION * min(plot)))


def halo_copies(vertices: np.ndarray, triangles: np.ndarray, plot: tuple[float, float], h: float):
    """``(vertices2, triangles2, prim_map)``: the triangles followed by their shifted copies
    that reach into the band of width ``h`` (m) around the plot; ``prim_map`` gives the original
    triangle of every row of ``triangles2``."""
    lx, ly = plot
    t = np.asarray(triangles)
    n = t.shape[0]
    if n == 0 or h <= 0:
        return vertices, t, np.arange(n, dtype=np.int64)
    c = vertices[t]                       # (n, 3, 3)
    lo = c[:, :, :2].min(axis=1)
    hi = c[:, :, :2].max(axis=1)
    parts_v = []
    maps = [np.arange(n, dtype=np.int64)]
    for i in (-1, 0, 1):
        for j in (-1, 0, 1):
            if i == 0 and j == 0:
                continue
            s = np.array([i * lx, j * ly])
            sel = np.nonzero(np.all(hi + s >= -h, axis=1) & np.all(lo + s <= np.array([lx, ly]) + h, axis=1))[0]
            if sel.size == 0:
                continue
            parts_v.append((c[sel] + np.array([s[0], s[1], 0.0])).reshape(-1, 3))
            maps.append(sel.astype(np.int64))
    m = np.concatenate(maps)
    if not parts_v:
        return vertices, t, m
    extra = np.concatenate(parts_v)
    v2 = np.concatenate([vertices, extra])
    t2 = np.concatenate([t, vertices.shape[0] + np.arange(extra.shape[0], dtype=np.int64).reshape(-1, 3)])
    return v2, t2, m
