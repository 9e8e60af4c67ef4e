"""Leaf outlines and their triangulations, in the leaf plane ``(u, v)``.

Every outline has the area of a disk of radius ``size`` (``pi size**2``, metres squared), so at
fixed ``size`` changing the shape keeps the leaf area: ``size`` is the equivalent-disk radius.
Outlines are counter-clockwise, have their centroid at the origin, and species outlines have
the midrib along ``+v`` (tip at ``+v``, petiole at ``-v``). ::

    from canopyrt.geometry.shapes import leaf_mesh, leaf_outline
    poly = leaf_outline("oak", 0.05)          # (m, 2) polygon, area pi * 0.05**2 m^2
    verts, tris = leaf_mesh("maple", 0.05)    # fan triangulation, CCW triangles

Shapes (:data:`SHAPES`):

``disk``
    Regular polygon with ``sides`` vertices (default 16), the first at ``+u``.
``square``
    Axis-aligned square of side ``sqrt(pi) size``.
``maple``
    Norway maple (*Acer platanoides*): five palmate lobes, each ending in a long point with a
    few large pointed teeth, rounded sinuses, a heart-shaped base notched at the petiole;
    slightly wider than long.
``sweetgum``
    American sweetgum (*Liquidambar styraciflua*): a five-pointed star of deep triangular
    lobes with long points, truncate base.
``oak``
    Northern red oak (*Quercus rubra*): pinnately lobed, about 1.7 times as long as wide, nine
    lobes (four pairs and a terminal one) with bristle-tipped teeth, deep rounded sinuses,
    wedge-shaped base.

The species outlines are parametric, built in code (no data files): each is a polar radius
function about a centre (lobe tables of straight-edged teeth and points, joined by a smooth
maximum that rounds the sinuses), sampled every 0.1 degree with the tips kept exactly and
simplified (Visvalingam-Whyatt) to 100 (maple), 72 (sweetgum) and 120 (oak) vertices. Their
vertices are in increasing polar angle about the centre; the oak is then stretched and sheared
by maps that keep rays from the centre as rays, and rescaled along each ray so that its
centroid is the centre. Every species outline is star-shaped about its centroid, so the fan
of triangles from the centroid triangulates it (:func:`leaf_mesh`); this is checked when an
outline is first built.
"""

from __future__ import annotations

import difflib
import functools

import numpy as np

__all__ = ["SHAPES", "leaf_outline", "leaf_mesh", "outline_area", "leaf_dimensions"]

SHAPES = ("disk", "square", "maple", "sweetgum", "oak")
"""Names accepted by :func:`leaf_outline` and :func:`leaf_mesh`."""

_CONVEX = ("disk", "square")


# ---------------------------------------------------------------------------------------------
# generic helpers

def outline_area(polygon) -> float:
    """Signed area of a polygon (shoelace formula), in the square of its units.

    ``polygon``: ``(m, 2)`` vertices, not repeating the first; positive when counter-clockwise.
    """
    p = np.asarray(polygon, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3:
        raise ValueError(f"polygon must be an (m, 2) array with m >= 3, got shape {p.shape}")
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _centroid(p):
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = 0.5 * np.sum(cross)
    return np.array([np.sum((x + xn) * cross), np.sum((y + yn) * cross)]) / (6.0 * a)


def _fan_areas(p, centre):
    """Signed areas of the triangles (centre, p_i, p_{i+1})."""
    d = p - centre
    dn = np.roll(d, -1, axis=0)
    return 0.5 * (d[:, 0] * dn[:, 1] - d[:, 1] * dn[:, 0])


def _polar(phi_deg, r):
    phi = np.radians(np.asarray(phi_deg, dtype=np.float64))
    r = np.asarray(r, dtype=np.float64)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def _wrap_deg(d):
    return (np.asarray(d, dtype=np.float64) + 180.0) % 360.0 - 180.0


def _lobe(phi, axis, radius, table, ccw=None):
    """Radius (polar, design units) of one lobe at angles ``phi`` (deg); 0 off the lobe.

    ``table``: ``(offset_deg, r)`` vertices of the lobe's clockwise flank, offsets increasing
    from the lobe's base to 0 at the tip, radii relative to the tip radius ``radius``.
    ``ccw``: the counter-clockwise flank the same way (offsets from its base, negative, to 0);
    by default the mirror image of ``table``. Straight edges join the vertices.
    """
    t = np.asarray(table, dtype=np.float64)
    u = t if ccw is None else np.asarray(ccw, dtype=np.float64)
    off = np.concatenate([t[:, 0], -u[-2::-1, 0]])
    rad = np.concatenate([t[:, 1], u[-2::-1, 1]]) * radius
    d = _wrap_deg(phi - axis)
    out = np.zeros_like(d)
    inside = (d > off[0]) & (d < off[-1])
    j = np.clip(np.searchsorted(off, d[inside]) - 1, 0, off.size - 2)
    p0, p1 = np.radians(off[j]), np.radians(off[j + 1])
    r0, r1 = rad[j], rad[j + 1]
    x = np.radians(d[inside])
    # the straight segment between two polar points, in polar form
    out[inside] = r0 * r1 * np.sin(p1 - p0) / (r0 * np.sin(x - p0) + r1 * np.sin(p1 - x))
    return out


def _cartesian_table(points):
    """A lobe table from ``(half_width, distance)`` points (lobe axis along +y, tip last)."""
    p = np.asarray(points, dtype=np.float64)
    off = -np.degrees(np.arctan2(p[:, 0], p[:, 1]))
    if np.any(np.diff(off) <= 0.0):
        raise RuntimeError("lobe points must turn monotonically toward the lobe axis")
    return [(float(a), float(b)) for a, b in zip(off, np.hypot(p[:, 0], p[:, 1]))]


def _smooth_max(rs, k):
    """``(sum r**k)**(1/k)``: the envelope of several radii, rounding the notches between them."""
    rs = np.asarray(rs)
    return np.sum(rs ** k, axis=0) ** (1.0 / k)


def _notch(phi, centre, half_width, depth, power):
    """Factor (<= 1) that pulls the radius in toward a V-notch at ``centre`` (deg)."""
    x = np.minimum(np.abs(_wrap_deg(phi - centre)) / half_width, 1.0)
    return 1.0 - depth * (1.0 - x ** power)


class _Design:
    """A species outline: polar ``radius(phi_deg)``, angles kept exactly (tips), the stretch
    along ``v`` and forward shear applied afterwards, and the vertex count of the polygon."""

    def __init__(self, radius, tips, stretch, vertices, shear=0.0, balance=False):
        self.radius, self.tips, self.stretch, self.vertices = radius, tips, stretch, vertices
        self.shear, self.balance = shear, balance


def _maple():
    """Norway maple: 5 broad lobes, long points, pointed spreading teeth; cordate base."""
    big = [(-28.0, 0.30), (-24.5, 0.46), (-20.5, 0.58), (-19.0, 0.63), (-15.5, 0.80),
           (-12.5, 0.68), (-10.0, 0.72), (-6.5, 0.80), (-3.0, 0.90), (0.0, 1.0)]
    small = [(-28.0, 0.30), (-24.0, 0.55), (-20.5, 0.64), (-15.5, 0.84), (-13.0, 0.72),
             (-9.0, 0.80), (-4.0, 0.90), (0.0, 1.0)]
    lobes = [(-22.0, 0.64, small), (33.0, 0.94, big), (90.0, 1.00, big), (147.0, 0.94, big),
             (202.0, 0.64, small)]

    def radius(phi):
        down = np.clip(-np.sin(np.radians(phi)), 0.0, None)
        parts = [0.42 + 0.16 * down ** 2] + [_lobe(phi, ax, rad, tab) for ax, rad, tab in lobes]
        r = _smooth_max(parts, 14.0)
        return r * _notch(phi, 270.0, 24.0, 0.70, 0.8)

    tips = [ax + sgn * off for ax, _, tab in lobes for off in _corners(tab) for sgn in (1, -1)]
    return _Design(radius, tips + [270.0], 1.0, 100)


def _corners(table):
    """Offsets (deg, >= 0) of the local radius maxima (tips, teeth) of a lobe table."""
    t = np.asarray(table)
    r = t[:, 1]
    out = [0.0]
    for i in range(1, len(r) - 1):
        if r[i] > r[i - 1] and r[i] > r[i + 1]:
            out.append(-t[i, 0])
    return out


def _sweetgum():
    """Sweetgum: 5 deep triangular lobes with long points; truncate base."""
    tab = [(-40.0, 0.18), (-32.0, 0.40), (-24.0, 0.495), (-15.0, 0.61), (-8.0, 0.735),
           (-3.5, 0.85), (-1.2, 0.94), (0.0, 1.0)]
    lobes = [(90.0, 1.00), (20.0, 0.96), (160.0, 0.96), (-50.0, 0.84), (230.0, 0.84)]

    def radius(phi):
        parts = [np.full_like(phi, 0.37)] + [_lobe(phi, ax, rad, tab) for ax, rad in lobes]
        r = _smooth_max(parts, 30.0)
        return r * _notch(phi, 270.0, 25.0, 0.12, 1.5)

    return _Design(radius, [ax for ax, _ in lobes], 1.0, 72)


def _oak():
    """Northern red oak: pinnate, 4 lobe pairs and a terminal lobe, bristle-tipped teeth."""
    # lobes as (half-width, distance from the leaf centre) points, relative to the tip distance;
    # clockwise (lower) and counter-clockwise (upper) flanks, tip last
    lower = [(0.30, 0.30), (0.165, 0.50), (0.145, 0.66), (0.17, 0.86), (0.175, 0.90),
             (0.10, 0.85), (0.075, 0.92), (0.025, 0.95), (0.0, 1.0)]
    upper = [(0.24, 0.30), (0.13, 0.50), (0.115, 0.66), (0.135, 0.85), (0.138, 0.89),
             (0.075, 0.84), (0.05, 0.92), (0.02, 0.95), (0.0, 1.0)]
    term = [(0.26, 0.30), (0.11, 0.60), (0.095, 0.72), (0.11, 0.88), (0.112, 0.92),
            (0.06, 0.85), (0.045, 0.92), (0.018, 0.95), (0.0, 1.0)]
    lo, up, te = (_cartesian_table(t) for t in (lower, upper, term))
    lobes = [(90.0, 0.86, te, te), (55.0, 0.80, lo, up), (125.0, 0.80, up, lo),
             (19.0, 0.62, lo, up), (161.0, 0.62, up, lo), (-20.0, 0.60, lo, up),
             (200.0, 0.60, up, lo), (-56.0, 0.58, lo, up), (236.0, 0.58, up, lo)]
    base = [(-32.0, 0.30), (-20.0, 0.50), (-9.0, 0.68), (0.0, 0.86)]

    def radius(phi):
        parts = [np.full_like(phi, 0.30), _lobe(phi, 270.0, 1.0, base)]
        parts += [_lobe(phi, ax, rad, cw, ccw) for ax, rad, cw, ccw in lobes]
        return _smooth_max(parts, 16.0)

    tips = [ax + sgn * off for ax, _, cw, ccw in lobes
            for sgn, t in ((1, cw), (-1, ccw)) for off in _corners(t)]
    return _Design(radius, tips + [270.0], 1.12, 120, shear=0.25, balance=True)


_DESIGNS = {"maple": _maple, "sweetgum": _sweetgum, "oak": _oak}


def _simplify(p, keep, m):
    """Visvalingam-Whyatt: drop the vertex of the smallest triangle until ``m`` remain.

    ``p``: open polyline ``(n, 2)`` whose two ends are kept; ``keep``: boolean mask of other
    vertices never dropped.
    """
    idx = np.arange(p.shape[0])
    keep = keep.copy()
    keep[[0, -1]] = True
    while idx.size > m:
        q = p[idx]
        a, b, c = q[:-2], q[1:-1], q[2:]
        area = np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                      - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
        area[keep[idx[1:-1]]] = np.inf
        idx = np.delete(idx, 1 + int(np.argmin(area)))
    return p[idx]


def _balance(p):
    """Scale radii by ``1 - k sin(phi)`` with ``k`` such that the centroid lies on the origin.

    The map keeps every vertex on its ray from the origin, so a polygon star-shaped about the
    origin stays so, and afterwards it is star-shaped about its centroid. Returns ``(p, k)``.
    """
    sin = p[:, 1] / np.hypot(p[:, 0], p[:, 1])

    def offset(k):
        return _centroid(p * (1.0 - k * sin)[:, None])[1]

    k0, k1 = 0.0, 0.05
    f0, f1 = offset(k0), offset(k1)
    for _ in range(60):  # secant iteration; the offset is nearly linear in k
        if f1 == f0 or abs(f1) < 1e-15:
            break
        k0, k1, f0 = k1, k1 - f1 * (k1 - k0) / (f1 - f0), f1
        f1 = offset(k1)
    return p * (1.0 - k1 * sin)[:, None], k1


def _design_polygon(shape):
    """The species polygon in design units (before centring and scaling).

    The designs are symmetric about the midrib: the right half (polar angles -90..90 deg) is
    sampled and simplified, and mirrored, so the outline is exactly symmetric.
    """
    d = _DESIGNS[shape]()
    tips = _wrap_deg(np.asarray(d.tips))
    tips = np.round(tips[(tips >= -90.0) & (tips <= 90.0)], 9)
    grid = np.union1d(np.round(np.linspace(-90.0, 90.0, 1801), 9), tips)
    half = _polar(grid, d.radius(grid))
    half[[0, -1], 0] = 0.0  # the ends lie on the midrib
    half = _simplify(half, np.isin(grid, tips), d.vertices // 2 + 1)
    p = np.vstack([half, half[-2:0:-1] * np.array([-1.0, 1.0])])
    # stretch along the midrib, then shear the sides forward: (u, v) -> (u, s v + h |u|) maps
    # rays from the origin to rays in the same angular order, so star-shapedness is kept
    p = np.stack([p[:, 0], d.stretch * p[:, 1] + d.shear * np.abs(p[:, 0])], axis=1)
    if d.balance:
        p, _ = _balance(p)
    return p


# ---------------------------------------------------------------------------------------------
# validation

def _check_shape(shape):
    if not isinstance(shape, str) or shape.strip().lower() not in SHAPES:
        close = difflib.get_close_matches(str(shape).strip().lower(), SHAPES, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown leaf shape {shape!r}{hint}; valid shapes are "
                         f"{', '.join(SHAPES)}")
    return shape.strip().lower()


def _check_size(size):
    try:
        s = float(size)
    except (TypeError, ValueError):
        raise ValueError(f"leaf size must be a number (the radius in metres of the disk with the "
                         f"leaf's area), got {size!r}") from None
    if isinstance(size, bool) or not np.isfinite(s) or s <= 0.0:
        raise ValueError(f"leaf size must be finite and > 0 (the radius in metres of the disk "
                         f"with the leaf's area), got {size!r}")
    return s


def _check_sides(sides):
    if isinstance(sides, bool) or not isinstance(sides, (int, np.integer)) or sides < 3:
        raise ValueError(f"a disk leaf needs an integer number of sides >= 3, got {sides!r}")
    return int(sides)


# ---------------------------------------------------------------------------------------------
# unit outlines (area pi, centroid at the origin), cached

@functools.lru_cache(maxsize=64)
def _unit_outline(shape, sides):
    if shape == "disk":
        phi = 2.0 * np.pi * np.arange(sides) / sides
        p = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    elif shape == "square":
        p = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    else:
        p = _design_polygon(shape)
    p = p - _centroid(p)
    p *= np.sqrt(np.pi / outline_area(p))
    p = p - _centroid(p)  # rounding of the first shift
    if shape not in _CONVEX:
        fan = _fan_areas(p, np.zeros(2))
        if np.any(fan <= 1e-6 * np.pi):
            raise RuntimeError(f"internal error: the {shape} outline is not star-shaped about "
                               "its centroid")
    p.setflags(write=False)
    return p


def leaf_outline(shape, size, sides=16) -> np.ndarray:
    """The outline of a leaf: ``(m, 2)`` float64 vertices ``(u, v)`` in metres.

    Counter-clockwise, not repeating the first vertex, centroid at the origin, area
    ``pi * size**2`` (``size``: equivalent-disk radius in metres, > 0). ``sides`` (integer
    >= 3) is the vertex count of ``"disk"`` and is ignored by the other shapes. Species shapes
    have the midrib along ``+v``. Raises ``ValueError`` for an unknown shape or a bad size.
    """
    shape = _check_shape(shape)
    size = _check_size(size)
    sides = _check_sides(sides) if shape == "disk" else 0
    return _unit_outline(shape, sides) * size


def leaf_mesh(shape, size, sides=16):
    """A triangulation of :func:`leaf_outline`: ``(vertices2d, triangles)``.

    ``vertices2d``: ``(V, 2)`` float64 in metres; ``triangles``: ``(T, 3)`` int64 indices, every
    triangle counter-clockwise (positive area, so its right-hand normal is the leaf's ``+w``
    front side); the areas sum to ``pi * size**2``. Convex shapes (``disk``, ``square``) are
    fanned from their first vertex (``V = m``, ``T = m - 2``: 2 triangles for a square);
    species shapes are fanned from the centroid, which is vertex 0 (``V = m + 1``, ``T = m``).
    """
    outline = leaf_outline(shape, size, sides)
    m = outline.shape[0]
    if _check_shape(shape) in _CONVEX:
        i = np.arange(1, m - 1, dtype=np.int64)
        tris = np.stack([np.zeros_like(i), i, i + 1], axis=1)
        return outline.copy(), tris
    verts = np.vstack([np.zeros((1, 2)), outline])
    i = np.arange(1, m + 1, dtype=np.int64)
    tris = np.stack([np.zeros_like(i), i, np.where(i == m, 1, i + 1)], axis=1)
    return verts, tris


def leaf_dimensions(shape, size, sides=16):
    """``(length, width)`` of a leaf in metres: its extent along ``v`` (midrib) and ``u``."""
    p = leaf_outline(shape, size, sides)
    ext = p.max(axis=0) - p.min(axis=0)
    return float(ext[1]), float(ext[0])
