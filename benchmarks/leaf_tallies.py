"""What per-leaf tallies cost: the maple stand traced with its absorption split by group (as
shipped) and by leaf, in turn, in one process (prints figures, asserts nothing).

Scene: ``scenes/maple_stand.toml`` (four maples, fitted leaves, 15 PAR bands, 2e6 triangles),
``PHOTONS`` photons on 2 threads, the geometry and Embree scene built once and shared; the two
splits run alternately ``PAIRS`` times after a warm-up of each, and the ratio of their paths/s is
taken pair by pair (the machine's speed drifts). Also printed: the leaves, and the memory the
per-leaf sums take per leaf (``canopyrt.tally.elements.ElementSums``) and the elements'
description (``canopyrt.trace.elements.ElementTable``).

Target (issue "Light for plant models"): per-leaf tallies at most 15 % slower than none.

    python3 benchmarks/leaf_tallies.py [--photons N] [--pairs K]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
PHOTONS = 1_000_000
PAIRS = 3
TARGET = 0.15


def main(argv=None) -> None:
    sys.path.insert(0, HERE)
    import canopyrt
    from canopyrt.config import load_scene
    from canopyrt.tally.elements import ElementSums
    from canopyrt.trace.workspace import Workspace
    from figures import figure
    from trace_throughput import load, machine_lines

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=PHOTONS)
    ap.add_argument("--pairs", type=int, default=PAIRS)
    a = ap.parse_args(argv)
    print(__doc__.split("\n\n")[0])
    for line in machine_lines():
        print(line)
    path = os.path.join(ROOT, "scenes", "maple_stand.toml")
    base = load_scene(path)
    d = dict(base.config)
    d["simulation"] = dict(d["simulation"], absorption_by="leaf")
    leafy = load_scene(d, base_dir=os.path.dirname(path))
    ws = Workspace()
    t0 = time.perf_counter()
    for sc in (base, leafy):             # build, compile, warm up
        canopyrt.run(sc, photons=32_768, threads=2, progress=False, workspace=ws)
    print(f"built and warmed up in {time.perf_counter() - t0:.1f} s; {load()}")
    rates = {"group": [], "leaf": []}
    last = None
    for _ in range(a.pairs):
        for name, sc in (("group", base), ("leaf", leafy)):
            ds = canopyrt.run(sc, photons=a.photons, threads=2, progress=False, workspace=ws)
            rates[name].append(a.photons / ds.attrs["elapsed_s"])
            if name == "leaf":
                last = ds
    ratios = [g / lf for g, lf in zip(rates["group"], rates["leaf"])]
    n = last.sizes["element"]
    nb = last.sizes["wavelength"]
    sums = ElementSums.bytes_per_element(nb)
    table = getattr(ws.embree(leafy, ws.geometry(leafy)), "_element_table", (None, None))[1]
    desc = table.element_bytes()
    per_tri = table.of_record.itemsize
    ntri = table.of_record.size
    print(f"\n{n:,} leaves, {nb} bands; {load()}")
    print(f"   {'split':8s} " + " ".join(f"{'run ' + str(k + 1):>10s}" for k in range(a.pairs)) + "   paths/s")
    for name in rates:
        print(f"   {name:8s} " + " ".join(f"{r:>10,.0f}" for r in rates[name]))
    slower = statistics.median(ratios) - 1.0
    print(f"   per-leaf tallies slower by {100 * slower:.1f} % (median of {a.pairs} pairs; "
          f"{', '.join(f'{100 * (r - 1):.1f}' for r in ratios)} %)")
    print(f"   memory per leaf: {sums} bytes of sums ({nb} bands) and {desc} bytes of description, and "
          f"{per_tri} bytes per held triangle of the map from triangles to leaves ({ntri:,} triangles): "
          f"{(n * (sums + desc) + ntri * per_tri) / 1e6:.1f} MB in all here; a million leaves in 30 bands: "
          f"{1e6 * (ElementSums.bytes_per_element(30) + desc) / 1e9:.2f} GB and the map")
    figure("leaf tallies: paths/s cost against none (maple stand)", 100 * slower, "%", 100 * TARGET, "<=")
    figure("leaf tallies: bytes per leaf (sums and description, the map aside)", sums + desc, "B")


if __name__ == "__main__":
    main()
