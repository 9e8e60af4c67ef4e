"""The dual-microfacet leaf BTDF (Roth et al. 2021, in the checked form of leaf-bsdf.md).

``f_T(wi, wo) = kL/pi + T f_A^alpha2 f_B^(1-alpha2)`` for light crossing the leaf, with slab A
rough at entry and smooth at exit, slab B smooth at entry and rough at exit, and Beer attenuation
``T = exp(-beta / cos(alpha2 t_d + (1 - alpha2) t_e))``. Light from the back: mirror ``z`` and
swap ``alpha2 <-> 1 - alpha2``, which makes the model reciprocal.

Sampling: diffuse lobe (probability from ``kL`` against an upper estimate of the specular
albedo), else slab A with probability ``alpha2``, else slab B; the pdf is the three-lobe mixture.
"""

import math

from numba import njit

from ..microfacet import (
    INV_PI,
    fresnel_dielectric,
    g2_transmission,
    ggx_d,
    refract,
    refraction_half_vector,
    sample_vndf,
    smith_lambda,
)
from .lambertian import cosine_hemisphere

ETA_MIN = 1.0 + 1e-4
"""Smallest index used: at ``n -> 1`` the lobe collapses to a delta around ``-wi``."""
ALPHA_MIN = 1e-4
"""Smallest roughness used."""


@njit(cache=True)
def _mix(fa, fb, a2):
    """``fa^a2 fb^(1-a2)`` without ``0 * log 0``."""
    if a2 <= 0.0:
        return fb
    if a2 >= 1.0:
        return fa
    if fa <= 0.0 or fb <= 0.0:
        return 0.0
    return math.exp(a2 * math.log(fa) + (1.0 - a2) * math.log(fb))


@njit(cache=True)
def specular_share(wix, wiy, wiz, n, alpha, alpha2, beta):
    """Upper estimate of the specular albedo for light from the front, used to pick lobes.

    ``(1 - F(c; n)) exp(-beta / cos((1 - alpha2) t_e))``: the Beer factor's upper bound times
    the transmittance of the first interface at ``c = min(1, wi.z (1 + Lambda(wi)))``, the
    projected facet area seen from ``wi`` (``wi.z`` for a smooth face; larger for a rough face at
    grazing light, whose facets turn toward it). Overestimating only costs a few wasted samples;
    underestimating would make weights explode at grazing incidence.
    """
    eta = max(n, ETA_MIN)
    s2 = (wix * wix + wiy * wiy) / (eta * eta)
    t_e = math.acos(math.sqrt(max(0.0, 1.0 - s2)))
    lam = smith_lambda(wix, wiy, wiz, max(alpha, ALPHA_MIN))
    c = 1.0 if lam == math.inf else min(1.0, wiz * (1.0 + lam))
    return (1.0 - fresnel_dielectric(c, eta)) * math.exp(-beta / math.cos((1.0 - alpha2) * t_e))


@njit(cache=True)
def dual_btdf_lobe_probs(wix, wiy, wiz, kL, n, alpha, alpha2, beta):
    """``(p_diffuse, p_slab_a, p_slab_b)`` for light from the front (``wi.z > 0``)."""
    tot = kL + specular_share(wix, wiy, wiz, n, alpha, alpha2, beta)
    pd = kL / tot if tot > 0.0 else 1.0
    return pd, (1.0 - pd) * alpha2, (1.0 - pd) * (1.0 - alpha2)


@njit(cache=True)
def slab_a_front(wix, wiy, wiz, wox, woy, woz, eta, alpha):
    """Slab A (rough entry, smooth exit), ``wi.z > 0 > wo.z``.

    Returns ``(f_A, pdf_A, t_d)``: the slab BTDF (1/sr), the solid-angle density of sampling
    ``wo`` by visible normals for ``wi``, refraction in and Snell out, and the internal angle.
    """
    s2o = wox * wox + woy * woy
    dx = wox / eta
    dy = woy / eta
    dz = -math.sqrt(max(0.0, 1.0 - s2o / (eta * eta)))
    adz = -dz
    t_d = math.acos(min(1.0, adz))
    hx, hy, hz, nrm2 = refraction_half_vector(wix, wiy, wiz, dx, dy, dz, 1.0, eta)
    if nrm2 <= 0.0 or adz <= 0.0:
        return 0.0, 0.0, t_d
    wih = wix * hx + wiy * hy + wiz * hz
    dh = dx * hx + dy * hy + dz * hz
    if wih <= 0.0 or dh >= 0.0:
        return 0.0, 0.0, t_d
    d = ggx_d(hx, hy, hz, alpha)
    if d <= 0.0:
        return 0.0, 0.0, t_d
    lam_i = smith_lambda(wix, wiy, wiz, alpha)
    lam_d = smith_lambda(dx, dy, adz, alpha)
    g2 = g2_transmission(lam_i, lam_d)
    t1 = 1.0 - fresnel_dielectric(wih, eta)
    # smooth exit: F from the air-side cosine |wo.z|, equal to F(|d.z|; 1/eta) but well
    # conditioned near the critical angle (and so exactly reciprocal)
    t2 = 1.0 - fresnel_dielectric(abs(woz), eta)
    common = wih * (-dh) * d / (wiz * adz * nrm2)
    f = common * t1 * t2 * g2
    # visible normals G1(wi) (wi.h) D / wi.z, Jacobian eta^2 |d.h| / |wi + eta d|^2 of h in d,
    # and |wo.z| / (eta^2 |d.z|) of d in wo
    pdf = common * abs(woz) / (1.0 + lam_i)
    return f, pdf, t_d


@njit(cache=True)
def slab_b_front(wix, wiy, wiz, wox, woy, woz, eta, alpha):
    """Slab B (smooth entry, rough exit), ``wi.z > 0 > wo.z``.

    Returns ``(f_B, pdf_B, t_e)`` as :func:`slab_a_front`; the sampler refracts ``wi`` into the
    leaf, samples visible normals for the reversed internal direction and refracts out.
    """
    s2i = wix * wix + wiy * wiy
    ux = wix / eta
    uy = wiy / eta
    uz = math.sqrt(max(0.0, 1.0 - s2i / (eta * eta)))
    t_e = math.acos(min(1.0, uz))
    hx, hy, hz, nrm2 = refraction_half_vector(ux, uy, uz, wox, woy, woz, eta, 1.0)
    if nrm2 <= 0.0 or uz <= 0.0:
        return 0.0, 0.0, t_e
    uh = ux * hx + uy * hy + uz * hz
    woh = wox * hx + woy * hy + woz * hz
    if uh <= 0.0 or woh >= 0.0:
        return 0.0, 0.0, t_e
    d = ggx_d(hx, hy, hz, alpha)
    if d <= 0.0:
        return 0.0, 0.0, t_e
    lam_u = smith_lambda(ux, uy, uz, alpha)
    lam_o = smith_lambda(wox, woy, woz, alpha)
    g2 = g2_transmission(lam_u, lam_o)
    t0 = 1.0 - fresnel_dielectric(wiz, eta)
    # rough exit: F from the air-side cosine |wo.h| (see slab A)
    t3 = 1.0 - fresnel_dielectric(-woh, eta)
    common = uh * (-woh) * d / (uz * nrm2)
    f = t0 * t3 * g2 * common / abs(woz)
    # visible normals G1(u) (u.h) D / u.z and the Jacobian |wo.h| / |eta u + wo|^2
    pdf = common / (1.0 + lam_u)
    return f, pdf, t_e


@njit(cache=True)
def attenuation(t_d, t_e, alpha2, beta):
    """Beer factor ``T = exp(-beta / cos(alpha2 t_d + (1 - alpha2) t_e))``."""
    if beta <= 0.0:
        return 1.0
    return math.exp(-beta / math.cos(alpha2 * t_d + (1.0 - alpha2) * t_e))


@njit(cache=True)
def _front_eval_pdf(wix, wiy, wiz, wox, woy, woz, kL, eta, alpha, alpha2, beta):
    fa, pa, t_d = slab_a_front(wix, wiy, wiz, wox, woy, woz, eta, alpha)
    fb, pb, t_e = slab_b_front(wix, wiy, wiz, wox, woy, woz, eta, alpha)
    spec = attenuation(t_d, t_e, alpha2, beta) * _mix(fa, fb, alpha2)
    pd, p_a, p_b = dual_btdf_lobe_probs(wix, wiy, wiz, kL, eta, alpha, alpha2, beta)
    f = kL * INV_PI + spec
    pdf = pd * abs(woz) * INV_PI + p_a * pa + p_b * pb
    return f, pdf


@njit(cache=True)
def dual_btdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, kL, n, alpha, alpha2, beta):
    """``(f, pdf)`` of the dual-microfacet BTDF, either side; zero for reflection.

    ``n`` is clamped to ``>= 1 + 1e-4`` and ``alpha`` to ``>= 1e-4``.
    """
    if wiz * woz >= 0.0:
        return 0.0, 0.0
    eta = max(n, ETA_MIN)
    alpha = max(alpha, ALPHA_MIN)
    if wiz < 0.0:
        return _front_eval_pdf(wix, wiy, -wiz, wox, woy, -woz, kL, eta, alpha, 1.0 - alpha2, beta)
    return _front_eval_pdf(wix, wiy, wiz, wox, woy, woz, kL, eta, alpha, alpha2, beta)


@njit(cache=True)
def _front_sample(wix, wiy, wiz, u0, u1, u2, kL, eta, alpha, alpha2, beta):
    """Sample for ``wi.z > 0``; returns ``(ok, wo)`` with ``wo.z < 0``."""
    pd, p_a, p_b = dual_btdf_lobe_probs(wix, wiy, wiz, kL, eta, alpha, alpha2, beta)
    if u0 < pd:
        wox, woy, woz = cosine_hemisphere(u1, u2, -1.0)
        return woz < 0.0, wox, woy, woz
    if u0 < pd + p_a:
        hx, hy, hz = sample_vndf(wix, wiy, wiz, alpha, u1, u2)
        ok, dx, dy, dz = refract(wix, wiy, wiz, hx, hy, hz, eta)
        if not ok or dz >= 0.0:
            return False, 0.0, 0.0, 0.0
        s2 = eta * eta * (dx * dx + dy * dy)
        if s2 >= 1.0:
            return False, 0.0, 0.0, 0.0
        return True, eta * dx, eta * dy, -math.sqrt(1.0 - s2)
    ux = wix / eta
    uy = wiy / eta
    uz = math.sqrt(max(0.0, 1.0 - (wix * wix + wiy * wiy) / (eta * eta)))
    hx, hy, hz = sample_vndf(ux, uy, uz, alpha, u1, u2)
    ok, wox, woy, woz = refract(ux, uy, uz, hx, hy, hz, 1.0 / eta)
    if not ok or woz >= 0.0:
        return False, 0.0, 0.0, 0.0
    return True, wox, woy, woz


@njit(cache=True)
def dual_btdf_sample(wix, wiy, wiz, u0, u1, u2, kL, n, alpha, alpha2, beta):
    """Sample ``wo`` on the far side of the leaf; returns ``(wo_x, wo_y, wo_z, f, pdf)``."""
    if wiz == 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    eta = max(n, ETA_MIN)
    alpha = max(alpha, ALPHA_MIN)
    if wiz > 0.0:
        ok, wox, woy, woz = _front_sample(wix, wiy, wiz, u0, u1, u2, kL, eta, alpha, alpha2, beta)
    else:
        ok, wox, woy, woz = _front_sample(wix, wiy, -wiz, u0, u1, u2, kL, eta, alpha, 1.0 - alpha2, beta)
        woz = -woz
    if not ok:
        return -wix, -wiy, -wiz, 0.0, 0.0
    f, pdf = dual_btdf_eval_pdf(wix, wiy, wiz, wox, woy, woz, kL, eta, alpha, alpha2, beta)
    if pdf <= 0.0 or not (f < math.inf) or not (pdf < math.inf):
        return -wix, -wiy, -wiz, 0.0, 0.0
    return wox, woy, woz, f, pdf
