"""Tests of the BTDF fitting engine (canopyrt.fit.btdf / engine / kernels).

Independent references:

* synthetic measurements are made here by a small local generator, independent of
  canopyrt.fit.synthetic and of the fit kernels: the GRIT-T pattern (source zeniths 0, 15, 30,
  45 deg; views nadir + zeniths 15-60 deg x azimuths 0-330 deg, 49 per source) and values
  ``pi * DualMicrofacetBTDF(...).eval(wi, wo)`` through the public class (per-band parameters);
* the expected residual sum of squares under noise is the first-order (linearized) least-squares
  result ``E[RSS] = sum_i sigma_i^2 (1 - h_ii)``, ``h`` the hat matrix of a Jacobian obtained by
  central differences of the class's ``eval`` (not the engine's Jacobian), ``Var[RSS] = 2 tr(A^2)``
  with ``A = S (I - H) S``, ``S = diag(sigma)``;
* the fit kernels are checked against the class's ``eval`` and against central differences.

Tolerances: exact recovery 1 % (noise-free, the issue's target; the fits reach ~1e-12), noise
statistics within 4 standard errors of the reference.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from canopyrt.bsdf import DualMicrofacetBTDF, MicrofacetBRDF
from canopyrt.bsdf.kernels.dual_btdf import slab_b_front
from canopyrt.fit import kernels as K
from canopyrt.fit.btdf import DEFAULT_BOUNDS, DEFAULT_INIT, fit_btdf
from canopyrt.fit.engine import low_outliers, moving_average

NAMES = ("kL", "n", "alpha", "alpha2", "beta")
SOURCES = (0.0, 15.0, 30.0, 45.0)


# ------------------------------------------------------------------------ local generator


def pattern():
    ti, to, po = [], [], []
    for s in SOURCES:
        ti.append(s)
        to.append(0.0)
        po.append(0.0)
        for z in (15.0, 30.0, 45.0, 60.0):
            for a in range(0, 360, 30):
                ti.append(s)
                to.append(z)
                po.append(float(a))
    return np.array(ti), np.array(to), np.array(po)


def directions(ti, to, po, transmission=True):
    ti, to, po = (np.radians(x) for x in (ti, to, po))
    wi = np.stack([np.sin(ti), 0 * ti, np.cos(ti)], 1)
    wo = np.stack([np.sin(to) * np.cos(po), np.sin(to) * np.sin(po),
                   (-1.0 if transmission else 1.0) * np.cos(to)], 1)
    return wi, wo


def clean_values(params, nwl, model="btdf"):
    """(196, nwl) BCTF (or BCRF) = pi * eval, parameters scalars or arrays over wavelength."""
    ti, to, po = pattern()
    wi, wo = directions(ti, to, po, model == "btdf")
    p = {k: np.broadcast_to(np.asarray(v, float), (nwl,)).copy() for k, v in params.items()}
    cls = DualMicrofacetBTDF if model == "btdf" else MicrofacetBRDF
    # unchecked: some test sets lie beyond Table II on purpose (kL = 0.7 transmits > 1)
    return (np.pi * cls(**p, check=False).eval(wi, wo)).reshape(ti.size, nwl)


def goniometer(params, wavelengths, snr=None, seed=0, sample="leaf", model="btdf", values=None):
    """A measurement dataset (multiplicative Gaussian noise at ``snr``)."""
    wl = np.asarray(wavelengths, float)
    ti, to, po = pattern()
    v = clean_values(params, wl.size, model) if values is None else values
    if snr is not None:
        v = v * (1.0 + np.random.default_rng(seed).standard_normal(v.shape) / snr)
    q = "bctf" if model == "btdf" else "bcrf"
    return xr.Dataset(
        {q: (("view", "wavelength"), v, {"units": "1", "long_name": q})},
        coords={"wavelength": wl, "sample": ("view", np.full(ti.size, sample)),
                "theta_i": ("view", ti), "theta_o": ("view", to), "phi_o": ("view", po)},
        attrs={"quantity": q, "source": "test"})


def stack(sets):
    return {k: np.array([s[k] for s in sets]) for k in sets[0]}


def fitted(res, i):
    return {k: float(res[k].values[i]) for k in NAMES}


# ------------------------------------------------------------------------ kernels


def test_kernels_match_class_eval_and_differences():
    ti, to, po = pattern()
    d = K.goniometer_dirs(ti, to, po)
    p = np.array([0.2, 1.4, 0.5, 0.6, 0.8])
    out = np.empty(len(d))
    K.bctf_model(d, p, out)
    ref = np.pi * DualMicrofacetBTDF(*p, check=False).eval(d[:, :3], d[:, 3:])
    assert np.allclose(out, ref, rtol=1e-12, atol=1e-14)
    # light from the back (mirror z): the class swaps alpha2, so must the kernel and its Jacobian
    db = d.copy()
    db[:, [2, 5]] *= -1
    K.bctf_model(db, p, out)
    assert np.allclose(out, np.pi * DualMicrofacetBTDF(*p, check=False).eval(db[:, :3], db[:, 3:]), rtol=1e-12)
    for dirs in (d, db):
        jac = np.empty((len(d), 5))
        K.bctf_jacobian(dirs, p, jac)
        for j in range(5):
            h = 1e-6
            a, b = np.empty(len(d)), np.empty(len(d))
            pp = p.copy()
            pp[j] += h
            K.bctf_model(dirs, pp, a)
            pp[j] -= 2 * h
            K.bctf_model(dirs, pp, b)
            num = (a - b) / (2 * h)
            assert np.max(np.abs(num - jac[:, j])) <= 1e-5 * np.max(np.abs(num)) + 1e-9, j
    # residual = model - measured, returns the sum of squares (eq. 31)
    y = ref * 1.01
    r = np.empty(len(d))
    chi2 = K.bctf_residual(d, y, p, r)
    assert np.allclose(r, ref - y) and chi2 == pytest.approx(np.sum((ref - y) ** 2))


# ------------------------------------------------------------------------ recovery

TRUE_SETS = [  # inside Table II, leaf-like, each a different shape
    dict(kL=0.20, n=1.40, alpha=0.50, alpha2=0.60, beta=0.80),
    dict(kL=0.10, n=1.30, alpha=0.35, alpha2=0.50, beta=0.30),
    dict(kL=0.40, n=1.80, alpha=1.50, alpha2=0.30, beta=2.00),
    dict(kL=0.05, n=1.20, alpha=0.30, alpha2=0.70, beta=0.10),
    dict(kL=0.25, n=1.60, alpha=0.80, alpha2=0.45, beta=1.50),
    dict(kL=0.15, n=1.55, alpha=2.50, alpha2=0.50, beta=0.50),
]


def test_noise_free_recovery_from_table_ii_start():
    """Issue 3: noise-free data recovered to 1 % with NRMSE < 1e-3 from the Table II start."""
    wl = np.arange(500.0, 500.0 + len(TRUE_SETS))
    res = fit_btdf(goniometer(stack(TRUE_SETS), wl), workers=1, progress=False)
    for i, true in enumerate(TRUE_SETS):
        got = fitted(res, i)
        for k in NAMES:
            assert got[k] == pytest.approx(true[k], rel=0.01), (i, k, got, true)
        assert res["nrmse"].values[i] < 1e-3
        assert np.all(res["nrmse_by_source"].values[i] < 1e-3)
        assert bool(res["success"].values[i])
    # defaults are Table II
    assert DEFAULT_INIT == {"kL": 0.3, "n": 1.5, "alpha": 1.0, "alpha2": 0.4, "beta": 1.0}
    assert DEFAULT_BOUNDS == {"kL": (0.003, 0.6), "n": (1.0, 2.5), "alpha": (0.2, 3.0),
                              "alpha2": (0.2, 0.8), "beta": (0.001, 4.0)}


def test_known_local_minimum_below_the_n2_visibility_threshold():
    """Documents why some true sets inside Table II are not recovered from the Table II start.

    The specular term is the geometric mean ``f_A^alpha2 f_B^(1-alpha2)``: it vanishes wherever
    one slab cannot connect ``wi`` and ``wo``. Refraction out of a medium of index n deviates a
    ray by at most ``90 deg - asin(1/n)``: 60 deg only for ``n >= 2``, so for nadir incidence the
    60-deg views receive no specular light for ``n < 2`` and switch on with infinite slope
    (``~ sqrt(n - 2)``) above it (likewise 45-deg views at ``n = sqrt 2``). ``X^2(n)`` has a cusp
    there, and for rough, strongly attenuating leaves with n just above 2 the fit from ``n = 1.5``
    stops on the flat side, just below 2.
    """
    wi, wo = directions(np.array([0.0]), np.array([60.0]), np.array([0.0]))
    args = (*wi[0], *wo[0])
    assert slab_b_front(*args, 1.999, 1.5)[0] == 0.0
    assert slab_b_front(*args, 2.001, 1.5)[0] > 0.0
    true = dict(kL=0.224, n=2.152, alpha=1.485, alpha2=0.739, beta=1.643)
    res = fit_btdf(goniometer(true, [600.0]), workers=1, progress=False)
    n_fit = float(res["n"].values[0])
    assert 1.9 < n_fit < 2.0  # the local minimum on the flat side of the cusp
    assert res["nrmse"].values[0] > 1e-3  # a real misfit, not a second exact solution
    # started on the right side of the cusp, the same data are recovered exactly
    res2 = fit_btdf(goniometer(true, [600.0]), init={"n": 2.2}, workers=1, progress=False)
    assert float(res2["n"].values[0]) == pytest.approx(true["n"], rel=1e-6)


# ------------------------------------------------------------------------ noise

NOISY_TRUE = dict(kL=0.30, n=1.45, alpha=0.90, alpha2=0.55, beta=0.80)


def _jacobian_by_class(true):
    J = np.empty((196, 5))
    for j, k in enumerate(NAMES):
        h = 1e-6
        a, b = dict(true), dict(true)
        a[k] += h
        b[k] -= h
        J[:, j] = (clean_values(a, 1)[:, 0] - clean_values(b, 1)[:, 0]) / (2 * h)
    return J


@pytest.mark.parametrize("snr", [500.0, 50.0])
def test_nrmse_tracks_the_noise_level(snr):
    """With multiplicative noise at SNR s the fit's residuals are the noise minus what the five
    parameters absorb: mean RSS over W wavelengths = sum sigma_i^2 (1 - h_ii) within 4 standard
    errors, so NRMSE = (1/s) * sqrt(sum y_i^2 (1 - h_ii) / N) / mean(y), here 1.21 / s."""
    W = 24
    y = clean_values(NOISY_TRUE, 1)[:, 0]
    J = _jacobian_by_class(NOISY_TRUE)
    H = J @ np.linalg.solve(J.T @ J, J.T)
    S = np.diag(y / snr)
    A = S @ (np.eye(y.size) - H) @ S
    e_rss, sd = np.trace(A), np.sqrt(2 * np.trace(A @ A) / W)
    ds = goniometer(NOISY_TRUE, np.arange(600.0, 600.0 + W), snr=snr, seed=7)
    res = fit_btdf(ds, workers=1, progress=False)
    assert bool(res["success"].all())
    meas = ds["bctf"].values
    rss = (res["nrmse"].values * meas.mean(axis=0)) ** 2 * y.size
    assert abs(rss.mean() - e_rss) < 4 * sd, (rss.mean(), e_rss, sd)
    # the absolute RMSE and the one over the sample's mean are the same residuals
    np.testing.assert_allclose(res["rmse"].values ** 2 * y.size, rss, rtol=1e-9)
    np.testing.assert_allclose(res["nrmse_sample"].values, res["rmse"].values / meas.mean(), rtol=1e-9)
    expected_nrmse = np.sqrt(e_rss / y.size) / y.mean()
    assert 1.1 / snr < expected_nrmse < 1.35 / snr  # the factor rms(y)/mean(y) sqrt(1 - p/N)
    assert res["nrmse"].mean() == pytest.approx(expected_nrmse, rel=0.1)
    # the parameters stay close to the truth (errors ~ noise; 1 % at SNR 500)
    if snr >= 500:
        for k in NAMES:
            assert np.all(np.abs(res[k].values / NOISY_TRUE[k] - 1) < 0.01), k


def test_stderr_is_calibrated_for_equal_variance_noise():
    """lmfit's stderr (covariance scaled by the reduced chi-square) assumes the same noise on
    every view; with additive Gaussian noise of one sigma the z-scores (fit - true) / stderr of
    W x 5 fits have a standard deviation of 1 (sampling sd 1/sqrt(2 * 5W) = 0.05)."""
    W = 40
    y = clean_values(NOISY_TRUE, W)
    noisy = y + 0.002 * np.random.default_rng(11).standard_normal(y.shape)
    res = fit_btdf(goniometer(NOISY_TRUE, np.arange(600.0, 600.0 + W), values=noisy),
                   workers=1, progress=False)
    z = np.concatenate([(res[k].values - NOISY_TRUE[k]) / res[k + "_stderr"].values for k in NAMES])
    assert 0.8 < np.std(z) < 1.2
    assert abs(np.mean(z)) < 0.3
    corr = res["correlation"].values
    assert np.allclose(corr, np.swapaxes(corr, 1, 2)) and np.allclose(corr[:, range(5), range(5)], 1)
    assert np.all(np.abs(corr) <= 1 + 1e-9)


def test_stability_procedure_smooths_n():
    """The paper's multi-regression stability procedure on a smooth true spectrum whose ``n``
    crosses the n = 2 cusp (see the test above): without it, fits at neighbouring wavelengths
    fall on either side of the cusp by noise (SNR 500); with it, the total variation of the fitted
    ``n`` over wavelength drops to well under half, and the fits are no worse on average."""
    N = 60
    x = np.linspace(0, 1, N)
    true = dict(kL=0.22 + 0 * x, n=1.95 + 0.3 * x, alpha=1.5 + 0 * x, alpha2=0.74 + 0 * x,
                beta=1.6 + 0 * x)
    ds = goniometer(true, np.arange(600.0, 600.0 + N), snr=500, seed=0)
    off = fit_btdf(ds, stability=False, workers=1, progress=False)
    on = fit_btdf(ds, workers=1, progress=False)

    def tv(r):
        return float(np.abs(np.diff(r["n"].values)).sum())

    assert int(off["restarts"].sum()) == 0 and off.attrs["stability_threshold"] == 0.0
    assert int(on["restarts"].sum()) > 0 and on.attrs["stability_threshold"] == 0.1
    assert np.all(on["restarts"].values <= 3)
    assert tv(on) < 0.5 * tv(off), (tv(on), tv(off))
    assert float(on["nrmse"].mean()) <= float(off["nrmse"].mean())
    # a restart is only made where |delta n| exceeded the threshold against the final previous n
    d = np.abs(np.diff(off["n"].values))
    assert np.all(on["restarts"].values[1:][d < 1e-12] == 0)


# ------------------------------------------------------------------------ failures


def test_bounds_and_absorbing_wavelengths_are_flagged_not_raised():
    rng = np.random.default_rng(3)
    sets = [
        dict(kL=0.003, n=1.4, alpha=0.5, alpha2=0.6, beta=0.8),   # kL on its lower bound
        dict(kL=0.2, n=1.4, alpha=0.5, alpha2=0.8, beta=0.8),     # alpha2 on its upper bound
        dict(kL=0.2, n=1.4, alpha=3.5, alpha2=0.6, beta=0.8),     # alpha beyond its upper bound
        dict(kL=0.7, n=1.4, alpha=0.5, alpha2=0.6, beta=0.3),     # kL beyond its upper bound
        dict(kL=0.2, n=1.4, alpha=0.5, alpha2=0.6, beta=0.8),     # good (reference)
    ]
    v = clean_values(stack(sets), len(sets))
    tiny = 1e-6 * (1 + 0.5 * rng.standard_normal((196, 3)))  # absorbing: ~1e-6, noisy, some < 0
    tiny[:, 1] = 0.0  # exactly no signal
    tiny[:, 2] = -1e-6 * np.abs(rng.standard_normal(196))  # all negative (noise only)
    few = np.full((196, 1), np.nan)
    few[:4, 0] = 0.1  # fewer views than parameters + 1
    none = np.full((196, 1), np.nan)
    values = np.concatenate([v, tiny, few, none], axis=1)
    ds = goniometer(None, np.arange(400.0, 400.0 + values.shape[1]), values=values)
    res = fit_btdf(ds, workers=1, progress=False)
    ok = res["success"].values & ~res["at_bound"].values          # usable: converged, not on a bound
    assert list(ok) == [False] * 4 + [True] + [False] * 5
    # on a bound is its own flag, apart from convergence: the pinned fits converge (but the one
    # whose kL lies beyond the bound), the ones without views do not
    assert list(res["at_bound"].values) == [True] * 4 + [False] + [True] * 3 + [False] * 2
    assert list(res["success"].values[[0, 1, 2, 4, 5, 6, 7]]) == [True] * 7
    assert not res["success"].values[8:].any()
    assert res["kL"].values[0] == pytest.approx(0.003, abs=1e-3)
    assert res["alpha2"].values[1] == pytest.approx(0.8, abs=1e-3)
    assert res["alpha"].values[2] == pytest.approx(3.0, abs=1e-2)
    for j in (5, 6, 7):  # tiny signal: finished, parameters within bounds, kL pinned low
        assert res["kL"].values[j] == pytest.approx(0.003, abs=1e-3)
    for j in (8, 9):  # too few / no views: NaN, no evaluations
        assert np.all(np.isnan([res[k].values[j] for k in NAMES]))
        assert np.isnan(res["nrmse"].values[j]) and res["nfev"].values[j] == 0
    assert np.isnan(res["nrmse"].values[6:8]).all()  # mean measured value <= 0: NRMSE undefined
    # ... but not the RMSE over the sample's mean: there the residual is at most the model's
    # smallest value (kL on its bound, ~1e-3), small against the sample's mean, and finite
    assert np.all(res["nrmse_sample"].values[5:8] < 0.02) and np.isnan(res["nrmse_sample"].values[8:]).all()


def test_nan_views_are_skipped():
    true = TRUE_SETS[0]
    rng = np.random.default_rng(5)
    v = clean_values(true, 3)
    for j in range(3):
        v[rng.random(196) < 0.3, j] = np.nan  # a different 30 % missing per wavelength
    v[49:98, 2] = np.nan  # and one whole source angle at the last wavelength
    res = fit_btdf(goniometer(None, [500.0, 501.0, 502.0], values=v), workers=1, progress=False)
    for i in range(3):
        got = fitted(res, i)
        for k in NAMES:
            assert got[k] == pytest.approx(true[k], rel=1e-6)
        assert res["nrmse"].values[i] < 1e-6
    by_src = res["nrmse_by_source"].sel(theta_i=15.0).values
    assert np.isnan(by_src[2]) and np.all(np.isfinite(by_src[:2]))


# ------------------------------------------------------------- the fit-result dataset


def test_output_has_exactly_the_fit_result_layout():
    res = fit_btdf(goniometer(TRUE_SETS[0], [550.0, 551.0]), workers=1, progress=False)
    expect = set(NAMES) | {k + "_stderr" for k in NAMES} | {
        "correlation", "nrmse", "nrmse_by_source", "rmse", "nrmse_sample", "success", "at_bound",
        "restarts", "nfev"}
    assert set(res.data_vars) == expect
    assert set(res.dims) == {"wavelength", "param", "param2", "theta_i"}
    for k in NAMES:
        assert res[k].dims == ("wavelength",) and res[k + "_stderr"].dims == ("wavelength",)
    assert res["correlation"].dims == ("wavelength", "param", "param2")
    assert list(res["param"].values) == list(NAMES) == list(res["param2"].values)
    assert res["nrmse_by_source"].dims == ("wavelength", "theta_i")
    assert list(res["theta_i"].values) == list(SOURCES)
    assert res["success"].dtype == bool
    assert res["restarts"].dtype.kind == "i" and res["nfev"].dtype.kind == "i"
    assert list(res["wavelength"].values) == [550.0, 551.0]
    a = res.attrs
    assert a["model"] == "btdf" and a["sample"] == "leaf" and a["parameters"] == "kL,n,alpha,alpha2,beta"
    for k in NAMES:
        assert a[f"init_{k}"] == DEFAULT_INIT[k]
        assert (a[f"lower_{k}"], a[f"upper_{k}"]) == DEFAULT_BOUNDS[k]
    assert a["smoothing_nm"] == 0 and a["outlier_removal"] == 0 and a["stability_threshold"] == 0.1
    for key in ("canopyrt_version", "source", "created"):
        assert isinstance(a[key], str) and a[key]
    # the public contract of the issue
    assert float(res["n"].sel(wavelength=550.0)) == pytest.approx(1.4, rel=1e-6)


def test_several_samples_get_a_sample_dimension():
    a = goniometer(TRUE_SETS[0], [500.0, 501.0], sample="maple")
    b = goniometer(TRUE_SETS[1], [500.0, 501.0], sample="oak")
    b = b.sel(view=b["theta_i"] < 40)  # oak measured at three source angles only
    both = xr.concat([a, b], dim="view")
    res = fit_btdf(both, workers=1, progress=False)
    assert res["n"].dims == ("sample", "wavelength")
    assert list(res["sample"].values) == ["maple", "oak"]
    assert res["n"].sel(sample="oak").values == pytest.approx([1.3, 1.3], rel=1e-6)
    assert np.isnan(res["nrmse_by_source"].sel(sample="oak", theta_i=45.0)).all()
    one = fit_btdf(both, sample="oak", workers=1, progress=False)
    assert "sample" not in one.dims and one.attrs["sample"] == "oak"
    with pytest.raises(ValueError, match="birch"):
        fit_btdf(both, sample="birch", progress=False)


# ------------------------------------------------------------------------ options


def test_wavelength_selection_and_overrides():
    wl = np.arange(500.0, 510.0)
    ds = goniometer(TRUE_SETS[0], wl)
    assert fit_btdf(ds, wavelengths=(502, 504), workers=1, progress=False).sizes["wavelength"] == 3
    sel = fit_btdf(ds, wavelengths=[507.0, 501.0], workers=1, progress=False)
    assert list(sel["wavelength"].values) == [501.0, 507.0]
    with pytest.raises(ValueError, match="not measured"):
        fit_btdf(ds, wavelengths=[501.5], progress=False)
    with pytest.raises(ValueError, match="no measured wavelength"):
        fit_btdf(ds, wavelengths=(600, 700), progress=False)
    res = fit_btdf(ds, wavelengths=[500.0], init={"n": 1.3}, bounds={"beta": (0.01, 6.0)},
                   workers=1, progress=False)
    assert res.attrs["init_n"] == 1.3 and res.attrs["lower_beta"] == 0.01 and res.attrs["upper_beta"] == 6.0
    assert res["n"].values[0] == pytest.approx(1.4, rel=1e-6)
    with pytest.raises(ValueError, match="unknown parameters"):
        fit_btdf(ds, init={"eta": 1.3}, progress=False)
    with pytest.raises(ValueError, match="outside its bounds"):
        fit_btdf(ds, init={"kL": 0.9}, progress=False)
    with pytest.raises(ValueError, match="lower < upper"):
        fit_btdf(ds, bounds={"n": (2.0, 1.5)}, progress=False)
    with pytest.raises(ValueError, match="stability=False"):
        fit_btdf(ds, stability_threshold=0, progress=False)
    with pytest.raises(ValueError, match="fit_brdf"):
        fit_btdf(goniometer(dict(kd=0.1, ks=0.3, n=1.5, alpha=0.3), wl, model="brdf"), progress=False)


def test_parallel_chunks_match_the_serial_run():
    N = 50
    x = np.linspace(0, 1, N)
    true = dict(kL=0.1 + 0.3 * x, n=1.3 + 0.3 * x, alpha=0.4 + 0.4 * x, alpha2=0.5 + 0 * x,
                beta=1 - 0.5 * x)
    ds = goniometer(true, np.arange(600.0, 600.0 + N), snr=50, seed=1)
    for stability in (False, True):
        one = fit_btdf(ds, stability=stability, workers=1, progress=False)
        two = fit_btdf(ds, stability=stability, workers=2, progress=True)
        seam = N // 2 if stability else N  # the first chunk's chain is the serial chain
        for k in NAMES + ("nrmse", "nfev", "restarts"):
            assert np.array_equal(one[k].values[:seam], two[k].values[:seam]), k


def test_smoothing_and_outlier_helpers():
    wl = np.arange(400.0, 460.0)
    lin = np.vstack([2.0 + 0.01 * wl, np.ones_like(wl)])
    sm = moving_average(lin, wl, 10)
    assert np.allclose(sm[:, 5:-5], lin[:, 5:-5])  # a straight line is unchanged (11-point window)
    noise = np.random.default_rng(0).standard_normal((200, wl.size))
    assert np.std(moving_average(noise, wl, 10)[:, 5:-5]) == pytest.approx(1 / np.sqrt(11), rel=0.05)
    holes = lin.copy()
    holes[0, 20] = np.nan
    sm = moving_average(holes, wl, 10)
    assert np.isnan(sm[0, 20]) and np.isfinite(sm[0, 19])
    # clean GRIT-T data have no low outliers; a dropped-out view (x 0.05) of a diffuse leaf is one
    ti = pattern()[0]
    v = clean_values(TRUE_SETS[2], 1)
    assert not low_outliers(v, ti).any()
    v[60, 0] *= 0.05
    m = low_outliers(v, ti)
    assert m[60, 0] and m.sum() == 1
    # the paper's rule works on the values: a strong specular peak widens the IQR until the
    # fence drops below zero, and then no drop-out is caught (documented limitation)
    v = clean_values(TRUE_SETS[0], 1)
    v[10, 0] *= 0.05
    assert not low_outliers(v, ti)[ti == 0.0].any()


def test_smoothing_and_outlier_options_in_the_fit():
    wl = np.arange(600.0, 640.0)
    true = TRUE_SETS[0]
    ds = goniometer(true, wl, snr=100, seed=2)
    raw = fit_btdf(ds, workers=1, progress=False, stability=False)
    smooth = fit_btdf(ds, smooth_nm=10, workers=1, progress=False, stability=False)
    assert smooth.attrs["smoothing_nm"] == 10
    err = {r: np.sqrt(np.mean((x["n"].values[5:-5] - true["n"]) ** 2)) for r, x in
           (("raw", raw), ("smooth", smooth))}
    assert err["smooth"] < 0.5 * err["raw"]  # averaging 11 spectra: ~1/sqrt(11) of the error
    # low outliers (views that dropped out) bias the fit unless removed
    true = TRUE_SETS[2]
    v = clean_values(true, 5)
    v[[20, 70, 130, 180], :] *= 0.02
    bad = goniometer(None, wl[:5], values=v)
    kept = fit_btdf(bad, workers=1, progress=False)
    cleaned = fit_btdf(bad, remove_outliers=True, workers=1, progress=False)
    assert kept.attrs["outlier_removal"] == 0 and cleaned.attrs["outlier_removal"] == 1
    assert np.all(cleaned["nrmse"].values < 1e-6)
    assert np.all(np.abs(cleaned["n"].values - true["n"]) < 1e-6)
    assert np.all(kept["nrmse"].values > 1e-2)


def test_paths_and_tables_go_through_read_measurements(tmp_path):
    from canopyrt.fit.measurements import write_measurements

    ds = goniometer(TRUE_SETS[1], [500.0, 501.0])
    path = tmp_path / "m.csv"
    write_measurements(ds, path)
    res = fit_btdf(str(path), workers=1, progress=False)
    assert res["n"].values == pytest.approx([1.3, 1.3], rel=1e-6)
    assert res.attrs["source"] == "m.csv"
