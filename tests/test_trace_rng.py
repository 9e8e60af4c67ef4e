"""The counter-based random numbers of ``canopyrt.trace.rng``.

Independent references used here:

* bits: a plain-Python implementation of the hash documented in the module (arbitrary-precision
  integers masked to 64 bits, so no numpy or numba integer typing is involved), itself checked
  against the published SplitMix64 outputs for state 0 (Vigna's reference ``splitmix64.c``:
  ``0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F``);
* statistics: the uniform distribution on ``[0, 1)`` through ``scipy.stats`` (chi-square and
  Kolmogorov-Smirnov p-values); correlations against 0 within 4 standard errors ``4 / sqrt(n)``
  (the standard error of a sample correlation of independent variables is ``1 / sqrt(n)``);
  bit frequencies against 1/2 within 4 binomial standard errors; duplicate counts against the
  birthday-problem expectation ``n^2 / 2^54`` for ``n`` draws of 53 bits.

Everything is deterministic (the "random" values are the generator's own, at fixed tuples).
The chi-square and KS tests form a family with significance 0.01 (Sidak-corrected, ``P_MIN``),
the false-alarm rate one would have if the fixed seeds were changed.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from scipy import stats

from canopyrt.trace import rng

N = 1_000_000
SEED = 20240917
N_PVALUE_TESTS = 16  # chi-square and KS tests below (uniformity x 5 x 2, grids x 6)
FAMILY_ALPHA = 0.01
P_MIN = 1.0 - (1.0 - FAMILY_ALPHA) ** (1.0 / N_PVALUE_TESTS)

MASK = (1 << 64) - 1


# --------------------------------------------------------------------------------------------
# references
# --------------------------------------------------------------------------------------------

def ref_mix(x):
    """``fmix(x + golden)`` with Python integers (the module docstring's definition)."""
    z = (x + 0x9E3779B97F4A7C15) & MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def ref_hash(seed, photon, event, dim):
    h = ref_mix(seed)
    h = ref_mix(h ^ photon)
    h = ref_mix(h ^ event)
    return ref_mix(h ^ dim)


def ref_uniform(seed, photon, event, dim):
    return (ref_hash(seed, photon, event, dim) >> 11) * 2.0 ** -53


@njit
def numba_stream(seed, photons, events, dims):
    """``rng.uniform`` over parallel integer arrays, called from numba code."""
    out = np.empty(photons.size)
    for i in range(photons.size):
        out[i] = rng.uniform(seed, photons[i], events[i], dims[i])
    return out


@njit
def numba_uniform3(seed, photons, event):
    out = np.empty((photons.size, 3))
    for i in range(photons.size):
        a, b, c = rng.uniform3(seed, photons[i], event)
        out[i, 0] = a
        out[i, 1] = b
        out[i, 2] = c
    return out


def stream(photons=0, events=0, dims=0, seed=SEED, n=N):
    """``n`` values of the numba ``uniform``; integer arguments broadcast over ``n``."""
    p, e, d = (np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=np.int64), (n,)))
               for v in (photons, events, dims))
    return numba_stream(seed, p, e, d)


def bits53(u):
    """The 53 random bits behind a value ``k * 2^-53`` as an int64 ``k``."""
    k = np.asarray(u * 2.0 ** 53).astype(np.int64)
    assert np.all(k * 2.0 ** -53 == u)
    return k


@pytest.fixture(scope="module")
def photon_stream():
    return stream(photons=np.arange(N))


# --------------------------------------------------------------------------------------------
# bits and determinism
# --------------------------------------------------------------------------------------------

def test_mix_matches_published_splitmix64_outputs():
    # SplitMix64 from state 0: output k is fmix(k * golden), i.e. mix((k - 1) * golden)
    published = [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]
    g = 0x9E3779B97F4A7C15
    for k, want in enumerate(published):
        assert ref_mix((k * g) & MASK) == want
        assert int(rng.mix(np.uint64((k * g) & MASK))) == want


TUPLES = [(0, 0, 0, 0), (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1),
          (SEED, 2 ** 40, 3, 4), (SEED, 2 ** 40 + 1, 0, 2), (7, 2 ** 62 + 12345, 2 ** 31, 2 ** 20),
          (2 ** 63 - 1, 2 ** 63 - 1, 2 ** 63 - 1, 2 ** 63 - 1), (123, 456, 789, 0)]


@pytest.mark.parametrize("t", TUPLES)
def test_bitwise_equal_to_reference(t):
    want = ref_uniform(*t)
    assert rng.uniform(*t) == want
    assert rng.uniform(*(np.int64(v) for v in t)) == want
    assert rng.uniform(*(np.uint64(v) for v in t)) == want
    assert float(rng.uniform_array(*t)) == want
    assert numba_stream(t[0], np.array([t[1]]), np.array([t[2]]), np.array([t[3]]))[0] == want


def test_random_tuples_numba_numpy_and_reference_agree_bitwise():
    g = np.random.default_rng(1)
    n = 2000
    seeds = g.integers(0, 2 ** 63 - 1, n)
    p = g.integers(0, 2 ** 63 - 1, n)
    e = g.integers(0, 2 ** 20, n)
    d = g.integers(0, 64, n)
    ref = np.array([ref_uniform(int(a), int(b), int(c), int(x)) for a, b, c, x in zip(seeds, p, e, d)])
    arr = rng.uniform_array(seeds, p, e, d)
    nb = np.array([rng.uniform(int(a), int(b), int(c), int(x)) for a, b, c, x in zip(seeds, p, e, d)])
    assert np.array_equal(arr.view(np.uint64), ref.view(np.uint64))
    assert np.array_equal(nb.view(np.uint64), ref.view(np.uint64))


def test_array_version_equals_numba_on_a_million(photon_stream):
    arr = rng.uniform_array(SEED, np.arange(N), 0, 0)
    assert arr.dtype == np.float64 and arr.shape == (N,)
    assert np.array_equal(arr.view(np.uint64), photon_stream.view(np.uint64))


def test_array_version_broadcasts():
    p = np.arange(5)[:, None]
    d = np.arange(3)[None, :]
    a = rng.uniform_array(SEED, p, 2, d)
    assert a.shape == (5, 3)
    for i in range(5):
        for j in range(3):
            assert a[i, j] == rng.uniform(SEED, i, 2, j)
    assert np.ndim(rng.uniform_array(1, 2, 3, 4)) == 0


def test_array_version_rejects_negative_and_non_integer():
    with pytest.raises(ValueError, match="photons"):
        rng.uniform_array(1, [-1, 2], 0, 0)
    with pytest.raises(TypeError, match="event"):
        rng.uniform_array(1, [1, 2], 0.5, 0)


def test_repeated_calls_give_the_same_bits(photon_stream):
    again = stream(photons=np.arange(N))
    assert np.array_equal(again.view(np.uint64), photon_stream.view(np.uint64))


def test_uniform3_equals_three_uniform_calls():
    p = np.arange(10_000, dtype=np.int64) * 7919 + 2 ** 40
    got = numba_uniform3(SEED, p, 5)
    for d in range(3):
        assert np.array_equal(got[:, d], stream(photons=p, events=5, dims=d, n=p.size))
    assert rng.uniform3(3, 4, 5) == tuple(rng.uniform(3, 4, 5, d) for d in range(3))


def test_values_in_unit_interval_never_one(photon_stream):
    assert photon_stream.min() >= 0.0 and photon_stream.max() < 1.0
    # the extreme words map to 0 and 1 - 2^-53
    assert rng.to_unit(np.uint64(0)) == 0.0
    assert rng.to_unit(np.uint64(MASK)) == 1.0 - 2.0 ** -53
    assert rng.to_unit(np.uint64(MASK)) < 1.0


# --------------------------------------------------------------------------------------------
# uniformity
# --------------------------------------------------------------------------------------------

STREAMS = {
    # name: (photons, events, dims, seed) with the varying index over 0..N-1
    "photons": lambda k: stream(photons=k),
    "events": lambda k: stream(photons=12345, events=k),
    "dims": lambda k: stream(photons=999, events=3, dims=k),
    "seeds": lambda k: rng.uniform_array(k, 7, 1, 0),
    "photons-above-2^40": lambda k: stream(photons=k + 2 ** 40),
}


def uniformity_pvalues(u, bins=1000):
    counts = np.bincount(np.floor(u * bins).astype(np.int64), minlength=bins)
    p_chi2 = stats.chisquare(counts).pvalue  # expected counts len(u) / bins = 1000 each
    p_ks = stats.kstest(u, "uniform").pvalue
    return p_chi2, p_ks


@pytest.mark.parametrize("name", list(STREAMS))
def test_uniform_chi2_and_ks(name):
    u = STREAMS[name](np.arange(N, dtype=np.int64))
    p_chi2, p_ks = uniformity_pvalues(u)
    assert p_chi2 > P_MIN, f"{name}: chi-square p = {p_chi2:.3g}"
    assert p_ks > P_MIN, f"{name}: KS p = {p_ks:.3g}"
    # mean 1/2 and variance 1/12 within 4 standard errors (Var of u: 1/12; of (u - 1/2)^2: 1/180)
    assert abs(u.mean() - 0.5) < 4.0 * np.sqrt(1.0 / 12.0 / N)
    assert abs(((u - 0.5) ** 2).mean() - 1.0 / 12.0) < 4.0 * np.sqrt(1.0 / 180.0 / N)


def test_every_one_of_the_53_bits_is_fair(photon_stream):
    k = bits53(photon_stream)
    freq = np.array([np.count_nonzero((k >> b) & 1) / N for b in range(53)])
    assert np.all(np.abs(freq - 0.5) < 4.0 * 0.5 / np.sqrt(N)), np.abs(freq - 0.5).max()


# --------------------------------------------------------------------------------------------
# independence
# --------------------------------------------------------------------------------------------

K = np.arange(N, dtype=np.int64)
PAIRS = {
    # name: (first stream, second stream) over the same N indices k
    "photon k vs k+1": (lambda: stream(photons=K), lambda: stream(photons=K + 1)),
    "event k vs k+1": (lambda: stream(photons=77, events=K), lambda: stream(photons=77, events=K + 1)),
    "dim 0 vs 1": (lambda: stream(photons=K), lambda: stream(photons=K, dims=1)),
    "dim 1 vs 2": (lambda: stream(photons=K, dims=1), lambda: stream(photons=K, dims=2)),
    "event 0 vs 1": (lambda: stream(photons=K), lambda: stream(photons=K, events=1)),
    "seed s vs s+1": (lambda: stream(photons=K), lambda: stream(photons=K, seed=SEED + 1)),
    "(p, e) vs (e, p)": (lambda: stream(photons=K % 1000, events=K // 1000),
                         lambda: stream(photons=K // 1000, events=K % 1000)),
    "photon k vs k + 2^32": (lambda: stream(photons=K), lambda: stream(photons=K + 2 ** 32)),
    "photon k vs k xor 2^40": (lambda: stream(photons=K), lambda: stream(photons=K ^ 2 ** 40)),
}


@pytest.mark.parametrize("name", list(PAIRS))
def test_adjacent_streams_uncorrelated(name):
    a, b = (f() for f in PAIRS[name])
    assert not np.array_equal(a, b)
    r = np.corrcoef(a, b)[0, 1]
    assert abs(r) < 4.0 / np.sqrt(N), f"{name}: correlation {r:.2e}"
    # also the correlation of the squares (a check beyond the linear one)
    r2 = np.corrcoef((a - 0.5) ** 2, (b - 0.5) ** 2)[0, 1]
    assert abs(r2) < 4.0 / np.sqrt(N), f"{name}: correlation of squares {r2:.2e}"


def grid_pvalue(cols, cells):
    idx = np.zeros(cols[0].size, dtype=np.int64)
    for c in cols:
        idx = idx * cells + np.floor(c * cells).astype(np.int64)
    counts = np.bincount(idx, minlength=cells ** len(cols))
    return stats.chisquare(counts).pvalue


GRIDS = {
    # name: (columns, cells per axis); N / cells^dims expected counts per cell (>= 244)
    "dims 0,1 (32x32)": (lambda: (stream(photons=K), stream(photons=K, dims=1)), 32),
    "photons k,k+1 (32x32)": (lambda: (stream(photons=K), stream(photons=K + 1)), 32),
    "events 0,1 (32x32)": (lambda: (stream(photons=K), stream(photons=K, events=1)), 32),
    "seeds s,s+1 (32x32)": (lambda: (stream(photons=K), stream(photons=K, seed=SEED + 1)), 32),
    "dims 0,1,2 (16^3)": (lambda: tuple(numba_uniform3(SEED, K, 0).T), 16),
    "photons k,k+1,k+2 (16^3)": (lambda: (stream(photons=K), stream(photons=K + 1),
                                          stream(photons=K + 2)), 16),
}


@pytest.mark.parametrize("name", list(GRIDS))
def test_equidistribution_on_grids(name):
    cols, cells = GRIDS[name]
    p = grid_pvalue(cols(), cells)
    assert p > P_MIN, f"{name}: chi-square p = {p:.3g}"


# --------------------------------------------------------------------------------------------
# collisions and large indices
# --------------------------------------------------------------------------------------------

def test_no_collisions_among_a_million_distinct_tuples():
    # a 100 x 100 x 100 grid of (photon, event, dim): the structured case where additive or
    # xor-of-products hashes collide (e.g. (p, e) vs (e, p))
    p, e, d = (a.ravel() for a in np.meshgrid(np.arange(100), np.arange(100), np.arange(100),
                                              indexing="ij"))
    k = bits53(stream(photons=p, events=e, dims=d, n=p.size))
    dup = k.size - np.unique(k).size
    # birthday expectation for 1e6 draws of 53 bits: n^2 / 2^54 = 5.6e-5, so P(dup >= 1) < 1e-4
    assert N ** 2 / 2.0 ** 54 < 1e-4
    assert dup == 0


def test_no_collisions_across_seeds_and_large_photons():
    g = np.random.default_rng(7)
    p = g.integers(0, 2 ** 40, N)
    seeds = np.arange(N) % 10
    u = rng.uniform_array(seeds, p, 0, 0)
    tuples = np.unique(np.stack([seeds, p]), axis=1).shape[1]
    assert tuples == N  # distinct tuples (collisions of the 40-bit draws are expected ~0.45)
    assert N - np.unique(bits53(u)).size == 0


def test_photon_indices_up_to_2_pow_40_are_not_truncated():
    k = np.arange(100_000, dtype=np.int64)
    base = stream(photons=k, n=k.size)
    for off in (2 ** 31, 2 ** 32, 2 ** 40, 2 ** 40 - 100_000):
        other = stream(photons=k + off, n=k.size)
        assert np.count_nonzero(other == base) == 0  # chance of any match ~1e10 / 2^53
    top = stream(photons=2 ** 40 - k, n=k.size)
    assert top.min() >= 0.0 and top.max() < 1.0
    assert np.array_equal(top, rng.uniform_array(SEED, 2 ** 40 - k, 0, 0))
    assert rng.uniform(SEED, 2 ** 40, 0, 0) == ref_uniform(SEED, 2 ** 40, 0, 0)
