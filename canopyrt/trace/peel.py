"""Peel-off (next-event estimation) toward sensors outside the canopy: BRF views and lidar
receivers.

At every scattering event the bounce kernel records where it happened (an
:data:`~canopyrt.trace.records.EVENT_DTYPE` record: point, surface normal, the direction the
light came from, its scattering order, what was hit, and for lidar the path length and the
offset into the unrolled canopy; with the photon's weights before the event beside it). For each
record and sensor target a shadow ray is cast; if it reaches the top of the scene unblocked it
adds

* to a BRF view ``ws`` (``mu_v = ws_z``): ``pi w f(wi -> ws) |n . ws| / mu_v``, per band; with
  photon weights in fractions of the incident horizontal irradiance this sums to the
  reflectance factor ``pi L / E`` (for a Lambertian ground, ``f = rho / pi`` and the
  contribution is ``w rho``);
* to a lidar receiver of area ``A`` at distance ``D`` whose axis makes ``cos_r`` with the ray:
  ``w f(wi -> ws) |n . ws| A cos_r / D^2`` (the solid angle of the receiver), when the ray is
  within the receiver's field of view, at the arrival time ``(path + D) / c``: shared between
  the two time bins whose centres enclose it, in proportion to closeness (linear
  interpolation), so that a waveform keeps both the energy and the mean time of its arrivals
  exactly; a histogram would move each arrival to its bin's centre, up to half a bin (3.7 cm
  of range at 0.5 ns bins).

The ground is the analytic plane ``z = 0`` (normal up). Contributions are added to the tally
atoms in the order of the records, so results stay independent of batching.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..bsdf.kernels.dispatch import LAMBERTIAN, eval_pdf
from ..bsdf.kernels.lambertian import lambertian_eval_pdf
from ..constants import LIGHT_SPEED
from . import kernels as K
from .embree_lib import ray4_block, set_ray4
from .records import HIT_GROUND
from .visibility import MAX_ROUNDS, visible_kernel

MAX_RAYS = 1 << 18
"""A lidar's shadow rays per round: its records are taken in chunks so that memory stays
bounded (BRF views need no buffer: :func:`brf_events`)."""

PART_SINGLE_CANOPY, PART_SINGLE_GROUND, PART_MULTIPLE = range(3)


@K.inlined
def _leaf_frame(n, spin, wi):
    """The leaf frame of unit normal ``n`` and midrib angle ``spin`` (tangents ``t1, t2``, see
    :func:`canopyrt.trace.kernels.leaf_frame`) and ``wi`` (world, toward the light's origin) in
    it: ``(t1, t2, wix, wiy, wiz)``."""
    t1, t2 = K.leaf_frame(n[0], n[1], n[2], spin)
    wix = wi[0] * t1[0] + wi[1] * t1[1] + wi[2] * t1[2]
    wiy = wi[0] * t2[0] + wi[1] * t2[1] + wi[2] * t2[2]
    wiz = wi[0] * n[0] + wi[1] * n[1] + wi[2] * n[2]
    return t1, t2, wix, wiy, wiz


@K.inlined
def _leaf_f(model, params, m, nb, n, frame, ws, w, out):
    """``w_b f_b(wi -> ws) |n . ws|`` per band for material ``m`` (``frame``: the
    :func:`_leaf_frame` of ``n`` and ``wi``; ``ws`` world); returns ``n . ws``."""
    t1, t2, wix, wiy, wiz = frame
    wox = ws[0] * t1[0] + ws[1] * t1[1] + ws[2] * t1[2]
    woy = ws[0] * t2[0] + ws[1] * t2[1] + ws[2] * t2[2]
    woz = ws[0] * n[0] + ws[1] * n[1] + ws[2] * n[2]
    P = params[m]
    lambertian = model[m] == LAMBERTIAN
    for b in range(nb):
        if w[b] == 0.0 or woz == 0.0 or wiz == 0.0:
            out[b] = 0.0
        elif lambertian:      # the small kernel called directly, not through the dispatch
            f, _ = lambertian_eval_pdf(wix, wiy, wiz, wox, woy, woz, P[b, 0], P[b, 1], P[b, 2])
            out[b] = w[b] * f * abs(woz)
        else:
            f, _ = eval_pdf(model[m], P, b, wix, wiy, wiz, wox, woy, woz)
            out[b] = w[b] * f * abs(woz)
    return woz


@K.inlined
def _shadow_origin(e, cn, eps, ray_o, j):
    """The event's point moved off its surface to the side the shadow ray leaves by."""
    if e.hit == HIT_GROUND:
        ray_o[j, 0] = e.point[0]
        ray_o[j, 1] = e.point[1]
        ray_o[j, 2] = eps
        return
    s = eps if cn > 0.0 else -eps
    for c in range(3):
        ray_o[j, c] = e.point[c] + s * e.normal[c]
    ray_o[j, 2] = max(ray_o[j, 2], 0.0)


@K.inlined
def _visible_lane(occluded4, handle, offset, ray4, valid, x, y, z, dx, dy, dz, t, kind, lx, ly, halo, z_top):
    """Whether a shadow ray that was not blocked before ``t`` (where it meets the boundary
    ``kind`` of the extended box) reaches the top: at a wall it continues alone from the
    opposite side (``visibility.visible_kernel``'s rule, in the same float32 arithmetic), until
    it reaches the top, is blocked, or has crossed :data:`~canopyrt.trace.visibility.MAX_ROUNDS` walls."""
    for _ in range(MAX_ROUNDS):
        if kind == K.END_TOP:
            return True
        if kind == K.END_GROUND:
            return False
        x1 = x + t * dx
        y1 = y + t * dy
        z = z + t * dz
        x, y = K.opposite_wall(x1, y1, dx, dy, kind, lx, ly, halo)
        t, kind = K.segment_limit(x, y, z, dx, dy, dz, lx, ly, z_top, halo)
        _lane(ray4, valid, 0, x, y, z, dx, dy, dz, t, offset)
        for j in range(1, 4):
            valid[j] = 0
        occluded4(valid.ctypes.data, handle, ray4.ctypes.data, 0)
        if ray4[32] == -np.inf:
            return False
    return False


@K.inlined
def _lane(ray4, valid, k, x, y, z, dx, dy, dz, t, offset):
    """Lane ``k`` of ``ray4``: the ray in float32, shifted by ``offset``, ``tfar`` rounded toward
    zero (as :func:`canopyrt.trace.embree._gather` writes every query's rays)."""
    tf = np.float32(t)
    if tf > t:
        tf = np.nextafter(tf, np.float32(0.0))
    set_ray4(ray4, k, np.float32(x - offset[0]), np.float32(y - offset[1]), np.float32(z - offset[2]),
             np.float32(dx), np.float32(dy), np.float32(dz), tf)
    valid[k] = -1


@njit(cache=True, nogil=True)
def brf_events(occluded4, handle, offset, nrec, events, ev_w, views, view_off, model, params, ground_rho, nb,
               eps, lx, ly, halo, z_top, acc):
    """The shadow rays of records ``0 .. nrec-1`` toward every BRF view, event by event: each
    event's views (those it sends light to) go to Embree four at a time straight from here, one
    point's views sharing the traversal's first nodes and no ray kept in memory; what the
    visible ones carry is added to their atom's row at once, in the order of the records and
    then of the views (as the records were always summed). ``handle`` 0: nothing blocks."""
    ray4, valid = ray4_block()
    nv = views.shape[0]
    lane_v = np.empty(4, np.int64)
    lane_c = np.empty((4, nb))
    lane_r = np.empty((4, 5))          # origin, tfar, boundary kind
    blocked = np.empty(4, np.bool_)
    buf = np.empty(nb)
    o = np.empty((1, 3))
    for r in range(nrec):
        e = events[r]
        part = PART_MULTIPLE if e.order >= 2 else (PART_SINGLE_GROUND if e.hit == HIT_GROUND
                                                    else PART_SINGLE_CANOPY)
        w = ev_w[r]
        row = acc[e.atom]
        frame = _leaf_frame(e.normal, e.spin, e.wi)   # once per event, not per view
        k = 0
        for v in range(nv + 1):
            if v < nv:
                ws = views[v]
                if e.hit == HIT_GROUND:
                    cn = ws[2]
                    for b in range(nb):
                        buf[b] = w[b] * ground_rho[b]
                else:
                    cn = _leaf_f(model, params, e.material, nb, e.normal, frame, ws, w, buf)
                    for b in range(nb):
                        buf[b] = math.pi * buf[b] / ws[2]
                nz = False
                for b in range(nb):
                    if buf[b] != 0.0:
                        nz = True
                if nz:
                    _shadow_origin(e, cn, eps, o, 0)
                    t, kind = K.segment_limit(o[0, 0], o[0, 1], o[0, 2], ws[0], ws[1], ws[2], lx, ly, z_top, halo)
                    _lane(ray4, valid, k, o[0, 0], o[0, 1], o[0, 2], ws[0], ws[1], ws[2], t, offset)
                    lane_v[k] = v
                    for b in range(nb):
                        lane_c[k, b] = buf[b]
                    lane_r[k, 0] = o[0, 0]
                    lane_r[k, 1] = o[0, 1]
                    lane_r[k, 2] = o[0, 2]
                    lane_r[k, 3] = t
                    lane_r[k, 4] = kind
                    k += 1
            if k == 0 or (k < 4 and v < nv):
                continue
            for j in range(k, 4):
                valid[j] = 0
            if handle != 0:
                occluded4(valid.ctypes.data, handle, ray4.ctypes.data, 0)
                for j in range(k):
                    blocked[j] = ray4[32 + j] == -np.inf
            else:
                for j in range(k):
                    blocked[j] = False
            for j in range(k):      # in view order
                if blocked[j]:
                    continue
                ws = views[lane_v[j]]
                if handle != 0:
                    seen = _visible_lane(occluded4, handle, offset, ray4, valid, lane_r[j, 0], lane_r[j, 1],
                                         lane_r[j, 2], ws[0], ws[1], ws[2], lane_r[j, 3], int(lane_r[j, 4]),
                                         lx, ly, halo, z_top)
                else:
                    seen = True
                if seen:
                    base = view_off[lane_v[j]] + part * nb
                    for b in range(nb):
                        row[base + b] += lane_c[j, b]
            k = 0


@njit(cache=True, nogil=True)
def lidar_rays(r0, r1, events, ev_w, receiver, area, cos_half_fov, t0, tbin, nt, wave_off,
               out_off, model, params, ground_rho, nb, eps, ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf):
    """Shadow rays of events ``r0 .. r1-1`` toward a lidar receiver at ``receiver[:3]`` (m)
    looking along ``receiver[3:6]``; returns their count. The waveform block holds, per order
    class (1, 2, 3+) and hit class (leaf, wood, ground), ``nt`` time bins of ``nb`` bands."""
    j = 0
    ws = np.empty(3)
    for r in range(r0, r1):
        e = events[r]
        px = e.point[0] + e.shift[0]
        py = e.point[1] + e.shift[1]
        pz = e.point[2]
        dx = receiver[0] - px
        dy = receiver[1] - py
        dz = receiver[2] - pz
        D = math.sqrt(dx * dx + dy * dy + dz * dz)
        if D <= 0.0 or dz <= 0.0:
            continue
        ws[0] = dx / D
        ws[1] = dy / D
        ws[2] = dz / D
        cos_r = -(ws[0] * receiver[3] + ws[1] * receiver[4] + ws[2] * receiver[5])
        if cos_r < cos_half_fov:
            continue
        w = ev_w[r]
        if e.hit == HIT_GROUND:
            cn = ws[2]
            for b in range(nb):
                buf[b] = w[b] * ground_rho[b] / math.pi * ws[2]
        else:
            cn = _leaf_f(model, params, e.material, nb, e.normal, _leaf_frame(e.normal, e.spin, e.wi), ws, w, buf)
        g = area * cos_r / (D * D)
        nz = False
        for b in range(nb):
            buf[b] *= g
            if buf[b] != 0.0:
                nz = True
        if not nz:
            continue
        # shared between the two time bins whose centres enclose the arrival, in proportion to
        # closeness: each bin's energy sums to the arrivals', and so does their mean time
        u = ((e.dist + D) / LIGHT_SPEED - t0) / tbin - 0.5
        k = int(math.floor(u))
        f = u - k
        base = wave_off + (min(e.order, 3) - 1) * 3 * nt * nb + e.hit * nt * nb
        _shadow_origin(e, cn, eps, ray_o, j)
        for c in range(3):
            ray_d[j, c] = ws[c]
        for b in range(nb):
            ray_c[j, b] = buf[b]
        ray_slot[j, 0] = base + k * nb if 0 <= k < nt else out_off
        ray_slot[j, 1] = (base + (k + 1) * nb if 0 <= k + 1 < nt else out_off) if f > 0.0 else -1
        ray_share[j] = f
        ray_atom[j] = e.atom
        j += 1
    return j


@njit(cache=True, nogil=True)
def add_visible(m, ray_slot, ray_share, ray_atom, ray_c, vis, acc):
    """Add the contributions of the visible shadow rays to their atoms' rows, in ray order: all
    of it to slot ``ray_slot[j, 0]``, or with a second slot (``ray_slot[j, 1] >= 0``) the share
    ``ray_share[j]`` there and the rest to the first."""
    nb = ray_c.shape[1]
    for j in range(m):
        if vis[j]:
            row = acc[ray_atom[j]]
            o, o2 = ray_slot[j, 0], ray_slot[j, 1]
            if o2 < 0:
                for b in range(nb):
                    row[o + b] += ray_c[j, b]
            else:
                f = ray_share[j]
                for b in range(nb):
                    row[o + b] += ray_c[j, b] * (1.0 - f)
                    row[o2 + b] += ray_c[j, b] * f


@njit(cache=True, nogil=True)
def peel_kernel(occluded4, handle, offset, nrec, events, ev_w, acc, lidar, views, view_off, receiver, area,
                cos_half_fov, t0, tbin, nt, wave_off, out_off, model, params, ground_rho, nb, eps, lx, ly, halo,
                z_top, ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf, vis):
    """Cast the shadow rays of ``nrec`` records toward the peel-off targets (BRF ``views``, or
    with ``lidar`` the ``receiver``; see :class:`~canopyrt.trace.plan.PeelTargets`) and add
    what the visible ones carry to ``acc``, in record order: BRF views event by event
    (:func:`brf_events`), a lidar's rays in chunks that fill the ray buffers (``ray_o`` ...
    ``vis``), so memory stays bounded."""
    if not lidar:
        brf_events(occluded4, handle, offset, nrec, events, ev_w, views, view_off, model, params, ground_rho, nb,
                   eps, lx, ly, halo, z_top, acc)
        return
    chunk = max(1, ray_o.shape[0])
    for r0 in range(0, nrec, chunk):
        r1 = min(nrec, r0 + chunk)
        m = lidar_rays(r0, r1, events, ev_w, receiver, area, cos_half_fov, t0, tbin, nt, wave_off, out_off,
                       model, params, ground_rho, nb, eps, ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf)
        if m == 0:
            continue
        visible_kernel(occluded4, handle, offset, ray_o, ray_d, m, lx, ly, halo, z_top, vis)
        add_visible(m, ray_slot, ray_share, ray_atom, ray_c, vis, acc)


def peel_buffers(plan, records: int):
    """The shadow-ray buffers of :func:`peel_kernel` for up to ``records`` records per call:
    ``(ray_o, ray_d, ray_slot, ray_share, ray_atom, ray_c, buf, vis)``, at most :data:`MAX_RAYS` rays."""
    pt = plan.peel
    if pt.receiver is None:          # BRF views need none (brf_events)
        return _buffers(0, plan.nbands)
    return _buffers(min(max(records, 1), MAX_RAYS), plan.nbands)


def _buffers(cap: int, nb: int):
    return (np.empty((cap, 3)), np.empty((cap, 3)), np.empty((cap, 2), np.int64), np.empty(cap),
            np.empty(cap, np.int64),
            np.empty((cap, nb)), np.empty(nb), np.empty(cap, np.bool_))


def no_peel(nb: int):
    """``(targets, buffers)`` of a batch without peel-off sensors: empty, and typed exactly
    like :func:`peel_targets` and :func:`peel_buffers` (one compiled batch kernel serves both)."""
    return (False, np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(6), 0.0, 1.0, 0.0, 1.0, 0, 0, 0), _buffers(0, nb)


def peel_targets(plan):
    """The target arguments of :func:`peel_kernel` from the plan's
    :class:`~canopyrt.trace.plan.PeelTargets`: ``(lidar, views, view_off, receiver, area,
    cos_half_fov, t0, bin, nt, wave_off, out_off)``."""
    pt = plan.peel
    lidar = pt.receiver is not None
    return (lidar, np.ascontiguousarray(pt.views, dtype=np.float64).reshape(-1, 3),
            np.asarray(pt.view_off, dtype=np.int64),
            np.asarray(pt.receiver if lidar else np.zeros(6), dtype=np.float64), float(pt.area),
            float(pt.cos_half_fov), float(pt.t0), float(pt.bin), int(pt.nt), int(pt.wave_off), int(pt.out_off))
