"""What peel-off sensors cost: photon paths/s and shadow rays/s with BRF views and a lidar
(prints figures, asserts nothing).

Scene: the quick-start canopy (5 x 5 m plot, LAI 2 of 5 cm random disks, spherical leaf
angles, bi-Lambertian leaves, two bands), sun at 30 deg, no diffuse light. Cases, each traced
twice after a warm-up run (which compiles or loads the numba kernels), best time kept:

1. no peel-off sensor (the plain tracer);
2. a ``brf`` sensor with 1 view (nadir);
3. a ``brf`` sensor with the default principal and orthogonal planes (62 views);
4. a ``lidar`` (one nadir pulse from 500 m, 0.5 mrad, only laser photons).

For each: photons/s and, with peel-off, scattering events per photon and shadow rays per
second (events x views; for the lidar, the events, of which the field-of-view test keeps only
those the receiver sees).

    python3 benchmarks/peel_throughput.py [--photons 200000] [--threads 2]
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def scene(sensors, photons):
    import tomllib
    with open(os.path.join(HERE, "..", "scenes", "quickstart.toml"), "rb") as fh:
        d = tomllib.load(fh)
    d["illumination"]["diffuse_fraction"] = 0.0
    d["sensors"] = sensors
    d["simulation"]["photons"] = photons
    return d


def main(argv=None) -> int:
    import canopyrt
    from canopyrt.commands import count_type
    from canopyrt.results.provenance import machine_description
    from figures import figure

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=count_type(1), default=200_000)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    args = ap.parse_args(argv)
    n = args.photons
    lidar = {"kind": "lidar", "name": "als", "position": [2.5, 2.5, 500.0], "wavelengths": [865.0],
             "photons": n, "fov": 2e-3}
    cases = [("no peel-off", [], n),
             ("brf, 1 view", [{"kind": "brf", "name": "brf", "views": [[0.0, 0.0]]}], n),
             ("brf, 62 views", [{"kind": "brf", "name": "brf"}], n),
             ("lidar, 1 pulse", [lidar], 0)]
    print(f"machine: {machine_description()}; {args.threads} thread(s); {n:,} photons per case")
    print(f"command: python3 benchmarks/peel_throughput.py {' '.join(sys.argv[1:])}".rstrip())
    print(f"{'case':18s} {'photons/s':>12s} {'shadow rays/s':>14s} {'events/photon':>14s}")
    for label, sensors, photons in cases:
        d = scene(copy.deepcopy(sensors), photons)
        warm = copy.deepcopy(d)            # a small run: the lidar takes its count from the sensor
        for s in warm["sensors"]:
            if s["kind"] == "lidar":
                s["photons"] = min(s["photons"], 2000)
        canopyrt.run(warm, photons=min(photons, 2000) if photons else 0, progress=False, threads=args.threads)
        best = None
        for _ in range(2):
            t0 = time.perf_counter()
            ds = canopyrt.run(d, progress=False, threads=args.threads)
            dt = time.perf_counter() - t0
            best = dt if best is None or dt < best else best
        if photons:
            events = ds.attrs.get("rays_peel_off_events", 0)
            views = ds.sizes.get("brf_view", 0)
            rays = events * views
        else:
            events = ds.attrs["lidar_als_rays_peel_off_events"]
            rays = events
        traced = photons or n
        print(f"{label:18s} {traced / best:12,.0f} {rays / best:14,.0f} {events / traced:14.2f}")
        figure(f"peel-off: {label}, photons/s", traced / best, "photons/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
