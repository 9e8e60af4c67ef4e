"""The coherent ray order (canopyrt.trace.ray_order) and the Embree boundary's use of it.

References: numpy's stable ``argsort`` of the keys (the radix sort must give the same
permutation); the Morton code built bit by bit in plain Python (the interleaving of
Morton 1966: bit ``b`` of x, y, z goes to bits ``3b``, ``3b + 1``, ``3b + 2``); and Embree
queried one ray at a time (a batch of one has no order to change), which the sorted batch must
reproduce bit for bit, in the caller's order.
"""

import numpy as np
import pytest

from canopyrt.trace.embree import EmbreeScene
from canopyrt.trace.ray_order import KEY_BITS, coherent_order, ray_keys


def morton_by_bits(qx, qy, qz):
    code = 0
    for b in range(10):
        code |= ((qx >> b) & 1) << (3 * b) | ((qy >> b) & 1) << (3 * b + 1) | ((qz >> b) & 1) << (3 * b + 2)
    return code


def test_keys_are_octant_then_morton_code():
    rng = np.random.default_rng(3)
    n = 500
    # origins on the corners of a 1023-cell lattice over [0, 1023]^3: quantisation is exact
    q = rng.integers(0, 1024, (n, 3))
    q[0], q[1] = (0, 0, 0), (1023, 1023, 1023)      # the bounding box is the lattice
    d = rng.normal(size=(n, 3))
    keys = np.empty(n, np.int64)
    ray_keys(q.astype(np.float64), d, n, keys)
    for i in range(n):
        octant = int(d[i, 0] < 0) + 2 * int(d[i, 1] < 0) + 4 * int(d[i, 2] < 0)
        assert keys[i] == (octant << 30) | morton_by_bits(*(int(v) for v in q[i]))
    assert keys.max() < 2 ** KEY_BITS


@pytest.mark.parametrize("n", [0, 1, 2, 7, 2048, 40_000])
def test_order_is_numpys_stable_argsort_of_the_keys(n):
    rng = np.random.default_rng(n)
    o = rng.uniform(-5.0, 15.0, (n, 3))
    if n:
        o[: n // 3] = o[0]                           # ties: equal keys keep their order
    d = rng.normal(size=(n, 3))
    order = coherent_order(o, d)
    keys = np.empty(n, np.int64)
    ray_keys(o, d, n, keys)
    np.testing.assert_array_equal(order, np.argsort(keys, kind="stable"))


def test_shared_direction_and_flat_batches():
    rng = np.random.default_rng(5)
    o = np.column_stack([rng.uniform(0, 10, 300), rng.uniform(0, 10, 300), np.full(300, 3.0)])  # z flat
    order = coherent_order(o, np.array([0.0, 0.5, -np.sqrt(0.75)]))
    keys = np.empty(300, np.int64)
    ray_keys(o, np.array([[0.0, 0.5, -np.sqrt(0.75)]]), 300, keys)
    assert np.all(keys >> 30 == 4)                   # one octant: only z < 0
    np.testing.assert_array_equal(order, np.argsort(keys, kind="stable"))


def test_sorted_batches_answer_each_ray_as_alone():
    rng = np.random.default_rng(11)
    ntri = 3000
    centre = rng.uniform(0.0, 4.0, (ntri, 1, 3))
    v = (centre + rng.uniform(-0.25, 0.25, (ntri, 3, 3))).reshape(-1, 3)
    es = EmbreeScene(v, np.arange(3 * ntri).reshape(ntri, 3))
    n = 3000
    o = rng.uniform(0.0, 4.0, (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tfar = np.where(rng.random(n) < 0.3, rng.uniform(0.0, 2.0, n), np.inf)
    # the references: Embree queried one ray at a time (every 7th ray)
    alone = {}
    for i in range(0, n, 7):
        p1, t1, h1 = np.empty(1, np.int32), np.empty(1), np.empty(1, bool)
        es.intersect(o[i:i + 1], d[i:i + 1], tfar[i:i + 1], p1, t1)
        es.occluded(o[i:i + 1], d[i:i + 1], tfar[i:i + 1], h1)
        alone[i] = (p1[0], t1[0], h1[0])
    for threads in (1, 2):
        prim, t = np.empty(n, np.int32), np.empty(n)
        es.intersect(o, d, tfar, prim, t, threads=threads)
        hit = np.empty(n, bool)
        es.occluded(o, d, tfar, hit, threads=threads)
        for i, ref in alone.items():
            assert (prim[i], t[i], hit[i]) == ref
        assert np.mean(prim >= 0) > 0.2                  # the rays do hit things
        assert np.array_equal(hit, prim >= 0)
