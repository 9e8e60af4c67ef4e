"""The wavefront loop: batches of photons traced to the end, on threads, summed in photon order.

A batch is a run of whole tally atoms (:data:`canopyrt.trace.plan.ATOM` photons). Its photons
start together; every iteration runs one Embree query for all live photons and one numba
kernel that resolves the segments, then compacts the survivors. Batches run on a pool of
threads (Embree and the numba kernels release the GIL) and their atom tallies are reduced into
:data:`~canopyrt.trace.plan.STAT_BLOCKS` blocks unit by unit in photon order
(:mod:`canopyrt.trace.reduce`), so a result depends on the seed and the photon count only, not
on the batch size, the thread count or the machines (:mod:`canopyrt.trace.distributed`).
"""

from __future__ import annotations

import os
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..progress import log
from . import kernels as K
from .plan import ATOM, ENGINE_BLOCKS
from ..tally.statistics import block_stats
from .reduce import UNIT_ATOMS, BlockSums
from .batch import trace_batch
from .laser import start_laser_kernel
from .peel import no_peel, peel_buffers, peel_targets
from .records import EVENT_DTYPE, SKY, new_photons
from .sources import start_photons_kernel

DEFAULT_BATCH = 1 << 15
"""Photons per batch when the scene does not set ``simulation.batch_size``."""


@dataclass
class TraceTotals:
    """Block sums of every tally (``blocks`` (nblocks, L), photon counts per block ``sizes``),
    ray counters by kind, and the wall time (s)."""

    blocks: np.ndarray
    sizes: np.ndarray
    counters: dict
    elapsed: float
    photons: int
    threads: int = 1
    elements: object = None        # canopyrt.tally.elements.ElementSums (absorption by leaf)
    element_table: object = None   # canopyrt.trace.elements.ElementTable

    @property
    def total(self) -> np.ndarray:
        return self.blocks.sum(axis=0)

    def mean(self) -> np.ndarray:
        """Per-photon mean of every tally (a fraction of the incident irradiance)."""
        return self.total / self.photons

    def stderr(self) -> np.ndarray:
        """Standard error of :meth:`mean` from the spread of the independent blocks."""
        return self.stats()[1]

    def stats(self, fn=None):
        """``(mean, standard error)`` per photon of ``fn(tally rows)`` (a linear function of
        the rows, e.g. a sum over bands or cells; all tallies without ``fn``), from the blocks."""
        return block_stats(self.blocks if fn is None else fn(self.blocks), self.sizes, self.photons)


class BatchContext:
    """What every batch of one pass shares: the plan, the Embree scene and its kernel
    arguments, the primitive records, the seed, and the empty peel-off and ray-log arguments of
    batches without them."""

    def __init__(self, geo, plan, embree, seed):
        self.plan = plan
        self.embree = embree
        self.seed = int(seed)
        self.plot = geo.plot
        self.has_triangles = not geo.empty
        self.surfaces, self.slots = _surfaces(geo, embree, plan.layout)
        self.embree_args = embree.kernel_args()
        self.no_peel = no_peel(plan.nbands)       # the arguments of a batch without peel-off
        self.no_log = ray_log(0, 0)
        self.engine_off = plan.layout.offsets(ENGINE_BLOCKS)   # in the order of kernels.T_*
        self.elements = element_table_of(geo, embree, plan) if plan.elements else None
        self.element_maps = ((self.elements.of_record, self.elements.base) if self.elements is not None
                             else (np.zeros(0, np.int32), np.zeros(0, np.int64)))


def element_table_of(geo, embree, plan):
    """The :class:`~canopyrt.trace.elements.ElementTable` of ``geo``, built once and kept on
    the Embree scene, like the triangle records."""
    from .elements import element_table

    cached = getattr(embree, "_element_table", None)
    if cached is not None and cached[0] is geo:
        return cached[1]
    table = element_table(geo, embree, plan.sun_direction, plan.diffuse_fraction, plan.elements)
    embree._element_table = (geo, table)
    return table


EVENTS_PER_PHOTON = 4
"""Room in a batch's element log, events per photon (a fuller batch is traced again with twice
the room: the result is the same)."""


def element_log(count: int, nb: int, per_photon: int = EVENTS_PER_PHOTON):
    """An empty element log for :func:`canopyrt.trace.kernels.log_element` with room for
    ``per_photon`` events per photon of a batch of ``count``."""
    cap = max(256, int(count) * int(per_photon))
    return (np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty((cap, nb)), np.empty(cap),
            np.zeros(2, np.int64))


NO_ELEMENT_LOG = element_log(0, 1, 0)


def concat_events(pieces: list, nb: int):
    """One ``(atom, element, absorbed, direct)`` of several, in order (none: empty arrays)."""
    if not pieces:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, nb)), np.zeros(0)
    return tuple(np.concatenate([p[i] for p in pieces]) for i in range(4))


def attach_elements(sums, plan, table):
    """The :class:`~canopyrt.tally.elements.ElementSums` of ``sums`` (a
    :class:`~canopyrt.trace.reduce.BlockSums`) for the per-element tallies of ``plan`` over the
    elements of ``table`` (:func:`element_table_of`): made on first use, or restored from a
    checkpoint's state (``sums.element_state``)."""
    from ..tally.elements import ElementSums

    if sums.elements is not None:
        return sums.elements
    state = getattr(sums, "element_state", None)
    if sums.units_done and state is None:
        raise ValueError("per-leaf tallies cannot continue a run that started without them")
    el = ElementSums(sums.photons, table.count, plan.nbands, ATOM, UNIT_ATOMS, plan.element_weights, table)
    if state is not None:
        el.restore(state, sums.units_done)
        sums.element_state = None
    sums.elements = el
    return el


def _triangle_records(geo) -> np.ndarray:
    """The :data:`~canopyrt.trace.kernels.TRI_DTYPE` records of ``geo``'s own triangles."""
    if not geo.ntriangles:
        return np.zeros(0, K.TRI_DTYPE)
    # the leaf's midrib only where the material's lobe is anisotropic: elsewhere the frame's
    # azimuth is unseen, and onb's frame keeps isotropic scenes' paths as they were
    aniso = np.array([bool(getattr(m, "anisotropic", False)) for m in geo.materials] or [False])
    mat = np.asarray(geo.material)
    spin = np.where(aniso[mat], geo.axis_spins(), np.nan) if aniso.any() else None
    return K.triangle_records(geo.normals(), mat, np.asarray(geo.group), spin)


def _triangle_table(geo, embree) -> np.ndarray:
    """The :data:`~canopyrt.trace.kernels.TRI_DTYPE` records of every triangle the Embree scene
    holds: ``geo``'s, then each template's in its own frame (Embree's primitive index on every
    periodic instance, plus the template's first row), built once and kept on the Embree scene (a
    run's passes and a lidar's pulses share them; a material variant sharing the Embree scene
    brings another ``geo`` and gets its own)."""
    from .placed import triangle_geometries

    cached = getattr(embree, "_tri_records", None)
    if cached is not None and cached[0] is geo:
        return cached[1]
    rec = np.concatenate([_triangle_records(g) for g in triangle_geometries(geo)])
    if rec.size == 0:
        rec = np.zeros(1, K.TRI_DTYPE)
    embree._tri_records = (geo, rec)
    return rec


def _surfaces(geo, embree, layout) -> tuple:
    """``((records, rotation, turned), slots)``: what :func:`~canopyrt.trace.kernels.bounce`
    reads of a hit (:func:`_triangle_table`, :func:`canopyrt.trace.placed.instance_table`), and
    per instance the row of the placed trees' tally block it adds to (the placement; none when
    the layout has no such block)."""
    from .placed import instance_table

    rot, turned, place = instance_table(geo, embree)
    slots = place if getattr(layout, "nplacements", 0) else np.zeros(0, np.int64)
    if slots.size and slots.max() >= layout.nplacements:    # pragma: no cover - one count of the placements
        raise RuntimeError("the tally's placements and the geometry's disagree")
    return (_triangle_table(geo, embree), rot, turned), slots


def trace_range(ctx: BatchContext, first: int, count: int, ray_log=None, events=None, _room=EVENTS_PER_PHOTON):
    """Trace photons ``first .. first+count-1`` to the end in one numba call
    (:func:`canopyrt.trace.batch.trace_batch`); returns (atom rows, counters). ``ray_log``: a
    :func:`ray_log` whose buffers receive every Embree query's rays (origins, directions, tfar),
    for benchmarks that replay them. With per-leaf tallies (``ctx.elements``), ``events`` (a
    list) receives the batch's element events ``(atom, element, absorbed, direct)``; a log that
    fills up is traced again with twice the room."""
    plan = ctx.plan
    lay = plan.layout
    nb = plan.nbands
    lx, ly = ctx.plot
    kind = np.zeros(count, np.int8)
    ph = new_photons(count, first, False)
    if plan.laser is None:
        s = plan.sun_direction
        start_photons_kernel(ctx.seed, first, count, lx, ly, plan.z_top, float(s[0]), float(s[1]),
                             float(s[2]), plan.diffuse_fraction, plan.cie_overcast, 0, ph["pos"], ph["dir"], kind)
        ph["flags"] |= np.where(kind == 1, SKY, 0)
    else:
        start_laser_kernel(ctx.seed, first, count, lx, ly, plan.z_top, plan.laser, plan.laser_sigma,
                           ph["pos"], ph["dir"], ph["dist"], ph["shift"])
    peel = plan.peel is not None
    peel_events = np.empty(count if peel else 0, EVENT_DTYPE)
    ev_w = np.empty((count if peel else 0, nb))
    w = np.ones((count, nb))
    natoms = -(-count // ATOM)
    acc = np.zeros((natoms, lay.length))
    counters = np.zeros(K.NCOUNTERS, np.int64)
    mats = plan.materials
    work = (np.empty(count, np.int32), np.empty(count, np.int32), np.empty(count), np.empty(count),
            np.empty(count, np.int64), np.empty(count, np.int64), np.empty(count, np.int64), np.empty(count, np.int64),
            np.empty(nb))
    scene = (mats.model, mats.params, mats.ground, mats.wood, float(lx), float(ly), float(plan.z_top),
             float(plan.halo), float(plan.eps), int(ctx.seed), int(plan.max_order), float(plan.rr_threshold))
    rows = (acc, int(first), int(ATOM), counters)
    elog = element_log(count, nb, _room) if ctx.elements is not None else NO_ELEMENT_LOG
    tally = (ctx.engine_off, int(nb), float(plan.layer_dz), int(lay.nlayers), plan.crossings)
    split = (ctx.slots, *ctx.element_maps, elog)
    if peel:
        targets, buffers = peel_targets(plan), peel_buffers(plan, count)
    else:
        targets, buffers = ctx.no_peel
    log = ray_log if ray_log is not None else ctx.no_log
    trace_batch(count, ctx.embree_args, (ph, w), work, ctx.surfaces, scene, rows, tally, split,
                (peel, peel_events, ev_w, np.zeros(1, np.int64)), targets, buffers, log)
    if ctx.elements is not None:
        n, full = int(elog[4][0]), bool(elog[4][1])
        if full:                       # the same photons again, with room for all their events
            return trace_range(ctx, first, count, ray_log, events, 2 * _room)
        if events is not None:
            events.append((elog[0][:n], elog[1][:n], elog[2][:n], elog[3][:n]))
    return acc, counters


def ready(ctx: BatchContext, progress: bool = True) -> None:
    """Compile (first run) or load from numba's cache the batch kernel for this pass's argument
    types, by tracing a batch of no photons, so that a pass's elapsed time and its paths/s count
    tracing only. With ``progress``, a compilation that takes long says so on stderr (it happens
    once per installation and kernel signature)."""
    from ..progress import phase

    with phase("compiling the tracing kernels (first run only; cached afterwards)", progress, after=1.5):
        trace_range(ctx, 0, 0)


def ray_log(rays: int, queries: int = 4096):
    """Buffers for :func:`trace_range`'s ``ray_log``: room for ``rays`` rays in up to
    ``queries`` queries (logging stops at the first query that does not fit);
    :func:`logged_queries` reads them back."""
    return (np.empty((rays, 3)), np.empty((rays, 3)), np.empty(rays), np.zeros(queries, np.int64),
            np.zeros(3, np.int64))


def logged_queries(log) -> list:
    """The queries a :func:`ray_log` holds: ``[(origins, directions, tfar), ...]`` (copies)."""
    lo, ld, lt, sizes, counts = log
    out, r = [], 0
    for q in range(int(counts[0])):
        n = int(sizes[q])
        out.append((lo[r:r + n].copy(), ld[r:r + n].copy(), lt[r:r + n].copy()))
        r += n
    return out


COUNTER_NAMES = ("embree_queries", "leaf_events", "ground_events", "wall_crossings", "escapes",
                 "microfacet_events", "roulette_kills", "order_truncations", "stuck_photons",
                 "peel_off_events")


def trace(geo, plan, embree, photons: int, seed: int, threads: int | None = None,
          batch_size: int | None = None, progress: bool = True, sums: "BlockSums | None" = None,
          on_unit=None, stop=None, units: int | None = None) -> TraceTotals:
    """Trace ``photons`` photons of ``plan`` through ``geo``; see the module docstring.

    ``sums``: a :class:`~canopyrt.trace.reduce.BlockSums` to continue (its merged units are
    skipped: a resumed run); ``on_unit(sums)``: called after every merged unit (checkpoints);
    ``stop(sums)``: called after that, and a true answer ends the run there (the units merged
    so far are the result: :mod:`canopyrt.trace.targets`); ``units``: trace only up to the end
    of that many units (of the whole run: ``sums`` then continues there, as a lidar's rounds do)."""
    photons = int(photons)
    if photons < 1:
        raise ValueError(f"photons must be >= 1, got {photons}")
    threads = int(threads or os.cpu_count() or 1)
    batch = int(batch_size or DEFAULT_BATCH)
    batch = max(ATOM, (batch // ATOM) * ATOM)
    L = plan.layout.length
    sums = sums if sums is not None else BlockSums(photons, L)
    ctx = BatchContext(geo, plan, embree, seed)
    start = sums.photons_done
    end = photons if units is None else min(photons, int(units) * UNIT_ATOMS * ATOM)
    starts = list(range(start, end, batch))
    log.debug("tracing photons %d to %d on %d thread(s), batches of %d, tally rows of %d values",
              start, photons, threads, batch, L)
    ready(ctx, progress)          # compile or load the kernels first: the clock counts tracing only
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=photons, initial=start, unit="photon", unit_scale=True, smoothing=0.1,
                   desc="tracing" if stop is None else "tracing (to the targets; the cap)")
    t0 = time.perf_counter()

    elements = attach_elements(sums, plan, ctx.elements) if ctx.elements is not None else None
    waiting = deque()          # (first atom, its batch's element events, atoms) not merged yet

    def job(first):
        events = [] if elements is not None else None
        out = trace_range(ctx, first, min(batch, end - first), events=events)
        return first, out, (events[0] if events else None)

    def unit_elements(unit):
        """The element events of ``unit``'s atoms, from the batches that hold them (in photon
        order), as one partial (None without per-element tallies)."""
        if elements is None:
            return None
        lo = unit * UNIT_ATOMS
        hi = min(lo + UNIT_ATOMS, sums.natoms)
        pieces = []
        while waiting:
            fa, ev, nat = waiting[0]
            a, b = max(lo, fa), min(hi, fa + nat)
            if a < b:
                g = ev[0] + fa
                sel = (g >= a) & (g < b)
                pieces.append((g[sel], ev[1][sel], ev[2][sel], ev[3][sel]))
            if fa + nat <= hi:
                waiting.popleft()
            else:
                break
        return elements.partial(unit, concat_events(pieces, plan.nbands))

    def ordered_results(pool):
        # a sliding window of 2 x threads batches in flight: memory stays flat in photon count
        pending = deque()
        it = iter(starts)
        for first in it:
            pending.append(pool.submit(job, first))
            if len(pending) >= 2 * threads:
                break
        while pending:
            yield pending.popleft().result()
            nxt = next(it, None)
            if nxt is not None:
                pending.append(pool.submit(job, nxt))

    rows, counts = [], np.zeros(K.NCOUNTERS, np.int64)   # the unit being filled
    stopped = stop is not None and sums.units_done > 0 and stop(sums)     # a resumed run already done
    try:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            results = ordered_results(pool) if not stopped else iter(())
            for first, (acc, cnt), ev in results:   # in photon order
                counts += cnt
                a = first // ATOM
                if elements is not None:
                    waiting.append((a, ev, acc.shape[0]))
                for j in range(acc.shape[0]):
                    rows.append(acc[j])
                    unit = (a + j) // UNIT_ATOMS
                    if len(rows) == UNIT_ATOMS or a + j + 1 == sums.natoms:
                        sums.merge(unit, sums.unit_partials(unit, np.asarray(rows)), counts, unit_elements(unit))
                        rows, counts = [], np.zeros(K.NCOUNTERS, np.int64)
                        if on_unit is not None:
                            on_unit(sums)
                        if stop is not None and stop(sums):
                            stopped = True
                            break
                if bar is not None:
                    bar.update(min(batch, end - first))
                if stopped:
                    pool.shutdown(wait=True, cancel_futures=True)   # batches in flight: not merged
                    break
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - t0
    return totals_of(sums, elapsed, threads)


def totals_of(sums, elapsed: float, threads: int) -> TraceTotals:
    """The :class:`TraceTotals` of merged block sums (with their element sums and table)."""
    el = getattr(sums, "elements", None)
    return TraceTotals(sums.blocks, sums.sizes, dict(zip(COUNTER_NAMES, (int(c) for c in sums.counters))),
                       elapsed, sums.photons_done, threads, el, el.table if el is not None else None)
