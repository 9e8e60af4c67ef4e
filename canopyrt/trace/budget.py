"""What a scene will cost, known before anything is built: memory and photons.

Invariant: :func:`estimate` reads the scene only (no geometry is built, no Embree scene made), so
a scene that would need more memory than the machine has is refused in a second, with the
estimate and what to change, instead of failing after minutes (or taking the machine down).
The figures are estimates from the sizes the tracer allocates, rounded up:

* geometry: the procedural canopies' leaf counts (exact, as the builder rounds them) times the
  triangles and vertices of one leaf outline, at :data:`BYTES_PER_TRIANGLE` and
  :data:`BYTES_PER_VERTEX` (numpy arrays, Embree's BVH and buffers, the per-triangle records;
  the plot's periodic neighbours are instances and cost nothing per triangle); mesh entries at their file size times
  :data:`MESH_BYTES_PER_FILE_BYTE`; an ``instances`` entry's template once, as either, and
  :data:`BYTES_PER_INSTANCE` for up to nine periodic copies of every placement;
* tallies: the tally row of :func:`~canopyrt.trace.plan.scene_layout` (sensors, bands, layers,
  groups) held by the 32 statistics blocks and by every batch in flight (two per thread);
* lidar: each pulse's waveforms (time bins x bands x the order and hit classes, with standard
  errors) kept for the result.

:func:`check` refuses (:class:`ResourceError`) a scene whose estimate exceeds
:data:`MEMORY_SHARE` of the machine's memory unless ``allow_big``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

BYTES_PER_TRIANGLE = 400
"""Per triangle: vertex indices, material, group, leaf and input-face ids (56 B), its normal and record
(56 B), Embree's BVH share and index buffer (76 B), doubled for headroom (set when leaves near
the walls were copied into Embree; the periodic instances that replaced the copies made it more
generous, not less)."""
BYTES_PER_VERTEX = 80
"""Per vertex: float64 coordinates (24 B) and Embree's float32 buffer (16 B), doubled likewise."""
MESH_BYTES_PER_FILE_BYTE = 20
BYTES_PER_INSTANCE = 512
"""Per Embree instance (a placement's periodic copy): Embree's instance and its share of the
top-level BVH, and the tracer's per-instance rotation, slot and record offset, with headroom."""
"""Memory per byte of a mesh file (a text OBJ holds ~40 B per triangle, a binary PLY ~13 B)."""
MEMORY_SHARE = 0.8
"""Share of the machine's memory a run may plan to use."""
PATHS_PER_CORE_SECOND = 250_000
"""Photon paths per second and core used for time estimates: the tracer's benchmark scene gives
540,000-590,000 paths/s on 2 cores, and a lidar pass about 500,000 photons/s (README, "What it
costs"); fitted leaves, many bands and peel-off views are slower (an estimate, not a promise)."""
MAX_SECONDS = 7 * 86400
"""A run estimated to take longer than a week is refused as a likely slip of a zero (e.g. a
lidar grid of a million pulses of 20,000 photons each is 11 hours; one of 2 million photons each,
six weeks)."""


class ResourceError(ValueError):
    """A scene that needs more memory than the machine has; the message gives the estimate,
    the part that needs it and what to change."""


@dataclass
class Budget:
    """Estimated bytes by part, with the counts behind them."""

    geometry: int
    tallies: int
    lidar: int
    triangles: int
    tally_length: int
    pulses: int
    photons: int           # sun and sky photons plus every lidar pulse's
    seconds: float         # at PATHS_PER_CORE_SECOND on every core
    parts: list            # (bytes, what) per canopy entry and sensor, largest first

    @property
    def total(self) -> int:
        return self.geometry + self.tallies + self.lidar


def machine_memory() -> int | None:
    """Physical memory of this machine in bytes (None where the system does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def _leaf_triangles(leaf) -> tuple[int, int]:
    """Triangles and vertices of one leaf of ``leaf`` (a LeafSpec), before cutting at the walls."""
    from ..geometry.shapes import leaf_mesh
    v, t = leaf_mesh(leaf.shape, 1.0, leaf.sides)
    return int(t.shape[0]), int(v.shape[0])


def crown_rows(trees) -> list[tuple]:
    """``(x, y, crown_radius, crown_height, crown_base, trunk_radius)`` of the crowns of a
    ``trees`` entry that differ: one per tree from a positions file, else one for all (random
    and grid placements repeat the same crown)."""
    return trees.crowns() or [(0.0, 0.0, trees.crown_radius, trees.crown_height, trees.crown_base, None)]


def leaf_area(entry, plot_area: float) -> float:
    """One-sided leaf area (m2) a ``random_leaves`` or ``trees`` entry will hold, from the scene
    alone: its LAI times the plot area, or its leaf area density times its crowns' volume."""
    from ..config.canopy import Trees
    from ..geometry.crowns import Crown

    if not isinstance(entry, Trees) or entry.lai is not None:
        return entry.lai * plot_area
    rows = crown_rows(entry)
    repeat = 1 if entry.table else (entry.count or 1)
    return repeat * sum(entry.leaf_area_density * Crown(entry.crown, 0.0, 0.0, r[4], r[3], r[2]).volume
                        for r in rows)


def _template_leaf_area(t) -> float:
    """One-sided leaf area (m2) of one procedural tree template."""
    from ..geometry.crowns import Crown

    if t.leaf_area is not None:
        return t.leaf_area
    return t.leaf_area_density * Crown(t.crown, 0.0, 0.0, t.crown_base, t.crown_height, t.crown_radius).volume


def _instances_part(e, key: str, where: str) -> tuple[int, int, str]:
    """``(bytes, triangles held, what)`` of an ``instances`` entry: its template once (as a
    mesh or a procedural tree is costed) and :data:`BYTES_PER_INSTANCE` for each of up to
    nine periodic copies of every placement."""
    from ..config.canopy import MeshCanopy

    t = e.template
    copies = 9 * len(e.placements)
    if isinstance(t, MeshCanopy):
        size = os.path.getsize(t.path) if os.path.exists(t.path) else 0
        return (size * MESH_BYTES_PER_FILE_BYTE + copies * BYTES_PER_INSTANCE, 0,
                f"{where}: the template mesh {t.path}, {len(e.placements):,} placements")
    leaves = _template_leaf_area(t) / (math.pi * t.leaf.size ** 2)
    tri, ver = _leaf_triangles(t.leaf)
    n = int(min(leaves, 1e30) * tri)
    return (int(min(leaves, 1e30) * (tri * BYTES_PER_TRIANGLE + ver * BYTES_PER_VERTEX)) + copies * BYTES_PER_INSTANCE,
            n, f"{where}: a template of {leaves:.3g} leaves, {n:.3g} triangles held once, {len(e.placements):,} "
               f"placements; lower {key}.template.leaf_area or raise its size")


def _canopy_parts(scene) -> list[tuple[int, int, str]]:
    """``(bytes, triangles, what)`` per canopy entry."""
    from ..config.canopy import Instances, MeshCanopy, RandomLeaves, Trees

    out = []
    area = scene.plot.area
    for i, e in enumerate(scene.canopy):
        key, where = f"canopy[{i}]", f"canopy[{i}] ({e.name})"
        if isinstance(e, Instances):
            out.append(_instances_part(e, key, where))
            continue
        if isinstance(e, MeshCanopy):
            size = os.path.getsize(e.path) if os.path.exists(e.path) else 0
            out.append((size * MESH_BYTES_PER_FILE_BYTE, 0, f"{where}: the mesh file {e.path}"))
            continue
        if isinstance(e, RandomLeaves):
            hint = f"lower {key}.lai or raise {key}.size"
        elif isinstance(e, Trees):
            hint = f"lower {key}'s leaf area or raise {key}.size"
        else:  # pragma: no cover - config makes only these kinds
            continue
        leaves = leaf_area(e, area) / (math.pi * e.leaf.size ** 2)
        tri, ver = _leaf_triangles(e.leaf)
        n = int(min(leaves, 1e30) * tri)
        out.append((int(min(leaves, 1e30) * (tri * BYTES_PER_TRIANGLE + ver * BYTES_PER_VERTEX)), n,
                    f"{where}: {leaves:.3g} leaves, {n:.3g} triangles; {hint}"))
    return out


def _elements(scene) -> int:
    """Elements a per-leaf (or per-triangle) split holds: the procedural canopies' leaves (or
    their triangles) and each placed template's times its placements; mesh files' faces are
    counted at their file size (a face per 40 bytes of OBJ, an estimate from above)."""
    from ..config.canopy import Instances, MeshCanopy, RandomLeaves, Trees

    by = scene.simulation.absorption_by
    area = scene.plot.area
    _entry_leaf_area = leaf_area
    n = 0.0
    for e in scene.canopy:
        spec, repeat, mesh = None, 1, None
        if isinstance(e, Instances):
            repeat = len(e.placements)
            if isinstance(e.template, MeshCanopy):
                mesh = e.template.path
            else:
                spec, held = e.template.leaf, _template_leaf_area(e.template)
        elif isinstance(e, MeshCanopy):
            mesh = e.path
        elif isinstance(e, (RandomLeaves, Trees)):
            spec, held = e.leaf, _entry_leaf_area(e, area)
        if mesh is not None:
            if by == "triangle" and os.path.exists(mesh):
                n += repeat * os.path.getsize(mesh) / 40.0
            continue
        leaves = held / (math.pi * spec.size ** 2)
        n += repeat * leaves * (_leaf_triangles(spec)[0] if by == "triangle" else 1)
    return int(min(n, 1e15))


def _z_top(scene) -> float:
    """The highest point the procedural canopies reach (meshes: unknown before loading, 0)."""
    from ..config.canopy import Instances, RandomLeaves, Trees
    z = 0.0
    for e in scene.canopy:
        if isinstance(e, RandomLeaves):
            z = max(z, e.height[1])
        elif isinstance(e, Trees):
            z = max(z, *(r[4] + r[3] for r in crown_rows(e)))
        elif isinstance(e, Instances) and not hasattr(e.template, "path"):
            p, t = e.placements, e.template      # the crown's top under the tallest placement; leaning,
            top = t.crown_base + t.crown_height   # within the reach of its bounding box's top corners
            reach = np.where(p.tilt != 0, np.hypot(top, math.sqrt(2.0) * t.crown_radius), top)
            z = max(z, float(np.max(p.xyz[:, 2] + p.scale * reach)))
    return z


def estimate(scene, threads: int | None = None) -> Budget:
    """The :class:`Budget` of tracing ``scene`` with ``threads`` threads (default: all cores)."""
    from .engine import DEFAULT_BATCH
    from .lidar import lidar_layout
    from .plan import ATOM, STAT_BLOCKS, scene_layout

    threads = max(1, int(threads or os.cpu_count() or 1))
    canopy = _canopy_parts(scene)
    parts = [(b, what) for b, _, what in canopy]
    triangles = sum(n for _, n, _ in canopy)
    geometry = sum(b for b, _ in parts)
    groups = 2 * len(scene.canopy) + 1
    layout = scene_layout(scene, groups)
    rows = STAT_BLOCKS + 2 * threads * max(1, int(scene.simulation.batch_size or DEFAULT_BATCH) // ATOM)
    tallies = 8 * layout.length * rows
    for s in scene.sensors:
        grid = s.grid
        if grid is not None:
            mine = sum(b.size for b in layout.blocks() if b.name.startswith(f"{s.name}/"))
            parts.append((8 * mine * rows, f"sensor {s.name}: {grid[1]:,} x {grid[2]:,} cells; raise its cell size"))
    if scene.simulation.absorption_by in ("leaf", "triangle"):
        from ..tally.elements import ElementSums
        from .plan import ELEMENT_TABLE_BYTES
        n = _elements(scene)
        size = n * (ElementSums.bytes_per_element(len(scene.wavelengths)) + ELEMENT_TABLE_BYTES)
        tallies += size
        parts.append((size, f"simulation.absorption_by = \"{scene.simulation.absorption_by}\": about {n:,} "
                            "elements; split by group or placement instead, or fewer leaves"))
    lidar, pulses, lidar_photons = 0, 0, 0
    z_top = _z_top(scene)
    for s in scene.sensors:
        if not s.own_passes:
            continue
        _, nt = s.time_window(z_top)
        n = len(s.pulses)
        per_pulse = 8 * 2 * 8 * nt * len(s.wavelengths)       # waveforms by order and hit, +- stderr
        # a pass's tally row is the layout lidar_plan gives it (canopyrt.trace.lidar)
        pass_rows = 8 * lidar_layout(len(s.wavelengths), groups, nt).length * rows
        lidar += n * per_pulse + pass_rows
        pulses += n
        lidar_photons += n * s.photons
        parts.append((n * per_pulse + pass_rows, f"sensor {s.name}: {n:,} pulses x {nt:,} time bins; raise "
                                                 "its bin or lower its pulse count"))
    parts.sort(key=lambda p: -p[0])
    photons = int(scene.simulation.photons) + lidar_photons
    seconds = photons / (PATHS_PER_CORE_SECOND * threads)
    return Budget(int(geometry), int(tallies), int(lidar), int(triangles), int(layout.length), pulses,
                  photons, seconds, parts)


def check(scene, allow_big: bool = False, threads: int | None = None) -> Budget:
    """The scene's :class:`Budget`; raises :class:`ResourceError` when it exceeds
    :data:`MEMORY_SHARE` of the machine's memory, unless ``allow_big``."""
    from ..geometry.summary import bytes_text as human

    b = estimate(scene, threads)
    mem = machine_memory()
    if mem is not None and not allow_big and b.total > MEMORY_SHARE * mem:
        size, what = b.parts[0]
        raise ResourceError(f"the scene needs about {human(b.total)} of memory (geometry {human(b.geometry)}, "
                            f"tallies {human(b.tallies)}, lidar {human(b.lidar)}), more than this machine's "
                            f"{human(mem)} allows; the largest part, {human(size)}, is {what} (or run it on "
                            "purpose with --allow-big / allow_big=True)")
    if not allow_big and b.seconds > MAX_SECONDS:
        lidars = [s for s in scene.sensors if s.own_passes]
        biggest = max(lidars, key=lambda s: len(s.pulses) * s.photons, default=None)
        what = (f"sensor {biggest.name}: {len(biggest.pulses):,} pulses x {biggest.photons:,} photons; lower "
                "its scan count or photons" if biggest is not None and
                len(biggest.pulses) * biggest.photons > scene.simulation.photons
                else "simulation.photons; lower it")
        raise ResourceError(f"the scene traces {b.photons:.3g} photons, about {b.seconds / 86400:,.0f} days on "
                            f"{threads or os.cpu_count()} cores at {PATHS_PER_CORE_SECOND:,} paths/s per core; "
                            f"the largest part is {what} (or run it on purpose with --allow-big / "
                            "allow_big=True)")
    return b
