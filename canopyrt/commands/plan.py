"""``canopyrt plan scene.toml``: validate a scene, build its geometry and print the summary."""

from __future__ import annotations

from . import MAX_THREADS, count_type, duration


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "plan", help="check a scene file and print what it contains",
        description="Validate a scene file, build its canopy and print the summary: LAI achieved "
                    "per canopy entry, leaf and triangle counts, materials, bands, illumination, "
                    "sensors, a memory estimate and the effects the tracer will simulate.")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--variant", help="apply the scene's [variants.NAME] table")
    p.add_argument("--export", metavar="FILE",
                   help="also write the built triangles (wrapped into the plot) to an OBJ or PLY "
                        "file, one group per canopy group")
    p.add_argument("--plot", metavar="PNG",
                   help="draw the scene (top and side views, leaf area density profile, leaf "
                        "angles against the requested distribution) to this image")
    p.add_argument("--allow-big", action="store_true",
                   help="build a scene whose memory estimate exceeds 80 %% of this machine's memory")
    p.add_argument("--estimate", action="store_true",
                   help="also trace a short pilot (at most 65,536 sun photons and one lidar pulse of "
                        "5,000) and print, per output, the photons and time that bring its relative "
                        "standard error to 1 %% and 0.3 %%")
    p.add_argument("--threads", type=count_type(1, hi=MAX_THREADS), metavar="N",
                   help="with --estimate: threads of the pilot (default: all cores)")
    p.set_defaults(_run=run, _prog="canopyrt plan")


def run(args) -> int:
    from ..config import load_scene
    from ..geometry import build_geometry
    from ..geometry.summary import scene_summary

    from ..results.output import prepare_output
    from ..trace.plan import make_plan

    scene = load_scene(args.scene, variant=args.variant)
    for option in ("export", "plot"):     # checked before the (possibly long) geometry build
        if getattr(args, option):         # a file named on purpose may be replaced, not an input
            prepare_output(getattr(args, option), f"--{option}", replaceable=lambda path: None,
                           inputs=scene.inputs())

    from ..trace.budget import check
    from ..trace.losses import check_reach
    budget = check(scene, allow_big=args.allow_big)      # before the (possibly huge) build
    check_reach(scene)
    geo = build_geometry(scene, progress=True)
    memory = {"geometry": budget.geometry, "tallies": budget.tallies, "lidar": budget.lidar}
    print(scene_summary(scene, geo, effects=make_plan(scene, geo).effects, memory=memory))
    if args.export:
        from ..geometry.mesh import write_mesh
        try:
            out = geo.expanded()           # placed templates written out as explicit triangles
        except ValueError as exc:
            raise ValueError(f"--export: {exc}") from None
        write_mesh(args.export, out.vertices, out.triangles, out.group, out.group_names)
        print(f"wrote {out.ntriangles:,} triangles to {args.export}")
    if args.plot:
        from ..results.scene_plots import scene_figure
        scene_figure(scene, geo).savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")
    if args.estimate:
        _estimate(scene, args.threads)
    return 0


TARGETS = (0.01, 0.003)
"""Relative standard errors ``plan --estimate`` prices."""


def _estimate(scene, threads) -> None:
    import os

    from ..trace.pilot import output_costs, pilot
    from ..trace.workspace import Workspace

    ds, est = pilot(scene, scene.simulation.photons or 0, seed=scene.simulation.seed, threads=threads,
                    workspace=Workspace())
    rows = output_costs(scene, ds, est, TARGETS)
    lidar = "".join(f", one pulse of {n:,} photons for lidar {k}" for k, n in est.lidar_pilot_photons.items())
    print(f"estimate, from a pilot of {est.pilot_photons:,} sun and sky photons{lidar} in "
          f"{duration(est.pilot_s)} on {threads or os.cpu_count() or 1} thread(s)"
          + (f" ({est.sun_rate:,.0f} paths/s)" if est.sun_rate > 0 else "")
          + f"; building and compiling {duration(est.setup_s)}:")
    if not rows:
        print("  no output with a standard error (the scene traces no photons)")
        return
    width = max(len(r.name) for r in rows)
    head = "".join(f"   {'photons for ' + f'{t * 100:g} %':>18s} {'time':>8s}" for t in TARGETS)
    print(f"  {'output':{width}s} {'rel. error':>10s}{head}")
    for r in rows:
        cells = "".join(f"   {_count(r.photons[t]):>18s} {_time(r.seconds[t]):>8s}" for t in TARGETS)
        kind = next(s.kind for s in scene.sensors if s.name == r.source) if r.source != "sun" else "sun"
        unit = ("" if r.source == "sun" else f"   (photons per pulse of lidar {r.source})" if kind == "lidar"
                else f"   (rays of sensor {r.source}; their time is in the fixed part)")
        print(f"  {r.name:{width}s} {_pct(r.error):>10s}{cells}{unit}")
    top = rows[0]
    print(f"  most expensive: {top.name} ({_time(top.seconds[TARGETS[0]])} for {TARGETS[0] * 100:g} %); "
          f"relative errors are RMS over cells above 1 % of the largest, worst band")
    target = scene.simulation.target
    if target is not None:
        from ..trace.pilot import target_costs
        goals = ", ".join(f"{'every output' if k == '*' else k} {100 * v:g} %" for k, v in target.errors)
        print(f"  the scene's targets ({goals}):")
        for c in target_costs(target, scene, ds, est):
            seconds = c.seconds + (est.setup_s if c.source == "sun" else 0.0)
            print(f"    {c.what}: " + (f"about {_count(c.need)}, {_time(seconds)}" if c.need <= c.cap else
                                        f"more than the cap of {c.cap:,} (about {_count(c.need)}): the run will "
                                        "stop at the cap"))


def _pct(x: float) -> str:
    return "no signal" if x != x else f"{100 * x:.3g} %"


def _count(n: float) -> str:
    return "-" if n == float("inf") else f"{n:,.0f}" if n < 1e7 else f"{n:.2e}"


def _time(s: float) -> str:
    return "-" if s == float("inf") or s != s else duration(s)
