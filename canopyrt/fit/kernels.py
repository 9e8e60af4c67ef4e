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
  :func:`canopyrt.bsdf.kernels.brdf.brdf_eval_pdf`; either followed by ``(sigma, alpha_b,
  w_b, masking)`` for Oren-Nayar's rough base ``kd (A + B groove)``, a second, isotropic lobe
  holding the share ``w_b`` of the specular term and the lobes' masking roughness as a multiple of
  their own (:data:`BRDF_LAYOUTS`).

Directions on the wrong sides (a reflection pair for the BCTF, a transmission pair for the BCRF,
a tangent direction) give 0, as the models do.

A folded sample (:mod:`canopyrt.fit.fold`) is seen as several flat facets at once: its BCRF
``dirs`` are then ``(m, 7 F)``, per facet the six leaf-frame directions and the facet's weight
``c``, and the model at a view is ``sum_f c_f BCRF(dirs_f)`` (the Jacobian likewise). A plain
``(m, 6)`` array is the one flat facet of weight 1.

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
from ..bsdf.kernels.oren_nayar import oren_nayar_ab, oren_nayar_ab_slope, oren_nayar_groove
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
BRDF_LOBE_PARAMS = ("sigma", "alpha_b", "w_b", "masking")
"""Parameters appended for the rough diffuse base, the second lobe and the masking (Oren-Nayar
roughness, the second lobe's roughness and its share of the specular term, the masking
roughness as a multiple of the lobes' own)."""
BRDF_LAYOUTS = (BRDF_PARAMS, BRDF_ANISO_PARAMS, BRDF_PARAMS + BRDF_LOBE_PARAMS,
                BRDF_ANISO_PARAMS + BRDF_LOBE_PARAMS)
"""The BCRF kernels' parameter vectors, told apart by their lengths (4, 5, 8, 9)."""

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
def _brdf_lobe(d, k, n, ax, ay, masking):
    """Specular lobe ``F D G2 / (4 |wi.z| |wo.z|)`` (1/sr, for ``ks = 1``) at view ``k``;
    -1 for a view that is not a reflection."""
    if d[k, 2] * d[k, 5] <= 0.0:
        return -1.0
    return brdf_eval_pdf(d[k, 0], d[k, 1], d[k, 2], d[k, 3], d[k, 4], d[k, 5], 0.0, 1.0, n, ax, ay,
                         0.0, ax, 0.0, masking)[0]


@njit(cache=True)
def _groove(d, k):
    """Oren-Nayar's geometric part at view ``k`` (a reflection view, either side)."""
    if d[k, 2] > 0.0:
        return oren_nayar_groove(d[k, 0], d[k, 1], d[k, 2], d[k, 3], d[k, 4], d[k, 5])
    return oren_nayar_groove(d[k, 0], d[k, 1], -d[k, 2], d[k, 3], d[k, 4], -d[k, 5])


@njit(cache=True)
def _unpack(p):
    """``(kd, ks, n, alpha_x, alpha_y, sigma, alpha_b, w_b, masking)`` of a BCRF parameter vector
    of any layout of :data:`BRDF_LAYOUTS` (told apart by length), roughnesses clamped, the
    masking at least 1."""
    npar = p.shape[0]
    aniso = npar == 5 or npar == 9
    ax = max(p[3], ALPHA_MIN)
    ay = max(p[4], ALPHA_MIN) if aniso else ax
    if npar < 8:
        return p[0], p[1], p[2], ax, ay, 0.0, ax, 0.0, 1.0
    o = 5 if aniso else 4
    return p[0], p[1], p[2], ax, ay, p[o], max(p[o + 1], ALPHA_MIN), p[o + 2], max(p[o + 3], 1.0)


FACET_COLUMNS = 7
"""Columns of one facet in a folded sample's ``dirs``: six directions, then its weight."""


@njit(cache=True)
def bcrf_model(dirs, p, out):
    """BCRF ``pi f_R`` at every view of ``dirs`` (one flat facet ``(m, 6)``, or facets
    ``(m, 7 F)``: the module docstring) for ``p`` in one of :data:`BRDF_LAYOUTS`, into ``out``."""
    if dirs.shape[1] == 6:
        _bcrf_facet(dirs, p, out)
        return
    m = dirs.shape[0]
    part = np.empty(m)
    for k in range(m):
        out[k] = 0.0
    for f in range(dirs.shape[1] // FACET_COLUMNS):
        o = f * FACET_COLUMNS
        _bcrf_facet(dirs[:, o:o + 6], p, part)
        for k in range(m):
            out[k] += dirs[k, o + 6] * part[k]


@njit(cache=True)
def _bcrf_facet(dirs, p, out):
    """:func:`bcrf_model` of one flat facet ``(m, 6)``."""
    kd, ks, n, ax, ay, sigma, ab, wb, mk = _unpack(p)
    a, b = oren_nayar_ab(sigma)
    for k in range(dirs.shape[0]):
        s = _brdf_lobe(dirs, k, n, ax, ay, mk)
        if s < 0.0:
            out[k] = 0.0
            continue
        diffuse = kd if sigma <= 0.0 else kd * (a + b * _groove(dirs, k))
        if wb > 0.0:
            s = (1.0 - wb) * s + wb * _brdf_lobe(dirs, k, n, ab, ab, mk)
        out[k] = diffuse + math.pi * ks * s


@njit(cache=True)
def bcrf_residual(dirs, meas, p, out):
    """``model - meas`` (BCRF) into ``out``; returns the sum of squares."""
    bcrf_model(dirs, p, out)
    return _subtract_sum_squares(out, meas)


@njit(cache=True)
def bcrf_jacobian(dirs, p, jac):
    """``d BCRF / d p`` into ``jac`` (m, len(p)), columns in the order of ``p``'s layout
    (:data:`BRDF_LAYOUTS`); ``dirs`` as for :func:`bcrf_model`. In the isotropic layouts
    ``alpha`` moves the one roughness of lobe ``a``; in the anisotropic ones ``alpha`` and
    ``alpha_y`` move their own axis each. ``kd``, ``ks``, ``w_b`` and ``sigma`` are analytic,
    the others (``masking`` among them) forward differences."""
    if dirs.shape[1] == 6:
        _bcrf_facet_jacobian(dirs, p, jac)
        return
    m, npar = jac.shape
    part = np.empty((m, npar))
    for k in range(m):
        for j in range(npar):
            jac[k, j] = 0.0
    for f in range(dirs.shape[1] // FACET_COLUMNS):
        o = f * FACET_COLUMNS
        _bcrf_facet_jacobian(dirs[:, o:o + 6], p, part)
        for k in range(m):
            c = dirs[k, o + 6]
            for j in range(npar):
                jac[k, j] += c * part[k, j]


@njit(cache=True)
def _bcrf_facet_jacobian(dirs, p, jac):
    """:func:`bcrf_jacobian` of one flat facet ``(m, 6)``."""
    npar = p.shape[0]
    aniso = npar == 5 or npar == 9
    ext = npar >= 8
    kd, ks, n, ax, ay, sigma, ab, wb, mk = _unpack(p)
    a, b = oren_nayar_ab(sigma)
    da, db = oren_nayar_ab_slope(sigma)
    hn = _FD_REL * max(1.0, abs(p[2]))
    ha = _FD_REL * max(1.0, abs(p[3]))
    ax_h = max(p[3] + ha, ALPHA_MIN)
    hy = ha
    ay_h = ax_h
    if aniso:
        hy = _FD_REL * max(1.0, abs(p[4]))
        ay_h = max(p[4] + hy, ALPHA_MIN)
    o = 5 if aniso else 4
    hb = _FD_REL * max(1.0, abs(p[o + 1])) if ext else 0.0
    ab_h = max(p[o + 1] + hb, ALPHA_MIN) if ext else ab
    hm = _FD_REL * max(1.0, abs(p[o + 3])) if ext else 0.0
    mk_h = mk + hm
    wa = 1.0 - wb
    for k in range(dirs.shape[0]):
        s = _brdf_lobe(dirs, k, n, ax, ay, mk)
        if s < 0.0:
            for j in range(npar):
                jac[k, j] = 0.0
            continue
        s_n = _brdf_lobe(dirs, k, n + hn, ax, ay, mk)
        if aniso:
            s_a = _brdf_lobe(dirs, k, n, ax_h, ay, mk)
            s_y = _brdf_lobe(dirs, k, n, ax, ay_h, mk)
        else:
            s_a = _brdf_lobe(dirs, k, n, ax_h, ax_h, mk)
            s_y = s
        g = _groove(dirs, k) if ext and sigma > 0.0 else 0.0   # at sigma = 0 its column is 0 anyway
        jac[k, 0] = 1.0 if sigma <= 0.0 else a + b * g
        if not ext:
            jac[k, 1] = math.pi * s
            jac[k, 2] = math.pi * ks * (s_n - s) / hn
            jac[k, 3] = math.pi * ks * (s_a - s) / ha
            if aniso:
                jac[k, 4] = math.pi * ks * (s_y - s) / hy
            continue
        sb = _brdf_lobe(dirs, k, n, ab, ab, mk)
        sb_n = sb_h = sb_m = sb           # without a share, lobe b moves neither n's column nor its own
        if wb > 0.0:
            sb_n = _brdf_lobe(dirs, k, n + hn, ab, ab, mk)
            sb_h = _brdf_lobe(dirs, k, n, ab_h, ab_h, mk)
            sb_m = _brdf_lobe(dirs, k, n, ab, ab, mk_h)
        s_m = _brdf_lobe(dirs, k, n, ax, ay, mk_h) if wa > 0.0 else s
        jac[k, 1] = math.pi * (wa * s + wb * sb)
        jac[k, 2] = math.pi * ks * (wa * (s_n - s) + wb * (sb_n - sb)) / hn
        jac[k, 3] = math.pi * ks * wa * (s_a - s) / ha
        if aniso:
            jac[k, 4] = math.pi * ks * wa * (s_y - s) / hy
        jac[k, o] = kd * (da + db * g)
        jac[k, o + 1] = math.pi * ks * wb * (sb_h - sb) / hb
        jac[k, o + 2] = math.pi * ks * (sb - s)
        jac[k, o + 3] = math.pi * ks * (wa * (s_m - s) + wb * (sb_m - sb)) / hm
