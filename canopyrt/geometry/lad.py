"""Leaf angle distributions: densities, sampling and the G-function.

A leaf angle distribution (LAD) is the density ``g(theta)`` of the leaf-normal zenith angle
``theta`` over ``[0, pi/2]`` (radians), normalised so that ``integral g dtheta = 1`` (the
de Wit 1965 convention, in which the spherical distribution is ``g = sin theta``). Leaf azimuths
are uniform. ::

    from canopyrt.geometry.lad import make_lad
    lad = make_lad("planophile")
    lad.G(np.radians([0, 30, 60, 90]))     # 0.8488, 0.7381, 0.4729, 0.2702
    normals = lad.sample_normals(1000, np.random.default_rng(1))   # (1000, 3), z >= 0
    beta = make_lad("beta", mu=2.770, nu=1.172)                     # Goel & Strebel (1984)

Named distributions (de Wit 1965), with ``t = theta``:

==============  ==============================  ===================
name            ``g(theta)``                    mean tilt
==============  ==============================  ===================
planophile      ``2/pi (1 + cos 2t)``           ``pi/4 - 1/pi`` (26.76 deg)
erectophile     ``2/pi (1 - cos 2t)``           ``pi/4 + 1/pi`` (63.24 deg)
plagiophile     ``2/pi (1 - cos 4t)``           ``pi/4`` (45 deg)
extremophile    ``2/pi (1 + cos 4t)``           ``pi/4`` (45 deg)
uniform         ``2/pi``                        ``pi/4`` (45 deg)
spherical       ``sin t``                       1 rad (57.30 deg)
horizontal      delta at ``t = 0``              0
vertical        delta at ``t = pi/2``           ``pi/2``
==============  ==============================  ===================

``beta`` is the two-parameter beta distribution of Goel & Strebel (1984), in their convention
(also that of Wang et al. 2007, Chianucci et al. 2018 and Eradiate): with ``x = 2 theta / pi``,

    f(x) = (1 - x)**(mu - 1) * x**(nu - 1) / B(mu, nu),    g(theta) = (2 / pi) f(2 theta / pi),

so ``x`` follows Beta(nu, mu) (``nu`` goes with ``x``, ``mu`` with ``1 - x``) and the mean tilt
is ``(pi/2) nu / (mu + nu)``. Goel & Strebel's fits of the de Wit distributions, as
``(mu, nu)``: planophile (2.770, 1.172), erectophile (1.172, 2.770), plagiophile
(3.326, 3.326), extremophile (0.433, 0.433), uniform (1, 1), spherical (1.101, 1.930).

The G-function ``G(theta_v)`` is the mean projection of unit leaf area on the plane normal to a
direction of zenith ``theta_v``: ``G = integral g(theta_L) psi(theta_v, theta_L) dtheta_L`` with
Ross's (1981) azimuth-averaged kernel ``psi`` (:func:`projection_kernel`). Every LAD satisfies
``integral_0^{pi/2} G(theta) sin(theta) dtheta = 1/2``, and the spherical LAD has ``G = 1/2``
in every direction.

References: de Wit (1965) Photosynthesis of leaf canopies, Agric. Res. Rep. 663, Pudoc;
Goel & Strebel (1984) Agron. J. 76:800-802; Ross (1981) The Radiation Regime and Architecture
of Plant Stands, Junk.
"""

from __future__ import annotations

import difflib
import functools
import math

import numpy as np

__all__ = ["LAD_NAMES", "LeafAngleDistribution", "make_lad", "projection_kernel"]

LAD_NAMES = ("spherical", "planophile", "erectophile", "plagiophile", "extremophile", "uniform",
             "horizontal", "vertical", "beta")
"""Names accepted by :func:`make_lad`."""

_DELTAS = ("horizontal", "vertical")
_HALF_PI = 0.5 * np.pi
_TWO_OVER_PI = 2.0 / np.pi

# Gauss-Legendre nodes per integration segment of the G-function (4 segments); more for a
# narrow beta density (standard deviation of x = 2 theta / pi below 0.1).
_GL_NODES = 48
_GL_MAX_NODES = 1024


@functools.lru_cache(maxsize=16)
def _gauss_legendre(n):
    return np.polynomial.legendre.leggauss(n)

# For the beta LAD the integration variable s is mapped as theta = (pi/4) s**p near theta = 0
# (and symmetrically near pi/2), with p chosen so that the endpoint factor x**(nu - 1) becomes
# s**(p nu - 1) with p nu >= _MAP_ORDER: smooth enough for Gauss-Legendre to 1e-10.
_MAP_ORDER = 3.0


def projection_kernel(view_zenith, leaf_zenith):
    """Ross's kernel ``psi``: mean ``|cos|`` between a direction and leaves of one zenith.

    ``psi(theta_v, theta_L) = (1 / 2 pi) integral_0^{2 pi} |cos theta_v cos theta_L +
    sin theta_v sin theta_L cos phi| dphi``: the projection (dimensionless) of unit leaf area
    with normal zenith ``theta_L`` and uniform azimuth on the plane normal to a direction of
    zenith ``theta_v``. Closed form, with ``a = cos theta_v cos theta_L`` and
    ``b = sin theta_v sin theta_L``: ``psi = a`` when ``b <= a`` (``theta_v + theta_L <= pi/2``),
    else ``psi = a (2 phi_t / pi - 1) + (2 / pi) sqrt(b**2 - a**2)`` with
    ``phi_t = arccos(-a / b)``.

    Both angles in radians, broadcast against each other; any real angle is accepted
    (``|cos|`` and ``|sin|`` are used, so ``psi(pi - theta_v) = psi(theta_v)``).
    """
    tv = np.asarray(view_zenith, dtype=np.float64)
    tl = np.asarray(leaf_zenith, dtype=np.float64)
    a = np.abs(np.cos(tv)) * np.abs(np.cos(tl))
    b = np.abs(np.sin(tv)) * np.abs(np.sin(tl))
    a, b = np.broadcast_arrays(a, b)
    out = np.array(a, dtype=np.float64, copy=True)
    m = b > a
    if np.any(m):
        am, bm = a[m], b[m]
        phi_t = np.arccos(np.clip(-am / bm, -1.0, 1.0))
        out[m] = am * (2.0 * phi_t / np.pi - 1.0) + _TWO_OVER_PI * np.sqrt(bm * bm - am * am)
    return out[()]


def _betainc(a, b, x):
    """Regularised incomplete beta function ``I_x(a, b)`` for ``x`` in [0, 1] (array).

    Continued fraction (modified Lentz), using ``I_x(a, b) = 1 - I_{1-x}(b, a)`` where the
    fraction converges slowly; relative accuracy ~1e-14.
    """
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    lbeta = math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    out[x <= 0.0] = 0.0
    out[x >= 1.0] = 1.0
    inner = (x > 0.0) & (x < 1.0)
    swap = inner & (x > (a + 1.0) / (a + b + 2.0))
    direct = inner & ~swap
    for mask, aa, bb, flip in ((direct, a, b, False), (swap, b, a, True)):
        if not np.any(mask):
            continue
        xx = 1.0 - x[mask] if flip else x[mask]
        front = np.exp(aa * np.log(xx) + bb * np.log1p(-xx) - lbeta) / aa
        val = front * _betacf(aa, bb, xx)
        out[mask] = 1.0 - val if flip else val
    return out


def _betacf(a, b, x):
    """Continued fraction of the incomplete beta function (Numerical Recipes' form)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = np.ones_like(x)
    d = 1.0 - qab * x / qap
    d = np.where(np.abs(d) < tiny, tiny, d)
    d = 1.0 / d
    h = d.copy()
    for m in range(1, 1000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = np.where(np.abs(d) < tiny, tiny, d)
        c = 1.0 + aa / c
        c = np.where(np.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = np.where(np.abs(d) < tiny, tiny, d)
        c = 1.0 + aa / c
        c = np.where(np.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        delta = d * c
        h *= delta
        if np.all(np.abs(delta - 1.0) < 1e-15):
            break
    return h


def _check_positive(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"beta leaf-angle parameter {name} must be a number > 0, got "
                         f"{value!r}") from None
    if isinstance(value, bool) or not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"beta leaf-angle parameters must be finite and > 0, got "
                         f"{name}={value!r}; give mu > 0 and nu > 0")
    return v


class LeafAngleDistribution:
    """A leaf angle distribution: one of :data:`LAD_NAMES` (see the module docstring).

    Attributes: ``name`` (str) and ``params`` (``{}``, or ``{"mu": .., "nu": ..}`` for
    ``"beta"``). Angles are radians throughout; densities are per radian. Build with
    :func:`make_lad` (same arguments).
    """

    def __init__(self, name, mu=None, nu=None):
        if not isinstance(name, str):
            raise ValueError(f"leaf angle distribution must be given by name, got {name!r}; "
                             f"valid names are {', '.join(LAD_NAMES)}")
        key = name.strip().lower()
        if key not in LAD_NAMES:
            close = difflib.get_close_matches(key, LAD_NAMES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"unknown leaf angle distribution {name!r}{hint}; valid names are "
                             f"{', '.join(LAD_NAMES)}")
        if key == "beta":
            if mu is None or nu is None:
                raise ValueError(f"the beta leaf angle distribution needs both mu and nu, got "
                                 f"mu={mu!r}, nu={nu!r}; e.g. mu=2.770, nu=1.172 for a "
                                 "planophile-like canopy")
            self.params = {"mu": _check_positive("mu", mu), "nu": _check_positive("nu", nu)}
        else:
            if mu is not None or nu is not None:
                raise ValueError(f"mu and nu apply only to the 'beta' leaf angle distribution, "
                                 f"not to {key!r}; remove them or use 'beta'")
            self.params = {}
        self.name = key

    # ------------------------------------------------------------------ basics
    @property
    def is_delta(self) -> bool:
        """True for ``horizontal`` and ``vertical`` (all leaves at one zenith; no density)."""
        return self.name in _DELTAS

    def __repr__(self):
        if self.name == "beta":
            return (f"LeafAngleDistribution('beta', mu={self.params['mu']!r}, "
                    f"nu={self.params['nu']!r})")
        return f"LeafAngleDistribution({self.name!r})"

    def __eq__(self, other):
        if not isinstance(other, LeafAngleDistribution):
            return NotImplemented
        return self.name == other.name and self.params == other.params

    def __hash__(self):
        return hash((self.name, tuple(sorted(self.params.items()))))

    # ------------------------------------------------------------------ density
    def pdf(self, theta):
        """The density ``g(theta)`` in 1/rad at leaf-normal zenith ``theta`` (radians, array ok).

        Zero outside ``[0, pi/2]``. The beta density is infinite at an end where its exponent
        is negative (``nu < 1`` at 0, ``mu < 1`` at ``pi/2``). Raises ``ValueError`` for
        ``horizontal`` and ``vertical``, which have no density (all leaves at one angle).
        """
        if self.is_delta:
            raise ValueError(f"the {self.name!r} leaf angle distribution is a delta (all leaves "
                             f"at {'0' if self.name == 'horizontal' else 'pi/2'}) and has no "
                             "density; use cdf, sample or G instead")
        t = np.asarray(theta, dtype=np.float64)
        inside = (t >= 0.0) & (t <= _HALF_PI)
        tc = np.clip(t, 0.0, _HALF_PI)
        name = self.name
        if name == "planophile":
            g = _TWO_OVER_PI * (1.0 + np.cos(2.0 * tc))
        elif name == "erectophile":
            g = _TWO_OVER_PI * (1.0 - np.cos(2.0 * tc))
        elif name == "plagiophile":
            g = _TWO_OVER_PI * (1.0 - np.cos(4.0 * tc))
        elif name == "extremophile":
            g = _TWO_OVER_PI * (1.0 + np.cos(4.0 * tc))
        elif name == "uniform":
            g = np.full_like(tc, _TWO_OVER_PI)
        elif name == "spherical":
            g = np.sin(tc)
        else:
            g = self._beta_pdf(tc)
        g = np.where(inside, g, 0.0)
        g = np.where(np.isnan(t), np.nan, g)
        return g[()]

    def _beta_pdf(self, tc):
        mu, nu = self.params["mu"], self.params["nu"]
        x = tc / _HALF_PI
        lbeta = math.lgamma(mu) + math.lgamma(nu) - math.lgamma(mu + nu)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            f = np.power(x, nu - 1.0) * np.power(1.0 - x, mu - 1.0) * math.exp(-lbeta)
        return _TWO_OVER_PI * f

    def cdf(self, theta):
        """The cumulative distribution ``P(theta_L <= theta)`` (dimensionless), theta in radians.

        Closed forms for the de Wit distributions (e.g. planophile
        ``(2/pi)(theta + sin(2 theta)/2)``, spherical ``1 - cos theta``); the regularised
        incomplete beta function ``I_x(nu, mu)``, ``x = 2 theta / pi``, for ``beta``; steps for
        ``horizontal`` (1 for ``theta >= 0``) and ``vertical`` (1 for ``theta >= pi/2``).
        0 below 0 and 1 above ``pi/2``.
        """
        t = np.asarray(theta, dtype=np.float64)
        tc = np.clip(t, 0.0, _HALF_PI)
        name = self.name
        if name == "horizontal":
            c = np.where(t >= 0.0, 1.0, 0.0)
        elif name == "vertical":
            c = np.where(t >= _HALF_PI, 1.0, 0.0)
        elif name == "planophile":
            c = _TWO_OVER_PI * (tc + 0.5 * np.sin(2.0 * tc))
        elif name == "erectophile":
            c = _TWO_OVER_PI * (tc - 0.5 * np.sin(2.0 * tc))
        elif name == "plagiophile":
            c = _TWO_OVER_PI * (tc - 0.25 * np.sin(4.0 * tc))
        elif name == "extremophile":
            c = _TWO_OVER_PI * (tc + 0.25 * np.sin(4.0 * tc))
        elif name == "uniform":
            c = _TWO_OVER_PI * tc
        elif name == "spherical":
            c = 1.0 - np.cos(tc)
        else:
            c = _betainc(self.params["nu"], self.params["mu"], np.atleast_1d(tc / _HALF_PI))
            c = c.reshape(tc.shape)
        c = np.clip(np.where(t >= _HALF_PI, 1.0, c), 0.0, 1.0)
        c = np.where(np.isnan(t), np.nan, c)
        return c[()]

    def mean_tilt(self) -> float:
        """Mean leaf-normal zenith angle (radians); closed form for every distribution."""
        name = self.name
        if name == "horizontal":
            return 0.0
        if name == "vertical":
            return _HALF_PI
        if name == "planophile":
            return np.pi / 4.0 - 1.0 / np.pi
        if name == "erectophile":
            return np.pi / 4.0 + 1.0 / np.pi
        if name in ("plagiophile", "extremophile", "uniform"):
            return np.pi / 4.0
        if name == "spherical":
            return 1.0
        mu, nu = self.params["mu"], self.params["nu"]
        return _HALF_PI * nu / (mu + nu)

    # ------------------------------------------------------------------ sampling
    def sample(self, n, rng):
        """``n`` leaf-normal zenith angles (radians, float64 array) drawn from ``g``.

        ``rng``: a :class:`numpy.random.Generator`. Exact methods: the inverse CDF (closed form
        for uniform and spherical, solved to machine precision by safeguarded Newton iteration
        for the other de Wit distributions), ``rng.beta(nu, mu)`` scaled by ``pi/2`` for
        ``beta``; a constant array for ``horizontal`` / ``vertical``.
        """
        n = _check_count(n)
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), "
                            f"got {type(rng).__name__}")
        name = self.name
        if name == "horizontal":
            return np.zeros(n)
        if name == "vertical":
            return np.full(n, _HALF_PI)
        if name == "beta":
            return _HALF_PI * rng.beta(self.params["nu"], self.params["mu"], size=n)
        u = rng.random(n)
        if name == "uniform":
            return _HALF_PI * u
        if name == "spherical":
            return np.arccos(1.0 - u)
        return self._invert_cdf(u)

    def _invert_cdf(self, u):
        """Solve ``cdf(theta) = u`` on [0, pi/2] by Newton steps kept inside a bisection bracket."""
        lo = np.zeros_like(u)
        hi = np.full_like(u, _HALF_PI)
        x = _HALF_PI * u
        for _ in range(200):
            f = self.cdf(x) - u
            pos = f > 0.0
            hi = np.where(pos, x, hi)
            lo = np.where(pos, lo, x)
            d = self.pdf(x)
            with np.errstate(divide="ignore", invalid="ignore"):
                xn = x - f / d
            bad = ~(d > 0.0) | ~(xn > lo) | ~(xn < hi)
            xn = np.where(bad, 0.5 * (lo + hi), xn)
            done = np.all(np.abs(xn - x) <= 1e-15) or np.all(hi - lo <= 4e-16)
            x = xn
            if done:
                break
        return x

    def sample_normals(self, n, rng):
        """``n`` unit leaf normals, ``(n, 3)`` float64, ``z >= 0``, azimuth uniform on [0, 2 pi).

        Zeniths come from :meth:`sample` (drawn first), then azimuths ``2 pi u`` from ``rng``.
        Coordinates: ``x`` east, ``y`` north, ``z`` up.
        """
        theta = self.sample(n, rng)
        phi = 2.0 * np.pi * rng.random(theta.size)
        st = np.sin(theta)
        return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=1)

    # ------------------------------------------------------------------ G-function
    def G(self, view_zenith):
        """The G-function at view zenith(s) ``view_zenith`` (radians, array ok; dimensionless).

        ``G(theta_v) = integral_0^{pi/2} g(theta_L) psi(theta_v, theta_L) dtheta_L`` with
        :func:`projection_kernel` ``psi``, by Gauss-Legendre quadrature on four segments (the
        halves ``[0, pi/4]`` and ``[pi/4, pi/2]``, each split at the kink
        ``theta_L = pi/2 - theta_v``); for ``beta`` the halves are mapped so that the endpoint
        singularities of the density become smooth. Accurate to ~1e-8. ``horizontal`` gives
        ``|cos theta_v|``, ``vertical`` ``(2/pi) |sin theta_v|``. ``G(pi - t) = G(t)``.
        """
        tv = np.asarray(view_zenith, dtype=np.float64)
        if self.name == "horizontal":
            return projection_kernel(tv, 0.0)
        if self.name == "vertical":
            return projection_kernel(tv, _HALF_PI)
        shape = tv.shape
        v = tv.reshape(-1)
        # equivalent view zenith in [0, pi/2] and the kink of psi in theta_L
        ve = np.arccos(np.clip(np.abs(np.cos(v)), 0.0, 1.0))
        kink = _HALF_PI - ve
        nodes = _GL_NODES
        if self.name == "beta":
            mu, nu = self.params["mu"], self.params["nu"]
            p = max(1.0, math.ceil(_MAP_ORDER / nu))
            q = max(1.0, math.ceil(_MAP_ORDER / mu))
            sd = math.sqrt(mu * nu / ((mu + nu) ** 2 * (mu + nu + 1.0)))
            nodes = max(_GL_NODES, math.ceil(_GL_NODES * 0.1 / sd), math.ceil(3.0 * max(p, q)))
            nodes = min(_GL_MAX_NODES, nodes)
        else:
            p = q = 1.0
        gl_x, gl_w = _gauss_legendre(nodes)
        total = np.empty(v.shape)
        chunk = max(1, 2 ** 20 // nodes)  # bound the (views, nodes) work arrays
        for i in range(0, v.size, chunk):
            total[i:i + chunk] = self._G_quadrature(v[i:i + chunk], kink[i:i + chunk], p, q,
                                                    gl_x, gl_w)
        return total.reshape(shape)[()]

    def _G_quadrature(self, v, kink, p, q, gl_x, gl_w):
        """The quadrature of :meth:`G` for 1-D view zeniths ``v`` and kinks ``kink``."""
        quarter = 0.25 * np.pi
        total = np.zeros(v.shape)
        # left half: theta = quarter * s**p; right half: theta = pi/2 - quarter * s**q; s in [0, 1]
        for power, left in ((p, True), (q, False)):
            dist = kink if left else _HALF_PI - kink
            sk = np.clip(dist / quarter, 0.0, 1.0) ** (1.0 / power)
            for a, b in ((np.zeros_like(sk), sk), (sk, np.ones_like(sk))):
                half = 0.5 * (b - a)
                s = (a + half)[:, None] + half[:, None] * gl_x[None, :]
                w = half[:, None] * gl_w[None, :]
                sp = s ** power
                theta = quarter * sp if left else _HALF_PI - quarter * sp
                if self.name == "beta":
                    density = self._beta_mapped_density(s, power, left)
                else:
                    density = quarter * self.pdf(theta)
                integrand = density * projection_kernel(v[:, None], theta)
                # a zero-length segment (kink at its end) has w = 0 and may hold s = 0 nodes
                total += np.sum(np.where(w > 0.0, w * integrand, 0.0), axis=1)
        return total

    def _beta_mapped_density(self, s, power, left):
        """``g(theta) dtheta/ds`` of the beta LAD in the mapped variable of :meth:`G`.

        Left half, ``theta = (pi/4) s**p`` so ``x = s**p / 2``:
        ``g dtheta/ds = (p/2) 2**(1-nu) s**(p nu - 1) (1 - x)**(mu - 1) / B(mu, nu)``
        (the right half swaps ``mu`` and ``nu``); written out so that no ``inf * 0`` arises
        at the ends.
        """
        mu, nu = self.params["mu"], self.params["nu"]
        if not left:
            mu, nu = nu, mu
        lbeta = math.lgamma(mu) + math.lgamma(nu) - math.lgamma(mu + nu)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = (0.5 * power * 2.0 ** (1.0 - nu) * math.exp(-lbeta)
                   * np.power(s, power * nu - 1.0) * np.power(1.0 - 0.5 * s ** power, mu - 1.0))
        return out


def _check_count(n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"the number of samples must be an integer >= 0, got {n!r}")
    return int(n)


def make_lad(name, mu=None, nu=None) -> LeafAngleDistribution:
    """The leaf angle distribution ``name`` (one of :data:`LAD_NAMES`, case-insensitive).

    ``mu``, ``nu`` (dimensionless, > 0): the Goel & Strebel (1984) parameters, required for
    ``"beta"`` and refused for every other name. Raises ``ValueError`` naming the valid names
    (and the closest match) for an unknown name.
    """
    return LeafAngleDistribution(name, mu=mu, nu=nu)
