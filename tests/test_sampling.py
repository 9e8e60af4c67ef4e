"""Sampling of the leaf scattering models: samples follow the pdf, weights are f|cos|/pdf,
albedos by sampling equal albedos by quadrature, and the BSDFs are reciprocal.

Independent references used here:

* chi-square tests: the model's own ``pdf()`` integrated per bin by the adaptive quadrature of
  ``tests/chi2.py`` (no sampling code involved), checked itself against analytic samplers
  (uniform sphere, von Mises-Fisher lobes) whose pdf is known in closed form;
* weights: ``eval()`` and ``pdf()`` evaluated afresh at the sampled directions;
* albedos: a direct adaptive quadrature of ``f |cos theta_o|`` over directions (``chi2.py``),
  independent of the samplers and of the ``u``-space quadrature behind ``dht()``/``albedo()``;
* reciprocity: Helmholtz reciprocity, which the model of ``canopyrt/bsdf/leaf-bsdf.md`` satisfies
  by construction (mirror + ``alpha2 <-> 1 - alpha2`` for light from the back).

All random numbers come from fixed seeds (``numpy.random.default_rng``). Tolerances are Monte
Carlo standard errors (4 sigma) plus stated quadrature allowances. The chi-square tests form a
family with significance 0.01 (Sidak-corrected per test, see ``P_MIN``).
"""

from __future__ import annotations

import functools
import os
import sys
import zlib

import numpy as np
import pytest

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:  # make ``from chi2 import ...`` work in every pytest import mode
    sys.path.insert(0, _HERE)

from chi2 import chi2_test, directions, integrate_bins, sample_chi2  # noqa: E402

from canopyrt.bsdf import DualMicrofacetBTDF, Lambertian, Leaf, MicrofacetBRDF  # noqa: E402
from canopyrt.bsdf.kernels.leaf import BTDF_AT, BTDF_SPECULAR  # noqa: E402

N_CHI2 = 1_000_000
N_DHT = 1_000_000
N_WEIGHT = 100_000
FAMILY_ALPHA = 0.01  # significance level of the whole family of chi-square tests below


def seed_of(name):
    """A fixed seed per test case (stable across runs and Python versions)."""
    return zlib.crc32(name.encode())


def wi_dir(mu, phi_deg=0.0):
    """Incident direction with ``wi.z = mu`` (negative: light from the back) at azimuth phi."""
    return directions(float(mu), np.radians(phi_deg))


def incidence(theta_deg, side="front", phi_deg=0.0):
    """The direction ``dht()`` / ``reflectance()`` use: ``(sin t cos p, sin t sin p, +-cos t)``."""
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p),
                     (1.0 if side == "front" else -1.0) * np.cos(t)])


@pytest.fixture(scope="session", autouse=True)
def numba_warm_up():
    """Compile (or load from cache) every kernel once, outside the timed tests."""
    wi = wi_dir(0.6)
    u = np.random.default_rng(0).random((8, 3))
    for m in (Lambertian(0.3, 0.2), MicrofacetBRDF(0.1, 0.5), DualMicrofacetBTDF(0.1, 1.4, 0.5, 0.5, 0.2),
              Leaf(MicrofacetBRDF(0.1, 0.3), btdf=DualMicrofacetBTDF(0.1, 1.4, 0.5, 0.5, 0.5))):
        wo, _, _ = m.sample(wi, u)
        m.eval_pdf(wi, wo)
        m.albedo(30.0)
    DualMicrofacetBTDF(0.1, 1.4, 0.5, 0.5, 0.2).slab_terms(wi, -wi)


# --------------------------------------------------------------------------------------------
# parameter sets
# --------------------------------------------------------------------------------------------

# DualMicrofacetBTDF(kL, n, alpha, alpha2, beta): corners and mixtures of the fit bounds of the
# paper's Table II (kL 0.003..0.6, n 1.2..2.5, alpha 0.2..3, alpha2 0.2..0.8, beta 0.001..4),
# plus alpha2 = 0 and 1, grazing incidence and light from the back.
# (id, params, wi.z, phi_i [deg], (cos bins, phi bins))
BTDF_CASES = [
    ("sharp-corner-30deg", (0.003, 1.2, 0.2, 0.2, 0.001), 0.866, 0.0, (80, 160)),
    ("sharp-corner-normal", (0.003, 1.2, 0.2, 0.5, 0.001), 1.0, 0.0, (40, 80)),
    ("rough-dense-thick", (0.6, 2.5, 3.0, 0.8, 4.0), 0.7, 0.0, (40, 80)),
    ("sharp-dense-thick", (0.003, 2.5, 0.2, 0.8, 4.0), 0.5, 0.0, (40, 80)),
    ("rough-light-normal", (0.6, 1.2, 3.0, 0.2, 0.001), 1.0, 0.0, (40, 80)),
    ("alpha2=0", (0.1, 1.5, 0.5, 0.0, 0.2), 0.77, 20.0, (40, 80)),
    ("alpha2=1", (0.1, 1.5, 0.5, 1.0, 0.2), 0.77, 20.0, (40, 80)),
    ("grazing", (0.05, 1.4, 0.8, 0.5, 0.1), 0.01, 0.0, (40, 80)),
    ("grazing-sharp-alpha2=0", (0.003, 2.5, 0.2, 0.0, 0.001), 0.01, 30.0, (40, 80)),
    ("back", (0.05, 2.0, 0.3, 0.3, 0.5), -0.6, 57.0, (40, 80)),
    ("back-grazing-alpha2=1", (0.01, 1.3, 1.0, 1.0, 0.01), -0.01, 200.0, (40, 80)),
    ("back-near-normal", (0.3, 1.8, 1.5, 0.6, 1.0), -0.95, 120.0, (40, 80)),
]

# MicrofacetBRDF(kd, ks, n, alpha): kd 0..0.5, ks 0.05..1, n 1.3..2.0, alpha 0.05..1.
BRDF_CASES = [
    ("sharp-normal", (0.0, 1.0, 1.5, 0.05), 1.0, 0.0, (40, 80)),
    ("sharp-60deg", (0.0, 1.0, 2.0, 0.05), 0.5, 0.0, (80, 160)),
    ("diffuse-rough", (0.5, 0.05, 1.3, 1.0), 0.866, 0.0, (40, 80)),
    ("grazing", (0.2, 0.5, 1.5, 0.3), 0.01, 0.0, (40, 80)),
    ("grazing-sharp", (0.0, 1.0, 1.3, 0.05), 0.01, 10.0, (80, 160)),
    ("back", (0.1, 0.8, 1.8, 0.5), -0.5, 45.0, (40, 80)),
    ("back-grazing", (0.3, 0.3, 2.0, 0.1), -0.01, 300.0, (40, 80)),
    ("mixed-sharp", (0.5, 1.0, 1.3, 0.05), 0.7, 0.0, (40, 80)),
    ("rough-75deg", (0.05, 0.6, 1.6, 1.0), 0.26, 0.0, (40, 80)),
    # anisotropic: MicrofacetBRDF(kd, ks, n, alpha_x, alpha_y), light along, across and between
    # the axes, sharp one way and rough the other
    ("aniso-sharp-x", (0.0, 1.0, 1.5, 0.05, 0.4), 0.6, 0.0, (80, 160)),
    ("aniso-sharp-y", (0.0, 1.0, 1.5, 0.4, 0.05), 0.6, 90.0, (80, 160)),
    ("aniso-oblique", (0.1, 0.8, 1.6, 0.1, 0.8), 0.5, 35.0, (80, 160)),
    ("aniso-grazing", (0.05, 1.0, 1.4, 0.3, 0.06), 0.02, 60.0, (80, 160)),
    ("aniso-back", (0.2, 0.5, 1.5, 0.6, 0.15), -0.7, 120.0, (40, 80)),
    # rough base and second lobe: MicrofacetBRDF(kd, ks, n, alpha, alpha_y, sigma, alpha_b, w_b)
    ("oren-nayar", (0.4, 0.3, 1.5, 0.3, 0.3, 0.8), 0.5, 0.0, (40, 80)),
    ("oren-nayar-grazing", (0.5, 0.2, 1.4, 0.4, 0.4, 0.5), 0.05, 20.0, (40, 80)),
    ("two-lobes", (0.05, 1.0, 1.5, 0.05, 0.05, 0.0, 0.6, 0.4), 0.7, 0.0, (80, 160)),
    ("two-lobes-aniso-rough", (0.1, 0.8, 1.6, 0.08, 0.3, 0.3, 0.5, 0.3), 0.4, 35.0, (80, 160)),
    ("lobe-b-only-back", (0.0, 1.0, 1.5, 0.3, 0.3, 0.0, 0.1, 1.0), -0.6, 10.0, (80, 160)),
    # masking: MicrofacetBRDF(..., masking), the lobes' masking roughness a multiple of their own
    ("masked", (0.1, 1.0, 1.5, 0.3, 0.3, 0.3, 0.3, 0.0, 4.0), 0.6, 0.0, (40, 80)),
    ("masked-grazing-two-lobes", (0.0, 1.0, 1.6, 0.1, 0.4, 0.0, 0.7, 0.4, 20.0), 0.05, 30.0, (80, 160)),
]

B, T = MicrofacetBRDF, DualMicrofacetBTDF
# physical leaves (albedo < 1 on both sides; Leaf refuses others); front != back
LEAVES = {
    "A": lambda: Leaf(B(0.05, 0.3, 1.5, 0.3), B(0.15, 0.1, 1.4, 0.6), T(0.1, 1.4, 0.5, 0.3, 0.5)),
    "B": lambda: Leaf(B(0.02, 0.6, 1.45, 0.1), B(0.3, 0.2, 1.6, 0.5), T(0.05, 1.5, 0.3, 0.7, 1.0)),
    "C": lambda: Leaf(B(0.1, 0.2, 1.5, 0.4), B(0.05, 0.05, 1.3, 1.0), T(0.003, 1.2, 0.2, 0.5, 0.3)),
    "D": lambda: Leaf(B(0.05, 0.5, 2.0, 0.05), B(0.1, 0.3, 1.3, 0.2), T(0.3, 2.5, 3.0, 0.2, 2.0)),
    "E": lambda: Leaf(B(0.2, 0.1, 1.5, 1.0), B(0.1, 0.5, 1.5, 0.08), T(0.2, 1.6, 1.0, 0.0, 0.8)),
    "F": lambda: Leaf(B(0.1, 0.3, 1.4, 0.3), B(0.05, 0.2, 1.8, 0.4), T(0.1, 1.35, 0.8, 1.0, 0.6)),
    "G": lambda: Leaf(Lambertian(0.3), B(0.05, 0.4, 1.5, 0.15), T(0.05, 1.8, 0.4, 0.6, 0.4)),
    "H": lambda: Leaf(B(0.1, 0.4, 1.5, 0.2), Lambertian(0.2), Lambertian(0.0, 0.4)),
    "I": lambda: Leaf(B(0.05, 0.4, 1.5, 0.1, 0.35), B(0.1, 0.2, 1.4, 0.5, 0.2), T(0.1, 1.4, 0.5, 0.3, 0.5)),
    "J": lambda: Leaf(B(0.05, 0.5, 1.5, 0.1, 0.3, 0.4, 0.7, 0.3), B(0.1, 0.3, 1.4, 0.4, 0.4, 0.6, 0.1, 0.5),
                      T(0.1, 1.4, 0.5, 0.3, 0.5)),
}

LEAF_CASES = [
    ("A-front", "A", 0.8, 0.0, (40, 80)),
    ("A-back", "A", -0.8, 0.0, (40, 80)),
    ("B-front-grazing", "B", 0.01, 0.0, (40, 80)),
    ("B-back-grazing", "B", -0.01, 90.0, (40, 80)),
    ("C-front-normal", "C", 1.0, 0.0, (40, 80)),
    ("D-back", "D", -0.5, 0.0, (40, 80)),
    ("D-front", "D", 0.6, 0.0, (80, 160)),
    ("E-front", "E", 0.3, 10.0, (40, 80)),
    ("E-back", "E", -0.3, 10.0, (40, 80)),
    ("F-back-near-normal", "F", -0.9, 0.0, (40, 80)),
    ("G-lambertian-front", "G", 0.6, 0.0, (40, 80)),
    ("G-back", "G", -0.6, 0.0, (40, 80)),
    ("H-lambertian-btdf", "H", -0.4, 0.0, (40, 80)),
    ("I-aniso-front", "I", 0.7, 40.0, (80, 160)),
    ("I-aniso-back", "I", -0.5, 100.0, (40, 80)),
    ("J-two-lobes-front", "J", 0.6, 30.0, (80, 160)),
    ("J-two-lobes-back", "J", -0.4, 200.0, (80, 160)),
]

LAMBERTIAN_CASES = [
    ("rho-tau", (0.3, 0.5), 0.7, 0.0, (40, 80)),
    ("reflect-only-back", (0.5, 0.0), -0.3, 0.0, (40, 80)),
    ("transmit-only-grazing", (0.0, 0.4), 0.01, 0.0, (40, 80)),
]


def _cases():
    # BTDF and BRDF cases span the fit bounds' corners, some of which scatter more than all the
    # light (e.g. kL = 0.6 beside a clear lobe): the sampler must still match its pdf, so they
    # are built without the construction's albedo check (tested in test_hard_cases.py)
    out = []
    for cid, p, mu, phi, res in BTDF_CASES:
        out.append((f"btdf-{cid}", functools.partial(DualMicrofacetBTDF, *p, check=False), mu, phi, res))
    for cid, p, mu, phi, res in BRDF_CASES:
        out.append((f"brdf-{cid}", functools.partial(MicrofacetBRDF, *p, check=False), mu, phi, res))
    for cid, leaf, mu, phi, res in LEAF_CASES:
        out.append((f"leaf-{cid}", LEAVES[leaf], mu, phi, res))
    for cid, p, mu, phi, res in LAMBERTIAN_CASES:
        out.append((f"lambertian-{cid}", functools.partial(Lambertian, *p), mu, phi, res))
    return out


ALL_CASES = _cases()
CASE_IDS = [c[0] for c in ALL_CASES]

HERO_CASES = [("leaf", 2, -0.7), ("btdf", 1, 0.8), ("brdf", 0, 0.9), ("brdf-aniso", 0, 0.6)]
VMF_CASES = [(2000.0, 1.0), (2000.0, 0.6), (300.0, -0.05), (5.0, 0.3)]
N_CHI2_TESTS = len(ALL_CASES) + len(HERO_CASES) + len(VMF_CASES)
# Each test requires p > P_MIN with the Sidak correction (as Mitsuba 3's harness does): with
# ~45 tests at 0.01 each, a correct suite would fail by chance with probability ~36 %; with
# P_MIN it fails by chance with probability FAMILY_ALPHA = 1 %.
P_MIN = 1.0 - (1.0 - FAMILY_ALPHA) ** (1.0 / N_CHI2_TESTS)


# --------------------------------------------------------------------------------------------
# 0. the chi-square harness itself, against samplers with closed-form pdfs
# --------------------------------------------------------------------------------------------

def _vmf(n, kappa, mean, rng):
    """Von Mises-Fisher directions around ``mean`` by inversion; pdf in :func:`_vmf_pdf`."""
    u1, u2 = rng.random(n), rng.random(n)
    w = 1.0 + np.log(u1 + (1.0 - u1) * np.exp(-2.0 * kappa)) / kappa
    local = directions(w, 2.0 * np.pi * u2)
    m = np.asarray(mean, dtype=float)
    a = np.array([1.0, 0.0, 0.0]) if abs(m[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(m, a)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(m, t1)
    return local[:, :1] * t1 + local[:, 1:2] * t2 + local[:, 2:] * m


def _vmf_pdf(kappa, mean):
    c = kappa / (2.0 * np.pi * -np.expm1(-2.0 * kappa))
    return lambda w: c * np.exp(kappa * (w @ np.asarray(mean, dtype=float) - 1.0))


@pytest.mark.parametrize("kappa,mu", VMF_CASES)
def test_chi2_harness_accepts_exact_sampler(kappa, mu):
    """Analytic vMF lobes (width ~ 1/sqrt(kappa) rad, down to 0.02 rad, at the pole, off it and
    straddling the horizon): a correct sampler passes, so the quadrature is good enough for lobes
    sharper than any tested model. Also a sampler failing 30 % of the time with pdf 0.7 vMF."""
    rng = np.random.default_rng(seed_of(f"vmf{kappa}{mu}"))
    mean = wi_dir(mu, 30.0)
    wo = _vmf(N_CHI2, kappa, mean, rng)
    ok = rng.random(N_CHI2) >= 0.3
    pdf = _vmf_pdf(kappa, mean)
    res = chi2_test(wo, ok.astype(float), lambda w: 0.7 * pdf(w), n_cos=80, n_phi=160)
    assert res.ok(P_MIN), res.report()


def test_chi2_harness_rejects_wrong_pdf():
    """Power: the same samples fail against a lobe 5 % too wide, and the integral check catches
    a success probability off by 1 %."""
    rng = np.random.default_rng(7)
    mean = wi_dir(0.7)
    wo = _vmf(N_CHI2, 400.0, mean, rng)
    one = np.ones(N_CHI2)
    wrong = chi2_test(wo, one, _vmf_pdf(400.0 / 1.05 ** 2, mean))
    assert wrong.pvalue < 1e-6, wrong.report()
    short = chi2_test(wo, one, lambda w: 0.99 * _vmf_pdf(400.0, mean)(w))
    assert not short.integral_ok, short.report()


# --------------------------------------------------------------------------------------------
# 1. chi-square goodness of fit of every sampler against its pdf
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name,make,mu,phi,res", ALL_CASES, ids=CASE_IDS)
def test_chi2_sample_matches_pdf(name, make, mu, phi, res):
    """1e6 samples histogrammed over the sphere vs the pdf integrated per bin (chi2.py);
    p > P_MIN (family-wise 0.01) and success fraction == integral of the pdf within 4 binomial
    sigma + quadrature error."""
    bsdf = make()
    r, _, _, _ = sample_chi2(bsdf, wi_dir(mu, phi), n=N_CHI2, seed=seed_of(name),
                             n_cos=res[0], n_phi=res[1])
    assert r.impossible == 0, r.report()
    assert r.integral_ok, r.report()
    assert r.pvalue > P_MIN, r.report()


def _multiband_btdf():
    return DualMicrofacetBTDF([0.05, 0.2, 0.4], [1.3, 1.5, 2.0], [0.3, 0.8, 2.0], [0.0, 0.5, 1.0],
                              [0.01, 0.5, 2.0])


def _multiband_brdf():
    return MicrofacetBRDF([0.0, 0.2, 0.5], [1.0, 0.5, 0.1], [1.3, 1.5, 2.0], [0.05, 0.3, 1.0])


def _multiband_brdf_aniso():
    return MicrofacetBRDF([0.0, 0.2, 0.5], [1.0, 0.5, 0.1], [1.3, 1.5, 2.0], [0.05, 0.3, 1.0],
                          [0.3, 0.1, 0.5])


def _multiband_leaf():
    return Leaf(MicrofacetBRDF([0.03, 0.1, 0.3], [0.4, 0.3, 0.2], [1.5, 1.45, 1.4], [0.2, 0.3, 0.5]),
                MicrofacetBRDF([0.05, 0.15, 0.25], 0.1, 1.5, [0.5, 0.6, 0.7]),
                DualMicrofacetBTDF([0.02, 0.1, 0.3], [1.4, 1.45, 1.5], [0.3, 0.5, 0.9], 0.4,
                                   [2.0, 0.6, 0.3]))


def _multiband_lambertian():
    return Lambertian([0.05, 0.3, 0.5], [0.02, 0.25, 0.45])


MULTIBAND = {"btdf": _multiband_btdf, "brdf": _multiband_brdf, "brdf-aniso": _multiband_brdf_aniso,
             "leaf": _multiband_leaf,
             "lambertian": _multiband_lambertian}


@pytest.mark.parametrize("model,hero,mu", HERO_CASES)
def test_chi2_hero_band(model, hero, mu):
    """With per-band parameters the directions follow the hero band's pdf."""
    bsdf = MULTIBAND[model]()
    r, _, _, _ = sample_chi2(bsdf, wi_dir(mu, 15.0), n=N_CHI2, seed=seed_of(f"hero{model}{hero}"),
                             hero=hero)
    assert r.ok(P_MIN), r.report()


# --------------------------------------------------------------------------------------------
# 2. weight == f |wo.z| / pdf
# --------------------------------------------------------------------------------------------

def _assert_close(a, b, rtol, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    bad = np.abs(a - b) > rtol * np.maximum(np.abs(a), np.abs(b)) + 1e-300
    assert not np.any(bad), (
        f"{what}: {np.count_nonzero(bad)} of {bad.size} differ by more than {rtol:g} relative; "
        f"first: {a[bad][:3]} vs {b[bad][:3]}")


@pytest.mark.parametrize("name,make,mu,phi,res", ALL_CASES, ids=CASE_IDS)
def test_weight_is_f_cos_over_pdf(name, make, mu, phi, res):
    """Reference: eval() and pdf() called afresh at the sampled directions."""
    bsdf = make()
    wi = wi_dir(mu, phi)
    u = np.random.default_rng(seed_of("w" + name)).random((N_WEIGHT, 3))
    wo, w, pdf = bsdf.sample(wi, u)
    assert np.all(np.isfinite(wo)) and np.all(np.isfinite(w)) and np.all(np.isfinite(pdf))
    assert np.all(w >= 0.0) and np.all(pdf >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1.0, atol=1e-12)
    good = pdf > 0.0
    assert np.count_nonzero(good) > 0.3 * N_WEIGHT, "almost every sample failed"
    # failed samples: weight 0, wo = -wi (documented convention)
    assert np.all(w[~good] == 0.0)
    np.testing.assert_array_equal(wo[~good], np.broadcast_to(-wi, wo[~good].shape))
    f, p = bsdf.eval_pdf(wi, wo[good])
    _assert_close(pdf[good], p, 1e-9, "sampled pdf vs pdf(wi, wo)")
    _assert_close(w[good], f * np.abs(wo[good, 2]) / p, 1e-9, "weight vs f |wo.z| / pdf")
    assert np.all(f > 0.0), "a successful sample has f == 0"


@pytest.mark.parametrize("model", sorted(MULTIBAND))
@pytest.mark.parametrize("hero", [0, 1, 2])
@pytest.mark.parametrize("mu", [0.75, -0.4, 0.02])
def test_weight_per_band_hero(model, hero, mu):
    """Per-band weights: band b gets f_b(wi, wo) |wo.z| / pdf_hero(wi, wo) (eval/pdf afresh)."""
    bsdf = MULTIBAND[model]()
    wi = wi_dir(mu, 70.0)
    u = np.random.default_rng(seed_of(f"pb{model}{hero}{mu}")).random((N_WEIGHT // 2, 3))
    wo, w, pdf = bsdf.sample(wi, u, hero=hero)
    assert w.shape == (u.shape[0], 3) and pdf.shape == (u.shape[0],)
    assert np.all(np.isfinite(w)) and np.all(w >= 0.0)
    good = pdf > 0.0
    assert np.all(w[~good] == 0.0)
    f, p = bsdf.eval_pdf(wi, wo[good])
    _assert_close(pdf[good], p[:, hero], 1e-9, "sampled pdf vs pdf_hero")
    for b in range(3):
        _assert_close(w[good, b], f[:, b] * np.abs(wo[good, 2]) / p[:, hero], 1e-9,
                      f"weight of band {b} (hero {hero})")


# --------------------------------------------------------------------------------------------
# 3. directional albedos: sampling vs deterministic quadrature vs direct quadrature
# --------------------------------------------------------------------------------------------

DHT_ALLOWANCE = 1e-3  # allowance for the deterministic quadrature behind dht()/albedo()

# (id, model factory, theta_i [deg], side[, phi_i [deg]])
ALBEDO_CASES = [
    ("btdf-moderate-0", functools.partial(T, 0.1, 1.5, 0.5, 0.5, 0.2), 0.0, "front"),
    ("btdf-moderate-40", functools.partial(T, 0.1, 1.5, 0.5, 0.5, 0.2), 40.0, "front"),
    ("btdf-moderate-70", functools.partial(T, 0.1, 1.5, 0.5, 0.5, 0.2), 70.0, "front"),
    ("btdf-rough-dense-0", functools.partial(T, 0.6, 2.5, 3.0, 0.8, 4.0), 0.0, "front"),
    ("btdf-alpha2=0-0", functools.partial(T, 0.05, 1.4, 0.8, 0.0, 0.1), 0.0, "front"),
    ("btdf-alpha2=0-40", functools.partial(T, 0.05, 1.4, 0.8, 0.0, 0.1), 40.0, "front"),
    ("btdf-alpha2=1-40-back", functools.partial(T, 0.05, 1.4, 0.8, 1.0, 0.1), 40.0, "back"),
    ("btdf-low-n-0", functools.partial(T, 0.2, 1.3, 1.0, 0.3, 0.5), 0.0, "front"),
    ("btdf-low-n-70-back", functools.partial(T, 0.2, 1.3, 1.0, 0.3, 0.5), 70.0, "back"),
    ("btdf-dense-0", functools.partial(T, 0.003, 2.5, 0.5, 0.8, 0.001), 0.0, "front"),
    ("btdf-dense-89", functools.partial(T, 0.003, 2.5, 0.5, 0.8, 0.001), 89.0, "front"),
    ("btdf-sharp-30", functools.partial(T, 0.003, 1.2, 0.2, 0.2, 0.001), 30.0, "front"),
    ("brdf-sharp-0", functools.partial(B, 0.0, 1.0, 1.5, 0.05), 0.0, "front"),
    ("brdf-moderate-45", functools.partial(B, 0.1, 0.8, 1.8, 0.5), 45.0, "front"),
    ("brdf-rough-70-back", functools.partial(B, 0.3, 0.5, 1.5, 1.0), 70.0, "back"),
    ("brdf-grazing", functools.partial(B, 0.2, 0.5, 1.5, 0.3), 89.0, "front"),
    ("leaf-A-20", LEAVES["A"], 20.0, "front"),
    ("leaf-A-50-back", LEAVES["A"], 50.0, "back"),
    ("leaf-D-0", LEAVES["D"], 0.0, "front"),
    ("leaf-E-60-back", LEAVES["E"], 60.0, "back"),
    ("leaf-H-30", LEAVES["H"], 30.0, "front"),
    ("brdf-aniso-sharp-x-50", functools.partial(B, 0.0, 1.0, 1.5, 0.05, 0.4), 50.0, "front"),
    ("brdf-aniso-sharp-y-50", functools.partial(B, 0.0, 1.0, 1.5, 0.05, 0.4), 50.0, "front", 90.0),
    ("brdf-aniso-oblique-70-back", functools.partial(B, 0.1, 0.8, 1.6, 0.1, 0.8), 70.0, "back", 35.0),
    ("leaf-I-40", LEAVES["I"], 40.0, "front", 60.0),
    ("brdf-oren-nayar-60", functools.partial(B, 0.4, 0.3, 1.5, 0.3, 0.3, 0.8), 60.0, "front"),
    ("brdf-oren-nayar-85-back", functools.partial(B, 0.5, 0.2, 1.4, 0.4, 0.4, 0.3), 85.0, "back", 20.0),
    ("brdf-two-lobes-30", functools.partial(B, 0.05, 1.0, 1.5, 0.05, 0.05, 0.0, 0.6, 0.4), 30.0, "front"),
    ("leaf-J-50", LEAVES["J"], 50.0, "front", 30.0),
    ("leaf-J-20-back", LEAVES["J"], 20.0, "back", 200.0),
]
ALBEDO_IDS = [c[0] for c in ALBEDO_CASES]
_ALBEDO = {c[0]: c for c in ALBEDO_CASES}


def hemisphere_integral(func, sign, n_cos=20, n_phi=80, atol=1e-6, rtol=1e-6):
    """Adaptive Gauss-Legendre quadrature of ``func`` over the hemisphere ``sign * z > 0``."""
    me = np.linspace(0.0, 1.0, n_cos + 1) if sign > 0 else np.linspace(-1.0, 0.0, n_cos + 1)
    pe = np.linspace(0.0, 2.0 * np.pi, n_phi + 1)
    nb = n_cos * n_phi
    return integrate_bins(func, me, pe, lambda est: atol / nb + rtol * est)


@functools.lru_cache(maxsize=None)
def albedo_data(cid):
    """MC means (and standard errors) of the sampling weights split into reflection and
    transmission, the model's quadrature values, and the direct quadrature of f |cos|."""
    _, make, theta, side, *phi = _ALBEDO[cid]
    phi = phi[0] if phi else 0.0
    bsdf = make()
    wi = incidence(theta, side, phi)
    u = np.random.default_rng(seed_of("dht" + cid)).random((N_DHT, 3))
    wo, w, _ = bsdf.sample(wi, u)
    refl = wo[:, 2] * wi[2] > 0.0
    out = {}
    for part, mask in (("R", refl), ("T", ~refl)):
        x = np.where(mask, w, 0.0)
        out[part + "_mc"] = (x.mean(), x.std() / np.sqrt(N_DHT))
        sign = np.sign(wi[2]) if part == "R" else -np.sign(wi[2])
        q = hemisphere_integral(lambda v: bsdf.eval(wi, v) * np.abs(v[:, 2]), sign)
        out[part + "_direct"] = (q.total, q.total_error)
    x = w
    out["A_mc"] = (x.mean(), x.std() / np.sqrt(N_DHT))
    out["A_direct"] = (out["R_direct"][0] + out["T_direct"][0], out["R_direct"][1] + out["T_direct"][1])
    out["R_quad"] = float(bsdf.reflectance(theta, side, phi_i_deg=phi))
    out["T_quad"] = float(bsdf.transmittance(theta, side, phi_i_deg=phi))
    out["A_quad"] = float(bsdf.albedo(theta, side, phi_i_deg=phi))
    if isinstance(bsdf, DualMicrofacetBTDF):
        out["T_quad"] = float(bsdf.dht(theta, side))
    return bsdf, out


def _parts(bsdf):
    """Which albedos a model offers: DHT, reflectance, or leaf albedo (+ parts)."""
    if isinstance(bsdf, DualMicrofacetBTDF):
        return ("T",)
    if isinstance(bsdf, MicrofacetBRDF):
        return ("R",)
    return ("A", "R", "T")


NAMES = {"T": "transmittance (dht)", "R": "reflectance", "A": "albedo"}


@pytest.mark.parametrize("cid", ALBEDO_IDS)
def test_albedo_sampling_vs_model_quadrature(cid):
    """Mean of 1e6 sampling weights vs the model's deterministic quadrature (dht(),
    reflectance(), albedo()): |MC - quad| <= 4 SE + 1e-3."""
    bsdf, d = albedo_data(cid)
    for part in _parts(bsdf):
        m, se = d[part + "_mc"]
        q = d[part + "_quad"]
        assert abs(m - q) <= 4.0 * se + DHT_ALLOWANCE, (
            f"{NAMES[part]}: sampling {m:.6f} +- {se:.1e}, model quadrature {q:.6f}, "
            f"direct quadrature {d[part + '_direct'][0]:.6f}")


@pytest.mark.parametrize("cid", ALBEDO_IDS)
def test_albedo_direct_quadrature_vs_model_quadrature(cid):
    """Independent direct quadrature of f |cos theta_o| over the hemisphere, adaptive in
    (mu, phi) (chi2.integrate_bins, error estimate < 1e-5), vs dht()/reflectance()/albedo()
    within the 1e-3 quadrature allowance."""
    bsdf, d = albedo_data(cid)
    for part in _parts(bsdf):
        v, e = d[part + "_direct"]
        q = d[part + "_quad"]
        assert e < 1e-5
        assert abs(v - q) <= DHT_ALLOWANCE + 3.0 * e, (
            f"{NAMES[part]}: direct quadrature {v:.6f} (+- {e:.1e}), model quadrature {q:.6f}, "
            f"sampling {d[part + '_mc'][0]:.6f} +- {d[part + '_mc'][1]:.1e}")


@pytest.mark.parametrize("cid", ALBEDO_IDS)
def test_albedo_sampling_vs_direct_quadrature(cid):
    """Unbiasedness of the sampler (it reaches everywhere f > 0): mean weight vs the direct
    quadrature of f |cos| within 4 SE + 3x the quadrature's error estimate."""
    bsdf, d = albedo_data(cid)
    for part in _parts(bsdf) + (("R", "T") if isinstance(bsdf, Leaf) else ()):
        m, se = d[part + "_mc"]
        v, e = d[part + "_direct"]
        assert abs(m - v) <= 4.0 * se + 3.0 * e, (
            f"{NAMES[part]}: sampling {m:.6f} +- {se:.1e}, direct quadrature {v:.6f} (+- {e:.1e})")


def test_hero_weights_unbiased_per_band():
    """Hero-band sampling: the mean weight of every band equals that band's albedo (direct
    quadrature of f_b |cos|), for every choice of hero band."""
    bsdf = _multiband_leaf()
    wi = incidence(35.0, "back")
    ref = np.zeros(3)
    err = 0.0
    for sign in (1.0, -1.0):
        for b in range(3):
            q = hemisphere_integral(lambda v: bsdf.eval(wi, v)[:, b] * np.abs(v[:, 2]), sign,
                                    n_cos=10, n_phi=40, atol=1e-5, rtol=1e-5)
            ref[b] += q.total
            err += q.total_error
    for hero in range(3):
        u = np.random.default_rng(seed_of(f"herounb{hero}")).random((N_DHT // 2, 3))
        _, w, _ = bsdf.sample(wi, u, hero=hero)
        m = w.mean(axis=0)
        se = w.std(axis=0) / np.sqrt(u.shape[0])
        assert np.all(np.abs(m - ref) <= 4.0 * se + 3.0 * err), (hero, m, se, ref)


def test_hero_weights_unbiased_when_hero_band_lacks_a_lobe():
    """Band 0 has no diffuse transmission (kL = 0), band 1 has. Hero-wavelength sampling (the
    default, ``hero=None``: hero drawn per sample, band-averaged pdf) must be unbiased for both
    bands, and so must a fixed hero whose pdf covers every band (band 1). A fixed hero 0 cannot
    sample band 1's diffuse lobe, which the docstring of ``sample`` says; the test shows that
    bias is real, so the default matters. Reference: direct quadrature of each band's f|cos|."""
    bsdf = DualMicrofacetBTDF([0.0, 0.2], 1.4, 0.3, 0.5, 1.0)
    wi = incidence(30.0)
    ref = np.array([hemisphere_integral(lambda v: bsdf.eval(wi, v)[:, b] * np.abs(v[:, 2]), -1.0,
                                        n_cos=10, n_phi=40, atol=1e-5, rtol=1e-5).total
                    for b in range(2)])
    for hero in (None, 1, 0):
        u = np.random.default_rng(seed_of(f"herolobe{hero}")).random((N_DHT // 4, 3))
        _, w, _ = bsdf.sample(wi, u, hero=hero)
        m = w.mean(axis=0)
        se = w.std(axis=0) / np.sqrt(u.shape[0])
        ok = np.abs(m - ref) <= 4.0 * se + 1e-4
        if hero == 0:
            assert ok[0] and not ok[1], (m, se, ref)
        else:
            assert np.all(ok), f"hero {hero}: mean weights {m} +- {se}, direct quadrature {ref}"


# --------------------------------------------------------------------------------------------
# 4. reciprocity
# --------------------------------------------------------------------------------------------

RECIPROCITY_BTDFS = [
    (0.1, 1.5, 0.5, 0.5, 0.2),
    (0.003, 1.2, 0.2, 0.2, 0.001),
    (0.6, 2.5, 3.0, 0.8, 4.0),
    (0.05, 1.4, 0.8, 0.0, 0.1),
    (0.05, 1.4, 0.8, 1.0, 0.1),
    (0.0, 1.33, 0.3, 0.7, 1.0),
    (0.0, 2.0, 1.2, 0.35, 0.05),
]
N_RECIP = 20_000


def _hemisphere_dirs(n, sign, rng):
    """Uniform directions on the hemisphere ``sign * z > 0``."""
    return directions(sign * (1.0 - rng.random(n)), 2.0 * np.pi * rng.random(n))


def _pairs(name, sign_i):
    rng = np.random.default_rng(seed_of(name))
    return _hemisphere_dirs(N_RECIP, sign_i, rng), _hemisphere_dirs(N_RECIP, -sign_i, rng)


def _well_conditioned(front, back, eta, c_min=0.01):
    """Pairs (``front.z > 0 > back.z``) where no interface of either slab is met at grazing
    incidence from the air side: the smooth faces (cosines ``front.z``, ``|back.z|``) and the
    rough faces (cosines to the generalized half vectors of leaf-bsdf.md, slab A ``front . hA``,
    slab B ``|back . hB|``) all have cosines above ``c_min``. Near grazing, the Fresnel factor of
    an exit interface is ill-conditioned when computed from the inside cosine (relative rounding
    ~ 1e-16 / c^2), so only there may the two orders differ by more than rounding."""
    ca, cb = _rough_facet_cosines(front, back, eta)
    return ((np.abs(ca) > c_min) & (cb > c_min) & (front[:, 2] > c_min) & (-back[:, 2] > c_min))


def _rough_facet_cosines(front, back, eta):
    """Air-side cosines between light and the generalized half vector of the rough face of each
    slab (leaf-bsdf.md): slab A ``front . hA``, slab B ``|back . hB|``; ``front.z > 0``."""
    s_o = back[:, 0] ** 2 + back[:, 1] ** 2
    d = np.stack([back[:, 0] / eta, back[:, 1] / eta, -np.sqrt(1.0 - s_o / eta ** 2)], axis=1)
    ha = -(front + eta * d)
    ha *= np.sign(ha[:, 2:3]) / np.linalg.norm(ha, axis=1, keepdims=True)
    s_i = front[:, 0] ** 2 + front[:, 1] ** 2
    u = np.stack([front[:, 0] / eta, front[:, 1] / eta, np.sqrt(1.0 - s_i / eta ** 2)], axis=1)
    hb = -(eta * u + back)
    hb *= np.sign(hb[:, 2:3]) / np.linalg.norm(hb, axis=1, keepdims=True)
    return np.einsum("ij,ij->i", front, ha), np.abs(np.einsum("ij,ij->i", back, hb))


@pytest.mark.parametrize("params", RECIPROCITY_BTDFS, ids=[str(p) for p in RECIPROCITY_BTDFS])
def test_btdf_reciprocity_all_pairs(params):
    """f(wi, wo) == f(wo, wi), relative 1e-10, for 2x20000 random pairs (wi front / wo back and
    vice versa). Reference: Helmholtz reciprocity of the model (leaf-bsdf.md).

    Known to fail (at the time of writing) for a few pairs in 1e4, by up to ~1e-8 relative
    (1e-5 when kL = 0): the Fresnel factor of an *exit* interface is computed from the inside
    cosine, ``F(c_in; 1/eta)``, whose ``g^2 = 1/eta^2 - 1 + c_in^2`` cancels catastrophically
    when light leaves near the critical angle (grazing on the air side), so the two orders of
    evaluation disagree there. ``F(c_out; eta)`` with the air-side cosine (``|wo.z|`` at the
    smooth exit, ``|wo . hB|`` at the rough exit) is the same number, well conditioned."""
    bsdf = DualMicrofacetBTDF(*params)
    for sign in (1.0, -1.0):
        wi, wo = _pairs(f"recip{params}{sign}", sign)
        _assert_close(bsdf.eval(wi, wo), bsdf.eval(wo, wi), 1e-10, "f(wi, wo) vs f(wo, wi)")


@pytest.mark.parametrize("params", RECIPROCITY_BTDFS, ids=[str(p) for p in RECIPROCITY_BTDFS])
def test_btdf_reciprocity_well_conditioned(params):
    """As above, and slab by slab (``slab_terms``), on the pairs where no interface is met at
    grazing incidence (every air-side cosine > 0.01, see _well_conditioned): there evaluation is
    well conditioned and reciprocity must hold to rounding."""
    bsdf = DualMicrofacetBTDF(*params)
    eta = max(params[1], 1.0 + 1e-4)
    for sign in (1.0, -1.0):
        wi, wo = _pairs(f"recip{params}{sign}", sign)
        front, back = (wi, wo) if sign > 0 else (wo, wi)
        keep = _well_conditioned(front, back, eta)
        assert np.count_nonzero(keep) > 0.9 * N_RECIP
        a, b = wi[keep], wo[keep]
        _assert_close(bsdf.eval(a, b), bsdf.eval(b, a), 1e-10, "f(wi, wo) vs f(wo, wi)")
        fwd, rev = bsdf.slab_terms(a, b), bsdf.slab_terms(b, a)
        for k, what in enumerate(("f_A", "f_B", "T")):
            _assert_close(fwd[k], rev[k], 1e-10, f"{what}(wi, wo) vs {what}(wo, wi)")


@pytest.mark.parametrize("params", [(0.1, 0.5, 1.5, 0.05), (0.0, 1.0, 2.0, 0.5), (0.5, 0.05, 1.3, 1.0),
                                    (0.05, 0.8, 1.5, 0.05, 0.6), (0.0, 1.0, 2.0, 1.0, 0.1),
                                    (0.4, 0.3, 1.5, 0.2, 0.2, 0.9), (0.1, 0.8, 1.5, 0.05, 0.3, 0.4, 0.7, 0.35)])
def test_brdf_reciprocity(params):
    """BRDF: f(wi, wo) == f(wo, wi) for pairs on the same side (either side), relative 1e-10."""
    bsdf = MicrofacetBRDF(*params)
    for sign in (1.0, -1.0):
        rng = np.random.default_rng(seed_of(f"rbrdf{params}{sign}"))
        wi, wo = _hemisphere_dirs(N_RECIP, sign, rng), _hemisphere_dirs(N_RECIP, sign, rng)
        _assert_close(bsdf.eval(wi, wo), bsdf.eval(wo, wi), 1e-10, "f(wi, wo) vs f(wo, wi)")


@pytest.mark.parametrize("leaf", sorted(LEAVES))
def test_leaf_reciprocity(leaf):
    """Leaf: transmission (opposite sides) and reflection (same side, each side's own BRDF)
    reciprocal, relative 1e-10. Transmission pairs are taken where no interface is grazed
    (see test_btdf_reciprocity_well_conditioned; the all-pairs version is tested for the BTDF)."""
    bsdf = LEAVES[leaf]()
    p = bsdf.params[0]
    for sign in (1.0, -1.0):
        rng = np.random.default_rng(seed_of(f"rleaf{leaf}{sign}"))
        wi, wo = _hemisphere_dirs(N_RECIP, sign, rng), _hemisphere_dirs(N_RECIP, sign, rng)
        _assert_close(bsdf.eval(wi, wo), bsdf.eval(wo, wi), 1e-10, "reflection f(wi, wo) vs f(wo, wi)")
        wi, wo = _pairs(f"rleafT{leaf}{sign}", sign)
        keep = np.ones(N_RECIP, dtype=bool)
        if p[BTDF_SPECULAR] > 0:   # the leaf row: the BTDF's specular flag and its n (kernels/leaf.py)
            front, back = (wi, wo) if sign > 0 else (wo, wi)
            keep = _well_conditioned(front, back, max(p[BTDF_AT + 1], 1.0 + 1e-4))
        a, b = wi[keep], wo[keep]
        _assert_close(bsdf.eval(a, b), bsdf.eval(b, a), 1e-10, "transmission f(wi, wo) vs f(wo, wi)")
