"""A readable summary of a scene and its built geometry (what ``canopyrt plan`` prints)."""

from __future__ import annotations

import numpy as np


def bytes_text(n: float) -> str:
    """Bytes as KiB, MiB, GiB or TiB."""
    for unit, size in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{n / 2**10:,.1f} KiB"


def _bands(lam: np.ndarray) -> str:
    if lam.size <= 6:
        return ", ".join(f"{x:g}" for x in lam) + " nm"
    return f"{lam[0]:g}-{lam[-1]:g} nm"


def scene_summary(scene, geo, effects: list[str] | None = None, memory: dict | None = None) -> str:
    """Multi-line text: plot, bands, materials, canopy entries (LAI asked and achieved, leaf and
    triangle counts), ground, illumination, sensors, simulation, the memory estimate
    ``memory`` (bytes by part, from :func:`canopyrt.trace.budget.estimate`) and the effects."""
    out = []
    src = f" ({scene.source})" if scene.source else ""
    out.append(f"scene {scene.name}{src}")
    if scene.description:
        out.append(f"  {scene.description}")
    out.append(f"  sha256 {scene.sha256}")
    if scene.variants:
        out.append(f"  variants: {', '.join(scene.variants)} (select one with --variant NAME)")
    lx, ly = scene.plot.size
    out.append(f"plot: {lx:g} x {ly:g} m, periodic sideways; ground z = 0")
    sp = scene.spectral
    width = "" if sp.widths is None else (f", {sp.widths[0]:g} nm wide" if np.all(sp.widths == sp.widths[0])
                                          else ", widths given")
    out.append(f"bands: {sp.nbands} ({_bands(sp.wavelengths)}{width})")
    out.append("materials:")
    for name, m in scene.materials.items():
        out.append(f"  {name}: {m.describe()}")
    out.append("canopy:")
    if not geo.entries:
        out.append("  (none: bare ground)")
    for e, entry in zip(geo.entries, scene.canopy):
        asked = f" (asked {e.requested_lai:g})" if e.requested_lai is not None else ""
        line = f"  {e.name} [{e.kind}]: LAI {e.lai:.4f}{asked}, leaf area {e.leaf_area:,.4g} m^2"
        if e.leaves:
            line += f", {e.leaves:,} leaves"
        line += f", {e.triangles:,} triangles"
        if e.resident is not None:
            line += f" ({e.resident:,} held)"
        out.append(line)
        if e.kind == "instances":
            pass                       # the template and placements are the entry's first note
        elif e.kind in ("random_leaves", "trees"):
            lad = entry.leaf.lad
            lad_s = lad.name if lad.name != "beta" else f"beta(mu={lad.mu:g}, nu={lad.nu:g})"
            mat = entry.leaf.material.key
            shape = f"{entry.leaf.sides}-gon disk" if entry.leaf.shape == "disk" else entry.leaf.shape
            desc = f"    {shape} leaves, size {entry.leaf.size:g} m, {lad_s} angles, material {mat}"
            if e.kind == "random_leaves":
                desc += f", heights {entry.height[0]:g}-{entry.height[1]:g} m"
            out.append(desc)
        else:
            out.append(f"    from {entry.path}")
        if e.woody_area:
            out.append(f"    woody (opaque) area {e.woody_area:,.4g} m^2")
        for note in e.notes:
            out.append(f"    {note}")
    if geo.templates:
        places = sum(len(t.placements) for t in geo.templates)
        out.append(f"  total: LAI {geo.lai():.4f}, {geo.ntriangles + geo.instanced_triangles:,} triangles "
                   f"({geo.instanced_triangles:,} instanced by {places:,} placements of {len(geo.templates)} "
                   f"template{'s' if len(geo.templates) > 1 else ''}); {geo.resident_triangles:,} resident "
                   f"({geo.ntriangles:,} in the plot, the templates' once)")
    else:
        out.append(f"  total: LAI {geo.lai():.4f}, {geo.ntriangles:,} triangles, {geo.vertices.shape[0]:,} vertices")
    gname = next(n for n, m in scene.materials.items() if m is scene.ground)
    out.append(f"ground: {gname}")
    il = scene.illumination
    sky = f", diffuse fraction {il.diffuse_fraction:g} ({il.sky} sky)" if il.diffuse_fraction > 0 else ""
    when = f" (at {il.time}, {il.latitude:g} N {il.longitude:g} E)" if il.time else ""
    if il.given:
        out.append(f"illumination: sun zenith {il.sun_zenith:.4g} deg, azimuth {il.sun_azimuth:.4g} deg{when}{sky}")
    else:
        out.append("illumination: none (no sun or sky photons: the lidars are the only sources)")
    if scene.sensors:
        out.append("sensors:")
        out.extend(f"  {s.summary()}" for s in scene.sensors)
    sim = scene.simulation
    order = "no limit" if sim.max_order is None else f"up to order {sim.max_order}"
    out.append(f"simulation: {sim.photons:,} photons, seed {sim.seed}, scattering {order}")
    if sim.target is not None:
        goals = ", ".join(f"{'every output' if k == '*' else k} {100 * v:g} %" for k, v in sim.target.errors)
        out.append(f"  stops once the relative errors reach {goals} (the photons are the cap)")
    if memory:
        out.append("memory (estimate): " + ", ".join(f"{k} {bytes_text(v)}" for k, v in memory.items())
                   + f"; total {bytes_text(sum(memory.values()))}")
    if effects:
        out.append("effects:")
        out.extend(f"  {x}" for x in effects)
    return "\n".join(out)
