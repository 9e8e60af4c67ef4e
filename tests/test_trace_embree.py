"""The Embree boundary (canopyrt.trace.embree) against an independent brute-force reference.

Reference: the Moller-Trumbore ray-triangle test (Moller & Trumbore 1997, "Fast, minimum
storage ray-triangle intersection", J. Graphics Tools 2(1)) evaluated in float64 numpy for every
ray against every triangle, keeping the nearest hit with t >= 0. Embree works in float32, so the
geometry and the ray origins are drawn float32-representable (Embree then sees exactly the same
scene) and rays whose answer float32 rounding could flip are left out: those passing within
1e-5 (barycentric) of a triangle edge, nearly parallel to the plane they hit (|cos| < 1e-3),
or with a second hit within 1e-5 m of the first. Distances then agree to float32 precision.
"""

import re

import numpy as np
import pytest

from canopyrt.trace import embree as emb
from canopyrt.trace.embree import EmbreeScene

EPS32 = float(np.finfo(np.float32).eps)     # 1.19e-7, float32 unit roundoff x 2
EDGE = 1e-5


def f32(a):
    """Round to the nearest float32, returned as float64 (exactly representable in both)."""
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def random_triangles(rng, ntri, box=1.0, size=0.2):
    centre = rng.uniform(0.0, box, (ntri, 1, 3))
    corners = centre + rng.uniform(-size, size, (ntri, 3, 3))
    vertices = f32(corners.reshape(-1, 3))
    triangles = np.arange(3 * ntri, dtype=np.int64).reshape(ntri, 3)
    return vertices, triangles


def random_rays(rng, n, lo=-0.5, hi=1.5):
    origins = f32(rng.uniform(lo, hi, (n, 3)))
    d = rng.normal(size=(n, 3))
    directions = d / np.linalg.norm(d, axis=1, keepdims=True)
    return origins, directions


def brute_force(vertices, triangles, origins, directions, chunk=256):
    """Nearest hit of every ray (float64 Moller-Trumbore over all triangles).

    Returns (prim, t, ambiguous): prim -1 for no hit with t >= 0 (t = inf); ambiguous marks rays
    whose answer float32 arithmetic may legitimately change (see the module docstring).
    """
    v0, v1, v2 = (vertices[triangles[:, k]] for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    normal = np.cross(e1, e2)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    n = origins.shape[0]
    prim = np.full(n, -1, np.int64)
    t_best = np.full(n, np.inf)
    ambiguous = np.zeros(n, bool)
    for a in range(0, n, chunk):
        o = origins[a:a + chunk, None, :]
        d = directions[a:a + chunk, None, :]
        p = np.cross(d, e2)
        det = np.einsum("rtk,tk->rt", p, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = o - v0
            u = np.einsum("rtk,rtk->rt", s, p) * inv
            q = np.cross(s, e1)
            v = np.einsum("rtk,rtk->rt", np.broadcast_to(d, q.shape), q) * inv
            t = np.einsum("rtk,tk->rt", q, e2) * inv
        w = 1.0 - u - v
        margin = np.minimum(np.minimum(u, v), w)            # > 0 inside, < 0 outside
        ok = np.isfinite(t) & (det != 0)
        hit = ok & (margin >= 0.0) & (t >= 0.0)
        near_edge = ok & (np.abs(margin) < EDGE) & (t > -EDGE)
        tt = np.where(hit, t, np.inf)
        order = np.argsort(tt, axis=1)
        rows = np.arange(tt.shape[0])
        first, second = tt[rows, order[:, 0]], tt[rows, order[:, 1]]
        has = np.isfinite(first)
        prim[a:a + chunk] = np.where(has, order[:, 0], -1)
        t_best[a:a + chunk] = first
        cosine = np.abs(np.einsum("rk,rk->r", directions[a:a + chunk], normal[order[:, 0]]))
        with np.errstate(invalid="ignore"):                 # inf - inf for rays without hits
            close_pair = second - first < EDGE
        ambiguous[a:a + chunk] = (near_edge.any(axis=1) | (has & (cosine < 1e-3)) | close_pair
                                  | (has & (first < EDGE)))
    return prim, t_best, ambiguous


def run(scene, origins, directions, tfar, threads=1):
    n = origins.shape[0]
    prim = np.full(n, -7, np.int32)
    t = np.full(n, np.nan)
    scene.intersect(origins, directions, tfar, prim, t, threads=threads)
    return prim, t


@pytest.fixture(scope="module")
def case():
    rng = np.random.default_rng(20240605)
    vertices, triangles = random_triangles(rng, 300)
    origins, directions = random_rays(rng, 4000)
    ref = brute_force(vertices, triangles, origins, directions)
    return vertices, triangles, origins, directions, ref


def t_tolerance(origins, t):
    """float32 precision of a hit distance: a few float32 ulps of the coordinates involved."""
    return 16 * EPS32 * (np.abs(origins).max(axis=1) + np.abs(t) + 1.0)


def test_nearest_hit_matches_brute_force(case):
    vertices, triangles, origins, directions, (prim_ref, t_ref, amb) = case
    scene = EmbreeScene(vertices, triangles)
    assert scene.ntriangles == 300
    prim, t = run(scene, origins, directions, np.full(len(origins), np.inf))
    keep = ~amb
    assert amb.mean() < 0.02                      # the filter removes only a few rays
    hits = keep & (prim_ref >= 0)
    assert hits.sum() > 500 and (keep & (prim_ref < 0)).sum() > 500    # both outcomes tested
    np.testing.assert_array_equal(prim[keep], prim_ref[keep])
    err = np.abs(t[hits] - t_ref[hits])
    assert np.all(err <= t_tolerance(origins[hits], t_ref[hits])), err.max()
    assert np.all(np.isinf(t[keep & (prim_ref < 0)]))     # a miss returns tfar (here inf)


def test_tfar_is_respected(case):
    vertices, triangles, origins, directions, (prim_ref, t_ref, amb) = case
    scene = EmbreeScene(vertices, triangles)
    rng = np.random.default_rng(7)
    sel = ~amb & (prim_ref >= 0)
    o, d, tr, pr = origins[sel], directions[sel], t_ref[sel], prim_ref[sel]
    tfar = tr * rng.uniform(0.0, 2.0, len(tr))
    prim, t = run(scene, o, d, tfar)
    clear = np.abs(tfar - tr) > t_tolerance(o, tr)
    beyond = clear & (tfar < tr)                  # nearest hit lies beyond tfar: a miss
    within = clear & (tfar > tr)
    assert beyond.sum() > 300 and within.sum() > 300
    assert np.all(prim[beyond] == -1)
    np.testing.assert_array_equal(t[beyond], tfar[beyond])     # a miss reports tfar exactly
    np.testing.assert_array_equal(prim[within], pr[within])
    assert np.all(t[prim >= 0] <= tfar[prim >= 0])             # never a hit beyond tfar


def test_tfar_rounded_toward_zero():
    """A hit is never reported beyond the float64 ``tfar``, and a miss reports ``tfar`` itself.

    One horizontal triangle at z = 1, rays going up from z = 0: the exact hit is at t = 1.
    Embree computes the distance in float32, and how it rounds depends on the instruction set it
    selects at run time (seen: 1.0 with AVX-512, 0.99999994 with AVX2), so a ray whose ``tfar``
    lies within float32 rounding of 1 may hit or miss. What holds on every processor: a hit
    lies within a few float32 ulps of 1 and never beyond ``tfar`` (a float64 ``tfar`` just
    below 1 must not become float32 1.0, hence the rounding toward zero); a ``tfar`` clearly
    short of 1 misses and a ``tfar`` clearly beyond it hits."""
    scene = EmbreeScene(np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1.0]]), np.array([[0, 1, 2]]))
    at_one = [1.0, np.nextafter(1.0, 0.0), 1.0 + 1e-12, np.nextafter(np.float32(1), np.float32(0))]
    clear = [0.5, 1.0 - 1e-5, 1.0 + 1e-5, 2.0, np.inf, 1e300]
    tfar = np.array(at_one + clear, dtype=np.float64)
    o = np.tile([0.25, 0.25, 0.0], (len(tfar), 1))
    prim, t = run(scene, o, np.array([0.0, 0.0, 1.0]), tfar)
    assert set(prim.tolist()) <= {0, -1}
    hit = prim == 0
    np.testing.assert_array_equal(t[~hit], tfar[~hit])               # a miss reports tfar exactly
    assert np.all(t[hit] <= tfar[hit])                                # never a hit beyond tfar
    np.testing.assert_allclose(t[hit], 1.0, rtol=0, atol=4 * EPS32)   # within float32 rounding
    k = len(at_one)
    np.testing.assert_array_equal(prim[k:], [-1, -1, 0, 0, 0, 0])    # clear of 1: always decided


def test_origin_near_a_triangle():
    """tnear is 0. An origin exactly on a triangle may or may not report it (at t = 0: Embree's
    non-robust mode does not promise either), which is why the tracer moves every new origin
    off the surface to the side it leaves by; moved off, the ray clears the surface it left and
    hits the one it faces."""
    scene = EmbreeScene(np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1.0], [0, 0, 3], [1, 0, 3], [0, 1, 3.0]]),
                        np.array([[0, 1, 2], [3, 4, 5]]))
    o = np.array([[0.25, 0.25, 1.0]] * 2 + [[0.25, 0.25, 1.0 + 1e-4], [0.25, 0.25, 1.0 - 1e-4], [0.25, 0.25, 0.5]])
    d = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0]])
    tfar = np.array([5.0, 5.0, 5.0, 5.0, 0.0])
    prim, t = run(scene, o, d, tfar)
    assert prim[0] in (0, 1) and prim[1] in (0, -1)               # on the surface: either way
    assert np.all(t[:2][prim[:2] == 0] == 0.0)
    np.testing.assert_array_equal(prim[2:], [1, 0, -1])
    np.testing.assert_allclose(t[2], 2.0 - 1e-4, rtol=1e-6)    # offset up: passes on to z = 3
    np.testing.assert_allclose(t[3], 1e-4, rtol=1e-3)          # offset below, moving up: hits
    assert t[4] == 0.0                                         # tfar = 0, off the surface: miss


def test_thread_count_does_not_change_answers(case, monkeypatch):
    vertices, triangles, origins, directions, _ = case
    scene = EmbreeScene(vertices, triangles)
    monkeypatch.setattr(emb, "MIN_CHUNK", 100)    # so that 4000 rays really split 3 ways
    tfar = np.random.default_rng(3).uniform(0.0, 3.0, len(origins))
    base = run(scene, origins, directions, tfar, threads=1)
    for threads in (2, 3, 7):
        prim, t = run(scene, origins, directions, tfar, threads=threads)
        np.testing.assert_array_equal(prim, base[0])
        np.testing.assert_array_equal(t, base[1])
    assert scene._chunks(4000, 3) == [(0, 1333), (1333, 2666), (2666, 4000)]


def test_occluded_agrees_with_intersect(case, monkeypatch):
    vertices, triangles, origins, directions, _ = case
    scene = EmbreeScene(vertices, triangles)
    monkeypatch.setattr(emb, "MIN_CHUNK", 100)
    tfar = np.random.default_rng(4).uniform(0.0, 3.0, len(origins))
    prim, t = run(scene, origins, directions, tfar)
    for threads in (1, 2):
        blocked = np.zeros(len(origins), bool)
        scene.occluded(origins, directions, tfar, blocked, threads=threads)
        np.testing.assert_array_equal(blocked, prim >= 0)


def test_strided_inputs_and_one_direction(case):
    vertices, triangles, origins, directions, _ = case
    scene = EmbreeScene(vertices, triangles.astype(np.int32))
    tfar = np.full(len(origins), 10.0)
    base = run(scene, origins, directions, tfar)
    big = np.asfortranarray(np.hstack([directions, origins]))        # column views, strided
    prim, t = run(scene, big[:, 3:], big[:, :3], tfar)
    np.testing.assert_array_equal(prim, base[0])
    np.testing.assert_array_equal(t, base[1])
    # one (3,) direction for every ray equals the tiled (n, 3) array
    d = np.array([0.0, 0.5, -np.sqrt(0.75)])
    one = run(scene, origins, d, tfar)
    tiled = run(scene, origins, np.tile(d, (len(origins), 1)), tfar)
    np.testing.assert_array_equal(one[0], tiled[0])
    np.testing.assert_array_equal(one[1], tiled[1])


def test_empty_scene():
    scene = EmbreeScene(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    assert scene.ntriangles == 0 and scene._scene is None      # Embree is never involved
    rng = np.random.default_rng(5)
    o, d = random_rays(rng, 50)
    tfar = rng.uniform(0, 4, 50)
    tfar[:3] = [0.0, np.inf, 1e300]
    prim, t = run(scene, o, d, tfar, threads=2)
    assert np.all(prim == -1)
    np.testing.assert_array_equal(t, tfar)
    blocked = np.ones(50, bool)
    scene.occluded(o, d, tfar, blocked)
    assert not blocked.any()
    # no rays at all
    scene.intersect(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int32), np.zeros(0))


def test_large_coordinates_with_offset(case):
    """A plot near (1e5, 2e5) m: with the offset at its corner the answers equal those of the
    same scene at the origin, bit for bit; without it, float32 spacing (8 mm at 1e5) shows."""
    vertices, triangles, origins, directions, (prim_ref, t_ref, amb) = case
    shift = np.array([1e5, 2e5, 0.0])
    near = run(EmbreeScene(vertices, triangles), origins, directions, np.full(len(origins), np.inf))
    far_scene = EmbreeScene(vertices + shift, triangles, offset=shift)
    far = run(far_scene, origins + shift, directions, np.full(len(origins), np.inf))
    np.testing.assert_array_equal(far[0], near[0])
    np.testing.assert_array_equal(far[1], near[1])
    keep = ~amb
    np.testing.assert_array_equal(far[0][keep], prim_ref[keep])
    # the same scene without an offset: the rounding of coordinates to float32 moves hits
    raw = run(EmbreeScene(vertices + shift, triangles), origins + shift, directions, np.full(len(origins), np.inf))
    both = keep & (raw[0] >= 0) & (raw[0] == prim_ref)
    assert np.abs(raw[1][both] - t_ref[both]).max() > 1e-4


def test_argument_errors(case):
    vertices, triangles, origins, directions, _ = case
    scene = EmbreeScene(vertices, triangles)
    n = 10
    o, d, tf = origins[:n].copy(), directions[:n].copy(), np.ones(n)
    prim, t = np.zeros(n, np.int32), np.zeros(n)
    bad_calls = {
        "origins must have dtype float64": (o.astype(np.float32), d, tf, prim, t),
        "origins must be a (n, 3)": (o[:, 0], d, tf, prim, t),
        "origins must have shape": (o[:, :2].copy(), d, tf, prim, t),
        "directions must have shape": (o, d[:5], tf, prim, t),
        "tfar must have shape": (o, d, tf[:5], prim, t),
        "tfar must have dtype float64": (o, d, tf.astype(np.float32), prim, t),
        "prim_out must have dtype int32": (o, d, tf, prim.astype(np.int64), t),
        "t_out must have shape": (o, d, tf, prim, t[:5]),
        "t_out must have dtype float64": (o, d, tf, prim, t.astype(np.float32)),
    }
    for message, args in bad_calls.items():
        with pytest.raises(ValueError, match=re.escape(message)):
            scene.intersect(*args)
    for value in (-1.0, np.nan):
        tf_bad = tf.copy()
        tf_bad[3] = value
        with pytest.raises(ValueError, match="tfar must be >= 0"):
            scene.intersect(o, d, tf_bad, prim, t)
        assert np.all(prim == 0)                   # nothing written before the error
    with pytest.raises(ValueError, match="threads must be an integer"):
        scene.intersect(o, d, tf, prim, t, threads=0)
    with pytest.raises(ValueError, match="hit_out must have dtype bool"):
        scene.occluded(o, d, tf, np.zeros(n, np.int32))
    read_only = np.zeros(n, np.int32)
    read_only.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        scene.intersect(o, d, tf, read_only, t)
    with pytest.raises(ValueError, match="vertex indices must lie in"):
        EmbreeScene(vertices, triangles + 1)
    with pytest.raises(ValueError, match="triangles must be a"):
        EmbreeScene(vertices, triangles.astype(float))
    with pytest.raises(ValueError, match="vertices must be a"):
        EmbreeScene(vertices[:, :2], triangles)
    with pytest.raises(ValueError, match="finite"):
        EmbreeScene(np.full((3, 3), np.nan), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="offset"):
        EmbreeScene(vertices, triangles, offset=(1.0, 2.0))


def test_no_ray_slips_through_the_shared_edge_of_a_leaf():
    """A square leaf is two triangles sharing a diagonal: rays aimed exactly at points of that
    diagonal must hit one of them (Embree's triangle test is watertight along shared edges,
    also without the robust scene flag, which EmbreeScene leaves off for speed), else light
    would leak through leaf seams."""
    rng = np.random.default_rng(11)
    n = 2000
    # tilted unit squares, corners c0..c3; triangles (c0, c1, c2) and (c0, c2, c3) share c0-c2
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    e1 = np.cross(axis, rng.normal(size=(n, 3)))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    c0 = rng.uniform(0, 50, (n, 3))
    corners = np.stack([c0, c0 + e1, c0 + e1 + e2, c0 + e2], axis=1)
    vertices = corners.reshape(-1, 3)
    base = 4 * np.arange(n)[:, None]
    triangles = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]])
    leaf_of = np.concatenate([np.arange(n), np.arange(n)])
    target = c0 + rng.uniform(0.05, 0.95, (n, 1)) * (e1 + e2)        # on the diagonal c0-c2
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    cosine = np.einsum("rk,rk->r", d, axis)
    d[np.abs(cosine) < 0.05] = axis[np.abs(cosine) < 0.05]            # no grazing rays
    cosine = np.abs(np.einsum("rk,rk->r", d, axis))
    origins = target - 0.3 * d          # 0.3 m before the leaf; leaves are far apart on average
    scene = EmbreeScene(vertices, triangles)
    prim, t = run(scene, origins, d, np.full(n, 0.6))
    hit_own = (prim >= 0) & (leaf_of[np.maximum(prim, 0)] == np.arange(n))
    blocked_first = (prim >= 0) & ~hit_own & (t < 0.3 - 1e-4)          # another leaf in between
    assert np.all(hit_own | blocked_first)
    # float32 coordinates up to 50 m: position error ~ a few ulps (4e-6 m), stretched by 1/|cos|
    tol = 8 * 50 * EPS32 / cosine
    assert hit_own.mean() > 0.95
    assert np.all(np.abs(t[hit_own] - 0.3) <= tol[hit_own])
