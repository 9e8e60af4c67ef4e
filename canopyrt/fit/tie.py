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

Several parameters tied together (a rough surface's two roughnesses, a rough base and a glint's
masking) are found jointly, over :data:`JOINT_WAVELENGTHS` wavelengths, by a Gauss-Newton search on
the profile (Levenberg-Marquardt damped, kept in the bounds): each of its evaluations refits the
wavelengths with the tied values held (a few milliseconds each) and returns, besides ``X^2(v)``, its
gradient and Gauss-Newton Hessian, the variable-projection formulas of :func:`reduced_terms`. A
step therefore costs one refit, not the dozens of a search without derivatives. It stops once the
local quadratic puts the minimum within :data:`STEP_IN_SE` of a standard error of where it is. The
standard errors are those of linearised least squares, ``cov = s^2 A^-1`` with ``A`` the half
Hessian (``X^2 ~ const + dv^T A dv``) at the minimum.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from .engine import PIN_RTOL

TIE_WAVELENGTHS = 64
"""Wavelengths of the profile search (evenly spread over the fitted ones); all when fewer."""
JOINT_WAVELENGTHS = 24
"""Wavelengths of a joint search of several tied parameters (each of its evaluations refits them
all)."""
XTOL = 1e-4
"""Brent's tolerance on the tied value, as a fraction of its bound range."""
JOINT_XTOL = 1e-4
"""The joint search stops once its step would move each tied value by less than this fraction of
its bound range."""
STEP_IN_SE = 0.1
"""... or once the undamped Gauss-Newton step, the local quadratic's minimum, lies within this
fraction of a standard error of each value (of those free to move), far inside what the data
determine. The refits switch between nearby optima as the tied values move, so the profile has
small kinks, along which a search would otherwise creep in tiny steps."""
ON_BOUND = PIN_RTOL
"""A jointly tied value this close to a bound (a fraction of its bound range) is on it, as a
per-wavelength parameter is (:data:`canopyrt.fit.engine.PIN_RTOL`): no standard error, the data
would put it beyond."""
START_GRID = (0.02, 0.2, 0.45, 0.75)
"""The joint search starts from the lowest ``X^2`` of the given start and the grid of these
fractions of each tied value's range (4^k points); a coarse grid keeps it out of the shallower of
two valleys. No start lies on a bound (the given one is moved :data:`START_GRID`'s first fraction
inside): a bound can be a stationary point of the profile from which no gradient leads away
(Oren-Nayar's model is even in ``sigma``, so ``sigma = 0`` is one), while from a point near it
the Gauss-Newton step leads off the bound or onto it, as the profile asks."""
INTERIOR = 0.9
"""A value a step would take beyond a bound goes this share of the way to it instead."""
JOINT_MAX_STEPS = 40
"""Steps (accepted or not) after which the joint search stops where it is."""
DAMPING = 1e-3
"""Levenberg-Marquardt's starting damping, a fraction of the Gauss-Newton Hessian's diagonal;
multiplied by 10 after a step that raises ``X^2``, divided by 10 after one that lowers it."""
MAX_DAMPING = 1e8
"""Damping beyond which no step lowers ``X^2`` any more: the search has converged as far as the
refits' own tolerance lets it."""


def search_columns(n_wl: int, tied: int = 1) -> np.ndarray:
    """Indices of the wavelengths the profile search of ``tied`` parameters fits."""
    want = TIE_WAVELENGTHS if tied <= 1 else JOINT_WAVELENGTHS
    if n_wl <= want:
        return np.arange(n_wl)
    return np.unique(np.linspace(0, n_wl - 1, want).round().astype(int))


def reduced_terms(r, j_fit, j_tied):
    """``(g, a)``: one wavelength's share of the profile's gradient and half Gauss-Newton Hessian in
    the tied parameters, from its residuals ``r`` (m,) and Jacobian columns at the refit's optimum,
    ``j_fit`` (m, p) of the refitted parameters (those not held on a bound) and ``j_tied`` (m, k).

    Variable projection (Golub and Pereyra 1973): with the refitted parameters at their optimum
    (``j_fit^T r = 0``), the profile's gradient is the partial one, ``2 j_tied^T r``; the
    Gauss-Newton Hessian is ``2 B^T B`` with ``B = (I - P) j_tied``, ``P`` the projection on the
    span of ``j_fit``: what the refit cannot absorb of a change of the tied values. ``g = 2 B^T r``
    (equal at the optimum, and still the linearised profile's gradient where the refit stopped
    short of it)."""
    r = np.asarray(r, float)
    j_tied = np.asarray(j_tied, float)
    if j_fit.shape[1]:
        coef = np.linalg.lstsq(j_fit, j_tied, rcond=None)[0]
        b = j_tied - j_fit @ coef
    else:
        b = j_tied
    return 2.0 * (b.T @ r), b.T @ b


def profile_values(evaluate, start, lower, upper, observations: int, fitted: int):
    """``(v, se)`` arrays: the point of the box ``[lower, upper]`` minimising the profile
    ``X^2(v)`` (the group's summed least squares with the tied parameters held at ``v``), searched
    from ``start``, and the standard errors ``sqrt(s^2 (A^-1)_jj)`` (NaN for a value on a bound, or
    all NaN when ``A`` is singular or no degree of freedom is left).

    ``evaluate(v)`` returns ``(X^2, g, A)``: the profile, its gradient and half its Gauss-Newton
    Hessian (summed :func:`reduced_terms`). Each step solves ``(A + lambda diag A) dv = -g / 2``
    over the values not held on a bound the gradient pushes them beyond (kept in the box by
    :func:`_inside`), from the best of ``start`` and the :data:`START_GRID`."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    span = upper - lower
    edge = START_GRID[0] * span
    v = np.clip(np.asarray(start, float), lower + edge, upper - edge)
    f, g, a = evaluate(v)
    for frac in itertools.product(START_GRID, repeat=v.size):
        w = lower + np.asarray(frac) * span
        fw, gw, aw = evaluate(w)
        if fw < f:
            v, f, g, a = w, fw, gw, aw
    dof = observations - fitted
    lam = DAMPING
    for _ in range(JOINT_MAX_STEPS):
        held = ((v <= lower) & (g > 0.0)) | ((v >= upper) & (g < 0.0))
        move = ~held
        if not move.any() or not math.isfinite(f):
            break
        am = a[np.ix_(move, move)]
        try:                             # the undamped step: where the local quadratic puts the minimum
            if np.all(np.abs(np.linalg.solve(am, -0.5 * g[move])) <= STEP_IN_SE * _errors(am, f, dof)):
                break
        except np.linalg.LinAlgError:
            pass
        d = np.diag(am)                  # a zero there has a zero gradient too (A = B^T B, g = 2 B^T r)
        m = am + lam * np.diag(np.where(d > 0.0, d, 1.0))
        step = np.zeros_like(v)
        try:
            step[move] = np.linalg.solve(m, -0.5 * g[move])
        except np.linalg.LinAlgError:
            lam *= 10.0
            if lam > MAX_DAMPING:
                break
            continue
        w = _inside(v, step, lower, upper)
        if np.all(np.abs(w - v) <= JOINT_XTOL * span):
            break
        fw, gw, aw = evaluate(w)
        if fw < f:
            v, f, g, a = w, fw, gw, aw
            lam = max(lam / 10.0, 1e-12)
        else:
            lam *= 10.0
            if lam > MAX_DAMPING:
                break
    se = np.full(v.size, np.nan)
    x = (v - lower) / span
    inner = np.flatnonzero(np.minimum(x, 1.0 - x) >= ON_BOUND)
    if inner.size:
        se[inner] = _errors(a[np.ix_(inner, inner)], f, dof)
    return v, se


def _inside(v, step, lower, upper):
    """``v + step`` kept in the box, value by value: one within :data:`ON_BOUND` of a bound that
    the step pushes beyond goes onto it; one that would leave the box from farther goes
    :data:`INTERIOR` of the way to its bound. A clipped step would land a value on its bound from
    afar, and a bound can be a stationary point of the profile (Oren-Nayar's ``sigma = 0``) on
    which the search then stays; approached this way, a bound is reached only where the gradient
    keeps pointing at it."""
    span = upper - lower
    w = v + step
    below, above = w < lower, w > upper
    near_lo, near_hi = v - lower <= ON_BOUND * span, upper - v <= ON_BOUND * span
    w = np.where(below, np.where(near_lo, lower, v - INTERIOR * (v - lower)), w)
    w = np.where(above, np.where(near_hi, upper, v + INTERIOR * (upper - v)), w)
    return np.clip(w, lower, upper)


def _errors(a, f, dof):
    """Standard errors of linearised least squares, ``sqrt(s^2 (A^-1)_jj)`` with ``s^2 = f / dof``;
    all NaN when ``A`` is not positive definite or no degree of freedom is left."""
    nan = np.full(a.shape[0], np.nan)
    if dof <= 0 or not math.isfinite(f):
        return nan
    try:
        if np.any(np.linalg.eigvalsh(a) <= 0.0):
            return nan
        return np.sqrt((f / dof) * np.diag(np.linalg.inv(a)))
    except np.linalg.LinAlgError:
        return nan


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
