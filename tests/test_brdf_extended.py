"""The extended leaf BRDF: Oren-Nayar's rough diffuse base (``sigma``) and a second specular
lobe (``alpha_b``, its share ``w_b``).

Independent references:
* Oren and Nayar's qualitative model (1994, SIGGRAPH, eq. 30) written here from the zenith and
  azimuth angles (``arccos``, ``arctan2``), not from the kernel's direction components;
* its albedo at normal incidence, ``kd A`` (the groove term vanishes with ``sin theta_i``);
* linearity: the two-lobe BRDF is ``(1 - w_b)`` times the one-lobe BRDF of roughness ``alpha``
  plus ``w_b`` times that of ``alpha_b``, each evaluated by the unextended model;
* the neutral values (``sigma = 0``, ``w_b = 0``) give the one-lobe model bit for bit.
The sampler's agreement with its pdf (chi-square), albedos by three routes, reciprocity and the
hard-case grid are in test_sampling.py and test_hard_cases.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from canopyrt.bsdf import DualMicrofacetBTDF, Leaf, MicrofacetBRDF


def _dirs(n, rng, side=1.0):
    u, v = rng.random(n), rng.random(n)
    z = side * np.sqrt(u)
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(2 * np.pi * v), s * np.sin(2 * np.pi * v), z], 1)


def oren_nayar_reference(wi, wo, kd, sigma):
    """kd/pi (A + B max(0, cos(phi_i - phi_o)) sin(alpha) tan(beta)) from the angles."""
    ti, to = np.arccos(np.abs(wi[:, 2])), np.arccos(np.abs(wo[:, 2]))
    pi_, po = np.arctan2(wi[:, 1], wi[:, 0]), np.arctan2(wo[:, 1], wo[:, 0])
    s2 = sigma * sigma
    a = 1.0 - 0.5 * s2 / (s2 + 0.33)
    b = 0.45 * s2 / (s2 + 0.09)
    return kd / np.pi * (a + b * np.maximum(0.0, np.cos(pi_ - po)) * np.sin(np.maximum(ti, to))
                         * np.tan(np.minimum(ti, to)))


@pytest.mark.parametrize("sigma", [0.1, 0.4, 1.0, 3.0])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_rough_base_is_oren_nayar(sigma, side):
    rng = np.random.default_rng(int(sigma * 10) + (side > 0))
    wi, wo = _dirs(4000, rng, side), _dirs(4000, rng, side)
    f = MicrofacetBRDF(0.4, 0.0, sigma=sigma).eval(wi, wo)
    np.testing.assert_allclose(f, oren_nayar_reference(wi, wo, 0.4, sigma), rtol=1e-11)


@pytest.mark.parametrize("sigma", [0.2, 0.5, 1.5])
def test_rough_base_albedo_at_normal_incidence_is_kd_a(sigma):
    s2 = sigma * sigma
    a = 1.0 - 0.5 * s2 / (s2 + 0.33)
    assert float(MicrofacetBRDF(0.5, 0.0, sigma=sigma).dhr(0.0)) == pytest.approx(0.5 * a, abs=2e-5)


def test_rough_base_brightens_toward_the_source_at_grazing():
    """Back-scattering: seen from the source's side at 60 deg, brighter than Lambert's kd/pi,
    and brighter than seen from the opposite azimuth (which Oren-Nayar leaves at A kd/pi)."""
    b = MicrofacetBRDF(0.4, 0.0, sigma=0.5)
    t = np.radians(60.0)
    wi = np.array([[np.sin(t), 0.0, np.cos(t)]])
    back = b.eval(wi, wi)[0]
    forward = b.eval(wi, wi * np.array([-1.0, -1.0, 1.0]))[0]
    assert back > 0.4 / np.pi > forward


@pytest.mark.parametrize("aniso", [False, True])
def test_second_lobe_is_the_share_weighted_mixture(aniso):
    rng = np.random.default_rng(7 + aniso)
    wi, wo = _dirs(4000, rng), _dirs(4000, rng)
    ay = 0.35 if aniso else None
    two = MicrofacetBRDF(0.1, 0.8, 1.6, 0.12, ay, sigma=0.0, alpha_b=0.7, w_b=0.3).eval(wi, wo)
    a = MicrofacetBRDF(0.1, 0.8, 1.6, 0.12, ay).eval(wi, wo)
    b = MicrofacetBRDF(0.1, 0.8, 1.6, 0.7).eval(wi, wo)
    np.testing.assert_allclose(two, 0.7 * a + 0.3 * b, rtol=1e-12)


def test_neutral_values_are_the_one_lobe_model_bit_for_bit():
    assert_same_bit_for_bit(MicrofacetBRDF(0.2, 0.6, 1.5, 0.2, 0.4),
                            MicrofacetBRDF(0.2, 0.6, 1.5, 0.2, 0.4, sigma=0.0, alpha_b=0.9, w_b=0.0))


def assert_same_bit_for_bit(a, b, seed=3, n=2000):
    """``a`` and ``b`` give identical values, pdfs and samples on random directions of the front."""
    rng = np.random.default_rng(seed)
    wi, wo = _dirs(n, rng), _dirs(n, rng)
    for x, y in zip(a.eval_pdf(wi, wo), b.eval_pdf(wi, wo)):
        np.testing.assert_array_equal(x, y)
    u = rng.random((n, 3))
    for x, y in zip(a.sample(wi, u), b.sample(wi, u)):
        np.testing.assert_array_equal(x, y)


def test_a_share_needs_its_roughness_and_bounds_are_checked():
    with pytest.raises(ValueError, match="alpha_b"):
        MicrofacetBRDF(0.1, 0.5, w_b=0.3)
    with pytest.raises(ValueError, match="w_b"):
        MicrofacetBRDF(0.1, 0.5, alpha_b=0.5, w_b=1.5)
    with pytest.raises(ValueError, match="sigma"):
        MicrofacetBRDF(0.1, 0.5, sigma=-0.1)


def test_a_white_rough_base_is_refused_above_albedo_one():
    """Oren-Nayar's qualitative base reflects up to 1.015 kd at grazing incidence (sigma near
    0.2): a white one is refused, a leaf-like one is not."""
    with pytest.raises(ValueError, match="albedo"):
        MicrofacetBRDF(1.0, 0.0, sigma=0.2)
    MicrofacetBRDF(0.6, 0.3, 1.5, 0.3, sigma=0.2, alpha_b=0.6, w_b=0.4)


def test_leaf_sides_carry_their_own_extension():
    """A leaf reflects by its lit side's BRDF: each side's rough base and second lobe (front +z,
    back -z), the transmission untouched."""
    front = MicrofacetBRDF(0.05, 0.5, 1.5, 0.1, 0.3, sigma=0.4, alpha_b=0.7, w_b=0.3)
    back = MicrofacetBRDF(0.1, 0.3, 1.4, 0.4, sigma=0.6, alpha_b=0.1, w_b=0.5)
    btdf = DualMicrofacetBTDF(0.1, 1.4, 0.5, 0.3, 0.5)
    leaf = Leaf(front, back, btdf)
    rng = np.random.default_rng(11)
    for side, brdf in ((1.0, front), (-1.0, back)):
        wi, wo = _dirs(1000, rng, side), _dirs(1000, rng, side)
        np.testing.assert_allclose(leaf.eval(wi, wo), brdf.eval(wi, wo), rtol=1e-13)
        wt = _dirs(1000, rng, -side)
        np.testing.assert_allclose(leaf.eval(wi, wt), btdf.eval(wi, wt), rtol=1e-13)
