"""Leaf reflection: a Lambertian base plus a GGX specular lobe (Bousquet et al. 2005 form)."""

from __future__ import annotations

from .base import BSDF, band_table
from .kernels import dispatch
from .kernels.dual_btdf import ALPHA_MIN


class MicrofacetBRDF(BSDF):
    """``f_R = kd/pi + ks F(wi.h; n) D(h) G2(wi, wo) / (4 |wi.z| |wo.z|)``, reflection only.

    ``kd``: diffuse reflectance (0..1); ``ks``: specular scale (0..1); ``n``: refractive index of
    the leaf surface for the Fresnel term (>= 1); ``alpha``: GGX roughness (> 0, values below
    1e-4 are used as 1e-4). The same lobe answers light from either side (mirror image).
    """

    _model = dispatch.BRDF

    def __init__(self, kd, ks, n=1.5, alpha=0.3, *, check=True):
        self._P, self._scalar = band_table(
            ("kd", kd, 0.0, 1.0, False), ("ks", ks, 0.0, 1.0, False),
            ("n", n, 1.0, 10.0, False), ("alpha", alpha, 0.0, 100.0, True))
        self._P[:, 3] = self._P[:, 3].clip(min=ALPHA_MIN)
        if check:   # the back is the mirror image: one side tells
            p = self._P
            self._refuse_albedo_above_one(
                ("front",), "BRDF",
                lambda b: f"kd={p[b, 0]:.6g} ks={p[b, 1]:.6g} n={p[b, 2]:.6g} alpha={p[b, 3]:.6g}",
                "Lower kd or ks so that the surface absorbs something.")

    def _get(self, k):
        return float(self._P[0, k]) if self._scalar else self._P[:, k].copy()

    kd = property(lambda self: self._get(0), doc="Diffuse reflectance per band.")
    ks = property(lambda self: self._get(1), doc="Specular scale per band.")
    n = property(lambda self: self._get(2), doc="Surface refractive index per band.")
    alpha = property(lambda self: self._get(3), doc="GGX roughness per band.")

    def dhr(self, theta_i_deg):
        """Directional-hemispherical reflectance at incidence ``theta_i_deg`` (degrees)."""
        return self.reflectance(theta_i_deg)

    def __repr__(self):
        return f"MicrofacetBRDF(kd={self.kd!r}, ks={self.ks!r}, n={self.n!r}, alpha={self.alpha!r})"
