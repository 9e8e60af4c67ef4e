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
"""

from __future__ import annotations

import math

import numpy as np

TIE_WAVELENGTHS = 64
"""Wavelengths of the profile search (evenly spread over the fitted ones); all when fewer."""
XTOL = 1e-4
"""Brent's tolerance on the tied value, as a fraction of its bound range."""


def search_columns(n_wl: int) -> np.ndarray:
    """Indices of the wavelengths the profile search fits."""
    if n_wl <= TIE_WAVELENGTHS:
        return np.arange(n_wl)
    return np.unique(np.linspace(0, n_wl - 1, TIE_WAVELENGTHS).round().astype(int))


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
