"""Embree ray throughput on the tracer's benchmark canopy (prints figures, asserts nothing).

Scene: 100,000 random square leaves (two triangles each, plus the pieces cut at the plot edges),
LAI 1 over a 10 x 10 m plot, leaf centres at z in [1, 3] m, spherical leaf angles, built by
``canopyrt.geometry.build_geometry``. Rays:

- sun: 1e6 rays travelling along the sun direction (zenith 30 deg) from z = 3.5 m at uniform
  (x, y), with 1 and 2 threads;
- scattered: 1e6 isotropic rays from uniform points in the canopy layer (z in [1, 3] m), with
  1 and 2 threads.

``tfar`` is the distance to the walls of the box [0, 10] x [0, 10] x [0, 3.5] m, as the tracer
passes it. Each figure is the best of a few repeats (other processes on the machine slow some
runs); ``cpu/wall`` (process CPU time over wall time) near the thread count shows the threads
really ran at once (Embree's ray loop releases the GIL), below it that other processes held a
core. Hit fractions are sanity figures: rays stop at the walls (no periodic re-entry here), so
the sun's is below the Beer's-law value 1 - exp(-G LAI / cos 30 deg) = 0.439.

    python benchmarks/embree_rays.py [--rays 1000000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from importlib.metadata import version

import numpy as np

import canopyrt
from canopyrt.geometry import build_geometry
from canopyrt.trace.embree import EmbreeScene

PLOT = 10.0
Z_TOP = 3.5


def scene_dict() -> dict:
    # every leaf shape has area pi size^2: 1e5 leaves of that area on 100 m^2 give LAI 1
    size = float(np.sqrt(PLOT * PLOT / (1e5 * np.pi)))
    return {
        "name": "embree-benchmark",
        "plot": {"size": [PLOT, PLOT]},
        "spectral": {"bands": [550.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": [0.1], "transmittance": [0.05]},
                      "soil": {"kind": "lambertian", "reflectance": [0.1]}},
        "canopy": [{"kind": "random_leaves", "name": "leaves", "lai": 1.0, "shape": "square", "size": size,
                    "height": [1.0, 3.0], "lad": "spherical", "material": "leaf", "seed": 1}],
        "ground": {"material": "soil"},
        "illumination": {"sun_zenith": 30.0, "sun_azimuth": 180.0},
    }


def box_distance(origins: np.ndarray, directions: np.ndarray, lo, hi) -> np.ndarray:
    """Distance (m) along each ray from a point inside the box [lo, hi] to its walls."""
    with np.errstate(divide="ignore"):
        inv = 1.0 / directions
    wall = np.where(directions > 0, np.asarray(hi), np.asarray(lo))
    t = np.where(directions != 0, (wall - origins) * inv, np.inf)
    return np.maximum(t.min(axis=1), 0.0)


def timed(fn, repeats: int):
    """Best wall time (s) of ``repeats`` calls, and the process CPU time (all threads) of that
    call."""
    best = (np.inf, 0.0)
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        w, c = time.perf_counter() - w0, time.process_time() - c0
        if w < best[0]:
            best = (w, c)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    n, rep = args.rays, args.repeats

    from canopyrt.results.provenance import cpu_model
    print(f"machine: {platform.platform()}, {cpu_model()}, "
          f"{os.cpu_count()} cpus (usable: {len(os.sched_getaffinity(0))})")
    print(f"python {platform.python_version()}, numpy {np.__version__}, numba {version('numba')}, "
          f"embreex {version('embreex')}")

    t0 = time.perf_counter()
    scene = canopyrt.load_scene(scene_dict())
    geo = build_geometry(scene)
    t_geo = time.perf_counter() - t0
    print(f"\ngeometry: {geo.entries[0].leaves} leaves, {geo.ntriangles} triangles, LAI {geo.lai():.4f} "
          f"(built in {t_geo:.2f} s)")

    t0 = time.perf_counter()
    es = EmbreeScene(geo.vertices, geo.triangles)
    t_build = time.perf_counter() - t0
    print(f"EmbreeScene: {t_build:.3f} s (copy into Embree {es.build_seconds['mesh']:.3f} s, "
          f"BVH build {es.build_seconds['bvh']:.3f} s)")

    # warm the numba kernels (compiled or loaded from cache on first use)
    w = np.zeros((1, 3))
    es.intersect(w + 1.0, np.array([0.0, 0.0, -1.0]), np.ones(1), np.empty(1, np.int32), np.empty(1))

    rng = np.random.default_rng(1)
    lo, hi = np.zeros(3), np.array([PLOT, PLOT, Z_TOP])
    prim = np.empty(n, np.int32)
    t = np.empty(n)

    sun = scene.illumination.sun_direction()
    o_sun = np.column_stack([rng.uniform(0, PLOT, n), rng.uniform(0, PLOT, n), np.full(n, Z_TOP)])
    d_sun = np.tile(sun, (n, 1))
    tf_sun = box_distance(o_sun, d_sun, lo, hi)

    o_sc = np.column_stack([rng.uniform(0, PLOT, n), rng.uniform(0, PLOT, n), rng.uniform(1.0, 3.0, n)])
    d_sc = rng.normal(size=(n, 3))
    d_sc /= np.linalg.norm(d_sc, axis=1, keepdims=True)
    tf_sc = box_distance(o_sc, d_sc, lo, hi)

    print(f"\n{n:,} rays, best of {rep}:")
    print(f"load average (1 min) before: {os.getloadavg()[0]:.2f}")
    print(f"{'rays':<34}{'threads':>8}{'Mrays/s':>10}{'cpu/wall':>10}{'hit fraction':>14}")
    cases = [("sun, zenith 30 deg, from z = 3.5", o_sun, d_sun, tf_sun),
             ("isotropic, from inside the layer", o_sc, d_sc, tf_sc)]
    for label, o, d, tf in cases:
        rates = {}
        for threads in (1, 2):
            wall, cpu = timed(lambda: es.intersect(o, d, tf, prim, t, threads=threads), rep)
            rates[threads] = n / wall
            print(f"{label:<34}{threads:>8}{n / wall / 1e6:>10.3f}{cpu / wall:>10.2f}{np.mean(prim >= 0):>14.4f}")
        print(f"{'':<34}{'2 vs 1':>8}{rates[2] / rates[1]:>9.2f}x")
    blocked = np.empty(n, bool)
    for threads in (1, 2):
        wall, cpu = timed(lambda: es.occluded(o_sc, d_sc, tf_sc, blocked, threads=threads), rep)
        print(f"{'isotropic, occluded (any hit)':<34}{threads:>8}{n / wall / 1e6:>10.3f}{cpu / wall:>10.2f}"
              f"{np.mean(blocked):>14.4f}")

    print(f"load average after: {os.getloadavg()[0]:.2f}")

    print("\ncall overhead (isotropic rays, 1 thread):")
    for m in (0, 1, 100, 10_000):
        calls = max(20, min(2000, 200_000 // max(m, 1)))
        o, d, tf = o_sc[:m].copy(), d_sc[:m].copy(), tf_sc[:m].copy()
        p, tt = np.empty(m, np.int32), np.empty(m)
        t0 = time.perf_counter()
        for _ in range(calls):
            es.intersect(o, d, tf, p, tt)
        per_call = (time.perf_counter() - t0) / calls
        print(f"  {m:>6} rays per call: {per_call * 1e6:9.1f} us per call"
              + (f", {per_call / m * 1e6:.3f} us per ray" if m else ""))


if __name__ == "__main__":
    main()
