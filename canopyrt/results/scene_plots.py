"""A picture of a built scene: top view, side view, leaf area density profile and leaf angles.

``canopyrt plan scene.toml --plot scene.png`` draws it; from Python,
``scene_figure(scene, geometry).savefig("scene.png")``. matplotlib is imported lazily and the
figure is drawn on an Agg canvas without touching ``pyplot``'s global state.
"""

from __future__ import annotations

import numpy as np

MAX_DRAWN = 60_000
"""Most triangles drawn in the top and side views (a random subset of larger scenes)."""


def drawn_geometry(geo, limit: int, rng):
    """What the views draw: ``geo`` itself, or for placed templates the plot's triangles and
    up to ``limit`` placed triangles drawn at random (each placed triangle equally likely),
    moved by their placements into the plot (a triangle by the multiple of the plot size that
    brings its centroid in); and each triangle's weight, the placed triangles it stands for."""
    from .. import geometry as G

    if not geo.templates:
        return geo, np.ones(geo.ntriangles)
    counts = np.array([t.mesh.ntriangles * len(t.placements) for t in geo.templates], dtype=np.float64)
    n = int(min(limit, counts.sum()))
    pick = rng.choice(len(counts), size=n, p=counts / counts.sum())
    v, t, m, g, leaf, w = [geo.vertices], [geo.triangles], [geo.material], [geo.group], [geo.leaf], \
        [np.ones(geo.ntriangles)]
    nv = geo.vertices.shape[0]
    for j, tp in enumerate(geo.templates):
        k = int(np.sum(pick == j))
        if k == 0:
            continue
        mesh, P = tp.mesh, tp.placements
        place = rng.integers(0, len(P), k)
        tri = rng.integers(0, mesh.ntriangles, k)
        c = np.einsum("kij,kcj->kci", P.linear()[place], mesh.vertices[mesh.triangles[tri]]) + P.xyz[place][:, None]
        shift = np.floor(c.mean(axis=1)[:, :2] / np.array(geo.plot)) * np.array(geo.plot)
        c[:, :, :2] -= shift[:, None, :]
        v.append(c.reshape(-1, 3))
        t.append(nv + np.arange(3 * k).reshape(-1, 3))
        nv += 3 * k
        m.append(mesh.material[tri])
        g.append(mesh.group[tri])
        leaf.append(mesh.leaf[tri])
        w.append(np.full(k, counts.sum() / n))
    drawn = G.Geometry(np.concatenate(v), np.concatenate(t), np.concatenate(m), np.concatenate(g),
                       np.concatenate(leaf), geo.materials, geo.material_names, geo.group_names, geo.plot,
                       geo.entries)
    return drawn, np.concatenate(w)


def _draw_placements(top, side, geo, colors) -> None:
    """Each placed tree as its crown's outline: from above a disk of the template's horizontal
    reach (times the tree's scale), from the side the box of its leaves' heights; from above at
    every periodic copy that shows in the plot (the trees' leaves are far smaller than a pixel of a stand)."""
    from matplotlib.patches import Circle, Rectangle

    lx, ly = geo.plot
    for t in geo.templates:
        sel = t.mesh.leaf >= 0 if np.any(t.mesh.leaf >= 0) else np.ones(t.mesh.ntriangles, bool)
        v = t.mesh.vertices[t.mesh.triangles[sel]].reshape(-1, 3)      # the crown: its leaves
        reach = float(np.hypot(v[:, 0], v[:, 1]).max())
        z0, z1 = float(v[:, 2].min()), float(v[:, 2].max())
        leafy = t.mesh.group[sel]
        color = colors[int(np.bincount(leafy).argmax())]
        P = t.placements
        for (x, y, z), s in zip(P.xyz, P.scale):
            r = reach * s
            for i in (-1, 0, 1):
                for j in (-1, 0, 1):
                    cx, cy = x % lx + i * lx, y % ly + j * ly
                    if -r <= cx <= lx + r and -r <= cy <= ly + r:
                        top.add_patch(Circle((cx, cy), r, facecolor=color, edgecolor="k", lw=0.3, alpha=0.35))
            side.add_patch(Rectangle((x % lx - r, z + s * z0), 2 * r, s * (z1 - z0), facecolor=color,
                                     edgecolor="k", lw=0.3, alpha=0.2))


def lad_profile(geo, dz: float, weight=None) -> tuple[np.ndarray, np.ndarray]:
    """Leaf area density (m^2 of leaf per m^3) in height bins of ``dz`` m, by group:
    returns (bin centres (nz,), density (ngroups, nz)). Triangle area goes to the bin of its
    centroid (fine for leaves much smaller than ``dz``); ``weight`` (T,): the placed triangles
    each stands for (:func:`drawn_geometry`)."""
    a = geo.triangle_areas() if weight is None else geo.triangle_areas() * weight
    zc = geo.corners()[:, :, 2].mean(axis=1)
    top = max(float(zc.max()) if zc.size else 1.0, dz)
    edges = np.arange(0.0, top + dz, dz)
    dens = np.zeros((len(geo.group_names), edges.size - 1))
    for g in range(len(geo.group_names)):
        sel = geo.group == g
        dens[g] = np.histogram(zc[sel], bins=edges, weights=a[sel])[0]
    return 0.5 * (edges[1:] + edges[:-1]), dens / (geo.plot[0] * geo.plot[1] * dz)


def scene_figure(scene, geo, seed: int = 0):
    """Four panels: top view and side (x-z) view of the triangles coloured by group (placed
    trees: their crowns' outlines), the leaf
    area density profile per group, and each procedural entry's leaf-normal zenith histogram
    over its leaf angle distribution's density."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    from ..geometry.build import lad_of

    fig = Figure(figsize=(12, 8.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots(2, 2)
    colors = [f"C{i % 10}" for i in range(len(geo.group_names))]
    rng = np.random.default_rng(seed)
    placed = geo
    geo, weight = drawn_geometry(placed, MAX_DRAWN, rng)
    idx = np.arange(geo.ntriangles)
    if idx.size > MAX_DRAWN:   # a random subset of the leaves, and every non-leaf triangle (trunks)
        other = idx[geo.leaf < 0]
        leaves = idx[geo.leaf >= 0]
        keep = max(MAX_DRAWN - other.size, 0)
        idx = np.sort(np.concatenate([other, rng.choice(leaves, min(keep, leaves.size), replace=False)]))
    c = geo.corners()[idx]
    fc = [colors[g] for g in geo.group[idx]]
    lx, ly = geo.plot
    top, side = ax[0, 0], ax[0, 1]
    order = np.argsort(c[:, :, 2].mean(axis=1))     # higher triangles drawn last
    top.add_collection(PolyCollection(c[order][:, :, :2], facecolors=np.array(fc)[order] if fc else None,
                                      edgecolors="none", alpha=0.8))
    top.set(xlim=(0, lx), ylim=(0, ly), aspect="equal", xlabel="x (m, east)", ylabel="y (m, north)",
            title=f"top view ({idx.size:,} of {placed.ntriangles + placed.instanced_triangles:,} triangles)")
    order = np.argsort(-c[:, :, 1].mean(axis=1))    # nearer (smaller y) drawn last
    side.add_collection(PolyCollection(c[order][:, :, [0, 2]], facecolors=np.array(fc)[order] if fc else None,
                                       edgecolors="none", alpha=0.6))
    zmax = float(geo.vertices[:, 2].max()) if geo.ntriangles else 1.0
    if placed.templates:
        zmax = max(zmax, placed.zmax())
        _draw_placements(top, side, placed, colors)
    side.set(xlim=(0, lx), ylim=(0, zmax * 1.05 + 1e-9), xlabel="x (m)", ylabel="z (m)", title="side view")
    prof = ax[1, 0]
    if geo.ntriangles:
        dz = max(zmax / 40.0, 1e-3)
        z, dens = lad_profile(geo, dz, weight)
        for g, name in enumerate(geo.group_names):
            if np.any((geo.group == g) & (geo.leaf >= 0)):   # leaf groups (not trunks)
                prof.plot(dens[g], z, color=colors[g], label=name)
        prof.legend(fontsize="small")
    prof.set(xlabel="leaf area density (m$^2$ m$^{-3}$)", ylabel="z (m)",
             title=f"vertical profile (LAI {placed.lai():.3f})")
    ang = ax[1, 1]
    theta = np.linspace(0.0, np.pi / 2, 181)
    n = geo.normals()
    for i, (entry, summary) in enumerate(zip(scene.canopy, geo.entries)):
        if entry.kind not in ("random_leaves", "trees") or not summary.leaves:
            continue
        g = geo.group_names.index(entry.name)
        sel = (geo.group == g) & (geo.leaf >= 0)
        first = np.unique(geo.leaf[sel], return_index=True)[1]
        t = np.degrees(np.arccos(np.clip(n[sel][first][:, 2], -1.0, 1.0)))
        ang.hist(t, bins=np.linspace(0, 90, 31), density=True, histtype="step", color=colors[g],
                 label=f"{entry.name} leaves")
        lad = lad_of(entry.leaf.lad)
        if not lad.is_delta:
            ang.plot(np.degrees(theta), lad.pdf(theta) * np.pi / 180, "--", color=colors[g],
                     label=f"{lad.name} g($\\theta$)")
    for tp, entry in zip(placed.templates, [e for e in scene.canopy if e.kind == "instances"]):
        leaf = getattr(entry.template, "leaf", None)
        if leaf is None:                 # a mesh template: no leaf angle distribution to compare
            continue
        mesh, P = tp.mesh, tp.placements
        first = np.unique(mesh.leaf[mesh.leaf >= 0], return_index=True)[1]
        nl = mesh.normals()[mesh.leaf >= 0][first]
        k = rng.choice(len(P), min(len(P), 50), replace=False)      # the placed leaves' normals, turned
        nz = np.einsum("kj,lj->kl", P.rotations()[k][:, 2, :], nl).ravel()
        g = int(np.bincount(mesh.group[mesh.leaf >= 0]).argmax())
        ang.hist(np.degrees(np.arccos(np.clip(np.abs(nz), 0.0, 1.0))), bins=np.linspace(0, 90, 31), density=True,
                 histtype="step", color=colors[g], label=f"{entry.name} leaves")
        lad = lad_of(leaf.lad)
        if not lad.is_delta:
            ang.plot(np.degrees(theta), lad.pdf(theta) * np.pi / 180, "--", color=colors[g],
                     label=f"{lad.name} g($\\theta$)")
    ang.set(xlabel="leaf normal zenith (deg)", ylabel="density (1/deg)", title="leaf angles")
    if ang.has_data():
        ang.legend(fontsize="small")
    fig.suptitle(f"{scene.name}: {lx:g} x {ly:g} m periodic plot")
    return fig
