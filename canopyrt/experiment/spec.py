"""Experiment files: a base scene, named variants, sweeps, the photon budget, what to compare.

::

    scene = "../scenes/maple_stand.toml"      # or an inline [scene] table
    reference = "lambertian"
    compare = ["ground_irradiance", "canopy_absorption"]
    photons = 200_000                          # optional: overrides the scene's
    seed = 1                                   # optional

    [variants.fitted]
    materials.maple = { kind = "fitted", leaf = "maple" }

    [variants.lambertian]
    materials.maple = { kind = "matched_lambertian", leaf = "maple" }

    [sweep]
    "illumination.sun_zenith" = [0.0, 30.0, 60.0]

    [base]                                     # optional: changes for every case
    spectral = { bands = [550.0, 1064.0] }     # whole values: this replaces [spectral]
    "simulation.max_order" = 5

A variant's keys are key paths into the scene (``illumination.sun_zenith``,
``"canopy[0].lad"``, ``materials.maple``); a table with a ``kind`` (a material, a canopy entry,
a sensor) replaces what it overrides whole, other tables change key by key. Every case (variant x
sweep point) is validated as a scene before anything runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
from dataclasses import dataclass

from ..config import SceneError, load_scene
from ..config.scene import read_toml
from ..config.errors import closest, one_of
from ..config.reader import Node
from .keypath import assign, flatten, parse_path

RESULT_VARIABLES = ("canopy_absorption", "ground_absorption", "canopy_reflectance", "ground_irradiance",
                    "ground_irradiance_direct", "truncated", "absorption_profile", "absorption_by_group",
                    "absorption_by_placement", "absorption_by_element", "sunlit_fraction", "absorbed_ppfd", "ground_ppfd", "ground_ppfd_direct", "transmitted_par", "ground_par_diffuse_share",
                    "absorption_profile_par", "incident_ppfd")
SENSOR_SUFFIXES = ("_irradiance", "_irradiance_up", "_irradiance_direct", "_irradiance_diffuse",
                   "_irradiance_map", "_ppfd", "_ppfd_direct", "_par_cv", "_par_cv_noise", "_par_distribution",
                   "_sunfleck_fraction", "_gap_fraction", "_lai_effective",
                   "_brf", "_brf_single_canopy", "_brf_single_ground", "_brf_multiple",
                   "_energy", "_energy_by_hit", "_energy_by_order", "_multiple_share", "_outside_window",
                   "_waveform", "_waveform_delta", "_waveform_by_order", "_waveform_by_hit",
                   "_scan_waveform", "_scan_energy_by_hit", "_scan_multiple_share")


@dataclass
class Case:
    """One run: a variant at one sweep point, its scene, seed and cache key."""

    variant: str
    point: tuple          # sweep values, in axis order
    scene: object         # canopyrt.config.Scene
    seed: int
    photons: int

    @property
    def key(self) -> str:
        """Cache key: the resolved scene, the seed and the photon count."""
        from .. import __version__
        h = hashlib.sha256(f"{self.scene.sha256}:{self.seed}:{self.photons}:{__version__}".encode())
        return h.hexdigest()[:24]


@dataclass
class Experiment:
    name: str
    source: str | None
    base_dir: str
    base: dict
    reference: str
    compare: list
    variants: dict        # name -> {key path: value}
    sweep: dict           # key path -> list of values
    photons: int | None
    seed: int
    cases: list
    labels: dict = None   # named sweep axes: axis -> labels of its table values

    def coordinate(self, axis):
        """Coordinate values of a sweep axis (labels for a named axis of tables)."""
        if self.labels and axis in self.labels:
            return list(self.labels[axis])
        return list(self.sweep[axis])

    @property
    def axes(self) -> list[str]:
        return list(self.sweep)


def _case_seed(seed: int, variant_index: int, point_index: int) -> int:
    """Independent seeds per case, deterministic: a hash of (seed, variant, sweep point)."""
    h = hashlib.sha256(f"{seed}:{variant_index}:{point_index}".encode()).digest()
    return int.from_bytes(h[:7], "little")


def load_experiment(path_or_dict, base_dir: str | None = None, photons: int | None = None,
                    seed: int | None = None) -> Experiment:
    """Read and validate an experiment (TOML path or dict); every case's scene is loaded, so
    any mistake raises :class:`SceneError` before a photon is traced. ``photons``, ``seed``:
    override the file's (a smaller run of the same experiment; its cases get their own cache
    keys)."""
    source = None
    if isinstance(path_or_dict, dict):
        data = dict(path_or_dict)
        base = os.path.abspath(base_dir or os.getcwd())
    else:
        source = os.fspath(path_or_dict)
        data = read_toml(source, "experiment")
        base = os.path.dirname(os.path.abspath(source))
    if photons is not None:
        data["photons"] = int(photons)
    if seed is not None:
        data["seed"] = int(seed)
    try:
        return _parse(data, base, source)
    except SceneError as err:
        if source and not err.source:
            raise err.located(source) from None
        raise


def _parse(data, base, source):
    root = Node(data, "", base)
    root.allow("name", "scene", "reference", "compare", "photons", "seed", "target", "base", "variants",
               "sweep", context="an experiment")
    default = "experiment"
    if source:
        stem = os.path.splitext(os.path.basename(source))[0]
        default = os.path.basename(os.path.dirname(os.path.abspath(source))) if stem == "experiment" else stem
    name = root.str("name", default)
    if not root.has("scene"):
        root.require("scene", "a scene file path or an inline [scene] table")
    sc = root.raw("scene")
    if isinstance(sc, str):
        scene_path = root.path_value("scene", what="scene file")
        try:
            base_cfg = read_toml(scene_path, "scene")
        except SceneError as err:
            raise root.error("scene", f"{scene_path}: {err.reason}") from None
        scene_dir = os.path.dirname(scene_path)
    elif isinstance(sc, dict):
        base_cfg, scene_dir = sc, base
    else:
        raise root.error("scene", "must be a scene file path or a [scene] table")
    base_cfg = {k: v for k, v in base_cfg.items() if k != "variants"}
    bt = root.table("base", {})
    for key, value in bt.data.items():     # whole values at key paths, for every case
        try:
            parse_path(key)
        except ValueError as exc:
            raise bt.error(key, str(exc)) from None
        base_cfg = assign(base_cfg, key, value, "base")
    photons = root.int("photons", None, lo=1)
    seed = root.int("seed", 1, lo=0)
    if root.has("target"):    # every case's simulation.target: its photons are then the cap
        base_cfg = assign({"simulation": {}, **base_cfg}, "simulation.target", root.raw("target"), "target")
    vt = root.table("variants")
    if not vt.data:
        raise vt.error(None, "define at least two variants to compare, e.g. [variants.fitted] and [variants.lambertian]")
    variants = {}
    for vname, table in vt.data.items():
        if not isinstance(table, dict):
            raise vt.error(vname, "must be a table of key paths to change (may be empty: the base scene)")
        variants[vname] = flatten(table)
    reference = root.str("reference", hint=f"the variant to compare against: {one_of(list(variants))}")
    if reference not in variants:
        raise root.error("reference", f"{reference!r} is not a defined variant{closest(reference, variants)} "
                                      f"(variants: {one_of(list(variants))})")
    compare = root.raw("compare", ["canopy_absorption", "ground_irradiance", "canopy_reflectance"])
    if not isinstance(compare, list) or not all(isinstance(c, str) for c in compare) or not compare:
        raise root.error("compare", "must be a list of result variable names")
    for c in compare:
        if c not in RESULT_VARIABLES and not c.endswith(SENSOR_SUFFIXES):
            raise root.error("compare", f"unknown result variable {c!r}{closest(c, RESULT_VARIABLES)} "
                                        f"(variables: {', '.join(RESULT_VARIABLES)}, or a sensor's <name>_irradiance)")
    sweep = {}
    labels = {}
    st = root.table("sweep", {})
    for key, values in st.data.items():
        if isinstance(values, dict):      # a named axis of table values: {key, values, labels}
            ax = Node(values, st.key(key), base)
            ax.allow("key", "values", "labels", context="a named sweep axis")
            target = ax.str("key", hint="the key path the values go to, e.g. \"illumination\"")
            vals = ax.raw("values")
            if not isinstance(vals, list) or not vals or not all(isinstance(v, dict) for v in vals):
                raise ax.error("values", "must be a non-empty list of tables, each the keys to set")
            labs = ax.raw("labels", [f"{key}{i}" for i in range(len(vals))])
            if not isinstance(labs, list) or len(labs) != len(vals) or not all(isinstance(x, str) for x in labs):
                raise ax.error("labels", f"must be {len(vals)} strings, one per value")
            sweep[key] = [{f"{target}.{k}": v for k, v in flatten(t).items()} for t in vals]
            labels[key] = labs
            continue
        try:
            parse_path(key)
        except ValueError as exc:
            raise st.error(key, str(exc)) from None
        if not isinstance(values, list) or not values:
            raise st.error(key, "must be a non-empty list of values to sweep over")
        sweep[key] = values
    cases = []
    points = list(itertools.product(*sweep.values())) if sweep else [()]
    for vi, (vname, changes) in enumerate(variants.items()):
        for pi, point in enumerate(points):
            cfg = base_cfg
            for k, v in changes.items():
                cfg = assign(cfg, k, v, f"variants.{vname}")
            for k, v in zip(sweep, point):
                if k in labels:                       # a named axis: a table of key paths
                    for kk, vv in v.items():
                        cfg = assign(cfg, kk, vv, f"sweep.{k}")
                else:
                    cfg = assign(cfg, k, v, f"sweep.{k}")
            try:
                scene = load_scene(cfg, base_dir=scene_dir)
            except SceneError as err:
                pt = {k: (labels[k][sweep[k].index(v)] if k in labels else v) for k, v in zip(sweep, point)}
                where = f"variant {vname!r}" + (f" at {pt}" if sweep else "")
                raise SceneError(err.path, f"{err.reason} (in {where})") from None
            n = photons or scene.simulation.photons
            cases.append(Case(vname, tuple(point), scene, _case_seed(seed, vi, pi), int(n)))
    for c in compare:
        if c not in RESULT_VARIABLES:
            sensors = [s.name for s in cases[0].scene.sensors]
            if not any(c.startswith(f"{n}_") and c[len(n):] in SENSOR_SUFFIXES for n in sensors):
                raise root.error("compare", f"{c!r} is not a result of this scene: its sensors are "
                                            f"{', '.join(sensors) or 'none'}")
    return Experiment(name, os.path.abspath(source) if source else None, base, base_cfg, reference,
                      list(compare), variants, sweep, photons, seed, cases, labels)


def describe(exp: Experiment) -> str:
    return json.dumps({"variants": list(exp.variants), "sweep": exp.sweep}, default=str)
