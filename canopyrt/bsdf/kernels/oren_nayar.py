"""Oren and Nayar's rough diffuse factor (the "qualitative" model, Oren & Nayar 1994, SIGGRAPH).

A surface of V-shaped Lambertian grooves whose slopes have the standard deviation ``sigma``
(radians) reflects ``kd / pi * factor(wi, wo; sigma)`` with::

    factor = A + B max(0, cos(phi_i - phi_o)) sin(a) tan(b),   a = max(theta_i, theta_o),
                                                              b = min(theta_i, theta_o)
    A = 1 - 0.5 s / (s + 0.33),  B = 0.45 s / (s + 0.09),  s = sigma^2

Invariants: the factor is 1 at ``sigma = 0`` (the Lambertian surface, bit for bit); it is
symmetric in ``wi`` and ``wo`` (reciprocal); it is >= A > 0.5, and it grows toward the source
at grazing angles (back-scattering), which a Lambertian term cannot do. Its directional albedo
is ``A`` at normal incidence and at most about ``1.015`` (``sigma`` near 0.2 at grazing incidence),
so ``kd`` must stay a little below 1 for a white surface; the BSDF classes check the albedo.

Directions are unit vectors in the surface frame, both on the ``+z`` side (callers flip).
"""

import math

from numba import njit


@njit(cache=True)
def oren_nayar_ab(sigma):
    """``(A, B)`` of roughness ``sigma`` (radians, >= 0)."""
    s = sigma * sigma
    return 1.0 - 0.5 * s / (s + 0.33), 0.45 * s / (s + 0.09)


@njit(cache=True)
def oren_nayar_ab_slope(sigma):
    """``(dA/dsigma, dB/dsigma)``."""
    s = sigma * sigma
    return -0.33 * sigma / ((s + 0.33) * (s + 0.33)), 0.081 * sigma / ((s + 0.09) * (s + 0.09))


@njit(cache=True)
def oren_nayar_groove(wix, wiy, wiz, wox, woy, woz):
    """The geometric part ``max(0, cos dphi) sin(a) tan(b)`` of the factor; ``wiz, woz > 0``."""
    si = math.sqrt(wix * wix + wiy * wiy)
    so = math.sqrt(wox * wox + woy * woy)
    if si * so <= 0.0:              # a direction along the normal: no azimuth, no groove term
        return 0.0
    c = (wix * wox + wiy * woy) / (si * so)
    if c <= 0.0:
        return 0.0
    # sin of the larger zenith times tan of the smaller: the smaller zenith has the larger cos
    if wiz >= woz:
        return c * so * (si / wiz)
    return c * si * (so / woz)


@njit(cache=True)
def oren_nayar_factor(wix, wiy, wiz, wox, woy, woz, sigma):
    """The factor multiplying ``kd / pi`` (see the module docstring); ``wiz, woz > 0``."""
    if sigma <= 0.0:
        return 1.0
    a, b = oren_nayar_ab(sigma)
    return a + b * oren_nayar_groove(wix, wiy, wiz, wox, woy, woz)
