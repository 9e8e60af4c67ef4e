"""Measurement I/O (``canopyrt.fit.measurements``) and synthetic GRIT-T data
(``canopyrt.fit.synthetic``).

References: the reading tests use small tables written out by hand here, with the expected
dataset worked out by hand (which rows survive, which are averaged). The synthetic tests rebuild
the GRIT-T pattern from the issue text (source zeniths 0, 15, 30, 45 deg; view zeniths 15-60 deg
x azimuths 0-330 deg at 30 deg, plus nadir) and the directions from the goniometer convention of
``canopyrt/bsdf/leaf-bsdf.md`` (``wi = (sin ti, 0, cos ti)``, ``wo = (sin to cos po, sin to sin po,
-/+ cos to)``) with plain math, and compare with ``pi * model.eval`` there. Noise checks use the
sampling distribution of a standard deviation (relative standard error ``1/sqrt(2 (N - 1))`` for
Gaussian residuals) and of a mean; bounds are 4 standard errors. All random draws use fixed seeds.
"""

import math
import warnings

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from canopyrt.bsdf import DualMicrofacetBTDF, MicrofacetBRDF
from canopyrt.fit import (measurement_directions, read_measurements, synthetic_goniometer,
                          write_measurements)
from canopyrt.fit.measurements import MeasurementWarning
from canopyrt.fit.synthetic import paper_snr

BTDF_PARAMS = dict(kL=0.35, n=1.45, alpha=0.25, alpha2=0.6, beta=0.3)
BRDF_PARAMS = dict(kd=0.2, ks=0.4, n=1.5, alpha=0.3)
COLUMNS = ["sample", "theta_i", "theta_o", "phi_o", "wavelength", "bctf"]


def _spectra(wl):
    """BTDF parameter spectra that vary with wavelength, inside the model's bounds."""
    x = (wl - wl.min()) / max(np.ptp(wl), 1.0)
    return dict(kL=0.2 + 0.3 * x, n=1.3 + 0.2 * x, alpha=0.15 + 0.2 * x ** 2,
                alpha2=0.3 + 0.4 * x, beta=0.1 + 0.5 * (1 - x))


def _dirs(ti, to, po, zsign):
    """Goniometer directions from the design document, scalar math only."""
    wi = np.array([[math.sin(math.radians(a)), 0.0, math.cos(math.radians(a))] for a in ti])
    wo = np.array([[math.sin(math.radians(t)) * math.cos(math.radians(p)),
                    math.sin(math.radians(t)) * math.sin(math.radians(p)),
                    zsign * math.cos(math.radians(t))] for t, p in zip(to, po)])
    return wi, wo


def _write(path, rows, header=",".join(COLUMNS)):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def _read_quiet(src, **kw):
    """Read while turning any warning into an error (for inputs that must read cleanly)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return read_measurements(src, **kw)


def _read_warn(src, **kw):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        ds = read_measurements(src, **kw)
    msgs = [str(w.message) for w in rec if issubclass(w.category, MeasurementWarning)]
    return ds, msgs


@pytest.fixture(scope="module")
def noisy():
    wl = np.array([420.0, 550.0, 1000.0, 1500.0, 2300.0])
    return synthetic_goniometer(_spectra(wl), wavelengths=wl, noise="paper", seed=3)


# ----------------------------------------------------------------------------- round trips


def test_csv_round_trip(noisy, tmp_path):
    path = write_measurements(noisy, tmp_path / "m.csv")
    head = path.read_text().splitlines()[0]
    assert head == ",".join(COLUMNS)
    back = _read_quiet(path)
    assert back.attrs["quantity"] == "bctf" and back.attrs["source"] == "m.csv"
    assert back["bctf"].dims == ("view", "wavelength")
    # exactly the same numbers (CSV floats are written round-trip exact)
    np.testing.assert_array_equal(back["bctf"].values, noisy["bctf"].values)
    for k in ("wavelength", "theta_i", "theta_o", "phi_o"):
        np.testing.assert_array_equal(back[k].values, noisy[k].values)
    assert list(back["sample"].values) == list(noisy["sample"].values)
    assert back["bctf"].attrs["units"] == "1" and "long_name" in back["bctf"].attrs


def test_netcdf_round_trip(noisy, tmp_path):
    path = write_measurements(noisy, tmp_path / "m.nc")
    back = _read_quiet(path)
    xr.testing.assert_equal(back, noisy)  # data, coords (incl. snr, true_*), ignoring attrs
    assert back.attrs["source"] == "m.nc" and back.attrs["original_source"] == "synthetic"
    assert back.attrs["model"] == "btdf" and back.attrs["quantity"] == "bctf"
    # a dataset input is checked and passed through unchanged
    xr.testing.assert_identical(_read_quiet(noisy), noisy)


def test_netcdf_keeps_missing_values(tmp_path):
    ds = synthetic_goniometer(BTDF_PARAMS, wavelengths=[500.0, 600.0], noise=None)
    ds["bctf"][3, 1] = np.nan
    back = _read_quiet(write_measurements(ds, tmp_path / "gap.nc"))
    assert np.isnan(back["bctf"].values[3, 1]) and np.isfinite(back["bctf"].values).sum() == 391
    back_csv = _read_quiet(write_measurements(ds, tmp_path / "gap.csv"))
    np.testing.assert_array_equal(back_csv["bctf"].values, ds["bctf"].values)
    assert len(pd.read_csv(tmp_path / "gap.csv")) == 391  # the NaN is not written as a row


def test_dataframe_input_sorted_and_gaps():
    rows = [  # shuffled; sample "b" misses 700 nm at one view
        ("b", 15, 30, 90, 700, 0.9), ("a", 0, 15, 30, 700, 0.4), ("b", 15, 30, 90, 600, 0.8),
        ("a", 0, 0, 0, 600, 0.1), ("a", 0, 15, 30, 600, 0.3), ("a", 0, 0, 0, 700, 0.2),
        ("b", 15, 0, 0, 600, 0.5), ("b", 15, 0, 0, 700, 0.6), ("a", 0, 15, 0, 600, 0.7),
    ]
    df = pd.DataFrame(rows, columns=[" Sample", "THETA_I", "theta_o", "phi_o ", "wavelength",
                                     "bctf"])
    df["extra"] = "ignored"
    ds = _read_quiet(df)
    assert ds.attrs["source"] == "pandas.DataFrame"
    np.testing.assert_array_equal(ds["wavelength"].values, [600.0, 700.0])
    views = list(zip(ds["sample"].values, ds["theta_i"].values, ds["theta_o"].values,
                     ds["phi_o"].values))
    assert views == [("a", 0, 0, 0), ("a", 0, 15, 0), ("a", 0, 15, 30), ("b", 15, 0, 0),
                     ("b", 15, 30, 90)]
    expect = np.array([[0.1, 0.2], [0.7, np.nan], [0.3, 0.4], [0.5, 0.6], [0.8, 0.9]])
    np.testing.assert_array_equal(ds["bctf"].values, expect)


def test_reflection_and_quantity_choice(tmp_path):
    p = _write(tmp_path / "r.csv", [("s", 30, 30, 180, 550, 0.3)],
               header="# GRIT-T, leaf 3\n# units: degrees, nm\n"
                      "sample,theta_i,theta_o,phi_o,wavelength,bcrf")
    ds = _read_quiet(p)
    assert ds.attrs["quantity"] == "bcrf" and "bcrf" in ds
    both = pd.DataFrame([("s", 0, 0, 0, 500, 0.1, 0.2)], columns=COLUMNS + ["bcrf"])
    with pytest.raises(ValueError, match="both 'bctf' and 'bcrf'"):
        read_measurements(both)
    assert _read_quiet(both, quantity="bcrf")["bcrf"].item() == 0.2
    with pytest.raises(ValueError, match="no 'bcrf' column"):
        read_measurements(both.drop(columns="bcrf"), quantity="bcrf")
    with pytest.raises(ValueError, match="quantity must be"):
        read_measurements(both, quantity="brdf")


# ----------------------------------------------------------------------------- validation


def test_missing_column_named(tmp_path):
    p = _write(tmp_path / "m.csv", [("s", 0, 0, 500, 0.2)],
               header="sample,theta_i,theta_o,wavelength,bctf")
    with pytest.raises(ValueError) as err:
        read_measurements(p)
    msg = str(err.value)
    assert "['phi_o']" in msg and "found columns" in msg and "theta_o" in msg
    assert "sample, theta_i, theta_o, phi_o, wavelength" in msg  # the expected layout
    with pytest.raises(ValueError, match="neither a 'bctf'"):
        read_measurements(pd.DataFrame([("s", 0, 0, 0, 500, 0.2)], columns=COLUMNS[:5] + ["val"]))


def test_non_numeric(tmp_path):
    rows = [("s", 0, 0, 0, 500, 0.2), ("s", "abc", 0, 0, 600, 0.3), ("s", 0, 0, 0, 700, 0.4)]
    ds, msgs = _read_warn(_write(tmp_path / "m.csv", rows))
    assert len(msgs) == 1 and "dropped 1 of 3 rows with non-numeric" in msgs[0]
    assert "theta_i" in msgs[0] and "abc" in msgs[0]
    np.testing.assert_array_equal(ds["wavelength"].values, [500.0, 700.0])
    # a whole column that is not numbers (e.g. decimal commas) is an error, not 100 % dropped
    bad = [("s", 0, 0, 0, "500", '"0,2"'), ("s", 0, 0, 0, "600", '"0,3"')]
    with pytest.raises(ValueError, match="column 'bctf' holds no numbers"):
        read_measurements(_write(tmp_path / "comma.csv", bad))


def test_out_of_range_angles_dropped(tmp_path):
    rows = [
        ("s", 0, 0, 0, 500, 0.1),
        ("s", 90, 0, 0, 500, 0.1),     # theta_i = 90 is out
        ("s", -1, 0, 0, 500, 0.1),     # negative theta_i
        ("s", 0, 90, 0, 500, 0.1),     # theta_o = 90
        ("s", 0, 15, 361, 500, 0.1),   # phi_o > 360
        ("s", 0, 15, -30, 500, 0.1),   # phi_o < 0
        ("s", 0, 15, 360, 500, 0.5),   # phi_o = 360 -> 0, kept
        ("s", 45, 89.5, 0, 500, 0.2),  # inside
    ]
    ds, msgs = _read_warn(_write(tmp_path / "m.csv", rows))
    assert len(msgs) == 1
    assert "dropped 5 of 8 rows with angles out of range" in msgs[0]
    assert "2 with theta_i" in msgs[0] and "1 with theta_o" in msgs[0] and "2 with phi_o" in msgs[0]
    views = list(zip(ds["theta_i"].values, ds["theta_o"].values, ds["phi_o"].values))
    assert views == [(0, 0, 0), (0, 15, 0), (45, 89.5, 0)]
    np.testing.assert_array_equal(ds["bctf"].values[:, 0], [0.1, 0.5, 0.2])


def test_nan_rows_dropped(tmp_path):
    rows = [("s", 0, 0, 0, 500, 0.1), ("s", 0, 0, 0, 600, ""), ("s", 0, "NaN", 0, 700, 0.3),
            ("", 0, 0, 0, 800, 0.3), ("NA", 0, 0, 0, 500, 0.7)]  # "NA" is a sample name
    ds, msgs = _read_warn(_write(tmp_path / "m.csv", rows))
    assert len(msgs) == 1 and "dropped 3 of 5 rows with missing (NaN or empty)" in msgs[0]
    assert list(ds["sample"].values) == ["NA", "s"]
    df = pd.DataFrame([("s", 0.0, 0.0, 0.0, 500.0, 0.1), ("s", 0.0, 0.0, np.nan, 600.0, 0.1),
                       ("s", 0.0, 0.0, 0.0, 600.0, np.nan)], columns=COLUMNS)
    ds, msgs = _read_warn(df)
    assert len(msgs) == 1 and "dropped 2 of 3 rows with missing" in msgs[0]
    assert ds["bctf"].shape == (1, 1)


def test_infinite_values_dropped_negative_kept():
    """Infinite readings are errors; small negative ones are noise at low signal and are kept
    (dropping them would bias fits at absorbing wavelengths upward)."""
    df = pd.DataFrame([("s", 0, 0, 0, 500, 0.1), ("s", 0, 0, 0, 600, -0.01),
                       ("s", 0, 0, 0, 700, np.inf), ("s", 0, 0, 0, 800, 0.0)], columns=COLUMNS)
    ds, msgs = _read_warn(df)
    assert len(msgs) == 2
    assert any("dropped 1 of 4 rows with an infinite bctf" in m for m in msgs)
    assert any("kept 1 of 4 rows with a negative bctf" in m for m in msgs)
    np.testing.assert_array_equal(ds["wavelength"].values, [500.0, 600.0, 800.0])
    assert ds["bctf"].sel(wavelength=600.0).item() == -0.01


def test_duplicates_averaged():
    df = pd.DataFrame([("s", 0, 15, 30, 500, 1.0), ("s", 0, 15, 30, 500, 3.0),
                       ("s", 0, 15, 30, 500, 2.0), ("s", 0, 15, 30, 600, 5.0),
                       ("t", 0, 15, 30, 500, 7.0)], columns=COLUMNS)
    ds, msgs = _read_warn(df)
    assert len(msgs) == 1 and "3 rows repeat 1" in msgs[0] and "averaged" in msgs[0]
    np.testing.assert_array_equal(ds["bctf"].values, [[2.0, 5.0], [7.0, np.nan]])


def test_nothing_left(tmp_path):
    rows = [("s", 95, 0, 0, 500, 0.1), ("s", 0, 0, 0, 500, float("inf")), ("s", 0, 0, 0, "", 0.1)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match="no valid measurement is left after dropping all 3"):
            read_measurements(_write(tmp_path / "m.csv", rows))
    with pytest.raises(ValueError, match="no rows"):
        read_measurements(pd.DataFrame(columns=COLUMNS))


def test_bad_sources(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_measurements(tmp_path / "nope.csv")
    (tmp_path / "m.xlsx").write_text("x")
    with pytest.raises(ValueError, match="suffix '.xlsx'"):
        read_measurements(tmp_path / "m.xlsx")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(ValueError, match="empty"):
        read_measurements(tmp_path / "empty.csv")
    (tmp_path / "junk.nc").write_text("not a NetCDF file")
    with pytest.raises(ValueError, match="cannot read .* as a NetCDF file"):
        read_measurements(tmp_path / "junk.nc")
    with pytest.raises(TypeError, match="xarray.Dataset"):
        read_measurements(42)
    ds = xr.Dataset({"bctf": (("view", "wavelength"), np.ones((2, 1)))},
                    coords={"wavelength": [500.0]})
    with pytest.raises(ValueError, match="lacks the coordinates"):
        read_measurements(ds)


def test_measurement_directions():
    df = pd.DataFrame([("s", 30, 45, 120, 500, 0.1), ("s", 0, 0, 0, 500, 0.1)], columns=COLUMNS)
    ds = _read_quiet(df)
    wi, wo = measurement_directions(ds)
    ewi, ewo = _dirs([0, 30], [0, 45], [0, 120], -1.0)  # views sorted: nadir first
    np.testing.assert_allclose(wi, ewi, atol=1e-15)
    np.testing.assert_allclose(wo, ewo, atol=1e-15)
    assert np.all(wo[:, 2] < 0) and np.all(wi[:, 2] > 0)
    _, wo_r = measurement_directions(ds.rename(bctf="bcrf").assign_attrs(quantity="bcrf"))
    assert np.all(wo_r[:, 2] > 0)
    np.testing.assert_allclose(wo_r[:, :2], wo[:, :2])


# ----------------------------------------------------------------------------- synthetic


def test_synthetic_pattern():
    ds = synthetic_goniometer(BTDF_PARAMS, wavelengths=[550.0], noise=None, sample="leaf-7")
    assert ds.sizes == {"view": 196, "wavelength": 1}
    assert ds.attrs["quantity"] == "bctf" and ds.attrs["source"] == "synthetic"
    assert set(ds["sample"].values) == {"leaf-7"}
    expect_views = {(0.0, 0.0)} | {(z, a) for z in (15.0, 30.0, 45.0, 60.0)
                                   for a in range(0, 360, 30)}
    assert len(expect_views) == 49
    for s in (0.0, 15.0, 30.0, 45.0):
        sel = ds["theta_i"].values == s
        got = list(zip(ds["theta_o"].values[sel], ds["phi_o"].values[sel]))
        assert len(got) == 49 and set(got) == expect_views
    assert sorted(set(ds["theta_i"].values)) == [0.0, 15.0, 30.0, 45.0]
    keys = list(zip(ds["theta_i"].values, ds["theta_o"].values, ds["phi_o"].values))
    assert keys == sorted(keys)  # the order read_measurements produces
    xr.testing.assert_identical(_read_quiet(ds), ds)


@pytest.mark.parametrize("model", ["btdf", "brdf"])
def test_synthetic_noise_free_equals_model(model):
    wl = np.array([450.0, 680.0, 1450.0, 2100.0])
    if model == "btdf":
        params = _spectra(wl)
        ref, zsign, q = DualMicrofacetBTDF(**params, check=False), -1.0, "bctf"
    else:
        params = dict(kd=np.array([0.05, 0.1, 0.2, 0.3]), ks=np.array([0.5, 0.4, 0.3, 0.2]),
                      n=1.5, alpha=np.array([0.1, 0.2, 0.3, 0.4]))
        ref, zsign, q = MicrofacetBRDF(**params, check=False), 1.0, "bcrf"
    ds = synthetic_goniometer(params, model=model, wavelengths=wl, noise=None)
    assert ds.attrs["quantity"] == q and q in ds
    wi, wo = _dirs(ds["theta_i"].values, ds["theta_o"].values, ds["phi_o"].values, zsign)
    expect = np.pi * ref.eval(wi, wo)
    np.testing.assert_allclose(ds[q].values, expect, rtol=1e-12, atol=0)
    assert np.all(expect > 0)
    np.testing.assert_array_equal(ds["true_kd" if model == "brdf" else "true_kL"].values,
                                  params["kd" if model == "brdf" else "kL"])
    assert np.all(np.isinf(ds["snr"].values))


def test_synthetic_from_datasets():
    wl = np.array([500.0, 600.0, 700.0])
    sp = _spectra(wl)
    pds = xr.Dataset({k: ("wavelength", v) for k, v in sp.items()}, coords={"wavelength": wl})
    a = synthetic_goniometer(pds, noise=None)
    b = synthetic_goniometer(sp, wavelengths=wl, noise=None)
    xr.testing.assert_identical(a, b)
    # interpolated to other wavelengths: linear in the parameters
    c = synthetic_goniometer(pds, wavelengths=[550.0], noise=None)
    assert c["true_kL"].item() == pytest.approx(0.5 * (sp["kL"][0] + sp["kL"][1]))
    # leaf-set style BRDF lobes per side
    lobe = {"kd": ([0.1, 0.2], [0.3, 0.4]), "ks": ([0.3, 0.3], [0.1, 0.1]),
            "n": ([1.5, 1.5], [1.4, 1.4]), "alpha": ([0.2, 0.3], [0.4, 0.5])}
    lobes = xr.Dataset({f"{side}_{p}": ("wavelength", v[k]) for p, v in lobe.items()
                        for k, side in enumerate(("front", "back"))},
                       coords={"wavelength": [500.0, 600.0]})
    back = synthetic_goniometer(lobes, model="brdf", noise=None, side="back")
    np.testing.assert_array_equal(back["true_kd"].values, [0.3, 0.4])
    with pytest.raises(ValueError, match="outside the parameter spectra"):
        synthetic_goniometer(pds, wavelengths=[450.0])


def test_synthetic_errors():
    with pytest.raises(ValueError, match="missing \\['beta'\\]"):
        synthetic_goniometer({k: v for k, v in BTDF_PARAMS.items() if k != "beta"})
    with pytest.raises(ValueError, match="give the wavelengths"):
        synthetic_goniometer(dict(BTDF_PARAMS, kL=[0.1, 0.2]))
    with pytest.raises(ValueError, match="model must be"):
        synthetic_goniometer(BTDF_PARAMS, model="bsdf")
    with pytest.raises(ValueError, match="kL = 1.5 at 600 nm is outside"):
        synthetic_goniometer(dict(BTDF_PARAMS, kL=[0.1, 1.5]), wavelengths=[500.0, 600.0])
    with pytest.raises(ValueError, match="noise must be"):
        synthetic_goniometer(BTDF_PARAMS, wavelengths=[500.0], noise="high")
    with pytest.raises(ValueError, match="SNR"):
        synthetic_goniometer(BTDF_PARAMS, wavelengths=[500.0], noise=0)


def test_paper_snr_curve():
    """The documented curve: 500 on 450-2000 nm, < 10 beyond 10-nm steps, ~5 at the ends."""
    wl = np.arange(350.0, 2501.0, 1.0)
    snr = paper_snr(wl)
    inside = (wl >= 450) & (wl <= 2000)
    assert np.all(snr[inside] == 500.0)
    assert np.all(snr[(wl <= 440) | (wl >= 2010)] <= 10.0 + 1e-9)
    assert paper_snr(350.0) == pytest.approx(5.0) and paper_snr(2500.0) == pytest.approx(5.0)
    d = np.diff(np.log(snr))  # continuous: no jump larger than the 10-nm steps allow
    assert np.max(np.abs(d)) < 0.7
    assert np.all(d[wl[1:] <= 450] >= 0) and np.all(d[wl[:-1] >= 2000] <= 0)


def test_synthetic_noise_level():
    """Relative residual std of noisy vs noise-free data = 1/SNR within sampling error."""
    wl = np.array([400.0, 445.0, 550.0, 2005.0, 2300.0])
    clean = synthetic_goniometer(_spectra(wl), wavelengths=wl, noise=None)
    noisy = synthetic_goniometer(_spectra(wl), wavelengths=wl, noise="paper", seed=11)
    snr = paper_snr(wl)
    np.testing.assert_array_equal(noisy["snr"].values, snr)
    r = noisy["bctf"].values / clean["bctf"].values - 1.0
    n = r.shape[0]
    sd = r.std(axis=0, ddof=1) * snr  # ~ 1 each
    assert np.all(np.abs(sd - 1.0) < 4.0 / math.sqrt(2 * (n - 1))), sd
    assert np.all(np.abs(r.mean(axis=0) * snr) < 4.0 / math.sqrt(n))
    # a constant SNR, pooled over many wavelengths: a tighter check
    wl2 = np.linspace(600.0, 1800.0, 60)
    clean2 = synthetic_goniometer(BTDF_PARAMS, wavelengths=wl2, noise=None)
    noisy2 = synthetic_goniometer(BTDF_PARAMS, wavelengths=wl2, noise=40.0, seed=5)
    r2 = (noisy2["bctf"].values / clean2["bctf"].values - 1.0).ravel()
    assert abs(r2.std(ddof=1) * 40.0 - 1.0) < 4.0 / math.sqrt(2 * (r2.size - 1))
    assert noisy2.attrs["noise"] == "snr=40"


def test_leaf_variation():
    wl = np.array([500.0, 900.0, 1600.0])
    sp = _spectra(wl)
    base = synthetic_goniometer(sp, wavelengths=wl, noise=None)
    none = synthetic_goniometer(sp, wavelengths=wl, noise=None, leaf_variation=0.0, seed=9)
    np.testing.assert_array_equal(none["bctf"].values, base["bctf"].values)
    var = synthetic_goniometer(sp, wavelengths=wl, noise=None, leaf_variation=0.2, seed=9)
    ti = var["theta_i"].values
    # independent recomputation from the factors the dataset reports, one leaf per source angle
    fk, fb = var.attrs["leaf_scale_kL"], var.attrs["leaf_scale_beta"]
    assert len(set(np.round(fk, 12))) == 4 and len(set(np.round(fb, 12))) == 4
    assert np.all(np.abs(fk - 1) > 1e-6)
    for k, s in enumerate((0.0, 15.0, 30.0, 45.0)):
        sel = ti == s
        model = DualMicrofacetBTDF(**dict(sp, kL=np.minimum(sp["kL"] * fk[k], 1.0),
                                          beta=sp["beta"] * fb[k]), check=False)
        wi, wo = _dirs(ti[sel], var["theta_o"].values[sel], var["phi_o"].values[sel], -1.0)
        np.testing.assert_allclose(var["bctf"].values[sel], np.pi * model.eval(wi, wo),
                                   rtol=1e-12)
    ratio = var["bctf"].values / base["bctf"].values
    per_source = [ratio[ti == s] for s in (0.0, 15.0, 30.0, 45.0)]
    assert all(not np.allclose(per_source[0], p) for p in per_source[1:])
    # the noise realization does not depend on leaf_variation (leaf factors drawn first)
    n0 = synthetic_goniometer(sp, wavelengths=wl, noise=100.0, seed=9)
    n1 = synthetic_goniometer(sp, wavelengths=wl, noise=100.0, leaf_variation=0.2, seed=9)
    np.testing.assert_allclose(n0["bctf"].values / base["bctf"].values,
                               n1["bctf"].values / var["bctf"].values, rtol=1e-12)


def test_mirrored_azimuths_are_said():
    # reference: measurements from the public class (forward lobe at phi_o = 180) are not
    # flagged; the same values with their azimuths counted from the other side are
    import warnings

    from canopyrt.fit import fit_brdf
    from canopyrt.fit.measurements import MeasurementWarning, forward_ratio, make_dataset
    from test_fit_btdf import goniometer, stack

    true = dict(kd=0.1, ks=0.3, n=1.5, alpha=0.3)
    ds = goniometer(stack([true]), np.array([550.0]), model="brdf")
    r, n = forward_ratio(ds)
    assert r > 1.1 and n == 1
    flipped = make_dataset(ds["sample"].values, ds["theta_i"].values, ds["theta_o"].values,
                           (180.0 - ds["phi_o"].values) % 360.0, ds["wavelength"].values,
                           ds["bcrf"].values, "bcrf", "flipped")
    assert forward_ratio(flipped)[0] == pytest.approx(1 / r, rel=1e-9)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit_brdf(flipped, workers=1, progress=False)
        fit_brdf(ds, workers=1, progress=False)
    said = [str(w.message) for w in caught if issubclass(w.category, MeasurementWarning)]
    assert len(said) == 1 and "look azimuth-mirrored" in said[0] and "(180 - phi_o) mod 360" in said[0]


def test_a_table_read_in_chunks_is_the_table_read_whole(tmp_path, monkeypatch):
    # reference: pandas' own groupby mean of the valid rows, and the same table read in one
    # chunk; rows that repeat, are missing, out of range or shuffled, and chunks of 7 rows
    import warnings

    import pandas as pd

    from canopyrt.fit import table
    from canopyrt.fit.measurements import MeasurementWarning, read_measurements

    rng = np.random.default_rng(2)
    rows = [(s, ti, to, po, wl, float(rng.uniform(0.01, 0.5)))
            for s in ("b", "a") for ti in (0.0, 30.0) for to in (0.0, 20.0, 40.0) for po in (0.0, 180.0)
            for wl in (700.0, 500.0, 600.0)]
    rows += rows[:9]                                        # repeated measurements
    rows += [("a", 95.0, 10.0, 0.0, 500.0, 0.2), ("b", 10.0, 10.0, 0.0, -5.0, 0.2), ("", 0.0, 0.0, 0.0, 500.0, 0.1)]
    order = rng.permutation(len(rows))
    df = pd.DataFrame([rows[i] for i in order], columns=["sample", "theta_i", "theta_o", "phi_o", "wavelength", "bcrf"])
    path = tmp_path / "t.csv"
    df.to_csv(path, index=False)

    def read():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ds = read_measurements(str(path))
        return ds, [str(w.message) for w in caught if issubclass(w.category, MeasurementWarning)]

    whole, said_whole = read()
    monkeypatch.setattr(table, "CHUNK_ROWS", 7)
    parts, said_parts = read()
    assert said_parts == said_whole and len(said_whole) == 4       # missing, angle, wavelength, repeats
    np.testing.assert_array_equal(parts["bcrf"].values, whole["bcrf"].values)
    for k in ("sample", "theta_i", "theta_o", "phi_o", "wavelength"):
        np.testing.assert_array_equal(parts[k].values, whole[k].values)
    good = df[(df["sample"] != "") & df["sample"].notna() & (df["theta_i"] < 90) & (df["wavelength"] > 0)]
    ref = good.groupby(["sample", "theta_i", "theta_o", "phi_o", "wavelength"])["bcrf"].mean().unstack("wavelength")
    np.testing.assert_allclose(whole["bcrf"].values, ref.to_numpy(), rtol=1e-12)
    assert list(whole["wavelength"].values) == [500.0, 600.0, 700.0] and whole["sample"].values[0] == "a"
