"""Wrapping triangles into the periodic plot ``[0, Lx] x [0, Ly]``.

A scene is one plot repeated sideways without end (the RAMI convention). A leaf placed near a side
overhangs it; in the infinite repeated canopy the overhanging part lies in the neighbouring copy of
the plot, which is the same as the opposite side of this plot. :func:`wrap_triangles` represents
every triangle so that the plot sees each part of it exactly once:

1. The triangle is cut by the wall planes ``x = i Lx`` and ``y = j Ly`` (planes in 3-D, so a
   vertical triangle, whose footprint is a segment, is cut correctly too) into convex pieces,
   one per plot tile ``[i Lx, (i+1) Lx] x [j Ly, (j+1) Ly]`` it overlaps.
2. Each piece is moved by ``(-i Lx, -j Ly, 0)`` into the plot and fan-triangulated.

Properties of the result (all up to floating-point rounding):

* every corner lies in the closed box ``[0, Lx] x [0, Ly]`` (``x`` and ``y`` are clamped into it
  at the end to remove rounding excursions);
* modulo the plot, the union of a triangle's pieces is the triangle, with no overlap added, so
  the 3-D area is conserved exactly (a leaf larger than the plot gives pieces that cover the plot
  more than once: that is its physical area);
* every piece lies in its parent's plane and has its parent's winding (the right-hand normal
  ``(v1 - v0) x (v2 - v0)`` points the same way), and the parent's index is recorded;
* a triangle that already lies in the closed box is returned unchanged (bitwise), and one that
  lies within a single other tile is only translated.

Conventions at the walls: a triangle that merely touches a wall (a corner or an edge on it) is
not cut and yields no zero-area piece. A triangle lying *in* a wall plane (a vertical triangle
with all corners at ``x = k Lx``) belongs to one tile only, the one on its ``+x`` side (tiles are
half-open, ``[i Lx, (i+1) Lx)``), so it is never duplicated -- except that a triangle already in
the closed box is kept where it is (a vertical triangle at ``x = Lx`` stays at ``x = Lx``). The
same holds for ``y``.

Pieces of zero area, which appear when a triangle crosses the corner region of a tile it does not
really enter, are dropped: a piece is dropped when its 3-D area is below the rounding floor
``64 eps S P`` (``eps`` the float64 machine epsilon, ``S`` the largest coordinate magnitude of the
parent after moving it next to the plot, ``P`` the parent's perimeter), the largest area that
rounding of the cut points can create, or when its normal is not aligned with its parent's (which
only rounding can cause). An optional relative tolerance drops more (see ``tol``). A degenerate
(zero-area) triangle that crosses a wall therefore disappears; one inside the plot is kept as is.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["wrap_triangles", "wrap_mesh"]

_EPS = float(np.finfo(np.float64).eps)
_ROUNDING_FACTOR = 64.0
"""Safety factor of the rounding floor ``64 eps S P`` below which a piece counts as zero area."""
_MAX_TILES = 20_000_000
"""Largest total number of plot tiles the crossing triangles may span (memory and time guard)."""
_MAX_TILE_INDEX = 2.0 ** 50
"""Coordinates farther than this many plot sizes from the origin cannot be wrapped reliably."""
_NV = 16
"""Vertex capacity of the polygon buffers (a triangle cut by a box has at most 7 corners)."""


def _check_plot(lx, ly):
    out = []
    for name, v in (("lx", lx), ("ly", ly)):
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"plot size {name} must be a number in metres, got {v!r}") from None
        if not np.isfinite(f) or f <= 0.0:
            raise ValueError(f"plot size {name} must be a finite length > 0 m, got {v!r}; "
                             "give the plot's side length in metres")
        out.append(f)
    return out[0], out[1]


def _check_triangles(tri):
    t = np.asarray(tri, dtype=np.float64)
    if t.ndim != 3 or t.shape[1:] != (3, 3):
        raise ValueError(f"triangles must be an array of shape (n, 3, 3) (n triangles, 3 corners, "
                         f"x y z in metres), got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        bad = int(np.nonzero(~np.all(np.isfinite(t), axis=(1, 2)))[0][0])
        raise ValueError(f"triangle {bad} has a non-finite coordinate ({t[bad].tolist()}); "
                         "all corner coordinates must be finite numbers in metres")
    return t


@njit(cache=True)
def _split(src, n, axis, c, below, above):
    """Split the convex polygon ``src[:n]`` by the plane ``coord[axis] = c``.

    Writes the part with ``coord <= c`` to ``below`` and the part with ``coord >= c`` to
    ``above`` (vertices on the plane go to both; cut points are computed once and shared, and
    get ``coord = c`` exactly). Returns the two vertex counts.
    """
    nb = 0
    na = 0
    for k in range(n):
        a = src[k]
        b = src[(k + 1) % n]
        da = a[axis] - c
        db = b[axis] - c
        if da <= 0.0 and nb < _NV:
            below[nb, :] = a
            nb += 1
        if da >= 0.0 and na < _NV:
            above[na, :] = a
            na += 1
        if (da < 0.0 and db > 0.0) or (da > 0.0 and db < 0.0):
            t = da / (da - db)
            if nb < _NV and na < _NV:
                for d in range(3):
                    v = a[d] + t * (b[d] - a[d])
                    below[nb, d] = v
                    above[na, d] = v
                below[nb, axis] = c
                above[na, axis] = c
                nb += 1
                na += 1
    return nb, na


@njit(cache=True)
def _emit_fan(poly, n, nx, ny, nz, thr, cx, cy, lx, ly, out, pos, write):
    """Fan-triangulate ``poly[:n]``, keep triangles aligned with normal ``n`` whose doubled area
    exceeds ``thr``, shift them by ``(-cx, -cy)`` and clamp into the plot.

    Returns the new ``pos``."""
    for k in range(1, n - 1):
        ax = poly[k, 0] - poly[0, 0]
        ay = poly[k, 1] - poly[0, 1]
        az = poly[k, 2] - poly[0, 2]
        bx = poly[k + 1, 0] - poly[0, 0]
        by = poly[k + 1, 1] - poly[0, 1]
        bz = poly[k + 1, 2] - poly[0, 2]
        qx = ay * bz - az * by
        qy = az * bx - ax * bz
        qz = ax * by - ay * bx
        if qx * nx + qy * ny + qz * nz <= 0.0:
            continue
        if np.sqrt(qx * qx + qy * qy + qz * qz) <= thr:
            continue
        if write:
            for m in range(3):
                src = 0 if m == 0 else k + m - 1
                x = poly[src, 0] - cx
                y = poly[src, 1] - cy
                out[pos, m, 0] = min(max(x, 0.0), lx)
                out[pos, m, 1] = min(max(y, 0.0), ly)
                out[pos, m, 2] = poly[src, 2]
        pos += 1
    return pos


@njit(cache=True)
def _clip_kernel(tri, ia, ib, ja, jb, lx, ly, rtol, offsets, out, write):
    """Cut each triangle ``tri[t]`` into the tiles ``ia[t]..ib[t]`` x ``ja[t]..jb[t]`` (tile ``i``
    spans ``[i lx, (i+1) lx]``, the planes computed as ``float(i) * lx``), shift the pieces into
    the plot and fan-triangulate them.

    With ``write`` false only counts the pieces per triangle (returned); with ``write`` true also
    writes them to ``out`` starting at ``offsets[t]``.
    """
    nt = tri.shape[0]
    counts = np.zeros(nt, dtype=np.int64)
    rem = np.empty((_NV, 3))
    rem2 = np.empty((_NV, 3))
    strip = np.empty((_NV, 3))
    srem = np.empty((_NV, 3))
    srem2 = np.empty((_NV, 3))
    piece = np.empty((_NV, 3))
    for t in range(nt):
        v = tri[t]
        ux = v[1, 0] - v[0, 0]
        uy = v[1, 1] - v[0, 1]
        uz = v[1, 2] - v[0, 2]
        wx = v[2, 0] - v[0, 0]
        wy = v[2, 1] - v[0, 1]
        wz = v[2, 2] - v[0, 2]
        nx = uy * wz - uz * wy
        ny = uz * wx - ux * wz
        nz = ux * wy - uy * wx
        area2 = np.sqrt(nx * nx + ny * ny + nz * nz)
        perim = 0.0
        scale = 0.0
        for k in range(3):
            a = v[k]
            b = v[(k + 1) % 3]
            perim += np.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2 + (b[2] - a[2]) ** 2)
            for d in range(3):
                scale = max(scale, abs(a[d]))
        scale = max(scale, lx, ly)
        # doubled areas: |cross| = 2 * area
        thr = max(rtol * area2, 2.0 * _ROUNDING_FACTOR * _EPS * scale * perim)
        pos = offsets[t] if write else 0
        start = pos
        nr = 3
        for k in range(3):
            rem[k, :] = v[k]
        for i in range(ia[t], ib[t] + 1):
            if i < ib[t]:
                ns, nr2 = _split(rem, nr, 0, float(i + 1) * lx, strip, rem2)
                rem[:nr2, :] = rem2[:nr2, :]
                nr = nr2
            else:
                ns = nr
                strip[:ns, :] = rem[:ns, :]
            if ns < 3:
                continue
            cx = float(i) * lx
            nsr = ns
            srem[:ns, :] = strip[:ns, :]
            for j in range(ja[t], jb[t] + 1):
                if j < jb[t]:
                    npc, nsr2 = _split(srem, nsr, 1, float(j + 1) * ly, piece, srem2)
                    srem[:nsr2, :] = srem2[:nsr2, :]
                    nsr = nsr2
                else:
                    npc = nsr
                    piece[:npc, :] = srem[:npc, :]
                if npc >= 3:
                    pos = _emit_fan(piece, npc, nx, ny, nz, thr, cx, float(j) * ly, lx, ly,
                                    out, pos, write)
        counts[t] = pos - start
    return counts


def _tile_range(lo, hi, size):
    """Tiles ``i`` (tile ``i`` = ``[float(i) * size, float(i + 1) * size]``) overlapped by the
    interval ``[lo, hi]``: those whose open interior meets it; for ``lo == hi`` the single tile
    of the half-open convention ``float(i) * size <= lo < float(i + 1) * size``."""
    i0 = np.floor(lo / size).astype(np.int64)
    # make i0 the smallest i with float(i + 1) * size > lo (exact, not trusting the division)
    for _ in range(2):
        i0 = np.where((i0 + 1).astype(np.float64) * size <= lo, i0 + 1, i0)
        i0 = np.where(i0.astype(np.float64) * size > lo, i0 - 1, i0)
    i1 = np.ceil(hi / size).astype(np.int64) - 1
    # make i1 the largest i with float(i) * size < hi
    for _ in range(2):
        i1 = np.where((i1 + 1).astype(np.float64) * size < hi, i1 + 1, i1)
        i1 = np.where(i1.astype(np.float64) * size >= hi, i1 - 1, i1)
    i1 = np.where(hi > lo, i1, i0)
    return i0, np.maximum(i1, i0)


def _wrap(t, lx, ly, tol):
    """Core of :func:`wrap_triangles`; also returns the mask of triangles returned unchanged."""
    n = t.shape[0]
    if tol is None:
        rtol = 0.0
    else:
        try:
            rtol = float(tol)
        except (TypeError, ValueError):
            raise ValueError(f"tol must be a number (fraction of the parent area) or None, "
                             f"got {tol!r}") from None
        if not np.isfinite(rtol) or rtol < 0.0 or rtol >= 1.0:
            raise ValueError(f"tol must be a fraction of the parent triangle's area in [0, 1), "
                             f"got {tol!r}; use None to drop only zero-area pieces")
    x = t[:, :, 0]
    y = t[:, :, 1]
    xmin, xmax = x.min(axis=1), x.max(axis=1)
    ymin, ymax = y.min(axis=1), y.max(axis=1)
    inside = (xmin >= 0.0) & (xmax <= lx) & (ymin >= 0.0) & (ymax <= ly)
    out_idx = np.nonzero(~inside)[0]
    if out_idx.size == 0:
        return t.copy(), np.arange(n, dtype=np.int64), inside

    # move each outside triangle next to the plot by whole tiles (exact for exactly representable
    # multiples: Sterbenz), so that cutting works with coordinates of the size of the plot
    s = t[out_idx]
    far = max(np.abs(xmin[out_idx]).max() / lx, np.abs(xmax[out_idx]).max() / lx,
              np.abs(ymin[out_idx]).max() / ly, np.abs(ymax[out_idx]).max() / ly)
    if far > _MAX_TILE_INDEX:
        raise ValueError(f"a triangle lies {far:.3g} plot sizes from the plot; coordinates must be "
                         "in metres and within ~1e15 plot sizes of the origin to be wrapped")
    bi = np.floor(xmin[out_idx] / lx)
    bj = np.floor(ymin[out_idx] / ly)
    s = s.copy()
    s[:, :, 0] -= (bi * lx)[:, None]
    s[:, :, 1] -= (bj * ly)[:, None]
    ia, ib = _tile_range(s[:, :, 0].min(axis=1), s[:, :, 0].max(axis=1), lx)
    ja, jb = _tile_range(s[:, :, 1].min(axis=1), s[:, :, 1].max(axis=1), ly)
    single = (ia == ib) & (ja == jb)

    counts = np.ones(n, dtype=np.int64)
    cross_idx = out_idx[~single]
    if cross_idx.size:
        c = ~single
        sc = np.ascontiguousarray(s[c])
        ntiles = ((ib[c] - ia[c] + 1) * (jb[c] - ja[c] + 1))
        if ntiles.sum() > _MAX_TILES:
            k = int(np.argmax(ntiles))
            raise ValueError(
                f"triangle {int(cross_idx[k])} spans {int(ib[c][k] - ia[c][k] + 1)} x "
                f"{int(jb[c][k] - ja[c][k] + 1)} plot tiles (in all {int(ntiles.sum())} tiles, "
                f"more than {_MAX_TILES}); check that coordinates are in metres and that the plot "
                f"({lx} m x {ly} m) is not far smaller than the leaves")
        args = (sc, ia[c], ib[c], ja[c], jb[c], lx, ly, rtol)
        ccounts = _clip_kernel(*args, np.zeros(len(sc), dtype=np.int64), np.empty((0, 3, 3)),
                               False)
        counts[cross_idx] = ccounts
    offsets = np.zeros(n, dtype=np.int64)
    np.cumsum(counts[:-1], out=offsets[1:])
    m = int(counts.sum())
    pieces = np.empty((m, 3, 3))
    parent = np.repeat(np.arange(n, dtype=np.int64), counts)

    ii = np.nonzero(inside)[0]
    pieces[offsets[ii]] = t[ii]
    if np.any(single):
        sidx = out_idx[single]
        p = s[single].copy()
        p[:, :, 0] -= (ia[single].astype(np.float64) * lx)[:, None]
        p[:, :, 1] -= (ja[single].astype(np.float64) * ly)[:, None]
        np.clip(p[:, :, 0], 0.0, lx, out=p[:, :, 0])
        np.clip(p[:, :, 1], 0.0, ly, out=p[:, :, 1])
        pieces[offsets[sidx]] = p
    if cross_idx.size:
        _clip_kernel(*args, offsets[cross_idx], pieces, True)
    return pieces, parent, inside


def wrap_triangles(tri, lx, ly, *, tol=None):
    """Cut triangles by the walls of the periodic plot and move the pieces into the plot.

    Parameters
    ----------
    tri : array_like, shape (n, 3, 3)
        Corner coordinates (m) of ``n`` triangles, ``tri[k, c] = (x, y, z)`` of corner ``c``;
        any position (corners may lie in other copies of the plot, far from the origin).
    lx, ly : float
        Plot size (m): the plot is ``[0, lx] x [0, ly]``, repeated periodically in ``x`` and ``y``.
    tol : float in [0, 1) or None
        Also drop pieces whose 3-D area is at most ``tol`` times their parent's area. ``None``
        (default) drops only pieces of zero area, i.e. below the rounding floor described in the
        module documentation (``64 eps S P``). Only slivers narrower than about ``64 eps S``
        (``~1.4e-13 m`` per metre of plot size) can fall below it, so the area lost is
        negligible.

    Returns
    -------
    pieces : ndarray, shape (m, 3, 3), float64
        Triangles with ``x`` in ``[0, lx]`` and ``y`` in ``[0, ly]``, ordered by parent. Each lies
        in its parent's plane with its parent's winding; a parent's pieces, seen modulo the plot,
        tile the parent exactly once (area conserved to rounding).
    parent : ndarray, shape (m,), int64
        Index into ``tri`` of each piece's triangle (non-decreasing).

    Triangles already inside the closed box ``[0, lx] x [0, ly]`` are returned unchanged
    (bitwise) and cost only a bounding-box test; those inside one other tile are translated by a
    multiple of ``(lx, ly)``; only those crossing a wall are cut (a compiled kernel).

    Raises ``ValueError`` for a wrong shape, non-finite coordinates, a non-positive plot size, or
    triangles spanning more than 2e7 plot tiles in all.
    """
    lx, ly = _check_plot(lx, ly)
    t = _check_triangles(tri)
    pieces, parent, _ = _wrap(t, lx, ly, tol)
    return pieces, parent


def wrap_mesh(vertices, triangles, lx, ly, *, tol=None):
    """:func:`wrap_triangles` for an indexed mesh.

    Parameters
    ----------
    vertices : array_like, shape (V, 3)
        Vertex coordinates (m).
    triangles : array_like of int, shape (T, 3)
        Corner indices into ``vertices``; the winding ``(v1 - v0) x (v2 - v0)`` is kept.
    lx, ly : float
        Plot size (m), see :func:`wrap_triangles`.
    tol : float or None
        See :func:`wrap_triangles`.

    Returns
    -------
    vertices2 : ndarray, shape (V2, 3), float64
        The vertices used by triangles that lie inside the plot (kept shared, in their original
        order), followed by three new vertices per piece of every other triangle. Vertices not
        used by any triangle are dropped.
    triangles2 : ndarray, shape (T2, 3), int64
        Triangles indexing ``vertices2``, ordered by parent.
    parent : ndarray, shape (T2,), int64
        Index into ``triangles`` of each output triangle.
    """
    lx, ly = _check_plot(lx, ly)
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (V, 3) (x y z in metres), got {v.shape}")
    f = np.asarray(triangles)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"triangles must have shape (T, 3) (vertex indices), got {f.shape}")
    if f.size and f.dtype.kind not in "iu":
        if not np.all(f == np.round(f)):
            raise ValueError("triangle vertex indices must be integers")
    f = f.astype(np.int64)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        bad = int(np.nonzero((f < 0) | (f >= len(v)))[0][0])
        raise ValueError(f"triangle {bad} indexes vertices {f[bad].tolist()}, but there are only "
                         f"{len(v)} vertices (valid indices 0..{len(v) - 1})")
    t = _check_triangles(v[f])
    pieces, parent, inside = _wrap(t, lx, ly, tol)

    keep = np.unique(f[inside])
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep), dtype=np.int64)
    from_inside = inside[parent]
    new = pieces[~from_inside].reshape(-1, 3)
    vertices2 = np.concatenate([v[keep], new], axis=0)
    triangles2 = np.empty((len(parent), 3), dtype=np.int64)
    triangles2[from_inside] = remap[f[parent[from_inside]]]
    triangles2[~from_inside] = (len(keep) + np.arange(3 * int((~from_inside).sum()),
                                                      dtype=np.int64)).reshape(-1, 3)
    return vertices2, triangles2, parent
