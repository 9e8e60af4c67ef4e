"""Scene -> triangles: :func:`build_geometry` runs the builder of every canopy entry."""

from __future__ import annotations

import numpy as np

from ..config.canopy import Instances, MeshCanopy, RandomLeaves, Trees
from ..config.errors import SceneError, closest
from .crowns import Crown
from .lad import make_lad
from .leaves import random_leaves
from .periodic import wrap_mesh
from .scene_geometry import EntrySummary, Geometry, Template
from .trees import crown_leaves, tree_positions, trunk_mesh


def lad_of(spec):
    """The :class:`~canopyrt.geometry.lad.LeafAngleDistribution` of a config ``LadSpec``."""
    return make_lad(spec.name, mu=spec.mu, nu=spec.nu)


class _Collector:
    """Accumulates wrapped triangles with their material, group and leaf ids; with ``parent``,
    a template's triangles in their own frame (not wrapped), numbered with the parent's
    materials and groups."""

    def __init__(self, scene, parent: "_Collector | None" = None):
        self.scene = scene
        self.plot = scene.plot.size
        self.wrap = parent is None
        self.v, self.t, self.m, self.g, self.l, self.axes, self.f = [], [], [], [], [], [], []
        self.nface = 0              # generated triangles so far in the current entry (their face ids)
        self.tri_axes = []          # per add(): its triangles' own midribs (meshes), or None
        self.nv = 0
        self.nleaf = 0
        self.templates = []
        if parent is None:
            self.materials, self.material_names, self.group_names = [], [], []
        else:
            self.materials, self.material_names, self.group_names = (parent.materials, parent.material_names,
                                                                      parent.group_names)

    def material_id(self, ref) -> int:
        if ref.key not in self.material_names:
            self.material_names.append(ref.key)
            self.materials.append(self.scene.material(ref))
        return self.material_names.index(ref.key)

    def group_id(self, name: str) -> int:
        if name not in self.group_names:
            self.group_names.append(name)
        return self.group_names.index(name)

    def begin_entry(self) -> None:
        """Number the next generated triangles' faces from 0 (a new canopy entry)."""
        self.nface = 0

    def add(self, vertices, triangles, material, group, leaf=None, axes=None, face=None) -> tuple[int, float, float]:
        """Wrap and add triangles; ``material`` (T,) ids; ``leaf`` (T,) local leaf ids or None;
        ``axes`` (T, 3) each triangle's own midrib (a mesh's texture tangent; NaN rows: none) or
        None; ``face`` (T,) their ids in the input (a mesh's file), None: numbered on from the
        entry's last. Returns (triangle count, non-opaque area, opaque area)."""
        if triangles.shape[0] == 0:
            return 0, 0.0, 0.0
        if face is None:
            face = self.nface + np.arange(triangles.shape[0], dtype=np.int64)
            self.nface += triangles.shape[0]
        if leaf is None:
            material = np.asarray(material)
            for i in np.unique(material):
                if not getattr(self.materials[i], "anisotropic", False):
                    continue
                if axes is None:
                    raise ValueError(
                        f"material {self.material_names[i]!r} has an anisotropic reflection lobe (alpha_y "
                        "differs from alpha), which turns with each leaf's midrib, but these triangles "
                        "(a mesh or trunks) have no leaves and no midribs: for a mesh with texture "
                        "coordinates give midrib = \"v\" (or \"u\": the texture axis along the leaves' "
                        "midribs), or give them an isotropic material")
                lacking = int(np.sum(~np.all(np.isfinite(axes[material == i]), axis=1)))
                if lacking:
                    raise ValueError(
                        f"material {self.material_names[i]!r} has an anisotropic reflection lobe, but "
                        f"{lacking} of its {int(np.sum(material == i))} mesh triangles have no usable texture "
                        "coordinates (none in the file, or collinear in the texture), so no midrib: give "
                        "every such face its vt indices, or an isotropic material")
        if self.wrap:
            v2, t2, parent = wrap_mesh(vertices, triangles, *self.plot)
        else:
            v2 = np.asarray(vertices, dtype=np.float64)
            t2 = np.asarray(triangles, dtype=np.int64)
            parent = np.arange(t2.shape[0])
        self.tri_axes.append(None if axes is None else np.asarray(axes, dtype=np.float64)[parent])
        mat = np.asarray(material, dtype=np.int32)[parent]
        self.v.append(v2)
        self.t.append(t2 + self.nv)
        self.nv += v2.shape[0]
        self.m.append(mat)
        self.g.append(np.full(t2.shape[0], group, dtype=np.int32))
        self.l.append(np.full(t2.shape[0], -1, np.int64) if leaf is None else leaf[parent] + self.nleaf)
        self.f.append(np.asarray(face, dtype=np.int64)[parent])
        c = v2[t2]
        area = 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)
        opaque = np.array([bool(getattr(m, "opaque", False)) for m in self.materials])[mat]
        return int(t2.shape[0]), float(area[~opaque].sum()), float(area[opaque].sum())

    def add_leaves(self, ls, material: int, group: int) -> tuple[int, float, float]:
        """Add a :class:`~canopyrt.geometry.leaves.LeafSet` (all of one material): its triangles,
        numbered as leaves after those added before, and its leaves' midribs."""
        counts = self.add(ls.vertices, ls.triangles, np.full(ls.triangles.shape[0], material), group, ls.leaf)
        self.axes.append(np.asarray(ls.axes, dtype=np.float64).reshape(ls.count, 3))
        self.nleaf += ls.count
        return counts

    def geometry(self, entries) -> Geometry:
        def cat(parts, shape, dtype):
            return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(shape, dtype)
        tri_axes = np.zeros((0, 3))
        if any(a is not None for a in self.tri_axes):
            tri_axes = np.concatenate([np.full((t.shape[0], 3), np.nan) if a is None else a
                                       for t, a in zip(self.t, self.tri_axes)])
        return Geometry(cat(self.v, (0, 3), np.float64), cat(self.t, (0, 3), np.int64),
                        cat(self.m, (0,), np.int32), cat(self.g, (0,), np.int32), cat(self.l, (0,), np.int64),
                        self.materials, self.material_names, self.group_names, self.plot, entries,
                        cat(self.axes, (0, 3), np.float64), tri_axes, self.templates, cat(self.f, (0,), np.int64))


def build_geometry(scene, progress: bool = False) -> Geometry:
    """Triangles of every canopy entry of ``scene`` (a :class:`canopyrt.config.Scene`), wrapped
    into the periodic plot. Deterministic: each entry draws from its own ``seed``.
    ``progress``: say which entry is being built when one takes longer than two seconds
    (:mod:`canopyrt.progress`). Raises :class:`SceneError` (key path
    ``canopy[i]``) for what only shows at build time (leaves that do not fit crowns, bad meshes)."""
    from ..progress import phase

    col = _Collector(scene)
    entries = []
    for i, entry in enumerate(scene.canopy):
        path = f"canopy[{i}]"
        try:
            with phase(f"building {path} '{entry.name}' ({entry.kind})", progress):
                col.begin_entry()
                entries.append(_entry(col, entry, scene, path))
        except SceneError:
            raise
        except (ValueError, FileNotFoundError) as exc:
            raise SceneError(path, str(exc)) from None
    return col.geometry(entries)


def _entry(col, entry, scene, path):
    """Build one canopy entry into ``col``; its summary."""
    if isinstance(entry, RandomLeaves):
        return _random_leaves(col, entry, scene)
    if isinstance(entry, Trees):
        return _trees(col, entry, scene)
    if isinstance(entry, MeshCanopy):
        return _mesh(col, entry, path)
    if isinstance(entry, Instances):
        return _instances(col, entry, scene, path)
    raise TypeError(f"unknown canopy entry {entry!r}")  # pragma: no cover - config makes only these


def _above_ground(md, mat, path, e):
    """The mesh without its triangles that lie wholly below the ground plane ``z = 0`` (no
    photon ever goes there, and left in they would count as leaf area); a mesh with nothing
    above the ground is a :class:`SceneError` that says how far to raise it."""
    if md.triangles.shape[0] == 0:
        return md, mat, 0
    top = md.vertices[md.triangles, 2].max(axis=1)
    keep = top >= 0.0          # a triangle lying on the ground plane stays, as before
    if not keep.any():
        lift = float(-md.vertices[:, 2].min())
        raise SceneError(path, f"the mesh {e.path} lies wholly below the ground (highest z = "
                               f"{float(top.max()):.4g} m after scale, rotate and translate): raise it, "
                               f"e.g. translate = [0, 0, {lift:.4g}], or check up = \"y\" for a Y-up file")
    below = int((~keep).sum())
    if below:
        import dataclasses
        md = dataclasses.replace(md, triangles=md.triangles[keep], group=md.group[keep],
                                 material=md.material[keep], uv=None if md.uv is None else md.uv[keep],
                                 face=md.faces()[keep])
        mat = mat[keep]
    return md, mat, below


def _summary(name, kind, leaves, counts, plot_area, requested=None, notes=()):
    ntri, leaf_area, woody = counts
    return EntrySummary(name, kind, leaves, ntri, leaf_area, woody, leaf_area / plot_area, requested,
                        list(notes))


def _size_note(leaf, used) -> list:
    if abs(used / leaf.size - 1.0) > 1e-12:
        return [f"leaf size {used:.6g} m (requested {leaf.size:g} m, rescaled by "
                f"{100 * (used / leaf.size - 1):+.2g} % so that whole leaves give the LAI exactly)"]
    return []


def _random_leaves(col, e: RandomLeaves, scene) -> EntrySummary:
    rng = np.random.default_rng(e.seed)
    ls = random_leaves(e.lai, scene.plot.size, e.height, lad_of(e.leaf.lad), e.leaf.shape, e.leaf.size, rng,
                       e.leaf.sides)
    counts = col.add_leaves(ls, col.material_id(e.leaf.material), col.group_id(e.name))
    return _summary(e.name, e.kind, ls.count, counts, scene.plot.area, e.lai, _size_note(e.leaf, ls.size))


def _trees(col, e: Trees, scene) -> EntrySummary:
    rng = np.random.default_rng(e.seed)
    if e.table:
        rows = e.crowns()
    else:
        xy = tree_positions(e.positions, e.count, scene.plot.size, rng)
        rows = [(x, y, e.crown_radius, e.crown_height, e.crown_base, e.trunk_radius) for x, y in xy]
    crowns = [Crown(e.crown, r[0], r[1], r[4], r[3], r[2]) for r in rows]
    if e.lai is not None:
        area = e.lai * scene.plot.area
    else:
        area = np.array([e.leaf_area_density * c.volume for c in crowns])
    ls = crown_leaves(crowns, area, lad_of(e.leaf.lad), e.leaf.shape, e.leaf.size, rng, e.leaf.sides)
    c1 = col.add_leaves(ls, col.material_id(e.leaf.material), col.group_id(e.name))
    total = list(c1)
    notes = _size_note(e.leaf, ls.size)
    notes.append(f"{len(crowns)} {e.crown} crowns, {sum(c.volume for c in crowns):.4g} m^3 in all")
    trunks = [(c, r[5]) for c, r in zip(crowns, rows) if r[5] is not None]
    if trunks:
        tid = col.material_id(e.trunk_material)
        parts = [trunk_mesh(c.x, c.y, rad, c.base) for c, rad in trunks]
        tv, tt, off = [], [], 0
        for v, t in parts:
            tv.append(v)
            tt.append(t + off)
            off += v.shape[0]
        tt = np.vstack(tt)
        c2 = col.add(np.vstack(tv), tt, np.full(tt.shape[0], tid), col.group_id(f"{e.name}_trunks"))
        total = [a + b for a, b in zip(total, c2)]
        notes.append(f"{len(trunks)} trunks")
    requested = e.lai if e.lai is not None else None
    return _summary(e.name, e.kind, ls.count, tuple(total), scene.plot.area, requested, notes)


def _mesh(col, e: MeshCanopy, path: str) -> EntrySummary:
    from .mesh import load_mesh

    md = load_mesh(e.path, scale=e.scale, rotate=e.rotate, translate=e.translate, up=e.up,
                   degenerate=e.degenerate, uv=e.midrib is not None)
    names = md.group_names if e.map_by == "group" else md.material_names
    per_face = md.group if e.map_by == "group" else md.material
    for k in e.materials:
        if k not in names:
            raise SceneError(f"{path}.materials.{k}", f"{k!r} is not a mesh {e.map_by} of "
                                                      f"{e.path}{closest(k, names)} (its {e.map_by}s: "
                                                      f"{', '.join(repr(n) for n in names) or 'none'})")
    ids = np.empty(len(names), dtype=np.int64)
    for j, n in enumerate(names):
        ref = e.materials.get(n, e.material)
        if ref is None:
            unmapped = [repr(x) for x in names if x not in e.materials]
            raise SceneError(f"{path}.materials", f"mesh {e.map_by}s {', '.join(unmapped)} of {e.path} "
                                                  "have no material: map them or give material = "
                                                  "\"<name>\" as the default")
        ids[j] = col.material_id(ref)
    mat = ids[per_face]
    notes = []
    if md.dropped_nonfinite or md.dropped_degenerate:
        notes.append(f"dropped {md.dropped_nonfinite} triangles with non-finite vertices and "
                     f"{md.dropped_degenerate} with zero area")
    md, mat, below = _above_ground(md, mat, path, e)
    if below:
        notes.append(f"dropped {below} triangles wholly below the ground (z < 0): no light reaches them")
    axes = None
    if e.midrib is not None:
        axes = md.texture_tangents(e.midrib)
        lacking = int(np.sum(~np.all(np.isfinite(axes), axis=1)))
        if lacking == len(axes):
            raise SceneError(f"{path}.midrib", f"{e.path} has no usable texture coordinates (vt), so no "
                                               "midribs: remove midrib, or export the mesh with its texture "
                                               "coordinates")
        notes.append(f"midribs along the texture's {e.midrib} axis on {len(axes) - lacking} of {len(axes)} triangles"
                     + (f" ({lacking} without usable texture coordinates have none)" if lacking else ""))
    counts = [0, 0.0, 0.0]
    gnames = md.group_names
    for gi, gname in enumerate(gnames):
        sel = md.group == gi
        if not np.any(sel):
            continue
        label = e.name if len(gnames) == 1 else f"{e.name}/{gname}"
        c = col.add(md.vertices, md.triangles[sel], mat[sel], col.group_id(label),
                    axes=None if axes is None else axes[sel], face=md.faces()[sel])
        counts = [a + b for a, b in zip(counts, c)]
    return _summary(e.name, e.kind, 0, tuple(counts), col.plot[0] * col.plot[1], None, notes)


def _tree_template(col, e, name: str) -> tuple:
    """One procedural tree (a :class:`~canopyrt.config.canopy.TreeTemplate`) at the origin into
    the template collector ``col``: its counts and notes."""
    rng = np.random.default_rng(e.seed)
    crown = Crown(e.crown, 0.0, 0.0, e.crown_base, e.crown_height, e.crown_radius)
    area = e.leaf_area if e.leaf_area is not None else e.leaf_area_density * crown.volume
    ls = crown_leaves([crown], np.array([area]), lad_of(e.leaf.lad), e.leaf.shape, e.leaf.size, rng, e.leaf.sides)
    counts = list(col.add_leaves(ls, col.material_id(e.leaf.material), col.group_id(name)))
    notes = _size_note(e.leaf, ls.size)
    if e.trunk_radius is not None:
        v, t = trunk_mesh(0.0, 0.0, e.trunk_radius, e.crown_base)
        c2 = col.add(v, t, np.full(t.shape[0], col.material_id(e.trunk_material)), col.group_id(f"{name}_trunks"))
        counts = [a + b for a, b in zip(counts, c2)]
        notes.append("a trunk")
    return ls.count, tuple(counts), notes


def _instances(col, e: Instances, scene, path: str) -> EntrySummary:
    """A template held once and its placements (:mod:`canopyrt.geometry.instances`)."""
    from .instances import describe

    tc = _Collector(scene, parent=col)
    if isinstance(e.template, MeshCanopy):
        inner = _mesh(tc, e.template, f"{path}.template")
        leaves, counts, notes = 0, (inner.triangles, inner.leaf_area, inner.woody_area), list(inner.notes)
        what = f"the mesh {e.template.path}"
    else:
        leaves, counts, notes = _tree_template(tc, e.template, e.name)
        what = f"one {e.template.crown} tree"
    mesh = tc.geometry([])
    if mesh.ntriangles == 0:
        raise SceneError(f"{path}.template", "the template has no triangles")
    n = len(e.placements)
    s2 = float(np.sum(e.placements.scale ** 2))
    col.templates.append(Template(e.name, mesh, e.placements))
    ntri, leaf_area, woody = counts
    notes = [f"template: {what}, {ntri:,} triangles held once; {describe(e.placements)} "
             f"from {e.placements_path}"] + notes
    return EntrySummary(e.name, e.kind, leaves * n, ntri * n, leaf_area * s2, woody * s2,
                        leaf_area * s2 / scene.plot.area, None, notes, resident=ntri)
