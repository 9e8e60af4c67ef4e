"""Model dispatch and the array loops behind the Python classes.

A model is an integer id and a per-band parameter table ``P`` of shape ``(bands, k)``; the
loops run in parallel over directions (``prange``). The tracer dispatches materials the same way.
"""

from numba import njit, prange

from .brdf import brdf_eval_pdf, brdf_lobes, brdf_sample
from .dual_btdf import dual_btdf_eval_pdf, dual_btdf_lobe_probs, dual_btdf_sample
from .lambertian import lambertian_eval_pdf, lambertian_lobe_probs, lambertian_sample
from .leaf import leaf_eval_pdf, leaf_lobe_probs, leaf_sample

LAMBERTIAN = 0  # P row: rho (front), tau, rho_back
BRDF = 1  # P row: kd, ks, n, alpha_x, alpha_y, sigma, alpha_b, w_b, masking
BTDF = 2  # P row: kL, n, alpha, alpha2, beta
LEAF = 3  # P row: see kernels.leaf
NLOBES = 6
"""Lobes of the widest model (the leaf: three reflection lobes, three transmission lobes)."""


@njit(cache=True)
def eval_pdf(model, P, b, wix, wiy, wiz, wox, woy, woz):
    """``(f, pdf)`` of band ``b`` of a model."""
    if model == LAMBERTIAN:
        return lambertian_eval_pdf(wix, wiy, wiz, wox, woy, woz, P[b, 0], P[b, 1], P[b, 2])
    if model == BRDF:
        return brdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, P[b, 0], P[b, 1], P[b, 2], P[b, 3], P[b, 4],
                             P[b, 5], P[b, 6], P[b, 7], P[b, 8])
    if model == BTDF:
        return dual_btdf_eval_pdf(wix, wiy, wiz, wox, woy, woz,
                                  P[b, 0], P[b, 1], P[b, 2], P[b, 3], P[b, 4])
    return leaf_eval_pdf(wix, wiy, wiz, wox, woy, woz, P[b])


@njit(cache=True)
def sample(model, P, b, wix, wiy, wiz, u0, u1, u2):
    """``(wo_x, wo_y, wo_z, f, pdf)`` of band ``b`` of a model."""
    if model == LAMBERTIAN:
        return lambertian_sample(wix, wiy, wiz, u0, u1, u2, P[b, 0], P[b, 1], P[b, 2])
    if model == BRDF:
        return brdf_sample(wix, wiy, wiz, u0, u1, u2, P[b, 0], P[b, 1], P[b, 2], P[b, 3], P[b, 4],
                           P[b, 5], P[b, 6], P[b, 7], P[b, 8])
    if model == BTDF:
        return dual_btdf_sample(wix, wiy, wiz, u0, u1, u2,
                                P[b, 0], P[b, 1], P[b, 2], P[b, 3], P[b, 4])
    return leaf_sample(wix, wiy, wiz, u0, u1, u2, P[b])


@njit(cache=True)
def lobe_probs(model, P, b, wix, wiy, wiz):
    """The probabilities with which ``sample`` picks its lobes, in the order ``u0`` selects
    them, padded to :data:`NLOBES`."""
    if model == LAMBERTIAN:
        pr = lambertian_lobe_probs(wiz, P[b, 0], P[b, 1], P[b, 2])
        return pr, 1.0 - pr, 0.0, 0.0, 0.0, 0.0
    if model == BRDF:
        pd, pa, pb = brdf_lobes(abs(wiz), P[b, 0], P[b, 1], P[b, 2], P[b, 7])
        return pd, pa, pb, 0.0, 0.0, 0.0
    if model == BTDF:
        if wiz > 0.0:
            pd, pa, pb = dual_btdf_lobe_probs(wix, wiy, wiz, P[b, 0], P[b, 1], P[b, 2], P[b, 3], P[b, 4])
        else:
            pd, pa, pb = dual_btdf_lobe_probs(wix, wiy, -wiz, P[b, 0], P[b, 1], P[b, 2],
                                              1.0 - P[b, 3], P[b, 4])
        return pd, pa, pb, 0.0, 0.0, 0.0
    return leaf_lobe_probs(wix, wiy, wiz, P[b])


@njit(cache=True, parallel=True)
def eval_map(model, P, wi, wo, f_out, pdf_out):
    """Fill ``f_out, pdf_out`` (N, bands); ``wi`` and ``wo`` have N rows or one (broadcast)."""
    n = f_out.shape[0]
    nb = P.shape[0]
    si = 1 if wi.shape[0] > 1 else 0
    so = 1 if wo.shape[0] > 1 else 0
    for k in prange(n):
        i = k * si
        o = k * so
        for b in range(nb):
            f, p = eval_pdf(model, P, b, wi[i, 0], wi[i, 1], wi[i, 2], wo[o, 0], wo[o, 1], wo[o, 2])
            f_out[k, b] = f
            pdf_out[k, b] = p


@njit(cache=True, parallel=True)
def sample_map(model, P, hero, wi, u, wo_out, w_out, pdf_out):
    """Sample directions for all bands at once; every band gets the weight ``f_b |wo.z| / pdf``.

    ``hero >= 0``: that band's lobes pick the direction and ``pdf`` is its pdf (unbiased for band
    ``b`` only where the hero's pdf covers ``f_b``). ``hero < 0``: hero-wavelength sampling
    (Wilkie et al. 2014): each sample picks its hero band uniformly (``u0`` is split between
    that choice and the lobe choice) and ``pdf`` is the band-averaged pdf, unbiased for every
    band wherever any band can sample.
    """
    n = u.shape[0]
    nb = P.shape[0]
    si = 1 if wi.shape[0] > 1 else 0
    for k in prange(n):
        i = k * si
        wix = wi[i, 0]
        wiy = wi[i, 1]
        wiz = wi[i, 2]
        u0 = u[k, 0]
        h = hero
        if h < 0:
            h = min(int(u0 * nb), nb - 1)
            u0 = min(u0 * nb - h, 1.0 - 1e-16)
        wox, woy, woz, f, pdf = sample(model, P, h, wix, wiy, wiz, u0, u[k, 1], u[k, 2])
        wo_out[k, 0] = wox
        wo_out[k, 1] = woy
        wo_out[k, 2] = woz
        if pdf > 0.0 and hero < 0 and nb > 1:
            tot = 0.0
            for b in range(nb):
                fb, pb = eval_pdf(model, P, b, wix, wiy, wiz, wox, woy, woz)
                w_out[k, b] = fb * abs(woz)
                tot += pb
            pdf = tot / nb
            for b in range(nb):
                w_out[k, b] = w_out[k, b] / pdf
        else:
            for b in range(nb):
                if pdf <= 0.0:
                    w_out[k, b] = 0.0
                elif b == h:
                    w_out[k, b] = f * abs(woz) / pdf
                else:
                    fb, _ = eval_pdf(model, P, b, wix, wiy, wiz, wox, woy, woz)
                    w_out[k, b] = fb * abs(woz) / pdf
        pdf_out[k] = pdf
