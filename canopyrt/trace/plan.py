"""The plan: what a scene needs the engine to do, decided once before tracing.

:func:`make_plan` reads the scene and its geometry and enables only what they call for: the
microfacet kernels only with fitted leaves, the sky only with a diffuse fraction, the ground map
tallies only for the map sensors the scene has, a scattering-order limit only when ``max_order`` is set.
``canopyrt plan`` prints :attr:`Plan.effects` and results store it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config.remote_sensors import direction
from . import kernels as K
from .halo import halo_width
from .materials import MaterialTable, pack_materials

PROFILE_LAYERS = 20
"""Height layers of the absorption profile, equal from the ground to the canopy top."""
ATOM = 256
"""Photons per tally atom: results are summed atom by atom in photon order, so they do not
depend on batch size or thread count."""
STAT_BLOCKS = 32
"""Independent photon blocks the standard errors come from."""


@dataclass
class Layout:
    """Where each tally lives in an atom's row (offsets in :mod:`canopyrt.trace.kernels`):
    the per-band scalars, the profile, the groups, then each map sensor's cells (a plane map
    has a downward block, an upward one and a direct (uncollided sunlight) one; a ground map a
    total and a direct block)."""

    nb: int
    nlayers: int
    ngroups: int
    maps: list = field(default_factory=list)
    points: list = field(default_factory=list)     # quantum and line sensors
    brf_views: list = field(default_factory=list)  # views per brf sensor
    lidar_bins: int = 0                            # time bins of a lidar pass's waveform
    off: np.ndarray = field(init=False)
    map_off: np.ndarray = field(init=False)
    elem: np.ndarray = field(init=False)
    elem_off: np.ndarray = field(init=False)
    length: int = field(init=False)

    def __post_init__(self):
        sizes = [self.nb] * 6 + [self.nlayers * self.nb, self.ngroups * self.nb]
        self.off = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        pos = int(sum(sizes))
        offs = []
        for m in self.maps:
            offs.append(pos)
            pos += m.nx * m.ny * self.nb * (3 if m.kind == "plane_map" else 2)
        self.map_off = np.asarray(offs, dtype=np.int64)
        rows, eoff = [], []
        for sensor in self.points:
            for r in sensor.elements():
                rows.append(r)
                eoff.append(pos)
                pos += 2 * self.nb           # downward, then its direct part
        self.elem = np.asarray(rows, dtype=np.float64).reshape(-1, 8)
        self.elem_off = np.asarray(eoff, dtype=np.int64)
        self.brf_off = []
        for nviews in self.brf_views:            # per view: the three parts of nb bands
            self.brf_off.append(pos)
            pos += nviews * 3 * self.nb
        self.lidar_off = pos                     # order class x hit class x time x band
        pos += 9 * self.lidar_bins * self.nb
        self.lidar_out_off = pos                 # arrivals outside the time window
        pos += self.nb if self.lidar_bins else 0
        self.length = pos

    def brf_view(self, vec: np.ndarray, k: int, part: int) -> np.ndarray:
        """BRF sensor ``k``'s ``part`` (0 single canopy, 1 single ground, 2 multiple), shaped
        (..., views, nb)."""
        nv = self.brf_views[k]
        idx = self.brf_off[k] + np.arange(nv)[:, None] * 3 * self.nb + part * self.nb \
            + np.arange(self.nb)[None, :]
        return vec[..., idx]

    def brf_view_offsets(self) -> np.ndarray:
        """Row offset of every view of every BRF sensor, in order (int64)."""
        return np.asarray([o + v * 3 * self.nb for o, nv in zip(self.brf_off, self.brf_views)
                           for v in range(nv)], dtype=np.int64)

    def lidar_view(self, vec: np.ndarray) -> np.ndarray:
        """The waveform block shaped (..., order class 3, hit class 3, time, nb)."""
        o, n = self.lidar_off, 9 * self.lidar_bins * self.nb
        return vec[..., o:o + n].reshape(vec.shape[:-1] + (3, 3, self.lidar_bins, self.nb))

    def lidar_outside(self, vec: np.ndarray) -> np.ndarray:
        """Energy that arrived outside the time window, (..., nb)."""
        return vec[..., self.lidar_out_off:self.lidar_out_off + self.nb]

    def point_view(self, vec: np.ndarray, k: int, direct: bool = False) -> np.ndarray:
        """Point sensor ``k``'s elements, shaped (..., elements, nb)."""
        first = sum(len(s.elements()) for s in self.points[:k])
        n = len(self.points[k].elements())
        o = int(self.elem_off[first]) + (self.nb if direct else 0)
        idx = o + np.arange(n)[:, None] * 2 * self.nb + np.arange(self.nb)[None, :]
        return vec[..., idx]

    def map_arrays(self):
        """``(z, cell, nx, ny, off)`` per map for the kernel; ``z = -1`` marks a ground map."""
        m = self.maps
        return (np.array([x.height if x.kind == "plane_map" else -1.0 for x in m], dtype=np.float64),
                np.array([x.cell for x in m], dtype=np.float64),
                np.array([x.nx for x in m], dtype=np.int64), np.array([x.ny for x in m], dtype=np.int64),
                self.map_off.copy())

    def view(self, vec: np.ndarray, which: int) -> np.ndarray:
        """The slice of ``vec`` (last axis = row) holding tally ``which``, shaped per band."""
        o = int(self.off[which])
        if which < K.T_PROFILE:
            return vec[..., o:o + self.nb]
        if which == K.T_PROFILE:
            return vec[..., o:o + self.nlayers * self.nb].reshape(vec.shape[:-1] + (self.nlayers, self.nb))
        return vec[..., o:o + self.ngroups * self.nb].reshape(vec.shape[:-1] + (self.ngroups, self.nb))

    def map_view(self, vec: np.ndarray, k: int, block: int = 0) -> np.ndarray:
        """Map ``k``'s cells, shaped (..., ny, nx, nb); a plane map's ``block`` 0 is downward,
        1 upward, 2 the downward sunlight that met nothing on its way (direct); a ground map's
        block 0 is all light reaching the ground, 1 its direct part."""
        m = self.maps[k]
        size = m.nx * m.ny * self.nb
        o = int(self.map_off[k]) + block * size
        return vec[..., o:o + size].reshape(vec.shape[:-1] + (m.ny, m.nx, self.nb))


@dataclass
class Plan:
    """Everything the engine needs besides the geometry, and the list of effects it simulates."""

    wavelengths: np.ndarray
    materials: MaterialTable
    layout: Layout
    z_top: float
    halo: float
    eps: float
    layer_dz: float
    max_order: int
    rr_threshold: float
    sun_direction: np.ndarray
    diffuse_fraction: float
    cie_overcast: bool
    maps: list
    effects: list
    peel: "PeelTargets | None" = None
    laser: np.ndarray | None = None     # (x, y, z, dx, dy, dz): the source is this laser pulse
    laser_sigma: float = 0.0            # rad, per axis across the beam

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


def make_plan(scene, geo) -> Plan:
    """The plan of ``scene`` with its built ``geo`` (a :class:`canopyrt.geometry.Geometry`)."""
    lam = scene.wavelengths
    mats = pack_materials(geo.materials, scene.ground, lam.size)
    zmax = float(geo.vertices[:, 2].max()) if geo.ntriangles else 0.0
    scale = max(scene.plot.size[0], scene.plot.size[1], zmax, 1e-3)
    eps = 2e-6 * scale
    maps = [s for s in scene.sensors if s.kind in ("ground_map", "plane_map")]
    points = [s for s in scene.sensors if s.kind in ("quantum", "line")]
    top = max([zmax] + [m.height for m in maps if m.kind == "plane_map"] + [p.height for p in points])
    z_top = top + max(1e-3, 1e-4 * scale)      # above every leaf and sensor plane
    brfs = [s for s in scene.sensors if s.kind == "brf"]
    il = scene.illumination
    views = [[direction(z, a) for _, _, z, a in b.directions(il.sun_azimuth)] for b in brfs]
    layout = Layout(lam.size, PROFILE_LAYERS, max(len(geo.group_names), 1), maps, points,
                    [len(v) for v in views])
    sim = scene.simulation
    effects = []
    if il.diffuse_fraction < 1.0:
        effects.append(f"sun beam at zenith {il.sun_zenith:g} deg, azimuth {il.sun_azimuth:g} deg")
    if il.diffuse_fraction > 0.0:
        effects.append(f"diffuse sky ({il.sky}), {100 * il.diffuse_fraction:g} % of the irradiance")
    if geo.ntriangles:
        if mats.lambertian:
            effects.append(f"bi-Lambertian leaves: all {lam.size} bands ride on one path")
        else:
            fitted = [n for n, k in zip(mats.names, mats.kinds) if k == "fitted"]
            effects.append(f"fitted leaves ({', '.join(fitted)}): microfacet kernels, hero-band "
                           f"sampling with band-averaged pdf over {lam.size} bands")
    else:
        effects.append("no canopy: bare ground")
    effects.append("Lambertian ground (analytic plane z = 0)")
    halo = halo_width(scene.plot.size, z_top) if geo.ntriangles else 0.0
    if halo > 0:
        effects.append(f"periodic plot walls; copies of the leaves within {halo:.3g} m of the walls "
                       "let rays cross them without stopping")
    else:
        effects.append("periodic plot walls")
    if sim.max_order is not None:
        effects.append(f"scattering truncated after order {sim.max_order}")
    effects.append(f"Russian roulette below weight {sim.roulette_weight:g}")
    tallies = ["canopy/ground absorption", "reflectance", "ground irradiance (total, direct)",
               f"absorption profile ({PROFILE_LAYERS} layers)", "absorption by group"]
    for m in maps:
        where = "ground" if m.kind == "ground_map" else f"plane at {m.height:g} m, down and up"
        tallies.append(f"{m.kind} '{m.name}' ({where}, {m.nx} x {m.ny} cells)")
    for p in points:
        tallies.append(f"{p.kind} '{p.name}' at {p.height:g} m ({len(p.elements())} element(s))")
    peel = None
    if brfs:
        nv = sum(len(v) for v in views)
        peel = PeelTargets(np.asarray([d for v in views for d in v], dtype=np.float64).reshape(-1, 3),
                           layout.brf_view_offsets())
        effects.append(f"peel-off: at every scattering event a shadow ray toward each of {nv} "
                       f"BRF view(s) ({', '.join(b.name for b in brfs)})")
        if il.diffuse_fraction > 0.0:
            effects.append("BRF under a diffuse sky share: the brf sensors give the HDRF")
    for lid in (s for s in scene.sensors if s.kind == "lidar"):
        effects.append(f"lidar '{lid.name}': its own pass per pulse ({len(lid.pulses)} pulse(s) x "
                       f"{lid.photons} photons from the laser, {', '.join(f'{w:g}' for w in lid.wavelengths)} nm), "
                       "peel-off toward the receiver binned in time of flight")
    if sim.photons == 0:
        effects.append("no sun or sky photons (simulation.photons = 0)")
    effects.append("tallies: " + ", ".join(tallies))
    return Plan(lam, mats, layout, z_top, halo, eps, z_top / PROFILE_LAYERS,
                0 if sim.max_order is None else int(sim.max_order), float(sim.roulette_weight),
                il.sun_direction(), il.diffuse_fraction, il.sky == "cie_overcast", maps, effects, peel)
