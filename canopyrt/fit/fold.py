"""The sample's fold: a leaf whose two halves lean apart across its midrib.

A leaf held in a goniometer is seldom a plane: its halves lean a few degrees either way from a
fold along the midrib (a shallow V), so the detector sees two facets at two orientations at
once. Like the tilt (:mod:`canopyrt.fit.tilt`), the fold is the sample's, the same at every
wavelength; it is fitted once per sample, from many wavelengths together, after the tilt, and
the leaf's BRDF is then the BRDF of either flat half.

Invariant. The fold vector ``g = (gx, gy)`` (degrees) turns the two halves' tilt vectors to
``t + g`` and ``t - g`` (``t`` the sample's tilt, :func:`canopyrt.fit.tilt.leaf_rotation` of
each); the fold's half-angle is ``|g|`` and its line runs at azimuth ``atan2(gy, gx) + 90``
(mod 180, counted like ``phi_o`` from the source). Each half fills the detector's view in
proportion to the area it shows the observer, ``s_f = max(0, cos theta_o'_f)``, and is lit by
``E cos theta_i'_f``, so the measured factor is ``y = sum_f s_f pi f(R_f wi, R_f wo)
cos theta_i'_f / (sum_f s_f cos theta_i)``. The fit works, as for the tilt alone, with
``y cos theta_i / cos theta_i'`` (``theta_i'`` in the frame of the mean normal ``t``), whose
model is ``sum_f c_f pi f(R_f wi, R_f wo)`` with ``c_f = s_f cos theta_i'_f / (sum_f s_f
cos theta_i')``: at ``g = 0`` both halves are the tilted leaf, ``c_f = 1/2``, and the fit is the
tilt's, exactly. A half the source or the observer sees from behind adds nothing (``c_f = 0``).

The fold minimises the same kind of profile as the tilt (:func:`canopyrt.fit.tilt.profile_tilt`:
Nelder-Mead from the flat leaf over a few wavelengths, standard errors from the profile's
curvature). ``g`` and ``-g`` are the same fold (the halves swap), so the profile is even in
``g`` and the reported azimuth is that of the fold's line, in ``[0, 180)`` degrees.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import FACET_COLUMNS
from .tilt import leaf_rotation, polar, to_leaf_frame

_FLAT = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 1.0])
"""Directions given to a half that adds nothing to a view (its weight is 0)."""


def facet_dirs(dirs: np.ndarray, values: np.ndarray, tx: float, ty: float, gx: float, gy: float):
    """``(facets, values', scale)``: the goniometer's direction pairs ``dirs`` ``(m, 6)`` as the two
    halves of a sample of tilt ``(tx, ty)`` and fold ``(gx, gy)`` (degrees): ``facets``
    ``(m, 14)``, per half its leaf-frame directions and weight ``c_f`` (module docstring); the
    measured factors ``values`` rescaled to the mean normal's irradiance, and that ``scale``
    (:func:`canopyrt.fit.tilt.to_leaf_frame`; NaN where the mean leaf turns a view's source or
    observer to its other side, or where neither half shows the observer a lit front)."""
    _, vals, scale = to_leaf_frame(dirs, values, tx, ty)
    cos_i0 = (dirs[:, :3] @ leaf_rotation(tx, ty).T)[:, 2]
    out = np.empty((dirs.shape[0], 2 * FACET_COLUMNS))
    lit_area = []            # s_f cos theta_i'_f of each half (0 where it adds nothing)
    shown = []               # s_f
    for f, sign in enumerate((1.0, -1.0)):
        r = leaf_rotation(tx + sign * gx, ty + sign * gy)
        wi = dirs[:, :3] @ r.T
        wo = dirs[:, 3:] @ r.T
        ok = (wi[:, 2] * dirs[:, 2] > 0.0) & (wo[:, 2] * dirs[:, 5] > 0.0) & (np.abs(wi[:, 2]) > 1e-9)
        o = f * FACET_COLUMNS
        out[:, o:o + 3] = np.where(ok[:, None], wi, _FLAT[:3])
        out[:, o + 3:o + 6] = np.where(ok[:, None], wo, _FLAT[3:])
        shown.append(np.where(ok, np.abs(wo[:, 2]), 0.0))
        lit_area.append(shown[-1] * np.abs(wi[:, 2]))
    denominator = (shown[0] + shown[1]) * np.abs(cos_i0)
    usable = np.isfinite(scale) & (denominator > 0.0)
    safe = np.where(usable, denominator, 1.0)
    for f in range(2):
        out[:, f * FACET_COLUMNS + 6] = np.where(usable, lit_area[f] / safe, 0.0)
    scale = np.where(usable, scale, np.nan)
    vals = np.where(usable.reshape((-1,) + (1,) * (np.ndim(vals) - 1)), vals, np.nan)
    return np.ascontiguousarray(out), vals, scale


def fold_polar(gx: float, gy: float, cov: np.ndarray):
    """``(fold, line azimuth, fold_se, azimuth_se)`` in degrees from the fold vector and its
    covariance: the half-angle ``|g|`` and the azimuth of the fold's line (that of ``g`` plus 90,
    in ``[0, 180)``)."""
    d, a, sd, sa = polar(gx, gy, cov)
    return d, math.fmod(a + 90.0 + 360.0, 180.0), sd, sa
