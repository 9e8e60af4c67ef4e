"""Leaf reflection: a Lambertian base plus a GGX specular lobe (Bousquet et al. 2005 form)."""

from __future__ import annotations

import numpy as np

from .base import BSDF, band_table
from .kernels import dispatch
from .kernels.dual_btdf import ALPHA_MIN


class MicrofacetBRDF(BSDF):
    """``f_R = kd/pi + ks F(wi.h; n) D(h) G2(wi, wo) / (4 |wi.z| |wo.z|)``, reflection only.

    ``kd``: diffuse reflectance (0..1); ``ks``: specular scale (0..1); ``n``: refractive index of
    the leaf surface for the Fresnel term (>= 1); ``alpha``: GGX roughness (> 0, values below
    1e-4 are used as 1e-4). The same lobe answers light from either side (mirror image).

    ``alpha_y`` (default: ``alpha``) makes the surface anisotropic: ``alpha`` is then the
    roughness along the frame's ``x`` axis (a leaf's midrib), ``alpha_y`` across it (``y``). A
    folded or curved leaf spreads its glint more across the fold than along it. The lobe keeps
    Smith's height-correlated masking of the anisotropic GGX surface, so it stays reciprocal and
    energy-conserving. Directions are in the leaf frame (``x`` along the axis, ``z`` the normal).
    """

    _model = dispatch.BRDF

    def __init__(self, kd, ks, n=1.5, alpha=0.3, alpha_y=None, *, check=True):
        self._P, self._scalar = band_table(
            ("kd", kd, 0.0, 1.0, False), ("ks", ks, 0.0, 1.0, False),
            ("n", n, 1.0, 10.0, False), ("alpha", alpha, 0.0, 100.0, True),
            ("alpha_y", alpha if alpha_y is None else alpha_y, 0.0, 100.0, True))
        self._P[:, 3:5] = self._P[:, 3:5].clip(min=ALPHA_MIN)
        if check:   # the back is the mirror image: one side tells
            p = self._P
            self._refuse_albedo_above_one(
                ("front",), "BRDF",
                lambda b: f"kd={p[b, 0]:.6g} ks={p[b, 1]:.6g} n={p[b, 2]:.6g} alpha={p[b, 3]:.6g}"
                          + (f" alpha_y={p[b, 4]:.6g}" if p[b, 4] != p[b, 3] else ""),
                "Lower kd or ks so that the surface absorbs something.")

    def _get(self, k):
        return float(self._P[0, k]) if self._scalar else self._P[:, k].copy()

    kd = property(lambda self: self._get(0), doc="Diffuse reflectance per band.")
    ks = property(lambda self: self._get(1), doc="Specular scale per band.")
    n = property(lambda self: self._get(2), doc="Surface refractive index per band.")
    alpha = property(lambda self: self._get(3), doc="GGX roughness per band (along x if anisotropic).")
    alpha_y = property(lambda self: self._get(4), doc="GGX roughness across (along y) per band.")

    @property
    def anisotropic(self) -> bool:
        """Whether ``alpha_y`` differs from ``alpha`` in any band."""
        return bool(np.any(self._P[:, 3] != self._P[:, 4]))

    def dhr(self, theta_i_deg, phi_i_deg=0.0):
        """Directional-hemispherical reflectance at incidence ``theta_i_deg`` (degrees), from
        azimuth ``phi_i_deg`` (degrees from the ``x`` axis; matters only if anisotropic)."""
        return self.reflectance(theta_i_deg, phi_i_deg=phi_i_deg)

    def __repr__(self):
        extra = f", alpha_y={self.alpha_y!r}" if self.anisotropic else ""
        return f"MicrofacetBRDF(kd={self.kd!r}, ks={self.ks!r}, n={self.n!r}, alpha={self.alpha!r}{extra})"
