"""Leaf reflection: a (rough) diffuse base plus GGX specular lobes (Bousquet et al. 2005 form)."""

from __future__ import annotations

import numpy as np

from .base import BSDF, band_table
from .kernels import dispatch
from .kernels.dual_btdf import ALPHA_MIN


class MicrofacetBRDF(BSDF):
    """``f_R = kd/pi + ks F(wi.h; n) D(h) G2(wi, wo) / (4 |wi.z| |wo.z|)``, reflection only,
    optionally with a rough diffuse base and a second specular lobe (below).

    ``kd``: diffuse reflectance (0..1); ``ks``: specular scale (0..1); ``n``: refractive index of
    the leaf surface for the Fresnel term (>= 1); ``alpha``: GGX roughness (> 0, values below
    1e-4 are used as 1e-4). The same lobe answers light from either side (mirror image).

    ``alpha_y`` (default: ``alpha``) makes the surface anisotropic: ``alpha`` is then the
    roughness along the frame's ``x`` axis (a leaf's midrib), ``alpha_y`` across it (``y``). A
    folded or curved leaf spreads its glint more across the fold than along it. The lobe keeps
    Smith's height-correlated masking of the anisotropic GGX surface, so it stays reciprocal and
    energy-conserving. Directions are in the leaf frame (``x`` along the axis, ``z`` the normal).

    ``sigma`` (radians, default 0: Lambertian) makes the diffuse base Oren and Nayar's rough
    surface, ``kd/pi (A + B max(0, cos dphi) sin(max(theta)) tan(min(theta)))``: brighter toward
    the source at grazing angles, as measured leaves are. ``w_b`` (0..1, default 0: one lobe)
    gives that share of the specular term to a second, isotropic GGX lobe of roughness
    ``alpha_b`` under the same Fresnel factor, ``ks F [(1 - w_b) D G2 + w_b D_b G2_b] / (4 |wi.z|
    |wo.z|)``: a broad sheen beside a sharp glint (``alpha_b`` is required when ``w_b > 0``).
    ``masking`` (``>= 1``, default 1: Smith's masking of the lobe's own surface) is the roughness
    of what masks and shadows the glinting facets, as a multiple of theirs: the lobes' ``G2`` is
    Smith's of ``masking * alpha`` (``masking * alpha_y``, ``masking * alpha_b``). Structures
    coarser than the facets (hairs, the relief of the epidermal cells) hide more of the glint
    toward grazing views and pull its peak back toward the mirror direction; the lobe then
    reflects less, never more, than the plain one.
    All keep the BRDF reciprocal; the albedo check refuses parameters that reflect more than
    they receive (Oren-Nayar's base alone reaches ``1.015 kd`` at grazing incidence).
    """

    _model = dispatch.BRDF

    def __init__(self, kd, ks, n=1.5, alpha=0.3, alpha_y=None, sigma=0.0, alpha_b=None, w_b=0.0,
                 masking=1.0, *, check=True):
        if alpha_b is None:
            if np.any(np.asarray(w_b, dtype=np.float64) != 0.0):
                raise ValueError("w_b > 0 gives a share of the specular term to a second lobe: give its "
                                 "roughness alpha_b too (e.g. alpha_b=0.6 for a broad sheen)")
            alpha_b = alpha
        self._P, self._scalar = band_table(
            ("kd", kd, 0.0, 1.0, False), ("ks", ks, 0.0, 1.0, False),
            ("n", n, 1.0, 10.0, False), ("alpha", alpha, 0.0, 100.0, True),
            ("alpha_y", alpha if alpha_y is None else alpha_y, 0.0, 100.0, True),
            ("sigma", sigma, 0.0, 10.0, False), ("alpha_b", alpha_b, 0.0, 100.0, True),
            ("w_b", w_b, 0.0, 1.0, False), ("masking", masking, 1.0, 1e3, False))
        self._P[:, 3:5] = self._P[:, 3:5].clip(min=ALPHA_MIN)
        self._P[:, 6] = self._P[:, 6].clip(min=ALPHA_MIN)
        if check:   # the back is the mirror image: one side tells
            p = self._P
            self._refuse_albedo_above_one(
                ("front",), "BRDF",
                lambda b: describe_side(p[b]),
                "Lower kd or ks so that the surface absorbs something.")

    def _get(self, k):
        return float(self._P[0, k]) if self._scalar else self._P[:, k].copy()

    kd = property(lambda self: self._get(0), doc="Diffuse reflectance per band.")
    ks = property(lambda self: self._get(1), doc="Specular scale per band.")
    n = property(lambda self: self._get(2), doc="Surface refractive index per band.")
    alpha = property(lambda self: self._get(3), doc="GGX roughness per band (along x if anisotropic).")
    alpha_y = property(lambda self: self._get(4), doc="GGX roughness across (along y) per band.")
    sigma = property(lambda self: self._get(5), doc="Oren-Nayar roughness of the diffuse base (rad) per band.")
    alpha_b = property(lambda self: self._get(6), doc="GGX roughness of the second lobe per band.")
    w_b = property(lambda self: self._get(7), doc="Share of the specular term in the second lobe per band.")
    masking = property(lambda self: self._get(8), doc="Masking roughness, a multiple of the lobes' own, per band.")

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
        if np.any(self._P[:, 5] != 0.0):
            extra += f", sigma={self.sigma!r}"
        if np.any(self._P[:, 7] != 0.0):
            extra += f", alpha_b={self.alpha_b!r}, w_b={self.w_b!r}"
        if np.any(self._P[:, 8] != 1.0):
            extra += f", masking={self.masking!r}"
        return f"MicrofacetBRDF(kd={self.kd!r}, ks={self.ks!r}, n={self.n!r}, alpha={self.alpha!r}{extra})"


def describe_side(row) -> str:
    """One band's BRDF parameters (a row of 9: kd, ks, n, alpha, alpha_y, sigma, alpha_b, w_b,
    masking), the optional ones only where they are in use."""
    s = f"kd={row[0]:.6g} ks={row[1]:.6g} n={row[2]:.6g} alpha={row[3]:.6g}"
    if row[4] != row[3]:
        s += f" alpha_y={row[4]:.6g}"
    if row[5] != 0.0:
        s += f" sigma={row[5]:.6g}"
    if row[7] != 0.0:
        s += f" alpha_b={row[6]:.6g} w_b={row[7]:.6g}"
    if row[8] != 1.0:
        s += f" masking={row[8]:.6g}"
    return s
