"""Quantum and line sensors: a line laid over a row of plane-map cells reads what those cells
read (the same crossings); above the canopy every sensor reads the incident light; placement
mistakes are SceneErrors."""

import copy

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene

BASE = {"plot": {"size": [2.0, 2.0]}, "spectral": {"bands": [550.0, 865.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": [0.1, 0.45], "transmittance": [0.05, 0.4]},
                      "soil": {"kind": "lambertian", "reflectance": 0.2}},
        "canopy": [{"kind": "random_leaves", "lai": 2.0, "height": [0.2, 1.2], "size": 0.04, "material": "leaf"}],
        "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0, "diffuse_fraction": 0.2},
        "simulation": {"photons": 30_000}}


def run(sensors):
    d = copy.deepcopy(BASE)
    d["sensors"] = sensors
    return canopyrt.run(load_scene(d), progress=False)


def test_line_over_map_cells_reads_the_cells():
    # 8 sensors of 0.25 x 0.25 m along y = 0.625 m are exactly the plane map's third row of cells
    ds = run([{"kind": "plane_map", "name": "p", "height": 0.1, "cell": 0.25},
              {"kind": "line", "name": "bar", "start": [0.0, 0.625], "end": [2.0, 0.625], "height": 0.1,
               "count": 8, "width": 0.25}])
    np.testing.assert_allclose(ds.bar_irradiance.values, ds.p_irradiance.values[:, 2, :], rtol=1e-12)
    np.testing.assert_allclose(ds.bar_irradiance_direct.values, ds.p_irradiance_direct.values[:, 2, :], rtol=1e-12)
    assert ds.bar_irradiance.dims == ("wavelength", "bar_position")
    np.testing.assert_allclose(ds.bar_position.values, np.arange(8) * 0.25 + 0.125)


def test_sensors_above_the_canopy_read_the_incident_light():
    ds = run([{"kind": "quantum", "name": "q", "position": [0.3, 1.7], "height": 1.5, "radius": 0.3},
              {"kind": "line", "name": "diag", "start": [0.1, 0.2], "end": [1.9, 1.6], "height": 1.5,
               "count": 10, "width": 0.1}])
    # reference: uniform incident irradiance 1 (fraction), of which 0.8 is direct sunlight
    for v in ("q_irradiance", "diag_irradiance"):
        dev = (ds[v] - 1.0) / ds[f"{v}_stderr"]
        assert float(np.abs(dev).max()) < 4.5, v
    mean = float(ds.diag_irradiance.mean())
    se = float(np.sqrt((ds.diag_irradiance_stderr ** 2).sum())) / ds.diag_irradiance.size
    assert abs(mean - 1.0) < 4 * se
    assert abs(float(ds.q_irradiance_direct[0]) - 0.8) < 4 * float(ds.q_irradiance_direct_stderr[0]) + 1e-9


@pytest.mark.parametrize("sensor,path,fragment", [
    ({"kind": "quantum", "position": [2.5, 1.0], "height": 0.5}, "sensors[0].position", "outside the plot"),
    ({"kind": "quantum", "position": [1.0, 1.0], "height": -0.1}, "sensors[0].height", "not above the ground"),
    ({"kind": "line", "start": [0.0, 0.0], "end": [0.0, 3.0], "height": 0.5}, "sensors[0].end", "outside the plot"),
    ({"kind": "line", "start": [1.0, 1.0], "end": [1.0, 1.0], "height": 0.5}, "sensors[0].end", "same point"),
    ({"kind": "line", "start": [0.0, 0.0], "end": [1.0, 1.0], "height": 0.5, "count": 0}, "sensors[0].count", ">= 1"),
])
def test_placement_errors(sensor, path, fragment):
    d = copy.deepcopy(BASE)
    d["sensors"] = [dict(sensor, name="s")]
    with pytest.raises(SceneError) as ei:
        load_scene(d)
    assert ei.value.path == path and fragment in str(ei.value), str(ei.value)
