"""Hemispherical sensors against Beer-Lambert per ring, against the direct beam of the same
scene, and Miller's effective LAI against the canopy's LAI; placement errors are SceneErrors."""

import math

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.geometry.lad import make_lad
from canopyrt.sensors.hemispherical import miller_lai, ring_cells

LAI = 2.0


def scene(lad="spherical", sensors=(), sun=30.0, seed=2):
    return {
        "plot": {"size": [4.0, 4.0]}, "spectral": {"bands": [550.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": 0.1, "transmittance": 0.05},
                      "soil": {"kind": "lambertian", "reflectance": 0.2}},
        "canopy": [{"kind": "random_leaves", "lai": LAI, "lad": lad, "height": [0.1, 2.1], "size": 0.03,
                    "material": "leaf", "seed": seed}],
        "ground": {"material": "soil"}, "illumination": {"sun_zenith": sun},
        "sensors": list(sensors), "simulation": {"photons": 20_000},
    }


def grid_sensors(n=4, rings=None, rays=8000):
    out = []
    for i in range(n):
        for j in range(n):
            s = {"kind": "hemispherical", "name": f"h{i}{j}", "position": [(i + 0.5) * 4 / n, (j + 0.5) * 4 / n],
                 "rays": rays}
            if rings:
                s["rings"] = rings
            out.append(s)
    return out


def beer_ring(lad, a, b):
    """Beer-Lambert gap averaged over a ring's solid angle (cos theta uniform), by quadrature."""
    mu = np.linspace(math.cos(math.radians(b)), math.cos(math.radians(a)), 2001)
    g = make_lad(lad).G(np.arccos(mu))
    return float(np.trapezoid(np.exp(-g * LAI / mu), mu) / (mu[-1] - mu[0]))


@pytest.mark.parametrize("lad", ["spherical", "planophile"])
def test_gap_fraction_per_ring_is_beer_lambert(lad):
    sensors = grid_sensors()
    ds = canopyrt.run(scene(lad, sensors), photons=2000, progress=False)
    gaps = np.array([ds[f"{s['name']}_gap_fraction"].values for s in sensors])   # (16, 5)
    # the spread over 16 positions (and 2 canopies below) carries the canopy's own randomness
    ds2 = canopyrt.run(scene(lad, sensors, seed=9), photons=2000, progress=False)
    gaps2 = np.array([ds2[f"{s['name']}_gap_fraction"].values for s in sensors])
    allg = np.vstack([gaps, gaps2])
    se = allg.std(axis=0, ddof=1) / math.sqrt(allg.shape[0])
    rings = ds[f"{sensors[0]['name']}_ring_from"].values, ds[f"{sensors[0]['name']}_ring_to"].values
    ref = np.array([beer_ring(lad, a, b) for a, b in zip(*rings)])
    # 1e-3: the finite-leaf difference of Nilson's product form from Beer-Lambert at this leaf size
    assert np.all(np.abs(allg.mean(axis=0) - ref) < 4 * se + 1e-3), (allg.mean(axis=0), ref, se)


def test_gap_at_the_sun_zenith_equals_the_direct_beam():
    sensors = grid_sensors(rings=[[29.0, 31.0]], rays=4000)
    ds = canopyrt.run(scene("erectophile", sensors, sun=30.0), photons=40_000, progress=False)
    gaps = np.array([float(ds[f"{s['name']}_gap_fraction"][0]) for s in sensors])
    direct = float(ds.ground_irradiance_direct[0])
    se = math.hypot(gaps.std(ddof=1) / 4, float(ds.ground_irradiance_direct_stderr[0]))
    assert abs(gaps.mean() - direct) < 4 * se


def test_miller_lai():
    # exact for Beer-Lambert gaps of spherical leaves (G = 1/2) on the quadrature's own nodes
    rings = ((0, 13), (16, 28), (32, 43), (47, 58), (61, 74))
    mu = np.cos(np.radians(np.mean(rings, axis=1)))
    assert abs(miller_lai(np.exp(-0.5 * 3.0 / mu), rings) - 3.0) < 1e-12
    cells = ring_cells(rings)
    assert cells[0, 0] == 0 and cells[-1, 1] == 90 and np.all(cells[1:, 0] == cells[:-1, 1])


@pytest.mark.parametrize("sensor,path,fragment", [
    ({"position": [5.0, 1.0]}, "sensors[0].position", "outside the plot"),
    ({"position": [1.0, 1.0], "height": -0.5}, "sensors[0].height", "below the ground"),
    ({"position": [1.0, 1.0], "rings": [[10.0, 5.0]]}, "sensors[0].rings[0]", "is not a zenith ring"),
])
def test_sensor_placement_errors(sensor, path, fragment):
    d = scene(sensors=[dict({"kind": "hemispherical", "name": "h"}, **sensor)])
    with pytest.raises(SceneError) as ei:
        load_scene(d)
    assert ei.value.path == path and fragment in str(ei.value)


def test_gap_fractions_repeat_across_processes():
    """Same scene, same seed, same numbers in another process: the sensors' random streams
    must not depend on Python's per-process string hashing (reference: the run itself, in two
    interpreters started with different PYTHONHASHSEED values)."""
    import json
    import os
    import subprocess
    import sys
    d = scene(sensors=grid_sensors(n=2, rays=500))
    d["simulation"]["photons"] = 1000
    code = ("import json, sys, canopyrt; ds = canopyrt.run(json.loads(sys.argv[1]), progress=False); "
            "print(json.dumps([ds[f'h{i}{j}_gap_fraction'].values.tolist() for i in range(2) for j in range(2)]))")
    out = []
    for hashseed in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=hashseed)
        p = subprocess.run([sys.executable, "-c", code, json.dumps(d)], capture_output=True, text=True,
                           env=env, check=True)
        out.append(json.loads(p.stdout.strip().splitlines()[-1]))
    assert out[0] == out[1]
    assert len({json.dumps(g) for g in out[0]}) == 4      # the four sensors draw different rays
