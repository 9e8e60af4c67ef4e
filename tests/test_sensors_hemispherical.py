"""Hemispherical sensors against Beer-Lambert per ring, against the direct beam of the same
scene, and Miller's effective LAI against the canopy's LAI; placement errors are SceneErrors."""

import math

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.sensors.hemispherical import miller_lai, ring_cells
from references import brf_analytic   # tests/references (see conftest.py)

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
    """Beer-Lambert gap exp(-G LAI / mu) averaged over the ring from ``a`` to ``b`` deg over its
    solid angle (cos theta uniform), by quadrature; G from the independent reference
    tests/references/brf_analytic.py (Ross's G-function of de Wit's leaf angle distributions)."""
    mu = np.linspace(math.cos(math.radians(b)), math.cos(math.radians(a)), 2001)
    g = brf_analytic.G_function(mu, lad)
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
    rings = ((0, 13), (16, 28), (32, 43), (47, 58), (61, 74))
    # the quadrature cells split 0-90 deg at the midpoints between rings
    r = np.asarray(rings, dtype=np.float64)
    edges = np.concatenate([[0.0], 0.5 * (r[1:, 0] + r[:-1, 1]), [90.0]])
    np.testing.assert_array_equal(ring_cells(rings), np.column_stack([edges[:-1], edges[1:]]))
    # exact for Beer-Lambert gaps of spherical leaves (G = 1/2) on the ring centres: -ln P mu is
    # then constant, so this checks that the weights sum to 1
    mu_c = np.cos(np.radians(r.mean(axis=1)))
    assert abs(miller_lai(np.exp(-0.5 * 3.0 / mu_c), rings) - 3.0) < 1e-12
    # Ring-averaged Beer-Lambert gaps, as a sensor measures them, of a spherical and a
    # non-spherical LAD (G from tests/references/brf_analytic.py). The exact Miller integral
    # 2 int_0^1 -ln P(mu) mu dmu = 2 LAI int_0^1 G dmu is the true LAI (here by dense quadrature
    # of the reference G). Miller's ring rule 2 sum_i -ln(P_i) mu_i w_i (P_i the ring's mean gap,
    # mu_i its centre, w_i its cell's range of mu) differs from it by at most, triangle inequality,
    #   2 sum_i |-ln(P_i) mu_i - G(mu_i) LAI| w_i      (the ring's mean gap, not its centre's)
    #   + 2 LAI sum_i int_cell_i |G(mu) - G(mu_i)| dmu   (G taken constant over each cell),
    # both by quadrature of the reference G. At LAI 2 the rule is off by +0.004 (spherical) and
    # -0.018 (erectophile) within bounds of 0.007 and 0.048; slips such as weights
    # sin(theta_i) dtheta (-0.032, -0.055), the rings themselves as cells (-0.83, -0.86) or nodes
    # at the cells' lower or upper edges (+0.42 or more, -1.1 or more) break the bounds.
    for lad in ("spherical", "erectophile"):
        gaps = np.array([beer_ring(lad, a, b) for a, b in rings])
        mu = np.linspace(0.0, 1.0, 100_001)
        exact = 2.0 * LAI * np.trapezoid(brf_analytic.G_function(mu, lad), mu)
        assert abs(exact - LAI) < 1e-6, exact
        bound = 0.0
        for i in range(len(rings)):
            lo, hi = math.cos(math.radians(edges[i + 1])), math.cos(math.radians(edges[i]))
            g_c = brf_analytic.G_function(mu_c[i], lad)
            bound += 2.0 * abs(-math.log(gaps[i]) * mu_c[i] - g_c * LAI) * (hi - lo)
            m = np.linspace(lo, hi, 20_001)
            bound += 2.0 * LAI * np.trapezoid(np.abs(brf_analytic.G_function(m, lad) - g_c), m)
        got = miller_lai(gaps, rings)
        assert abs(got - exact) < bound + 1e-6, (lad, got, exact, bound)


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
