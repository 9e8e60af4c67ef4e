"""``canopyrt run scene.toml -o out.nc``: trace a scene and save the result as NetCDF."""

from __future__ import annotations

import os
import sys

from . import count_type


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="trace a scene and save the fluxes (NetCDF)",
        description="Trace a scene file: canopy and ground absorption, reflectance, ground "
                    "irradiance (total and direct), absorption profile and by group, sensor maps, "
                    "BRF views and lidar waveforms, each with its Monte Carlo standard error. "
                    "Saved as NetCDF (xarray).")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("-o", "--output", help="NetCDF file to write (default: <scene name>.nc in the "
                                          "working directory)")
    p.add_argument("--photons", type=count_type(0), metavar="N",
                   help="photons to trace, e.g. 1e6 or 1_000_000 (default: the scene's simulation.photons)")
    p.add_argument("--seed", type=int, help="random seed (default: the scene's simulation.seed)")
    p.add_argument("--threads", type=int, help="worker threads (default: all cores)")
    p.add_argument("--batch-size", type=count_type(1), metavar="N",
                   help="photons per batch, e.g. 1e5 (results do not depend on it)")
    p.add_argument("--variant", help="apply the scene's [variants.NAME] table")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="trace the sun and sky photons on this Dask cluster (same result as locally)")
    p.add_argument("--dask-workers", type=int, metavar="N",
                   help="trace on a local Dask cluster of N worker processes")
    p.add_argument("--checkpoint-every", type=int, default=32, metavar="UNITS",
                   help="write the partial result into the output file every UNITS units of 32,768 "
                        "photons (default 32: about 1e6 photons); Ctrl-C writes it too")
    p.add_argument("--resume", metavar="OUT.nc",
                   help="continue the interrupted run whose partial result is OUT.nc (same scene, "
                        "seed and photons); the result goes to OUT.nc")
    p.add_argument("--las", action="store_true",
                   help="also write each lidar sensor's discrete returns (peak detection) as LAS 1.4, "
                        "<output stem>_<sensor>_<nm>nm.las (needs pip install \"canopyrt[lidar]\")")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(_run=run, _prog="canopyrt run")


def run(args) -> int:
    from ..config import load_scene
    from ..trace.run import run as trace_run
    from . import CommandError

    if args.threads is not None and args.threads < 1:
        raise CommandError(f"--threads must be >= 1, got {args.threads}")
    scene = load_scene(args.scene, variant=args.variant)
    lidars = [s for s in scene.sensors if s.kind == "lidar"]
    if args.las:
        if not lidars:
            raise CommandError("--las writes lidar returns, but the scene has no lidar sensor")
        try:
            import laspy  # noqa: F401
        except ImportError:
            raise CommandError('--las needs laspy: pip install "canopyrt[lidar]"') from None
    if args.resume and args.output and os.path.abspath(args.output) != os.path.abspath(args.resume):
        raise CommandError("--resume OUT.nc writes the result to OUT.nc: leave out -o or give the same file")
    if args.dask_workers is not None and args.dask_workers < 1:
        raise CommandError(f"--dask-workers must be >= 1, got {args.dask_workers}")
    if args.scheduler and args.dask_workers:
        raise CommandError("give --scheduler (an existing cluster) or --dask-workers (a local one), not both")
    out = args.resume or args.output or f"{scene.name.replace('[', '_').replace(']', '')}.nc"
    from ..trace.checkpoint import write_atomic
    from ..trace.run import RunInterrupted
    try:
        ds = trace_run(scene, photons=args.photons, seed=args.seed, threads=args.threads,
                       batch_size=args.batch_size, progress=not args.quiet, scheduler=args.scheduler,
                       dask_workers=args.dask_workers, checkpoint=out, checkpoint_every=args.checkpoint_every,
                       resume=bool(args.resume))
    except RunInterrupted as exc:
        print(f"canopyrt run: {exc}", file=sys.stderr)
        return 130
    write_atomic(ds, out)
    lam = ds.wavelength.values
    show = list(range(lam.size)) if lam.size <= 4 else [0, lam.size // 2, lam.size - 1]
    if ds.attrs["photons"] > 0:
        paths = ds.attrs["photons"] / max(ds.attrs["elapsed_s"], 1e-9)
        print(f"{ds.attrs['photons']:,} photons in {ds.attrs['elapsed_s']:.2f} s ({paths:,.0f} paths/s); "
              f"wrote {os.path.abspath(out)}")
        print(f"  {'band (nm)':26s} " + "".join(f"{lam[b]:>18g}" for b in show)
              + ("   (first, middle, last band)" if lam.size > 4 else ""))
        for v in ("canopy_absorption", "ground_absorption", "canopy_reflectance", "ground_irradiance",
                  "ground_irradiance_direct"):
            m, s = ds[v].values, ds[f"{v}_stderr"].values
            print(f"  {v:26s} " + "".join(f"{m[b]:>9.4f} +- {s[b]:.4f}" for b in show))
    else:
        print(f"no sun or sky photons (lidar passes only); wrote {os.path.abspath(out)}")
    for sensor in scene.sensors:
        if sensor.kind != "lidar":
            continue
        e, es = ds[f"{sensor.name}_scan_energy_by_hit"], ds[f"{sensor.name}_scan_energy_by_hit_stderr"]
        ms = ds[f"{sensor.name}_scan_multiple_share"]
        print(f"  lidar {sensor.name}: {len(sensor.pulses)} pulse(s) x {sensor.photons:,} photons in "
              f"{ds.attrs.get(f'lidar_{sensor.name}_elapsed_s', float('nan')):.2f} s; received / emitted "
              "energy (mean over pulses):")
        for w in sensor.wavelengths:
            cells = [f"{h} {float(e.sel(hit=h, wavelength=w)):.4g} +- {float(es.sel(hit=h, wavelength=w)):.2g}"
                     for h in ("leaf", "wood", "ground")]
            print(f"    {w:g} nm: " + ", ".join(cells) + f"; multiple scattering {float(ms.sel(wavelength=w)):.3f}")
            if args.las:
                from ..results.las import write_returns_las
                las = f"{os.path.splitext(out)[0]}_{sensor.name}_{w:g}nm.las"
                write_returns_las(ds, sensor.name, las, wavelength=w)
                print(f"    wrote {os.path.abspath(las)}")
    return 0
