"""A single rough dielectric interface (Walter, Marschner, Li, Torrance 2007), for comparison.

``f_t(wi, wo) = |wi.h| |wo.h| / (|wi.z| |wo.z|) n^2 (1 - F(wi.h; n)) D(h) G(wi, wo)
/ (wi.h + n wo.h)^2`` with ``h = -normalize(wi + n wo)`` (oriented to ``h.z > 0``), GGX ``D`` and
Walter's separable Smith ``G = G1(wi) G1(wo)``; light from air (``wi.z > 0``) into the medium of
index ``n`` (``wo.z < 0``), zero otherwise. This is the model the paper's Fig. 10 compares the
dual-microfacet leaf against; unlike the leaf it ends inside the medium.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .base import as_band_param, pair_frames
from .kernels.dual_btdf import ALPHA_MIN, ETA_MIN
from .microfacet import fresnel_dielectric, ggx_d, refraction_half_vector, smith_g1


@njit(cache=True)
def walter_btdf_scalar(wix, wiy, wiz, wox, woy, woz, n, alpha):
    """Walter et al. (2007) eq. 21 with GGX; see the module docstring."""
    if wiz <= 0.0 or woz >= 0.0:
        return 0.0
    eta = max(n, ETA_MIN)
    alpha = max(alpha, ALPHA_MIN)
    hx, hy, hz, nrm2 = refraction_half_vector(wix, wiy, wiz, wox, woy, woz, 1.0, eta)
    if nrm2 <= 0.0:
        return 0.0
    ih = wix * hx + wiy * hy + wiz * hz
    oh = wox * hx + woy * hy + woz * hz
    if ih <= 0.0 or oh >= 0.0:
        return 0.0
    g = smith_g1(wix, wiy, wiz, alpha) * smith_g1(wox, woy, -woz, alpha)
    d = ggx_d(hx, hy, hz, alpha)
    return ih * (-oh) * eta * eta * (1.0 - fresnel_dielectric(ih, eta)) * d * g / (
        wiz * (-woz) * nrm2)


@njit(cache=True, parallel=True)
def _walter_map(wi, wo, n, alpha, out):
    si = 1 if wi.shape[0] > 1 else 0
    so = 1 if wo.shape[0] > 1 else 0
    for k in prange(out.shape[0]):
        i = k * si
        o = k * so
        out[k] = walter_btdf_scalar(wi[i, 0], wi[i, 1], wi[i, 2], wo[o, 0], wo[o, 1], wo[o, 2], n, alpha)


def walter_btdf(wi, wo, n, alpha):
    """BTDF (1/sr) of a single rough interface from air into index ``n`` (Walter et al. 2007).

    ``wi``: (N, 3) or (3,) toward the light, ``wi.z > 0``; ``wo``: (N, 3) or (3,) into the
    medium, ``wo.z < 0``. ``n`` >= 1 and ``alpha`` > 0 are scalars. Returns (N,).
    """
    nn = float(as_band_param("n", n, 1.0, 10.0)[0])
    aa = float(as_band_param("alpha", alpha, 0.0, 100.0, lo_open=True)[0])
    a, b, m = pair_frames(wi, wo)
    out = np.empty(m)
    _walter_map(a, b, nn, aa, out)
    return out
