"""Photon tracer throughput on its benchmark canopy, against the raw Embree ceiling (prints
figures, asserts nothing).

Scene: 100,000 random square leaves (200,000 triangles, plus the pieces cut at the plot edges),
LAI 1 over a 10 x 10 m periodic plot, leaf centres at z in [1, 3] m, spherical leaf angles,
bi-Lambertian leaves with reflectance = transmittance = 0.45, Lambertian soil of reflectance
0.2, sun at zenith 30 deg, one band (550 nm), no diffuse light.

What it prints:

1. raw Embree rays/s on the rays the tracer itself shoots, in the Embree scene it builds (both
   taken from a warm-up ``canopyrt.run``): one batch of 65,536 photons is traced with a ray
   log, then every recorded query is replayed (a) through
   ``canopyrt.trace.embree.EmbreeScene.intersect`` (float64 in and out, conversion included)
   and (b) straight through ``rtcIntersect1`` of the same Embree device from a numba ``prange``
   loop on float32 copies made beforehand (``canopyrt.trace.embree_lib.intersect_rays``; no
   conversion timed), in photon order and (c) in the coherent order ``EmbreeScene.intersect``
   uses (``canopyrt.trace.ray_order``; the sort not timed); with 1 thread, and with 2
   (``intersect``: each query split in two halves, one per Python thread; direct: numba
   threads); each timed repeat replays the log several times (at least
   1e6 rays); best of 3, the cases taken in turn; ``cpu/wall`` (process
   CPU time over wall time) near the thread count shows the threads really ran at once, below
   it that another process held a core;
2. the tracer (``canopyrt.run``): complete photon paths/s and Embree rays/s (queries over
   elapsed time) for 1e6 photons at 1 and 2 threads, best of 2 after a warm-up run (which
   compiles or loads the numba kernels); Embree queries and events of each kind per path;
3. the ceiling: raw 2-thread rays/s over queries per path, next to the achieved paths/s;
4. peak resident memory of a fresh process tracing 1e6 photons and of one tracing 1e8 photons
   (1e7 with ``--quick``), and their ratio (one of 65,536 photons shows the set-up's share);
5. the targets, met or not: >= 850,000 complete paths/s on 2 cores, >= 90 % of the ceiling
   (raw direct Embree rays/s in coherent order on 2 threads over Embree queries per path), peak
   memory flat in photon count within 10 %; and what share of a path's time each throughput
   target leaves for everything the tracer does outside Embree's queries (a path takes at least
   its queries' time at the raw rate), beside today's share.

Other processes on the machine slow some runs; the load average is printed before and after
each part. The full run takes 5 to 8 minutes on two cores (the 1e8-photon process most of it):

    python3 benchmarks/trace_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import subprocess
import sys
import threading
import time
from importlib.metadata import version

import numpy as np

PLOT = 10.0
LEAVES = 100_000
RECORD_PHOTONS = 65_536
REPLAY_RAYS = 1_000_000       # at least this many rays per timed replay
TRACE_PHOTONS = 1_000_000
SEED = 1

TARGET_PATHS = 850_000        # complete paths/s on 2 cores
TARGET_CEILING = 0.90         # paths/s over (raw direct Embree rays/s / queries per path)
TARGET_MEMORY = 0.10          # peak RSS may grow by at most this much from 1e6 photons up


def scene_dict(leaves: int = LEAVES) -> dict:
    """The benchmark scene as a scene dict (see the module docstring), made of ``leaves``
    leaves (sized so that the LAI stays 1)."""
    # every leaf shape has area pi size^2: ``leaves`` leaves of that area on 100 m^2 give LAI 1
    size = float(np.sqrt(PLOT * PLOT / (leaves * np.pi)))
    return {
        "name": "trace-benchmark",
        "plot": {"size": [PLOT, PLOT]},
        "spectral": {"bands": [550.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": [0.45], "transmittance": [0.45]},
                      "soil": {"kind": "lambertian", "reflectance": [0.2]}},
        "canopy": [{"kind": "random_leaves", "name": "leaves", "lai": 1.0, "shape": "square", "size": size,
                    "height": [1.0, 3.0], "lad": "spherical", "material": "leaf", "seed": 1}],
        "ground": {"material": "soil"},
        "illumination": {"sun_zenith": 30.0, "sun_azimuth": 180.0, "diffuse_fraction": 0.0},
    }


# -- the child process of the memory measurement -------------------------------------------------

def child(photons: int) -> None:
    """Trace ``photons`` photons on 2 threads and print one JSON line: peak RSS (MB), timing."""
    import canopyrt
    ds = canopyrt.run(scene_dict(), photons=photons, seed=SEED, threads=2, progress=False)
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss   # kilobytes on Linux
    print(json.dumps({"photons": photons, "maxrss_mb": rss_kb / 1024.0, "elapsed_s": ds.attrs["elapsed_s"]}))


def run_child(photons: int) -> dict:
    p = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", str(photons)],
                       capture_output=True, text=True, check=False)
    if p.returncode != 0:
        raise RuntimeError(f"child process for {photons} photons failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


# -- helpers -------------------------------------------------------------------------------------

def machine_lines() -> list[str]:
    from canopyrt.results.provenance import cpu_model
    cpu = cpu_model()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return [
        f"date:     {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"platform: {platform.platform()}",
        f"cpu:      {cpu}, {os.cpu_count()} cores (usable: {usable})",
        f"python {platform.python_version()}, numpy {np.__version__}, numba {version('numba')}, "
        f"embreex {version('embreex')}",
    ]


def load() -> str:
    a = os.getloadavg()
    return f"load average {a[0]:.2f} / {a[1]:.2f} / {a[2]:.2f} (1 / 5 / 15 min)"


def on_threads(work):
    """Run every callable in ``work`` at once, each on its own Python thread."""
    ts = [threading.Thread(target=w) for w in work]
    for t in ts:
        t.start()
    for t in ts:
        t.join()


def exp10(n: int) -> str:
    """``1e8`` for 100_000_000."""
    e = int(round(np.log10(n)))
    return f"1e{e}" if 10 ** e == n else f"{n:,}"


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


# -- the measurement -----------------------------------------------------------------------------

def warm_up_and_capture(photons: int = 2 * RECORD_PHOTONS):
    """Run ``canopyrt.run`` once (compiling or loading the numba kernels) and capture the
    geometry, plan and Embree scene it hands to the engine, so the replay uses exactly the
    tracer's set-up. Returns (geo, plan, embree, seconds)."""
    import canopyrt
    from canopyrt.trace import engine

    seen = {}
    original = engine.trace

    def spy(geo, plan, embree, *args, **kwargs):
        seen.update(geo=geo, plan=plan, embree=embree)
        return original(geo, plan, embree, *args, **kwargs)

    engine.trace = spy
    try:
        t0 = time.perf_counter()
        canopyrt.run(scene_dict(), photons=photons, seed=SEED, threads=2, progress=False)
        seconds = time.perf_counter() - t0
    finally:
        engine.trace = original
    if not seen:
        raise RuntimeError("canopyrt.run did not call canopyrt.trace.engine.trace: update this benchmark")
    return seen["geo"], seen["plan"], seen["embree"], seconds


DIRECT = "direct rtcIntersect1, float32"
DIRECT_COHERENT = "direct rtcIntersect1, coherent"


def raw_replay(geo, plan, emb, repeats: int = 3) -> dict:
    """Part 1: record one batch's Embree queries, replay them; returns rays/s by case."""
    import numba

    from canopyrt.trace import embree_lib as L
    from canopyrt.trace.engine import BatchContext, logged_queries, ray_log, trace_range
    from canopyrt.trace.ray_order import coherent_order

    ctx = BatchContext(geo, plan, emb, SEED)
    buffers = ray_log(40 * RECORD_PHOTONS)
    trace_range(ctx, 0, RECORD_PHOTONS, ray_log=buffers)
    log = logged_queries(buffers)
    nrays = sum(o.shape[0] for o, _, _ in log)
    sizes = [o.shape[0] for o, _, _ in log]
    passes = -(-REPLAY_RAYS // nrays)      # replays per timed repeat: about a second of work
    print(f"\n1. raw Embree on the tracer's own rays: one batch of {RECORD_PHOTONS:,} photons, "
          f"{len(log)} queries, {nrays:,} rays ({nrays / RECORD_PHOTONS:.3f} per path); "
          f"query sizes {sizes[0]:,} ... {sizes[-1]:,}; each repeat replays them {passes} times; "
          f"best of {repeats}; Embree device isa {L.isa_label(emb.isa)}")
    print(f"   {load()}")

    # float64 halves for EmbreeScene.intersect (views: rows are contiguous), outputs
    def halves(n):
        return [(0, n // 2), (n // 2, n)]

    q64 = []     # per query: [(o, d, tf, prim, t) for each half]
    for o, d, tf in log:
        n = o.shape[0]
        q64.append([(o[a:b], d[a:b], tf[a:b], np.empty(b - a, np.int32), np.empty(b - a))
                    for a, b in halves(n)])
    full64 = [(o, d, tf, np.empty(o.shape[0], np.int32), np.empty(o.shape[0])) for o, d, tf in log]

    # float32 copies for the direct route (rtcIntersect1 from a numba prange loop), made now
    off = emb.offset

    def float32_copies(queries):
        return [(np.ascontiguousarray(o - off, np.float32), np.ascontiguousarray(d, np.float32),
                 np.ascontiguousarray(tf, np.float32)) for o, d, tf in queries]

    full32 = float32_copies(log)
    # the same rays in the order EmbreeScene.intersect hands them to Embree (sorting not timed)
    full32c = float32_copies([(o[k], d[k], tf[k]) for o, d, tf in log for k in [coherent_order(o, d)]])
    lib, handle = emb._device.lib, emb._scene.handle
    m = max(sizes)
    buf, prim32, t32 = L.rayhit_buffer(m), np.empty(m, np.int32), np.empty(m, np.float32)

    def es_serial(i):
        for _ in range(passes):
            for o, d, tf, p, t in full64:
                emb.intersect(o, d, tf, p, t)

    def es_internal2(i):
        for _ in range(passes):
            for o, d, tf, p, t in full64:
                emb.intersect(o, d, tf, p, t, threads=2)

    def es_half(h):
        def go():
            for _ in range(passes):
                for q in q64:
                    o, d, tf, p, t = q[h]
                    emb.intersect(o, d, tf, p, t)
        return go

    def direct(threads, whole):
        def go(i):
            numba.set_num_threads(threads)
            try:
                for _ in range(passes):
                    for o32, d32, tf32 in whole:
                        n = o32.shape[0]
                        L.intersect_rays(lib.rtcIntersect1, handle, o32, d32, tf32, buf[:n], prim32[:n], t32[:n])
            finally:
                numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        return go

    cases = [
        ("EmbreeScene.intersect", 1, es_serial),
        ("EmbreeScene.intersect", 2, lambda i: on_threads([es_half(0), es_half(1)])),
        ("EmbreeScene.intersect(threads=2)", 2, es_internal2),
        (DIRECT, 1, direct(1, full32)),
        (DIRECT, 2, direct(2, full32)),
        (DIRECT_COHERENT, 1, direct(1, full32c)),
        (DIRECT_COHERENT, 2, direct(2, full32c)),
    ]
    direct(1, full32)(0)                   # compile or load the replay kernel
    for o, d, tf, p, t in full64:          # hit fraction, a sanity figure
        emb.intersect(o, d, tf, p, t)
    hits = sum(int((p >= 0).sum()) for _, _, _, p, _ in full64)
    print(f"   {'replay':<36}{'threads':>8}{'Mrays/s':>10}{'cpu/wall':>10}")
    # round robin (every case once per repeat), so a burst of load elsewhere spoils one
    # repeat of several cases rather than every repeat of one case
    best = {}
    for i in range(repeats):
        for label, threads, fn in cases:
            c0, w0 = time.process_time(), time.perf_counter()
            fn(i)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            if (label, threads) not in best or wall < best[(label, threads)][0]:
                best[(label, threads)] = (wall, cpu)
    rates = {}
    for label, threads, _ in cases:
        wall, cpu = best[(label, threads)]
        rates[(label, threads)] = passes * nrays / wall
        print(f"   {label:<36}{threads:>8}{passes * nrays / wall / 1e6:>10.3f}{cpu / wall:>10.2f}")
    print(f"   hit fraction of the replayed rays {hits / nrays:.4f}; 2 vs 1 thread: intersect "
          f"{rates[('EmbreeScene.intersect', 2)] / rates[('EmbreeScene.intersect', 1)]:.2f}x, direct "
          f"{rates[(DIRECT, 2)] / rates[(DIRECT, 1)]:.2f}x")
    print(f"   {load()}")
    return {"es1": rates[("EmbreeScene.intersect", 1)], "es2": rates[("EmbreeScene.intersect", 2)],
            "direct1": rates[(DIRECT, 1)], "direct2": rates[(DIRECT, 2)],
            "coherent2": rates[(DIRECT_COHERENT, 2)],
            "replay_queries_per_path": nrays / RECORD_PHOTONS}


def tracer(repeats: int = 2) -> dict:
    """Part 2: canopyrt.run at 1 and 2 threads; returns the best Dataset attrs per thread count."""
    import canopyrt

    sd = scene_dict()
    print(f"\n2. the tracer, canopyrt.run, {TRACE_PHOTONS:,} photons, best of {repeats} (after the warm-up run)")
    print(f"   {load()}")
    best = {}
    for _ in range(repeats):          # round robin, as in part 1
        for threads in (1, 2):
            ds = canopyrt.run(sd, photons=TRACE_PHOTONS, seed=SEED, threads=threads, progress=False)
            a = dict(ds.attrs)
            if threads not in best or a["elapsed_s"] < best[threads]["elapsed_s"]:
                best[threads] = a
    print(f"   {'threads':>7}{'elapsed s':>11}{'paths/s':>12}{'Embree Mrays/s':>16}")
    for threads, a in best.items():
        el = a["elapsed_s"]
        print(f"   {threads:>7}{el:>11.3f}{a['photons'] / el:>12,.0f}"
              f"{a['rays_embree_queries'] / el / 1e6:>16.3f}")
    print(f"   2 vs 1 thread: {best[1]['elapsed_s'] / best[2]['elapsed_s']:.2f}x")
    a = best[2]
    print("   per complete path (2-thread run; counts do not depend on the thread count):")
    keys = [k for k in a if k.startswith("rays_")]
    for k in keys:
        print(f"     {k[5:]:<22}{a[k] / a['photons']:>10.4f}{a[k]:>14,}")
    same = all(best[1][k] == best[2][k] for k in keys)
    print(f"   ray counters equal at 1 and 2 threads: {same}")
    print(f"   {load()}")
    return best


def memory(quick: bool) -> dict:
    """Part 4: peak RSS of fresh processes at 1e6 and 1e8 (1e7 quick) photons."""
    big = 10_000_000 if quick else 100_000_000
    print("\n4. peak resident memory of a fresh process (canopyrt.run on 2 threads, ru_maxrss)"
          + (" -- QUICK: 1e7 photons instead of 1e8" if quick else ""))
    print(f"   {load()}")
    rows = []
    for n in (RECORD_PHOTONS, TRACE_PHOTONS, big):   # the first: set-up cost, for reference
        t0 = time.perf_counter()
        r = run_child(n)
        r["wall_s"] = time.perf_counter() - t0
        rows.append(r)
    print(f"   {'photons':>13}{'peak RSS MB':>13}{'trace s':>10}{'paths/s':>12}{'process s':>11}")
    for r in rows:
        print(f"   {r['photons']:>13,}{r['maxrss_mb']:>13.1f}{r['elapsed_s']:>10.1f}"
              f"{r['photons'] / r['elapsed_s']:>12,.0f}{r['wall_s']:>11.1f}")
    ratio = rows[2]["maxrss_mb"] / rows[1]["maxrss_mb"]
    print(f"   ratio {exp10(rows[2]['photons'])} / {exp10(rows[1]['photons'])} photons: {ratio:.3f}")
    print(f"   {load()}")
    return {"rows": rows, "ratio": ratio, "big": big}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="measure memory at 1e6 and 1e7 photons instead of 1e6 and 1e8")
    ap.add_argument("--child", type=int, metavar="PHOTONS", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        child(args.child)
        return

    print("canopyrt photon tracer throughput" + (" (--quick)" if args.quick else ""))
    for line in machine_lines():
        print(line)
    print(load())

    geo, plan, emb, warm = warm_up_and_capture()
    print(f"scene: {geo.entries[0].leaves:,} leaves, {geo.ntriangles:,} triangles "
          f"({emb.ntriangles:,} in Embree), LAI {geo.lai():.4f}, leaf rho = tau = 0.45, soil 0.2, "
          f"sun zenith 30 deg, 550 nm, no diffuse light")
    print(f"warm-up: canopyrt.run of {2 * RECORD_PHOTONS:,} photons on 2 threads, {warm:.1f} s "
          f"(geometry, Embree build, numba compilation or cache load)")
    print("effects: " + "; ".join(str(e) for e in plan.effects))

    raw = raw_replay(geo, plan, emb)
    best = tracer()

    a2 = best[2]
    qpp = a2["rays_embree_queries"] / a2["photons"]
    paths2 = a2["photons"] / a2["elapsed_s"]
    print(f"\n3. the ceiling: raw 2-thread rays/s over {qpp:.3f} Embree queries per path")
    print(f"   {'raw rays on 2 threads':<36}{'Mrays/s':>10}{'paths/s ceiling':>17}{'achieved':>11}{'share':>8}")
    for label, key in ((DIRECT, "direct2"), (DIRECT_COHERENT, "coherent2"),
                       ("EmbreeScene.intersect", "es2")):
        ceiling = raw[key] / qpp
        print(f"   {label:<36}{raw[key] / 1e6:>10.3f}{ceiling:>17,.0f}{paths2:>11,.0f}{paths2 / ceiling:>8.1%}")

    mem = memory(args.quick)

    print("\n5. targets")
    of_ceiling = paths2 / (raw["coherent2"] / qpp)
    grow = mem["ratio"] - 1.0
    print(f"   {'target':<48}{'figure':>14}  verdict")
    print(f"   {'>= 850,000 complete paths/s on 2 cores':<48}{paths2:>14,.0f}  {verdict(paths2 >= TARGET_PATHS)}")
    print(f"   {'>= 90 % of raw direct Embree rays/s / queries':<48}{of_ceiling:>14.1%}  "
          f"{verdict(of_ceiling >= TARGET_CEILING)}")
    label = f"peak memory flat within 10 % (1e6 -> {exp10(mem['big'])})"
    print(f"   {label:<48}{grow:>+14.1%}  {verdict(abs(grow) <= TARGET_MEMORY)}"
          + ("  (--quick: 1e7, not 1e8)" if args.quick else ""))
    # what each throughput target leaves for everything outside Embree's queries: a path's time is
    # at least its queries' time at the raw rate, so paths/s = ceiling * (1 - share outside)
    ceiling2 = raw["coherent2"] / qpp
    print("\n   what the throughput targets leave for the work outside Embree's queries (events, limits,")
    print("   ordering, compaction), as a share of a path's time, at today's raw rate:")
    print(f"   {'':<48}{'allowed':>14}  today")
    for label, need in ((f"{TARGET_PATHS:,.0f} paths/s", TARGET_PATHS / ceiling2),
                        (f"{TARGET_CEILING:.0%} of the ceiling", TARGET_CEILING)):
        allowed = f"{1.0 - need:.1%}" if need <= 1.0 else "none (above the ceiling)"
        print(f"   {label:<48}{allowed:>14}  {1.0 - of_ceiling:.1%}")
    print(f"\n{load()}")
    from figures import figure
    figure("trace: complete photon paths/s, 2 threads", paths2, "paths/s", TARGET_PATHS)
    figure("trace: complete photon paths/s, 1 thread", best[1]["photons"] / best[1]["elapsed_s"], "paths/s")
    figure("trace: paths/s over the direct Embree ceiling (raw rays/s / queries per path), 2 threads",
           100 * of_ceiling, "%", 100 * TARGET_CEILING)
    figure("trace: raw Embree rays/s on the tracer's rays (EmbreeScene.intersect), 2 threads", raw["es2"] / 1e6,
           "Mrays/s")
    figure("trace: raw direct Embree rays/s on the tracer's rays (coherent), 2 threads", raw["coherent2"] / 1e6,
           "Mrays/s")
    figure("trace: Embree queries per path", qpp, "1")
    figure(f"trace: peak memory growth 1e6 -> {exp10(mem['big'])} photons", 100 * abs(grow), "%",
           100 * TARGET_MEMORY, "<=")


if __name__ == "__main__":
    main()
