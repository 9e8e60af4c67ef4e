"""The numba kernels of the wavefront loop: segment limits, events (leaf, ground, wall, escape)
with scattering, tallies and Russian roulette, and stable compaction of the live photons.

Tally vectors: each photon belongs to an *atom* (a fixed run of consecutive photon indices); its
events add to that atom's row of ``acc`` in the order the kernel meets them (iteration by
iteration, photon by photon), which depends on the atom alone. Offsets into a row are in
``off`` (the engine's blocks, :data:`canopyrt.trace.plan.ENGINE_BLOCKS`, indexed by ``T_*``);
the sensors' flux blocks are reached through the crossing table (:mod:`canopyrt.tally.crossings`),
whose shapes the kernel counts without knowing which sensor they belong to. Every event adds ``w_before - w_after``
where it happens, so a row's tallies sum to the atom's emitted energy to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..bsdf.kernels.dispatch import LAMBERTIAN, eval_pdf, sample
from ..bsdf.kernels.lambertian import cosine_hemisphere, lambertian_side_rho
from ..tally.crossings import DISK, GRID
from .rng import uniform, uniform3

# where a segment ends when nothing is hit before it
END_WALL_X = 0
END_WALL_Y = 1
END_GROUND = 2
END_TOP = 3

# photon flags
UNCOLLIDED = 1
SKY = 2

# the engine's blocks (indices into ``off``; ground irradiance and its direct part are counted
# through the crossing table's ground cell)
T_CANOPY, T_GROUND, T_REFLECT, T_GIRR, T_GDIR, T_TRUNC, T_PROFILE, T_GROUPS = range(8)

# counters
C_QUERIES, C_LEAF, C_GROUND, C_WALL, C_ESCAPE, C_MICROFACET, C_ROULETTE, C_TRUNCATED, C_STUCK, C_SHADOW = range(10)
NCOUNTERS = 10

# what a scattering event hit (peel-off records)
HIT_LEAF = 0
HIT_WOOD = 1
HIT_GROUND = 2

# columns of a peel-off record ``rec_f``: point (0-2, in the plot), surface normal (3-5), unit
# vector toward where the light came from (6-8), path length from the source (9, m), offset
# into the unrolled canopy (10-11, m), then the weights before the event; ``rec_i``: atom,
# material (-1: ground), scattering order of the event (1 = first), hit class
REC_DIST = 9
REC_SHIFT = 10
REC_W = 12

TRI_DTYPE = np.dtype([("nx", np.float64), ("ny", np.float64), ("nz", np.float64),
                      ("material", np.int32), ("group", np.int32)])
"""What a leaf event reads of the triangle it hit, one 32-byte record per triangle (the same on
every periodic instance): unit normal, material index, canopy group. One record instead of three
arrays is one cache miss per hit instead of three, on scenes whose triangles do not fit in the
caches."""


def triangle_records(normals, material, group) -> np.ndarray:
    """The :data:`TRI_DTYPE` records of the triangles with ``normals`` (T, 3), ``material`` and
    ``group`` (T,)."""
    rec = np.empty(normals.shape[0], TRI_DTYPE)
    for k, name in enumerate(("nx", "ny", "nz")):
        rec[name] = normals[:, k]
    rec["material"] = material
    rec["group"] = group
    return rec


MAX_WALLS = 100_000
"""Wall crossings after which a photon that never meets anything (a horizontal ray in an empty
layer) is stopped; its weight is tallied as truncated and counted."""


@njit(cache=True, nogil=True)
def segment_limits(pos, dirn, n, lx, ly, ztop, halo, tfar, endkind):
    """Distance from each origin (inside the plot) to the wall of the extended box
    ``[-halo, Lx + halo] x [-halo, Ly + halo]``, the ground or the top plane along its
    direction, whichever comes first, and which one it is."""
    for i in range(n):
        x, y, z = pos[i, 0], pos[i, 1], pos[i, 2]
        dx, dy, dz = dirn[i, 0], dirn[i, 1], dirn[i, 2]
        t = math.inf
        k = END_TOP
        if dx > 0.0:
            t = (lx + halo - x) / dx
            k = END_WALL_X
        elif dx < 0.0:
            t = (-halo - x) / dx
            k = END_WALL_X
        if dy > 0.0:
            ty = (ly + halo - y) / dy
            if ty < t:
                t = ty
                k = END_WALL_Y
        elif dy < 0.0:
            ty = (-halo - y) / dy
            if ty < t:
                t = ty
                k = END_WALL_Y
        if dz < 0.0:
            tz = -z / dz
            if tz <= t:
                t = tz
                k = END_GROUND
        elif dz > 0.0:
            tz = (ztop - z) / dz
            if tz <= t:
                t = tz
                k = END_TOP
        tfar[i] = max(t, 0.0)
        endkind[i] = k


@njit(cache=True, nogil=True)
def onb(nx, ny, nz):
    """Tangents ``t1, t2`` with ``(t1, t2, n)`` right-handed orthonormal (Duff et al. 2017)."""
    s = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (s + nz)
    b = nx * ny * a
    return (1.0 + s * nx * nx * a, s * b, -s * nx), (b, s + ny * ny * a, -ny)


@njit(cache=True, nogil=True)
def wrap(v, size):
    """``v`` moved by a multiple of ``size`` into ``[0, size]`` (one step suffices within the halo)."""
    if v < 0.0:
        v += size
        if v < 0.0:
            v = v - size * math.floor(v / size)
    elif v > size:
        v -= size
        if v > size:
            v = v - size * math.floor(v / size)
    return min(max(v, 0.0), size)


@njit(cache=True, nogil=True)
def opposite_wall(x, y, dx, dy, k, lx, ly, halo):
    """A ray's exit point ``(x, y)`` on wall ``k`` of the extended box, moved back into the plot
    by one plot size (the same point of the periodic canopy, where the ray continues)."""
    if k == END_WALL_X:
        return (halo if dx > 0.0 else lx - halo), wrap(y, ly)
    return wrap(x, lx), (halo if dy > 0.0 else ly - halo)


@njit(cache=True, nogil=True)
def _roulette(w, i, nb, threshold, seed, ph, ev, counters):
    """Russian roulette on the largest band weight; returns False if the photon is killed."""
    if threshold <= 0.0:
        return True
    wmax = 0.0
    for b in range(nb):
        if w[i, b] > wmax:
            wmax = w[i, b]
    if wmax >= threshold:
        return True
    if wmax <= 0.0:
        return False
    q = wmax / threshold
    if uniform(seed, ph, ev, 4) < q:
        for b in range(nb):
            w[i, b] = w[i, b] / q
        return True
    counters[C_ROULETTE] += 1
    return False


@njit(cache=True, nogil=True)
def _truncate(w, i, nb, row, off_trunc, alive, counters):
    """The scattering-order limit: the photon's weight goes to the truncated tally."""
    for b in range(nb):
        row[off_trunc + b] += w[i, b]
        w[i, b] = 0.0
    alive[i] = 0
    counters[C_TRUNCATED] += 1


@njit(cache=True, nogil=True)
def _scattered(ok, w, i, nb, order, flags, event, ev, rr_threshold, seed, ph, counters):
    """After a scattering event: count the order, clear the uncollided flag, advance the event
    and play Russian roulette; a failed scatter or a killed photon has its weights zeroed.
    Returns whether the photon lives on."""
    if ok:
        order[i] += 1
        flags[i] = flags[i] & ~UNCOLLIDED
        event[i] = ev + 1
        ok = _roulette(w, i, nb, rr_threshold, seed, ph, ev, counters)
    if not ok:
        for b in range(nb):
            w[i, b] = 0.0
    return ok


@njit(cache=True, nogil=True)
def _record(rec_f, rec_i, rec_n, a, m, order, cls, px, py, pz, nx, ny, nz, dirn, i, dist, shift, w, nb):
    """Append a peel-off record of photon row ``i`` (before its weights change)."""
    r = rec_n[0]
    rec_n[0] = r + 1
    rec_f[r, 0] = px
    rec_f[r, 1] = py
    rec_f[r, 2] = pz
    rec_f[r, 3] = nx
    rec_f[r, 4] = ny
    rec_f[r, 5] = nz
    for c in range(3):
        rec_f[r, 6 + c] = -dirn[i, c]
    rec_f[r, REC_DIST] = dist[i]
    rec_f[r, REC_SHIFT] = shift[i, 0]
    rec_f[r, REC_SHIFT + 1] = shift[i, 1]
    for b in range(nb):
        rec_f[r, REC_W + b] = w[i, b]
    rec_i[r, 0] = a
    rec_i[r, 1] = m
    rec_i[r, 2] = order
    rec_i[r, 3] = cls


@njit(cache=True, nogil=True)
def _add(row, o, w, i, nb):
    for b in range(nb):
        row[o + b] += w[i, b]


@njit(cache=True, nogil=True)
def _cell(c, x, y, lx, ly, nb):
    """Where in its blocks crossing shape ``c`` counts a crossing at ``(x, y)`` (in the plot):
    the cell's offset for a grid, 0 inside a disk or rectangle (nearest periodic image), -1
    outside."""
    if c.form == GRID:
        ix = min(int(x / c.cell), c.nx - 1)
        iy = min(int(y / c.cell), c.ny - 1)
        return (iy * c.nx + ix) * nb
    dx = x - c.cx
    dy = y - c.cy
    dx -= lx * math.floor(dx / lx + 0.5)      # nearest periodic image
    dy -= ly * math.floor(dy / ly + 0.5)
    if c.form == DISK:
        inside = dx * dx + dy * dy <= c.radius * c.radius
    else:
        along = dx * c.ux + dy * c.uy
        across = -dx * c.uy + dy * c.ux
        inside = abs(along) <= c.half_length and abs(across) <= c.half_width
    return 0 if inside else -1


@njit(cache=True, nogil=True)
def count_crossings(cross, row, w, i, nb, pos, dirn, tseg, direct, lx, ly):
    """The crossings of photon ``i``'s segment (length ``tseg``) with the sensor planes above
    the ground: down when ``z0 > h >= z1``, up when ``z0 < h <= z1``
    (:mod:`canopyrt.tally.crossings`)."""
    z0 = pos[i, 2]
    dzi = dirn[i, 2]
    z1 = z0 + tseg * dzi
    for k in range(cross.shape[0]):
        c = cross[k]
        if c.ground:
            continue
        h = c.height
        down = dzi < 0.0 and z0 > h and h >= z1
        up = dzi > 0.0 and z0 < h and h <= z1
        o = c.down if down else (c.up if up else -1)
        if o < 0:
            continue
        tc = (h - z0) / dzi
        cell = _cell(c, wrap(pos[i, 0] + tc * dirn[i, 0], lx), wrap(pos[i, 1] + tc * dirn[i, 1], ly), lx, ly, nb)
        if cell < 0:
            continue
        _add(row, o + cell, w, i, nb)
        if down and direct and c.direct >= 0:
            _add(row, c.direct + cell, w, i, nb)


@njit(cache=True, nogil=True)
def count_arrival(cross, row, w, i, nb, gx, gy, direct, lx, ly):
    """Photon ``i`` reaching the ground at ``(gx, gy)``: every ground shape it falls in."""
    for k in range(cross.shape[0]):
        c = cross[k]
        if not c.ground:
            continue
        cell = _cell(c, gx, gy, lx, ly, nb)
        if cell < 0:
            continue
        _add(row, c.down + cell, w, i, nb)
        if direct and c.direct >= 0:
            _add(row, c.direct + cell, w, i, nb)


@njit(cache=True, nogil=True)
def _leave(pos, dirn, walls, i, x, y, z, dx, dy, dz):
    """Photon ``i`` continues from ``(x, y, z)`` along ``(dx, dy, dz)`` (a unit vector)."""
    pos[i, 0] = x
    pos[i, 1] = y
    pos[i, 2] = z
    dirn[i, 0] = dx
    dirn[i, 1] = dy
    dirn[i, 2] = dz
    walls[i] = 0


@njit(cache=True, nogil=True)
def scatter_lambertian(w, i, nb, P, wiz, u0, u1, u2):
    """All bands on one path off a bi-Lambertian leaf: reflect (on the lit side) or transmit
    with probability proportional to the band-summed weighted albedos, each band's weight times
    its albedo over that probability (:mod:`canopyrt.bsdf.kernels.lambertian`); returns the
    exit direction in the leaf frame and whether the leaf scatters at all."""
    sr = 0.0
    st = 0.0
    for b in range(nb):
        sr += w[i, b] * lambertian_side_rho(wiz, P[b, 0], P[b, 2])
        st += w[i, b] * P[b, 1]
    if sr + st <= 0.0:
        return 0.0, 0.0, 0.0, False
    pr = sr / (sr + st)
    side = 1.0 if wiz > 0.0 else -1.0
    if u0 < pr:
        for b in range(nb):
            w[i, b] = w[i, b] * lambertian_side_rho(wiz, P[b, 0], P[b, 2]) / pr
    else:
        side = -side
        for b in range(nb):
            w[i, b] = w[i, b] * P[b, 1] / (1.0 - pr)
    wox, woy, woz = cosine_hemisphere(u1, u2, side)
    return wox, woy, woz, True


@njit(cache=True, nogil=True)
def scatter_hero(w, i, nb, model, P, h, wix, wiy, wiz, u0, u1, u2):
    """Hero-band sampling off a fitted leaf: the exit direction sampled from band ``h``'s BSDF,
    every band weighted by its own BSDF over the band-averaged pdf (one-sample MIS over the
    bands, :mod:`canopyrt.bsdf.kernels.dispatch`); returns the exit direction and whether it
    is usable."""
    wox, woy, woz, f, pdf = sample(model, P, h, wix, wiy, wiz, u0, u1, u2)
    if pdf <= 0.0 or not (pdf < math.inf):
        return wox, woy, woz, False
    if nb == 1:
        w[i, 0] = w[i, 0] * f * abs(woz) / pdf
        return wox, woy, woz, True
    tot = 0.0
    for b in range(nb):
        fb, pb = eval_pdf(model, P, b, wix, wiy, wiz, wox, woy, woz)
        w[i, b] = w[i, b] * fb * abs(woz)
        tot += pb
    pavg = tot / nb
    for b in range(nb):
        w[i, b] = w[i, b] / pavg
    return wox, woy, woz, True


@njit(cache=True, nogil=True)
def leaf_event(i, a, row, tr, pos, dirn, w, photon, event, order, flags, walls, alive, dist, shift,
               t, model, params, wood, lx, ly, eps, seed, max_order, rr_threshold, off, nb, layer_dz,
               nlayers, wbefore, counters, peel, rec_f, rec_i, rec_n):
    """Photon ``i`` hits leaf primitive ``tr`` (a :data:`TRI_DTYPE` record) after ``t`` m: it is
    truncated at the order limit, or scatters off the leaf's BSDF (the absorbed weight tallied
    per band, layer and group), plays Russian roulette and leaves from the side it exits by."""
    counters[C_LEAF] += 1
    ph = photon[i]
    rx = pos[i, 0] + t * dirn[i, 0]
    ry = pos[i, 1] + t * dirn[i, 1]
    hx = wrap(rx, lx)   # a hit on a neighbour instance is the original
    hy = wrap(ry, ly)
    hz = pos[i, 2] + t * dirn[i, 2]
    dist[i] += t
    shift[i, 0] += rx - hx
    shift[i, 1] += ry - hy
    lay = min(max(int(hz / layer_dz), 0), nlayers - 1)
    g = tr.group
    if max_order > 0 and order[i] >= max_order:
        _truncate(w, i, nb, row, off[T_TRUNC], alive, counters)
        return
    nx, ny, nz = tr.nx, tr.ny, tr.nz
    t1, t2 = onb(nx, ny, nz)
    # wi = -direction, in the leaf frame
    wix = -(dirn[i, 0] * t1[0] + dirn[i, 1] * t1[1] + dirn[i, 2] * t1[2])
    wiy = -(dirn[i, 0] * t2[0] + dirn[i, 1] * t2[1] + dirn[i, 2] * t2[2])
    wiz = -(dirn[i, 0] * nx + dirn[i, 1] * ny + dirn[i, 2] * nz)
    m = tr.material
    P = params[m]
    ev = event[i]
    if peel:
        _record(rec_f, rec_i, rec_n, a, m, order[i] + 1, HIT_WOOD if wood[m] else HIT_LEAF,
                hx, hy, hz, nx, ny, nz, dirn, i, dist, shift, w, nb)
    u0, u1, u2 = uniform3(seed, ph, ev)   # = uniform(seed, ph, ev, 0 / 1 / 2)
    for b in range(nb):
        wbefore[b] = w[i, b]
    wox = 0.0
    woy = 0.0
    woz = 0.0
    ok = wiz != 0.0
    if ok and model[m] == LAMBERTIAN:
        wox, woy, woz, ok = scatter_lambertian(w, i, nb, P, wiz, u0, u1, u2)
    elif ok:
        counters[C_MICROFACET] += 1
        h = 0
        if nb > 1:
            h = min(int(uniform(seed, ph, ev, 3) * nb), nb - 1)
        wox, woy, woz, ok = scatter_hero(w, i, nb, model[m], P, h, wix, wiy, wiz, u0, u1, u2)
    ok = _scattered(ok, w, i, nb, order, flags, event, ev, rr_threshold, seed, ph, counters)
    for b in range(nb):
        d = wbefore[b] - w[i, b]
        row[off[T_CANOPY] + b] += d
        row[off[T_PROFILE] + lay * nb + b] += d
        row[off[T_GROUPS] + g * nb + b] += d
    if not ok:
        alive[i] = 0
        return
    # new direction in world space, origin offset to the side it leaves by
    dx = wox * t1[0] + woy * t2[0] + woz * nx
    dy = wox * t1[1] + woy * t2[1] + woz * ny
    dz = wox * t1[2] + woy * t2[2] + woz * nz
    s = eps if woz > 0.0 else -eps
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    _leave(pos, dirn, walls, i, hx + s * nx, hy + s * ny, max(hz + s * nz, 0.0), dx / norm, dy / norm, dz / norm)


@njit(cache=True, nogil=True)
def ground_event(i, a, row, pos, dirn, w, photon, event, order, flags, walls, alive, dist, shift,
                 cross, ground_rho, lx, ly, seed, max_order, rr_threshold, off, nb, direct, wbefore,
                 counters, peel, rec_f, rec_i, rec_n):
    """Photon ``i`` reaches the ground plane ``z = 0``: its arrival is counted by the ground
    shapes, then it is truncated at the order limit, or reflected diffusely with the ground's
    reflectance (the rest absorbed) after Russian roulette."""
    counters[C_GROUND] += 1
    ph = photon[i]
    t = -pos[i, 2] / dirn[i, 2]
    rx = pos[i, 0] + t * dirn[i, 0]
    ry = pos[i, 1] + t * dirn[i, 1]
    gx = wrap(rx, lx)
    gy = wrap(ry, ly)
    dist[i] += t
    shift[i, 0] += rx - gx
    shift[i, 1] += ry - gy
    count_arrival(cross, row, w, i, nb, gx, gy, direct, lx, ly)
    if max_order > 0 and order[i] >= max_order:
        _truncate(w, i, nb, row, off[T_TRUNC], alive, counters)
        return
    ev = event[i]
    if peel:
        _record(rec_f, rec_i, rec_n, a, -1, order[i] + 1, HIT_GROUND, gx, gy, 0.0,
                0.0, 0.0, 1.0, dirn, i, dist, shift, w, nb)
    for b in range(nb):
        wbefore[b] = w[i, b]
        w[i, b] = w[i, b] * ground_rho[b]
    ok = _scattered(True, w, i, nb, order, flags, event, ev, rr_threshold, seed, ph, counters)
    for b in range(nb):
        row[off[T_GROUND] + b] += wbefore[b] - w[i, b]
    if not ok:
        alive[i] = 0
        return
    dx, dy, dz = cosine_hemisphere(uniform(seed, ph, ev, 1), uniform(seed, ph, ev, 2), 1.0)
    _leave(pos, dirn, walls, i, gx, gy, 0.0, dx, dy, dz)


@njit(cache=True, nogil=True)
def escape(i, row, w, alive, off, nb, counters):
    """Photon ``i`` leaves through the top plane: its weight is reflectance."""
    counters[C_ESCAPE] += 1
    for b in range(nb):
        row[off[T_REFLECT] + b] += w[i, b]
        w[i, b] = 0.0
    alive[i] = 0


@njit(cache=True, nogil=True)
def wall_event(i, k, row, pos, dirn, w, walls, alive, dist, shift, tfar, lx, ly, ztop, halo, off, nb, counters):
    """Photon ``i`` reaches wall ``k`` of the extended box and continues from the opposite
    side of the plot; after :data:`MAX_WALLS` crossings without an event it is stopped."""
    counters[C_WALL] += 1
    t = tfar[i]
    rx = pos[i, 0] + t * dirn[i, 0]
    ry = pos[i, 1] + t * dirn[i, 1]
    z = pos[i, 2] + t * dirn[i, 2]
    x, y = opposite_wall(rx, ry, dirn[i, 0], dirn[i, 1], k, lx, ly, halo)
    dist[i] += t
    shift[i, 0] += rx - x
    shift[i, 1] += ry - y
    pos[i, 0] = x
    pos[i, 1] = y
    pos[i, 2] = min(max(z, 0.0), ztop)
    walls[i] += 1
    if walls[i] > MAX_WALLS:
        for b in range(nb):
            row[off[T_TRUNC] + b] += w[i, b]
            w[i, b] = 0.0
        alive[i] = 0
        counters[C_STUCK] += 1


@njit(cache=True, nogil=True)
def bounce(n, pos, dirn, w, photon, event, order, flags, walls, alive, prim, thit, tfar, endkind,
           tri, model, params, ground_rho, lx, ly, ztop, halo, eps, seed,
           max_order, rr_threshold, acc, first_atom_photon, atom_size, off, nb, layer_dz, nlayers,
           cross, wbefore, counters, dist, shift, peel, wood, rec_f, rec_i, rec_n):
    """Resolve one segment per live photon (rows ``0..n-1``): its sensor crossings, then the
    event that ends it: a leaf (scatter), the ground (absorb and reflect), the top plane
    (escape) or a wall (wrap to the opposite side). Tallies go to ``acc[atom]``; dead photons
    get ``alive = 0``. ``dist`` (m) and ``shift`` follow each photon's path length and its
    offset into the unrolled canopy; with ``peel`` every scattering event is recorded in
    ``rec_f``, ``rec_i`` (``rec_n[0]`` counts them) for :mod:`canopyrt.trace.peel`."""
    for i in range(n):
        a = (photon[i] - first_atom_photon) // atom_size
        row = acc[a]
        p = prim[i]
        direct = (flags[i] & UNCOLLIDED) != 0 and (flags[i] & SKY) == 0
        count_crossings(cross, row, w, i, nb, pos, dirn, thit[i] if p >= 0 else tfar[i], direct, lx, ly)
        if p >= 0:
            leaf_event(i, a, row, tri[p], pos, dirn, w, photon, event, order, flags, walls, alive, dist, shift,
                       thit[i], model, params, wood, lx, ly, eps, seed, max_order, rr_threshold, off, nb,
                       layer_dz, nlayers, wbefore, counters, peel, rec_f, rec_i, rec_n)
        elif endkind[i] == END_GROUND:
            ground_event(i, a, row, pos, dirn, w, photon, event, order, flags, walls, alive, dist, shift,
                         cross, ground_rho, lx, ly, seed, max_order, rr_threshold, off, nb, direct, wbefore,
                         counters, peel, rec_f, rec_i, rec_n)
        elif endkind[i] == END_TOP:
            escape(i, row, w, alive, off, nb, counters)
        else:
            wall_event(i, endkind[i], row, pos, dirn, w, walls, alive, dist, shift, tfar, lx, ly, ztop, halo,
                       off, nb, counters)


@njit(cache=True, nogil=True)
def compact(n, alive, pos, dirn, w, photon, event, order, flags, walls, dist, shift):
    """Move live photons to the front, keeping their order; returns their count."""
    j = 0
    for i in range(n):
        if alive[i]:
            if j != i:
                for c in range(3):
                    pos[j, c] = pos[i, c]
                    dirn[j, c] = dirn[i, c]
                dist[j] = dist[i]
                shift[j, 0] = shift[i, 0]
                shift[j, 1] = shift[i, 1]
                for b in range(w.shape[1]):
                    w[j, b] = w[i, b]
                photon[j] = photon[i]
                event[j] = event[i]
                order[j] = order[i]
                flags[j] = flags[i]
                walls[j] = walls[i]
            alive[j] = 1
            j += 1
    return j
