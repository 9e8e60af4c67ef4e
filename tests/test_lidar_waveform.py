"""Lidar waveform post-processing: pulse convolution, returns, decomposition, RH metrics.

References are analytic: integrals of Gaussians over bins (scipy's normal CDF), the definition
of the full width at half maximum, additivity of variances under convolution, conservation of
energy, and closed-form cumulative energy profiles inverted with a root finder.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from scipy.optimize import brentq
from scipy.stats import norm

from canopyrt.sensors import waveform as W

C = 0.299792458                                         # m/ns
F2S = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))      # sigma per unit FWHM


def bin_gauss(t, dt, centre, sigma, energy=1.0):
    """Energy per bin of a Gaussian pulse: exact integral over each bin (normal CDF)."""
    return energy * (norm.cdf((t + 0.5 * dt - centre) / sigma)
                     - norm.cdf((t - 0.5 * dt - centre) / sigma))


def measured_fwhm(t, y):
    """FWHM from samples: half-maximum crossings located by linear interpolation."""
    half = 0.5 * y.max()
    above = np.flatnonzero(y >= half)
    i, j = above[0], above[-1]
    left = t[i - 1] + (half - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1])
    right = t[j] + (y[j] - half) / (y[j] - y[j + 1]) * (t[j + 1] - t[j])
    return right - left


def variance(t, y):
    m = np.sum(t * y) / np.sum(y)
    return np.sum((t - m) ** 2 * y) / np.sum(y)


# ----------------------------------------------------------------------------- pulse kernel

def test_delta_pulse_is_identity():
    assert W.gaussian_pulse_kernel(0.0, 0.5).tolist() == [1.0]
    x = np.random.default_rng(1).random((3, 40))
    assert np.array_equal(W.convolve_pulse(x, 0.0, 0.5), x)


def test_kernel_taps_are_truncated_bin_integrals():
    # reference: scipy normal CDF differences over each bin, clipped at +/- 4 sigma, renormalised
    fwhm, dt = 3.0, 0.4
    s = fwhm * F2S
    k = W.gaussian_pulse_kernel(fwhm, dt)
    half = k.size // 2
    assert (half + 0.5) * dt >= 4 * s > (half - 0.5) * dt    # smallest reach of 4 sigma
    edges = np.clip((np.arange(-half, half + 2) - 0.5) * dt, -4 * s, 4 * s)
    ref = np.diff(norm.cdf(edges / s))
    ref /= ref.sum()
    np.testing.assert_allclose(k, ref, rtol=1e-12, atol=1e-16)
    assert abs(math.fsum(k) - 1.0) <= 2e-16
    np.testing.assert_array_equal(k, k[::-1])


@pytest.mark.parametrize("fwhm", [1.0, 3.7, 10.0])
def test_convolved_delta_has_requested_fwhm(fwhm):
    # reference: definition of the FWHM; fine bins, tolerance one bin
    dt = fwhm / 40.0
    n = 801
    t = (np.arange(n) + 0.5) * dt
    d = np.zeros(n)
    d[400] = 1.0
    y = W.convolve_pulse(d, fwhm, dt)
    assert np.argmax(y) == 400
    assert abs(measured_fwhm(t, y) - fwhm) < dt
    # 'same' alignment: the symmetric pulse stays centred on the delta's bin
    assert abs(np.sum(t * y) / np.sum(y) - t[400]) < 1e-9 * dt


def test_energy_preserved_including_edges():
    # reference: conservation of energy, with spill-over folded into the edge bins
    rng = np.random.default_rng(7)
    x = rng.random((2, 3, 60))
    x[..., :3] += 5.0                                    # strong signal at both window edges
    x[..., -2:] += 3.0
    for axis, arr in ((-1, x), (0, np.moveaxis(x, -1, 0))):
        y = W.convolve_pulse(arr, fwhm_ns=4.0, bin_ns=0.5, axis=axis)
        assert y.shape == arr.shape
        np.testing.assert_allclose(y.sum(axis=axis), arr.sum(axis=axis), rtol=1e-12, atol=0)
    # a window shorter than the kernel still keeps all energy
    short = np.array([1.0, 2.0, 0.5])
    assert abs(W.convolve_pulse(short, 5.0, 0.5).sum() - 3.5) < 1e-12


def test_two_gaussians_width_adds_in_quadrature():
    # reference: the convolution of Gaussians of FWHM f1 and f2 is a Gaussian of FWHM
    # sqrt(f1^2 + f2^2); exactly, variances of normalised sequences add under convolution
    f1, f2, dt = 2.0, 3.0, 0.05
    n = 1200
    t = (np.arange(n) + 0.5) * dt
    sig = bin_gauss(t, dt, t[600], f1 * F2S)
    y = W.convolve_pulse(sig, f2, dt)
    assert abs(measured_fwhm(t, y) - math.hypot(f1, f2)) < dt
    k = W.gaussian_pulse_kernel(f2, dt)
    tk = (np.arange(k.size) - k.size // 2) * dt
    np.testing.assert_allclose(variance(t, y), variance(t, sig) + variance(tk, k), rtol=1e-9)


# ----------------------------------------------------------------------------- returns

@pytest.mark.parametrize("shift", [0.0, 0.13, 0.25, 0.41])
def test_two_returns_recovered(shift):
    # reference: known centres and energies of two bin-integrated Gaussian returns
    dt, s = 0.5, 1.1
    t = (np.arange(160) + 0.5) * dt
    t1, t2, e1, e2 = 20.37 + shift * dt, 33.81 - shift * dt, 0.6, 0.15
    w = bin_gauss(t, dt, t1, s, e1) + bin_gauss(t, dt, t2, s, e2)
    r = W.find_returns(w, t)
    assert r.size == 2
    np.testing.assert_array_less(np.abs(r["time"] - [t1, t2]), 0.1 * dt)
    np.testing.assert_allclose(r["energy"], [e1, e2], rtol=0.01)
    peak = [e * (norm.cdf(0.5 * dt / s) - norm.cdf(-0.5 * dt / s)) for e in (e1, e2)]
    np.testing.assert_allclose(r["amplitude"], peak, rtol=0.01)   # height at the true centre
    assert list(r["peak_bin"]) == [int(t1 // dt), int(t2 // dt)]


def test_returns_partition_the_energy():
    # reference: conservation; with threshold 0 every bin belongs to exactly one return
    dt = 0.25
    t = (np.arange(400) + 0.5) * dt
    w = (bin_gauss(t, dt, 30.0, 1.0, 0.3) + bin_gauss(t, dt, 34.0, 0.8, 0.2)
         + bin_gauss(t, dt, 60.0, 1.5, 0.5))
    r = W.find_returns(w, t, threshold=0.0)
    assert r.size == 3
    assert abs(r["energy"].sum() - w.sum()) < 1e-12
    assert np.all(np.diff(r["time"]) > 0)


def test_close_peaks_are_merged():
    # two Gaussians 1 ns apart (sigma 0.25 ns) have two separate maxima; with a minimum
    # separation of 2 ns they form one return holding both energies (analytic 0.5 + 0.3)
    dt, s = 0.05, 0.25
    t = (np.arange(800) + 0.5) * dt
    w = bin_gauss(t, dt, 20.0, s, 0.5) + bin_gauss(t, dt, 21.0, s, 0.3)
    apart = W.find_returns(w, t, min_separation_ns=0.5)
    assert apart.size == 2
    np.testing.assert_allclose(apart["energy"], [0.5, 0.3], rtol=0.01)
    merged = W.find_returns(w, t, min_separation_ns=2.0)
    assert merged.size == 1
    assert abs(merged["energy"][0] - 0.8) < 0.01 * 0.8
    assert abs(merged["time"][0] - 20.0) < 0.1 * dt            # at the stronger peak
    assert merged["amplitude"][0] == pytest.approx(apart["amplitude"][0])


def test_threshold_and_flat_tops():
    dt = 0.5
    t = (np.arange(100) + 0.5) * dt
    w = bin_gauss(t, dt, 10.0, 1.0, 1.0) + bin_gauss(t, dt, 35.0, 1.0, 1e-4)
    assert W.find_returns(w, t).size == 1                       # 1e-4 < default 1e-3 of max
    assert W.find_returns(w, t, threshold=1e-6).size == 2
    flat = np.zeros(20)
    flat[5:9] = 2.0                                             # a flat top counts once
    r = W.find_returns(flat, (np.arange(20) + 0.5) * dt)
    assert r.size == 1 and r["time"][0] == pytest.approx(0.5 * (t[5] + t[8]))
    assert r["energy"][0] == pytest.approx(8.0)
    assert W.find_returns(np.zeros(20), t[:20]).size == 0
    with pytest.raises(ValueError, match="uniform"):
        W.find_returns(w[:4], np.array([0.0, 1.0, 3.0, 4.0]))


# ----------------------------------------------------------------------------- decomposition

def model_sum(t, pars):
    return sum(a * np.exp(-0.5 * ((t - m) / s) ** 2) for a, m, s in pars)


def test_gaussian_decomposition_recovers_parameters():
    # reference: known parameters of a noisy synthetic waveform (fixed seed); errors checked
    # against the Fisher-information prediction (J^T J / noise^2)^-1 at the true parameters
    dt, noise = 0.5, 2e-3
    t = (np.arange(200) + 0.5) * dt
    true = [(0.08, 25.3, 1.2), (0.05, 31.0, 1.6), (0.12, 70.4, 1.0)]
    rng = np.random.default_rng(2024)
    w = model_sum(t, true) + rng.normal(0.0, noise, t.size)
    fit = W.gaussian_decomposition(w, t, threshold=10 * noise, noise=noise)
    assert fit.success and len(fit) == 3
    flat_true = np.asarray(true)
    got = np.column_stack([fit.amplitude, fit.centre, fit.sigma])
    se = np.column_stack([fit.amplitude_se, fit.centre_se, fit.sigma_se])
    assert np.all(np.abs(got - flat_true) < 3 * se)
    energy_true = flat_true[:, 0] * flat_true[:, 2] * math.sqrt(2 * math.pi) / dt
    assert np.all(np.abs(fit.energy - energy_true) < 3 * fit.energy_se)

    p0 = flat_true.ravel()
    jac = np.empty((t.size, p0.size))
    for j in range(p0.size):                                    # central differences
        h = 1e-6 * max(abs(p0[j]), 1.0)
        up, dn = p0.copy(), p0.copy()
        up[j] += h
        dn[j] -= h
        jac[:, j] = (model_sum(t, up.reshape(3, 3)) - model_sum(t, dn.reshape(3, 3))) / (2 * h)
    cov = np.linalg.inv(jac.T @ jac / noise**2)
    np.testing.assert_allclose(se.ravel(), np.sqrt(np.diag(cov)), rtol=0.1)
    # reduced chi-square of a correct model: 1 within 4 of its standard error sqrt(2 / dof)
    assert abs(fit.redchi - 1.0) < 4 * math.sqrt(2.0 / (t.size - 9))
    np.testing.assert_allclose(fit.evaluate(t), model_sum(t, got), rtol=1e-12)


def test_decomposition_of_empty_waveform():
    t = (np.arange(50) + 0.5) * 0.5
    fit = W.gaussian_decomposition(np.zeros(50), t)
    assert len(fit) == 0


# ----------------------------------------------------------------------------- RH metrics

def canopy_and_ground(dt, tg, h_bottom, h_top, e_canopy, e_ground, sigma_t, n=2000):
    """A uniform layer of canopy energy between two heights plus a Gaussian ground return.

    Exact energy per bin: the layer is uniform in time between t(h_top) and t(h_bottom)."""
    t = (np.arange(n) + 0.5) * dt
    a, b = tg - 2 * h_top / C, tg - 2 * h_bottom / C
    overlap = np.clip(np.minimum(t + dt / 2, b) - np.maximum(t - dt / 2, a), 0.0, None)
    return t, e_canopy * overlap / (b - a) + bin_gauss(t, dt, tg, sigma_t, e_ground)


def test_rh_metrics_match_analytic_cumulative():
    # reference: fraction of energy below height h,
    # F(h) = [E_g Phi(h / sigma_h) + E_c clip((h - h_b) / (h_t - h_b), 0, 1)] / (E_g + E_c),
    # sigma_h = c sigma_t / 2, inverted with brentq; tolerance one bin of height (c dt / 2)
    dt, tg, hb, ht, ec, eg, st = 0.1, 150.0, 4.0, 18.0, 0.6, 0.4, 1.5
    t, w = canopy_and_ground(dt, tg, hb, ht, ec, eg, st)
    sh = C * st / 2

    def frac(h):
        return (eg * norm.cdf(h / sh) + ec * np.clip((h - hb) / (ht - hb), 0, 1)) / (eg + ec)

    pct = (5, 25, 50, 75, 98, 100)
    ref = [ht if p == 100 else brentq(lambda h: frac(h) - p / 100, -5, 30) for p in pct]
    got = W.rh_metrics(w, t, tg, pct)
    np.testing.assert_allclose(got, ref, rtol=0, atol=C * dt / 2)
    # an oblique beam: heights scale with the cosine of the beam's zenith angle
    np.testing.assert_allclose(W.rh_metrics(w, t, tg, pct, cos_zenith=0.8), 0.8 * got,
                               rtol=1e-12)
    assert np.all(np.isnan(W.rh_metrics(np.zeros_like(w), t, tg)))


def test_ground_time():
    # reference: the known time of the ground Gaussian
    dt, tg = 0.1, 150.0
    t, w = canopy_and_ground(dt, tg, 4.0, 18.0, 0.6, 0.4, 1.5)
    assert abs(W.ground_time(w, t) - tg) < 0.1 * dt            # last return
    part = bin_gauss(t, dt, tg, 1.5, 0.4)
    late = part + bin_gauss(t, dt, tg + 30.0, 1.5, 0.05)       # a weaker, later ground echo
    assert abs(W.ground_time(w, t, ground=late) - tg) < 0.1 * dt
    assert math.isnan(W.ground_time(np.zeros_like(w), t))


# ----------------------------------------------------------------------------- xarray

def lidar_dataset(ground="by_hit", bare_dims=False, nan_band=False):
    """A hand-made run result for a lidar sensor 'als': 3 pulses from z0 = 30 m (two nadir,
    one 20 deg off nadir) over flat ground at z = 0 with a canopy layer at 12 m (absent for
    pulse 1), pulse FWHM 2 ns, two wavelengths with different energies.

    ``ground``: "by_hit": the ground part is the ``hit="ground"`` slice of
    ``als_waveform_by_hit`` (as a run gives it); None: absent. ``bare_dims``: name
    the dims ``pulse``/``time``/``laser_wavelength`` (first lidar of a scene) instead of
    ``als_pulse``/``als_time``/``als_laser_wavelength``. ``nan_band``: the layout of results
    written before the lidar had its own band dimension: the scene's ``wavelength``, with a third
    band (550 nm) that the lidar does not use (NaN)."""
    dt, fwhm, z0, hc = 0.25, 2.0, 30.0, 12.0
    st = fwhm * F2S
    t = (np.arange(1000) + 0.5) * dt
    wl = np.array([660.0, 1064.0])
    pos = np.array([[1.0, 2.0, z0], [5.0, 5.0, z0], [3.0, 4.0, z0]])
    th, ph = math.radians(20.0), math.radians(30.0)
    dirs = np.array([[0, 0, -1.0], [0, 0, -1.0],
                     [math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), -math.cos(th)]])
    e_can = np.array([[0.05, 0.20], [0.0, 0.0], [0.04, 0.15]])     # (pulse, wavelength)
    e_gnd = np.array([[0.02, 0.06], [0.05, 0.12], [0.01, 0.04]])
    wave = np.zeros((3, 2, t.size))
    gnd = np.zeros_like(wave)
    truth = []
    for p in range(3):
        cz = -dirs[p, 2]
        tc, tg = 2 * (z0 - hc) / cz / C, 2 * z0 / cz / C
        truth.append((tc, tg, cz))
        for k in range(2):
            gnd[p, k] = bin_gauss(t, dt, tg, st, e_gnd[p, k])
            wave[p, k] = gnd[p, k] + bin_gauss(t, dt, tc, st, e_can[p, k])
    if nan_band:
        wl = np.append(wl, 550.0)
        wave = np.concatenate([wave, np.full((3, 1, t.size), np.nan)], axis=1)
        gnd = np.concatenate([gnd, np.full((3, 1, t.size), np.nan)], axis=1)
    pd_, td, bd = ("pulse", "time", "laser_wavelength") if bare_dims else ("als_pulse", "als_time",
                                                                           "als_laser_wavelength")
    bd = "wavelength" if nan_band else bd
    dims = (pd_, bd, td)
    attrs = {"pulse_fwhm": fwhm, "bin": dt, "units": "1 (per bin)"}
    coords = {pd_: np.arange(3), bd: wl, td: t}
    for i, c in enumerate("xyz"):
        coords[f"als_{c}"] = (pd_, pos[:, i])
        coords[f"als_d{c}"] = (pd_, dirs[:, i])
    ds = xr.Dataset({"als_waveform": (dims, wave, attrs)}, coords=coords,
                    attrs={"plot_size_m": [4.0, 4.0]})
    if ground == "by_hit":
        leaf = wave - gnd
        ds.coords["hit"] = ("hit", np.array(["leaf", "wood", "ground"], dtype=object))
        ds["als_waveform_by_hit"] = ((pd_, "hit", bd, td),
                                     np.stack([leaf, np.zeros_like(leaf), gnd], axis=1), attrs)
    return ds, dict(pos=pos, dirs=dirs, e_can=e_can, e_gnd=e_gnd, truth=truth, hc=hc, st=st,
                    dt=dt)


def test_returns_table_positions_and_energies():
    # reference: the known geometry (returns at z = 12 m and z = 0 along each beam)
    ds, ref = lidar_dataset()
    df = W.returns_table(ds, "als")
    assert len(df) == 2 * (2 + 1 + 2)
    assert list(df.columns) == ["pulse", "wavelength", "return_number", "number_of_returns",
                                "time_ns", "range_m", "x", "y", "z", "amplitude", "energy", "hit"]
    # what scattered last, from waveform_by_hit at each return's peak: the ground at z = 0, leaves above
    low = np.abs(df["z"].to_numpy()) < 0.5
    assert set(df["hit"][low]) == {"ground"} and set(df["hit"][~low]) == {"leaf"}
    tol_t = 0.1 * ref["dt"]
    for (p, wl), g in df.groupby(["pulse", "wavelength"]):
        k = 0 if wl == 660.0 else 1
        tc, tg, cz = ref["truth"][p]
        want_t = [tc, tg] if ref["e_can"][p, k] > 0 else [tg]
        want_e = [ref["e_can"][p, k], ref["e_gnd"][p, k]][-len(want_t):]
        want_z = [ref["hc"], 0.0][-len(want_t):]
        assert list(g["return_number"]) == list(range(1, len(want_t) + 1))
        assert set(g["number_of_returns"]) == {len(want_t)}
        np.testing.assert_array_less(np.abs(g["time_ns"] - want_t), tol_t)
        np.testing.assert_allclose(g["energy"], want_e, rtol=0.01)
        np.testing.assert_allclose(g["range_m"], C * g["time_ns"] / 2, rtol=1e-15)
        xyz = ref["pos"][p] + ref["dirs"][p] * (np.asarray(want_t) * C / 2)[:, None]
        np.testing.assert_allclose(g[["x", "y", "z"]].to_numpy(), xyz, atol=C * tol_t / 2)
        np.testing.assert_allclose(g["z"], want_z, atol=C * tol_t / 2)
    one = W.returns_table(ds, "als", wavelength=1064.0)
    assert set(one["wavelength"]) == {1064.0} and len(one) == 5
    wrapped = W.returns_table(ds, "als", wrap=True)
    assert np.all((wrapped["x"] >= 0) & (wrapped["x"] < 4) & (wrapped["y"] < 4))
    np.testing.assert_allclose(wrapped["x"], np.mod(df["x"], 4.0), atol=1e-12)
    with pytest.raises(ValueError, match="not in the result"):
        W.returns_table(ds, "als", wavelength=500.0)
    with pytest.raises(ValueError, match="lidar sensors in it"):
        W.returns_table(ds, "tls")
    # the first lidar of a scene has bare 'pulse'/'time'/'laser_wavelength' dims; results of
    # older versions have the scene's 'wavelength' with NaN in unused bands: both read the same
    for old in (False, True):
        bare, _ = lidar_dataset(bare_dims=True, nan_band=old)
        df_bare = W.returns_table(bare, "als")
        assert set(df_bare["wavelength"]) == {660.0, 1064.0}
        pd.testing.assert_frame_equal(df_bare, df)


@pytest.mark.parametrize("ground, bare_dims", [("by_hit", False), (None, False),
                                               ("by_hit", True)])
def test_waveform_metrics_match_analytic(ground, bare_dims):
    # reference: F(h) = [E_g Phi(h / s) + E_c Phi((h - 12) / s)] / (E_g + E_c) with
    # s = c sigma_t cos(zenith) / 2, inverted with brentq; tolerance one bin of height plus
    # the 0.1-bin accuracy of the ground time
    ds, ref = lidar_dataset(ground, bare_dims, nan_band=bare_dims)
    out = W.waveform_metrics(ds, "als")
    pdim = "pulse" if bare_dims else "als_pulse"
    bdim = "wavelength" if bare_dims else "als_laser_wavelength"     # bare_dims: the old layout
    assert set(out.data_vars) == {"als_rh50", "als_rh98", "als_ground_time"}
    assert out["als_rh50"].dims == (pdim, bdim)
    source = {None: "last return", "by_hit": "als_waveform_by_hit (hit = ground)"}[ground]
    assert out["als_rh98"].attrs["ground_from"] == source
    np.testing.assert_array_equal(out["als_x"].values, ref["pos"][:, 0])
    if bare_dims:                                               # the unused band: NaN
        assert np.all(np.isnan(out["als_rh50"].sel(wavelength=550.0)))
    for p in range(3):
        tc, tg, cz = ref["truth"][p]
        s = C * ref["st"] * cz / 2
        tol = (C * ref["dt"] / 2) * 1.1 * cz
        for k in range(2):
            ec, eg = ref["e_can"][p, k], ref["e_gnd"][p, k]

            def frac(h, ec=ec, eg=eg):
                return (eg * norm.cdf(h / s) + ec * norm.cdf((h - ref["hc"]) / s)) / (ec + eg)

            for q in (50, 98):
                want = brentq(lambda h: frac(h) - q / 100, -5, 20)
                got = float(out[f"als_rh{q}"][p, k])
                assert abs(got - want) < tol, (p, k, q, got, want)
            assert abs(float(out["als_ground_time"][p, k]) - tg) < 0.1 * ref["dt"]
