"""Checks of the analytic references in ``tests/references/canopy_analytic.py``.

These references are what the photon tracer is later compared against, so they are verified here
by means that share no code with them:

* closed forms: exponential integrals ``E_n`` from :func:`scipy.special.expn` for the diffuse
  gap fraction of spherical leaves; the Kubelka-Munk hyperbolic solution (Kubelka 1948) for the
  two-stream layer, its conservative limit, and the black-leaf limit;
* :func:`scipy.linalg.expm` for the matrix exponential, and plain single shooting for the
  two-stream boundary-value problem;
* brute-force Monte Carlo written here in numpy: (1) random square leaves in a periodic plot hit
  by rays of one direction (a 3-D geometric test of the binomial gap probability), and (2) a
  1-D random walk over cumulative LAI for horizontal leaves (free paths ``~ Exp(k)``, reflection
  and transmission with ``rho`` / ``tau``, Lambertian ground), and (3) 3-D photon tracing through
  discrete horizontal square leaves, which confirms the two-stream for leaves small against the
  layer depth and shows its hotspot error for large ones. Tolerances are 4 Monte Carlo standard
  errors (scenes as the independent units where the scene is random); seeds are fixed.
"""

import math

import numpy as np
import pytest
import scipy.linalg
from scipy import integrate
from scipy.special import expn

from references.canopy_analytic import (  # noqa: E402
    RAMI_NIR,
    RAMI_RED,
    _expm,
    bare_soil,
    diffuse_gap,
    diffuse_gap_isotropic,
    extinction_finite_leaves,
    finite_leaf_bound,
    gap_beer,
    gap_finite,
    gap_realisation_std_bound,
    two_stream_horizontal,
)

Z = 4.0  # tolerance in Monte Carlo standard errors


# =============================================================================================
# 1. Gap fractions
# =============================================================================================

def test_gap_beer_values():
    """``exp(-G LAI / cos theta)`` at a few hand-computed points."""
    assert gap_beer(0.5, 0.0, 0.3) == 1.0
    assert gap_beer(0.5, 2.0, 0.0) == pytest.approx(math.exp(-1.0), rel=1e-15)
    assert gap_beer(0.5, 3.0, math.radians(60)) == pytest.approx(math.exp(-3.0), rel=1e-14)
    np.testing.assert_allclose(gap_beer(0.5, np.array([1.0, 2.0]), 0.0), np.exp([-0.5, -1.0]), rtol=1e-15)


@pytest.mark.parametrize("G,lai,theta", [(0.5, 1.0, 0.0), (0.5, 3.0, 0.9), (0.8488, 2.0, 0.3), (1.0, 5.0, 1.2)])
def test_gap_finite_converges_to_beer(G, lai, theta):
    """At fixed LAI the binomial gap tends to Beer-Lambert from below, the gap closing like 1/N."""
    plot = 1.0
    prev = None
    for n in (10, 100, 1000, 10_000, 100_000):
        a = lai * plot / n
        if a * G / math.cos(theta) > 1.0:
            continue
        pf = gap_finite(G, n, a, plot, theta)
        pb = gap_beer(G, lai, theta)
        d = finite_leaf_bound(G, n, a, plot, theta)
        assert pf <= pb
        assert d == pytest.approx(pb - pf, rel=1e-9, abs=1e-15)
        x = a * G / (plot * math.cos(theta))
        # stated bounds: d <= N x e^{-N x} x / (2 (1 - x)) <= x / (2 e (1 - x))
        assert d <= n * x * math.exp(-n * x) * x / (2 * (1 - x)) * (1 + 1e-12)
        assert d <= x / (2 * math.e * (1 - x))
        if prev is not None:
            assert d < prev
            # second-order expansion: d ~ e^{-tau} tau x / 2 with tau = N x
            # (relative error of the expansion ~ x (2/3 + N x / 4))
            assert d == pytest.approx(math.exp(-n * x) * n * x * x / 2, rel=x * (1 + n * x))
        prev = d
    assert prev < 1e-4


def test_gap_finite_edge_cases():
    assert gap_finite(1.0, 0, 0.3, 1.0, 0.0) == 1.0
    assert gap_finite(1.0, 3, 1.0, 1.0, 0.0) == 0.0  # leaves as large as the plot
    assert gap_finite(1.0, 10, 0.1, 1.0, 0.0) == pytest.approx(0.9**10, rel=1e-14)
    with pytest.raises(ValueError):
        gap_finite(1.0, 3, 1.0, 1.0, 0.5)  # shadow larger than the plot
    with pytest.raises(ValueError):
        gap_beer(0.5, 1.0, math.pi / 2)


@pytest.mark.parametrize("lai", [0.0, 0.1, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0])
def test_diffuse_gap_spherical_exponential_integrals(lai):
    """Spherical leaves (G = 1/2): isotropic sky ``2 E3(LAI/2)``; CIE overcast
    ``(6/7)(E3 + 2 E4)(LAI/2)`` (from ``int_0^1 exp(-x/mu) mu^m dmu = E_{m+2}(x)``)."""
    x = lai / 2
    assert diffuse_gap_isotropic(0.5, lai) == pytest.approx(2 * expn(3, x), rel=1e-12, abs=1e-300)
    assert diffuse_gap_isotropic(lambda mu: 0.5 + 0 * mu, lai) == pytest.approx(2 * expn(3, x), rel=1e-12)
    cie = 6.0 / 7.0 * (expn(3, x) + 2 * expn(4, x))
    assert diffuse_gap(0.5, lai, sky="cie_overcast") == pytest.approx(cie, rel=1e-12)
    assert diffuse_gap(0.5, lai, sky=lambda mu: 1 + 2 * mu) == pytest.approx(cie, rel=1e-12)


@pytest.mark.parametrize("lai", [0.5, 2.0, 4.0])
def test_diffuse_gap_other_lads(lai):
    """Horizontal leaves (``G(mu) = mu``): ``exp(-LAI)`` for any sky. Vertical leaves
    (``G = (2/pi) sin theta``): adaptive quadrature with :func:`scipy.integrate.quad`."""
    assert diffuse_gap_isotropic(lambda mu: mu, lai) == pytest.approx(math.exp(-lai), rel=1e-13)
    assert diffuse_gap(lambda mu: mu, lai, sky="cie_overcast") == pytest.approx(math.exp(-lai), rel=1e-13)

    def g_vert(mu):
        return 2 / math.pi * np.sqrt(1 - mu**2)

    ref = 2 * integrate.quad(lambda mu: math.exp(-g_vert(mu) * lai / mu) * mu, 0, 1, epsabs=1e-14, epsrel=1e-13)[0]
    assert diffuse_gap_isotropic(g_vert, lai) == pytest.approx(ref, rel=1e-9)


# ---------------------------------------------------------------- brute-force leaf scenes

def _orthonormal_basis(n):
    """Two unit vectors completing the unit normals ``n`` (K, 3) (Duff et al. 2017)."""
    sign = np.where(n[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    e1 = np.stack([1 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    e2 = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return e1, e2


def _square_leaf_scene_mc(n_leaves, side, orientation, theta, phi, n_scenes, n_rays, seed, chunk=100):
    """Per-scene fraction of rays (fixed direction) missing every square leaf; unit periodic plot.

    Each scene: ``n_leaves`` squares of side ``side``, centres uniform in ``[0,1)^2 x [0.2, 1.2]``,
    normals ``(0,0,1)`` (``"horizontal"``) or uniform on the upper hemisphere (``"spherical"``,
    G = 1/2 in every direction), random in-plane rotation. Each ray: uniform ground point, going
    up along ``u = -s`` (``s`` the beam direction, zenith ``theta``, azimuth ``phi``). For every
    (ray, leaf) the ray's crossing of the leaf's centre height is wrapped to the nearest periodic
    copy of the leaf, intersected with the leaf plane and tested against the square's half side.
    """
    rng = np.random.default_rng(seed)
    u = np.array([-math.sin(theta) * math.cos(phi), -math.sin(theta) * math.sin(phi), math.cos(theta)])
    frac = np.empty(n_scenes)
    for s0 in range(0, n_scenes, chunk):
        m = min(chunk, n_scenes - s0)
        c = rng.random((m, n_leaves, 3))
        c[..., 2] = 0.2 + c[..., 2]
        if orientation == "horizontal":
            nrm = np.zeros((m * n_leaves, 3))
            nrm[:, 2] = 1.0
        else:
            mu = rng.random(m * n_leaves)
            ph = 2 * np.pi * rng.random(m * n_leaves)
            st = np.sqrt(1 - mu**2)
            nrm = np.stack([st * np.cos(ph), st * np.sin(ph), mu], axis=1)
        e1, e2 = _orthonormal_basis(nrm)
        psi = 2 * np.pi * rng.random((m * n_leaves, 1))
        e1, e2 = np.cos(psi) * e1 + np.sin(psi) * e2, -np.sin(psi) * e1 + np.cos(psi) * e2
        nrm, e1, e2 = (v.reshape(m, 1, n_leaves, 3) for v in (nrm, e1, e2))
        g = rng.random((m, n_rays, 1, 2))
        cc = c[:, None, :, :]
        t_h = cc[..., 2] / u[2]                      # ray parameter at the leaf's centre height
        w = g + t_h[..., None] * u[:2] - cc[..., :2]  # horizontal offset from the centre there
        w -= np.floor(w + 0.5)                       # nearest periodic copy
        nu = nrm @ u
        t = -(nrm[..., 0] * w[..., 0] + nrm[..., 1] * w[..., 1]) / nu
        d = np.stack([w[..., 0] + t * u[0], w[..., 1] + t * u[1], t * u[2]], axis=-1)
        hit = (np.abs(np.sum(d * e1, axis=-1)) <= side / 2) & (np.abs(np.sum(d * e2, axis=-1)) <= side / 2)
        frac[s0:s0 + m] = 1.0 - hit.any(axis=2).mean(axis=1)
    return frac


def _scene_stats(frac, n_rays):
    """Mean gap, its standard error (scenes as the independent units) and the between-scene
    variance of the realised gap with its standard error (ray noise removed)."""
    m = frac.size
    mean = frac.mean()
    se = frac.std(ddof=1) / math.sqrt(m)
    var_between = frac.var(ddof=1) - np.mean(frac * (1 - frac)) / (n_rays - 1)
    dev = (frac - mean) ** 2
    se_var = math.sqrt(np.var(dev, ddof=1) / m)
    return mean, se, var_between, se_var


GAP_CASES = [
    # (orientation, n_leaves, leaf side, sun zenith deg, sun azimuth deg, scenes, rays/scene, seed)
    ("horizontal", 10, math.sqrt(0.1), 40.0, 30.0, 20_000, 20, 11),   # large leaves: far from Beer
    ("spherical", 20, math.sqrt(0.05), 50.0, 200.0, 20_000, 20, 12),  # tilted, large
    ("spherical", 200, math.sqrt(0.005), 30.0, 75.0, 2_000, 50, 13),  # tilted, small
]


@pytest.mark.parametrize("orientation,n,side,zen,azi,scenes,rays,seed", GAP_CASES)
def test_gap_finite_brute_force(orientation, n, side, zen, azi, scenes, rays, seed):
    """Random square leaves on a periodic plot: the fraction of rays of one direction that miss
    every leaf agrees with :func:`gap_finite` within 4 standard errors; for the large leaves the
    Monte Carlo also resolves the difference from Beer-Lambert; the between-scene spread of the
    realised gap stays below :func:`gap_realisation_std_bound`."""
    theta = math.radians(zen)
    frac = _square_leaf_scene_mc(n, side, orientation, theta, math.radians(azi), scenes, rays, seed)
    mean, se, var_b, se_var = _scene_stats(frac, rays)
    a = side**2
    G, G2 = (math.cos(theta), None) if orientation == "horizontal" else (0.5, 1.0 / 3.0)
    ref = gap_finite(G, n, a, 1.0, theta)
    assert abs(mean - ref) < Z * se, (mean, ref, se)
    beer = gap_beer(G, n * a, theta)
    if n <= 20:
        assert abs(mean - beer) > Z * se, (mean, beer, se)
    bound = gap_realisation_std_bound(G, n, a, 1.0, theta, G2=G2)
    assert var_b < bound**2 + Z * se_var, (var_b, bound**2, se_var)
    if n <= 20:  # scene spread well resolved (it dominates the ray noise): bound within 2x in std
        assert var_b > 0.25 * bound**2, (var_b, bound**2)


# =============================================================================================
# 2. Horizontal leaves: two-stream
# =============================================================================================

def _km_reference(rho, tau, rho_g, lai, k=1.0):
    """Kubelka-Munk closed form (Kubelka 1948) with scattering ``S = k rho`` and absorption
    ``K = k (1 - rho - tau)`` per unit LAI. Returns albedo and ground irradiance over the ground
    ``rho_g``, from the black-background layer reflectance ``R0`` and transmittance ``T0`` by
    adding the ground (the layer is symmetric, and for horizontal leaves the direct beam behaves
    as the diffuse flux)."""
    SX = k * rho * lai
    if tau + rho == 1.0:  # conservative: R0 = SX / (1 + SX), T0 = 1 / (1 + SX)
        r0, t0 = SX / (1 + SX), 1 / (1 + SX)
    else:
        a = (1 - tau) / rho
        b = math.sqrt(a * a - 1)
        coth = 1 / math.tanh(b * SX)
        r0 = 1 / (a + b * coth)
        t0 = b / (a * math.sinh(b * SX) + b * math.cosh(b * SX))
    e_g = t0 / (1 - rho_g * r0)
    albedo = r0 + t0 * rho_g * e_g
    # Kubelka's formula with background written directly, as a second form
    if tau + rho == 1.0:
        alb2 = (rho_g + (1 - rho_g) * SX) / (1 + (1 - rho_g) * SX)
    else:
        alb2 = (1 - rho_g * (a - b * coth)) / (a - rho_g + b * coth)
    assert albedo == pytest.approx(alb2, rel=1e-12)
    return albedo, e_g


TS_PARAMS = [
    (RAMI_RED["rho"], RAMI_RED["tau"], RAMI_RED["rho_g"], 1.0, 1.0),
    (RAMI_RED["rho"], RAMI_RED["tau"], RAMI_RED["rho_g"], 3.0, 1.0),
    (RAMI_NIR["rho"], RAMI_NIR["tau"], RAMI_NIR["rho_g"], 1.0, 1.0),
    (RAMI_NIR["rho"], RAMI_NIR["tau"], RAMI_NIR["rho_g"], 3.0, 1.0),
    (0.3, 0.6, 0.5, 7.0, 1.0),
    (0.45, 0.05, 0.0, 2.0, 1.3),
    (0.2, 0.1, 1.0, 0.3, 1.0),
    (0.5, 0.5, 0.3, 4.0, 1.0),
    (0.9, 0.1, 0.2, 12.0, 1.0),
]


@pytest.mark.parametrize("rho,tau,rho_g,lai,k", TS_PARAMS)
def test_two_stream_energy_and_kubelka_munk(rho, tau, rho_g, lai, k):
    """Energy conservation to 1e-12 (canopy absorption is integrated, not inferred) and the
    Kubelka-Munk closed form for albedo and ground irradiance."""
    r = two_stream_horizontal(rho, tau, rho_g, lai, k)
    assert r["albedo"] + r["canopy_absorption"] + r["ground_absorption"] == pytest.approx(1.0, abs=1e-12)
    albedo, e_g = _km_reference(rho, tau, rho_g, lai, k)
    assert r["albedo"] == pytest.approx(albedo, rel=1e-11, abs=1e-14)
    assert r["ground_irradiance"] == pytest.approx(e_g, rel=1e-11, abs=1e-14)
    assert r["ground_irradiance_direct"] == pytest.approx(math.exp(-k * lai), rel=1e-14)
    assert r["ground_irradiance"] == pytest.approx(r["ground_irradiance_direct"] + r["ground_irradiance_diffuse"])
    assert r["ground_absorption"] == pytest.approx((1 - rho_g) * r["ground_irradiance"], rel=1e-14)


@pytest.mark.parametrize("rho_g,lai,k", [(0.0, 1.0, 1.0), (0.127, 3.0, 1.0), (0.6, 2.0, 1.7), (1.0, 0.5, 1.0)])
def test_two_stream_black_leaves(rho_g, lai, k):
    """``rho = tau = 0``: the beam is absorbed on the way down, the ground-reflected part on the way
    up: albedo ``rho_g e^{-2x}``, canopy ``(1 - e^{-x})(1 + rho_g e^{-x})``, ground
    ``(1 - rho_g) e^{-x}``, with ``x = k LAI``."""
    r = two_stream_horizontal(0.0, 0.0, rho_g, lai, k)
    x = k * lai
    assert r["albedo"] == pytest.approx(rho_g * math.exp(-2 * x), rel=1e-12, abs=1e-15)
    assert r["canopy_absorption"] == pytest.approx((1 - math.exp(-x)) * (1 + rho_g * math.exp(-x)), rel=1e-12)
    assert r["ground_absorption"] == pytest.approx((1 - rho_g) * math.exp(-x), rel=1e-12, abs=1e-15)
    assert r["ground_irradiance_diffuse"] == pytest.approx(0.0, abs=1e-14)


@pytest.mark.parametrize("rho,lai", [(0.5, 3.0), (1.0, 1.0), (0.0, 2.0), (0.3, 10.0)])
def test_two_stream_conservative(rho, lai):
    """``rho + tau = 1`` over a white ground: nothing is absorbed, albedo 1."""
    r = two_stream_horizontal(rho, 1.0 - rho, 1.0, lai)
    assert r["albedo"] == pytest.approx(1.0, abs=1e-12)
    assert r["canopy_absorption"] == pytest.approx(0.0, abs=1e-14)
    assert r["ground_absorption"] == 0.0


@pytest.mark.parametrize("rho_g", [0.0, 0.127, 1.0])
def test_two_stream_no_leaves_is_bare_soil(rho_g):
    r = two_stream_horizontal(RAMI_NIR["rho"], RAMI_NIR["tau"], rho_g, 0.0)
    b = bare_soil(rho_g)
    for key in ("albedo", "canopy_absorption", "ground_absorption", "ground_irradiance",
                "ground_irradiance_direct", "ground_irradiance_diffuse"):
        assert r[key] == pytest.approx(b[key], abs=1e-15), key
    assert b["albedo"] + b["ground_absorption"] == 1.0


def test_expm_against_scipy():
    """The hand-written matrix exponential against :func:`scipy.linalg.expm`, including the
    defective conservative two-stream matrix and large norms (squaring)."""
    rng = np.random.default_rng(5)
    mats = [rng.normal(size=(n, n)) * s for n in (2, 3, 4) for s in (0.1, 1.0, 5.0)]
    for rho, tau in ((0.5, 0.5), (0.0546, 0.0149), (0.0, 0.0)):
        for L in (0.1, 1.0, 4.0):
            m = np.zeros((4, 4))
            m[0, 0] = -1
            m[1, :3] = (tau, -(1 - tau), rho)
            m[2, :3] = (-rho, -rho, 1 - tau)
            m[3, :3] = 1
            mats.append(m * L)
    for m in mats:
        ref = scipy.linalg.expm(m)
        np.testing.assert_allclose(_expm(m), ref, rtol=1e-12, atol=1e-13 * np.abs(ref).max())


@pytest.mark.parametrize("rho,tau,rho_g,lai", [(0.4957, 0.4409, 0.159, 3.0), (0.0546, 0.0149, 0.127, 2.0),
                                               (0.6, 0.4, 0.2, 1.5)])
def test_two_stream_single_shooting_and_profile(rho, tau, rho_g, lai):
    """Single shooting with :func:`scipy.linalg.expm` across the whole (moderate) layer gives the
    same top upward flux; the profile obeys the differential equations (central differences) and
    its boundary values, and the per-layer absorption adds up to the canopy absorption."""
    k = 1.0
    r = two_stream_horizontal(rho, tau, rho_g, lai, k)
    M = np.array([[-k, 0, 0], [k * tau, -k * (1 - tau), k * rho], [-k * rho, -k * rho, k * (1 - tau)]])
    E = scipy.linalg.expm(M * lai)
    # y(LAI) = E (1, 0, u0); F_up(LAI) = rho_g (S + F_down)(LAI)
    u0 = (rho_g * (E[0, 0] + E[1, 0]) - E[2, 0]) / (E[2, 2] - rho_g * (E[0, 2] + E[1, 2]))
    assert r["albedo"] == pytest.approx(u0, rel=1e-10)

    prof = r["profile"]
    p0, p1 = prof(0.0), prof(lai)
    assert p0["F_up"][0] == pytest.approx(r["albedo"], rel=1e-13)
    assert p0["F_down"][0] == pytest.approx(0.0, abs=1e-14) and p0["S"][0] == pytest.approx(1.0, rel=1e-14)
    assert p1["F_up"][0] == pytest.approx(rho_g * (p1["S"][0] + p1["F_down"][0]), rel=1e-12)
    assert p1["absorbed_above"][0] == pytest.approx(r["canopy_absorption"], rel=1e-12)

    L = np.linspace(0.05, lai - 0.05, 17)
    h = 1e-4
    y, yp, ym = prof(L), prof(L + h), prof(L - h)
    d = {key: (yp[key] - ym[key]) / (2 * h) for key in ("S", "F_down", "F_up")}
    S, D, U = y["S"], y["F_down"], y["F_up"]
    np.testing.assert_allclose(d["S"], -k * S, atol=1e-7)
    np.testing.assert_allclose(d["F_down"], -k * D + k * tau * (S + D) + k * rho * U, atol=1e-7)
    np.testing.assert_allclose(-d["F_up"], -k * U + k * tau * U + k * rho * (S + D), atol=1e-7)
    # net downward flux S + F_down - F_up drops by the absorption of each layer
    edges = np.linspace(0.0, lai, 7)
    ab = r["absorption_profile"](edges)
    pe = prof(edges)
    net = pe["S"] + pe["F_down"] - pe["F_up"]
    np.testing.assert_allclose(ab, -np.diff(net), rtol=1e-10, atol=1e-14)
    assert ab.sum() == pytest.approx(r["canopy_absorption"], rel=1e-12)


def test_extinction_finite_leaves():
    """``exp(-k LAI) = (1 - a/A)^N``; ``k -> 1`` as the leaves shrink."""
    n, a, A = 30, 0.1, 1.0
    k = extinction_finite_leaves(a, A)
    assert math.exp(-k * n * a / A) == pytest.approx((1 - a / A) ** n, rel=1e-13)
    assert two_stream_horizontal(0.1, 0.1, 0.1, n * a / A, k)["ground_irradiance_direct"] == pytest.approx(
        gap_finite(math.cos(0.7), n, a, A, 0.7), rel=1e-13)
    assert extinction_finite_leaves(1e-6, 1.0) == pytest.approx(1 + 0.5e-6, rel=1e-12)
    assert extinction_finite_leaves(0.0, 1.0) == 1.0


# ---------------------------------------------------------------- 1-D random walk over LAI

def _random_walk(rho, tau, rho_g, lai, k, n_photons, seed, edges):
    """Analog photon random walk over cumulative LAI for horizontal leaves.

    Start at ``L = 0`` going down. Free path in LAI ``~ Exp(k)``. At a leaf: reflect (reverse)
    with probability ``rho``, transmit (keep going) with ``tau``, else absorbed. Reaching
    ``L = LAI`` going down: the ground is reached (tallied), reflected upward with probability
    ``rho_g``, else absorbed. Reaching ``L = 0`` going up: escapes (albedo). Per-photon tallies
    are returned so that standard errors follow from their sample variances.
    """
    rng = np.random.default_rng(seed)
    idx = np.arange(n_photons)
    L = np.zeros(n_photons)
    down = np.ones(n_photons, dtype=bool)
    collided = np.zeros(n_photons, dtype=bool)
    t = {key: np.zeros(n_photons) for key in ("albedo", "canopy", "ground", "ground_irr", "direct")}
    nb = len(edges) - 1
    layer = np.zeros((nb, n_photons))
    while idx.size:
        ell = rng.exponential(1.0 / k, idx.size)
        u = rng.random(idx.size)
        newL = np.where(down, L + ell, L - ell)
        at_ground = down & (newL >= lai)
        escaped = ~down & (newL <= 0.0)
        inside = ~(at_ground | escaped)
        # ground
        gi = idx[at_ground]
        t["ground_irr"][gi] += 1.0
        t["direct"][gi[~collided[at_ground]]] = 1.0
        refl_g = at_ground & (u < rho_g)
        t["ground"][idx[at_ground & ~refl_g]] = 1.0
        # escape
        t["albedo"][idx[escaped]] = 1.0
        # leaf collision
        refl = inside & (u < rho)
        trans = inside & (u >= rho) & (u < rho + tau)
        absd = inside & (u >= rho + tau)
        t["canopy"][idx[absd]] = 1.0
        b = np.clip(np.searchsorted(edges, newL[absd], side="right") - 1, 0, nb - 1)
        layer[b, idx[absd]] = 1.0
        # update survivors
        alive = refl_g | refl | trans
        L = np.where(at_ground, lai, newL)
        down = np.where(refl_g | refl, ~down, down)
        collided = collided | inside | at_ground
        idx, L, down, collided = idx[alive], L[alive], down[alive], collided[alive]
    return t, layer


MC_CASES = [
    ("red", RAMI_RED, 1.0, 1.0, 21),
    ("red", RAMI_RED, 3.0, 1.0, 22),
    ("nir", RAMI_NIR, 1.0, 1.0, 23),
    ("nir", RAMI_NIR, 3.0, 1.0, 24),
    ("nir-k", RAMI_NIR, 1.0, 1.3, 25),
]


@pytest.mark.parametrize("name,opt,lai,k,seed", MC_CASES)
def test_two_stream_random_walk(name, opt, lai, k, seed):
    """RAMI red and near-infrared leaves at LAI 1 and 3 (and one k != 1): albedo, canopy and
    ground absorption, ground irradiance (every arrival counted), its uncollided part and the
    absorption in six LAI layers agree with the random walk within 4 standard errors."""
    n = 400_000
    edges = np.linspace(0.0, lai, 7)
    t, layer = _random_walk(opt["rho"], opt["tau"], opt["rho_g"], lai, k, n, seed, edges)
    r = two_stream_horizontal(opt["rho"], opt["tau"], opt["rho_g"], lai, k)
    pairs = {
        "albedo": (t["albedo"], r["albedo"]),
        "canopy": (t["canopy"], r["canopy_absorption"]),
        "ground": (t["ground"], r["ground_absorption"]),
        "ground_irr": (t["ground_irr"], r["ground_irradiance"]),
        "direct": (t["direct"], r["ground_irradiance_direct"]),
    }
    for i, ref in enumerate(r["absorption_profile"](edges)):
        pairs[f"layer{i}"] = (layer[i], ref)
    for key, (x, ref) in pairs.items():
        se = x.std(ddof=1) / math.sqrt(n)
        assert abs(x.mean() - ref) < Z * se, (name, key, x.mean(), ref, se)


# ---------------------------------------------------------------- 3-D discrete horizontal leaves

def _horizontal_leaf_scenes_mc(rho, tau, rho_g, n_leaves, side, depth, theta, n_scenes, n_photons, seed):
    """Brute-force 3-D photon tracing through horizontal square leaves on a unit periodic plot.

    Each scene: ``n_leaves`` axis-aligned squares of side ``side``, centres uniform in
    ``[0,1)^2``, heights uniform in ``[0.01, 0.01 + depth]``; Lambertian ground at ``z = 0``.
    Photons start above the layer at uniform ``(x, y)`` travelling at zenith ``theta``; at a leaf
    they are reflected (cosine-weighted into the hemisphere they came from) with probability
    ``rho``, transmitted (cosine-weighted into the other hemisphere) with ``tau``, else
    absorbed; at the ground reflected (cosine-weighted upward) with probability ``rho_g``. The
    next leaf is the nearest along the ray among all leaves (each wrapped to its copy nearest to
    the ray's crossing of its height). Returns per-scene means of albedo, canopy absorption,
    ground irradiance (arrivals) and uncollided ground irradiance, shape ``(n_scenes, 4)``.
    """
    rng = np.random.default_rng(seed)
    out = np.empty((n_scenes, 4))
    for sc in range(n_scenes):
        c = rng.random((n_leaves, 2))
        zl = 0.01 + depth * rng.random(n_leaves)
        p = np.column_stack([rng.random(n_photons), rng.random(n_photons), np.full(n_photons, depth + 0.02)])
        d = np.tile([math.sin(theta), 0.0, -math.cos(theta)], (n_photons, 1))
        cur = np.full(n_photons, -1)  # the leaf the photon sits on (-1: none)
        collided = np.zeros(n_photons, dtype=bool)
        tal = np.zeros((n_photons, 4))
        idx = np.arange(n_photons)
        while idx.size:
            k = idx.size
            t = (zl[None, :] - p[:, 2:3]) / d[:, 2:3]
            ok = t > 0
            on = cur >= 0
            ok[np.nonzero(on)[0], cur[on]] = False
            hx = p[:, 0:1] + t * d[:, 0:1] - c[None, :, 0]
            hy = p[:, 1:2] + t * d[:, 1:2] - c[None, :, 1]
            hx -= np.floor(hx + 0.5)
            hy -= np.floor(hy + 0.5)
            tt = np.where(ok & (np.abs(hx) <= side / 2) & (np.abs(hy) <= side / 2), t, np.inf)
            j = tt.argmin(axis=1)
            tmin = tt[np.arange(k), j]
            leaf = np.isfinite(tmin)
            down = d[:, 2] < 0
            ground = ~leaf & down
            escape = ~leaf & ~down
            tal[idx[ground], 2] += 1.0
            tal[idx[ground & ~collided], 3] = 1.0
            tal[idx[escape], 0] = 1.0
            u = rng.random(k)
            refl = leaf & (u < rho)
            trans = leaf & (u >= rho) & (u < rho + tau)
            tal[idx[leaf & (u >= rho + tau)], 1] = 1.0
            refl_g = ground & (u < rho_g)
            step = np.where(leaf, tmin, np.where(ground, -p[:, 2] / d[:, 2], 0.0))
            p = p + step[:, None] * d
            p[ground, 2] = 0.0
            p[:, :2] %= 1.0
            up = (refl & down) | (trans & ~down) | refl_g
            v = rng.random(k)
            w = 2 * np.pi * rng.random(k)
            st = np.sqrt(1 - v)
            d = np.column_stack([st * np.cos(w), st * np.sin(w), np.where(up, 1.0, -1.0) * np.sqrt(v)])
            cur = np.where(leaf, j, -1)
            collided = collided | leaf | ground
            alive = refl | trans | refl_g
            p, d, cur, collided, idx = p[alive], d[alive], cur[alive], collided[alive], idx[alive]
        out[sc] = tal.mean(axis=0)
    return out


def _compare_3d(scene_means, ref):
    m = scene_means.mean(axis=0)
    se = scene_means.std(axis=0, ddof=1) / math.sqrt(scene_means.shape[0])
    refs = np.array([ref["albedo"], ref["canopy_absorption"], ref["ground_irradiance"],
                     ref["ground_irradiance_direct"]])
    return m, se, refs


def test_two_stream_3d_small_horizontal_leaves():
    """3-D discrete horizontal leaves small against the layer depth (side / depth = 1/100, RAMI
    red, LAI 3, sun at 40 deg): albedo, canopy absorption and ground irradiance agree with the
    two-stream solution within 4 standard errors (scenes as the independent units), and the
    uncollided ground irradiance with ``(1 - a/A)^N`` (``k =`` :func:`extinction_finite_leaves`).
    This checks the claim that for horizontal leaves direction does not matter."""
    side, depth, lai = 0.05, 5.0, 3.0
    n = int(round(lai / side**2))
    o = RAMI_RED
    sm = _horizontal_leaf_scenes_mc(o["rho"], o["tau"], o["rho_g"], n, side, depth, math.radians(40), 150, 400, 31)
    kf = extinction_finite_leaves(side**2, 1.0)
    m, se, refs = _compare_3d(sm, two_stream_horizontal(o["rho"], o["tau"], o["rho_g"], lai, kf))
    for name, a, b, s in zip(("albedo", "canopy", "ground_irr", "direct"), m, refs, se):
        assert abs(a - b) < Z * s, (name, a, b, s)


def test_two_stream_3d_large_leaves_hotspot():
    """With leaves not small against the layer depth (side / depth = 1/5) the two-stream is not
    exact: a photon scattered back along its incoming path meets the gap it came through (the
    hotspot), so the albedo is higher than the two-stream value by many standard errors."""
    side, depth, lai = 0.2, 1.0, 3.0
    n = int(round(lai / side**2))
    o = RAMI_NIR
    sm = _horizontal_leaf_scenes_mc(o["rho"], o["tau"], o["rho_g"], n, side, depth, math.radians(30), 200, 400, 32)
    kf = extinction_finite_leaves(side**2, 1.0)
    m, se, refs = _compare_3d(sm, two_stream_horizontal(o["rho"], o["tau"], o["rho_g"], lai, kf))
    assert m[0] - refs[0] > Z * se[0]
    assert abs(m[3] - refs[3]) < Z * se[3]  # the uncollided part is still exact
