"""The accuracy-versus-cost study, reduced (the quick-start canopy, few photons), and what its
numbers must obey:

* the photon sweep's error against the reference is Monte Carlo noise, so it falls as 1/sqrt(N):
  slope -0.5 +/- 0.1 on log-log axes (the reference has 10 times the largest sweep's photons);
* truncating the scattering order at k removes the light scattered more than k times, which is a
  larger share in the near infrared than in the red: with RAMI's RED and NIR leaf and soil optics
  (leaf albedo 0.07 and 0.94) the ground irradiance is underestimated more in the NIR band, by
  more than the noise;
* threads change the wall time only: the same seed gives the same numbers at 1 and 2 threads.
"""

import math

import numpy as np
import pytest
from experiment_scripts import load_run_script   # tests/ (see conftest.py)


def _module():
    return load_run_script("accuracy_cost")


@pytest.mark.slow
def test_reduced_study_runs_and_its_photon_error_falls_as_one_over_sqrt_n(tmp_path):
    mod = _module()
    assert mod.main(["--reduced", "--out", str(tmp_path)]) == 0
    report = (tmp_path / "report.md").read_text()
    assert report.startswith("# What accuracy costs") and "## quickstart" in report
    for sweep in ("photons", "order limit", "disk sides"):
        assert f"| {sweep} |" in report
    assert (tmp_path / "error_vs_time_quickstart.png").stat().st_size > 10_000
    slope = float(report.split("error slope ")[1].split(" ")[0])
    assert -0.6 <= slope <= -0.4, slope


def _rami(cfg):
    """RAMI's RED (650 nm) and NIR (865 nm) leaf and soil optics in the quick-start canopy."""
    cfg["spectral"] = {"bands": [650.0, 865.0]}
    cfg["materials"]["leaf"] = {"kind": "lambertian", "reflectance": [0.0546, 0.4957],
                                "transmittance": [0.0149, 0.4409]}
    cfg["materials"]["soil"] = {"kind": "lambertian", "reflectance": [0.127, 0.159]}


def test_order_truncation_biases_nir_more_than_red():
    mod = _module()
    spec = mod.scenes(reduced=True)["quickstart"]
    _, ref = mod.measure(spec, 200_000, seed=11, change=_rami)

    def limit(k):
        def f(cfg):
            _rami(cfg)
            cfg["simulation"]["max_order"] = k
        return f

    for k in (1, 2):
        _, q = mod.measure(spec, 100_000, seed=20 + k, change=limit(k))
        g, gs = q["ground"]
        r, rs = ref["ground"]
        under = 1.0 - g / r                                   # relative underestimation per band
        se = np.sqrt((gs / r) ** 2 + (g * rs / r ** 2) ** 2)
        assert under[1] - under[0] > 4 * math.hypot(se[0], se[1]), (k, under, se)
        assert under[0] > -3 * se[0]                          # never an overestimate beyond noise


def test_threads_change_time_not_numbers():
    mod = _module()
    spec = mod.scenes(reduced=True)["quickstart"]
    _, a = mod.measure(spec, 20_000, seed=5, threads=1)
    _, b = mod.measure(spec, 20_000, seed=5, threads=2)
    for key in mod.QUANTITIES:
        np.testing.assert_array_equal(a[key][0], b[key][0])
