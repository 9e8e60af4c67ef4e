"""Map sensors (ground_map, plane_map) against conservation laws: the net flux through a plane
equals what is absorbed below it; above the canopy the plane sees the incident light coming
down and the reflected light going up; just above the bare ground it sees the ground map."""

import copy

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.geometry import build_geometry
from canopyrt.trace.plan import make_plan

BASE = {
    "plot": {"size": [2.0, 2.0]}, "spectral": {"bands": [550.0, 865.0]},
    "materials": {"leaf": {"kind": "lambertian", "reflectance": [0.1, 0.45], "transmittance": [0.05, 0.4]},
                  "soil": {"kind": "lambertian", "reflectance": [0.15, 0.25]}},
    "canopy": [{"kind": "random_leaves", "lai": 2.5, "height": [0.2, 1.2], "size": 0.04, "material": "leaf", "seed": 3}],
    "ground": {"material": "soil"}, "illumination": {"sun_zenith": 35.0, "sun_azimuth": 120.0, "diffuse_fraction": 0.3},
    "simulation": {"photons": 20_000, "seed": 5},
}


def with_sensors(*sensors):
    d = copy.deepcopy(BASE)
    d["sensors"] = list(sensors)
    return d


def run(d):
    return canopyrt.run(load_scene(d), progress=False)


def test_net_flux_through_a_plane_is_absorbed_below():
    # conservation: down - up through z = h equals the ground's absorption plus the leaves'
    # absorption below h (h on a boundary of the absorption profile's layers)
    # the layer depth the tracer bins with, read from its plan (no tracing needed)
    first = load_scene(with_sensors({"kind": "plane_map", "name": "p", "height": 0.5, "cell": 1.0}))
    dz = make_plan(first, build_geometry(first)).layer_dz
    k = 8
    h = k * dz
    ds = run(with_sensors({"kind": "plane_map", "name": "p", "height": h, "cell": 0.5}))
    # the plane at h leaves the layers as they were (layer centres (i + 1/2) dz)
    np.testing.assert_allclose(ds.height.values, (np.arange(ds.sizes["height"]) + 0.5) * dz, rtol=1e-12)
    net = ds.p_irradiance.mean(("x", "y")) - ds.p_irradiance_up.mean(("x", "y"))
    below = ds.ground_absorption + ds.absorption_profile.isel(height=slice(0, k)).sum("height")
    # only origin offsets of 2e-6 x the scene size can carry a photon across h unseen
    np.testing.assert_allclose(net.values, below.values, rtol=0, atol=2e-4)
    assert np.all(net.values > ds.ground_absorption.values)   # some leaves below h absorb


def test_plane_above_the_canopy_sees_incident_and_reflected():
    ds = run(with_sensors({"kind": "plane_map", "name": "top", "height": 3.0, "cell": 1.0}))
    np.testing.assert_allclose(ds.top_irradiance.mean(("x", "y")).values, 1.0, rtol=0, atol=1e-12)
    # above the canopy the direct part is the sun's share of the incident light (0.7 here, within
    # the sampling error of the sun/sky choice)
    d = float(ds.top_irradiance_direct.mean(("x", "y"))[0])
    assert abs(d - 0.7) < 4 * np.sqrt(0.7 * 0.3 / 20_000)
    np.testing.assert_allclose(ds.top_irradiance_up.mean(("x", "y")).values, ds.canopy_reflectance.values,
                               rtol=0, atol=1e-12)
    # incident light is uniform over the plot: every cell within 5 standard errors of 1
    dev = (ds.top_irradiance - 1.0) / np.maximum(ds.top_irradiance_stderr, 1e-12)
    assert float(np.abs(dev).max()) < 5


def test_plane_near_the_ground_equals_the_ground_maps():
    d = with_sensors({"kind": "plane_map", "name": "low", "height": 1e-3, "cell": 0.5},
                     {"kind": "ground_map", "name": "g1", "cell": 0.5},
                     {"kind": "ground_map", "name": "g2", "cell": 1.0})
    ds = run(d)
    # no leaf lies below 0.2 m: what crosses 1 mm going down reaches the ground, and its direct
    # part is the ground's direct irradiance
    np.testing.assert_allclose(ds.low_irradiance.mean(("x", "y")).values, ds.ground_irradiance.values,
                               rtol=1e-12)
    np.testing.assert_allclose(ds.low_irradiance_direct.mean(("x", "y")).values,
                               ds.ground_irradiance_direct.values, rtol=1e-12)
    np.testing.assert_allclose(ds.g1_irradiance.mean(("x", "y")).values, ds.ground_irradiance.values, rtol=1e-12)
    np.testing.assert_allclose(ds.g2_irradiance.mean(("g2_x", "g2_y")).values, ds.ground_irradiance.values,
                               rtol=1e-12)
    assert ds.g2_irradiance.dims == ("wavelength", "g2_y", "g2_x") and ds.g1_irradiance.dims == ("wavelength", "y", "x")
    # what leaves the ground going up is its reflectance times what reaches it (in expectation:
    # Russian roulette after the ground reflection makes it equal within the Monte Carlo error)
    rho = np.array([0.15, 0.25])
    up = ds.low_irradiance_up.mean(("x", "y")).values
    se = np.sqrt((ds.low_irradiance_up_stderr ** 2).sum(("x", "y")).values) / ds.sizes["x"] / ds.sizes["y"]
    assert np.all(np.abs(up - rho * ds.ground_irradiance.values) < 4 * se + 1e-12)


@pytest.mark.parametrize("height,fragment", [(0.0, "is not above the ground"), (-1.0, "is not above the ground")])
def test_plane_below_ground_is_refused(height, fragment):
    with pytest.raises(SceneError) as ei:
        load_scene(with_sensors({"kind": "plane_map", "name": "p", "height": height, "cell": 1.0}))
    assert ei.value.path == "sensors[0].height" and fragment in str(ei.value)


def test_direct_and_diffuse_parts_add_up():
    ds = run(with_sensors({"kind": "ground_map", "name": "g", "cell": 0.5},
                          {"kind": "plane_map", "name": "p", "height": 0.15, "cell": 0.5},
                          {"kind": "quantum", "name": "q", "position": [1.0, 1.0], "height": 0.15, "radius": 0.4}))
    for name in ("g", "p", "q"):
        total, d, f = (ds[f"{name}_irradiance{x}"] for x in ("", "_direct", "_diffuse"))
        np.testing.assert_allclose((d + f).values, total.values, rtol=1e-12, atol=1e-15)
        assert np.all(ds[f"{name}_irradiance_diffuse_stderr"].values >= 0)
    # the ground map's direct part averages to the plot's direct ground irradiance
    np.testing.assert_allclose(ds.g_irradiance_direct.mean(("x", "y")).values, ds.ground_irradiance_direct.values,
                               rtol=1e-12)
