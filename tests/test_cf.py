"""Result files follow the CF conventions (CF-1.10), checked with the field's own readers.

References: the CF unit parser (cf-units, over UDUNITS-2) must accept every ``units`` attribute;
cf_xarray must find the plot's horizontal axes and the vertical coordinate from the attributes;
every standard error must be linked from its variable by ``ancillary_variables`` (CF 3.4); every
variable and coordinate says what it is (``long_name`` or ``standard_name``). The run (the results
schema's example scene) covers every sensor kind, PPFD units and a lidar.
"""

import os

import cf_units
import cf_xarray  # noqa: F401 - registers the .cf accessor
import numpy as np
import pytest
import xarray as xr

import canopyrt
from canopyrt.results.schema import EXAMPLE

SCENE = EXAMPLE
"""One sensor of every kind and an incident PPFD: the scene the results schema page is made from."""


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    path = os.path.join(tmp_path_factory.mktemp("cf"), "run.nc")
    canopyrt.run(SCENE, progress=False, threads=2).to_netcdf(path, engine="h5netcdf")
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        yield ds.load()


def _check_units(name, attrs):
    u = attrs.get("units")
    if u is None:
        return
    try:
        cf_units.Unit(u)
    except ValueError:
        pytest.fail(f"{name}: units {u!r} is not a unit CF parsers accept")


def test_every_unit_parses_and_everything_says_what_it_is(saved):
    assert saved.attrs["Conventions"].startswith("CF-1.")
    for name, v in list(saved.data_vars.items()) + list(saved.coords.items()):
        _check_units(name, v.attrs)
        assert v.attrs.get("long_name") or v.attrs.get("standard_name"), f"{name} says not what it is"
        if v.dtype == bool or v.dtype.kind == "b":
            pytest.fail(f"{name}: a boolean variable (CF flags are integers with flag_values)")


def test_standard_errors_are_ancillary_variables(saved):
    errs = [n for n in saved.data_vars if n.endswith("_stderr")]
    assert len(errs) > 50
    for e in errs:
        base = e[: -len("_stderr")]
        assert base in saved, e
        assert e in saved[base].attrs.get("ancillary_variables", "").split(), f"{base} does not link {e}"
        assert saved[e].attrs.get("units") == saved[base].attrs.get("units"), e


def test_cf_xarray_finds_the_axes(saved):
    axes = saved.cf.axes
    assert "x" in axes["X"] and "y" in axes["Y"]
    assert "plane_map_x" in axes["X"]                        # the second grid, its own dims
    assert "height" in saved.cf.coordinates["vertical"]
    assert saved["height"].attrs["positive"] == "up"
    assert saved["wavelength"].attrs["standard_name"] == "radiation_wavelength"
    np.testing.assert_array_equal(saved["x"].values, [0.5, 1.5, 2.5, 3.5])


CANONICAL = {"surface_albedo": "1", "surface_bidirectional_reflectance": "1",
             "surface_downwelling_photosynthetic_photon_flux_in_air": "mol m-2 s-1",
             "radiation_wavelength": "m", "height": "m", "solar_zenith_angle": "degree",
             "solar_azimuth_angle": "degree"}
"""Canonical units of the standard names canopyrt uses, from the CF standard name table."""


def _check_standard_names(ds):
    for name, v in list(ds.data_vars.items()) + list(ds.coords.items()):
        std = v.attrs.get("standard_name")
        if std is None:
            continue
        assert std in CANONICAL, f"{name}: standard name {std!r} unknown to this test"
        assert cf_units.Unit(v.attrs["units"]).is_convertible(cf_units.Unit(CANONICAL[std])), name


def test_standard_names_where_cf_has_one(saved):
    # cf_xarray finds the variables by their standard names; each unit converts to the name's canonical one
    _check_standard_names(saved)
    assert saved.cf["surface_albedo"].name == "canopy_reflectance"
    assert saved.cf["surface_downwelling_photosynthetic_photon_flux_in_air"].name == "ground_ppfd"
    brf = [n for n in saved.data_vars if n.endswith("_brf")]
    assert brf
    for n in brf:    # with sky light it is an HDRF, which CF does not name
        assert saved[n].attrs["quantity"] == "HDRF" and "standard_name" not in saved[n].attrs
    # under the sun alone: a BRF
    sun_only = {**SCENE, "illumination": {"sun_zenith": 30.0}, "simulation": {"photons": 2_000, "seed": 1},
                "sensors": [{"kind": "brf", "name": "brf", "views": [[0.0, 0.0]]}]}
    ds = canopyrt.run(sun_only, progress=False)
    assert ds["brf_brf"].attrs["standard_name"] == "surface_bidirectional_reflectance"
    assert "standard_name" not in ds["brf_brf_multiple"].attrs       # a part of it is not a BRF
    _check_standard_names(ds)


def test_experiment_files_follow_cf_too(tmp_path):
    import sys
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from test_experiment import experiment

    from canopyrt.experiment import run_experiment

    run_experiment(experiment(), out_dir=str(tmp_path), progress=False)
    with xr.open_dataset(tmp_path / "experiment.nc", engine="h5netcdf") as ds:
        assert ds.attrs["Conventions"].startswith("CF-1.")
        for name, v in list(ds.data_vars.items()) + list(ds.coords.items()):
            _check_units(name, v.attrs)
            assert v.attrs.get("long_name") or v.attrs.get("standard_name"), f"{name} says not what it is"
        assert ds["sun_zenith"].attrs["units"] == "degree"
        assert ds["sun_zenith"].attrs["standard_name"] == "solar_zenith_angle"
        _check_standard_names(ds)
        assert ds["wavelength"].attrs["units"] == "nm"
        sig = ds["canopy_absorption_significant"]
        assert sig.dtype == np.int8 and "units" not in sig.attrs
        assert list(sig.attrs["flag_values"]) == [0, 1] and sig.attrs["flag_meanings"] == "not_significant significant"
        assert "canopy_absorption_diff_stderr" in ds["canopy_absorption_diff"].attrs["ancillary_variables"]
