"""The elements a scene splits its absorbed light by (``simulation.absorption_by = "leaf"`` or
``"triangle"``): which element a hit belongs to, and what the result says of each.

Invariant: every leaf (or every input triangle) the scene holds is one element, numbered once:
the plot's own first (their ``leaf`` ids; or per canopy entry its triangles in input order, a
mesh's in file order, the pieces that wrapping at the plot's edges cut from one triangle being
one element), then for each placed template, placement by placement, the template's (a
placement's periodic copies are the same element). A
hit on a triangle record ``r`` of instance ``k`` is element ``of_record[r] + base[k]``
(``of_record`` -1: not an element, e.g. trunks and mesh triangles when leaves are asked for); the tracer logs the element's absorbed weight per
band and the uncollided sunlight it intercepts (:func:`canopyrt.trace.kernels.log_element`), and
:class:`canopyrt.tally.elements.ElementSums` sums them in photon order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ElementTable", "element_table"]


@dataclass
class ElementTable:
    """What the kernels read (``of_record``, ``base``) and the result reports of each element:
    ``by`` (``"leaf"`` or ``"triangle"``), ``area`` (m^2, one-sided), ``centre`` (E, 3) m
    (area-weighted mean of its triangles' centroids, moved into the plot), ``leaf`` (its leaf
    index in the plot or in its template, -1: not a leaf), ``face`` (its (first) input
    triangle: :meth:`~canopyrt.geometry.Geometry.faces`, in its entry or template),
    ``group`` (index into the scene's groups), ``placement`` (the placement's id, -1 in the plot),
    ``entry`` (index of the canopy entry, as ``entries`` names them) and ``beam`` (E,): the
    fraction of the incident horizontal irradiance a fully sunlit element would intercept of the
    sun's beam, ``sum over its triangles of A |n . s| / (cos theta_s Lx Ly)`` times the beam's
    share of the light (the reference of its sunlit share)."""

    by: str
    of_record: np.ndarray
    base: np.ndarray
    area: np.ndarray
    centre: np.ndarray
    leaf: np.ndarray
    face: np.ndarray
    group: np.ndarray
    placement: np.ndarray
    entry: np.ndarray
    entries: list
    beam: np.ndarray

    @property
    def count(self) -> int:
        return int(self.area.shape[0])

    def nbytes(self) -> int:
        """Bytes of the description: per element (area, centre, ids, beam: 80) and the map from
        the held triangle records (4 a triangle) and instances (8 an instance)."""
        return int(sum(getattr(self, f).nbytes for f in ("of_record", "base", "area", "centre", "leaf", "face",
                                                          "group", "placement", "entry", "beam")))

    def element_bytes(self) -> int:
        """Bytes of the description per element, the map aside."""
        return int(sum(getattr(self, f).itemsize * (3 if f == "centre" else 1)
                       for f in ("area", "centre", "leaf", "face", "group", "placement", "entry", "beam")))


def _units(geo, by: str, entry_of_group: dict):
    """Per triangle of ``geo`` its element (-1: none) under ``by`` (``"leaf"``: its leaf id,
    ``"triangle"``: its input triangle, per canopy entry), and the element count."""
    if by == "triangle":
        if not geo.ntriangles:
            return np.zeros(0, np.int64), 0
        entry = np.array([entry_of_group.get(g, -1) for g in range(len(geo.group_names))], np.int64)
        face = geo.faces()
        key = (entry[np.asarray(geo.group, np.int64)] + 1) * (int(face.max()) + 1) + face
        uniq, inv = np.unique(key, return_inverse=True)
        return inv.astype(np.int64).reshape(-1), int(uniq.size)
    leaf = np.asarray(geo.leaf, dtype=np.int64)
    n = int(leaf.max()) + 1 if leaf.size and leaf.max() >= 0 else 0
    return np.where(leaf >= 0, leaf, -1), n


def _gather(geo, key, n, R, scale, s):
    """Per element of ``geo`` (elements ``key``, n of them), turned by ``R`` and scaled by
    ``scale``: area, area-weighted centre (unturned, unmoved), group, leaf id, first input
    triangle, and ``sum A |(R n) . s|`` over its triangles."""
    sel = key >= 0
    k = key[sel]
    a = geo.triangle_areas()[sel]
    c = geo.corners()[sel].mean(axis=1)
    area = np.bincount(k, weights=a, minlength=n).astype(np.float64)       # (float even when empty)
    centre = np.column_stack([np.bincount(k, weights=a * c[:, j], minlength=n) for j in range(3)]).astype(np.float64)
    centre /= np.maximum(area, 1e-300)[:, None]
    first = np.full(n, -1, np.int64)
    idx = np.flatnonzero(sel)
    first[k[::-1]] = idx[::-1]
    group = np.asarray(geo.group, dtype=np.int64)[np.maximum(first, 0)]
    leaf = np.asarray(geo.leaf, dtype=np.int64)[np.maximum(first, 0)]
    face = geo.faces()[np.maximum(first, 0)] if n else np.zeros(0, np.int64)
    cos = np.abs(geo.normals()[sel] @ (R.T @ s))
    beam = np.bincount(k, weights=a * cos, minlength=n).astype(np.float64)
    return area * scale ** 2, centre, group, leaf, face, beam * scale ** 2


def element_table(geo, embree, sun_direction, diffuse_fraction: float, by: str = "leaf") -> ElementTable:
    """The elements of ``geo`` (module docstring; ``by``: ``"leaf"`` or ``"triangle"``), for the
    Embree scene ``embree`` (its record order and instances: :mod:`canopyrt.trace.placed`);
    ``sun_direction``: the way sunlight travels (unit, ``z < 0``), ``diffuse_fraction``: the
    sky's share of the light."""
    s = -np.asarray(sun_direction, dtype=np.float64)
    share = (1.0 - float(diffuse_fraction)) / (s[2] * geo.plot[0] * geo.plot[1])
    plot = np.array(geo.plot, dtype=np.float64)
    names = [e.name for e in geo.entries]
    entry_of_group = {}
    for i, name in enumerate(names):
        for g, gname in enumerate(geo.group_names):
            if gname == name or gname.startswith(f"{name}/") or gname == f"{name}_trunks":
                entry_of_group.setdefault(g, i)
    parts, of_record = [], []
    key, n0 = _units(geo, by, entry_of_group)
    area, centre, group, leaf, first, beam = _gather(geo, key, n0, np.eye(3), 1.0, s)
    entry = np.array([entry_of_group.get(int(g), -1) for g in group], dtype=np.int64)
    parts.append((area, centre, leaf, first, group, np.full(n0, -1, np.int64), entry, beam * share))
    of_record.append(key)
    start, bases = n0, {}
    for j, t in enumerate(geo.templates):
        mesh, P = t.mesh, t.placements
        key, m = _units(mesh, by, {g: names.index(t.name) for g in range(len(mesh.group_names))}
                        if t.name in names else {})
        of_record.append(key)
        R, lin = P.rotations(), P.linear()
        bases[j] = start + m * np.arange(len(P), dtype=np.int64)
        ent = names.index(t.name) if t.name in names else -1
        for k in range(len(P)):
            a_t, c_t, g_t, l_t, f_t, b_t = _gather(mesh, key, m, R[k], P.scale[k], s)
            cen = c_t @ lin[k].T + P.xyz[k]
            cen[:, :2] -= np.floor(cen[:, :2] / plot) * plot
            parts.append((a_t, cen, l_t, f_t, g_t, np.full(m, P.ids[k], np.int64), np.full(m, ent, np.int64),
                          b_t * share))
        start += m * len(P)
    # per Embree instance: the first element of the placement it copies (the plot's copies: 0)
    base = np.zeros(embree.instance_template.size, np.int64)
    per_copy = getattr(embree, "placement_of_copy", [])
    for j in range(len(geo.templates)):
        sel = embree.instance_template == j
        if np.any(sel):
            base[sel] = bases[j][per_copy[j][embree.instance_copy[sel]]]
    cat = [np.concatenate([p[i] for p in parts]) for i in range(8)]
    return ElementTable(by, np.concatenate(of_record).astype(np.int32), base, cat[0], cat[1].reshape(-1, 3), cat[2], cat[3],
                        cat[4], cat[5], cat[6], names, cat[7])
