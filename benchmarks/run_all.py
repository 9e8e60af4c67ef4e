"""Run every benchmark script and print one table of their headline figures, each with its
target and whether it is met.

    python3 benchmarks/run_all.py            # everything: about 15 minutes on 2 cores
    python3 benchmarks/run_all.py --quick    # smaller runs (trace memory at 1e7, scaling at 1e6-3e6
                                             # photons and to 1e5 leaves, fewer BSDF samples): ~10 min

Each script runs in its own process, one after the other (so they do not compete for the
cores); its full output goes to ``--logs`` (default ``benchmarks/logs/<script>.log``) and its
``FIGURE`` lines (see ``benchmarks/figures.py``) into the table. A script that fails is listed
with its exit code, and the others still run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPTS = (
    ("bsdf_throughput.py", [], ["--n", "5e5", "--repeats", "3"]),
    ("fit_speed.py", ["--skip-serial"], ["--skip-serial"]),
    ("trace_throughput.py", [], ["--quick"]),
    ("peel_throughput.py", [], ["--photons", "100000"]),
    ("trace_breakdown.py", [], ["--photons", "300000", "--peel-photons", "16384"]),
    ("embree_direct.py", [], []),
    ("scaling.py", [], ["--quick"]),
    ("roulette_efficiency.py", [], ["--photons", "200000"]),
    ("forest_scale.py", [], ["--photons", "200000"]),
    ("leaf_tallies.py", [], ["--photons", "300000", "--pairs", "2"]),
)


def main(argv=None) -> int:
    sys.path.insert(0, HERE)
    from canopyrt.results.provenance import machine_description

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the smaller version of every benchmark")
    ap.add_argument("--logs", default=os.path.join(HERE, "logs"), help="where each script's output goes")
    ap.add_argument("--only", nargs="+", metavar="SCRIPT", help="run only these scripts (file names)")
    args = ap.parse_args(argv)
    os.makedirs(args.logs, exist_ok=True)
    print(f"machine: {machine_description()}")
    print(f"command: python3 benchmarks/run_all.py {' '.join(sys.argv[1:])}".rstrip())
    figures, failed = [], []
    for script, full, quick in SCRIPTS:
        if args.only and script not in args.only:
            continue
        cmd = [sys.executable, os.path.join(HERE, script)] + (quick if args.quick else full)
        log = os.path.join(args.logs, script.replace(".py", ".log"))
        t0 = time.perf_counter()
        print(f"running {script} {' '.join(cmd[2:])} ...", flush=True)
        with open(log, "w", encoding="utf-8") as fh:
            p = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, text=True, check=False)
        dt = time.perf_counter() - t0
        found = []
        with open(log, encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("FIGURE "):
                    found.append({**json.loads(line[len("FIGURE "):]), "script": script})
        print(f"  {dt:,.0f} s, exit code {p.returncode}, {len(found)} figure(s); log {log}")
        if p.returncode != 0:
            failed.append((script, p.returncode))
        figures += found
    print()
    width = max([len(f["name"]) for f in figures] + [20])
    print(f"{'figure':<{width}}  {'value':>14}  {'unit':<10} {'target':>14}  verdict")
    for f in figures:
        target = "" if f["target"] is None else f"{f['op']} {f['target']:,.4g}"
        verdict = "" if f["met"] is None else ("met" if f["met"] else "NOT met")
        print(f"{f['name']:<{width}}  {f['value']:>14,.4g}  {f['unit']:<10} {target:>14}  {verdict}")
    for script, code in failed:
        print(f"{script}: FAILED (exit code {code}); see its log")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
