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
  triangles, LAI 1), the yardstick of the paths/s target, in the same sitting;
* the yardstick's own canopy at forest scale: its 10 x 10 m plot of leaves as one template placed
  ``TILES`` x ``TILES`` times on a grid, turned by multiples of 90 deg (1.02e9 instanced
  triangles on 710 x 710 m): the same canopy as the yardstick, so its paths/s over the
  yardstick's is what instancing at 1e9 triangles costs (:func:`tiled`);
* what the instancing itself costs: ``TWIN_TREES`` trees at the hectare's density (14 x 14 m),
  with the yardstick's optics (:func:`plain`), traced as placed instances and as the same trees
  expanded into explicit triangles (every placement's triangles moved by hand, one mesh): queries
  per second, build, memory, and the canopy absorption both give.

Targets (issue "Forest-scale scenes"): 1e9 instanced triangles traced in <= 4 GB peak memory with
a build of <= 60 s on 2 cores (the forest's largest point); paths/s at 1e9 instanced triangles
>= 50 % of the 200k-triangle trace benchmark's (the tiled yardstick: the same canopy; the
forest's ratio is printed too, its canopy being another).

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
TWIN_TREES = 10
TILES = 71
TARGET_MEMORY_GB = 4.0
TARGET_BUILD_S = 60.0
TARGET_SHARE = 0.5


def plot_side(trees: int, density: bool = False) -> float:
    """The hectare for up to 500 trees; beyond (or always, with ``density``), the area that
    keeps the hectare's density."""
    return 100.0 if trees <= 500 and not density else 100.0 * (trees / 500.0) ** 0.5


def forest_scene(trees: int, folder: str, density: bool = False) -> dict:
    """The shipped scene with ``trees`` placements written into ``folder`` (:func:`plot_side`)."""
    sys.path.insert(0, os.path.join(ROOT, "scenes"))
    import make_forest_hectare as M

    side = plot_side(trees, density)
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
    d.pop("variants", None)
    return d


def tiled(tiles: int, folder: str) -> dict:
    """The yardstick's canopy placed ``tiles`` x ``tiles`` times: its 10 x 10 m plot of leaves
    (cut at the plot's walls, as the yardstick holds it) as a template centred on the origin, on
    a grid of ``10 tiles`` m, each copy turned by a multiple of 90 deg (so the copies still tile
    the plane exactly): the yardstick's canopy, instanced."""
    from canopyrt.config import load_scene
    from canopyrt.geometry import build_geometry
    from canopyrt.geometry.mesh import write_mesh

    sys.path.insert(0, HERE)
    from trace_throughput import PLOT, scene_dict

    d = scene_dict()
    geo = build_geometry(load_scene(d))
    path = os.path.join(folder, "tile.ply")
    write_mesh(path, geo.vertices - [PLOT / 2, PLOT / 2, 0.0], geo.triangles)
    rows = os.path.join(folder, "tiles.csv")
    with open(rows, "w") as f:
        f.write("x,y,rotation\n")
        for i in range(tiles):
            for j in range(tiles):
                f.write(f"{(i + 0.5) * PLOT:g},{(j + 0.5) * PLOT:g},{90 * ((i + 2 * j) % 4)}\n")
    d["plot"] = {"size": [tiles * PLOT, tiles * PLOT]}
    d["canopy"] = [{"kind": "instances", "name": "tiles", "template": path, "material": "leaf", "placements": rows}]
    return d


def expanded(d: dict, folder: str) -> dict:
    """The scene with every placed tree written out as explicit triangles
    (:meth:`~canopyrt.geometry.Geometry.expanded`: one PLY mesh, the leaves and trunks in one
    material): the instances' twin."""
    from canopyrt.config import load_scene
    from canopyrt.geometry import build_geometry
    from canopyrt.geometry.mesh import write_mesh

    out = build_geometry(load_scene(d, base_dir=ROOT)).expanded()
    path = os.path.join(folder, "expanded.ply")
    write_mesh(path, out.vertices, out.triangles)
    return dict(d, canopy=[{"kind": "mesh", "name": "stand", "path": path, "material": "leaf"}])


def child(kind: str, trees: int, photons: int) -> None:
    """One point, in this process; prints one JSON line."""
    import canopyrt
    from canopyrt.config import load_scene
    from canopyrt.trace.workspace import Workspace

    with tempfile.TemporaryDirectory() as tmp:
        if kind == "tiled":
            d = tiled(trees, tmp)
        elif kind in ("forest", "plain", "expanded"):
            d = forest_scene(trees, tmp, density=kind != "forest")
            if kind != "forest":
                d = plain(d)
            if kind == "expanded":
                d = expanded(d, tmp)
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
                      "queries_per_path": float(ds.attrs["rays_embree_queries"]) / photons,
                      "canopy": float(ds.canopy_absorption.values[0])}))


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
    tile = run_child("tiled", TILES, 2 * a.photons)
    print(f"\nthe yardstick's canopy placed {TILES} x {TILES} times ({TILES * 10} x {TILES * 10} m): "
          f"{tile['instanced']:,} instanced triangles ({tile['resident']:,} held), build "
          f"{tile['geometry_s'] + tile['embree_s']:.1f} s, peak {tile['peak_mb']:.0f} MB, {tile['paths_s']:,.0f} paths/s "
          f"({100 * tile['paths_s'] / ref['paths_s']:.0f} % of the yardstick's), {tile['queries_s'] / 1e6:.2f} M queries/s, "
          f"canopy absorption {tile['canopy']:.5f} (yardstick {ref['canopy']:.5f}); {load()}")
    twin = {k: run_child(k, TWIN_TREES, a.photons) for k in ("plain", "expanded")}
    print(f"\nthe instances' cost: {TWIN_TREES} trees on {plot_side(TWIN_TREES, True):.1f} m, the yardstick's optics")
    print(f"   {'as':10s} {'triangles':>11s} {'build s':>8s} {'peak MB':>8s} {'paths/s':>9s} {'Mq/s':>6s} "
          f"{'canopy absorption':>18s}")
    for k, r in twin.items():
        print(f"   {'instances' if k == 'plain' else 'explicit':10s} {r['instanced']:>11,} "
              f"{r['geometry_s'] + r['embree_s']:>8.1f} {r['peak_mb']:>8.0f} {r['paths_s']:>9,.0f} "
              f"{r['queries_s'] / 1e6:>6.2f} {r['canopy']:>18.5f}")
    print(load())
    figure("forest: queries/s through instances over the same trees as explicit triangles",
           100 * twin["plain"]["queries_s"] / twin["expanded"]["queries_s"], "%")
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
        figure(f"forest: paths/s at {r['instanced']:.2g} instanced triangles over the yardstick's (another canopy)",
               100 * r["paths_s"] / ref["paths_s"], "%",
               note=f"queries/s {100 * r['queries_s'] / ref['queries_s']:.0f} % of the yardstick's")
    else:
        print("no forest point reached 1e9 instanced triangles: its targets are not measured")
    figure(f"forest: paths/s of the yardstick's canopy at {tile['instanced']:.2g} instanced triangles over the "
           "yardstick's", 100 * tile["paths_s"] / ref["paths_s"], "%", 100 * TARGET_SHARE, ">=")


if __name__ == "__main__":
    main()
