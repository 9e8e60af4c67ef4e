"""Does the pilot's estimate hold? Predicted against achieved error and time on shipped scenes.

    python3 experiments/accuracy_cost/estimator.py              # about 10 minutes on 2 cores
    python3 experiments/accuracy_cost/estimator.py --reduced    # the quick-start scene only

For each scene (the shipped quick-start canopy; the shipped maple stand, fitted leaves, 15 PAR
bands) a pilot (``canopyrt.trace.pilot``: 65,536 photons, what ``canopyrt plan --estimate``
runs) predicts, for three outputs and a target relative error each, the photons and the tracing
time that reach it:

* the ground map (``<map>_irradiance_map`` / ``<map>_irradiance``), 3 %: RMS over its cells;
* the absorption profile, 2 %: RMS over its layers;
* the ground irradiance, 0.5 %: a scalar per band.

A run at the predicted photons (whole units of 32,768; another seed) then gives the achieved
error against a reference run of four times the largest prediction (a third seed), measured as
the estimate defines it (``canopyrt.tally.accuracy``: relative, RMS over the cells above 1 % of
the largest, worst band), with the reference's own noise taken out in quadrature. A scalar's
error in one run is one random draw, so for the ground irradiance the achieved error is the
RMS over sixteen runs with different seeds. The tracing time measured is the runs'
``elapsed_s``.

Writes ``estimator.md`` beside this script (the table, the command, the machine).
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import tomllib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SCENES = os.path.join(HERE, "..", "..", "scenes")
UNIT = 32_768
SCALAR_SEEDS = 16


def scenes(reduced: bool):
    out = [("quickstart", os.path.join(SCENES, "quickstart.toml"), "ground_irradiance_map")]
    if not reduced:
        out.append(("maple stand", os.path.join(SCENES, "maple_stand.toml"), "understory_irradiance"))
    return out


def achieved(runs, ref, name):
    """RMS relative error of ``runs`` (one or several results) against ``ref``, over the cells
    above the signal floor, worst band, the reference's noise removed in quadrature."""
    from canopyrt.tally.accuracy import SIGNAL_FLOOR

    worst = 0.0
    r_all = ref[name].transpose("wavelength", ...).values
    se_all = ref[f"{name}_stderr"].transpose("wavelength", ...).values
    for b in range(r_all.shape[0]):
        r, se = r_all[b].ravel(), se_all[b].ravel()
        keep = np.abs(r) > SIGNAL_FLOOR * np.abs(r).max()
        r, se = r[keep], se[keep]
        sq = [np.mean(((ds[name].transpose("wavelength", ...).values[b].ravel()[keep] - r) / r) ** 2)
              for ds in runs]
        noise = np.mean((se / r) ** 2)
        worst = max(worst, math.sqrt(max(float(np.mean(sq)) - noise, 0.0)))
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reduced", action="store_true", help="the quick-start scene only")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=HERE, help="directory of estimator.md (default: beside this script)")
    args = ap.parse_args(argv)
    import canopyrt
    from canopyrt.config import load_scene
    from canopyrt.trace.pilot import output_costs, pilot
    from canopyrt.trace.workspace import Workspace

    rows = []
    started = datetime.datetime.now(datetime.timezone.utc)
    for label, path, map_name in scenes(args.reduced):
        scene = load_scene(path)
        ws = Workspace()
        targets = {map_name: 0.03, "absorption_profile": 0.02, "ground_irradiance": 0.005}
        ds, est = pilot(scene, scene.simulation.photons, seed=101, threads=args.threads, workspace=ws)
        costs = {c.name: c for t in set(targets.values()) for c in output_costs(scene, ds, est, (t,))
                 if c.name in targets and targets[c.name] == t}
        plan = {n: max(1, math.ceil(costs[n].photons[t] / UNIT)) * UNIT for n, t in targets.items()}
        ref_photons = 4 * max(plan.values())
        print(f"{label}: pilot {est.pilot_photons:,} photons at {est.sun_rate:,.0f} paths/s; "
              f"reference {ref_photons:,} photons ...", flush=True)
        ref = canopyrt.run(scene, photons=ref_photons, seed=102, threads=args.threads, progress=False, workspace=ws)
        for name, t in targets.items():
            seeds = range(SCALAR_SEEDS) if name == "ground_irradiance" else range(1)
            runs = [canopyrt.run(scene, photons=plan[name], seed=200 + k, threads=args.threads, progress=False,
                                 workspace=ws) for k in seeds]
            took = float(np.mean([r.attrs["elapsed_s"] for r in runs]))
            got = achieved(runs, ref, name)
            rows.append((label, name, t, plan[name], plan[name] / est.sun_rate, took, got))
            print(f"  {name}: target {100 * t:g} %, {plan[name]:,} photons predicted, achieved "
                  f"{100 * got:.2f} %; tracing predicted {plan[name] / est.sun_rate:.1f} s, took {took:.1f} s",
                  flush=True)
    write_report(args.out, rows, started, args)
    return 0


def write_report(out_dir, rows, started, args) -> None:
    import canopyrt

    cmd = "python3 experiments/accuracy_cost/estimator.py" + (" --reduced" if args.reduced else "")
    lines = ["# Does the pilot's estimate hold?", "",
             "`canopyrt plan scene.toml --estimate` (and `canopyrt experiment --check`) predict, from a "
             "pilot of 65,536 photons, the photons and the time an output needs to reach a relative "
             "error; the Monte Carlo law behind it is that standard errors fall as 1/sqrt(photons). "
             "Here each prediction is run and its achieved error measured against a reference run of "
             "four times the largest prediction (its own noise removed in quadrature; for the ground "
             "irradiance, a scalar, the RMS over sixteen seeds), as the estimate defines the error "
             "(relative, RMS over the cells above 1 % of the largest, worst band).", "",
             f"Produced by `{cmd}` on {platform.machine()} ({os.cpu_count()} cores), "
             f"{started:%Y-%m-%d %H:%M} UTC, canopyrt {canopyrt.__version__}, {args.threads} threads.", "",
             "| scene | output | target | photons predicted | achieved error | achieved / target "
             "| tracing predicted | tracing took |",
             "|---|---|---|---|---|---|---|---|"]
    for label, name, t, n, tp, took, got in rows:
        lines.append(f"| {label} | `{name}` | {100 * t:g} % | {n:,} | {100 * got:.2f} % | {got / t:.2f} "
                     f"| {tp:.1f} s | {took:.1f} s |")
    ratios = [got / t for _, _, t, _, _, _, got in rows]
    lines += ["", f"Achieved over target: {min(ratios):.2f} to {max(ratios):.2f} (1 would be exact; the "
                  "pilot's own standard errors are estimated from 32 blocks of 2,048 photons, about 13 % "
                  "uncertain, which the photons predicted inherit squared)."]
    with open(os.path.join(out_dir, "estimator.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {os.path.join(out_dir, 'estimator.md')}")


if __name__ == "__main__":
    raise SystemExit(main())
