"""An output's relative standard error, and the photons a pilot predicts for a target.

References: the definition (RMS over the cells with signal, worst band) worked by hand on a
small dataset; and the Monte Carlo law that standard errors fall as 1 / sqrt(photons), checked
against independent long runs on three shipped scenes and a lidar: the photons a pilot predicts
for 1 % give an achieved RMS error (against a run of eight times those photons with its own seed,
its own noise taken out in quadrature) within a factor 1.5 of 1 %. Over a map's 25 cells the
achieved RMS itself scatters by about 1 / sqrt(2 x 25) = 14 %, so 1.5 is three of those; the
pilot's standard errors come from 32 blocks (13 %), which the prediction inherits.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest
import xarray as xr

import canopyrt
from canopyrt.config import load_scene
from canopyrt.tally.accuracy import SIGNAL_FLOOR, outputs, photons_for, relative_error
from canopyrt.trace.pilot import output_costs, pilot
from canopyrt.trace.workspace import Workspace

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


def _achieved(runs, ref, name):
    """RMS relative error of ``runs`` (independent results) against ``ref`` over the cells above
    the floor, worst band, with the reference's own noise removed in quadrature."""
    band = next(d for d in ref[name].dims if str(d).endswith("wavelength"))
    worst = 0.0
    for b in range(ref.sizes[band]):
        r = ref[name].isel({band: b}).values.ravel()
        se = ref[f"{name}_stderr"].isel({band: b}).values.ravel()
        keep = np.abs(r) > SIGNAL_FLOOR * np.abs(r).max()
        r, se = r[keep], se[keep]
        total = np.mean([np.mean(((x[name].isel({band: b}).values.ravel()[keep] - r) / r) ** 2) for x in runs])
        noise = np.mean((se / r) ** 2)
        worst = max(worst, math.sqrt(max(total - noise, 0.0)))
    return worst


def _lidar_layer():
    """Two nadir pulses over a bi-Lambertian leaf layer (the lidar tests' canopy)."""
    return load_scene({
        "plot": {"size": [4.0, 4.0]}, "spectral": {"bands": [1064.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": 0.4, "transmittance": 0.2},
                      "soil": {"kind": "lambertian", "reflectance": 0.3}},
        "canopy": [{"kind": "random_leaves", "name": "layer", "lai": 1.0, "height": [1.0, 2.0], "lad": "spherical",
                    "shape": "disk", "size": 0.05, "material": "leaf", "seed": 5}],
        "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0}, "simulation": {"photons": 0},
        "sensors": [{"kind": "lidar", "name": "als", "position": [1.0, 2.0, 500.0], "wavelengths": [1064.0],
                     "photons": 20_000, "pulse_fwhm": 2.0, "bin": 0.5, "divergence": 2e-3, "fov": 4e-3,
                     "scan": {"kind": "line", "end": [3.0, 2.0, 500.0], "count": 2}}]})


# (scene, output, independent runs at the predicted photons): the achieved error of one run is
# itself a random draw (over a 5 x 5 map's cells it scatters by about 1 / sqrt(2 x 25) = 14 %;
# a profile's RMS is carried by its few dimmest layers, a convolved waveform's bins are
# correlated), so it is the RMS over four runs (eight for a profile or a waveform)
CASES = [("quickstart", "ground_irradiance_map", 4), ("rami_hom03", "absorption_profile", 8),
         ("maple_stand", "absorption_profile", 8), ("lidar layer", "als_waveform", 8)]


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_predicted_photons_for_one_percent_are_achieved(case):
    # reference: a run of eight times the predicted photons (its own seed), its noise removed
    # in quadrature; the prediction is the pilot's, as plan --estimate prints it
    name, output, nruns = case
    lidar = name == "lidar layer"
    scene = _lidar_layer() if lidar else load_scene(os.path.join(ROOT, "scenes", f"{name}.toml"))
    ws = Workspace()                                  # the canopy built once for all the runs
    ds, est = pilot(scene, scene.simulation.photons, seed=5, workspace=ws)
    (cost,) = [c for c in output_costs(scene, ds, est, (0.01,)) if c.name == output]
    n = int(math.ceil(cost.photons[0.01]))
    assert 20_000 <= n <= 2_000_000, n

    def at(photons, seed):
        if not lidar:
            return canopyrt.run(scene, photons=photons, seed=seed, progress=False, workspace=ws)
        sensor = dataclasses.replace(scene.sensors[0], photons=photons)
        return canopyrt.run(dataclasses.replace(scene, sensors=[sensor]), seed=seed, progress=False, workspace=ws)

    achieved = _achieved([at(n, 11 + k) for k in range(nruns)], at(8 * n, 99), output)
    assert 0.01 / 1.5 < achieved < 0.01 * 1.5, (n, achieved)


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
    need = photons_to_targets(scene.simulation.target, scene, ds, est)
    assert need == {"sun": max(1, math.ceil(want / 32_768)) * 32_768}
    with pytest.raises(Exception, match="no output 'nope'"):
        photons_to_targets(Targets.of({"nope": 0.01}), scene, ds, est)
    f = tmp_path / "t.toml"
    text = open(QUICK).read()
    f.write_text(text.replace("[simulation]", "[simulation]\ntarget = { ground_irradiance = 0.004 }", 1)
                 .replace('"../', f'"{ROOT}/'))
    assert main(["plan", str(f), "--estimate"]) == 0
    assert "the scene's targets (ground_irradiance 0.4 %):\n    sun and sky photons: about " in capsys.readouterr().out
