"""How the tracer scales: wall time and peak memory against the photon count, and cost per
photon against the triangle count (prints figures, asserts nothing).

1. Photons: the benchmark canopy of ``trace_throughput.py`` (100,000 square leaves, LAI 1) traced
   with 1e5, 1e6 and 1e7 photons on 2 threads, each in a fresh process, the faster of two
   (runs on a shared machine vary by 10-20 %; peak resident memory by ``ru_maxrss``).
   Targets: time linear in the photon count (time per photon at 1e7 within 20 % of that at
   1e6) and memory flat (peak at 1e7 within 10 % of that at 1e6).
2. Triangles: the same canopy (LAI 1 on 10 x 10 m, z 1-3 m) made of 1e3, 1e4, 1e5 and 1e6
   square leaves (2e3 to 2e6 triangles; the leaves shrink so the LAI stays 1, so every photon
   meets the same number of leaves on average), 2e5 photons each on 2 threads after a warm-up.
   Target: the cost per photon grows no faster than the logarithm of the triangle count
   (``cost(T) / cost(2e3) <= ln T / ln 2e3`` for every T).

    python3 benchmarks/scaling.py [--quick]     # --quick: 1e6 and 3e6 photons, leaves up to 1e5
"""

from __future__ import annotations

import argparse
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def main(argv=None) -> int:
    import trace_throughput as tt
    from figures import figure

    import canopyrt
    from canopyrt.config import load_scene
    from canopyrt.geometry import build_geometry
    from canopyrt.results.provenance import machine_description

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    print(f"machine: {machine_description()}")
    print(f"command: python3 benchmarks/scaling.py {' '.join(sys.argv[1:])}".rstrip())
    print(tt.load())

    counts = (1_000_000, 3_000_000) if args.quick else (100_000, 1_000_000, 10_000_000)
    print("\n1. photons (fresh process each, 2 threads, best of 2 processes)")
    print(f"   {'photons':>12}{'trace s':>10}{'us/photon':>11}{'peak RSS MB':>13}")
    rows = []
    for n in counts:
        r = min((tt.run_child(n) for _ in range(2)), key=lambda x: x["elapsed_s"])   # the machine's noise
        rows.append(r)
        print(f"   {n:>12,}{r['elapsed_s']:>10.2f}{1e6 * r['elapsed_s'] / n:>11.3f}{r['maxrss_mb']:>13.1f}")
    a, b = rows[-2], rows[-1]
    per = (b["elapsed_s"] / b["photons"]) / (a["elapsed_s"] / a["photons"])
    mem = b["maxrss_mb"] / a["maxrss_mb"]
    label = f"{tt.exp10(b['photons'])} vs {tt.exp10(a['photons'])}"
    figure(f"scaling: time per photon, {label} (linear time)", 100 * abs(per - 1), "% change", 20.0, "<=")
    figure(f"scaling: peak memory, {label} (flat memory)", 100 * abs(mem - 1), "% change", 10.0, "<=")

    leaves = (1_000, 10_000, 100_000) if args.quick else (1_000, 10_000, 100_000, 1_000_000)
    print(f"\n2. triangles (LAI 1 whatever the leaf count; 200,000 photons, 2 threads; {tt.load()})")
    print(f"   {'leaves':>10}{'triangles':>12}{'us/photon':>11}{'ratio':>8}{'ln T / ln T0':>14}")
    base = None
    worst = 0.0
    for nl in leaves:
        d = tt.scene_dict(nl)
        canopyrt.run(d, photons=5_000, seed=1, threads=2, progress=False)          # build + warm-up
        best = min(canopyrt.run(d, photons=200_000, seed=1, threads=2, progress=False).attrs["elapsed_s"]
                   for _ in range(2))
        ntri = build_geometry(load_scene(d)).ntriangles
        cost = best / 200_000
        if base is None:
            base = (cost, ntri)
        ratio = cost / base[0]
        bound = math.log(ntri) / math.log(base[1])
        worst = max(worst, ratio / bound)
        print(f"   {nl:>10,}{ntri:>12,}{1e6 * cost:>11.3f}{ratio:>8.2f}{bound:>14.2f}")
    figure("scaling: cost per photon over the log bound, worst triangle count", worst, "ratio", 1.0, "<=",
           note=f"{leaves[0]:,} to {leaves[-1]:,} leaves")
    print(f"\n{tt.load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
