"""The validated scene: :func:`load_scene` reads a TOML file or dict into a :class:`Scene`."""

from __future__ import annotations

import copy
import hashlib
import json
import os
import tomllib
from dataclasses import dataclass, field

import numpy as np

from .canopy import MaterialRef, parse_canopy, parse_material_ref
from .counts import MAX_COUNT
from .errors import SceneError, closest, one_of
from .materials import combine_sides, parse_material, resolve_twins
from .reader import Node
from .sensors import parse_sensor
from .spectral import Spectral, parse_spectral

SKIES = ("isotropic", "cie_overcast")
TOP_KEYS = ("name", "description", "plot", "spectral", "materials", "canopy", "ground",
            "illumination", "sensors", "simulation", "variants")


@dataclass(frozen=True)
class Plot:
    """The periodic plot ``[0, Lx] x [0, Ly]`` (metres); the ground is ``z = 0``.

    ``crs``: the coordinate reference system the plot lies in (an authority code or WKT, see
    :mod:`canopyrt.config.crs`; None: the scene's own frame), ``origin``: where the plot's
    corner ``(0, 0, 0)`` lies in it (easting, northing, elevation; m). They place exported
    points (LAS) on the Earth and change nothing in the tracing."""

    size: tuple[float, float]
    crs: str | None = None
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def area(self) -> float:
        return self.size[0] * self.size[1]


@dataclass(frozen=True)
class Illumination:
    """Sun zenith and azimuth (degrees; azimuth clockwise from north = +y, so 90 = east = +x),
    the diffuse share of the incident horizontal irradiance, and the sky radiance model."""

    sun_zenith: float
    sun_azimuth: float
    diffuse_fraction: float
    sky: str = "isotropic"
    time: str | None = None          # ISO 8601, when the position came from time and place
    latitude: float | None = None
    longitude: float | None = None
    ppfd: float | None = None        # incident PPFD, umol m-2 s-1 (400-700 nm, horizontal)
    spectrum: object = None          # None, "flat", or (wavelength nm, W m-2 nm-1) arrays
    spectrum_source: str | None = None
    given: bool = True               # False: no [illumination] (a scene traced by its lidars alone)

    @property
    def par_units(self) -> bool:
        """Whether results can be given in PPFD (an incident PPFD or spectrum was given)."""
        return self.ppfd is not None or isinstance(self.spectrum, tuple)

    def band_ppfd(self, centres, widths):
        """Incident photon flux per band, umol m-2 s-1 (see :mod:`canopyrt.spectra.par`)."""
        from ..spectra.par import band_photon_flux
        return band_photon_flux(centres, widths, self.spectrum, self.ppfd)

    def sun_direction(self) -> np.ndarray:
        """Unit vector of the direction sunlight travels (downward, ``z < 0``)."""
        t, p = np.radians(self.sun_zenith), np.radians(self.sun_azimuth)
        to_sun = np.array([np.sin(t) * np.sin(p), np.sin(t) * np.cos(p), np.cos(t)])
        return -to_sun


@dataclass(frozen=True)
class Simulation:
    """Photon count, seed, highest scattering order (``None``: no limit), batch size and the
    Russian roulette weight (a photon whose largest band weight falls below it survives with
    probability weight / roulette_weight, its weights raised to roulette_weight) and the
    instruction set of the Embree queries (:data:`EMBREE_ISAS`); ``target``: relative standard
    errors per output at which the run stops (:mod:`canopyrt.trace.targets`; ``photons`` is then
    the cap)."""

    photons: int = 1_000_000
    seed: int = 1
    max_order: int | None = None
    batch_size: int | None = None
    roulette_weight: float = 0.05
    embree_isa: str = "pinned"
    target: object = None            # a canopyrt.trace.targets.Targets: photons is then the cap
    absorption_by: str = "group"     # "placement": also each placed tree's absorption


ABSORPTION_BY = ("group", "placement", "leaf", "triangle")
"""``simulation.absorption_by``: what the absorbed light is split by beside the height layers:
``group`` (the default: each canopy group, ``absorption_by_group``), ``placement`` (also each
tree an ``instances`` entry places, ``absorption_by_placement``, with the placements' ids),
``leaf`` or ``triangle`` (also each generated leaf, or each input triangle, a mesh's as its file
numbers them: ``absorption_by_element``, with its area, sunlit share and, in PPFD units, its
absorbed PPFD per leaf area)."""


EMBREE_ISAS = ("pinned", "native", "sse2", "sse4.2", "avx", "avx2", "avx512")
"""``simulation.embree_isa``: the instruction set Embree's ray queries run on. ``pinned`` (the
default): one every x86-64 processor has, so results are bitwise equal on any machine;
``native``: the processor's widest (faster, but hit distances may differ in the last bit
between machines); or a set by name."""


@dataclass
class Scene:
    """A validated scene. Materials are resolved to the scene's bands.

    ``materials``: declared materials by name; ``canopy``: the entries in file order;
    ``ground``: the ground's material; ``source``: the file it came from (or ``None``);
    ``config``: the input as a plain dict (with file paths resolved); ``sha256``: hash of that
    dict plus the contents of every file it references; ``file_digests``: each referenced
    file's content hash.
    """

    plot: Plot
    spectral: Spectral
    materials: dict
    canopy: list
    ground: object
    illumination: Illumination
    sensors: list
    simulation: Simulation
    name: str = "scene"
    description: str = ""
    variant: str | None = None
    variants: tuple = ()
    source: str | None = None
    base_dir: str = "."
    config: dict = field(default_factory=dict)
    files: list = field(default_factory=list)
    file_digests: dict = field(default_factory=dict)   # path -> SHA-256 of its contents at load

    @property
    def wavelengths(self) -> np.ndarray:
        return self.spectral.wavelengths

    def material(self, ref: MaterialRef):
        """The two-sided material a canopy entry's reference stands for."""
        return combine_sides(self.materials[ref.front], self.materials[ref.back], ref.key)

    def inputs(self) -> dict:
        """``{real path: what it is}`` of the files this scene was read from: outputs never
        replace them (see :func:`canopyrt.results.output.prepare_output`)."""
        out = {os.path.realpath(f): "a file the scene reads" for f in self.files if f}
        if self.source:
            out[os.path.realpath(self.source)] = "the scene file"
        return out

    sha256: str = ""


REFERENCE_SPECTRA = {
    "astm_g173_global": "ASTM G173-03 global tilted (37 deg) reference spectrum, as bundled with pvlib",
    "astm_g173_direct": "ASTM G173-03 direct normal and circumsolar reference spectrum, as bundled with pvlib",
}
"""Built-in solar spectra (W m-2 nm-1) a scene can name as ``spectrum``: no table needed."""


def _par_source(il: Node, spectral) -> dict:
    """``ppfd`` (umol m-2 s-1) and ``spectrum`` ("flat", a built-in reference spectrum, or a table
    of W m-2 nm-1) of the light."""
    if not (il.has("ppfd") or il.has("spectrum")):
        return {}
    from ..spectra.par import covers_par
    from .spectral import read_table

    ppfd = il.float("ppfd", None, lo=0.0, lo_open=True, unit="umol m-2 s-1")
    spec = il.raw("spectrum", "flat")
    source = None
    if spec == "flat":
        if ppfd is None:
            raise il.error("ppfd", "missing: a flat spectrum needs the incident PPFD (umol m-2 s-1); or "
                                   "give spectrum = \"<table of W m-2 nm-1>\"")
        spectrum = "flat"
    elif isinstance(spec, str) and spec in REFERENCE_SPECTRA:
        from ..spectra.par import reference_spectrum
        spectrum, source = reference_spectrum(spec), REFERENCE_SPECTRA[spec]
    elif isinstance(spec, str) and not os.path.splitext(spec)[1] and os.sep not in spec and "/" not in spec:
        raise il.error("spectrum", f"{spec!r} is not a built-in spectrum: give \"flat\", one of "
                                   f"{', '.join(REFERENCE_SPECTRA)}, or the path of a table (nm, W m-2 nm-1)")
    elif isinstance(spec, str):
        full = il.resolve_file(il.key("spectrum"), spec, what="solar spectrum table")
        t = read_table(il.key("spectrum"), full)
        if t[0, 0] > 400.0 or t[-1, 0] < 700.0 or np.any(t[:, 1] < 0):
            raise il.error("spectrum", f"{full} must cover 400-700 nm with non-negative W m-2 nm-1")
        spectrum, source = (t[:, 0], t[:, 1]), full
    else:
        raise il.error("spectrum", "must be \"flat\", a reference spectrum (" + ", ".join(REFERENCE_SPECTRA)
                       + ") or the path of a table (nm, W m-2 nm-1)")
    if spectral.widths is None or not covers_par(spectral.wavelengths, spectral.widths):
        raise il.error("ppfd" if il.has("ppfd") else "spectrum",
                       "PPFD results need bands that tile 400-700 nm: use e.g. [spectral] range = "
                       "[400.0, 700.0, 10.0]")
    return {"ppfd": ppfd, "spectrum": spectrum, "spectrum_source": source}


def _sun_from_time(il: Node):
    """Sun zenith and azimuth from ``time``, ``latitude``, ``longitude`` (and ``altitude``)."""
    from .sun import parse_time, sun_position

    for k in ("sun_zenith", "sun_azimuth"):
        if il.has(k):
            raise il.error(k, "cannot be given with time: the time and place set the sun position; "
                              "remove one of them")
    t = parse_time(il.key("time"), il.raw("time"))
    lat = il.float("latitude", lo=-90.0, hi=90.0, unit="degrees north")
    lon = il.float("longitude", lo=-180.0, hi=180.0, unit="degrees east")
    alt = il.float("altitude", 0.0, lo=-500.0, hi=9000.0, unit="m")
    zen, azi = sun_position(t, lat, lon, alt)
    if zen >= 90.0:
        raise il.error("time", f"the sun is below the horizon at {t.isoformat()} at latitude {lat:g}, "
                               f"longitude {lon:g} (zenith {zen:.2f} deg): choose a daytime")
    return zen, azi, {"time": t.isoformat(), "latitude": lat, "longitude": lon}


def _file_digests(files: list) -> dict:
    """SHA-256 (hex) of the contents of each file, by path (read once, at load time)."""
    out = {}
    for f in sorted(set(files)):
        with open(f, "rb") as fh:
            out[f] = hashlib.sha256(fh.read()).hexdigest()
    return out


def _hash(config: dict, digests: dict) -> str:
    """SHA-256 of the scene dict and the contents of the files it references."""
    h = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode())
    for f in sorted(digests):
        h.update(bytes.fromhex(digests[f]))
    return h.hexdigest()


def read_toml(path: str, what: str = "scene") -> dict:
    """A TOML file as a dict; a missing, unreadable or malformed file is a :class:`SceneError`
    that names it (``what``: the kind of file, for the message)."""
    if os.path.isdir(path):
        raise SceneError("", f"{path!r} is a directory, not a {what} file: give the TOML file in it")
    if not os.path.isfile(path):
        raise SceneError("", f"no such {what} file {path!r} ({os.path.abspath(path)})")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("", f"not valid TOML: {exc}", path) from None
    except UnicodeDecodeError:
        raise SceneError("", f"not a text file: a {what} is a TOML file", path) from None


def _photons(node, sensors) -> int:
    """Sun and sky photons; 0 (no passive pass) only in scenes with a sensor of its own passes (a lidar)."""
    has_lidar = any(s.own_passes for s in sensors)
    n = node.int("photons", 1_000_000, lo=0, hi=MAX_COUNT, hint="number of sun and sky photons to trace")
    if n == 0 and not has_lidar:
        raise node.error("photons", "0 traces nothing: give a photon count >= 1 (0 is for scenes "
                                    "whose only source is a lidar)")
    if n == 0 and any(s.sun_photons for s in sensors):
        kinds = sorted({s.kind for s in sensors if s.sun_photons})
        raise node.error("photons", f"0 traces no sunlight, but the {', '.join(kinds)} sensor(s) "
                                    "need it: give a photon count >= 1")
    return n


def load_scene(path_or_dict, base_dir: str | None = None, variant: str | None = None) -> Scene:
    """Read and validate a scene.

    ``path_or_dict``: a TOML file path, or the equivalent dict (as ``tomllib`` would parse it).
    Relative file paths in the scene resolve against the scene file's directory (for a dict:
    ``base_dir``, default the working directory). ``variant``: the name of a ``[variants.<name>]``
    table to apply (see :func:`apply_variant`); every variant of the file is validated either way.
    Raises :class:`SceneError` naming the key path (``canopy[1].lai``) and what to change.
    """
    source = None
    if isinstance(path_or_dict, dict):
        data = copy.deepcopy(path_or_dict)
        base = os.path.abspath(base_dir or os.getcwd())
    elif isinstance(path_or_dict, (str, os.PathLike)):
        source = os.fspath(path_or_dict)
        data = read_toml(source, "scene")
        base = os.path.abspath(base_dir or os.path.dirname(os.path.abspath(source)))
    else:
        raise TypeError(f"load_scene takes a TOML path or a dict, got {type(path_or_dict).__name__}")
    try:
        variants = data.get("variants", {})
        if not isinstance(variants, dict):
            raise SceneError("variants", "must be a table of [variants.<name>] tables")
        if variant is not None and variant not in variants:
            raise SceneError("variants", f"no variant {variant!r}{closest(variant, variants)}; the scene "
                                         f"has {one_of(list(variants)) if variants else 'no variants'}")
        base_data = {k: v for k, v in data.items() if k != "variants"}
        scene = None
        for vname, patch in variants.items():
            merged = apply_variant(base_data, patch, f"variants.{vname}")
            try:
                sc = _parse(merged, base, source)
            except SceneError as err:
                raise SceneError(err.path, f"{err.reason} (with [variants.{vname}] applied)") from None
            if vname == variant:
                scene = sc
        if scene is None:
            scene = _parse(base_data, base, source)
        scene.variant = variant
        scene.variants = tuple(variants)
        if variant is not None:
            scene.name = f"{scene.name}[{variant}]"
        return scene
    except SceneError as err:
        if source and not err.source:
            raise err.located(source) from None
        raise


def apply_variant(base: dict, patch, path: str) -> dict:
    """``base`` with ``patch`` merged in: tables merge key by key, arrays of tables merge entry by
    entry (``canopy = [{}, { lai = 5.0 }]`` changes the second entry's LAI only), anything else is
    replaced. Errors in the merged scene name the base key path."""
    if not isinstance(patch, dict):
        raise SceneError(path, "must be a table holding the keys to change, e.g. "
                               "[variants.planophile] canopy = [{ lad = \"planophile\" }]")
    out = copy.deepcopy(base)
    for k, v in patch.items():
        if k in ("variants",):
            raise SceneError(f"{path}.{k}", "variants cannot nest")
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = apply_variant(out[k], v, f"{path}.{k}")
        elif isinstance(v, list) and isinstance(out.get(k), list) and v and all(isinstance(x, dict) for x in v) \
                and all(isinstance(x, dict) for x in out[k]):
            merged = list(out[k])
            for i, item in enumerate(v):
                if i < len(merged):
                    merged[i] = apply_variant(merged[i], item, f"{path}.{k}[{i}]")
                else:
                    merged.append(copy.deepcopy(item))
            out[k] = merged
        else:
            out[k] = copy.deepcopy(v)
    return out


class _FileLog(Node):
    """A Node that records every file it resolves (for the scene hash)."""

    def __init__(self, data, path, base_dir, log):
        super().__init__(data, path, base_dir)
        self._log = log

    def table(self, key, default=...):
        n = super().table(key) if default is ... else super().table(key, default)
        return None if n is None else _FileLog(n.data, n.path, n.base_dir, self._log)

    def tables(self, key):
        return [_FileLog(n.data, n.path, n.base_dir, self._log) for n in super().tables(key)]

    def resolve_file(self, path, value, what="file"):
        full = super().resolve_file(path, value, what)
        self._log.append(full)
        return full


def _parse(data: dict, base: str, source: str | None) -> Scene:
    files: list[str] = []
    root = _FileLog(data, "", base, files)
    root.allow(*TOP_KEYS, context="a scene")
    name = root.str("name", os.path.splitext(os.path.basename(source))[0] if source else "scene")
    description = root.str("description", "")

    p = root.table("plot")
    p.allow("size", "crs", "origin")
    lx, ly = p.floats("size", length=2, lo=0.0, lo_open=True, unit="m",
                      hint="size = [Lx, Ly] of the periodic plot in metres")
    plot = Plot((lx, ly), *_placement(p))

    spectral = parse_spectral(root.table("spectral"))
    lam = spectral.wavelengths

    mats_node = root.table("materials")
    if not mats_node.data:
        raise mats_node.error(None, "no materials: define at least the ground's, e.g. "
                                    "[materials.soil] kind = \"lambertian\", reflectance = 0.2")
    materials = {}
    for mname in mats_node.data:
        if "|" in mname:
            raise mats_node.error(mname, "material names cannot contain '|'")
        materials[mname] = parse_material(mats_node.table(mname), mname, lam)
    materials = resolve_twins(materials)

    canopy = []
    names = set()
    for i, node in enumerate(root.tables("canopy")):
        entry = parse_canopy(node, i, materials, plot.size)
        if entry.name in names:
            raise node.error("name", f"{entry.name!r} is already used by another canopy entry: "
                                     "give each a unique name")
        names.add(entry.name)
        canopy.append(entry)

    g = root.table("ground")
    g.allow("material")
    gref = parse_material_ref(g, "material", materials)
    if gref.front != gref.back:
        raise g.error("material", "the ground has one side: give a single material name")
    ground = materials[gref.front]
    if ground.kind != "lambertian":
        raise g.error("material", f"{gref.front!r} is a {ground.kind} material; the ground must be "
                                  "a lambertian material (reflectance only)")
    if not ground.opaque:
        raise g.error("material", f"{gref.front!r} has a transmittance; the ground is opaque: use "
                                  "a material without transmittance")

    il = root.table("illumination", {})
    il.allow("sun_zenith", "sun_azimuth", "diffuse_fraction", "sky", "time", "latitude", "longitude",
             "altitude", "ppfd", "spectrum")
    place = {}
    if not root.has("illumination"):
        zen, azi = 0.0, 0.0              # no sun: allowed only without sun and sky photons (below)
    elif il.has("time"):
        zen, azi, place = _sun_from_time(il)
    else:
        for k in ("latitude", "longitude", "altitude"):
            if il.has(k):
                raise il.error(k, "is used with time = <date-time>: give time too, or remove it")
        zen = il.float("sun_zenith", lo=0.0, hi=90.0, hi_open=True, unit="degrees",
                       hint="the sun must be above the horizon; or give time, latitude and longitude")
        azi = il.float("sun_azimuth", 0.0, unit="degrees")
    illumination = Illumination(
        sun_zenith=zen,
        sun_azimuth=azi % 360.0,
        diffuse_fraction=il.float("diffuse_fraction", 0.0, lo=0.0, hi=1.0,
                                  hint="a fraction of the incident irradiance, 0 to 1"),
        sky=il.str("sky", "isotropic", choices=SKIES), **place, **_par_source(il, spectral),
        given=root.has("illumination"))

    taken: set = set()
    nodes = root.tables("sensors")
    sensors = [parse_sensor(n, i, plot.size, taken) for i, n in enumerate(nodes)]
    for n, sensor in zip(nodes, sensors):
        sensor.check_bands(n, lam)

    s = root.table("simulation", {})
    s.allow("photons", "seed", "max_order", "batch_size", "roulette_weight", "embree_isa", "target",
            "absorption_by")
    simulation = Simulation(
        photons=_photons(s, sensors),
        seed=s.int("seed", 1, lo=0, hi=2**63 - 1),
        max_order=s.int("max_order", None, lo=1, hint="highest scattering order to trace"),
        batch_size=s.int("batch_size", None, lo=1),
        roulette_weight=s.float("roulette_weight", 0.05, lo=0.0, lo_open=True, hi=1.0,
                                hint="the photon weight below which Russian roulette is played, "
                                     "0 < w <= 1 (lower: longer paths, less roulette noise)"),
        embree_isa=s.str("embree_isa", "pinned", choices=EMBREE_ISAS),
        target=_targets(s),
        absorption_by=s.str("absorption_by", "group", choices=ABSORPTION_BY))
    if simulation.absorption_by == "placement" and not any(e.kind == "instances" for e in canopy):
        raise s.error("absorption_by", "\"placement\" splits the absorption by the trees an instances entry "
                                       "places, and this scene has no [[canopy]] entry of kind = \"instances\": "
                                       "use \"group\", or place the trees as instances")
    if not illumination.given and simulation.photons > 0:
        raise root.error("illumination", "missing: add an [illumination] table (sun_zenith, or time, latitude "
                                         "and longitude); only a scene traced by its lidars alone "
                                         "(simulation.photons = 0) may leave it out")

    config = json.loads(json.dumps(data, default=str))
    digests = _file_digests(files)
    return Scene(plot, spectral, materials, canopy, ground, illumination, sensors, simulation,
                 name=name, description=description, source=os.path.abspath(source) if source else None,
                 base_dir=base, config=config, files=files, sha256=_hash(config, digests),
                 file_digests=digests)


__all__ = ["Scene", "Plot", "Illumination", "Simulation", "load_scene", "apply_variant", "SceneError"]


def _placement(p) -> tuple[str | None, tuple[float, float, float]]:
    """``(crs, origin)`` of the ``[plot]`` table: see :class:`Plot`."""
    from .crs import check_crs

    crs = p.str("crs", None, hint='a projected CRS in metres, e.g. crs = "EPSG:32633" (UTM 33N)')
    if crs is not None:
        try:
            crs = check_crs(crs)
        except ValueError as err:
            raise p.error("crs", str(err)) from None
    raw = p.raw("origin", None)
    if raw is None:
        return crs, (0.0, 0.0, 0.0)
    hint = "origin = [easting, northing] or [easting, northing, elevation] of the plot's corner, m"
    n = len(raw) if isinstance(raw, list) and len(raw) in (2, 3) else 2
    o = p.floats("origin", length=n, unit="m", hint=hint)
    return crs, (o[0], o[1], o[2] if n == 3 else 0.0)


def _targets(s):
    """``simulation.target``: one relative standard error for every output, or a table of them
    by output name (:mod:`canopyrt.trace.targets`)."""
    from .targets import ALL, Targets

    raw = s.raw("target", None)
    if raw is None:
        return None
    hint = "a relative standard error, e.g. 0.01 for 1 %"
    if not isinstance(raw, dict):
        return Targets.of({ALL: s.float("target", lo=0.0, lo_open=True, hi=1.0, hi_open=True, hint=hint)})
    t = s.table("target")
    if not t.data:
        raise s.error("target", "is empty: give output = relative error, e.g. target = { ground_irradiance = 0.005 }")
    return Targets.of({k: t.float(k, lo=0.0, lo_open=True, hi=1.0, hi_open=True, hint=hint) for k in t.data})

