"""A two-sided leaf: one reflection model per side and a transmission model, as numba kernels.

Parameters come as one float64 row ``p`` of length :data:`LEAF_NPARAM` (per band)::

    p[0:9]   front BRDF  kd, ks, n, alpha_x, alpha_y, sigma, alpha_b, w_b, masking  (light on the +z side)
    p[9:18]  back BRDF   kd, ks, n, alpha_x, alpha_y, sigma, alpha_b, w_b, masking
    p[18:23] BTDF        kL, n, alpha, alpha2, beta
    p[23]    1 when the BTDF has its specular (dual-microfacet) part, 0 for diffuse only

(the BRDF columns are those of :func:`.brdf.brdf_eval_pdf`). A Lambertian side is ``ks = 0,
sigma = 0``; a Lambertian transmittance ``tau`` is ``kL = tau`` with the flag ``p[23] = 0``.
"""

import math

from numba import njit

from ..microfacet import fresnel_dielectric
from .brdf import brdf_eval_pdf, brdf_lobes, brdf_sample
from .dual_btdf import dual_btdf_eval_pdf, dual_btdf_lobe_probs, dual_btdf_sample, specular_share

SIDE_NPARAM = 9
"""Columns of one side's BRDF."""
FRONT, BACK, BTDF_AT, BTDF_SPECULAR = 0, SIDE_NPARAM, 2 * SIDE_NPARAM, 2 * SIDE_NPARAM + 5
"""Where the front and back BRDFs, the BTDF and its specular flag start in a row."""
LEAF_NPARAM = BTDF_SPECULAR + 1


@njit(cache=True)
def _side(p, wiz):
    o = FRONT if wiz > 0.0 else BACK
    return p[o], p[o + 1], p[o + 2], p[o + 3], p[o + 4], p[o + 5], p[o + 6], p[o + 7], p[o + 8]


@njit(cache=True)
def _btdf(p):
    """The BTDF's ``(kL, n, alpha, alpha2, beta)``."""
    o = BTDF_AT
    return p[o], p[o + 1], p[o + 2], p[o + 3], p[o + 4]


@njit(cache=True)
def leaf_reflect_prob(wix, wiy, wiz, p):
    """Probability of sampling reflection: reflection against transmission albedo estimates."""
    kd, ks, nr, _, _, _, _, _, _ = _side(p, wiz)
    r = kd + ks * fresnel_dielectric(abs(wiz), nr)
    t = p[BTDF_AT]
    if p[BTDF_SPECULAR] > 0.0:
        a2 = p[BTDF_AT + 3] if wiz > 0.0 else 1.0 - p[BTDF_AT + 3]
        t += specular_share(wix, wiy, abs(wiz), p[BTDF_AT + 1], p[BTDF_AT + 2], a2, p[BTDF_AT + 4])
    tot = r + t
    if tot > 0.0:
        return r / tot
    return 0.5


@njit(cache=True)
def _btdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, p):
    if p[BTDF_SPECULAR] > 0.0:
        kl, nt, at, a2, beta = _btdf(p)
        return dual_btdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, kl, nt, at, a2, beta)
    # diffuse transmission only: the dual model with its specular part switched off
    if wiz * woz >= 0.0:
        return 0.0, 0.0
    return p[BTDF_AT] / math.pi, abs(woz) / math.pi


@njit(cache=True)
def leaf_eval_pdf(wix, wiy, wiz, wox, woy, woz, p):
    """``(f, pdf)`` of the leaf: BRDF of the lit side for reflection, BTDF for transmission."""
    if wiz == 0.0 or woz == 0.0:
        return 0.0, 0.0
    pr = leaf_reflect_prob(wix, wiy, wiz, p)
    if wiz * woz > 0.0:
        kd, ks, nr, ax, ay, sg, ab, wb, mk = _side(p, wiz)
        f, pdf = brdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, kd, ks, nr, ax, ay, sg, ab, wb, mk)
        return f, pr * pdf
    f, pdf = _btdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, p)
    return f, (1.0 - pr) * pdf


@njit(cache=True)
def leaf_lobe_probs(wix, wiy, wiz, p):
    """Six lobe probabilities in sampling order: reflection diffuse, reflection lobe a,
    reflection lobe b, transmission diffuse, slab A, slab B."""
    pr = leaf_reflect_prob(wix, wiy, wiz, p)
    kd, ks, nr, _, _, _, _, wb, _ = _side(p, wiz)
    prd, pra, prb = brdf_lobes(abs(wiz), kd, ks, nr, wb)
    if p[BTDF_SPECULAR] > 0.0:
        kl, nt, at, a2, beta = _btdf(p)
        if wiz > 0.0:
            pd, pa, pb = dual_btdf_lobe_probs(wix, wiy, wiz, kl, nt, at, a2, beta)
        else:
            pd, pa, pb = dual_btdf_lobe_probs(wix, wiy, -wiz, kl, nt, at, 1.0 - a2, beta)
    else:
        pd, pa, pb = 1.0, 0.0, 0.0
    pt = 1.0 - pr
    return pr * prd, pr * pra, pr * prb, pt * pd, pt * pa, pt * pb


@njit(cache=True)
def leaf_sample(wix, wiy, wiz, u0, u1, u2, p):
    """Sample reflection or transmission; returns ``(wo_x, wo_y, wo_z, f, pdf)``."""
    if wiz == 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    pr = leaf_reflect_prob(wix, wiy, wiz, p)
    if u0 < pr:
        kd, ks, nr, ax, ay, sg, ab, wb, mk = _side(p, wiz)
        wox, woy, woz, f, pdf = brdf_sample(wix, wiy, wiz, u0 / pr, u1, u2, kd, ks, nr, ax, ay, sg, ab, wb, mk)
        return wox, woy, woz, f, pr * pdf
    v0 = (u0 - pr) / (1.0 - pr)
    if p[BTDF_SPECULAR] > 0.0:
        kl, nt, at, a2, beta = _btdf(p)
        wox, woy, woz, f, pdf = dual_btdf_sample(wix, wiy, wiz, v0, u1, u2, kl, nt, at, a2, beta)
        return wox, woy, woz, f, (1.0 - pr) * pdf
    r = math.sqrt(u1)
    phi = 2.0 * math.pi * u2
    woz = -math.sqrt(max(0.0, 1.0 - u1))
    if wiz < 0.0:
        woz = -woz
    if woz == 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    return r * math.cos(phi), r * math.sin(phi), woz, p[BTDF_AT] / math.pi, (1.0 - pr) * abs(woz) / math.pi
