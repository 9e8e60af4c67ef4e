"""numba model, residual and Jacobian kernels of the fitting engine.

A fit evaluates one model at a fixed set of goniometer directions for thousands of parameter
vectors, so the kernels take the geometry once, as an ``(m, 6)`` array ``dirs`` of unit vectors
``(wi_x, wi_y, wi_z, wo_x, wo_y, wo_z)`` in the leaf frame of ``canopyrt/bsdf/leaf-bsdf.md``
(``z`` = leaf normal, front side ``+z``, both directions pointing away from the leaf), and one
parameter vector ``p``. All values are *factors*, i.e. ``pi`` times the BSDF:

* BCTF (transmission) ``= pi f_T = kL + pi T f_A^alpha2 f_B^(1 - alpha2)``, ``p = (kL, n, alpha,
  alpha2, beta)``, evaluated through the scalar slab functions of
  :mod:`canopyrt.bsdf.kernels.dual_btdf` (the same code the tracer uses);
* BCRF (reflection) ``= pi f_R = kd + pi ks F D G2 / (4 |wi.z| |wo.z|)``, ``p = (kd, ks, n,
  alpha)``, or ``(kd, ks, n, alpha, alpha_y)`` for the anisotropic lobe (``alpha`` along the
  frame's ``x`` axis, ``alpha_y`` along ``y``), through
  :func:`canopyrt.bsdf.kernels.brdf.brdf_eval_pdf`.

Directions on the wrong sides (a reflection pair for the BCTF, a transmission pair for the BCRF,
a tangent direction) give 0, as the models do.

The Jacobians ``d model / d p`` (``(m, len(p))``, row per view) are analytic in the parameters the
models are linear or exponential in (``kL``, ``alpha2``, ``beta``; ``kd``, ``ks``) and forward
differences in ``n`` and the roughnesses (step ``1e-7 max(1, |p|)``, relative accuracy ~1e-7, ample for
Levenberg-Marquardt and the covariance estimate). One Jacobian costs three model evaluations, not
the six of MINPACK's own differences, and one Python call instead of six.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..bsdf.kernels.brdf import brdf_eval_pdf
from ..bsdf.kernels.dual_btdf import (
    ALPHA_MIN,
    ETA_MIN,
    _mix,
    attenuation,
    slab_a_front,
    slab_b_front,
)

BTDF_PARAMS = ("kL", "n", "alpha", "alpha2", "beta")
"""Parameter order of the BCTF kernels."""
BRDF_PARAMS = ("kd", "ks", "n", "alpha")
"""Parameter order of the BCRF kernels."""
BRDF_ANISO_PARAMS = ("kd", "ks", "n", "alpha", "alpha_y")
"""Parameter order of the BCRF kernels for the anisotropic lobe (a fifth column)."""

_FD_REL = 1e-7


def goniometer_dirs(theta_i, theta_o, phi_o, transmission=True):
    """Unit direction pairs ``(m, 6)`` of goniometer views (angles in degrees), the geometry of
    :func:`canopyrt.fit.measurements.view_directions` packed as ``(wi, wo)`` rows."""
    from .measurements import view_directions

    wi, wo = view_directions(theta_i, theta_o, phi_o, "bctf" if transmission else "bcrf")
    return np.ascontiguousarray(np.concatenate([wi.reshape(-1, 3), wo.reshape(-1, 3)], axis=1))


# ----------------------------------------------------------------------------------------------
# BCTF (dual-microfacet BTDF)


@njit(cache=True)
def _btdf_spec(wix, wiy, wiz, wox, woy, woz, eta, alpha, a2, beta):
    """Front-side specular term ``T f_A^a2 f_B^(1-a2)`` (1/sr) with ``(fa, fb, cos t_alpha)``."""
    fa, _pa, t_d = slab_a_front(wix, wiy, wiz, wox, woy, woz, eta, alpha)
    fb, _pb, t_e = slab_b_front(wix, wiy, wiz, wox, woy, woz, eta, alpha)
    c = math.cos(a2 * t_d + (1.0 - a2) * t_e)
    return attenuation(t_d, t_e, a2, beta) * _mix(fa, fb, a2), fa, fb, c, t_d, t_e


@njit(cache=True)
def _btdf_view(d, k):
    """``(front, wix, wiy, |wiz|, wox, woy, wo.z mirrored)`` of view ``k``; front = 0 if invalid."""
    wiz = d[k, 2]
    woz = d[k, 5]
    if wiz * woz >= 0.0:
        return 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if wiz > 0.0:
        return 1, d[k, 0], d[k, 1], wiz, d[k, 3], d[k, 4], woz
    return -1, d[k, 0], d[k, 1], -wiz, d[k, 3], d[k, 4], -woz


@njit(cache=True)
def bctf_model(dirs, p, out):
    """BCTF ``pi f_T`` at every view of ``dirs`` for ``p = (kL, n, alpha, alpha2, beta)``,
    written into ``out``."""
    kL = p[0]
    eta = max(p[1], ETA_MIN)
    alpha = max(p[2], ALPHA_MIN)
    for k in range(dirs.shape[0]):
        side, wix, wiy, wiz, wox, woy, woz = _btdf_view(dirs, k)
        if side == 0:
            out[k] = 0.0
            continue
        a2 = p[3] if side > 0 else 1.0 - p[3]
        s = _btdf_spec(wix, wiy, wiz, wox, woy, woz, eta, alpha, a2, p[4])[0]
        out[k] = kL + math.pi * s


@njit(cache=True)
def _subtract_sum_squares(out, meas):
    """``out -= meas`` in place; returns the sum of squares of the result."""
    s = 0.0
    for k in range(out.shape[0]):
        out[k] -= meas[k]
        s += out[k] * out[k]
    return s


@njit(cache=True)
def bctf_residual(dirs, meas, p, out):
    """``model - meas`` (BCTF) into ``out``; returns the sum of squares (paper eq. 31)."""
    bctf_model(dirs, p, out)
    return _subtract_sum_squares(out, meas)


@njit(cache=True)
def bctf_jacobian(dirs, p, jac):
    """``d BCTF / d p`` into ``jac`` (m, 5), columns in :data:`BTDF_PARAMS` order."""
    eta = max(p[1], ETA_MIN)
    alpha = max(p[2], ALPHA_MIN)
    beta = p[4]
    hn = _FD_REL * max(1.0, abs(p[1]))
    ha = _FD_REL * max(1.0, abs(p[2]))
    # the clamps make the model flat below them: so are the differences
    eta_h = max(p[1] + hn, ETA_MIN)
    alpha_h = max(p[2] + ha, ALPHA_MIN)
    for k in range(dirs.shape[0]):
        jac[k, 0] = 1.0
        side, wix, wiy, wiz, wox, woy, woz = _btdf_view(dirs, k)
        if side == 0:
            jac[k, 0] = 0.0
            for j in range(1, 5):
                jac[k, j] = 0.0
            continue
        a2 = p[3] if side > 0 else 1.0 - p[3]
        s, fa, fb, c, t_d, t_e = _btdf_spec(wix, wiy, wiz, wox, woy, woz, eta, alpha, a2, beta)
        s_n = _btdf_spec(wix, wiy, wiz, wox, woy, woz, eta_h, alpha, a2, beta)[0]
        s_a = _btdf_spec(wix, wiy, wiz, wox, woy, woz, eta, alpha_h, a2, beta)[0]
        jac[k, 1] = math.pi * (s_n - s) / hn
        jac[k, 2] = math.pi * (s_a - s) / ha
        if s > 0.0:
            # d ln s / d a2 = ln fa - ln fb - beta sin(t) / cos(t)^2 (t_d - t_e), t = t_alpha
            dl = math.log(fa) - math.log(fb)
            if beta > 0.0:
                dl -= beta * math.sqrt(max(0.0, 1.0 - c * c)) / (c * c) * (t_d - t_e)
            jac[k, 3] = math.pi * s * dl * side
            jac[k, 4] = -math.pi * s / c if beta > 0.0 else 0.0
        else:
            jac[k, 3] = 0.0
            jac[k, 4] = 0.0


# ----------------------------------------------------------------------------------------------
# BCRF (Lambertian + GGX BRDF)


@njit(cache=True)
def _brdf_lobe(d, k, n, ax, ay):
    """Specular lobe ``F D G2 / (4 |wi.z| |wo.z|)`` (1/sr, for ``ks = 1``) at view ``k``;
    -1 for a view that is not a reflection."""
    if d[k, 2] * d[k, 5] <= 0.0:
        return -1.0
    return brdf_eval_pdf(d[k, 0], d[k, 1], d[k, 2], d[k, 3], d[k, 4], d[k, 5], 0.0, 1.0, n, ax, ay)[0]


@njit(cache=True)
def _roughness(p):
    """``(alpha_x, alpha_y)`` of a BCRF parameter vector (4 entries: isotropic), clamped."""
    ax = max(p[3], ALPHA_MIN)
    if p.shape[0] > 4:
        return ax, max(p[4], ALPHA_MIN)
    return ax, ax


@njit(cache=True)
def bcrf_model(dirs, p, out):
    """BCRF ``pi f_R`` at every view of ``dirs`` for ``p = (kd, ks, n, alpha[, alpha_y])``,
    into ``out``."""
    ax, ay = _roughness(p)
    for k in range(dirs.shape[0]):
        s = _brdf_lobe(dirs, k, p[2], ax, ay)
        out[k] = 0.0 if s < 0.0 else p[0] + math.pi * p[1] * s


@njit(cache=True)
def bcrf_residual(dirs, meas, p, out):
    """``model - meas`` (BCRF) into ``out``; returns the sum of squares."""
    bcrf_model(dirs, p, out)
    return _subtract_sum_squares(out, meas)


@njit(cache=True)
def bcrf_jacobian(dirs, p, jac):
    """``d BCRF / d p`` into ``jac`` (m, 4 or 5), columns in :data:`BRDF_PARAMS` (or
    :data:`BRDF_ANISO_PARAMS`) order. In the isotropic case ``alpha`` moves the one roughness;
    in the anisotropic case ``alpha`` and ``alpha_y`` move their own axis each."""
    ks = p[1]
    npar = p.shape[0]
    ax, ay = _roughness(p)
    hn = _FD_REL * max(1.0, abs(p[2]))
    ha = _FD_REL * max(1.0, abs(p[3]))
    ax_h = max(p[3] + ha, ALPHA_MIN)
    hy = ha
    ay_h = ax_h
    if npar > 4:
        hy = _FD_REL * max(1.0, abs(p[4]))
        ay_h = max(p[4] + hy, ALPHA_MIN)
    for k in range(dirs.shape[0]):
        s = _brdf_lobe(dirs, k, p[2], ax, ay)
        if s < 0.0:
            for j in range(npar):
                jac[k, j] = 0.0
            continue
        s_n = _brdf_lobe(dirs, k, p[2] + hn, ax, ay)
        jac[k, 0] = 1.0
        jac[k, 1] = math.pi * s
        jac[k, 2] = math.pi * ks * (s_n - s) / hn
        if npar > 4:
            s_a = _brdf_lobe(dirs, k, p[2], ax_h, ay)
            s_y = _brdf_lobe(dirs, k, p[2], ax, ay_h)
            jac[k, 3] = math.pi * ks * (s_a - s) / ha
            jac[k, 4] = math.pi * ks * (s_y - s) / hy
        else:
            s_a = _brdf_lobe(dirs, k, p[2], ax_h, ax_h)
            jac[k, 3] = math.pi * ks * (s_a - s) / ha
