"""Tracing on a Dask cluster: one task per unit of photons (:mod:`canopyrt.trace.reduce`).

Each worker process builds the scene once per run (geometry, plan and Embree scene are cached
in the process, keyed by the scene) and traces whole units; the client merges the units'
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

_CONTEXTS: dict = {}


def _context(config_json: str, base_dir: str, seed: int):
    """This worker process's tracing context of a scene (built once per scene and seed)."""
    key = (config_json, base_dir, seed)
    if key not in _CONTEXTS:
        from ..config import load_scene
        from ..geometry import build_geometry
        from .engine import _Context
        from .plan import make_plan
        from .run import _embree, _geometry

        _CONTEXTS.clear()
        scene = load_scene(json.loads(config_json), base_dir=base_dir)
        geo = _geometry(scene, build_geometry)
        plan = make_plan(scene, geo)
        emb = _embree(geo, scene.plot.size, plan.halo)
        _CONTEXTS[key] = (_Context(geo, plan, emb, seed), plan.layout.length)
    return _CONTEXTS[key]


def trace_unit(config_json: str, base_dir: str, seed: int, photons: int, unit: int):
    """Trace one unit on this worker: ``(unit, partial sums, counters, Embree seconds)``."""
    from .engine import _trace_batch
    from .plan import ATOM, STAT_BLOCKS
    from .reduce import unit_partials, unit_range

    ctx, _ = _context(config_json, base_dir, seed)
    first, count = unit_range(photons, unit)
    acc, counters, t_embree = _trace_batch(ctx, first, count)
    natoms = -(-photons // ATOM)
    return unit, unit_partials(unit, acc, photons, natoms, min(STAT_BLOCKS, natoms)), counters, t_embree


def trace_on_cluster(client, scene, plan, photons: int, seed: int, sums=None, on_unit=None,
                     progress: bool = True):
    """Trace the scene's sun and sky photons on the cluster of ``client``; returns
    :class:`~canopyrt.trace.engine.TraceTotals` (see :func:`canopyrt.trace.engine.trace` for
    ``sums`` and ``on_unit``)."""
    from distributed import as_completed

    from .engine import totals_of
    from .reduce import BlockSums

    sums = sums if sums is not None else BlockSums(photons, plan.layout.length)
    config_json = json.dumps(scene.config, sort_keys=True)
    todo = list(range(sums.units_done, sums.nunits))
    nworkers = max(1, len(client.scheduler_info().get("workers", {})))
    window = 4 * nworkers
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=sums.nunits, initial=sums.units_done, unit="unit", desc=f"tracing on {nworkers} workers")
    t0 = time.perf_counter()
    it = iter(todo)

    def submit(u):
        return client.submit(trace_unit, config_json, scene.base_dir, int(seed), int(photons), int(u),
                             key=f"canopyrt-{scene.sha256[:12]}-{seed}-{photons}-{u}", pure=False)

    pending = as_completed([submit(u) for u in itertools.islice(it, window)])
    done = {}
    try:
        for fut in pending:
            unit, partials, counters, te = fut.result()
            fut.release()
            done[unit] = (partials, counters, te)
            while sums.units_done in done:           # merge in unit order
                p, c, t = done.pop(sums.units_done)
                sums.merge(sums.units_done, p, np.asarray(c), t)
                if bar is not None:
                    bar.update(1)
                if on_unit is not None:
                    on_unit(sums)
            nxt = next(it, None)
            if nxt is not None:
                pending.add(submit(nxt))
    finally:
        if bar is not None:
            bar.close()
    if sums.units_done != sums.nunits:
        raise RuntimeError(f"the cluster returned {sums.units_done} of {sums.nunits} units: some were lost")
    nthreads = sum(w.get("nthreads", 1) for w in client.scheduler_info().get("workers", {}).values()) or 1
    return totals_of(sums, time.perf_counter() - t0, nthreads)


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
            self.client = Client(self.scheduler)
        else:
            self.cluster = LocalCluster(n_workers=int(self.workers), threads_per_worker=1, processes=True,
                                        dashboard_address=":0")
            self.client = Client(self.cluster)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False
