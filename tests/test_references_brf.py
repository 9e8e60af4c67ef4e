"""Checks of the single-scattering and lidar references in ``tests/references/brf_analytic.py``.

Every check uses a computation that shares no code with the reference:

* published G-function values (Ross 1981; de Wit 1965 distributions) and closed forms
  (horizontal, vertical and spherical leaves, ``int_0^1 G dmu = 1/2``);
* nested :func:`scipy.integrate.quad` (split at kinks found by root finding) and
  :func:`scipy.integrate.dblquad` applied to the raw definitions (leaf-normal integrals of
  ``|n.s| f |n.v|``, the depth integral of the hotspot model written with the disk-intersection
  area, the normalisation of the phase function over the sphere);
* brute-force Monte Carlo written here in numpy: (1) sun photons in a turbid layer with leaf
  normals drawn by rejection and a next-event estimate toward the viewer, (2) random
  horizontal disks in a periodic box (Poisson and fixed-count scenes) with sun rays traced to
  the first disk and view rays tested for blocking, (3) random tilted disks (spherical leaf
  normals) hit by vertical lidar beams; (4) a direct radiometric sum over a small tilted
  Lambertian patch and a finite receiver for the range equation.

Monte Carlo tolerances are 3 standard errors estimated from independent scenes (or photons,
where the scene is a turbid medium); seeds are fixed.
"""

import math

import numpy as np
import pytest
from scipy import integrate, optimize

from references.brf_analytic import (  # noqa: E402
    G2_function,
    G_function,
    area_scattering_phase,
    area_scattering_phase_spherical,
    brf_single_horizontal_disks,
    brf_single_turbid,
    hotspot_excess,
    hotspot_excess_bound,
    lidar_apparent_reflectance,
    lidar_apparent_reflectance_nadir,
    lidar_canopy_profile_nadir,
    range_equation,
)

Z = 3.0  # Monte Carlo tolerance in standard errors
RHO, TAU = 0.4957, 0.4409  # RAMI NIR leaf


def g_poly(t):
    """A test density not in the named list: ``48 / pi^3 t (pi/2 - t)`` (integrates to 1)."""
    return 48.0 / math.pi**3 * t * (0.5 * math.pi - t)


# the same densities written out independently for the raw-definition integrals
RAW = {
    "spherical": math.sin,
    "planophile": lambda t: 2 / math.pi * (1 + math.cos(2 * t)),
    "erectophile": lambda t: 2 / math.pi * (1 - math.cos(2 * t)),
    "uniform": lambda t: 2 / math.pi,
    "poly": lambda t: 48.0 / math.pi**3 * t * (0.5 * math.pi - t),
}
LAD = {"spherical": "spherical", "planophile": "planophile", "erectophile": "erectophile",
       "uniform": "uniform", "poly": g_poly}


def unit(theta, phi):
    return (math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta))


def normal(t, p):
    return unit(t, p)


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def azimuth_quad(fn, *kinks):
    """``int_0^{2pi} fn(phi) dphi`` by :func:`scipy.integrate.quad`, split where any of the
    functions ``kinks`` changes sign (found on a 256-point grid and refined by
    :func:`scipy.optimize.brentq`): the integrands below are smooth between those points."""
    grid = np.linspace(0.0, 2 * math.pi, 257)
    pts = [0.0, 2 * math.pi]
    for k in kinks:
        vals = [k(x) for x in grid]
        for i in range(grid.size - 1):
            if vals[i] == 0.0:
                pts.append(grid[i])
            elif vals[i] * vals[i + 1] < 0:
                pts.append(optimize.brentq(k, grid[i], grid[i + 1], xtol=1e-15))
    pts = np.unique(pts)
    return sum(integrate.quad(fn, a, b, epsabs=1e-14, epsrel=1e-13)[0] for a, b in zip(pts[:-1], pts[1:]))


def leaf_normal_integral(fn, g, *kinks):
    """``(1/2pi) int_0^{pi/2} g(t) int_0^{2pi} fn(n) dphi dt``, ``n`` the normal (t, phi):
    nested :func:`scipy.integrate.quad` (outer adaptive, inner :func:`azimuth_quad`)."""
    def inner(t):
        ks = [(lambda p, k=k: k(normal(t, p))) for k in kinks]
        return g(t) * azimuth_quad(lambda p: fn(normal(t, p)), *ks)
    return integrate.quad(inner, 0.0, math.pi / 2, epsabs=1e-13, epsrel=1e-12, limit=200)[0] / (2 * math.pi)


# =============================================================================================
# 1. G-function and second moment
# =============================================================================================

def test_G_published_values():
    """Tabulated G of the de Wit (1965) distributions (Ross 1981) at view zenith 0/30/60/90 deg,
    4 decimals; the nadir values are the closed forms 8/(3 pi), 4/(3 pi) and 2/pi."""
    mu = np.cos(np.radians([0.0, 30.0, 60.0, 90.0]))
    published = {
        "planophile": [0.8488, 0.7381, 0.4729, 0.2702],
        "erectophile": [0.4244, 0.4514, 0.5088, 0.5404],
        "uniform": [0.6366, 0.5947, 0.4908, 0.4053],
        "spherical": [0.5, 0.5, 0.5, 0.5],
    }
    for lad, vals in published.items():
        np.testing.assert_allclose(G_function(mu, lad), vals, atol=5e-5 + 1e-12)
    # exact end values: planophile 8/(3 pi), 8/(3 pi^2); erectophile 4/(3 pi); uniform 2/pi, 4/pi^2
    assert G_function(1.0, "planophile") == pytest.approx(8 / (3 * math.pi), rel=1e-13)
    assert G_function(0.0, "planophile") == pytest.approx(8 / (3 * math.pi**2), rel=1e-13)
    assert G_function(1.0, "erectophile") == pytest.approx(4 / (3 * math.pi), rel=1e-13)
    assert G_function(0.0, "uniform") == pytest.approx(4 / math.pi**2, rel=1e-13)
    np.testing.assert_allclose(G_function(np.linspace(-1, 1, 41), "spherical"), 0.5, rtol=1e-13)


def test_G_delta_distributions():
    """Horizontal leaves ``G = |mu|``; vertical leaves ``(2/pi) sin theta``; a fixed inclination
    against the azimuth integral done by :func:`scipy.integrate.quad`."""
    mu = np.linspace(-1, 1, 21)
    np.testing.assert_allclose(G_function(mu, "horizontal"), np.abs(mu), atol=1e-15)
    np.testing.assert_allclose(G_function(mu, "vertical"), 2 / math.pi * np.sqrt(1 - mu**2), atol=1e-15)
    for m in (0.1, 0.5, 0.9):
        th = math.acos(m)
        om = unit(th, 0.0)
        ref = azimuth_quad(lambda p: abs(dot(normal(0.7, p), om)),
                           lambda p: dot(normal(0.7, p), om)) / (2 * math.pi)
        assert G_function(m, 0.7) == pytest.approx(ref, rel=1e-10)


@pytest.mark.parametrize("name", ["planophile", "erectophile", "poly"])
@pytest.mark.parametrize("theta", [0.2, 0.8, 1.3])
def test_G_raw_definition(name, theta):
    """``G = int dt g(t) (1/2pi) int dphi |n . Omega|`` by nested :func:`scipy.integrate.quad`."""
    om = unit(theta, 0.3)
    g = RAW[name]
    ref = leaf_normal_integral(lambda n: abs(dot(n, om)), g, lambda n: dot(n, om))
    assert G_function(math.cos(theta), LAD[name]) == pytest.approx(ref, rel=1e-9)


@pytest.mark.parametrize("name", ["planophile", "erectophile", "uniform", "poly", "vertical"])
def test_G_hemispherical_mean(name):
    """Ross (1981): ``int_0^1 G(mu) dmu = 1/2`` for every leaf angle distribution (each leaf's
    mean projection over the hemisphere of directions is 1/2), by :func:`scipy.integrate.quad`."""
    lad = LAD.get(name, name)
    val = integrate.quad(lambda m: G_function(m, lad), 0, 1, epsabs=1e-12, limit=200)[0]
    assert val == pytest.approx(0.5, abs=1e-9)


def test_G2_raw_definition():
    """``G2 = E[(n . Omega)^2]`` by nested :func:`scipy.integrate.quad`; spherical 1/3, horizontal mu^2."""
    for name in ("planophile", "poly"):
        for theta in (0.0, 0.6, 1.4):
            om = unit(theta, 0.0)
            g = RAW[name]
            ref = leaf_normal_integral(lambda n: dot(n, om) ** 2, g)
            assert G2_function(math.cos(theta), LAD[name]) == pytest.approx(ref, rel=1e-10)
    np.testing.assert_allclose(G2_function(np.linspace(0, 1, 11), "spherical"), 1 / 3, rtol=1e-13)
    np.testing.assert_allclose(G2_function(np.linspace(0, 1, 11), "horizontal"), np.linspace(0, 1, 11) ** 2,
                               atol=1e-15)


def test_lad_errors():
    with pytest.raises(ValueError, match="normalise"):
        G_function(0.5, lambda t: np.ones_like(t))  # integrates to pi/2
    with pytest.raises(ValueError, match="unknown"):
        G_function(0.5, "spherica")
    with pytest.raises(ValueError):
        G_function(0.5, 2.0)  # inclination above pi/2
    with pytest.raises(ValueError):
        brf_single_turbid((0.3, 0.0), (math.pi / 2, 0.0), RHO, TAU, 1.0, "spherical")


# =============================================================================================
# 2. Area scattering phase function
# =============================================================================================

def raw_gamma(sun, view, rho, tau, g):
    """``(1/2pi) int g(t) |n.s| f |n.v| dt dphi`` straight from the definition (nested quad)."""
    s, v = unit(*sun), unit(*view)

    def f(n):
        ab = dot(n, s) * dot(n, v)
        return abs(ab) * (rho if ab > 0 else tau) / math.pi

    return leaf_normal_integral(f, g, lambda n: dot(n, s), lambda n: dot(n, v))


@pytest.mark.parametrize("name", ["planophile", "erectophile", "poly"])
@pytest.mark.parametrize("sun,view", [((0.5, 0.0), (0.9, 2.0)), ((1.2, 0.3), (0.2, 0.3)),
                                      ((0.4, 0.0), (2.3, 1.0))])
def test_gamma_raw_definition(name, sun, view):
    """Quadrature of the definition; the last pair has the viewer below (transmission side)."""
    ref = raw_gamma(sun, view, RHO, TAU, RAW[name])
    assert area_scattering_phase(sun, view, RHO, TAU, LAD[name]) == pytest.approx(ref, rel=1e-8, abs=1e-12)


def test_gamma_spherical_closed_form():
    """Shultis & Myneni (1988) closed form (in this normalisation, see its docstring) against the
    quadrature over leaf normals, for random sun/view pairs over the whole sphere; and the closed
    form itself against the raw definition (nested quad) at three scattering angles."""
    rng = np.random.default_rng(7)
    n = 400
    sun = (np.arccos(rng.uniform(-1, 1, n)), rng.uniform(0, 2 * math.pi, n))
    view = (np.arccos(rng.uniform(-1, 1, n)), rng.uniform(0, 2 * math.pi, n))
    q = area_scattering_phase(sun, view, RHO, TAU, "spherical")
    c = area_scattering_phase_spherical(sun, view, RHO, TAU)
    np.testing.assert_allclose(q, c, rtol=1e-10, atol=1e-14)
    for view in ((0.0, 0.0), (1.0, 0.0), (2.5, 1.0)):
        ref = raw_gamma((0.0, 0.0), view, RHO, TAU, RAW["spherical"])
        assert area_scattering_phase_spherical((0.0, 0.0), view, RHO, TAU) == pytest.approx(ref, rel=1e-8)


def test_gamma_spherical_limits_and_recalled_form():
    """Exact backscatter: every leaf reflects, ``Gamma = (rho/pi)(1/2pi) int cos^2 = rho/(3 pi)``;
    forward: every leaf transmits, ``tau/(3 pi)``. The often-quoted
    ``(rho+tau)/(3 pi)(sin b - b cos b) + (tau/pi) cos b`` is not ``Gamma`` in any constant
    normalisation: scaled to match the backscatter (``pi Gamma``), its forward value is
    ``tau/pi`` instead of ``tau/3``."""
    s = (0.4, 1.0)
    back = area_scattering_phase(s, s, RHO, TAU, "spherical")
    fwd = area_scattering_phase(s, (math.pi - 0.4, 1.0 + math.pi), RHO, TAU, "spherical")
    assert back == pytest.approx(RHO / (3 * math.pi), rel=1e-12)
    assert fwd == pytest.approx(TAU / (3 * math.pi), rel=1e-12)

    def recalled(b):
        return (RHO + TAU) / (3 * math.pi) * (math.sin(b) - b * math.cos(b)) + TAU / math.pi * math.cos(b)

    # backscatter b = pi: recalled - pi * Gamma  = (rho+tau)/3 - tau/pi - rho/3 = tau (1/3 - 1/pi)
    assert recalled(math.pi) == pytest.approx(math.pi * back + TAU * (1 / 3 - 1 / math.pi), rel=1e-12)
    assert abs(recalled(0.0) - math.pi * fwd) > 1e-3  # = tau (1/3 - 1/pi), far above the quadrature error


@pytest.mark.parametrize("name,theta_s", [("planophile", 0.6), ("erectophile", 1.1)])
def test_gamma_normalisation(name, theta_s):
    """``int_{4pi} Gamma dOmega_v = (rho + tau) G(s)`` by :func:`scipy.integrate.dblquad` over the
    sphere of outgoing directions (mirror symmetry ``phi_v -> -phi_v`` about the sun azimuth 0
    halves the azimuth range)."""
    lad = LAD[name]
    val = integrate.dblquad(
        lambda p, t: float(area_scattering_phase((theta_s, 0.0), (t, p), RHO, TAU, lad)) * math.sin(t),
        0, math.pi, 0, math.pi, epsabs=1e-6, epsrel=1e-6)[0] * 2
    assert val == pytest.approx((RHO + TAU) * G_function(math.cos(theta_s), lad), abs=1e-5)


def test_gamma_horizontal_and_backscatter():
    """Horizontal leaves: ``rho mu_s mu_v / pi`` (viewer above), ``tau mu_s |mu_v| / pi`` (below).
    Exact backscatter for any LAD: ``rho G2 / pi`` (G2 by nested :func:`scipy.integrate.quad`)."""
    s, v, w = (0.5, 0.2), (1.0, 2.0), (2.0, 2.0)
    assert area_scattering_phase(s, v, RHO, TAU, "horizontal") == pytest.approx(
        RHO * math.cos(0.5) * math.cos(1.0) / math.pi, rel=1e-14)
    assert area_scattering_phase(s, w, RHO, TAU, "horizontal") == pytest.approx(
        TAU * math.cos(0.5) * abs(math.cos(2.0)) / math.pi, rel=1e-14)
    for name in ("erectophile", "poly"):
        om = unit(0.9, 0.0)
        G2 = leaf_normal_integral(lambda n: dot(n, om) ** 2, RAW[name])
        assert area_scattering_phase((0.9, 0.0), (0.9, 0.0), RHO, TAU, LAD[name]) == pytest.approx(
            RHO * G2 / math.pi, rel=1e-9)


# =============================================================================================
# 3. Turbid single scattering
# =============================================================================================

def test_turbid_horizontal_any_geometry():
    """Horizontal leaves: ``rho (1 - exp(-2 LAI)) / 2`` whatever the sun and view directions."""
    rng = np.random.default_rng(3)
    ts, tv = rng.uniform(0, 1.5, 50), rng.uniform(0, 1.5, 50)
    ps, pv = rng.uniform(0, 6.3, 50), rng.uniform(0, 6.3, 50)
    for lai in (0.3, 2.0, 6.0):
        np.testing.assert_allclose(brf_single_turbid((ts, ps), (tv, pv), RHO, TAU, lai, "horizontal"),
                                   RHO * -np.expm1(-2 * lai) / 2, rtol=1e-13)


@pytest.mark.parametrize("sun,view", [((0.5, 0.0), (0.5, 0.0)), ((0.3, 0.0), (1.0, 2.5)),
                                      ((1.2, 0.0), (0.7, 0.5))])
def test_turbid_spherical_depth_integral(sun, view):
    """Spherical leaves: ``pi int_0^LAI Gamma_SM / (mu_s mu_v) exp(-L (1/2mu_s + 1/2mu_v)) dL`` by
    :func:`scipy.integrate.quad`, with the closed-form Gamma of Shultis & Myneni."""
    lai = 2.5
    ms, mv = math.cos(sun[0]), math.cos(view[0])
    gam = area_scattering_phase_spherical(sun, view, RHO, TAU)
    ref = integrate.quad(lambda L: math.pi * gam / (ms * mv) * math.exp(-L * (0.5 / ms + 0.5 / mv)), 0, lai,
                         epsabs=1e-14)[0]
    assert brf_single_turbid(sun, view, RHO, TAU, lai, "spherical") == pytest.approx(ref, rel=1e-10)


def test_turbid_monte_carlo_planophile():
    """1-D photon Monte Carlo in a turbid planophile layer: first-collision depth from
    ``Exp(G_s / mu_s)`` per unit LAI, the struck leaf's normal drawn by rejection with weight
    ``g(t) |n . s|`` (uniform azimuth), scattered intensity per photon ``f |n . v|`` (``f =
    rho/pi`` same side, ``tau/pi`` opposite side) attenuated by ``exp(-G_v L / mu_v)``;
    ``BRF = pi E[...] / mu_v``. Standard error over photons."""
    rng = np.random.default_rng(11)
    sun, view, lai = (0.5, 0.0), (0.9, 2.2), 2.0
    s, v = unit(*sun), unit(*view)
    ms, mv = s[2], v[2]
    Gs, Gv = G_function(ms, "planophile"), G_function(mv, "planophile")
    n_ph = 400_000
    L = rng.exponential(ms / Gs, n_ph)
    hit = L < lai
    # rejection sampling of normals: proposal t ~ U(0, pi/2), phi ~ U(0, 2 pi); accept with
    # probability g(t) |n.s| / max(g) (max of |n.s| is 1, max g = 4/pi)
    normals = np.empty((0, 3))
    while normals.shape[0] < hit.sum():
        t = rng.uniform(0, math.pi / 2, 2 * n_ph)
        p = rng.uniform(0, 2 * math.pi, 2 * n_ph)
        nn = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=1)
        g = 2 / math.pi * (1 + np.cos(2 * t))
        acc = rng.uniform(0, 1, 2 * n_ph) < g * np.abs(nn @ s) / (4 / math.pi)
        normals = np.concatenate([normals, nn[acc]])
    nn = normals[: hit.sum()]
    a, b = nn @ s, nn @ v
    f = np.where(a * b > 0, RHO, TAU) / math.pi
    w = np.zeros(n_ph)
    w[hit] = math.pi * f * np.abs(b) * np.exp(-Gv * L[hit] / mv) / mv
    est, se = w.mean(), w.std(ddof=1) / math.sqrt(n_ph)
    ref = brf_single_turbid(sun, view, RHO, TAU, lai, "planophile")
    assert abs(est - ref) < Z * se, (est, se, ref)


# =============================================================================================
# 4. Horizontal disks with the hotspot
# =============================================================================================

def raw_disk_brf(sun, view, rho, lai, H, r):
    """The model straight from its definition: ``rho int_0^H u exp(-u int_0^z (2 - lens(s)/(pi
    r^2)) dz') dz`` with the two-disk intersection area ``lens`` and ``s = c z'``, nested quad."""
    a = math.tan(sun[0]) * np.array([math.cos(sun[1]), math.sin(sun[1])])
    b = math.tan(view[0]) * np.array([math.cos(view[1]), math.sin(view[1])])
    c = float(np.linalg.norm(a - b))
    u = lai / H

    def lens(s):
        if s >= 2 * r:
            return 0.0
        return 2 * r * r * math.acos(s / (2 * r)) - 0.5 * s * math.sqrt(4 * r * r - s * s)

    def Y(z):
        pts = [2 * r / c] if 0 < 2 * r / c < z else None
        return integrate.quad(lambda h: 2 - lens(c * h) / (math.pi * r * r), 0, z, points=pts,
                              epsabs=1e-13)[0]

    pts = [2 * r / c] if 2 * r / c < H else None
    return rho * integrate.quad(lambda z: u * math.exp(-u * Y(z)), 0, H, points=pts, epsabs=1e-12)[0]


@pytest.mark.parametrize("sun,view,r", [((0.5, 0.0), (0.3, 0.0), 0.1), ((0.5, 0.0), (0.8, math.pi), 0.05),
                                        ((0.2, 0.0), (0.25, 1.0), 0.3)])
def test_disks_raw_definition(sun, view, r):
    ref = raw_disk_brf(sun, view, RHO, 2.0, 1.5, r)
    assert brf_single_horizontal_disks(sun, view, RHO, 2.0, (0.5, 2.0), r) == pytest.approx(ref, rel=1e-9)


@pytest.mark.parametrize("lai", [0.5, 2.0, 5.0])
def test_disks_hotspot_and_small_leaf_limits(lai):
    """At the hotspot (sun = view) the return path is the incoming one: ``rho (1 - exp(-LAI))``,
    binomial ``rho (1 - (1 - LAI/N)^N)``. As ``r -> 0`` the turbid value
    ``rho (1 - exp(-2 LAI)) / 2`` is approached with excess ``~ 8 u r / (3 pi c)`` (first order in
    r: the overlap term integrates to ``int_0^inf lens(c h) dh / (pi r^2) = 8 r / (3 pi c)``)."""
    s = (0.6, 0.4)
    assert brf_single_horizontal_disks(s, s, RHO, lai, (0, 2), 0.2) == pytest.approx(
        RHO * -math.expm1(-lai), rel=1e-14)
    assert brf_single_horizontal_disks(s, s, RHO, lai, (0, 2), 0.2, n_leaves=20) == pytest.approx(
        RHO * (1 - (1 - lai / 20) ** 20), rel=1e-13)
    assert hotspot_excess(s, s, lai, (0, 2), 0.2) == pytest.approx(math.tanh(lai / 2), rel=1e-13)
    sun, view, H = (0.5, 0.0), (0.9, 2.0), 2.0
    c = math.hypot(math.tan(0.5) - math.tan(0.9) * math.cos(2.0), math.tan(0.9) * math.sin(2.0))
    turbid = brf_single_turbid(sun, view, RHO, TAU, lai, "horizontal")
    for r in (1e-3, 1e-4, 1e-5):
        first = lai / H * 8 * r / (3 * math.pi * c)
        excess = brf_single_horizontal_disks(sun, view, RHO, lai, (0, H), r) / turbid - 1
        # second-order remainder: O(first^2) plus O(u z*) from the overlap layer of depth z* = 2r/c
        assert excess == pytest.approx(first, rel=5 * (first + lai / H * 2 * r / c))


def test_excess_bound():
    """:func:`hotspot_excess_bound` bounds the excess on a grid of geometries and sizes and is
    within 1 % of it for small disks."""
    for ts in (0.1, 0.6, 1.1):
        for tv in (0.0, 0.4, 1.0):
            for dphi in (0.0, 1.0, math.pi):
                for r in (0.01, 0.1, 0.5):
                    e = hotspot_excess((ts, 0.0), (tv, dphi), 3.0, (0, 2), r)
                    bnd = hotspot_excess_bound((ts, 0.0), (tv, dphi), 3.0, (0, 2), r)
                    assert -1e-12 <= e <= bnd + 1e-12
    e = hotspot_excess((0.5, 0.0), (0.5, math.pi), 2.0, (0, 1), 1e-4)
    assert e == pytest.approx(hotspot_excess_bound((0.5, 0.0), (0.5, math.pi), 2.0, (0, 1), 1e-4), rel=0.01)


def disk_scenes_mc(rng, sun, view, lai, H, r, L, n_scenes, n_rays, n_fixed=None):
    """Brute-force scenes of horizontal disks (radius r, centres in [0, L)^2 x [0, H), periodic
    in x and y). Sun rays start at uniform points on the top z = H and go down along ``-s``;
    the first disk whose horizontal distance (minimum image) from the ray's crossing point at the
    disk's height is below r is hit; the ray toward the viewer from the hit point is blocked by
    any disk above it within r of its crossing point. Returns, per scene, the fraction of rays
    that hit a disk and see the viewer, and the hit heights of all rays (nan: no hit)."""
    es = math.tan(sun[0]) * np.array([math.cos(sun[1]), math.sin(sun[1])])
    ev = math.tan(view[0]) * np.array([math.cos(view[1]), math.sin(view[1])])
    lam = lai / (H * math.pi * r * r)
    frac, heights = np.empty(n_scenes), []
    for k in range(n_scenes):
        n = n_fixed if n_fixed is not None else rng.poisson(lam * L * L * H)
        cx, cy, cz = rng.uniform(0, L, n), rng.uniform(0, L, n), rng.uniform(0, H, n)
        x0, y0 = rng.uniform(0, L, n_rays), rng.uniform(0, L, n_rays)
        depth = H - cz  # (n,)
        px = x0[:, None] - depth[None, :] * es[0]
        py = y0[:, None] - depth[None, :] * es[1]
        dx = (px - cx + 0.5 * L) % L - 0.5 * L
        dy = (py - cy + 0.5 * L) % L - 0.5 * L
        hits = dx * dx + dy * dy < r * r
        zh = np.where(hits, cz[None, :], -np.inf).max(axis=1) if n else np.full(n_rays, -np.inf)
        got = np.isfinite(zh)
        zh = np.where(got, zh, 0.0)  # rays without a hit: placeholder, discarded below
        hx = x0 - (H - zh) * es[0]
        hy = y0 - (H - zh) * es[1]
        up = cz[None, :] - zh[:, None]  # height of each disk above the hit point
        qx = hx[:, None] + up * ev[0]
        qy = hy[:, None] + up * ev[1]
        dx = (qx - cx + 0.5 * L) % L - 0.5 * L
        dy = (qy - cy + 0.5 * L) % L - 0.5 * L
        blocked = ((dx * dx + dy * dy < r * r) & (up > 0)).any(axis=1) if n else np.zeros(n_rays, bool)
        frac[k] = np.mean(got & ~blocked)
        heights.append(np.where(got, zh, np.nan))
    return frac, np.concatenate(heights)


@pytest.mark.parametrize("sun,view", [((math.radians(30), 0.0), (math.radians(20), 0.0)),
                                      ((math.radians(30), 0.0), (math.radians(45), math.pi))])
def test_disks_monte_carlo_poisson(sun, view):
    """Poisson disks (LAI 2, depth 1 m, r = 0.1 m) in a 2 m periodic box (``4 r <= L`` and
    ``c H <= L - 2r`` hold): the exact model within 3 standard errors (scenes as the units), the
    turbid value (no hotspot) excluded."""
    rng = np.random.default_rng(2024)
    lai, H, r, L = 2.0, 1.0, 0.1, 2.0
    frac, _ = disk_scenes_mc(rng, sun, view, lai, H, r, L, n_scenes=60, n_rays=2000)
    est, se = frac.mean(), frac.std(ddof=1) / math.sqrt(frac.size)
    ref = brf_single_horizontal_disks(sun, view, 1.0, lai, (0, H), r)
    turbid = -math.expm1(-2 * lai) / 2
    assert abs(est - ref) < Z * se, (est, se, ref)
    assert abs(est - turbid) > 5 * se


def test_disks_monte_carlo_fixed_count():
    """Six disks (LAI 1, r = 0.23 m) in a 1 m periodic box per scene: the binomial form
    (``n_leaves``) within 3 standard errors, off the hotspot and at it; the Poisson form excluded
    at the hotspot."""
    rng = np.random.default_rng(99)
    lai, H, L, n = 1.0, 1.0, 1.0, 6
    r = math.sqrt(lai * L * L / (n * math.pi))
    for sun, view in (((math.radians(30), 0.0), (math.radians(20), 0.0)),
                      ((math.radians(30), 0.0), (math.radians(30), 0.0))):
        frac, _ = disk_scenes_mc(rng, sun, view, lai, H, r, L, n_scenes=3000, n_rays=100, n_fixed=n)
        est, se = frac.mean(), frac.std(ddof=1) / math.sqrt(frac.size)
        ref = brf_single_horizontal_disks(sun, view, 1.0, lai, (0, H), r, n_leaves=n)
        assert abs(est - ref) < Z * se, (est, se, ref)
    assert abs(est - brf_single_horizontal_disks(sun, view, 1.0, lai, (0, H), r)) > 5 * se


# =============================================================================================
# 5. Lidar
# =============================================================================================

def test_range_equation_patch_integration():
    """Direct radiometric sum: a collimated beam (radius 5 cm, along +x from the origin) on a
    Lambertian plane at 10 m tilted by the incidence angle; each lit element has radiance
    ``rho F cos(i) / pi`` and sends ``L dA cos(e) cos(r) dA_r / d^2`` to each element of a
    receiver disk (radius 5 cm, facing +x) at the origin. Relative deviation from the far-field
    formula is of order ``(size / range)^2 tan^2 i`` (< 1e-4 here); tolerance 5e-4."""
    R, b, a_r, rho = 10.0, 0.05, 0.05, 0.3

    def polar_grid(radius, nr, nt):
        rr = (np.arange(nr) + 0.5) / nr * radius
        tt = (np.arange(nt) + 0.5) / nt * 2 * math.pi
        RR, TT = np.meshgrid(rr, tt, indexing="ij")
        dA = (radius / nr) * RR * (2 * math.pi / nt)
        return (RR * np.cos(TT)).ravel(), (RR * np.sin(TT)).ravel(), dA.ravel()

    by, bz, dAb = polar_grid(b, 24, 48)
    ry, rz, dAr = polar_grid(a_r, 12, 24)
    for inc in (0.0, 0.5, 1.0):
        nrm = np.array([-math.cos(inc), math.sin(inc), 0.0])  # faces the lidar, tilted about z
        # beam sub-ray (x, by, bz) meets the plane n.(p - (R,0,0)) = 0
        x = R - nrm[1] * by / nrm[0]
        P = np.stack([x, by, bz], axis=1)
        dA = dAb / math.cos(inc)  # plane area per beam cross-section area
        Lrad = rho * 1.0 * math.cos(inc) / math.pi  # F = 1 W m^-2
        Q = np.stack([np.zeros_like(ry), ry, rz], axis=1)
        d = Q[None, :, :] - P[:, None, :]
        dist = np.linalg.norm(d, axis=2)
        cos_e = (d @ nrm) / dist
        cos_r = -d[:, :, 0] / dist  # receiver normal +x, light arrives along -x
        received = np.sum(Lrad * dA[:, None] * cos_e * cos_r * dAr[None, :] / dist**2)
        emitted = dAb.sum()
        ref = range_equation(rho, dAr.sum(), math.cos(inc), R)
        assert received / emitted == pytest.approx(ref, rel=5e-4)


@pytest.mark.parametrize("lai", [0.0, 1.0, 3.0])
def test_lidar_closed_forms(lai):
    """Spherical leaves: ``(2 rho / 3)(1 - exp(-LAI/2))`` and ``rho_g exp(-LAI/2)`` (nadir);
    horizontal leaves: ``rho (1 - exp(-LAI))``; general LAD and zenith: ``pi Gamma(s, s) / G
    (1 - P_gap)`` with ``Gamma`` from the leaf-normal quadrature (exact backscatter) and a bare
    Lambertian ground ``rho_g cos(theta)``, the apparent reflectance of :func:`range_equation`."""
    rho, rho_g = 0.45, 0.2
    rc, rg = lidar_apparent_reflectance_nadir(rho, rho_g, lai, "spherical")
    assert rc == pytest.approx(2 * rho / 3 * -math.expm1(-lai / 2), rel=1e-13, abs=1e-300)
    assert rg == pytest.approx(rho_g * math.exp(-lai / 2), rel=1e-13)
    rc, rg = lidar_apparent_reflectance_nadir(rho, rho_g, lai, "horizontal")
    assert rc == pytest.approx(rho * -math.expm1(-lai), rel=1e-13, abs=1e-300)
    for lad in ("planophile", g_poly):
        for th in (0.0, 0.7):
            G = G_function(math.cos(th), lad)
            back = area_scattering_phase((th, 0.0), (th, 0.0), rho, 0.3, lad)
            p_gap = math.exp(-G * lai / math.cos(th))
            rc, rg = lidar_apparent_reflectance(rho, rho_g, lai, lad, zenith=th)
            assert rc == pytest.approx(math.pi * back / G * (1 - p_gap), rel=1e-9, abs=1e-300)
            assert rg == pytest.approx(rho_g * math.cos(th) * p_gap, rel=1e-13)
    assert lidar_apparent_reflectance(rho, rho_g, 0.0, "erectophile", 0.4)[1] == pytest.approx(
        range_equation(rho_g, 1.0, math.cos(0.4), 1.0) * math.pi, rel=1e-14)


def test_lidar_monte_carlo_tilted_disks():
    """Poisson disks with spherically distributed normals (``cos theta_L ~ U(0, 1)``), LAI 2,
    r = 5 cm, in a 1 m periodic box; vertical beams at uniform points; the first disk hit returns
    ``rho |n_z|`` (range equation for a leaf filling the thin beam), a miss returns ``rho_g``.
    Reference ``(2 rho / 3)(1 - e^{-1})`` and ``rho_g e^{-1}``; 3 standard errors over scenes."""
    rng = np.random.default_rng(5)
    lai, H, r, L, rho, rho_g = 2.0, 1.0, 0.05, 1.0, 1.0, 1.0
    lam = lai / (H * math.pi * r * r)
    canopy, ground = [], []
    for _ in range(40):
        n = rng.poisson(lam * L * L * H)
        c = np.stack([rng.uniform(0, L, n), rng.uniform(0, L, n), rng.uniform(0, H, n)], axis=1)
        cos_t = rng.uniform(0, 1, n)
        ph = rng.uniform(0, 2 * math.pi, n)
        sin_t = np.sqrt(1 - cos_t**2)
        nx, ny, nz = sin_t * np.cos(ph), sin_t * np.sin(ph), cos_t
        x0, y0 = rng.uniform(0, L, 1500), rng.uniform(0, L, 1500)
        dx = (x0[:, None] - c[:, 0] + 0.5 * L) % L - 0.5 * L
        dy = (y0[:, None] - c[:, 1] + 0.5 * L) % L - 0.5 * L
        with np.errstate(divide="ignore", invalid="ignore"):
            dz = -(nx * dx + ny * dy) / nz  # the beam meets the disk's plane at height c_z + dz
            inside = dx * dx + dy * dy + dz * dz < r * r
        zhit = np.where(inside, c[:, 2] + dz, -np.inf)
        j = np.argmax(zhit, axis=1)
        got = np.isfinite(zhit[np.arange(x0.size), j])
        canopy.append(np.mean(np.where(got, rho * nz[j], 0.0)))
        ground.append(np.mean(np.where(got, 0.0, rho_g)))
    canopy, ground = np.array(canopy), np.array(ground)
    rc, rg = lidar_apparent_reflectance_nadir(rho, rho_g, lai, "spherical")
    for est, ref in ((canopy, rc), (ground, rg)):
        assert abs(est.mean() - ref) < Z * est.std(ddof=1) / math.sqrt(est.size), (est.mean(), ref)


def test_lidar_profile_horizontal_disks():
    """Nadir waveform of Poisson horizontal disks (hits at the disk heights): the fraction of
    vertical beams first hitting in each height bin against :func:`lidar_canopy_profile_nadir`
    (horizontal leaves, ``G2 / G = 1``), 3 standard errors over scenes per bin; the bins add up to
    the total canopy return."""
    rng = np.random.default_rng(17)
    lai, H, r, L = 2.0, 1.0, 0.1, 1.0
    edges = np.linspace(-0.2, 1.2, 8)
    n_scenes, n_rays = 40, 1500
    counts = np.empty((n_scenes, edges.size - 1))
    for k in range(n_scenes):
        _, zh = disk_scenes_mc(rng, (0.0, 0.0), (0.0, 0.0), lai, H, r, L, 1, n_rays)
        counts[k] = np.histogram(zh[np.isfinite(zh)], bins=edges)[0] / n_rays
    ref = lidar_canopy_profile_nadir(1.0, lai, "horizontal", (0.0, H), edges)
    est, se = counts.mean(axis=0), counts.std(axis=0, ddof=1) / math.sqrt(n_scenes)
    assert ref[0] == 0.0 and ref[-1] == 0.0 and est[0] == 0.0 and est[-1] == 0.0
    inner = slice(1, -1)
    assert np.all(np.abs(est[inner] - ref[inner]) < Z * se[inner]), (est, se, ref)
    total = lidar_apparent_reflectance_nadir(1.0, 0.0, lai, "horizontal")[0]
    assert ref.sum() == pytest.approx(total, rel=1e-13)
