"""An output's relative standard error, and the photons a pilot predicts for a target.

References: the definition (RMS over the cells with signal, worst band) worked by hand on a
small dataset; and the Monte Carlo law that standard errors fall as 1 / sqrt(photons), checked
against an independent long run: the photons a pilot predicts for a 2 % ground map give an
achieved RMS error (against a run of 2,000,000 photons with its own seed, its own noise taken out
in quadrature) within a factor 1.5 of 2 %; over the 25 cells the achieved RMS itself scatters by
about 1 / sqrt(2 x 25) = 14 %, so 1.5 is three of those.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import xarray as xr

import canopyrt
from canopyrt.config import load_scene
from canopyrt.tally.accuracy import SIGNAL_FLOOR, outputs, photons_for, relative_error
from canopyrt.trace.pilot import output_costs, pilot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")


def test_relative_error_by_hand():
    ds = xr.Dataset({
        "a": (("wavelength",), [0.5, 0.2]), "a_stderr": (("wavelength",), [0.005, 0.004]),
        # band 0: cells 1.0, 0.5 and one below the floor (ignored); band 1: all zero (no signal)
        "m": (("wavelength", "y"), [[1.0, 0.5, 0.001], [0.0, 0.0, 0.0]]),
        "m_stderr": (("wavelength", "y"), [[0.03, 0.02, 0.5], [0.1, 0.1, 0.1]]),
        "truncated": ((), 0.0), "truncated_stderr": ((), 0.0)})
    assert outputs(ds) == ["a", "m"]
    assert relative_error(ds, "a") == pytest.approx(max(0.005 / 0.5, 0.004 / 0.2), rel=1e-12)
    assert relative_error(ds, "m") == pytest.approx(math.sqrt((0.03 ** 2 + 0.04 ** 2) / 2), rel=1e-12)
    assert 0.001 < SIGNAL_FLOOR * 1.0
    assert photons_for(0.04, 1000, 0.01) == pytest.approx(16_000, rel=1e-12)
    assert photons_for(math.nan, 1000, 0.01) == math.inf
    with pytest.raises(ValueError, match="> 0"):
        photons_for(0.04, 1000, 0.0)


def _achieved(run, ref, name):
    """RMS relative error of ``run`` against ``ref`` over the cells above the floor, worst band,
    with the reference's own noise removed in quadrature."""
    worst = 0.0
    for b in range(run.sizes["wavelength"]):
        r = ref[name].isel(wavelength=b).values.ravel()
        x = run[name].isel(wavelength=b).values.ravel()
        se = ref[f"{name}_stderr"].isel(wavelength=b).values.ravel()
        keep = np.abs(r) > SIGNAL_FLOOR * np.abs(r).max()
        total = np.mean(((x - r) / r)[keep] ** 2)
        noise = np.mean((se / r)[keep] ** 2)
        worst = max(worst, math.sqrt(max(total - noise, 0.0)))
    return worst


@pytest.mark.slow
def test_predicted_photons_reach_the_target():
    scene = load_scene(QUICK)
    ds, est = pilot(scene, 200_000, seed=5)
    target = 0.02
    (cost,) = [c for c in output_costs(scene, ds, est, (target,)) if c.name == "ground_irradiance_map"]
    n = int(math.ceil(cost.photons[target] / 32_768)) * 32_768     # whole units, as a run traces
    assert 65_536 < n < 2_000_000
    run = canopyrt.run(scene, photons=n, seed=11, progress=False)
    ref = canopyrt.run(scene, photons=2_000_000, seed=12, progress=False)
    achieved = _achieved(run, ref, "ground_irradiance_map")
    assert target / 1.5 < achieved < target * 1.5, (n, achieved)


def test_plan_estimate_lists_every_output(capsys):
    # every output of the run (the variables with a standard error) has its row, the most
    # expensive first; the pilot is the documented one
    from canopyrt.cli import main

    assert main(["plan", QUICK, "--estimate"]) == 0
    out = capsys.readouterr().out
    table = out.split("estimate, from a pilot of 65,536 sun and sky photons", 1)[1].splitlines()[2:]
    rows = [line.split()[0] for line in table if line.startswith("  ") and "%" in line and not
            line.startswith("  most expensive")]
    full = canopyrt.run(QUICK, photons=2_000, progress=False)
    assert sorted(rows) == sorted(outputs(full))
    assert f"most expensive: {rows[0]} (" in out


def test_estimates_for_a_scene_with_targets(tmp_path, capsys):
    # the scene's own targets are priced by plan --estimate and by experiment --check; the
    # prediction is the pilot's 1/sqrt(N) law in whole units (reference: photons_for by hand)
    import tomllib

    from canopyrt.cli import main
    from canopyrt.trace.pilot import photons_to_targets
    from canopyrt.config.targets import Targets

    with open(QUICK, "rb") as f:
        d = tomllib.load(f)
    d["simulation"]["target"] = {"ground_irradiance": 0.004}
    scene = load_scene(d, base_dir=os.path.dirname(QUICK))
    ds, est = pilot(scene, scene.simulation.photons, seed=1)
    want = photons_for(relative_error(ds, "ground_irradiance"), est.pilot_photons, 0.004)
    need = photons_to_targets(scene.simulation.target, ds, est.pilot_photons)
    assert need == max(1, math.ceil(want / 32_768)) * 32_768
    with pytest.raises(Exception, match="no output 'nope'"):
        photons_to_targets(Targets.of({"nope": 0.01}), ds, est.pilot_photons)
    f = tmp_path / "t.toml"
    text = open(QUICK).read()
    f.write_text(text.replace("[simulation]", "[simulation]\ntarget = { ground_irradiance = 0.004 }", 1)
                 .replace('"../', f'"{ROOT}/'))
    assert main(["plan", str(f), "--estimate"]) == 0
    assert "the scene's targets (ground_irradiance 0.4 %): about " in capsys.readouterr().out
