"""Analytic references for canopy single scattering (BRF) and first-order lidar returns.

Plain numpy only (no scipy, no ``canopyrt`` import), so that tests of the photon tracer compare
against formulas that share no code with it.

Conventions
-----------
* A direction is a pair ``(theta, phi)``: zenith and azimuth angles in radians of the unit
  vector ``(sin theta cos phi, sin theta sin phi, cos theta)``. The *sun* direction points
  **toward the sun** and the *view* direction **toward the viewer**; for a BRF both are in the
  upper hemisphere (``0 <= theta < pi/2``). Angles may be numpy arrays (they broadcast).
* ``mu = cos theta``. Fluxes are fractions of the incident *horizontal* irradiance ``E`` of the
  sun beam; ``BRF = pi L / E`` with ``L`` the radiance leaving the canopy toward the viewer.
* Leaf angle distribution (LAD): the density ``g(theta_L)`` of the leaf-normal inclination
  ``theta_L`` over ``[0, pi/2]``, normalised so that ``int_0^{pi/2} g dtheta_L = 1``, with leaf-
  normal azimuths uniform (de Wit 1965). An ``lad`` argument is one of

  - a callable ``g(theta_L)`` (vectorised over numpy arrays; radians);
  - a name: ``"spherical"`` (``sin``), ``"planophile"`` (``2/pi (1 + cos 2t)``), ``"erectophile"``
    (``2/pi (1 - cos 2t)``), ``"plagiophile"`` (``2/pi (1 - cos 4t)``), ``"extremophile"``
    (``2/pi (1 + cos 4t)``), ``"uniform"`` (``2/pi``), ``"horizontal"`` (all ``theta_L = 0``),
    ``"vertical"`` (all ``theta_L = pi/2``);
  - a number: all leaves at that inclination (radians), azimuths uniform.

Contents
--------
1. Leaf projections: the G-function :func:`G_function` and the second moment
   :func:`G2_function` of the projection of a leaf normal on a direction.
2. Ross's area scattering phase function :func:`area_scattering_phase` for bi-Lambertian leaves,
   with the closed form for spherical leaves :func:`area_scattering_phase_spherical`.
3. Single-scattering BRF of a turbid layer over a black soil, no hotspot:
   :func:`brf_single_turbid`.
4. Exact single-scattering BRF of Poisson horizontal disks over a black soil, with the hotspot:
   :func:`brf_single_horizontal_disks`, its excess over the turbid value
   :func:`hotspot_excess` and a closed-form bound on that excess :func:`hotspot_excess_bound`.
5. First-order nadir lidar with a co-located receiver: :func:`range_equation`,
   :func:`lidar_apparent_reflectance`, :func:`lidar_apparent_reflectance_nadir`,
   :func:`lidar_canopy_profile_nadir`.

References
----------
* Ross, J. (1981). *The Radiation Regime and Architecture of Plant Stands*. Junk, The Hague.
  (G-function, its azimuthal kernel, the area scattering phase function.)
* de Wit, C. T. (1965). *Photosynthesis of leaf canopies*. Agricultural Research Reports 663,
  PUDOC, Wageningen. (The planophile, erectophile, plagiophile, extremophile, uniform and
  spherical leaf angle distributions.)
* Shultis, J. K. & Myneni, R. B. (1988). Radiative transfer in vegetation canopies with
  anisotropic scattering. *J. Quant. Spectrosc. Radiat. Transfer* 39, 115-129. (Closed form of
  the area scattering phase function for spherically distributed bi-Lambertian leaves; see
  :func:`area_scattering_phase_spherical` for the normalisation used here.)
* Kuusk, A. (1985). The hot-spot effect of a uniform vegetative cover. *Soviet J. Remote
  Sensing* 3, 645-658; Nilson, T. & Kuusk, A. (1989). A reflectance model for the homogeneous
  plant canopy and its inversion. *Remote Sens. Environ.* 27, 157-167. (Joint gap probability
  of the sun and view paths, bidirectional gap; here derived exactly for horizontal disks.)
* Jelalian, A. V. (1992). *Laser Radar Systems*. Artech House. (Lidar range equation for a
  Lambertian target.) Ni-Meister, W., Jupp, D. L. B. & Dubayah, R. (2001). Modeling lidar
  waveforms in heterogeneous and discrete canopies. *IEEE TGRS* 39, 1943-1958. (First-order
  canopy and ground returns, ``R_ground = rho_g P_gap``.)
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "G_function",
    "G2_function",
    "area_scattering_phase",
    "area_scattering_phase_spherical",
    "brf_single_turbid",
    "brf_single_horizontal_disks",
    "hotspot_excess",
    "hotspot_excess_bound",
    "range_equation",
    "lidar_apparent_reflectance",
    "lidar_apparent_reflectance_nadir",
    "lidar_canopy_profile_nadir",
]

_HALF_PI = 0.5 * math.pi
_TWO_PI = 2.0 * math.pi

# Named leaf angle distributions (de Wit 1965), densities over theta_L in [0, pi/2].
_NAMED_DENSITIES = {
    "spherical": lambda t: np.sin(t),
    "planophile": lambda t: (2.0 / math.pi) * (1.0 + np.cos(2.0 * t)),
    "erectophile": lambda t: (2.0 / math.pi) * (1.0 - np.cos(2.0 * t)),
    "plagiophile": lambda t: (2.0 / math.pi) * (1.0 - np.cos(4.0 * t)),
    "extremophile": lambda t: (2.0 / math.pi) * (1.0 + np.cos(4.0 * t)),
    "uniform": lambda t: np.full_like(t, 2.0 / math.pi),
}
_NAMED_DELTAS = {"horizontal": 0.0, "vertical": _HALF_PI}

# Gauss-Legendre order per quadrature panel over the leaf inclination (see _panels).
_ORDER = 32


def _out(x):
    """A Python float for 0-d results, the array otherwise."""
    x = np.asarray(x, dtype=np.float64)
    return float(x) if x.ndim == 0 else x


# =============================================================================================
# Leaf angle distributions and quadrature
# =============================================================================================

def _parse_lad(lad):
    """``("delta", theta_L)`` or ``("density", g)`` for an ``lad`` argument (see module doc)."""
    if isinstance(lad, str):
        key = lad.lower()
        if key in _NAMED_DELTAS:
            return "delta", _NAMED_DELTAS[key]
        if key in _NAMED_DENSITIES:
            return "density", _NAMED_DENSITIES[key]
        names = ", ".join(sorted(list(_NAMED_DENSITIES) + list(_NAMED_DELTAS)))
        raise ValueError(f"unknown leaf angle distribution {lad!r}; use one of {names}, "
                         "a callable density g(theta_L) or a fixed inclination in radians")
    if callable(lad):
        g = lad

        def density(t):
            return np.asarray(g(t), dtype=np.float64) * np.ones_like(t)

        t, w = _panels(np.zeros(1), np.full(1, _HALF_PI), 4 * _ORDER)
        total = float(np.sum(w * density(t)))
        if not abs(total - 1.0) < 1e-4:
            raise ValueError(f"the leaf angle density integrates to {total:.6g} over [0, pi/2], "
                             "not 1; normalise it (int g(theta_L) dtheta_L = 1, radians)")
        return "density", density
    try:
        t0 = float(lad)
    except (TypeError, ValueError):
        raise ValueError(f"lad must be a name, a callable density or an inclination, got {lad!r}") from None
    if not 0.0 <= t0 <= _HALF_PI:
        raise ValueError(f"a fixed leaf inclination must be in [0, pi/2] radians, got {t0}")
    return "delta", t0


def _panels(a, b, order):
    """Gauss-Legendre nodes on ``[a, b]`` (arrays, broadcast) after the map
    ``theta = a + (b - a) (1 - cos(pi t)) / 2``, ``t`` in ``[0, 1]``.

    The map clusters nodes at both ends like ``t^2``, which turns the integrable end-point
    singularities of the integrands here (``delta^{3/2}`` kinks of the azimuthal kernels at a
    panel end, ``delta^{-1/2}``-type leaf densities) into smooth functions of ``t``, so the
    rule converges fast when every non-smooth point is a panel end. Returns nodes and weights of
    shape ``a.shape + (order,)``.
    """
    x, w = np.polynomial.legendre.leggauss(order)
    t = 0.5 * (x + 1.0)
    w = 0.5 * w
    a = np.asarray(a, dtype=np.float64)[..., None]
    b = np.asarray(b, dtype=np.float64)[..., None]
    nodes = a + (b - a) * 0.5 * (1.0 - np.cos(math.pi * t))
    weights = (b - a) * 0.5 * math.pi * np.sin(math.pi * t) * w
    return nodes, weights


def _inclination_quadrature(breaks):
    """Nodes and weights over ``theta_L`` in ``[0, pi/2]`` split at ``breaks`` (list of arrays)."""
    b = np.sort(np.clip(np.stack(np.broadcast_arrays(*breaks), axis=-1), 0.0, _HALF_PI), axis=-1)
    edges = np.concatenate([np.zeros(b.shape[:-1] + (1,)), b, np.full(b.shape[:-1] + (1,), _HALF_PI)],
                           axis=-1)
    nodes, weights = _panels(edges[..., :-1], edges[..., 1:], _ORDER)
    shape = nodes.shape[:-2] + (-1,)
    return nodes.reshape(shape), weights.reshape(shape)


def _density_weights(density, t, w):
    """``w g(t)``, zero on empty panels (whose nodes may sit on a singularity of ``g``)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        gw = w * density(t)
    return np.where(w > 0.0, gw, 0.0)


def _mean_abs_cos(a, b):
    """Mean over ``phi`` in ``[0, 2 pi)`` of ``|a + b cos phi|`` for ``b >= 0``.

    ``|a|`` if ``|a| >= b``; otherwise ``(|a| (pi - 2 psi) + 2 sqrt(b^2 - a^2)) / pi`` with
    ``psi = arccos(|a| / b)`` (Ross 1981: ``|a| (1 + (2/pi)(tan psi - psi))``, written without
    the ``tan`` that diverges for vertical leaves).
    """
    a = np.abs(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        psi = np.arccos(np.clip(a / b, 0.0, 1.0))
        inner = (a * (math.pi - 2.0 * psi) + 2.0 * np.sqrt(np.maximum(b * b - a * a, 0.0))) / math.pi
    return np.where(a >= b, a, inner)


def _check_mu(mu):
    mu = np.asarray(mu, dtype=np.float64)
    if not np.all(np.abs(mu) <= 1.0):
        raise ValueError("mu = cos(zenith) must be in [-1, 1]")
    return mu


# =============================================================================================
# 1. Projections
# =============================================================================================

def G_function(mu, lad):
    """Ross's G-function: mean projection of unit leaf area on the plane normal to a direction.

    ``G(Omega) = (1/2pi) int_{upper hemisphere} g_n(n) |n . Omega| dn = int_0^{pi/2} g(t)
    psi(mu, t) dt`` with ``psi(mu, t)`` the mean of ``|n . Omega|`` over the leaf-normal azimuth
    for leaf inclination ``t``:

    ``psi = |mu| cos t`` if ``theta + t <= pi/2`` (``theta = arccos |mu|``), else
    ``psi = |mu| cos t (1 + (2/pi)(tan p - p))``, ``p = arccos(cot theta cot t)`` (Ross 1981).
    The azimuthal mean is therefore exact; the inclination integral is done by Gauss-Legendre
    quadrature in two panels split at the kink ``t = pi/2 - theta`` (relative error below 1e-10 for
    smooth densities). ``G(-Omega) = G(Omega)``.

    Parameters
    ----------
    mu : float or array
        Cosine of the zenith angle of the direction, in ``[-1, 1]``.
    lad : str, callable or float
        Leaf angle distribution (see the module docstring).

    Returns
    -------
    float or array
        G (dimensionless). Spherical: 0.5; horizontal: ``|mu|``; vertical:
        ``(2/pi) sin theta``; for any LAD ``int_0^1 G dmu = 1/2``.
    """
    mu = np.abs(_check_mu(mu))
    sin = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
    kind, spec = _parse_lad(lad)
    if kind == "delta":
        return _out(_mean_abs_cos(mu * math.cos(spec), sin * math.sin(spec)))
    theta = np.arccos(mu)
    t, w = _inclination_quadrature([_HALF_PI - theta])
    psi = _mean_abs_cos(mu[..., None] * np.cos(t), sin[..., None] * np.sin(t))
    return _out(np.sum(_density_weights(spec, t, w) * psi, axis=-1))


def G2_function(mu, lad):
    """Second moment of the leaf-normal projection: ``G2(Omega) = E[(n . Omega)^2]``.

    For azimuthally uniform normals ``E_phi[(n . Omega)^2] = mu^2 cos^2 t + (1 - mu^2) sin^2 t / 2``,
    so ``G2 = mu^2 C + (1 - mu^2) (1 - C) / 2`` with ``C = E[cos^2 theta_L]`` (Gauss-Legendre
    quadrature over the inclination). Spherical: ``1/3`` in every direction; horizontal:
    ``mu^2``. It sets the lidar canopy return (:func:`lidar_apparent_reflectance`) and the
    exact-backscatter value ``Gamma(Omega -> -Omega) = rho G2 / pi``.

    Parameters
    ----------
    mu : float or array
        Cosine of the zenith angle, in ``[-1, 1]``.
    lad : str, callable or float
        Leaf angle distribution (module docstring).

    Returns
    -------
    float or array
        ``G2`` (dimensionless, in ``[0, 1]``).
    """
    mu = _check_mu(mu)
    kind, spec = _parse_lad(lad)
    if kind == "delta":
        c = math.cos(spec) ** 2
    else:
        t, w = _panels(np.zeros(()), np.full((), _HALF_PI), 4 * _ORDER)
        c = float(np.sum(w * spec(t) * np.cos(t) ** 2))
    return _out(mu * mu * c + (1.0 - mu * mu) * (1.0 - c) / 2.0)


# =============================================================================================
# 2. Area scattering phase function
# =============================================================================================

def _unpack(direction, upper_only, name):
    """Zenith and azimuth arrays from ``(theta, phi)``, with range checks."""
    try:
        theta, phi = direction
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (zenith, azimuth) in radians") from None
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    if upper_only:
        if not np.all((theta >= 0.0) & (theta < _HALF_PI)):
            raise ValueError(f"{name} zenith must be in [0, pi/2) radians (upper hemisphere)")
    elif not np.all((theta >= 0.0) & (theta <= math.pi)):
        raise ValueError(f"{name} zenith must be in [0, pi] radians")
    return theta, phi


def _azimuthal_phase_kernel(cs, ss, ps, cv, sv, pv, ct, st, rho, tau):
    """``(1/2pi) int_0^{2pi} |n.s| f |n.v| dphi_L`` for leaves of inclination ``t`` (cos ``ct``,
    sin ``st``), exact.

    With ``n . s = A_s + B_s cos(x - phi_s)`` (``A_s = cos t cos theta_s``, ``B_s = sin t sin
    theta_s``) and likewise for ``v``, ``h(x) = (n.s)(n.v)`` is a trigonometric polynomial of
    degree 2; ``f = rho/pi`` where ``h > 0`` (sun and viewer on the same side of the leaf:
    reflection) and ``tau/pi`` where ``h < 0`` (transmission), so the integrand is
    ``((rho - tau) h + (rho + tau) |h|) / (2 pi)``. ``|h|`` is integrated exactly with the
    antiderivative of ``h`` between its (at most four, closed-form) sign changes.
    """
    As, Bs, Av, Bv = np.broadcast_arrays(ct * cs, st * ss, ct * cv, st * sv)
    ps, pv = np.broadcast_arrays(ps, pv, As)[:2]
    mean_h = As * Av + 0.5 * Bs * Bv * np.cos(ps - pv)

    def H(x):  # antiderivative of h; x has one more (trailing) axis than the coefficients
        e = (Ellipsis, None)
        return (mean_h[e] * x + (As * Bv)[e] * np.sin(x - pv[e]) + (Av * Bs)[e] * np.sin(x - ps[e])
                + (0.25 * Bs * Bv)[e] * np.sin(2.0 * x - (ps + pv)[e]))

    def h(x):
        e = (Ellipsis, None)
        return (As[e] + Bs[e] * np.cos(x - ps[e])) * (Av[e] + Bv[e] * np.cos(x - pv[e]))

    roots = []
    for A, B, p in ((As, Bs, ps), (Av, Bv, pv)):
        ok = B > np.abs(A)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.arccos(np.clip(-A / B, -1.0, 1.0))
        for r in (p + d, p - d):
            roots.append(np.where(ok, np.mod(r, _TWO_PI), 0.0))
    zero = np.zeros_like(roots[0])
    pts = np.sort(np.stack([zero] + roots + [zero + _TWO_PI], axis=-1), axis=-1)
    lo, hi = pts[..., :-1], pts[..., 1:]
    sign = np.sign(h(0.5 * (lo + hi)))
    mean_abs = np.sum(sign * (H(hi) - H(lo)), axis=-1) / _TWO_PI
    return ((rho - tau) * mean_h + (rho + tau) * mean_abs) / _TWO_PI


def area_scattering_phase(sun, view, rho, tau, lad):
    """Ross's area scattering phase function ``Gamma`` of bi-Lambertian leaves.

    Definition. Light travels in ``Omega_i = -s`` (``s`` toward the sun) and is scattered into
    ``Omega_o = v`` (toward the viewer). For leaf normals ``n`` with density ``g_n`` on the upper
    hemisphere, ``(1/2pi) int g_n dn = 1`` (``g_n(n) = g(theta_L) / sin theta_L`` for an
    inclination density ``g``),

    ``Gamma(s, v) = (1/2pi) int_{upper hemisphere} g_n(n) |n . s| f(n; s, v) |n . v| dn``,

    ``f = rho/pi`` if ``(n . s)(n . v) > 0`` (sun and viewer on the same side of the leaf plane:
    reflection), ``f = tau/pi`` otherwise (transmission); both leaf sides have the same ``rho``
    and ``tau``, and the two orientations ``+-n`` of a leaf are covered by the absolute values.

    Meaning and normalisation. Per unit leaf area density ``u`` (m^2 m^-3) and unit incident
    flux density ``F`` (W m^-2 normal to the beam), a volume ``dV`` scatters
    ``u Gamma F dV`` W sr^-1 into ``v``: a leaf of area ``dA`` intercepts ``F |n.s| dA`` and
    sends radiance ``f F |n.s|``, seen with projected area ``|n.v| dA``. Hence

    ``int_{4 pi} Gamma(s, v) dOmega_v = (rho + tau) G(s)``

    (the intercepted ``G`` times the leaf albedo; ``v`` over the whole sphere, zenith up to
    ``pi``). The radiative transfer equation reads
    ``dI/dl = -u G I + u int Gamma I dOmega`` with this ``Gamma`` (no extra ``1/pi``).
    Reciprocity: ``Gamma(s, v) = Gamma(v, s)``.

    Computation: the leaf-normal azimuth integral is exact (:func:`_azimuthal_phase_kernel`);
    the inclination integral uses Gauss-Legendre panels split where the integrand is not smooth
    (``theta_L = pi/2 - theta_s'``, ``pi/2 - theta_v'`` with ``theta' = min(theta, pi - theta)``,
    and the inclination of ``s x v``, where the two sign-change lines of ``h`` cross);
    relative error ~1e-10 for smooth densities.

    Parameters
    ----------
    sun, view : (theta, phi)
        Zenith in ``[0, pi]`` and azimuth (radians) of the directions toward the sun and toward
        the viewer (a view zenith above ``pi/2`` is a downward scattering direction).
    rho, tau : float
        Leaf reflectance and transmittance (dimensionless).
    lad : str, callable or float
        Leaf angle distribution (module docstring).

    Returns
    -------
    float or array
        ``Gamma`` (sr^-1). Horizontal leaves, upward ``v``: ``rho mu_s mu_v / pi``.
    """
    ts, ps = _unpack(sun, False, "sun")
    tv, pv = _unpack(view, False, "view")
    ts, ps, tv, pv = np.broadcast_arrays(ts, ps, tv, pv)
    rho, tau = float(rho), float(tau)
    cs, ss, cv, sv = np.cos(ts), np.sin(ts), np.cos(tv), np.sin(tv)
    kind, spec = _parse_lad(lad)
    if kind == "delta":
        return _out(_azimuthal_phase_kernel(cs, ss, ps, cv, sv, pv, math.cos(spec), math.sin(spec), rho, tau))
    # inclination of the normal to both s and v (where the sign changes of n.s and n.v meet)
    s = np.stack([ss * np.cos(ps), ss * np.sin(ps), cs], axis=-1)
    v = np.stack([sv * np.cos(pv), sv * np.sin(pv), cv], axis=-1)
    cr = np.cross(s, v)
    norm = np.linalg.norm(cr, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cross = np.where(norm > 1e-14, np.arccos(np.clip(np.abs(cr[..., 2]) / norm, 0.0, 1.0)), 0.0)
    breaks = [_HALF_PI - np.minimum(ts, math.pi - ts), _HALF_PI - np.minimum(tv, math.pi - tv), t_cross]
    t, w = _inclination_quadrature(breaks)
    k = _azimuthal_phase_kernel(cs[..., None], ss[..., None], ps[..., None], cv[..., None], sv[..., None],
                                pv[..., None], np.cos(t), np.sin(t), rho, tau)
    return _out(np.sum(_density_weights(spec, t, w) * k, axis=-1))


def area_scattering_phase_spherical(sun, view, rho, tau):
    """Closed form of :func:`area_scattering_phase` for spherically distributed leaves.

    ``Gamma = (rho + tau) / (3 pi^2) (sin b - b cos b) + tau / (3 pi) cos b``

    with ``b`` the scattering angle between the travel directions, ``cos b = Omega_i . Omega_o =
    -s . v`` (``b = pi`` at exact backscatter, i.e. sun and viewer in the same direction;
    ``b = 0`` in the forward direction). Derivation (after Shultis & Myneni 1988): with normals
    uniform on the sphere ``Gamma`` depends only on ``b``; ``b = 0``: every leaf transmits,
    ``Gamma = (tau/pi)(1/2pi) int (n.s)^2 dn = tau / (3 pi)``; ``b = pi``: every leaf reflects,
    ``rho / (3 pi)``; and ``int Gamma dOmega = 2 pi int_0^pi Gamma(b) sin b db = (rho + tau) / 2
    = (rho + tau) G``. In the normalisation ``(1/pi) int Gamma' dOmega = (rho + tau) G`` used in
    part of the literature, ``Gamma' = pi Gamma = (rho + tau)/(3 pi) (sin b - b cos b) + (tau / 3)
    cos b``: the transmission term carries ``tau / 3``, not ``tau / pi``.

    Parameters
    ----------
    sun, view : (theta, phi)
        Directions toward the sun and the viewer (radians; zeniths in ``[0, pi]``).
    rho, tau : float
        Leaf reflectance and transmittance.

    Returns
    -------
    float or array
        ``Gamma`` (sr^-1).
    """
    ts, ps = _unpack(sun, False, "sun")
    tv, pv = _unpack(view, False, "view")
    cos_sv = np.cos(ts) * np.cos(tv) + np.sin(ts) * np.sin(tv) * np.cos(ps - pv)
    cb = np.clip(-cos_sv, -1.0, 1.0)
    b = np.arccos(cb)
    return _out((rho + tau) / (3.0 * math.pi**2) * (np.sin(b) - b * cb) + tau / (3.0 * math.pi) * cb)


# =============================================================================================
# 3. Turbid single scattering
# =============================================================================================

def brf_single_turbid(sun, view, rho, tau, lai, lad):
    """Single-scattering BRF of a turbid leaf layer over a black soil, without the hotspot.

    ``BRF1 = pi Gamma(s, v) / (mu_s mu_v) * (1 - exp(-LAI K)) / K``,
    ``K = G(s)/mu_s + G(v)/mu_v``.

    Derivation. The sun beam carries flux density ``E / mu_s`` normal to itself; at cumulative
    leaf area ``L = u z`` below the top (``u`` leaf area density, ``z`` depth) its uncollided part
    is ``(E / mu_s) exp(-G_s L / mu_s)``. A volume element scatters ``u Gamma`` times the local
    flux density per steradian (:func:`area_scattering_phase`); the view path from depth ``z`` up
    has length ``z / mu_v`` and transmission ``exp(-G_v L / mu_v)``. Summing along the view path
    (``dl = dz / mu_v``),
    ``L_v = int_0^H u Gamma (E/mu_s) exp(-L K) dz / mu_v = Gamma E / (mu_s mu_v) (1 - exp(-LAI K)) / K``,
    and ``BRF = pi L_v / E``. The two paths are taken independent (infinitely small leaves), so
    there is no hotspot: the exact value for finite leaves is higher near ``s = v``
    (:func:`brf_single_horizontal_disks`). Horizontal leaves give
    ``rho (1 - exp(-2 LAI)) / 2`` for every sun and view direction.

    Parameters
    ----------
    sun, view : (theta, phi)
        Directions toward the sun and the viewer, zeniths in ``[0, pi/2)`` (radians).
    rho, tau : float
        Leaf reflectance and transmittance.
    lai : float
        Leaf area index (m^2 m^-2).
    lad : str, callable or float
        Leaf angle distribution (module docstring).

    Returns
    -------
    float or array
        Single-scattering BRF (dimensionless).
    """
    ts, ps = _unpack(sun, True, "sun")
    tv, pv = _unpack(view, True, "view")
    mus, muv = np.cos(ts), np.cos(tv)
    gamma = np.asarray(area_scattering_phase((ts, ps), (tv, pv), rho, tau, lad))
    K = np.asarray(G_function(mus, lad)) / mus + np.asarray(G_function(muv, lad)) / muv
    lai = float(lai)
    return _out(math.pi * gamma / (mus * muv) * -np.expm1(-lai * K) / K)


# =============================================================================================
# 4. Horizontal disks: exact single scattering with the hotspot
# =============================================================================================

def _lens_integral(x):
    """``int_0^x l(y) dy``, ``0 <= x <= 1``, with ``l(y) = (2/pi)(acos y - y sqrt(1 - y^2))``: the
    intersection area of two disks of radius ``r`` whose centres are ``2 r y`` apart, over
    ``pi r^2``.

    Antiderivative ``F(y) = y acos y - sqrt(1 - y^2) + (1 - y^2)^{3/2} / 3``, ``F(0) = -2/3``,
    ``F(1) = 0``; a series ``pi x / 2 - x^2 + x^4 / 12 + x^6 / 120`` avoids the cancellation at
    small ``x``. Total ``int_0^1 l = 4 / (3 pi)``.
    """
    x = np.asarray(x, dtype=np.float64)
    q = np.sqrt(np.maximum(1.0 - x * x, 0.0))
    direct = x * np.arccos(np.clip(x, 0.0, 1.0)) - q + q**3 / 3.0 + 2.0 / 3.0
    series = math.pi * x / 2.0 - x**2 + x**4 / 12.0 + x**6 / 120.0
    return (2.0 / math.pi) * np.where(x < 1e-3, series, direct)


def _disk_geometry(sun, view, lai, height_range, radius):
    ts, ps = _unpack(sun, True, "sun")
    tv, pv = _unpack(view, True, "view")
    z0, z1 = map(float, height_range)
    if not z1 > z0:
        raise ValueError(f"height_range must be (z0, z1) with z1 > z0 (metres), got {height_range}")
    r = float(radius)
    if not r > 0.0:
        raise ValueError(f"disk radius must be > 0 metres, got {radius}")
    lai = float(lai)
    if lai < 0.0:
        raise ValueError(f"lai must be >= 0, got {lai}")
    a, b = np.tan(ts), np.tan(tv)
    c = np.sqrt(np.maximum(a * a + b * b - 2.0 * a * b * np.cos(ps - pv), 0.0))
    return c, lai, z1 - z0, r


def _disk_brf_core(c, lai, H, r, n_leaves):
    """``int_0^H u S(Y(z)) dz`` (per unit leaf reflectance) for one separation rate ``c``."""
    u = lai / H
    if lai == 0.0:
        return 0.0
    if n_leaves is None:
        def surv(Y):
            return np.exp(-u * Y)

        def tail(Y_lo, Y_hi):  # int u S(Y) dz along dY/dz = 2
            return 0.5 * (np.exp(-u * Y_lo) - np.exp(-u * Y_hi))
    else:
        n = float(n_leaves)

        def surv(Y):
            return np.maximum(1.0 - u * Y / n, 0.0) ** (n - 1.0)

        def tail(Y_lo, Y_hi):
            return 0.5 * (np.maximum(1.0 - u * Y_lo / n, 0.0) ** n - np.maximum(1.0 - u * Y_hi / n, 0.0) ** n)

    if c <= 0.0:  # hotspot: the two paths coincide, Y(z) = z
        return float(-np.expm1(-lai)) if n_leaves is None else float(1.0 - (1.0 - lai / n) ** n)
    z_star = 2.0 * r / c  # beyond this height difference the two cross-sections no longer overlap
    zb = min(z_star, H)
    z, w = _panels(np.zeros(()), np.full((), zb), 48)
    D = (2.0 * r / c) * _lens_integral(c * z / (2.0 * r))
    total = float(np.sum(w * u * surv(2.0 * z - D)))
    if z_star < H:
        D_star = (2.0 * r / c) * (4.0 / (3.0 * math.pi))
        total += float(tail(2.0 * z_star - D_star, 2.0 * H - D_star))
    return total


def brf_single_horizontal_disks(sun, view, rho, lai, height_range, radius, n_leaves=None):
    """Exact single-scattering BRF of random horizontal Lambertian disks over a black soil.

    Scene: horizontal disks of radius ``r`` whose centres form a Poisson process (or, with
    ``n_leaves``, ``N`` independent uniform points, see below) in the layer
    ``z0 <= z <= z1``, leaf area density ``u = LAI / (z1 - z0)``; leaves reflect ``rho``
    (Lambertian; their transmittance cannot reach a viewer above); the soil is black.

    Result: ``BRF1 = rho int_0^H u S(Y(z)) dz``, ``H = z1 - z0``, with ``S(Y) = exp(-u Y)``
    (Poisson) and ``Y(z) = int_0^z (2 - l(c h) ) dh``, ``l(s) = lens(s) / (pi r^2)``,
    ``lens(s) = 2 r^2 acos(s/2r) - (s/2) sqrt(4 r^2 - s^2)`` for ``s < 2r`` (else 0), and
    ``c = |tan theta_s e_s - tan theta_v e_v|`` (``e_s, e_v`` horizontal unit vectors of the
    azimuths). Closed form ``Y(z) = 2z - (2r/c) int_0^{min(cz/2r, 1)} l`` (see
    :func:`_lens_integral`); the depth integral is done by Gauss-Legendre up to
    ``z* = 2r/c`` and in closed form beyond, where ``Y`` grows like ``2z``.

    Derivation.

    * Interception: a horizontal disk at height ``z'`` meets a straight ray of *any* direction
      iff its centre lies within ``r`` (horizontally) of the ray's crossing point at that
      height, a set of volume ``pi r^2 dz'`` per height step: the ray is hit with probability
      ``lambda pi r^2 dz = u dz`` per vertical step ``dz`` (``lambda`` centres per m^3).
    * A ray from the viewer (direction ``v``, any horizontal start, i.e. averaging over the
      scene) first meets a disk at depth ``z`` below the top with probability density
      ``u exp(-u z)``; it sees its upper side. That point is sunlit iff the sun ray from it is
      free too. At height ``h`` above the point the view and sun rays are ``c h`` apart
      horizontally, so no centre may lie in the union of two disks of radius ``r`` at distance
      ``c h``, area ``pi r^2 (2 - l(c h))``; the disk that is seen is at ``h = 0`` and does not
      count (Slivnyak: given a point of a Poisson process the others are still Poisson).
      The view ray therefore meets a *sunlit* disk at depth ``z`` with density
      ``u exp(-u Y(z))``.
    * A sunlit horizontal leaf receives the horizontal irradiance ``E`` itself (no projection
      factor) and sends radiance ``rho E / pi`` into every upward direction. The radiance of the
      scene toward ``v``, averaged over the view rays, is ``(rho E / pi) P(sunlit leaf seen)``,
      so ``BRF = pi L / E = rho P``: the ``mu_v`` of the projected area and of the path length
      cancel in this view-ray form. (Equivalently, sun rays sampled uniformly hit a leaf at
      depth ``z`` and escape toward ``v`` with the same probability.)

    Checks: at the exact hotspot (``c = 0``) ``Y = z`` and ``BRF1 = rho (1 - exp(-LAI))`` (one-way
    attenuation); for ``r -> 0`` ``Y -> 2z`` and ``BRF1 -> rho (1 - exp(-2 LAI)) / 2``, the turbid
    value of :func:`brf_single_turbid` for horizontal leaves; the excess is
    ``~ 8 u r / (3 pi c)`` for small ``r`` (:func:`hotspot_excess_bound`).

    Fixed number of leaves. With ``n_leaves = N`` disks placed independently and uniformly in a
    periodic box of area ``A`` (``LAI = N pi r^2 / A``) instead of a Poisson process, a region
    of volume ``pi r^2 Y`` is free with probability ``(1 - u Y / N)^(N - 1)`` given one disk at
    the hit, so ``S(Y) = (1 - u Y / N)^(N - 1)`` (hotspot: ``1 - (1 - LAI/N)^N``, the binomial
    gap). A periodic scene reproduces these formulas exactly if the disks do not overlap their
    own periodic images in the union areas: ``4 r <= L`` and ``c H <= L - 2 r`` for the plot
    side ``L`` (both plot sides), and each disk is wrapped periodically (counted once).

    Parameters
    ----------
    sun, view : (theta, phi)
        Directions toward the sun and the viewer, zeniths in ``[0, pi/2)`` (radians).
    rho : float
        Leaf reflectance (upper side).
    lai : float
        Leaf area index (m^2 m^-2).
    height_range : (float, float)
        ``(z0, z1)``, bottom and top of the layer of disk centres (m).
    radius : float
        Disk radius ``r`` (m).
    n_leaves : int, optional
        Fixed number of disks (binomial model); default: Poisson.

    Returns
    -------
    float or array
        Single-scattering BRF (dimensionless), leaves only.
    """
    c, lai, H, r = _disk_geometry(sun, view, lai, height_range, radius)
    if n_leaves is not None:
        if not int(n_leaves) == n_leaves or n_leaves < 1:
            raise ValueError(f"n_leaves must be a positive integer, got {n_leaves}")
        if 2.0 * lai > n_leaves:
            raise ValueError(f"n_leaves = {n_leaves} is too small for LAI {lai}: the binomial model "
                             "needs N >= 2 LAI (disks of area pi r^2 <= plot area / 16 in a valid scene)")
    vals = np.array([_disk_brf_core(float(ci), lai, H, r, n_leaves) for ci in np.ravel(c)])
    return _out(float(rho) * vals.reshape(np.shape(c)))


def hotspot_excess(sun, view, lai, height_range, radius, n_leaves=None):
    """Relative excess of the exact horizontal-disk single-scattering BRF over the turbid one.

    ``brf_single_horizontal_disks(...) / (rho (1 - exp(-2 LAI)) / 2) - 1`` (independent of
    ``rho``); the denominator is :func:`brf_single_turbid` for horizontal leaves. Zero far from
    the hotspot for small disks, ``2 / (1 + exp(-LAI)) - 1 = tanh(LAI / 2)`` at the hotspot.
    Arguments as in :func:`brf_single_horizontal_disks`; returns a dimensionless float or array.
    """
    brf = np.asarray(brf_single_horizontal_disks(sun, view, 1.0, lai, height_range, radius, n_leaves))
    return _out(brf / (-0.5 * np.expm1(-2.0 * float(lai))) - 1.0)


def hotspot_excess_bound(sun, view, lai, height_range, radius):
    """Closed-form upper bound on :func:`hotspot_excess` (Poisson disks).

    ``min(exp(8 u r / (3 pi c)) - 1, tanh(LAI / 2))`` with ``u = LAI / H`` and
    ``c = |tan theta_s e_s - tan theta_v e_v|``. Proof: the overlap term
    ``D(z) = int_0^z l(c h) dh`` in ``Y = 2z - D`` is at most ``D* = (2r/c) int_0^1 l =
    8 r / (3 pi c)`` and at most ``z``; the first bound gives ``BRF <= exp(u D*) BRF_turbid``, the
    second ``BRF <= rho (1 - exp(-LAI))``. The first is asymptotically exact as ``r / c -> 0``
    (excess ``~ u D*``): a tracer test on small horizontal leaves away from the hotspot may use
    it as the allowance for the hotspot effect.

    Arguments as in :func:`hotspot_excess` (no ``rho``); returns a dimensionless float or array.
    """
    c, lai, H, r = _disk_geometry(sun, view, lai, height_range, radius)
    u = lai / H
    with np.errstate(divide="ignore", over="ignore"):
        first = np.expm1(np.where(c > 0, u * 8.0 * r / (3.0 * math.pi * np.where(c > 0, c, 1.0)), np.inf))
    return _out(np.minimum(first, math.tanh(lai / 2.0)))


# =============================================================================================
# 5. Lidar, first order
# =============================================================================================

def range_equation(rho, area, cos_incidence, R):
    """Received over emitted pulse energy for a Lambertian target filling the beam.

    ``P_r / P_e = rho A_r cos(i) / (pi R^2)``.

    Derivation: all the emitted energy ``Q`` falls on the target (the beam is smaller than the
    target); the target reflects ``rho Q`` with Lambertian radiant intensity
    ``(rho Q / pi) cos(angle to its normal)``. Toward the co-located receiver that angle is the
    incidence angle ``i``; the receiver aperture ``A_r`` at range ``R`` subtends ``A_r / R^2``
    (``R`` much larger than the aperture and the footprint). ``R`` and ``A_r`` in consistent
    units (m, m^2). The apparent reflectance ``(P_r / P_e) pi R^2 / A_r`` of such a target is
    ``rho cos(i)``.

    Parameters
    ----------
    rho : float or array
        Target (Lambertian) reflectance.
    area : float or array
        Receiver aperture area (m^2).
    cos_incidence : float or array
        Cosine of the angle between the beam and the target normal.
    R : float or array
        Range (m).

    Returns
    -------
    float or array
        Fraction of the emitted energy received (dimensionless).
    """
    rho, area, ci, R = (np.asarray(x, dtype=np.float64) for x in (rho, area, cos_incidence, R))
    if np.any(ci < 0) or np.any(ci > 1) or np.any(R <= 0) or np.any(area < 0):
        raise ValueError("need 0 <= cos_incidence <= 1, R > 0 and area >= 0")
    return _out(rho * area * ci / (math.pi * R * R))


def lidar_apparent_reflectance(rho, rho_g, lai, lad, zenith=0.0):
    """First-order canopy and ground returns of a lidar with a co-located receiver.

    Apparent reflectance ``R = (received energy) pi R^2 / (A_r * emitted energy)`` (a horizontal
    Lambertian target of reflectance ``rho`` seen at nadir has ``R = rho``; see
    :func:`range_equation`), for a delta pulse, single scattering, a turbid layer of leaf area
    index ``LAI`` over a horizontal Lambertian ground, the beam at zenith ``theta``:

    * ``R_canopy = rho G2(theta) / G(theta) (1 - P_gap)``,
    * ``R_ground = rho_g cos(theta) P_gap``, ``P_gap = exp(-G LAI / cos theta)``.

    Derivation. The returned light goes back exactly along the incoming path (co-located
    receiver, range much larger than the footprint), and that path was free: the return has the
    one-way attenuation (exact for leaves of any size, the hotspot). Over path length ``dl`` at
    leaf area density ``u`` the uncollided beam energy ``Q exp(-u G l)`` meets leaf area whose
    backscatter intensity is ``u Gamma(Omega -> -Omega) Q exp(-u G l) dl`` W sr^-1 per W;
    with the aperture's solid angle ``A_r / R^2``,
    ``R_canopy = pi Gamma_back int_0^{H/mu} u exp(-u G l) dl = pi Gamma_back (1 - P_gap) / G``.
    At exact backscatter every leaf reflects (``(n.s)(n.v) = (n.s)^2 > 0``), so
    ``Gamma_back = (rho / pi) G2`` and leaf transmittance plays no part. Spherical leaves:
    ``G2 / G = 2/3``, ``R_canopy = (2 rho / 3)(1 - exp(-LAI / (2 cos theta)))``; horizontal
    leaves at nadir: ``rho (1 - exp(-LAI))``. Equivalently: a hit leaf of normal ``n`` fills the
    thin beam and returns ``rho |n . Omega|`` (range equation), and hit leaves have normals
    weighted by ``|n . Omega|``, so the mean return per hit is ``rho G2 / G``. The ground
    footprint is tilted by ``theta`` from the beam: ``rho_g cos(theta)`` per unit gap.

    Parameters
    ----------
    rho : float
        Leaf reflectance.
    rho_g : float
        Ground (Lambertian) reflectance.
    lai : float
        Leaf area index (m^2 m^-2).
    lad : str, callable or float
        Leaf angle distribution (module docstring).
    zenith : float
        Beam zenith angle (radians, in ``[0, pi/2)``); 0 is nadir.

    Returns
    -------
    (float, float)
        ``(R_canopy, R_ground)``, apparent reflectances (dimensionless).
    """
    zenith = float(zenith)
    if not 0.0 <= zenith < _HALF_PI:
        raise ValueError(f"beam zenith must be in [0, pi/2) radians, got {zenith}")
    mu = math.cos(zenith)
    G = float(G_function(mu, lad))
    G2 = float(G2_function(mu, lad))
    p_gap = math.exp(-G * float(lai) / mu)
    return float(rho) * G2 / G * (1.0 - p_gap), float(rho_g) * mu * p_gap


def lidar_apparent_reflectance_nadir(rho, rho_g, lai, lad):
    """Nadir first-order lidar returns ``(R_canopy, R_ground)``.

    ``R_canopy = rho E[cos^2 theta_L] / E[cos theta_L] (1 - P_gap)``, ``R_ground = rho_g P_gap``,
    ``P_gap = exp(-G(0) LAI)`` with ``G(0) = E[cos theta_L]``. See
    :func:`lidar_apparent_reflectance` (``zenith = 0``) for the definitions and derivation.
    """
    return lidar_apparent_reflectance(rho, rho_g, lai, lad, 0.0)


def lidar_canopy_profile_nadir(rho, lai, lad, height_range, edges):
    """Nadir first-order canopy return per height bin (the waveform of a delta pulse).

    With a uniform leaf area density ``u = LAI / (z1 - z0)`` in ``z0 <= z <= z1``, the canopy
    return from heights between ``a < b`` is
    ``rho G2 / G (exp(-G u (z1 - b)) - exp(-G u (z1 - a)))`` (``a, b`` clipped to the layer);
    the bins add up to ``R_canopy`` of :func:`lidar_apparent_reflectance_nadir`. A return from
    height ``z`` arrives ``2 (z_sensor - z) / c`` after the pulse leaves a sensor at height
    ``z_sensor`` (``c`` the speed of light), so height bins are time bins.

    Parameters
    ----------
    rho : float
        Leaf reflectance.
    lai : float
        Leaf area index (m^2 m^-2).
    lad : str, callable or float
        Leaf angle distribution.
    height_range : (float, float)
        ``(z0, z1)`` bottom and top of the leaf layer (m).
    edges : array
        Increasing bin edges in height (m).

    Returns
    -------
    array
        Apparent reflectance of each of the ``len(edges) - 1`` bins (dimensionless).
    """
    z0, z1 = map(float, height_range)
    if not z1 > z0:
        raise ValueError(f"height_range must be (z0, z1) with z1 > z0 (metres), got {height_range}")
    e = np.asarray(edges, dtype=np.float64)
    if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0):
        raise ValueError("edges must be a 1-D increasing array of at least two heights (m)")
    G = float(G_function(1.0, lad))
    G2 = float(G2_function(1.0, lad))
    u = float(lai) / (z1 - z0)
    depth = z1 - np.clip(e, z0, z1)
    cum = -np.expm1(-G * u * depth)  # fraction of the beam intercepted above each edge
    return float(rho) * G2 / G * (cum[:-1] - cum[1:])
