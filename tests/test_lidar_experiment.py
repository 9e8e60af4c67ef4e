"""The airborne lidar experiment, reduced (the oak stand only, few photons per pulse): it runs
through its own script and writes its report (conclusions, backscatter table, results table,
figure), and its numbers obey what holds whatever the leaf model: where the ground is does not
depend on how leaves scatter (the ground return peaks at the two-way travel time to z = 0), and
the parts of the received energy add up to the whole."""

import glob

import numpy as np
import pytest
import xarray as xr

from canopyrt.constants import LIGHT_SPEED
from experiment_scripts import load_run_script   # tests/ (see conftest.py)


@pytest.mark.slow
def test_reduced_lidar_experiment(tmp_path):
    mod = load_run_script("lidar_waveforms")
    assert mod.main(["--photons", "400", "--out", str(tmp_path), "--stands", "oak"]) == 0
    report = (tmp_path / "report.md").read_text()
    assert report.startswith("# Airborne lidar waveforms") and "## What the numbers say" in report
    assert "Roth et al. 2020" in report and "this simulation **" in report
    for foot in ("0.3 m", "20 m"):
        for lam in ("550", "1064", "1550"):
            assert f"| oak | {foot} | {lam} |" in report
    assert (tmp_path / "waveforms.png").stat().st_size > 5000
    cases = sorted(glob.glob(str(tmp_path / "results" / "oak" / ".canopyrt-cache" / "*.nc")))
    assert len(cases) == 4
    for f in cases:
        with xr.open_dataset(f, engine="h5netcdf") as ds:
            e = ds["als_energy_by_hit"].sum("hit")
            np.testing.assert_allclose((e + ds["als_outside_window"]).values, ds["als_energy"].values, rtol=1e-10)
            share = ds["als_multiple_share"].sel(laser_wavelength=1064.0).values
            assert np.all((share >= 0) & (share <= 1))
            # the ground return peaks at 2 z / c (the laser is 500 m up, nadir), within a bin and
            # a half (the pulse is sampled in 0.5 ns bins)
            ground = ds["als_waveform_by_hit"].sel(hit="ground", laser_wavelength=1064.0).mean("pulse")
            t_peak = float(ds["time"][int(ground.argmax("time"))])
            assert abs(t_peak - 2 * 500.0 / LIGHT_SPEED) <= 0.75
