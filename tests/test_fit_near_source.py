"""Tests of ``exclude_near_source``: views near the source left out of a reflectance fit.

Independent reference: measurements of a level leaf made here through the public
``MicrofacetBRDF.eval`` (test_fit_tilt's generator), with the views near the source darkened by a
known factor, as a goniometer's shadow on the spot it measures darkens them. Which views lie near
the source is decided here by the spherical law of cosines on the instrument's angles,
``cos g = cos ti cos to + sin ti sin to cos phi_o`` (not the module's direction vectors). Noise
free, the fit that leaves them out recovers the generator's parameters to 1 % and fits to rounding;
the fit that keeps them is biased (its NRMSE is the shadow's, well above 1 %).
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from canopyrt.fit.brdf import fit_brdf
from test_fit_tilt import SETS, tilted_measurements

SHADE = 0.8
"""The simulated shadow: views near the source read 80 % of the leaf's value."""


def angle_to_source(ds):
    ti, to, po = (np.radians(ds[k].values) for k in ("theta_i", "theta_o", "phi_o"))
    c = np.cos(ti) * np.cos(to) + np.sin(ti) * np.sin(to) * np.cos(po)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def shaded(deg=15.0):
    ds = tilted_measurements(0.0, 0.0)
    ds = ds.isel(view=angle_to_source(ds) > 1e-6)        # the source itself sits in the backscatter view
    near = angle_to_source(ds) <= deg
    ds["bcrf"].values[near] *= SHADE
    return ds, int(near.sum())


def test_the_shaded_views_are_left_out_and_the_leaf_recovered():
    ds, count = shaded()
    # around the 30-deg source: (20, 0) and (40, 0) at 10 deg, (30, 30) at 14.9 deg
    # (cos g = cos^2 30 + sin^2 30 cos 30)
    assert count == 3
    kept = fit_brdf(ds, workers=1, progress=False)
    left = fit_brdf(ds, exclude_near_source=15.0, workers=1, progress=False)
    assert int(left["views_excluded"]) == count and left.attrs["exclude_near_source_deg"] == 15.0
    for k, v in SETS.items():
        assert left[k].values == pytest.approx(v, rel=0.01), k
    assert np.all(left["nrmse"].values < 1e-6)
    assert np.all(kept["nrmse"].values > 0.01)         # the shadow biases the fit that keeps them


def test_a_cone_narrower_than_the_nearest_view_leaves_every_view_in():
    ds, _ = shaded()
    nearest = float(np.min(angle_to_source(ds)))
    res = fit_brdf(ds.isel(wavelength=[0]), exclude_near_source=nearest - 0.5, workers=1, progress=False)
    assert int(res["views_excluded"]) == 0
    res = fit_brdf(ds.isel(wavelength=[0]), exclude_near_source=nearest + 0.5, workers=1, progress=False)
    assert int(res["views_excluded"]) == int(np.sum(angle_to_source(ds) <= nearest + 0.5))


def test_each_sample_counts_its_own_excluded_views():
    a, n = shaded()
    b = a.copy(deep=True)
    b = b.isel(view=angle_to_source(b) > 15.0)           # this sample was never measured there
    b = b.assign_coords(sample=("view", np.full(b.sizes["view"], "other")))
    both = xr.concat([a, b], dim="view")
    res = fit_brdf(both.isel(wavelength=[0]), exclude_near_source=15.0, workers=1, progress=False)
    assert res["views_excluded"].sel(sample="leaf") == n and res["views_excluded"].sel(sample="other") == 0


@pytest.mark.parametrize("bad", [-1.0, 90.0, "wide"])
def test_a_bad_angle_says_what_to_give(bad):
    ds, _ = shaded()
    with pytest.raises(ValueError, match="exclude_near_source"):
        fit_brdf(ds.isel(wavelength=[0]), exclude_near_source=bad, workers=1, progress=False)


def test_transmittance_has_no_view_near_the_source():
    from canopyrt.fit.engine import BTDF, fit_spectra

    ds, _ = shaded()
    with pytest.raises(ValueError, match="applies to reflectance"):
        fit_spectra(BTDF, ds.rename(bcrf="bctf"), exclude_near_source=15.0, workers=1, progress=False)


def test_the_command_line_refuses_it_for_transmittance(tmp_path, capsys):
    from canopyrt.cli import main
    from canopyrt.fit.measurements import write_measurements

    ds, _ = shaded()
    src = tmp_path / "t.nc"
    write_measurements(ds.rename(bcrf="bctf").assign_attrs(quantity="bctf").isel(wavelength=[0]), str(src))
    assert main(["fit", str(src), "-o", str(tmp_path / "p.nc"), "--exclude-near-source", "15", "--quiet"]) == 2
    assert "applies to reflectance" in capsys.readouterr().err


def test_from_the_command_line(tmp_path):
    # reference: the library's fit of the same data with the same cone
    from canopyrt.cli import main
    from canopyrt.fit.measurements import write_measurements

    ds, count = shaded()
    src = tmp_path / "m.nc"
    write_measurements(ds.isel(wavelength=slice(0, 2)), str(src))
    out = tmp_path / "p.nc"
    assert main(["fit", str(src), "-o", str(out), "--exclude-near-source", "15", "--workers", "1", "--quiet"]) == 0
    with xr.open_dataset(out, engine="h5netcdf") as got:
        assert int(got["views_excluded"]) == count
        assert got["kd"].values == pytest.approx(SETS["kd"][:2], rel=0.01)
        assert "--exclude-near-source 15" in got.attrs["command"]
    text = (tmp_path / "p.md").read_text()
    assert "Views left out near the source (within 15° of its direction" in text and f": {count}." in text


def test_a_summary_report_lists_each_samples_excluded_views(tmp_path):
    # reference: the count made here by the law of cosines, per sample
    from canopyrt.cli import main
    from canopyrt.fit.measurements import write_measurements

    a, n = shaded()
    b = a.copy(deep=True).isel(view=angle_to_source(a) > 15.0)
    b = b.assign_coords(sample=("view", np.full(b.sizes["view"], "other")))
    write_measurements(xr.concat([a, b], dim="view").isel(wavelength=[0]), str(tmp_path / "m.nc"))
    assert main(["fit", str(tmp_path / "m.nc"), "-o", str(tmp_path / "p.nc"), "--exclude-near-source", "15",
                 "--workers", "1", "--quiet", "--report-figures", "summary"]) == 0
    rows = [r for r in (tmp_path / "p.md").read_text().splitlines() if r.startswith("| leaf") or r.startswith("| other")]
    assert rows[0].rstrip(" |").endswith(str(n)) and rows[1].rstrip(" |").endswith("0")
