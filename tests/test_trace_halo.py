"""The periodic plot through instances: a ray starting in the plot sees, up to the edge of the
extended box, exactly the triangles of the periodic canopy, each hit reported as the original
triangle. Reference: brute force over the full 3 x 3 tiling of the plot (every triangle shifted
by every neighbour offset, explicit copies)."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_trace_embree import brute_force  # noqa: E402

from canopyrt.trace.embree import EmbreeScene  # noqa: E402
from canopyrt.trace.halo import halo_width  # noqa: E402


def random_rays(rng, n, lx, ly, z0, z1, h):
    """``n`` rays from random points of the plot at heights ``z0``-``z1`` in random directions,
    and each ray's distance to the extended box's walls ``[-h, L + h]`` (where the tracer wraps)."""
    o = np.column_stack([rng.random(n) * lx, rng.random(n) * ly, z0 + rng.random(n) * (z1 - z0)])
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        tx = np.where(d[:, 0] > 0, (lx + h - o[:, 0]) / d[:, 0], (-h - o[:, 0]) / d[:, 0])
        ty = np.where(d[:, 1] > 0, (ly + h - o[:, 1]) / d[:, 1], (-h - o[:, 1]) / d[:, 1])
    return o, d, np.minimum(tx, ty)


def test_instances_see_the_periodic_canopy():
    rng = np.random.default_rng(5)
    lx, ly = 2.0, 1.5
    # 600 small triangles inside the plot (as the geometry's wrapping leaves them)
    c = rng.random((600, 1, 3)) * np.array([lx, ly, 1.0]) + 0.3 * (rng.random((600, 3, 3)) - 0.5)
    c[:, :, 0] = np.clip(c[:, :, 0], 0, lx)
    c[:, :, 1] = np.clip(c[:, :, 1], 0, ly)
    verts = c.reshape(-1, 3)
    tris = np.arange(verts.shape[0]).reshape(-1, 3)
    h = halo_width((lx, ly))
    assert h == 1.5
    # the full tiling, for the brute force
    tiles_v = np.concatenate([verts + np.array([i * lx, j * ly, 0.0]) for i in (-1, 0, 1) for j in (-1, 0, 1)])
    tiles_t = np.arange(tiles_v.shape[0]).reshape(-1, 3)
    tiles_src = np.tile(np.arange(600), 9)
    n = 3000
    o, d, tfar = random_rays(rng, n, lx, ly, -0.1, 1.1, h)
    es = EmbreeScene(verts, tris, periodic=(lx, ly))
    prim = np.empty(n, np.int32)
    t = np.empty(n)
    es.intersect(o, d, tfar, prim, t)
    bp, bt, amb = brute_force(tiles_v, tiles_t, o, d)
    bp = np.where(bt <= tfar, bp, -1)
    ok = ~amb & (np.abs(bt - tfar) > 1e-5)
    want = np.where(bp >= 0, tiles_src[np.maximum(bp, 0)], -1)
    assert ok.sum() > 2500
    np.testing.assert_array_equal(prim[ok], want[ok])
    assert (want[ok] >= 0).mean() > 0.2   # plenty of hits
    far = (bp >= 600) & ok                 # hits on the neighbours, beyond the plot walls
    assert far.sum() > 300
    hit = ok & (prim >= 0)
    np.testing.assert_allclose(t[hit], bt[hit], rtol=1e-5, atol=1e-5)
    # and the occlusion query agrees with the nearest hits
    blocked = np.empty(n, bool)
    es.occluded(o, d, tfar, blocked)
    np.testing.assert_array_equal(blocked[ok], want[ok] >= 0)
