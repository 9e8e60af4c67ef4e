"""Bi-Lambertian leaf: diffuse reflectance ``rho`` and diffuse transmittance ``tau``."""

import math

from numba import njit

from ..microfacet import INV_PI, TWO_PI


@njit(cache=True)
def lambertian_lobe_probs(rho, tau):
    """Probability of sampling the reflection lobe (then transmission)."""
    s = rho + tau
    if s > 0.0:
        return rho / s
    return 0.5


@njit(cache=True)
def lambertian_eval_pdf(wix, wiy, wiz, wox, woy, woz, rho, tau):
    """``f = rho/pi`` on the side of ``wi``, ``tau/pi`` on the other; pdf cosine-weighted."""
    if wiz == 0.0 or woz == 0.0:
        return 0.0, 0.0
    pr = lambertian_lobe_probs(rho, tau)
    c = abs(woz) * INV_PI
    if wiz * woz > 0.0:
        return rho * INV_PI, pr * c
    return tau * INV_PI, (1.0 - pr) * c


@njit(cache=True)
def cosine_hemisphere(u1, u2, sign):
    """Cosine-weighted direction on the hemisphere ``sign * z > 0``; pdf ``|z| / pi``."""
    r = math.sqrt(u1)
    phi = TWO_PI * u2
    z = math.sqrt(max(0.0, 1.0 - u1))
    return r * math.cos(phi), r * math.sin(phi), sign * z


@njit(cache=True)
def lambertian_sample(wix, wiy, wiz, u0, u1, u2, rho, tau):
    """Sample reflection with probability ``rho / (rho + tau)``, else transmission."""
    if wiz == 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    side = 1.0 if wiz > 0.0 else -1.0
    if u0 >= lambertian_lobe_probs(rho, tau):
        side = -side
    wox, woy, woz = cosine_hemisphere(u1, u2, side)
    f, pdf = lambertian_eval_pdf(wix, wiy, wiz, wox, woy, woz, rho, tau)
    if pdf <= 0.0:
        return -wix, -wiy, -wiz, 0.0, 0.0
    return wox, woy, woz, f, pdf
