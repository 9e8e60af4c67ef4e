"""Forest-scale scenes through instances: build time, peak memory and photon paths/s against the
number of instanced triangles (prints figures, asserts nothing).

Scenes: ``scenes/forest_hectare.toml`` (three procedural tree templates, 1.47 million triangles
held once) with its placements written by ``scenes/make_forest_hectare.py`` for a range of tree
counts: 5, 50 and 500 trees on the hectare (the shipped scene is the 500), and 5,000 trees on
316 x 316 m (ten times the area at the same density: about 2e9 instanced triangles; the
understory map keeps its 50 x 50 cells, larger). Each point
runs in a fresh process (so its peak memory is its own) on 2 threads:

* build: the geometry (the templates' leaves, the placements) and the Embree scene (each
  template's BVH once, every placement's periodic copies as instances), s;
* peak resident memory of the whole process, MB;
* ``TRACE_PHOTONS`` photons of the scene as shipped (fitted leaves, sky, the understory map and
  the per-tree tallies): complete paths/s, and Embree queries per second (paths/s depends on how
  many bounces a path takes, which the canopy sets; queries/s is the engine's speed);
* the same for the 200,000-triangle scene of ``benchmarks/trace_throughput.py`` (explicit
  triangles, LAI 1), the yardstick of the paths/s target, in the same sitting.

Targets (issue "Forest-scale scenes"): 1e9 instanced triangles traced in <= 4 GB peak memory with
a build of <= 60 s on 2 cores; paths/s at 1e9 instanced triangles >= 50 % of the 200k-triangle
trace benchmark's.

    python3 benchmarks/forest_scale.py [--photons N] [--points 5,50,500,5000]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tomllib

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SCENE = os.path.join(ROOT, "scenes", "forest_hectare.toml")
TRACE_PHOTONS = 500_000
POINTS = (5, 50, 500, 5000)
"""Tree counts; the hectare's density (500 trees per 100 x 100 m) sets the plot above 500."""
TARGET_MEMORY_GB = 4.0
TARGET_BUILD_S = 60.0
TARGET_SHARE = 0.5


def plot_side(trees: int) -> float:
    """The hectare for up to 500 trees; beyond, the area that keeps the hectare's density."""
    return 100.0 if trees <= 500 else 100.0 * (trees / 500.0) ** 0.5


def forest_scene(trees: int, folder: str) -> dict:
    """The shipped scene with ``trees`` placements written into ``folder``."""
    sys.path.insert(0, os.path.join(ROOT, "scenes"))
    import make_forest_hectare as M

    side = plot_side(trees)
    M.main(["--trees", str(trees), "--size", f"{side:.6g}", "--out", folder, "--prefix", "bench", "--force"])
    with open(SCENE, "rb") as f:
        d = tomllib.load(f)
    d["plot"]["size"] = [side, side]
    for sensor in d.get("sensors", []):      # the understory map keeps its 50 x 50 cells
        if sensor["kind"] == "ground_map":
            sensor["cell"] = sensor["cell"] * side / 100.0
    for e in d["canopy"]:
        e["placements"] = os.path.join(folder, f"bench_{e['name']}.csv")
    return d


def plain(d: dict) -> dict:
    """The stand with the yardstick's optics and outputs: every leaf bi-Lambertian with
    reflectance = transmittance = 0.45, soil 0.2, one band, sun only at 30 deg, no sensors and no
    per-tree tallies: what differs from the yardstick is then the geometry alone."""
    d = dict(d)
    d["spectral"] = {"bands": [550.0]}
    d["materials"] = {"leaf": {"kind": "lambertian", "reflectance": 0.45, "transmittance": 0.45},
                      "bark": {"kind": "lambertian", "reflectance": 0.45, "transmittance": 0.45},
                      "soil": {"kind": "lambertian", "reflectance": 0.2}}
    for e in d["canopy"]:
        e["template"] = dict(e["template"], material="leaf", trunk_material="bark")
    d["illumination"] = {"sun_zenith": 30.0, "sun_azimuth": 180.0, "diffuse_fraction": 0.0}
    d["sensors"] = []
    d["simulation"] = {k: v for k, v in d["simulation"].items() if k != "absorption_by"}
    return d


def child(kind: str, trees: int, photons: int) -> None:
    """One point, in this process; prints one JSON line."""
    import canopyrt
    from canopyrt.config import load_scene
    from canopyrt.trace.workspace import Workspace

    with tempfile.TemporaryDirectory() as tmp:
        if kind in ("forest", "plain"):
            d = forest_scene(trees, tmp)
            if kind == "plain":
                d = plain(d)
        else:
            sys.path.insert(0, HERE)
            from trace_throughput import scene_dict
            d = scene_dict()
        scene = load_scene(d, base_dir=ROOT)
        ws = Workspace()
        t0 = time.perf_counter()
        geo = ws.geometry(scene)
        t1 = time.perf_counter()
        ws.embree(scene, geo)
        t2 = time.perf_counter()
        canopyrt.run(scene, photons=4096, threads=2, progress=False, workspace=ws)   # compile / load kernels
        ds = canopyrt.run(scene, photons=photons, threads=2, progress=False, workspace=ws)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    el = float(ds.attrs["elapsed_s"])
    print(json.dumps({"kind": kind, "trees": trees, "instanced": geo.instanced_triangles + geo.ntriangles,
                      "resident": geo.resident_triangles, "lai": geo.lai(), "geometry_s": t1 - t0,
                      "embree_s": t2 - t1, "peak_mb": rss, "paths_s": photons / el,
                      "queries_s": float(ds.attrs["rays_embree_queries"]) / el,
                      "queries_per_path": float(ds.attrs["rays_embree_queries"]) / photons}))


def run_child(kind: str, trees: int, photons: int) -> dict:
    p = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", kind, str(trees), str(photons)],
                       capture_output=True, text=True, check=False, cwd=ROOT)
    if p.returncode != 0:
        raise RuntimeError(f"the {kind} point with {trees} trees failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    sys.path.insert(0, HERE)
    from figures import figure
    from trace_throughput import load, machine_lines

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=TRACE_PHOTONS)
    ap.add_argument("--points", default=",".join(map(str, POINTS)), help="tree counts, comma-separated")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        child(a.child[0], int(a.child[1]), int(a.child[2]))
        return
    print(__doc__.split("\n\n")[0])
    for line in machine_lines():
        print(line)
    print(load())
    ref = run_child("reference", 0, 2 * a.photons)
    print(f"\nyardstick: the trace benchmark's scene, {ref['resident']:,} triangles, LAI {ref['lai']:.2f}: "
          f"{ref['paths_s']:,.0f} paths/s, {ref['queries_s'] / 1e6:.2f} M queries/s "
          f"({ref['queries_per_path']:.2f} per path); {load()}")
    print(f"\n{'trees':>6} {'plot m':>7} {'instanced':>14} {'resident':>10} {'LAI':>5} {'build s':>8} "
          f"{'(geometry':>9} {'Embree)':>8} {'peak MB':>8} {'paths/s':>9} {'Mq/s':>6} {'q/path':>6} "
          f"{'paths/s vs yardstick':>21}")
    rows = []
    for trees in (int(x) for x in a.points.split(",")):
        r = run_child("forest", trees, a.photons)
        rows.append(r)
        build = r["geometry_s"] + r["embree_s"]
        print(f"{trees:>6} {plot_side(trees):>7.1f} {r['instanced']:>14,} {r['resident']:>10,} {r['lai']:>5.2f} "
              f"{build:>8.1f} {r['geometry_s']:>9.1f} {r['embree_s']:>8.1f} {r['peak_mb']:>8.0f} "
              f"{r['paths_s']:>9,.0f} {r['queries_s'] / 1e6:>6.2f} {r['queries_per_path']:>6.2f} "
              f"{100 * r['paths_s'] / ref['paths_s']:>20.0f}%", flush=True)
    print(load())
    big = [r for r in rows if r["instanced"] >= 1e9]
    figure("forest: yardstick paths/s (200k-triangle trace scene), 2 threads", ref["paths_s"], "paths/s")
    for r in rows:
        figure(f"forest: paths/s at {r['instanced']:.2g} instanced triangles", r["paths_s"], "paths/s")
    if big:
        r = big[0]
        figure(f"forest: peak memory at {r['instanced']:.2g} instanced triangles", r["peak_mb"] / 1024, "GB",
               TARGET_MEMORY_GB, "<=")
        figure(f"forest: build at {r['instanced']:.2g} instanced triangles", r["geometry_s"] + r["embree_s"], "s",
               TARGET_BUILD_S, "<=")
        figure(f"forest: paths/s at {r['instanced']:.2g} instanced triangles over the yardstick's",
               100 * r["paths_s"] / ref["paths_s"], "%", 100 * TARGET_SHARE, ">=",
               note=f"queries/s {100 * r['queries_s'] / ref['queries_s']:.0f} % of the yardstick's")
    else:
        print("no point reached 1e9 instanced triangles: the targets are not measured")


if __name__ == "__main__":
    main()
