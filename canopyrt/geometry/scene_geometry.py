"""The triangles of a whole scene, with per-triangle material and group ids, and the templates
placed many times (held once: :mod:`canopyrt.geometry.instances`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class EntrySummary:
    """What one ``[[canopy]]`` entry became: counts, areas (m^2), LAI and notes."""

    name: str
    kind: str
    leaves: int            # leaves (procedural), or 0 for meshes
    triangles: int         # after wrapping into the plot
    leaf_area: float       # one-sided area of non-opaque surfaces, m^2
    woody_area: float      # area of opaque surfaces (trunks, bark), m^2
    lai: float             # leaf_area / plot area
    requested_lai: float | None = None
    notes: list = field(default_factory=list)
    resident: int | None = None   # instances: the template's triangles, held once (``triangles`` counts every tree)


@dataclass
class Geometry:
    """Scene triangles inside the plot ``[0, Lx] x [0, Ly]`` (pieces of leaves overhanging an
    edge are cut and moved to the opposite side, so the periodic plot sees each part once).

    ``vertices`` (V, 3) float64 m; ``triangles`` (T, 3) int64 with right-hand normals on the
    front side; ``material`` (T,) index into ``materials`` (the effective two-sided materials,
    named in ``material_names``); ``group`` (T,) index into ``group_names``; ``leaf`` (T,) the
    leaf (element) each triangle belongs to, counted over the whole scene (-1: not a leaf, e.g.
    trunks and imported meshes); ``entries``: one :class:`EntrySummary` per canopy entry;
    ``leaf_axes`` (leaves, 3) each leaf's midrib (unit, in its plane), the ``x`` axis of an
    anisotropic leaf BRDF (:meth:`axis_spins`); ``triangle_axes`` (T, 3) the midrib of each
    triangle that is not part of a leaf (a mesh's texture tangent, ``midrib = "v"``; NaN rows
    elsewhere), or (0, 3) when no entry gives one; ``face`` (T,) the input triangle each one was
    cut from (:meth:`faces`).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    material: np.ndarray
    group: np.ndarray
    leaf: np.ndarray
    materials: list
    material_names: list
    group_names: list
    plot: tuple
    entries: list = field(default_factory=list)
    leaf_axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    triangle_axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    templates: list = field(default_factory=list)
    face: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def faces(self) -> np.ndarray:
        """(T,) per triangle the input triangle it was cut from (wrapping at the plot's edges
        cuts one into several): for a mesh entry its index among the file's triangles
        (polygons split into triangles in file order, dropped ones counted), for generated
        leaves and trunks their running index in the entry; a geometry built without them
        (``expanded``, hand-made): each triangle itself."""
        if self.face.shape[0] == self.ntriangles:
            return self.face
        return np.arange(self.ntriangles, dtype=np.int64)

    @property
    def ntriangles(self) -> int:
        """Triangles held explicitly in the plot (not those of :attr:`templates`)."""
        return int(self.triangles.shape[0])

    @property
    def instanced_triangles(self) -> int:
        """Triangles the templates' placements put in the plot (each tree counted once)."""
        return int(sum(t.mesh.ntriangles * len(t.placements) for t in self.templates))

    @property
    def resident_triangles(self) -> int:
        """Triangles held in memory: the plot's and each template's once."""
        return self.ntriangles + int(sum(t.mesh.ntriangles for t in self.templates))

    @property
    def empty(self) -> bool:
        """Nothing but the ground: no triangle in the plot and no placed template."""
        return self.ntriangles == 0 and self.instanced_triangles == 0

    def zmax(self) -> float:
        """Highest point of any surface (m), 0 with none."""
        return float(self.bounds()[1][2]) if not self.empty else 0.0

    def corners(self) -> np.ndarray:
        """(T, 3, 3) corner coordinates."""
        return self.vertices[self.triangles]

    def triangle_areas(self) -> np.ndarray:
        """Area of each triangle, m^2; computed once, like :meth:`normals`, then read-only."""
        cached = self.__dict__.get("_areas")
        if cached is not None and cached.shape[0] == self.ntriangles:
            return cached
        c = self.corners()
        a = 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)
        a.flags.writeable = False
        self.__dict__["_areas"] = a
        return a

    def normals(self) -> np.ndarray:
        """Unit front normal of each triangle (T, 3); computed once (the triangles are not
        changed after the geometry is built), then a read-only array."""
        cached = self.__dict__.get("_normals")
        if cached is not None and cached.shape[0] == self.ntriangles:
            return cached
        c = self.corners()
        n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
        n = np.ascontiguousarray(n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None])
        n.flags.writeable = False
        self.__dict__["_normals"] = n
        return n

    def axis_spins(self) -> np.ndarray:
        """Per triangle, the angle (radians) of its leaf's midrib from the first tangent of the
        tracer's frame of the triangle's normal (:func:`canopyrt.trace.kernels.onb`), about the
        normal: the midrib is ``cos(s) t1 + sin(s) t2``. The midrib (a leaf's, or a mesh
        triangle's own, :attr:`triangle_axes`) is projected onto the triangle's plane first (a
        no-op on flat leaves). NaN where a triangle has neither (trunks, meshes without
        ``midrib``)."""
        from ..trace.kernels import onb_array

        out = np.full(self.ntriangles, np.nan)
        axes = np.full((self.ntriangles, 3), np.nan)
        if self.triangle_axes.shape[0] == self.ntriangles:
            axes[:] = self.triangle_axes
        of_leaf = (self.leaf >= 0) & (self.leaf < self.leaf_axes.shape[0])
        axes[of_leaf] = self.leaf_axes[self.leaf[of_leaf]]
        keep = np.all(np.isfinite(axes), axis=1)
        if not np.any(keep):
            return out
        n = self.normals()[keep]
        a = axes[keep]
        a = a - np.sum(a * n, axis=1, keepdims=True) * n
        t1, t2 = onb_array(n)
        s = np.arctan2(np.sum(a * t2, axis=1), np.sum(a * t1, axis=1))
        ok = np.linalg.norm(a, axis=1) > 1e-9
        out[np.flatnonzero(keep)[ok]] = s[ok]
        return out

    def leaf_area(self, group: str | None = None) -> float:
        """One-sided area of non-opaque surfaces (m^2), of one group or all; computed once per
        group, like :meth:`triangle_areas` (a run with targets asks for it at every unit)."""
        cache = self.__dict__.setdefault("_leaf_area", {})
        key = (group, self.ntriangles)
        if key not in cache:
            opaque = np.array([bool(getattr(m, "opaque", False)) for m in self.materials], dtype=bool)
            keep = ~opaque[self.material] if self.materials else np.ones(self.ntriangles, bool)
            if group is not None:
                keep &= self.group == self.group_names.index(group)
            area = float(self.triangle_areas()[keep].sum())
            for t in self.templates:      # each placement: the template's area times scale^2
                area += t.mesh.leaf_area(group) * float(np.sum(t.placements.scale ** 2))
            cache[key] = area
        return cache[key]

    def lai(self, group: str | None = None) -> float:
        """Leaf area index: :meth:`leaf_area` per plot area."""
        return self.leaf_area(group) / (self.plot[0] * self.plot[1])

    def g_function(self, view_zenith_deg, view_azimuth_deg=0.0, group: str | None = None) -> np.ndarray:
        """Area-weighted mean ``|n . v|`` of the leaves (the G-function of the built canopy)
        for view zenith(s) in degrees: compare with the LAD's analytic G. Placed templates count
        with each placement's turn (the view turned into the template's frame) and area."""
        t = np.radians(np.atleast_1d(np.asarray(view_zenith_deg, dtype=np.float64)))
        p = np.radians(view_azimuth_deg)
        v = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=1)

        def leaves(geo):
            keep = geo.leaf >= 0
            if group is not None:
                keep &= geo.group == geo.group_names.index(group)
            return geo.normals()[keep], geo.triangle_areas()[keep]

        n, a = leaves(self)
        num, den = np.abs(n @ v.T).T @ a, a.sum()
        for tp in self.templates:          # (templates number their groups as the scene does)
            n, a = leaves(tp.mesh)
            for R, s in zip(tp.placements.rotations(), tp.placements.scale):
                num = num + s * s * (np.abs(n @ (v @ R).T).T @ a)      # n . R^T v = (R n) . v
                den += s * s * a.sum()
        return num / den

    def nbytes(self) -> int:
        """Memory held by the arrays, bytes."""
        own = sum(x.nbytes for x in (self.vertices, self.triangles, self.material, self.group, self.leaf,
                                     self.face, self.leaf_axes, self.triangle_axes))
        return int(own + sum(t.mesh.nbytes() for t in self.templates))

    def expanded(self, limit: int = 20_000_000) -> "Geometry":
        """This geometry with every placed template written out as explicit triangles (moved by
        each placement, then wrapped into the plot like any mesh): what ``plan --export``
        writes. Group, material and leaf ids are kept (placed leaves numbered after the
        plot's, tree by tree). Refuses (``ValueError``) more than ``limit`` triangles."""
        from .periodic import wrap_mesh

        if not self.templates:
            return self
        total = self.ntriangles + self.instanced_triangles
        if total > limit:
            raise ValueError(f"the scene places {total:,} triangles; writing them out stops at {limit:,}: "
                             "export a template on its own (a scene with one placement), or fewer placements")
        v, t, m, g, leaf = [self.vertices], [self.triangles], [self.material], [self.group], [self.leaf]
        nv, nleaf = self.vertices.shape[0], (int(self.leaf.max()) + 1 if self.leaf.size else 0)
        for tp in self.templates:
            mesh, P = tp.mesh, tp.placements
            lin = P.linear()
            per = int(mesh.leaf.max()) + 1 if mesh.leaf.size and mesh.leaf.max() >= 0 else 0
            for k in range(len(P)):
                v2, t2, parent = wrap_mesh(mesh.vertices @ lin[k].T + P.xyz[k], mesh.triangles, *self.plot)
                v.append(v2)
                t.append(t2 + nv)
                nv += v2.shape[0]
                m.append(mesh.material[parent])
                g.append(mesh.group[parent])
                lf = mesh.leaf[parent]
                leaf.append(np.where(lf >= 0, lf + nleaf, -1))
                nleaf += per
        return Geometry(np.concatenate(v), np.concatenate(t), np.concatenate(m), np.concatenate(g),
                        np.concatenate(leaf), self.materials, self.material_names, self.group_names, self.plot,
                        self.entries)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` (3,) of every surface: the plot's triangles and the placed templates
        (each placement's box of its moved template box); zeros for a bare plot."""
        los, his = [], []
        if self.vertices.size:
            los.append(self.vertices.min(axis=0))
            his.append(self.vertices.max(axis=0))
        for t in self.templates:
            lo, hi = t.placed_bounds()
            los.append(lo.min(axis=0))
            his.append(hi.max(axis=0))
        if not los:
            z = np.zeros(3)
            return z, z
        return np.min(los, axis=0), np.max(his, axis=0)


@dataclass
class Template:
    """A template placed many times: ``mesh``, a :class:`Geometry` in the template's own frame
    (not wrapped into the plot; its materials and groups numbered as the scene's), and its
    ``placements`` (:class:`~canopyrt.geometry.instances.Placements`); ``name``: the canopy
    entry's."""

    name: str
    mesh: "Geometry"
    placements: object

    def placed_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World bounds (N, 3) of every placement (:func:`~canopyrt.geometry.instances.placed_bounds`)."""
        from .instances import placed_bounds

        cached = self.__dict__.get("_bounds")
        if cached is None:
            lo, hi = self.mesh.vertices.min(axis=0), self.mesh.vertices.max(axis=0)
            cached = self.__dict__["_bounds"] = placed_bounds(lo, hi, self.placements)
        return cached
