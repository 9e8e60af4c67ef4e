"""The result contract of :func:`canopyrt.run`: tallies as a labelled :class:`xarray.Dataset`.

Data variables (fractions of the incident horizontal irradiance, per ``wavelength`` in nm):
``canopy_absorption``, ``ground_absorption``, ``canopy_reflectance`` (everything leaving the top),
``ground_irradiance`` (all light reaching the ground), ``ground_irradiance_direct`` (sunlight
reaching it uncollided), ``truncated`` (weight stopped by ``max_order``), ``absorption_profile``
(``wavelength``, ``height``: absorbed per layer), ``absorption_by_group`` (``wavelength``,
``group``) and per sensor ``<name>_irradiance`` (``wavelength``, ``y``, ``x``: irradiance per cell
over the incident irradiance; every variable of a sensor named like the first word of a
scene-wide variable, such as ``ground``, ends in ``_map``: :func:`canopyrt.sensors.base.variable_name`); a plane map gives ``<name>_irradiance`` (downward), ``<name>_irradiance_up``
and ``<name>_irradiance_direct`` (downward sunlight that met nothing) across its plane; every
map, quantum and line sensor also has ``<name>_irradiance_direct`` and ``<name>_irradiance_diffuse``
(all but uncollided sunlight); maps on another grid than the first get dims ``<name>_y``, ``<name>_x``. Each has ``<name>_stderr``, the Monte Carlo standard error from
independent photon blocks. With an incident PPFD or spectrum (``[illumination] ppfd``,
``spectrum``) there are also ``ground_ppfd``, ``ground_ppfd_direct``, ``<map>_ppfd`` (and a plane
map's ``<name>_ppfd_direct``) in umol m-2 s-1, and ``incident_ppfd``. Split by leaf or triangle
(``simulation.absorption_by``): ``absorption_by_element`` (``wavelength``, ``element``),
``sunlit_fraction`` (``element``) and, in PPFD, ``absorbed_ppfd`` (umol m-2 s-1 of leaf area).
"""

from __future__ import annotations

import datetime
import json

import numpy as np
import xarray as xr

from .. import __version__
from . import cf
SCALARS = (("canopy_absorption", "absorbed by the canopy"),
           ("ground_absorption", "absorbed by the ground"),
           ("canopy_reflectance", "leaving the scene upward (scene albedo)"),
           ("ground_irradiance", "reaching the ground, all orders"),
           ("ground_irradiance_direct", "sunlight reaching the ground uncollided"),
           ("truncated", "stopped by a limit: the scattering order (max_order) or the "
                                    "wall-crossing limit of stuck photons (attribute rays_stuck_photons)"))


RESERVED = {n for n, _ in SCALARS} | {"absorption_profile", "absorption_by_group", "absorption_by_placement",
                                         "absorption_by_element", "sunlit_fraction", "absorbed_ppfd",
                                         "ground_ppfd",
                                         "ground_ppfd_direct", "incident_ppfd", "transmitted_par",
                                         "ground_par_diffuse_share"}


def sensor_variable(sensor: str, quantity: str) -> str:
    """The naming rule of sensor variables (:func:`canopyrt.sensors.base.variable_name`)."""
    from ..sensors.base import variable_name
    return variable_name(sensor, quantity)


def il_par(scene) -> bool:
    return bool(getattr(scene.illumination, "par_units", False))


def block_statistics(totals, fn):
    """Mean and standard error of a linear function ``fn`` of the tally row, from the blocks."""
    return totals.stats(fn)


PPFD_UNIT = "umol m-2 s-1"
FRACTION_UNIT = None
"""The default of :meth:`Assembly.put`: dimensionless, a fraction of the incident horizontal
irradiance (units ``"1"``, the meaning in ``comment``)."""


class Assembly:
    """What a sensor's ``variables(res)`` and ``ppfd_variables(res, q)`` see of a result being
    assembled: the ``scene``, the tally ``layout`` with the per-photon ``mean`` and standard
    error ``se`` of every entry, block statistics of linear functions of the row (``stats``,
    ``weighted``), and the ``data`` and ``coords`` the Dataset is made of (``put`` adds a
    variable with its standard error)."""

    PPFD_UNIT = PPFD_UNIT

    def __init__(self, scene, plan, totals):
        self.scene = scene
        self.plan = plan
        self.layout = plan.layout
        self.totals = totals
        self.mean = totals.mean()
        self.se = totals.stderr()
        self.plot_area = scene.plot.size[0] * scene.plot.size[1]
        self.data: dict = {}
        self.coords: dict = {}
        self._grids = self._grid_dims(scene.sensors)

    def put(self, name, dims, m, s, desc, unit=FRACTION_UNIT):
        """Variable ``name`` (dims, mean ``m``) and ``name_stderr`` (``s``); ``unit`` a CF unit,
        by default a fraction of the incident horizontal irradiance."""
        attrs = {"units": unit} if unit is not None else {"units": "1", "comment": cf.FRACTION}
        self.data[name] = (dims, m, {**attrs, "long_name": desc})
        self.data[f"{name}_stderr"] = (dims, s, {**attrs, "long_name": f"Monte Carlo standard error of {name}"})

    def stats(self, fn):
        """Mean and standard error of a linear function ``fn`` of the tally row, from the blocks."""
        return block_statistics(self.totals, fn)

    def weighted(self, view, q):
        """Mean and standard error of ``sum_b view_b q_b`` from the block sums (bands of one run
        are correlated, so the error comes from the weighted block sums, not the band errors)."""
        return self.stats(lambda v: view(v) @ q)

    @staticmethod
    def var(sensor: str, quantity: str) -> str:
        return sensor_variable(sensor, quantity)

    def grid_dims(self, sensor) -> tuple[str, str]:
        """(y, x) dimension names of a grid sensor: ``("y", "x")`` for the first grid of the scene
        and the sensors on the same grid, ``("<name>_y", "<name>_x")`` for the first sensor of
        any other grid and those sharing it."""
        return self._grids[sensor.name]

    @staticmethod
    def _grid_dims(sensors) -> dict:
        grids, out = {}, {}
        for m in sensors:
            key = m.grid
            if key is None:
                continue
            grids.setdefault(key, ("y", "x") if not grids else (f"{m.name}_y", f"{m.name}_x"))
            out[m.name] = grids[key]
        return out


def _add_ppfd(res):
    """PPFD (umol m-2 s-1) of the ground and of every sensor's cells, from the incident photon
    flux per band."""
    scene, lay = res.scene, res.layout
    q = scene.illumination.band_ppfd(scene.wavelengths, scene.spectral.widths)
    m, s = res.weighted(lambda v: lay.view(v, "ground_irradiance"), q)
    res.put("ground_ppfd", (), m, s, "PPFD reaching the ground (400-700 nm)", PPFD_UNIT)
    m, s = res.weighted(lambda v: lay.view(v, "ground_irradiance_direct"), q)
    res.put("ground_ppfd_direct", (), m, s, "PPFD of sunlight reaching the ground uncollided", PPFD_UNIT)
    for sensor in scene.sensors:
        sensor.ppfd_variables(res, q)
    m, s = res.weighted(lambda v: lay.view(v, "absorption_profile"), q)
    res.put("absorption_profile_par", ("height",), m / q.sum(), s / q.sum(),
            "share of the incident PAR absorbed by leaves in each height layer", "1")
    _add_par_statistics(scene, res.data, q.sum())
    res.data["incident_ppfd"] = ((), float(q.sum()), {"units": PPFD_UNIT, "long_name": "incident PPFD (400-700 nm)"})


QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)
"""Quantiles of the PAR distribution over a map's cells or a line's sensors."""


def _add_par_statistics(scene, data, incident):
    """``transmitted_par`` (ground PPFD / incident), and per map or line sensor the spatial
    coefficient of variation of PAR (``<name>_par_cv``, with ``<name>_par_cv_noise``, the part
    the Monte Carlo noise of the cells alone would give), ``<name>_sunfleck_fraction``: the
    share of cells or sensors receiving more than each of the sensor's ``thresholds`` (shares
    of the incident PAR), and ``<name>_par_distribution``: the :data:`QUANTILES` of PAR over
    the cells or sensors (shares of the incident PAR)."""
    m, s = data["ground_ppfd"][1], data["ground_ppfd_stderr"][1]
    data["transmitted_par"] = ((), m / incident, {"units": "1", "long_name": "PAR reaching the ground over the incident PAR"})
    data["transmitted_par_stderr"] = ((), s / incident, {"units": "1", "long_name": "Monte Carlo standard error of transmitted_par"})
    d = data["ground_ppfd_direct"][1]
    share = 1.0 - d / m if m > 0 else float("nan")
    data["ground_par_diffuse_share"] = ((), share, {"units": "1", "long_name": "share of the PAR reaching the "
                                                    "ground that is not uncollided sunlight"})
    sd = data["ground_ppfd_direct_stderr"][1]
    data["ground_par_diffuse_share_stderr"] = ((), float(np.hypot(sd / m, d * s / m ** 2)) if m > 0 else float("nan"),
                                               {"units": "1", "long_name": "standard error (first order, "
                                                "treating direct and total as independent: an upper bound)"})
    for sensor in scene.sensors:
        if not sensor.par_statistics:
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
        data[sensor.var("par_cv")] = ((), cv, {"units": "1", "long_name": "spatial coefficient of variation "
                                                 "of PAR over the sensor's cells (Monte Carlo noise included)"})
        nan = {"units": "1", "long_name": "not estimated (a statistic of the whole map, not a tally)"}
        data[sensor.var("par_cv") + "_stderr"] = ((), float("nan"), nan)
        data[sensor.var("par_cv_noise")] = ((), noise, {"units": "1", "long_name":
                                                          "coefficient of variation the cells' Monte Carlo noise alone gives"})
        dim = f"{sensor.name}_threshold"
        th = np.array(sensor.thresholds)
        data[sensor.var("sunfleck_fraction")] = (dim, np.array([(frac > t).mean() for t in th]),
                                                    {"units": "1", "long_name": "share of cells above each share of "
                                                     "the incident PAR"})
        data[sensor.var("sunfleck_fraction") + "_stderr"] = (dim, np.full(th.size, np.nan), nan)
        data[dim] = (dim, th, {"units": "1", "long_name": "share of incident PAR"})
        qdim = f"{sensor.name}_quantile"
        data[sensor.var("par_distribution")] = (qdim, np.quantile(frac, QUANTILES), {
            "units": "1", "long_name": "quantiles of PAR over the cells (shares of the incident PAR; "
                                       "Monte Carlo noise widens them)"})
        data[sensor.var("par_distribution") + "_stderr"] = (qdim, np.full(len(QUANTILES), np.nan), nan)
        data[qdim] = (qdim, np.array(QUANTILES), {"units": "1", "long_name": "quantile"})


def _placements(res, geo, lay, mean, se) -> None:
    """``absorption_by_placement`` (``wavelength``, ``placement``): each placed tree's absorbed
    fraction, with the placements' ids, entries, positions, scales and leaf areas as coordinates
    (``simulation.absorption_by = "placement"``)."""
    ids, entry, xyz, scale, area = [], [], [], [], []
    for t in geo.templates:
        p = t.placements
        ids.append(p.ids)
        entry += [t.name] * len(p)
        xyz.append(p.xyz)
        scale.append(p.scale)
        area.append(t.mesh.leaf_area() * p.scale ** 2)
    xyz = np.concatenate(xyz)
    res.put("absorption_by_placement", ("wavelength", "placement"), lay.view(mean, "absorption_by_placement").T,
            lay.view(se, "absorption_by_placement").T, "fraction absorbed by each placed tree (all its "
            "periodic copies; leaves and wood)")
    res.coords.update({
        "placement": ("placement", np.arange(xyz.shape[0]), {"long_name": "placed tree, in the order of the "
                      "instances entries and of their placements tables"}),
        "placement_id": ("placement", np.concatenate(ids), {"long_name": "the tree's id in its placements table"}),
        "placement_entry": ("placement", np.array(entry, dtype=object), {"long_name": "the instances entry"}),
        "placement_x": ("placement", xyz[:, 0], {"units": "m", "long_name": "the tree's x"}),
        "placement_y": ("placement", xyz[:, 1], {"units": "m", "long_name": "the tree's y"}),
        "placement_z": ("placement", xyz[:, 2], {"units": "m", "long_name": "the tree's base height"}),
        "placement_scale": ("placement", np.concatenate(scale), {"units": "1", "long_name": "the tree's scale"}),
        "placement_leaf_area": ("placement", np.concatenate(area), {"units": "m2", "long_name":
                                "the tree's one-sided leaf area"}),
    })


def _elements(res, sums, table) -> None:
    """``absorption_by_element`` (``wavelength``, ``element``): each leaf's (or triangle's)
    absorbed fraction, and ``sunlit_fraction`` (``element``): the share of its area the sun's
    beam reaches uncollided (the uncollided sunlight it intercepts over what it would intercept
    unshaded), with the elements' areas, centres and sources as coordinates
    (``simulation.absorption_by = "leaf"`` or ``"triangle"``)."""
    m, s, dm, ds = sums.stats()
    res.put("absorption_by_element", ("wavelength", "element"), m.T, s.T,
            f"fraction absorbed by each {table.by} (sums per {table.by}, atom by atom)")
    with np.errstate(divide="ignore", invalid="ignore"):
        beam = table.beam
        lit = np.where(beam > 0, dm / beam, np.nan)
        lit_se = np.where(beam > 0, ds / beam, np.nan)
    res.put("sunlit_fraction", ("element",), lit, lit_se, f"share of the {table.by}'s area in uncollided sunlight "
            "(the uncollided sunlight it intercepts over what it would intercept unshaded; NaN: edge-on, or no sun)",
            "1")
    if sums.weights is not None:
        wm, ws = sums.weighted_stats()
        with np.errstate(divide="ignore", invalid="ignore"):
            per_area = np.where(table.area > 0, res.plot_area / table.area, np.nan)
        res.put("absorbed_ppfd", ("element",), wm * per_area, ws * per_area,
                f"PAR photons absorbed by each {table.by} per unit of its one-sided area (400-700 nm)", PPFD_UNIT)
    res.coords.update({
        "element": ("element", np.arange(table.count), {"long_name": f"{table.by}: the plot's own, then each placed "
                    "template's, placement by placement", "element_kind": table.by}),
        "element_leaf": ("element", table.leaf, {"long_name": "index of the leaf in the plot or in its template "
                         "(-1: not a leaf)"}),
        "element_face": ("element", table.face, {"long_name": "index of its (first) input triangle in its canopy "
                         "entry: for a mesh its triangle in the file (polygons split in file order), else in the "
                         "entry's generated triangles (a template's, for placed trees)"}),
        "element_entry": ("element", np.array([table.entries[i] if i >= 0 else "" for i in table.entry], dtype=object),
                          {"long_name": "the canopy entry it belongs to"}),
        "element_group": ("element", table.group, {"long_name": "index of its canopy group (coordinate group)"}),
        "element_placement": ("element", table.placement, {"long_name": "id of the placed tree it is on (-1: the "
                              "plot's own canopy)"}),
        "element_area": ("element", table.area, {"units": "m2", "long_name": "one-sided area"}),
        "element_beam_unshaded": ("element", table.beam, {"units": "1", "long_name": "share of the incident "
                                  "horizontal irradiance it would intercept of the sun's beam if nothing shaded it "
                                  "(the reference of sunlit_fraction)"}),
        "element_x": ("element", table.centre[:, 0], {"units": "m", "long_name": "centre x (in the plot)"}),
        "element_y": ("element", table.centre[:, 1], {"units": "m", "long_name": "centre y (in the plot)"}),
        "element_z": ("element", table.centre[:, 2], {"units": "m", "long_name": "centre height"}),
    })


def trace_dataset(scene, geo, plan, totals, seed: int) -> xr.Dataset:
    """Assemble the Dataset from the engine's block sums: the engine's tallies, then every
    sensor's variables (and PPFD with an incident PPFD or spectrum)."""
    res = Assembly(scene, plan, totals)
    lay, mean, se = res.layout, res.mean, res.se
    for name, desc in SCALARS:
        res.put(name, ("wavelength",), lay.view(mean, name), lay.view(se, name), f"fraction {desc}")
    res.put("absorption_profile", ("wavelength", "height"), lay.view(mean, "absorption_profile").T,
            lay.view(se, "absorption_profile").T, "fraction absorbed by leaves in each height layer")
    ng = len(geo.group_names)
    res.put("absorption_by_group", ("wavelength", "group"), lay.view(mean, "absorption_by_group")[:ng].T,
            lay.view(se, "absorption_by_group")[:ng].T, "fraction absorbed by each canopy group")
    res.coords.update({
        "wavelength": ("wavelength", plan.wavelengths, {**cf.WAVELENGTH, "long_name": "band centre"}),
        "height": ("height", (np.arange(lay.nlayers) + 0.5) * plan.layer_dz,
                   {"units": "m", "long_name": "layer centre height", "standard_name": "height", "axis": "Z",
                    "positive": "up"}),
        "group": ("group", np.array(geo.group_names if ng else [], dtype=object),
                  {"long_name": "canopy group: a canopy entry (its trunks <entry>_trunks, a mesh's parts by group)"})})
    if getattr(lay, "nplacements", 0):
        _placements(res, geo, lay, mean, se)
    if getattr(totals, "elements", None) is not None:
        _elements(res, totals.elements, totals.element_table)
    for sensor in scene.sensors:
        sensor.variables(res)
    if il_par(scene):
        _add_ppfd(res)
    if scene.spectral.widths is not None:
        res.coords["band_width"] = ("wavelength", scene.spectral.widths, {"units": "nm", "long_name": "band width"})
    return cf.conform(xr.Dataset(res.data, coords=res.coords, attrs=scene_attrs(scene, geo, plan, seed, totals)))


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
        "effects": "; ".join(str(e) for e in plan.effects),
        "sun_zenith_deg": il.sun_zenith if il.given else float("nan"),
        "sun_azimuth_deg": il.sun_azimuth if il.given else float("nan"),
        "diffuse_fraction": il.diffuse_fraction,
        "sky": il.sky,
        "sun_from": (f"time {il.time}, latitude {il.latitude:g}, longitude {il.longitude:g} (NREL SPA via pvlib)"
                     if il.time else "sun_zenith and sun_azimuth given" if il.given
                     else "no illumination: the lidars are the only sources"),
        "plot_size_m": list(scene.plot.size),
        "plot_crs": scene.plot.crs or "",
        "plot_origin_m": list(scene.plot.origin),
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
