"""The anisotropic GGX lobe of the leaf BRDF (roughness ``alpha`` along the frame's x axis,
``alpha_y`` along y), against references that do not use its formulas.

* The normal distribution is normalised, ``int D(h) h.z dh = 1``, and Smith's Lambda satisfies
  the projected-area identity of a microsurface seen from ``w``,
  ``int max(0, w.h) D(h) dh = w.z (1 + Lambda(w))`` (Heitz 2014, JCGT 3(2), eqs. 7 and 17):
  both by adaptive quadrature over the hemisphere of facet normals (``tests/chi2.py``).
* A quarter turn about the normal swaps the axes: ``f_(ax, ay)(wi, wo) = f_(ay, ax)(R wi, R wo)``.
* Equal roughnesses give the isotropic lobe, and the anisotropic code path (roughnesses a hair
  apart) agrees with the isotropic one: two implementations, one answer.
* Bihemispherical reflectance (the azimuth mean the leaf's Lambertian twin uses) against Monte
  Carlo over cosine-weighted incidence from every azimuth.
* An albedo above 1 that only shows from one azimuth is refused.

Sampling (chi-square over the sphere, weights, albedos by three routes, reciprocity, hero bands)
is covered with anisotropic cases in ``test_sampling.py``, and the degenerate grid in
``test_hard_cases.py``.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest
from numba import njit

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from chi2 import integrate_bins  # noqa: E402

from canopyrt.bsdf import Leaf, MicrofacetBRDF  # noqa: E402
from canopyrt.bsdf.dual_btdf import DualMicrofacetBTDF  # noqa: E402
from canopyrt.bsdf.microfacet import (  # noqa: E402
    ggx_d,
    ggx_d_aniso,
    smith_lambda,
    smith_lambda_aniso,
)

ROUGHNESS = [(0.1, 0.5), (0.5, 0.1), (0.3, 0.3), (0.05, 1.2), (1.0, 0.25)]


@njit(cache=True)
def _d_times(h, ax, ay, wx, wy, wz, projected):
    out = np.empty(h.shape[0])
    for k in range(h.shape[0]):
        d = ggx_d_aniso(h[k, 0], h[k, 1], h[k, 2], ax, ay)
        if projected:   # max(0, w.h) D(h)
            out[k] = max(0.0, wx * h[k, 0] + wy * h[k, 1] + wz * h[k, 2]) * d
        else:           # h.z D(h)
            out[k] = h[k, 2] * d
    return out


def _hemisphere_integral(func):
    """Adaptive quadrature over the upper hemisphere in (mu, phi), error estimate ~1e-8."""
    me = np.linspace(0.0, 1.0, 33)
    pe = np.linspace(0.0, 2.0 * np.pi, 65)
    nb = 32 * 64
    q = integrate_bins(func, me, pe, lambda est: 1e-8 / nb + 1e-8 * est, max_depth=10)
    return q.total, q.total_error


@pytest.mark.parametrize("ax,ay", ROUGHNESS)
def test_distribution_is_normalised(ax, ay):
    """The projected area of the facets is the macro-surface's: int D(h) h.z dh = 1."""
    v, e = _hemisphere_integral(lambda h: _d_times(h, ax, ay, 0.0, 0.0, 1.0, False))
    assert abs(v - 1.0) <= 1e-6 + 3 * e, (v, e)


@pytest.mark.parametrize("ax,ay", ROUGHNESS)
@pytest.mark.parametrize("theta,phi", [(30.0, 0.0), (60.0, 90.0), (75.0, 40.0), (85.0, 200.0)])
def test_smith_lambda_projected_area(ax, ay, theta, phi):
    """Seen from w, the visible facets project onto the macro-surface's projected area:
    int max(0, w.h) D(h) dh = w.z (1 + Lambda(w)), Lambda from the closed form under test."""
    t, p = math.radians(theta), math.radians(phi)
    w = (math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t))
    v, e = _hemisphere_integral(lambda h: _d_times(h, ax, ay, *w, True))
    ref = w[2] * (1.0 + smith_lambda_aniso(*w, ax, ay))
    assert abs(v - ref) <= 1e-6 * ref + 3 * e, (v, ref, e)


def test_equal_roughness_is_the_isotropic_lobe():
    """alpha_y = alpha is the isotropic model exactly (same code path), and the anisotropic path
    with roughnesses 1e-9 apart agrees with it to 1e-7 relative over random pairs."""
    rng = np.random.default_rng(11)
    wi = rng.normal(size=(20000, 3))
    wo = rng.normal(size=(20000, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    wo[:, 2] = np.abs(wo[:, 2]) * np.sign(wi[:, 2])     # reflection pairs
    for a in (0.05, 0.3, 1.0):
        iso = MicrofacetBRDF(0.1, 0.7, 1.5, a)
        same = MicrofacetBRDF(0.1, 0.7, 1.5, a, alpha_y=a)
        near = MicrofacetBRDF(0.1, 0.7, 1.5, a, alpha_y=a * (1.0 + 1e-9))
        assert not same.anisotropic and near.anisotropic
        f_iso, p_iso = iso.eval_pdf(wi, wo)
        f_same, p_same = same.eval_pdf(wi, wo)
        np.testing.assert_array_equal(f_iso, f_same)
        np.testing.assert_array_equal(p_iso, p_same)
        f_near, p_near = near.eval_pdf(wi, wo)
        np.testing.assert_allclose(f_near, f_iso, rtol=1e-7)
        np.testing.assert_allclose(p_near, p_iso, rtol=1e-7)
    for h in ((0.3, -0.2, 0.93), (0.9, 0.1, 0.05)):
        for a in (0.01, 0.4, 2.0):
            assert math.isclose(ggx_d_aniso(*h, a, a), ggx_d(*h, a), rel_tol=1e-12)
            assert math.isclose(smith_lambda_aniso(*h, a, a), smith_lambda(*h, a), rel_tol=1e-12)


def test_quarter_turn_swaps_the_axes():
    """f with (ax, ay) at (wi, wo) equals f with (ay, ax) at both directions turned by 90 deg
    about the normal (x -> y, y -> -x), and likewise the pdf."""
    rng = np.random.default_rng(12)
    wi = rng.normal(size=(20000, 3))
    wo = rng.normal(size=(20000, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    wo[:, 2] = np.abs(wo[:, 2]) * np.sign(wi[:, 2])

    def turn(w):
        return np.column_stack([-w[:, 1], w[:, 0], w[:, 2]])

    a = MicrofacetBRDF(0.05, 0.9, 1.6, 0.08, alpha_y=0.6)
    b = MicrofacetBRDF(0.05, 0.9, 1.6, 0.6, alpha_y=0.08)
    fa, pa = a.eval_pdf(wi, wo)
    fb, pb = b.eval_pdf(turn(wi), turn(wo))
    np.testing.assert_allclose(fa, fb, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(pa, pb, rtol=1e-12, atol=1e-300)
    # and the lobe really is anisotropic: light along x and along y reflect differently
    ra, ry = a.reflectance(60.0, phi_i_deg=0.0), a.reflectance(60.0, phi_i_deg=90.0)
    assert abs(ra - ry) > 1e-3, (ra, ry)


N_BIHEMI = 1_000_000


@pytest.mark.parametrize("make", [
    lambda: MicrofacetBRDF(0.1, 1.0, 1.6, 0.05, alpha_y=0.5),
    lambda: Leaf(MicrofacetBRDF(0.05, 0.6, 1.5, 0.4, alpha_y=0.08), None,
                 DualMicrofacetBTDF(0.1, 1.4, 0.5, 0.3, 0.5)),
], ids=["brdf", "leaf"])
def test_bihemispherical_averages_over_azimuth(make):
    """Bihemispherical reflectance under isotropic light = E[weight] with the incidence drawn
    cosine-weighted over the hemisphere (every azimuth) and the outgoing direction by the
    model's own sampler (unbiased: tested in test_sampling.py); within 4 standard errors + the
    documented 1e-4 quadrature accuracy (the 1e-3 albedo allowance here)."""
    m = make()
    rng = np.random.default_rng(13)
    u = rng.random((N_BIHEMI, 2))
    r = np.sqrt(u[:, 0])
    phi = 2.0 * np.pi * u[:, 1]
    wi = np.column_stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - u[:, 0])])
    wo, w, _ = m.sample(wi, rng.random((N_BIHEMI, 3)))
    refl = np.where(wo[:, 2] > 0.0, w, 0.0)
    mc, se = refl.mean(), refl.std() / math.sqrt(N_BIHEMI)
    if isinstance(m, Leaf):
        quad = m.bihemispherical("front")[0]
    else:
        quad = m.bihemispherical()[0]
    assert abs(mc - quad) <= 4.0 * se + 1e-3, (mc, se, quad)
    # the azimuth matters: the phi = 0 value alone differs from the mean by more than that
    x, wq = np.polynomial.legendre.leggauss(16)
    mu = 0.5 * (x + 1.0)
    along = sum(2.0 * 0.5 * wk * mk * float(m.reflectance(math.degrees(math.acos(mk))))
                for wk, mk in zip(wq, mu))
    assert abs(along - quad) > 5.0 * se + 1e-3, (along, quad)


def test_albedo_check_covers_azimuths():
    """A BRDF scattering more than it receives is refused; for an anisotropic one the message
    says from which azimuth."""
    with pytest.raises(ValueError, match=r"BRDF albedo .* > 1 .* from azimuth"):
        MicrofacetBRDF(0.9, 1.0, 10.0, 0.05, alpha_y=0.6)
    MicrofacetBRDF(0.3, 1.0, 1.5, 0.05, alpha_y=0.6)   # an ordinary one passes


def test_repr_and_leaf_flags():
    a = MicrofacetBRDF(0.1, 0.5, 1.5, 0.1, alpha_y=0.4)
    assert "alpha_y=0.4" in repr(a) and a.alpha_y == 0.4
    assert "alpha_y" not in repr(MicrofacetBRDF(0.1, 0.5, 1.5, 0.1))
    t = DualMicrofacetBTDF(0.1, 1.4, 0.5, 0.3, 0.5)
    assert Leaf(a, None, t).anisotropic
    assert Leaf(MicrofacetBRDF(0.1, 0.5), a, t).anisotropic
    assert not Leaf(MicrofacetBRDF(0.1, 0.5), None, t).anisotropic
