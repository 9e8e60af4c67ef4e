"""``canopyrt run scene.toml -o out.nc``: trace a scene and save the result as NetCDF."""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys

from . import MAX_THREADS, count_type

EXIT_LOST = 3
"""Exit code of ``--strict`` when a limit stopped more than 1e-4 of the light."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="trace a scene and save the fluxes (NetCDF)",
        description="Trace a scene file: canopy and ground absorption, reflectance, ground "
                    "irradiance (total and direct), absorption profile and by group, sensor maps, "
                    "BRF views and lidar waveforms, each with its Monte Carlo standard error. "
                    "Saved as NetCDF (xarray). The output is checked before tracing starts; an "
                    "existing file is replaced only if it is a result of the same scene (else "
                    "--force). Checkpoints go to <output stem>.checkpoint.nc beside it.")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("-o", "--output", help="NetCDF file to write (default: <scene name>.nc in the "
                                          "working directory)")
    p.add_argument("--photons", type=count_type(0), metavar="N",
                   help="photons to trace, e.g. 1e6 or 1_000_000 (default: the scene's simulation.photons)")
    p.add_argument("--seed", type=count_type(0, what="the seed"), metavar="N",
                   help="random seed, 0 to 2^63 - 1 (default: the scene's simulation.seed)")
    p.add_argument("--threads", type=count_type(1, hi=MAX_THREADS), metavar="N",
                   help="worker threads (default: all cores)")
    p.add_argument("--batch-size", type=count_type(1), metavar="N",
                   help="photons per batch, e.g. 1e5 (results do not depend on it)")
    p.add_argument("--variant", help="apply the scene's [variants.NAME] table")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="trace the sun and sky photons on this Dask cluster (same result as locally)")
    p.add_argument("--dask-workers", type=count_type(1, hi=MAX_THREADS), metavar="N",
                   help="trace on a local Dask cluster of N worker processes")
    p.add_argument("--checkpoint-every", type=count_type(1), default=32, metavar="UNITS",
                   help="write the partial result to <output stem>.checkpoint.nc every UNITS units "
                        "of 32,768 photons (default 32: about 1e6 photons); Ctrl-C and SIGTERM "
                        "write it too")
    p.add_argument("--resume", metavar="OUT.nc",
                   help="continue the interrupted run whose result goes to OUT.nc (from its "
                        "checkpoint OUT.checkpoint.nc; same scene, with the seed and photons it "
                        "was started with unless given); the result "
                        "goes to OUT.nc")
    p.add_argument("--force", action="store_true",
                   help="replace an existing output that is not a result of this scene, or start "
                        "over although an interrupted run left a checkpoint")
    p.add_argument("--allow-big", action="store_true",
                   help="trace a scene whose memory estimate exceeds 80 %% of this machine's memory "
                        "(refused otherwise, before anything is built)")
    p.add_argument("--strict", action="store_true",
                   help="exit with code 3 when more than 1e-4 of the light was stopped by a limit "
                        "(max_order, or photons stuck crossing the plot walls); the result is written")
    p.add_argument("--las", action="store_true",
                   help="also write each lidar sensor's discrete returns (peak detection) as LAS 1.4, "
                        "<output stem>_<sensor>_<nm>nm.las, the sensor's name not repeated when the "
                        "stem ends with it (needs pip install \"canopyrt[lidar]\")")
    p.add_argument("--laz", action="store_true",
                   help="like --las, but LAZ-compressed (.laz; needs lazrs, in canopyrt[lidar])")
    p.add_argument("--table", metavar="FILE.csv|FILE.parquet",
                   help="also write the per-leaf (or per-triangle) result as a table, one row per element "
                        "with the ids that join it to your mesh (entry, placement, leaf, face), its area, "
                        "sunlit share, absorbed PPFD and per-band absorption (the scene needs "
                        "[simulation] absorption_by = \"leaf\" or \"triangle\"; Parquet needs "
                        "pip install \"canopyrt[table]\")")
    p.add_argument("--detection-threshold", type=_fraction, default=None, metavar="F",
                   help="with --las/--laz: the weakest return peak, as a fraction of each waveform's "
                        "strongest bin (default: each lidar's detection_threshold, 1e-3 unless the scene "
                        "says otherwise)")
    p.add_argument("--target", action="append", type=_target, metavar="[OUTPUT=]ERROR",
                   help="stop tracing once the output's relative standard error is at most ERROR "
                        "(e.g. 0.005; without OUTPUT=, every output's): the sun and sky photons on their "
                        "outputs, a lidar's pulses on its outputs (e.g. als_waveform=0.02), the photon "
                        "counts being caps; repeatable; replaces the scene's simulation.target")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(_run=run, _prog="canopyrt run")


def run(args) -> int:
    from ..config import load_scene
    from ..results.output import write_netcdf_atomic
    from ..trace.run import RunInterrupted
    from ..trace.run import run as trace_run
    from . import CommandError

    scene = load_scene(args.scene, variant=args.variant)
    lidars = [s for s in scene.sensors if s.own_passes]
    flag = "--laz" if args.laz else "--las"
    args.las = args.las or args.laz
    if args.detection_threshold is not None and not args.las:
        raise CommandError("--detection-threshold applies to the returns --las or --laz writes: give one of them")
    if args.las:
        if not lidars:
            raise CommandError(f"{flag} writes lidar returns, but the scene has no lidar sensor")
        try:
            import laspy
        except ImportError:
            raise CommandError(f'{flag} needs laspy: pip install "canopyrt[lidar]"') from None
        if args.laz and not laspy.LazBackend.detect_available():
            raise CommandError('--laz needs a LAZ backend: pip install "canopyrt[lidar]" (or pip install '
                               'lazrs), or write uncompressed files with --las')
    if args.scheduler and args.dask_workers:
        raise CommandError("give --scheduler (an existing cluster) or --dask-workers (a local one), not both")
    out, checkpoint, resume = _output_paths(args, scene)
    table = _table_path(args, scene, (out, checkpoint)) if args.table else None
    las_paths = _las_paths(args, out, lidars, scene.inputs()) if args.las else {}
    import warnings

    from ..trace.losses import LostLightWarning
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", LostLightWarning)
            ds = trace_run(scene, photons=args.photons, seed=args.seed, threads=args.threads,
                           batch_size=args.batch_size, progress=not args.quiet, scheduler=args.scheduler,
                           dask_workers=args.dask_workers, checkpoint=checkpoint,
                           checkpoint_every=args.checkpoint_every, resume=resume,
                           allow_big=args.allow_big, target=_targets(args.target))
        lost = [str(w.message) for w in caught if issubclass(w.category, LostLightWarning)]
        other = [" ".join(str(w.message).split()) for w in caught if not issubclass(w.category, LostLightWarning)]
    except RunInterrupted as exc:
        how = f"; continue with: {_resume_command(args, out)}" if exc.path else ""
        print(f"canopyrt run: {exc}{how}", file=sys.stderr)
        return 128 + exc.signum
    from ..interrupts import deferred_interrupts

    with deferred_interrupts() as received:
        write_netcdf_atomic(ds, out)
        if checkpoint != out and os.path.exists(checkpoint):
            os.remove(checkpoint)              # the run it belonged to is finished and saved
        if table:
            from ..results.element_table import write_table
            write_table(ds, table)
        if las_paths:
            from ..results.las import write_returns_las
            for (name, w), path in las_paths.items():
                write_returns_las(ds, name, path, wavelength=w, relative_threshold=args.detection_threshold)
    if received:
        print(f"canopyrt run: {received[0]} arrived while the result was written; {out} is "
              "complete", file=sys.stderr)
        return 128 + int(signal.Signals[received[0]])
    _summary(ds, scene, out, las_paths)
    if table:
        print(f"  wrote {ds.sizes['element']:,} {ds['element'].attrs.get('element_kind', 'element')}s to {table}")
    sys.stdout.flush()
    for message in dict.fromkeys(other + lost):       # each once, one line each
        print(f"canopyrt run: warning: {message}", file=sys.stderr)
    return EXIT_LOST if (lost and args.strict) else 0


def _resume_command(args, out) -> str:
    """The command line that continues this run from its checkpoint."""
    words = ["canopyrt", "run", args.scene, "--resume", args.resume or args.output or os.path.relpath(out)]
    for option, value in (("--variant", args.variant), ("--photons", args.photons), ("--seed", args.seed)):
        if value is not None:
            words += [option, str(value)]
    for name, value in args.target or ():
        words += ["--target", f"{value:g}" if name == "*" else f"{name}={value:g}"]
    if args.table:
        words += ["--table", args.table]
    if args.las:
        words.append("--laz" if args.laz else "--las")
        if args.detection_threshold is not None:
            words += ["--detection-threshold", f"{args.detection_threshold:g}"]
    return shlex.join(words)


def _output_paths(args, scene):
    """``(output, checkpoint, resume)``, checked before any tracing: the output may be written,
    and neither it nor the checkpoint beside it holds anything canopyrt must not replace."""
    from ..results.output import netcdf_attrs, prepare_output
    from ..trace.checkpoint import checkpoint_path, describe, output_of_checkpoint
    from . import CommandError

    if args.resume and args.output and os.path.abspath(args.output) != os.path.abspath(args.resume):
        raise CommandError("--resume OUT.nc writes the result to OUT.nc: leave out -o or give the same file")
    out = args.resume or args.output or f"{scene.name.replace('[', '_').replace(']', '')}.nc"
    if args.resume and output_of_checkpoint(out):    # given the checkpoint itself: its result
        out = output_of_checkpoint(out)

    def replaceable(path):
        kind = describe(netcdf_attrs(path), scene.sha256)
        return None if kind in ("result", "checkpoint") else kind

    checkpoint = checkpoint_path(out)
    resume = bool(args.resume)
    if resume and not os.path.exists(checkpoint):
        kind = describe(netcdf_attrs(out), scene.sha256) if os.path.exists(out) else None
        if kind != "checkpoint":               # a checkpoint written into the result by an
            where = f"{out} {kind}" if kind else f"{out} does not exist"   # earlier version
            if kind == "result":
                where = f"{out} is a finished result"
            raise CommandError(f"--resume {out}: there is no checkpoint {checkpoint} and {where}: "
                               "nothing to resume; run without --resume")
        checkpoint = out
    out = prepare_output(out, "-o", replaceable=replaceable, force=args.force, inputs=scene.inputs())
    if checkpoint != out:
        real = os.path.realpath(checkpoint)
        if os.path.exists(real) and not resume and not args.force:
            kind = describe(netcdf_attrs(real), scene.sha256)
            said = "an interrupted run of this scene left it" if kind == "checkpoint" else kind
            raise CommandError(f"the checkpoint file {checkpoint} exists ({said}): continue that run "
                               f"with --resume {args.output or out}, or add --force to start over "
                               "(the file is then replaced)")
        checkpoint = prepare_output(checkpoint, "the checkpoint", replaceable=replaceable,
                                    force=args.force, inputs=scene.inputs())
    return out, checkpoint, resume


def _open_fraction(text: str, what: str) -> float:
    """``text`` as a number in (0, 1), or an argparse error saying it is ``what``."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, {what}, got {text!r}") from None
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), {what}, got {text}")
    return v


def _target(text: str) -> tuple:
    """``ERROR`` (every output) or ``OUTPUT=ERROR``: ``(output or "*", error)``."""
    name, _, value = text.rpartition("=")
    return (name.strip() or "*", _open_fraction(value, "a relative standard error such as 0.005"))


def _targets(given):
    return None if not given else dict(given)


def _fraction(text: str) -> float:
    return _open_fraction(text, "a fraction of the waveform's strongest bin")


def _table_path(args, scene, taken) -> str:
    """The real path ``--table`` writes, checked before tracing like ``-o``: the scene splits
    its light by element, the format is known, and an existing file there is a table canopyrt
    wrote (else ``--force``); never one of the run's other outputs ``taken``."""
    from ..results.element_table import check_table_path, written_by_canopyrt
    from ..results.output import prepare_output
    from . import CommandError

    by = scene.simulation.absorption_by
    if by not in ("leaf", "triangle"):
        raise CommandError(f"--table writes one row per leaf or triangle, but the scene splits the absorbed light "
                           f"by {by or 'nothing'}: set [simulation] absorption_by = \"leaf\" (or \"triangle\")")
    try:
        check_table_path(args.table)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if os.path.realpath(args.table) in {os.path.realpath(p) for p in taken}:
        raise CommandError(f"--table {args.table} is the run's NetCDF result or its checkpoint: give the table "
                           "its own file name")
    return prepare_output(args.table, "--table", replaceable=lambda p: None if written_by_canopyrt(p) else
                          "is not a table canopyrt wrote", force=args.force, inputs=scene.inputs())


def _las_paths(args, out, lidars, inputs):
    """``{(sensor, nm): path}`` of the LAS files ``--las`` writes, each checked like ``-o``."""
    from ..results.las import written_by_canopyrt
    from ..results.output import prepare_output

    def replaceable(path):
        return None if written_by_canopyrt(path) else "is not a LAS file canopyrt wrote"

    stem = os.path.splitext(out)[0]

    def name(sensor, w):   # <stem>_<sensor>_<nm>nm.las, the sensor's name not repeated when the stem has it
        b = os.path.basename(stem)
        base = stem if b == sensor.name or b.endswith(f"_{sensor.name}") else f"{stem}_{sensor.name}"
        return f"{base}_{w:g}nm.{'laz' if args.laz else 'las'}"

    return {(s.name, w): prepare_output(name(s, w), "--laz" if args.laz else "--las", replaceable=replaceable,
                                        force=args.force,
                                        inputs=inputs)
            for s in lidars for w in s.wavelengths}


def _targets_line(ds) -> None:
    """How a run with targets ended: met or not, and the relative errors it reached."""
    if "target_met" not in ds.attrs:
        return
    import json
    errors = json.loads(ds.attrs["target_errors"])
    reached = ", ".join(f"{n} {100 * e:.3g} %" if e == e else f"{n} no signal" for n, e in errors.items())
    print(f"  targets {'met' if ds.attrs['target_met'] else 'NOT met (a photon cap came first)'}: "
          f"relative errors {reached}")


def _summary(ds, scene, out, las_paths) -> None:
    lam = ds.wavelength.values
    show = list(range(lam.size)) if lam.size <= 4 else [0, lam.size // 2, lam.size - 1]
    if ds.attrs["photons"] > 0:
        paths = ds.attrs["photons"] / max(ds.attrs["elapsed_s"], 1e-9)
        print(f"{ds.attrs['photons']:,} photons in {ds.attrs['elapsed_s']:.2f} s ({paths:,.0f} paths/s); "
              f"wrote {out}")
        _targets_line(ds)
        print(f"  {'band (nm)':26s} " + "".join(f"{lam[b]:>18g}" for b in show)
              + ("   (first, middle, last band)" if lam.size > 4 else ""))
        shown = ["canopy_absorption", "ground_absorption", "canopy_reflectance", "ground_irradiance",
                 "ground_irradiance_direct"]
        if float(ds["truncated"].max()) > 0:      # light a limit stopped: shown, never hidden
            shown.append("truncated")
        for v in shown:
            m, s = ds[v].values, ds[f"{v}_stderr"].values
            print(f"  {v:26s} " + "".join(f"{m[b]:>9.4f} +- {s[b]:.4f}" for b in show))
        stuck = int(ds.attrs.get("rays_stuck_photons", 0))
        if stuck:
            print(f"  {stuck:,} photons stopped at the wall-crossing limit (in truncated)")
    else:
        print(f"no sun or sky photons (lidar passes only); wrote {out}")
        _targets_line(ds)
    from ..results.remote import lidar_dims

    for index, sensor in enumerate(s for s in scene.sensors if s.own_passes):
        band = lidar_dims(index, sensor.name)[2]
        e, es = ds[sensor.var("scan_energy_by_hit")], ds[sensor.var("scan_energy_by_hit") + "_stderr"]
        ms = ds[sensor.var("scan_multiple_share")]
        per = int(ds.attrs.get(f"lidar_{sensor.name}_photons_per_pulse", sensor.photons))
        print(f"  lidar {sensor.name}: {len(sensor.pulses)} pulse(s) x {per:,} photons in "
              f"{ds.attrs.get(f'lidar_{sensor.name}_elapsed_s', float('nan')):.2f} s; received / emitted "
              "energy (mean over pulses):")
        for w in sensor.wavelengths:
            ew, esw = e.sel({band: w}), es.sel({band: w})
            cells = [f"{h} {float(ew.sel(hit=h)):.4g} +- {float(esw.sel(hit=h)):.2g}" for h in ("leaf", "wood", "ground")]
            print(f"    {w:g} nm: " + ", ".join(cells) + f"; multiple scattering {float(ms.sel({band: w})):.3f}")
            if (sensor.name, w) in las_paths:
                print(f"    wrote {las_paths[(sensor.name, w)]}")
