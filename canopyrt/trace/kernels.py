"""The numba kernels of the wavefront loop: segment limits, and the events that end a segment
(leaf, ground, wall, escape) with scattering, tallies and Russian roulette.

Photons are :data:`~canopyrt.trace.records.PHOTON_DTYPE` records ``ph`` with their per-band
weights ``w`` (:mod:`canopyrt.trace.records`); :func:`bounce` is the event loop, one short
dispatcher over the functions below, each one event of the physics.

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
from .records import HIT_GROUND, HIT_LEAF, HIT_WOOD, SKY, UNCOLLIDED
from .rng import uniform, uniform3

inlined = njit(cache=True, nogil=True, inline="always")
"""The decorator of the small functions the event loop is made of (the events, their tallies,
frames and walls): numba inlines each into its caller before compiling, so an event is
optimised together with the loop around it and no call passes the argument tuples (every array
in them is several machine words). Results are bitwise those of separate calls; on the trace
benchmark's scene it halves the time of :func:`bounce` (970 -> 490 ns per photon path,
``benchmarks/trace_breakdown.py``, 2026-12-24). Compilation (on a scene's first run only;
cached afterwards) takes as long as before."""

# where a segment ends when nothing is hit before it
END_WALL_X = 0
END_WALL_Y = 1
END_GROUND = 2
END_TOP = 3


# the engine's blocks (indices into ``off``; ground irradiance and its direct part are counted
# through the crossing table's ground cell)
T_CANOPY, T_GROUND, T_REFLECT, T_GIRR, T_GDIR, T_TRUNC, T_PROFILE, T_GROUPS, T_PLACES = range(9)

# counters
C_QUERIES, C_LEAF, C_GROUND, C_WALL, C_ESCAPE, C_MICROFACET, C_ROULETTE, C_TRUNCATED, C_STUCK, C_SHADOW = range(10)
NCOUNTERS = 10

TRI_DTYPE = np.dtype([("nx", np.float64), ("ny", np.float64), ("nz", np.float64),
                      ("material", np.int16), ("group", np.int16), ("spin", np.float32)])
"""What a leaf event reads of the triangle it hit, one 32-byte record per triangle (the same on
every periodic instance): unit normal, material index, canopy group, and ``spin``: the angle
(radians) of the leaf's midrib from the first tangent of :func:`onb` of the normal, where the
material is anisotropic (its BRDF's ``x`` axis), NaN elsewhere (the frame is then :func:`onb`'s,
whose azimuth an isotropic BSDF does not see). One record instead of several arrays is one cache
miss per hit instead of several, on scenes whose triangles do not fit in the caches."""

MAX_IDS = int(np.iinfo(np.int16).max) + 1
"""Materials, and canopy groups, a scene may have (the record's 16-bit ids)."""


def triangle_records(normals, material, group, spin=None) -> np.ndarray:
    """The :data:`TRI_DTYPE` records of the triangles with ``normals`` (T, 3), ``material`` and
    ``group`` (T,) and ``spin`` (T,) radians or NaN (default: NaN, no axis)."""
    for what, ids in (("materials", material), ("canopy groups", group)):
        if len(ids) and int(np.max(ids)) >= MAX_IDS:
            raise ValueError(f"the scene has {int(np.max(ids)) + 1} {what}; the tracer holds at most {MAX_IDS}")
    rec = np.empty(normals.shape[0], TRI_DTYPE)
    for k, name in enumerate(("nx", "ny", "nz")):
        rec[name] = normals[:, k]
    rec["material"] = material
    rec["group"] = group
    rec["spin"] = np.nan if spin is None else spin
    return rec


MAX_WALLS = 100_000
"""Wall crossings after which a photon that never meets anything (a horizontal ray in an empty
layer) is stopped; its weight is tallied as truncated and counted."""


@inlined
def segment_limit(x, y, z, dx, dy, dz, lx, ly, ztop, halo):
    """``(t, kind)``: the distance from ``(x, y, z)`` (inside the plot) to the wall of the
    extended box ``[-halo, Lx + halo] x [-halo, Ly + halo]``, the ground or the top plane along
    ``(dx, dy, dz)``, whichever comes first, and which one it is."""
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
    return max(t, 0.0), k


@njit(cache=True, nogil=True)
def segment_limits(pos, dirn, n, lx, ly, ztop, halo, tfar, endkind):
    """:func:`segment_limit` of each of the first ``n`` rays, into ``tfar`` and ``endkind``."""
    for i in range(n):
        tfar[i], endkind[i] = segment_limit(pos[i, 0], pos[i, 1], pos[i, 2], dirn[i, 0], dirn[i, 1], dirn[i, 2],
                                            lx, ly, ztop, halo)


@inlined
def onb(nx, ny, nz):
    """Tangents ``t1, t2`` with ``(t1, t2, n)`` right-handed orthonormal (Duff et al. 2017)."""
    s = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (s + nz)
    b = nx * ny * a
    return (1.0 + s * nx * nx * a, s * b, -s * nx), (b, s + ny * ny * a, -ny)


def onb_array(n):
    """:func:`onb` of every row of ``n`` (N, 3): ``(t1, t2)``, each (N, 3)."""
    nx, ny, nz = n[:, 0], n[:, 1], n[:, 2]
    s = np.where(nz >= 0.0, 1.0, -1.0)
    a = -1.0 / (s + nz)
    b = nx * ny * a
    return (np.column_stack([1.0 + s * nx * nx * a, s * b, -s * nx]),
            np.column_stack([b, s + ny * ny * a, -ny]))


@inlined
def leaf_frame(nx, ny, nz, spin):
    """Tangents ``t1, t2`` of a leaf's frame, ``(t1, t2, n)`` right-handed orthonormal:
    :func:`onb`'s turned by ``spin`` radians about ``n`` (``t1`` then lies along the leaf's
    midrib), or :func:`onb`'s as they are for a NaN ``spin``."""
    t1, t2 = onb(nx, ny, nz)
    if spin != spin:
        return t1, t2
    c = math.cos(spin)
    s = math.sin(spin)
    return ((c * t1[0] + s * t2[0], c * t1[1] + s * t2[1], c * t1[2] + s * t2[2]),
            (c * t2[0] - s * t1[0], c * t2[1] - s * t1[1], c * t2[2] - s * t1[2]))


@inlined
def placed_record(tr, R, out):
    """``tr`` (a :data:`TRI_DTYPE` record of a template's triangle, in the template's frame)
    as seen on an instance turned by the rotation ``R`` (3, 3), into ``out``: the normal
    ``R n``, and the midrib's angle from :func:`onb`'s first tangent of that normal (the midrib
    is the first tangent of :func:`leaf_frame` in the template, ``R`` of it in the world; NaN
    stays NaN: no midrib)."""
    nx = R[0, 0] * tr.nx + R[0, 1] * tr.ny + R[0, 2] * tr.nz
    ny = R[1, 0] * tr.nx + R[1, 1] * tr.ny + R[1, 2] * tr.nz
    nz = R[2, 0] * tr.nx + R[2, 1] * tr.ny + R[2, 2] * tr.nz
    spin = tr.spin
    if spin == spin:
        m, _ = leaf_frame(tr.nx, tr.ny, tr.nz, spin)
        mx = R[0, 0] * m[0] + R[0, 1] * m[1] + R[0, 2] * m[2]
        my = R[1, 0] * m[0] + R[1, 1] * m[1] + R[1, 2] * m[2]
        mz = R[2, 0] * m[0] + R[2, 1] * m[1] + R[2, 2] * m[2]
        u1, u2 = onb(nx, ny, nz)
        spin = math.atan2(mx * u2[0] + my * u2[1] + mz * u2[2], mx * u1[0] + my * u1[1] + mz * u1[2])
    out.nx = nx
    out.ny = ny
    out.nz = nz
    out.material = tr.material
    out.group = tr.group
    out.spin = spin


@inlined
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


@inlined
def opposite_wall(x, y, dx, dy, k, lx, ly, halo):
    """A ray's exit point ``(x, y)`` on wall ``k`` of the extended box, moved back into the plot
    by one plot size (the same point of the periodic canopy, where the ray continues)."""
    if k == END_WALL_X:
        return (halo if dx > 0.0 else lx - halo), wrap(y, ly)
    return wrap(x, lx), (halo if dy > 0.0 else ly - halo)


@inlined
def _roulette(w, i, nb, threshold, seed, photon, ev, counters):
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
    if uniform(seed, photon, ev, 4) < q:
        for b in range(nb):
            w[i, b] = w[i, b] / q
        return True
    counters[C_ROULETTE] += 1
    return False


@inlined
def _truncate(p, w, i, nb, row, off_trunc, counters):
    """The scattering-order limit: the photon's weight goes to the truncated tally."""
    for b in range(nb):
        row[off_trunc + b] += w[i, b]
        w[i, b] = 0.0
    p.alive = 0
    counters[C_TRUNCATED] += 1


@inlined
def _scattered(ok, p, w, i, nb, ev, rr_threshold, seed, counters):
    """After a scattering event: count the order, clear the uncollided flag, advance the event
    and play Russian roulette; a failed scatter or a killed photon has its weights zeroed.
    Returns whether the photon lives on."""
    if ok:
        p.order += 1
        p.flags = p.flags & ~UNCOLLIDED
        p.event = ev + 1
        ok = _roulette(w, i, nb, rr_threshold, seed, p.photon, ev, counters)
    if not ok:
        for b in range(nb):
            w[i, b] = 0.0
    return ok


@inlined
def _record(events, ev_w, n_events, a, m, hit, px, py, pz, nx, ny, nz, spin, p, w, i, nb):
    """Append the scattering event of photon ``p`` (row ``i`` of ``w``, before its weights
    change) at ``(px, py, pz)`` on a surface of normal ``n`` (and leaf ``spin``, see
    :func:`leaf_frame`) to the peel-off records."""
    r = n_events[0]
    n_events[0] = r + 1
    e = events[r]
    e.point[0] = px
    e.point[1] = py
    e.point[2] = pz
    e.normal[0] = nx
    e.normal[1] = ny
    e.normal[2] = nz
    e.spin = spin
    for c in range(3):
        e.wi[c] = -p.dir[c]
    e.dist = p.dist
    e.shift[0] = p.shift[0]
    e.shift[1] = p.shift[1]
    e.atom = a
    e.material = m
    e.order = p.order + 1
    e.hit = hit
    for b in range(nb):
        ev_w[r, b] = w[i, b]


@inlined
def _add(row, o, w, i, nb):
    for b in range(nb):
        row[o + b] += w[i, b]


@inlined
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


@inlined
def count_crossings(cross, row, p, w, i, nb, tseg, direct, lx, ly):
    """The crossings of photon ``p``'s segment (length ``tseg``) with the sensor planes above
    the ground: down when ``z0 > h >= z1``, up when ``z0 < h <= z1``
    (:mod:`canopyrt.tally.crossings`)."""
    z0 = p.pos[2]
    dzi = p.dir[2]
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
        cell = _cell(c, wrap(p.pos[0] + tc * p.dir[0], lx), wrap(p.pos[1] + tc * p.dir[1], ly), lx, ly, nb)
        if cell < 0:
            continue
        _add(row, o + cell, w, i, nb)
        if down and direct and c.direct >= 0:
            _add(row, c.direct + cell, w, i, nb)


@inlined
def count_arrival(cross, row, w, i, nb, gx, gy, direct, lx, ly):
    """A photon (row ``i`` of ``w``) reaching the ground at ``(gx, gy)``: every ground shape it
    falls in."""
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


@inlined
def _leave(p, x, y, z, dx, dy, dz):
    """Photon ``p`` continues from ``(x, y, z)`` along ``(dx, dy, dz)`` (a unit vector)."""
    p.pos[0] = x
    p.pos[1] = y
    p.pos[2] = z
    p.dir[0] = dx
    p.dir[1] = dy
    p.dir[2] = dz
    p.walls = 0


@inlined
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


@inlined
def log_element(elog, a, elem, wbefore, w, i, nb, direct, absorbed):
    """Append one event of element ``elem`` to the element log ``elog`` = ``(atom, element,
    absorbed (cap, nb), direct, count)``: the batch's atom ``a``, the weight absorbed per band
    (``wbefore - w[i]``, or none when not ``absorbed``), and ``direct``, the uncollided
    sunlight the element intercepted. A full log sets ``count[1]`` and drops the event: the
    batch is then traced again with more room (:func:`canopyrt.trace.engine.trace_range`)."""
    ev_atom, ev_elem, ev_d, ev_direct, ev_n = elog
    k = ev_n[0]
    if k >= ev_atom.shape[0]:
        ev_n[1] = 1
        return
    ev_atom[k] = a
    ev_elem[k] = elem
    for b in range(nb):
        ev_d[k, b] = wbefore[b] - w[i, b] if absorbed else 0.0
    ev_direct[k] = direct
    ev_n[0] = k + 1


@inlined
def leaf_event(p, w, i, a, row, tr, slot, t, scene, tally, wbefore, counters, peel):
    """Photon ``p`` hits leaf triangle ``tr`` (a :data:`TRI_DTYPE` record) after ``t`` m: it is
    truncated at the order limit (returns False), or scatters off the leaf's BSDF (the absorbed
    weight ``wbefore - w[i]`` tallied per band, layer and group, and in the placement's ``slot``
    of the placed trees' block unless it is -1; returns True), plays Russian roulette and leaves
    from the side it exits by."""
    model, params, ground_rho, wood, lx, ly, ztop, halo, eps, seed, max_order, rr_threshold = scene
    off, nb, layer_dz, nlayers, cross = tally
    peel_on, events, ev_w, n_events = peel
    counters[C_LEAF] += 1
    rx = p.pos[0] + t * p.dir[0]
    ry = p.pos[1] + t * p.dir[1]
    hx = wrap(rx, lx)   # a hit on a neighbour instance is the original
    hy = wrap(ry, ly)
    hz = p.pos[2] + t * p.dir[2]
    p.dist += t
    p.shift[0] += rx - hx
    p.shift[1] += ry - hy
    lay = min(max(int(hz / layer_dz), 0), nlayers - 1)
    g = tr.group
    if max_order > 0 and p.order >= max_order:
        _truncate(p, w, i, nb, row, off[T_TRUNC], counters)
        return False
    nx, ny, nz = tr.nx, tr.ny, tr.nz
    t1, t2 = leaf_frame(nx, ny, nz, tr.spin)
    # wi = -direction, in the leaf frame
    wix = -(p.dir[0] * t1[0] + p.dir[1] * t1[1] + p.dir[2] * t1[2])
    wiy = -(p.dir[0] * t2[0] + p.dir[1] * t2[1] + p.dir[2] * t2[2])
    wiz = -(p.dir[0] * nx + p.dir[1] * ny + p.dir[2] * nz)
    m = tr.material
    P = params[m]
    ev = p.event
    if peel_on:
        _record(events, ev_w, n_events, a, m, HIT_WOOD if wood[m] else HIT_LEAF, hx, hy, hz, nx, ny, nz,
                tr.spin, p, w, i, nb)
    u0, u1, u2 = uniform3(seed, p.photon, ev)   # = uniform(seed, photon, ev, 0 / 1 / 2)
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
            h = min(int(uniform(seed, p.photon, ev, 3) * nb), nb - 1)
        wox, woy, woz, ok = scatter_hero(w, i, nb, model[m], P, h, wix, wiy, wiz, u0, u1, u2)
    ok = _scattered(ok, p, w, i, nb, ev, rr_threshold, seed, counters)
    for b in range(nb):
        d = wbefore[b] - w[i, b]
        row[off[T_CANOPY] + b] += d
        row[off[T_PROFILE] + lay * nb + b] += d
        row[off[T_GROUPS] + g * nb + b] += d
        if slot >= 0:
            row[off[T_PLACES] + slot * nb + b] += d
    if not ok:
        p.alive = 0
        return True
    # new direction in world space, origin offset to the side it leaves by
    dx = wox * t1[0] + woy * t2[0] + woz * nx
    dy = wox * t1[1] + woy * t2[1] + woz * ny
    dz = wox * t1[2] + woy * t2[2] + woz * nz
    s = eps if woz > 0.0 else -eps
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    _leave(p, hx + s * nx, hy + s * ny, max(hz + s * nz, 0.0), dx / norm, dy / norm, dz / norm)
    return True


@inlined
def ground_event(p, w, i, a, row, direct, scene, tally, wbefore, counters, peel):
    """Photon ``p`` reaches the ground plane ``z = 0``: its arrival is counted by the ground
    shapes, then it is truncated at the order limit, or reflected diffusely with the ground's
    reflectance (the rest absorbed) after Russian roulette."""
    model, params, ground_rho, wood, lx, ly, ztop, halo, eps, seed, max_order, rr_threshold = scene
    off, nb, layer_dz, nlayers, cross = tally
    peel_on, events, ev_w, n_events = peel
    counters[C_GROUND] += 1
    t = -p.pos[2] / p.dir[2]
    rx = p.pos[0] + t * p.dir[0]
    ry = p.pos[1] + t * p.dir[1]
    gx = wrap(rx, lx)
    gy = wrap(ry, ly)
    p.dist += t
    p.shift[0] += rx - gx
    p.shift[1] += ry - gy
    count_arrival(cross, row, w, i, nb, gx, gy, direct, lx, ly)
    if max_order > 0 and p.order >= max_order:
        _truncate(p, w, i, nb, row, off[T_TRUNC], counters)
        return
    ev = p.event
    if peel_on:
        _record(events, ev_w, n_events, a, -1, HIT_GROUND, gx, gy, 0.0, 0.0, 0.0, 1.0, math.nan, p, w, i, nb)
    for b in range(nb):
        wbefore[b] = w[i, b]
        w[i, b] = w[i, b] * ground_rho[b]
    ok = _scattered(True, p, w, i, nb, ev, rr_threshold, seed, counters)
    for b in range(nb):
        row[off[T_GROUND] + b] += wbefore[b] - w[i, b]
    if not ok:
        p.alive = 0
        return
    dx, dy, dz = cosine_hemisphere(uniform(seed, p.photon, ev, 1), uniform(seed, p.photon, ev, 2), 1.0)
    _leave(p, gx, gy, 0.0, dx, dy, dz)


@inlined
def escape(p, w, i, row, off, nb, counters):
    """Photon ``p`` leaves through the top plane: its weight is reflectance."""
    counters[C_ESCAPE] += 1
    for b in range(nb):
        row[off[T_REFLECT] + b] += w[i, b]
        w[i, b] = 0.0
    p.alive = 0


@inlined
def wall_event(p, w, i, k, row, t, lx, ly, ztop, halo, off, nb, counters):
    """Photon ``p`` reaches wall ``k`` of the extended box after ``t`` m and continues from the
    opposite side of the plot; after :data:`MAX_WALLS` crossings without an event it is stopped."""
    counters[C_WALL] += 1
    rx = p.pos[0] + t * p.dir[0]
    ry = p.pos[1] + t * p.dir[1]
    z = p.pos[2] + t * p.dir[2]
    x, y = opposite_wall(rx, ry, p.dir[0], p.dir[1], k, lx, ly, halo)
    p.dist += t
    p.shift[0] += rx - x
    p.shift[1] += ry - y
    p.pos[0] = x
    p.pos[1] = y
    p.pos[2] = min(max(z, 0.0), ztop)
    p.walls += 1
    if p.walls > MAX_WALLS:
        for b in range(nb):
            row[off[T_TRUNC] + b] += w[i, b]
            w[i, b] = 0.0
        p.alive = 0
        counters[C_STUCK] += 1


@njit(cache=True, nogil=True)
def bounce(n, ph, w, prim, inst, thit, tfar, endkind, surfaces, scene, tally, split, acc, first_atom_photon,
           atom_size, wbefore, counters, peel):
    """Resolve one segment per live photon (rows ``0..n-1`` of ``ph`` and ``w``): its sensor
    crossings, then the event that ends it: a leaf (scatter), the ground (absorb and reflect),
    the top plane (escape) or a wall (wrap to the opposite side). Tallies go to
    ``acc[atom]``; dead photons get ``alive = 0``. ``prim``, ``inst``: the triangle record
    and the instance each segment hit; ``split``: ``(slots, element of record, element base,
    element log)``: per instance the row of the placed trees' block (empty: none), and the
    per-element tallies' maps and log (:mod:`canopyrt.trace.elements`; empty maps: none), kept
    out of ``tally`` because every array in a tuple an event function takes costs each event a
    reference count (measured: 20 % of the event kernel with ten arrays, ``trace_breakdown.py``); ``surfaces``: ``(tri, rotation, turned)``, the
    :data:`TRI_DTYPE` records and, per instance, its rotation (3, 3) and whether it turns
    (a hit on a turned instance sees its record through :func:`placed_record`). ``scene``: ``(model, params, ground_rho,
    wood, lx, ly, z_top, halo, eps, seed, max_order, rr_threshold)``; ``tally``: ``(off, nb,
    layer_dz, nlayers, cross)``; ``peel``: ``(on, events, weights, count)``: with ``on`` every
    scattering event is recorded (:mod:`canopyrt.trace.peel` sends its shadow rays)."""
    lx, ly, ztop, halo = scene[4], scene[5], scene[6], scene[7]
    off, nb, cross = tally[0], tally[1], tally[4]
    slots, elem_of_record, elem_base, elog = split
    elements = elem_of_record.shape[0] > 0
    tri, rotation, turned = surfaces
    seen = np.empty(1, TRI_DTYPE)     # a hit triangle as a turned instance shows it
    planes = False            # any shape above the ground: segments can cross it
    for k in range(cross.shape[0]):
        if not cross[k].ground:
            planes = True
    shift = -1                # atoms of a power of two photons (ATOM = 256): a shift, not a division
    if atom_size > 0 and atom_size & (atom_size - 1) == 0:
        shift = 0
        while (1 << shift) < atom_size:
            shift += 1
    for i in range(n):
        p = ph[i]
        d = p.photon - first_atom_photon      # >= 0: the batch's photons follow its first
        a = d >> shift if shift >= 0 else d // atom_size
        row = acc[a]
        hit = prim[i]
        direct = (p.flags & UNCOLLIDED) != 0 and (p.flags & SKY) == 0
        if planes:
            count_crossings(cross, row, p, w, i, nb, thit[i] if hit >= 0 else tfar[i], direct, lx, ly)
        if hit >= 0:
            tr = tri[hit]
            k = inst[i]
            if k >= 0 and turned[k]:
                placed_record(tr, rotation[k], seen[0])
                tr = seen[0]
            slot = slots[k] if k >= 0 and k < slots.shape[0] else -1
            elem = -1
            if elements:
                elem = elem_of_record[hit]
                if elem >= 0 and k >= 0 and k < elem_base.shape[0]:
                    elem += elem_base[k]
            tallied = leaf_event(p, w, i, a, row, tr, slot, thit[i], scene, tally, wbefore, counters, peel)
            if elem >= 0:             # uncollided sunlight arrives with weight 1 in every band
                if tallied:
                    log_element(elog, a, elem, wbefore, w, i, nb, 1.0 if direct else 0.0, True)
                elif direct:
                    log_element(elog, a, elem, wbefore, w, i, nb, 1.0, False)
        elif endkind[i] == END_GROUND:
            ground_event(p, w, i, a, row, direct, scene, tally, wbefore, counters, peel)
        elif endkind[i] == END_TOP:
            escape(p, w, i, row, off, nb, counters)
        else:
            wall_event(p, w, i, endkind[i], row, tfar[i], lx, ly, ztop, halo, off, nb, counters)
