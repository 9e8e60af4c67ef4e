"""One batch of photons traced to its end inside numba: no return to Python between bounces.

Invariant: the loop is the wavefront loop the tracer always ran, in the same order: per
iteration the segment limits of every live photon, one Embree nearest-hit query for all of them
(in the coherent ray order, answered in photon order), the events (:func:`~canopyrt.trace.kernels.bounce`),
the peel-off shadow rays of the events it recorded (:func:`~canopyrt.trace.peel.peel_kernel`),
and the stable compaction of the survivors, until no photon is left. Only where the loop runs
changed (inside one numba call instead of a Python ``while``), so results are bitwise those of
the Python loop on the same Embree device.

The arguments come in groups (numba tuples), each built once per batch by
:func:`canopyrt.trace.engine.trace_range`:

* ``embree``: ``(rtcIntersect1, rtcOccluded4, scene handle, offset, instance_base)``
  (:meth:`~canopyrt.trace.embree.EmbreeScene.kernel_args`);
* ``state``: the photons ``(ph, w)``: :data:`~canopyrt.trace.records.PHOTON_DTYPE` records and
  their per-band weights;
* ``work``: per-iteration arrays ``(prim, inst, thit, tfar, endkind, keys, sort_order, scratch,
  wbefore)``;
* ``surfaces``: ``(tri, rotation, turned)``: the :data:`~canopyrt.trace.kernels.TRI_DTYPE`
  record of every triangle held (the plot's, then each template's), and per Embree instance
  its rotation and whether it turns (:func:`~canopyrt.trace.kernels.bounce`);
* ``scene``: ``(model, params, ground_rho, wood, lx, ly, z_top, halo, eps, seed, max_order,
  rr_threshold)``;
* ``tally``: ``(acc, first, atom, counters)`` and ``(off, nb, layer_dz, nlayers, cross)``: ``off``
  the offsets of the engine's blocks (:data:`~canopyrt.trace.plan.ENGINE_BLOCKS`), ``cross`` the
  sensors' :mod:`~canopyrt.tally.crossings` table;
* ``split``: ``(slots, element of record, element base, element log)``: per Embree instance the
  row of the placed trees' block (empty: none), and the per-element tallies' maps and log
  (:func:`~canopyrt.trace.kernels.bounce`);
* ``peel``: ``(on, events, weights, count)``: the scattering events recorded for the peel-off
  (:data:`~canopyrt.trace.records.EVENT_DTYPE`), its targets
  (:func:`~canopyrt.trace.peel.peel_targets`) and buffers (:func:`~canopyrt.trace.peel.peel_buffers`);
* ``log``: ``(origins, directions, tfar, sizes, counts)``: with a non-empty ``origins`` every
  query's rays are copied there until one does not fit (for benchmarks that replay them);
  ``counts`` holds the queries and rays logged and whether the log filled up.
"""

from __future__ import annotations

from numba import njit

from . import kernels as K
from .embree import intersect_batch
from .embree_lib import rayhit_row
from .peel import peel_kernel
from .records import compact


@njit(cache=True, nogil=True)
def _log_query(log, pos, dirn, tfar, n):
    lo, ld, lt, sizes, counts = log
    q, r = counts[0], counts[1]
    if counts[2] or q >= sizes.shape[0] or r + n > lo.shape[0]:
        counts[2] = 1                  # full: the log stays a prefix of the queries
        return
    for i in range(n):
        for c in range(3):
            lo[r + i, c] = pos[i, c]
            ld[r + i, c] = dirn[i, c]
        lt[r + i] = tfar[i]
    sizes[q] = n
    counts[0] = q + 1
    counts[1] = r + n


@njit(cache=True, nogil=True)
def trace_batch(n, embree, state, work, surfaces, scene, rows, tally, split, peel, targets, buffers, log):
    """Trace the ``n`` photons of ``state`` to their end (module docstring)."""
    intersect1, occluded4, handle, offset, inst_base = embree
    ph, w = state
    prim, inst, thit, tfar, endkind, keys, sort_order, scratch, wbefore = work
    model, params, ground_rho, wood, lx, ly, z_top, halo, eps, seed, max_order, rr_threshold = scene
    acc, first, atom, counters = rows
    nb = tally[1]
    peel_on, events, ev_w, n_events = peel
    lidar, views, view_off, receiver, area, cos_half_fov, t0, tbin, nt, wave_off, out_off = targets
    ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf, vis = buffers
    row = rayhit_row()
    logging = log[0].shape[0] > 0
    pos = ph["pos"]
    dirn = ph["dir"]
    while n > 0:
        K.segment_limits(pos, dirn, n, lx, ly, z_top, halo, tfar, endkind)
        if logging:
            _log_query(log, pos, dirn, tfar, n)
        intersect_batch(intersect1, handle, offset, inst_base, pos, dirn, tfar, n, prim, thit, inst, keys, sort_order,
                        scratch, row)
        counters[K.C_QUERIES] += n
        K.bounce(n, ph, w, prim, inst, thit, tfar, endkind, surfaces, scene, tally, split, acc, first, atom, wbefore,
                 counters, peel)
        if peel_on and n_events[0] > 0:
            peel_kernel(occluded4, handle, offset, n_events[0], events, ev_w, acc, lidar, views, view_off, receiver,
                        area, cos_half_fov, t0, tbin, nt, wave_off, out_off, model, params, ground_rho, nb, eps,
                        lx, ly, halo, z_top, ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf, vis)
            counters[K.C_SHADOW] += n_events[0]
            n_events[0] = 0
        n = compact(n, ph, w)
