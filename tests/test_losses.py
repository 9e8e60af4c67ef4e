"""Light stopped by a limit is reported, never hidden (canopyrt.trace.losses, canopyrt run).

References: energy conservation (what no tally took is in ``truncated``: with ``max_order = 1``
the absorbed, reflected and truncated shares add up to 1 exactly), and the counts themselves
(a result whose counters say photons got stuck must produce a sentence naming that cause).
"""

import os
import warnings

import numpy as np
import pytest
import xarray as xr

import canopyrt
from canopyrt.cli import main
from canopyrt.config import load_scene
from canopyrt.trace.losses import LOSS_LIMIT, LostLightWarning, losses

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")


def result(truncated, stuck=0, orders=0, photons=10_000):
    return xr.Dataset({"truncated": ("wavelength", np.asarray(truncated, float))},
                      attrs={"photons": photons, "rays_stuck_photons": stuck, "rays_order_truncations": orders})


def test_each_cause_is_named_only_above_the_limit():
    assert losses(result([0.0, 0.0])) == []
    assert losses(result([LOSS_LIMIT / 2], orders=3)) == []                  # below the limit: silent
    (msg,) = losses(result([0.02, 0.05], orders=900))
    assert "5 % of the incident light" in msg and "max_order" in msg
    (msg,) = losses(result([0.3], stuck=3000))
    assert "3,000 of 10,000 photons (30 %) could not finish" in msg and "height range" in msg
    stuck_msg, order_msg = losses(result([0.3], stuck=3000, orders=10))
    assert "could not finish" in stuck_msg and "with the stuck photons" in order_msg
    assert losses(result([0.3], stuck=0, orders=0, photons=0)) == []          # lidar-only runs


@pytest.fixture(scope="module")
def single_scattering_scene():
    d = load_scene(QUICK).config
    d["simulation"]["max_order"] = 1
    return load_scene(d, base_dir=os.path.join(ROOT, "scenes"))


def test_a_run_with_max_order_warns_and_conserves_energy(single_scattering_scene):
    with pytest.warns(LostLightWarning, match="max_order"):
        ds = canopyrt.run(single_scattering_scene, photons=3000, seed=2, progress=False)
    total = ds.canopy_absorption + ds.ground_absorption + ds.canopy_reflectance + ds.truncated
    np.testing.assert_allclose(total.values, 1.0, atol=1e-12)
    assert float(ds.truncated.max()) > LOSS_LIMIT


def test_the_full_run_warns_about_nothing():
    with warnings.catch_warnings():
        warnings.simplefilter("error", LostLightWarning)
        ds = canopyrt.run(QUICK, photons=3000, seed=2, progress=False)
    assert float(ds.truncated.max()) == 0.0 and ds.attrs["rays_stuck_photons"] == 0


def test_cli_prints_the_loss_and_strict_fails(tmp_path, capsys):
    scene = tmp_path / "single.toml"
    scene.write_text(open(QUICK).read().replace("[simulation]", "[simulation]\nmax_order = 1"))
    out = tmp_path / "s.nc"
    assert main(["run", str(scene), "-o", str(out), "--photons", "3000", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "truncated" in captured.out                          # shown in the summary
    assert captured.err.count("warning:") == 1 and "max_order" in captured.err
    assert main(["run", str(scene), "-o", str(out), "--photons", "3000", "--quiet", "--strict"]) == 3
    assert out.exists()                                          # the result is still written


def test_too_few_photons_for_a_standard_error_says_so(capsys):
    """Standard errors come from independent blocks of 256 photons (at least two): fewer
    photons give NaN errors, and the run says why instead of printing NaN in silence."""
    with pytest.warns(UserWarning, match="fewer than two blocks of 256"):
        ds = canopyrt.run(QUICK, photons=256, seed=2, progress=False)
    assert np.isnan(ds.canopy_absorption_stderr.values).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = canopyrt.run(QUICK, photons=257, seed=2, progress=False)
    assert np.isfinite(ds.canopy_absorption_stderr.values).all()
