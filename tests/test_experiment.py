"""Experiments: differences against a reference with standard errors, checked against
independent answers (zero for an identical variant; a direct two-run comparison), the run
cache, resuming, and validation before anything runs."""

import copy
import os

import numpy as np
import pytest

import canopyrt
import canopyrt.trace.run as trace_run
from canopyrt import load_scene
from canopyrt.config import SceneError
from canopyrt.experiment import run_experiment
from canopyrt.experiment.spec import load_experiment

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCENE = {
    "plot": {"size": [2.0, 2.0]}, "spectral": {"bands": [550.0, 865.0]},
    "materials": {"leaf": {"kind": "lambertian", "reflectance": [0.1, 0.4], "transmittance": [0.05, 0.4]},
                  "soil": {"kind": "lambertian", "reflectance": 0.2}},
    "canopy": [{"kind": "random_leaves", "lai": 2.0, "height": [0.2, 1.2], "size": 0.04, "material": "leaf"}],
    "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0},
    "simulation": {"photons": 8000},
}


def experiment(**over):
    e = {"scene": copy.deepcopy(SCENE), "reference": "base",
         "compare": ["canopy_absorption", "ground_irradiance", "canopy_reflectance"],
         "variants": {"base": {}, "same": {}},
         "sweep": {"illumination.sun_zenith": [0.0, 45.0]}}
    e.update(over)
    return e


def test_identical_variant_differs_by_noise_only(tmp_path):
    # reference: zero. The two variants are the same scene traced with independent seeds
    ds = run_experiment(experiment(), out_dir=str(tmp_path), progress=False)
    for v in ("canopy_absorption", "ground_irradiance", "canopy_reflectance"):
        d = ds[f"{v}_diff"].sel(variant="same")
        se = ds[f"{v}_diff_stderr"].sel(variant="same")
        assert np.all(np.abs(d) < 3 * se + 1e-12), v
        assert np.all(ds[f"{v}_diff"].sel(variant="base") == 0.0)
    assert ds.canopy_absorption.dims == ("variant", "sun_zenith", "wavelength")
    report = (tmp_path / "report.md").read_text()
    assert "| 45 | 865 | `same` |" in report and "canopy_absorption.png" in report
    assert (tmp_path / "canopy_absorption.png").stat().st_size > 5000


def test_difference_equals_direct_comparison(tmp_path):
    # reference: two runs made by hand with the cases' seeds; the experiment's difference and its
    # error must be exactly theirs
    e = experiment(variants={"base": {}, "bright": {"materials": {"leaf": {
        "kind": "lambertian", "reflectance": [0.2, 0.8], "transmittance": [0.05, 0.2]}}}}, sweep={})
    ds = run_experiment(e, out_dir=str(tmp_path), progress=False)
    exp = load_experiment(e)
    base_case, bright_case = exp.cases
    a = trace_run.run(base_case.scene, photons=8000, seed=base_case.seed, progress=False)
    bright = copy.deepcopy(SCENE)
    bright["materials"]["leaf"] = {"kind": "lambertian", "reflectance": [0.2, 0.8], "transmittance": [0.05, 0.2]}
    b = trace_run.run(load_scene(bright), photons=8000, seed=bright_case.seed, progress=False)
    for v in ("canopy_absorption", "ground_irradiance"):
        np.testing.assert_array_equal(ds[f"{v}_diff"].sel(variant="bright").values, b[v].values - a[v].values)
        np.testing.assert_allclose(ds[f"{v}_diff_stderr"].sel(variant="bright").values,
                                   np.hypot(a[f"{v}_stderr"].values, b[f"{v}_stderr"].values), rtol=1e-12)
    assert bool(ds.canopy_absorption_significant.sel(variant="bright").all())


def test_cache_and_resume(tmp_path, monkeypatch):
    e = experiment()
    full = run_experiment(e, out_dir=str(tmp_path / "a"), progress=False)
    # the cache: the second run traces nothing and gives the identical dataset
    real = trace_run.run

    def refuse(*a, **k):
        raise AssertionError("traced although cached")
    monkeypatch.setattr(trace_run, "run", refuse)
    again = run_experiment(e, out_dir=str(tmp_path / "a"), progress=False)
    for v in full.data_vars:
        np.testing.assert_array_equal(full[v].values, again[v].values)
    assert again.attrs["cases_traced"] == 0
    # resuming: an experiment interrupted after two cases, then run again, equals the full one
    calls = {"n": 0}

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] > 2:
            raise KeyboardInterrupt
        return real(*a, **k)
    monkeypatch.setattr(trace_run, "run", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(e, out_dir=str(tmp_path / "b"), progress=False)
    monkeypatch.setattr(trace_run, "run", real)
    resumed = run_experiment(e, out_dir=str(tmp_path / "b"), progress=False)
    assert resumed.attrs["cases_traced"] == 2 and resumed.attrs["cases_cached"] == 2
    for v in full.data_vars:
        np.testing.assert_array_equal(full[v].values, resumed[v].values)


@pytest.mark.parametrize("change,path,fragment", [
    ({"variants": {"base": {}, "x": {"illumination": {"sun_zenit": 10.0}}}}, "illumination.sun_zenit",
     "did you mean 'sun_zenith'? (valid keys"),
    ({"variants": {"base": {}, "x": {"canopy[3].lai": 1.0}}}, "variants.x.canopy[3].lai", "out of range"),
    ({"sweep": {"illumination.sun_zenith": ["high"]}}, "illumination.sun_zenith", "must be a number"),
    ({"sweep": {"illumination.sun_zenith": 30.0}}, "sweep.illumination.sun_zenith", "non-empty list"),
    ({"reference": "bse"}, "reference", "did you mean 'base'"),
    ({"compare": ["canopy_absorbtion"]}, "compare", "did you mean 'canopy_absorption'"),
])
def test_validation_before_running(change, path, fragment, monkeypatch):
    monkeypatch.setattr(trace_run, "run", lambda *a, **k: (_ for _ in ()).throw(AssertionError("ran")))
    with pytest.raises(SceneError) as ei:
        run_experiment(experiment(**change), progress=False)
    assert ei.value.path == path, str(ei.value)
    assert fragment in str(ei.value)


def test_shipped_experiment_validates():
    exp = load_experiment(os.path.join(ROOT, "experiments", "leaf_model_sun", "experiment.toml"))
    assert len(exp.cases) == 6 and exp.reference == "lambertian"
    kinds = {c.variant: c.scene.materials["maple"].kind for c in exp.cases}
    assert kinds == {"fitted": "fitted", "lambertian": "lambertian"}


def test_cli_check_and_run(tmp_path, capsys):
    from canopyrt.cli import main
    f = tmp_path / "exp.toml"
    f.write_text(f'scene = "{os.path.join(ROOT, "scenes", "quickstart.toml")}"\n'
                 'reference = "a"\ncompare = ["canopy_absorption"]\nphotons = 2000\n'
                 '[variants.a]\n[variants.b]\n"canopy[0].lad" = "planophile"\n')
    assert main(["experiment", str(f), "--check", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "2 cases, reference 'a'" in out
    # each case with a pilot's estimate, and nothing written (no cache, no result)
    assert out.count(": 2,000 sun/sky photons, seed ") == 2 and out.count("; about ") == 2
    assert "estimated: " in out and "for 2 case(s) to trace" in out
    assert sorted(os.listdir(tmp_path)) == ["exp.toml"]
    assert main(["experiment", str(f), "-o", str(tmp_path / "out"), "--quiet"]) == 0
    assert "2 cases (2 traced, 0 from the cache)" in capsys.readouterr().out
    # cases in the cache are read, not traced: the check says so and pilots nothing
    assert main(["experiment", str(f), "--check", "--quiet", "-o", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert out.count("; cached (read, not traced)") == 2 and "for 0 case(s) to trace (2 cached)" in out
    assert (tmp_path / "out" / "report.md").exists() and (tmp_path / "out" / "experiment.nc").exists()
    # a smaller run of the same experiment from the command line: the file's photons and seed replaced
    assert main(["experiment", str(f), "--check", "--photons", "1e3", "--seed", "5"]) == 0
    assert capsys.readouterr().out.count(": 1,000 sun/sky photons, seed ") == 2
    assert main(["experiment", str(f), "-o", str(tmp_path / "small"), "--quiet", "--photons", "1000", "--seed", "5"]) == 0
    import xarray as xr
    with xr.open_dataset(tmp_path / "small" / "experiment.nc", engine="h5netcdf") as small:
        assert small.attrs["photons_per_case"] == 1000 and small.attrs["seed"] == 5
    f.write_text(f.read_text().replace('reference = "a"', 'reference = "c"'))
    assert main(["experiment", str(f), "--check"]) == 2
    assert "reference: 'c' is not a defined variant" in capsys.readouterr().err


def test_base_changes_apply_whole_to_every_case():
    # [base] assigns whole values: here it replaces [spectral] (no key-by-key merge) and a key path
    exp = load_experiment(experiment(base={"spectral": {"bands": [600.0, 900.0]}, "simulation.max_order": 2}))
    assert len(exp.cases) == 4
    for c in exp.cases:
        assert c.scene.wavelengths.tolist() == [600.0, 900.0]
        assert c.scene.simulation.max_order == 2
    with pytest.raises(SceneError, match="cannot read the key path"):
        load_experiment(experiment(base={"canopy[x": 1}))


@pytest.mark.parametrize("stand", ["maple", "oak", "sweetgum"])
def test_shipped_lidar_experiments_validate(stand):
    exp = load_experiment(os.path.join(ROOT, "experiments", "lidar_waveforms", f"{stand}.toml"))
    assert len(exp.cases) == 4 and exp.reference == "lambertian"
    for c in exp.cases:
        (lidar,) = c.scene.sensors
        assert lidar.kind == "lidar" and c.photons == 0 and len(lidar.pulses) == 16
        assert c.scene.wavelengths.tolist() == [550.0, 1064.0, 1550.0]
    divergence = sorted({c.scene.sensors[0].divergence for c in exp.cases})
    assert divergence == [0.6e-3, 40e-3]       # about 0.3 m and 20 m at 500 m


def test_every_result_variable_can_be_compared():
    """``compare`` accepts exactly what runs produce: every data variable of a scene with every
    sensor kind, PAR units and a diffuse share validates as a compare entry (reference: the
    Dataset itself; the accepted names are a list in spec.py that must follow the results)."""
    d = copy.deepcopy(SCENE)
    d["spectral"] = {"range": [400.0, 700.0, 20.0]}
    d["materials"]["leaf"].update(reflectance=0.1, transmittance=0.05)
    d["illumination"].update(ppfd=1500.0, spectrum="flat", diffuse_fraction=0.2)
    d["sensors"] = [
        {"kind": "ground_map", "name": "gm", "cell": 0.5},
        {"kind": "plane_map", "name": "pm", "height": 0.5, "cell": 1.0},
        {"kind": "hemispherical", "name": "hs", "position": [1.0, 1.0], "rays": 200},
        {"kind": "quantum", "name": "q", "position": [1.0, 1.0], "height": 0.3},
        {"kind": "line", "name": "ln", "start": [0.5, 0.5], "end": [1.5, 1.5], "height": 0.3, "count": 5},
        {"kind": "brf", "name": "br", "views": [[0.0, 0.0]]},
        {"kind": "lidar", "name": "li", "position": [1.0, 1.0, 30.0], "wavelengths": [510.0], "photons": 300,
         "scan": {"kind": "line", "end": [2.0, 1.0, 30.0], "count": 2}},
    ]
    d["simulation"]["photons"] = 2000
    produced = sorted(v for v in canopyrt.run(d, progress=False).data_vars if not v.endswith("_stderr"))
    kinds = {s["kind"] for s in d["sensors"]}
    assert len(produced) > 40 and kinds == {"ground_map", "plane_map", "hemispherical", "quantum", "line",
                                            "brf", "lidar"}
    exp = load_experiment({"scene": d, "reference": "base", "compare": produced,
                           "variants": {"base": {}, "same": {}}})
    assert exp.compare == produced


def test_an_experiment_with_a_target(tmp_path, capsys):
    # every case stops at its target (photons the cap): each result says it met it, in whole
    # units, and --check prices the target instead of the cap
    import xarray as xr

    from canopyrt.cli import main
    f = tmp_path / "exp.toml"
    f.write_text(f'scene = "{os.path.join(ROOT, "scenes", "quickstart.toml")}"\n'
                 'reference = "a"\ncompare = ["canopy_absorption"]\nphotons = 2_000_000\n'
                 'target = { canopy_absorption = 0.004 }\n'
                 '[variants.a]\n[variants.b]\n"canopy[0].lad" = "planophile"\n')
    assert main(["experiment", str(f), "--check", "--quiet"]) == 0
    assert capsys.readouterr().out.count("its targets at about ") == 2
    ds = run_experiment(str(f), out_dir=str(tmp_path / "out"), progress=False)
    cases = sorted((tmp_path / "out" / ".canopyrt-cache").glob("*.nc"))
    assert len(cases) == 2
    for c in cases:
        with xr.open_dataset(c, engine="h5netcdf") as one:
            assert one.attrs["target_met"] == 1 and one.attrs["photons"] % 32_768 == 0
            assert one.attrs["photons"] < 2_000_000
    assert "canopy_absorption_diff" in ds


def test_a_per_leaf_comparison_is_summarised_not_listed(tmp_path):
    # thousands of leaves: the report gives their mean per case (reference: the mean of the
    # combined result's values, computed here) and how many differ significantly, not a row each
    e = experiment(compare=["absorption_by_element"], sweep={"illumination.sun_zenith": [20.0]})
    e["scene"]["simulation"]["absorption_by"] = "leaf"
    ds = run_experiment(e, out_dir=str(tmp_path), progress=False)
    n = ds.sizes["element"]
    assert n > 1000
    report = (tmp_path / "report.md").read_text()
    assert f"Over {n:,} elements" in report and "entries that differ significantly on their own" in report
    mean = float(ds.absorption_by_element.sel(variant="base", wavelength=550.0).mean())
    rows = [line for line in report.splitlines() if line.startswith("| 20 | 550 | `base` |")]
    assert len(rows) == 1
    np.testing.assert_allclose(float(rows[0].split("|")[4].split("±")[0]), mean, rtol=1e-4)   # 5 digits shown
    assert len(report.splitlines()) < 60
