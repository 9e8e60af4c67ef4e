"""One value of a parameter for every wavelength (and for every sample of a group): the profile fit.

Invariant: the tied value ``v`` minimises the profile ``X^2(v)``, the sum over the group's
samples and over :data:`TIE_WAVELENGTHS` wavelengths spread evenly over the fitted ones of each
wavelength's least squares with the parameter held at ``v`` and the others fitted (the paper's
eq. 31 summed); the search is a bounded Brent minimisation over the parameter's bounds (scipy's
``minimize_scalar``). Its standard error comes from the profile's curvature at the minimum,
``se^2 = 2 s^2 / X''(v)`` with ``s^2 = X^2(v) / (observations - fitted parameters)``, the
linearised error of a parameter shared by all those fits. The full spectrum is then fitted with
the parameter held at ``v``. Use it for what the views determine only weakly at one wavelength
but which physics keeps constant across them (a cuticle's refractive index ``n``).

Several parameters tied together (a rough surface's two roughnesses) are found jointly: the
vector ``v`` minimising ``X^2(v)`` by a bounded Powell search from the model's starting values,
over :data:`JOINT_WAVELENGTHS` wavelengths (each evaluation refits them all), with standard errors
from the inverse of the profile's Hessian, ``cov = 2 s^2 H^-1`` (central differences).
"""

from __future__ import annotations

import math

import numpy as np

TIE_WAVELENGTHS = 64
"""Wavelengths of the profile search (evenly spread over the fitted ones); all when fewer."""
JOINT_WAVELENGTHS = 24
"""Wavelengths of a joint search of several tied parameters (each of its many evaluations refits
them all)."""
XTOL = 1e-4
"""Brent's tolerance on the tied value, as a fraction of its bound range."""
JOINT_XTOL = 1e-3
"""Powell's tolerance on each tied value of a joint search, as a fraction of its bound range."""


def search_columns(n_wl: int, tied: int = 1) -> np.ndarray:
    """Indices of the wavelengths the profile search of ``tied`` parameters fits."""
    want = TIE_WAVELENGTHS if tied <= 1 else JOINT_WAVELENGTHS
    if n_wl <= want:
        return np.arange(n_wl)
    return np.unique(np.linspace(0, n_wl - 1, want).round().astype(int))


def profile_values(chi2, start, lower, upper, observations: int, fitted: int):
    """``(v, se)`` arrays: the point of the box ``[lower, upper]`` minimising ``chi2(v)`` (the
    group's summed least squares with the tied parameters held at ``v``), searched from
    ``start``, and the standard errors from the inverse Hessian (NaN for a value on a bound, or
    all NaN when the Hessian is not positive definite or no degree of freedom is left). One
    parameter: :func:`profile_value`."""
    from scipy.optimize import minimize

    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if lower.size == 1:
        v, se = profile_value(lambda x: chi2(np.array([x])), float(lower[0]), float(upper[0]), observations, fitted)
        return np.array([v]), np.array([se])
    span = upper - lower
    # Powell works in the box scaled to [0, 1]^k: one tolerance for every parameter
    x0 = np.clip((np.asarray(start, float) - lower) / span, 0.0, 1.0)
    res = minimize(lambda x: chi2(lower + x * span), x0, method="Powell", bounds=[(0.0, 1.0)] * lower.size,
                   options={"xtol": JOINT_XTOL, "ftol": 1e-10})
    x = np.clip(res.x, 0.0, 1.0)
    v = lower + x * span
    se = np.full(v.size, np.nan)
    on_bound = np.minimum(x, 1.0 - x) < 10.0 * JOINT_XTOL
    dof = observations - fitted
    inner = np.flatnonzero(~on_bound)
    if inner.size == 0 or dof <= 0:
        return v, se
    c0 = float(chi2(v))
    h = 1e-2 * span
    k = inner.size
    hess = np.empty((k, k))

    def at(*steps):
        w = v.copy()
        for j, s in steps:
            w[j] += s * h[j]
        return float(chi2(w))

    for a in range(k):
        i = inner[a]
        hess[a, a] = (at((i, 1)) - 2.0 * c0 + at((i, -1))) / (h[i] * h[i])
        for b in range(a):
            j = inner[b]
            hess[a, b] = hess[b, a] = (at((i, 1), (j, 1)) - at((i, 1), (j, -1)) - at((i, -1), (j, 1))
                                       + at((i, -1), (j, -1))) / (4.0 * h[i] * h[j])
    try:
        cov = 2.0 * (c0 / dof) * np.linalg.inv(hess)
    except np.linalg.LinAlgError:
        return v, se
    d = np.diag(cov)
    if np.all(np.isfinite(d)) and np.all(d > 0) and np.all(np.linalg.eigvalsh(hess) > 0):
        se[inner] = np.sqrt(d)
    return v, se


def profile_value(chi2, lower: float, upper: float, observations: int, fitted: int):
    """``(v, se)``: the value in ``[lower, upper]`` minimising ``chi2(v)`` (the group's summed
    least squares with the tied parameter held at ``v``) and its standard error from the
    curvature (NaN on a bound, when the profile is flat, or with no degree of freedom left)."""
    from scipy.optimize import minimize_scalar

    span = upper - lower
    res = minimize_scalar(chi2, bounds=(lower, upper), method="bounded",
                          options={"xatol": XTOL * span})
    v = float(res.x)
    if min(v - lower, upper - v) < 10.0 * XTOL * span:
        return v, math.nan              # on a bound: the data would put it beyond, no error to give
    h = 1e-2 * span
    a, b = max(lower, v - h), min(upper, v + h)
    if b - a < 1e-12:
        return v, math.nan
    c0, ca, cb = float(res.fun), chi2(a), chi2(b)
    # second derivative through three points (a, v, b), not necessarily evenly spaced
    d2 = 2.0 * ((cb - c0) / (b - v) - (c0 - ca) / (v - a)) / (b - a) if a < v < b else math.nan
    dof = observations - fitted
    if not (math.isfinite(d2) and d2 > 0 and dof > 0):
        return v, math.nan
    return v, math.sqrt(2.0 * (c0 / dof) / d2)
