"""Placed templates as Embree instances: every periodic copy a ray can meet, and what a hit on one
means.

Invariant: inside the extended box of the periodic plot (:mod:`canopyrt.trace.halo`) the
instances are exactly the infinite periodic stand: every placement's copies ``+ (i Lx, j Ly)``
whose bounds meet the box, once each (:func:`canopyrt.geometry.instances.periodic_images`). A
hit on a copy reports the template's triangle record (:class:`~canopyrt.trace.embree.EmbreeScene`
stacks them after the plot's) and the instance; the tracer turns the record's normal by the
instance's rotation (:func:`canopyrt.trace.kernels.placed_record`) and knows the placement the
copy came from (:func:`instance_table`). A placement is one tree wherever its copies lie.
"""

from __future__ import annotations

import numpy as np

from ..geometry.instances import periodic_images
from .halo import halo_width

__all__ = ["template_copies", "build_embree", "instance_table", "triangle_geometries"]


def template_copies(geo) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per template of ``geo``: ``(linear (k, 3, 3), shift (k, 3), placement (k,))``, every
    periodic copy of its placements that meets the extended box, and the placement (row of the
    template's table) each copy is."""
    plot = geo.plot
    halo = halo_width(plot)
    out = []
    for t in geo.templates:
        lo, hi = t.placed_bounds()
        k, i, j = periodic_images(lo, hi, plot, halo)
        lin = t.placements.linear()[k]
        shift = t.placements.xyz[k] + np.column_stack([i * plot[0], j * plot[1], np.zeros(k.size)])
        out.append((lin, shift, k))
    return out


def build_embree(geo, isa, periodic=True):
    """The :class:`~canopyrt.trace.embree.EmbreeScene` of ``geo``: the plot's triangles and
    its eight neighbours, and every template once with its copies as instances. The scene keeps
    ``placement_of_copy`` (per template, the placement of each copy) for :func:`instance_table`."""
    from .embree import EmbreeScene

    copies = template_copies(geo)
    templates = [(t.mesh.vertices, t.mesh.triangles, lin, shift) for t, (lin, shift, _) in zip(geo.templates, copies)]
    es = EmbreeScene(geo.vertices, geo.triangles, isa=isa, periodic=geo.plot if periodic else None,
                     templates=templates)
    es.placement_of_copy = [k for _, _, k in copies]
    return es


def triangle_geometries(geo) -> list:
    """The :class:`~canopyrt.geometry.Geometry` of every block of triangle records, in the
    order the Embree scene stacks them: the plot's, then each template's mesh."""
    return [geo] + [t.mesh for t in geo.templates]


def instance_table(geo, embree) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per Embree instance: its rotation (m, 3, 3), whether it turns (m,) bool (a rotation
    other than the exact identity), and the placement it copies (m,) int64, counted over the
    scene's templates in order (the first template's placements first; -1 for the plot's own
    copies). A scene without instances gives empty arrays."""
    owner = embree.instance_template
    copy = embree.instance_copy
    m = owner.size
    rot = np.broadcast_to(np.eye(3), (m, 3, 3)).copy()
    place = np.full(m, -1, np.int64)
    first = 0
    per_copy = getattr(embree, "placement_of_copy", [])
    for j, t in enumerate(geo.templates):
        sel = owner == j
        if np.any(sel):
            k = per_copy[j][copy[sel]]
            rot[sel] = t.placements.rotations()[k]
            place[sel] = first + k
        first += len(t.placements)
    turned = ~np.all(rot == np.eye(3), axis=(1, 2))
    return rot, turned, place
