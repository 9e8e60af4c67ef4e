"""Leaf reflection: Lambertian + GGX specular lobe (Bousquet et al. 2005 form).

``f_R = kd/pi + ks F(wi.h; n) D(h) G2r(wi, wo) / (4 |wi.z| |wo.z|)``, ``h = normalize(wi + wo)``,
reflection only (``wi.z * wo.z > 0``); light from the back is the mirror image.

The GGX surface has roughness ``ax`` along the frame's ``x`` axis and ``ay`` along ``y``
(a leaf's midrib and across it); ``ax == ay`` is the isotropic lobe, computed by the isotropic
functions (the anisotropic ones agree with them to rounding, not bit for bit).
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
def brdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, kd, ks, n, ax, ay):
    """``(f, pdf)`` of the microfacet BRDF; zero for transmission or tangent directions."""
    if wiz * woz <= 0.0:
        return 0.0, 0.0
    if wiz < 0.0:
        wiz = -wiz
        woz = -woz
    pd = brdf_lobe_probs(wiz, kd, ks, n)
    f = kd * INV_PI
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
            if ax == ay:
                d = ggx_d(hx, hy, hz, ax)
                lam_i = smith_lambda(wix, wiy, wiz, ax)
                lam_o = smith_lambda(wox, woy, woz, ax)
            else:
                d = ggx_d_aniso(hx, hy, hz, ax, ay)
                lam_i = smith_lambda_aniso(wix, wiy, wiz, ax, ay)
                lam_o = smith_lambda_aniso(wox, woy, woz, ax, ay)
            f += ks * fresnel_dielectric(c, n) * d * g2_reflection(lam_i, lam_o) / (4.0 * wiz * woz)
            # visible-normal density G1(wi) (wi.h) D / wi.z, times the reflection Jacobian 1/(4 wo.h)
            pdf += (1.0 - pd) * d / ((1.0 + lam_i) * 4.0 * wiz)
    return f, pdf


@njit(cache=True)
def brdf_sample(wix, wiy, wiz, u0, u1, u2, kd, ks, n, ax, ay):
    """Diffuse lobe by cosine sampling, specular lobe by visible normals and mirror reflection."""
    if wiz == 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    side = 1.0 if wiz > 0.0 else -1.0
    az = abs(wiz)
    if u0 < brdf_lobe_probs(az, kd, ks, n):
        wox, woy, woz = cosine_hemisphere(u1, u2, side)
    else:
        if ax == ay:
            hx, hy, hz = sample_vndf(wix, wiy, az, ax, u1, u2)
        else:
            hx, hy, hz = sample_vndf_aniso(wix, wiy, az, ax, ay, u1, u2)
        wox, woy, woz = reflect(wix, wiy, az, hx, hy, hz)
        if woz <= 0.0:
            return -wix, -wiy, -wiz, 0.0, 0.0
        woz *= side
    f, pdf = brdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, kd, ks, n, ax, ay)
    if pdf <= 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    return wox, woy, woz, f, pdf
