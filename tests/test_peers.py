"""Cross-checks against a peer renderer, run only where it is installed (`pip install mitsuba`).

Reference: Mitsuba 3's `roughdielectric` BSDF (GGX, Walter et al. 2007, separable Smith G),
an implementation independent of canopyrt's. In its default radiance transport mode Mitsuba's
`eval` returns `f |cos theta_o|` divided by `eta^2` for light entering the denser medium, so
`walter_btdf * |wo.z| / n^2` must equal it. This checks GGX `D`, Smith `G1`, the dielectric
Fresnel term and the generalized half vector, the blocks the dual-microfacet slabs are made of.
"""

import numpy as np
import pytest

from canopyrt.bsdf import walter_btdf

mi = pytest.importorskip("mitsuba")


@pytest.fixture(scope="module")
def scalar_variant():
    if "scalar_rgb" not in mi.variants():
        pytest.skip("mitsuba has no scalar_rgb variant")
    mi.set_variant("scalar_rgb")


@pytest.mark.parametrize("n, alpha", [(1.5, 0.5), (1.33, 0.1), (2.5, 0.2), (1.2, 1.5)])
def test_walter_btdf_equals_mitsuba_roughdielectric(scalar_variant, n, alpha):
    bsdf = mi.load_dict({"type": "roughdielectric", "distribution": "ggx", "alpha": alpha,
                         "int_ior": n, "ext_ior": 1.0})
    ctx = mi.BSDFContext()
    rng = np.random.default_rng(7)
    mine, theirs = [], []
    while len(mine) < 300:
        wi = rng.normal(size=3)
        wi /= np.linalg.norm(wi)
        wi[2] = abs(wi[2])
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*wi)
        # exit directions from Mitsuba's own sampler, so that they fall inside the lobe
        rec, _ = bsdf.sample(ctx, si, float(rng.random()), mi.Point2f(*rng.random(2)))
        wo = np.array([rec.wo[0], rec.wo[1], rec.wo[2]], dtype=float)
        if wo[2] >= 0.0:
            continue  # reflected: not part of the BTDF
        wo /= np.linalg.norm(wo)
        theirs.append(float(bsdf.eval(ctx, si, mi.Vector3f(*wo))[0]))
        mine.append(walter_btdf(wi, wo, n, alpha)[0] * abs(wo[2]) / n**2)
    mine, theirs = np.array(mine), np.array(theirs)
    # Mitsuba computes in single precision: compare to float32 accuracy
    np.testing.assert_allclose(mine, theirs, rtol=2e-4, atol=1e-6 * theirs.max())
    assert np.count_nonzero(theirs) > 250
