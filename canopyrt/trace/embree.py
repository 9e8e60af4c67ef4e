"""The Embree boundary: batched nearest-hit and occlusion queries on the scene triangles.

::

    from canopyrt.trace.embree import EmbreeScene
    es = EmbreeScene(geo.vertices, geo.triangles)
    prim = np.empty(n, np.int32); t = np.empty(n)
    es.intersect(origins, directions, tfar, prim, t, threads=2)   # prim = -1: no hit within tfar

Everything outside this module is float64; float32 exists only here, in the arrays handed to
Embree (through ``embreex``). Coordinates are shifted by ``offset`` before the conversion, so a
plot far from the origin (e.g. UTM coordinates near 1e5 m) keeps float32 resolution
(``offset`` near the plot's corner).

What ``embreex`` 4.4 does, found by experiment and by reading its source (what shows through
this class is pinned by ``tests/test_trace_embree.py``):

- ``EmbreeScene.run(origins, directions, dists=tfar, query="INTERSECT", output=1)`` takes
  float32 arrays only (float64 raises "Buffer dtype mismatch"; strided views are accepted and
  read in place). ``dists`` is the per-ray ``tfar``; it is *overwritten in place* with the hit
  distance and returned as ``"tfar"`` (a miss leaves it unchanged). A miss gives ``primID`` =
  ``geomID`` = -1. ``output=1`` also allocates ``u``, ``v``, ``Ng`` and ``geomID``.
- The lengths of ``dists`` and ``directions`` are not checked against ``origins`` (a short
  array is read past its end), nor is the second dimension (must be 3); a ``directions`` of
  shape (1, 3) is used for every ray. This class checks all of it before calling.
- ``tnear`` is always 0: a ray whose origin lies exactly on a triangle may report it at
  ``t = 0`` (robust mode always does; the non-robust mode used here does not promise either);
  ``tfar = inf`` is fine; a hit at exactly ``t = tfar`` counts. The caller offsets new origins
  off the surface they leave.
- ``query="OCCLUDED"`` returns 0 (blocked within tfar) or -1 per ray; ``"DISTANCE"`` returns
  only ``tfar`` and ``output=0`` only ``primID``. There is no call returning just ``primID``
  and ``tfar``; ``output=1`` costs no measurable extra time on 200,000 triangles (the traversal
  dominates: 0.7 to 1 us per ray on one core), so it is what :meth:`intersect` uses.
- The ray loop runs without the GIL, so Python threads run at once: with two threads on a
  two-core machine the process uses 1.9 to 2 CPU-seconds per second and gives about twice the
  rays per second of one thread (``benchmarks/embree_rays.py``). The scene is built (BVH
  commit) in the constructor here, not lazily on the first query as embreex would; most of
  the constructor's time is embreex copying vertices and indices element by element in Python
  (about 0.18 s for 200,000 triangles; the BVH build itself takes about 0.05 s).
- Overhead per call: about 2.5 us for ``run`` itself; about 9 us for :meth:`intersect` with one
  ray (checks, three small numba kernels, slicing), i.e. negligible from a few thousand rays
  on. A hand-off to a pool thread adds about 20 us, hence at least :data:`MIN_CHUNK` rays per chunk.
- The (3,) direction form maps onto embreex's one-direction-for-all-rays mode (no (n, 3)
  float32 copy).

Every batch is handed to Embree in a memory-coherent order (:mod:`canopyrt.trace.ray_order`:
direction octant, then Morton order of the origins) and the answers are written back in the
caller's order. Embree answers each ray on its own, so the results are exactly those of the
caller's order; only the traversal's cache misses change (``benchmarks/trace_throughput.py``
replays the tracer's rays both ways).
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from .ray_order import coherent_order

__all__ = ["EmbreeScene", "MIN_CHUNK"]

#: Fewest rays per thread: a batch of ``n`` rays uses at most ``ceil(n / MIN_CHUNK)`` threads.
MIN_CHUNK = 1024

_pools: dict[int, ThreadPoolExecutor] = {}
_pools_lock = threading.Lock()


def _pool(workers: int) -> ThreadPoolExecutor:
    with _pools_lock:
        pool = _pools.get(workers)
        if pool is None:
            pool = _pools[workers] = ThreadPoolExecutor(max_workers=workers,
                                                        thread_name_prefix="canopyrt-embree")
        return pool


@njit(cache=True, nogil=True)
def _pack(origins, directions, tfar, offset, order, a, o32, d32, t32):
    """float64 -> float32 for the rays ``order[a:a + len(o32)]``: origins shifted by
    ``offset``; ``tfar`` rounded toward zero (so a float32 hit never lies beyond the float64
    ``tfar``). One shared direction (``directions`` of one row) is copied once."""
    shared = directions.shape[0] == 1
    for r in range(o32.shape[0]):
        i = order[a + r]
        for k in range(3):
            o32[r, k] = origins[i, k] - offset[k]
        x = tfar[i]
        t = np.float32(x)
        if t > x:
            t = np.nextafter(t, np.float32(0.0))
        t32[r] = t
        if not shared:
            for k in range(3):
                d32[r, k] = directions[i, k]
    if shared:
        for k in range(3):
            d32[0, k] = directions[0, k]


@njit(cache=True, nogil=True)
def _unpack(prim32, t32, tfar, order, a, prim_out, t_out):
    """Embree's float32/int32 answers for the rays ``order[a:...]`` -> the caller's arrays, in
    the caller's order; a miss gets ``t = tfar``."""
    for r in range(prim32.shape[0]):
        i = order[a + r]
        p = prim32[r]
        prim_out[i] = p
        t_out[i] = tfar[i] if p < 0 else np.float64(t32[r])


@njit(cache=True, nogil=True)
def _unpack_occluded(ids, order, a, hit_out):
    for r in range(ids.shape[0]):
        hit_out[order[a + r]] = ids[r] >= 0


@njit(cache=True, nogil=True)
def _count_bad_tfar(tfar):
    bad = 0
    for i in range(tfar.shape[0]):
        if not (tfar[i] >= 0.0):
            bad += 1
    return bad


def _check_float64(name, a, shape):
    if not isinstance(a, np.ndarray):
        raise ValueError(f"{name} must be a numpy array of float64, got {type(a).__name__}")
    if a.dtype != np.float64:
        raise ValueError(f"{name} must have dtype float64, got {a.dtype} (convert with .astype(np.float64))")
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")


def _check_out(name, a, n, dtype):
    if not isinstance(a, np.ndarray):
        raise ValueError(f"{name} must be a numpy array of {np.dtype(dtype)}, got {type(a).__name__}")
    if a.dtype != dtype:
        raise ValueError(f"{name} must have dtype {np.dtype(dtype)}, got {a.dtype}: it is written in place, "
                         f"allocate it with np.empty({n}, np.{np.dtype(dtype).name})")
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not a.flags.writeable:
        raise ValueError(f"{name} is read-only: it is written in place")


class EmbreeScene:
    """An Embree BVH over triangles, queried with batches of rays from any number of threads.

    ``vertices``: (V, 3) float coordinates, m; ``triangles``: (T, 3) integer vertex indices
    (``0 <= index < V``); ``offset``: (3,) m, subtracted from vertices and ray origins before
    they are rounded to float32 (choose it near the geometry when coordinates are large). A
    scene with no triangles is valid: every ray misses and Embree is never called.

    Attributes: ``ntriangles``; ``offset`` ((3,) float64); ``build_seconds`` (dict: ``"mesh"``,
    the float32 conversion and copy into Embree's buffers, ``"bvh"``, the BVH build).
    """

    def __init__(self, vertices, triangles, *, offset=(0.0, 0.0, 0.0)):
        v = np.asarray(vertices)
        tri = np.asarray(triangles)
        if v.ndim != 2 or v.shape[1] != 3 or not np.issubdtype(v.dtype, np.floating):
            raise ValueError(f"vertices must be a (V, 3) float array (m), got shape {v.shape} dtype {v.dtype}")
        if tri.ndim != 2 or tri.shape[1] != 3 or not np.issubdtype(tri.dtype, np.integer):
            raise ValueError(f"triangles must be a (T, 3) integer array of vertex indices, "
                             f"got shape {tri.shape} dtype {tri.dtype}")
        off = np.asarray(offset, dtype=np.float64)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise ValueError(f"offset must be 3 finite numbers (m), got {offset!r}")
        if v.shape[0] >= 2**31 or tri.shape[0] >= 2**31:
            raise ValueError("at most 2**31 - 1 vertices and triangles")
        if tri.size and (tri.min() < 0 or tri.max() >= v.shape[0]):
            raise ValueError(f"triangle vertex indices must lie in [0, {v.shape[0] - 1}] ({v.shape[0]} vertices), "
                             f"got [{tri.min()}, {tri.max()}]")
        if not np.all(np.isfinite(v)):
            raise ValueError("vertices must be finite (found NaN or inf)")
        self.offset = off
        self.ntriangles = int(tri.shape[0])
        self.build_seconds = {"mesh": 0.0, "bvh": 0.0}
        self._scene = None
        if self.ntriangles == 0:
            return
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        t0 = time.perf_counter()
        v32 = np.ascontiguousarray(v - off, dtype=np.float32)
        scene = rtcore_scene.EmbreeScene(robust=False)
        self._mesh = TriangleMesh(scene, v32, np.ascontiguousarray(tri, dtype=np.int32))
        t1 = time.perf_counter()
        # embreex commits (builds the BVH) on the first query: do it now, with no rays
        scene.run(np.empty((0, 3), np.float32), np.empty((0, 3), np.float32),
                  dists=np.empty(0, np.float32), query="INTERSECT", output=0)
        self.build_seconds = {"mesh": t1 - t0, "bvh": time.perf_counter() - t1}
        self._scene = scene

    def __repr__(self):
        return f"EmbreeScene({self.ntriangles} triangles, offset={self.offset.tolist()})"

    # -- argument checks and splitting --------------------------------------------------------

    def _check_rays(self, origins, directions, tfar, threads):
        if not isinstance(origins, np.ndarray) or origins.ndim != 2:
            raise ValueError(f"origins must be a (n, 3) float64 array (m), got "
                             f"{getattr(origins, 'shape', type(origins).__name__)}")
        n = origins.shape[0]
        _check_float64("origins", origins, (n, 3))
        if isinstance(directions, np.ndarray) and directions.shape == (3,):
            _check_float64("directions", directions, (3,))
            directions = directions.reshape(1, 3)
        else:
            _check_float64("directions", directions, (n, 3))
        _check_float64("tfar", tfar, (n,))
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
        bad = _count_bad_tfar(tfar)
        if bad:
            raise ValueError(f"tfar must be >= 0 (m) and not NaN; {bad} of {n} rays are not "
                             "(use 0 for a ray that should find nothing, inf for no limit)")
        return n, directions

    @staticmethod
    def _chunks(n, threads):
        k = max(1, min(int(threads), -(-n // MIN_CHUNK)))
        edges = [i * n // k for i in range(k + 1)]
        return [(edges[i], edges[i + 1]) for i in range(k)]

    def _run(self, n, threads, one):
        """Run ``one(a, b)`` over contiguous chunks of ``range(n)``, the first in this thread."""
        chunks = self._chunks(n, threads)
        futures = [_pool(len(chunks) - 1).submit(one, a, b) for a, b in chunks[1:]]
        try:
            one(*chunks[0])
        finally:
            for f in futures:
                f.result()

    def _rays32(self, origins, directions, tfar, order, a, b):
        """float32 copies of the rays ``order[a:b]`` (the chunk of one thread)."""
        m = b - a
        o32 = np.empty((m, 3), np.float32)
        d32 = np.empty((1 if directions.shape[0] == 1 else m, 3), np.float32)
        t32 = np.empty(m, np.float32)
        _pack(origins, directions, tfar, self.offset, order, a, o32, d32, t32)
        return o32, d32, t32

    # -- queries --------------------------------------------------------------------------------

    def intersect(self, origins, directions, tfar, prim_out, t_out, threads=1) -> None:
        """Nearest triangle along each ray within ``[0, tfar]``.

        ``origins`` (n, 3) float64, m; ``directions`` (n, 3) float64 (unit vectors of travel;
        one (3,) direction is used for every ray); ``tfar`` (n,) float64, the farthest distance
        to look (m, in units of the direction's length; ``inf``: no limit); written in place:
        ``prim_out`` (n,) int32, the triangle index (row of ``triangles``) or -1 for no hit
        within ``tfar``; ``t_out`` (n,) float64, the hit distance (m, float32 precision) or
        ``tfar`` itself for a miss. ``threads``: the batch is split into at most that many
        contiguous chunks run in parallel (at least :data:`MIN_CHUNK` rays each); the answers
        do not depend on it.

        ``tnear`` is 0: a ray starting exactly on a triangle may report it at ``t = 0``; offset
        origins off the surface they leave. A hit is never reported beyond ``tfar`` (``tfar`` is
        rounded toward zero in float32). Raises ``ValueError``, before anything is written, for
        wrong shapes or dtypes and for negative or NaN ``tfar``.
        """
        n, directions = self._check_rays(origins, directions, tfar, threads)
        _check_out("prim_out", prim_out, n, np.int32)
        _check_out("t_out", t_out, n, np.float64)
        if self._scene is None:
            prim_out.fill(-1)
            t_out[:] = tfar
            return
        scene = self._scene
        order = coherent_order(origins, directions)

        def one(a, b):
            if a == b:
                return
            o32, d32, t32 = self._rays32(origins, directions, tfar, order, a, b)
            r = scene.run(o32, d32, dists=t32, query="INTERSECT", output=1)
            _unpack(r["primID"], r["tfar"], tfar, order, a, prim_out, t_out)

        self._run(n, threads, one)

    def occluded(self, origins, directions, tfar, hit_out, threads=1) -> None:
        """Whether any triangle lies along each ray within ``[0, tfar]`` (any hit, not the
        nearest: cheaper than :meth:`intersect`, for shadow rays).

        Arguments as for :meth:`intersect`; ``hit_out`` (n,) bool, written in place: True where
        the ray is blocked. Same ``tnear = 0`` behaviour: an origin on a triangle is blocked.
        """
        n, directions = self._check_rays(origins, directions, tfar, threads)
        _check_out("hit_out", hit_out, n, np.bool_)
        if self._scene is None:
            hit_out.fill(False)
            return
        scene = self._scene
        order = coherent_order(origins, directions)

        def one(a, b):
            if a == b:
                return
            o32, d32, t32 = self._rays32(origins, directions, tfar, order, a, b)
            ids = scene.run(o32, d32, dists=t32, query="OCCLUDED", output=0)
            _unpack_occluded(ids, order, a, hit_out)

        self._run(n, threads, one)
