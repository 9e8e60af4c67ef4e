"""Photon starts of ``canopyrt.trace.sources``: positions, the sun/sky split, sky directions.

Independent references used here:

* sky direction distributions: the definitions ``pdf proportional to L(theta) cos(theta)`` with
  ``L = const`` (isotropic) and ``L proportional to 1 + 2 cos(theta)`` (CIE standard overcast;
  Moon & Spencer 1942, CIE S 011/E:2003 type 16), normalised here by ``scipy.integrate.quad``
  rather than by the module's closed form; the chi-square test bins and integrates that pdf with
  the adaptive quadrature of ``tests/chi2.py`` (equal-area bins in ``cos(theta)`` and azimuth);
* mean ``cos(theta)``: analytic, ``2/3`` (isotropic: density ``2 mu``) and ``5/7`` (overcast:
  density ``(6/7)(mu + 2 mu^2)``), within 4 Monte Carlo standard errors;
* the overcast CDF inversion: the CDF ``(3 mu^2 + 4 mu^3) / 7`` evaluated at the returned ``mu``;
* positions: the uniform distribution on the plot (chi-square, ``scipy.stats``); the sun/sky
  split: binomial, within 4 standard errors;
* bits: ``canopyrt.trace.rng.uniform_array`` (the numpy implementation of the counter-based
  generator) with the documented dims, for a kernel that calls the numba one.

Fixed seeds throughout; chi-square tests form a family with significance 0.01 (``P_MIN``).
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest
from scipy import integrate, stats

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:  # make ``from chi2 import ...`` work in every pytest import mode
    sys.path.insert(0, _HERE)

from chi2 import chi2_test  # noqa: E402

from canopyrt.trace import rng, sources  # noqa: E402

SEED = 4242
PLOT = (3.0, 2.0)
Z_TOP = 7.5
SUN = np.array([0.3, -0.4, -math.sqrt(1.0 - 0.25)])
N_DIR = 1_000_000
N_PVALUE_TESTS = 4  # two sky models x (direction chi-square) + positions x 2
FAMILY_ALPHA = 0.01
P_MIN = 1.0 - (1.0 - FAMILY_ALPHA) ** (1.0 / N_PVALUE_TESTS)
MODELS = {"isotropic": False, "cie_overcast": True}


def radiance(mu, cie):
    """Relative sky radiance at ``mu = cos(zenith)`` (its scale is irrelevant)."""
    return (1.0 + 2.0 * mu) / 3.0 if cie else np.ones_like(mu)


def reference_pdf_factory(cie):
    """Solid-angle pdf ``L(mu) mu / int L mu d omega`` of the downward travel direction."""
    norm = 2.0 * math.pi * integrate.quad(lambda m: radiance(np.float64(m), cie) * m, 0.0, 1.0,
                                          epsabs=1e-14, epsrel=1e-14)[0]

    def pdf(w):
        mu = -np.asarray(w)[:, 2]
        return np.where(mu > 0.0, radiance(mu, cie) * np.clip(mu, 0.0, None) / norm, 0.0)

    return pdf


def run(first, count, diffuse_fraction=0.3, cie=False, seed=SEED, event=0, sun=SUN, plot=PLOT):
    pos = np.empty((count, 3))
    d = np.empty((count, 3))
    k = np.empty(count, dtype=np.int8)
    sources.start_photons(seed, first, count, plot, Z_TOP, sun, diffuse_fraction, cie, pos, d, k,
                          event=event)
    return pos, d, k


@pytest.fixture(scope="module", params=list(MODELS))
def sky(request):
    cie = MODELS[request.param]
    pos, d, k = run(0, N_DIR, diffuse_fraction=1.0, cie=cie)
    return request.param, cie, d, k


# --------------------------------------------------------------------------------------------
# sky directions
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", list(MODELS))
def test_sky_pdf_matches_reference_and_integrates_to_one(name):
    cie = MODELS[name]
    ref = reference_pdf_factory(cie)
    mu = np.linspace(-1.0, 1.0, 2001)
    w = np.stack([np.sqrt(1.0 - mu ** 2), np.zeros_like(mu), -mu], axis=1)
    got = np.array([sources.sky_pdf(z, cie) for z in w[:, 2]])
    np.testing.assert_allclose(got, ref(w), rtol=1e-12, atol=1e-15)
    # int pdf d omega = 2 pi int_0^1 pdf(mu) d mu over the downward hemisphere
    total = 2.0 * math.pi * integrate.quad(lambda m: sources.sky_pdf(-m, cie), 0.0, 1.0,
                                           epsabs=1e-13, epsrel=1e-13)[0]
    assert abs(total - 1.0) < 1e-12
    assert sources.sky_pdf(0.0, cie) == 0.0 and sources.sky_pdf(0.5, cie) == 0.0


def test_sky_directions_follow_the_pdf(sky):
    name, cie, d, k = sky
    assert np.all(k == sources.SKY)
    assert np.all(d[:, 2] < 0.0)
    np.testing.assert_allclose(np.einsum("ij,ij->i", d, d), 1.0, atol=4e-16)
    pdf = np.array([sources.sky_pdf(z, cie) for z in d[:1000, 2]])
    np.testing.assert_allclose(pdf, reference_pdf_factory(cie)(d[:1000]), rtol=1e-12)
    res = chi2_test(d, np.ones(len(d)), reference_pdf_factory(cie), n_cos=40, n_phi=80)
    assert res.pvalue > P_MIN and res.integral_ok and res.impossible == 0, res.report()


def test_mean_cosine_matches_analytic(sky):
    name, cie, d, k = sky
    mu = -d[:, 2]
    want = 5.0 / 7.0 if cie else 2.0 / 3.0
    se = mu.std() / math.sqrt(mu.size)
    assert abs(mu.mean() - want) < 4.0 * se, (name, mu.mean(), want, se)
    # and the second moment: int mu^2 p(mu): isotropic 2/4; overcast (6/7)(1/4 + 2/5) = 39/70
    want2 = 39.0 / 70.0 if cie else 0.5
    se2 = (mu ** 2).std() / math.sqrt(mu.size)
    assert abs((mu ** 2).mean() - want2) < 4.0 * se2


def test_overcast_cdf_is_inverted_exactly():
    u = np.concatenate([np.linspace(0.0, 1.0, 20001), np.logspace(-16, -1, 300),
                        2e-3 + np.linspace(-1e-9, 1e-9, 101), 1.0 - np.logspace(-16, -1, 300)])
    mu = np.array([sources.cie_mu(x) for x in u])
    assert np.all((mu >= 0.0) & (mu <= 1.0))
    cdf = (3.0 * mu ** 2 + 4.0 * mu ** 3) / 7.0
    assert np.max(np.abs(cdf - u)) < 1e-15
    small = (u > 0) & (u < 1e-3)
    assert np.max(np.abs(cdf[small] - u[small]) / u[small]) < 1e-14  # full relative precision
    order = np.argsort(u, kind="stable")
    assert np.all(np.diff(mu[order]) >= -1e-16)  # monotone up to rounding
    assert sources.cie_mu(0.0) == 0.0 and sources.cie_mu(1.0) == 1.0


@pytest.mark.parametrize("cie", [False, True])
def test_sky_direction_extremes_stay_downward(cie):
    for u1 in (0.0, 0.5, 1.0 - 2.0 ** -53):
        for u2 in (0.0, 0.25, 1.0 - 2.0 ** -53):
            dx, dy, dz = sources.sky_direction(u1, u2, cie)
            assert dz < 0.0
            assert abs(dx * dx + dy * dy + dz * dz - 1.0) < 4e-16
    # u1 = 0 is the zenith (mu = 1); azimuth 2 pi u2 measured from +x
    assert sources.sky_direction(0.0, 0.3, cie) == (0.0, 0.0, -1.0)
    dx, dy, dz = sources.sky_direction(0.5, 0.25, cie)
    assert abs(dx) < 1e-15 and dy > 0.0


# --------------------------------------------------------------------------------------------
# positions, sun/sky split, determinism
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mixed():
    return run(0, N_DIR, diffuse_fraction=0.3, cie=True)


def test_positions_uniform_in_the_plot(mixed):
    pos, d, k = mixed
    assert np.all(pos[:, 2] == Z_TOP)
    x, y = pos[:, 0] / PLOT[0], pos[:, 1] / PLOT[1]
    assert np.all((x >= 0) & (x < 1) & (y >= 0) & (y < 1))
    cells = 32
    idx = np.floor(x * cells).astype(np.int64) * cells + np.floor(y * cells).astype(np.int64)
    p = stats.chisquare(np.bincount(idx, minlength=cells * cells)).pvalue
    assert p > P_MIN, p
    # x and y separately, with more bins
    for c in (x, y):
        p = stats.chisquare(np.bincount(np.floor(c * 1000).astype(np.int64), minlength=1000)).pvalue
        assert p > P_MIN / 2, p  # two marginals share one slot of the family


def test_sun_sky_split(mixed):
    pos, d, k = mixed
    f = 0.3
    sky_share = np.count_nonzero(k == sources.SKY) / k.size
    assert abs(sky_share - f) < 4.0 * math.sqrt(f * (1 - f) / k.size)
    assert set(np.unique(k).tolist()) == {sources.SUN, sources.SKY}
    assert np.all(d[k == sources.SUN] == SUN)  # sun photons travel exactly along the sun
    # the sky photons of a mixed run follow the sky pdf (mean cosine 5/7, overcast)
    mu = -d[k == sources.SKY, 2]
    assert abs(mu.mean() - 5.0 / 7.0) < 4.0 * mu.std() / math.sqrt(mu.size)


@pytest.mark.parametrize("f, want", [(0.0, sources.SUN), (1.0, sources.SKY)])
def test_all_sun_or_all_sky(f, want):
    pos, d, k = run(0, 10_000, diffuse_fraction=f)
    assert np.all(k == want)


def test_bits_follow_the_documented_dims():
    first, count = 2 ** 40 - 500, 1000
    pos, d, k = run(first, count, diffuse_fraction=0.4, cie=True, event=3)
    p = np.arange(first, first + count)
    u = [rng.uniform_array(SEED, p, 3, dim) for dim in range(5)]
    assert np.array_equal(pos[:, 0], u[0] * PLOT[0])
    assert np.array_equal(pos[:, 1], u[1] * PLOT[1])
    assert np.array_equal(k == sources.SKY, u[2] < 0.4)
    for i in np.flatnonzero(k == sources.SKY):
        assert tuple(d[i]) == sources.sky_direction(u[3][i], u[4][i], True)


def test_deterministic_across_splits():
    a = run(0, 1000, diffuse_fraction=0.5, cie=True)
    b1 = run(0, 400, diffuse_fraction=0.5, cie=True)
    b2 = run(400, 600, diffuse_fraction=0.5, cie=True)
    for whole, part1, part2 in zip(a, b1, b2):
        both = np.concatenate([part1, part2])
        assert whole.dtype == both.dtype
        assert whole.tobytes() == both.tobytes()
    again = run(0, 1000, diffuse_fraction=0.5, cie=True)
    assert all(x.tobytes() == y.tobytes() for x, y in zip(a, again))
    # another seed or event gives other starts
    for other in (run(0, 1000, diffuse_fraction=0.5, cie=True, seed=SEED + 1),
                  run(0, 1000, diffuse_fraction=0.5, cie=True, event=1)):
        assert not np.any(other[0][:, :2] == a[0][:, :2])  # no x or y coincides


def test_writes_only_the_first_count_rows():
    pos = np.full((10, 3), -1.0)
    d = np.full((10, 3), -1.0)
    k = np.full(10, -1, dtype=np.int8)
    sources.start_photons(SEED, 5, 4, PLOT, Z_TOP, SUN, 0.5, False, pos, d, k)
    assert np.all(pos[4:] == -1.0) and np.all(d[4:] == -1.0) and np.all(k[4:] == -1)
    ref = run(5, 4, diffuse_fraction=0.5)
    assert np.array_equal(pos[:4], ref[0]) and np.array_equal(k[:4], ref[2])


def test_argument_checks():
    pos, d, k = np.empty((4, 3)), np.empty((4, 3)), np.empty(4, dtype=np.int8)
    ok = dict(seed=1, first=0, count=4, plot=PLOT, z_top=Z_TOP, sun_dir=SUN, diffuse_fraction=0.3,
              cie_overcast=False, pos_out=pos, dir_out=d, kind_out=k)
    sources.start_photons(**ok)
    bad = [
        (dict(sun_dir=[0.0, 0.0, 1.0]), ValueError, "sun_dir"),
        (dict(sun_dir=[0.0, 0.6, -0.6]), ValueError, "sun_dir"),
        (dict(diffuse_fraction=1.5), ValueError, "diffuse_fraction"),
        (dict(plot=(0.0, 1.0)), ValueError, "plot"),
        (dict(count=5), ValueError, "pos_out"),
        (dict(kind_out=np.empty(4, dtype=np.int64)), TypeError, "kind_out"),
        (dict(dir_out=np.empty((4, 2))), ValueError, "dir_out"),
        (dict(first=-1), ValueError, "first"),
        (dict(seed=1.5), TypeError, "seed"),
    ]
    for change, exc, match in bad:
        with pytest.raises(exc, match=match):
            sources.start_photons(**{**ok, **change})
    # the sun direction is not used (nor checked) when every photon is a sky photon
    sources.start_photons(**{**ok, "sun_dir": [0.0, 0.0, 0.0], "diffuse_fraction": 1.0})
