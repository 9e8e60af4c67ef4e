"""Scene files: the documented example loads as written, and every mistake gives a SceneError
that names its key path and says what to change (the message is tested, not only the type)."""

import copy
import os
import textwrap

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene

EXAMPLE = textwrap.dedent('''\
    [plot]
    size = [10.0, 10.0]          # metres; the plot repeats sideways (periodic)

    [spectral]
    bands = [550.0, 865.0]       # band centres, nm; or: range = [400.0, 700.0, 10.0]

    [materials.leaf]
    kind = "lambertian"
    reflectance = 0.45           # a number, a list (one per band), or a two-column table file
    transmittance = 0.45

    [materials.soil]
    kind = "lambertian"
    reflectance = 0.2

    [materials.maple]
    kind = "fitted"
    leaf = "maple"               # a shipped parameter set, or: path = "params.nc"

    [[canopy]]
    kind = "random_leaves"
    lai = 3.0
    height = [0.0, 2.0]          # metres
    lad = "spherical"            # spherical|planophile|erectophile|plagiophile|extremophile|uniform|horizontal|vertical
    shape = "disk"               # disk|square|maple|sweetgum|oak
    size = 0.1                   # characteristic size, metres (disk radius)
    material = "leaf"
    seed = 1

    [[canopy]]
    kind = "mesh"
    path = "leaves.obj"          # OBJ/PLY/STL/GLB via trimesh, relative to the scene file
    material = "leaf"

    [ground]
    material = "soil"

    [illumination]
    sun_zenith = 30.0            # degrees
    sun_azimuth = 0.0
    diffuse_fraction = 0.0       # share of diffuse sky light in the incident irradiance

    [[sensors]]
    kind = "ground_map"
    name = "ground"
    cell = 1.0                   # metres

    [simulation]
    photons = 1_000_000
    seed = 1
    ''')

OBJ = "v 1 1 1\nv 2 1 1\nv 1 2 1.5\nv 2 2 1.5\nf 1 2 3\nf 2 4 3\n"


@pytest.fixture
def example(tmp_path):
    (tmp_path / "leaves.obj").write_text(OBJ)
    path = tmp_path / "scene.toml"
    path.write_text(EXAMPLE)
    return path


def base_dict():
    """The example as a dict without the mesh entry (no file needed)."""
    import tomllib
    d = tomllib.loads(EXAMPLE)
    d["canopy"] = d["canopy"][:1]
    return d


def test_example_loads_as_written(example):
    s = canopyrt.load_scene(example)
    assert s.plot.size == (10.0, 10.0)
    np.testing.assert_array_equal(s.wavelengths, [550.0, 865.0])
    assert s.spectral.widths is None
    leaf = s.materials["leaf"]
    np.testing.assert_array_equal(leaf.reflectance, [0.45, 0.45])
    np.testing.assert_array_equal(leaf.transmittance, [0.45, 0.45])
    np.testing.assert_array_equal(s.materials["soil"].transmittance, [0.0, 0.0])
    assert s.materials["maple"].kind == "fitted"
    # the fitted leaf at the scene's bands equals the shipped set interpolated there
    from canopyrt.leaves import leaf_parameters
    ref = leaf_parameters("maple", [550.0, 865.0])
    np.testing.assert_allclose(s.materials["maple"].parameters["kL"].values, ref["kL"].values)
    c0, c1 = s.canopy
    assert (c0.kind, c0.lai, c0.height, c0.leaf.lad.name, c0.leaf.shape, c0.leaf.size, c0.seed) == \
        ("random_leaves", 3.0, (0.0, 2.0), "spherical", "disk", 0.1, 1)
    assert c1.kind == "mesh" and c1.path == str(example.parent / "leaves.obj")
    assert s.ground is s.materials["soil"]
    il = s.illumination
    assert (il.sun_zenith, il.sun_azimuth, il.diffuse_fraction) == (30.0, 0.0, 0.0)
    # sunlight travels down and, with the sun in the north (azimuth 0), towards the south (-y)
    np.testing.assert_allclose(il.sun_direction(), [0.0, -0.5, -np.sqrt(3) / 2], atol=1e-15)
    (g,) = s.sensors
    assert (g.kind, g.name, g.cell, g.nx, g.ny) == ("ground_map", "ground", 1.0, 10, 10)
    assert (s.simulation.photons, s.simulation.seed) == (1_000_000, 1)


def test_dict_equals_file(example, tmp_path):
    import tomllib
    d = tomllib.loads(EXAMPLE)
    a = load_scene(example)
    b = load_scene(d, base_dir=str(tmp_path))
    assert a.sha256 == b.sha256
    assert a.canopy == b.canopy
    # and the hash sees a change in a referenced file
    (tmp_path / "leaves.obj").write_text(OBJ + "f 1 3 4\n")
    assert load_scene(example).sha256 != a.sha256


def test_range_gives_band_centres():
    d = base_dict()
    d["spectral"] = {"range": [400.0, 700.0, 10.0]}
    s = load_scene(d)
    np.testing.assert_allclose(s.wavelengths, np.arange(405.0, 700.0, 10.0))
    assert s.spectral.nbands == 30 and np.all(s.spectral.widths == 10.0)


def test_spectral_table_interpolates(tmp_path):
    (tmp_path / "rho.csv").write_text("wavelength_nm,reflectance\n500,0.1\n600,0.3\n900,0.54\n")
    d = base_dict()
    d["materials"]["leaf"]["reflectance"] = "rho.csv"
    s = load_scene(d, base_dir=str(tmp_path))
    # linear interpolation by hand: 550 -> 0.2, 865 -> 0.3 + 265/300 * 0.24
    np.testing.assert_allclose(s.materials["leaf"].reflectance, [0.2, 0.3 + 265 / 300 * 0.24])


def test_per_side_materials_combine():
    d = base_dict()
    d["materials"]["top"] = {"kind": "lambertian", "reflectance": 0.3, "transmittance": 0.4}
    d["materials"]["bottom"] = {"kind": "lambertian", "reflectance": 0.5, "transmittance": 0.4}
    d["canopy"][0]["material"] = {"front": "top", "back": "bottom"}
    s = load_scene(d)
    m = s.material(s.canopy[0].leaf.material)
    assert m.name == "top|bottom"
    np.testing.assert_array_equal(m.reflectance, [0.3, 0.3])
    np.testing.assert_array_equal(m.back_reflectance, [0.5, 0.5])
    b = m.bsdf()   # a two-sided Lambertian sheet: each side reflects its own reflectance
    np.testing.assert_allclose(b.reflectance(30.0, side="front"), [0.3, 0.3])
    np.testing.assert_allclose(b.reflectance(30.0, side="back"), [0.5, 0.5])
    np.testing.assert_allclose(b.transmittance(30.0, side="back"), [0.4, 0.4])


def test_variants_merge_by_entry():
    d = base_dict()
    d["variants"] = {"flat": {"canopy": [{"lad": "planophile"}], "illumination": {"sun_zenith": 60.0}}}
    base = load_scene(d)
    flat = load_scene(d, variant="flat")
    assert base.canopy[0].leaf.lad.name == "spherical" and flat.canopy[0].leaf.lad.name == "planophile"
    assert flat.canopy[0].lai == 3.0 and flat.illumination.sun_zenith == 60.0
    assert flat.illumination.sun_azimuth == 0.0 and base.variants == ("flat",)


def mutate(d, path, value):
    """Set ``value`` at a dotted path with [i] indices; ``value is DELETE`` removes the key."""
    keys = path.replace("]", "").replace("[", ".").split(".")
    node = d
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
    last = keys[-1]
    if value is DELETE:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


DELETE = object()

# (key path to change, value, key path the error must name, fragments the message must contain)
BAD = [
    ("canopy[0].lia", 3.0, "canopy[0].lia", ["unknown key 'lia'", "did you mean 'lai'?"]),
    ("ilumination", {}, "ilumination", ["did you mean 'illumination'?"]),
    ("materials.leaf.reflectence", 0.1, "materials.leaf.reflectence", ["did you mean 'reflectance'?"]),
    ("canopy[0].lai", "three", "canopy[0].lai", ["must be a number", "'three'"]),
    ("canopy[0].lai", -1.0, "canopy[0].lai", ["must be >= 0", "got -1"]),
    ("canopy[0].height", [2.0, 1.0], "canopy[0].height", ["below bottom"]),
    ("canopy[0].height", [0.0], "canopy[0].height", ["must have 2 numbers"]),
    ("canopy[0].size", 0.0, "canopy[0].size", ["must be > 0"]),
    ("canopy[0].lad", "spherial", "canopy[0].lad", ["did you mean 'spherical'?"]),
    ("canopy[0].lad", {"kind": "beta", "mu": -1.0, "nu": 1.0}, "canopy[0].lad.mu", ["must be > 0"]),
    ("canopy[0].lad", "beta", "canopy[0].lad", ["needs its parameters"]),
    ("canopy[0].shape", "maples", "canopy[0].shape", ["did you mean 'maple'?"]),
    ("canopy[0].material", "lief", "canopy[0].material", ["unknown material 'lief'", "did you mean 'leaf'?"]),
    ("canopy[0].kind", "random_leafs", "canopy[0].kind", ["did you mean 'random_leaves'?"]),
    ("canopy[0].seed", 1.5, "canopy[0].seed", ["must be an integer"]),
    ("materials.leaf.reflectance", 0.6, "materials.leaf",
     ["reflectance + transmittance = 1.05 > 1", "550 nm", "lower one of them"]),
    ("materials.leaf.reflectance", [0.4], "materials.leaf.reflectance", ["has 1 values but the scene has 2 bands"]),
    ("materials.leaf.reflectance", 45.0, "materials.leaf.reflectance", ["must be <= 1"]),
    ("materials.leaf.kind", "lambert", "materials.leaf.kind", ["did you mean 'lambertian'?"]),
    ("materials.maple.leaf", "mapel", "materials.maple.leaf", ["did you mean 'maple'?"]),
    ("illumination.sun_zenith", 90.0, "illumination.sun_zenith", ["must be < 90", "above the horizon"]),
    ("illumination.sun_zenith", -5.0, "illumination.sun_zenith", ["must be >= 0"]),
    ("illumination.diffuse_fraction", 1.2, "illumination.diffuse_fraction", ["must be <= 1"]),
    ("illumination.sky", "overcast", "illumination.sky", ["did you mean 'cie_overcast'?"]),
    ("spectral.bands", [865.0, 550.0], "spectral.bands", ["strictly increasing"]),
    ("spectral.range", [400.0, 700.0, 7.0], "spectral", ["either bands"]),
    ("plot.size", [10.0, -1.0], "plot.size[1]", ["must be > 0"]),
    ("ground.material", "leaf", "ground.material", ["has a transmittance", "opaque"]),
    ("ground.material", "maple", "ground.material", ["must be a lambertian material"]),
    ("sensors[0].cell", 3.0, "sensors[0].cell", ["does not divide the plot side 10 m"]),
    ("sensors[0].name", "my sensor", "sensors[0].name", ["cannot name result variables"]),
    ("sensors[0].kind", "groundmap", "sensors[0].kind", ["did you mean 'ground_map'?"]),
    ("simulation.photons", 0, "simulation.photons", ["0 traces nothing", "give a photon count >= 1"]),
    ("simulation.photons", "many", "simulation.photons", ["must be an integer"]),
    ("simulation.max_order", 0, "simulation.max_order", ["must be >= 1"]),
    ("simulation.roulette_weight", 0, "simulation.roulette_weight", ["must be > 0", "Russian roulette"]),
    ("simulation.roulette_weight", 2.0, "simulation.roulette_weight", ["must be <= 1"]),
    ("ground", DELETE, "ground", ["missing: add a [ground] table"]),
    ("canopy[0].lai", DELETE, "canopy[0].lai", ["missing: give lai"]),
]


@pytest.mark.parametrize("where,value,path,fragments", BAD, ids=[b[0] + "=" + repr(b[1])[:20] for b in BAD])
def test_bad_input_message(where, value, path, fragments):
    d = base_dict()
    if where == "spectral.range":
        d["spectral"]["range"] = value  # both bands and range
    else:
        mutate(d, where, value)
    with pytest.raises(SceneError) as ei:
        load_scene(d)
    err = ei.value
    assert err.path == path, str(err)
    assert str(err).startswith(path + ": "), str(err)
    for f in fragments:
        assert f in str(err), f"{f!r} not in {str(err)!r}"


def test_error_names_the_file(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(EXAMPLE.replace("lai = 3.0", "lai = -3.0"))
    (tmp_path / "leaves.obj").write_text(OBJ)
    with pytest.raises(SceneError, match=r"s\.toml: canopy\[0\]\.lai: must be >= 0, got -3"):
        load_scene(p)


def test_bad_toml_syntax(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[plot\nsize = 1\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(p)


def test_missing_files(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(EXAMPLE)  # leaves.obj not written
    with pytest.raises(SceneError, match=r"canopy\[1\]\.path: no such mesh file 'leaves.obj'"):
        load_scene(p)
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene(tmp_path / "nothere.toml")
    d = base_dict()
    d["materials"]["leaf"]["reflectance"] = "missing.csv"
    with pytest.raises(SceneError, match=r"materials\.leaf\.reflectance: no such reflectance table"):
        load_scene(d, base_dir=str(tmp_path))


def test_unreadable_file(tmp_path, monkeypatch):
    # permissions cannot be withheld from root (CI runs as root), so deny read access at os.access
    (tmp_path / "rho.csv").write_text("500,0.1\n900,0.2\n")
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p).endswith("rho.csv") else real(p, mode))
    d = base_dict()
    d["materials"]["leaf"]["reflectance"] = "rho.csv"
    with pytest.raises(SceneError, match=r"materials\.leaf\.reflectance: cannot read reflectance table .*rho\.csv: check its permissions"):
        load_scene(d, base_dir=str(tmp_path))


def test_band_outside_material_range(tmp_path):
    (tmp_path / "rho.csv").write_text("500,0.1\n800,0.3\n")
    d = base_dict()
    d["materials"]["leaf"]["reflectance"] = "rho.csv"
    with pytest.raises(SceneError) as ei:
        load_scene(d, base_dir=str(tmp_path))
    assert ei.value.path == "materials.leaf.reflectance"
    assert "band 865 nm is outside the table's range 500-800 nm" in str(ei.value)
    d = base_dict()
    d["spectral"]["bands"] = [350.0, 550.0]
    with pytest.raises(SceneError) as ei:
        load_scene(d)
    assert ei.value.path == "materials.maple.leaf" and "350" in str(ei.value) and "400-2500 nm" in str(ei.value)


def test_variant_errors():
    d = base_dict()
    d["variants"] = {"bad": {"canopy": [{"lai": -2.0}]}}
    with pytest.raises(SceneError) as ei:
        load_scene(d)  # every variant is checked, even when not selected
    assert ei.value.path == "canopy[0].lai" and "with [variants.bad] applied" in str(ei.value)
    d["variants"] = {"flat": {"canopy": [{"lad": "planophile"}]}}
    with pytest.raises(SceneError, match="no variant 'flt'; did you mean 'flat'"):
        load_scene(d, variant="flt")


def test_per_side_transmittance_must_agree():
    d = base_dict()
    d["materials"]["top"] = {"kind": "lambertian", "reflectance": 0.3, "transmittance": 0.4}
    d["materials"]["bottom"] = {"kind": "lambertian", "reflectance": 0.5, "transmittance": 0.3}
    d["canopy"][0]["material"] = {"front": "top", "back": "bottom"}
    s = load_scene(d)
    with pytest.raises(SceneError, match="different transmittance"):
        s.material(s.canopy[0].leaf.material)


def test_trees_errors(tmp_path):
    d = base_dict()
    trees = {"kind": "trees", "crown": "ellipsoid", "crown_radius": 1.0, "crown_height": 2.0,
             "crown_base": 1.0, "positions": "grid", "count": 7, "lai": 1.0, "size": 0.05,
             "material": "leaf"}
    d["canopy"].append(copy.deepcopy(trees))
    with pytest.raises(SceneError, match=r"canopy\[1\]\.count: 7 trees do not fill a grid"):
        load_scene(d)
    d["canopy"][1]["count"] = 4
    d["canopy"][1]["leaf_area_density"] = 1.0
    with pytest.raises(SceneError, match=r"canopy\[1\]: give either lai .* not both"):
        load_scene(d)
    del d["canopy"][1]["leaf_area_density"]
    d["canopy"][1]["trunk_radius"] = 0.1
    with pytest.raises(SceneError, match=r"canopy\[1\]\.trunk_material: missing"):
        load_scene(d)
    (tmp_path / "trees.csv").write_text("x,y,hieght\n1,2,3\n")
    d["canopy"][1] = dict(trees, positions="trees.csv")
    del d["canopy"][1]["count"]
    with pytest.raises(SceneError, match=r"canopy\[1\]\.positions: unknown column 'hieght'"):
        load_scene(d, base_dir=str(tmp_path))
    d["canopy"][1]["crown"] = "sphere"
    with pytest.raises(SceneError, match=r"canopy\[1\]\.crown: unknown value 'sphere'"):
        load_scene(d, base_dir=str(tmp_path))


def test_names_match_geometry():
    """The names the config accepts are the ones the geometry implements."""
    from canopyrt.config import LAD_NAMES, SHAPES
    from canopyrt.geometry.lad import LAD_NAMES as G_LAD
    from canopyrt.geometry.shapes import SHAPES as G_SHAPES
    assert tuple(LAD_NAMES) == tuple(G_LAD) and tuple(SHAPES) == tuple(G_SHAPES)


def test_unusable_files(tmp_path):
    # a directory where a file is expected, and a binary file where a text table is expected
    (tmp_path / "adir").mkdir()
    d = base_dict()
    d["materials"]["leaf"]["reflectance"] = "adir"
    with pytest.raises(SceneError, match=r"materials\.leaf\.reflectance: 'adir' is not a file"):
        load_scene(d, base_dir=str(tmp_path))
    (tmp_path / "rho.bin").write_bytes(bytes(range(256)) * 4)
    d["materials"]["leaf"]["reflectance"] = "rho.bin"
    with pytest.raises(SceneError, match="is not a text table"):
        load_scene(d, base_dir=str(tmp_path))
    (tmp_path / "p.nc").write_text("not netcdf")
    d = base_dict()
    d["materials"]["maple"] = {"kind": "fitted", "path": "p.nc"}
    with pytest.raises(SceneError, match=r"materials\.maple\.path: cannot read .* as NetCDF"):
        load_scene(d, base_dir=str(tmp_path))


def test_fitted_parameter_file(tmp_path):
    # a parameter file on a coarser grid is interpolated linearly at the bands (reference:
    # np.interp on the file's values), and a band outside the file's range is refused
    from canopyrt.leaves import leaf_parameters
    ds = leaf_parameters("oak", [500.0, 600.0, 900.0])
    ds.to_netcdf(tmp_path / "oak.nc", engine="h5netcdf")
    d = base_dict()
    d["materials"]["maple"] = {"kind": "fitted", "path": "oak.nc"}
    s = load_scene(d, base_dir=str(tmp_path))
    got = s.materials["maple"].parameters["kL"].values
    np.testing.assert_allclose(got, np.interp([550.0, 865.0], [500, 600, 900], ds["kL"].values))
    d["spectral"]["bands"] = [550.0, 950.0]
    with pytest.raises(SceneError, match=r"band 950 nm is outside the range of .*oak\.nc, 500-900 nm"):
        load_scene(d, base_dir=str(tmp_path))


def test_matched_lambertian_twin():
    # reference: the fitted leaf's own bihemispherical reflectance (each side) and transmittance,
    # computed here through canopyrt.bsdf directly
    from canopyrt.leaves import load_leaf
    d = base_dict()
    d["materials"]["twin_a"] = {"kind": "matched_lambertian", "leaf": "maple"}
    d["materials"]["twin_b"] = {"kind": "matched_lambertian", "of": "maple"}
    s = load_scene(d)
    leaf = load_leaf("maple", [550.0, 865.0], check=False)
    rf, tf = leaf.bihemispherical("front")
    rb, _ = leaf.bihemispherical("back")
    for name in ("twin_a", "twin_b"):
        m = s.materials[name]
        np.testing.assert_allclose(m.reflectance, rf, rtol=1e-12)
        np.testing.assert_allclose(m.back_reflectance, rb, rtol=1e-12)
        np.testing.assert_allclose(m.transmittance, tf, rtol=1e-12)
    d["materials"]["twin_c"] = {"kind": "matched_lambertian", "of": "leaf"}
    with pytest.raises(SceneError, match=r"materials\.twin_c\.of: 'leaf' is a lambertian material"):
        load_scene(d)
    d["materials"]["twin_c"] = {"kind": "matched_lambertian", "leaf": "maple", "of": "maple"}
    with pytest.raises(SceneError, match=r"materials\.twin_c: give one of .* not of and leaf"):
        load_scene(d)


def test_sun_from_time_and_place():
    # reference: the worked example of the NREL solar position algorithm (Reda & Andreas 2004,
    # Solar Energy 76:577, Table A5.1): 2003-10-17 12:30:30 at UTC-7, 39.742476 N, 105.1786 W,
    # 1830.14 m -> topocentric zenith 50.11162 deg, azimuth 194.34024 deg (their pressure and
    # temperature differ slightly from pvlib's defaults: 1e-3 deg of refraction)
    import datetime
    d = base_dict()
    d["illumination"] = {"time": datetime.datetime(2003, 10, 17, 12, 30, 30,
                                                   tzinfo=datetime.timezone(datetime.timedelta(hours=-7))),
                         "latitude": 39.742476, "longitude": -105.1786, "altitude": 1830.14}
    il = load_scene(d).illumination
    assert abs(il.sun_zenith - 50.11162) < 1e-3 and abs(il.sun_azimuth - 194.34024) < 1e-3
    d["illumination"]["time"] = "2003-10-17T12:30:30-07:00"     # the same as a string
    assert abs(load_scene(d).illumination.sun_zenith - 50.11162) < 1e-3
    for change, path, fragment in [
            ({"time": "2003-10-17T12:30:30"}, "illumination.time", "has no UTC offset"),
            ({"time": "2003-10-17T02:00:00-07:00"}, "illumination.time", "the sun is below the horizon"),
            ({"sun_zenith": 30.0}, "illumination.sun_zenith", "cannot be given with time"),
            ({"time": "noon"}, "illumination.time", "is not an ISO 8601 date-time")]:
        bad = copy.deepcopy(d)
        bad["illumination"].update(change)
        with pytest.raises(SceneError) as ei:
            load_scene(bad)
        assert ei.value.path == path and fragment in str(ei.value), str(ei.value)
    bad = base_dict()
    bad["illumination"]["latitude"] = 40.0
    with pytest.raises(SceneError, match=r"illumination\.latitude: is used with time"):
        load_scene(bad)


def _params_file(tmp_path, name="p.nc", wavelengths=(550.0, 650.0), **changes):
    """A fitted-leaf parameter file from the shipped maple set, with some values changed."""
    from canopyrt.leaves import leaf_parameters
    ds = leaf_parameters("maple", list(wavelengths)).copy(deep=True)
    for k, v in changes.items():
        ds[k][:] = v
    path = tmp_path / name
    ds.to_netcdf(path, engine="h5netcdf")
    return str(path)


def _fitted_scene(path):
    return {"plot": {"size": [2.0, 2.0]}, "spectral": {"bands": [550.0, 650.0]},
            "materials": {"leaf": {"kind": "fitted", "path": path},
                          "soil": {"kind": "lambertian", "reflectance": 0.1}},
            "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0}}


@pytest.mark.parametrize("changes, says", [
    ({"n": 0.5}, r"the BTDF \(kL, n, alpha, alpha2, beta\): n = 0\.5 at 550 nm is outside"),
    ({"front_n": 0.5}, r"the front BRDF: front_n = 0\.5 at 550 nm"),
    ({"back_alpha": 0.0}, r"the back BRDF: back_alpha = 0\.0 at 550 nm"),      # not the BTDF's alpha
    ({"alpha": 0.0}, r"the BTDF \(kL, n, alpha, alpha2, beta\): alpha = 0\.0 at 550 nm"),
    ({"kL": 0.9}, r"leaf albedo .* > 1 at 550 nm"),
])
def test_a_fitted_parameter_file_is_checked_naming_file_part_and_wavelength(tmp_path, changes, says):
    """Reference: the allowed ranges of the models and energy conservation (kL = 0.9 beside the
    maple's reflectance scatters more than all the light)."""
    path = _params_file(tmp_path, **changes)
    with pytest.raises(SceneError, match=r"^materials\.leaf\.path: .*p\.nc: " + says):
        load_scene(_fitted_scene(path))


def test_a_fitted_parameter_file_with_a_repeated_wavelength(tmp_path):
    import xarray as xr
    from canopyrt.leaves import leaf_parameters
    ds = leaf_parameters("maple", [550.0, 650.0])
    twice = xr.concat([ds, ds.isel(wavelength=[0])], dim="wavelength")
    path = tmp_path / "twice.nc"
    twice.to_netcdf(path, engine="h5netcdf")
    with pytest.raises(SceneError, match=r"gives wavelength 550 nm more than once"):
        load_scene(_fitted_scene(str(path)))
    load_scene(_fitted_scene(_params_file(tmp_path)))          # the file as shipped loads


def test_grid_shape_equals_a_brute_force_divisor_search():
    """Reference: every divisor pair of the count tried in turn (the rule before it took
    sqrt(count) steps), for counts 1-399 on square, oblong and odd plots."""
    import math
    from canopyrt.config.canopy import grid_shape

    def brute(count, plot):
        lx, ly = plot
        best = None
        for nx in range(1, count + 1):
            if count % nx == 0:
                ny = count // nx
                b = abs(math.log((lx / nx) / (ly / ny)))
                if best is None or b < best[0]:
                    best = (b, nx, ny)
        _, nx, ny = best
        return None if count > 3 and min(nx, ny) == 1 and max(lx, ly) / min(lx, ly) < 3 else (nx, ny)

    for plot in ((10.0, 10.0), (10.0, 20.0), (5.0, 50.0), (7.3, 3.1)):
        for count in range(1, 400):
            assert grid_shape(count, plot) == brute(count, plot), (count, plot)


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_huge_counts_are_refused_at_once():
    """Found by the fuzz test: a grid of 1e9 trees took minutes to load; views = 1 raised a
    TypeError. Both are now SceneErrors naming the key."""
    import copy
    import time
    d = load_scene(os.path.join(ROOT, "scenes", "quickstart.toml")).config
    trees = {"kind": "trees", "crown": "ellipsoid", "crown_radius": 1.0, "crown_height": 1.0,
             "positions": "grid", "count": 10 ** 9, "lai": 1.0, "size": 0.05, "material": "leaf"}
    t0 = time.perf_counter()
    with pytest.raises(SceneError, match=r"canopy\[1\]\.count: must be <= 1000000"):
        load_scene(dict(copy.deepcopy(d), canopy=d["canopy"] + [trees]), base_dir=os.path.join(ROOT, "scenes"))
    assert time.perf_counter() - t0 < 10
    brf = {"kind": "brf", "name": "b", "views": 1}
    with pytest.raises(SceneError, match=r"sensors\[1\]\.views: must be a list of \[zenith, azimuth\]"):
        load_scene(dict(copy.deepcopy(d), sensors=d["sensors"] + [brf]), base_dir=os.path.join(ROOT, "scenes"))
