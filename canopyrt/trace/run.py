"""``canopyrt.run(scene)``: build, plan, trace, and return the labelled result."""

from __future__ import annotations

import numpy as np


_GEOMETRY_CACHE: dict = {}


def _file_hash(files) -> str:
    import hashlib
    h = hashlib.sha256()
    for f in sorted(set(files)):
        with open(f, "rb") as fh:
            h.update(f.encode() + b"\0" + hashlib.sha256(fh.read()).digest())
    return h.hexdigest()


def _geometry(scene, build):
    """The scene's geometry, reused when the last scene had the same plot, canopy, materials,
    bands and referenced files (an experiment's cases that differ only in light, sensors or
    photons build it once)."""
    import hashlib
    import json

    cfg = scene.config
    key = hashlib.sha256(json.dumps([cfg.get("plot"), cfg.get("canopy"), cfg.get("materials"),
                                     cfg.get("spectral"), scene.base_dir, _file_hash(scene.files)],
                                    sort_keys=True, default=str).encode()).hexdigest()
    if _GEOMETRY_CACHE.get("key") != key:
        _GEOMETRY_CACHE.clear()
        _GEOMETRY_CACHE.update(key=key, geometry=build(scene))
    return _GEOMETRY_CACHE["geometry"]


_EMBREE_CACHE: dict = {}


def _embree(geo, plot, halo: float):
    """The Embree scene of ``geo`` with its halo copies, reused while the triangles and the halo
    stay the same (variants that change only materials share it)."""
    import hashlib

    from .embree import EmbreeScene
    from .halo import halo_copies

    h = hashlib.sha256(np.ascontiguousarray(geo.vertices).tobytes())
    h.update(np.ascontiguousarray(geo.triangles).tobytes())
    key = (h.hexdigest(), tuple(float(p) for p in plot), float(halo))
    if _EMBREE_CACHE.get("key") != key:
        _EMBREE_CACHE.clear()
        v2, t2, prim_map = halo_copies(geo.vertices, geo.triangles, plot, halo)
        emb = EmbreeScene(v2, t2)
        emb.prim_map = prim_map
        _EMBREE_CACHE.update(key=key, scene=emb)
    return _EMBREE_CACHE["scene"]


def run(scene, photons: int | None = None, seed: int | None = None, threads: int | None = None,
        batch_size: int | None = None, progress: bool = True, variant: str | None = None):
    """Trace a scene and return an :class:`xarray.Dataset` of fluxes with standard errors.

    ``scene``: a :class:`canopyrt.config.Scene`, a TOML path or a scene dict (``variant`` picks
    one of its ``[variants]``). ``photons``, ``seed``, ``batch_size``: override the scene's
    ``[simulation]``; ``threads``: worker threads (default: all cores). Fluxes are fractions of
    the incident horizontal irradiance, per band; every tally ``x`` has ``x_stderr`` beside it.
    ``brf`` sensors add reflectance factors per view (:func:`canopyrt.results.remote.add_brf`),
    ``lidar`` sensors waveforms per pulse, traced in their own passes from the laser
    (:func:`canopyrt.results.remote.add_lidar`); with ``simulation.photons = 0`` only those
    passes run. The result depends on the scene, the seed and the photon counts only.
    """
    import xarray as xr

    from ..config import Scene, load_scene
    from ..geometry import build_geometry
    from ..results.dataset import add_hemispherical, scene_attrs, trace_dataset
    from ..results.remote import add_brf, add_lidar
    from ..sensors.hemispherical import gap_fractions
    from .engine import trace
    from .lidar import trace_lidar
    from .plan import make_plan

    if not isinstance(scene, Scene):
        scene = load_scene(scene, variant=variant)
    sim = scene.simulation
    photons = int(sim.photons if photons is None else photons)
    seed = int(sim.seed if seed is None else seed)
    geo = _geometry(scene, build_geometry)
    plan = make_plan(scene, geo)
    emb = _embree(geo, scene.plot.size, plan.halo)
    lidars = [s for s in scene.sensors if s.kind == "lidar"]
    if photons > 0:
        totals = trace(geo, plan, emb, photons, seed, threads=threads,
                       batch_size=batch_size or sim.batch_size, progress=progress)
        ds = trace_dataset(scene, geo, plan, totals, seed)
        if plan.peel is not None:
            add_brf(ds, scene, plan, totals)
    elif lidars:
        ds = xr.Dataset(coords={"wavelength": ("wavelength", plan.wavelengths, {"units": "nm",
                                                                                "long_name": "band centre"})},
                        attrs=scene_attrs(scene, geo, plan, seed))
    else:
        raise ValueError("photons = 0 traces nothing: give photons >= 1 (0 is for scenes with a lidar)")
    for j, s in enumerate(lidars):
        lp, runs = trace_lidar(geo, plan, emb, s, j, seed, threads=threads, progress=progress)
        add_lidar(ds, s, j, lp, runs)
        ds.attrs[f"lidar_{s.name}_elapsed_s"] = float(sum(r.elapsed for r in runs))
        for key in runs[0].counters:
            ds.attrs[f"lidar_{s.name}_rays_{key}"] = int(sum(r.counters[key] for r in runs))
        ds.attrs["effects"] += "; " + "; ".join(lp.effects[:1])
    for s in scene.sensors:
        if s.kind == "hemispherical":
            gap, n = gap_fractions(s, emb, scene.plot.size, plan.halo, plan.z_top, plan.eps, seed)
            add_hemispherical(ds, s, gap, n)
    return ds
