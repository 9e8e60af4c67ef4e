"""Directional-hemispherical reflectance and transmittance by deterministic quadrature.

``R(wi) = int_{wo.z wi.z > 0} f |wo.z| dwo`` and ``T(wi)`` likewise over the far hemisphere.

Two rules, chosen per band by the sharpness of the model's lobes:

* **Over directions** (the default). Polar coordinates ``(psi, chi)`` centred on the lobe's
  smooth-surface direction (the mirror of ``wi`` for reflection, ``-wi`` for transmission), the
  radius cut exactly at the horizon for every ``chi`` (a great circle), Gauss-Legendre panels in
  ``psi`` graded geometrically from the lobe width outward, and the periodic midpoint rule in
  ``chi``. In direction space total internal reflection only removes directions, it does not
  cut the integrand; the one jump left (where a slab's facet turns vertical) lies on circles of
  constant ``wo.z``, and the radial panels break exactly there.
* **Over the sampler's random numbers**, for lobes too sharp for any direction grid
  (width < :data:`SHARP_WIDTH` rad), and for lobes whose centre lies within
  :data:`HORIZON_WIDTHS` widths of the horizon (grazing light on a smooth surface: the horizon
  cuts the lobe along a curve no polar grid follows; the direction rule was seen to miss half of
  a reflection lobe at 89.5 deg): ``int f |cos| dwo = E_u[f |cos| / pdf]``, lobe by lobe
  (``u0`` only picks the lobe), with a Gauss-Legendre product rule over ``(u1, u2)``. Near a
  delta the weight is almost constant and this is exact; for broad lobes it converges slowly
  because total internal reflection puts kinks in the weight, hence not the default.
"""

import math

import numpy as np
from numba import njit, prange

from .dispatch import BRDF, BTDF, LAMBERTIAN, NLOBES, eval_pdf, lobe_probs, sample
from .dual_btdf import ALPHA_MIN, ETA_MIN
from .leaf import BACK, BTDF_AT, BTDF_SPECULAR, FRONT

# numba's on-disk cache (cache=True) is keyed on this file only: it does not notice changes to
# the kernels these loops call from .dispatch and the model modules. After changing a model's
# kernel or parameter row, touch this module too (or clear __pycache__), or the albedos keep
# running the old compiled code.

SHARP_WIDTH = 2e-3
"""Lobe width (rad) below which the sampling-space rule is used."""
NARROW_WIDTH = 0.05
"""Lobes narrower than this (rad) near the horizon switch to the sampling-space rule."""
HORIZON_WIDTHS = 20.0
"""The sampling-space rule is used where ``|wi.z| < HORIZON_WIDTHS * width``: the lobe centre
(the mirror of ``wi``, or ``-wi``) is then within that many lobe widths of the horizon."""
GRADING = 3.0
"""Ratio of successive radial panel edges."""


@njit(cache=True)
def lobe_width(model, P, b):
    """Angular width (rad) of the sharpest lobe of band ``b``, in direction space."""
    w = math.pi
    if model == LAMBERTIAN:  # diffuse on both sides, whatever the row (rho, tau, rho_back)
        return w
    if model == BRDF:
        return _brdf_width(P, b, 0, w)
    if model == BTDF:
        return min(w, max(P[b, 2], ALPHA_MIN) * (max(P[b, 1], ETA_MIN) - 1.0))
    # leaf
    w = _brdf_width(P, b, FRONT, _brdf_width(P, b, BACK, w))
    if P[b, BTDF_SPECULAR] > 0.0:
        w = min(w, max(P[b, BTDF_AT + 2], ALPHA_MIN) * (max(P[b, BTDF_AT + 1], ETA_MIN) - 1.0))
    return w


@njit(cache=True)
def _brdf_width(P, b, o, w):
    """``w`` narrowed to the sharpest specular lobe of the BRDF at column ``o`` of row ``b``."""
    if P[b, o + 1] > 0.0:
        if P[b, o + 7] < 1.0:
            w = min(w, max(min(P[b, o + 3], P[b, o + 4]), ALPHA_MIN))
        if P[b, o + 7] > 0.0:
            w = min(w, max(P[b, o + 6], ALPHA_MIN))
    return w


@njit(cache=True)
def transmission_edges(model, P, b, wiz):
    """``|wo.z|`` of the circles where a slab's required facet turns vertical (``h.z = 0``).

    Beyond them the dual-microfacet terms drop to zero abruptly (GGX has ``D = alpha^2/pi`` at
    ``h.z = 0``, not 0), so the radial rule must break there. Slab A: ``wi.z^2 - (n^2 - 1)``,
    slab B: ``n^2 - 1 + wi.z^2``, where these lie in (0, 1); -1 for none.
    """
    if model == BTDF:
        k = 1
    elif model == LAMBERTIAN or model == BRDF:
        return -1.0, -1.0
    elif P[b, BTDF_SPECULAR] > 0.0:
        k = BTDF_AT + 1
    else:
        return -1.0, -1.0
    eta = max(P[b, k], ETA_MIN)
    z2 = wiz * wiz
    ea = z2 - (eta * eta - 1.0)
    eb = eta * eta - 1.0 + z2
    za = math.sqrt(ea) if 0.0 < ea < 1.0 else -1.0
    zb = math.sqrt(eb) if 0.0 < eb < 1.0 else -1.0
    return za, zb


@njit(cache=True)
def _add_crossings(edges, ne, cz, dz, zt, psi_max):
    """Append the ``psi`` in (0, psi_max) where ``cos(psi) cz + sin(psi) dz == zt``."""
    r = math.sqrt(cz * cz + dz * dz)
    if r <= 0.0 or abs(zt) > r:
        return ne
    p0 = math.atan2(dz, cz)
    d = math.acos(zt / r)
    for psi in (p0 + d, p0 - d, p0 + d - 2.0 * math.pi, p0 - d + 2.0 * math.pi):
        if 0.0 < psi < psi_max:
            edges[ne] = psi
            ne += 1
    return ne


@njit(cache=True)
def _cap(model, P, b, wix, wiy, wiz, cx, cy, cz, side, w0, z_edges, nchi, xs, ws):
    """Integral of ``f |wo.z|`` over the hemisphere ``side * wo.z > 0`` around centre ``c``.

    ``z_edges``: ``|wo.z|`` values where the integrand jumps (negative: none).
    """
    # orthonormal basis (e1, e2) perpendicular to c
    if abs(cz) < 0.9:
        ax, ay, az = 0.0, 0.0, 1.0
    else:
        ax, ay, az = 1.0, 0.0, 0.0
    e1x = ay * cz - az * cy
    e1y = az * cx - ax * cz
    e1z = ax * cy - ay * cx
    inv = 1.0 / math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
    e1x *= inv
    e1y *= inv
    e1z *= inv
    e2x = cy * e1z - cz * e1y
    e2y = cz * e1x - cx * e1z
    e2z = cx * e1y - cy * e1x
    czs = side * cz
    nq = xs.shape[0]
    edges = np.empty(64)
    total = 0.0
    dchi = 2.0 * math.pi / nchi
    for j in range(nchi):
        chi = (j + 0.5) * dchi
        dx = math.cos(chi) * e1x + math.sin(chi) * e2x
        dy = math.cos(chi) * e1y + math.sin(chi) * e2y
        dz = math.cos(chi) * e1z + math.sin(chi) * e2z
        psi_max = math.atan2(czs, -side * dz)  # where the great circle meets the horizon
        # panel edges: geometric grading from the lobe width, the jumps, the horizon
        ne = 0
        e = w0
        while e < psi_max and ne < 48:
            edges[ne] = e
            ne += 1
            e *= GRADING
        for ze in z_edges:
            if ze > 0.0:
                ne = _add_crossings(edges, ne, cz, dz, side * ze, psi_max)
        edges[ne] = psi_max
        ne += 1
        edges[:ne].sort()
        a = 0.0
        for m in range(ne):
            c = edges[m]
            h = c - a
            if h > 0.0:
                for k in range(nq):
                    psi = a + h * xs[k]
                    cp = math.cos(psi)
                    sp = math.sin(psi)
                    ox = cp * cx + sp * dx
                    oy = cp * cy + sp * dy
                    oz = cp * cz + sp * dz
                    if side * oz > 0.0:
                        f, _ = eval_pdf(model, P, b, wix, wiy, wiz, ox, oy, oz)
                        total += ws[k] * h * f * abs(oz) * sp
            a = c
    return total * dchi


@njit(cache=True)
def _sampling_space(model, P, b, wix, wiy, wiz, xs, ws):
    probs = lobe_probs(model, P, b, wix, wiy, wiz)
    nq = xs.shape[0]
    r = 0.0
    t = 0.0
    start = 0.0
    for lobe in range(NLOBES):
        pl = probs[lobe]
        if pl > 0.0:
            u0 = start + 0.5 * pl
            rl = 0.0
            tl = 0.0
            for q1 in range(nq):
                for q2 in range(nq):
                    wox, woy, woz, f, pdf = sample(model, P, b, wix, wiy, wiz, u0, xs[q1], xs[q2])
                    if pdf > 0.0:
                        w = ws[q1] * ws[q2] * f * abs(woz) / pdf
                        if woz * wiz > 0.0:
                            rl += w
                        else:
                            tl += w
            r += pl * rl
            t += pl * tl
        start += pl
    return r, t


@njit(cache=True, parallel=True)
def albedo_map(model, P, wi, xs, ws, nchi, xs_s, ws_s, horizon_widths, grazing_cos, refl_out,
               trans_out):
    """Fill ``refl_out, trans_out`` (M, bands) for the incidence directions ``wi`` (M, 3).

    ``xs, ws``: Gauss-Legendre nodes and weights on [0, 1] of the radial panels; ``nchi``:
    azimuth nodes of the direction-space rule; ``xs_s, ws_s``: the sampling-space rule's nodes;
    ``horizon_widths``: the sampling-space rule is used for lobes narrower than
    :data:`NARROW_WIDTH` where ``|wi.z| < horizon_widths * width`` (:data:`HORIZON_WIDTHS` for
    the default grid); ``grazing_cos``: and for every lobe where ``|wi.z| < grazing_cos`` (0:
    never; a coarse direction grid needs it, as it misses up to 3 % of a lobe of width 0.06 rad
    at 89.5 deg).
    """
    m = wi.shape[0]
    nb = P.shape[0]
    for k in prange(m * nb):
        j = k // nb
        b = k % nb
        wix = wi[j, 0]
        wiy = wi[j, 1]
        wiz = wi[j, 2]
        if wiz == 0.0:
            refl_out[j, b] = 0.0
            trans_out[j, b] = 0.0
            continue
        w = lobe_width(model, P, b)
        if (w < SHARP_WIDTH or (w < NARROW_WIDTH and abs(wiz) < horizon_widths * w)
                or abs(wiz) < grazing_cos):
            r, t = _sampling_space(model, P, b, wix, wiy, wiz, xs_s, ws_s)
        else:
            s = 1.0 if wiz > 0.0 else -1.0
            w0 = 0.5 * w
            za, zb = transmission_edges(model, P, b, abs(wiz))
            none = np.array((-1.0, -1.0))
            r = _cap(model, P, b, wix, wiy, wiz, -wix, -wiy, wiz, s, w0, none, nchi, xs, ws)
            t = _cap(model, P, b, wix, wiy, wiz, -wix, -wiy, -wiz, -s, w0,
                     np.array((za, zb)), nchi, xs, ws)
        refl_out[j, b] = r
        trans_out[j, b] = t


def gauss_legendre_01(n):
    """Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w
