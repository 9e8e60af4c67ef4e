"""Plant meshes from files: OBJ, PLY, STL, GLB and glTF in, OBJ and PLY out.

::

    from canopyrt.geometry.mesh import load_mesh, write_mesh
    tree = load_mesh("birch.obj", scale=0.01, up="y", translate=(5.0, 5.0, 0.0))
    tree.group_names                       # e.g. ['trunk', 'leaves'] ('g' names of the file)
    tree.area()                            # one-sided area of all triangles, m^2
    write_mesh("canopy.obj", vertices, triangles, group, ["trunk", "leaves"])

:func:`load_mesh` returns a :class:`MeshData`: every triangle of the file (polygons are
fan-triangulated) with its group and material, in metres, Z-up, after the optional transforms,
and without the triangles that cannot be traced (non-finite or zero-area ones, counted).

How each format is read
-----------------------
- **OBJ** is parsed here (vectorised with numpy: a few seconds per million triangles) so that
  every face keeps its group, its material and its place in the file (trimesh's OBJ loader
  regroups faces by material and forgets ``usemtl`` names that no ``.mtl`` file defines).
  Polygons are fan-triangulated from their first vertex (exact for convex polygons). A face's
  group is the name of the last ``g`` statement (several names on one ``g`` line are joined
  with one space); an ``o`` statement starts an object whose faces belong to a group named
  after the object until the next ``g``; a bare ``g`` returns to the object's group; faces
  outside any ``o``/``g`` belong to a group named after the file stem. The material is the
  name of the last ``usemtl`` (``""`` before any). Negative (relative) vertex indices are
  supported; ``vn`` indices, vertex colours, ``mtllib``, ``s``, ``l`` and ``p`` lines are
  ignored, and so are ``vt`` texture coordinates unless ``load_mesh(..., uv=True)`` asks for
  them (an anisotropic leaf lobe takes its midrib from them).
- **GLB / glTF** are read with trimesh (``process=False``, so nothing is merged, reordered or
  dropped). Each node's world transform is applied; a node whose transform mirrors
  (determinant < 0) has its triangles' winding reversed, as the glTF specification asks, so that
  front faces stay front faces. The group of a triangle is the name of the node that holds its
  mesh (unnamed nodes are named by their index); the material is the glTF material's name
  (``""`` if it has none). glTF files are Y-up by specification: pass ``up="y"``.
- **PLY / STL** are read with trimesh (``process=False``). STL has no groups: one group named
  after the file stem. PLY likewise, unless its faces carry an integer property ``group`` (as
  :func:`write_mesh` writes), which then gives the group of each face, named by the header
  lines ``comment group <id> <name>`` (``"group<id>"`` where there is none). No materials
  (``""``).

Cleaning
--------
After the transforms, a triangle with a non-finite (NaN or inf) vertex coordinate is dropped
and counted in ``dropped_nonfinite``; of the others, one whose area is ``<= area_tol`` is dropped
and counted in ``dropped_degenerate``. The default ``area_tol`` is ``1e-12 * D**2`` with ``D``
the diagonal of the bounding box of the finite vertices (m): far above the rounding noise of
float64 cross products (~``1e-16 * D**2``) and far below any real leaf facet. Vertices that no
remaining triangle uses are removed (the others keep their order), so ``vertices`` holds no
NaN. Vertices are never merged. Group and material names are kept even if all their triangles
were dropped.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["MeshData", "load_mesh", "write_mesh", "SUPPORTED_FORMATS", "WRITE_FORMATS"]

SUPPORTED_FORMATS = ("obj", "ply", "stl", "glb", "gltf")
"""File extensions :func:`load_mesh` reads (case-insensitive)."""

WRITE_FORMATS = ("obj", "ply")
"""File extensions :func:`write_mesh` writes."""

_RELATIVE_AREA_TOL = 1e-12


@dataclass(repr=False, eq=False)
class MeshData:
    """Triangles loaded from a mesh file, with a group and a material per triangle.

    ``vertices`` (V, 3) float64 in metres (Z-up, after the transforms of :func:`load_mesh`);
    ``triangles`` (T, 3) int64 indices into ``vertices``, wound so that the right-hand normal
    ``(v1 - v0) x (v2 - v0)`` is the front side as the file defines it; ``group`` (T,) int64
    indices into ``group_names``; ``material`` (T,) int64 indices into ``material_names``
    (``""`` is the name of "no material"). ``dropped_nonfinite`` and ``dropped_degenerate``
    count the triangles removed while loading; ``source`` is the absolute path of the file.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    group: np.ndarray
    group_names: list[str]
    material: np.ndarray
    material_names: list[str]
    dropped_nonfinite: int = 0
    dropped_degenerate: int = 0
    source: str = ""
    face: np.ndarray | None = None
    """(T,) each triangle's index among the file's triangles (polygons split in file order,
    dropped triangles counted), so that results join back to the file; None: 0 .. T-1."""
    uv: np.ndarray | None = None
    """(T, 3, 2) texture coordinates ``(u, v)`` of each triangle's corners (NaN where the file
    gives none), read with ``load_mesh(..., uv=True)``; None otherwise."""

    def _cross_products(self) -> np.ndarray:
        v = np.asarray(self.vertices, dtype=np.float64)
        t = np.asarray(self.triangles, dtype=np.int64)
        return np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])

    def faces(self) -> np.ndarray:
        """(T,) each triangle's index among the file's triangles (:attr:`face`; 0 .. T-1 when
        it was not recorded)."""
        if self.face is not None:
            return np.asarray(self.face, dtype=np.int64)
        return np.arange(np.asarray(self.triangles).shape[0], dtype=np.int64)

    def triangle_areas(self) -> np.ndarray:
        """One-sided area of each triangle, (T,) float64 in m^2."""
        return 0.5 * np.linalg.norm(self._cross_products(), axis=1)

    def area(self) -> float:
        """Total one-sided area of all triangles, m^2."""
        return float(self.triangle_areas().sum())

    def normals(self) -> np.ndarray:
        """Unit front normal of each triangle, (T, 3) float64: ``(v1 - v0) x (v2 - v0)``
        normalised (right-hand rule)."""
        c = self._cross_products()
        return c / np.linalg.norm(c, axis=1)[:, None]

    def texture_tangents(self, axis: str = "v") -> np.ndarray:
        """(T, 3) unit direction, in the mesh's frame, in which the texture coordinate ``axis``
        (``"u"`` or ``"v"``) grows across each triangle: ``dP/du`` or ``dP/dv`` of the affine map
        from a triangle's texture coordinates to its corners, the tangent renderers orient
        anisotropic surfaces by. NaN where a corner has no texture coordinate or the triangle's
        are degenerate (collinear in the texture). A leaf texture drawn with the leaf upright has
        its midrib along ``v``; only the line matters to a lobe, not its sign."""
        if axis not in ("u", "v"):
            raise ValueError(f"axis must be 'u' or 'v' (a texture coordinate), got {axis!r}")
        if self.uv is None:
            raise ValueError(f"{os.path.basename(self.source) or 'this mesh'} was loaded without texture "
                             "coordinates: load it with uv=True")
        v = np.asarray(self.vertices, dtype=np.float64)
        t = np.asarray(self.triangles, dtype=np.int64)
        e1 = v[t[:, 1]] - v[t[:, 0]]
        e2 = v[t[:, 2]] - v[t[:, 0]]
        d1 = self.uv[:, 1] - self.uv[:, 0]
        d2 = self.uv[:, 2] - self.uv[:, 0]
        det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
        if axis == "u":
            g = d2[:, 1:2] * e1 - d1[:, 1:2] * e2        # det * dP/du
        else:
            g = d1[:, 0:1] * e2 - d2[:, 0:1] * e1        # det * dP/dv
        scale = np.maximum(np.sum(d1 * d1, axis=1), np.sum(d2 * d2, axis=1))
        with np.errstate(invalid="ignore", divide="ignore"):
            ok = np.isfinite(det) & (np.abs(det) > 1e-12 * scale)
            out = g / np.linalg.norm(g, axis=1, keepdims=True)
        out[~ok] = np.nan
        return out

    def __repr__(self) -> str:
        return (f"MeshData({os.path.basename(self.source)!r}, {len(self.vertices)} vertices, "
                f"{len(self.triangles)} triangles, groups={self.group_names!r}, "
                f"materials={self.material_names!r}, area={self.area():.6g} m^2)")


# ----------------------------------------------------------------------------------- transforms

def _cos_sin_deg(a: float) -> tuple[float, float]:
    """cos and sin of ``a`` degrees, exact for multiples of 90 degrees."""
    r = a % 360.0
    exact = {0.0: (1.0, 0.0), 90.0: (0.0, 1.0), 180.0: (-1.0, 0.0), 270.0: (0.0, -1.0)}
    if r in exact:
        return exact[r]
    t = math.radians(a)
    return math.cos(t), math.sin(t)


def _rotation_matrix(rotate_deg) -> np.ndarray:
    """Rotation by ``rotate_deg[0]`` degrees about x, then ``[1]`` about y, then ``[2]`` about z
    (extrinsic, fixed axes): ``Rz @ Ry @ Rx``."""
    cx, sx = _cos_sin_deg(rotate_deg[0])
    cy, sy = _cos_sin_deg(rotate_deg[1])
    cz, sz = _cos_sin_deg(rotate_deg[2])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


# +90 degrees about x: +y (the file's up) becomes +z, +z becomes -y; determinant +1
_Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _vector3(value, name: str, example: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 3 numbers, got {value!r}; "
                         f"give e.g. {name}={example}") from None
    if a.shape != (3,):
        raise ValueError(f"{name} must be 3 numbers, got {value!r}; give e.g. {name}={example}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return a


def _check_scale(scale) -> np.ndarray:
    try:
        a = np.asarray(scale, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape not in ((), (3,)) or isinstance(scale, (bool, np.bool_)):
        raise ValueError(f"scale must be a number or 3 numbers (metres per file unit), got "
                         f"{scale!r}; give e.g. scale=0.01 for a file in centimetres")
    if not np.all(np.isfinite(a)) or np.any(a <= 0.0):
        raise ValueError(f"scale must be finite and > 0 (metres per file unit), got {scale!r}; "
                         "give e.g. scale=0.01 for a file in centimetres (to mirror a mesh, "
                         "edit the file: a negative scale would turn leaves inside out)")
    return np.broadcast_to(a, (3,)).copy()


# ----------------------------------------------------------------------------------- OBJ reader

def _read_obj(path: str, stem: str, uv: bool = False):
    """Parse an OBJ file: (vertices (V,3), triangles (T,3), group ids, group names, material
    ids, material names), polygons fan-triangulated, triangles in file order; with ``uv``, also
    the texture coordinates of each triangle's corners (T, 3, 2), NaN where a corner has none
    (read by the line-by-line parser)."""
    with open(path, "rb") as f:
        data = f.read()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    text = text.replace("\\\r\n", " ").replace("\\\n", " ")      # line continuations
    name = os.path.basename(path)
    if uv:
        return _parse_obj_lines(text, stem, name, uv=True)
    try:
        return _parse_obj_fast(text, stem, name)
    except _SlowPath:
        # anything unusual (inline comments, non-ASCII, malformed lines): the line-by-line
        # parser, which gives the same result or an error with its line number
        return _parse_obj_lines(text, stem, name)


_AFTER_SLASH = re.compile(r"/\S*")     # the vt/vn parts of 'f v/vt/vn' tokens


class _SlowPath(Exception):
    """The vectorised OBJ parser cannot handle this file."""


_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True


def _tokens_per_line(buf: np.ndarray, n_lines: int) -> np.ndarray:
    """Whitespace-separated tokens on each of the ``n_lines`` lines of an ASCII byte buffer."""
    sep = _WHITESPACE[buf]
    start = ~sep
    start[1:] &= sep[:-1]
    starts = np.flatnonzero(start)
    newlines = np.flatnonzero(buf == 10)
    before = np.searchsorted(starts, newlines)       # tokens before each line break
    return np.diff(np.concatenate(([0], before, [len(starts)])))


def _numbers(lines: list[str], dtype):
    """Numbers after the keyword of each line (every line starts with a 1-character keyword and
    a space): (flat values, count per line)."""
    joined = "\n".join(lines)
    if "#" in joined:
        raise _SlowPath
    try:
        buf = np.frombuffer(joined.encode("ascii"), dtype=np.uint8).copy()
    except UnicodeEncodeError:
        raise _SlowPath from None
    buf[0] = 32
    buf[np.flatnonzero(buf == 10) + 1] = 32          # blank the keyword of every line
    counts = _tokens_per_line(buf, len(lines))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            values = np.fromstring(buf.tobytes(), dtype=dtype, sep=" ")
        except (ValueError, DeprecationWarning):
            raise _SlowPath from None
    if len(values) != counts.sum():
        raise _SlowPath
    return values, counts


def _parse_obj_fast(text: str, stem: str, name: str):
    """Vectorised OBJ parser: one Python pass sorting lines, numpy for the numbers."""
    vlines: list[str] = []
    flines: list[str] = []
    vapp, fapp = vlines.append, flines.append
    blocks: list[tuple[int, int]] = []      # (first face, vertices defined before it)
    marks: list[tuple[int, str, str]] = []  # (first face affected, 'g'/'o'/'m', name)
    after_vertex = True
    for line in text.splitlines():
        c = line[:2]
        if c == "v ":
            vapp(line)
            after_vertex = True
            continue
        if c == "f ":
            if after_vertex:
                blocks.append((len(flines), len(vlines)))
                after_vertex = False
            fapp(line)
            continue
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "v":
            vapp("v " + " ".join(parts[1:]))
            after_vertex = True
        elif key == "f" or key == "fo":
            if after_vertex:
                blocks.append((len(flines), len(vlines)))
                after_vertex = False
            fapp("f " + " ".join(parts[1:]))
        elif key == "g" or key == "o" or key == "usemtl":
            marks.append((len(flines), key, " ".join(parts[1:])))
    nv = len(vlines)
    if nv:
        vals, counts = _numbers(vlines, np.float64)
        if counts.min() < 3:
            raise _SlowPath
        if np.all(counts == 3):
            vertices = vals.reshape(-1, 3)
        else:                                    # w or colours after x y z
            first = np.cumsum(counts) - counts
            vertices = vals[first[:, None] + np.arange(3)]
    else:
        vertices = np.zeros((0, 3))
    nf = len(flines)
    if nf == 0:
        return (vertices, np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64), [],
                np.zeros(0, dtype=np.int64), [])
    ftext = flines
    if any("/" in f for f in flines):
        ftext = [_AFTER_SLASH.sub("", f) for f in flines]
    idx, counts = _numbers(ftext, np.int64)
    if counts.min() < 3 or np.any(idx == 0):
        raise _SlowPath
    if np.any(idx < 0):
        starts = np.array([b[0] for b in blocks], dtype=np.int64)
        defined = np.array([b[1] for b in blocks], dtype=np.int64)
        face_nv = defined[np.searchsorted(starts, np.arange(nf), side="right") - 1]
        nv_each = np.repeat(face_nv, counts)
        idx = np.where(idx > 0, idx - 1, nv_each + idx)
        if idx.min() < 0:
            raise _SlowPath
    else:
        idx = idx - 1
    # fan triangulation, triangles in file order
    ntri = counts - 2
    tri_first = np.cumsum(ntri) - ntri
    val_first = np.cumsum(counts) - counts
    triangles = np.empty((int(ntri.sum()), 3), dtype=np.int64)
    for n in np.unique(counts):
        sel = np.flatnonzero(counts == n)
        base, out = val_first[sel], tri_first[sel]
        for k in range(int(n) - 2):
            triangles[out + k, 0] = idx[base]
            triangles[out + k, 1] = idx[base + k + 1]
            triangles[out + k, 2] = idx[base + k + 2]
    if triangles.max() >= nv:
        raise ValueError(f"{name}: a face uses vertex {int(triangles.max()) + 1} but the file "
                         f"defines only {nv} vertices; fix the face indices")
    # group and material of each run of faces between two g/o/usemtl statements
    groups: dict[str, int] = {}
    materials: dict[str, int] = {}
    object_name, group_name, material_name = stem, stem, ""
    face_group = np.empty(nf, dtype=np.int64)
    face_mat = np.empty(nf, dtype=np.int64)
    bounds = [m[0] for m in marks] + [nf]
    first = 0
    for k in range(len(marks) + 1):
        last = bounds[k]
        if last > first:
            face_group[first:last] = groups.setdefault(group_name, len(groups))
            face_mat[first:last] = materials.setdefault(material_name, len(materials))
            first = last
        if k < len(marks):
            _, key, label = marks[k]
            if key == "g":
                group_name = label or object_name
            elif key == "o":
                object_name = label or stem
                group_name = object_name
            else:
                material_name = label
    return (vertices, triangles, np.repeat(face_group, ntri), list(groups),
            np.repeat(face_mat, ntri), list(materials))


def _parse_obj_lines(text: str, stem: str, name: str, uv: bool = False):
    """Line-by-line OBJ parser: the reference for :func:`_parse_obj_fast`, and the fallback
    that reports malformed lines with their number; with ``uv`` it also reads ``vt`` lines and
    the faces' ``v/vt`` indices and returns the corners' texture coordinates as a 7th output."""
    coords: list[float] = []
    tex: list[float] = []
    tri_tex: list[int] = []
    ntex = 0
    tris: list[int] = []
    tri_group: list[int] = []
    tri_mat: list[int] = []
    groups: dict[str, int] = {}
    materials: dict[str, int] = {}
    object_name = stem
    group_name = stem
    material_name = ""
    gid = mid = -1               # resolved lazily: only groups/materials with faces are listed
    nv = 0
    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "v":
            try:
                coords.append(float(parts[1]))
                coords.append(float(parts[2]))
                coords.append(float(parts[3]))
            except (IndexError, ValueError):
                raise ValueError(f"{name}, line {lineno}: a vertex needs 3 coordinates, got "
                                 f"{line.strip()!r}; fix the line") from None
            nv += 1
        elif key == "vt" and uv:
            try:
                tex.append(float(parts[1]))
                tex.append(float(parts[2]) if len(parts) > 2 else 0.0)
            except (IndexError, ValueError):
                raise ValueError(f"{name}, line {lineno}: a texture coordinate needs u (and v), got "
                                 f"{line.strip()!r}; fix the line") from None
            ntex += 1
        elif key == "f" or key == "fo":
            idx = []
            tidx = []
            for tok in parts[1:]:
                if tok.startswith("#"):
                    break
                pieces = tok.split("/")
                try:
                    i = int(pieces[0])
                except ValueError:
                    raise ValueError(f"{name}, line {lineno}: cannot read vertex index "
                                     f"{tok!r} of face {line.strip()!r}") from None
                if uv:
                    tidx.append(_texture_index(pieces, ntex, name, lineno, line))
                if i > 0:
                    idx.append(i - 1)
                elif i < 0:
                    if -i > nv:
                        raise ValueError(f"{name}, line {lineno}: relative vertex index {i} "
                                         f"points before the first vertex ({nv} defined so far)")
                    idx.append(nv + i)
                else:
                    raise ValueError(f"{name}, line {lineno}: vertex index 0 in face "
                                     f"{line.strip()!r}; OBJ indices start at 1")
            if len(idx) < 3:
                raise ValueError(f"{name}, line {lineno}: a face needs at least 3 vertices, "
                                 f"got {line.strip()!r}")
            if gid < 0:
                gid = groups.setdefault(group_name, len(groups))
            if mid < 0:
                mid = materials.setdefault(material_name, len(materials))
            i0 = idx[0]
            for k in range(1, len(idx) - 1):
                tris.append(i0)
                tris.append(idx[k])
                tris.append(idx[k + 1])
                tri_group.append(gid)
                tri_mat.append(mid)
                if uv:
                    tri_tex += (tidx[0], tidx[k], tidx[k + 1])
        elif key == "g":
            group_name = " ".join(parts[1:]) or object_name
            gid = -1
        elif key == "o":
            object_name = " ".join(parts[1:]) or stem
            group_name = object_name
            gid = -1
        elif key == "usemtl":
            material_name = " ".join(parts[1:])
            mid = -1
    vertices = np.array(coords, dtype=np.float64).reshape(-1, 3)
    triangles = np.array(tris, dtype=np.int64).reshape(-1, 3)
    if len(triangles) and triangles.max() >= nv:
        bad = int(triangles.max()) + 1
        raise ValueError(f"{name}: a face uses vertex {bad} but the file defines only {nv} "
                         "vertices; fix the face indices")
    out = (vertices, triangles, np.array(tri_group, dtype=np.int64), list(groups),
           np.array(tri_mat, dtype=np.int64), list(materials))
    if not uv:
        return out
    table = np.concatenate([np.array(tex, dtype=np.float64).reshape(-1, 2), np.full((1, 2), np.nan)])
    ti = np.array(tri_tex, dtype=np.int64).reshape(-1, 3)
    if ti.size and ti.max() >= ntex:
        raise ValueError(f"{name}: a face uses texture coordinate {int(ti.max()) + 1} but the file "
                         f"defines only {ntex}; fix the face indices")
    return out + (table[np.where(ti < 0, ntex, ti)],)


def _texture_index(pieces, ntex: int, name: str, lineno: int, line: str) -> int:
    """The 0-based ``vt`` index of a face token split at ``/`` (``-1``: the token has none)."""
    if len(pieces) < 2 or pieces[1] == "":
        return -1
    try:
        j = int(pieces[1])
    except ValueError:
        raise ValueError(f"{name}, line {lineno}: cannot read texture index {pieces[1]!r} of face "
                         f"{line.strip()!r}") from None
    if j > 0:
        return j - 1                  # checked against all the file's vt lines at the end
    if j < 0 and -j <= ntex:
        return ntex + j
    raise ValueError(f"{name}, line {lineno}: texture index {j} of face {line.strip()!r} points outside "
                     f"the {ntex} texture coordinates defined so far")


# ---------------------------------------------------------------------- other formats (trimesh)

def _ply_group_comments(path: str) -> dict[int, str]:
    """``comment group <id> <name>`` lines of a PLY header."""
    names: dict[int, str] = {}
    with open(path, "rb") as f:
        head = f.read(1 << 20)
    end = head.find(b"end_header")
    for raw in head[:end if end >= 0 else len(head)].splitlines():
        line = raw.decode("utf-8", errors="replace").strip()
        parts = line.split(None, 3)
        if len(parts) >= 4 and parts[0] == "comment" and parts[1] == "group":
            try:
                names[int(parts[2])] = parts[3]
            except ValueError:
                pass
    return names


def _read_with_trimesh(path: str, ext: str, stem: str, uv: bool = False):
    """Read PLY, STL, GLB or glTF with trimesh: same outputs as :func:`_read_obj` (with ``uv``,
    the corners' texture coordinates from the geometry's ``visual.uv`` where trimesh gives one)."""
    import trimesh

    kwargs = {"process": False}
    if ext == "ply":
        kwargs.update(fix_texture=False, skip_materials=True)
    try:
        scene = trimesh.load_scene(path, file_type=ext, **kwargs)
    except Exception as e:   # trimesh raises many types for malformed files
        raise ValueError(f"cannot read mesh file '{path}' as {ext.upper()}: {e}; check that "
                         f"the file is a valid {ext.upper()} file") from e

    parents = scene.graph.transforms.parents
    verts, tris, tgroup, tmat, tuv = [], [], [], [], []
    groups: dict[str, int] = {}
    materials: dict[str, int] = {}
    offset = 0
    n_loose = 0                               # vertices of geometry without faces
    for node in scene.graph.nodes_geometry:
        matrix, geom_name = scene.graph[node]
        geom = scene.geometry[geom_name]
        faces = getattr(geom, "faces", None)
        if faces is None or len(faces) == 0:
            n_loose += len(getattr(geom, "vertices", ()))
            continue                          # point clouds, lines
        v = np.asarray(geom.vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        m = np.asarray(matrix, dtype=np.float64)
        if not np.array_equal(m, np.eye(4)):
            v = v @ m[:3, :3].T + m[:3, 3]
            if np.linalg.det(m[:3, :3]) < 0.0:
                f = f[:, [0, 2, 1]]           # a mirroring node flips the winding (glTF 2.0)
        if ext in ("glb", "gltf"):
            label = node
            if geom.metadata.get("from_gltf_primitive") and node in parents:
                # one glTF mesh with several primitives: trimesh hangs each primitive under
                # the node with a generated frame name; the group is the node's
                label = parents[node]
            mat = getattr(getattr(geom, "visual", None), "material", None)
            mname = getattr(mat, "name", None) or ""
            gids = np.full(len(f), groups.setdefault(str(label), len(groups)), dtype=np.int64)
        else:
            mname = ""
            gids = None
            if ext == "ply":
                gids = _ply_groups(geom, len(f), path, groups)
            if gids is None:
                gids = np.full(len(f), groups.setdefault(stem, len(groups)), dtype=np.int64)
        verts.append(v)
        if uv:
            t = getattr(getattr(geom, "visual", None), "uv", None)
            t = None if t is None else np.asarray(t, dtype=np.float64)
            tuv.append(t[:, :2] if t is not None and t.ndim == 2 and t.shape[0] == len(v) and t.shape[1] >= 2
                       else np.full((len(v), 2), np.nan))
        tris.append(f + offset)
        offset += len(v)
        tgroup.append(gids)
        tmat.append(np.full(len(f), materials.setdefault(mname, len(materials)), dtype=np.int64))
    if not tris:
        none = np.zeros(0, dtype=np.int64)
        out = np.zeros((n_loose, 3)), np.zeros((0, 3), dtype=np.int64), none, [], none, []
        return out + (np.zeros((0, 3, 2)),) if uv else out
    out = (np.concatenate(verts), np.concatenate(tris), np.concatenate(tgroup), list(groups),
           np.concatenate(tmat), list(materials))
    return out + (np.concatenate(tuv)[out[1]],) if uv else out


def _ply_groups(geom, n_faces: int, path: str, groups: dict[str, int]):
    """Group ids from an integer face property ``group`` of a PLY file, or None."""
    try:
        data = geom.metadata["_ply_raw"]["face"]["data"]
        ids = np.asarray(data["group"])
    except (KeyError, TypeError, ValueError, IndexError, AttributeError):
        return None
    if ids.ndim != 1 or len(ids) != n_faces or ids.dtype.kind not in "iu":
        return None
    names = _ply_group_comments(path)
    uniq, inverse = np.unique(ids.astype(np.int64), return_inverse=True)
    lookup = np.array([groups.setdefault(names.get(int(u), f"group{int(u)}"), len(groups))
                       for u in uniq], dtype=np.int64)
    return lookup[inverse.reshape(-1)]


# ------------------------------------------------------------------------------------- loading

def _count(n: int, what: str) -> str:
    return f"{n} {what}" if n == 1 else f"{n} {what}s"


def load_mesh(path, *, scale=1.0, rotate=(0.0, 0.0, 0.0), translate=(0.0, 0.0, 0.0), up="z",
              degenerate="drop", area_tol=None, uv=False) -> MeshData:
    """Load the triangles of a mesh file (OBJ, PLY, STL, GLB, glTF) as a :class:`MeshData`.

    The file's coordinates are transformed in this order: ``up="y"`` first turns a Y-up file
    into this project's Z-up frame (rotation by +90 degrees about x: the file's +y becomes +z,
    +z becomes -y; a proper rotation, so windings and front sides are kept); then ``scale``
    (metres per file unit; one number, or 3 numbers along x, y, z of the Z-up frame, all > 0);
    then ``rotate`` (degrees about x, then about y, then about z, fixed axes); then
    ``translate`` (metres). See the module documentation for the groups and materials each
    format gives and for the cleaning of bad triangles.

    ``degenerate="drop"`` drops triangles with a non-finite vertex or an area ``<= area_tol``
    (m^2; default ``1e-12`` times the squared bounding-box diagonal) and counts them;
    ``degenerate="error"`` raises ``ValueError`` if there are any.

    ``uv=True`` also reads the texture coordinates of each triangle's corners into
    :attr:`MeshData.uv` (OBJ ``vt`` with the faces' ``v/vt`` indices, read by the line-by-line
    parser; GLB/glTF where trimesh gives them; NaN where a corner has none), from which
    :meth:`MeshData.texture_tangents` gives each triangle's direction of a texture axis.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for an unsupported or
    unreadable file, a file without triangles, a file whose triangles are all bad, and invalid
    arguments.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path must be a file path, got {path!r}")
    apath = os.path.abspath(os.fspath(path))
    base = os.path.basename(apath)
    stem, dot_ext = os.path.splitext(base)
    ext = dot_ext[1:].lower()
    if ext not in SUPPORTED_FORMATS:
        raise ValueError(f"unsupported mesh format {dot_ext or '(no extension)'!r} of '{apath}'; "
                         f"supported are {', '.join('.' + e for e in SUPPORTED_FORMATS)}")
    s = _check_scale(scale)
    rot = _vector3(rotate, "rotate", "(0, 0, 90) (degrees about x, y, z)")
    t = _vector3(translate, "translate", "(5.0, 5.0, 0.0) (metres)")
    if not isinstance(up, str) or up.lower() not in ("y", "z"):
        raise ValueError(f"up must be 'z' (the file is Z-up) or 'y' (the file is Y-up, as glTF "
                         f"and many OBJ exporters), got {up!r}")
    if degenerate not in ("drop", "error"):
        raise ValueError(f"degenerate must be 'drop' (remove bad triangles and count them) or "
                         f"'error' (refuse the file), got {degenerate!r}")
    if area_tol is not None:
        try:
            area_tol = float(area_tol)
        except (TypeError, ValueError):
            raise ValueError(f"area_tol must be a number of m^2 >= 0, got {area_tol!r}") from None
        if not (math.isfinite(area_tol) and area_tol >= 0.0):
            raise ValueError(f"area_tol must be a finite number of m^2 >= 0, got {area_tol!r}")
    if not os.path.isfile(apath):
        raise FileNotFoundError(f"no such mesh file '{apath}'")

    read = _read_obj(apath, stem, uv=bool(uv)) if ext == "obj" else _read_with_trimesh(apath, ext, stem, uv=bool(uv))
    v, tri, grp, gnames, mat, mnames = read[:6]
    corners_uv = read[6] if uv else None
    if len(tri) == 0:
        raise ValueError(f"'{apath}' contains no triangles ({len(v)} vertices and no faces: "
                         "an empty file or a point cloud); give a mesh with faces")

    # transforms: v' = R (S (U v)) + t
    m = _rotation_matrix(rot) * s[None, :]
    if up.lower() == "y":
        m = m @ _Y_UP_TO_Z_UP
    with np.errstate(invalid="ignore", over="ignore"):
        v = v @ m.T + t

    # cleaning
    n_total = len(tri)
    finite_v = np.all(np.isfinite(v), axis=1)
    finite_t = np.all(finite_v[tri], axis=1)
    n_nonfinite = int(n_total - finite_t.sum())
    if n_nonfinite == n_total:
        raise ValueError(f"all {n_total} triangles of '{apath}' have a non-finite (NaN or inf) "
                         "vertex coordinate; check the file")
    used = tri[finite_t]
    if area_tol is None:
        in_use = np.zeros(len(v), dtype=bool)
        in_use[used] = True
        fv = v[in_use]
        diag = float(np.linalg.norm(fv.max(axis=0) - fv.min(axis=0)))
        tol = _RELATIVE_AREA_TOL * diag * diag
    else:
        tol = area_tol
    areas = np.zeros(n_total)
    with np.errstate(invalid="ignore", over="ignore"):
        areas[finite_t] = 0.5 * np.linalg.norm(
            np.cross(v[used[:, 1]] - v[used[:, 0]], v[used[:, 2]] - v[used[:, 0]]), axis=1)
    good = finite_t & (areas > tol)
    n_degenerate = int(finite_t.sum() - good.sum())
    if degenerate == "error" and (n_nonfinite or n_degenerate):
        bad = []
        if n_nonfinite:
            bad.append(_count(n_nonfinite, "triangle") + " with a non-finite (NaN or inf) "
                       "vertex coordinate")
        if n_degenerate:
            bad.append(_count(n_degenerate, "triangle") + f" with zero area (<= {tol:.3g} m^2)")
        raise ValueError(f"{' and '.join(bad)} in {base}; clean the mesh or set "
                         'degenerate = "drop"')
    if not good.any():
        raise ValueError(f"all {n_total} triangles of '{apath}' are degenerate "
                         f"({n_degenerate} with zero area (<= {tol:.3g} m^2), {n_nonfinite} with "
                         "non-finite coordinates); check the file, its scale or area_tol")

    tri = tri[good]
    keep = np.zeros(len(v), dtype=bool)
    keep[tri] = True
    new_index = np.cumsum(keep) - 1
    return MeshData(
        vertices=np.ascontiguousarray(v[keep], dtype=np.float64),
        triangles=np.ascontiguousarray(new_index[tri], dtype=np.int64),
        group=np.ascontiguousarray(grp[good], dtype=np.int64),
        group_names=list(gnames),
        material=np.ascontiguousarray(mat[good], dtype=np.int64),
        material_names=list(mnames),
        dropped_nonfinite=n_nonfinite,
        dropped_degenerate=n_degenerate,
        source=apath,
        face=np.flatnonzero(good).astype(np.int64),
        uv=None if corners_uv is None else np.ascontiguousarray(corners_uv[good], dtype=np.float64),
    )


# ------------------------------------------------------------------------------------- writing

def _check_name(n, what: str) -> str:
    if not isinstance(n, str) or not n.strip() or "\n" in n or "\r" in n:
        raise ValueError(f"{what} must be a non-empty single-line string, got {n!r}")
    return n


def write_mesh(path, vertices, triangles, group=None, group_names=None) -> None:
    """Write triangles to an OBJ or PLY file, chosen by the extension of ``path``.

    ``vertices`` (V, 3) in metres (finite), ``triangles`` (T, 3) integer indices into
    ``vertices``; ``group`` (T,) integer group ids in ``[0, len(group_names))`` (``None``: no
    groups), ``group_names`` their names (``None``: ``"group0"``, ``"group1"``, ...).

    OBJ (text): ``v`` lines with the shortest decimal that reads back to the same float64,
    then ``f`` lines in the given order, with a ``g <name>`` line wherever the group changes.
    PLY (binary little-endian): double ``x, y, z`` vertices, ``int`` vertex indices and, with
    groups, an ``int`` face property ``group`` whose names are in ``comment group <id> <name>``
    header lines. Both read back with :func:`load_mesh` with the same triangles and groups.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path must be a file path, got {path!r}")
    apath = os.path.abspath(os.fspath(path))
    dot_ext = os.path.splitext(apath)[1]
    ext = dot_ext[1:].lower()
    if ext not in WRITE_FORMATS:
        raise ValueError(f"cannot write mesh format {dot_ext or '(no extension)'!r} of '{apath}'; "
                         f"give a path ending in {' or '.join('.' + e for e in WRITE_FORMATS)}")
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be an array of shape (V, 3), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain NaN or inf; remove those vertices (and the "
                         "triangles that use them) before writing")
    tri = np.asarray(triangles)
    if tri.ndim != 2 or tri.shape[1] != 3 or (tri.size and tri.dtype.kind not in "iu"):
        raise ValueError(f"triangles must be an integer array of shape (T, 3), got shape "
                         f"{tri.shape} and dtype {tri.dtype}")
    tri = tri.astype(np.int64)
    if tri.size and (tri.min() < 0 or tri.max() >= len(v)):
        raise ValueError(f"triangle vertex indices must be in [0, {len(v)}), got "
                         f"[{tri.min()}, {tri.max()}]")
    g = None
    names: list[str] = []
    if group is not None:
        g = np.asarray(group)
        if g.shape != (len(tri),) or (g.size and g.dtype.kind not in "iu"):
            raise ValueError(f"group must be an integer array of shape ({len(tri)},), got shape "
                             f"{g.shape} and dtype {g.dtype}")
        g = g.astype(np.int64)
        n_groups = int(g.max()) + 1 if g.size else 0
        if g.size and g.min() < 0:
            raise ValueError(f"group ids must be >= 0, got {int(g.min())}")
        if group_names is None:
            names = [f"group{k}" for k in range(n_groups)]
        else:
            names = [_check_name(n, "a group name") for n in group_names]
            if len(names) < n_groups:
                raise ValueError(f"group ids go up to {n_groups - 1} but only {len(names)} "
                                 "group_names are given; give one name per group id")
    elif group_names is not None:
        raise ValueError("group_names given without group; give group (one id per triangle) "
                         "as well")

    if ext == "obj":
        _write_obj(apath, v, tri, g, names)
    else:
        _write_ply(apath, v, tri, g, names)


def _write_obj(path, v, tri, g, names) -> None:
    lines = ["# written by canopyrt", f"# {len(v)} vertices, {len(tri)} triangles"]
    # repr: the shortest decimal that reads back to the same float64
    lines.extend(map("v {!r} {!r} {!r}".format, *v.T.tolist()))
    f1 = (tri + 1).T.tolist()
    if g is None or len(g) == 0:
        lines.extend(map("f {} {} {}".format, *f1))
    else:
        faces = list(map("f {} {} {}".format, *f1))
        change = np.flatnonzero(np.diff(g)) + 1
        for a, b in zip(np.concatenate(([0], change)).tolist(),
                        np.concatenate((change, [len(g)])).tolist()):
            lines.append(f"g {names[g[a]]}")
            lines.extend(faces[a:b])
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write("\n".join(lines))
        f.write("\n")


def _write_ply(path, v, tri, g, names) -> None:
    if len(v) > np.iinfo(np.int32).max:
        raise ValueError(f"{len(v)} vertices are too many for a PLY file with int indices; "
                         "write an OBJ file instead")
    header = ["ply", "format binary_little_endian 1.0", "comment written by canopyrt"]
    if g is not None:
        header += [f"comment group {k} {n}" for k, n in enumerate(names)]
    header += [f"element vertex {len(v)}", "property double x", "property double y",
               "property double z", f"element face {len(tri)}",
               "property list uchar int vertex_indices"]
    fields = [("n", "u1"), ("v", "<i4", (3,))]
    if g is not None:
        header.append("property int group")
        fields.append(("group", "<i4"))
    header.append("end_header")
    faces = np.zeros(len(tri), dtype=np.dtype(fields))
    faces["n"] = 3
    faces["v"] = tri
    if g is not None:
        faces["group"] = g
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("utf-8"))
        f.write(np.ascontiguousarray(v, dtype="<f8").tobytes())
        f.write(faces.tobytes())
