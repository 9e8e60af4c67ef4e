"""Leaf angle distributions (canopyrt.geometry.lad) against independent references.

References used here:

* densities: the de Wit (1965) formulas written out in this file, and ``scipy.stats.beta`` for
  the Goel & Strebel (1984) beta distribution (``x = 2 theta / pi`` follows Beta(nu, mu));
  normalisation and CDFs by ``scipy.integrate.quad`` of those densities.
* G-function: the tabulated values for the de Wit distributions (Ross 1981, "The radiation
  regime and architecture of plant stands"; 4 decimals), the closed forms ``G(0) = E[cos theta_L]`` and
  ``G(pi/2) = (2/pi) E[sin theta_L]`` worked out for the de Wit densities, spherical ``G = 1/2``,
  and a brute-force double integral of ``|n . v|`` over leaf normals (quadrature over azimuth
  with no use of Ross's closed-form kernel).
* the identity ``integral_0^{pi/2} G(t) sin t dt = 1/2`` that every LAD satisfies (Ross 1981).
* sampling: Kolmogorov-Smirnov tests against the CDF (p > 0.001 at fixed seeds) and the
  Monte Carlo standard error of mean ``|n . v|`` against ``G``.
* Goel & Strebel's beta parameters of the de Wit types are method-of-moments fits: recomputed
  here from the de Wit densities, they must agree to the published rounding.
"""

import numpy as np
import pytest
from scipy import integrate, special, stats

from canopyrt.geometry.lad import LAD_NAMES, LeafAngleDistribution, make_lad, projection_kernel

HALF_PI = np.pi / 2

DE_WIT = {  # de Wit (1965), written independently of the module
    "planophile": lambda t: 2 / np.pi * (1 + np.cos(2 * t)),
    "erectophile": lambda t: 2 / np.pi * (1 - np.cos(2 * t)),
    "plagiophile": lambda t: 2 / np.pi * (1 - np.cos(4 * t)),
    "extremophile": lambda t: 2 / np.pi * (1 + np.cos(4 * t)),
    "uniform": lambda t: np.full_like(np.asarray(t, dtype=float), 2 / np.pi),
    "spherical": np.sin,
}

GOEL_STREBEL = {  # published (mu, nu) of the de Wit types, Goel & Strebel (1984)
    "planophile": (2.770, 1.172),
    "erectophile": (1.172, 2.770),
    "plagiophile": (3.326, 3.326),
    "extremophile": (0.433, 0.433),
    "uniform": (1.0, 1.0),
    "spherical": (1.101, 1.930),
}

# (mu, nu): a published fit, singular ends, and a narrow peak
BETAS = [(2.770, 1.172), (0.433, 0.433), (0.3, 5.0), (4.0, 0.6), (50.0, 50.0)]

PUBLISHED_G = {  # tabulated G (Ross 1981) at 0, 30, 60, 90 deg (4 decimals)
    "planophile": (0.8488, 0.7381, 0.4729, 0.2702),
    "erectophile": (0.4244, 0.4514, 0.5088, 0.5404),
    "uniform": (0.6366, 0.5947, 0.4908, 0.4053),
    "spherical": (0.5, 0.5, 0.5, 0.5),
}


def all_lads():
    lads = [make_lad(n) for n in LAD_NAMES if n != "beta"]
    return lads + [make_lad("beta", mu=m, nu=n) for m, n in BETAS]


def continuous_lads():
    return [lad for lad in all_lads() if not lad.is_delta]


def lad_id(lad):
    return repr(lad).replace("LeafAngleDistribution", "")


def reference_pdf(lad):
    """The density from the formulas above / scipy.stats, independent of the module."""
    if lad.name == "beta":
        mu, nu = lad.params["mu"], lad.params["nu"]
        return lambda t: stats.beta.pdf(np.asarray(t) / HALF_PI, nu, mu) / HALF_PI
    return DE_WIT[lad.name]


def beta_quad(lad, f, a=0.0, b=HALF_PI):
    """integral_a^b g(t) f(t) dt by adaptive quadrature of the reference density; over the full
    interval, a beta density with an infinite end (mu or nu < 1) goes through QUADPACK's
    algebraic-singularity weight instead."""
    if lad.name == "beta" and a == 0.0 and b == HALF_PI:
        mu, nu = lad.params["mu"], lad.params["nu"]
        if min(mu, nu) < 1.0:
            val = integrate.quad(lambda x: f(x * HALF_PI), 0.0, 1.0, weight="alg",
                                 wvar=(nu - 1.0, mu - 1.0), epsabs=0.0, epsrel=1e-12,
                                 limit=400)[0]
            return val / special.beta(mu, nu)
    g = reference_pdf(lad)
    return integrate.quad(lambda t: g(t) * f(t), a, b, epsabs=1e-13, epsrel=1e-13, limit=400)[0]


# --------------------------------------------------------------------------- densities, CDF

@pytest.mark.parametrize("lad", continuous_lads(), ids=lad_id)
def test_pdf_matches_reference_and_integrates_to_one(lad):
    t = np.linspace(0.01, HALF_PI - 0.01, 57)
    np.testing.assert_allclose(lad.pdf(t), reference_pdf(lad)(t), rtol=1e-12, atol=1e-14)
    # two halves, so that each has at most one (integrable) endpoint singularity
    total = sum(integrate.quad(lad.pdf, a, b, epsabs=1e-9, epsrel=1e-9, limit=400)[0]
                for a, b in ((0.0, HALF_PI / 2), (HALF_PI / 2, HALF_PI)))
    assert abs(total - 1.0) < 1e-8
    assert lad.pdf(-0.1) == 0.0 and lad.pdf(HALF_PI + 0.1) == 0.0


@pytest.mark.parametrize("lad", continuous_lads(), ids=lad_id)
def test_cdf_is_the_integral_of_the_density(lad):
    t = np.linspace(0.0, HALF_PI, 23)
    if lad.name == "beta":  # regularised incomplete beta (scipy), x ~ Beta(nu, mu)
        ref = special.betainc(lad.params["nu"], lad.params["mu"], t / HALF_PI)
    else:
        ref = np.array([beta_quad(lad, lambda x: 1.0, 0.0, tt) for tt in t])
    np.testing.assert_allclose(lad.cdf(t), ref, atol=1e-12)
    assert lad.cdf(-1.0) == 0.0 and lad.cdf(2.0) == 1.0


def test_deltas_have_step_cdfs_and_no_density():
    h, v = make_lad("horizontal"), make_lad("vertical")
    np.testing.assert_array_equal(h.cdf([-1e-9, 0.0, 0.3, HALF_PI]), [0, 1, 1, 1])
    np.testing.assert_array_equal(v.cdf([0.0, 1.0, HALF_PI - 1e-9, HALF_PI]), [0, 0, 0, 1])
    for lad in (h, v):
        with pytest.raises(ValueError, match="delta"):
            lad.pdf(0.3)


@pytest.mark.parametrize("lad", all_lads(), ids=lad_id)
def test_mean_tilt(lad):
    """Closed forms against the integral of theta g(theta) (or the delta's angle)."""
    if lad.is_delta:
        ref = 0.0 if lad.name == "horizontal" else HALF_PI
    else:
        ref = beta_quad(lad, lambda t: t)
    assert lad.mean_tilt() == pytest.approx(ref, abs=1e-10)


# --------------------------------------------------------------------------- G-function

def test_projection_kernel_against_azimuth_quadrature():
    """psi = mean over leaf azimuth of |cos| between view and normal, integrated numerically."""
    rng = np.random.default_rng(3)
    tv = np.concatenate([[0.0, HALF_PI, 0.3, 1.2], rng.uniform(0, np.pi, 20)])
    tl = np.concatenate([[0.7, 0.4, HALF_PI - 0.3, 0.0], rng.uniform(0, HALF_PI, 20)])
    got = projection_kernel(tv, tl)
    for a, b, g in zip(tv, tl, got):
        c, s = np.cos(a) * np.cos(b), np.sin(a) * np.sin(b)
        kink = [np.arccos(-c / s)] if abs(s) > abs(c) else None
        f = lambda p: abs(c + s * np.cos(p))  # noqa: E731
        ref = integrate.quad(f, 0.0, np.pi, points=kink, limit=200, epsabs=1e-13,
                             epsrel=1e-13)[0] / np.pi
        assert g == pytest.approx(ref, abs=1e-11)
    # psi is symmetric in its two angles and in theta_v -> pi - theta_v
    np.testing.assert_allclose(projection_kernel(tl, tv[:24] % HALF_PI),
                               projection_kernel(tv[:24] % HALF_PI, tl), atol=1e-15)
    np.testing.assert_allclose(projection_kernel(np.pi - tv, tl), got, atol=1e-15)


@pytest.mark.parametrize("name", sorted(PUBLISHED_G))
def test_G_published_values(name):
    got = make_lad(name).G(np.radians([0.0, 30.0, 60.0, 90.0]))
    np.testing.assert_allclose(got, PUBLISHED_G[name], atol=5e-5 + 1e-9)  # 4-decimal rounding


def test_G_closed_forms():
    """G(0) = E[cos], G(90 deg) = (2/pi) E[sin]: integrals of the de Wit densities by hand."""
    cases = {
        "planophile": (8 / (3 * np.pi), 8 / (3 * np.pi ** 2)),
        "erectophile": (4 / (3 * np.pi), 16 / (3 * np.pi ** 2)),
        "uniform": (2 / np.pi, 4 / np.pi ** 2),
        "spherical": (0.5, 0.5),
    }
    for name, (g0, g90) in cases.items():
        got = make_lad(name).G([0.0, HALF_PI])
        np.testing.assert_allclose(got, [g0, g90], atol=1e-12)
    t = np.linspace(0.0, np.pi, 37)
    np.testing.assert_allclose(make_lad("spherical").G(t), 0.5, atol=1e-10)
    np.testing.assert_allclose(make_lad("horizontal").G(t), np.abs(np.cos(t)), atol=1e-15)
    np.testing.assert_allclose(make_lad("vertical").G(t), 2 / np.pi * np.sin(t), atol=1e-15)


def brute_force_G(lad, tv):
    """integral of g(theta_L) x (azimuth mean of |n . v|): nested quadrature, no closed form."""
    def inner(t):
        a, b = np.cos(tv) * np.cos(t), np.sin(tv) * np.sin(t)
        pts = [np.arccos(-a / b)] if b > a else None
        return integrate.quad(lambda p: abs(a + b * np.cos(p)), 0.0, np.pi, points=pts,
                              epsabs=1e-13, epsrel=1e-13, limit=200)[0] / np.pi
    if lad.name == "beta":
        return beta_quad(lad, inner)
    kink = [HALF_PI - tv] if 0.0 < tv < HALF_PI else None
    g = reference_pdf(lad)
    return integrate.quad(lambda t: g(t) * inner(t), 0.0, HALF_PI, points=kink, epsabs=1e-12,
                          epsrel=1e-12, limit=200)[0]


@pytest.mark.parametrize("lad", [make_lad("plagiophile"), make_lad("extremophile"),
                                 make_lad("beta", mu=0.433, nu=0.433),
                                 make_lad("beta", mu=0.3, nu=5.0),
                                 make_lad("beta", mu=50.0, nu=50.0)], ids=lad_id)
def test_G_against_brute_force(lad):
    tv = np.radians([0.0, 11.0, 45.0, 73.0, 89.5])
    got = lad.G(tv)
    ref = [brute_force_G(lad, t) for t in tv]
    np.testing.assert_allclose(got, ref, atol=1e-7)  # the module promises 1e-6


@pytest.mark.parametrize("lad", all_lads(), ids=lad_id)
def test_G_normalisation_identity(lad):
    """integral_0^{pi/2} G(t) sin t dt = 1/2 for every LAD (mean projection over a hemisphere)."""
    val = integrate.quad(lambda t: lad.G(t) * np.sin(t), 0.0, HALF_PI, epsabs=1e-12,
                         epsrel=1e-12, limit=200)[0]
    assert val == pytest.approx(0.5, abs=1e-7)


def test_G_shape_follows_input():
    lad = make_lad("beta", mu=2.0, nu=3.0)
    assert np.shape(lad.G(0.3)) == ()
    t = np.linspace(0, 1, 6).reshape(2, 3)
    out = lad.G(t)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out.ravel(), lad.G(t.ravel()), atol=0)


# --------------------------------------------------------------------------- sampling

N_SAMPLES = 20000


@pytest.mark.parametrize("lad", continuous_lads(), ids=lad_id)
def test_sampled_zeniths_follow_the_cdf(lad):
    x = lad.sample(N_SAMPLES, np.random.default_rng(20240501))
    assert x.shape == (N_SAMPLES,) and x.dtype == np.float64
    assert np.all((x >= 0) & (x <= HALF_PI))
    assert stats.kstest(x, lad.cdf).pvalue > 1e-3


def test_ks_test_has_power():
    """The KS check above can fail: planophile samples are rejected against erectophile."""
    x = make_lad("planophile").sample(N_SAMPLES, np.random.default_rng(5))
    assert stats.kstest(x, make_lad("erectophile").cdf).pvalue < 1e-10
    x = make_lad("beta", mu=2.77, nu=1.172).sample(N_SAMPLES, np.random.default_rng(5))
    assert stats.kstest(x, make_lad("beta", mu=1.172, nu=2.77).cdf).pvalue < 1e-10


def test_sampling_is_deterministic_for_a_seed():
    lad = make_lad("extremophile")
    a = lad.sample_normals(100, np.random.default_rng(9))
    b = lad.sample_normals(100, np.random.default_rng(9))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("lad", all_lads(), ids=lad_id)
def test_sampled_normals_reproduce_G(lad):
    """Mean |n . v| over sampled normals estimates G(theta_v): within 4 standard errors."""
    n = lad.sample_normals(N_SAMPLES, np.random.default_rng(77))
    assert n.shape == (N_SAMPLES, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-14)
    assert np.all(n[:, 2] >= 0.0)
    phi = np.arctan2(n[:, 1], n[:, 0]) % (2 * np.pi)
    if lad.name != "horizontal":  # azimuth is undefined for vertical normals
        assert stats.kstest(phi / (2 * np.pi), "uniform").pvalue > 1e-3
    for tv, pv in ((0.0, 0.0), (0.5, 1.0), (1.1, 4.0), (HALF_PI, 2.5)):
        v = np.array([np.sin(tv) * np.cos(pv), np.sin(tv) * np.sin(pv), np.cos(tv)])
        proj = np.abs(n @ v)
        se = proj.std(ddof=1) / np.sqrt(N_SAMPLES)
        assert abs(proj.mean() - lad.G(tv)) <= 4 * se + 1e-12


# --------------------------------------------------------------------------- Goel & Strebel

@pytest.mark.parametrize("name", sorted(GOEL_STREBEL))
def test_goel_strebel_parameters_are_moment_fits(name):
    """Method of moments on t = 2 theta / pi of the de Wit density reproduces the published
    (mu, nu) to their rounding (3 decimals, from means and SDs rounded in degrees: 1e-3)."""
    g = DE_WIT[name]
    m1 = integrate.quad(lambda t: t / HALF_PI * g(t), 0, HALF_PI, epsabs=1e-13)[0]
    m2 = integrate.quad(lambda t: (t / HALF_PI) ** 2 * g(t), 0, HALF_PI, epsabs=1e-13)[0]
    k = m1 * (1 - m1) / (m2 - m1 ** 2) - 1
    mu, nu = GOEL_STREBEL[name]
    assert (1 - m1) * k == pytest.approx(mu, abs=1e-3)
    assert m1 * k == pytest.approx(nu, abs=1e-3)
    # and the module's beta with the published parameters has the de Wit mean tilt (which
    # also fixes the convention: nu goes with x = 2 theta / pi, mu with 1 - x)
    beta = make_lad("beta", mu=mu, nu=nu)
    mean_beta = integrate.quad(lambda t: t * beta.pdf(t), 0, HALF_PI, limit=200)[0]
    # rounding mu, nu by 5e-4 moves the mean of x by at most 5e-4 / (mu + nu)
    assert mean_beta == pytest.approx(make_lad(name).mean_tilt(), abs=HALF_PI * 5e-4 / (mu + nu))
    assert beta.mean_tilt() == pytest.approx(mean_beta, abs=1e-7)


def test_beta_one_one_is_uniform():
    b, u = make_lad("beta", mu=1, nu=1), make_lad("uniform")
    t = np.linspace(0, HALF_PI, 11)
    np.testing.assert_allclose(b.pdf(t), u.pdf(t), atol=1e-15)
    np.testing.assert_allclose(b.cdf(t), u.cdf(t), atol=1e-15)
    np.testing.assert_allclose(b.G(t), u.G(t), atol=1e-9)


# --------------------------------------------------------------------------- errors, API

def test_unknown_name_lists_names_and_suggests():
    with pytest.raises(ValueError) as e:
        make_lad("planophil")
    msg = str(e.value)
    assert "'planophile'" in msg and all(n in msg for n in LAD_NAMES)
    with pytest.raises(ValueError, match="valid names"):
        make_lad(3)


@pytest.mark.parametrize("kwargs, match", [
    (dict(name="beta"), "needs both mu and nu"),
    (dict(name="beta", mu=2.0), "needs both mu and nu"),
    (dict(name="beta", mu=-1.0, nu=2.0), "mu=-1"),
    (dict(name="beta", mu=1.0, nu=0.0), "nu=0"),
    (dict(name="beta", mu=1.0, nu=float("nan")), "nu=nan"),
    (dict(name="beta", mu="x", nu=1.0), "mu"),
    (dict(name="spherical", mu=1.0), "only to the 'beta'"),
])
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_lad(**kwargs)


def test_names_are_case_insensitive_and_repr():
    lad = make_lad(" Spherical ")
    assert lad.name == "spherical" and lad.params == {}
    assert repr(lad) == "LeafAngleDistribution('spherical')"
    b = make_lad("BETA", mu=2, nu=3.5)
    assert b.params == {"mu": 2.0, "nu": 3.5}
    assert repr(b) == "LeafAngleDistribution('beta', mu=2.0, nu=3.5)"
    assert isinstance(b, LeafAngleDistribution) and b == make_lad("beta", mu=2.0, nu=3.5)


def test_bad_sample_arguments():
    lad = make_lad("uniform")
    with pytest.raises(ValueError, match="integer >= 0"):
        lad.sample(-1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="integer >= 0"):
        lad.sample(2.5, np.random.default_rng(0))
    with pytest.raises(TypeError, match="Generator"):
        lad.sample(3, 42)
    assert lad.sample(0, np.random.default_rng(0)).shape == (0,)
