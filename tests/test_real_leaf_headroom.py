"""The pieces of the real-leaf study's headroom measure (experiments/real_leaf_fits/headroom.py).

References, each independent of the code under test:
* the adopted model and the second lobe against the bsdf library's public ``MicrofacetBRDF.eval``
  (``pi f``, ``kd`` plus a mixture of two lobes with one ``n``), on a level leaf;
* a folded Lambertian leaf against the closed form: its two halves' normals built here by
  Rodrigues' rotation, each half's radiance ``kd E cos(n, wi) / pi`` weighted by its area seen
  from the view, over a level panel's ``E cos(theta_i)``;
* Oren and Nayar's factor against its own limits (1 at ``sigma = 0``; reciprocity) and against
  the candidates' implementation (candidates.py, written for a source at azimuth 0);
* the ladder against residuals built from its own basis (removed to rounding from the degree
  that holds them) and a per-view pattern repeated at every wavelength (removed entirely);
* the held-out views of noise-free data: predicted to rounding by the model that made them.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HERE = os.path.join(ROOT, "experiments", "real_leaf_fits")
sys.path.insert(0, HERE)


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(HERE, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


H = _load("headroom")
C = _load("candidates")

from canopyrt.bsdf import MicrofacetBRDF  # noqa: E402
from canopyrt.fit import kernels as K  # noqa: E402

THETA_O = np.repeat([10.0, 20.0, 30.0, 40.0, 50.0, 60.0], 7)
PHI_O = np.tile([0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0], 6)


def views(theta_i=30.0):
    return K.goniometer_dirs(np.full(THETA_O.size, theta_i), THETA_O, PHI_O, transmission=False)


def test_the_adopted_model_and_a_second_lobe_are_the_library_lobes():
    d = views()
    wi, wo = d[:, :3], d[:, 3:]
    kd, n, ax, ay, a2, w = 0.2, 1.45, 0.15, 0.35, 0.6, 0.3
    level = H.facets(d, 0.0, 0.0)
    p = np.array([kd, 1.0, n, ax, ay])
    lobe1 = math.pi * MicrofacetBRDF(0.0, 1.0, n, ax, alpha_y=ay).eval(wi, wo)
    lobe2 = math.pi * MicrofacetBRDF(0.0, 1.0, n, a2).eval(wi, wo)
    np.testing.assert_allclose(H.model(level, p, {}), kd + lobe1, rtol=1e-9)
    np.testing.assert_allclose(H.model(level, p, {"alpha2": a2, "w": w}), kd + (1 - w) * lobe1 + w * lobe2, rtol=1e-9)


def _rotate(v, axis, ang):
    axis = axis / np.linalg.norm(axis)
    return v * math.cos(ang) + np.cross(axis, v) * math.sin(ang) + axis * (axis @ v) * (1 - math.cos(ang))


@pytest.mark.parametrize("delta,beta", [(6.0, 0.0), (9.0, 60.0), (4.0, 135.0)])
def test_a_folded_lambertian_leaf_matches_the_closed_form(delta, beta):
    d = views(40.0)
    kd = 0.3
    got = H.model(H.facets(d, 0.0, 0.0, delta, beta), np.array([kd, 1.0, 1.0, 0.3, 0.3]), {})  # n = 1: no lobe
    b = math.radians(beta)
    fold_axis = np.array([math.cos(b), math.sin(b), 0.0])
    normals = [_rotate(np.array([0.0, 0.0, 1.0]), fold_axis, s * math.radians(delta)) for s in (1, -1)]
    wi, wo = d[:, :3], d[:, 3:]
    num = sum(np.maximum(wo @ nk, 0) * np.maximum(wi @ nk, 0) for nk in normals)
    den = sum(np.maximum(wo @ nk, 0) for nk in normals)
    np.testing.assert_allclose(got, kd * num / den / wi[:, 2], rtol=1e-9)


def test_oren_nayar_factor_limits_and_the_candidates_implementation():
    d = views(35.0)
    assert np.allclose(H.oren_nayar_factor(d, 0.0), 1.0)
    swapped = np.concatenate([d[:, 3:], d[:, :3]], axis=1)
    np.testing.assert_allclose(H.oren_nayar_factor(d, 0.4), H.oren_nayar_factor(swapped, 0.4), rtol=1e-12)
    # candidates.py: source at azimuth 0 in its own directions (phi_o = 0 on the source's side)
    wi, wo = C.directions(np.full(THETA_O.size, 35.0), THETA_O, PHI_O)
    np.testing.assert_allclose(H.oren_nayar_factor(np.concatenate([wi, wo], axis=1), 0.4),
                               C.oren_nayar(wi, wo, 1.0, 0.4), rtol=1e-12)
    assert np.all(H.oren_nayar_factor(d, 0.4)[PHI_O == 0.0] > H.oren_nayar_factor(d, 0.4)[PHI_O == 180.0])


def test_the_ladder_removes_what_its_basis_holds():
    rng = np.random.default_rng(5)
    wls = [500.0, 900.0, 1600.0]
    leaves = ["a", "b"]
    rows = {"leaf": [], "wl": [], "theta_o": [], "phi_o": [], "rel": []}
    basis2 = H.legendre_basis(THETA_O, PHI_O, 2)[:, 1:]          # degree 2 without the constant
    for s in leaves:
        for w in wls:
            rows["leaf"] += [s] * THETA_O.size
            rows["wl"] += [w] * THETA_O.size
            rows["theta_o"] += list(THETA_O)
            rows["phi_o"] += list(PHI_O)
            rows["rel"] += list(basis2 @ rng.normal(0, 0.01, basis2.shape[1]))
    table = {k: np.asarray(v) for k, v in rows.items()}
    steps = H.ladder(table, leaves, wls)
    assert steps[0] > 1e-3 and steps[2] > 1e-4                   # degree 1 cannot hold degree 2
    assert steps[5] < 1e-12 and steps[9] < 1e-12 and steps[14] < 1e-12
    # one pattern repeated at every wavelength of a leaf: the per-view value removes it
    same = dict(table, rel=np.tile(rng.normal(0, 0.02, THETA_O.size), len(leaves) * len(wls)))
    assert H.ladder(same, leaves, wls)["per view"] < 1e-15


def test_a_refit_of_noise_free_two_lobe_data_reaches_rounding():
    d = views(30.0)
    wi, wo = d[:, :3], d[:, 3:]
    kd, n, ax, ay, a2, w = 0.1, 1.5, 0.2, 0.3, 0.08, 0.4
    y = kd + math.pi * ((1 - w) * MicrofacetBRDF(0.0, 1.0, n, ax, alpha_y=ay).eval(wi, wo)
                        + w * MicrofacetBRDF(0.0, 1.0, n, a2).eval(wi, wo))
    lower = np.array([0.0, 0.0, 1.0, 0.02, 0.02])
    upper = np.array([0.6, 1.0, 10.0, 1.0, 1.0])
    start = np.array([0.12, 1.0, 1.6, 0.25, 0.25])
    level = H.facets(d, 0.0, 0.0)
    adopted, _, _, _ = H.refit(level, y, start, ("adopted",), lower, upper)
    two, extra, _, _ = H.refit(level, y, start, ("second lobe",), lower, upper)
    assert two < 1e-6 < adopted
    assert extra == pytest.approx([a2, w], rel=1e-3)
    # views held out: the model that made the data predicts them; the adopted one no better
    # than it fits them
    assert H.held_out_nrmse(level, y, start, ("second lobe",), lower, upper) < 1e-5
    assert H.held_out_nrmse(level, y, start, ("adopted",), lower, upper) > adopted


def test_an_extension_at_its_neutral_value_is_unused_not_on_a_bound():
    names, lo, hi, neutral = ["sigma", "alpha2", "w"], [0.0, 0.02, 0.0], [1.5, 1.0, 1.0], [0.0, 0.3, 0.0]
    state = lambda x: H.extension_state(names, x, lo, hi, neutral)  # noqa: E731
    assert state([0.0, 1.0, 0.0]) == H.UNUSED          # no share: alpha2 means nothing, even on a bound
    assert state([0.0, 0.5, 0.2]) == H.IN_USE
    assert state([1.5, 0.5, 0.2]) == H.FAR_BOUND       # sigma would go beyond 1.5
    assert state([0.4, 0.02, 0.3]) == H.FAR_BOUND      # a used lobe as sharp as allowed
    assert state([0.4, 0.3, 1.0]) == H.FAR_BOUND       # all the light in the second lobe
