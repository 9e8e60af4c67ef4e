"""``canopyrt experiment FILE.toml``: run an experiment's variants and sweeps, write the
combined NetCDF and ``report.md``."""

from __future__ import annotations

import shlex
import sys

from . import MAX_THREADS, count_type, duration


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "experiment", help="run variants and sweeps of a scene and compare them",
        description="Run every case of an experiment file (variants x sweep points; cached runs "
                    "are reused, so an interrupted experiment resumes), then write "
                    "<out>/experiment.nc and <out>/report.md with each compared variable, its "
                    "difference to the reference variant and that difference's standard error.")
    p.add_argument("file", help="experiment file (TOML)")
    p.add_argument("-o", "--out", help="output directory (default: <name>_results beside the file)")
    p.add_argument("--threads", type=count_type(1, hi=MAX_THREADS), metavar="N",
                   help="worker threads per run (default: all cores)")
    p.add_argument("--photons", type=count_type(1), metavar="N",
                   help="photons per case, e.g. 1e5, instead of the file's (a quicker, noisier run)")
    p.add_argument("--seed", type=count_type(0), metavar="S", help="the experiment's seed instead of the file's")
    p.add_argument("--check", action="store_true",
                   help="validate every case and list them with an estimate of their time from a short "
                        "pilot of each (at most 65,536 sun photons and one lidar pulse); write nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--force", action="store_true",
                   help="replace an experiment.nc or report.md in the output directory that a "
                        "canopyrt experiment did not write")
    p.set_defaults(_run=run, _prog="canopyrt experiment")


def run(args) -> int:
    from ..experiment import run_experiment

    if args.check:
        return _check(args)
    command = "canopyrt " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["experiment"] \
        else f"canopyrt experiment {args.file}"
    ds = run_experiment(args.file, out_dir=args.out, threads=args.threads, progress=not args.quiet,
                        command=command, force=args.force, photons=args.photons, seed=args.seed)
    out = ds.attrs["output_dir"]
    print(f"{ds.attrs['cases']} cases ({ds.attrs['cases_traced']} traced, {ds.attrs['cases_cached']} "
          f"from the cache); wrote {out}/experiment.nc and {out}/report.md")
    return 0


def _check(args) -> int:
    """List the cases of the experiment with their photons and a pilot's estimate of their time."""
    import os

    from ..experiment.runner import cache_dir_for
    from ..experiment.spec import load_experiment
    import math

    from ..trace.pilot import target_costs
    from ..trace.pilot import pilot as run_pilot
    from ..trace.workspace import Workspace

    exp = load_experiment(args.file, photons=args.photons, seed=args.seed)
    print(f"experiment {exp.name}: {len(exp.cases)} cases, reference {exp.reference!r}, "
          f"compare {', '.join(exp.compare)}")
    cache = cache_dir_for(exp, args.out)
    workspace = Workspace()            # as the run shares builds between cases, so does the pilot
    bar = None
    if not args.quiet:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(exp.cases), desc="pilot", unit="case", leave=False)
    total = setup = pilot = 0.0
    cached = 0
    lines = []
    for c in exp.cases:
        pt = ", ".join(f"{k} = {exp.coordinate(k)[exp.sweep[k].index(v)]}" for k, v in zip(exp.axes, c.point))
        lidar = "".join(f", lidar {x.name} {len(x.pulses):,} pulses x {x.photons:,} photons"
                        for x in c.scene.sensors if x.own_passes)
        head = f"  {c.variant}{'  ' + pt if pt else ''}: {c.photons:,} sun/sky photons{lidar}, seed {c.seed}"
        if os.path.exists(os.path.join(cache, f"{c.key}.nc")):
            cached += 1
            lines.append(f"{head}; cached (read, not traced)")
        else:
            ds, e = run_pilot(c.scene, c.photons, seed=c.seed, threads=args.threads, workspace=workspace)
            seconds, rate = e.total_s, f", {e.sun_rate:,.0f} paths/s" if e.sun_rate > 0 else ""
            if c.scene.simulation.target is not None:
                said = []
                for t in target_costs(c.scene.simulation.target, c.scene, ds, e):
                    if math.isfinite(t.seconds):
                        seconds += t.capped_s() - t.planned_s
                        n = min(t.need, t.cap)
                        said.append(f"about {n:,.0f} photons (the cap {t.cap:,})" if t.source == "sun" else
                                    f"lidar {t.source} about {n:,.0f} photons per pulse (the cap {t.cap:,})")
                rate += f"; its targets at {', '.join(said)}" if said else ""
            total += seconds
            setup += e.setup_s
            pilot += e.pilot_s
            lines.append(f"{head}; about {duration(seconds)}{rate}")
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    print("\n".join(lines))
    print(f"estimated: {duration(total)} for {len(exp.cases) - cached} case(s) to trace"
          + (f" ({cached} cached)" if cached else "")
          + f", of which {duration(setup)} building and compiling; from pilots that took "
            f"{duration(pilot)} on {args.threads or os.cpu_count() or 1} thread(s) of this machine")
    return 0

