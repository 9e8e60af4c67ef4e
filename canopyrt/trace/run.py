"""``canopyrt.run(scene)``: the orchestrator. It checks the scene's budget, builds (through a
:class:`~canopyrt.trace.workspace.Workspace`), plans, runs the passes (the sun and sky, then every
lidar pulse; locally or on Dask, with checkpoints), lets the sensors that cast their own rays
measure, and returns the labelled result. Nothing is kept between calls except in the workspace
a caller passes."""

from __future__ import annotations

from dataclasses import dataclass

from ..progress import log


class RunInterrupted(Exception):
    """A run stopped by Ctrl-C or ``SIGTERM`` (``signum``) after its partial result was written
    to the checkpoint ``path`` (``None``: nothing was saved)."""

    def __init__(self, path, photons_done: int, photons: int, signum: int = 2):
        self.path, self.photons_done, self.photons, self.signum = path, photons_done, photons, signum
        super().__init__(f"interrupted after {photons_done:,} of {photons:,} photons; the partial result is "
                         f"in {path}" if path else
                         f"interrupted after {photons_done:,} of {photons:,} photons (no checkpoint file)")


def run(scene, photons: int | None = None, seed: int | None = None, threads: int | None = None,
        batch_size: int | None = None, progress: bool = True, variant: str | None = None,
        scheduler: str | None = None, dask_workers: int | None = None, checkpoint: str | None = None,
        checkpoint_every: int = 32, resume: bool = False, allow_big: bool = False, workspace=None,
        target=None):
    """Trace a scene and return an :class:`xarray.Dataset` of fluxes with standard errors.

    ``scene``: a :class:`canopyrt.config.Scene`, a TOML path or a scene dict (``variant`` picks
    one of its ``[variants]``). ``photons``, ``seed``, ``batch_size``: override the scene's
    ``[simulation]`` (counts may be written ``1e6``; a count that is not a whole number is a
    ``ValueError``); ``threads``: worker threads (default: all cores). Fluxes are fractions of
    the incident horizontal irradiance, per band; every tally ``x`` has ``x_stderr`` beside it.
    ``brf`` sensors add reflectance factors per view (:class:`canopyrt.sensors.brf.Brf`),
    ``lidar`` sensors waveforms per pulse, traced in their own passes from the laser
    (:func:`canopyrt.results.remote.add_lidar`); with ``simulation.photons = 0`` only those
    passes run. The result depends on the scene, the seed and the photon counts only. A scene
    whose memory estimate (:mod:`canopyrt.trace.budget`) exceeds the machine's is refused with a
    :class:`~canopyrt.trace.budget.ResourceError` before anything is built, unless
    ``allow_big``; a procedural canopy spread so thin that its photons would mostly be stopped at
    the wall-crossing limit is a :class:`~canopyrt.config.SceneError`
    (:func:`~canopyrt.trace.losses.check_reach`). Light that
    a limit stopped (``simulation.max_order``, or photons stuck crossing the plot walls) beyond a
    share of 1e-4 is reported as a :class:`~canopyrt.trace.losses.LostLightWarning`.

    Scale-out and long runs: ``scheduler`` (``tcp://host:port`` of a Dask cluster) or
    ``dask_workers`` (a local cluster of that many processes) trace the sun and sky photons and
    the lidar pulses on Dask, bitwise the same result as locally. ``checkpoint``: a NetCDF path that receives the
    partial result and its state every ``checkpoint_every`` units of 32,768 photons (atomically),
    and on Ctrl-C (then :class:`RunInterrupted` is raised); ``resume``: continue the run stored
    there (same scene, seed and photon count, else :class:`~canopyrt.trace.checkpoint.CheckpointError`;
    without ``photons`` or ``seed`` those the checkpoint was started with).
    ``workspace``: a :class:`~canopyrt.trace.workspace.Workspace` to build in, shared by calls
    whose scenes have the same triangles (an experiment's cases build their canopy once).
    ``target``: relative standard errors at which the sun and sky photons stop, and a lidar's
    pulses for its outputs (a number for every output, or ``{output: error}``; default the
    scene's ``simulation.target``), the photon counts then being caps (:mod:`canopyrt.trace.targets`; the result's attributes
    ``target_met`` and ``target_errors`` say how it ended, and a
    :class:`~canopyrt.trace.targets.TargetsNotMetWarning` when the cap came first).
    """
    from ..config import Scene, load_scene
    from ..config.counts import parse_count
    from .plan import ATOM, make_plan
    from .workspace import Workspace

    if not isinstance(scene, Scene):
        scene = load_scene(scene, variant=variant)
    from .budget import check as check_budget
    from .losses import check_reach
    check_budget(scene, allow_big=allow_big, threads=threads)    # before anything is built
    check_reach(scene)                                           # photons that could not finish
    sim = scene.simulation
    if resume and checkpoint and (photons is None or seed is None):
        from .checkpoint import stored_run
        stored = stored_run(checkpoint)          # a resumed run continues with what it started with
        if stored is not None:
            photons = stored[0] if photons is None else photons
            seed = stored[1] if seed is None else seed
    photons = sim.photons if photons is None else parse_count(photons, "photons")
    if 0 < photons <= ATOM:
        import warnings
        warnings.warn(f"{photons} photons fill fewer than two blocks of {ATOM}: the standard errors "
                      f"need more than {ATOM} photons and are NaN", stacklevel=2)
    if batch_size is not None:
        batch_size = parse_count(batch_size, "batch_size", lo=1)
    seed = int(sim.seed if seed is None else seed)
    targets = _targets(target, sim.target)
    ws = workspace if workspace is not None else Workspace()
    geo = ws.geometry(scene, progress=progress)
    plan = make_plan(scene, geo)
    emb = ws.embree(scene, geo, progress=progress)
    opts = RunOptions(photons, seed, threads, batch_size or sim.batch_size, progress, checkpoint,
                      checkpoint_every, resume, targets)
    if scheduler or dask_workers:
        from .distributed import cluster_client
        with cluster_client(scheduler, dask_workers) as client:
            ds = _passes(scene, geo, plan, emb, opts, client)
    else:
        ds = _passes(scene, geo, plan, emb, opts, None)
    import warnings

    from .losses import LostLightWarning, losses
    for message in losses(ds):
        warnings.warn(message, LostLightWarning, stacklevel=2)
    return ds


@dataclass(frozen=True)
class RunOptions:
    """How :func:`run` traces: photon count and seed of the sun/sky pass, threads and batch size
    of a local run, progress bars, the checkpoint file with its period (units) and whether
    to resume from it, and the targets at which the passes stop."""

    photons: int
    seed: int
    threads: int | None = None
    batch_size: int | None = None
    progress: bool = True
    checkpoint: str | None = None
    checkpoint_every: int = 32
    resume: bool = False
    targets: object = None           # canopyrt.config.targets.Targets: photon counts are caps


def _passes(scene, geo, plan, emb, opts: RunOptions, client):
    """The sun and sky pass, the lidar passes and the sensors that cast their own rays, into
    one Dataset."""
    import xarray as xr

    from ..results import cf
    from ..results.dataset import scene_attrs, trace_dataset
    from ..results.remote import add_lidar
    from ..sensors import SceneRays
    from .lidar import lidar_plan
    from .targets import target_run

    lidars = [s for s in scene.sensors if s.own_passes]
    lidar_plans = {s.name: (j, lidar_plan(plan, geo, s)) for j, s in enumerate(lidars)}
    judges = (target_run(opts.targets, scene, geo, plan, opts.seed, opts.photons, lidar_plans)
              if opts.targets is not None else None)
    if opts.photons > 0:
        totals = _sun_pass(scene, geo, plan, emb, opts, client, judges.sun if judges is not None else None)
        ds = trace_dataset(scene, geo, plan, totals, opts.seed)
    elif lidars:
        ds = xr.Dataset(coords={"wavelength": ("wavelength", plan.wavelengths, {**cf.WAVELENGTH,
                                                                                "long_name": "band centre"})},
                        attrs=scene_attrs(scene, geo, plan, opts.seed))
    else:
        raise ValueError("photons = 0 traces nothing: give photons >= 1 (0 is for scenes with a lidar)")
    for s in lidars:
        j, lp = lidar_plans[s.name]
        judge = judges.lidar.get(s.name) if judges is not None else None
        runs = _lidar_passes(scene, geo, emb, s, j, lp, opts, client, judge)
        add_lidar(ds, s, j, lp, runs)
        ds.attrs[f"lidar_{s.name}_elapsed_s"] = float(sum(r.elapsed for r in runs))
        ds.attrs[f"lidar_{s.name}_photons_per_pulse"] = int(runs[0].photons)
        for key in runs[0].counters:
            ds.attrs[f"lidar_{s.name}_rays_{key}"] = int(sum(r.counters[key] for r in runs))
        ds.attrs["effects"] += "; " + str(lp.effects[0])
    rays = SceneRays(emb, scene.plot.size, plan.halo, plan.z_top, plan.eps, opts.seed)
    for s in scene.sensors:
        s.measure(ds, rays, judges.measured.get(s.name) if judges is not None else None)
    if judges is not None:
        ds.attrs.update(judges.attrs())
        judges.warn_unmet({"sun": opts.photons, **{s.name: s.photons for s in lidars},
                           **{s.name: getattr(s, "rays", 0) for s in scene.sensors if s.name in judges.measured}})
    return cf.conform(ds)


def _lidar_passes(scene, geo, emb, sensor, sensor_index: int, lp, opts: RunOptions, client, judge=None):
    """Every pulse of ``sensor`` (its lidar plan ``lp``) as its own pass; returns one
    :class:`~canopyrt.trace.engine.TraceTotals` per pulse. On a Dask ``client`` all pulses'
    units run at once. With a ``judge`` (:class:`~canopyrt.trace.targets.Judge`) the pulses are
    traced in rounds of one unit each, judged together after every round, until its targets
    hold or the photons per pulse (the cap) are traced."""
    import os
    import time

    from .engine import totals_of, trace
    from .lidar import pulse_plan, pulse_seed
    from .passes import Pass
    from .reduce import UNIT_ATOMS, BlockSums
    from .plan import ATOM

    pulses = sensor.pulse_array()
    n = sensor.photons
    sums = [BlockSums(n, lp.layout.length) for _ in range(pulses.shape[0])]
    rounds = [None] if judge is None else list(range(1, sums[0].nunits + 1))
    threads = int(opts.threads or os.cpu_count() or 1)
    # enough batches per pulse (or per round's unit) to keep every thread busy
    per = n if judge is None else min(n, UNIT_ATOMS * ATOM)
    batch_size = max(256, -(-per // (4 * threads)))
    bar = None
    if opts.progress and (client is None or judge is not None):   # else the cluster's bar counts the units
        from tqdm.auto import tqdm
        bar = tqdm(total=pulses.shape[0] * n, unit="photon", unit_scale=True,
                   desc=f"lidar {sensor.name}" + ("" if judge is None else " (to the targets; the cap)"))
    elapsed = [0.0] * pulses.shape[0]
    try:
        for upto in rounds:
            if client is not None:
                from .distributed import trace_passes
                passes = [Pass(opts.seed, n, sums[k], lidar=(sensor_index, k), units=upto)
                          for k in range(pulses.shape[0])]
                t0 = time.perf_counter()
                trace_passes(client, scene, passes, progress=opts.progress and judge is None,
                             desc=f"lidar {sensor.name}")
                elapsed = [e + (time.perf_counter() - t0) / len(passes) for e in elapsed]
                if bar is not None:
                    bar.update(sum(s.photons_done for s in sums) - bar.n)
            else:
                for k, row in enumerate(pulses):
                    before = sums[k].photons_done
                    t = trace(geo, pulse_plan(lp, row), emb, n, pulse_seed(opts.seed, sensor_index, k),
                              threads=threads, batch_size=batch_size, progress=False, sums=sums[k], units=upto)
                    elapsed[k] += t.elapsed
                    if bar is not None:
                        bar.update(sums[k].photons_done - before)
            if judge is not None and judge(sums):
                break
    finally:
        if bar is not None:
            bar.close()
    threads_used = threads if client is None else max(1, sum(
        w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values()))
    return [totals_of(s, e, threads_used) for s, e in zip(sums, elapsed)]


def _sun_pass(scene, geo, plan, emb, opts: RunOptions, client, judge=None):
    """The sun and sky photons: locally or on Dask, with checkpoints and resume; with a
    ``judge`` (:class:`~canopyrt.trace.targets.Judge`) they stop once its targets hold."""
    import time

    from ..interrupts import Terminated, deferred_interrupts
    from ..results.dataset import trace_dataset
    from ..results.output import write_netcdf_atomic as write_atomic
    from .checkpoint import CheckpointError, checkpoint_dataset, load_checkpoint
    from .engine import totals_of, trace
    from .passes import Pass
    from .reduce import BlockSums

    photons, seed, checkpoint = opts.photons, opts.seed, opts.checkpoint
    if opts.resume and not checkpoint:
        raise ValueError("resume needs the checkpoint file to continue: give checkpoint=<path>")
    sums = (load_checkpoint(checkpoint, photons, seed, scene.sha256, plan.layout.length,
                            plan.layout.signature()) if opts.resume
            else BlockSums(photons, plan.layout.length))
    if plan.elements:
        from .engine import attach_elements, element_table_of
        try:
            attach_elements(sums, plan, element_table_of(geo, emb, plan))
        except ValueError as exc:
            raise CheckpointError(f"{checkpoint}: {exc}; run without --resume to start again") from None
    t0 = time.perf_counter()
    workers = 1

    def save(s, final=False):
        """The partial result and its state into ``checkpoint`` (``final``: on interruption,
        also when the last unit had just finished, so the message's promise holds)."""
        if checkpoint and 0 < s.units_done and (final or s.units_done < s.nunits):
            part = trace_dataset(scene, geo, plan, totals_of(s, time.perf_counter() - t0, workers), seed)
            write_atomic(checkpoint_dataset(part, s, seed, scene.sha256, plan.layout.signature()), checkpoint)
            log.debug("checkpoint %s: %d of %d photons", checkpoint, s.photons_done, photons)

    def every(s):
        if s.units_done % max(1, int(opts.checkpoint_every)) == 0:
            # a signal waits for the checkpoint to be written whole (interrupting the NetCDF
            # library mid-call leaves half-built objects behind), then stops the run as it would have
            with deferred_interrupts() as received:
                save(s)
            if received:
                raise Terminated() if received[0] == "SIGTERM" else KeyboardInterrupt()

    on_unit = every if checkpoint else None
    try:
        if client is not None:
            from .distributed import trace_passes
            workers = max(1, len(client.scheduler_info().get("workers", {})))
            return trace_passes(client, scene, [Pass(seed, photons, sums, on_unit=on_unit, stop=judge)],
                                opts.progress)[0]
        return trace(geo, plan, emb, photons, seed, threads=opts.threads, batch_size=opts.batch_size,
                     progress=opts.progress, sums=sums, on_unit=on_unit, stop=judge)
    except KeyboardInterrupt as exc:          # Ctrl-C, or SIGTERM raised as its subclass
        from ..interrupts import signal_number
        signum = signal_number(exc)
        if checkpoint and sums.units_done > 0:
            with deferred_interrupts():       # a second Ctrl-C waits for the last checkpoint too
                save(sums, final=True)
            raise RunInterrupted(checkpoint, sums.photons_done, photons, signum) from None
        raise RunInterrupted(None, sums.photons_done, photons, signum) from None


def _targets(given, scene_targets):
    """The run's :class:`~canopyrt.trace.targets.Targets`: ``given`` (a number for every output,
    or ``{output: error}``) over the scene's."""
    from ..config.targets import ALL, Targets

    if given is None:
        return scene_targets
    mapping = given if isinstance(given, dict) else {ALL: given}
    for k, v in mapping.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < float(v) < 1.0:
            raise ValueError(f"target {k}: a relative standard error in (0, 1) is needed, got {v!r}")
    return Targets.of(mapping)

