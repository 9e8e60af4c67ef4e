"""What runs of related scenes share: the built geometry and its Embree scene.

Invariant: a :class:`Workspace` holds at most one geometry and one Embree scene, and hands them
out only to a scene whose triangles they are: the geometry is keyed by what the triangles, their
materials and their bands depend on (plot, canopy entries, base directory, the referenced files'
contents, materials, spectral bands), the Embree scene by the triangles alone and the instruction
set it is pinned to. A scene of another shape replaces them. There are no module-level caches:
whoever runs several scenes (an experiment's cases, a Dask worker's units) keeps one workspace
for them; :func:`canopyrt.run` without one builds afresh.
"""

from __future__ import annotations

import hashlib
import json


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def shape_key(scene) -> str:
    """What the triangles depend on: plot, canopy entries, base directory and the referenced
    files' contents (not materials or bands, which only set per-triangle ids and optics)."""
    cfg = scene.config
    return _key(cfg.get("plot"), cfg.get("canopy"), scene.base_dir, scene.file_digests)


class Workspace:
    """The geometry and Embree scene of the last scene asked for (module docstring); also a
    place for whoever owns the workspace to keep per-pass state (``contexts``, keyed as it
    likes, cleared whenever the geometry changes)."""

    def __init__(self):
        self._geometry = (None, None)
        self._embree = (None, None)
        self.contexts: dict = {}

    def geometry(self, scene, build=None, progress: bool = False):
        """The scene's :class:`~canopyrt.geometry.Geometry`, built by ``build(scene)`` (default
        :func:`canopyrt.geometry.build_geometry`, saying what it builds with ``progress``) unless
        this workspace holds it."""
        cfg = scene.config
        key = _key(shape_key(scene), cfg.get("materials"), cfg.get("spectral"))
        if self._geometry[0] != key:
            self._geometry = (None, None)
            self.contexts.clear()
            if build is None:
                from ..geometry import build_geometry
                built = build_geometry(scene, progress=progress)
            else:
                built = build(scene)
            self._geometry = (key, built)
        return self._geometry[1]

    def embree(self, scene, geo, progress: bool = False):
        """The Embree scene of ``geo``: the plot's triangles once, its eight periodic neighbours
        as instances (:mod:`canopyrt.trace.halo`), each placed template once with its copies as
        instances (:mod:`canopyrt.trace.placed`), on a device pinned to the scene's
        ``simulation.embree_isa``; material or band variants of one canopy share it."""
        from .embree_lib import resolve_isa
        from .placed import build_embree

        isa = resolve_isa(scene.simulation.embree_isa)
        key = (shape_key(scene), isa)
        if self._embree[0] != key:
            from ..progress import phase

            self._embree = (None, None)
            what = f"{geo.resident_triangles:,} triangles"
            if geo.templates:
                what += (f" ({geo.instanced_triangles:,} placed by {sum(len(t.placements) for t in geo.templates):,} "
                         f"instances of {len(geo.templates)} template{'s' if len(geo.templates) > 1 else ''})")
            with phase(f"building Embree's BVH of {what}", progress):
                self._embree = (key, build_embree(geo, isa))
        return self._embree[1]
