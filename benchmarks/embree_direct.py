"""Is the Embree binding the tracer's bottleneck? Raw ray rates through embreex against direct
calls of Embree's ``rtcIntersect1`` from a numba ``prange`` loop (prints figures, asserts
nothing).

The tracer reaches 75-80 % of embreex's rays/s (``benchmarks/trace_throughput.py``). This script
asks whether a lower-level route would raise that ceiling: it loads the Embree 4 library that
the embreex wheel ships (``embreex.libs/libembree4*.so``; Linux wheels only: elsewhere it says so
and stops), builds the same scene with Embree's C API through ctypes, and replays the rays of
one traced batch of the benchmark canopy (``trace_throughput.scene_dict``) through

1. ``canopyrt.trace.embree.EmbreeScene.intersect`` (embreex), 1 and 2 threads;
2. a numba ``prange`` loop calling ``rtcIntersect1`` per ray (no Python, no float32 copies),
   1 and 2 numba threads, triangles (the scene as the tracer builds it);
3. the same with leaves as Embree quads where two triangles of a leaf share an edge (the
   others as degenerate quads), which halves the primitives of square leaves.

Every route must return the same nearest hits (checked). Best of 5 replays; the machine and
the command are printed first. Other processes on the machine slow some runs: rerun to see the spread.

    python3 benchmarks/embree_direct.py
"""

from __future__ import annotations

import ctypes
import glob
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
INVALID = 0xFFFFFFFF
RTC_GEOMETRY_TYPE_TRIANGLE, RTC_GEOMETRY_TYPE_QUAD = 0, 1
RTC_BUFFER_TYPE_INDEX, RTC_BUFFER_TYPE_VERTEX = 0, 1
RTC_FORMAT_UINT3, RTC_FORMAT_UINT4, RTC_FORMAT_FLOAT3 = 0x5003, 0x5004, 0x9003
RTC_BUILD_QUALITY_MEDIUM = 1


def load_embree():
    """The Embree 4 library of the embreex wheel, with the few C functions used here typed."""
    import embreex
    found = glob.glob(os.path.join(os.path.dirname(embreex.__file__) + ".libs", "libembree4*.so*"))
    if not found:
        return None
    lib = ctypes.CDLL(found[0])
    vp, ci, cu, cs = ctypes.c_void_p, ctypes.c_int, ctypes.c_uint, ctypes.c_size_t
    for name, args, res in (("rtcNewDevice", [ctypes.c_char_p], vp), ("rtcNewScene", [vp], vp),
                            ("rtcNewGeometry", [vp, ci], vp),
                            ("rtcSetSharedGeometryBuffer", [vp, ci, cu, ci, vp, cs, cs, cs], None),
                            ("rtcCommitGeometry", [vp], None), ("rtcAttachGeometry", [vp, vp], cu),
                            ("rtcReleaseGeometry", [vp], None), ("rtcCommitScene", [vp], None),
                            ("rtcSetSceneBuildQuality", [vp, ci], None), ("rtcGetDeviceError", [vp], ci),
                            ("rtcIntersect1", [vp, vp, vp], None)):
        f = getattr(lib, name)
        f.argtypes, f.restype = args, res
    return lib


def build(lib, vertices32, index, quads: bool):
    """A committed Embree scene of one triangle or quad mesh (arrays must outlive it)."""
    dev = lib.rtcNewDevice(None)
    scene = lib.rtcNewScene(dev)
    g = lib.rtcNewGeometry(dev, RTC_GEOMETRY_TYPE_QUAD if quads else RTC_GEOMETRY_TYPE_TRIANGLE)
    lib.rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, vertices32.ctypes.data,
                                   0, 12, vertices32.shape[0] - 1)   # the last row pads Embree's 16-byte reads
    lib.rtcSetSharedGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT4 if quads else RTC_FORMAT_UINT3,
                                   index.ctypes.data, 0, 16 if quads else 12, index.shape[0])
    lib.rtcCommitGeometry(g)
    lib.rtcAttachGeometry(scene, g)
    lib.rtcReleaseGeometry(g)
    lib.rtcSetSceneBuildQuality(scene, RTC_BUILD_QUALITY_MEDIUM)
    lib.rtcCommitScene(scene)
    if lib.rtcGetDeviceError(dev) != 0:
        raise RuntimeError(f"Embree error {lib.rtcGetDeviceError(dev)}")
    return scene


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


def make_kernel(intersect1):
    import numba
    from numba import prange

    @numba.njit(parallel=True, nogil=True)
    def trace_rays(scene, o, d, tfar, off, buf, prim, thit):
        """Nearest hit per ray via rtcIntersect1; ``buf`` rows are RTCRayHit structs (96 B)."""
        for i in prange(o.shape[0]):
            b = buf[i]
            bi = b.view(np.uint32)
            b[0] = o[i, 0] - off[0]
            b[1] = o[i, 1] - off[1]
            b[2] = o[i, 2] - off[2]
            b[3] = 0.0                                  # tnear
            b[4] = d[i, 0]
            b[5] = d[i, 1]
            b[6] = d[i, 2]
            b[7] = 0.0                                  # time
            b[8] = tfar[i]
            bi[9] = INVALID                             # mask
            bi[10] = 0
            bi[11] = 0
            bi[17] = INVALID                            # primID
            bi[18] = INVALID                            # geomID
            intersect1(scene, b.ctypes.data, 0)
            if bi[18] != INVALID:
                prim[i] = bi[17]
                thit[i] = b[8]
            else:
                prim[i] = -1
                thit[i] = tfar[i]
    return trace_rays


def main() -> int:
    sys.path.insert(0, HERE)
    import numba
    import trace_throughput as tt
    from canopyrt.results.provenance import machine_description
    from canopyrt.trace.engine import _Context, _trace_batch
    from figures import figure
    from canopyrt.trace.halo import halo_copies

    print(f"machine: {machine_description()}; numba {numba.__version__}")
    print("command: python3 benchmarks/embree_direct.py")
    lib = load_embree()
    if lib is None:
        print("no libembree4 shared library beside embreex (only Linux wheels ship one): nothing to compare")
        return 0
    geo, plan, emb, _ = tt.warm_up_and_capture()
    ctx = _Context(geo, plan, emb, tt.SEED)
    log: list = []
    _trace_batch(ctx, 0, tt.RECORD_PHOTONS, ray_log=log)
    nrays = sum(o.shape[0] for o, _, _ in log)
    v2, t2, _ = halo_copies(geo.vertices, geo.triangles, geo.plot, plan.halo)
    off = np.asarray(emb.offset, dtype=np.float64)
    v32 = np.ascontiguousarray(np.vstack([(v2 - off).astype(np.float32), np.zeros((1, 3), np.float32)]))
    t32 = np.ascontiguousarray(t2.astype(np.uint32))
    quads, owner = pair_quads(t2)
    scenes = {"triangles": (build(lib, v32, t32, False), None),
              f"quads ({quads.shape[0]:,} for {t2.shape[0]:,} triangles)": (build(lib, v32, quads, True), owner)}
    kernel = make_kernel(lib.rtcIntersect1)
    m = max(o.shape[0] for o, _, _ in log)
    buf = np.zeros((m, 24), np.float32)
    prim, thit = np.empty(m, np.int32), np.empty(m)
    ref_prim, ref_t = np.empty(m, np.int32), np.empty(m)
    print(f"rays: {nrays:,} in {len(log)} queries of one batch of {tt.RECORD_PHOTONS:,} photons")

    def best_of(fn, repeats=5):
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
        return nrays / best / 1e6

    for threads in (1, 2):
        rate = best_of(lambda: [emb.intersect(o, d, tf, prim[:o.shape[0]], thit[:o.shape[0]], threads=threads)
                                for o, d, tf in log])
        print(f"embreex (EmbreeScene.intersect), {threads} thread(s): {rate:.2f} Mrays/s")
        figure(f"Embree: embreex, {threads} thread(s)", rate, "Mrays/s")
    for label, (scene, own) in scenes.items():
        for o, d, tf in log:                     # same nearest hits as embreex
            n = o.shape[0]
            emb.intersect(o, d, tf, ref_prim[:n], ref_t[:n])
            kernel(scene, o, d, tf, off, buf[:n], prim[:n], thit[:n])
            p = prim[:n] if own is None else np.where(prim[:n] >= 0, own[np.maximum(prim[:n], 0)], -1)
            hit = ref_prim[:n] >= 0
            same = (p >= 0) == hit
            if not np.all(same) or np.max(np.abs(thit[:n] - ref_t[:n])) > 1e-4:
                print(f"  {label}: {np.mean(~same):.2e} of the rays disagree with embreex on hit/miss")
                break
        for threads in (1, 2):
            numba.set_num_threads(threads)
            rate = best_of(lambda: [kernel(scene, o, d, tf, off, buf[:o.shape[0]], prim[:o.shape[0]],
                                           thit[:o.shape[0]]) for o, d, tf in log])
            print(f"rtcIntersect1 from numba, {label}, {threads} thread(s): {rate:.2f} Mrays/s")
            figure(f"Embree: rtcIntersect1 from numba, {label.split(' (')[0]}, {threads} thread(s)", rate, "Mrays/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
