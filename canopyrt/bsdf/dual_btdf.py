"""The fitted leaf BTDF: Lambertian plus the dual-microfacet specular term of Roth et al. (2021)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .base import BSDF, band_table, pair_frames
from .kernels import dispatch
from .kernels.dual_btdf import ALPHA_MIN, ETA_MIN, attenuation, slab_a_front, slab_b_front


@njit(cache=True, parallel=True)
def _slab_map(P, wi, wo, fa_out, fb_out, t_out):
    n = fa_out.shape[0]
    nb = P.shape[0]
    si = 1 if wi.shape[0] > 1 else 0
    so = 1 if wo.shape[0] > 1 else 0
    for k in prange(n):
        wix, wiy, wiz = wi[k * si, 0], wi[k * si, 1], wi[k * si, 2]
        wox, woy, woz = wo[k * so, 0], wo[k * so, 1], wo[k * so, 2]
        for b in range(nb):
            fa_out[k, b] = 0.0
            fb_out[k, b] = 0.0
            t_out[k, b] = 0.0
            if wiz * woz >= 0.0:
                continue
            eta = max(P[b, 1], ETA_MIN)
            alpha = max(P[b, 2], ALPHA_MIN)
            back = wiz < 0.0
            zi = -wiz if back else wiz
            zo = -woz if back else woz
            a2 = 1.0 - P[b, 3] if back else P[b, 3]
            fa, _, t_d = slab_a_front(wix, wiy, zi, wox, woy, zo, eta, alpha)
            fb, _, t_e = slab_b_front(wix, wiy, zi, wox, woy, zo, eta, alpha)
            t_out[k, b] = attenuation(t_d, t_e, a2, P[b, 4])
            if back:
                # seen from the back, the slab rough on the front face is the one of rough exit
                fa, fb = fb, fa
            fa_out[k, b] = fa
            fb_out[k, b] = fb


class DualMicrofacetBTDF(BSDF):
    """The dual-microfacet leaf BTDF (``canopyrt/bsdf/leaf-bsdf.md``), transmission only.

    ``f_T = kL/pi + T f_A^alpha2 f_B^(1 - alpha2)``

    * ``kL``: Lambertian transmittance coefficient (0..1),
    * ``n``: refractive index of the leaf (>= 1; values below 1 + 1e-4 are used as 1 + 1e-4,
      where the specular lobe has become a delta around the straight-through direction),
    * ``alpha``: GGX roughness of the rough face (> 0; below 1e-4 used as 1e-4),
    * ``alpha2``: weight of the slab rough on the front face (0..1),
    * ``beta``: optical depth of the Beer attenuation ``T`` (>= 0).

    Parameters are scalars or arrays over bands (e.g. a fitted spectrum). Light from the back is
    the mirror image with ``alpha2 <-> 1 - alpha2``, which makes the model reciprocal.

    Parameters that transmit more light than arrives (directional transmittance above 1 at some
    incidence, on either side, in some band: e.g. ``kL`` near 1 with a clear specular lobe) are
    refused with a ``ValueError`` naming the band, the angle and the parameters.
    ``check=False`` skips that test (for parts of a :class:`~canopyrt.bsdf.Leaf`, which checks
    the whole leaf, and so each part, itself).
    """

    _model = dispatch.BTDF

    def __init__(self, kL, n, alpha, alpha2, beta, *, check=True):
        self._P, self._scalar = band_table(
            ("kL", kL, 0.0, 1.0, False), ("n", n, 1.0, 10.0, False),
            ("alpha", alpha, 0.0, 100.0, True), ("alpha2", alpha2, 0.0, 1.0, False),
            ("beta", beta, 0.0, 1e6, False))
        if check:
            p = self._P
            self._refuse_albedo_above_one(
                ("front", "back"), "BTDF",
                lambda b: (f"kL={p[b, 0]:.6g} n={p[b, 1]:.6g} alpha={p[b, 2]:.6g} "
                           f"alpha2={p[b, 3]:.6g} beta={p[b, 4]:.6g}"),
                "Lower kL (or raise beta) so that the leaf absorbs something.")

    def _get(self, k):
        return float(self._P[0, k]) if self._scalar else self._P[:, k].copy()

    kL = property(lambda self: self._get(0), doc="Lambertian coefficient per band.")
    n = property(lambda self: self._get(1), doc="Refractive index per band.")
    alpha = property(lambda self: self._get(2), doc="Roughness per band.")
    alpha2 = property(lambda self: self._get(3), doc="Weight of the front-rough slab per band.")
    beta = property(lambda self: self._get(4), doc="Optical depth per band.")

    def slab_terms(self, wi, wo):
        """``(f_A, f_B, T)``: the two slab BTDFs (1/sr) and the Beer factor.

        ``f_A`` belongs to the slab rough on the front face (weight ``alpha2``), ``f_B`` to the
        slab rough on the back face, for light from either side, so that always
        ``eval = kL/pi + T f_A^alpha2 f_B^(1 - alpha2)``. Zero for reflection geometry.
        """
        a, b, n = pair_frames(wi, wo)
        fa = np.empty((n, self.bands))
        fb = np.empty((n, self.bands))
        t = np.empty((n, self.bands))
        _slab_map(self._P, a, b, fa, fb, t)
        return self._shape(fa), self._shape(fb), self._shape(t)

    def slab_a(self, wi, wo):
        """BTDF (1/sr) of the slab rough on the front face, smooth on the back."""
        return self.slab_terms(wi, wo)[0]

    def slab_b(self, wi, wo):
        """BTDF (1/sr) of the slab smooth on the front face, rough on the back."""
        return self.slab_terms(wi, wo)[1]

    def dht(self, theta_i_deg, side="front"):
        """Directional-hemispherical transmittance (paper eq. 4) at incidence ``theta_i_deg``
        (degrees, scalar or array), light on ``side``; by deterministic quadrature."""
        return self.transmittance(theta_i_deg, side)

    def specular_fraction(self, theta_i_deg, side="front"):
        """``DHT_spec / (DHT_spec + kL)`` (paper eq. 32) at incidence ``theta_i_deg``."""
        dht = np.asarray(self.dht(theta_i_deg, side), dtype=np.float64)
        kl = self.kL
        spec = np.clip(dht - kl, 0.0, None)
        den = spec + kl
        out = np.divide(spec, den, out=np.zeros_like(spec), where=den > 0)
        return float(out) if out.ndim == 0 else out

    def __repr__(self):
        return (f"DualMicrofacetBTDF(kL={self.kL!r}, n={self.n!r}, alpha={self.alpha!r}, "
                f"alpha2={self.alpha2!r}, beta={self.beta!r})")
