"""How well a pilot predicts a run's wall time (``canopyrt experiment --check``,
:mod:`canopyrt.trace.pilot`); prints figures, asserts nothing.

For each scene: the pilot's estimate for a run of ``--photons`` sun and sky photons (and the
scene's lidar pulses), then that run, timed around ``canopyrt.run`` in the same process. Printed:
predicted and measured tracing time and wall time, and their ratios (the pilot's wall time
includes compiling the kernels when the cache is cold; the run, in a fresh workspace, builds the
canopy again). Scenes: the quick start (shipped), the maple stand (shipped, 1.9 M triangles) and
a lidar scan over the quick-start canopy (16 pulses x 20,000 photons).

    python3 benchmarks/pilot_estimate.py [--photons 2000000] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import time
import tomllib
import warnings

HERE = os.path.dirname(os.path.abspath(__file__))
SCENES = os.path.join(HERE, "..", "scenes")


def lidar_scan():
    with open(os.path.join(SCENES, "quickstart.toml"), "rb") as fh:
        d = tomllib.load(fh)
    d["sensors"] = [{"kind": "lidar", "name": "als", "position": [0.5, 2.5, 500.0], "wavelengths": [865.0],
                     "photons": 20_000, "divergence": 2e-3, "fov": 4e-3,
                     "scan": {"kind": "line", "end": [4.5, 2.5, 500.0], "count": 16}}]
    d["simulation"]["photons"] = 0
    return d


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=float, default=2e6)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    import canopyrt
    from canopyrt.config import load_scene
    from canopyrt.trace.pilot import estimate
    from canopyrt.trace.workspace import Workspace

    cases = [("quickstart", os.path.join(SCENES, "quickstart.toml"), int(args.photons)),
             ("maple_stand", os.path.join(SCENES, "maple_stand.toml"), int(args.photons)),
             ("lidar scan (16 x 20,000)", lidar_scan(), 0)]
    print(f"{'scene':28s} {'tracing: predicted':>19s} {'measured':>9s} {'ratio':>6s}   "
          f"{'wall: predicted':>16s} {'measured':>9s} {'ratio':>6s}   pilot")
    for name, source, photons in cases:
        scene = load_scene(source, base_dir=SCENES) if isinstance(source, dict) else load_scene(source)
        e = estimate(scene, photons, threads=args.threads, workspace=Workspace())
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # a fresh workspace: the run builds, as a first case would
            ds = canopyrt.run(scene, photons=photons, threads=args.threads, progress=False, workspace=Workspace())
        wall = time.perf_counter() - t0
        traced = (float(ds.attrs.get("elapsed_s", 0.0)) if photons else 0.0) + sum(
            float(v) for k, v in ds.attrs.items() if k.startswith("lidar_") and k.endswith("_elapsed_s"))
        predicted = e.total_s - e.setup_s
        print(f"{name:28s} {predicted:18.1f}s {traced:8.1f}s {predicted / traced:6.2f}   "
              f"{e.total_s:15.1f}s {wall:8.1f}s {e.total_s / wall:6.2f}   {e.pilot_s:.1f} s")


if __name__ == "__main__":
    main()
