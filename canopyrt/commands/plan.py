"""``canopyrt plan scene.toml``: validate a scene, build its geometry and print the summary."""

from __future__ import annotations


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
        write_mesh(args.export, geo.vertices, geo.triangles, geo.group, geo.group_names)
        print(f"wrote {geo.ntriangles:,} triangles to {args.export}")
    if args.plot:
        from ..results.scene_plots import scene_figure
        scene_figure(scene, geo).savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")
    return 0
