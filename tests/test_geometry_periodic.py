"""Wrapping triangles into the periodic plot (canopyrt.geometry.periodic).

References used here, all computed in this file independently of the code under test:

* area: the 3-D area ``|(v1 - v0) x (v2 - v0)| / 2`` of every piece, summed per parent, against
  the parent's own area (conservation); analytic areas of the parts of hand-made triangles on
  each side of a wall or corner (integrals of the triangle's outline, worked out in the tests).
* position: brute-force point-in-triangle tests in 3-D (barycentric coordinates in the
  triangle's plane plus the distance to that plane): random points on each parent, mapped modulo
  the plot, must lie in as many of its pieces as there are points of the parent that map to the
  same place (exactly once for a leaf smaller than the plot); every piece, moved back by some
  multiple of ``(Lx, Ly)``, must lie on its parent (corners checked, the rest by convexity).
* orientation: the piece's right-hand normal against the parent's.
* crossing fraction: a triangle whose bounding box is ``w x h``, placed uniformly on the torus,
  crosses a wall with probability ``1 - (1 - w/Lx)(1 - h/Ly)`` (the projection of a triangle on
  an axis is its bounding-box interval); the observed count is binomial around the sum of these.

Tolerances: rounding-level ones scale as ``64 eps`` times the coordinate magnitude (the
coordinates carry that much error, more for leaves 1e5 m from the origin); the Monte Carlo one
is 5 binomial standard errors.
"""

import numpy as np
import pytest

from canopyrt.geometry.periodic import wrap_mesh, wrap_triangles

LX, LY = 2.0, 3.0
EPS = np.finfo(np.float64).eps


# ----------------------------------------------------------------------------- reference helpers

def area3d(t):
    """3-D area (m^2) of triangles t (..., 3, 3)."""
    return 0.5 * np.linalg.norm(np.cross(t[..., 1, :] - t[..., 0, :], t[..., 2, :] - t[..., 0, :]),
                                axis=-1)


def normal(t):
    return np.cross(t[..., 1, :] - t[..., 0, :], t[..., 2, :] - t[..., 0, :])


def bary(p, t):
    """Barycentric coordinates (..., 3) of points p (..., 3) projected on the plane of triangles
    t (..., 3, 3), and the distance (m) of p to that plane. Works for vertical triangles."""
    a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
    e0, e1, d = b - a, c - a, p - a
    d00 = np.sum(e0 * e0, -1)
    d01 = np.sum(e0 * e1, -1)
    d11 = np.sum(e1 * e1, -1)
    d20 = np.sum(d * e0, -1)
    d21 = np.sum(d * e1, -1)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    n = np.cross(e0, e1)
    dist = np.abs(np.sum(d * n, -1)) / np.linalg.norm(n, axis=-1)
    return np.stack([1.0 - v - w, v, w], -1), dist


def disk_triangles(rng, n, lo, hi, rmin, rmax, frac_vertical=0.1):
    """Triangles inscribed in randomly tilted disks: centres uniform in the box [lo, hi], radius
    uniform in [rmin, rmax], normal zenith uniform in [0, pi/2] (exactly vertical for a fraction
    of them), counter-clockwise around the normal."""
    c = rng.uniform(lo, hi, (n, 3))
    r = rng.uniform(rmin, rmax, n)
    th = rng.uniform(0.0, np.pi / 2, n)
    th[rng.random(n) < frac_vertical] = np.pi / 2
    ph = rng.uniform(0.0, 2 * np.pi, n)
    nrm = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    # orthonormal basis (u, v) of the disk plane with u x v = n
    u = np.cross(nrm, np.array([0.0, 0.0, 1.0]))
    small = np.linalg.norm(u, axis=1) < 1e-8
    u[small] = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u, axis=1)[:, None]
    v = np.cross(nrm, u)
    a0 = rng.uniform(0.0, 2 * np.pi, n)
    ang = a0[:, None] + np.array([0.0, 2.1, 4.2])[None, :] + rng.uniform(-0.3, 0.3, (n, 3))
    tri = (c[:, None, :] + r[:, None, None] * (np.cos(ang)[..., None] * u[:, None, :]
                                               + np.sin(ang)[..., None] * v[:, None, :]))
    return tri, nrm


def rounding_tol(t):
    """Rounding-level length (m) for coordinates of the magnitude of triangles t and the plot."""
    return 64 * EPS * max(np.abs(t).max(), LX, LY)


def pieces_of(parent, n):
    cnt = np.bincount(parent, minlength=n)
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    return start, cnt


def candidate_shifts(t, k):
    """Integer tile shifts (i, j) around triangle t's bounding box, k tiles of slack."""
    i0 = int(np.floor(t[:, 0].min() / LX)) - k
    i1 = int(np.floor(t[:, 0].max() / LX)) + k
    j0 = int(np.floor(t[:, 1].min() / LY)) - k
    j1 = int(np.floor(t[:, 1].max() / LY)) + k
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    return np.stack([ii.ravel() * LX, jj.ravel() * LY, np.zeros(ii.size)], -1)


# ----------------------------------------------------------------------------- scenes

SPECIAL = {
    # larger than the plot (about 3 x 3 tiles), tilted
    "large": [[-1.3, -0.7, 1.0], [4.1, 0.2, 2.0], [0.4, 5.5, 0.5]],
    # larger than the plot and horizontal: overlaps itself modulo the plot
    "large_flat": [[-1.1, -0.9, 2.5], [3.7, 0.3, 2.5], [0.2, 4.4, 2.5]],
    # far from the origin (x ~ 1e5 m, y ~ -1.2e5 m), crossing x and y walls
    "far1": (np.array([[-0.2, 0.1, 1.0], [0.3, -0.2, 1.5], [0.1, 0.4, 1.2]])
             + [50_000 * LX, -40_000 * LY, 0.0]),
    "far2": (np.array([[1.8, 2.7, 1.0], [2.3, 2.9, 1.5], [1.9, 3.4, 0.2]])
             + [-50_000 * LX, 33_333 * LY, 0.0]),
    # touching walls exactly from outside: translated, no zero-area piece
    "touch_out_x0": [[-0.3, 1.0, 1.0], [0.0, 1.2, 1.0], [-0.1, 1.5, 1.2]],
    "touch_out_xl": [[LX, 0.5, 1.0], [LX + 0.3, 0.6, 1.0], [LX, 0.9, 1.3]],
    "touch_out_yl": [[0.5, LY, 1.0], [0.9, LY + 0.2, 1.0], [0.7, LY, 1.4]],
    # touching walls exactly from inside: unchanged
    "touch_in_x0": [[0.0, 1.0, 1.0], [0.3, 1.2, 1.0], [0.0, 1.5, 1.2]],
    "touch_in_all": [[1.5, 0.0, 1.0], [LX, 0.5, 1.0], [1.7, LY, 1.2]],
    # an edge through the tile corner (0, 0): nothing of it in the quadrant x < 0, y < 0
    "through_corner": [[-0.5, 0.5, 1.0], [0.5, -0.5, 1.2], [1.0, 1.0, 1.4]],
    # the corner (0, 0) inside, corners in three neighbouring tiles: parts in four tiles
    "corner": [[-0.25, -0.25, 1.0], [0.75, -0.25, 1.3], [-0.25, 0.75, 1.2]],
    # vertical, crossing x = Lx and y = Ly
    "vertical_corner": [[1.8, 2.8, 0.2], [2.3, 3.3, 0.2], [2.0, 3.0, 1.0]],
}
N_RANDOM = 2000
IDX = {name: N_RANDOM + k for k, name in enumerate(SPECIAL)}


def random_canopy():
    """N_RANDOM disk-like leaves over the 2 x 3 plot (some crossing edges and corners, 10 %
    vertical), then the SPECIAL cases."""
    rng = np.random.default_rng(20240611)
    tri, _ = disk_triangles(rng, N_RANDOM, [-0.2, -0.2, 0.3], [LX + 0.2, LY + 0.2, 3.0], 0.05, 0.3)
    special = np.array([np.asarray(v, dtype=np.float64) for v in SPECIAL.values()])
    return np.concatenate([tri, special])


def quadrants(pieces):
    """Tiles around the plot corner (0, 0) that pieces moved in from, by their centroids:
    (x came from < 0, y came from < 0)."""
    return {(bool(cx > LX / 2), bool(cy > LY / 2))
            for cx, cy in zip(pieces[..., 0].mean(1), pieces[..., 1].mean(1))}


@pytest.fixture(scope="module")
def canopy():
    tri = random_canopy()
    pieces, parent = wrap_triangles(tri, LX, LY)
    return tri, pieces, parent


# ----------------------------------------------------------------------------- tests

def test_output_types_and_order(canopy):
    tri, pieces, parent = canopy
    assert pieces.dtype == np.float64 and pieces.shape[1:] == (3, 3)
    assert parent.dtype == np.int64 and parent.shape == (len(pieces),)
    assert np.all(np.diff(parent) >= 0)
    assert set(np.unique(parent)) == set(range(len(tri)))  # no leaf lost
    # a fair share crosses walls (perimeter band of the plot), else the test is not testing
    cnt = np.bincount(parent, minlength=len(tri))
    assert (cnt > 1).sum() > 200
    assert cnt[IDX["large"]] > 9 and cnt[IDX["large_flat"]] > 9  # cut into many pieces
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    k = IDX["corner"]
    assert len(quadrants(pieces[start[k]:start[k] + cnt[k]])) == 4


def test_area_conserved_per_parent(canopy):
    """Reference: the parent's 3-D area; a duplicated or lost part would change the sum."""
    tri, pieces, parent = canopy
    a = np.bincount(parent, weights=area3d(pieces), minlength=len(tri))
    np.testing.assert_allclose(a, area3d(tri), rtol=1e-12, atol=0)
    assert abs(a.sum() / area3d(tri).sum() - 1) < 1e-13


def test_pieces_inside_plot(canopy):
    _, pieces, _ = canopy
    x, y = pieces[..., 0], pieces[..., 1]
    assert x.min() >= 0.0 and x.max() <= LX
    assert y.min() >= 0.0 and y.max() <= LY


def test_no_zero_area_pieces(canopy):
    """Pieces from touching walls or passing through a tile corner must not appear as slivers:
    the smallest piece is far above rounding level for this scene (no corner is within 1e-9 m of
    a wall except the exact touches, which make no piece)."""
    tri, pieces, parent = canopy
    rel = area3d(pieces) / area3d(tri)[parent]
    assert rel.min() > 1e-9
    start, cnt = pieces_of(parent, len(tri))
    for name in ("touch_out_x0", "touch_out_xl", "touch_out_yl", "touch_in_x0", "touch_in_all"):
        k = IDX[name]  # touching a wall: a single, whole piece
        assert cnt[k] == 1
        np.testing.assert_allclose(area3d(pieces[start[k]]), area3d(tri[k]), rtol=1e-14)
    k = IDX["through_corner"]  # three quadrants, not four
    assert quadrants(pieces[start[k]:start[k] + cnt[k]]) == {(False, False), (True, False),
                                                             (False, True)}


def test_inside_triangles_bitwise_unchanged(canopy):
    tri, pieces, parent = canopy
    inside = ((tri[..., 0] >= 0) & (tri[..., 0] <= LX) & (tri[..., 1] >= 0)
              & (tri[..., 1] <= LY)).all(axis=1)
    start, cnt = pieces_of(parent, len(tri))
    idx = np.nonzero(inside)[0]
    assert len(idx) > 1000 and IDX["touch_in_x0"] in idx and IDX["touch_in_all"] in idx
    assert np.all(cnt[idx] == 1)
    assert pieces[start[idx]].tobytes() == tri[idx].tobytes()


def test_pieces_map_back_onto_parent_coplanar_same_winding(canopy):
    """Every piece, shifted by some (i Lx, j Ly), has its three corners on the parent triangle
    (in its plane, barycentric coordinates >= 0 to rounding), hence all of it by convexity; its
    normal points the parent's way."""
    tri, pieces, parent = canopy
    npar = normal(tri)[parent]
    npc = normal(pieces)
    cosang = np.sum(npar * npc, -1) / (np.linalg.norm(npar, axis=-1) * np.linalg.norm(npc, axis=-1))
    assert cosang.min() > 1 - 1e-9
    ok = np.zeros(len(pieces), dtype=bool)
    for p in np.unique(parent):
        rows = np.nonzero(parent == p)[0]
        t = tri[p]
        tol = rounding_tol(t)
        sh = candidate_shifts(t, 1)  # (S, 3)
        corners = pieces[rows][:, None, :, :] + sh[None, :, None, :]  # (r, S, 3, 3)
        b, d = bary(corners, t[None, None, None])
        good = ((b >= -1e-9).all(-1) & (d <= tol)).all(-1)  # (r, S)
        ok[rows] = good.any(-1)
    assert ok.all(), np.nonzero(~ok)[0][:10]


def _coverage_counts(tri, pieces, parent, n_per, rng, k_shift):
    """For random points p on each parent (barycentric, away from its edges), q = p modulo the
    plot: the number of the parent's pieces containing q, and the number of points of the parent
    that map to q (the reference). Samples whose q is ambiguous (near a wall or near a parent
    edge for some shift) are dropped."""
    start, cnt = pieces_of(parent, len(tri))
    got, ref = [], []
    for p in range(len(tri)):
        t = tri[p]
        u = rng.random((n_per, 2))
        flip = u.sum(1) > 1
        u[flip] = 1 - u[flip]
        bc = np.column_stack([1 - u.sum(1), u])
        keep = bc.min(1) > 1e-3
        pts = bc[keep] @ t
        q = pts.copy()
        q[:, 0] = np.mod(q[:, 0], LX)
        q[:, 1] = np.mod(q[:, 1], LY)
        away = ((q[:, 0] > 1e-6) & (q[:, 0] < LX - 1e-6) & (q[:, 1] > 1e-6)
                & (q[:, 1] < LY - 1e-6))
        q = q[away]
        tol = 1e-9 * max(1.0, np.abs(t).max())
        sh = candidate_shifts(t, k_shift)
        b, d = bary(q[:, None, :] + sh[None, :, :], t[None, None])
        bmin = b.min(-1)
        onplane = d <= tol
        ambiguous = (onplane & (np.abs(bmin) < 1e-6)).any(1)
        mult = (onplane & (bmin >= 1e-6)).sum(1)
        q, mult = q[~ambiguous], mult[~ambiguous]
        pc = pieces[start[p]:start[p] + cnt[p]]
        b2, d2 = bary(q[:, None, :], pc[None])
        inside = (b2.min(-1) >= -1e-10) & (d2 <= tol)
        got.append(inside.sum(1))
        ref.append(mult)
    return np.concatenate(got), np.concatenate(ref)


def test_exactly_once_coverage(canopy):
    """Brute force: each point of a leaf, seen modulo the plot, is in exactly as many pieces as
    the leaf has points there (once for leaves smaller than the plot: no gap, no overlap)."""
    tri, pieces, parent = canopy
    rng = np.random.default_rng(7)
    n = N_RANDOM
    got, ref = _coverage_counts(tri[:n], pieces[parent < n], parent[parent < n], 12, rng, 1)
    assert len(got) > 15000
    assert np.all(ref == 1)
    np.testing.assert_array_equal(got, ref)
    # special cases, with more samples and a wider shift search for the large leaf
    sel = parent >= n
    got, ref = _coverage_counts(tri[n:], pieces[sel], parent[sel] - n, 3000, rng, 4)
    # the large horizontal leaf (area ~2 plots) overlaps itself modulo the plot: points of
    # multiplicity up to 4 (a tilted one does not: its copies lie at other heights)
    assert len(got) > 20000 and ref.max() >= 3
    np.testing.assert_array_equal(got, ref)


def test_leaf_covering_plot_twice():
    """A rectangle 2 Lx x Ly (two triangles), placed anywhere, covers every point of the plot
    exactly twice modulo the plot; brute-force counts on a grid of points."""
    x0, y0, z = 0.37, -1.21, 1.5
    a, b, c, d = ([x0, y0, z], [x0 + 2 * LX, y0, z], [x0 + 2 * LX, y0 + LY, z],
                  [x0, y0 + LY, z])
    tri = np.array([[a, b, c], [a, c, d]])
    pieces, parent = wrap_triangles(tri, LX, LY)
    np.testing.assert_allclose(area3d(pieces).sum(), 2 * LX * LY, rtol=1e-13)
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(0, LX, 4000), rng.uniform(0, LY, 4000), np.full(4000, z)])
    # drop points within 1e-9 m of the rectangle's edges or of its diagonal a-c modulo the plot
    # (there a point may be counted in two pieces or in none, by rounding)
    xm = np.mod(q[:, 0] - x0, LX)
    ym = np.mod(q[:, 1] - y0, LY)
    keep = (np.minimum(xm, LX - xm) > 1e-9) & (np.minimum(ym, LY - ym) > 1e-9)
    dvec = np.array([2 * LX, LY]) / np.hypot(2 * LX, LY)
    for i in range(-1, 3):
        for j in range(-1, 2):
            rx, ry = q[:, 0] + i * LX - x0, q[:, 1] + j * LY - y0
            keep &= np.abs(rx * dvec[1] - ry * dvec[0]) > 1e-9
    q = q[keep]
    assert len(q) > 3900
    bc, dist = bary(q[:, None, :], pieces[None])
    count = ((bc.min(-1) >= 0) & (dist < 1e-12)).sum(1)
    np.testing.assert_array_equal(count, 2)


def test_vertical_leaf_split_by_wall_analytic():
    """A vertical triangle (plane y = 1.3, zero footprint area) crossing x = Lx: the part with
    x > Lx has area integral_{2}^{2.5} (x - 1.5) dx = 0.375 m^2, the rest 0.125 m^2."""
    tri = np.array([[[1.5, 1.3, 0.0], [2.5, 1.3, 0.0], [2.5, 1.3, 1.0]]])
    pieces, parent = wrap_triangles(tri, LX, LY)
    a = area3d(pieces)
    cx = pieces[..., 0].mean(1)
    np.testing.assert_allclose(a[cx < 1.0].sum(), 0.375, rtol=1e-14)
    np.testing.assert_allclose(a[cx > 1.0].sum(), 0.125, rtol=1e-14)
    assert np.all(pieces[..., 1] == 1.3)
    assert np.all(parent == 0)


def test_corner_four_pieces_analytic():
    """Right triangle (-a,-a), (3a,-a), (-a,3a), a = 0.25, on the tilted plane
    z = 1 + 0.3 x + 0.2 y; its hypotenuse is x + y = 0.5. Footprint areas of the parts:
    x<0,y<0: 0.0625; x>0,y<0 and x<0,y>0: integral_{-a}^{0} (0.5 - y) dy = 0.15625;
    x>0,y>0: 0.125. The 3-D area is the footprint area times sqrt(1 + 0.3^2 + 0.2^2)."""
    xy = np.array([[-0.25, -0.25], [0.75, -0.25], [-0.25, 0.75]])
    z = 1 + 0.3 * xy[:, 0] + 0.2 * xy[:, 1]
    tri = np.column_stack([xy, z])[None]
    pieces, _ = wrap_triangles(tri, LX, LY)
    f = np.sqrt(1 + 0.3 ** 2 + 0.2 ** 2)
    a = area3d(pieces) / f
    cx, cy = pieces[..., 0].mean(1), pieces[..., 1].mean(1)
    hi_x, hi_y = cx > LX / 2, cy > LY / 2
    np.testing.assert_allclose(a[hi_x & hi_y].sum(), 0.0625, rtol=1e-13)
    np.testing.assert_allclose(a[~hi_x & hi_y].sum(), 0.15625, rtol=1e-13)
    np.testing.assert_allclose(a[hi_x & ~hi_y].sum(), 0.15625, rtol=1e-13)
    np.testing.assert_allclose(a[~hi_x & ~hi_y].sum(), 0.125, rtol=1e-13)
    # the pieces moved into the plot keep their height: z = 1 + 0.3 x' + 0.2 y' with
    # x' = x + Lx for the parts from x < 0 and y' = y + Ly for those from y < 0
    xo = pieces[..., 0] - np.where(hi_x, LX, 0.0)[:, None]
    yo = pieces[..., 1] - np.where(hi_y, LY, 0.0)[:, None]
    np.testing.assert_allclose(pieces[..., 2], 1 + 0.3 * xo + 0.2 * yo, rtol=0, atol=1e-15)


def test_far_from_origin_matches_near():
    """The same leaves shifted by (k Lx, m Ly) with |k Lx| ~ 1e5 m wrap to the same pieces (to the
    coordinate resolution there, ~1.5e-11 m)."""
    rng = np.random.default_rng(11)
    near, _ = disk_triangles(rng, 300, [-0.3, -0.3, 0.5], [LX + 0.3, LY + 0.3, 2.0], 0.1, 0.4)
    p0, par0 = wrap_triangles(near, LX, LY)
    for k, m in ((50_000, 30_000), (-60_000, -25_000), (37_123, -1)):
        far = near + np.array([k * LX, m * LY, 0.0])
        p1, par1 = wrap_triangles(far, LX, LY)
        np.testing.assert_array_equal(par1, par0)
        err = rounding_tol(far) * 2
        np.testing.assert_allclose(p1, p0, rtol=0, atol=err)


def test_leaves_in_wall_plane_not_duplicated():
    """Vertical triangles lying in a wall plane belong to one tile only (half-open tiles)."""
    tri = np.array([
        [[LX, 2.5, 0.0], [LX, 3.5, 0.0], [LX, 3.0, 1.0]],     # in x = Lx, crossing y = Ly
        [[0.0, -0.4, 0.0], [0.0, 0.6, 0.0], [0.0, 0.1, 1.0]],  # in x = 0, crossing y = 0
        [[-LX, 1.0, 0.0], [-LX, 1.5, 0.0], [-LX, 1.2, 1.0]],  # in x = -Lx, within y
        [[LX, 1.0, 0.0], [LX, 1.5, 0.0], [LX, 1.2, 1.0]],     # in x = Lx, inside: unchanged
    ])
    pieces, parent = wrap_triangles(tri, LX, LY)
    a = np.bincount(parent, weights=area3d(pieces), minlength=len(tri))
    np.testing.assert_allclose(a, area3d(tri), rtol=1e-14)
    # tiles: 2, 2, 1, 1 (the second's part y > 0 is a quadrilateral, two triangles)
    assert np.bincount(parent).tolist() == [2, 3, 1, 1]
    assert np.all(pieces[parent < 3][..., 0] == 0.0)  # tile on the +x side of the wall
    assert pieces[parent == 3].tobytes() == tri[3:].tobytes()


def test_mesh_matches_triangles():
    """wrap_mesh returns the same triangles as wrap_triangles on vertices[triangles], keeps the
    shared vertices of inside triangles and references only vertices inside the plot."""
    rng = np.random.default_rng(5)
    # a height-field sheet of 8 x 10 quads over [-0.3, 2.3] x [-0.4, 3.4]
    gx, gy = np.meshgrid(np.linspace(-0.3, LX + 0.3, 9), np.linspace(-0.4, LY + 0.4, 11),
                         indexing="ij")
    v = np.column_stack([gx.ravel(), gy.ravel(), 1 + 0.1 * rng.random(gx.size)])
    idx = np.arange(gx.size).reshape(gx.shape)
    q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    f = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    v = np.concatenate([v, [[9.0, 9.0, 9.0]]])  # an unused vertex, outside: dropped
    v2, f2, par = wrap_mesh(v, f, LX, LY)
    p, par_t = wrap_triangles(v[f], LX, LY)
    np.testing.assert_array_equal(par, par_t)
    assert v2[f2].tobytes() == p.tobytes()
    assert f2.dtype == np.int64 and par.dtype == np.int64
    assert np.all(np.unique(f2) == np.arange(len(v2)))  # every vertex used
    assert v2[:, 0].min() >= 0 and v2[:, 0].max() <= LX
    assert v2[:, 1].min() >= 0 and v2[:, 1].max() <= LY
    inside = ((v[f][..., 0] >= 0) & (v[f][..., 0] <= LX) & (v[f][..., 1] >= 0)
              & (v[f][..., 1] <= LY)).all(1)
    # inside triangles keep sharing vertices: as many vertices as distinct original ones
    n_inside_vertices = len(np.unique(f[inside]))
    assert n_inside_vertices > 0
    assert len(v2) == n_inside_vertices + 3 * int((~inside[par]).sum())


def test_crossing_fraction_matches_torus_probability():
    """Leaves with random size/orientation, lower-left bounding-box corner uniform on the torus:
    leaf k crosses a wall with probability p_k = 1 - (1 - w_k/Lx)(1 - h_k/Ly) (w_k, h_k: its
    bounding box), and a crossing leaf gives >= 2 pieces, a non-crossing one 1. The number of
    leaves cut is binomial-like with mean sum p_k and variance sum p_k (1 - p_k)."""
    rng = np.random.default_rng(99)
    n = 20000
    shape, _ = disk_triangles(rng, n, [0, 0, 1], [0, 0, 1], 0.05, 0.4, frac_vertical=0.2)
    lo = shape.min(axis=1)
    w = shape[:, :, 0].max(1) - lo[:, 0]
    h = shape[:, :, 1].max(1) - lo[:, 1]
    corner = np.column_stack([rng.uniform(0, LX, n), rng.uniform(0, LY, n), np.zeros(n)])
    tri = shape - lo[:, None, :] + corner[:, None, :]
    _, parent = wrap_triangles(tri, LX, LY)
    cut = int((np.bincount(parent, minlength=n) > 1).sum())
    p = 1 - (1 - w / LX) * (1 - h / LY)
    mean, sd = p.sum(), np.sqrt((p * (1 - p)).sum())
    assert abs(cut - mean) < 5 * sd, (cut, mean, sd)


def test_tol_drops_small_pieces():
    """With tol = 0.2 the 10 % part of a triangle cut 10/90 by x = 0 is dropped. Triangle
    (-a, 0), (b, 0), (-a, 1) ... here: vertices (-0.1, 1, 0), (0.9, 1, 0), (-0.1, 2, 0); the part
    x < 0 is a strip of width 0.1: area 0.1 * (1 + 0.9) / 2 = 0.095 of 0.5, i.e. 19 %."""
    tri = np.array([[[-0.1, 1.0, 0.0], [0.9, 1.0, 0.0], [-0.1, 2.0, 0.0]]])
    pieces, _ = wrap_triangles(tri, LX, LY)
    np.testing.assert_allclose(area3d(pieces).sum(), 0.5, rtol=1e-14)
    pieces, _ = wrap_triangles(tri, LX, LY, tol=0.2)
    np.testing.assert_allclose(area3d(pieces).sum(), 0.5 - 0.095, rtol=1e-13)
    assert np.all(pieces[..., 0] <= 0.9)


def test_empty_and_float32_input():
    p, par = wrap_triangles(np.empty((0, 3, 3)), LX, LY)
    assert p.shape == (0, 3, 3) and par.shape == (0,) and par.dtype == np.int64
    t32 = np.array([[[0.1, 0.2, 0.3], [0.5, 0.2, 0.3], [0.1, 0.9, 0.3]]], dtype=np.float32)
    p, _ = wrap_triangles(t32, LX, LY)
    assert p.dtype == np.float64 and p.tobytes() == t32.astype(np.float64).tobytes()


@pytest.mark.parametrize("kwargs, match", [
    (dict(tri=np.zeros((2, 3)), lx=LX, ly=LY), "shape"),
    (dict(tri=np.full((1, 3, 3), np.nan), lx=LX, ly=LY), "non-finite"),
    (dict(tri=np.zeros((1, 3, 3)), lx=0.0, ly=LY), "lx"),
    (dict(tri=np.zeros((1, 3, 3)), lx=LX, ly=-1.0), "ly"),
    (dict(tri=np.zeros((1, 3, 3)), lx=LX, ly=LY, tol=1.5), "tol"),
    (dict(tri=np.array([[[-1e3, 0.0, 0.0], [1e3, 0.0, 0.0], [0.0, 1e3, 0.0]]]), lx=0.01, ly=0.01),
     "tiles"),
])
def test_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        wrap_triangles(kwargs.pop("tri"), kwargs.pop("lx"), kwargs.pop("ly"), **kwargs)


def test_mesh_errors():
    v = np.zeros((3, 3))
    with pytest.raises(ValueError, match="only 3 vertices"):
        wrap_mesh(v, np.array([[0, 1, 3]]), LX, LY)
    with pytest.raises(ValueError, match=r"\(V, 3\)"):
        wrap_mesh(np.zeros((3, 2)), np.array([[0, 1, 2]]), LX, LY)


def test_thin_overhang_kept():
    """A corner 1e-6 m beyond the wall x = 0: the overhang is a similar triangle with area
    (d / (0.5 + d))^2 of the whole (apex at x = -d, opposite edge at x = 0.5), ~2e-13 m^2, far
    above rounding level: it must be kept, not dropped as zero area."""
    d = 1e-6
    tri = np.array([[[-d, 1.0, 0.5], [0.5, 0.9, 0.5], [0.5, 1.1, 0.5]]])
    pieces, _ = wrap_triangles(tri, LX, LY)
    a = area3d(pieces)
    over = pieces[..., 0].mean(1) > LX / 2
    expect = area3d(tri)[0] * (d / (0.5 + d)) ** 2
    np.testing.assert_allclose(a[over].sum(), expect, rtol=1e-6)
    np.testing.assert_allclose(a.sum(), area3d(tri)[0], rtol=1e-13)


def test_plot_sizes_not_representable():
    """Plot 0.1 m x 0.7 m (not exact binary fractions, so tile walls float(i) * 0.1 carry
    rounding) with leaves spanning several tiles and lying far out: pieces still in the closed
    box, area conserved, every piece on its parent."""
    lx, ly = 0.1, 0.7
    rng = np.random.default_rng(21)
    tri, _ = disk_triangles(rng, 400, [-3.0, -3.0, 0.5], [3.0, 3.0, 2.0], 0.02, 0.3)
    tri[:100] += np.array([12_345 * lx, -678 * ly, 0.0])
    # corners exactly on the (rounded) walls float(i) * lx
    tri[100:200, 0, 0] = np.round(tri[100:200, 0, 0] / lx) * lx
    pieces, parent = wrap_triangles(tri, lx, ly)
    assert pieces[..., 0].min() >= 0 and pieces[..., 0].max() <= lx
    assert pieces[..., 1].min() >= 0 and pieces[..., 1].max() <= ly
    a = np.bincount(parent, weights=area3d(pieces), minlength=len(tri))
    np.testing.assert_allclose(a, area3d(tri), rtol=1e-12)
    # map back: the piece centroid, shifted by a whole number of tiles, lies on the parent
    c = pieces.mean(1)
    t = tri[parent]
    i = np.round((t[:, :, 0].mean(1) - c[:, 0]) / lx)
    j = np.round((t[:, :, 1].mean(1) - c[:, 1]) / ly)
    # the nearest-shift guess is off by up to 3 tiles in x for leaves 6 tiles wide: try them
    ok = np.zeros(len(c), dtype=bool)
    for di in range(-3, 4):
        for dj in range(-1, 2):
            p = c + np.column_stack([(i + di) * lx, (j + dj) * ly, np.zeros(len(c))])
            b, dist = bary(p, t)
            ok |= (b.min(-1) >= -1e-9) & (dist <= 1e-9)
    assert ok.all()


def test_tile_from_wall_positions_not_rounded_quotient():
    """With lx = 0.1, the float 1.7 lies below the wall 17 lx (1.7 < 17 * 0.1 = 1.7000000000000002
    in float, and also in exact arithmetic with lx = float(0.1)), although 1.7 / 0.1 rounds to
    17.0. A vertical leaf in the plane x = 1.7 belongs to tile 16, so it must land at the +x side
    of the plot (x = lx to rounding), not at x = 0."""
    lx, ly = 0.1, 0.7
    x = 1.7
    assert np.floor(x / lx) == 17 and x < 17 * lx  # the premise
    tri = np.array([
        [[x, 0.2, 0.0], [x, 0.5, 0.0], [x, 0.3, 0.4]],   # within one tile in y
        [[x, 0.6, 0.0], [x, 0.9, 0.0], [x, 0.7, 0.4]],   # crossing y = ly
    ])
    pieces, parent = wrap_triangles(tri, lx, ly)
    assert np.bincount(parent).tolist() == [1, 2]
    np.testing.assert_allclose(pieces[..., 0], lx, rtol=0, atol=4 * EPS)
    a = np.bincount(parent, weights=area3d(pieces))
    np.testing.assert_allclose(a, area3d(tri), rtol=1e-14)
