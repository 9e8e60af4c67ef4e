"""The leaf BRDF's masking roughness (``MicrofacetBRDF(..., masking=c)``): the glinting facets'
lobe under the masking and shadowing of a surface ``c`` times rougher than they are.

Independent references:
* the lobe written here from the angles with numpy (Walter et al. 2007's GGX ``D`` and Smith's
  ``Lambda`` of the roughness ``c alpha``, the unpolarised Fresnel factor), not from the kernel's
  functions;
* ``c = 1`` is the plain model bit for bit (values, pdfs and samples);
* reciprocity, and the energy bound: ``G2`` only falls as the masking roughness grows, so the
  masked lobe's albedo (the library's quadrature) is below the plain lobe's at every incidence
  and falls with ``c``;
* sampling is the plain lobe's: the sampled directions are the same, and the pdf does not
  depend on ``c``.
The chi-square agreement of sampler and pdf and the hard-case grid are in test_sampling.py and
test_hard_cases.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from canopyrt.bsdf import DualMicrofacetBTDF, Leaf, MicrofacetBRDF
from test_brdf_extended import assert_same_bit_for_bit


def _dirs(n, rng, side=1.0):
    u, v = rng.random(n), rng.random(n)
    z = side * np.sqrt(u)
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(2 * np.pi * v), s * np.sin(2 * np.pi * v), z], 1)


def fresnel(c, n):
    g = np.sqrt(n * n - 1.0 + c * c)
    a, b = (g - c) / (g + c), (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
    return 0.5 * a * a * (1.0 + b * b)


def masked_reference(wi, wo, kd, ks, n, alpha, c):
    """kd/pi + ks F D_alpha G2_(c alpha) / (4 cos_i cos_o), the angles from arccos."""
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    th = np.arccos(h[:, 2])
    d = 1.0 / (np.pi * alpha ** 2 * np.cos(th) ** 4 * (1.0 + np.tan(th) ** 2 / alpha ** 2) ** 2)

    def lam(w):
        t = np.tan(np.arccos(w[:, 2]))
        return 0.5 * (np.sqrt(1.0 + (c * alpha * t) ** 2) - 1.0)

    g2 = 1.0 / (1.0 + lam(wi) + lam(wo))
    f = fresnel(np.sum(wi * h, 1), n)
    return kd / np.pi + ks * f * d * g2 / (4.0 * wi[:, 2] * wo[:, 2])


@pytest.mark.parametrize("c", [1.0, 2.0, 7.5])
def test_masked_lobe_is_the_formula(c):
    rng = np.random.default_rng(5)
    wi, wo = _dirs(4000, rng), _dirs(4000, rng)
    keep = (wi[:, 2] > 0.02) & (wo[:, 2] > 0.02)
    wi, wo = wi[keep], wo[keep]
    got = MicrofacetBRDF(0.1, 0.8, 1.6, 0.25, masking=c).eval(wi, wo)
    np.testing.assert_allclose(got, masked_reference(wi, wo, 0.1, 0.8, 1.6, 0.25, c), rtol=1e-10)


def test_masking_one_is_the_plain_model_bit_for_bit():
    assert_same_bit_for_bit(MicrofacetBRDF(0.2, 0.6, 1.5, 0.2, 0.4, sigma=0.3, alpha_b=0.7, w_b=0.3),
                            MicrofacetBRDF(0.2, 0.6, 1.5, 0.2, 0.4, sigma=0.3, alpha_b=0.7, w_b=0.3, masking=1.0))


def test_masked_lobe_is_reciprocal_on_both_sides():
    rng = np.random.default_rng(7)
    b = MicrofacetBRDF(0.05, 1.0, 1.5, 0.1, 0.4, alpha_b=0.6, w_b=0.4, masking=3.0)
    for side in (1.0, -1.0):
        wi, wo = _dirs(3000, rng, side), _dirs(3000, rng, side)
        np.testing.assert_allclose(b.eval(wi, wo), b.eval(wo, wi), rtol=1e-12)


def test_masking_only_removes_light():
    """Albedo at each incidence: plain > masked 2 > masked 8, the diffuse term alone below all."""
    thetas = [0.0, 30.0, 60.0, 80.0]
    albedo = {c: np.array([MicrofacetBRDF(0.0, 1.0, 1.5, 0.3, masking=c).dhr(t) for t in thetas])
              for c in (1.0, 2.0, 8.0)}
    assert np.all(albedo[1.0] > albedo[2.0]) and np.all(albedo[2.0] > albedo[8.0])
    assert np.all(albedo[8.0] > 0.0)


def test_sampling_is_the_facets_and_the_pdf_ignores_masking():
    rng = np.random.default_rng(9)
    wi = _dirs(3000, rng)
    u = rng.random((3000, 3))
    plain = MicrofacetBRDF(0.1, 0.9, 1.5, 0.3)
    masked = MicrofacetBRDF(0.1, 0.9, 1.5, 0.3, masking=5.0)
    wo_p, f_p, pdf_p = plain.sample(wi, u)
    wo_m, f_m, pdf_m = masked.sample(wi, u)
    np.testing.assert_array_equal(wo_p, wo_m)
    np.testing.assert_array_equal(pdf_p, pdf_m)
    assert np.all(f_m <= f_p + 1e-15) and np.any(f_m < 0.9 * f_p)


def test_leaf_sides_carry_their_own_masking():
    front = MicrofacetBRDF(0.05, 0.5, 1.5, 0.2, masking=4.0)
    back = MicrofacetBRDF(0.1, 0.3, 1.4, 0.4)
    leaf = Leaf(front, back, DualMicrofacetBTDF(0.1, 1.4, 0.5, 0.3, 0.5))
    rng = np.random.default_rng(11)
    for side, brdf in ((1.0, front), (-1.0, back)):
        wi, wo = _dirs(1000, rng, side), _dirs(1000, rng, side)
        np.testing.assert_allclose(leaf.eval(wi, wo), brdf.eval(wi, wo), rtol=1e-13)
    assert "masking=4.0" in repr(front)
