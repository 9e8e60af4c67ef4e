"""The ``[[canopy]]`` entries: random leaves in a layer, trees with crowns, imported meshes.

Each entry becomes one of the frozen dataclasses below; :mod:`canopyrt.geometry` turns them into
triangles. Lengths in metres, angles in degrees, leaf area in m^2 (one-sided).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from .errors import SceneError, closest, one_of
from .reader import Node

LAD_NAMES = ("spherical", "planophile", "erectophile", "plagiophile", "extremophile", "uniform",
             "horizontal", "vertical", "beta")
"""Leaf angle distributions (de Wit 1965, and Goel-Strebel's two-parameter ``beta``)."""
SHAPES = ("disk", "square", "maple", "sweetgum", "oak")
"""Leaf outlines; each has the area of a disk of radius ``size``."""
CROWNS = ("ellipsoid", "cone", "cylinder")
KINDS = ("random_leaves", "trees", "mesh", "instances")
NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass(frozen=True)
class LadSpec:
    """A leaf angle distribution by name; ``mu``, ``nu`` for ``beta`` (Goel-Strebel)."""

    name: str
    mu: float | None = None
    nu: float | None = None

    def to_config(self):
        return self.name if self.name != "beta" else {"kind": "beta", "mu": self.mu, "nu": self.nu}


@dataclass(frozen=True)
class MaterialRef:
    """Names of the scene materials on a leaf's front (+normal) and back side."""

    front: str
    back: str

    @property
    def key(self) -> str:
        """Name of the effective two-sided material (``"a"`` or ``"a|b"``)."""
        return self.front if self.front == self.back else f"{self.front}|{self.back}"


@dataclass(frozen=True)
class LeafSpec:
    """What every leaf of a procedural canopy is: angle distribution, outline, size, material."""

    lad: LadSpec
    shape: str
    size: float
    material: MaterialRef
    sides: int = 16        # vertices of a "disk" outline


@dataclass(frozen=True)
class RandomLeaves:
    """Leaves at uniformly random positions in the layer ``height`` of the whole plot."""

    name: str
    lai: float
    height: tuple[float, float]
    leaf: LeafSpec
    seed: int
    kind: str = "random_leaves"


@dataclass(frozen=True)
class Trees:
    """Crowns filled with leaves; positions random, on a grid or from a CSV file."""

    name: str
    crown: str
    crown_radius: float
    crown_height: float
    crown_base: float
    positions: str            # "random" | "grid" | absolute CSV path
    count: int | None
    lai: float | None
    leaf_area_density: float | None
    leaf: LeafSpec
    seed: int
    trunk_radius: float | None = None
    trunk_material: MaterialRef | None = None
    table: tuple = ()          # from a CSV: rows (x, y, crown_radius, crown_height, crown_base, trunk_radius)
    kind: str = "trees"

    def crowns(self) -> list[tuple]:
        """Rows ``(x, y, crown_radius, crown_height, crown_base, trunk_radius)`` of the trees
        given in a file (``[]`` for random or grid positions)."""
        return list(self.table)


@dataclass(frozen=True)
class MeshCanopy:
    """Triangles from a mesh file (OBJ, PLY, STL, GLB/GLTF via trimesh)."""

    name: str
    path: str
    material: MaterialRef | None
    materials: dict = field(default_factory=dict)   # mesh group/material name -> MaterialRef
    map_by: str = "group"
    scale: tuple = (1.0, 1.0, 1.0)
    rotate: tuple = (0.0, 0.0, 0.0)
    translate: tuple = (0.0, 0.0, 0.0)
    up: str = "z"
    degenerate: str = "drop"
    midrib: str | None = None       # "u" / "v": the texture axis along the leaves' midribs
    kind: str = "mesh"


MAX_TREES = 1_000_000
"""Most trees a ``trees`` entry may place (a million trees, each with its own crown of leaves)."""


def grid_shape(count: int, plot: tuple[float, float]) -> tuple[int, int] | None:
    """``(nx, ny)`` with ``nx * ny == count`` whose cells are closest to square on the plot
    ``(Lx, Ly)``; ``None`` when only a single row or column fits a count of more than 3 trees
    on a plot whose sides differ by less than 3 times (a prime count, say)."""
    lx, ly = plot
    best = None
    for k in range(1, math.isqrt(count) + 1):        # divisor pairs: sqrt(count) steps
        if count % k:
            continue
        for nx in (k, count // k):
            ny = count // nx
            badness = abs(math.log((lx / nx) / (ly / ny)))
            if best is None or (badness, nx) < best[:2]:
                best = (badness, nx, ny)
    _, nx, ny = best
    if count > 3 and min(nx, ny) == 1 and max(lx, ly) / min(lx, ly) < 3:
        return None
    return nx, ny


TREE_COLUMNS = ("x", "y", "crown_radius", "crown_height", "crown_base", "trunk_radius")


def read_tree_table(path: str, full: str, radius, height, base, trunk_radius) -> tuple:
    """Rows of a tree CSV: columns ``x, y`` (m, required) and optionally ``crown_radius,
    crown_height, crown_base, trunk_radius`` (m) overriding the entry's values per tree."""
    import pandas as pd

    try:
        df = pd.read_csv(full, comment="#", skipinitialspace=True)
    except Exception as exc:  # noqa: BLE001 - any parser failure is the user's file
        raise SceneError(path, f"cannot read {full} as CSV ({exc})") from None
    df.columns = [str(c).strip() for c in df.columns]
    for c in df.columns:
        if c not in TREE_COLUMNS:
            raise SceneError(path, f"unknown column {c!r} in {full}{closest(c, TREE_COLUMNS)} "
                                   f"(columns: {', '.join(TREE_COLUMNS)}; x and y required)")
    for c in ("x", "y"):
        if c not in df.columns:
            raise SceneError(path, f"{full} lacks the column {c!r}: give a header line "
                                   "'x,y[,crown_radius,crown_height,crown_base,trunk_radius]'")
    if len(df) == 0:
        raise SceneError(path, f"{full} lists no trees")
    rows = []
    for i, rec in enumerate(df.to_dict("records")):
        vals = []
        for c, default, lo in zip(TREE_COLUMNS, (None, None, radius, height, base, trunk_radius),
                                  (None, None, 0.0, 0.0, -1.0, 0.0)):
            v = rec.get(c, default)
            if v is None or (isinstance(v, float) and math.isnan(v) and c == "trunk_radius"):
                vals.append(default)
                continue
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise SceneError(path, f"row {i + 1} of {full}: {c} = {v!r} is not a number") from None
            if not math.isfinite(v) or (lo is not None and v <= lo and c != "crown_base") \
                    or (c == "crown_base" and v < 0):
                raise SceneError(path, f"row {i + 1} of {full}: {c} = {v!r} is out of range "
                                       "(sizes must be positive, crown_base >= 0)")
            vals.append(v)
        rows.append(tuple(vals))
    return tuple(rows)


def parse_material_ref(node: Node, key: str, materials: dict, default=None) -> MaterialRef | None:
    """``material = "leaf"`` or ``material = {front = "a", back = "b"}``."""
    if not node.has(key):
        if default is None:
            node.require(key, f"a material name: {one_of(sorted(materials))}")
        return default
    v = node.raw(key)
    if isinstance(v, dict):
        sub = Node(v, node.key(key), node.base_dir)
        sub.allow("front", "back", context="a per-side material")
        front = _material_name(sub, "front", materials)
        back = _material_name(sub, "back", materials)
        return MaterialRef(front, back)
    name = _material_name(node, key, materials)
    return MaterialRef(name, name)


def _material_name(node: Node, key: str, materials: dict) -> str:
    v = node.raw(key)
    if not isinstance(v, str):
        raise node.error(key, f"must be a material name (a string), got {v!r}")
    if v not in materials:
        raise node.error(key, f"unknown material {v!r}{closest(v, materials)}; define it in "
                              f"[materials.{v}] or use one of {one_of(sorted(materials)) if materials else '(none defined)'}")
    return v


def _parse_lad(node: Node) -> LadSpec:
    v = node.raw("lad", "spherical")
    path = node.key("lad")
    if isinstance(v, str):
        if v not in LAD_NAMES:
            raise SceneError(path, f"unknown leaf angle distribution {v!r}{closest(v, LAD_NAMES)} "
                                   f"(valid: {one_of(LAD_NAMES)})")
        if v == "beta":
            raise SceneError(path, "the beta distribution needs its parameters: "
                                   "lad = { kind = \"beta\", mu = 2.77, nu = 1.17 }")
        return LadSpec(v)
    if isinstance(v, dict):
        sub = Node(v, path, node.base_dir)
        sub.allow("kind", "mu", "nu", context="a leaf angle distribution")
        kind = sub.str("kind", "beta", choices=LAD_NAMES)
        if kind != "beta":
            if sub.has("mu") or sub.has("nu"):
                raise SceneError(path, f"{kind!r} takes no parameters: remove mu and nu, or use "
                                       "kind = \"beta\"")
            return LadSpec(kind)
        mu = sub.float("mu", lo=0.0, lo_open=True, hint="Goel-Strebel beta parameter mu > 0")
        nu = sub.float("nu", lo=0.0, lo_open=True, hint="Goel-Strebel beta parameter nu > 0")
        return LadSpec("beta", mu, nu)
    raise SceneError(path, f"must be a distribution name ({one_of(LAD_NAMES)}) or a table "
                           f"{{ kind = \"beta\", mu = ..., nu = ... }}, got {v!r}")


def _parse_leaf(node: Node, materials: dict) -> LeafSpec:
    lad = _parse_lad(node)
    shape = node.str("shape", "disk", choices=SHAPES)
    size = node.float("size", lo=0.0, lo_open=True, unit="m",
                      hint="leaf size in metres: the radius of the disk of the same area")
    material = parse_material_ref(node, "material", materials)
    sides = node.int("sides", 16, lo=3, hi=256, hint="vertices of the disk polygon")
    if node.has("sides") and shape != "disk":
        raise node.error("sides", f"sets the vertices of a disk outline; shape is {shape!r}: remove it "
                                  "or use shape = \"disk\"")
    return LeafSpec(lad, shape, size, material, sides)


_LEAF_KEYS = ("lad", "shape", "size", "material", "seed", "sides")


def parse_canopy(node: Node, index: int, materials: dict, plot: tuple[float, float]):
    """One ``[[canopy]]`` entry (``index``: its position, for the default name and seed)."""
    kind = node.str("kind", choices=KINDS)
    name = node.str("name", f"canopy{index}")
    if not NAME_RE.match(name):
        raise node.error("name", f"{name!r} is not a valid group name: use letters, digits, '_' "
                                 "and '-', starting with a letter")
    default_seed = index + 1
    if kind == "random_leaves":
        node.allow("kind", "name", "lai", "height", *_LEAF_KEYS, context="random_leaves")
        lai = node.float("lai", lo=0.0, hint="leaf area index (m^2 of leaf per m^2 of ground) >= 0")
        z0, z1 = node.floats("height", length=2, lo=0.0, unit="m",
                             hint="height = [bottom, top] of the leaf layer in metres")
        if z1 < z0:
            raise node.error("height", f"top {z1:g} m is below bottom {z0:g} m: give [bottom, top]")
        leaf = _parse_leaf(node, materials)
        seed = node.int("seed", default_seed, lo=0)
        return RandomLeaves(name, lai, (z0, z1), leaf, seed)
    if kind == "trees":
        node.allow("kind", "name", "crown", "crown_radius", "crown_height", "crown_base", "positions",
                   "count", "lai", "leaf_area_density", "trunk_radius", "trunk_material",
                   *_LEAF_KEYS, context="trees")
        crown = node.str("crown", "ellipsoid", choices=CROWNS)
        radius = node.float("crown_radius", lo=0.0, lo_open=True, unit="m")
        height = node.float("crown_height", lo=0.0, lo_open=True, unit="m")
        base = node.float("crown_base", 0.0, lo=0.0, unit="m")
        pos = node.raw("positions", "random")
        if not isinstance(pos, str):
            raise node.error("positions", f"must be \"random\", \"grid\" or a CSV file path, got {pos!r}")
        count = None
        if pos in ("random", "grid"):
            count = node.int("count", lo=1, hi=MAX_TREES, hint="number of trees in the plot")
            if pos == "grid":
                if grid_shape(count, plot) is None:
                    raise node.error("count", f"{count} trees do not fill a grid over the "
                                              f"{plot[0]:g} x {plot[1]:g} m plot: give a count "
                                              "that is a product of two whole numbers")
        else:
            if node.has("count"):
                raise node.error("count", "comes from the positions file; remove count")
            pos = node.path_value("positions", what="tree positions CSV")
        if node.has("lai") == node.has("leaf_area_density"):
            raise node.error(None, "give either lai (m^2 leaf per m^2 ground) or leaf_area_density "
                                   "(m^2 leaf per m^3 crown), not " + ("both" if node.has("lai") else "neither"))
        lai = node.float("lai", None, lo=0.0)
        lad_v = node.float("leaf_area_density", None, lo=0.0, unit="m^2/m^3")
        leaf = _parse_leaf(node, materials)
        seed = node.int("seed", default_seed, lo=0)
        trunk_r = node.float("trunk_radius", None, lo=0.0, lo_open=True, unit="m")
        table = ()
        if pos not in ("random", "grid"):
            table = read_tree_table(node.key("positions"), pos, radius, height, base, trunk_r)
        trunks = trunk_r is not None or any(r[5] is not None for r in table)
        trunk_m = None
        if trunks:
            trunk_m = parse_material_ref(node, "trunk_material", materials)
            rows = table or ((0.0, 0.0, radius, height, base, trunk_r),)
            for i, r in enumerate(rows):
                if r[5] is None:
                    continue
                where = f" (row {i + 1} of {pos})" if table else ""
                if r[5] >= r[2]:
                    raise node.error("trunk_radius", f"{r[5]:g} m is not smaller than the crown radius "
                                                     f"{r[2]:g} m{where}")
                if r[4] <= 0:
                    raise node.error("crown_base", f"trunks need the crown to start above the ground"
                                                   f"{where}: give crown_base > 0 (metres)")
        elif node.has("trunk_material"):
            raise node.error("trunk_material", "is set but there are no trunks: give trunk_radius "
                                               "(metres) to add them")
        return Trees(name, crown, radius, height, base, pos, count, lai, lad_v, leaf, seed,
                     trunk_r, trunk_m, table)
    if kind == "instances":
        return _parse_instances(node, name, materials, default_seed)
    node.allow("kind", "name", "path", *_MESH_KEYS, context="mesh")
    return _parse_mesh(node, name, materials, "path")


_MESH_KEYS = ("material", "materials", "map_by", "scale", "rotate", "translate", "up", "degenerate", "midrib")
"""What a mesh entry, and an instances entry whose template is a mesh file, may set beside the path."""


def _parse_mesh(node: Node, name: str, materials: dict, path_key: str) -> "MeshCanopy":
    """The mesh whose file is at ``path_key`` of ``node``, with its materials and transform."""
    path = node.path_value(path_key, what="mesh file")
    default = parse_material_ref(node, "material", materials) if node.has("material") else None
    mapping = {}
    if node.has("materials"):
        sub = node.table("materials")
        for k in sub.data:
            mapping[k] = parse_material_ref(sub, k, materials)
    if default is None and not mapping:
        raise node.error("material", "missing: give material = \"<name>\" for the whole mesh, or "
                                     "materials = { <mesh group> = \"<material>\", ... }")
    map_by = node.str("map_by", "group", choices=("group", "material"))
    scale = node.raw("scale", 1.0)
    if isinstance(scale, (list, tuple)):
        scale = tuple(node.floats("scale", length=3, lo=0.0, lo_open=True))
    else:
        s = node.float("scale", 1.0, lo=0.0, lo_open=True, hint="metres per mesh unit")
        scale = (s, s, s)
    rotate = tuple(node.floats("rotate", [0.0, 0.0, 0.0], length=3, unit="degrees",
                               hint="rotations about x, y, z in degrees"))
    translate = tuple(node.floats("translate", [0.0, 0.0, 0.0], length=3, unit="m"))
    up = node.str("up", "z", choices=("z", "y"))
    degenerate = node.str("degenerate", "drop", choices=("drop", "error"))
    midrib = node.str("midrib", None, choices=("u", "v"),
                      hint="the texture coordinate that runs along the leaves' midribs (\"v\" for a leaf "
                           "texture drawn upright)")
    return MeshCanopy(name, path, default, mapping, map_by, scale, rotate, translate, up, degenerate, midrib)


@dataclass(frozen=True)
class TreeTemplate:
    """One procedural tree standing at the origin: a crown of leaves (``leaf_area`` m^2, or
    ``leaf_area_density`` m^2 per m^3 of crown) and optionally a trunk."""

    crown: str
    crown_radius: float
    crown_height: float
    crown_base: float
    leaf_area: float | None
    leaf_area_density: float | None
    leaf: LeafSpec
    seed: int
    trunk_radius: float | None = None
    trunk_material: MaterialRef | None = None


@dataclass(frozen=True, eq=False)
class Instances:
    """A template (a mesh file or a :class:`TreeTemplate`) placed many times
    (:mod:`canopyrt.geometry.instances`): held once, however many trees it makes."""

    name: str
    template: "MeshCanopy | TreeTemplate"
    placements: object          # canopyrt.geometry.instances.Placements
    placements_path: str
    kind: str = "instances"

    @property
    def leaf(self) -> "LeafSpec | None":
        return getattr(self.template, "leaf", None)


def _parse_instances(node: Node, name: str, materials: dict, default_seed: int) -> Instances:
    from ..geometry.instances import read_placements

    t = node.raw("template")
    if isinstance(t, str):
        node.allow("kind", "name", "template", "placements", *_MESH_KEYS, context="instances")
        template = _parse_mesh(node, name, materials, "template")
    elif isinstance(t, dict):
        node.allow("kind", "name", "template", "placements",
                   context="instances with a procedural template (the tree's keys go inside template = { ... })")
        template = _parse_tree_template(node.table("template"), materials, default_seed)
    else:
        raise node.error("template", f"must be a mesh file path or a procedural tree "
                                     f"{{ crown = \"ellipsoid\", crown_radius = ..., ... }}, got {t!r}")
    full = node.path_value("placements", what="placements CSV")
    try:
        placements = read_placements(full)
    except ValueError as exc:
        raise node.error("placements", str(exc)) from None
    return Instances(name, template, placements, full)


def _parse_tree_template(node: Node, materials: dict, default_seed: int) -> TreeTemplate:
    node.allow("crown", "crown_radius", "crown_height", "crown_base", "leaf_area", "leaf_area_density",
               "trunk_radius", "trunk_material", *_LEAF_KEYS, context="a procedural tree template")
    crown = node.str("crown", "ellipsoid", choices=CROWNS)
    radius = node.float("crown_radius", lo=0.0, lo_open=True, unit="m")
    height = node.float("crown_height", lo=0.0, lo_open=True, unit="m")
    base = node.float("crown_base", 0.0, lo=0.0, unit="m")
    if node.has("leaf_area") == node.has("leaf_area_density"):
        raise node.error(None, "give either leaf_area (m^2 of leaf on the tree) or leaf_area_density "
                               "(m^2 leaf per m^3 crown), not " + ("both" if node.has("leaf_area") else "neither"))
    area = node.float("leaf_area", None, lo=0.0, unit="m^2")
    density = node.float("leaf_area_density", None, lo=0.0, unit="m^2/m^3")
    leaf = _parse_leaf(node, materials)
    seed = node.int("seed", default_seed, lo=0)
    trunk_r = node.float("trunk_radius", None, lo=0.0, lo_open=True, unit="m")
    trunk_m = None
    if trunk_r is not None:
        if trunk_r >= radius:
            raise node.error("trunk_radius", f"{trunk_r:g} m is not smaller than the crown radius {radius:g} m")
        if base <= 0:
            raise node.error("crown_base", "a trunk needs the crown to start above the ground: give "
                                           "crown_base > 0 (metres)")
        trunk_m = parse_material_ref(node, "trunk_material", materials)
    elif node.has("trunk_material"):
        raise node.error("trunk_material", "is set but there is no trunk: give trunk_radius (metres) to add one")
    return TreeTemplate(crown, radius, height, base, area, density, leaf, seed, trunk_r, trunk_m)
