"""Where a photon path's time goes: the batch loop written out in Python with a timer around
each kernel (prints figures, asserts only that the written-out loop is the tracer's).

:func:`canopyrt.trace.batch.trace_batch` runs its loop inside one numba call, which no profiler
sees into. Here the same kernels are called one by one, in the same order, on one thread:

1. the trace benchmark's scene (``trace_throughput.py``): start, segment limits, the coherent
   ordering of the rays, the Embree nearest-hit queries, the event kernel, compaction; ns per
   photon path, and the Embree queries' ns per ray;
2. the peel-off benchmark's 62-view BRF (``peel_throughput.py``): the same, and the shadow rays
   (``canopyrt.trace.peel.brf_events``: each view's BSDF value, the occlusion queries four
   rays at a time, the visible ones added to the tallies, in one call per batch iteration).

Every batch's tallies are compared bit for bit with ``canopyrt.trace.engine.trace_range`` on
the same photons: if the engine's loop changes, this script stops instead of timing something
else. The timers add a little per call (a call handles a whole batch, so well under 1 %).

    python3 benchmarks/trace_breakdown.py [--photons 1000000] [--peel-photons 65536]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def capture(scene):
    """The geometry, plan and Embree scene ``canopyrt.run`` builds for ``scene`` before it
    traces."""
    from canopyrt.config import load_scene
    from canopyrt.trace.plan import make_plan
    from canopyrt.trace.workspace import Workspace

    scene = load_scene(scene)
    ws = Workspace()
    geo = ws.geometry(scene)
    return geo, make_plan(scene, geo), ws.embree(scene, geo)


def written_out(ctx, first, count, clock):
    """:func:`canopyrt.trace.batch.trace_batch` for photons ``first ..``, kernel by kernel, each
    call's time added to ``clock[name]``; returns the atom rows and the counters."""
    from canopyrt.trace import kernels as K
    from canopyrt.trace import peel as PL
    from canopyrt.trace.embree import _intersect_chunk
    from canopyrt.trace.engine import NO_ELEMENT_LOG
    from canopyrt.trace.embree_lib import rayhit_row
    from canopyrt.trace.plan import ATOM
    from canopyrt.trace.ray_order import coherent_order_into
    from canopyrt.trace.records import EVENT_DTYPE, SKY, compact, new_photons
    from canopyrt.trace.sources import start_photons_kernel

    def timed(name, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        clock[name] += time.perf_counter() - t0
        return out

    plan = ctx.plan
    nb, lay, (lx, ly) = plan.nbands, plan.layout, ctx.plot
    mats, s = plan.materials, plan.sun_direction
    t0 = time.perf_counter()
    kind = np.zeros(count, np.int8)
    ph = new_photons(count, first, False)
    start_photons_kernel(ctx.seed, first, count, lx, ly, plan.z_top, float(s[0]), float(s[1]), float(s[2]),
                         plan.diffuse_fraction, plan.cie_overcast, 0, ph["pos"], ph["dir"], kind)
    ph["flags"] |= np.where(kind == 1, SKY, 0)
    w = np.ones((count, nb))
    acc = np.zeros((-(-count // ATOM), lay.length))
    counters = np.zeros(K.NCOUNTERS, np.int64)
    prim, thit, tfar = np.empty(count, np.int32), np.empty(count), np.empty(count)
    inst = np.empty(count, np.int32)
    endkind, keys, order, scratch = (np.empty(count, np.int64) for _ in range(4))
    wbefore = np.empty(nb)
    scene = (mats.model, mats.params, mats.ground, mats.wood, float(lx), float(ly), float(plan.z_top),
             float(plan.halo), float(plan.eps), int(ctx.seed), int(plan.max_order), float(plan.rr_threshold))
    tally = (ctx.engine_off, int(nb), float(plan.layer_dz), int(lay.nlayers), plan.crossings)
    split = (ctx.slots, *ctx.element_maps, NO_ELEMENT_LOG)
    peel_on = plan.peel is not None
    events = np.empty(count if peel_on else 0, EVENT_DTYPE)
    ev_w = np.empty((count if peel_on else 0, nb))
    n_events = np.zeros(1, np.int64)
    peel = (peel_on, events, ev_w, n_events)
    if peel_on:
        if plan.peel.receiver is not None:
            raise SystemExit("trace_breakdown.py writes out BRF views only, not a lidar")
        views, view_off = PL.peel_targets(plan)[1:3]
    intersect1, occluded4, handle, offset, inst_base = ctx.embree_args
    row = rayhit_row()
    pos, dirn = ph["pos"], ph["dir"]
    clock["start"] += time.perf_counter() - t0
    n = count
    while n > 0:
        timed("segment limits", K.segment_limits, pos, dirn, n, lx, ly, plan.z_top, plan.halo, tfar, endkind)
        timed("ray order", coherent_order_into, pos, dirn, n, keys, order, scratch)
        timed("Embree nearest hit", _intersect_chunk, intersect1, handle, pos, dirn, tfar, offset, order, 0, n, row,
              prim, thit, inst_base, inst)
        counters[K.C_QUERIES] += n
        clock["rays"] += n
        timed("event kernel", K.bounce, n, ph, w, prim, inst, thit, tfar, endkind, ctx.surfaces, scene, tally, split, acc, first,
              ATOM, wbefore, counters, peel)
        if peel_on and n_events[0] > 0:
            timed("shadow rays (brf_events)", PL.brf_events, occluded4, handle, offset, n_events[0], events, ev_w,
                  views, view_off, mats.model, mats.params, mats.ground, nb, float(plan.eps), float(lx), float(ly),
                  float(plan.halo), float(plan.z_top), acc)
            clock["shadow events"] += n_events[0]
            counters[K.C_SHADOW] += n_events[0]
            n_events[0] = 0
        n = timed("compaction", compact, n, ph, w)
    return acc, counters


def breakdown(title, geo, plan, emb, photons, batch, label=None):
    from canopyrt.trace.engine import BatchContext, trace_range

    ctx = BatchContext(geo, plan, emb, 1)
    written_out(ctx, 0, min(batch, 2048), defaultdict(float))          # a first call: nothing left to load
    clock = defaultdict(float)
    for first in range(0, photons, batch):
        acc, cnt = written_out(ctx, first, min(batch, photons - first), clock)
        ref, ref_cnt = trace_range(ctx, first, min(batch, photons - first))
        if not (np.array_equal(acc, ref) and np.array_equal(cnt, ref_cnt)):
            raise SystemExit(f"{title}: the written-out loop no longer gives trace_range's tallies; "
                             "update this script to canopyrt.trace.batch.trace_batch")
    total = sum(v for k, v in clock.items() if k not in ("rays", "shadow events"))
    print(f"\n{title}: {photons:,} photons in batches of {batch:,}, 1 thread; timed kernels {total:.2f} s, "
          f"{photons / total:,.0f} paths/s; tallies bitwise those of trace_range")
    print(f"   {'part':32s} {'s':>7s} {'share':>7s} {'ns/path':>9s}")
    for k, v in sorted(clock.items(), key=lambda kv: -kv[1]):
        if k in ("rays", "shadow events"):
            continue
        print(f"   {k:32s} {v:7.3f} {100 * v / total:6.1f}% {1e9 * v / photons:9.0f}")
    print(f"   Embree nearest-hit queries: {1e9 * clock['Embree nearest hit'] / clock['rays']:.0f} ns a ray "
          f"({clock['rays'] / photons:.3f} per path)")
    if label:
        from figures import figure
        figure(f"{label}: event kernel per photon path, 1 thread", 1e9 * clock["event kernel"] / photons, "ns")
        figure(f"{label}: Embree nearest-hit queries' share of the time, 1 thread",
               100 * clock["Embree nearest hit"] / total, "%")
    if clock["shadow events"]:
        e = clock["shadow events"]
        print(f"   shadow rays: {e / photons:.2f} events per photon, "
              f"{1e9 * clock['shadow rays (brf_events)'] / e:.0f} ns per event ({len(plan.peel.views)} views)")
    return clock


def main(argv=None) -> int:
    sys.path.insert(0, HERE)
    from canopyrt.results.provenance import machine_description
    from canopyrt.trace.engine import DEFAULT_BATCH

    import peel_throughput
    import trace_throughput

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=int, default=1_000_000, help="photons of part 1")
    ap.add_argument("--peel-photons", type=int, default=65_536, help="photons of part 2")
    args = ap.parse_args(argv)
    print(f"machine: {machine_description()}")
    print(f"command: python3 benchmarks/trace_breakdown.py {' '.join(sys.argv[1:])}".rstrip())
    breakdown("1. the trace benchmark scene", *capture(trace_throughput.scene_dict()), args.photons, DEFAULT_BATCH,
              label="breakdown")
    brf = capture(peel_throughput.scene([{"kind": "brf", "name": "brf"}], 2000))
    breakdown("2. the peel-off benchmark, brf with 62 views", *brf, args.peel_photons, DEFAULT_BATCH)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
