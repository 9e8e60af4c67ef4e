"""Trees: crowns filled with leaves, and trunks."""

from __future__ import annotations

import math

import numpy as np

from ..config.canopy import grid_shape
from .crowns import Crown
from .leaves import LeafSet, leaf_count, leaf_frames, place_leaves
from .shapes import leaf_mesh

MAX_TRIES = 200
"""Rounds of rejection sampling before a leaf that does not fit its crown is an error."""


def tree_positions(kind: str, count: int, plot, rng: np.random.Generator) -> np.ndarray:
    """``count`` trunk positions (count, 2) in metres: ``"random"`` (uniform, independent) or
    ``"grid"`` (cell centres of the ``nx x ny`` grid closest to square cells)."""
    lx, ly = plot
    if kind == "random":
        return rng.random((count, 2)) * np.array([lx, ly])
    shape = grid_shape(count, plot)
    if shape is None:
        raise ValueError(f"{count} trees do not fill a grid over the {lx:g} x {ly:g} m plot")
    nx, ny = shape
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * lx / nx, (np.arange(ny) + 0.5) * ly / ny, indexing="xy")
    return np.column_stack([gx.ravel(), gy.ravel()])


def split_count(total: int, weights: np.ndarray) -> np.ndarray:
    """Whole numbers summing to ``total`` in proportion to ``weights`` (largest remainders)."""
    w = np.asarray(weights, dtype=np.float64)
    share = total * w / w.sum()
    n = np.floor(share).astype(np.int64)
    rest = total - int(n.sum())
    if rest:
        n[np.argsort(-(share - n), kind="stable")[:rest]] += 1
    return n


def fill_crown(crown: Crown, count: int, lad, ov: np.ndarray, ot: np.ndarray,
               rng: np.random.Generator):
    """``count`` leaves (outline ``ov``/``ot``) with every vertex inside ``crown``: centres uniform
    in the crown, normals from ``lad``; a candidate poking out of the crown is drawn again."""
    centres = np.empty((0, 3))
    normals = np.empty((0, 3))
    spins = np.empty(0)
    for _ in range(MAX_TRIES):
        need = count - centres.shape[0]
        if need <= 0:
            break
        m = int(need * 1.2) + 8
        c = crown.sample(m, rng)
        nrm = lad.sample_normals(m, rng)
        sp = 2.0 * math.pi * rng.random(m)
        u, v = leaf_frames(nrm, sp)
        pts = c[:, None, :] + ov[None, :, 0, None] * u[:, None, :] + ov[None, :, 1, None] * v[:, None, :]
        ok = crown.contains(pts.reshape(-1, 3)).reshape(m, -1).all(axis=1)
        centres = np.vstack([centres, c[ok]])
        normals = np.vstack([normals, nrm[ok]])
        spins = np.concatenate([spins, sp[ok]])
    if centres.shape[0] < count:
        raise ValueError(f"leaves of {math.sqrt(outline_area(ov, ot) / math.pi):.3g} m do not fit in a "
                         f"{crown.shape} crown of radius {crown.radius:g} m and height "
                         f"{crown.height:g} m: use smaller leaves or larger crowns")
    centres, normals, spins = centres[:count], normals[:count], spins[:count]
    u, v = leaf_frames(normals, spins)
    verts, tris, leaf = place_leaves(ov, ot, centres, u, v)
    return verts, tris, leaf, normals, v


def outline_area(ov, ot) -> float:
    a, b, c = ov[ot[:, 0]], ov[ot[:, 1]], ov[ot[:, 2]]
    return float(0.5 * np.sum((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])))


def crown_leaves(crowns: list[Crown], leaf_area: np.ndarray | float, lad, shape: str, size: float,
                 rng: np.random.Generator, sides: int = 16) -> LeafSet:
    """Leaves inside ``crowns``: ``leaf_area`` m^2 in total (split over the crowns by volume) or
    one value per crown. The leaf count is rounded and the leaf size rescaled so the area is exact."""
    vol = np.array([c.volume for c in crowns])
    per = np.broadcast_to(np.asarray(leaf_area, dtype=np.float64), vol.shape) if np.ndim(leaf_area) \
        else float(leaf_area) * vol / vol.sum()
    total = float(np.sum(per))
    count, used = leaf_count(total, shape, size)
    counts = split_count(count, per) if count else np.zeros(len(crowns), dtype=np.int64)
    ov, ot = leaf_mesh(shape, used, sides)
    parts_v, parts_t, parts_l, parts_n, parts_a = [], [], [], [], []
    offset_v = offset_l = 0
    for crown, n in zip(crowns, counts):
        if n == 0:
            continue
        v, t, lf, nrm, ax = fill_crown(crown, int(n), lad, ov, ot, rng)
        parts_v.append(v)
        parts_t.append(t + offset_v)
        parts_l.append(lf + offset_l)
        parts_n.append(nrm)
        parts_a.append(ax)
        offset_v += v.shape[0]
        offset_l += int(n)
    if not parts_v:
        z = np.zeros((0, 3))
        return LeafSet(z, np.zeros((0, 3), np.int64), np.zeros(0, np.int64), z, used, math.pi * used ** 2, z)
    return LeafSet(np.vstack(parts_v), np.vstack(parts_t), np.concatenate(parts_l), np.vstack(parts_n),
                   used, math.pi * used * used, np.vstack(parts_a))


def trunk_mesh(x: float, y: float, radius: float, top: float, sides: int = 12):
    """The side of a vertical cylinder (a trunk) from the ground to ``top`` (m), as ``sides``
    quads split in two triangles, normals facing outward. Returns (vertices, triangles)."""
    phi = 2.0 * math.pi * np.arange(sides) / sides
    ring = np.column_stack([x + radius * np.cos(phi), y + radius * np.sin(phi)])
    verts = np.vstack([np.column_stack([ring, np.zeros(sides)]), np.column_stack([ring, np.full(sides, top)])])
    i = np.arange(sides)
    j = (i + 1) % sides
    tris = np.vstack([np.column_stack([i, j, j + sides]), np.column_stack([i, j + sides, i + sides])])
    return verts, tris.astype(np.int64)
