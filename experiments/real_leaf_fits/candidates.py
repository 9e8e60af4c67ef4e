"""Which leaf BRDF lobes fit real leaves? Candidate models compared on measured reflectance factors.

    python3 experiments/real_leaf_fits/candidates.py MEASUREMENTS.nc [--leaves 30] [--step 25]

A research tool for choosing the BRDF that ``canopyrt fit`` and the tracer should use: each
candidate is fitted per wavelength (every ``--step`` nm from 450 to 2300 nm) to each of
``--leaves`` leaves (spread over the species; measurements as written by ``prospecular.py``),
with scipy's bounded least squares (trust-region reflective, numerical Jacobian, three starts),
and compared by the median NRMSE (RMSE / mean measured value) and by how often a parameter ends
on a bound. The candidates, all as pi x BRDF, the source at azimuth 0 and the mirror direction at
``phi_o = 180`` (canopyrt's convention):

* ``lambert+ggx``: ``kd/pi + ks F(n) D_GGX G / (4 cos_i cos_o)``, canopyrt's
  :class:`~canopyrt.bsdf.MicrofacetBRDF` (kd, ks, n, alpha);
* ``lambert+ggx n=1.5``: the same with the cuticle's index held at 1.5 (kd, ks, alpha);
* ``oren-nayar+ggx n=1.5``: a rough diffuse term (Oren and Nayar 1994, qualitative model,
  roughness sigma), brighter toward the source at grazing views (kd, sigma, ks, alpha);
* ``minnaert+ggx n=1.5``: ``kd/pi (cos_i cos_o)^(k-1)``, brighter toward grazing on both sides
  for ``k < 1`` (kd, k, ks, alpha);
* ``minnaert+ggx``: the same with ``n`` free (kd, k, ks, n, alpha);
* ``lambert+ggx ks=1``: the lobe's scale held at 1, its size set by ``n`` alone through the
  Fresnel factor, as in Bousquet et al. 2005 and PROSPECULAR (kd, n, alpha; ``n`` up to 5);
* ``minnaert+ggx ks=1``: the same with the Minnaert-type diffuse term (kd, k, n, alpha);
* ``grazing+ggx ks=1``: a bounded, reciprocal diffuse term brighter toward grazing,
  ``kd (1 + b (1 - cos_i)(1 - cos_o))`` (kd, b, n, alpha);
* ``lambert+beckmann n=1.5``: a Beckmann (Gaussian-slope) lobe, lighter tails than GGX, with its
  Smith masking (kd, ks, m);
* ``oren-nayar+beckmann n=1.5``;
* ``lambert+masked-ggx ks=1`` and ``lambert+masked-aniso-ggx ks=1``: GGX's lobe (isotropic, or
  with ``alpha_x, alpha_y``) under a stronger masking, Smith's of ``c`` times its roughness
  (``c`` in 1..20; 1 is the plain lobe), which pulls the peak back from grazing: masking by
  structures coarser than the glinting facets (``n`` up to 10, as ``canopyrt fit`` allows);
* ``oren-nayar+masked-ggx ks=1``, ``oren-nayar+ggx ks=1`` (and their ``aniso`` forms): the same on Oren and Nayar's base
  (``kd`` up to 1, its albedo; ``n`` up to 10);
* ``lambert+ggx ks=1 n<=10``, ``lambert+aniso-ggx ks=1 n<=10``: the plain lobes with that bound
  on ``n``, to compare with.

``--tie-grid c=1,2,5`` (or ``"c=1,5;sigma=0,0.3"``, every combination) holds a parameter at one value per leaf (the listed value whose fits leave
the least summed squares over the leaf's wavelengths) instead of fitting it per wavelength, as a
property of the surface would be; ``--tilt`` fits each candidate through a tilted leaf.

Prints a table and writes ``candidates.md`` beside the measurements' report folder given by
``--out`` (default: this folder). The numbers depend on the data you give: the report says which
file, which leaves and which command.
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


# --------------------------------------------------------------------------------- geometry

def directions(ti, to, po):
    """``(wi, wo)`` unit vectors (N, 3), leaf frame, degrees in."""
    ti, to, po = (np.radians(np.asarray(x, dtype=np.float64)) for x in (ti, to, po))
    wi = np.stack([np.sin(ti), np.zeros_like(ti), np.cos(ti)], -1)
    wo = np.stack([np.sin(to) * np.cos(po), np.sin(to) * np.sin(po), np.cos(to)], -1)
    return wi, wo


def fresnel(c, n):
    """Unpolarised Fresnel reflectance of a dielectric of index ``n`` at incidence cosine ``c``."""
    c = np.clip(c, 1e-9, 1.0)
    g = np.sqrt(np.maximum(n * n - 1.0 + c * c, 0.0))
    a, b = (g - c) / (g + c), (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
    return 0.5 * a * a * (1.0 + b * b)


def _half(wi, wo):
    h = wi + wo
    return h / np.linalg.norm(h, axis=-1, keepdims=True)


# --------------------------------------------------------------------------------- lobes

def ggx_spec(wi, wo, ks, n, alpha):
    from canopyrt.bsdf import MicrofacetBRDF

    return np.pi * MicrofacetBRDF(0.0, ks, n, alpha, check=False).eval(wi, wo)


def beckmann_spec(wi, wo, ks, n, m):
    """``pi ks F D_B G / (4 cos_i cos_o)``, Beckmann slopes of rms ``m``, Smith masking (Walter
    et al. 2007's rational approximation)."""
    h = _half(wi, wo)
    ch = np.clip(h[:, 2], 1e-9, 1.0)
    t2 = (1.0 - ch * ch) / (ch * ch)
    d = np.exp(-t2 / (m * m)) / (np.pi * m * m * ch ** 4)

    def g1(w):
        c = np.clip(w[:, 2], 1e-9, 1.0)
        a = c / (m * np.sqrt(np.maximum(1.0 - c * c, 1e-18)))
        return np.where(a < 1.6, (3.535 * a + 2.181 * a * a) / (1.0 + 2.276 * a + 2.577 * a * a), 1.0)

    f = fresnel(np.sum(wi * h, -1), n)
    return np.pi * ks * f * d * g1(wi) * g1(wo) / (4.0 * wi[:, 2] * wo[:, 2])


def gtr_spec(wi, wo, ks, n, alpha, gamma):
    """GGX's lobe with its tail made free: the generalized Trowbridge-Reitz distribution
    ``D = c / (1 + (alpha^2 - 1) cos^2 theta_h)^gamma`` (Burley 2012; ``gamma = 2`` is GGX, larger
    falls off faster, toward Beckmann), normalised so that ``int D cos theta_h dw = 1``, with GGX's
    Smith masking of the same ``alpha`` (exact for ``gamma = 2``, an approximation elsewhere: this
    candidate measures which tail the data want, it is not a model for the tracer)."""
    h = _half(wi, wo)
    ch = np.clip(h[:, 2], 1e-9, 1.0)
    a2 = alpha * alpha
    if abs(gamma - 1.0) < 1e-6:
        c = (a2 - 1.0) / (np.pi * np.log(a2))
    else:
        c = (gamma - 1.0) * (a2 - 1.0) / (np.pi * (1.0 - a2 ** (1.0 - gamma)))
    d = c / (1.0 + (a2 - 1.0) * ch * ch) ** gamma
    f = fresnel(np.sum(wi * h, -1), n)
    g2 = 1.0 / (1.0 + smith_lambda(wi, alpha, alpha) + smith_lambda(wo, alpha, alpha))
    return np.pi * ks * f * d * g2 / (4.0 * wi[:, 2] * wo[:, 2])


def smith_lambda(w, ax, ay):
    """GGX's Smith ``Lambda`` of directions ``w`` (N, 3) for roughness ``ax`` along x and ``ay``
    along y: ``(sqrt(1 + (ax^2 wx^2 + ay^2 wy^2) / wz^2) - 1) / 2`` (Heitz 2014)."""
    z = np.clip(w[:, 2], 1e-9, 1.0)
    return 0.5 * (np.sqrt(1.0 + ((ax * w[:, 0]) ** 2 + (ay * w[:, 1]) ** 2) / (z * z)) - 1.0)


def aniso_ggx_spec(wi, wo, ks, n, ax, ay):
    """GGX's lobe with two roughnesses: ``ax`` along the source's azimuth (the principal plane),
    ``ay`` across it, ``D = 1 / (pi ax ay (hx^2/ax^2 + hy^2/ay^2 + hz^2)^2)``, anisotropic Smith
    masking (:func:`smith_lambda`). A leaf
    curved about an axis in the principal plane, or with parallel veins, spreads its lobe across."""
    h = _half(wi, wo)
    d = 1.0 / (np.pi * ax * ay * ((h[:, 0] / ax) ** 2 + (h[:, 1] / ay) ** 2 + h[:, 2] ** 2) ** 2)
    f = fresnel(np.sum(wi * h, -1), n)
    g2 = 1.0 / (1.0 + smith_lambda(wi, ax, ay) + smith_lambda(wo, ax, ay))
    return np.pi * ks * f * d * g2 / (4.0 * wi[:, 2] * wo[:, 2])


def masked_ggx_spec(wi, wo, ks, n, ax, ay, c):
    """GGX's lobe (roughness ``ax`` along the principal plane, ``ay`` across it) under a stronger
    masking: Smith's ``Lambda`` of the roughnesses ``c ax, c ay`` (``c >= 1``; ``c = 1`` is
    :func:`aniso_ggx_spec`). Structures coarser than the glinting facets (hairs, the relief of the
    epidermal cells) hide more of them toward grazing, which pulls the lobe's peak back from
    grazing toward the mirror direction and below it. Reciprocal (``G2`` is symmetric) and, as
    ``G2`` only falls, reflecting no more than the plain lobe; not a consistent microsurface
    (``D`` and ``G`` no longer describe one surface), so a candidate, not a model for the tracer."""
    h = _half(wi, wo)
    d = 1.0 / (np.pi * ax * ay * ((h[:, 0] / ax) ** 2 + (h[:, 1] / ay) ** 2 + h[:, 2] ** 2) ** 2)
    f = fresnel(np.sum(wi * h, -1), n)
    g2 = 1.0 / (1.0 + smith_lambda(wi, c * ax, c * ay) + smith_lambda(wo, c * ax, c * ay))
    return np.pi * ks * f * d * g2 / (4.0 * wi[:, 2] * wo[:, 2])


def lambert(wi, wo, kd):
    return np.full(wi.shape[0], kd)


def oren_nayar(wi, wo, kd, sigma):
    s2 = sigma * sigma
    a, b = 1.0 - 0.5 * s2 / (s2 + 0.33), 0.45 * s2 / (s2 + 0.09)
    ti, to = np.arccos(np.clip(wi[:, 2], -1, 1)), np.arccos(np.clip(wo[:, 2], -1, 1))
    # cos of the azimuth difference: the source lies at azimuth 0
    so = np.sqrt(np.maximum(wo[:, 0] ** 2 + wo[:, 1] ** 2, 1e-18))
    cphi = np.where(so > 1e-9, wo[:, 0] / so, 0.0)
    al, be = np.maximum(ti, to), np.minimum(ti, to)
    return kd * (a + b * np.maximum(0.0, cphi) * np.sin(al) * np.tan(be))


def grazing(wi, wo, kd, b):
    """``kd (1 + b (1 - cos_i)(1 - cos_o))``: brighter toward grazing on both sides for ``b > 0``,
    reciprocal, and bounded (directional albedo ``kd (1 + b (1 - cos_i) / 3)``), unlike Minnaert's
    factor, whose albedo grows without bound at grazing incidence for ``k < 1``."""
    ci, co = np.clip(wi[:, 2], 0, 1), np.clip(wo[:, 2], 0, 1)
    return kd * (1.0 + b * (1.0 - ci) * (1.0 - co))


def minnaert(wi, wo, kd, k):
    return kd * (np.clip(wi[:, 2], 1e-6, 1) * np.clip(wo[:, 2], 1e-6, 1)) ** (k - 1.0)


# name: (parameter names, lower, upper, starts, model(wi, wo, p) -> BRF)
CANDIDATES = {
    "lambert+ggx": (("kd", "ks", "n", "alpha"), (0, 0, 1, 0.02), (0.6, 1, 2.5, 1),
                    ((0.05, 0.3, 1.5, 0.3), (0.2, 0.1, 1.4, 0.5), (0.1, 0.6, 2.0, 0.2)),
                    lambda wi, wo, p: lambert(wi, wo, p[0]) + ggx_spec(wi, wo, p[1], p[2], p[3])),
    "lambert+ggx n=1.5": (("kd", "ks", "alpha"), (0, 0, 0.02), (0.6, 1, 1),
                          ((0.05, 0.3, 0.3), (0.2, 0.1, 0.5), (0.1, 0.6, 0.2)),
                          lambda wi, wo, p: lambert(wi, wo, p[0]) + ggx_spec(wi, wo, p[1], 1.5, p[2])),
    "oren-nayar+ggx n=1.5": (("kd", "sigma", "ks", "alpha"), (0, 0, 0, 0.02), (0.8, 1.5, 1, 1),
                             ((0.05, 0.3, 0.3, 0.3), (0.2, 0.6, 0.1, 0.5), (0.1, 0.1, 0.6, 0.2)),
                             lambda wi, wo, p: oren_nayar(wi, wo, p[0], p[1]) + ggx_spec(wi, wo, p[2], 1.5, p[3])),
    "minnaert+ggx n=1.5": (("kd", "k", "ks", "alpha"), (0, 0.3, 0, 0.02), (0.8, 1.5, 1, 1),
                           ((0.05, 0.9, 0.3, 0.3), (0.2, 0.7, 0.1, 0.5), (0.1, 1.0, 0.6, 0.2)),
                           lambda wi, wo, p: minnaert(wi, wo, p[0], p[1]) + ggx_spec(wi, wo, p[2], 1.5, p[3])),
    "minnaert+ggx": (("kd", "k", "ks", "n", "alpha"), (0, 0.3, 0, 1, 0.02), (0.8, 1.5, 1, 2.5, 1),
                     ((0.05, 0.9, 0.3, 1.5, 0.3), (0.2, 0.7, 0.1, 1.4, 0.5), (0.1, 1.0, 0.6, 2.0, 0.2)),
                     lambda wi, wo, p: minnaert(wi, wo, p[0], p[1]) + ggx_spec(wi, wo, p[2], p[3], p[4])),
    "lambert+ggx ks=1": (("kd", "n", "alpha"), (0, 1, 0.02), (0.8, 5, 1),
                         ((0.05, 1.5, 0.3), (0.2, 1.4, 0.5), (0.1, 2.0, 0.2)),
                         lambda wi, wo, p: lambert(wi, wo, p[0]) + ggx_spec(wi, wo, 1.0, p[1], p[2])),
    "minnaert+ggx ks=1": (("kd", "k", "n", "alpha"), (0, 0.3, 1, 0.02), (0.8, 1.5, 5, 1),
                          ((0.05, 0.9, 1.5, 0.3), (0.2, 0.7, 1.4, 0.5), (0.1, 1.0, 2.0, 0.2)),
                          lambda wi, wo, p: minnaert(wi, wo, p[0], p[1]) + ggx_spec(wi, wo, 1.0, p[2], p[3])),
    "grazing+ggx ks=1": (("kd", "b", "n", "alpha"), (0, -1, 1, 0.02), (0.8, 10, 5, 1),
                         ((0.05, 0.3, 1.5, 0.3), (0.2, 1.0, 1.4, 0.5), (0.1, 0.0, 2.0, 0.2)),
                         lambda wi, wo, p: grazing(wi, wo, p[0], p[1]) + ggx_spec(wi, wo, 1.0, p[2], p[3])),
    "lambert+gtr ks=1": (("kd", "n", "alpha", "gamma"), (0, 1, 0.02, 0.6), (0.8, 5, 1, 6),
                         ((0.05, 1.5, 0.3, 2.0), (0.2, 1.4, 0.5, 1.2), (0.1, 2.0, 0.2, 3.5)),
                         lambda wi, wo, p: lambert(wi, wo, p[0]) + gtr_spec(wi, wo, 1.0, p[1], p[2], p[3])),
    "lambert+aniso-ggx ks=1": (("kd", "n", "alpha_x", "alpha_y"), (0, 1, 0.02, 0.02), (0.8, 5, 1, 1),
                               ((0.05, 1.5, 0.3, 0.3), (0.2, 1.4, 0.5, 0.3), (0.1, 2.0, 0.2, 0.4)),
                               lambda wi, wo, p: lambert(wi, wo, p[0]) + aniso_ggx_spec(wi, wo, 1.0, p[1], p[2], p[3])),
    "lambert+masked-ggx ks=1": (("kd", "n", "alpha", "c"), (0, 1, 0.02, 1), (0.8, 10, 1, 20),
                                ((0.05, 1.5, 0.3, 1.5), (0.2, 1.4, 0.5, 3.0), (0.1, 2.0, 0.2, 1.1)),
                                lambda wi, wo, p: lambert(wi, wo, p[0]) + masked_ggx_spec(wi, wo, 1.0, p[1], p[2], p[2], p[3])),
    "lambert+masked-aniso-ggx ks=1": (("kd", "n", "alpha_x", "alpha_y", "c"), (0, 1, 0.02, 0.02, 1), (0.8, 10, 1, 1, 20),
                                      ((0.05, 1.5, 0.3, 0.3, 1.5), (0.2, 1.4, 0.5, 0.3, 3.0), (0.1, 2.0, 0.2, 0.4, 1.1)),
                                      lambda wi, wo, p: lambert(wi, wo, p[0]) + masked_ggx_spec(wi, wo, 1.0, p[1], p[2], p[3], p[4])),
    "oren-nayar+masked-ggx ks=1": (("kd", "sigma", "n", "alpha", "c"), (0, 0, 1, 0.02, 1), (1.0, 1.5, 10, 1, 20),
                                   ((0.05, 0.3, 1.5, 0.3, 1.5), (0.2, 0.6, 1.4, 0.5, 3.0), (0.1, 0.1, 2.0, 0.2, 1.1)),
                                   lambda wi, wo, p: oren_nayar(wi, wo, p[0], p[1]) + masked_ggx_spec(wi, wo, 1.0, p[2], p[3], p[3], p[4])),
    "oren-nayar+masked-aniso-ggx ks=1": (("kd", "sigma", "n", "alpha_x", "alpha_y", "c"), (0, 0, 1, 0.02, 0.02, 1),
                                         (1.0, 1.5, 10, 1, 1, 20),
                                         ((0.05, 0.3, 1.5, 0.3, 0.3, 1.5), (0.2, 0.6, 1.4, 0.5, 0.3, 3.0),
                                          (0.1, 0.1, 2.0, 0.2, 0.4, 1.1)),
                                         lambda wi, wo, p: oren_nayar(wi, wo, p[0], p[1])
                                         + masked_ggx_spec(wi, wo, 1.0, p[2], p[3], p[4], p[5])),
    "oren-nayar+aniso-ggx ks=1": (("kd", "sigma", "n", "alpha_x", "alpha_y"), (0, 0, 1, 0.02, 0.02), (1.0, 1.5, 10, 1, 1),
                                  ((0.05, 0.3, 1.5, 0.3, 0.3), (0.2, 0.6, 1.4, 0.5, 0.3), (0.1, 0.1, 2.0, 0.2, 0.4)),
                                  lambda wi, wo, p: oren_nayar(wi, wo, p[0], p[1]) + aniso_ggx_spec(wi, wo, 1.0, p[2], p[3], p[4])),
    "oren-nayar+ggx ks=1": (("kd", "sigma", "n", "alpha"), (0, 0, 1, 0.02), (1.0, 1.5, 10, 1),
                            ((0.05, 0.3, 1.5, 0.3), (0.2, 0.6, 1.4, 0.5), (0.1, 0.1, 2.0, 0.2)),
                            lambda wi, wo, p: oren_nayar(wi, wo, p[0], p[1]) + ggx_spec(wi, wo, 1.0, p[2], p[3])),
    "lambert+aniso-ggx ks=1 n<=10": (("kd", "n", "alpha_x", "alpha_y"), (0, 1, 0.02, 0.02), (0.8, 10, 1, 1),
                                     ((0.05, 1.5, 0.3, 0.3), (0.2, 1.4, 0.5, 0.3), (0.1, 2.0, 0.2, 0.4)),
                                     lambda wi, wo, p: lambert(wi, wo, p[0]) + aniso_ggx_spec(wi, wo, 1.0, p[1], p[2], p[3])),
    "lambert+ggx ks=1 n<=10": (("kd", "n", "alpha"), (0, 1, 0.02), (0.8, 10, 1),
                               ((0.05, 1.5, 0.3), (0.2, 1.4, 0.5), (0.1, 2.0, 0.2)),
                               lambda wi, wo, p: lambert(wi, wo, p[0]) + ggx_spec(wi, wo, 1.0, p[1], p[2])),
    "lambert+beckmann ks=1": (("kd", "n", "m"), (0, 1, 0.02), (0.8, 5, 1),
                              ((0.05, 1.5, 0.3), (0.2, 1.4, 0.5), (0.1, 2.0, 0.2)),
                              lambda wi, wo, p: lambert(wi, wo, p[0]) + beckmann_spec(wi, wo, 1.0, p[1], p[2])),
    "grazing+beckmann ks=1": (("kd", "b", "n", "m"), (0, -1, 1, 0.02), (0.8, 10, 5, 1),
                              ((0.05, 0.3, 1.5, 0.3), (0.2, 1.0, 1.4, 0.5), (0.1, 0.0, 2.0, 0.2)),
                              lambda wi, wo, p: grazing(wi, wo, p[0], p[1]) + beckmann_spec(wi, wo, 1.0, p[2], p[3])),
    "lambert+beckmann n=1.5": (("kd", "ks", "m"), (0, 0, 0.02), (0.6, 1, 1),
                               ((0.05, 0.3, 0.3), (0.2, 0.1, 0.5), (0.1, 0.6, 0.2)),
                               lambda wi, wo, p: lambert(wi, wo, p[0]) + beckmann_spec(wi, wo, p[1], 1.5, p[2])),
    "oren-nayar+beckmann n=1.5": (("kd", "sigma", "ks", "m"), (0, 0, 0, 0.02), (0.8, 1.5, 1, 1),
                                  ((0.05, 0.3, 0.3, 0.3), (0.2, 0.6, 0.1, 0.5), (0.1, 0.1, 0.6, 0.2)),
                                  lambda wi, wo, p: oren_nayar(wi, wo, p[0], p[1]) + beckmann_spec(wi, wo, p[2], 1.5, p[3])),
}


def with_tilt(model):
    """The candidate seen through a tilted leaf: two more parameters, the leaf normal's tilt and
    azimuth (degrees; as :mod:`canopyrt.fit.tilt`, which fits one tilt per leaf: fitted here per
    wavelength, so an optimistic bound on what the tilt gives). The factor is
    ``model(R wi, R wo) cos(theta_i') / cos(theta_i)``, ``R`` the rotation taking the normal to z."""
    from canopyrt.fit.tilt import leaf_rotation

    names, lo, hi, starts, f = model

    def g(wi, wo, p):
        d, a = np.radians(p[-2]), np.radians(p[-1])
        r = leaf_rotation(np.degrees(d) * np.cos(a), np.degrees(d) * np.sin(a))
        li, lo_ = wi @ r.T, wo @ r.T
        ok = (li[:, 2] > 1e-3) & (lo_[:, 2] > 1e-3)
        up = np.array([0.0, 0.0, 1.0])
        v = f(np.where(ok[:, None], li, up), np.where(ok[:, None], lo_, up), p[:-2])
        return np.where(ok, v, 0.0) * np.clip(li[:, 2], 0.0, 1.0) / wi[:, 2]

    starts = [tuple(s) + (3.0, a) for s in starts for a in (0.0,)] + [tuple(starts[0]) + (3.0, a) for a in (90.0, 180.0, -90.0)]
    return names + ("tilt", "tilt_azimuth"), tuple(lo) + (0.0, -180.0), tuple(hi) + (15.0, 180.0), starts, g


def fit_one(model, wi, wo, y):
    """``(parameters, nrmse, on a bound)`` of the best of the candidate's starts."""
    from scipy.optimize import least_squares

    names, lo, hi, starts, f = model
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    best = None
    for s in starts:
        s = np.clip(np.asarray(s, float), lo + 1e-6 * (hi - lo), hi - 1e-6 * (hi - lo))
        try:
            r = least_squares(lambda p: f(wi, wo, p) - y, s, bounds=(lo, hi), method="trf", x_scale="jac")
        except Exception:       # noqa: BLE001 - a failed start is skipped
            continue
        if best is None or r.cost < best.cost:
            best = r
    if best is None:
        return None, math.nan, False
    rmse = math.sqrt(2.0 * best.cost / y.size)
    leaf = np.array([n not in ("tilt", "tilt_azimuth") for n in names])   # a level leaf is not "on a bound"
    pinned = bool(np.any(leaf & ((best.x - lo < 1e-3 * (hi - lo)) | (hi - best.x < 1e-3 * (hi - lo)))))
    return best.x, rmse / float(np.mean(y)), pinned


def hold(model, held):
    """The candidate with its parameters held, ``held`` a list of ``(index, value)`` (fewer fitted)."""
    names, lo, hi, starts, f = model
    at = dict(held)
    keep = [j for j in range(len(names)) if j not in at]

    def g(wi, wo, p):
        full = np.empty(len(names))
        full[keep] = p
        for j, v in at.items():
            full[j] = v
        return f(wi, wo, full)
    return (tuple(names[j] for j in keep), tuple(lo[j] for j in keep), tuple(hi[j] for j in keep),
            [tuple(s[j] for j in keep) for s in starts], g)


def fit_leaf(model, wi, wo, ys, far, wls):
    """``(NRMSEs, fits on a bound, summed squares, [(wavelength, NRMSE, parameters)])`` of one leaf's
    fits at the wavelengths ``wls`` (measured values ``ys``, views ``far`` kept)."""
    errs, pins, ss, rows = [], 0, 0.0, []
    for w, y in zip(wls, ys):
        ok = np.isfinite(y) & far
        if ok.sum() <= len(model[0]) or not np.mean(y[ok]) > 0:
            continue
        p, e, pin = fit_one(model, wi[ok], wo[ok], y[ok])
        if p is None:
            continue
        errs.append(e)
        pins += int(pin)
        ss += (e * float(np.mean(y[ok]))) ** 2 * int(ok.sum())
        rows.append((w, e, dict(zip(model[0], p))))
    return errs, pins, ss, rows


def pick_leaves(ds, count):
    """``count`` leaves spread over the species (:func:`prospecular.spread_over_species`)."""
    import prospecular

    samples = np.asarray(ds["sample"].values).astype(str)
    species = np.asarray(ds["species"].values).astype(str) if "species" in ds.coords else samples
    return prospecular.spread_over_species(zip(samples, species), count)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("measurements", help="a bcrf measurement file (.nc or .csv, e.g. from prospecular.py)")
    ap.add_argument("--leaves", type=int, default=30)
    ap.add_argument("--step", type=float, default=25.0, help="nm between the wavelengths fitted")
    ap.add_argument("--out", default=HERE, help="folder of candidates.md (default: beside this script)")
    ap.add_argument("--only", default=None, help="comma-separated candidate names (default: all)")
    ap.add_argument("--exclude-near-source", dest="near", type=float, default=0.0, metavar="DEG",
                    help="leave out the views within DEG of the source (as fit_brdf(exclude_near_source=))")
    ap.add_argument("--params", action="store_true",
                    help="also write every fit's parameters to params.csv (candidate, leaf, wavelength, NRMSE, ...)")
    ap.add_argument("--tilt", action="store_true",
                    help="fit each candidate through a tilted leaf (two more parameters per wavelength)")
    ap.add_argument("--tie-grid", dest="tie_grid", default=None, metavar="NAME=V1,V2,...[;NAME2=...]",
                    help="hold parameters at one value per leaf, the listed values (every combination) whose fits "
                         "over the leaf's wavelengths leave the least summed squares (a property of the surface, "
                         "not of the wavelength)")
    args = ap.parse_args(argv)
    from canopyrt.fit import read_measurements
    from canopyrt.fit.engine import near_source

    ds = read_measurements(args.measurements, quantity="bcrf")
    leaves = pick_leaves(ds, args.leaves)
    wl_all = np.asarray(ds["wavelength"].values, float)
    wls = [w for w in np.arange(450.0, 2300.0 + 1e-9, args.step) if np.any(np.isclose(wl_all, w))]
    samples = np.asarray(ds["sample"].values).astype(str)
    rows, table = [], []
    t_all = time.perf_counter()
    chosen = CANDIDATES if not args.only else {k: CANDIDATES[k] for k in args.only.split(",")}
    tie = None
    if args.tie_grid:
        tie = []
        for part in args.tie_grid.split(";"):
            pname, _, vals = part.partition("=")
            tie.append((pname.strip(), [float(v) for v in vals.split(",")]))
            if not all(tie[-1][0] in m[0] for m in chosen.values()):
                raise SystemExit(f"--tie-grid {tie[-1][0]}: every chosen candidate must have that parameter")
        chosen = {f"{k}, {' and '.join(pn for pn, _ in tie)} one per leaf": v for k, v in chosen.items()}
    if args.tilt:
        chosen = {k + " + tilt": with_tilt(v) for k, v in chosen.items()}
    for name, model in chosen.items():
        t0 = time.perf_counter()
        per_leaf, pinned, fits, ends = [], 0, 0, []
        for leaf in leaves:
            sel = samples == leaf
            wi, wo = directions(ds["theta_i"].values[sel], ds["theta_o"].values[sel], ds["phi_o"].values[sel])
            far = ~near_source(np.concatenate([wi, wo], 1), args.near) if args.near > 0 else np.ones(len(wi), bool)
            ys = [ds["bcrf"].sel(wavelength=w).values[sel] for w in wls]
            if tie is None:
                errs, pins, _, rows_ = fit_leaf(model, wi, wo, ys, far, wls)
            else:       # one value per leaf: the grid point of least summed squares over its wavelengths
                grid = list(itertools.product(*(vals for _, vals in tie)))
                tries = [fit_leaf(hold(model, [(list(model[0]).index(pn), v) for (pn, _), v in zip(tie, point)]),
                                  wi, wo, ys, far, wls) for point in grid]
                best = int(np.argmin([t[2] for t in tries]))
                errs, pins, _, rows_ = tries[best]
                ends.append(any(v in (vals[0], vals[-1]) for (_, vals), v in zip(tie, grid[best])))
                rows_ = [(w, e, {**p, **{pn: v for (pn, _), v in zip(tie, grid[best])}}) for w, e, p in rows_]
            if args.params:
                table += [(name, leaf, w, e, p) for w, e, p in rows_]
            pinned += pins
            fits += len(errs)
            per_leaf.append(float(np.nanmedian(errs)) if errs else math.nan)
        rows.append((name, len(model[0]) - (len(tie) if tie else 0), float(np.nanmedian(per_leaf)),
                     float(np.nanpercentile(per_leaf, 90)), pinned / max(fits, 1), time.perf_counter() - t0))
        print(f"{name:28s} params {rows[-1][1]}  median NRMSE {rows[-1][2]:.4f}  90th pct {rows[-1][3]:.4f}  "
              f"on a bound {100 * rows[-1][4]:.1f} %  ({rows[-1][5]:.0f} s)"
              + (f"  {', '.join(pn for pn, _ in tie)} at a grid end for {sum(ends)} of {len(ends)} leaves" if ends else ""),
              flush=True)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# Candidate leaf BRDF lobes on measured leaves", "",
             f"Produced by `python3 experiments/real_leaf_fits/candidates.py {os.path.basename(args.measurements)} "
             f"--leaves {args.leaves} --step {args.step:g}" + (f" --only {args.only!r}" if args.only else "")
             + (" --tilt" if args.tilt else "") + (f" --tie-grid {args.tie_grid}" if args.tie_grid else "") + (f" --exclude-near-source {args.near:g}" if args.near > 0 else "")
             + f"` on {platform.machine()} ({os.cpu_count()} cores), {stamp}, "
             f"{time.perf_counter() - t_all:.0f} s. Data: {ds.attrs.get('source', args.measurements)}; "
             f"{len(leaves)} leaves spread over the species, {len(wls)} wavelengths from 450 to 2300 nm every "
             f"{args.step:g} nm, one fit per leaf and wavelength (best of three starts).", "",
             "| candidate | parameters | median over leaves of the median NRMSE | 90th percentile | fits with a parameter on a bound |",
             "|---|---|---|---|---|"]
    lines += [f"| {n} | {k} | {m:.4f} | {p90:.4f} | {100 * b:.1f} % |" for n, k, m, p90, b, _ in rows]
    lines += ["", "Leaves: " + ", ".join(leaves) + "."]
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "candidates.md")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {path}")
    if args.params:
        import csv

        with open(os.path.join(args.out, "params.csv"), "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["candidate", "leaf", "wavelength_nm", "nrmse", "parameters"])
            for row in table:
                w.writerow([*row[:2], f"{row[2]:g}", f"{row[3]:.5f}", " ".join(f"{k}={v:.6g}" for k, v in row[4].items())])
        print(f"wrote {os.path.join(args.out, 'params.csv')}")
        for line in anisotropy_summary(table):
            print(line)
    return 0


def anisotropy_summary(table):
    """For candidates with ``alpha_x`` and ``alpha_y``: per leaf, the share of wavelengths whose
    lobe is wider across the principal plane than along it, and the median ratio; then how many
    leaves keep one order at 80 % of their wavelengths or more."""
    per = {}
    for name, leaf, _, _, p in table:
        if "alpha_x" in p and "alpha_y" in p:
            per.setdefault((name, leaf), []).append((float(p["alpha_x"]), float(p["alpha_y"])))
    lines, kept = [], {}
    for (name, leaf), v in per.items():
        v = np.array(v)
        wider = float(np.mean(v[:, 1] > v[:, 0]))
        kept.setdefault(name, []).append(max(wider, 1.0 - wider) >= 0.8)
        lines.append(f"{name} {leaf}: wider across at {100 * wider:.0f} % of the wavelengths, "
                     f"median alpha_y / alpha_x {np.median(v[:, 1] / v[:, 0]):.2f}")
    lines += [f"{name}: {sum(k)} of {len(k)} leaves keep one order at >= 80 % of their wavelengths"
              for name, k in kept.items()]
    return lines


if __name__ == "__main__":
    raise SystemExit(main())
