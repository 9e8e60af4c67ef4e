"""The public contract of canopyrt.bsdf: shapes, bands, the Leaf, its matched twin, isolation.

References: the issue's contract for shapes; for the matched twin, an independent Monte Carlo
estimate of the leaf's bihemispherical reflectance and transmittance (isotropic incidence drawn
by cosine sampling, scattering by the leaf's own sampler), compared within 4 standard errors.
"""

import subprocess
import sys

import numpy as np
import pytest

from canopyrt.bsdf import DualMicrofacetBTDF, Lambertian, Leaf, MicrofacetBRDF

TABLE2 = dict(kL=0.3, n=1.5, alpha=1.0, alpha2=0.4, beta=1.0)


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_dirs(rng, n, sign):
    v = unit(rng.normal(size=(n, 3)))
    v[:, 2] = sign * np.abs(v[:, 2])
    return v


def test_import_bsdf_alone():
    """`import canopyrt.bsdf` must not pull in the ray-tracing stack (embreex, trimesh)."""
    code = ("import sys, canopyrt.bsdf; "
            "print(','.join(m for m in ('embreex', 'trimesh', 'xarray', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_contract_shapes():
    b = DualMicrofacetBTDF(**TABLE2)
    rng = np.random.default_rng(1)
    wi = unit([0.3, 0.1, 0.9])
    wo = random_dirs(rng, 7, -1.0)
    f = b.eval(wi, wo)
    p = b.pdf(wi, wo)
    assert f.shape == (7,) and p.shape == (7,)
    # (3,) wi broadcasts against (N, 3) wo, and gives the same as an explicit (N, 3) wi
    np.testing.assert_array_equal(f, b.eval(np.tile(wi, (7, 1)), wo))
    wo2, w, pdf = b.sample(wi, rng.random((7, 3)))
    assert wo2.shape == (7, 3) and w.shape == (7,) and pdf.shape == (7,)
    assert np.isscalar(b.dht(15.0)) or np.ndim(b.dht(15.0)) == 0
    assert 0.0 <= b.specular_fraction(0.0) <= 1.0
    assert b.dht([0.0, 30.0]).shape == (2,)


def test_bands_equal_one_band_models():
    """Per-band parameters give, band by band, exactly the single-band model's values."""
    kl = np.array([0.05, 0.3, 0.5])
    n = np.array([1.4, 1.5, 1.8])
    beta = np.array([2.0, 1.0, 0.2])
    b = DualMicrofacetBTDF(kL=kl, n=n, alpha=0.7, alpha2=0.4, beta=beta)
    rng = np.random.default_rng(2)
    wi = unit([0.5, 0.0, 0.8])
    wo = random_dirs(rng, 50, -1.0)
    f = b.eval(wi, wo)
    assert f.shape == (50, 3) and b.bands == 3
    for k in range(3):
        one = DualMicrofacetBTDF(kL=kl[k], n=n[k], alpha=0.7, alpha2=0.4, beta=beta[k])
        np.testing.assert_allclose(f[:, k], one.eval(wi, wo), rtol=1e-13)
        np.testing.assert_allclose(b.dht(20.0)[k], one.dht(20.0), rtol=1e-12)
    # hero-band sampling: directions follow the hero band, weights are each band's own f|cos|/pdf
    u = rng.random((50, 3))
    wo_h, w, pdf = b.sample(wi, u, hero=2)
    wo_1, w_1, pdf_1 = DualMicrofacetBTDF(kL=kl[2], n=n[2], alpha=0.7, alpha2=0.4, beta=beta[2]).sample(wi, u)
    np.testing.assert_allclose(wo_h, wo_1, rtol=1e-13)
    np.testing.assert_allclose(w[:, 2], w_1, rtol=1e-12)
    with pytest.raises(ValueError, match="hero band 3"):
        b.sample(wi, u, hero=3)


def test_slab_terms_recompose_eval():
    """eval = kL/pi + T f_A^alpha2 f_B^(1-alpha2), from either side (the design page's formula)."""
    b = DualMicrofacetBTDF(kL=0.2, n=1.7, alpha=0.6, alpha2=0.3, beta=0.5)
    rng = np.random.default_rng(3)
    for s in (1.0, -1.0):
        wi = random_dirs(rng, 200, s)
        wo = random_dirs(rng, 200, -s)
        fa, fb, t = b.slab_terms(wi, wo)
        expect = 0.2 / np.pi + t * fa ** 0.3 * fb ** 0.7
        np.testing.assert_allclose(b.eval(wi, wo), expect, rtol=1e-10, atol=1e-300)


def test_lambertian_values():
    """Lambertian: rho/pi on the lit side, tau/pi on the other; albedos are rho and tau exactly."""
    lam = Lambertian(0.4, 0.35)
    wi = unit([0.2, 0.3, -0.9])
    assert lam.eval(wi, unit([0.1, 0.0, -1.0]))[0] == pytest.approx(0.4 / np.pi)
    assert lam.eval(wi, unit([0.1, 0.0, 1.0]))[0] == pytest.approx(0.35 / np.pi)
    assert lam.reflectance(40.0) == pytest.approx(0.4, abs=1e-12)
    assert lam.transmittance(40.0, side="back") == pytest.approx(0.35, abs=1e-12)
    with pytest.raises(ValueError, match="rho \\+ tau"):
        Lambertian(0.6, 0.5)


def _mc_bihemispherical(leaf, side, n, seed):
    """Independent estimate: isotropic (cosine-weighted) incidence on `side`, leaf sampling."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, 2))
    r = np.sqrt(u[:, 0])
    wi = np.stack([r * np.cos(2 * np.pi * u[:, 1]), r * np.sin(2 * np.pi * u[:, 1]),
                   side * np.sqrt(1 - u[:, 0])], axis=1)
    wo, w, pdf = leaf.sample(wi, rng.random((n, 3)))
    refl = np.where(wo[:, 2] * wi[:, 2] > 0, w, 0.0)
    tran = np.where(wo[:, 2] * wi[:, 2] < 0, w, 0.0)
    se = lambda x: x.std() / np.sqrt(n)  # noqa: E731
    return refl.mean(), se(refl), tran.mean(), se(tran)


def test_matched_lambertian_conserves_hemispherical_energy():
    front = MicrofacetBRDF(kd=0.08, ks=0.4, n=1.45, alpha=0.25)
    back = MicrofacetBRDF(kd=0.15, ks=0.2, n=1.4, alpha=0.5)
    leaf = Leaf(front, back, DualMicrofacetBTDF(kL=0.25, n=1.45, alpha=0.6, alpha2=0.6, beta=0.5))
    twin = leaf.matched_lambertian()
    assert isinstance(twin.front, Lambertian) and isinstance(twin.btdf, Lambertian)
    rf, srf, tf, stf = _mc_bihemispherical(leaf, 1.0, 400_000, 11)
    rb, srb, tb, stb = _mc_bihemispherical(leaf, -1.0, 400_000, 12)
    assert abs(twin.front.rho - rf) < 4 * srf + 1e-3
    assert abs(twin.back.rho - rb) < 4 * srb + 1e-3
    # reciprocity makes the bihemispherical transmittance the same from both sides
    assert abs(twin.btdf.tau - tf) < 4 * stf + 1e-3
    assert abs(twin.btdf.tau - tb) < 4 * stb + 1e-3
    # and the twin's own hemispherical values are its parameters
    assert twin.bihemispherical("front")[0] == pytest.approx(twin.front.rho, abs=1e-6)
    assert twin.bihemispherical("back")[1] == pytest.approx(twin.btdf.tau, abs=1e-6)


def test_matched_lambertian_per_band():
    bt = DualMicrofacetBTDF(kL=[0.05, 0.15], n=[1.5, 1.4], alpha=[0.8, 0.5], alpha2=0.4, beta=[2.0, 0.3])
    leaf = Leaf(MicrofacetBRDF([0.05, 0.2], 0.2, 1.5, 0.3), None, bt)
    twin = leaf.matched_lambertian()
    assert twin.bands == 2
    for k in range(2):
        one = Leaf(MicrofacetBRDF([0.05, 0.2][k], 0.2, 1.5, 0.3), None, DualMicrofacetBTDF(
            kL=[0.05, 0.15][k], n=[1.5, 1.4][k], alpha=[0.8, 0.5][k], alpha2=0.4, beta=[2.0, 0.3][k]))
        t1 = one.matched_lambertian()
        assert twin.front.rho[k] == pytest.approx(t1.front.rho, rel=1e-12)
        assert twin.btdf.tau[k] == pytest.approx(t1.btdf.tau, rel=1e-12)


def test_leaf_refuses_albedo_above_one():
    """A leaf scattering more than it receives is refused, naming the band, even when each of
    its parts alone conserves energy; a BTDF transmitting more than all the light is refused
    by itself."""
    with pytest.raises(ValueError, match="BTDF albedo .* band 1"):
        DualMicrofacetBTDF(kL=[0.3, 0.6], n=1.5, alpha=1.0, alpha2=0.4, beta=[1.0, 0.001])
    bt = DualMicrofacetBTDF(kL=[0.3, 0.5], n=1.5, alpha=1.0, alpha2=0.4, beta=1.0)
    with pytest.raises(ValueError, match="leaf albedo .* band 1"):
        Leaf(Lambertian([0.1, 0.6]), None, bt)
    # the same leaf without the offending band is accepted
    Leaf(Lambertian(0.1), None, DualMicrofacetBTDF(kL=0.3, n=1.5, alpha=1.0, alpha2=0.4, beta=1.0))


def test_leaf_rejects_wrong_parts():
    bt = DualMicrofacetBTDF(**TABLE2)
    with pytest.raises(ValueError, match="transmittance"):
        Leaf(Lambertian(0.1, 0.2), None, bt)
    with pytest.raises(TypeError, match="btdf"):
        Leaf(Lambertian(0.1), None, MicrofacetBRDF(0.1, 0.1))
    with pytest.raises(ValueError, match="bands"):
        Leaf(Lambertian([0.1, 0.2]), None, DualMicrofacetBTDF(kL=[0.1, 0.2, 0.3], n=1.5, alpha=1.0,
                                                               alpha2=0.4, beta=1.0))


def test_leaf_parts_agree_with_components():
    """The leaf's f is the lit side's BRDF for reflection and the BTDF for transmission."""
    front = MicrofacetBRDF(0.1, 0.3, 1.5, 0.3)
    back = MicrofacetBRDF(0.2, 0.1, 1.4, 0.6)
    bt = DualMicrofacetBTDF(**TABLE2)
    leaf = Leaf(front, back, bt)
    rng = np.random.default_rng(5)
    wi_f = random_dirs(rng, 100, 1.0)
    wi_b = random_dirs(rng, 100, -1.0)
    up = random_dirs(rng, 100, 1.0)
    down = random_dirs(rng, 100, -1.0)
    np.testing.assert_allclose(leaf.eval(wi_f, up), front.eval(wi_f, up), rtol=1e-13)
    np.testing.assert_allclose(leaf.eval(wi_b, down), back.eval(wi_b, down), rtol=1e-13)
    np.testing.assert_allclose(leaf.eval(wi_f, down), bt.eval(wi_f, down), rtol=1e-13)
    np.testing.assert_allclose(leaf.eval(wi_b, up), bt.eval(wi_b, up), rtol=1e-13)
    a = leaf.albedo([0.0, 45.0])
    assert a.shape == (2,)
    np.testing.assert_allclose(a, front.reflectance([0.0, 45.0]) + bt.dht([0.0, 45.0]), atol=3e-3)
