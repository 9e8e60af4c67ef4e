"""Runs that stop when their targets hold (canopyrt.trace.targets).

References: the definition of the stopping rule, checked against independent plain runs: a run
with a target on an output stops at k units exactly when a plain run of k units (the same seed:
bitwise the same photons, since atoms are dealt to the blocks in turn) meets it and one of k - 1
units does not; determinism over threads, batch sizes and a Dask cluster; the cap and the
scene's own checks.
"""

from __future__ import annotations

import math
import os
import tomllib
import warnings

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.tally.accuracy import relative_error
from canopyrt.trace.targets import TargetsNotMetWarning

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")
UNIT = 32_768
TARGET = {"ground_irradiance": 0.004}


def _same(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)


def test_a_target_run_stops_at_the_first_unit_that_meets_it():
    ds = canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False)
    assert ds.attrs["target_met"] == 1
    k = ds.attrs["photons"] // UNIT
    assert ds.attrs["photons"] == k * UNIT and k >= 2
    plain = canopyrt.run(QUICK, photons=k * UNIT, seed=4, progress=False)
    _same(ds, plain)
    assert relative_error(plain, "ground_irradiance") <= 0.004
    before = canopyrt.run(QUICK, photons=(k - 1) * UNIT, seed=4, progress=False)
    assert relative_error(before, "ground_irradiance") > 0.004


def test_the_same_on_any_thread_count_and_batch_size():
    a = canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False, threads=1)
    b = canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False, threads=2,
                     batch_size=8_192)
    c = canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False, threads=2,
                     batch_size=3 * UNIT)
    _same(a, b)
    _same(a, c)
    assert a.attrs["photons"] == b.attrs["photons"] == c.attrs["photons"]


def test_a_cap_that_comes_first_is_said():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = canopyrt.run(QUICK, photons=2 * UNIT, seed=4, target=0.001, progress=False)
    assert ds.attrs["target_met"] == 0 and ds.attrs["photons"] == 2 * UNIT
    msgs = [str(w.message) for w in caught if issubclass(w.category, TargetsNotMetWarning)]
    assert len(msgs) == 1 and "not met within the cap of 65,536 photons" in msgs[0]


def test_targets_are_checked():
    with open(QUICK, "rb") as f:
        d = tomllib.load(f)
    base = os.path.dirname(QUICK)
    d["simulation"]["target"] = {"ground_irradiance": 0.005}
    assert load_scene(d, base_dir=base).simulation.target.as_dict() == {"ground_irradiance": 0.005}
    for bad, path in ((1.5, "simulation.target"), ({"ground_irradiance": 0.0}, "simulation.target.ground_irradiance"),
                      ({}, "simulation.target"), ("1 %", "simulation.target")):
        d["simulation"]["target"] = bad
        with pytest.raises(SceneError) as info:
            load_scene(d, base_dir=base)
        assert info.value.path == path, (bad, info.value)
    # an output the run does not have: named, with the outputs that take targets
    d["simulation"]["target"] = {"ground_irradiance_mapp": 0.01}
    with pytest.raises(SceneError, match="did you mean 'ground_irradiance_map'") as info:
        canopyrt.run(load_scene(d, base_dir=base), photons=UNIT * 4, progress=False)
    assert info.value.path == "simulation.target.ground_irradiance_mapp"
    with pytest.raises(ValueError, match="relative standard error"):
        canopyrt.run(QUICK, target=2.0, progress=False)


@pytest.mark.slow
def test_a_target_run_on_a_dask_cluster_equals_the_local_one():
    pytest.importorskip("distributed")
    local = canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False)
    remote = canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False, dask_workers=2)
    _same(local, remote)
    assert remote.attrs["target_met"] == 1 and remote.attrs["photons"] == local.attrs["photons"]


def test_an_interrupted_target_run_resumes_to_the_same_result(tmp_path, interrupted_at_unit):
    from canopyrt.trace.run import RunInterrupted

    whole = canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False)
    assert whole.attrs["photons"] >= 3 * UNIT                     # the interruption comes first
    out = str(tmp_path / "run.nc")
    with interrupted_at_unit(2), pytest.raises(RunInterrupted):
        canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False, checkpoint=out,
                     checkpoint_every=1)
    resumed = canopyrt.run(QUICK, photons=2_000_000, seed=4, target=TARGET, progress=False, checkpoint=out,
                           resume=True)
    _same(resumed, whole)
    assert resumed.attrs["photons"] == whole.attrs["photons"] and resumed.attrs["target_met"] == 1


def test_the_resume_command_keeps_the_targets():
    # reference: the CLI's own parser reads the printed command back to the same options
    import shlex

    from canopyrt.cli import build_parser
    from canopyrt.commands.run import _resume_command

    args = build_parser().parse_args(["run", "s.toml", "-o", "o.nc", "--target", "0.005", "--target",
                                      "ground_irradiance=0.002", "--las", "--detection-threshold", "0.01",
                                      "--table", "leaves.csv"])
    again = build_parser().parse_args(shlex.split(_resume_command(args, "o.nc"))[1:])
    assert again.target == args.target == [("*", 0.005), ("ground_irradiance", 0.002)]
    assert again.resume == "o.nc" and again.las and again.table == "leaves.csv"
    assert again.detection_threshold == 0.01


# --- lidar targets: the pulses traced in rounds of one unit each, judged together -------------

LEAF = {"kind": "lambertian", "reflectance": 0.4, "transmittance": 0.2}
LAYER = {"kind": "random_leaves", "name": "layer", "lai": 1.0, "height": [1.0, 2.0], "lad": "spherical",
         "shape": "disk", "size": 0.05, "material": "leaf", "seed": 5}


def _lidar_scene(photons, sun=0, target=None, hemispherical=False, **lidar):
    """Two pulses over a leaf layer: ``photons`` per pulse (the cap of a target run)."""
    sensors = [{"kind": "lidar", "name": "als", "position": [1.0, 2.0, 500.0], "wavelengths": [1064.0],
                "photons": photons, "pulse_fwhm": 2.0, "bin": 0.5, "divergence": 2e-3, "fov": 4e-3,
                "scan": {"kind": "line", "end": [3.0, 2.0, 500.0], "count": 2}, **lidar}]
    if hemispherical:
        sensors.append({"kind": "hemispherical", "name": "lai2200", "position": [2.0, 2.0], "rays": 1000})
    sim = {"photons": sun, "seed": 3}
    if target is not None:
        sim["target"] = target
    return {"plot": {"size": [4.0, 4.0]}, "spectral": {"bands": [1064.0]},
            "materials": {"leaf": LEAF, "soil": {"kind": "lambertian", "reflectance": 0.3}},
            "canopy": [LAYER], "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0},
            "sensors": sensors, "simulation": sim}


LIDAR_TARGET = {"als_waveform": 0.009}


def test_a_lidar_target_stops_every_pulse_at_the_first_round_that_meets_it():
    # reference: plain runs of k and k - 1 units per pulse (same seed: the same photons)
    ds = canopyrt.run(_lidar_scene(8 * UNIT, target=LIDAR_TARGET), progress=False)
    assert ds.attrs["target_met"] == 1
    n = ds.attrs["lidar_als_photons_per_pulse"]
    k = n // UNIT
    assert n == k * UNIT and 2 <= k < 8
    assert ds["als_waveform"].attrs["photons_per_pulse"] == n
    plain = canopyrt.run(_lidar_scene(k * UNIT), progress=False)
    _same(ds, plain)
    assert relative_error(plain, "als_waveform") <= 0.009
    before = canopyrt.run(_lidar_scene((k - 1) * UNIT), progress=False)
    assert relative_error(before, "als_waveform") > 0.009
    assert json_errors(ds)["als_waveform"] == pytest.approx(relative_error(plain, "als_waveform"), abs=1e-6)


def json_errors(ds):
    import json
    return json.loads(ds.attrs["target_errors"])


def test_a_lidar_target_run_is_the_same_on_any_thread_count():
    a = canopyrt.run(_lidar_scene(8 * UNIT, target=LIDAR_TARGET), progress=False, threads=1)
    b = canopyrt.run(_lidar_scene(8 * UNIT, target=LIDAR_TARGET), progress=False, threads=2)
    _same(a, b)
    assert a.attrs["lidar_als_photons_per_pulse"] == b.attrs["lidar_als_photons_per_pulse"]


def test_sun_and_lidar_targets_in_one_run():
    # "*" judges every output of both passes: each pass stops on its own outputs, and the
    # result holds every relative error it reached (checked against the result itself). The
    # window holds every return (3,300-3,600 ns for 498-500 m), so outside_window has no
    # signal and nothing to judge
    with warnings.catch_warnings():
        warnings.simplefilter("error", TargetsNotMetWarning)
        ds = canopyrt.run(_lidar_scene(8 * UNIT, sun=8 * UNIT, target=0.015, window=[3300.0, 3600.0]),
                          progress=False)
    errors = json_errors(ds)
    assert ds.attrs["target_met"] == 1
    assert float(ds["als_outside_window"].max()) == 0.0 and math.isnan(errors["als_outside_window"])
    assert {"ground_irradiance", "absorption_profile", "als_waveform", "als_scan_waveform"} <= set(errors)
    for name, e in errors.items():
        if name != "als_outside_window":
            assert e == pytest.approx(relative_error(ds, name), abs=1e-6), name
            assert e <= 0.015, name
    assert UNIT < ds.attrs["photons"] < 8 * UNIT and UNIT < ds.attrs["lidar_als_photons_per_pulse"] < 8 * UNIT


def test_a_lidar_cap_that_comes_first_is_said():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = canopyrt.run(_lidar_scene(UNIT, target={"als_waveform": 0.001}), progress=False)
    assert ds.attrs["target_met"] == 0 and ds.attrs["lidar_als_photons_per_pulse"] == UNIT
    msgs = [str(w.message) for w in caught if issubclass(w.category, TargetsNotMetWarning)]
    assert len(msgs) == 1 and "lidar als's cap of 32,768 photons per pulse" in msgs[0], msgs
    assert "als_waveform at" in msgs[0] and "raise lidar als's photons" in msgs[0]


def test_lidar_and_hemispherical_target_names_are_checked():
    with pytest.raises(SceneError, match="did you mean 'als_waveform'") as info:
        canopyrt.run(_lidar_scene(UNIT, target={"als_wavefrom": 0.01}), progress=False)
    assert info.value.path == "simulation.target.als_wavefrom"
    with pytest.raises(SceneError, match="did you mean 'lai2200_gap_fraction'") as info:
        canopyrt.run(_lidar_scene(UNIT, target={"lai2200_gap_fractoin": 0.01}, hemispherical=True),
                     progress=False)
    assert info.value.path == "simulation.target.lai2200_gap_fractoin"
    # a sun output in a scene without sun photons: no pass makes it
    with pytest.raises(SceneError, match="no output 'ground_irradiance'"):
        canopyrt.run(_lidar_scene(UNIT, target={"ground_irradiance": 0.01}), progress=False)


@pytest.mark.slow
def test_a_lidar_target_run_on_a_dask_cluster_equals_the_local_one():
    pytest.importorskip("distributed")
    local = canopyrt.run(_lidar_scene(8 * UNIT, target=LIDAR_TARGET), progress=False)
    remote = canopyrt.run(_lidar_scene(8 * UNIT, target=LIDAR_TARGET), progress=False, dask_workers=2)
    _same(local, remote)
    assert remote.attrs["lidar_als_photons_per_pulse"] == local.attrs["lidar_als_photons_per_pulse"]


def test_lidar_targets_from_the_command_line(tmp_path, capsys):
    # the CLI's run and plan --estimate with a lidar target; reference: the library's own run
    # of the same scene and target, and the pilot's prediction in whole units
    import json

    from canopyrt.cli import main

    scene = tmp_path / "lidar.toml"
    d = _lidar_scene(8 * UNIT)
    scene.write_text("\n".join(_toml(d)))
    out = tmp_path / "out.nc"
    assert main(["run", str(scene), "-o", str(out), "--target", "als_waveform=0.009", "--quiet"]) == 0
    printed = capsys.readouterr().out
    lib = canopyrt.run(_lidar_scene(8 * UNIT, target=LIDAR_TARGET), progress=False)
    k = lib.attrs["lidar_als_photons_per_pulse"]
    assert "targets met: relative errors als_waveform" in printed and f"2 pulse(s) x {k:,} photons" in printed
    import xarray as xr
    with xr.open_dataset(out) as got:
        np.testing.assert_array_equal(got["als_waveform"].values, lib["als_waveform"].values)
        assert json.loads(got.attrs["target"]) == LIDAR_TARGET
    d["simulation"]["target"] = LIDAR_TARGET
    scene.write_text("\n".join(_toml(d)))
    assert main(["plan", str(scene), "--estimate"]) == 0
    printed = capsys.readouterr().out
    assert "the scene's targets (als_waveform 0.9 %):\n    photons per pulse of lidar als: about " in printed


def _toml(d, prefix=""):
    """A nested dict as TOML lines (tables and arrays of tables; enough for these scenes)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json_quote(v)
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = []
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{prefix}{k}]")
            lines += [f"{a} = {value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                lines.append(f"[[{prefix}{k}]]")
                lines += [f"{a} = {value(b)}" for a, b in x.items()]
    return lines


def json_quote(s):
    import json
    return json.dumps(s)


def _hemispherical_scene(rays, target=None):
    d = _lidar_scene(UNIT, sun=2_000, target=target, hemispherical=True)
    d["sensors"] = d["sensors"][1:]
    d["sensors"][0]["rays"] = rays
    return d


def test_a_hemispherical_target_stops_its_rays_at_the_first_chunk_that_meets_it():
    # reference: plain runs with the rays of k and k - 1 chunks per ring (the same rays: each
    # chunk of each ring has its own stream)
    from canopyrt.sensors.hemispherical import CHUNK

    rings = 5
    ds = canopyrt.run(_hemispherical_scene(8 * CHUNK * rings, {"lai2200_gap_fraction": 0.02}), progress=False)
    assert ds.attrs["target_met"] == 1
    n = ds["lai2200_gap_fraction"].attrs["rays_per_ring"]
    k = n // CHUNK
    assert n == k * CHUNK and 2 <= k < 8
    plain = canopyrt.run(_hemispherical_scene(k * CHUNK * rings), progress=False)
    _same(ds, plain)
    assert relative_error(plain, "lai2200_gap_fraction") <= 0.02
    before = canopyrt.run(_hemispherical_scene((k - 1) * CHUNK * rings), progress=False)
    assert relative_error(before, "lai2200_gap_fraction") > 0.02
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        capped = canopyrt.run(_hemispherical_scene(CHUNK * rings, {"lai2200_lai_effective": 0.001}), progress=False)
    assert capped.attrs["target_met"] == 0
    msgs = [str(w.message) for w in caught if issubclass(w.category, TargetsNotMetWarning)]
    assert len(msgs) == 1 and f"sensor lai2200's cap of {CHUNK * rings:,} rays" in msgs[0], msgs


def test_a_hemispherical_target_is_priced_in_rays(tmp_path, capsys):
    # reference: the binomial 1/sqrt(N) law by hand from the pilot's own error, in whole chunks
    from canopyrt.cli import main
    from canopyrt.sensors.hemispherical import CHUNK
    from canopyrt.tally.accuracy import photons_for
    from canopyrt.trace.pilot import photons_to_targets, pilot

    d = _hemispherical_scene(5 * CHUNK, {"lai2200_gap_fraction": 0.01})
    scene = load_scene(d)
    ds, est = pilot(scene, scene.simulation.photons, seed=scene.simulation.seed)     # as plan runs it
    want = photons_for(relative_error(ds, "lai2200_gap_fraction"), 5 * CHUNK, 0.01)
    need = photons_to_targets(scene.simulation.target, scene, ds, est)
    assert need == {"lai2200": math.ceil(want / (5 * CHUNK)) * 5 * CHUNK}
    f = tmp_path / "h.toml"
    f.write_text("\n".join(_toml(d)))
    assert main(["plan", str(f), "--estimate"]) == 0
    out = capsys.readouterr().out
    assert f"rays of sensor lai2200: more than the cap of {5 * CHUNK:,} (about {need['lai2200']:,})" in out
    assert "(rays of sensor lai2200; their time is in the fixed part)" in out
