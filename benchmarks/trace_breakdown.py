"""Where a photon path's time goes: the batch loop written out in Python with a timer around
each kernel (prints figures, asserts only that the written-out loop is the tracer's).

:func:`canopyrt.trace.batch.trace_batch` runs its loop inside one numba call, which no profiler
sees into. Here the same kernels are called one by one, in the same order, on one thread:

1. the trace benchmark's scene (``trace_throughput.py``): start, segment limits, the coherent
   ordering of the rays, the Embree nearest-hit queries, the event kernel, compaction; ns per
   photon path, and the Embree queries' ns per ray;
2. the peel-off benchmark's 62-view BRF (``peel_throughput.py``): the tracing, building the
   shadow rays (each view's BSDF value), their segment limits, ordering, occlusion queries
   (four rays at a time), wall advances and adding the visible ones to the tallies; and again
   with the occlusion queries one ray at a time (``rtcOccluded1``), for their ratio.

Every batch's tallies are compared bit for bit with ``canopyrt.trace.engine.trace_range`` on
the same photons (with single-ray occlusion to 1e-6: a ray grazing a leaf's edge may be
answered differently by the two tests): if the engine's loop changes, this script stops
instead of timing something else. The timers add a little per call (a call handles a whole batch, so well under 1 %).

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
    """Run ``canopyrt.run`` on ``scene`` once (compiling or loading the kernels) and return the
    geometry, plan and Embree scene it traced with."""
    import canopyrt
    from canopyrt.trace import engine

    seen, original = {}, engine.trace

    def spy(geo, plan, embree, *args, **kwargs):
        seen.update(geo=geo, plan=plan, embree=embree)
        return original(geo, plan, embree, *args, **kwargs)

    engine.trace = spy
    try:
        canopyrt.run(scene, progress=False, threads=1)
    finally:
        engine.trace = original
    return seen["geo"], seen["plan"], seen["embree"]


def written_out(ctx, first, count, clock, single=None):
    """:func:`canopyrt.trace.batch.trace_batch` for photons ``first ..``, kernel by kernel, each
    call's time added to ``clock[name]``; returns the atom rows and the counters."""
    from canopyrt.trace import kernels as K
    from canopyrt.trace import peel as PL
    from canopyrt.trace.embree import _intersect_chunk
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
    endkind, keys, order, scratch = (np.empty(count, np.int64) for _ in range(4))
    wbefore = np.empty(nb)
    scene = (mats.model, mats.params, mats.ground, mats.wood, float(lx), float(ly), float(plan.z_top),
             float(plan.halo), float(plan.eps), int(ctx.seed), int(plan.max_order), float(plan.rr_threshold))
    tally = (ctx.engine_off, int(nb), float(plan.layer_dz), int(lay.nlayers), plan.crossings)
    peel_on = plan.peel is not None
    events = np.empty(count if peel_on else 0, EVENT_DTYPE)
    ev_w = np.empty((count if peel_on else 0, nb))
    n_events = np.zeros(1, np.int64)
    peel = (peel_on, events, ev_w, n_events)
    if peel_on:
        views, view_off = PL.peel_targets(plan)[1:3]
        ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf, vis = PL.peel_buffers(plan, count)
    intersect1, occluded4, handle, offset = ctx.embree_args
    row = rayhit_row()
    pos, dirn = ph["pos"], ph["dir"]
    clock["start"] += time.perf_counter() - t0
    n = count
    while n > 0:
        timed("segment limits", K.segment_limits, pos, dirn, n, lx, ly, plan.z_top, plan.halo, tfar, endkind)
        timed("ray order", coherent_order_into, pos, dirn, n, keys, order, scratch)
        timed("Embree nearest hit", _intersect_chunk, intersect1, handle, pos, dirn, tfar, offset, order, 0, n, row,
              prim, thit)
        counters[K.C_QUERIES] += n
        clock["rays"] += n
        timed("event kernel", K.bounce, n, ph, w, prim, thit, tfar, endkind, ctx.tri, scene, tally, acc, first,
              ATOM, wbefore, counters, peel)
        if peel_on and n_events[0] > 0:
            shadow(ctx, n_events[0], events, ev_w, acc, views, view_off, scene,
                   (ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf, vis), occluded4, clock, timed, single)
            counters[K.C_SHADOW] += n_events[0]
            n_events[0] = 0
        n = timed("compaction", compact, n, ph, w)
    return acc, counters


def shadow(ctx, nrec, events, ev_w, acc, views, view_off, scene, buffers, occluded4, clock, timed, single=None):
    """:func:`canopyrt.trace.peel.peel_kernel` for BRF views, with
    :func:`canopyrt.trace.visibility.visible_kernel` written out; with ``single`` (the library's
    ``rtcOccluded1``) the occlusion queries go one ray at a time instead of four."""
    from canopyrt.trace import embree_lib as L
    from canopyrt.trace import kernels as K
    from canopyrt.trace import peel as PL
    from canopyrt.trace import visibility as V
    from canopyrt.trace.embree import _occluded_chunk
    from canopyrt.trace.ray_order import coherent_order_into

    plan = ctx.plan
    model, params, ground_rho = scene[0], scene[1], scene[2]
    lx, ly, z_top, halo, eps = scene[4], scene[5], scene[6], scene[7], scene[8]
    handle, offset = ctx.embree_args[2], ctx.embree_args[3]
    ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf, vis = buffers
    chunk = max(1, ray_o.shape[0] // max(1, views.shape[0]))
    for r0 in range(0, nrec, chunk):
        r1 = min(nrec, r0 + chunk)
        m = timed("shadow rays: build", PL.brf_rays, r0, r1, events, ev_w, views, view_off, model, params,
                  ground_rho, plan.nbands, eps, ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf)
        if m == 0:
            continue
        vis[:m] = False
        p, d, idx = ray_o[:m].copy(), ray_d[:m].copy(), np.arange(m)
        tfar, endkind, hit = np.empty(m), np.empty(m, np.int64), np.empty(m, np.bool_)
        keys, order, scratch = (np.empty(m, np.int64) for _ in range(3))
        live = m
        while live > 0:
            timed("shadow rays: segment limits", K.segment_limits, p, d, live, lx, ly, z_top, halo, tfar, endkind)
            timed("shadow rays: order", coherent_order_into, p, d, live, keys, order, scratch)
            if single is None:
                timed("shadow rays: Embree occlusion", _occluded_chunk, occluded4, handle, p, d, tfar, offset, order,
                      0, live, hit)
            else:           # the same rays one at a time (rtcOccluded1), in the same order
                k = order[:live]
                o32 = np.ascontiguousarray(p[k] - offset, np.float32)
                d32 = np.ascontiguousarray(d[k], np.float32)
                t32 = np.ascontiguousarray(tfar[k], np.float32)
                t32 = np.where(t32 > tfar[k], np.nextafter(t32, np.float32(0)), t32)
                blocked = np.empty(live, np.uint8)
                timed("shadow rays: Embree occlusion", L.occluded_rays, single, handle, o32, d32, t32,
                      L.rayhit_buffer(live), blocked)
                hit[k] = blocked == 1
            clock["shadow queries"] += live
            live = timed("shadow rays: walls", V._advance, p, d, live, tfar, endkind, hit, lx, ly, halo, vis, idx)
        timed("shadow rays: tally", PL.add_visible, m, ray_slot, ray_share, ray_atom, ray_c, vis, acc)


def breakdown(title, geo, plan, emb, photons, batch, single=None):
    from canopyrt.trace.engine import BatchContext, trace_range

    ctx = BatchContext(geo, plan, emb, 1)
    written_out(ctx, 0, min(batch, 2048), defaultdict(float), single)   # a first call: nothing left to load
    clock = defaultdict(float)
    for first in range(0, photons, batch):
        acc, cnt = written_out(ctx, first, min(batch, photons - first), clock, single)
        ref, ref_cnt = trace_range(ctx, first, min(batch, photons - first))
        close = single is not None and np.allclose(acc, ref, rtol=1e-6, atol=1e-12)   # see the docstring
        if not ((np.array_equal(acc, ref) or close) and np.array_equal(cnt, ref_cnt)):
            raise SystemExit(f"{title}: the written-out loop no longer gives trace_range's tallies; "
                             "update this script to canopyrt.trace.batch.trace_batch")
    total = sum(v for k, v in clock.items() if k not in ("rays", "shadow queries"))
    print(f"\n{title}: {photons:,} photons in batches of {batch:,}, 1 thread; timed kernels {total:.2f} s, "
          f"{photons / total:,.0f} paths/s; tallies bitwise those of trace_range")
    print(f"   {'part':32s} {'s':>7s} {'share':>7s} {'ns/path':>9s}")
    for k, v in sorted(clock.items(), key=lambda kv: -kv[1]):
        if k in ("rays", "shadow queries"):
            continue
        print(f"   {k:32s} {v:7.3f} {100 * v / total:6.1f}% {1e9 * v / photons:9.0f}")
    print(f"   Embree nearest-hit queries: {1e9 * clock['Embree nearest hit'] / clock['rays']:.0f} ns a ray "
          f"({clock['rays'] / photons:.3f} per path)")
    if clock["shadow queries"]:
        q = clock["shadow queries"]
        print(f"   occlusion queries: {q / photons:.1f} per photon, "
              f"{q / clock['shadow rays: Embree occlusion'] / 1e6:.2f} M rays/s")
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
    breakdown("1. the trace benchmark scene", *capture(trace_throughput.scene_dict()), args.photons, DEFAULT_BATCH)
    brf = capture(peel_throughput.scene([{"kind": "brf", "name": "brf"}], 2000))
    four = breakdown("2. the peel-off benchmark, brf with 62 views", *brf, args.peel_photons, DEFAULT_BATCH)
    from canopyrt.trace.embree_lib import embree_library
    import numba
    numba.set_num_threads(1)                 # embree_lib.occluded_rays is a prange loop: one thread, as the rest
    one = breakdown("2b. the same, occlusion queries one ray at a time (rtcOccluded1)", *brf, args.peel_photons,
                    DEFAULT_BATCH, single=embree_library().rtcOccluded1)
    key = "shadow rays: Embree occlusion"
    print(f"\nocclusion queries four at a time against one at a time: {one[key] / four[key]:.2f}x the rays/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
