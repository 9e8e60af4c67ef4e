"""What the Embree device choices cost: instruction set, primitive kind and BVH build quality,
timed on the tracer's own rays (prints figures, asserts nothing).

The tracer calls the Embree 4 library that the embreex wheel ships directly
(``canopyrt.trace.embree_lib``), on a device pinned to one instruction set so that results are
bitwise equal on every x86-64 machine. This script replays the rays of one traced batch of the
benchmark canopy (``trace_throughput.scene_dict``, in the coherent order the tracer uses)
through ``rtcIntersect1`` from a numba ``prange`` loop on 1 and 2 threads, each scene built as
the tracer builds it (the plot's primitives once, its eight periodic neighbours as instances), for

1. every instruction set the processor has (``sse2``, ``sse4.2``, ``avx``, ``avx2``, ``avx512``)
   and Embree's own choice (``native``), triangles, medium build quality: what the pin costs;
2. leaves as Embree quads where two triangles of a leaf share an edge (the others as degenerate
   quads), which halves the primitives of square leaves, against triangles, on the pinned set;
3. build quality low / medium / high: build seconds and rays/s, on the pinned set;
4. the whole tracer (``canopyrt.run`` of the benchmark scene, 1e6 photons, 2 threads) with
   ``simulation.embree_isa = "pinned"`` and ``"native"``, in alternating pairs (the machine's
   speed drifts; the ratio is taken pair by pair): what the pin costs a run;
5. packets of four rays (``rtcIntersect4`` / ``rtcOccluded4``) against single rays, 1 thread,
   pinned set: the nearest hits of the logged rays in coherent order, and shadow rays from the
   logged scattering points (the origins of every query after the first) toward 62 views in
   two vertical planes (zenith -75 to 75 deg by 5 deg, as a default ``brf`` sensor), each
   point's views consecutive, in coherent order (the engine's occlusion queries go four at a
   time, ``canopyrt.trace.embree._occluded_chunk``); every packet answer checked against the
   single ray's.

Every route must return the same nearest hits as the tracer's own scene (checked; quads up to
rays along a leaf's diagonal, which the two splits of a quad may give to either half). Best
of 5 replays; the machine and the command are printed first. Other processes on the machine
slow some runs: rerun to see the spread.

    python3 benchmarks/embree_direct.py
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def pair_quads(tri: np.ndarray):
    """Quads from triangles ``(a, b, c)``, ``(a, c, d)`` sharing an edge (a leaf's fan), the
    rest as ``(a, b, c, c)``; and each quad's first triangle."""
    first = {}
    for j in range(tri.shape[0]):
        first.setdefault((int(tri[j, 0]), int(tri[j, 1])), j)
    used = np.zeros(tri.shape[0], bool)
    quads, owner = [], []
    for i in range(tri.shape[0]):
        if used[i]:
            continue
        a, b, c = (int(x) for x in tri[i])
        used[i] = True
        j = first.get((a, c))
        if j is not None and not used[j]:
            used[j] = True
            quads.append((a, b, c, int(tri[j, 2])))
        else:
            quads.append((a, b, c, c))
        owner.append(i)
    return np.ascontiguousarray(np.array(quads, dtype=np.uint32)), np.array(owner)


def processor_isas() -> list[str]:
    """The instruction sets Embree accepts on this processor (a device is made for each)."""
    from canopyrt.trace import embree_lib as L
    ok = []
    for isa in L.ISAS:
        try:
            L.Device(isa)
            ok.append(isa)
        except L.UnsupportedISAError:
            pass
    return ok


def main() -> int:
    sys.path.insert(0, HERE)
    import numba
    import trace_throughput as tt
    from figures import figure

    from canopyrt.results.provenance import machine_description
    from canopyrt.trace import embree_lib as L
    from canopyrt.trace.engine import BatchContext, logged_queries, ray_log, trace_range
    from canopyrt.trace.ray_order import coherent_order

    print(f"machine: {machine_description()}; numba {numba.__version__}")
    print("command: python3 benchmarks/embree_direct.py")
    if not L.X86_64:
        print("not an x86-64 processor: instruction sets cannot be pinned here; parts 2 and 3 only")
    geo, plan, emb, _ = tt.warm_up_and_capture()
    ctx = BatchContext(geo, plan, emb, tt.SEED)
    buffers = ray_log(40 * tt.RECORD_PHOTONS)
    trace_range(ctx, 0, tt.RECORD_PHOTONS, ray_log=buffers)
    log = logged_queries(buffers)
    nrays = sum(o.shape[0] for o, _, _ in log)
    t2 = np.asarray(geo.triangles)
    off = np.asarray(emb.offset, dtype=np.float64)
    v32 = np.ascontiguousarray((geo.vertices - off).astype(np.float32))
    t32 = np.ascontiguousarray(t2.astype(np.uint32))
    quads, owner = pair_quads(t2)
    lx, ly = geo.plot
    shifts = [(i * lx, j * ly, 0.0) for j in (-1, 0, 1) for i in (-1, 0, 1)]   # the periodic neighbours
    rays = []
    for o, d, tf in log:
        k = coherent_order(o, d)
        rays.append((np.ascontiguousarray(o[k] - off, np.float32), np.ascontiguousarray(d[k], np.float32),
                     np.ascontiguousarray(tf[k], np.float32), o[k], d[k], tf[k]))
    m = max(r[0].shape[0] for r in rays)
    buf, prim, thit = L.rayhit_buffer(m), np.empty(m, np.int32), np.empty(m, np.float32)
    ref_prim, ref_t = np.empty(m, np.int32), np.empty(m)
    lib = L.embree_library()
    print(f"rays: {nrays:,} in {len(log)} queries of one batch of {tt.RECORD_PHOTONS:,} photons; "
          f"{t32.shape[0]:,} triangles, {quads.shape[0]:,} quads; tracer's device: {L.isa_label(emb.isa)}")

    def query(scene, o32, d32, tf32):
        n = o32.shape[0]
        L.intersect_rays(lib.rtcIntersect1, scene.handle, o32, d32, tf32, buf[:n], prim[:n], thit[:n])

    def agrees(scene, own):
        for o32, d32, tf32, o, d, tf in rays:
            n = o32.shape[0]
            emb.intersect(o, d, tf, ref_prim[:n], ref_t[:n])
            query(scene, o32, d32, tf32)
            p = prim[:n] if own is None else np.where(prim[:n] >= 0, owner[np.maximum(prim[:n], 0)], -1)
            same = (p >= 0) == (ref_prim[:n] >= 0)
            if np.mean(same) < 1 - 1e-4 or np.max(np.abs(thit[:n] - ref_t[:n])) > 1e-4:
                return f"DISAGREES with the tracer's scene on {np.mean(~same):.2e} of the rays"
        return "same hits"

    def rate(scene, threads, repeats=5):
        numba.set_num_threads(threads)
        best = float("inf")
        try:
            for _ in range(repeats):
                t0 = time.perf_counter()
                for o32, d32, tf32, *_ in rays:
                    query(scene, o32, d32, tf32)
                best = min(best, time.perf_counter() - t0)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        return nrays / best / 1e6

    def case(label, isa, index, quality, own=None):
        dev = L.Device(isa)
        t0 = time.perf_counter()
        scene = dev.instances(dev.scene(v32, index, quality), shifts, quality)
        build = time.perf_counter() - t0
        check = agrees(scene, own)
        r1, r2 = rate(scene, 1), rate(scene, 2)
        print(f"   {label:<34}{build:>9.3f}{r1:>10.2f}{r2:>10.2f}   {check}")
        return r2, build

    head = f"   {'':<34}{'build s':>9}{'1 thr':>10}{'2 thr':>10}   (Mrays/s)"
    print("\n1. instruction set (triangles, medium quality)")
    print(head)
    isas = processor_isas() if L.X86_64 else []
    by_isa = {}
    for isa in isas + [None]:
        by_isa[isa], _ = case(L.isa_label(isa), isa, t32, "medium")
    pinned = L.DEFAULT_ISA
    if pinned in by_isa:
        print(f"   the pin ({pinned}) against the processor's own choice: "
              f"{by_isa[pinned] / by_isa[None]:.2f}x the rays/s on 2 threads")
        figure(f"Embree: pinned {pinned} / native rays/s, 2 threads", by_isa[pinned] / by_isa[None], "1")
    print(f"\n2. primitives (pinned {L.isa_label(pinned)}, medium quality)")
    print(head)
    tri_rate, _ = case("triangles", pinned, t32, "medium")
    quad_rate, _ = case("quads", pinned, quads, "medium", own=owner)
    figure("Embree: quads / triangles rays/s, 2 threads", quad_rate / tri_rate, "1")
    print(f"\n3. build quality (pinned {L.isa_label(pinned)}, triangles)")
    print(head)
    for quality in ("low", "medium", "high"):
        r2, build = case(quality, pinned, t32, quality)
        figure(f"Embree: rtcIntersect1 rays/s, {quality} build quality, 2 threads", r2, "Mrays/s")
    packets(lib, emb, geo, plan, log, pinned)
    if L.X86_64:
        tracer_pairs(tt)
    return 0


INVALID_ID = 0xFFFFFFFF     # Embree's RTC_INVALID_GEOMETRY_ID


def _intersect4_rays(intersect4, scene, o32, d32, tf32, prim_out, t_out):
    """Nearest hits four rays at a time through ``rtcIntersect4`` (an ``RTCRayHit4``: the
    twelve ray fields, then the hit's, four lanes each; ``primID`` at slot 68, ``geomID`` 72)."""
    raw = np.zeros(96 + 8 + 4, np.float32)
    skip = ((16 - raw.ctypes.data % 16) % 16) // 4
    r = raw[skip:skip + 96]
    valid = raw[skip + 96:skip + 100].view(np.int32)
    ri = r.view(np.uint32)
    n = o32.shape[0]
    for a in range(0, n, 4):
        lanes = min(4, n - a)
        for k in range(4):
            valid[k] = -1 if k < lanes else 0
            if k < lanes:
                i = a + k
                r[k], r[4 + k], r[8 + k], r[12 + k] = o32[i, 0], o32[i, 1], o32[i, 2], 0.0
                r[16 + k], r[20 + k], r[24 + k], r[28 + k] = d32[i, 0], d32[i, 1], d32[i, 2], 0.0
                r[32 + k] = tf32[i]
                ri[36 + k], ri[40 + k], ri[44 + k] = INVALID_ID, 0, 0
                ri[68 + k], ri[72 + k] = INVALID_ID, INVALID_ID
        intersect4(valid.ctypes.data, scene, r.ctypes.data, 0)
        for k in range(lanes):
            hit = ri[72 + k] != INVALID_ID
            prim_out[a + k] = ri[68 + k] if hit else -1
            t_out[a + k] = r[32 + k] if hit else tf32[a + k]


def packets(lib, emb, geo, plan, log, isa, views_per_plane: int = 31) -> None:
    """Part 5: packets of four against single rays (module docstring)."""
    import ctypes

    import numba
    from figures import figure

    from canopyrt.trace import embree_lib as L
    from canopyrt.trace import kernels as K
    from canopyrt.trace.embree import _occluded_chunk
    from canopyrt.trace.ray_order import coherent_order

    intersect4 = lib.rtcIntersect4
    intersect4.argtypes, intersect4.restype = [ctypes.c_void_p] * 4, None
    kernel = numba.njit(_intersect4_rays)
    numba.set_num_threads(1)
    try:
        handle, off = emb.kernel_args()[2], np.asarray(emb.offset, np.float64)
        rays = []
        for o, d, tf in log:
            k = coherent_order(o, d)
            rays.append((np.ascontiguousarray(o[k] - off, np.float32), np.ascontiguousarray(d[k], np.float32),
                         np.ascontiguousarray(tf[k], np.float32)))
        n = sum(r[0].shape[0] for r in rays)
        m = max(r[0].shape[0] for r in rays)
        buf = L.rayhit_buffer(m)
        p1, t1, p4, t4 = np.empty(m, np.int32), np.empty(m, np.float32), np.empty(m, np.int32), np.empty(m, np.float32)
        same, best1, best4 = True, np.inf, np.inf
        for _ in range(3):
            a = b = 0.0
            for o32, d32, tf32 in rays:
                q = o32.shape[0]
                t0 = time.perf_counter()
                L.intersect_rays(lib.rtcIntersect1, handle, o32, d32, tf32, buf[:q], p1[:q], t1[:q])
                a += time.perf_counter() - t0
                t0 = time.perf_counter()
                kernel(intersect4, handle, o32, d32, tf32, p4[:q], t4[:q])
                b += time.perf_counter() - t0
                same &= bool(np.array_equal(p1[:q], p4[:q]) and np.array_equal(t1[:q], t4[:q]))
            best1, best4 = min(best1, a), min(best4, b)
        # shadow rays: the scattering points of the log, each toward the views of two planes
        points = np.concatenate([o for o, _, _ in log[1:]])
        zen = np.radians(np.linspace(-75.0, 75.0, views_per_plane))
        views = np.concatenate([np.column_stack([np.sin(zen), np.zeros_like(zen), np.cos(zen)]),
                                np.column_stack([np.zeros_like(zen), np.sin(zen), np.cos(zen)])])
        so = np.repeat(points, views.shape[0], axis=0)
        sd = np.ascontiguousarray(np.tile(views, (points.shape[0], 1)))
        ns = so.shape[0]
        tfar, end = np.empty(ns), np.empty(ns, np.int64)
        lx, ly = geo.plot
        K.segment_limits(so, sd, ns, float(lx), float(ly), float(plan.z_top), float(plan.halo), tfar, end)
        order = coherent_order(so, sd)
        o32 = np.ascontiguousarray(so[order] - off, np.float32)
        d32 = np.ascontiguousarray(sd[order], np.float32)
        tf32 = np.ascontiguousarray(tfar[order], np.float32)
        tf32 = np.where(tf32 > tfar[order], np.nextafter(tf32, np.float32(0)), tf32)   # toward zero, as the engine
        hit1, hit4 = np.empty(ns, np.uint8), np.empty(ns, np.bool_)
        sbuf = L.rayhit_buffer(ns)
        s1 = s4 = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            L.occluded_rays(lib.rtcOccluded1, handle, o32, d32, tf32, sbuf, hit1)
            s1 = min(s1, time.perf_counter() - t0)
            t0 = time.perf_counter()
            _occluded_chunk(lib.rtcOccluded4, handle, so, sd, tfar, off, order, 0, ns, hit4)
            s4 = min(s4, time.perf_counter() - t0)
        differ = int(np.sum((hit1 == 1) != hit4[order]))
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    print(f"\n5. packets of four against single rays (pinned {L.isa_label(isa)}, 1 thread, best of 3)")
    print(f"   {'':<44}{'single':>9}{'packets':>9}{'ratio':>7}   (Mrays/s)")
    print(f"   {'nearest hits, the logged rays':<44}{n / best1 / 1e6:>9.2f}{n / best4 / 1e6:>9.2f}"
          f"{best1 / best4:>7.2f}   {'same hits' if same else 'DIFFERENT hits'}")
    print(f"   {f'occlusion, {points.shape[0]:,} points x {views.shape[0]} views':<44}{ns / s1 / 1e6:>9.2f}"
          f"{ns / s4 / 1e6:>9.2f}{s1 / s4:>7.2f}   {'same answers' if not differ else f'{differ} DIFFERENT answers'}"
          f" ({np.mean(hit1):.3f} blocked)")
    figure("Embree: packets of 4 / single rays, nearest hits, 1 thread", best1 / best4, "1")
    figure("Embree: packets of 4 / single rays, shadow rays toward 62 views, 1 thread", s1 / s4, "1")


def tracer_pairs(tt, pairs: int = 5, photons: int = 1_000_000) -> None:
    """Part 4: paths/s of the pinned and the native device, in alternating pairs."""
    import canopyrt
    from figures import figure

    def run(isa):
        d = tt.scene_dict()
        d["simulation"] = {"embree_isa": isa}
        ds = canopyrt.run(d, photons=photons, seed=tt.SEED, threads=2, progress=False)
        return ds.attrs["photons"] / ds.attrs["elapsed_s"]

    run("pinned"), run("native")                        # build both Embree scenes once
    rows = [(run("pinned"), run("native")) for _ in range(pairs)]
    ratios = sorted(p / n for p, n in rows)
    print(f"\n4. the tracer, {photons:,} photons on 2 threads, pinned against native, {pairs} pairs")
    print(f"   {'pair':>6}{'pinned paths/s':>16}{'native paths/s':>16}{'ratio':>8}")
    for k, (p, n) in enumerate(rows):
        print(f"   {k + 1:>6}{p:>16,.0f}{n:>16,.0f}{p / n:>8.3f}")
    print(f"   median ratio {np.median(ratios):.3f} (range {ratios[0]:.3f}-{ratios[-1]:.3f})")
    figure("trace: pinned / native paths/s (median of pairs), 2 threads", float(np.median(ratios)), "1")


if __name__ == "__main__":
    raise SystemExit(main())
