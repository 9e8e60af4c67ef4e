"""Tracing on a Dask cluster: one task per unit of photons (:mod:`canopyrt.trace.reduce`).

Each worker process builds the scene once per run (geometry and Embree scene in a
:class:`~canopyrt.trace.workspace.Workspace` kept on the worker, with the passes' tracing
contexts) and traces whole units; the client merges the units'
partial sums in unit order, so the result is bitwise the same as a local run with the same
seed and photon count. Dask reruns the tasks of a worker that dies. At most a few units per
worker are in flight, so the client's memory stays flat in the photon count.

The scene travels as its resolved dict (``Scene.config``); files it references (meshes, tree
tables, spectra) must be readable at the same paths on the workers (a shared file system).
"""

from __future__ import annotations

import itertools
import json
import time

import numpy as np

from ..progress import log

def _worker_workspace():
    """The :class:`~canopyrt.trace.workspace.Workspace` of this Dask worker, kept on the worker
    object (so it lives as long as the worker process, and nothing is module-global)."""
    from distributed import get_worker

    from .workspace import Workspace

    worker = get_worker()
    ws = getattr(worker, "canopyrt_workspace", None)
    if ws is None:
        ws = worker.canopyrt_workspace = Workspace()
    return ws


def _context(config_json: str, base_dir: str, seed: int, lidar=None):
    """This worker's tracing context of a pass (built once per scene, seed and pass; the passes
    of one scene share its geometry and Embree scene through the worker's workspace);
    ``lidar``: ``(sensor index, pulse)`` for a lidar pulse's pass, None for the sun and sky."""
    from ..config import load_scene
    from .engine import BatchContext
    from .lidar import lidar_plan, pulse_plan, pulse_seed
    from .plan import make_plan

    ws = _worker_workspace()
    key = (config_json, base_dir, seed, lidar)
    if key in ws.contexts:
        return ws.contexts[key]
    built = ws.contexts.get(("plan", config_json, base_dir))      # (scene, plan) of this scene
    scene = built[0] if built is not None else load_scene(json.loads(config_json), base_dir=base_dir)
    geo = ws.geometry(scene)                  # a new geometry clears the contexts of the last
    emb = ws.embree(scene, geo)
    built = ws.contexts.get(("plan", config_json, base_dir))
    plan = built[1] if built is not None else make_plan(scene, geo)
    for k in [k for k in ws.contexts if k[0] != "plan" and k[2] != seed]:
        del ws.contexts[k]                    # another run's passes
    ws.contexts[("plan", config_json, base_dir)] = (scene, plan)
    pass_seed = seed
    if lidar is not None:
        si, k = lidar
        sensor = [x for x in scene.sensors if x.own_passes][si]
        plan = pulse_plan(lidar_plan(plan, geo, sensor), sensor.pulse_array()[k])
        pass_seed = pulse_seed(seed, si, k)
    ctx = ws.contexts[key] = BatchContext(geo, plan, emb, pass_seed)
    return ctx


def trace_unit(config_json: str, base_dir: str, seed: int, photons: int, unit: int, lidar=None):
    """Trace one unit on this worker: ``(unit, partial sums, counters, element partial)`` (the
    last None without per-element tallies: :func:`canopyrt.tally.elements.unit_partial`)."""
    from ..tally.elements import unit_partial
    from .engine import concat_events, trace_range
    from .plan import ATOM
    from .reduce import unit_partials, unit_range

    ctx = _context(config_json, base_dir, seed, lidar)
    first, count = unit_range(photons, unit)
    events = [] if ctx.elements is not None else None
    acc, counters = trace_range(ctx, first, count, events=events)
    elements = None
    if events is not None:
        ev = concat_events(events, ctx.plan.nbands)
        ev = (ev[0] + first // ATOM, *ev[1:])
        elements = unit_partial(unit, ev, photons, ATOM, ctx.plan.element_weights)
    return unit, unit_partials(unit, acc, photons), counters, elements


def trace_on_cluster(client, scene, plan, photons: int, seed: int, sums=None, on_unit=None,
                     progress: bool = True, lidar=None):
    """Trace the scene's sun and sky photons (or, with ``lidar = (sensor index, pulse)``, that
    pulse's photons, ``plan`` being its plan) on the cluster of ``client``; returns
    :class:`~canopyrt.trace.engine.TraceTotals` (see :func:`canopyrt.trace.engine.trace` for
    ``sums`` and ``on_unit``)."""
    from .passes import Pass
    from .reduce import BlockSums

    sums = sums if sums is not None else BlockSums(photons, plan.layout.length)
    return trace_passes(client, scene, [Pass(seed, photons, sums, lidar=lidar, on_unit=on_unit)], progress)[0]


def trace_passes(client, scene, passes: list, progress: bool = True, desc: str = "tracing") -> list:
    """Trace several :class:`~canopyrt.trace.passes.Pass` es at once on the cluster, every pass's
    units merged in its own unit order; one :class:`~canopyrt.trace.engine.TraceTotals` per pass."""
    from distributed import as_completed

    from .engine import totals_of

    config_json = json.dumps(scene.config, sort_keys=True)
    stopped = {p for p, ps in enumerate(passes)
               if ps.stop is not None and ps.sums.units_done > 0 and ps.stop(ps.sums)}
    todo = [(p, u) for p, ps in enumerate(passes) if p not in stopped
            for u in range(ps.sums.units_done, ps.end_unit)]
    nworkers = max(1, len(client.scheduler_info().get("workers", {})))
    window = 4 * nworkers
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=sum(ps.end_unit for ps in passes),
                   initial=sum(ps.sums.units_done for ps in passes), unit="unit",
                   desc=f"{desc} on {nworkers} workers")
    t0 = time.perf_counter()
    it = iter(todo)

    def submit(job):
        p, u = job
        ps = passes[p]
        fut = client.submit(trace_unit, config_json, scene.base_dir, int(ps.seed), int(ps.photons), int(u),
                            ps.lidar, key=f"canopyrt-{scene.sha256[:12]}-{ps.seed}-{ps.photons}-{ps.tag}-{u}",
                            pure=False)
        fut.canopyrt_pass = p
        return fut

    pending = as_completed([submit(job) for job in itertools.islice(it, window)])
    done = {}
    try:
        for fut in pending:
            p = fut.canopyrt_pass
            unit, partials, counters, elements = fut.result()
            fut.release()
            sums = passes[p].sums
            if p not in stopped:
                done[(p, unit)] = (partials, counters, elements)
            while p not in stopped and (p, sums.units_done) in done:      # merge in unit order
                pa, c, el = done.pop((p, sums.units_done))
                sums.merge(sums.units_done, pa, np.asarray(c), el)
                if bar is not None:
                    bar.update(1)
                if passes[p].on_unit is not None:
                    passes[p].on_unit(sums)
                if passes[p].stop is not None and passes[p].stop(sums):
                    stopped.add(p)                        # its units still in flight are dropped
            nxt = next((job for job in it if job[0] not in stopped), None)
            if nxt is not None:
                pending.add(submit(nxt))
    finally:
        if bar is not None:
            bar.close()
    for p, ps in enumerate(passes):
        if p not in stopped and ps.sums.units_done != ps.end_unit:
            raise RuntimeError(f"the cluster returned {ps.sums.units_done} of {ps.end_unit} units: "
                               "some were lost")
    elapsed = time.perf_counter() - t0
    nthreads = sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values()) or 1
    return [totals_of(ps.sums, elapsed / len(passes), nthreads) for ps in passes]   # time shared out


CONNECT_TIMEOUT = 10.0
"""Seconds to wait for an existing Dask scheduler to answer."""


class cluster_client:
    """``with cluster_client(scheduler, workers) as client``: a Dask client of an existing
    cluster (``scheduler``: ``tcp://host:port``) or of a local cluster of ``workers`` processes
    (one thread each); closed (and the local cluster shut down) on exit."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        self.scheduler, self.workers = scheduler, workers
        self.cluster = self.client = None

    def __enter__(self):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ImportError('running on a Dask cluster needs dask.distributed: pip install "canopyrt[dask]"') from None
        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, TimeoutError) as exc:
                raise OSError(f"cannot reach the Dask scheduler at {self.scheduler} within "
                              f"{CONNECT_TIMEOUT:g} s ({type(exc).__name__}); check its address and that "
                              "it runs, or trace locally without --scheduler") from None
        else:
            self.cluster = LocalCluster(n_workers=int(self.workers), threads_per_worker=1, processes=True,
                                        dashboard_address=":0")
            self.client = Client(self.cluster)
        log.debug("Dask: scheduler %s, %d worker(s)", self.client.scheduler.address,
                  len(self.client.scheduler_info().get("workers", {})))
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False
