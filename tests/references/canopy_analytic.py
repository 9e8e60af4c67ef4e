"""Analytic references for canopy radiative transfer, independent of ``canopyrt``.

Plain numpy only (no scipy, no ``canopyrt`` import), so that tests of the photon tracer compare
against formulas that share no code with it. Angles in radians; areas in m^2 (any consistent unit
works, only ratios enter); fluxes are fractions of the incident *horizontal* irradiance.

Contents
--------
1. Direct-beam gap fraction of a random leaf layer: Beer-Lambert and its finite-leaf (binomial)
   form, the distance between the two, a bound on the scene-to-scene spread of the gap fraction,
   and the diffuse (sky-weighted) gap fraction.
2. Horizontal bi-Lambertian leaves over a Lambertian ground: the two-stream problem, which is
   exact for such leaves in the limit of small leaves (small against the layer depth too),
   solved with matrix exponentials.
3. Bare soil.

References
----------
* Ross, J. (1981). *The Radiation Regime and Architecture of Plant Stands*. Junk, The Hague.
  (G-function, Beer-Lambert gap fraction ``exp(-G LAI / cos theta)``.)
* Nilson, T. (1971). A theoretical analysis of the frequency of gaps in plant stands.
  *Agricultural Meteorology* 8, 25-38. (Binomial model: ``P_gap = (1 - G a / (A cos theta))^N``
  for ``N`` independent leaves of area ``a`` on area ``A``; Poisson/Beer limit as ``N -> inf``.)
* Kubelka, P. & Munk, F. (1931). Ein Beitrag zur Optik der Farbanstriche. *Z. techn. Physik*
  12, 593-601; Kubelka, P. (1948). New contributions to the optics of intensely light-scattering
  materials. Part I. *JOSA* 38, 448-457. (The two-flux equations and their closed-form
  solution; for horizontal leaves the canopy problem is exactly of this form, see
  :func:`two_stream_horizontal`.)
* Meador, W. E. & Weaver, W. R. (1980). Two-stream approximations to radiative transfer in
  planetary atmospheres. *J. Atmos. Sci.* 37, 630-643. (Two-stream with a direct source.)
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "gap_beer",
    "gap_finite",
    "finite_leaf_bound",
    "gap_realisation_std_bound",
    "diffuse_gap",
    "diffuse_gap_isotropic",
    "extinction_finite_leaves",
    "two_stream_horizontal",
    "bare_soil",
    "RAMI_RED",
    "RAMI_NIR",
]

#: RAMI homogeneous-canopy optical properties, red band: leaf reflectance, transmittance, soil.
RAMI_RED = {"rho": 0.0546, "tau": 0.0149, "rho_g": 0.127}
#: RAMI homogeneous-canopy optical properties, near-infrared band.
RAMI_NIR = {"rho": 0.4957, "tau": 0.4409, "rho_g": 0.159}


def _out(x):
    """A Python float for 0-d results, the array otherwise."""
    x = np.asarray(x, dtype=np.float64)
    return float(x) if x.ndim == 0 else x


def _cos_zenith(sun_zenith_rad):
    theta = np.asarray(sun_zenith_rad, dtype=np.float64)
    if not np.all(np.abs(theta) < 0.5 * math.pi):
        raise ValueError("sun zenith must be in [0, pi/2) radians")
    return np.cos(theta)


# =============================================================================================
# 1. Gap fractions
# =============================================================================================

def gap_beer(G, lai, sun_zenith_rad):
    """Beer-Lambert direct-beam gap fraction ``exp(-G LAI / cos theta_s)`` (Ross 1981).

    Parameters
    ----------
    G : float or array
        The G-function of the leaf angle distribution in the beam direction (dimensionless): the
        mean projection ``E|n . s|`` of a unit leaf normal ``n`` on the beam direction ``s``.
    lai : float or array
        Leaf area index (one-sided leaf area per unit ground area, m^2 m^-2).
    sun_zenith_rad : float or array
        Beam zenith angle ``theta_s`` (radians), in ``[0, pi/2)``.

    Returns
    -------
    float or array
        Probability that a ray crossing the whole layer at zenith ``theta_s`` hits no leaf
        (= uncollided fraction of the incident horizontal irradiance reaching the ground).
        This is the ``N -> inf`` limit, at fixed LAI, of :func:`gap_finite` (Poisson leaves).
    """
    mu = _cos_zenith(sun_zenith_rad)
    return _out(np.exp(-np.asarray(G, dtype=np.float64) * np.asarray(lai, dtype=np.float64) / mu))


def _shadow_fraction(G, leaf_area, plot_area, sun_zenith_rad):
    """``x = a G / (A cos theta_s)``: mean shadow area of one leaf over the plot area."""
    mu = _cos_zenith(sun_zenith_rad)
    x = np.asarray(G, dtype=np.float64) * np.asarray(leaf_area, dtype=np.float64) / (
        np.asarray(plot_area, dtype=np.float64) * mu)
    if np.any(x < 0.0) or np.any(x > 1.0):
        raise ValueError("a G / (A cos theta_s) must lie in [0, 1]: leaf shadow larger than the plot")
    return x


def gap_finite(G, n_leaves, leaf_area, plot_area, sun_zenith_rad):
    """Exact direct-beam gap fraction of ``N`` independent finite leaves (Nilson 1971).

    ``P_gap = (1 - a G(theta_s) / (A cos theta_s))^N``.

    Derivation. Leaf ``i`` (one-sided area ``a``, unit normal ``n_i``) is placed with its
    horizontal position uniform over a periodic plot of area ``A`` and its normal drawn i.i.d.
    from the leaf angle distribution. Its shadow cast on the ground plane along the beam
    direction ``s`` has area ``a |n_i . s| / cos theta_s``; the leaf height only shifts the shadow
    horizontally, which on a torus changes nothing. A fixed ray (equivalently a fixed ground
    point) lies in that shadow with probability ``shadow area / A``, provided the wrapped shadow
    does not overlap itself (its extent is smaller than the plot in x and in y). Averaging over the
    orientation gives the miss probability ``1 - a G / (A cos theta_s)`` with
    ``G = E|n . s|``, and independence of the leaves gives the product. As ``N -> inf`` at fixed
    ``LAI = N a / A``, ``(1 - G LAI / (N cos theta_s))^N -> exp(-G LAI / cos theta_s)``
    (:func:`gap_beer`). The finite form is always *below* Beer-Lambert
    (``ln(1 - x) <= -x``): finite leaves leave fewer gaps than a turbid medium of the same LAI.

    Scope in a tracer scene: the result is the probability for a ray that crosses the whole leaf
    layer. Leaves that are kept wholly inside their layer in height (their centres not uniform
    near the layer's top and bottom) still satisfy it, since heights do not matter for a full
    crossing; leaves that straddle the plot edge must be wrapped periodically (each leaf's area
    counted once) so that the horizontal position is uniform on the torus. Rejecting or clipping
    leaves at the plot edge would break the formula. It is the expectation over scene
    realisations: a single scene's gap fraction scatters around it
    (:func:`gap_realisation_std_bound`).

    Parameters
    ----------
    G : float
        G-function in the beam direction (dimensionless).
    n_leaves : int
        Number of leaves ``N`` in the layer.
    leaf_area : float
        One-sided area of one leaf ``a`` (m^2).
    plot_area : float
        Area of the periodic plot ``A`` (m^2).
    sun_zenith_rad : float
        Beam zenith (radians).

    Returns
    -------
    float
        Gap fraction (dimensionless, in [0, 1]).
    """
    x = _shadow_fraction(G, leaf_area, plot_area, sun_zenith_rad)
    n = np.asarray(n_leaves, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.exp(n * np.log1p(-x))  # x = 1 gives 0 (for N > 0)
    return _out(np.where(n == 0, 1.0, p))


def finite_leaf_bound(G, n_leaves, leaf_area, plot_area, sun_zenith_rad):
    """``|gap_finite - gap_beer|`` at the same LAI ``= N a / A``: the finite-leaf effect.

    Returns the exact difference ``exp(-N x) - (1 - x)^N >= 0`` with
    ``x = a G / (A cos theta_s)``, computed without cancellation. It obeys the bound
    ``exp(-N x) - (1 - x)^N <= N x exp(-N x) * x / (2 (1 - x)) <= x / (2 e (1 - x))``
    (from ``ln(1 - x) >= -x - x^2 / (2 (1 - x))``), i.e. it vanishes like the leaf-to-plot area
    ratio: a tracer result on finite leaves may be compared with Beer-Lambert only with this much
    extra allowance, or with :func:`gap_finite` directly.

    Parameters and units as in :func:`gap_finite`. Returns a dimensionless float.
    """
    x = _shadow_fraction(G, leaf_area, plot_area, sun_zenith_rad)
    n = np.asarray(n_leaves, dtype=np.float64)
    beer = np.exp(-n * x)
    with np.errstate(divide="ignore", invalid="ignore"):
        # (1-x)^N = e^{-Nx} e^{N (ln(1-x) + x)}, so the difference is e^{-Nx} (-expm1(N (ln(1-x) + x)))
        d = beer * -np.expm1(n * (np.log1p(-x) + x))
    d = np.where(n == 0, 0.0, np.where(x < 1.0, d, beer))
    return _out(np.abs(d))


def gap_realisation_std_bound(G, n_leaves, leaf_area, plot_area, sun_zenith_rad, G2=None):
    """Upper bound on the standard deviation of one scene's gap fraction about :func:`gap_finite`.

    A single scene (one draw of leaf positions and orientations) has a realised gap fraction
    ``g_r``, the fraction of the plot not covered by any leaf shadow; only its expectation is
    :func:`gap_finite`. Exactly,
    ``Var[g_r] = P^2 (1/A) integral over the torus of ((1 + delta(d))^N - 1) dd`` with
    ``delta(d) = (gbar(d) - x^2) / (1 - x)^2``, ``x = E[sigma] / A`` (``sigma`` the shadow area of a
    leaf) and ``gbar(d) = E[overlap of a shadow with its translate by d] / A``: two ground points
    ``d`` apart are both lit with probability ``(1 - 2x + gbar(d))^N``. Since ``0 <= gbar <= x``
    and ``(1/A) integral gbar dd = E[sigma^2] / A^2 = kappa x^2`` (a set's covariogram integrates
    to its squared area), ``kappa = E[sigma^2] / E[sigma]^2 = G2 / G^2``, splitting
    ``(1 + delta)^N - 1 = N delta + R(delta)`` and bounding the convex ``R`` by its chord over
    ``[delta_min, delta_max] = [-x^2 / (1 - x)^2, x / (1 - x)]`` gives

    ``Var[g_r] <= P^2 [N x^2 (kappa - 1) / (1 - x)^2 + R(delta_min)
    + kappa x (R(delta_max) - R(delta_min))]``, ``R(delta) = (1 + delta)^N - 1 - N delta``.

    With a fixed number of leaves the first-order term cancels for equal shadows
    (``kappa = 1``): the spread then comes only from shadow overlaps. For ``N x`` of order 1 the
    bound is within a factor of about 2 in standard deviation (checked against brute-force
    scenes in ``tests/test_references.py``). It is why a tracer test on one scene must either use
    many small leaves (``x`` tiny), average over scene seeds, or compare against the realised
    geometry of that scene, and not put the ensemble formula inside a ray-count error bar.

    Parameters
    ----------
    G, n_leaves, leaf_area, plot_area, sun_zenith_rad
        As in :func:`gap_finite`.
    G2 : float, optional
        Second moment ``E[|n . s|^2]`` of the leaf normal projection on the beam direction.
        Default ``G**2`` (all leaves cast equal shadows, e.g. horizontal leaves). For normals
        uniform on the hemisphere (spherical LAD) ``|n . s|`` is uniform on [0, 1]: ``G2 = 1/3``.

    Returns
    -------
    float
        Bound on the standard deviation (dimensionless, in gap-fraction units).
    """
    x = _shadow_fraction(G, leaf_area, plot_area, sun_zenith_rad)
    G = np.asarray(G, dtype=np.float64)
    kappa = 1.0 if G2 is None else np.asarray(G2, dtype=np.float64) / G**2
    n = np.asarray(n_leaves, dtype=np.float64)
    p = np.asarray(gap_finite(G, n_leaves, leaf_area, plot_area, sun_zenith_rad))

    def R(delta):
        return np.expm1(n * np.log1p(delta)) - n * delta

    d_min = -(x**2) / (1.0 - x) ** 2
    d_max = x / (1.0 - x)
    with np.errstate(over="ignore", invalid="ignore"):
        var = p**2 * (n * x**2 * (kappa - 1.0) / (1.0 - x) ** 2 + R(d_min) + kappa * x * (R(d_max) - R(d_min)))
    return _out(np.sqrt(np.maximum(np.nan_to_num(var, nan=0.0), 0.0)))


def _gauss_legendre(a, b, n_panels, order):
    """Composite Gauss-Legendre nodes and weights on [a, b]."""
    t, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(a, b, n_panels + 1)
    h = np.diff(edges)
    x = (edges[:-1, None] + 0.5 * h[:, None] * (t[None, :] + 1.0)).ravel()
    wt = (0.5 * h[:, None] * w[None, :]).ravel()
    return x, wt


def _sky_weight(sky, mu):
    if callable(sky):
        return np.asarray(sky(mu), dtype=np.float64) * np.ones_like(mu)
    if sky == "isotropic":
        return np.ones_like(mu)
    if sky in ("cie_overcast", "overcast"):
        return (1.0 + 2.0 * mu) / 3.0
    raise ValueError(f"unknown sky {sky!r}")


def diffuse_gap(G_func, lai, sky="isotropic"):
    """Gap fraction for diffuse sky light: sky-radiance-weighted mean of the direct gap fraction.

    ``P_diff = integral_0^1 L(mu) exp(-G(mu) LAI / mu) mu dmu / integral_0^1 L(mu) mu dmu``
    (azimuthally symmetric sky and leaf distribution): the uncollided fraction of the incident
    horizontal diffuse irradiance that reaches the ground, for Beer-Lambert (Poisson) leaves.
    Composite Gauss-Legendre quadrature over the zenith angle ``theta`` in ``[0, pi/2]`` (32
    panels x 24 nodes; the integrand's derivatives all vanish at ``theta = pi/2``, and
    G-functions with a ``sin theta`` term, such as vertical leaves', are smooth in ``theta`` but
    not in ``mu``): ~1e-13 for G smooth in ``theta``, less where G has a kink.

    Parameters
    ----------
    G_func : callable or float
        ``G(mu)`` with ``mu = cos(view zenith)``, vectorised over a numpy array; a number means
        a constant G (0.5 for the spherical LAD). For an LAD object taking zenith angles, pass
        ``lambda mu: lad.G(np.arccos(mu))``.
    lai : float
        Leaf area index (m^2 m^-2).
    sky : {"isotropic", "cie_overcast"} or callable
        Sky radiance shape ``L(mu)``: constant; CIE standard overcast ``(1 + 2 mu) / 3``
        (Moon & Spencer 1942; CIE 2003 type 16); or a callable of ``mu``.

    Returns
    -------
    float
        Diffuse gap fraction (dimensionless). Spherical LAD: isotropic ``2 E3(LAI / 2)``; CIE
        overcast ``(6/7) (E3(LAI/2) + 2 E4(LAI/2))`` (``En`` the exponential integrals, from
        ``integral_0^1 exp(-x/mu) mu^m dmu = E_{m+2}(x)``).
    """
    theta, wt = _gauss_legendre(0.0, 0.5 * math.pi, 32, 24)
    mu = np.cos(theta)
    wt = wt * np.sin(theta)  # d mu = sin(theta) d theta
    g = np.asarray(G_func(mu), dtype=np.float64) if callable(G_func) else np.full_like(mu, float(G_func))
    L = _sky_weight(sky, mu)
    num = np.sum(wt * L * mu * np.exp(-g * float(lai) / mu))
    den = np.sum(wt * L * mu)
    return float(num / den)


def diffuse_gap_isotropic(G_func, lai):
    """Gap fraction under an isotropic sky: ``2 integral_0^1 exp(-G(mu) LAI / mu) mu dmu``.

    Spherical LAD (``G = 1/2``): ``2 E3(LAI / 2)``. ``G_func`` is a callable of
    ``mu = cos(zenith)`` or a constant; ``lai`` in m^2 m^-2. See :func:`diffuse_gap`.
    """
    return diffuse_gap(G_func, lai, sky="isotropic")


# =============================================================================================
# 2. Horizontal leaves: two-stream
# =============================================================================================

def extinction_finite_leaves(leaf_area, plot_area):
    """Extinction per unit LAI for a layer of independent finite horizontal leaves.

    ``k = -ln(1 - a/A) / (a/A)`` (``>= 1``, ``-> 1 + a / (2A)`` as the leaves shrink). With
    ``LAI = N a / A`` this makes ``exp(-k LAI) = (1 - a/A)^N``, the exact probability
    (:func:`gap_finite` with ``G / cos theta = 1``) that a ray in *any* direction crosses the
    whole layer of ``N`` horizontal leaves of area ``a`` (m^2) on a plot of area ``A`` (m^2)
    without a hit.

    Only the whole-layer crossing is exact. Inside the layer the binomial model gives
    ``(1 - f a/A)^N`` for a crossing of a fraction ``f`` of the layer depth, not
    ``(1 - a/A)^{f N}``; and a scattered photon's later paths are correlated with the leaves it
    has already missed (the hotspot effect: a photon sent back near its incoming path meets the
    gap it came through and escapes more easily), an effect that grows with (leaf size / layer
    depth). So :func:`two_stream_horizontal` with this ``k`` gives the uncollided ground
    irradiance exactly, and the scattered terms only in the limit of leaves small against both
    the plot and the layer depth. Indicative size, from a 3-D brute-force simulation of square
    leaves (LAI 3, sun zenith 30 deg, RAMI NIR leaf and soil, two-stream albedo 0.535): the
    albedo is higher by 0.026 / 0.014 / 0.009 / 0.001 (+-0.0015) for side / depth = 0.2 / 0.1 /
    0.05 / 0.0125, and the ground irradiance lower by about as much
    (``tests/test_references.py`` checks both ends).
    """
    x = float(leaf_area) / float(plot_area)
    if not 0.0 <= x < 1.0:
        raise ValueError("leaf_area / plot_area must be in [0, 1)")
    return 1.0 if x == 0.0 else -math.log1p(-x) / x


def _expm(a):
    """Matrix exponential of a small square matrix: scaling and squaring with a Taylor series.

    The matrix is scaled by ``2^-s`` so that its infinity norm is at most 1/2, the Taylor
    series is summed until its terms stop changing the sum (at most 30 terms; the remainder is
    below ``0.5^31 / 31!``), and the result squared ``s`` times. Works for defective matrices
    (the conservative two-stream matrix has a Jordan block), where eigendecomposition fails.
    """
    a = np.asarray(a, dtype=np.float64)
    norm = np.max(np.sum(np.abs(a), axis=1)) if a.size else 0.0
    s = max(0, int(math.ceil(math.log2(norm / 0.5)))) if norm > 0.5 else 0
    b = a / 2.0**s
    result = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for j in range(1, 31):
        term = term @ b / j
        result = result + term
        if np.max(np.abs(term)) <= 1e-18 * np.max(np.abs(result)):
            break
    for _ in range(s):
        result = result @ result
    return result


def _two_stream_matrix(rho, tau, k):
    """``dy/dL = M y`` for ``y = (S, F_down, F_up, I)``, ``I(L) = int_0^L (S + F_down + F_up)``."""
    return np.array([
        [-k, 0.0, 0.0, 0.0],
        [k * tau, -k * (1.0 - tau), k * rho, 0.0],
        [-k * rho, -k * rho, k * (1.0 - tau), 0.0],
        [1.0, 1.0, 1.0, 0.0],
    ])


def two_stream_horizontal(rho, tau, rho_g, lai, k=1.0):
    """Fluxes in a layer of horizontal bi-Lambertian leaves over a Lambertian ground.

    Physics. For a horizontal leaf of area ``a`` at a random height and horizontal position on a
    plot of area ``A``, a ray in *any* direction that crosses its height hits it with probability
    ``a / A`` (its shadow on a horizontal plane is the leaf itself, whatever the zenith). The
    interception of a beam carrying horizontal flux ``F`` across a leaf area increment ``dL`` is
    therefore ``k F dL`` for every direction, and the angular distribution of the light does not
    matter: the fluxes obey exactly a two-flux (Kubelka-Munk) system. With ``L`` the cumulative
    leaf area index from the top (``0 <= L <= LAI``), ``S`` the uncollided downward flux,
    ``F_down`` the collided downward flux and ``F_up`` the upward flux (all horizontal fluxes,
    fractions of the incident one), and noting that leaves lit from above (flux ``S + F_down``
    arriving on their upper side) reflect ``rho`` of it up and transmit ``tau`` down, leaves lit
    from below (``F_up`` on the lower side) reflect ``rho`` down and transmit ``tau`` up:

    * ``dS/dL = -k S``;
    * ``dF_down/dL = -k F_down + k tau (S + F_down) + k rho F_up``
      (downward flux lost by interception, regained by transmission of light from above and
      reflection of light from below);
    * ``-dF_up/dL = -k F_up + k tau F_up + k rho (S + F_down)``
      (``F_up`` travels towards smaller ``L``; the same balance: lost by interception,
      regained by transmission of light from below and reflection of light from above).

    Both leaf sides are taken to have the same ``rho`` and ``tau``; scattered light is
    bi-Lambertian, but for horizontal leaves only the up/down split matters. Boundary
    conditions: ``S(0) = 1``, ``F_down(0) = 0`` (sun or sky light enters uncollided; any
    illumination gives the same answer for horizontal leaves), and at the ground
    ``F_up(LAI) = rho_g (S + F_down)(LAI)``. Leaves absorb ``k (1 - rho - tau)
    (S + F_down + F_up)`` per unit ``L``.

    Exactness: in the limit of leaves small against the plot and the layer depth (``k = 1``,
    Poisson leaves). For ``N`` finite leaves of area ``a`` on a plot ``A`` use
    ``k =`` :func:`extinction_finite_leaves` ``(a, A)``; then
    the direct ground irradiance ``(1 - a/A)^N`` is exact but the scattered terms carry a
    hotspot error that grows with leaf size / layer depth (about +0.01 in NIR albedo at
    side / depth = 0.05; see that function): tracer scenes meant to match this reference need
    leaves small against the layer depth (side / depth <~ 0.01) as well as against the plot.

    Solution. ``y = (S, F_down, F_up, I)`` with ``I' = S + F_down + F_up`` satisfies
    ``y' = M y`` (constant ``M``). The depth is split into sub-layers of optical depth at most
    1/4; each is propagated with its own matrix exponential (:func:`_expm`, scaling and
    squaring), and the node values and the four boundary conditions are solved for together as
    one linear system (multiple shooting), which stays well conditioned at any LAI, unlike
    shooting across the whole layer with ``exp(M LAI)`` (a mode growing like
    ``exp(k sqrt((1 - tau)^2 - rho^2) L)``). Canopy absorption comes from ``I(LAI)``, not from
    the energy balance, so ``albedo + canopy_absorption + ground_absorption = 1`` is a check.

    Parameters
    ----------
    rho, tau : float
        Leaf hemispherical reflectance and transmittance (``rho + tau <= 1``).
    rho_g : float
        Ground (Lambertian) reflectance.
    lai : float
        Leaf area index (m^2 m^-2), ``>= 0``.
    k : float
        Extinction per unit LAI (1 for small leaves).

    Returns
    -------
    dict
        ``albedo`` (upward flux at the top), ``canopy_absorption``, ``ground_absorption``,
        ``ground_irradiance`` (total downward flux at the ground, ``S + F_down``),
        ``ground_irradiance_direct`` (``S(LAI) = exp(-k LAI)``, uncollided),
        ``ground_irradiance_diffuse`` (``F_down(LAI)``), all fractions of the incident horizontal
        irradiance; ``lai``, ``k``; and two callables:

        * ``profile(L)``: dict of arrays ``S``, ``F_down``, ``F_up`` and ``absorbed_above``
          (canopy absorption between the top and ``L``) at cumulative LAI values ``L``;
        * ``absorption_profile(edges)``: canopy absorption in each layer between consecutive
          cumulative-LAI ``edges`` (array of length ``len(edges) - 1``).
    """
    rho, tau, rho_g, lai, k = map(float, (rho, tau, rho_g, lai, k))
    if rho < 0 or tau < 0 or rho + tau > 1.0 + 1e-15:
        raise ValueError("need rho, tau >= 0 and rho + tau <= 1")
    if not 0.0 <= rho_g <= 1.0:
        raise ValueError("need 0 <= rho_g <= 1")
    if lai < 0 or k <= 0:
        raise ValueError("need lai >= 0 and k > 0")
    M = _two_stream_matrix(rho, tau, k)
    m = int(math.ceil(k * lai / 0.25)) if lai > 0 else 0
    h = lai / m if m else 0.0
    E = _expm(M * h) if m else np.eye(4)
    n = 4 * (m + 1)
    A = np.zeros((n, n))
    b = np.zeros(n)
    for j in range(m):  # y_{j+1} - E y_j = 0
        r = 4 * j
        A[r:r + 4, r:r + 4] = -E
        A[r:r + 4, r + 4:r + 8] = np.eye(4)
    r = 4 * m
    A[r, 0] = 1.0                      # S(0) = 1
    b[r] = 1.0
    A[r + 1, 1] = 1.0                  # F_down(0) = 0
    A[r + 2, 3] = 1.0                  # I(0) = 0
    last = 4 * m                       # F_up(LAI) = rho_g (S + F_down)(LAI)
    A[r + 3, last + 2] = 1.0
    A[r + 3, last + 0] = -rho_g
    A[r + 3, last + 1] = -rho_g
    nodes = np.linalg.solve(A, b).reshape(m + 1, 4)
    w_abs = k * (1.0 - rho - tau)
    absorb_rate = max(w_abs, 0.0)

    def _state(L):
        L = np.atleast_1d(np.asarray(L, dtype=np.float64))
        if np.any(L < -1e-12) or np.any(L > lai * (1 + 1e-12) + 1e-12):
            raise ValueError("cumulative LAI outside [0, lai]")
        L = np.clip(L, 0.0, lai)
        if m == 0:
            return np.repeat(nodes[:1], L.size, axis=0)
        j = np.minimum((L / h).astype(np.int64), m - 1)
        out = np.empty((L.size, 4))
        for i, (jj, ll) in enumerate(zip(j, L)):
            out[i] = _expm(M * (ll - jj * h)) @ nodes[jj]
        return out

    def profile(L):
        """Fluxes at cumulative LAI ``L`` (array): ``S``, ``F_down``, ``F_up``, ``absorbed_above``."""
        y = _state(L)
        return {"S": y[:, 0], "F_down": y[:, 1], "F_up": y[:, 2], "absorbed_above": absorb_rate * y[:, 3]}

    def absorption_profile(edges):
        """Canopy absorption (fraction of incident) between consecutive cumulative-LAI ``edges``."""
        return np.diff(absorb_rate * _state(edges)[:, 3])

    top, bottom = nodes[0], nodes[-1]
    ground_irr = bottom[0] + bottom[1]
    return {
        "albedo": float(top[2]),
        "canopy_absorption": float(absorb_rate * bottom[3]),
        "ground_absorption": float((1.0 - rho_g) * ground_irr),
        "ground_irradiance": float(ground_irr),
        "ground_irradiance_direct": float(math.exp(-k * lai)),
        "ground_irradiance_diffuse": float(bottom[1]),
        "lai": lai,
        "k": k,
        "profile": profile,
        "absorption_profile": absorption_profile,
    }


# =============================================================================================
# 3. Bare soil
# =============================================================================================

def bare_soil(rho_g):
    """A plot with no vegetation over a Lambertian ground of reflectance ``rho_g``.

    Same keys as :func:`two_stream_horizontal` (fractions of the incident horizontal
    irradiance): ``albedo = rho_g``, ``canopy_absorption = 0``, ``ground_absorption = 1 - rho_g``,
    ``ground_irradiance = 1``, ``ground_irradiance_direct = 1`` (all incident light, sun or sky,
    reaches the ground uncollided), ``ground_irradiance_diffuse = 0``. Equal to
    ``two_stream_horizontal(..., lai=0)``.
    """
    rho_g = float(rho_g)
    return {
        "albedo": rho_g,
        "canopy_absorption": 0.0,
        "ground_absorption": 1.0 - rho_g,
        "ground_irradiance": 1.0,
        "ground_irradiance_direct": 1.0,
        "ground_irradiance_diffuse": 0.0,
        "lai": 0.0,
    }
