"""The bi-Lambertian leaf with different front and back reflectance: Lambertian(rho, tau, rho_back).

Light arriving on the front (``wi.z > 0``) is reflected with ``rho``, on the back (``wi.z < 0``)
with ``rho_back``; the transmittance ``tau`` is the same both ways. Independent references:

* closed forms: ``f = r / pi`` for reflection (``r`` the lit side's reflectance) and ``tau / pi``
  for transmission, whose hemispherical integrals are ``r`` and ``tau`` exactly; the sampling pdf
  ``p |wo.z| / pi`` with ``p = r / (r + tau)`` (reflection) or ``1 - p`` (transmission);
* the chi-square harness of ``tests/chi2.py`` (the model's ``pdf()`` integrated per bin by
  adaptive quadrature, no sampling code involved) and binomial / Monte Carlo standard errors;
* Helmholtz reciprocity ``f(wi, wo) = f(wo, wi)``;
* the :class:`Leaf` kernel, a separate code path, built from one-sided Lambertian parts;
* for ``rho_back=None``: values produced by the implementation before ``rho_back`` existed
  (commit ff5e50e), stored below as exact hexadecimal floats, and the hand formulas above.
"""

from __future__ import annotations

import os
import sys
import zlib

import numpy as np
import pytest

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:  # make ``from chi2 import ...`` work in every pytest import mode
    sys.path.insert(0, _HERE)

from chi2 import directions, sample_chi2  # noqa: E402

from canopyrt.bsdf import Lambertian, Leaf  # noqa: E402

INV_PI = 1.0 / np.pi  # the kernels' constant (canopyrt.bsdf.microfacet.INV_PI = 1.0 / math.pi)
TWO_SIDED = (0.15, 0.35, 0.55)  # rho (front), tau, rho_back


def seed_of(name):
    """A fixed seed per test case (stable across runs and Python versions)."""
    return zlib.crc32(name.encode())


def hemisphere(n, sign, rng):
    """``n`` random unit vectors on the hemisphere ``sign * z > 0`` (away from the horizon)."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = sign * np.maximum(np.abs(v[:, 2]), 1e-3)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# --------------------------------------------------------------------------------------------
# parameters, properties, repr
# --------------------------------------------------------------------------------------------

def test_parameter_table_and_properties():
    """The kernel row is (rho, tau, rho_back); rho_back defaults to rho; scalars stay scalars."""
    lam = Lambertian(0.2, 0.3, rho_back=0.6)
    assert lam.params.shape == (1, 3)
    np.testing.assert_array_equal(lam.params[0], [0.2, 0.3, 0.6])
    assert (lam.rho, lam.tau, lam.rho_back) == (0.2, 0.3, 0.6)
    assert isinstance(lam.rho_back, float)
    same = Lambertian(0.2, 0.3)
    np.testing.assert_array_equal(same.params[0], [0.2, 0.3, 0.2])
    assert same.rho_back == 0.2
    # a per-band back side makes the model per band; scalars broadcast
    multi = Lambertian(0.2, 0.1, rho_back=[0.3, 0.5])
    assert multi.bands == 2
    np.testing.assert_array_equal(multi.rho, [0.2, 0.2])
    np.testing.assert_array_equal(multi.rho_back, [0.3, 0.5])
    np.testing.assert_array_equal(Lambertian([0.1, 0.4], 0.2).rho_back, [0.1, 0.4])


def test_repr_shows_back_only_when_it_differs():
    assert repr(Lambertian(0.3, 0.2)) == "Lambertian(rho=0.3, tau=0.2)"
    assert repr(Lambertian(0.3, 0.2, rho_back=0.3)) == "Lambertian(rho=0.3, tau=0.2)"
    two = Lambertian(0.3, 0.2, rho_back=0.5)
    assert repr(two) == "Lambertian(rho=0.3, tau=0.2, rho_back=0.5)"
    back = eval(repr(two), {"Lambertian": Lambertian})  # the repr rebuilds the same model
    np.testing.assert_array_equal(back.params, two.params)


# --------------------------------------------------------------------------------------------
# values and energy
# --------------------------------------------------------------------------------------------

def test_eval_pdf_closed_form_each_side():
    """f and pdf against the closed forms, for light on the front and on the back."""
    rho, tau, rho_b = TWO_SIDED
    lam = Lambertian(rho, tau, rho_back=rho_b)
    rng = np.random.default_rng(seed_of("closed-form"))
    for sign, r in ((1.0, rho), (-1.0, rho_b)):
        wi = hemisphere(500, sign, rng)
        same = hemisphere(500, sign, rng)
        other = hemisphere(500, -sign, rng)
        p = r / (r + tau)
        f, pdf = lam.eval_pdf(wi, same)
        np.testing.assert_allclose(f, r * INV_PI, rtol=1e-15)
        np.testing.assert_allclose(pdf, p * np.abs(same[:, 2]) * INV_PI, rtol=1e-15)
        f, pdf = lam.eval_pdf(wi, other)
        np.testing.assert_allclose(f, tau * INV_PI, rtol=1e-15)
        np.testing.assert_allclose(pdf, (1.0 - p) * np.abs(other[:, 2]) * INV_PI, rtol=1e-14)
    # tangent directions scatter nothing
    f, pdf = lam.eval_pdf([1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    assert f[0] == 0.0 and pdf[0] == 0.0


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0])
def test_hemispherical_energy_per_side(theta):
    """Directional reflectance is rho in front and rho_back behind, transmittance tau both ways
    (the closed-form integrals of r/pi and tau/pi; the direction rule integrates a constant
    times |wo.z| to rounding, hence 1e-12 as in test_api.py)."""
    rho, tau, rho_b = TWO_SIDED
    lam = Lambertian(rho, tau, rho_back=rho_b)
    assert lam.reflectance(theta) == pytest.approx(rho, abs=1e-12)
    assert lam.reflectance(theta, side="back") == pytest.approx(rho_b, abs=1e-12)
    assert lam.transmittance(theta) == pytest.approx(tau, abs=1e-12)
    assert lam.transmittance(theta, side="back") == pytest.approx(tau, abs=1e-12)
    assert lam.albedo(theta, side="back") == pytest.approx(rho_b + tau, abs=1e-12)
    assert lam.albedo(theta, side=-1) == pytest.approx(rho_b + tau, abs=1e-12)


def test_hemispherical_energy_per_band_and_bihemispherical():
    """Per band and in the bihemispherical rule (accurate to ~1e-4 by its docstring)."""
    rho = np.array([0.05, 0.3, 0.0])
    tau = np.array([0.4, 0.1, 0.5])
    rho_b = np.array([0.5, 0.02, 0.3])
    lam = Lambertian(rho, tau, rho_back=rho_b)
    np.testing.assert_allclose(lam.reflectance([10.0, 50.0]), np.tile(rho, (2, 1)), atol=1e-12)
    np.testing.assert_allclose(lam.reflectance([10.0, 50.0], side="back"), np.tile(rho_b, (2, 1)),
                               atol=1e-12)
    np.testing.assert_allclose(lam.transmittance(25.0, side="back"), tau, atol=1e-12)
    rf, tf = lam.bihemispherical("front")
    rb, tb = lam.bihemispherical("back")
    for got, want in ((rf, rho), (rb, rho_b), (tf, tau), (tb, tau)):
        np.testing.assert_allclose(got, want, atol=1e-4)


def test_sampled_energy_hero_wavelength_per_band():
    """Hero-wavelength sampling (hero=None) of a two-sided per-band model: the mean weight of
    reflected / transmitted samples is each band's rho (rho_back) and tau, within 4 standard
    errors of the Monte Carlo mean (the standard error estimated from the samples)."""
    rho = np.array([0.05, 0.3, 0.0])
    tau = np.array([0.4, 0.1, 0.5])
    rho_b = np.array([0.5, 0.02, 0.3])
    lam = Lambertian(rho, tau, rho_back=rho_b)
    n = 200_000
    for sign, r in ((1.0, rho), (-1.0, rho_b)):
        wi = directions(0.6 * sign, 0.3)
        wo, w, pdf = lam.sample(wi, np.random.default_rng(seed_of(f"hero{sign}")).random((n, 3)))
        assert np.all(pdf > 0.0)
        refl = np.where((wo[:, 2] * sign > 0.0)[:, None], w, 0.0)
        tran = w - refl
        for est, want in ((refl, r), (tran, tau)):
            se = est.std(axis=0) / np.sqrt(n)
            assert np.all(np.abs(est.mean(axis=0) - want) <= 4.0 * se + 1e-15), (est.mean(axis=0), want)


# --------------------------------------------------------------------------------------------
# sampling: chi-square from both sides
# --------------------------------------------------------------------------------------------

# (id, (rho, tau, rho_back), wi.z, phi_i [deg], hero)
CHI2_CASES = [
    ("front", TWO_SIDED, 0.7, 30.0, 0),
    ("back", TWO_SIDED, -0.5, 200.0, 0),
    ("back-grazing", TWO_SIDED, -0.02, 75.0, 0),
    ("front-transmits-only", (0.0, 0.4, 0.5), 0.6, 0.0, 0),
    ("back-per-band-hero0", ([0.1, 0.5], [0.4, 0.1], [0.5, 0.05]), -0.8, 10.0, 0),
    ("back-per-band-hero1", ([0.1, 0.5], [0.4, 0.1], [0.5, 0.05]), -0.8, 10.0, 1),
]
N_CHI2 = 1_000_000
FAMILY_ALPHA = 0.01
P_MIN = 1.0 - (1.0 - FAMILY_ALPHA) ** (1.0 / len(CHI2_CASES))  # Sidak, as in test_sampling.py


@pytest.mark.parametrize("cid,params,mu,phi,hero", CHI2_CASES, ids=[c[0] for c in CHI2_CASES])
def test_chi2_two_sided(cid, params, mu, phi, hero):
    """1e6 samples vs the pdf integrated per bin (chi2.py; p > P_MIN, family-wise 0.01); the
    reflected fraction is r / (r + tau) of the lit side within 4 binomial sigma; every weight
    is f |wo.z| / pdf = r + tau exactly (closed form)."""
    rho, tau, rho_b = (np.atleast_1d(np.asarray(x, dtype=float)) for x in params)
    lam = Lambertian(*params[:2], rho_back=params[2])
    wi = directions(mu, np.radians(phi))
    res, wo, w, pdf = sample_chi2(lam, wi, n=N_CHI2, seed=seed_of(cid), hero=hero, n_cos=40, n_phi=80)
    assert res.impossible == 0, res.report()
    assert res.integral_ok, res.report()
    assert res.pvalue > P_MIN, res.report()
    r = (rho if mu > 0 else rho_b) * np.ones_like(tau)
    p = r[hero] / (r[hero] + tau[hero])
    frac = np.count_nonzero(wo[:, 2] * mu > 0.0) / N_CHI2
    assert abs(frac - p) <= 4.0 * np.sqrt(max(p * (1.0 - p), 1.0 / N_CHI2) / N_CHI2) + 1e-12
    w = w.reshape(N_CHI2, -1)
    f, pf = lam.eval_pdf(wi, wo)
    np.testing.assert_allclose(np.reshape(pf, (N_CHI2, -1))[:, hero], pdf, rtol=1e-12)
    # the hero band's weight is r + tau whichever lobe was sampled
    np.testing.assert_allclose(w[:, hero], r[hero] + tau[hero], rtol=1e-12)
    np.testing.assert_allclose(w, np.reshape(f, w.shape) * np.abs(wo[:, 2:]) / pdf[:, None], rtol=1e-12)


def test_kernel_lobe_probs_follow_lit_side():
    """dispatch.lobe_probs (what the tracer and the sampling-space albedo rule use to split
    lobes) gives r / (r + tau) of the lit side; the sampling-space rule built on it integrates
    each side's reflectance and the transmittance exactly (the weight r + tau is constant)."""
    from canopyrt.bsdf.kernels import albedo, dispatch

    rho, tau, rho_b = TWO_SIDED
    lam = Lambertian(rho, tau, rho_back=rho_b)
    P = np.ascontiguousarray(lam.params)
    xs, ws = albedo.gauss_legendre_01(8)
    for wiz, r in ((0.6, rho), (-0.6, rho_b)):
        probs = dispatch.lobe_probs(dispatch.LAMBERTIAN, P, 0, 0.8, 0.0, wiz)
        np.testing.assert_allclose(probs, (r / (r + tau), tau / (r + tau), 0.0, 0.0, 0.0, 0.0), rtol=1e-15)
        refl, tran = albedo._sampling_space(dispatch.LAMBERTIAN, P, 0, 0.8, 0.0, wiz, xs, ws)
        assert refl == pytest.approx(r, rel=1e-13) and tran == pytest.approx(tau, rel=1e-13)


# --------------------------------------------------------------------------------------------
# reciprocity and agreement with the Leaf kernel
# --------------------------------------------------------------------------------------------

def test_reciprocity():
    """f(wi, wo) == f(wo, wi) exactly: reflection pairs share one side (so one reflectance) on
    either side, and transmission is tau / pi both ways."""
    lam = Lambertian(*TWO_SIDED[:2], rho_back=TWO_SIDED[2])
    rng = np.random.default_rng(seed_of("reciprocity"))
    for s_in, s_out in ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)):
        a, b = hemisphere(2000, s_in, rng), hemisphere(2000, s_out, rng)
        np.testing.assert_array_equal(lam.eval(a, b), lam.eval(b, a))
    a, b = hemisphere(10, -1.0, rng), hemisphere(10, -1.0, rng)
    np.testing.assert_allclose(lam.eval(b, a), TWO_SIDED[2] * INV_PI, rtol=1e-15)


def test_agrees_with_leaf_of_one_sided_parts():
    """A Leaf with Lambertian front rho, back rho_back and Lambertian transmittance tau (the leaf
    kernel: lit-side BRDF with ks = 0, diffuse BTDF) has the same f, from both sides."""
    rho, tau, rho_b = [0.05, 0.3], [0.4, 0.2], [0.25, 0.1]
    lam = Lambertian(rho, tau, rho_back=rho_b)
    leaf = Leaf(Lambertian(rho), Lambertian(rho_b), Lambertian(0.0, tau))
    rng = np.random.default_rng(seed_of("leaf"))
    for s_in, s_out in ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0)):
        a, b = hemisphere(1000, s_in, rng), hemisphere(1000, s_out, rng)
        np.testing.assert_allclose(lam.eval(a, b), leaf.eval(a, b), rtol=1e-12)
    # and the leaf's matched twin carries the same per-side values as this model's albedos
    twin = leaf.matched_lambertian()
    np.testing.assert_allclose(twin.front.rho, lam.reflectance(0.0), atol=1e-4)
    np.testing.assert_allclose(twin.back.rho, lam.reflectance(0.0, side="back"), atol=1e-4)
    np.testing.assert_allclose(twin.btdf.tau, lam.transmittance(0.0, side="back"), atol=1e-4)


# --------------------------------------------------------------------------------------------
# rho_back=None: unchanged, bit for bit
# --------------------------------------------------------------------------------------------

WI = np.array([[0.6, 0.0, 0.8], [0.0, 0.6, -0.8], [0.48, -0.6, 0.64]])
WO = np.array([[0.0, 0.0, 1.0], [0.8, 0.0, -0.6], [-0.36, 0.48, -0.8]])
U = np.array([[0.1, 0.25, 0.7], [0.75, 0.5, 0.125], [0.55, 0.9, 0.3]])

# Lambertian(0.3, 0.2) at (WI, WO, U), as computed at commit ff5e50e (before rho_back)
PINNED = {
    "f": ["0x1.8723a1d588a37p-4", "0x1.8723a1d588a37p-4", "0x1.04c26be3b06cfp-4"],
    "pdf": ["0x1.8723a1d588a37p-3", "0x1.d55df566a3f75p-4", "0x1.a1371305e714cp-4"],
    "wo": ["-0x1.3c6ef372fe952p-3", "-0x1.e6f0e134454ffp-2", "0x1.bb67ae8584caap-1",
           "0x1.0000000000001p-1", "0x1.0000000000000p-1", "0x1.6a09e667f3bcdp-1",
           "-0x1.2c31f1008a2e6p-2", "0x1.cdf3e656cf7edp-1", "0x1.43d136248490ep-2"],
    "weight": ["0x1.0000000000000p-1", "0x1.fffffffffffffp-2", "0x1.0000000000001p-1"],
    "sample_pdf": ["0x1.52bc89846c618p-3", "0x1.70c5021651e82p-4", "0x1.eec19c00da6c4p-5"],
}
# Lambertian([0.05, 0.3, 0.5], [0.02, 0.25, 0.45]) sampled with hero=None at (WI, U)
PINNED_BANDS = {
    "weight": ["0x1.57ff879cc6375p-4", "0x1.01ffa5b594a99p-1", "0x1.adff6983f7c54p-1",
               "0x1.57ff879cc6375p-4", "0x1.01ffa5b594a98p-1", "0x1.adff6983f7c53p-1",
               "0x1.94e5279382e80p-5", "0x1.3c5306eb3e453p-1", "0x1.1cb11fd3b80b1p+0"],
    "sample_pdf": ["0x1.501cc68338f8ap-3", "0x1.126f43d3fa8c5p-3", "0x1.4dab93bb483d5p-5"],
}


def _hex(values):
    return np.array([float.fromhex(v) for v in values])


def test_default_back_matches_previous_implementation_bitwise():
    """rho_back=None reproduces the one-sided model's stored values exactly, and so does
    rho_back=rho; f and pdf also equal the hand formulas evaluated in the same order."""
    for lam in (Lambertian(0.3, 0.2), Lambertian(0.3, 0.2, rho_back=0.3)):
        f, pdf = lam.eval_pdf(WI, WO)
        np.testing.assert_array_equal(f, _hex(PINNED["f"]))
        np.testing.assert_array_equal(pdf, _hex(PINNED["pdf"]))
        wo, w, spdf = lam.sample(WI, U)
        np.testing.assert_array_equal(wo.ravel(), _hex(PINNED["wo"]))
        np.testing.assert_array_equal(w, _hex(PINNED["weight"]))
        np.testing.assert_array_equal(spdf, _hex(PINNED["sample_pdf"]))
    # by hand: f = rho/pi (same side as wi) or tau/pi, pdf = p |wo.z| / pi, p = rho / (rho + tau)
    p = 0.3 / (0.3 + 0.2)
    same = WI[:, 2] * WO[:, 2] > 0.0
    c = np.abs(WO[:, 2]) * INV_PI
    np.testing.assert_array_equal(f, np.where(same, 0.3 * INV_PI, 0.2 * INV_PI))
    np.testing.assert_array_equal(pdf, np.where(same, p * c, (1.0 - p) * c))
    multi = (Lambertian([0.05, 0.3, 0.5], [0.02, 0.25, 0.45]),
             Lambertian([0.05, 0.3, 0.5], [0.02, 0.25, 0.45], rho_back=[0.05, 0.3, 0.5]))
    for lam in multi:
        _, w, spdf = lam.sample(WI, U)
        np.testing.assert_array_equal(w.ravel(), _hex(PINNED_BANDS["weight"]))
        np.testing.assert_array_equal(spdf, _hex(PINNED_BANDS["sample_pdf"]))


def test_default_back_equals_explicit_back_everywhere():
    """Lambertian(rho, tau) and Lambertian(rho, tau, rho_back=rho): identical eval, pdf, sample
    (every hero mode) and albedos, bit for bit, on random directions from both sides."""
    rho, tau = [0.05, 0.3, 0.0, 0.6], [0.02, 0.25, 0.4, 0.0]
    a, b = Lambertian(rho, tau), Lambertian(rho, tau, rho_back=rho)
    rng = np.random.default_rng(seed_of("default"))
    v = rng.normal(size=(4000, 3))
    wi = v / np.linalg.norm(v, axis=1, keepdims=True)
    v = rng.normal(size=(4000, 3))
    wo = v / np.linalg.norm(v, axis=1, keepdims=True)
    u = rng.random((4000, 3))
    for x, y in zip(a.eval_pdf(wi, wo), b.eval_pdf(wi, wo)):
        np.testing.assert_array_equal(x, y)
    for hero in (None, 0, 3):
        for x, y in zip(a.sample(wi, u, hero=hero), b.sample(wi, u, hero=hero)):
            np.testing.assert_array_equal(x, y)
    for side in ("front", "back"):
        np.testing.assert_array_equal(a.albedo([0.0, 45.0, 85.0], side), b.albedo([0.0, 45.0, 85.0], side))


# --------------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------------

def test_back_albedo_above_one_names_band_and_values():
    with pytest.raises(ValueError, match=r"^rho_back \+ tau = 1\.1 > 1 in band 0 \(rho_back=0\.6, "
                                         r"tau=0\.5\).*lower rho_back or tau"):
        Lambertian(0.3, 0.5, rho_back=0.6)
    with pytest.raises(ValueError, match=r"^rho_back \+ tau = 1\.1 > 1 in band 1 "):
        Lambertian([0.2, 0.3], [0.3, 0.4], rho_back=[0.5, 0.7])
    # a bad front side is reported as such, whatever the back
    with pytest.raises(ValueError, match=r"^rho \+ tau = 1\.1 > 1 in band 0"):
        Lambertian(0.6, 0.5, rho_back=0.1)
    # exactly 1 is allowed (no absorption)
    Lambertian(0.25, 0.5, rho_back=0.5)


@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan")])
def test_bad_back_reflectance(value):
    with pytest.raises(ValueError, match=r"^rho_back = .* is outside its allowed range \[0\.0, 1\.0\]"):
        Lambertian(0.2, 0.1, rho_back=value)


def test_back_band_count_mismatch():
    with pytest.raises(ValueError, match=r"band counts disagree"):
        Lambertian([0.1, 0.2], [0.1, 0.2], rho_back=[0.1, 0.2, 0.3])


def test_leaf_refuses_two_sided_lambertian_parts():
    """A Leaf takes one reflectance per side argument; a part carrying its own rho_back (or a
    reflectance in the btdf) would be silently half-used, so it is refused with a message."""
    from canopyrt.bsdf import Leaf
    with pytest.raises(ValueError, match="has a separate rho_back"):
        Leaf(Lambertian(0.3, rho_back=0.5), None, Lambertian(0.0, 0.4))
    with pytest.raises(ValueError, match="btdf is a transmission model"):
        Leaf(Lambertian(0.3), None, Lambertian(0.0, 0.4, rho_back=0.2))
