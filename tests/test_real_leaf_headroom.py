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
* the held-out views of noise-free data: predicted to rounding by the model that made them;
* the per-leaf patterns against residuals built from them: a gain, a diffuse shape and a lobe
  factor per view removed to rounding (also when chosen on half the wavelengths), a smooth shape
  predicted on held-out views to rounding, and a random gain per view not predicted by its
  neighbours;
* the residual table (residuals.py) on a tilted leaf made here: its diffuse part and lobe are
  the made leaf's ``kd`` and library lobe in the leaf's frame, and add up to the residual.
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


# ----------------------------------------------------------------------- one pattern per leaf

def _pattern_table(rel_of, rng, leaves=("a", "b"), wls=(500.0, 700.0, 900.0, 1300.0, 1600.0, 2100.0)):
    """A residual table of the headroom's form whose residual is ``rel_of(meas, kd, spec, wl
    index)`` (arrays over the views), with measured values, diffuse and lobe parts drawn here."""
    rows = {k: [] for k in ("leaf", "wl", "theta_o", "phi_o", "rel", "meas", "kd", "spec")}
    for s in leaves:
        for i, w in enumerate(wls):
            kd = rng.uniform(0.3, 0.9)
            spec = rng.uniform(0.05, 0.6, THETA_O.size)
            meas = kd + spec + rng.normal(0, 0.01, THETA_O.size)
            rows["leaf"] += [s] * THETA_O.size
            rows["wl"] += [w] * THETA_O.size
            rows["theta_o"] += list(THETA_O)
            rows["phi_o"] += list(PHI_O)
            rows["rel"] += list(rel_of(meas, kd, spec, i))
            rows["meas"] += list(meas)
            rows["kd"] += [kd] * THETA_O.size
            rows["spec"] += list(spec)
    return {k: np.asarray(v) for k, v in rows.items()}, list(leaves), list(wls)


def test_leaf_matrices_put_every_view_in_its_column_whatever_the_row_order():
    rng = np.random.default_rng(2)
    table, leaves, wls = _pattern_table(lambda m, kd, sp, i: np.full(THETA_O.size, i), rng)
    order = rng.permutation(table["leaf"].size)                 # rows shuffled
    shuffled = {k: v[order] for k, v in table.items()}
    to, po, f = H.leaf_matrices(shuffled, "a", wls)
    assert to.size == THETA_O.size
    sel = table["leaf"] == "a"
    for i, w in enumerate(wls):
        m = sel & (table["wl"] == w)
        for t, p, x in zip(table["theta_o"][m], table["phi_o"][m], table["meas"][m]):
            j = np.flatnonzero((to == t) & (po == p))
            assert j.size == 1 and f["meas"][i, j[0]] == x
        assert np.all(f["rel"][i] == i)


def test_patterns_remove_what_they_hold_and_predict_only_what_is_smooth():
    rng = np.random.default_rng(7)
    gain = rng.normal(0, 0.03, THETA_O.size)
    table, leaves, wls = _pattern_table(lambda m, kd, sp, i: gain * m, rng)
    out = H.patterns(table, leaves, wls)
    base = out["adopted model"][1]
    assert base > 1e-2
    # a gain per view, the same at every wavelength: removed, and found again from half the wavelengths
    assert out["a gain per view"][1] < 1e-12 and out["a gain per view"][2] < 1e-12
    assert out["a gain per view"][0] == THETA_O.size and out["a gain per view"][3] is None
    # a random gain per view is no smooth shape: its other views do not predict a held-out one
    for d in H.PATTERN_DEGREES:
        assert out[f"a smooth diffuse shape, degree {d}"][3] > 0.9 * base

    shape = H.legendre_basis(THETA_O, PHI_O, 2) @ rng.normal(0, 0.02, 6)
    table, leaves, wls = _pattern_table(lambda m, kd, sp, i: kd * shape, rng)
    out = H.patterns(table, leaves, wls)
    assert out["adopted model"][1] > 1e-3
    assert out["a smooth diffuse shape, degree 1"][1] > 1e-4     # degree 1 cannot hold degree 2
    for d in (2, 3, 4):                                           # from degree 2 on: removed and predicted
        _, fitted, other, held = out[f"a smooth diffuse shape, degree {d}"]
        assert fitted < 1e-12 and other < 1e-12 and held < 1e-12
    assert out["a smooth diffuse shape, degree 2"][0] == 6 and out["a smooth diffuse shape, degree 4"][0] == 15
    assert out["a diffuse shape per view"][1] < 1e-12

    lobe = rng.normal(0, 0.05, THETA_O.size)
    table, leaves, wls = _pattern_table(lambda m, kd, sp, i: kd * shape + sp * lobe, rng)
    out = H.patterns(table, leaves, wls)
    assert out["a diffuse shape per view"][1] > 1e-3             # the lobe's part is left
    assert out["a diffuse shape and a lobe factor per view"][1] < 1e-12
    assert out["a diffuse shape and a lobe factor per view"][0] == 2 * THETA_O.size
    assert out["a smooth diffuse shape, degree 4"][3] > 1e-3      # a diffuse shape cannot predict the lobe's part

    smooth_lobe = H.legendre_basis(THETA_O, PHI_O, 3) @ rng.normal(0, 0.03, 10)
    table, leaves, wls = _pattern_table(lambda m, kd, sp, i: kd * shape + sp * smooth_lobe, rng)
    out = H.patterns(table, leaves, wls)
    assert out["a smooth diffuse shape and lobe factor, degree 2"][1] > 1e-4
    for d in (3, 4):
        _, fitted, other, held = out[f"a smooth diffuse shape and lobe factor, degree {d}"]
        assert fitted < 1e-12 and other < 1e-12 and held < 1e-12
    assert out["a smooth diffuse shape and lobe factor, degree 3"][0] == 20


def test_the_residual_table_splits_the_model_into_its_diffuse_part_and_its_lobe():
    """On a tilted leaf made here (Gram-Schmidt frame, the library's ``MicrofacetBRDF.eval``),
    fitted without noise: the residuals vanish, the diffuse part is ``kd`` over the mean, the
    lobe is the library's lobe alone in the leaf's frame over the mean, and the three fields add
    up to the residual."""
    import xarray as xr

    from canopyrt.fit import fit_brdf

    R = _load("residuals")
    tilt, az, theta_i = 6.0, 50.0, 30.0
    ti = np.r_[theta_i, np.full(THETA_O.size, theta_i)]
    to, po = np.r_[0.0, THETA_O], np.r_[0.0, PHI_O]
    t, o, p = np.radians(ti), np.radians(to), np.radians(po)
    wi = np.stack([np.sin(t), 0 * t, np.cos(t)], 1)
    wo = np.stack([np.sin(o) * np.cos(p), np.sin(o) * np.sin(p), np.cos(o)], 1)
    nz = np.array([math.sin(math.radians(tilt)) * math.cos(math.radians(az)),
                   math.sin(math.radians(tilt)) * math.sin(math.radians(az)), math.cos(math.radians(tilt))])
    e1 = np.array([1.0, 0.0, 0.0]) - nz[0] * nz
    e1 /= np.linalg.norm(e1)
    frame = np.stack([e1, np.cross(nz, e1), nz])
    li, lo = wi @ frame.T, wo @ frame.T
    kd, n, alpha = np.array([0.1, 0.3]), np.array([1.7, 1.5]), np.array([0.25, 0.3])
    lobe = np.pi * MicrofacetBRDF(np.zeros(2), np.ones(2), n, alpha, check=False).eval(li, lo).reshape(ti.size, 2)
    y = (kd[None, :] + lobe) * (li[:, 2] / wi[:, 2])[:, None]
    wl = np.array([600.0, 1200.0])
    ds = xr.Dataset({"bcrf": (("view", "wavelength"), y, {"units": "1"})},
                    coords={"wavelength": wl, "sample": ("view", np.full(ti.size, "leaf")), "theta_i": ("view", ti),
                            "theta_o": ("view", to), "phi_o": ("view", po)},
                    attrs={"quantity": "bcrf", "source": "test"})
    res = fit_brdf(ds, tilt=True, workers=1, progress=False)
    rows = R.residual_table(ds, res, ["leaf"], list(wl))
    for j, w in enumerate(wl):
        got = [r for r in rows if r[1] == w and not r[6]]
        rel, meas, diffuse, spec = (np.array([r[k] for r in got]) for k in (5, 7, 8, 9))
        np.testing.assert_allclose(diffuse + spec - meas, rel, atol=1e-12)
        assert np.max(np.abs(rel)) < 5e-3
        # the leaf frame's measured value is the made BCRF before the tilt's rescaling: kd + lobe
        views = [k for k in range(ti.size) if any(r[2] == to[k] and r[3] == po[k] for r in got)]
        scale = np.mean(kd[j] + lobe[views, j])                   # the mean the fields are relative to
        np.testing.assert_allclose(meas * scale, kd[j] + lobe[views, j], rtol=5e-3)
        np.testing.assert_allclose(diffuse * scale, kd[j], rtol=5e-3)
        np.testing.assert_allclose(spec * scale, lobe[views, j], rtol=5e-3, atol=1e-4)
