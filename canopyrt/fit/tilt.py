"""The sample's tilt: a leaf that was not quite perpendicular to the goniometer's axis.

A leaf clipped into a goniometer's holder is rarely flat and level: its mean normal ``N`` leans
a few degrees from the instrument's axis. The instrument's angles then are not the leaf's, and a
flat, isotropic BRDF fits badly (a specular peak short of or beyond the mirror zenith, views at
azimuth ``phi`` and ``180 - phi`` that differ). The tilt is the sample's, the same at every
wavelength, so it is fitted once per sample, from many wavelengths together.

Invariant. With the tilt vector ``t = (tx, ty)`` in degrees, the leaf's normal in the
goniometer's frame is ``N = (sin d cos a, sin d sin a, cos d)`` with ``d = |t|`` (the tilt) and
``a = atan2(ty, tx)`` (its azimuth, counted like ``phi_o`` from the source: ``a = 0`` leans the
leaf toward the source). ``R`` is the shortest rotation taking ``N`` to ``z`` (about ``N x z``);
a view ``(wi, wo)`` of the instrument is the view ``(R wi, R wo)`` of the leaf. The leaf receives
``E cos(theta_i')`` (``cos theta_i' = (R wi).z``) where a level reference panel receives
``E cos(theta_i)``, so a measured factor ``y`` is ``pi f(R wi, R wo) cos(theta_i') / cos(theta_i)``:
the fit in the leaf's frame uses ``y cos(theta_i) / cos(theta_i')``.

The tilt minimises the profile ``X^2(t)``: the sum over :data:`TILT_WAVELENGTHS` wavelengths
(evenly spread over the fitted ones) of each wavelength's least squares in the leaf's frame,
divided by the mean square of the rescaling (exact for one source zenith, where the rescaling is
one number; with several it weights each source's views by its own, which differs from 1 by
about ``2 tan(theta_i) sin(d)``). The search is Nelder-Mead from the level leaf, within
:data:`TILT_MAX`; the standard errors are from the profile's curvature, ``cov = 2 s^2 H^-1`` with
``s^2 = X^2 / (observations - fitted parameters)``, as for a tied parameter
(:mod:`canopyrt.fit.tie`).
"""

from __future__ import annotations

import math

import numpy as np

TILT_WAVELENGTHS = 16
"""Wavelengths of the tilt search (evenly spread over the fitted ones); all when fewer."""
TILT_MAX = 20.0
"""Largest tilt searched (degrees): a leaf leaning further is a mounting to redo, not to fit."""
_XTOL = 0.01
"""Nelder-Mead's tolerance on the tilt vector (degrees)."""
_H = 0.25
"""Step of the curvature estimate (degrees)."""


def leaf_rotation(tx: float, ty: float) -> np.ndarray:
    """The rotation matrix ``R`` (3x3) taking the leaf's normal of tilt vector ``(tx, ty)``
    (degrees) to ``z``; the identity for a level leaf."""
    d = math.radians(math.hypot(tx, ty))
    if d < 1e-12:
        return np.eye(3)
    a = math.atan2(ty, tx)
    # axis N x z / |N x z| = (sin a, -cos a, 0); angle d (Rodrigues)
    k = np.array([math.sin(a), -math.cos(a), 0.0])
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(d) * kx + (1.0 - math.cos(d)) * (kx @ kx)


def to_leaf_frame(dirs: np.ndarray, values: np.ndarray, tx: float, ty: float):
    """``(dirs', values', scale)``: the goniometer's direction pairs ``dirs`` ``(m, 6)`` turned into
    the tilted leaf's frame, and the measured factors ``values`` ``(m, ...)`` rescaled to the
    leaf's irradiance (``scale = cos(theta_i) / cos(theta_i')`` per view). A view whose source or
    observer the tilt moves to the other side of the leaf's plane is not a view of that side: its
    scale and values are NaN (left out of the fit)."""
    r = leaf_rotation(tx, ty)
    wi = dirs[:, :3] @ r.T
    wo = dirs[:, 3:] @ r.T
    same_side = (wi[:, 2] * dirs[:, 2] > 0.0) & (wo[:, 2] * dirs[:, 5] > 0.0) & (np.abs(wi[:, 2]) > 1e-9)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(same_side, dirs[:, 2] / np.where(same_side, wi[:, 2], 1.0), np.nan)
    vals = values * (scale.reshape((-1,) + (1,) * (np.ndim(values) - 1)))
    return np.ascontiguousarray(np.concatenate([wi, wo], axis=1)), vals, scale


PLANE_SPREAD = 0.05
"""Views whose directions all lie within this sine (about 3 deg) of one plane through the normal
and the source are in one plane: see :func:`in_one_plane`."""


def in_one_plane(dirs: np.ndarray) -> bool:
    """Whether every view ``(wi, wo)`` lies in the source's plane of incidence (the principal
    plane: ``|wo.y| <= PLANE_SPREAD`` with the source at azimuth 0). Such views leave a tilt across
    the plane unidentified, and a tilt within it trades against the lobe's own shape (a specular
    peak that falls off faster than the model's beyond the mirror is also fitted by leaning the
    leaf): a tilt fitted to them absorbs model error rather than measuring the mounting."""
    return bool(np.all(np.abs(dirs[:, 4]) <= PLANE_SPREAD) and np.all(np.abs(dirs[:, 1]) <= PLANE_SPREAD))


def search_columns(n_wl: int) -> np.ndarray:
    """Indices of the wavelengths the tilt search fits."""
    if n_wl <= TILT_WAVELENGTHS:
        return np.arange(n_wl)
    return np.unique(np.linspace(0, n_wl - 1, TILT_WAVELENGTHS).round().astype(int))


def profile_tilt(chi2, observations: int, fitted: int):
    """``(tx, ty, cov)``: the tilt vector (degrees) minimising ``chi2(tx, ty)`` (the sample's
    profile least squares) within :data:`TILT_MAX`, and its 2x2 covariance from the curvature
    (NaN when the profile is flat there, on the limit, or with no degree of freedom left)."""
    from scipy.optimize import minimize

    def bounded(t):
        r = math.hypot(t[0], t[1])
        if r <= TILT_MAX:
            return chi2(float(t[0]), float(t[1]))
        s = TILT_MAX / r                    # outside: the value on the limit, raised by the excess
        return chi2(float(t[0]) * s, float(t[1]) * s) * (1.0 + (r - TILT_MAX))

    simplex = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    level = bounded((0.0, 0.0))
    # stop when the simplex is within _XTOL and its values within 1e-9 of the level leaf's X^2
    # (far below the X^2 change of a tenth of a standard error: ~0.01 s^2 per tilt parameter)
    res = minimize(bounded, np.zeros(2), method="Nelder-Mead",
                   options={"xatol": _XTOL, "fatol": 1e-9 * level, "initial_simplex": simplex, "maxfev": 400})
    tx, ty = float(res.x[0]), float(res.x[1])
    nan = np.full((2, 2), np.nan)
    if math.hypot(tx, ty) > TILT_MAX - 2.0 * _H:
        return tx, ty, nan
    c0 = float(res.fun)
    h = _H
    f = {(i, j): bounded((tx + i * h, ty + j * h)) for i in (-1, 0, 1) for j in (-1, 0, 1) if (i, j) != (0, 0)}
    f[(0, 0)] = c0
    hxx = (f[(1, 0)] - 2 * c0 + f[(-1, 0)]) / (h * h)
    hyy = (f[(0, 1)] - 2 * c0 + f[(0, -1)]) / (h * h)
    hxy = (f[(1, 1)] - f[(1, -1)] - f[(-1, 1)] + f[(-1, -1)]) / (4 * h * h)
    hess = np.array([[hxx, hxy], [hxy, hyy]])
    dof = observations - fitted
    if dof <= 0 or not np.all(np.isfinite(hess)) or np.linalg.det(hess) <= 0 or hxx <= 0:
        return tx, ty, nan
    return tx, ty, 2.0 * (c0 / dof) * np.linalg.inv(hess)


def polar(tx: float, ty: float, cov: np.ndarray):
    """``(tilt, azimuth, tilt_se, azimuth_se)`` in degrees from the tilt vector and its covariance
    (linearised; the azimuth's error is NaN for a level leaf, where it has no meaning)."""
    d = math.hypot(tx, ty)
    a = math.degrees(math.atan2(ty, tx)) if d > 0 else 0.0
    if d == 0 or not np.all(np.isfinite(cov)):
        return d, a, math.nan, math.nan
    u = np.array([tx, ty]) / d                  # d tilt / d t
    v = np.array([-ty, tx]) / (d * d)           # d azimuth / d t (radians per degree)
    sd = math.sqrt(max(float(u @ cov @ u), 0.0))
    sa = math.degrees(math.sqrt(max(float(v @ cov @ v), 0.0)))
    return d, a, sd, sa
