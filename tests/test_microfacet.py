"""Unit tests of the GGX / Smith building blocks in :mod:`canopyrt.bsdf.microfacet`.

Every test compares against a reference that does not use the code under test:

* closed-form identities of the GGX / Smith model (normalisation of ``D``, the projected-area
  identity of Heitz 2014, "Understanding the masking-shadowing function", JCGT 3(2), eq. 5),
  evaluated by quadrature written here (scipy ``quad`` or tensor Gauss-Legendre);
* the textbook formulas of ``canopyrt/bsdf/leaf-bsdf.md`` (``D``, ``Lambda``), evaluated here in
  numpy or in 50-digit ``mpmath`` arithmetic;
* ``scipy.special.beta`` / ``betaln`` for the transmission masking-shadowing;
* the polarised Fresnel amplitudes ``r_s``, ``r_p`` built from Snell's law (Born & Wolf,
  "Principles of Optics", sec. 1.5.2) for the unpolarised reflectance;
* a chi-square goodness-of-fit test of :func:`sample_vndf` against :func:`vndf_pdf` (whose
  formula is itself checked pointwise against the textbook expression);
* Snell's law and the mirror law in vector form for :func:`refract` / :func:`reflect`.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from numba import njit
from scipy import integrate, special, stats

from canopyrt.bsdf import microfacet as mf

EPS = np.finfo(float).eps
mpmath.mp.dps = 50


# --------------------------------------------------------------------------------------------
# independent references (textbook formulas; nothing from canopyrt)
# --------------------------------------------------------------------------------------------

def d_textbook(theta, alpha):
    """GGX D from the design page: 1 / (pi a^2 cos^4 (1 + tan^2 / a^2)^2)."""
    c = np.cos(theta)
    t2 = np.tan(theta) ** 2
    return 1.0 / (np.pi * alpha**2 * c**4 * (1.0 + t2 / alpha**2) ** 2)


def lambda_mp(wx, wy, wz, alpha):
    """Textbook Smith Lambda (-1 + sqrt(1 + a^2 tan^2)) / 2 in 50-digit arithmetic, from the
    exact float inputs (tan^2 = (wx^2 + wy^2) / wz^2)."""
    wx, wy, wz, a = (mpmath.mpf(float(v)) for v in (wx, wy, wz, alpha))
    t2 = (wx * wx + wy * wy) / (wz * wz)
    return (-1 + mpmath.sqrt(1 + a * a * t2)) / 2


def fresnel_sp(ci, eta):
    """Unpolarised Fresnel reflectance (rs^2 + rp^2) / 2 with the transmitted cosine from
    Snell's law sin_t = sin_i / eta (Born & Wolf sec. 1.5.2); 1 under total internal reflection."""
    si = math.sqrt(max(0.0, 1.0 - ci * ci))
    st = si / eta
    if st >= 1.0:
        return 1.0
    ct = math.sqrt(1.0 - st * st)
    rs = (ci - eta * ct) / (ci + eta * ct)
    rp = (eta * ci - ct) / (eta * ci + ct)
    return 0.5 * (rs * rs + rp * rp)


def sph(theta, phi):
    st = np.sin(theta)
    return np.array([st * np.cos(phi), st * np.sin(phi), np.cos(theta)])


def gl_panels(edges, nodes):
    """Composite Gauss-Legendre nodes and weights on the panels given by ``edges``."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    xs, ws = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        xs.append(0.5 * (b - a) * x + 0.5 * (a + b))
        ws.append(0.5 * (b - a) * w)
    return np.concatenate(xs), np.concatenate(ws)


def theta_edges(alpha, extra=()):
    """Panel edges in theta in [0, pi/2] that resolve a GGX lobe of width ~alpha."""
    e = {0.0, math.pi / 2}
    for k in range(-4, 12):
        t = math.atan(alpha * 2.0 ** (k / 2))
        e.add(t)
    for t in extra:
        if 0.0 < t < math.pi / 2:
            e.add(t)
    return np.array(sorted(e))


def visible_halfwidth(theta_h, w):
    """Half-width in azimuth (about w's azimuth) of the set of h at zenith theta_h with w.h > 0.

    w.h = sin(tw) sin(th) cos(dphi) + cos(tw) cos(th) > 0  <=>  cos(dphi) > -cot(tw) cot(th).
    """
    sw = math.hypot(w[0], w[1])
    cw = w[2]
    sh, ch = math.sin(theta_h), math.cos(theta_h)
    if sw * sh == 0.0:
        return math.pi if cw * ch > 0 else 0.0
    x = -cw * ch / (sw * sh)
    return math.acos(min(1.0, max(-1.0, x)))


# jit helpers to loop over the building blocks quickly (they only call the code under test)
@njit(cache=True)
def _d_grid(hx, hy, hz, alpha):
    out = np.empty(hx.shape[0])
    for k in range(hx.shape[0]):
        out[k] = mf.ggx_d(hx[k], hy[k], hz[k], alpha)
    return out


@njit(cache=True)
def _sample_many(wx, wy, wz, alpha, u):
    out = np.empty((u.shape[0], 3))
    for k in range(u.shape[0]):
        h = mf.sample_vndf(wx, wy, wz, alpha, u[k, 0], u[k, 1])
        out[k, 0] = h[0]
        out[k, 1] = h[1]
        out[k, 2] = h[2]
    return out


@njit(cache=True)
def _vndf_pdf_grid(wx, wy, wz, hx, hy, hz, alpha):
    out = np.empty(hx.shape[0])
    for k in range(hx.shape[0]):
        out[k] = mf.vndf_pdf(wx, wy, wz, hx[k], hy[k], hz[k], alpha)
    return out


ALPHAS_D = [0.05, 0.3, 1.0, 3.0]


# --------------------------------------------------------------------------------------------
# GGX D
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("alpha", ALPHAS_D)
def test_ggx_d_normalised(alpha):
    """int D(h) h.z dh = 1 over the hemisphere (the defining normalisation of a microfacet
    distribution), by adaptive scipy quadrature in theta (D is isotropic; isotropy is checked
    in test_ggx_d_matches_textbook)."""
    def integrand(t):
        h = sph(t, 0.3)
        return 2 * math.pi * mf.ggx_d(h[0], h[1], h[2], alpha) * h[2] * math.sin(t)

    val, err = integrate.quad(integrand, 0.0, math.pi / 2, points=[alpha / 4, alpha, 4 * alpha],
                              limit=400, epsabs=0.0, epsrel=1e-12)
    assert err < 1e-9
    assert val == pytest.approx(1.0, abs=1e-8)


@pytest.mark.parametrize("alpha", [1e-4, 0.05, 0.3, 1.0, 3.0, 100.0])
def test_ggx_d_matches_textbook(alpha):
    """Pointwise against the textbook form of the design page, at random azimuths; 0 for h.z <= 0."""
    rng = np.random.default_rng(11)
    theta = np.concatenate([rng.uniform(0, math.pi / 2 - 1e-3, 200), [0.0, 1e-8, 1.5]])
    phi = rng.uniform(0, 2 * math.pi, theta.size)
    h = sph(theta, phi)
    got = _d_grid(h[0], h[1], h[2], alpha)
    np.testing.assert_allclose(got, d_textbook(theta, alpha), rtol=1e-11)
    assert mf.ggx_d(1.0, 0.0, 0.0, alpha) == 0.0
    assert mf.ggx_d(0.6, 0.0, -0.8, alpha) == 0.0
    assert mf.ggx_d(0.0, 0.0, -1.0, alpha) == 0.0


@pytest.mark.parametrize("alpha", ALPHAS_D)
@pytest.mark.parametrize("wdir", [(0.0, 0.0), (0.6, 0.4), (1.2, 2.0), (1.5, -1.0), (1.5607, 0.0)],
                         ids=["normal", "t0.6", "t1.2", "t1.5", "t1.5607"])
def test_visible_normals_projected_area(alpha, wdir):
    """Heitz (2014) eq. 5: int G1(w) max(0, w.h) D(h) dh = w.z for Smith masking.

    Tensor Gauss-Legendre quadrature: panels in theta_h resolving the lobe, and in azimuth only
    over the arc where w.h > 0 (found analytically), so the integrand is smooth."""
    tw, pw = wdir
    w = sph(tw, pw)
    g1 = mf.smith_g1(w[0], w[1], w[2], alpha)
    # the visibility boundary |dphi| = pi or 0 is reached where theta_h = pi/2 - theta_w
    th, wth = gl_panels(theta_edges(alpha, extra=[math.pi / 2 - tw]), 24)
    xg, wg = np.polynomial.legendre.leggauss(64)
    total = 0.0
    for t, wt in zip(th, wth):
        half = visible_halfwidth(t, w)
        if half <= 0.0:
            continue
        phi = pw + half * xg
        hh = sph(np.full_like(phi, t), phi)
        d = _d_grid(hh[0], hh[1], hh[2], alpha)
        wh = np.maximum(0.0, w @ hh)
        total += wt * math.sin(t) * half * np.sum(wg * d * wh)
    assert g1 * total == pytest.approx(w[2], rel=2e-6, abs=1e-12)


# --------------------------------------------------------------------------------------------
# Smith Lambda, G1, G2
# --------------------------------------------------------------------------------------------

LAMBDA_ALPHAS = [1e-4, 0.05, 0.3, 1.0, 3.0, 10.0, 100.0]


@pytest.mark.parametrize("alpha", LAMBDA_ALPHAS)
def test_smith_lambda_textbook(alpha):
    """Against (-1 + sqrt(1 + a^2 tan^2)) / 2: in float64 where that form is accurate
    (x = a^2 tan^2 in [1e-2, 1e250]: cancellation costs < 3 digits), and in 50-digit mpmath
    everywhere down to w.z = 1e-150."""
    wz = np.concatenate([[1.0, 1 - 1e-15, 0.999999, 0.99, 0.9], np.geomspace(0.8, 1e-150, 120)])
    phi = np.linspace(0.1, 6.0, wz.size)
    s = np.sqrt(1.0 - wz * wz)
    wx, wy = s * np.cos(phi), s * np.sin(phi)
    got = np.array([mf.smith_lambda(a, b, c, alpha) for a, b, c in zip(wx, wy, wz)])
    ref = np.array([float(lambda_mp(a, b, c, alpha)) for a, b, c in zip(wx, wy, wz)])
    # exact zero at normal incidence
    assert got[0] == 0.0
    np.testing.assert_allclose(got, ref, rtol=4e-15, atol=0.0)
    x = alpha**2 * (wx**2 + wy**2) / wz**2
    ok = (x > 1e-2) & (x < 1e250)
    naive = (-1.0 + np.sqrt(1.0 + x[ok])) / 2.0
    np.testing.assert_allclose(got[ok], naive, rtol=1e-13)
    # Lambda depends on the polar angle only, and on |w.z| (its own side's normal)
    for a, b, c, g in zip(wx[::10], wy[::10], wz[::10], got[::10]):
        r = math.hypot(a, b)
        assert mf.smith_lambda(r, 0.0, c, alpha) == pytest.approx(g, rel=1e-14)
        assert mf.smith_lambda(a, b, -c, alpha) == g
    g1 = np.array([mf.smith_g1(a, b, c, alpha) for a, b, c in zip(wx, wy, wz)])
    np.testing.assert_allclose(g1, 1.0 / (1.0 + ref), rtol=4e-15)


@pytest.mark.parametrize("alpha", [1e-4, 0.3, 3.0, 10.0])
def test_smith_lambda_grazing_finite_monotone(alpha):
    """Grazing w: Lambda finite, accurate (mpmath textbook) and non-decreasing as w.z falls to
    1e-300 (a non-tangent direction: tan = 1e300 is a finite double); exactly tangent -> inf,
    G1 -> 0 monotonically."""
    wz = np.geomspace(1e-3, 1e-300, 300)
    wx = np.sqrt(1.0 - wz * wz)
    lam = np.array([mf.smith_lambda(a, 0.0, c, alpha) for a, c in zip(wx, wz)])
    g1 = np.array([mf.smith_g1(a, 0.0, c, alpha) for a, c in zip(wx, wz)])
    assert np.all(lam[1:] >= lam[:-1]), "Lambda must not decrease as w.z -> 0"
    assert np.all(g1[1:] <= g1[:-1]), "G1 must not increase as w.z -> 0"
    assert np.all((g1 >= 0.0) & (g1 <= 1.0))
    assert mf.smith_lambda(1.0, 0.0, 0.0, alpha) == math.inf
    assert mf.smith_lambda(0.6, 0.8, 0.0, alpha) == math.inf
    assert mf.smith_g1(1.0, 0.0, 0.0, alpha) == 0.0
    bad = ~np.isfinite(lam)
    assert not bad.any(), (
        f"smith_lambda returns inf for non-tangent directions with w.z <= {wz[bad].max():.3g} "
        f"(alpha={alpha})")
    ref = np.array([float(lambda_mp(a, 0.0, c, alpha)) for a, c in zip(wx, wz)])
    np.testing.assert_allclose(lam, ref, rtol=1e-12)


G2_MODERATE = [0.0, 1e-10, 1e-3, 0.1, 0.5, 1.0, 3.7, 10.0, 55.5, 300.0]


def lgamma_cancellation_bound(p, q):
    """Rounding bound of exp(lgamma(p) + lgamma(q) - lgamma(p + q)) on the log scale: each lgamma
    is good to a few ulps of its magnitude, and the sum cancels."""
    return 8 * EPS * (abs(math.lgamma(p)) + abs(math.lgamma(q)) + abs(math.lgamma(p + q))) + 4 * EPS


def test_g2_transmission_vs_scipy_beta():
    """G2 = Beta(1 + a, 1 + b) (design page), against scipy.special.beta for moderate a, b;
    symmetric, and bounded by min(G1_i, G1_o) = min(1/(1+a), 1/(1+b)) since
    Beta(1+a, 1+b) = int t^a (1-t)^b dt <= int t^a dt."""
    for a in G2_MODERATE:
        for b in G2_MODERATE:
            got = mf.g2_transmission(a, b)
            ref = special.beta(1.0 + a, 1.0 + b)
            tol = lgamma_cancellation_bound(1 + a, 1 + b) + 1e-14
            assert got == pytest.approx(ref, rel=tol), (a, b)
            assert got == mf.g2_transmission(b, a)
            assert 0.0 < got <= min(1 / (1 + a), 1 / (1 + b)) * (1 + 1e-13)
    assert mf.g2_transmission(0.0, 0.0) == pytest.approx(1.0, abs=1e-15)


def test_g2_transmission_large_lambda_no_overflow():
    """Lambda up to 1e12 (grazing): finite, in [0, 1], and log G2 equal to scipy.special.betaln
    within the lgamma rounding bound (plain Gamma would overflow here); exp(betaln) below the
    double range must give 0 (or a subnormal), never NaN; an infinite Lambda gives 0."""
    big = [0.0, 1.0, 3.3, 1e3, 1e6, 1e9, 1e12]
    worst = 0.0
    for a in big:
        for b in big:
            got = mf.g2_transmission(a, b)
            assert math.isfinite(got) and 0.0 <= got <= 1.0, (a, b, got)
            ref = special.betaln(1.0 + a, 1.0 + b)
            if ref < -700.0:
                assert got < 1e-300
                continue
            assert got > 0.0
            err = abs(math.log(got) - ref)
            worst = max(worst, err / max(1.0, abs(ref)))
            assert err <= lgamma_cancellation_bound(1 + a, 1 + b), (a, b, got, math.exp(ref))
    assert mf.g2_transmission(math.inf, 0.5) == 0.0
    assert mf.g2_transmission(0.5, math.inf) == 0.0
    assert mf.g2_transmission(math.inf, math.inf) == 0.0


def test_g2_reflection():
    """Height-correlated reflection G2 = 1 / (1 + Lambda_i + Lambda_o) (design page); 0 when
    either Lambda is infinite."""
    for a in G2_MODERATE + [1e12, 1e300]:
        for b in G2_MODERATE + [1e12]:
            assert mf.g2_reflection(a, b) == pytest.approx(1.0 / (1.0 + a + b), rel=4 * EPS)
    assert mf.g2_reflection(math.inf, 0.0) == 0.0
    assert mf.g2_reflection(0.0, math.inf) == 0.0


# --------------------------------------------------------------------------------------------
# Fresnel
# --------------------------------------------------------------------------------------------

ETAS = [1.0, 1.0 + 1e-9, 1.0001, 1.33, 1.5, 2.5, 4.0, 10.0]


@pytest.mark.parametrize("eta", ETAS + [1 / e for e in ETAS[1:]])
def test_fresnel_normal_incidence(eta):
    """F(1; eta) = ((eta - 1) / (eta + 1))^2 (Born & Wolf)."""
    assert mf.fresnel_dielectric(1.0, eta) == pytest.approx(((eta - 1) / (eta + 1)) ** 2,
                                                            rel=1e-12, abs=1e-17)


def fresnel_sp_mp(ci, eta):
    """fresnel_sp in 50-digit arithmetic from the exact double inputs."""
    ci, eta = mpmath.mpf(float(ci)), mpmath.mpf(float(eta))
    ci = min(ci, mpmath.mpf(1))
    st = mpmath.sqrt(max(0, 1 - ci * ci)) / eta
    if st >= 1:
        return mpmath.mpf(1)
    ct = mpmath.sqrt(1 - st * st)
    rs = (ci - eta * ct) / (ci + eta * ct)
    rp = (eta * ci - ct) / (eta * ci + ct)
    return (rs * rs + rp * rp) / 2


def fresnel_backward_tol(ci, eta, k=8):
    """Tolerance of a backward-stable double evaluation: the spread of the exact F over inputs
    perturbed by k ulps (relative k eps in c and eta), plus k eps of final rounding. F has a
    square-root singularity at the critical angle and near grazing when eta ~ 1, so a fixed
    absolute tolerance would be wrong there; elsewhere this is ~1e-15."""
    f0 = fresnel_sp_mp(ci, eta)
    d = 0
    for sc in (-1, 1):
        for se in (-1, 1):
            c = min(1.0, float(ci) * (1 + sc * k * EPS))
            d = max(d, abs(fresnel_sp_mp(c, float(eta) * (1 + se * k * EPS)) - f0))
    return float(d) + k * EPS


FRESNEL_ETAS = ETAS[1:] + [1 / e for e in ETAS[1:]] + [0.9, 0.75]


@pytest.mark.parametrize("eta", FRESNEL_ETAS)
def test_fresnel_vs_polarised_snell(eta):
    """The design page's closed form equals (rs^2 + rp^2) / 2 from Snell's law (computed here in
    mpmath) at every angle, for entering (eta > 1) and leaving (eta < 1) the denser medium,
    within the backward-stability tolerance; 1 under TIR and at c = 0. In float64 the s/p
    formula gives the same to 1e-12 away from the singular points."""
    ci = np.concatenate([np.linspace(0.0, 1.0, 201), np.geomspace(1e-12, 1e-2, 30)])
    if eta < 1.0:  # dense sampling around the critical cosine
        cc = math.sqrt(1.0 - eta * eta)
        ci = np.concatenate([ci, cc + np.linspace(-1e-3, 1e-3, 41), [cc, np.nextafter(cc, 1)]])
    ci = ci[(ci >= 0) & (ci <= 1)]
    for c in ci:
        got = mf.fresnel_dielectric(c, eta)
        assert 0.0 <= got <= 1.0
        ref = float(fresnel_sp_mp(c, eta))
        assert abs(got - ref) <= fresnel_backward_tol(c, eta), (c, eta, got, ref)
        assert mf.fresnel_dielectric(-c, eta) == got  # uses |c|
        if c > 1e-3 and abs(c * c - (1 - eta * eta)) > 1e-3:
            assert got == pytest.approx(fresnel_sp(c, eta), abs=1e-12)
    assert mf.fresnel_dielectric(0.0, eta) == 1.0


@pytest.mark.parametrize("eta", [0.9, 0.75, 1 / 1.5, 0.5, 0.25])
def test_fresnel_total_internal_reflection(eta):
    """Leaving the denser medium beyond the critical angle, sin_i > eta: F = 1 exactly."""
    cc = math.sqrt(1.0 - eta * eta)
    for c in np.linspace(0.0, cc * (1 - 1e-9), 50):
        assert mf.fresnel_dielectric(c, eta) == 1.0


@pytest.mark.parametrize("eta", [1.0001, 1.33, 1.5, 2.5, 4.0])
def test_fresnel_reciprocity(eta):
    """Stokes reciprocity: F(c_i; eta) = F(c_t; 1/eta) with c_t the refracted cosine
    (c_t^2 = 1 - (1 - c_i^2) / eta^2 from Snell's law). c_t is rounded to double, and the
    leaving side is near its critical angle at grazing c_i, so the tolerance is the
    backward-stability spread of both sides (see fresnel_backward_tol)."""
    for c in np.concatenate([np.linspace(0.0005, 1.0, 120), [1e-6, 1e-9]]):
        ct = math.sqrt(1.0 - (1.0 - c * c) / (eta * eta))
        f_in = mf.fresnel_dielectric(c, eta)
        f_out = mf.fresnel_dielectric(ct, 1 / eta)
        tol = fresnel_backward_tol(c, eta) + fresnel_backward_tol(ct, 1 / eta)
        assert abs(f_in - f_out) <= tol, (c, f_in, f_out, tol)
        if c > 0.05:
            assert f_in == pytest.approx(f_out, abs=1e-12)


# --------------------------------------------------------------------------------------------
# visible-normal sampling
# --------------------------------------------------------------------------------------------

VNDF_ALPHAS = [0.05, 0.4, 2.5]
VNDF_WZ = [1.0, 0.5, 0.05]
VNDF_PHI_W = 0.9


def w_of(wz, phi=VNDF_PHI_W):
    s = math.sqrt(max(0.0, 1 - wz * wz))
    return np.array([s * math.cos(phi), s * math.sin(phi), wz])


@pytest.mark.parametrize("alpha", [1e-4, 0.05, 0.4, 2.5, 30.0])
@pytest.mark.parametrize("wz", [1.0, 0.5, 0.05, 1e-6])
def test_vndf_pdf_formula(alpha, wz):
    """vndf_pdf = G1(w) max(0, w.h) D(h) / w.z (Heitz 2018 eq. 1), with G1 and D from the
    textbook forms (mpmath Lambda, numpy D)."""
    w = w_of(wz)
    rng = np.random.default_rng(5)
    th = rng.uniform(0, math.pi / 2 - 1e-3, 300)
    ph = rng.uniform(0, 2 * math.pi, 300)
    h = sph(th, ph)
    got = _vndf_pdf_grid(w[0], w[1], w[2], h[0], h[1], h[2], alpha)
    g1 = 1.0 / (1.0 + float(lambda_mp(w[0], w[1], w[2], alpha)))
    ref = g1 * np.maximum(0.0, w @ h) * d_textbook(th, alpha) / w[2]
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-300)
    assert mf.vndf_pdf(w[0], w[1], -w[2], h[0, 0], h[1, 0], h[2, 0], alpha) == 0.0


def vndf_bin_probabilities(w, alpha, t_edges, p_edges, nodes=16):
    """Integrate vndf_pdf over bins (theta_h, azimuth relative to w) by Gauss-Legendre, the
    azimuth range clipped to the visible arc w.h > 0 so the integrand is smooth in each cell."""
    pw = math.atan2(w[1], w[0])
    xg, wg = np.polynomial.legendre.leggauss(nodes)
    prob = np.zeros((len(t_edges) - 1, len(p_edges) - 1))
    for i in range(len(t_edges) - 1):
        # split the theta bin where the visibility arc changes character (|dphi| hits 0 or pi)
        sub = [t_edges[i], t_edges[i + 1]]
        tb = math.pi / 2 - math.acos(min(1.0, w[2]))
        if sub[0] < tb < sub[1]:
            sub = [sub[0], tb, sub[1]]
        th, wth = gl_panels(np.array(sub), nodes)
        for t, wt in zip(th, wth):
            half = visible_halfwidth(t, w)
            for j in range(len(p_edges) - 1):
                a, b = max(p_edges[j], -half), min(p_edges[j + 1], half)
                if b <= a:
                    continue
                phi = pw + 0.5 * (b - a) * xg + 0.5 * (a + b)
                hh = sph(np.full_like(phi, t), phi)
                pdf = _vndf_pdf_grid(w[0], w[1], w[2], hh[0], hh[1], hh[2], alpha)
                prob[i, j] += wt * math.sin(t) * 0.5 * (b - a) * np.sum(wg * pdf)
    return prob


@pytest.mark.parametrize("alpha", VNDF_ALPHAS)
@pytest.mark.parametrize("wz", VNDF_WZ)
def test_sample_vndf_chi_square(alpha, wz):
    """Chi-square goodness of fit of 2e5 samples of sample_vndf against vndf_pdf integrated per
    bin (10 theta bins equal in atan(tan(theta)/alpha), 12 azimuth bins; bins expecting < 20
    samples pooled). Threshold p > 1e-3 per case (27 cases, fixed seeds)."""
    w = w_of(wz)
    n = 200_000
    rng = np.random.default_rng(1000 + int(100 * alpha) + int(1000 * wz))
    h = _sample_many(w[0], w[1], w[2], alpha, rng.random((n, 2)))
    t_edges = np.arctan(alpha * np.tan(np.linspace(0, math.pi / 2, 11)))
    t_edges[-1] = math.pi / 2
    p_edges = np.linspace(-math.pi, math.pi, 13)
    prob = vndf_bin_probabilities(w, alpha, t_edges, p_edges)
    assert prob.sum() == pytest.approx(1.0, abs=2e-6)  # the quadrature itself
    th = np.arccos(np.clip(h[:, 2], -1, 1))
    dp = np.angle(np.exp(1j * (np.arctan2(h[:, 1], h[:, 0]) - math.atan2(w[1], w[0]))))
    counts, _, _ = np.histogram2d(th, dp, bins=[t_edges, p_edges])
    assert counts.sum() == n
    exp = (prob / prob.sum() * n).ravel()
    obs = counts.ravel()
    small = exp < 20
    assert obs[exp < 1e-9 * n].sum() <= 2, "samples where the pdf has (almost) no mass"
    e = np.append(exp[~small], exp[small].sum())
    o = np.append(obs[~small], obs[small].sum())
    if e[-1] == 0.0:
        e, o = e[:-1], o[:-1]
    chi2 = np.sum((o - e) ** 2 / e)
    p = stats.chi2.sf(chi2, len(e) - 1)
    assert p > 1e-3, f"chi2={chi2:.1f} for {len(e) - 1} dof (p={p:.2g})"


def test_sample_vndf_properties():
    """Samples are unit vectors with h.z >= 0 and w.h >= 0 (visible), for random, normal and
    grazing w, and at the extreme uniforms u = 0 and u = nextafter(1, 0)."""
    rng = np.random.default_rng(7)
    one = np.nextafter(1.0, 0.0)
    edge = np.array([[0.0, 0.0], [0.0, one], [one, 0.0], [one, one], [0.5, 0.0], [0.0, 0.5],
                     [one, 0.25], [one, 0.5], [one, 0.75], [1e-300, 0.3]])
    for alpha in [1e-4, 0.05, 0.4, 1.0, 2.5, 30.0, 100.0]:
        for wz in [1.0, 0.999999, 0.5, 0.05, 1e-4, 1e-8, 1e-12]:
            for phi in [0.0, 0.9, 3.0]:
                w = w_of(wz, phi)
                u = np.vstack([edge, rng.random((2000, 2))])
                h = _sample_many(w[0], w[1], w[2], alpha, u)
                assert np.all(np.isfinite(h))
                assert np.all(h[:, 2] >= 0.0)
                np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, atol=1e-14)
                wh = h @ w
                assert np.all(wh >= 0.0), (alpha, wz, phi, wh.min())


# --------------------------------------------------------------------------------------------
# refract / reflect
# --------------------------------------------------------------------------------------------

def random_facets_and_dirs(rng, n, max_tilt=1.4):
    """Random facet normals h (h.z > 0) and unit w with w.h > 0 (uniform on h's hemisphere)."""
    h = sph(rng.uniform(0, max_tilt, n), rng.uniform(0, 2 * math.pi, n)).T
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    s = np.sign(np.einsum("ij,ij->i", w, h))
    w *= np.where(s == 0, 1.0, s)[:, None]
    return h, w


@pytest.mark.parametrize("eta", [1.0001, 1.33, 1.5, 4.0, 1 / 1.5, 1 / 1.0001, 0.25])
def test_refract_snell(eta):
    """Snell's law in vector form: the refracted t is unit, on the far side (t.h < 0), coplanar
    with w and h, and its tangential part is -(tangential part of w) / eta, i.e.
    n1 sin(t1) = n2 sin(t2) with n2/n1 = eta. TIR (sin_i > eta) is flagged."""
    rng = np.random.default_rng(3)
    h, w = random_facets_and_dirs(rng, 3000)
    n_tir = 0
    for hv, wv in zip(h, w):
        ok, tx, ty, tz = mf.refract(*wv, *hv, eta)
        ci = float(wv @ hv)
        si = math.sqrt(max(0.0, 1 - ci * ci))
        if si >= eta * (1 + 1e-12):
            assert not ok
            n_tir += 1
            continue
        if si > eta * (1 - 1e-12):
            continue  # within rounding of the critical angle: either answer is right
        assert ok
        t = np.array([tx, ty, tz])
        assert np.linalg.norm(t) == pytest.approx(1.0, abs=1e-13)
        assert t @ hv < 0.0
        assert abs(np.linalg.det(np.array([wv, hv, t]))) < 1e-12  # coplanar
        w_tan = wv - ci * hv
        t_tan = t - (t @ hv) * hv
        np.testing.assert_allclose(t_tan, -w_tan / eta, atol=1e-13)
        st = np.linalg.norm(np.cross(t, hv))
        assert si == pytest.approx(eta * st, abs=1e-12)  # n1 sin t1 = n2 sin t2
    if eta < 1.0:
        assert n_tir > 0
    # normal incidence goes straight through
    ok, tx, ty, tz = mf.refract(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, eta)
    assert ok and (tx, ty) == (0.0, 0.0) and tz == pytest.approx(-1.0, abs=1e-15)


def test_refract_inverse():
    """Refracting back through the same facet returns the original direction (reversibility of
    light paths)."""
    rng = np.random.default_rng(4)
    h, w = random_facets_and_dirs(rng, 500)
    for eta in [1.5, 4.0]:
        for hv, wv in zip(h, w):
            ok, *t = mf.refract(*wv, *hv, eta)
            assert ok
            ok2, *back = mf.refract(*t, *(-hv), 1 / eta)
            assert ok2
            np.testing.assert_allclose(back, wv, atol=1e-12)


def test_reflect_mirror_law():
    """Mirror law: r unit, r.h = w.h, r + w parallel to h, r - w perpendicular to h."""
    rng = np.random.default_rng(6)
    h, w = random_facets_and_dirs(rng, 2000)
    for hv, wv in zip(h, w):
        r = np.array(mf.reflect(*wv, *hv))
        assert np.linalg.norm(r) == pytest.approx(1.0, abs=1e-13)
        assert r @ hv == pytest.approx(wv @ hv, abs=1e-14)
        np.testing.assert_allclose(np.cross(r + wv, hv), 0.0, atol=1e-13)
        assert abs((r - wv) @ hv) < 1e-13
    assert mf.reflect(0.6, 0.0, 0.8, 0.0, 0.0, 1.0) == pytest.approx((-0.6, 0.0, 0.8), abs=1e-16)
