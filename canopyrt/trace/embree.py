"""The Embree boundary: batched nearest-hit and occlusion queries on the scene triangles.

::

    from canopyrt.trace.embree import EmbreeScene
    es = EmbreeScene(geo.vertices, geo.triangles)
    prim = np.empty(n, np.int32); t = np.empty(n)
    es.intersect(origins, directions, tfar, prim, t, threads=2)   # prim = -1: no hit within tfar

Everything outside this module is float64; float32 exists only here, in the rays written into
Embree's ray structs. Coordinates are shifted by ``offset`` before the conversion, so a plot far
from the origin (e.g. UTM coordinates near 1e5 m) keeps float32 resolution (``offset`` near the
plot's corner).

Embree is called directly: the Embree 4 library that the ``embreex`` wheel installs
(:mod:`canopyrt.trace.embree_lib`), on a device pinned to one instruction set (``isa``, default
:data:`~canopyrt.trace.embree_lib.DEFAULT_ISA`) so that every x86-64 machine gives the same hit
distances bit for bit. A numba loop gathers the rays block by block (:data:`BLOCK`) into a
small float32 pack, writes each into one ``RTCRayHit``, calls ``rtcIntersect1`` (or, four rays
at a time, ``rtcOccluded4``) and scatters the answers back: no Python per ray. The same loop runs inside
the batch kernel (:func:`intersect_batch`, :func:`occluded_batch`). What shows through this
class (pinned by ``tests/test_trace_embree.py``):

- ``tnear`` is always 0: a ray whose origin lies exactly on a triangle may report it at
  ``t = 0``; ``tfar = inf`` is fine; a hit at exactly ``t = tfar`` counts. The caller offsets
  new origins off the surface they leave. The scene is built without Embree's robust flag
  (faster); its triangle test is watertight along shared edges all the same.
- ``tfar`` is rounded toward zero in float32, so a hit is never reported beyond the float64
  ``tfar``.
- The loops run without the GIL, so Python threads run at once: with two threads on a
  two-core machine a query gives about twice the rays per second of one thread. The BVH is
  built (committed) in the constructor.
- The (3,) direction form uses one direction for every ray.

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

from ..progress import log
from .embree_lib import DEFAULT_ISA, INVALID_ID, Device, ray4_block, rayhit_buffer, set_ray, set_ray4
from .ray_order import coherent_order, coherent_order_into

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


BLOCK = 2048
"""Rays gathered at a time: a block is first copied, in the coherent order, into a small float32
pack (independent loads the processor overlaps), then handed to Embree ray by ray from there,
then its answers are scattered back; gathering ray by ray between Embree calls would expose
every cache miss of the gather (measured: about 10 % of the query time)."""


@njit(cache=True, nogil=True)
def _gather(origins, directions, tfar, offset, order, a, b, pack):
    """Rays ``order[a:b]`` into ``pack`` rows (float32 origin shifted by ``offset``, direction,
    ``tfar`` rounded toward zero: a float32 hit never lies beyond the float64 ``tfar``)."""
    shared = directions.shape[0] == 1
    for r in range(a, b):
        i = order[r]
        j = 0 if shared else i
        k = r - a
        for c in range(3):
            pack[k, c] = np.float32(origins[i, c] - offset[c])
            pack[k, 3 + c] = np.float32(directions[j, c])
        x = tfar[i]
        t = np.float32(x)
        if t > x:
            t = np.nextafter(t, np.float32(0.0))
        pack[k, 6] = t


@njit(cache=True, nogil=True, inline="always")
def _load(row, pack, k):
    """Pack row ``k`` into the ``RTCRayHit`` ``row``, with no hit yet."""
    set_ray(row, pack[k, 0], pack[k, 1], pack[k, 2], pack[k, 3], pack[k, 4], pack[k, 5], pack[k, 6])


@njit(cache=True, nogil=True)
def _intersect_chunk(intersect1, scene, origins, directions, tfar, offset, order, a, b, row, prim_out, t_out,
                     inst_base, inst_out):
    """Nearest hits of the rays ``order[a:b]`` (``intersect1``: ``rtcIntersect1``), written to
    the caller's positions; a miss gets ``prim = -1``, ``t = tfar``. A hit's ``prim`` is the
    record index ``inst_base[instance] + primID`` and ``inst_out`` its instance (-1: a scene
    without instances, whose ``prim`` is Embree's ``primID``)."""
    ids = row.view(np.uint32)
    pack = np.empty((BLOCK, 7), np.float32)
    hit_p = np.empty(BLOCK, np.int32)
    hit_i = np.empty(BLOCK, np.int32)
    hit_t = np.empty(BLOCK, np.float32)
    placed = inst_base.shape[0] > 0
    for a0 in range(a, b, BLOCK):
        b0 = min(b, a0 + BLOCK)
        _gather(origins, directions, tfar, offset, order, a0, b0, pack)
        for k in range(b0 - a0):
            _load(row, pack, k)
            intersect1(scene, row.ctypes.data, 0)
            if ids[18] != INVALID_ID:
                if placed and ids[19] != INVALID_ID:
                    hit_i[k] = np.int32(ids[19])
                    hit_p[k] = np.int32(inst_base[ids[19]] + ids[17])
                else:
                    hit_i[k] = -1
                    hit_p[k] = np.int32(ids[17])
                hit_t[k] = row[8]
            else:
                hit_p[k] = -1
                hit_i[k] = -1
        for k in range(b0 - a0):
            i = order[a0 + k]
            p = hit_p[k]
            prim_out[i] = p
            inst_out[i] = hit_i[k]
            t_out[i] = tfar[i] if p < 0 else np.float64(hit_t[k])


@njit(cache=True, nogil=True)
def _occluded_chunk(occluded4, scene, origins, directions, tfar, offset, order, a, b, hit_out):
    """Whether the rays ``order[a:b]`` are blocked, four consecutive rays of the coherent order
    per call of ``occluded4`` (``rtcOccluded4``, which sets a blocked lane's ``tfar`` to -inf).
    Each lane's answer is that ray's own: the same as ``rtcOccluded1``'s except on rays that
    graze a triangle's edge, where the packet's and the single ray's tests may round
    differently (4 of 10.7 million shadow rays in ``benchmarks/embree_direct.py``); on a device
    pinned to one instruction set the answers are the same on every machine all the same.
    Neighbours in the coherent order start close together, often from one point (a peel-off
    event's views), so the packet shares the traversal's first nodes: 1.14 times the rays per
    second of single-ray queries on the peel-off benchmark's shadow rays
    (``benchmarks/trace_breakdown.py``, 2026-12-24), 1.08 on the trace benchmark's sparser
    canopy (``benchmarks/embree_direct.py``)."""
    pack = np.empty((BLOCK, 7), np.float32)
    blocked = np.empty(BLOCK, np.bool_)
    ray4, valid = ray4_block()
    for a0 in range(a, b, BLOCK):
        b0 = min(b, a0 + BLOCK)
        _gather(origins, directions, tfar, offset, order, a0, b0, pack)
        for k0 in range(0, b0 - a0, 4):
            lanes = min(4, b0 - a0 - k0)
            for k in range(4):
                if k < lanes:
                    j = k0 + k
                    set_ray4(ray4, k, pack[j, 0], pack[j, 1], pack[j, 2], pack[j, 3], pack[j, 4], pack[j, 5],
                             pack[j, 6])
                    valid[k] = -1
                else:
                    valid[k] = 0
            occluded4(valid.ctypes.data, scene, ray4.ctypes.data, 0)
            for k in range(lanes):
                blocked[k0 + k] = ray4[32 + k] == -np.inf
        for k in range(b0 - a0):
            hit_out[order[a0 + k]] = blocked[k]


@njit(cache=True, nogil=True)
def intersect_batch(intersect1, handle, offset, inst_base, origins, directions, tfar, n, prim_out, t_out,
                    inst_out, keys, order, scratch, row):
    """:meth:`EmbreeScene.intersect` from inside a numba kernel, for the first ``n`` rays
    (``handle`` 0: a scene without triangles, every ray misses): sorted into the coherent
    order with the work arrays ``keys``, ``order``, ``scratch`` (int64, >= n), answered in the
    callers' positions through the ``RTCRayHit`` ``row``."""
    if handle == 0:
        for i in range(n):
            prim_out[i] = -1
            inst_out[i] = -1
            t_out[i] = tfar[i]
        return
    coherent_order_into(origins, directions, n, keys, order, scratch)
    _intersect_chunk(intersect1, handle, origins, directions, tfar, offset, order, 0, n, row, prim_out, t_out,
                     inst_base, inst_out)


@njit(cache=True, nogil=True)
def occluded_batch(occluded4, handle, offset, origins, directions, tfar, n, hit_out, keys, order, scratch):
    """:meth:`EmbreeScene.occluded` from inside a numba kernel (``occluded4``:
    ``rtcOccluded4``), arguments as :func:`intersect_batch`."""
    if handle == 0:
        for i in range(n):
            hit_out[i] = False
        return
    coherent_order_into(origins, directions, n, keys, order, scratch)
    _occluded_chunk(occluded4, handle, origins, directions, tfar, offset, order, 0, n, hit_out)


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


def _check_mesh(vertices, triangles, what: str = ""):
    v = np.asarray(vertices)
    tri = np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3 or not np.issubdtype(v.dtype, np.floating):
        raise ValueError(f"{what}vertices must be a (V, 3) float array (m), got shape {v.shape} dtype {v.dtype}")
    if tri.ndim != 2 or tri.shape[1] != 3 or not np.issubdtype(tri.dtype, np.integer):
        raise ValueError(f"{what}triangles must be a (T, 3) integer array of vertex indices, "
                         f"got shape {tri.shape} dtype {tri.dtype}")
    if v.shape[0] >= 2**31 or tri.shape[0] >= 2**31:
        raise ValueError(f"{what}at most 2**31 - 1 vertices and triangles")
    if tri.size and (tri.min() < 0 or tri.max() >= v.shape[0]):
        raise ValueError(f"{what}triangle vertex indices must lie in [0, {v.shape[0] - 1}] ({v.shape[0]} "
                         f"vertices), got [{tri.min()}, {tri.max()}]")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{what}vertices must be finite (found NaN or inf)")
    return v, tri


class EmbreeScene:
    """An Embree BVH over triangles, queried with batches of rays from any number of threads.

    ``vertices``: (V, 3) float coordinates, m; ``triangles``: (T, 3) integer vertex indices
    (``0 <= index < V``); ``offset``: (3,) m, subtracted from vertices and ray origins before
    they are rounded to float32 (choose it near the geometry when coordinates are large);
    ``isa``: the instruction set the Embree device is pinned to (see
    :mod:`canopyrt.trace.embree_lib`; ``None``: the processor's widest); ``periodic``: the plot
    size ``(Lx, Ly)`` (m) when the triangles are one plot of a periodic canopy: the scene then
    holds them once and sees them nine times, the plot and its eight neighbours, as Embree
    instances (a hit's primitive index is the original triangle's on every copy). A scene with
    no triangles is valid: every ray misses and Embree is never called.

    ``templates``: meshes held once and seen many times, a list of ``(vertices, triangles,
    linear, shift)``: each mesh in its own frame and its copies' affine maps ``x -> linear x +
    shift`` ((k, 3, 3) and (k, 3), m), every copy one Embree instance (the periodic copies
    are the caller's to list: :func:`canopyrt.geometry.instances.periodic_images`). A hit on
    template ``j``'s triangle ``p`` reports ``prim = T + (triangles of templates before j) + p``
    (``T`` the plot's triangles): the row of the plot's and the templates' triangles stacked.
    ``instance_template`` (m,) says which template each instance copies (-1: the plot) and
    ``instance_copy`` which of its copies (a row of its ``linear``; the plot's periodic
    neighbours count 0-8).

    Attributes: ``ntriangles`` (the plot's and the templates' triangles, each held once);
    ``offset`` ((3,) float64); ``isa``; ``build_seconds`` (dict: ``"mesh"``, the float32
    conversion of the vertices, ``"bvh"``, the BVH builds).
    """

    def __init__(self, vertices, triangles, *, offset=(0.0, 0.0, 0.0), isa: str | None = DEFAULT_ISA,
                 periodic: tuple | None = None, templates=()):
        v, tri = _check_mesh(vertices, triangles)
        off = np.asarray(offset, dtype=np.float64)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise ValueError(f"offset must be 3 finite numbers (m), got {offset!r}")
        meshes = []
        for j, (tv, tt, lin, shift) in enumerate(templates):
            tv, tt = _check_mesh(tv, tt, f"template {j}: ")
            lin = np.asarray(lin, dtype=np.float64)
            shift = np.asarray(shift, dtype=np.float64)
            if shift.ndim != 2 or shift.shape[1] != 3 or lin.shape != (shift.shape[0], 3, 3):
                raise ValueError(f"template {j}: linear maps must be (k, 3, 3) and shifts (k, 3)")
            if tt.shape[0]:
                meshes.append((j, tv, tt, lin, shift))
        self.offset = off
        self.isa = isa
        self.ntriangles = int(tri.shape[0]) + sum(m[2].shape[0] for m in meshes)
        self.build_seconds = {"mesh": 0.0, "bvh": 0.0}
        self.instance_template = np.zeros(0, np.int32)
        self.instance_copy = np.zeros(0, np.int64)
        self.instance_base = np.zeros(0, np.int64)
        self._scene = None
        if self.ntriangles == 0:
            return
        t0 = time.perf_counter()
        v32 = np.ascontiguousarray(v - off, dtype=np.float32)
        t32 = np.ascontiguousarray(tri, dtype=np.uint32)
        local = [(np.ascontiguousarray(tv, dtype=np.float32), np.ascontiguousarray(tt, dtype=np.uint32))
                 for _, tv, tt, _, _ in meshes]
        t1 = time.perf_counter()
        self._device = Device(isa)
        parts, owner, copy, base = [], [], [], []
        if tri.shape[0]:
            self._plot = self._device.scene(v32, t32)
            if periodic is None and not meshes:
                self._scene = self._plot
            else:     # the plot and its eight neighbours (or the plot alone), the geometry held once
                lx, ly = periodic if periodic is not None else (0.0, 0.0)
                shifts = ([(i * lx, j * ly, 0.0) for j in (-1, 0, 1) for i in (-1, 0, 1)]
                          if periodic is not None else [(0.0, 0.0, 0.0)])
                parts.append((self._plot, np.broadcast_to(np.eye(3), (len(shifts), 3, 3)), np.array(shifts)))
                owner.append(np.full(len(shifts), -1, np.int32))
                copy.append(np.arange(len(shifts)))
                base.append(np.zeros(len(shifts), np.int64))
        first = int(tri.shape[0])
        self._templates = []
        for (j, _, tt, lin, shift), (lv, lt) in zip(meshes, local):
            child = self._device.scene(lv, lt)
            self._templates.append(child)
            parts.append((child, lin, shift - off))
            owner.append(np.full(shift.shape[0], j, np.int32))
            copy.append(np.arange(shift.shape[0]))
            base.append(np.full(shift.shape[0], first, np.int64))
            first += tt.shape[0]
        if parts:
            self._scene = self._device.place(parts)
            self.instance_template = np.concatenate(owner)
            self.instance_copy = np.concatenate(copy).astype(np.int64)
            self.instance_base = np.concatenate(base)
        self.build_seconds = {"mesh": t1 - t0, "bvh": time.perf_counter() - t1}
        log.debug("Embree scene: %d triangles held (%d in the plot, %d in %d templates), %d instances; "
                  "built in %.2f s on %s", self.ntriangles, tri.shape[0], self.ntriangles - tri.shape[0],
                  len(meshes), self.instance_template.size, self.build_seconds["bvh"],
                  isa or "the processor's widest instruction set")

    def kernel_args(self):
        """``(rtcIntersect1, rtcOccluded4, scene handle, offset, instance_base)``: what numba
        kernels take to query this scene (:func:`intersect_batch`, :func:`occluded_batch`); the
        handle is 0 for a scene without triangles."""
        from .embree_lib import embree_library
        lib = self._device.lib if self._scene is not None else embree_library()
        return (lib.rtcIntersect1, lib.rtcOccluded4, (self._scene.handle if self._scene is not None else 0),
                self.offset, self.instance_base)

    def __repr__(self):
        return f"EmbreeScene({self.ntriangles} triangles, offset={self.offset.tolist()}, isa={self.isa!r})"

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

    # -- queries --------------------------------------------------------------------------------

    def intersect(self, origins, directions, tfar, prim_out, t_out, threads=1, inst_out=None) -> None:
        """Nearest triangle along each ray within ``[0, tfar]``.

        ``origins`` (n, 3) float64, m; ``directions`` (n, 3) float64 (unit vectors of travel;
        one (3,) direction is used for every ray); ``tfar`` (n,) float64, the farthest distance
        to look (m, in units of the direction's length; ``inf``: no limit); written in place:
        ``prim_out`` (n,) int32, the triangle index (row of ``triangles``) or -1 for no hit
        within ``tfar``; ``t_out`` (n,) float64, the hit distance (m, float32 precision) or
        ``tfar`` itself for a miss; ``inst_out`` (n,) int32, if given: the instance hit (-1: a
        miss, or a scene without instances). ``threads``: the batch is split into at most that many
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
        if inst_out is None:
            inst_out = np.empty(n, np.int32)
        _check_out("inst_out", inst_out, n, np.int32)
        if self._scene is None:
            prim_out.fill(-1)
            inst_out.fill(-1)
            t_out[:] = tfar
            return
        lib, handle = self._device.lib, self._scene.handle
        order = coherent_order(origins, directions)

        def one(a, b):
            if a < b:
                _intersect_chunk(lib.rtcIntersect1, handle, origins, directions, tfar, self.offset, order, a, b,
                                 rayhit_buffer(1)[0], prim_out, t_out, self.instance_base, inst_out)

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
        lib, handle = self._device.lib, self._scene.handle
        order = coherent_order(origins, directions)

        def one(a, b):
            if a < b:
                _occluded_chunk(lib.rtcOccluded4, handle, origins, directions, tfar, self.offset, order, a, b,
                                hit_out)

        self._run(n, threads, one)
