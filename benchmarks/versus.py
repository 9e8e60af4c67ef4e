"""This checkout's tracer against another checkout's, in alternating fresh processes (prints
figures, asserts nothing).

The machines drift by 10-40 % within an hour, so a speed-up is only the ratio of runs made in
turn: A (this checkout), B (the other), A, B, ... each in a fresh Python process with its own
``PYTHONPATH``, the ratio taken pair by pair. Two cases, each from the checkout's own benchmark
scripts (so a scene means what it meant in that commit):

* ``trace``: ``trace_throughput.scene_dict()``, ``--photons`` photons (default 1e6) on 2
  threads: complete photon paths/s, and the canopy absorption;
* ``brf``: ``peel_throughput.scene`` with a default ``brf`` sensor (62 views), ``--brf-photons``
  (default 50,000): photons/s, and one BRF value.

Each process first runs a small warm-up of the same scene (numba's cache is the checkout's
own: make a first call of each case in both checkouts beforehand, or the first pair pays for
compilation; ``--warmup`` does it). The results show whether the two engines give the same
numbers: bitwise equal, or by how much they differ.

    git worktree add /tmp/before <commit>        # or git clone . /tmp/before && git -C /tmp/before checkout <commit>
    python3 benchmarks/versus.py /tmp/before [--pairs 6] [--cases trace brf] [--warmup]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

CHILD = r"""
import copy, json, sys
sys.path.insert(0, {bench!r})
import canopyrt
case, n = {case!r}, {n}
if case == "trace":
    import trace_throughput as T
    d = T.scene_dict()
    canopyrt.run(copy.deepcopy(d), photons=65536, seed=1, threads=2, progress=False)
    ds = canopyrt.run(d, photons=n, seed=1, threads=2, progress=False)
    value = float(ds["canopy_absorption"].values.ravel()[0])
else:
    import peel_throughput as P
    d = P.scene([{{"kind": "brf", "name": "brf"}}], n)
    w = copy.deepcopy(d); w["simulation"]["photons"] = 2000
    canopyrt.run(w, progress=False, threads=2)
    ds = canopyrt.run(d, progress=False, threads=2)
    name = [k for k in ds.data_vars if k.startswith("brf")][0]
    value = float(ds[name].values.ravel()[ds[name].size // 2])
print(json.dumps({{"rate": n / ds.attrs["elapsed_s"], "value": value}}))
"""


def one(checkout: str, case: str, n: int) -> dict:
    env = {**os.environ, "PYTHONPATH": checkout}
    code = CHILD.format(bench=os.path.join(checkout, "benchmarks"), case=case, n=n)
    # run from the checkout: ``python -c`` puts the working directory first on sys.path
    p = subprocess.run([sys.executable, "-c", code], env=env, cwd=checkout, capture_output=True, text=True,
                       check=False)
    if p.returncode != 0:
        raise SystemExit(f"{case} in {checkout} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    sys.path.insert(0, HERE)
    from canopyrt.results.provenance import machine_description
    from figures import figure

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the other checkout (B)")
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--cases", nargs="+", choices=("trace", "brf"), default=["trace", "brf"])
    ap.add_argument("--photons", type=int, default=1_000_000)
    ap.add_argument("--brf-photons", type=int, default=50_000)
    ap.add_argument("--warmup", action="store_true", help="one unpaired run of each case in each checkout first")
    args = ap.parse_args(argv)
    other = os.path.abspath(args.other)
    if not os.path.isdir(os.path.join(other, "canopyrt")):
        raise SystemExit(f"{other} is not a canopyrt checkout (no canopyrt/ in it)")

    def rev(path):
        p = subprocess.run(["git", "-C", path, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
        return p.stdout.strip() or "?"

    print(f"machine: {machine_description()}")
    print(f"command: python3 benchmarks/versus.py {' '.join(sys.argv[1:])}".rstrip())
    print(f"A: {ROOT} ({rev(ROOT)}); B: {other} ({rev(other)})")
    for case in args.cases:
        n = args.photons if case == "trace" else args.brf_photons
        if args.warmup:
            one(ROOT, case, 2000), one(other, case, 2000)
        rows = [(one(ROOT, case, n), one(other, case, n)) for _ in range(args.pairs)]
        ratios = np.array([a["rate"] / b["rate"] for a, b in rows])
        unit = "paths/s" if case == "trace" else "photons/s"
        print(f"\n{case}: {n:,} photons, {args.pairs} pairs")
        print(f"   {'pair':>5}{'A ' + unit:>16}{'B ' + unit:>16}{'A/B':>8}")
        for k, (a, b) in enumerate(rows):
            print(f"   {k + 1:>5}{a['rate']:>16,.0f}{b['rate']:>16,.0f}{a['rate'] / b['rate']:>8.3f}")
        va, vb = rows[0][0]["value"], rows[0][1]["value"]
        if any(r[0]["value"] != va or r[1]["value"] != vb for r in rows):
            print("   (a checkout's result changed between its runs: the seed no longer fixes it)")
        same = "bitwise equal" if va == vb else f"differ by {abs(va - vb) / abs(vb):.2e} (relative)"
        print(f"   median A/B {np.median(ratios):.3f} (range {ratios.min():.3f}-{ratios.max():.3f}); "
              f"result {va!r} (A) and {vb!r} (B): {same}")
        figure(f"versus: {case} A/B, median of pairs", float(np.median(ratios)), "1")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
