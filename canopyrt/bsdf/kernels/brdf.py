"""Leaf reflection: a rough diffuse term + two GGX specular lobes (Bousquet et al. 2005 form).

``f_R = kd/pi ON(wi, wo; sigma) + ks F(wi.h; n) [(1 - wb) D_a G2_a + wb D_b G2_b] / (4 |wi.z| |wo.z|)``,
``h = normalize(wi + wo)``, reflection only (``wi.z * wo.z > 0``); light from the back is the
mirror image.

Invariant: ``f_R`` is reciprocal and its albedo is at most the one-lobe GGX surface's plus the
diffuse term's; ``masking = 1`` and ``wb = 0`` give the plain model bit for bit.

* ``ON`` is Oren and Nayar's factor (:mod:`.oren_nayar`), exactly 1 at ``sigma = 0``;
* lobe ``a`` is a GGX surface of roughness ``ax`` along the frame's ``x`` axis and ``ay`` along
  ``y`` (a leaf's midrib and across it); ``ax == ay`` is the isotropic lobe, computed by the
  isotropic functions (the anisotropic ones agree with them to rounding, not bit for bit);
* lobe ``b`` is an isotropic GGX surface of roughness ``ab`` holding the share ``wb`` (0..1) of
  the specular term, both lobes under the same Fresnel factor: a broad sheen beside a sharp
  glint, or the reverse. ``wb = 0`` is the one-lobe model, bit for bit;
* ``masking`` (``>= 1``) is the roughness of what masks and shadows the glinting facets, as a
  multiple of theirs: each lobe's ``G2`` is Smith's of the roughnesses ``masking * (ax, ay)``
  (``masking * ab``). Coarser structures than the facets (hairs, the epidermal cells' relief)
  hide more of them toward grazing, which pulls the glint back from grazing views. ``G2`` only
  falls as the roughness grows and stays symmetric in ``wi, wo``, so the lobe stays reciprocal
  and reflects no more than the plain one (``masking = 1``, bit for bit). Sampling is unchanged
  (the facets' visible normals), so the pdf does not depend on it.

Sampling picks the diffuse term with the probability of :func:`brdf_lobe_probs`, then lobe ``a``
or ``b`` in the proportions ``1 - wb : wb``; :func:`brdf_lobes` gives those three probabilities
in the order in which ``u0`` selects them.
"""

import math

from numba import njit

from ..microfacet import (
    INV_PI,
    fresnel_dielectric,
    g2_reflection,
    ggx_d,
    ggx_d_aniso,
    reflect,
    sample_vndf,
    sample_vndf_aniso,
    smith_lambda,
    smith_lambda_aniso,
)
from .lambertian import cosine_hemisphere
from .oren_nayar import oren_nayar_factor


@njit(cache=True)
def brdf_lobe_probs(wiz, kd, ks, n):
    """Probability of sampling the diffuse lobe; the specular one gets the rest.

    The specular share is estimated by ``ks F(|wi.z|; n)``, the lobe's albedo at a flat facet.
    """
    s = ks * fresnel_dielectric(abs(wiz), n)
    t = kd + s
    if t > 0.0:
        return kd / t
    return 1.0


@njit(cache=True)
def brdf_lobes(wiz, kd, ks, n, wb):
    """``(diffuse, lobe a, lobe b)``: the probabilities with which :func:`brdf_sample` picks its
    lobes, in the order ``u0`` selects them."""
    pd = brdf_lobe_probs(wiz, kd, ks, n)
    ps = 1.0 - pd
    return pd, ps * (1.0 - wb), ps * wb


@njit(cache=True)
def _ggx_terms(wix, wiy, wiz, wox, woy, woz, hx, hy, hz, ax, ay):
    """``(D(h), Lambda(wi), Lambda(wo))`` of a GGX surface (isotropic when ``ax == ay``)."""
    if ax == ay:
        return (ggx_d(hx, hy, hz, ax), smith_lambda(wix, wiy, wiz, ax),
                smith_lambda(wox, woy, woz, ax))
    return (ggx_d_aniso(hx, hy, hz, ax, ay), smith_lambda_aniso(wix, wiy, wiz, ax, ay),
            smith_lambda_aniso(wox, woy, woz, ax, ay))


@njit(cache=True)
def _lobe(wix, wiy, wiz, wox, woy, woz, hx, hy, hz, ax, ay, masking):
    """``(D, G2, Lambda(wi))`` of a lobe: ``G2`` of the masking roughnesses ``masking * (ax,
    ay)``, ``Lambda(wi)`` of the facets' own (their visible normals are what is sampled)."""
    d, lam_i, lam_o = _ggx_terms(wix, wiy, wiz, wox, woy, woz, hx, hy, hz, ax, ay)
    if masking == 1.0:
        return d, g2_reflection(lam_i, lam_o), lam_i
    mx, my = masking * ax, masking * ay
    if mx == my:
        mi, mo = smith_lambda(wix, wiy, wiz, mx), smith_lambda(wox, woy, woz, mx)
    else:
        mi, mo = smith_lambda_aniso(wix, wiy, wiz, mx, my), smith_lambda_aniso(wox, woy, woz, mx, my)
    return d, g2_reflection(mi, mo), lam_i


@njit(cache=True)
def brdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, kd, ks, n, ax, ay, sigma, ab, wb, masking):
    """``(f, pdf)`` of the leaf BRDF; zero for transmission or tangent directions."""
    if wiz * woz <= 0.0:
        return 0.0, 0.0
    if wiz < 0.0:
        wiz = -wiz
        woz = -woz
    pd = brdf_lobe_probs(wiz, kd, ks, n)
    f = kd * INV_PI
    if sigma > 0.0:
        f *= oren_nayar_factor(wix, wiy, wiz, wox, woy, woz, sigma)
    pdf = pd * woz * INV_PI
    if ks > 0.0:
        hx = wix + wox
        hy = wiy + woy
        hz = wiz + woz
        inv = 1.0 / math.sqrt(hx * hx + hy * hy + hz * hz)
        hx *= inv
        hy *= inv
        hz *= inv
        c = wix * hx + wiy * hy + wiz * hz
        if c > 0.0:
            fr = fresnel_dielectric(c, n)
            # visible-normal density G1(wi) (wi.h) D / wi.z, times the reflection Jacobian 1/(4 wo.h)
            if wb < 1.0:
                d, g2, lam_i = _lobe(wix, wiy, wiz, wox, woy, woz, hx, hy, hz, ax, ay, masking)
                da = (1.0 - wb) * d                 # exactly d when wb = 0
                f += ks * fr * da * g2 / (4.0 * wiz * woz)
                pdf += (1.0 - pd) * da / ((1.0 + lam_i) * 4.0 * wiz)
            if wb > 0.0:
                d, g2, lam_i = _lobe(wix, wiy, wiz, wox, woy, woz, hx, hy, hz, ab, ab, masking)
                db = wb * d
                f += ks * fr * db * g2 / (4.0 * wiz * woz)
                pdf += (1.0 - pd) * db / ((1.0 + lam_i) * 4.0 * wiz)
    return f, pdf


@njit(cache=True)
def brdf_sample(wix, wiy, wiz, u0, u1, u2, kd, ks, n, ax, ay, sigma, ab, wb, masking):
    """Diffuse term by cosine sampling, a specular lobe by its visible normals and mirror
    reflection; ``u0`` picks the lobe (:func:`brdf_lobes`)."""
    if wiz == 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    side = 1.0 if wiz > 0.0 else -1.0
    az = abs(wiz)
    pd = brdf_lobe_probs(az, kd, ks, n)
    if u0 < pd:
        wox, woy, woz = cosine_hemisphere(u1, u2, side)
    else:
        if wb > 0.0 and u0 - pd >= (1.0 - pd) * (1.0 - wb):
            hx, hy, hz = sample_vndf(wix, wiy, az, ab, u1, u2)
        elif ax == ay:
            hx, hy, hz = sample_vndf(wix, wiy, az, ax, u1, u2)
        else:
            hx, hy, hz = sample_vndf_aniso(wix, wiy, az, ax, ay, u1, u2)
        wox, woy, woz = reflect(wix, wiy, az, hx, hy, hz)
        if woz <= 0.0:
            return -wix, -wiy, -wiz, 0.0, 0.0
        woz *= side
    f, pdf = brdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, kd, ks, n, ax, ay, sigma, ab, wb, masking)
    if pdf <= 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    return wox, woy, woz, f, pdf
