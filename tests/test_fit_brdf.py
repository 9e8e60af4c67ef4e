"""Tests of fit_brdf (Lambertian + GGX BRDF fitted to reflectance factors, BCRF).

Independent reference: measurements made by the local generator of test_fit_btdf (GRIT-T
pattern, observer on the source's side, values ``pi * MicrofacetBRDF(...).eval`` through the
public class). Tolerances: noise-free recovery to 1 % with NRMSE < 1e-3 (the issue's target);
noisy NRMSE against the linearized expectation ``sum sigma_i^2 (1 - h_ii)`` (Jacobian by central
differences of the class) within 4 standard errors.
"""

from __future__ import annotations

import numpy as np
import pytest

from canopyrt.bsdf import MicrofacetBRDF
from canopyrt.fit import kernels as K
from canopyrt.fit.brdf import DEFAULT_BOUNDS, DEFAULT_INIT, fit_brdf

from test_fit_btdf import clean_values, goniometer, pattern, stack

NAMES = ("kd", "ks", "n", "alpha")


def fit4(*args, **kw):
    """The four-parameter fit (ks freed: by default the BRDF fit holds ks at 1), whose mechanisms
    these tests check; the default three-parameter fit is tested at the end."""
    return fit_brdf(*args, free=("ks",), **kw)


TRUE_SETS = [
    dict(kd=0.05, ks=0.30, n=1.50, alpha=0.30),
    dict(kd=0.40, ks=0.10, n=1.40, alpha=0.60),
    dict(kd=0.02, ks=0.80, n=1.80, alpha=0.15),
    dict(kd=0.25, ks=0.50, n=1.30, alpha=0.90),
    dict(kd=0.10, ks=0.20, n=2.20, alpha=0.05),
]


def test_bcrf_kernels_match_class_eval():
    ti, to, po = pattern()
    d = K.goniometer_dirs(ti, to, po, transmission=False)
    p = np.array([0.05, 0.3, 1.5, 0.3])
    out = np.empty(len(d))
    K.bcrf_model(d, p, out)
    assert np.allclose(out, np.pi * MicrofacetBRDF(*p, check=False).eval(d[:, :3], d[:, 3:]), rtol=1e-12, atol=1e-15)
    jac = np.empty((len(d), 4))
    K.bcrf_jacobian(d, p, jac)
    for j in range(4):
        h = 1e-6
        a, b = np.empty(len(d)), np.empty(len(d))
        pp = p.copy()
        pp[j] += h
        K.bcrf_model(d, pp, a)
        pp[j] -= 2 * h
        K.bcrf_model(d, pp, b)
        num = (a - b) / (2 * h)
        assert np.max(np.abs(num - jac[:, j])) <= 1e-5 * np.max(np.abs(num)) + 1e-9, j


def test_noise_free_recovery_and_format():
    wl = np.arange(500.0, 500.0 + len(TRUE_SETS))
    res = fit4(goniometer(stack(TRUE_SETS), wl, model="brdf"), workers=1, progress=False)
    for i, true in enumerate(TRUE_SETS):
        for k in NAMES:
            assert float(res[k].values[i]) == pytest.approx(true[k], rel=0.01), (i, k)
        assert res["nrmse"].values[i] < 1e-3 and bool(res["success"].values[i])
    expect = set(NAMES) | {k + "_stderr" for k in NAMES} | {
        "correlation", "nrmse", "nrmse_by_source", "rmse", "nrmse_sample", "success", "at_bound",
        "restarts", "nfev"}
    assert set(res.data_vars) == expect
    assert list(res["param"].values) == list(NAMES)
    assert res.attrs["model"] == "brdf" and res.attrs["parameters"] == "kd,ks,n,alpha"
    for k in NAMES:
        assert res.attrs[f"init_{k}"] == DEFAULT_INIT[k]
        assert (res.attrs[f"lower_{k}"], res.attrs[f"upper_{k}"]) == DEFAULT_BOUNDS[k]


def test_noisy_nrmse_tracks_the_noise():
    true = TRUE_SETS[0]
    W, snr = 24, 100.0
    y = clean_values(true, 1, "brdf")[:, 0]
    J = np.empty((y.size, 4))
    for j, k in enumerate(NAMES):
        a, b = dict(true), dict(true)
        a[k] += 1e-6
        b[k] -= 1e-6
        J[:, j] = (clean_values(a, 1, "brdf")[:, 0] - clean_values(b, 1, "brdf")[:, 0]) / 2e-6
    H = J @ np.linalg.solve(J.T @ J, J.T)
    S = np.diag(y / snr)
    A = S @ (np.eye(y.size) - H) @ S
    e_rss, sd = np.trace(A), np.sqrt(2 * np.trace(A @ A) / W)
    ds = goniometer(true, np.arange(600.0, 600.0 + W), snr=snr, seed=4, model="brdf")
    res = fit4(ds, workers=1, progress=False)
    rss = (res["nrmse"].values * ds["bcrf"].values.mean(axis=0)) ** 2 * y.size
    assert abs(rss.mean() - e_rss) < 4 * sd, (rss.mean(), e_rss, sd)


def test_lambertian_leaf_and_wrong_quantity():
    """A leaf without specular lobe (ks = 0): ks is pinned at its lower bound (flagged
    ``at_bound``, not raised), n and alpha are undetermined. Transmittance data are refused with a pointer."""
    res = fit4(goniometer(dict(kd=0.3, ks=0.0, n=1.5, alpha=0.3), [500.0, 501.0], model="brdf"),
                   workers=1, progress=False)
    assert res["at_bound"].all() and res["ks"].values == pytest.approx([0.0, 0.0], abs=1e-3)
    assert res["kd"].values == pytest.approx([0.3, 0.3], rel=1e-3)
    with pytest.raises(ValueError, match="fit_btdf"):
        fit4(goniometer(dict(kL=0.2, n=1.4, alpha=0.5, alpha2=0.6, beta=0.8), [500.0]),
                 progress=False)


def test_a_fixed_parameter_is_held_and_the_others_fitted():
    """``fixed={"n": value}``: n stays at the value, the others are recovered noise-free to 1 %;
    with noise, the standard errors of the free parameters are the linearized ones of the free
    columns alone (reference: the class's Jacobian by central differences, s^2 (J_f^T J_f)^-1 with
    s^2 the residual sum of squares over m - 3 degrees of freedom)."""
    true = TRUE_SETS[0]
    wl = np.array([500.0, 501.0])
    res = fit4(goniometer(stack([true, true]), wl, model="brdf"), fixed={"n": true["n"]},
                   workers=1, progress=False)
    for k in ("kd", "ks", "alpha"):
        assert res[k].values == pytest.approx([true[k]] * 2, rel=0.01), k
    assert np.all(res["n"].values == true["n"]) and np.all(res["n_stderr"].values == 0.0)
    assert res.attrs["fixed_n"] == true["n"] and "fixed_kd" not in res.attrs
    assert (res["success"] & ~res["at_bound"]).all()
    corr = res["correlation"].values[0]
    assert np.isnan(corr[2]).all() and np.isnan(corr[:, 2]).all() and np.isfinite(corr[[0, 1, 3]][:, [0, 1, 3]]).all()

    ds = goniometer(stack([true]), np.array([500.0]), snr=300, seed=8, model="brdf")
    res = fit4(ds, fixed={"n": 1.5}, workers=1, progress=False, stability=False)
    p = np.array([float(res[k].values[0]) for k in NAMES])
    ti, to, po = pattern()
    d = K.goniometer_dirs(ti, to, po, transmission=False)
    y = ds["bcrf"].values[:, 0]

    def model(q):
        return np.pi * MicrofacetBRDF(*q, check=False).eval(d[:, :3], d[:, 3:])

    J = np.empty((len(d), 3))
    for c, j in enumerate((0, 1, 3)):
        a, b = p.copy(), p.copy()
        a[j] += 1e-6
        b[j] -= 1e-6
        J[:, c] = (model(a) - model(b)) / 2e-6
    s2 = np.sum((y - model(p)) ** 2) / (len(y) - 3)
    se = np.sqrt(np.diag(s2 * np.linalg.inv(J.T @ J)))
    got = np.array([float(res[f"{k}_stderr"].values[0]) for k in ("kd", "ks", "alpha")])
    assert got == pytest.approx(se, rel=0.01)


@pytest.mark.parametrize("fixed,match", [
    ({"n": 11.0}, "fixed n = 11.0 lies outside its bounds"),
    ({"nn": 1.5}, "unknown parameters"),
    ({"kd": 0.1, "ks": 0.2, "n": 1.5, "alpha": 0.3}, "every parameter is fixed"),
])
def test_fixing_errors_say_what_to_change(fixed, match):
    with pytest.raises(ValueError, match=match):
        fit_brdf(goniometer(stack([TRUE_SETS[0]]), np.array([500.0]), model="brdf"), fixed=fixed,
                 workers=1, progress=False)


def test_a_tied_parameter_is_the_minimum_of_the_profile():
    """``tie="n"``: one n for the whole spectrum. Reference: the profile X^2(n) by brute force,
    the sum over the wavelengths of fits with n fixed at each value of a grid (X^2 = rmse^2 m);
    the tied value lies within a grid step of the grid's minimum and within three of its
    standard errors of the true n, which is the same at every wavelength here."""
    wl = np.arange(500.0, 508.0)
    sets = [dict(kd=0.05 + 0.02 * j, ks=0.3, n=1.45, alpha=0.25 + 0.02 * j) for j in range(wl.size)]
    ds = goniometer(stack(sets), wl, snr=200, seed=5, model="brdf")
    res = fit4(ds, tie="n", workers=1, progress=False)
    v, se = res.attrs["tied_n"], res.attrs["tied_n_stderr"]
    assert np.all(res["n"].values == v) and np.all(res["n_stderr"].values == se)
    assert abs(v - 1.45) < 3 * se and 0 < se < 0.05
    grid = np.linspace(1.3, 1.6, 31)
    m = np.isfinite(ds["bcrf"].values).sum(axis=0)
    prof = [float(np.sum(fit4(ds, fixed={"n": g}, workers=1, progress=False, stability=False)["rmse"].values ** 2 * m))
            for g in grid]
    assert abs(v - grid[int(np.argmin(prof))]) <= grid[1] - grid[0]
    with pytest.raises(ValueError, match="both fixed and tied"):
        fit4(ds, tie="n", fixed={"n": 1.5}, workers=1, progress=False)


def test_tying_across_the_samples_of_a_species():
    # reference: tying is a profile over the group's summed X^2, so two samples of one species
    # share one value, which is what tying all samples together gives; another species its own
    import xarray as xr

    wl = np.arange(500.0, 504.0)
    parts = []
    for j, (sp, n) in enumerate((("oak", 1.4), ("oak", 1.4), ("elm", 1.6))):
        d = goniometer(stack([dict(kd=0.1, ks=0.3, n=n, alpha=0.3)] * wl.size), wl, snr=200, seed=10 + j, model="brdf")
        d = d.assign_coords(sample=("view", [f"leaf{j}"] * d.sizes["view"]), species=("view", [sp] * d.sizes["view"]))
        parts.append(d)
    ds = xr.concat(parts, dim="view")
    by = fit4(ds, tie="n", tie_by="species", workers=1, progress=False)
    n = {s: float(by["n"].sel(sample=s).values[0]) for s in ("leaf0", "leaf1", "leaf2")}
    assert n["leaf0"] == n["leaf1"] != n["leaf2"]
    oaks = fit4(ds.isel(view=np.asarray(ds["species"].values) == "oak"), tie="n", tie_by="all",
                    workers=1, progress=False)
    assert float(oaks["n"].values[0, 0]) == pytest.approx(n["leaf0"], abs=1e-12)
    assert abs(n["leaf0"] - 1.4) < 0.05 and abs(n["leaf2"] - 1.6) < 0.05
    with pytest.raises(ValueError, match="per-view 'species' coordinate"):
        fit4(parts[0].drop_vars("species"), tie="n", tie_by="species", workers=1, progress=False)


def test_a_smoothly_tied_parameter_is_the_free_fits_moving_average():
    """``tie="n", tie_smooth_nm=w``: n is the free fit's n at its usable wavelengths averaged
    over w nm (reference: that average computed here from a plain free fit), held while the
    others are fitted again; on data whose n is a smooth ramp it follows the ramp."""
    wl = np.arange(500.0, 520.0)
    true_n = np.linspace(1.40, 1.60, wl.size)
    sets = [dict(kd=0.1, ks=0.3, n=float(v), alpha=0.3) for v in true_n]
    ds = goniometer(stack(sets), wl, snr=300, seed=9, model="brdf")
    free = fit4(ds, workers=1, progress=False)
    res = fit4(ds, tie="n", tie_smooth_nm=6.0, workers=1, progress=False)
    ok = free["success"].values & ~free["at_bound"].values
    v = np.where(ok, free["n"].values, np.nan)
    want = np.array([np.nanmean(v[np.abs(wl - w) <= 3.0 + 1e-9]) for w in wl])
    np.testing.assert_allclose(res["n"].values, want, rtol=1e-12)
    assert res.attrs["tied_n"] == "smooth" and res.attrs["tie_smooth_nm"] == 6.0
    assert np.max(np.abs(res["n"].values - true_n)) < 0.05
    assert np.std(np.diff(res["n"].values)) < np.std(np.diff(free["n"].values))
    with pytest.raises(ValueError, match="tie_by='sample'"):
        fit4(ds, tie="n", tie_smooth_nm=6.0, tie_by="all", workers=1, progress=False)


# ------------------------------------------------------------------ the default: ks held at 1


def test_the_default_fit_holds_ks_at_1_and_lets_n_set_the_lobe():
    """Reference: leaves generated with ks = 1 (the Bousquet et al. 2005 form), n up to 3.2 (beyond
    the old bound 2.5): kd, n, alpha recovered to 1 % noise free, ks recorded as held, no
    parameter at a bound, and no identifiability warning (one source zenith no longer has a
    ks-n pair to confuse)."""
    import warnings

    from canopyrt.fit import IdentifiabilityWarning

    sets = [dict(kd=0.05, ks=1.0, n=1.5, alpha=0.3), dict(kd=0.3, ks=1.0, n=2.4, alpha=0.5),
            dict(kd=0.1, ks=1.0, n=3.2, alpha=0.15)]
    ds = goniometer(stack(sets), np.arange(500.0, 503.0), model="brdf")
    with warnings.catch_warnings():
        warnings.simplefilter("error", IdentifiabilityWarning)
        res = fit_brdf(ds, workers=1, progress=False)
    for i, true in enumerate(sets):
        for k in ("kd", "n", "alpha"):
            assert float(res[k].values[i]) == pytest.approx(true[k], rel=0.01), (i, k)
    assert np.all(res["ks"].values == 1.0) and res.attrs["fixed_ks"] == 1.0 and res.attrs["held"] == "ks"
    assert not res["at_bound"].any() and res["success"].all()
    assert float(res["ks_stderr"].values[0]) == 0.0


@pytest.mark.parametrize("kw, match", [
    (dict(free=("ks",), fixed={"ks": 0.5}), "both fixed and freed"),
    (dict(bounds={"ks": (0.0, 0.5)}), r"holds ks at 1 unless it is freed.*free=\('ks',\)"),
    (dict(free=("gloss",)), "free= has unknown parameters"),
])
def test_freeing_errors_say_what_to_change(kw, match):
    with pytest.raises(ValueError, match=match):
        fit_brdf(goniometer(stack([TRUE_SETS[0]]), np.array([500.0]), model="brdf"), workers=1, progress=False, **kw)


def test_a_fixed_value_replaces_the_held_ks():
    # reference: the held value's rule (a parameter fixed= names is the caller's to hold)
    ds = goniometer(stack([TRUE_SETS[0]] * 2), np.array([500.0, 501.0]), model="brdf")
    res = fit_brdf(ds, fixed={"ks": 0.3}, workers=1, progress=False)
    assert res.attrs["fixed_ks"] == 0.3 and res["n"].values == pytest.approx([1.5, 1.5], rel=0.01)


class _ScriptedFitter:
    """Stands in for the engine's fitter: answers each ``fit(start)`` with the next scripted
    result and remembers the starts (the retry rule alone, without an optimiser's path)."""

    two_lobes = False          # no free second lobe: the retry follows a bound alone

    def __init__(self, *answers):
        self.answers = list(answers)
        self.starts = []

    def prepare(self, y):
        return True

    def fit(self, start):
        self.starts.append(np.array(start, dtype=float))
        return dict(self.answers[len(self.starts) - 1])


@pytest.mark.parametrize("retry_chi2,kept", [(1.0, "retry"), (9.0, "first")])
def test_a_fit_on_a_bound_is_retried_from_the_neighbours_answer(retry_chi2, kept):
    from canopyrt.fit.engine import _fit_wavelength

    init = np.array([0.05, 1.0, 1.5, 0.3])
    prev = np.array([0.2, 1.0, 1.6, 0.25])
    first = {"p": np.array([0.0, 1.0, 2.0, 1.0]), "at_bound": True, "chi2": 5.0, "nfev": 10}
    retry = {"p": np.array([0.21, 1.0, 1.61, 0.24]), "at_bound": False, "chi2": retry_chi2, "nfev": 7}
    f = _ScriptedFitter(first, retry)
    res = _fit_wavelength(f, None, init, prev, False, 0.1, 2)
    assert len(f.starts) == 2 and np.array_equal(f.starts[0], init) and np.array_equal(f.starts[1], prev)
    assert res["chi2"] == (retry_chi2 if kept == "retry" else 5.0)
    assert res["nfev"] == 17 and res["restarts"] == 1
    # not on a bound, or no neighbour: one fit
    for p, answer in ((prev, dict(first, at_bound=False)), (None, first)):
        f = _ScriptedFitter(answer)
        res = _fit_wavelength(f, None, init, p, False, 0.1, 2)
        assert len(f.starts) == 1 and res["restarts"] == 0 and res["chi2"] == 5.0
    # a free second lobe (the lobes may swap roles): retried off a bound too
    f = _ScriptedFitter(dict(first, at_bound=False), retry)
    f.two_lobes = True
    res = _fit_wavelength(f, None, init, prev, False, 0.1, 2)
    assert len(f.starts) == 2 and res["chi2"] == min(retry_chi2, 5.0)
