"""The result contract of :func:`canopyrt.run`: tallies as a labelled :class:`xarray.Dataset`.

Data variables (fractions of the incident horizontal irradiance, per ``wavelength`` in nm):
``canopy_absorption``, ``ground_absorption``, ``canopy_reflectance`` (everything leaving the top),
``ground_irradiance`` (all light reaching the ground), ``ground_irradiance_direct`` (sunlight
reaching it uncollided), ``truncated`` (weight stopped by ``max_order``), ``absorption_profile``
(``wavelength``, ``height``: absorbed per layer), ``absorption_by_group`` (``wavelength``,
``group``) and per sensor ``<name>_irradiance`` (``wavelength``, ``y``, ``x``: irradiance per cell
over the incident irradiance; ``<name>_irradiance_map`` when that name is taken, as for a sensor
named ``ground``); a plane map gives ``<name>_irradiance`` (downward), ``<name>_irradiance_up``
and ``<name>_irradiance_direct`` (downward sunlight that met nothing) across its plane; every
map, quantum and line sensor also has ``<name>_irradiance_direct`` and ``<name>_irradiance_diffuse``
(all but uncollided sunlight); maps on another grid than the first get dims ``<name>_y``, ``<name>_x``. Each has ``<name>_stderr``, the Monte Carlo standard error from
independent photon blocks. With an incident PPFD or spectrum (``[illumination] ppfd``,
``spectrum``) there are also ``ground_ppfd``, ``ground_ppfd_direct``, ``<map>_ppfd`` (and a plane
map's ``<name>_ppfd_direct``) in umol m-2 s-1, and ``incident_ppfd``.
"""

from __future__ import annotations

import datetime
import json
import math

import numpy as np
import xarray as xr

from .. import __version__
from ..trace import kernels as K

SCALARS = (("canopy_absorption", K.T_CANOPY, "absorbed by the canopy"),
           ("ground_absorption", K.T_GROUND, "absorbed by the ground"),
           ("canopy_reflectance", K.T_REFLECT, "leaving the scene upward (scene albedo)"),
           ("ground_irradiance", K.T_GIRR, "reaching the ground, all orders"),
           ("ground_irradiance_direct", K.T_GDIR, "sunlight reaching the ground uncollided"),
           ("truncated", K.T_TRUNC, "stopped by a limit: the scattering order (max_order) or the "
                                    "wall-crossing limit of stuck photons (attribute rays_stuck_photons)"))


RESERVED = {n for n, _, _ in SCALARS} | {"absorption_profile", "absorption_by_group", "ground_ppfd",
                                         "ground_ppfd_direct", "incident_ppfd", "transmitted_par",
                                         "ground_par_diffuse_share"}


def sensor_variable(sensor: str, quantity: str) -> str:
    """``<sensor>_<quantity>``, or ``<sensor>_<quantity>_map`` when that name is one of the
    scene-wide variables (a ground_map sensor named ``ground`` gives ``ground_irradiance_map``,
    since ``ground_irradiance`` is the plot-mean over wavelength)."""
    name = f"{sensor}_{quantity}"
    return f"{name}_map" if name in RESERVED else name


def il_par(scene) -> bool:
    return bool(getattr(scene.illumination, "par_units", False))


def _map_dims(maps) -> list[tuple[str, str]]:
    """(y, x) dimension names per map: ``("y", "x")`` for the first map's grid and the maps on
    it, ``("<name>_y", "<name>_x")`` for the first map of any other grid and those sharing it."""
    grids, out = {}, []
    for m in maps:
        key = (m.cell, m.nx, m.ny)
        grids.setdefault(key, ("y", "x") if not grids else (f"{m.name}_y", f"{m.name}_x"))
        out.append(grids[key])
    return out


def _direct_block(m) -> int:
    """Index of a map's direct (uncollided sunlight) block (see ``Layout.map_view``)."""
    return 2 if m.kind == "plane_map" else 1


def _element_fractions(sensor, plot) -> np.ndarray:
    """Each quantum/line sensor element's area as a share of the plot."""
    area = np.array([math.pi * e[7] ** 2 if e[7] > 0 else 4 * e[5] * e[6] for e in sensor.elements()])
    return area / (plot[0] * plot[1])


def block_statistics(totals, fn):
    """Mean and standard error of a linear function ``fn`` of the tally row, from the blocks."""
    return totals.stats(fn)


def _weighted(totals, view, q):
    """Mean and standard error of ``sum_b tally_b q_b`` from the block sums (bands of one run
    are correlated, so the error comes from the weighted block sums, not the band errors)."""
    return block_statistics(totals, lambda v: view(v) @ q)


def _add_ppfd(scene, plan, totals, lay, data, put):
    """PPFD (umol m-2 s-1) of the ground and of the downward maps, from the incident photon flux
    per band."""
    q = scene.illumination.band_ppfd(scene.wavelengths, scene.spectral.widths)
    unit = "umol m-2 s-1"
    m, s = _weighted(totals, lambda v: lay.view(v, K.T_GIRR), q)
    put("ground_ppfd", (), m, s, "PPFD reaching the ground (400-700 nm)", unit)
    m, s = _weighted(totals, lambda v: lay.view(v, K.T_GDIR), q)
    put("ground_ppfd_direct", (), m, s, "PPFD of sunlight reaching the ground uncollided", unit)
    area = scene.plot.size[0] * scene.plot.size[1]
    for k, (mp, yx) in enumerate(zip(plan.maps, _map_dims(plan.maps))):
        frac = mp.cell * mp.cell / area
        for blk, qname in ((0, "ppfd"), (_direct_block(mp), "ppfd_direct")):
            m, s = _weighted(totals, lambda v, k=k, blk=blk: lay.map_view(v, k, blk), q)
            put(sensor_variable(mp.name, qname), yx, m / frac, s / frac,
                f"PPFD per cell ({'ground' if mp.kind == 'ground_map' else f'plane at {mp.height:g} m'})", unit)
    for k, ps in enumerate(lay.points):
        frac = _element_fractions(ps, scene.plot.size)
        for direct, qname in ((False, "ppfd"), (True, "ppfd_direct")):
            m, s = _weighted(totals, lambda v, k=k, d=direct: lay.point_view(v, k, d), q)
            dims = () if ps.kind == "quantum" else (f"{ps.name}_position",)
            m, s = m / frac, s / frac
            if ps.kind == "quantum":
                m, s = m[0], s[0]
            put(sensor_variable(ps.name, qname), dims, m, s, f"PPFD on the {ps.kind} sensor '{ps.name}'", unit)
    m, s = _weighted(totals, lambda v: lay.view(v, K.T_PROFILE), q)
    put("absorption_profile_par", ("height",), m / q.sum(), s / q.sum(),
        "share of the incident PAR absorbed by leaves in each height layer", "1")
    _add_par_statistics(scene, data, put, q.sum())
    data["incident_ppfd"] = ((), float(q.sum()), {"units": unit, "long_name": "incident PPFD (400-700 nm)"})


QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)
"""Quantiles of the PAR distribution over a map's cells or a line's sensors."""


def _add_par_statistics(scene, data, put, incident):
    """``transmitted_par`` (ground PPFD / incident), and per map or line sensor the spatial
    coefficient of variation of PAR (``<name>_par_cv``, with ``<name>_par_cv_noise``, the part
    the Monte Carlo noise of the cells alone would give), ``<name>_sunfleck_fraction``: the
    share of cells or sensors receiving more than each of the sensor's ``thresholds`` (shares
    of the incident PAR), and ``<name>_par_distribution``: the :data:`QUANTILES` of PAR over
    the cells or sensors (shares of the incident PAR)."""
    m, s = data["ground_ppfd"][1], data["ground_ppfd_stderr"][1]
    put("transmitted_par", (), m / incident, s / incident, "PAR reaching the ground over the incident PAR", "1")
    d = data["ground_ppfd_direct"][1]
    share = 1.0 - d / m if m > 0 else float("nan")
    data["ground_par_diffuse_share"] = ((), share, {"units": "1", "long_name": "share of the PAR reaching the "
                                                    "ground that is not uncollided sunlight"})
    sd = data["ground_ppfd_direct_stderr"][1]
    data["ground_par_diffuse_share_stderr"] = ((), float(np.hypot(sd / m, d * s / m ** 2)) if m > 0 else float("nan"),
                                               {"units": "1", "long_name": "standard error (first order, "
                                                "treating direct and total as independent: an upper bound)"})
    for sensor in scene.sensors:
        if sensor.kind not in ("ground_map", "plane_map", "line"):
            continue
        name = sensor_variable(sensor.name, "ppfd")
        if name not in data:
            continue
        vals = np.asarray(data[name][1])
        se = np.asarray(data[f"{name}_stderr"][1])
        frac = vals / incident
        mean = float(frac.mean())
        cv = float(frac.std() / mean) if mean > 0 else float("nan")
        noise = float(np.sqrt(np.mean((se / incident) ** 2)) / mean) if mean > 0 else float("nan")
        data[f"{sensor.name}_par_cv"] = ((), cv, {"units": "1", "long_name": "spatial coefficient of variation "
                                                 "of PAR over the sensor's cells (Monte Carlo noise included)"})
        nan = {"units": "1", "long_name": "not estimated (a statistic of the whole map, not a tally)"}
        data[f"{sensor.name}_par_cv_stderr"] = ((), float("nan"), nan)
        data[f"{sensor.name}_par_cv_noise"] = ((), noise, {"units": "1", "long_name":
                                                          "coefficient of variation the cells' Monte Carlo noise alone gives"})
        dim = f"{sensor.name}_threshold"
        th = np.array(sensor.thresholds)
        data[f"{sensor.name}_sunfleck_fraction"] = (dim, np.array([(frac > t).mean() for t in th]),
                                                    {"units": "1", "long_name": "share of cells above each share of "
                                                     "the incident PAR"})
        data[f"{sensor.name}_sunfleck_fraction_stderr"] = (dim, np.full(th.size, np.nan), nan)
        data[dim] = (dim, th, {"units": "1", "long_name": "share of incident PAR"})
        qdim = f"{sensor.name}_quantile"
        data[f"{sensor.name}_par_distribution"] = (qdim, np.quantile(frac, QUANTILES), {
            "units": "1", "long_name": "quantiles of PAR over the cells (shares of the incident PAR; "
                                       "Monte Carlo noise widens them)"})
        data[f"{sensor.name}_par_distribution_stderr"] = (qdim, np.full(len(QUANTILES), np.nan), nan)
        data[qdim] = (qdim, np.array(QUANTILES), {"units": "1", "long_name": "quantile"})


def trace_dataset(scene, geo, plan, totals, seed: int) -> xr.Dataset:
    """Assemble the Dataset from the engine's block sums."""
    lay = plan.layout
    mean = totals.mean()
    se = totals.stderr()
    lam = plan.wavelengths
    unit = "1 (fraction of incident horizontal irradiance)"
    data = {}

    def put(name, dims, m, s, desc, coords_unit=unit):  # noqa: E306
        data[name] = (dims, m, {"units": coords_unit, "long_name": desc})
        data[f"{name}_stderr"] = (dims, s, {"units": coords_unit,
                                            "long_name": f"Monte Carlo standard error of {name}"})

    for name, which, desc in SCALARS:
        put(name, ("wavelength",), lay.view(mean, which), lay.view(se, which), f"fraction {desc}")
    put("absorption_profile", ("wavelength", "height"), lay.view(mean, K.T_PROFILE).T,
        lay.view(se, K.T_PROFILE).T, "fraction absorbed by leaves in each height layer")
    ng = len(geo.group_names)
    put("absorption_by_group", ("wavelength", "group"), lay.view(mean, K.T_GROUPS)[:ng].T,
        lay.view(se, K.T_GROUPS)[:ng].T, "fraction absorbed by each canopy group")
    coords = {"wavelength": ("wavelength", lam, {"units": "nm", "long_name": "band centre"}),
              "height": ("height", (np.arange(lay.nlayers) + 0.5) * plan.layer_dz,
                         {"units": "m", "long_name": "layer centre height"}),
              "group": ("group", np.array(geo.group_names if ng else [], dtype=object))}
    for k, (m, (dy, dx)) in enumerate(zip(plan.maps, _map_dims(plan.maps))):
        cell_frac = (m.cell * m.cell) / (scene.plot.size[0] * scene.plot.size[1])
        parts = [(0, "irradiance", "downward" if m.kind == "plane_map" else "reaching")]
        if m.kind == "plane_map":
            parts += [(1, "irradiance_up", "upward"), (2, "irradiance_direct", "downward uncollided sunlight")]
        else:
            parts += [(1, "irradiance_direct", "of uncollided sunlight reaching")]
        for block, q, word in parts:
            mm = np.moveaxis(lay.map_view(mean, k, block), -1, 0) / cell_frac
            ss = np.moveaxis(lay.map_view(se, k, block), -1, 0) / cell_frac
            where = "ground cell" if m.kind == "ground_map" else f"cell of the plane at {m.height:g} m"
            put(sensor_variable(m.name, q), ("wavelength", dy, dx), mm, ss,
                f"irradiance {word} each {m.cell:g} m {where} over the incident irradiance")
        dblk = _direct_block(m)
        md, sd = block_statistics(totals, lambda v, k=k, dblk=dblk: lay.map_view(v, k, 0) - lay.map_view(v, k, dblk))
        put(sensor_variable(m.name, "irradiance_diffuse"), ("wavelength", dy, dx), np.moveaxis(md, -1, 0) / cell_frac,
            np.moveaxis(sd, -1, 0) / cell_frac, "downward irradiance other than uncollided sunlight (sky and "
            "scattered light) per cell over the incident irradiance")
        coords[dx] = (dx, (np.arange(m.nx) + 0.5) * m.cell, {"units": "m", "long_name": "cell centre x (east)"})
        coords[dy] = (dy, (np.arange(m.ny) + 0.5) * m.cell, {"units": "m", "long_name": "cell centre y (north)"})
    for k, ps in enumerate(lay.points):
        frac = _element_fractions(ps, scene.plot.size)
        for direct, q in ((False, "irradiance"), (True, "irradiance_direct")):
            m = lay.point_view(mean, k, direct) / frac[:, None]
            s = lay.point_view(se, k, direct) / frac[:, None]
            what = "downward uncollided sunlight" if direct else "downward irradiance"
            if not direct:   # the diffuse part: total minus direct, its error from the blocks
                md, sd = block_statistics(totals, lambda v, k=k: lay.point_view(v, k, False) - lay.point_view(v, k, True))
                dims_p = ("wavelength",) if ps.kind == "quantum" else ("wavelength", f"{ps.name}_position")
                mdv, sdv = md / frac[:, None], sd / frac[:, None]
                put(sensor_variable(ps.name, "irradiance_diffuse"), dims_p, mdv[0] if ps.kind == "quantum" else mdv.T,
                    sdv[0] if ps.kind == "quantum" else sdv.T, "downward irradiance other than uncollided sunlight")
            if ps.kind == "quantum":
                put(sensor_variable(ps.name, q), ("wavelength",), m[0], s[0],
                    f"{what} on the quantum sensor at ({ps.x:g}, {ps.y:g}, {ps.height:g}) m over the incident")
            else:
                dim = f"{ps.name}_position"
                coords[dim] = (dim, (np.arange(ps.count) + 0.5) * ps.length / ps.count,
                               {"units": "m", "long_name": "distance of each sensor along the line"})
                put(sensor_variable(ps.name, q), ("wavelength", dim), m.T, s.T,
                    f"{what} on each sensor of the line at {ps.height:g} m over the incident")
    if il_par(scene):
        _add_ppfd(scene, plan, totals, lay, data, put)
    if scene.spectral.widths is not None:
        coords["band_width"] = ("wavelength", scene.spectral.widths, {"units": "nm"})
    attrs = scene_attrs(scene, geo, plan, seed, totals)
    return xr.Dataset(data, coords=coords, attrs=attrs)


def scene_attrs(scene, geo, plan, seed: int, totals=None) -> dict:
    """Provenance and run attributes of a result; ``totals``: the sun/sky pass (``None`` when
    the scene traced no sunlight, ``simulation.photons = 0``)."""
    from ..trace.embree_lib import isa_label, resolve_isa

    il = scene.illumination
    attrs = {
        "title": f"canopyrt result for scene {scene.name}",
        "scene": scene.name,
        "scene_source": scene.source or "",
        "scene_sha256": scene.sha256,
        "photons": int(totals.photons) if totals is not None else 0,
        "seed": int(seed),
        "canopyrt_version": __version__,
        "effects": "; ".join(plan.effects),
        "sun_zenith_deg": il.sun_zenith,
        "sun_azimuth_deg": il.sun_azimuth,
        "diffuse_fraction": il.diffuse_fraction,
        "sky": il.sky,
        "sun_from": (f"time {il.time}, latitude {il.latitude:g}, longitude {il.longitude:g} (NREL SPA via pvlib)"
                     if il.time else "sun_zenith and sun_azimuth given"),
        "plot_size_m": list(scene.plot.size),
        "lai": geo.lai(),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "scene_config": json.dumps(scene.config, sort_keys=True),
        "embree_isa": isa_label(resolve_isa(scene.simulation.embree_isa)),
    }
    if totals is not None:
        attrs.update({
            "elapsed_s": float(totals.elapsed),
            "threads": int(totals.threads),
            "stat_blocks": int(totals.blocks.shape[0]),
        })
        for k, v in totals.counters.items():
            attrs[f"rays_{k}"] = int(v)
    return attrs


def add_hemispherical(ds: xr.Dataset, sensor, gap: np.ndarray, n: np.ndarray) -> None:
    """Add a hemispherical sensor's ``<name>_gap_fraction`` (over ``<name>_ring``, binomial
    standard error) and ``<name>_lai_effective`` (Miller's integral) to ``ds`` in place."""
    from ..sensors.hemispherical import miller_lai

    rings = np.asarray(sensor.rings, dtype=np.float64)
    dim = f"{sensor.name}_ring"
    se = np.sqrt(gap * (1.0 - gap) / n)
    ds.coords[dim] = (dim, rings.mean(axis=1), {"units": "degree", "long_name": "ring centre view zenith"})
    ds.coords[f"{dim}_from"] = (dim, rings[:, 0], {"units": "degree"})
    ds.coords[f"{dim}_to"] = (dim, rings[:, 1], {"units": "degree"})
    ds[f"{sensor.name}_gap_fraction"] = (dim, gap, {
        "units": "1", "long_name": f"gap fraction per view-zenith ring seen from ({sensor.x:g}, {sensor.y:g}, "
                                    f"{sensor.height:g}) m", "rays_per_ring": int(n[0])})
    ds[f"{sensor.name}_gap_fraction_stderr"] = (dim, se, {"units": "1", "long_name": "binomial standard error"})
    lai, lai_se = miller_lai(gap, rings, se)
    ds[f"{sensor.name}_lai_effective"] = ((), lai, {"units": "m2 m-2", "long_name":
                                                      "effective LAI by Miller's integral over the rings"})
    ds[f"{sensor.name}_lai_effective_stderr"] = ((), lai_se, {"units": "m2 m-2"})
