"""The day experiment of per-leaf light (``experiments/leaf_light_day``), reduced (few photons,
hours of 6): it runs through its own script and writes its report, figure and per-leaf table.

References:
- conservation across two code paths: the leaves' daily PAR summed over their areas, per unit of
  plot area, equals the hours' PAR-weighted absorption of the leaf group from the dense group
  tally (``absorption_by_group``), times the hours' length, to rounding; this checks the PPFD
  per leaf area, the flat-spectrum band weights and the daily sum in mol m-2 d-1;
- the incident PAR per hour: pvlib's Ineichen clear sky at the hour (recomputed here from
  pvlib at 10-minute steps, an independent sampling) times the PAR photons per joule of the
  ASTM G173 global spectrum (about 2.1 umol J-1 for 400-700 nm over 280-4000 nm in the
  literature, e.g. the 4.57 umol J-1 of PAR times a PAR share near 0.46);
- the committed ``experiment.toml`` is what the script writes for its default arguments.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import xarray as xr
from experiment_scripts import ROOT, load_run_script   # tests/ (see conftest.py)


def test_reduced_day(tmp_path):
    mod = load_run_script("leaf_light_day")
    assert mod.main(["--photons", "4000", "--every", "6", "--out", str(tmp_path)]) == 0
    report = (tmp_path / "report.md").read_text()
    assert report.startswith("# Light per leaf over a clear summer day") and "**Conclusions**" in report
    assert (tmp_path / "leaf_par_by_height.png").stat().st_size > 5000
    hours, _ = mod.clear_sky_hours(6)
    ds = xr.open_dataset(tmp_path / "day_results" / "experiment.nc", engine="h5netcdf")
    table = pd.read_csv(tmp_path / "day_results" / "leaf_daily_par.csv")
    assert len(table) == ds.sizes["element"]
    widths = np.full(15, 20.0)                       # the maple stand: 15 bands of 20 nm over PAR
    for v in ("fitted", "lambertian"):
        leaves = float(np.sum(table[f"daily_par_{v}_mol_m2_d"] * table["area_m2"])) / 100.0    # plot 10 x 10 m
        group = ds.absorption_by_group.sel(variant=v, group="maples")           # (hour, wavelength)
        want = sum(round(h["ppfd"], 4) * float(group.isel(hour=k).values @ (widths / widths.sum())) * 3600.0 * h["hours"]
                   for k, h in enumerate(hours)) * 1e-6
        # to rounding: the table has 9 significant digits, experiment.toml the PPFD to 4 decimals
        np.testing.assert_allclose(leaves, want, rtol=1e-8)


def test_hours_follow_the_clear_sky_model():
    import pvlib

    mod = load_run_script("leaf_light_day")
    hours, left_out = mod.clear_sky_hours(1)
    k = mod.par_photons_per_joule()
    assert 1.9 < k < 2.3
    assert 0.0 <= left_out < 0.01 and 14 <= len(hours) <= 16
    loc = pvlib.location.Location(46.5, 6.6, tz="Etc/GMT-2", altitude=400.0)
    for h in hours[2:-2]:                           # away from sunrise and sunset
        start = pd.Timestamp(h["time"]) - pd.Timedelta(minutes=30)
        t = pd.date_range(start + pd.Timedelta(minutes=5), periods=6, freq="10min")
        cs = loc.get_clearsky(t)
        assert abs(h["ghi"] / float(cs["ghi"].mean()) - 1.0) < 0.01
        assert abs(h["diffuse_fraction"] - float(cs["dhi"].mean() / cs["ghi"].mean())) < 0.01
        np.testing.assert_allclose(h["ppfd"], h["ghi"] * k, rtol=1e-12)


def test_the_committed_experiment_file_is_the_scripts():
    mod = load_run_script("leaf_light_day")
    with open(os.path.join(ROOT, "experiments", "leaf_light_day", "experiment.toml")) as f:
        assert f.read() == mod.experiment_toml(mod.clear_sky_hours(1)[0], mod.PHOTONS)
