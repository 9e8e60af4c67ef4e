"""Mesh import and export (:mod:`canopyrt.geometry.mesh`).

Every mesh is written by the test itself (OBJ text by hand, PLY/STL/GLB with trimesh's exporters
or by hand), so the expected triangles, groups and materials are known exactly. Coordinates are
multiples of 1/64 so that they are exact in float32 (STL, GLB) as well as in float64 and in the
shortest-decimal text of OBJ: comparisons of coordinates read back are exact. Reference areas
and normals are computed in the test with formulas independent of the module's (Lagrange's
identity for the area, explicit component formulas for the cross product), and transformed
coordinates are compared against rotations built with Rodrigues' formula or known images of
unit vectors. Floating-point comparisons of transformed values use 1e-12 (relative to the
coordinate magnitude, O(10)): a handful of float64 roundings of ~1e-15 each.
"""

from __future__ import annotations

import base64
import json
import math
import re

import numpy as np
import pytest
import trimesh

from canopyrt.geometry import mesh as mesh_module
from canopyrt.geometry.mesh import MeshData, load_mesh, write_mesh

TOL = 1e-12


# ------------------------------------------------------------------------------------- helpers

def _canopy():
    """A small canopy-like mesh: 2 groups, interleaved in triangle order, triangles facing up,
    down and sideways, several sharing vertices; plus one unused vertex."""
    rng = np.random.default_rng(7)
    v = np.round(rng.uniform(-3.0, 3.0, size=(14, 3)) * 64.0) / 64.0   # exact in float32
    v[:, 2] = np.abs(v[:, 2])
    t = np.array([[0, 1, 2], [2, 1, 3], [4, 5, 6], [6, 5, 0], [7, 8, 9],
                  [9, 8, 10], [10, 11, 12], [12, 11, 1], [3, 4, 12]], dtype=np.int64)
    # two hand-placed triangles with known orientation: a vertical one facing +x, one facing -z
    v[0] = [0.0, 0.0, 0.0]
    v[1] = [0.0, 1.0, 0.0]
    v[2] = [0.0, 0.0, 1.0]           # (v1-v0) x (v2-v0) = y x z = +x
    v[4] = [1.0, 0.0, 2.0]
    v[5] = [1.0, 1.0, 2.0]
    v[6] = [2.0, 0.0, 2.0]           # y x x = -z: faces down
    group = np.array([0, 1, 1, 0, 1, 0, 0, 1, 1], dtype=np.int64)
    return v, t, group, ["stem", "leaf blade"]


def _key(tri_vertices):
    """Canonical form of one triangle (3x3 coordinates): cyclic rotation starting at the
    smallest vertex; keeps the winding, forgets where the cycle starts."""
    rows = [tuple(map(float, r)) for r in tri_vertices]
    k = rows.index(min(rows))
    return tuple(rows[k:] + rows[:k])


def _triangle_set(vertices, triangles, labels=None):
    """Order-independent description of a mesh: {canonical triangle: label}."""
    vertices = np.asarray(vertices)
    out = {}
    for j, tri in enumerate(np.asarray(triangles)):
        key = _key(vertices[tri])
        assert key not in out, "test meshes have no duplicate triangles"
        out[key] = None if labels is None else labels[j]
    return out


def _ref_area(a, b, c):
    """Triangle area by Lagrange's identity: |u x w|^2 = |u|^2 |w|^2 - (u.w)^2."""
    u, w = np.subtract(b, a), np.subtract(c, a)
    return 0.5 * math.sqrt(max(u @ u * (w @ w) - (u @ w) ** 2, 0.0))


def _ref_normal(a, b, c):
    """Unit right-hand normal with the cross product written out component by component."""
    u, w = np.subtract(b, a), np.subtract(c, a)
    n = np.array([u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]])
    return n / math.sqrt(n @ n)


def _rodrigues(axis, angle_deg):
    """Rotation matrix about a unit axis (Rodrigues' formula), independent of the module."""
    k = np.asarray(axis, dtype=float)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    th = math.radians(angle_deg)
    return np.eye(3) + math.sin(th) * kx + (1.0 - math.cos(th)) * (kx @ kx)


def _write(path, text):
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------- round trip

@pytest.mark.parametrize("ext", ["obj", "ply"])
def test_round_trip_keeps_triangles_winding_groups_and_area(tmp_path, ext):
    """write_mesh -> load_mesh gives back the same oriented triangles (compared as sets of
    vertex cycles, so triangle and vertex order do not matter), their groups, the total area
    (Lagrange's identity) and the unit normals (explicit cross products)."""
    v, t, group, names = _canopy()
    path = tmp_path / f"canopy.{ext}"
    write_mesh(path, v, t, group, names)
    md = load_mesh(path)

    assert isinstance(md, MeshData)
    assert md.vertices.dtype == np.float64 and md.triangles.dtype == np.int64
    assert md.group.dtype == np.int64 and md.material.dtype == np.int64
    assert md.dropped_nonfinite == 0 and md.dropped_degenerate == 0
    assert md.source == str(path.resolve())
    # the unused vertex 13 is not kept
    assert len(md.vertices) == 13

    expected = _triangle_set(v, t, [names[g] for g in group])
    got = _triangle_set(md.vertices, md.triangles, [md.group_names[g] for g in md.group])
    assert got == expected                      # exact: coordinates are exact in the files
    assert sorted(md.group_names) == sorted(names)
    assert md.material_names == [""]

    ref_area = sum(_ref_area(*v[tri]) for tri in t)
    assert md.area() == pytest.approx(ref_area, rel=TOL)
    ref_normals = {_key(v[tri]): _ref_normal(*v[tri]) for tri in t}
    normals = md.normals()
    for j, tri in enumerate(md.triangles):
        np.testing.assert_allclose(normals[j], ref_normals[_key(md.vertices[tri])], atol=TOL)
    # the two hand-placed triangles face +x and -z
    keys = [_key(md.vertices[tri]) for tri in md.triangles]
    np.testing.assert_allclose(normals[keys.index(_key(v[t[0]]))], [1.0, 0.0, 0.0], atol=TOL)
    np.testing.assert_allclose(normals[keys.index(_key(v[t[2]]))], [0.0, 0.0, -1.0], atol=TOL)


def test_written_files_are_plain_obj_and_binary_ply(tmp_path):
    """Other tools must read the files: OBJ has one 'g' line per run of equal groups (6 runs in
    the test canopy's group order 0,1,1,0,1,0,0,1,1) and one 'v'/'f' line per vertex/triangle;
    trimesh's own PLY reader gets the same faces from the binary PLY."""
    v, t, group, names = _canopy()
    write_mesh(tmp_path / "c.obj", v, t, group, names)
    lines = (tmp_path / "c.obj").read_text().splitlines()
    assert sum(line.startswith("g ") for line in lines) == 6
    assert sum(line.startswith("v ") for line in lines) == len(v)
    assert sum(line.startswith("f ") for line in lines) == len(t)
    assert "g leaf blade" in lines

    write_mesh(tmp_path / "c.ply", v, t, group, names)
    assert (tmp_path / "c.ply").read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    tm = trimesh.load(tmp_path / "c.ply", process=False)
    np.testing.assert_array_equal(tm.faces, t)
    np.testing.assert_array_equal(tm.vertices, v)


def test_write_without_groups_gives_one_group_named_after_file(tmp_path):
    """Without groups the reader puts every triangle in one group named after the file stem."""
    v, t, _, _ = _canopy()
    for ext in ("obj", "ply"):
        write_mesh(tmp_path / f"plain.{ext}", v, t)
        md = load_mesh(tmp_path / f"plain.{ext}")
        assert md.group_names == ["plain"] and np.all(md.group == 0) and len(md.group) == len(t)


@pytest.mark.parametrize("ext", ["ply", "stl", "glb"])
def test_files_exported_by_trimesh(tmp_path, ext):
    """PLY, STL and GLB written by trimesh's exporters read back with the same oriented
    triangles (STL and GLB store float32: the coordinates are exact in float32)."""
    v, t, _, _ = _canopy()
    path = tmp_path / f"exported.{ext}"
    trimesh.Trimesh(v, t, process=False).export(path)
    md = load_mesh(path)
    assert _triangle_set(md.vertices, md.triangles) == _triangle_set(v, t)
    assert md.area() == pytest.approx(sum(_ref_area(*v[tri]) for tri in t), rel=TOL)
    if ext != "glb":
        assert md.group_names == ["exported"]


# --------------------------------------------------------------------------- groups, materials

OBJ_GROUPS = """\
# a small tree: objects, groups and materials written by hand
mtllib tree.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0.5 1.5 0
v 0 0 1
v 1 0 1
f 1 2 3
o tree
g trunk
usemtl bark
f 1 2 7
f 1 7 6
g crown leaves
usemtl leaf_sun
f 1/1 2/2 3/3 4/4
f 1//1 2//1 3//1 5//1 4//1
usemtl leaf_shade
f -7 -6 -5  # relative indices: vertices 1 2 3
g
f 6 7 3
o bush
usemtl leaf_sun
f 2 3 5
g trunk
s 1
f 4 5 6
"""
# expected per triangle, in file order (quad -> 2 triangles, pentagon -> 3 triangles):
OBJ_EXPECTED = (
    [("obj_groups", "")]                    # face before any o/g/usemtl: file stem, no material
    + [("trunk", "bark")] * 2
    + [("crown leaves", "leaf_sun")] * 2      # quad
    + [("crown leaves", "leaf_sun")] * 3      # pentagon
    + [("crown leaves", "leaf_shade")]
    + [("tree", "leaf_shade")]                # bare 'g': back to the object's group
    + [("bush", "leaf_sun")]
    + [("trunk", "leaf_sun")]                 # same group name in another object: same group
)


def _force(monkeypatch, parser):
    """Make load_mesh use one of the two OBJ parsers (vectorised or line by line)."""
    if parser == "lines":
        def refuse(*args):
            raise mesh_module._SlowPath
        monkeypatch.setattr(mesh_module, "_parse_obj_fast", refuse)
    else:
        def fail(*args):
            raise AssertionError("the vectorised parser should have read this file")
        monkeypatch.setattr(mesh_module, "_parse_obj_lines", fail)


@pytest.mark.parametrize("parser", ["fast", "lines", "auto"])
def test_obj_groups_and_materials_per_face(tmp_path, monkeypatch, parser):
    """Group and material of every triangle match the hand-written OBJ (counted from the text
    above), even without the referenced .mtl file; polygons are fan-triangulated with their
    winding kept; relative indices resolve to the vertices they name. Both OBJ parsers (the
    vectorised one and the line-by-line one) are checked against the same expectations, and
    the file with an inline comment (which only the line-by-line parser reads) as well."""
    if parser == "auto":
        text = OBJ_GROUPS
    else:
        text = OBJ_GROUPS.replace("  # relative indices: vertices 1 2 3", "")
        _force(monkeypatch, parser)
    md = load_mesh(_write(tmp_path / "obj_groups.obj", text))
    assert len(md.triangles) == len(OBJ_EXPECTED) == 12
    got = [(md.group_names[g], md.material_names[m]) for g, m in zip(md.group, md.material)]
    assert got == OBJ_EXPECTED
    assert md.group_names == ["obj_groups", "trunk", "crown leaves", "tree", "bush"]
    assert md.material_names == ["", "bark", "leaf_sun", "leaf_shade"]
    # per-group face counts against the text
    counts = {n: int(np.sum(md.group == k)) for k, n in enumerate(md.group_names)}
    assert counts == {"obj_groups": 1, "trunk": 3, "crown leaves": 6, "tree": 1, "bush": 1}

    # triangles in file order, as coordinates (fan from the first polygon vertex)
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 1.5, 0], [0, 0, 1], [1, 0, 1]],
                 dtype=float)
    faces = [[0, 1, 2], [0, 1, 6], [0, 6, 5], [0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 4],
             [0, 4, 3], [0, 1, 2], [5, 6, 2], [1, 2, 4], [3, 4, 5]]
    np.testing.assert_array_equal(md.vertices[md.triangles], p[np.array(faces)])
    # all horizontal faces are wound counter-clockwise seen from above: normal +z
    horizontal = [0, 3, 4, 5, 6, 7, 8, 10]
    np.testing.assert_allclose(md.normals()[horizontal], [[0.0, 0.0, 1.0]] * 8, atol=TOL)
    # areas: quad 1, pentagon 1 + 1/4 (unit square plus a triangle of base 1, height 1/2)
    crown_sun = (md.group == 2) & (md.material == 2)
    assert md.triangle_areas()[crown_sun].sum() == pytest.approx(2.25, rel=TOL)


def _random_obj(rng):
    """An OBJ text exercising what real exporters write: vertex blocks between face blocks,
    tabs, vertex colours and w, v/vt/vn face tokens, relative indices, polygons, 'fo', o/g/usemtl
    with and without names, ignored vn/s lines."""
    lines, nv = [], 0
    for _ in range(rng.integers(1, 6)):
        for _ in range(rng.integers(0, 8)):
            xyz = (rng.integers(-50, 50, 3) / 8).tolist()
            extra = [" 0.5 0.2 0.1", " 1.0", ""][rng.choice(3, p=[0.2, 0.1, 0.7])]
            sep = "\t" if rng.random() < 0.1 else " "
            lines.append("v" + sep + sep.join(map(repr, xyz)) + extra)
            nv += 1
        for _ in range(rng.integers(0, 10)):
            r = rng.random()
            if r < 0.1:
                lines.append("g " + str(rng.choice(["a", "b c", ""])))
            elif r < 0.2:
                lines.append("o " + str(rng.choice(["tree", "bush", ""])))
            elif r < 0.3:
                lines.append("usemtl " + str(rng.choice(["m1", "m 2", ""])))
            elif r < 0.4:
                lines.append(str(rng.choice(["s 1", "vn 0 0 1", "vt 0.5 0.5"])))
            elif nv:
                toks = []
                for i in rng.integers(1, nv + 1, rng.choice([3, 3, 3, 4, 5, 7])).tolist():
                    if rng.random() < 0.2:
                        i -= nv + 1                                  # the same vertex, relative
                    toks.append(str(i) + str(rng.choice(["", "", "/1", "//2", "/1/2"])))
                lines.append(("fo " if rng.random() < 0.05 else "f ") + " ".join(toks))
    return "\n".join(lines) + "\n"


def test_obj_parsers_agree():
    """The vectorised OBJ parser gives exactly what the line-by-line parser gives (the one
    checked face by face above) on 300 random files, and takes the vectorised path on them."""
    rng = np.random.default_rng(2024)
    for _ in range(300):
        text = _random_obj(rng)
        fast = mesh_module._parse_obj_fast(text, "stem", "random.obj")
        ref = mesh_module._parse_obj_lines(text, "stem", "random.obj")
        for a, b in zip(fast, ref):
            if isinstance(b, list):
                assert a == b
            else:
                assert a.dtype == b.dtype and a.shape == b.shape
                np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------- transforms

def _one_triangle_obj(tmp_path, name="t.obj"):
    return _write(tmp_path / name, "v 1 0 0\nv 0 1 0\nv 0 0 1\nv 2 3 5\nf 1 2 3\nf 1 2 4\n")


def test_transforms_against_rodrigues(tmp_path):
    """scale (per axis), rotate (x, then y, then z about fixed axes) and translate, compared
    with rotations composed from Rodrigues' formula in the same order."""
    path = _one_triangle_obj(tmp_path)
    file_v = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 3, 5]], dtype=float)
    scale, rot, tr = (0.5, 2.0, 3.0), (17.0, -41.0, 123.0), (10.0, -20.0, 0.25)
    md = load_mesh(path, scale=scale, rotate=rot, translate=tr)
    r = (_rodrigues([0, 0, 1], rot[2]) @ _rodrigues([0, 1, 0], rot[1])
         @ _rodrigues([1, 0, 0], rot[0]))
    expected = (r @ (file_v * scale).T).T + tr
    # coordinates up to ~30 m: a few roundings of 30 * 2.2e-16 each
    np.testing.assert_allclose(md.vertices, expected, atol=TOL * 30)
    # normals transform with the inverse transpose, R S^-1 n: the winding is kept (a flipped
    # winding would give the opposite vector)
    for j, tri in enumerate(([0, 1, 2], [0, 1, 3])):
        n = r @ (_ref_normal(*file_v[tri]) / np.array(scale))
        np.testing.assert_allclose(md.normals()[j], n / np.linalg.norm(n), atol=TOL)


def test_transform_order_by_known_images(tmp_path):
    """Images of unit vectors that tell the orders apart:
    - rotate=(90, 90, 0): Rx then Ry (fixed axes) sends +y -> +z -> +x (Ry after Rx as moving
      axes would give +z);
    - scale=(2, 1, 1), rotate=(0, 0, 90): +x -> (2, 0, 0) -> (0, 2, 0) (scale before rotate);
    - translate is added last, unscaled and unrotated."""
    path = _write(tmp_path / "units.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\n")
    md = load_mesh(path, rotate=(90.0, 90.0, 0.0))
    np.testing.assert_allclose(md.vertices, [[0, 0, 0], [0, 0, -1], [1, 0, 0], [0, -1, 0]],
                               atol=TOL)
    md = load_mesh(path, scale=(2.0, 1.0, 1.0), rotate=(0.0, 0.0, 90.0), translate=(1, 2, 3))
    np.testing.assert_allclose(md.vertices, [[1, 2, 3], [1, 4, 3], [0, 2, 3], [1, 2, 4]],
                               atol=TOL)
    # uniform scale s multiplies areas by s^2: area of the two unit right triangles is 1
    assert load_mesh(path, scale=0.01).area() == pytest.approx(1e-4, rel=TOL)


def test_up_y_converts_to_z_up_and_keeps_front_sides(tmp_path):
    """up='y' rotates +90 degrees about x before everything else: file +y -> +z, file +z -> -y,
    x unchanged. A leaf facing the file's up (+y) faces +z afterwards; scale acts on the
    converted axes (file +y -> (0, 0, 3) with scale=(1, 1, 3))."""
    # triangle in the file's x-z plane wound so that its normal is +y: (z x x) = +y
    path = _write(tmp_path / "yup.obj", "v 0 0 0\nv 0 0 1\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n")
    md = load_mesh(path, up="y")
    np.testing.assert_allclose(md.vertices, [[0, 0, 0], [0, -1, 0], [1, 0, 0], [0, 0, 1]],
                               atol=TOL)
    np.testing.assert_allclose(md.normals()[0], [0.0, 0.0, 1.0], atol=TOL)
    # second triangle: file normal x x y = +z (towards the viewer in a Y-up file) -> -y
    np.testing.assert_allclose(md.normals()[1], [0.0, -1.0, 0.0], atol=TOL)
    md = load_mesh(path, up="y", scale=(1.0, 1.0, 3.0))
    np.testing.assert_allclose(md.vertices[3], [0.0, 0.0, 3.0], atol=TOL)


# ---------------------------------------------------------------------------------- cleaning

BAD_OBJ = """\
v 0 0 0
v 1 0 0
v 0 1 0
v nan 0 0
v 0 inf 0
v 2 0 0
v 1 1 1
f 1 2 3
f 1 2 4
f 4 5 1
f 2 3 5
f 1 2 2
f 1 2 6
f 1 2 7
"""
# triangles 2, 3, 4 use a NaN/inf vertex; 5 repeats a vertex, 6 is collinear (area exactly 0):
# 3 non-finite, 2 zero-area, 2 good (areas 1/2 and sqrt(2)/2)


def test_nonfinite_and_zero_area_triangles_are_dropped_and_counted(tmp_path):
    """Counts are those built into BAD_OBJ; the remaining vertices are the 4 the two good
    triangles use (unused and NaN vertices removed); area = 1/2 + sqrt(2)/2."""
    md = load_mesh(_write(tmp_path / "bad.obj", BAD_OBJ))
    assert md.dropped_nonfinite == 3
    assert md.dropped_degenerate == 2
    assert len(md.triangles) == 2 and len(md.vertices) == 4
    assert np.all(np.isfinite(md.vertices))
    assert md.area() == pytest.approx(0.5 + math.sqrt(2.0) / 2.0, rel=TOL)
    np.testing.assert_array_equal(md.vertices[md.triangles],
                                  [[[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                                   [[0, 0, 0], [1, 0, 0], [1, 1, 1]]])


def test_degenerate_error_reports_counts(tmp_path):
    """degenerate='error' refuses the file and says how many triangles are bad and what to do."""
    path = _write(tmp_path / "bad.obj", BAD_OBJ)
    with pytest.raises(ValueError) as e:
        load_mesh(path, degenerate="error")
    msg = str(e.value)
    assert "3 triangles with a non-finite (NaN or inf) vertex coordinate" in msg
    assert "2 triangles with zero area" in msg
    assert "in bad.obj" in msg and 'set degenerate = "drop"' in msg

    path = _write(tmp_path / "leaves.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 2\n")
    with pytest.raises(ValueError, match=r'^1 triangle with zero area \(<= .* m\^2\) in '
                                         r'leaves.obj; clean the mesh or set degenerate = "drop"$'):
        load_mesh(path, degenerate="error")


def test_area_tolerance(tmp_path):
    """Default tolerance 1e-12 * diagonal^2 (here diagonal sqrt(2): 2e-12 m^2) keeps a sliver of
    area 1e-6 m^2; area_tol=1e-5 drops it; area_tol=0 drops only exact zeros. The sliver:
    base 1, height 2e-6 -> area 1e-6."""
    path = _write(tmp_path / "sliver.obj",
                  "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0.5 2e-6 0\nf 1 2 3\nf 1 2 4\nf 1 2 2\n")
    md = load_mesh(path)
    assert (len(md.triangles), md.dropped_degenerate) == (2, 1)
    assert md.triangle_areas()[1] == pytest.approx(1e-6, rel=1e-9)
    md = load_mesh(path, area_tol=1e-5)
    assert (len(md.triangles), md.dropped_degenerate) == (1, 2)
    md = load_mesh(path, area_tol=0.0)
    assert (len(md.triangles), md.dropped_degenerate) == (2, 1)


def test_all_triangles_bad(tmp_path):
    """A file whose triangles are all degenerate (or all non-finite) is refused."""
    path = _write(tmp_path / "flat.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\n")
    with pytest.raises(ValueError, match=r"all 2 triangles of '.*flat.obj' are degenerate "
                                         r"\(2 with zero area"):
        load_mesh(path)
    path = _write(tmp_path / "nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match=r"all 1 triangles of .* non-finite"):
        load_mesh(path)


# ---------------------------------------------------------------------------------- errors

def test_missing_file(tmp_path):
    path = tmp_path / "nowhere" / "tree.obj"
    with pytest.raises(FileNotFoundError, match=f"^no such mesh file '{re.escape(str(path))}'$"):
        load_mesh(path)


@pytest.mark.parametrize("name,text,n", [
    ("empty.obj", "", 0),
    ("comments.obj", "# nothing here\nmtllib a.mtl\n", 0),
    ("points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", 3),
    ("points.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n", 3),
])
def test_files_without_triangles(tmp_path, name, text, n):
    """Empty files and point clouds have nothing to trace: the message says so and how many
    vertices were found (n, counted from the text)."""
    with pytest.raises(ValueError, match=rf"contains no triangles \({n} vertices and no faces"):
        load_mesh(_write(tmp_path / name, text))


def test_unsupported_and_unreadable_files(tmp_path):
    with pytest.raises(ValueError, match=r"unsupported mesh format '.dae'.*supported are "
                                         r"\.obj, \.ply, \.stl, \.glb, \.gltf"):
        load_mesh(_write(tmp_path / "tree.dae", "<xml/>"))
    with pytest.raises(ValueError, match=r"cannot read mesh file '.*broken.glb' as GLB"):
        load_mesh(_write(tmp_path / "broken.glb", "not a glb"))
    with pytest.raises(ValueError, match=r"cannot read mesh file '.*broken.ply' as PLY"):
        load_mesh(_write(tmp_path / "broken.ply", "not a ply"))
    with pytest.raises(ValueError, match=r"broken.obj, line 2: a vertex needs 3 coordinates"):
        load_mesh(_write(tmp_path / "broken.obj", "v 0 0 0\nv 1 x 0\n"))
    with pytest.raises(ValueError, match=r"uses vertex 4 but the file defines only 3 vertices"):
        load_mesh(_write(tmp_path / "range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"))
    with pytest.raises(ValueError, match=r"line 4: vertex index 0 .* indices start at 1"):
        load_mesh(_write(tmp_path / "zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"))
    with pytest.raises(ValueError, match=r"line 2: a face needs at least 3 vertices"):
        load_mesh(_write(tmp_path / "short.obj", "v 0 0 0\nf 1 1\n"))


@pytest.mark.parametrize("kwargs,match", [
    ({"scale": 0.0}, r"scale must be finite and > 0"),
    ({"scale": -0.01}, r"scale must be finite and > 0"),
    ({"scale": float("nan")}, r"scale must be finite and > 0"),
    ({"scale": (1.0, 2.0)}, r"scale must be a number or 3 numbers"),
    ({"scale": (1.0, 0.0, 1.0)}, r"scale must be finite and > 0"),
    ({"rotate": (0.0, 90.0)}, r"rotate must be 3 numbers"),
    ({"rotate": (0.0, float("inf"), 0.0)}, r"rotate must be finite"),
    ({"translate": 5.0}, r"translate must be 3 numbers"),
    ({"up": "x"}, r"up must be 'z' .* or 'y'"),
    ({"degenerate": "keep"}, r"degenerate must be 'drop' .* or 'error'"),
    ({"area_tol": -1.0}, r"area_tol must be a finite number of m\^2 >= 0"),
])
def test_bad_arguments(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        load_mesh(_one_triangle_obj(tmp_path), **kwargs)


def test_write_mesh_rejects_bad_input(tmp_path):
    v, t, group, names = _canopy()
    with pytest.raises(ValueError, match=r"cannot write mesh format '.stl'.*\.obj or \.ply"):
        write_mesh(tmp_path / "c.stl", v, t)
    bad = v.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"vertices contain NaN or inf"):
        write_mesh(tmp_path / "c.obj", bad, t)
    with pytest.raises(ValueError, match=r"triangle vertex indices must be in \[0, 14\)"):
        write_mesh(tmp_path / "c.obj", v, t + 10)
    with pytest.raises(ValueError, match=r"group ids go up to 1 but only 1 group_names"):
        write_mesh(tmp_path / "c.obj", v, t, group, names[:1])
    with pytest.raises(ValueError, match=r"a group name must be a non-empty single-line"):
        write_mesh(tmp_path / "c.obj", v, t, group, ["a", "b\nc"])


# ---------------------------------------------------------------------------------- GLB, glTF

def test_glb_node_transforms_groups_and_materials(tmp_path):
    """A GLB (exported by trimesh) with the same leaf mesh at three nodes: translated and
    rotated, scaled, and mirrored. Each triangle appears at its node's transform (applied here
    by hand); groups are node names, materials the glTF material names; the mirrored copy keeps
    its front side: its normal is M n (without the winding flip it would be -M n)."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5], [1, 1, 0.25]])
    f = np.array([[0, 1, 2], [1, 3, 2]])
    leaf = trimesh.Trimesh(v, f, process=False)
    leaf.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.PBRMaterial(name="leaf_front"))
    rot = np.eye(4)
    rot[:3, :3] = _rodrigues([0, 0, 1], 90.0)
    moved = rot.copy()
    moved[:3, 3] = [10.0, 0.0, 2.0]
    scaled = np.diag([2.0, 2.0, 2.0, 1.0])
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    scene = trimesh.Scene()
    for node, m in (("moved", moved), ("scaled", scaled), ("mirrored", mirror)):
        scene.add_geometry(leaf, node_name=node, geom_name="leaf", transform=m)
    path = tmp_path / "plants.glb"
    scene.export(path)

    md = load_mesh(path)
    assert sorted(md.group_names) == ["mirrored", "moved", "scaled"]
    assert md.material_names == ["leaf_front"] and np.all(md.material == 0)
    normals = md.normals()
    for node, m in (("moved", moved), ("scaled", scaled), ("mirrored", mirror)):
        sel = np.flatnonzero(md.group == md.group_names.index(node))
        expected = v @ m[:3, :3].T + m[:3, 3]
        # reference: {triangle's vertex set: M n normalised}, the winding is checked through the
        # normals; rounding to 1e-9 removes the ~1e-16 noise of cos(90 deg) and is far from any
        # rounding boundary (coordinates are multiples of 1/4)
        def unordered(x):
            return tuple(sorted(map(tuple, (np.round(x, 9) + 0.0).tolist())))
        ref = {}
        for t in f:
            n = m[:3, :3] @ _ref_normal(*v[t])
            ref[unordered(expected[t])] = n / np.linalg.norm(n)
        got = {unordered(md.vertices[md.triangles[j]]): normals[j] for j in sel}
        assert got.keys() == ref.keys()
        for k in ref:
            np.testing.assert_allclose(got[k], ref[k], atol=TOL)
    # the mirror flips z: the leaves there face down (reference normals have z < 0)
    assert np.all(normals[md.group == md.group_names.index("mirrored")][:, 2] < 0)


def _gltf(tmp_path):
    """Hand-written glTF 2.0 (embedded buffer): node 'tree' (translation (1, 2, 3)) with child
    'crown' (rotation 90 degrees about z as the quaternion (0, 0, sin 45, cos 45), scale 2)
    holding one mesh with two primitives (materials 'leaf' and 'stem')."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype="<f4")
    idx = np.array([0, 1, 2, 1, 3, 2, 0, 1, 3], dtype="<u4")   # primitive 0: 2 tris, 1: 1 tri
    blob = pos.tobytes() + idx.tobytes()
    s = math.sqrt(0.5)
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "tree", "translation": [1.0, 2.0, 3.0], "children": [1]},
                  {"name": "crown", "rotation": [0.0, 0.0, s, s], "scale": [2.0, 2.0, 2.0],
                   "mesh": 0}],
        "meshes": [{"name": "crown_mesh", "primitives": [
            {"attributes": {"POSITION": 0}, "indices": 1, "material": 0},
            {"attributes": {"POSITION": 0}, "indices": 2, "material": 1}]}],
        "materials": [{"name": "leaf"}, {"name": "stem"}],
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                     + base64.b64encode(blob).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48},
                        {"buffer": 0, "byteOffset": 48, "byteLength": 36}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "byteOffset": 0, "componentType": 5125, "count": 6,
             "type": "SCALAR"},
            {"bufferView": 1, "byteOffset": 24, "componentType": 5125, "count": 3,
             "type": "SCALAR"}],
    }
    path = tmp_path / "tree.gltf"
    path.write_text(json.dumps(doc))
    return path, pos.astype(float)


def test_gltf_node_hierarchy_and_primitives(tmp_path):
    """World transform = parent (translation) times child (T R S, glTF order); known images:
    (1, 0, 0) -> scale 2 -> (2, 0, 0) -> rotate 90 about z -> (0, 2, 0) -> + (1, 2, 3).
    A mesh with two primitives is one group named after its node (not a generated frame name)
    and keeps a material per primitive. up='y' is then applied on top (file +y -> +z)."""
    path, pos = _gltf(tmp_path)
    md = load_mesh(path)
    assert md.group_names == ["crown"] and np.all(md.group == 0)
    got = sorted((md.material_names[m], int(n)) for m, n in
                 zip(*np.unique(md.material, return_counts=True)))
    assert got == [("leaf", 2), ("stem", 1)]
    world = {(0, 0, 0): (1, 2, 3), (1, 0, 0): (1, 4, 3),
             (0, 1, 0): (-1, 2, 3), (1, 1, 0): (-1, 4, 3)}
    expected = {tuple(map(float, world[tuple(map(int, p))])) for p in pos}
    assert {tuple(map(float, r)) for r in np.round(md.vertices, 12)} == expected
    assert md.area() == pytest.approx(3 * 0.5 * 4.0, rel=TOL)       # 3 triangles of area 2
    np.testing.assert_allclose(md.normals(), [[0.0, 0.0, 1.0]] * 3, atol=TOL)

    md = load_mesh(path, up="y")                  # (x, y, z) -> (x, -z, y)
    assert {tuple(map(float, r)) for r in np.round(md.vertices, 12)} == \
        {(x, -z, y) for x, y, z in expected}
    np.testing.assert_allclose(md.normals(), [[0.0, -1.0, 0.0]] * 3, atol=TOL)


# ------------------------------------------------------------------------ texture coordinates

def _uv_quad_obj(path, angle_deg, extra=""):
    """A unit square in z = 0.5, two triangles, with texture coordinates ``u = x cos a + y sin a``,
    ``v = -x sin a + y cos a`` (the square's ``(x, y)`` turned by ``-a``), so that ``dP/du`` is
    ``(cos a, sin a, 0)`` and ``dP/dv`` is ``(-sin a, cos a, 0)`` (a rotation's inverse is its
    transpose)."""
    a = math.radians(angle_deg)
    xy = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    lines = [f"v {x} {y} 0.5" for x, y in xy]
    lines += [f"vt {x * math.cos(a) + y * math.sin(a)} {-x * math.sin(a) + y * math.cos(a)}" for x, y in xy]
    lines += ["f 1/1 2/2 3/3", "f 1/-4 3/-2 4/-1", extra]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.mark.parametrize("angle", [0.0, 30.0, 115.0])
def test_texture_tangents_follow_the_texture_axes(tmp_path, angle):
    # reference: the texture map written by construction (absolute and relative vt indices)
    md = load_mesh(_uv_quad_obj(tmp_path / "q.obj", angle), uv=True)
    a = math.radians(angle)
    du, dv = np.array([math.cos(a), math.sin(a), 0.0]), np.array([-math.sin(a), math.cos(a), 0.0])
    for axis, ref in (("u", du), ("v", dv)):
        t = md.texture_tangents(axis)
        assert t.shape == (2, 3)
        np.testing.assert_allclose(np.abs(t @ ref), 1.0, atol=1e-12)      # the line; the sign is free
    # scaling the mesh unevenly bends the tangent as the surface's map: dP/dv of (2x, y)
    md2 = load_mesh(_uv_quad_obj(tmp_path / "q.obj", angle), uv=True, scale=(2.0, 1.0, 1.0))
    ref = dv * np.array([2.0, 1.0, 0.0])
    np.testing.assert_allclose(np.abs(md2.texture_tangents("v") @ (ref / np.linalg.norm(ref))), 1.0, atol=1e-12)


def test_faces_without_texture_coordinates_have_no_tangent(tmp_path):
    p = _uv_quad_obj(tmp_path / "q.obj", 30.0, extra="v 0 0 1\nf 1 2 5\nf 1//1 5//1 2//1")
    md = load_mesh(p, uv=True)
    assert md.uv.shape == (4, 3, 2) and np.isnan(md.uv[2:]).all() and np.isfinite(md.uv[:2]).all()
    t = md.texture_tangents("v")
    assert np.isfinite(t[:2]).all() and np.isnan(t[2:]).all()
    # without uv=True nothing is read and the tangents say how to get them
    plain = load_mesh(p)
    assert plain.uv is None
    with pytest.raises(ValueError, match="uv=True"):
        plain.texture_tangents("v")
    with pytest.raises(ValueError, match="'u' or 'v'"):
        md.texture_tangents("w")
    np.testing.assert_array_equal(plain.triangles, md.triangles)        # same triangles either way


def test_collinear_texture_coordinates_and_bad_indices(tmp_path):
    p = tmp_path / "c.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 2 0\nf 1/1 2/2 3/3\n")
    assert np.isnan(load_mesh(str(p), uv=True).texture_tangents("v")).all()
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/3\n")
    with pytest.raises(ValueError, match="texture coordinate 3 but the file defines only 1"):
        load_mesh(str(p), uv=True)
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/-2 2/1 3/1\n")
    with pytest.raises(ValueError, match="line 5: texture index -2"):
        load_mesh(str(p), uv=True)


def test_glb_texture_coordinates(tmp_path):
    # reference: a mesh exported by trimesh with known per-vertex uv; glTF flips v, which only
    # turns the tangent's sign
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])     # u along y, v along x
    m = trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=uv), process=False)
    path = str(tmp_path / "q.glb")
    m.export(path)
    md = load_mesh(path, uv=True)
    np.testing.assert_allclose(np.abs(md.texture_tangents("v") @ [1.0, 0.0, 0.0]), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.abs(md.texture_tangents("u") @ [0.0, 1.0, 0.0]), 1.0, atol=1e-6)
