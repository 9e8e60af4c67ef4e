"""Leaves as triangles: orient and place a leaf outline, and fill a layer with random leaves."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .shapes import leaf_mesh


@dataclass
class LeafSet:
    """Triangles of ``count`` identical leaves (not yet wrapped into the plot).

    ``vertices`` (V, 3) m, ``triangles`` (T, 3), ``leaf`` (T,) index of each triangle's leaf,
    ``normals`` (count, 3) the leaves' front normals, ``size`` the leaf size actually used (m:
    the requested size rescaled so that the leaf count gives the requested area exactly),
    ``leaf_area`` one leaf's area (m^2), ``axes`` (count, 3) the leaves' midribs (unit, in the
    leaf's plane, petiole to tip: the outline's ``+v``), the ``x`` axis of an anisotropic BRDF."""

    vertices: np.ndarray
    triangles: np.ndarray
    leaf: np.ndarray
    normals: np.ndarray
    size: float
    leaf_area: float
    axes: np.ndarray | None = None

    @property
    def count(self) -> int:
        return int(self.normals.shape[0])


def leaf_frames(normals: np.ndarray, spin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-plane unit axes ``(u, v)`` (each (n, 3)) of leaves with unit ``normals``, turned by
    ``spin`` (radians) about the normal; ``u x v = normal``, so a counter-clockwise outline in
    ``(u, v)`` faces the normal."""
    n = np.asarray(normals, dtype=np.float64)
    ct = np.clip(n[:, 2], -1.0, 1.0)
    st = np.sqrt(np.maximum(0.0, 1.0 - ct * ct))
    phi = np.arctan2(n[:, 1], n[:, 0])
    cp, sp = np.cos(phi), np.sin(phi)
    # t1 (down the slope), t2 (along the contour): t1 x t2 = n for every zenith and azimuth
    t1 = np.column_stack([ct * cp, ct * sp, -st])
    t2 = np.column_stack([-sp, cp, np.zeros_like(cp)])
    c, s = np.cos(spin)[:, None], np.sin(spin)[:, None]
    return c * t1 + s * t2, -s * t1 + c * t2


def place_leaves(outline_vertices: np.ndarray, outline_triangles: np.ndarray, centres: np.ndarray,
                 u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Copies of a flat leaf mesh (2-D ``outline_vertices`` (m, 2), ``outline_triangles`` (k, 3))
    at ``centres`` (n, 3) with in-plane axes ``u``, ``v`` (n, 3). Returns vertices (n m, 3),
    triangles (n k, 3) and each triangle's leaf index (n k,)."""
    n = centres.shape[0]
    m, k = outline_vertices.shape[0], outline_triangles.shape[0]
    a, b = outline_vertices[:, 0], outline_vertices[:, 1]
    verts = centres[:, None, :] + a[None, :, None] * u[:, None, :] + b[None, :, None] * v[:, None, :]
    tris = outline_triangles[None, :, :] + (m * np.arange(n, dtype=np.int64))[:, None, None]
    leaf = np.repeat(np.arange(n, dtype=np.int64), k)
    return verts.reshape(n * m, 3), tris.reshape(n * k, 3), leaf


def leaf_count(area: float, shape: str, size: float) -> tuple[int, float]:
    """Number of leaves of ``size`` giving ``area`` (m^2) and the size that makes it exact.

    Every outline has the area of a disk of radius ``size``; the count is rounded to the nearest
    whole leaf and the size rescaled by ``sqrt(area / (count pi size^2))`` so that the leaf area
    equals ``area`` exactly (the rescaling is within half a leaf's share)."""
    if area <= 0.0:
        return 0, size
    one = math.pi * size * size
    count = max(1, int(round(area / one)))
    return count, size * math.sqrt(area / (count * one))


def vertical_extent(outline_vertices: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest vertex height of each leaf relative to its centre (m)."""
    z = outline_vertices[None, :, 0] * u[:, None, 2] + outline_vertices[None, :, 1] * v[:, None, 2]
    return z.min(axis=1), z.max(axis=1)


def random_leaves(lai: float, plot: tuple[float, float], height: tuple[float, float], lad, shape: str,
                  size: float, rng: np.random.Generator, sides: int = 16) -> LeafSet:
    """A layer of randomly placed leaves (a "leaf cloud" of turbid-medium studies).

    ``lai`` m^2/m^2 over the ``plot`` (Lx, Ly) m; leaf centres uniform over the plot and in
    height, normals drawn from ``lad`` (a :class:`~canopyrt.geometry.lad.LeafAngleDistribution`)
    with uniform azimuth, and a uniform spin about the normal. Every leaf lies inside the layer
    ``height = (bottom, top)`` when it fits (its centre is drawn from the heights that keep it
    inside); a leaf taller than the layer is centred in it, and no leaf reaches below the ground.
    ``sides``: vertices of a ``"disk"`` outline.
    """
    lx, ly = plot
    count, used = leaf_count(lai * lx * ly, shape, size)
    ov, ot = leaf_mesh(shape, used, sides)
    normals = lad.sample_normals(count, rng) if count else np.zeros((0, 3))
    spin = 2.0 * math.pi * rng.random(count)
    u, v = leaf_frames(normals, spin)
    lo, hi = vertical_extent(ov, u, v)
    z0, z1 = height
    zmin, zmax = z0 - lo, z1 - hi          # centre heights that keep the leaf in the layer
    fits = zmax >= zmin
    t = rng.random(count)
    zc = np.where(fits, zmin + t * (zmax - zmin), 0.5 * (z0 + z1))
    zc = np.maximum(zc, -lo)               # never below the ground
    xy = rng.random((count, 2)) * np.array([lx, ly])
    centres = np.column_stack([xy, zc])
    verts, tris, leaf = place_leaves(ov, ot, centres, u, v)
    return LeafSet(verts, tris, leaf, normals, used, math.pi * used * used, v)
