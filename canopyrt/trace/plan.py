"""The plan: what a scene needs the engine to do, decided once before tracing.

:func:`make_plan` reads the scene and its geometry and enables only what they call for: the
microfacet kernels only with fitted leaves, the sky only with a diffuse fraction, the ground map
tallies only for the map sensors the scene has, a scattering-order limit only when ``max_order`` is set.
``canopyrt plan`` prints :attr:`Plan.effects` and results store it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tally import crossings
from ..tally.layout import TallyLayout
from .halo import halo_width
from .materials import MaterialTable, pack_materials

PROFILE_LAYERS = 20
"""Height layers of the absorption profile, equal from the ground to the canopy top."""
ATOM = 256
"""Photons per tally atom: results are summed atom by atom in photon order, so they do not
depend on batch size or thread count."""
STAT_BLOCKS = 32
"""Independent photon blocks the standard errors come from."""


ENGINE_BLOCKS = ("canopy_absorption", "ground_absorption", "canopy_reflectance", "ground_irradiance",
                 "ground_irradiance_direct", "truncated", "absorption_profile", "absorption_by_group",
                 "absorption_by_placement")
"""The engine's own tally blocks, in the order of the kernel's ``off`` (``kernels.T_*``): the
per-band scalars, then the profile (layers x bands), the groups (groups x bands) and the placed
trees (placements x bands; none unless ``simulation.absorption_by = "placement"``)."""


def engine_layout(nb: int, nlayers: int, ngroups: int, nplacements: int = 0) -> TallyLayout:
    """A tally row holding the engine's blocks (:data:`ENGINE_BLOCKS`); sensors add theirs."""
    lay = TallyLayout(nb)
    for name in ENGINE_BLOCKS[:6]:
        lay.add(name)
    lay.add("absorption_profile", nlayers)
    lay.add("absorption_by_group", ngroups)
    lay.add("absorption_by_placement", nplacements)
    lay.nlayers, lay.ngroups, lay.nplacements = int(nlayers), int(ngroups), int(nplacements)
    return lay


ELEMENT_TABLE_BYTES = 80
"""Bytes of an element's description (:class:`canopyrt.trace.elements.ElementTable`: area,
centre, ids, beam) beside its sums; the map from the held triangles adds 4 bytes a triangle."""


def tallied_placements(scene) -> int:
    """Trees whose absorption the scene splits out: every placement of its ``instances``
    entries with ``simulation.absorption_by = "placement"``, else none."""
    if scene.simulation.absorption_by != "placement":
        return 0
    return int(sum(len(e.placements) for e in scene.canopy if e.kind == "instances"))


def scene_layout(scene, ngroups: int) -> TallyLayout:
    """The sun/sky pass's row: the engine's blocks, then every sensor's, in the scene's order."""
    lay = engine_layout(scene.spectral.nbands, PROFILE_LAYERS, ngroups, tallied_placements(scene))
    for s in scene.sensors:
        s.tally(lay)
    return lay


def crossing_table(sensors, lay: TallyLayout) -> np.ndarray:
    """The kernel's :mod:`~canopyrt.tally.crossings` table: the ground as a one-cell ground grid
    counting every arrival (``ground_irradiance``) and its uncollided sunlight, then every
    sensor's shapes."""
    ground = crossings.grid(0.0, 1.0, 1, 1, lay["ground_irradiance"].offset,
                            direct=lay["ground_irradiance_direct"].offset, ground=True)
    return crossings.table([ground] + [r for s in sensors for r in s.crossings(lay)])


@dataclass(frozen=True)
class Effect:
    """One thing the engine simulates: ``text`` says it to people (``canopyrt plan``, the
    result's ``effects`` attribute), ``tag`` to code (a lidar pass keeps the effects of the
    tags in :data:`SHARED_WITH_LIDAR`)."""

    tag: str
    text: str

    def __str__(self) -> str:
        return self.text


SHARED_WITH_LIDAR = ("leaves", "ground", "walls", "order_limit", "roulette")
"""Effects of a scene that its lidar passes simulate too (not the sun, sky or BRF views)."""


@dataclass
class Plan:
    """Everything the engine needs besides the geometry, and the list of effects it simulates."""

    wavelengths: np.ndarray
    materials: MaterialTable
    layout: TallyLayout
    z_top: float
    halo: float
    eps: float
    layer_dz: float
    max_order: int
    rr_threshold: float
    sun_direction: np.ndarray
    diffuse_fraction: float
    cie_overcast: bool
    crossings: np.ndarray
    effects: list          # Effect records
    peel: "PeelTargets | None" = None
    laser: np.ndarray | None = None     # (x, y, z, dx, dy, dz): the source is this laser pulse
    laser_sigma: float = 0.0            # rad, per axis across the beam
    elements: str | None = None         # "leaf" / "triangle": absorption split so (canopyrt.trace.elements)
    element_weights: np.ndarray | None = None   # band photon fluxes (umol m-2 s-1): the elements' absorbed PPFD

    @property
    def nbands(self) -> int:
        return int(self.wavelengths.size)


@dataclass
class PeelTargets:
    """Where shadow rays go: BRF ``views`` (V, 3) unit vectors toward the viewer with their
    row offsets ``view_off``; or a lidar ``receiver`` (x, y, z of its centre, m, then its unit
    look direction) of ``area`` m^2 accepting rays within ``cos_half_fov`` of its axis, with
    ``nt`` time bins of ``bin`` ns from ``t0`` ns."""

    views: np.ndarray
    view_off: np.ndarray
    receiver: np.ndarray | None = None
    area: float = 0.0
    cos_half_fov: float = 1.0
    t0: float = 0.0
    bin: float = 1.0
    nt: int = 0
    wave_off: int = 0
    out_off: int = 0


def _check_leaves(geo, effects) -> None:
    """Per-leaf tallies need leaves: imported meshes have triangles, not numbered leaves."""
    from ..config.errors import SceneError

    def has(g):
        return bool(g.leaf.size and g.leaf.max() >= 0)
    meshes = [e.name for e in geo.entries if e.kind == "mesh"] + [t.name for t in geo.templates if not has(t.mesh)]
    if not has(geo) and not any(has(t.mesh) for t in geo.templates):
        raise SceneError("simulation.absorption_by", "\"leaf\" splits the absorbed light by generated leaf, but "
                         "this scene has none (a mesh's triangles are not numbered as leaves): give \"triangle\" "
                         "(every triangle of the mesh, joined back to the file by element_face)")
    if meshes:
        effects.append(Effect("per_element_meshes", f"the meshes of {', '.join(meshes)} have no numbered leaves: "
                              "their light is not split by leaf (absorption_by = \"triangle\" splits it)"))


def make_plan(scene, geo) -> Plan:
    """The plan of ``scene`` with its built ``geo`` (a :class:`canopyrt.geometry.Geometry`)."""
    lam = scene.wavelengths
    mats = pack_materials(geo.materials, scene.ground, lam.size)
    zmax = geo.zmax()
    scale = max(scene.plot.size[0], scene.plot.size[1], zmax, 1e-3)
    eps = 2e-6 * scale
    top = max([zmax] + [s.top for s in scene.sensors if s.top is not None])
    z_top = top + max(1e-3, 1e-4 * scale)      # above every leaf and sensor plane
    il = scene.illumination
    layout = scene_layout(scene, max(len(geo.group_names), 1))
    sim = scene.simulation
    effects = []
    if sim.photons == 0:
        pass                           # no sun or sky photons: said at the end
    elif il.diffuse_fraction < 1.0:
        effects.append(Effect("sun", f"sun beam at zenith {il.sun_zenith:g} deg, azimuth {il.sun_azimuth:g} deg"))
    if il.diffuse_fraction > 0.0 and sim.photons > 0:
        effects.append(Effect("sky", f"diffuse sky ({il.sky}), {100 * il.diffuse_fraction:g} % of the irradiance"))
    if not geo.empty:
        if mats.lambertian:
            effects.append(Effect("leaves", f"bi-Lambertian leaves: all {lam.size} bands ride on one path"))
        else:
            fitted = [n for n, k in zip(mats.names, mats.kinds) if k == "fitted"]
            effects.append(Effect("leaves", f"fitted leaves ({', '.join(fitted)}): microfacet kernels, hero-band "
                                  f"sampling with band-averaged pdf over {lam.size} bands"))
    else:
        effects.append(Effect("no_canopy", "no canopy: bare ground"))
    effects.append(Effect("ground", "Lambertian ground (analytic plane z = 0)"))
    halo = halo_width(scene.plot.size) if not geo.empty else 0.0
    if halo > 0:
        effects.append(Effect("walls", f"periodic plot walls; the plot's eight neighbours are Embree instances "
                                       f"of its geometry, so rays cross the walls within {halo:.3g} m without stopping"))
    else:
        effects.append(Effect("walls", "periodic plot walls"))
    if geo.templates:
        places = sum(len(t.placements) for t in geo.templates)
        held = sum(t.mesh.ntriangles for t in geo.templates)
        effects.append(Effect("instances", f"{places:,} placed trees of {len(geo.templates)} template"
                              f"{'s' if len(geo.templates) > 1 else ''} as Embree instances (each template's "
                              f"{held:,} triangles held once for {geo.instanced_triangles:,} placed; every copy "
                              "that the plot's periodic neighbours need is an instance too)"))
    if sim.absorption_by in ("leaf", "triangle"):
        from ..tally.elements import ElementSums
        effects.append(Effect("per_element", f"absorption split by {sim.absorption_by} (sums and sums of squares "
                              f"per {sim.absorption_by} and band: {ElementSums.bytes_per_element(lam.size)} bytes each, plus "
                              f"{ELEMENT_TABLE_BYTES} of its description)"))
    if layout.nplacements:
        effects.append(Effect("per_tree", f"absorption split by placed tree ({layout.nplacements:,} trees x "
                              f"{lam.size} bands)"))
    if sim.max_order is not None:
        effects.append(Effect("order_limit", f"scattering truncated after order {sim.max_order}"))
    effects.append(Effect("roulette", f"Russian roulette below weight {sim.roulette_weight:g}"))
    tallies = ["canopy/ground absorption", "reflectance", "ground irradiance (total, direct)",
               f"absorption profile ({PROFILE_LAYERS} layers)", "absorption by group"]
    tallies += [d for d in (s.describe() for s in scene.sensors) if d]
    peel = None
    views = [(s, s.peel_views(layout, il.sun_azimuth)) for s in scene.sensors]
    viewers = [s for s, v in views if v is not None]
    views = [v for _, v in views if v is not None]
    if viewers:
        peel = PeelTargets(np.concatenate([v[0] for v in views]).reshape(-1, 3),
                           np.concatenate([v[1] for v in views]).astype(np.int64))
        effects.append(Effect("peel", f"peel-off: at every scattering event a shadow ray toward each of "
                                      f"{peel.views.shape[0]} BRF view(s) ({', '.join(b.name for b in viewers)})"))
        if il.diffuse_fraction > 0.0:
            effects.append(Effect("hdrf", "BRF under a diffuse sky share: the brf sensors give the HDRF"))
    effects += [Effect("own_pass", e) for e in (s.effect() for s in scene.sensors) if e]
    if sim.photons == 0:
        effects.append(Effect("no_photons", "no sun or sky photons (simulation.photons = 0)"))
    effects.append(Effect("tallies", "tallies: " + ", ".join(tallies)))
    per_element = sim.absorption_by if sim.absorption_by in ("leaf", "triangle") else None
    if per_element == "leaf":
        _check_leaves(geo, effects)
    weights = (np.asarray(il.band_ppfd(lam, scene.spectral.widths), dtype=np.float64)
               if per_element and getattr(il, "par_units", False) else None)
    return Plan(lam, mats, layout, z_top, halo, eps, z_top / PROFILE_LAYERS,
                0 if sim.max_order is None else int(sim.max_order), float(sim.roulette_weight),
                il.sun_direction(), il.diffuse_fraction, il.sky == "cie_overcast",
                crossing_table(scene.sensors, layout), effects, peel,
                elements=per_element, element_weights=weights)
