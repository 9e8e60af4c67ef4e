"""Bi-Lambertian leaf: diffuse reflectance per side and one diffuse transmittance.

Parameters ``rho`` (front reflectance: light arriving on the ``+z`` side, ``wi.z > 0``), ``tau``
(transmittance, the same from both sides by reciprocity) and ``rho_back`` (reflectance for light
arriving on the ``-z`` side, ``wi.z < 0``). ``rho_back == rho`` is the classic bi-Lambertian leaf.
"""

import math

from numba import njit

from ..microfacet import INV_PI, TWO_PI


@njit(cache=True)
def lambertian_side_rho(wiz, rho, rho_back):
    """Reflectance of the lit side: ``rho`` when ``wi.z > 0`` (front), else ``rho_back``."""
    if wiz > 0.0:
        return rho
    return rho_back


@njit(cache=True)
def lambertian_reflect_prob(r, tau):
    """Probability of sampling reflection for lit-side reflectance ``r``: ``r / (r + tau)``."""
    s = r + tau
    if s > 0.0:
        return r / s
    return 0.5


@njit(cache=True)
def lambertian_lobe_probs(wiz, rho, tau, rho_back):
    """Probability of sampling the reflection lobe (then transmission) for light on ``wi``'s side."""
    return lambertian_reflect_prob(lambertian_side_rho(wiz, rho, rho_back), tau)


@njit(cache=True)
def lambertian_eval_pdf(wix, wiy, wiz, wox, woy, woz, rho, tau, rho_back):
    """``f = r/pi`` on the side of ``wi`` (``r = rho`` in front, ``rho_back`` behind), ``tau/pi``
    on the other; pdf cosine-weighted. Reciprocal: reflection pairs share one side, hence one ``r``."""
    if wiz == 0.0 or woz == 0.0:
        return 0.0, 0.0
    r = lambertian_side_rho(wiz, rho, rho_back)
    pr = lambertian_reflect_prob(r, tau)
    c = abs(woz) * INV_PI
    if wiz * woz > 0.0:
        return r * INV_PI, pr * c
    return tau * INV_PI, (1.0 - pr) * c


@njit(cache=True)
def cosine_hemisphere(u1, u2, sign):
    """Cosine-weighted direction on the hemisphere ``sign * z > 0``; pdf ``|z| / pi``."""
    r = math.sqrt(u1)
    phi = TWO_PI * u2
    z = math.sqrt(max(0.0, 1.0 - u1))
    return r * math.cos(phi), r * math.sin(phi), sign * z


@njit(cache=True)
def lambertian_sample(wix, wiy, wiz, u0, u1, u2, rho, tau, rho_back):
    """Sample reflection with probability ``r / (r + tau)`` (``r``: the lit side's reflectance),
    else transmission."""
    if wiz == 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    side = 1.0 if wiz > 0.0 else -1.0
    if u0 >= lambertian_lobe_probs(wiz, rho, tau, rho_back):
        side = -side
    wox, woy, woz = cosine_hemisphere(u1, u2, side)
    f, pdf = lambertian_eval_pdf(wix, wiy, wiz, wox, woy, woz, rho, tau, rho_back)
    if pdf <= 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    return wox, woy, woz, f, pdf
