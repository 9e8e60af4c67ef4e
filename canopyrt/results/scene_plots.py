"""A picture of a built scene: top view, side view, leaf area density profile and leaf angles.

``canopyrt plan scene.toml --plot scene.png`` draws it; from Python,
``scene_figure(scene, geometry).savefig("scene.png")``. matplotlib is imported lazily and the
figure is drawn on an Agg canvas without touching ``pyplot``'s global state.
"""

from __future__ import annotations

import numpy as np

MAX_DRAWN = 60_000
"""Most triangles drawn in the top and side views (a random subset of larger scenes)."""


def lad_profile(geo, dz: float) -> tuple[np.ndarray, np.ndarray]:
    """Leaf area density (m^2 of leaf per m^3) in height bins of ``dz`` m, by group:
    returns (bin centres (nz,), density (ngroups, nz)). Triangle area goes to the bin of its
    centroid (fine for leaves much smaller than ``dz``)."""
    a = geo.triangle_areas()
    zc = geo.corners()[:, :, 2].mean(axis=1)
    top = max(float(zc.max()) if zc.size else 1.0, dz)
    edges = np.arange(0.0, top + dz, dz)
    dens = np.zeros((len(geo.group_names), edges.size - 1))
    for g in range(len(geo.group_names)):
        sel = geo.group == g
        dens[g] = np.histogram(zc[sel], bins=edges, weights=a[sel])[0]
    return 0.5 * (edges[1:] + edges[:-1]), dens / (geo.plot[0] * geo.plot[1] * dz)


def scene_figure(scene, geo, seed: int = 0):
    """Four panels: top view and side (x-z) view of the triangles coloured by group, the leaf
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
            title=f"top view ({idx.size:,} of {geo.ntriangles:,} triangles)")
    order = np.argsort(-c[:, :, 1].mean(axis=1))    # nearer (smaller y) drawn last
    side.add_collection(PolyCollection(c[order][:, :, [0, 2]], facecolors=np.array(fc)[order] if fc else None,
                                       edgecolors="none", alpha=0.6))
    zmax = float(geo.vertices[:, 2].max()) if geo.ntriangles else 1.0
    side.set(xlim=(0, lx), ylim=(0, zmax * 1.05 + 1e-9), xlabel="x (m)", ylabel="z (m)", title="side view")
    prof = ax[1, 0]
    if geo.ntriangles:
        dz = max(zmax / 40.0, 1e-3)
        z, dens = lad_profile(geo, dz)
        for g, name in enumerate(geo.group_names):
            if np.any((geo.group == g) & (geo.leaf >= 0)):   # leaf groups (not trunks)
                prof.plot(dens[g], z, color=colors[g], label=name)
        prof.legend(fontsize="small")
    prof.set(xlabel="leaf area density (m$^2$ m$^{-3}$)", ylabel="z (m)",
             title=f"vertical profile (LAI {geo.lai():.3f})")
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
    ang.set(xlabel="leaf normal zenith (deg)", ylabel="density (1/deg)", title="leaf angles")
    if ang.has_data():
        ang.legend(fontsize="small")
    fig.suptitle(f"{scene.name}: {lx:g} x {ly:g} m periodic plot")
    return fig
