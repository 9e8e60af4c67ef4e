"""The ``canopyrt fit`` command and the fit report (:mod:`canopyrt.fit.report`).

References: the report's numbers are checked against computations done here directly on the
hand-built fit-result datasets (numpy means over the 450-2300 nm mask, argmax of ``|corr|`` over
the upper triangle), not through the report module; the markdown is parsed back as text. The
fit datasets are made-up but valid instances of the fit-result dataset (seeded numpy
generator), and the command runs with the fit function replaced by a stand-in that records its
arguments. The end-to-end test fits noise-free synthetic GRIT-T data made from known parameters
(:func:`canopyrt.fit.synthetic_goniometer`), whose true values are the reference.
"""

import importlib.util
import re

import numpy as np
import pytest
import xarray as xr

from canopyrt.cli import main
from canopyrt.commands import CommandError
from canopyrt.commands import fit as fitcmd
from canopyrt.commands.fit import parse_bounds, parse_init, parse_wavelengths
from canopyrt.fit.report import fit_report

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
BTDF = ("kL", "n", "alpha", "alpha2", "beta")
BRDF = ("kd", "ks", "n", "alpha")
THETAS = (0.0, 15.0, 30.0, 45.0)
# 20 wavelengths: Table IV's 450/650/850/1550 exactly, 553 and 1063 stand in for 550 and 1060
# (within 5 nm), 2056 is too far from 2050 (no row). 400, 2400, 2450 lie outside 450-2300 nm.
WL20 = np.array([400, 450, 500, 553, 600, 650, 700, 850, 1000, 1063, 1200, 1400, 1550, 1700,
                 1900, 2056, 2200, 2300, 2400, 2450], dtype=float)


def fake_result(wl=WL20, params=BTDF, seed=0, thetas=THETAS, fail=(), model="btdf", sample="leaf-1"):
    """A made-up fit result in the fit-result layout: random parameters and standard errors,
    valid correlation matrices (normalized Gram matrices), NRMSE per source angle and overall."""
    rng = np.random.default_rng(seed)
    wl = np.asarray(wl, dtype=float)
    nw, npar = wl.size, len(params)
    ds = xr.Dataset(coords={"wavelength": wl, "param": list(params), "param2": list(params),
                            "theta_i": list(thetas)})
    for p in params:
        ds[p] = ("wavelength", rng.uniform(0.3, 1.5, nw))
        ds[p + "_stderr"] = ("wavelength", rng.uniform(0.01, 0.1, nw))
    a = rng.normal(size=(nw, npar, npar + 2))
    c = np.einsum("wik,wjk->wij", a, a)
    d = np.sqrt(np.einsum("wii->wi", c))
    ds["correlation"] = (("wavelength", "param", "param2"), c / d[:, :, None] / d[:, None, :])
    ds["nrmse_by_source"] = (("wavelength", "theta_i"), rng.uniform(0.01, 0.2, (nw, len(thetas))))
    ds["nrmse"] = ("wavelength", rng.uniform(0.01, 0.2, nw))
    ok = np.ones(nw, dtype=bool)
    ok[list(fail)] = False
    ds["success"] = ("wavelength", ok)
    ds["restarts"] = ("wavelength", rng.integers(0, 3, nw))
    ds["nfev"] = ("wavelength", rng.integers(20, 200, nw))
    ds.attrs.update(model=model, sample=sample, parameters=",".join(params), smoothing_nm=0,
                    outlier_removal=0, stability_threshold=0.1, canopyrt_version="0.1.0",
                    source="made-up", created="2024-01-01T00:00:00+00:00")
    for p in params:
        ds.attrs.update({f"init_{p}": 0.5, f"lower_{p}": 0.0, f"upper_{p}": 3.0})
    return ds


def _check_png(path, min_px=200):
    """A readable PNG of non-trivial size whose pixels are not all the same."""
    import matplotlib.image as mpimg

    path = str(path)
    with open(path, "rb") as fh:
        assert fh.read(8) == PNG_SIGNATURE
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] >= min_px and img.shape[1] >= min_px
    assert float(np.std(img[..., :3])) > 0.01
    return img


def _table_after(md, heading):
    """The rows (lists of cell strings) of the first markdown table after ``heading``."""
    start = md.index(heading)
    rows = []
    for line in md[start:].splitlines()[1:]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            break
    return rows[0], [r for r in rows[2:]]


def _independent_mean_nrmse(ds, lo=450.0, hi=2300.0):
    wl = ds["wavelength"].values
    m = (wl >= lo) & (wl <= hi)
    return float(np.nanmean(ds["nrmse"].values[m])), {
        float(t): float(np.nanmean(ds["nrmse_by_source"].sel(theta_i=t).values[m])) for t in ds["theta_i"].values}


def _independent_top_pair(ds, target):
    wl = ds["wavelength"].values
    k = int(np.argmin(np.abs(wl - target)))
    names = list(ds["param"].values)
    c = ds["correlation"].values[k]
    iu = np.triu_indices(len(names), 1)
    j = int(np.argmax(np.abs(c[iu])))
    return f"{names[iu[0][j]]}, {names[iu[1][j]]}", float(c[iu][j])


# ---------------------------------------------------------------------------- option parsing

def test_wavelength_specs():
    measured = np.arange(400.0, 2501.0, 1.0)
    r = parse_wavelengths("450:2300")
    assert r.kind == "range"
    np.testing.assert_array_equal(r.select(measured), np.arange(450.0, 2301.0))
    g = parse_wavelengths("450:2300:10")
    assert g.kind == "grid"
    np.testing.assert_array_equal(g.select(measured), np.arange(450.0, 2301.0, 10.0))
    # a grid over coarser data picks the nearest measured wavelength within step/2
    coarse = np.arange(401.0, 2500.0, 4.0)
    sel = parse_wavelengths("450:470:10").select(coarse)
    np.testing.assert_array_equal(sel, [449.0, 461.0, 469.0])
    lst = parse_wavelengths("850, 550,670")
    assert lst.kind == "list"
    np.testing.assert_array_equal(lst.select(measured), [550.0, 670.0, 850.0])
    np.testing.assert_array_equal(parse_wavelengths("550").select(measured), [550.0])
    # a list value within 0.5 nm of a measured wavelength is taken
    np.testing.assert_array_equal(parse_wavelengths("550.3").select(measured), [550.0])


@pytest.mark.parametrize("text, words", [
    ("abc", ["not understood", "lo:hi"]), ("2300:450", ["lo <= hi"]), ("450:2300:0", ["step"]),
    ("450:", ["not understood"]), ("1:2:3:4", ["not understood"]), ("", ["empty"]),
    ("550,,650", ["not understood"]), ("-5", ["> 0"]), ("450:nan", ["not understood"]),
])
def test_wavelength_spec_errors(text, words):
    with pytest.raises(CommandError) as err:
        parse_wavelengths(text)
    for w in words:
        assert w in str(err.value)


def test_wavelength_selection_errors():
    measured = np.arange(400.0, 1001.0, 2.0)
    with pytest.raises(CommandError, match="nearest measured wavelength is 550 nm"):
        parse_wavelengths("551").select(measured)
    with pytest.raises(CommandError, match="selects no measured wavelength.*400-1000 nm"):
        parse_wavelengths("1500:2300").select(measured)


def test_init_and_bounds_parsing():
    assert parse_init([["n=1.4", "kl=0.2"], ["alpha2=0.5"]], "btdf") == {"n": 1.4, "kL": 0.2, "alpha2": 0.5}
    assert parse_init(["ks=0.1"], "brdf") == {"ks": 0.1}
    assert parse_init(None, "btdf") == {}
    assert parse_bounds([["n=1:2.5"], ["beta=0.001:4"]], "btdf") == {"n": (1.0, 2.5), "beta": (0.001, 4.0)}


@pytest.mark.parametrize("fn, item, model, words", [
    (parse_init, "foo=1", "btdf", ["no parameter 'foo'", "kL, n, alpha, alpha2, beta"]),
    (parse_init, "alpha2=0.4", "brdf", ["brdf model has no parameter 'alpha2'", "kd, ks, n, alpha"]),
    (parse_init, "n", "btdf", ["NAME=VALUE"]),
    (parse_init, "n=", "btdf", ["NAME=VALUE"]),
    (parse_init, "n=abc", "btdf", ["'abc' is not a number"]),
    (parse_init, "n=inf", "btdf", ["finite"]),
    (parse_bounds, "n=2:1", "btdf", ["lower bound must be below"]),
    (parse_bounds, "n=1", "btdf", ["NAME=LO:HI"]),
    (parse_bounds, "n=1:x", "btdf", ["'x' is not a number"]),
    (parse_bounds, "eta=1:2", "btdf", ["no parameter 'eta'"]),
])
def test_init_and_bounds_errors(fn, item, model, words):
    with pytest.raises(CommandError) as err:
        fn([item], model)
    for w in words:
        assert w in str(err.value)


# ---------------------------------------------------------------------------- the report

def test_report_numbers_and_files(tmp_path):
    ds = fake_result(fail=(3, 4, 10))
    ds["kL"][5] = 3.0  # on its upper bound (attrs upper_kL = 3)
    paths = fit_report(ds, out_dir=tmp_path / "rep", stem="oak", command="canopyrt fit oak.csv -o oak.nc")
    assert set(paths) == {"markdown", "nrmse", "parameters"}
    md = open(paths["markdown"], encoding="utf-8").read()
    assert "canopyrt fit oak.csv -o oak.nc" in md

    # Table III: mean NRMSE over 450-2300 nm, overall and per source angle
    header, rows = _table_after(md, "Mean NRMSE, 450-2300 nm")
    assert header == ["views", "mean NRMSE", "wavelengths"]
    want, want_by = _independent_mean_nrmse(ds)
    got = {r[0]: float(r[1]) for r in rows}
    assert got["all views"] == pytest.approx(want, rel=1e-3)
    for t, v in want_by.items():
        assert got[f"θi = {t:g}°"] == pytest.approx(v, rel=1e-3)
    assert rows[0][2] == "17"  # 17 of the 20 wavelengths lie in 450-2300 nm

    # success share: 3 of 20 failed
    assert "17 of 20 wavelengths (85.0 %)" in md
    assert "Failed at: 553-600, 1200 nm." in md

    # Table IV: rows for the wavelengths present within 5 nm, the strongest pair per row
    header, rows = _table_after(md, "Largest parameter correlations")
    assert header[0] == "wavelength (nm)" and header[-1] == "strongest pair"
    labels = [r[0] for r in rows]
    assert labels == ["450", "550 (fit at 553)", "650", "850", "1060 (fit at 1063)", "1550", "mean"]
    row550 = rows[1]
    pair, r = _independent_top_pair(ds, 550.0)
    assert row550[-1] == f"{pair} ({r:+.3f})"
    # every pair with |r| >= 0.3 at a table row has a column, and at least 6 columns
    table_idx = [int(np.argmin(np.abs(WL20 - t))) for t in (450, 553, 650, 850, 1063, 1550)]
    names = list(BTDF)
    strong = {f"{names[i]}, {names[j]}" for k in table_idx for i in range(5) for j in range(i + 1, 5)
              if abs(ds["correlation"].values[k, i, j]) >= 0.3}
    assert strong <= set(header[1:-1]) and len(header) - 2 >= 6
    col = header.index(pair)
    assert float(row550[col]) == pytest.approx(r, abs=0.005)

    # parameter ranges over the successful fits
    header, rows = _table_after(md, "Parameter ranges")
    ok = ds["success"].values
    for row in rows:
        vals = ds[row[0]].values[ok]
        assert float(row[1]) == pytest.approx(vals.min(), rel=1e-3)
        assert float(row[3]) == pytest.approx(vals.max(), rel=1e-3)
    assert [r[0] for r in rows] == list(BTDF)
    assert header[-1] == "wavelengths at a bound" and [r[-1] for r in rows] == ["1", "0", "0", "0", "0"]

    assert "canopyrt (report)" in md and "machine" in md
    for key in ("nrmse", "parameters"):
        _check_png(paths[key])
        assert f"](oak_{key}.png)" in md


def test_report_sample_dimension_and_brdf(tmp_path):
    """One section and one pair of figures per sample of a leading 'sample' dimension."""
    parts = [fake_result(params=BRDF, model="brdf", seed=s, thetas=(0.0, 30.0)) for s in (1, 2)]
    ds = xr.concat(parts, dim=xr.DataArray(["maple", "red oak"], dims="sample"),
                   combine_attrs="drop_conflicts")
    paths = fit_report(ds, out_dir=tmp_path, stem="two")
    assert set(paths) == {"markdown", "nrmse/maple", "parameters/maple", "nrmse/red oak", "parameters/red oak"}
    assert paths["nrmse/red oak"].endswith("two_red_oak_nrmse.png")
    md = open(paths["markdown"], encoding="utf-8").read()
    sections = re.split(r"^## Sample ", md, flags=re.M)
    assert [s.splitlines()[0] for s in sections[1:]] == ["maple", "red oak"]
    for part, sec in zip(parts, sections[1:]):
        _, rows = _table_after(sec, "Mean NRMSE, 450-2300 nm")
        assert float(rows[0][1]) == pytest.approx(_independent_mean_nrmse(part)[0], rel=1e-3)
        assert "θi = 30°" in rows[2][0]
        header, _ = _table_after(sec, "Largest parameter correlations")
        assert len(header) - 2 == 6  # 4 parameters: all 6 pairs
    for key, p in paths.items():
        if key != "markdown":
            _check_png(p)


def test_report_without_table_wavelengths(tmp_path):
    """Outside 450-2300 nm and far from the Table IV wavelengths: the report says so."""
    ds = fake_result(wl=[350.0, 360.0, 2400.0], seed=3)
    md = open(fit_report(ds, out_dir=tmp_path, stem="edge")["markdown"], encoding="utf-8").read()
    assert "No fitted wavelength lies in 450-2300 nm" in md
    assert f"{float(np.mean(ds['nrmse'].values)):.4g}" in md
    assert "None of 450, 550" in md


def test_report_rejects_non_result(tmp_path):
    with pytest.raises(ValueError, match="not a fit result"):
        fit_report(xr.Dataset({"x": ("wavelength", [1.0])}), out_dir=tmp_path, stem="x")


# ---------------------------------------------------------------------------- the command

def _measurement_csv(path, wl=WL20, quantity="bctf", samples=("leaf-1",)):
    """A small, valid measurement table (long CSV layout), values made up."""
    rng = np.random.default_rng(7)
    lines = [f"sample,theta_i,theta_o,phi_o,wavelength,{quantity}"]
    for s in samples:
        for ti in (0, 30):
            for to, po in ((0, 0), (30, 0), (30, 180), (60, 90)):
                for w in wl:
                    lines.append(f"{s},{ti},{to},{po},{w:g},{rng.uniform(0.05, 0.4):.5f}")
    path.write_text("\n".join(lines) + "\n")
    return path


class FakeFit:
    """Stands in for fit_btdf / fit_brdf: records its arguments, returns a made-up result over
    the wavelengths it was asked for."""

    def __init__(self):
        self.calls = []

    def __call__(self, measurements, **kw):
        self.calls.append((measurements, kw))
        model = "brdf" if "bcrf" in measurements else "btdf"
        wl = kw.get("wavelengths")
        wl = measurements["wavelength"].values if wl is None else wl
        return fake_result(wl=wl, params=BTDF if model == "btdf" else BRDF, model=model, fail=(0,))


@pytest.fixture
def fake_fit(monkeypatch):
    fake = FakeFit()
    monkeypatch.setattr(fitcmd, "_fit_function", lambda model: fake)
    return fake


def test_fit_command_writes_netcdf_report_and_summary(tmp_path, capsys, fake_fit):
    csv = _measurement_csv(tmp_path / "meas.csv")
    out = tmp_path / "params.nc"
    code = main(["fit", str(csv), "-o", str(out), "--wavelengths", "450:2300", "--init", "n=1.4",
                 "kl=0.25", "--bounds", "n=1:2", "--smooth-nm", "10", "--remove-outliers"])
    assert code == 0, capsys.readouterr().err
    (meas, kw), = fake_fit.calls
    np.testing.assert_array_equal(kw["wavelengths"], WL20[(WL20 >= 450) & (WL20 <= 2300)])
    assert kw["progress"] is True and kw["init"] == {"n": 1.4, "kL": 0.25} and kw["bounds"] == {"n": (1.0, 2.0)}
    assert kw["smooth_nm"] == 10 and kw["remove_outliers"] is True
    assert meas.attrs["quantity"] == "bctf" and meas.sizes["view"] == 8

    with xr.open_dataset(out, engine="h5netcdf") as res:
        res = res.load()
    assert res.attrs["command"].startswith(f"canopyrt fit {csv} -o {out} --wavelengths 450:2300")
    assert "--init n=1.4 kl=0.25" in res.attrs["command"]
    assert res.sizes["wavelength"] == 17 and set(BTDF) <= set(res.data_vars)
    assert res["success"].dtype == bool and not res["success"].values[0] and res["success"].values[1]

    md = tmp_path / "params.md"
    text = md.read_text(encoding="utf-8")
    assert "--wavelengths 450:2300" in text and "8 views" in text
    _check_png(tmp_path / "params_nrmse.png")
    _check_png(tmp_path / "params_parameters.png")

    stdout = capsys.readouterr().out
    want = float(np.mean(res["nrmse"].values))  # all 17 fitted wavelengths lie in 450-2300 nm
    assert f"mean NRMSE 450-2300 nm {want:.4g}" in stdout
    assert "fitted 17 wavelengths (450-2300 nm)" in stdout and "94.1 % successful" in stdout
    assert str(out) in stdout and str(md) in stdout


def test_fit_command_model_from_quantity_sample_and_quiet(tmp_path, capsys, fake_fit):
    csv = _measurement_csv(tmp_path / "r.csv", quantity="bcrf", samples=("a", "b"))
    rep = tmp_path / "rep"
    code = main(["fit", str(csv), "-o", str(tmp_path / "r.nc"), "--sample", "b", "--wavelengths",
                 "650,553", "--quiet", "--report-dir", str(rep), "--workers", "2", "--no-stability"])
    assert code == 0, capsys.readouterr().err
    (meas, kw), = fake_fit.calls
    assert set(meas["sample"].values) == {"b"}
    assert kw["progress"] is False and kw["workers"] == 2 and kw["stability"] is False
    np.testing.assert_array_equal(kw["wavelengths"], [553.0, 650.0])
    assert capsys.readouterr().out == ""
    assert (rep / "r.md").exists() and (rep / "r_parameters.png").exists()
    assert "BRDF fit report" in (rep / "r.md").read_text(encoding="utf-8")


def test_fit_command_no_report(tmp_path, capsys, fake_fit):
    csv = _measurement_csv(tmp_path / "m.csv")
    assert main(["fit", str(csv), "-o", str(tmp_path / "p.nc"), "--no-report"]) == 0
    assert (tmp_path / "p.nc").exists() and not (tmp_path / "p.md").exists()
    assert "report:" not in capsys.readouterr().out


def _one_line_error(capsys, *words):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("canopyrt fit: error:")
    for w in words:
        assert w in err, err
    return err


def test_fit_command_missing_file(tmp_path, capsys, fake_fit):
    missing = tmp_path / "nope.csv"
    assert main(["fit", str(missing), "-o", str(tmp_path / "p.nc")]) == 2
    _one_line_error(capsys, str(missing), "does not exist")
    assert not fake_fit.calls and not (tmp_path / "p.nc").exists()


@pytest.mark.parametrize("argv, words", [
    (["--init", "foo=1"], ["--init foo=1", "no parameter 'foo'", "kL, n, alpha, alpha2, beta"]),
    (["--bounds", "n=3:1"], ["--bounds n=3:1"]),
    (["--init", "n=5", "--bounds", "n=1:2"], ["--init n=5 lies outside --bounds n=1:2"]),
    (["--init", "n=3"], ["--init n=3 lies outside the default bounds 1..2.5 of n"]),
    (["--bounds", "n=2:3"], ["default initial value n = 1.5 lies outside --bounds n=2:3", "--init n="]),
    (["--model", "brdf"], ["--model btdf"]),
    (["--sample", "zzz"], ["--sample zzz", "leaf-1"]),
    (["--wavelengths", "3000:3100"], ["selects no measured wavelength"]),
    (["--wavelengths", "x"], ["not understood"]),
    (["--smooth-nm", "-1"], ["--smooth-nm"]),
    (["--workers", "0"], ["--workers"]),
    (["--stability-threshold", "0"], ["--no-stability"]),
])
def test_fit_command_user_errors(tmp_path, capsys, fake_fit, argv, words):
    csv = _measurement_csv(tmp_path / "m.csv")
    out = tmp_path / "p.nc"
    assert main(["fit", str(csv), "-o", str(out), *argv]) == 2
    _one_line_error(capsys, *words)
    assert not fake_fit.calls and not out.exists()


def test_fit_command_bad_columns(tmp_path, capsys, fake_fit):
    csv = tmp_path / "bad.csv"
    csv.write_text("sample,theta_i,theta_o,wavelength,bctf\nx,0,0,500,0.1\n")
    assert main(["fit", str(csv), "-o", str(tmp_path / "p.nc")]) == 2
    _one_line_error(capsys, "bad.csv", "phi_o")
    assert not fake_fit.calls


def test_fit_command_output_folder_missing(tmp_path, capsys, fake_fit):
    csv = _measurement_csv(tmp_path / "m.csv")
    assert main(["fit", str(csv), "-o", str(tmp_path / "no" / "p.nc")]) == 2
    _one_line_error(capsys, "does not exist")


def test_fit_help_lists_options(capsys):
    assert main(["fit", "-h"]) == 0
    text = capsys.readouterr().out
    for opt in ("--wavelengths", "--model", "--sample", "--smooth-nm", "--remove-outliers", "--no-stability",
                "--stability-threshold", "--workers", "--init", "--bounds", "--report-dir", "--no-report",
                "--quiet"):
        assert opt in text


# ---------------------------------------------------------------------------- end to end

HAVE_ENGINE = importlib.util.find_spec("canopyrt.fit.btdf") is not None


@pytest.mark.skipif(not HAVE_ENGINE, reason="the fit engine (canopyrt.fit.btdf) is not there yet")
def test_end_to_end_noise_free_synthetic(tmp_path, capsys):
    """Noise-free synthetic GRIT-T data from known parameters: the real read -> fit -> write ->
    report pipeline recovers them (issue 3: parameters to 1 %, NRMSE < 1e-3)."""
    from canopyrt.fit import synthetic_goniometer, write_measurements

    truth = {"kL": 0.25, "n": 1.45, "alpha": 0.6, "alpha2": 0.5, "beta": 0.8}
    wl = np.array([550.0, 600.0, 650.0, 700.0, 750.0])
    meas = synthetic_goniometer(truth, model="btdf", wavelengths=wl, noise=None, sample="syn")
    csv = tmp_path / "syn.csv"
    write_measurements(meas, csv)
    out = tmp_path / "syn.nc"
    assert main(["fit", str(csv), "-o", str(out), "--quiet"]) == 0, capsys.readouterr().err
    with xr.open_dataset(out, engine="h5netcdf") as res:
        res = res.load()
    np.testing.assert_array_equal(res["wavelength"].values, wl)
    for p, v in truth.items():
        np.testing.assert_allclose(res[p].values, v, rtol=0.01, err_msg=p)
    assert np.all(res["nrmse"].values < 1e-3)
    assert res.attrs["command"].startswith("canopyrt fit")
    md = (tmp_path / "syn.md").read_text(encoding="utf-8")
    _, rows = _table_after(md, "Mean NRMSE, 450-2300 nm")
    assert float(rows[0][1]) == pytest.approx(float(np.mean(res["nrmse"].values)), rel=1e-3, abs=1e-12)
    assert "5 of 5 wavelengths (100.0 %)" in md
    _check_png(tmp_path / "syn_nrmse.png")
    _check_png(tmp_path / "syn_parameters.png")


@pytest.mark.skipif(not HAVE_ENGINE, reason="the fit engine (canopyrt.fit.brdf) is not there yet")
def test_end_to_end_two_samples_brdf_netcdf(tmp_path, capsys):
    """Reflection data of two samples in one NetCDF file: the model follows the quantity (bcrf ->
    brdf), each sample is fitted (result with a 'sample' dimension), the summary and the report
    have one entry per sample, and the known parameters come back (noise-free data)."""
    from canopyrt.fit import synthetic_goniometer, write_measurements

    truths = {"a": {"kd": 0.10, "ks": 0.30, "n": 1.5, "alpha": 0.3},
              "b": {"kd": 0.20, "ks": 0.15, "n": 1.4, "alpha": 0.5}}
    wl = np.array([600.0, 700.0])
    parts = [synthetic_goniometer(t, model="brdf", wavelengths=wl, noise=None, sample=s)
             for s, t in truths.items()]
    parts = [d.drop_vars([c for c in d.coords if d[c].dims == ("wavelength",) and c != "wavelength"])
             for d in parts]  # true_<p>, snr: per-sample spectra, not needed here
    meas = xr.concat(parts, dim="view", coords="minimal", compat="override", combine_attrs="drop_conflicts")
    path = tmp_path / "refl.nc"
    write_measurements(meas, path)
    out = tmp_path / "refl_params.nc"
    assert main(["fit", str(path), "-o", str(out), "--workers", "1", "--free", "ks"]) == 0, capsys.readouterr().err
    stdout = capsys.readouterr().out
    assert "sample a: fitted 2 wavelengths" in stdout and "sample b: fitted 2 wavelengths" in stdout
    with xr.open_dataset(out, engine="h5netcdf") as res:
        res = res.load()
    assert res.attrs["model"] == "brdf" and list(res["sample"].values) == ["a", "b"]
    for s, t in truths.items():
        for p, v in t.items():
            np.testing.assert_allclose(res[p].sel(sample=s).values, v, rtol=0.01, err_msg=f"{s} {p}")
    md = (tmp_path / "refl_params.md").read_text(encoding="utf-8")
    assert "## Sample a" in md and "## Sample b" in md and "BRDF fit report" in md
    for s in truths:
        _check_png(tmp_path / f"refl_params_{s}_nrmse.png")
        _check_png(tmp_path / f"refl_params_{s}_parameters.png")


# -- data no wavelength of which can be fitted: refused with the reason, before fitting ---------

def _rows_csv(path, views, value=lambda k: 0.1 + 0.01 * k, wl=(550, 650)):
    """``views``: (theta_i, theta_o, phi_o) tuples of one sample; one row per view and wavelength."""
    lines = ["sample,theta_i,theta_o,phi_o,wavelength,bctf"]
    for k, (ti, to, po) in enumerate(views):
        for w in wl:
            lines.append(f"leaf,{ti},{to},{po},{w},{value(k)}")
    path.write_text("\n".join(lines) + "\n")
    return path


EIGHT = [(ti, to, po) for ti in (0, 30) for to, po in ((0, 0), (30, 0), (30, 180), (60, 90))]


@pytest.mark.parametrize("views, value, words", [
    ([(0, 0, 0)], lambda k: 0.2, "at most 1 view(s) per wavelength"),                    # one row
    ([(0, 0, 0), (0, 30, 0), (0, 30, 180), (0, 60, 90), (0, 45, 45)], lambda k: 0.2,
     "at most 5 view(s)"),                                                                 # 5 views
    ([(0, 0, 0), (15, 0, 0), (30, 0, 0), (45, 0, 0)], lambda k: 0.2, "at most 4 view(s)"),  # 1 per source
    (EIGHT, lambda k: 0.0, "no bctf value is above 0"),                                   # all zero
    (EIGHT, lambda k: 1e5 * (1 + k), "not a reflectance factor"),                          # scaled x1e6
])
def test_fit_refuses_data_that_cannot_be_fitted(tmp_path, capsys, fake_fit, views, value, words):
    """Reference: a fit needs more views than parameters (5 for the BTDF); reflectance factors
    of leaves are mostly 0.01-1. Nothing is fitted, nothing written, exit code 2."""
    csv = _rows_csv(tmp_path / "m.csv", views, value)
    out = tmp_path / "p.nc"
    assert main(["fit", str(csv), "-o", str(out), "--no-report", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1
    assert not fake_fit.calls and not out.exists()


def test_fit_exits_non_zero_when_no_wavelength_was_fitted(tmp_path, capsys, monkeypatch):
    """A fit that returns no finite parameters at any wavelength is an error, not a result."""
    def all_failed(measurements, **kw):
        wl = kw.get("wavelengths")
        ds = fake_result(wl=measurements["wavelength"].values if wl is None else wl, fail=range(2))
        for p in BTDF:
            ds[p][:] = np.nan
        return ds
    monkeypatch.setattr(fitcmd, "_fit_function", lambda model: all_failed)
    csv = _rows_csv(tmp_path / "m.csv", EIGHT)
    out = tmp_path / "p.nc"
    assert main(["fit", str(csv), "-o", str(out), "--no-report", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no wavelength could be fitted" in err and not out.exists()


def test_fix_holds_a_parameter_from_the_command_line(tmp_path, capsys):
    # reference: the library's fit with the same fixed value (fit_brdf(fixed=...)) on the same data
    from canopyrt.cli import main
    from canopyrt.fit import fit_brdf
    from canopyrt.fit.measurements import write_measurements
    from test_fit_btdf import goniometer, stack

    true = dict(kd=0.05, ks=0.30, n=1.50, alpha=0.30)
    meas = goniometer(stack([true, true]), np.array([500.0, 501.0]), snr=300, seed=3, model="brdf")
    src = tmp_path / "m.nc"
    write_measurements(meas, str(src))
    out = tmp_path / "p.nc"
    assert main(["fit", str(src), "-o", str(out), "--fix", "n=1.5", "--workers", "1", "--no-report"]) == 0
    printed = capsys.readouterr().out
    assert "% successful (converged 100.0 %, a parameter at a bound 0.0 %)" in printed
    lib = fit_brdf(meas, fixed={"n": 1.5}, workers=1, progress=False)
    with xr.open_dataset(out, engine="h5netcdf") as got:
        np.testing.assert_allclose(got["ks"].values, lib["ks"].values, rtol=1e-12)
        assert got.attrs["fixed_n"] == 1.5 and "--fix n=1.5" in got.attrs["command"]
    for bad, said in ((["--fix", "n=11"], "--fix n=11 lies outside the default bounds 1..10 of n"),
                      (["--fix", "kd=0.1", "ks=0.2", "n=1.5", "alpha=0.3"], "leave at least one to fit"),
                      (["--fix", "q=1"], "no parameter 'q'")):
        assert main(["fit", str(src), "-o", str(tmp_path / "x.nc"), *bad]) == 2
        assert said in capsys.readouterr().err


def test_a_failed_fit_does_not_blow_up_the_parameter_axes():
    # reference: the fit bounds (0..3 in fake_result); a failed fit's standard error of 4e15 (as
    # met on real leaves) and a pinned one's must not set the axis limits
    from canopyrt.fit.report import parameters_figure

    ds = fake_result(fail=(3,))
    ds["n_stderr"].values[3] = 4e15
    ds["at_bound"] = ("wavelength", np.zeros(ds.sizes["wavelength"], dtype=bool))
    ds["at_bound"].values[5] = True
    ds["kL_stderr"].values[5] = 1e12
    fig = parameters_figure(ds)
    for ax in fig.axes:
        if ax.get_visible() and ax.get_title():
            lo, hi = ax.get_ylim()
            assert -1.0 < lo and hi < 4.0, (ax.get_title(), lo, hi)


def test_many_samples_get_one_summary_figure(tmp_path):
    # reference: the report's own rule (more than MAX_SAMPLE_FIGURES samples: one summary figure,
    # no per-sample figures) and the per-sample numbers of the table, recomputed here
    from canopyrt.fit.report import MAX_SAMPLE_FIGURES, mean_nrmse, per_sample

    n = MAX_SAMPLE_FIGURES + 1
    parts = [fake_result(seed=k, sample=f"leaf-{k:02d}", fail=(k % 5,)) for k in range(n)]
    res = xr.concat(parts, dim=xr.DataArray([f"leaf-{k:02d}" for k in range(n)], dims="sample", name="sample"))
    paths = fit_report(res, out_dir=str(tmp_path), stem="many")
    assert set(paths) == {"markdown", "summary"}
    _check_png(paths["summary"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["many.md", "many_summary.png"]
    text = (tmp_path / "many.md").read_text(encoding="utf-8")
    for name, r in per_sample(res):
        assert f"| {name} | {mean_nrmse(r):.4g} |" in text or f"| {name} | {mean_nrmse(r):.4f} |" in text
    two = xr.concat(parts[:2], dim=xr.DataArray(["leaf-00", "leaf-01"], dims="sample", name="sample"))
    assert "summary" not in fit_report(two, out_dir=str(tmp_path / "two"), stem="two")
    assert set(fit_report(two, out_dir=str(tmp_path / "s"), stem="s", figures="summary")) == {"markdown", "summary"}


def test_a_sample_legend_holds_its_own_source_zeniths():
    # reference: the sample's own source zeniths (a two-sample result shares one theta_i axis)
    from canopyrt.fit.report import nrmse_figure

    a = fake_result(thetas=(20.0,), sample="a")
    b = fake_result(thetas=(50.0,), sample="b", seed=1)
    both = xr.concat([a, b], dim=xr.DataArray(["a", "b"], dims="sample", name="sample"), join="outer")
    fig = nrmse_figure(both.sel(sample="a"), sample="a")
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "θi = 20°" in labels and "θi = 50°" not in labels


def test_tie_by_species_from_a_csv_species_column(tmp_path, capsys):
    # reference: the library's tied fit of the same table (fit_brdf(tie="n", tie_by="species"))
    import pandas as pd

    from canopyrt.cli import main
    from canopyrt.fit import fit_brdf, read_measurements
    from test_fit_btdf import goniometer, stack

    frames = []
    for j, sp in enumerate(("oak", "oak")):
        d = goniometer(stack([dict(kd=0.1, ks=0.3, n=1.45, alpha=0.3)] * 3), np.array([500.0, 501.0, 502.0]),
                       snr=200, seed=20 + j, model="brdf")
        f = d["bcrf"].to_dataframe().reset_index()
        f["sample"], f["species"] = f"leaf{j}", sp
        frames.append(f[["sample", "species", "theta_i", "theta_o", "phi_o", "wavelength", "bcrf"]])
    csv = tmp_path / "m.csv"
    pd.concat(frames).to_csv(csv, index=False)
    out = tmp_path / "p.nc"
    assert main(["fit", str(csv), "-o", str(out), "--tie", "N", "--tie-by", "species", "--workers", "1",
                 "--no-report", "--quiet"]) == 0
    lib = fit_brdf(read_measurements(str(csv)), tie="n", tie_by="species", workers=1, progress=False)
    with xr.open_dataset(out, engine="h5netcdf") as got:
        np.testing.assert_allclose(got["n"].values, lib["n"].values, rtol=1e-12)
        assert "--tie n --tie-by species" in got.attrs["command"] and got.attrs["tie_group"] == "oak"
    assert main(["fit", str(csv), "-o", str(tmp_path / "x.nc"), "--tie", "n", "--fix", "n=1.5"]) == 2
    assert "tied or fixed, not both" in capsys.readouterr().err


def test_tie_smooth_from_the_command_line(tmp_path, capsys):
    # reference: the library's smooth tie of the same data
    from canopyrt.cli import main
    from canopyrt.fit import fit_brdf
    from canopyrt.fit.measurements import write_measurements
    from test_fit_btdf import goniometer, stack

    meas = goniometer(stack([dict(kd=0.1, ks=0.3, n=1.5, alpha=0.3)] * 6), np.arange(500.0, 506.0), snr=300, seed=4,
                      model="brdf")
    src = tmp_path / "m.nc"
    write_measurements(meas, str(src))
    out = tmp_path / "p.nc"
    assert main(["fit", str(src), "-o", str(out), "--tie", "n", "--tie-smooth-nm", "4", "--workers", "1",
                 "--no-report", "--quiet"]) == 0
    lib = fit_brdf(meas, tie="n", tie_smooth_nm=4.0, workers=1, progress=False)
    with xr.open_dataset(out, engine="h5netcdf") as got:
        np.testing.assert_allclose(got["n"].values, lib["n"].values, rtol=1e-12)
        assert "--tie n --tie-smooth-nm 4" in got.attrs["command"]
    assert main(["fit", str(src), "-o", str(tmp_path / "x.nc"), "--tie-smooth-nm", "4"]) == 2
    assert "needs --tie NAME" in capsys.readouterr().err


def test_tilt_from_the_command_line(tmp_path):
    # reference: the library's tilted fit of the same data (fit_brdf(tilt=True)), and the tilt the
    # measurements were made with (test_fit_tilt's generator)
    from canopyrt.cli import main
    from canopyrt.fit import fit_brdf
    from canopyrt.fit.measurements import write_measurements
    from test_fit_tilt import tilted_measurements

    meas = tilted_measurements(4.0, 70.0).isel(wavelength=slice(0, 3))
    src = tmp_path / "m.nc"
    write_measurements(meas, str(src))
    out = tmp_path / "p.nc"
    assert main(["fit", str(src), "-o", str(out), "--tilt", "--workers", "1", "--quiet"]) == 0
    lib = fit_brdf(meas, tilt=True, workers=1, progress=False)
    with xr.open_dataset(out, engine="h5netcdf") as got:
        assert float(got["tilt"]) == pytest.approx(float(lib["tilt"]), abs=1e-9)
        assert float(got["tilt"]) == pytest.approx(4.0, abs=0.05)
        assert "--tilt" in got.attrs["command"]
    text = (tmp_path / "p.md").read_text()
    assert "Sample tilt (fitted" in text and "Held by the model (not fitted): ks = 1" in text


def test_free_from_the_command_line(tmp_path, capsys):
    # reference: the library's four-parameter fit of the same data (fit_brdf(free=("ks",)))
    from canopyrt.fit import fit_brdf
    from canopyrt.fit.measurements import write_measurements
    from test_fit_btdf import goniometer, stack

    meas = goniometer(stack([dict(kd=0.1, ks=0.3, n=1.5, alpha=0.3)] * 2), np.array([500.0, 501.0]), model="brdf")
    src = tmp_path / "m.nc"
    write_measurements(meas, str(src))
    out = tmp_path / "p.nc"
    assert main(["fit", str(src), "-o", str(out), "--free", "KS", "--workers", "1", "--no-report", "--quiet"]) == 0
    lib = fit_brdf(meas, free=("ks",), workers=1, progress=False)
    with xr.open_dataset(out, engine="h5netcdf") as got:
        np.testing.assert_allclose(got["ks"].values, lib["ks"].values, rtol=1e-12)
        assert "--free ks" in got.attrs["command"] and "fixed_ks" not in got.attrs and "held" not in got.attrs
    assert main(["fit", str(src), "-o", str(tmp_path / "x.nc"), "--free", "ks", "--fix", "ks=0.3"]) == 2
    assert "freed or fixed, not both" in capsys.readouterr().err
