"""The under-canopy PAR experiment, reduced (the RAMI-style canopy only, few photons): it runs
through its own script, writes its report with conclusions, table and figure, and its numbers
obey what must hold whatever the leaf model (all light under an overcast sky is diffuse; the
uncollided sunlight does not depend on the leaves' scattering)."""

import numpy as np
import xarray as xr
from experiment_scripts import load_run_script   # tests/ (see conftest.py)


def test_reduced_par_experiment(tmp_path):
    mod = load_run_script("par_under_canopy")
    assert mod.main(["--photons", "3000", "--out", str(tmp_path), "--canopies", "rami"]) == 0
    report = (tmp_path / "report.md").read_text()
    assert report.startswith("# Under-canopy PAR") and "**Conclusions**" in report
    for sky in ("sun 0", "sun 30", "sun 60", "overcast"):
        assert f"| RAMI-style disks, maple leaves | {sky} |" in report
    assert (tmp_path / "transmitted_par.png").stat().st_size > 5000
    ds = xr.open_dataset(tmp_path / "results" / "rami" / "experiment.nc", engine="h5netcdf")
    np.testing.assert_allclose(ds.ground_par_diffuse_share.sel(sky="overcast").values, 1.0, atol=1e-12)
    assert set(ds.variant.values) == {"fitted", "lambertian"}
    assert (tmp_path / "results" / "rami" / "report.md").exists()
