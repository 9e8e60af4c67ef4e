"""Templates placed many times (``kind = "instances"``) against independent answers.

References:
- the placement map against rotations written out by hand (a turn about z, a lean toward a
  compass azimuth);
- the periodic copies against a brute-force enumeration of every shift;
- the Embree scene with templates against float64 Moller-Trumbore over every copy made
  explicit (every placement's triangles moved by hand, and their periodic copies);
- the tracer: a black leaf intercepts ``A |n . s| / (cos(theta_s) Lx Ly)`` of the direct beam,
  with ``n`` the placed normal worked out by hand and ``A`` the scaled area (wherever the leaf
  stands, across a corner included: the plot is periodic); a placed stand gives the fluxes of
  the same stand expanded into explicit triangles (within the standard errors), and closes
  energy; Beer-Lambert for the uncollided beam (Nilson's binomial bound, as in
  ``test_trace.py``) and the principal-plane hotspot (as in ``test_brf.py``) hold through
  instances.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.geometry import build_geometry
from canopyrt.geometry.instances import Placements, periodic_images, read_placements, rotation_matrices
from canopyrt.geometry.mesh import write_mesh

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_trace_embree import brute_force  # noqa: E402
from test_trace_halo import random_rays  # noqa: E402

FLUXES = ("canopy_absorption", "ground_absorption", "canopy_reflectance", "truncated")


# -- the placement map ------------------------------------------------------------------------

def test_rotation_turns_counterclockwise_and_tilt_leans_toward_the_compass_azimuth():
    # a turn of 90 deg takes +x to +y (counterclockwise seen from above), exactly
    R = rotation_matrices(90.0, 0.0, 0.0)[0]
    np.testing.assert_array_equal(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(rotation_matrices(0.0, 0.0, 123.0)[0], np.eye(3))
    # a lean of t toward compass azimuth a (clockwise from north, +y) takes +z to
    # (sin t sin a, sin t cos a, cos t)
    for t, a in ((30.0, 0.0), (20.0, 90.0), (45.0, 225.0), (10.0, 33.0)):
        z = rotation_matrices(0.0, t, a)[0] @ [0.0, 0.0, 1.0]
        tr, ar = math.radians(t), math.radians(a)
        np.testing.assert_allclose(z, [math.sin(tr) * math.sin(ar), math.sin(tr) * math.cos(ar), math.cos(tr)],
                                   atol=1e-15)
    # the turn comes first, then the lean: a leaf's midrib along +x, turned 90 deg, then leaned
    # 30 deg toward north, lies along +y tipped up by 30 deg
    m = rotation_matrices(90.0, 30.0, 0.0)[0] @ [1.0, 0.0, 0.0]
    np.testing.assert_allclose(m, [0.0, math.cos(math.radians(30)), -math.sin(math.radians(30))], atol=1e-15)
    rng = np.random.default_rng(1)
    Rs = rotation_matrices(rng.uniform(-360, 360, 50), rng.uniform(-80, 80, 50), rng.uniform(0, 360, 50))
    np.testing.assert_allclose(Rs @ Rs.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(Rs), 1.0, atol=1e-14)


def test_periodic_images_are_every_shift_that_meets_the_extended_box():
    rng = np.random.default_rng(3)
    lx, ly, h = 4.0, 3.0, 3.0
    lo = np.column_stack([rng.uniform(-9, 9, 200), rng.uniform(-9, 9, 200), np.zeros(200)])
    hi = lo + np.column_stack([rng.uniform(0, 6, 200), rng.uniform(0, 6, 200), np.ones(200)])
    lo[:3, :2] = [[-7.0, 0.0], [4.0 + 3.0, -3.0 - 2.0], [1.0, 1.0]]     # boxes touching the box's edge
    hi[:3, :2] = [[-3.0, 1.0], [8.0, -3.0], [1.5, 1.5]]
    k, i, j = periodic_images(lo, hi, (lx, ly), h)
    got = set(zip(k.tolist(), i.tolist(), j.tolist()))
    want = set()
    for b in range(200):
        for ii in range(-10, 11):
            for jj in range(-10, 11):
                x0, x1 = lo[b, 0] + ii * lx, hi[b, 0] + ii * lx
                y0, y1 = lo[b, 1] + jj * ly, hi[b, 1] + jj * ly
                if x0 <= lx + h and x1 >= -h and y0 <= ly + h and y1 >= -h:
                    want.add((b, ii, jj))
    assert got == want
    assert len(k) == len(got)            # each copy once
    assert (0, 0, 0) in got and (1, 0, 0) in got     # touching counts


def test_placements_table(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("# trees\nx,y,rotation,scale,id\n1,2,30,1.5,17\n3,4,0,1,5\n")
    pl = read_placements(str(p))
    np.testing.assert_array_equal(pl.ids, [17, 5])
    np.testing.assert_array_equal(pl.xyz, [[1, 2, 0], [3, 4, 0]])
    np.testing.assert_array_equal(pl.scale, [1.5, 1.0])
    np.testing.assert_array_equal(pl.tilt, [0.0, 0.0])
    for text, match in (("x,z\n1,2\n", "lacks the column 'y'"), ("x,y,scale\n1,2,0\n", "scale = 0"),
                        ("x,y,id\n1,2,3\n4,5,3\n", "id 3 is given twice"), ("x,y,tilt\n1,2,95\n", "tilt"),
                        ("x,y,size\n1,2,3\n", "unknown column 'size'"), ("x,y\n1,abc\n", "not a finite number")):
        p.write_text(text)
        with pytest.raises(ValueError, match=match):
            read_placements(str(p))


# -- the Embree scene -------------------------------------------------------------------------

def test_embree_templates_see_every_placed_copy():
    """Nearest hits against brute force over every placement's copies made explicit."""
    from canopyrt.trace.placed import build_embree, instance_table, template_copies

    rng = np.random.default_rng(7)
    lx, ly = 3.0, 2.0
    # a template of 200 small triangles around the origin, and a plot of 100 own triangles
    c = rng.uniform(-1, 1, (200, 1, 3)) * [1.0, 1.0, 0.5] + [0, 0, 1] + 0.25 * rng.uniform(-1, 1, (200, 3, 3))
    tv, tt = c.reshape(-1, 3), np.arange(600).reshape(-1, 3)
    d = {"plot": {"size": [lx, ly]}, "spectral": {"bands": [550.0]},
         "materials": {"leaf": {"kind": "lambertian", "reflectance": 0.1}}, "canopy": [],
         "ground": {"material": "leaf"}, "illumination": {"sun_zenith": 0.0}}
    geo = build_geometry(load_scene(d))
    from canopyrt.geometry.scene_geometry import Template
    pl = Placements.of([[0.2, 0.3, 0.0], [2.9, 1.9, 0.2], [-4.0, 1.0, 0.0], [1.5, 1.0, 0.5]],
                       rotation=[0, 40, 200, 90], scale=[1.0, 0.7, 1.3, 0.5], tilt=[0, 15, 0, 30],
                       tilt_azimuth=[0, 100, 0, 250])
    mesh = build_geometry(load_scene(d))
    mesh.vertices, mesh.triangles = tv, tt
    geo.templates.append(Template("t", mesh, pl))
    es = build_embree(geo, "sse4.2")
    # the reference: every copy explicit (each placement moved by hand: s R x + t + shift)
    lin, shift, k = template_copies(geo)[0]
    R = rotation_matrices(pl.rotation, pl.tilt, pl.tilt_azimuth)
    ref_v, ref_src = [], []
    for c_ in range(k.size):
        p = k[c_]
        moved = tv @ (pl.scale[p] * R[p]).T + pl.xyz[p]
        ref_v.append(moved + (shift[c_] - pl.xyz[p]))
        ref_src.append(np.arange(200))
    ref_v = np.concatenate(ref_v)
    ref_t = np.arange(ref_v.shape[0]).reshape(-1, 3)
    ref_src = np.concatenate(ref_src)
    n = 4000
    o, dirs, tfar = random_rays(rng, n, lx, ly, 0.0, 2.0, min(lx, ly))
    prim, t, inst = np.empty(n, np.int32), np.empty(n), np.empty(n, np.int32)
    es.intersect(o, dirs, tfar, prim, t, inst_out=inst)
    bp, bt, amb = brute_force(ref_v, ref_t, o, dirs)
    bp = np.where(bt <= tfar, bp, -1)
    ok = ~amb & (np.abs(bt - tfar) > 1e-5)
    assert ok.sum() > 3800
    want = np.where(bp >= 0, ref_src[np.maximum(bp, 0)], -1)
    np.testing.assert_array_equal(prim[ok], want[ok])          # the plot has no own triangles: record = primID
    hit = ok & (prim >= 0)
    assert hit.sum() > 400
    np.testing.assert_allclose(t[hit], bt[hit], rtol=2e-5, atol=2e-5)
    # the instance says which placement: the reference's copy index -> placement
    copy_of = np.repeat(np.arange(k.size), 200)
    _, _, place = instance_table(geo, es)
    np.testing.assert_array_equal(place[inst[hit]], k[copy_of[bp[hit]]])
    blocked = np.empty(n, bool)
    es.occluded(o, dirs, tfar, blocked)
    np.testing.assert_array_equal(blocked[ok], want[ok] >= 0)


# -- the tracer -------------------------------------------------------------------------------

def test_a_turned_record_keeps_the_leaf_frame_turned():
    """:func:`placed_record`: the normal is ``R n`` and the midrib (the leaf frame's first
    tangent) is ``R`` of the template's, the frame rebuilt from the stored spin (by the tracer's
    own :func:`leaf_frame`) against the turned template frame; no midrib stays none."""
    from numba import njit

    from canopyrt.trace.kernels import TRI_DTYPE, leaf_frame, onb_array, placed_record

    @njit
    def turn(rec, R, out):
        for i in range(rec.shape[0]):
            placed_record(rec[i], R, out[i])

    @njit
    def frames(rec, t1):
        for i in range(rec.shape[0]):
            a, _ = leaf_frame(rec[i].nx, rec[i].ny, rec[i].nz, rec[i].spin)
            t1[i, 0], t1[i, 1], t1[i, 2] = a[0], a[1], a[2]

    rng = np.random.default_rng(4)
    n = rng.normal(size=(200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    rec = np.zeros(200, TRI_DTYPE)
    rec["nx"], rec["ny"], rec["nz"] = n.T
    rec["spin"] = rng.uniform(-np.pi, np.pi, 200)
    rec["spin"][:20] = np.nan
    rec["material"], rec["group"] = 3, 7
    R = rotation_matrices(75.0, 20.0, 140.0)[0]
    out = np.zeros(200, TRI_DTYPE)
    turn(rec, R, out)
    np.testing.assert_allclose(np.column_stack([out["nx"], out["ny"], out["nz"]]), n @ R.T, atol=1e-15)
    assert np.all(out["material"] == 3) and np.all(out["group"] == 7)
    assert np.all(np.isnan(out["spin"][:20])) and np.all(np.isfinite(out["spin"][20:]))
    # the template's midrib, by hand: onb's first tangent turned by spin about n
    t1, t2 = onb_array(n)
    s = rec["spin"][:, None]
    mid = np.cos(s) * t1 + np.sin(s) * t2
    got = np.empty((200, 3))
    frames(out, got)
    # the record keeps spin in float32 (TRI_DTYPE): an angle to half an ulp of pi, 1.2e-7 rad
    np.testing.assert_allclose(got[20:], (mid @ R.T)[20:], atol=3e-7)


def _scene(canopy, plot=(3.0, 3.0), sun=40.0, azimuth=0.0, rho=0.0, tau=0.0, soil=0.0, photons=40_000,
           seed=1, sensors=(), diffuse=0.0):
    return {"plot": {"size": list(plot)}, "spectral": {"bands": [550.0]},
            "materials": {"leaf": {"kind": "lambertian", "reflectance": rho, "transmittance": tau},
                          "bark": {"kind": "lambertian", "reflectance": 0.2},
                          "soil": {"kind": "lambertian", "reflectance": soil}},
            "canopy": canopy, "ground": {"material": "soil"},
            "illumination": {"sun_zenith": sun, "sun_azimuth": azimuth, "diffuse_fraction": diffuse},
            "sensors": list(sensors), "simulation": {"photons": photons, "seed": seed}}


def _write_placements(path, rows, columns="x,y,z,rotation,scale,tilt,tilt_azimuth"):
    with open(path, "w") as f:
        f.write(columns + "\n")
        for r in rows:
            f.write(",".join(f"{v:.17g}" for v in r) + "\n")
    return str(path)


def _square(normal_axis: str, side=1.0, z=1.0):
    """A square leaf of two triangles, centred on (0, 0, z): horizontal (``z``: normal +z) or
    vertical in the y-z plane (``x``: normal +x)."""
    h = side / 2
    if normal_axis == "z":
        v = np.array([[-h, -h, z], [h, -h, z], [h, h, z], [-h, h, z]])
    else:
        v = np.array([[0, -h, z - h], [0, h, z - h], [0, h, z + h], [0, -h, z + h]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _run(d):
    return canopyrt.run(load_scene(d), progress=False)


@pytest.mark.parametrize("axis,row,sun,azimuth,normal", [
    # horizontal leaf scaled 1.5 and turned, across the plot's corner: A s^2 / (Lx Ly), any sun
    ("z", (0.1, 0.2, 0.0, 30.0, 1.5, 0.0, 0.0), 40.0, 0.0, (0.0, 0.0, 1.0)),
    # vertical leaf facing +x, turned 90 deg: it faces +y, the sun's side (azimuth 0 = north)
    ("x", (1.5, 1.5, 0.0, 90.0, 1.0, 0.0, 0.0), 50.0, 0.0, (0.0, 1.0, 0.0)),
    # turned 30 deg: n = (cos 30, sin 30, 0), across the x wall
    ("x", (2.9, 1.0, 0.0, 30.0, 1.2, 0.0, 0.0), 50.0, 0.0, (math.cos(math.pi / 6), 0.5, 0.0)),
    # horizontal leaf leaned 35 deg toward the sun's azimuth 120: n = (sin 35 sin 120, sin 35 cos 120, cos 35)
    ("z", (1.0, 2.0, 0.3, 0.0, 1.0, 35.0, 120.0), 35.0, 120.0,
     (math.sin(math.radians(35)) * math.sin(math.radians(120)),
      math.sin(math.radians(35)) * math.cos(math.radians(120)), math.cos(math.radians(35)))),
])
def test_a_placed_black_leaf_intercepts_its_projected_area(tmp_path, axis, row, sun, azimuth, normal):
    v, t = _square(axis)
    write_mesh(str(tmp_path / "leaf.obj"), v, t)
    pl = _write_placements(tmp_path / "p.csv", [row])
    d = _scene([{"kind": "instances", "name": "leaf", "template": str(tmp_path / "leaf.obj"), "material": "leaf",
                 "placements": pl}], sun=sun, azimuth=azimuth, photons=60_000)
    ds = _run(d)
    th, ph = math.radians(sun), math.radians(azimuth)
    to_sun = np.array([math.sin(th) * math.sin(ph), math.sin(th) * math.cos(ph), math.cos(th)])
    area = row[4] ** 2 * 1.0
    p = area * abs(float(np.dot(normal, to_sun))) / (math.cos(th) * 9.0)
    se = math.sqrt(p * (1 - p) / 60_000)
    got = float(ds.canopy_absorption.values[0])
    assert abs(got - p) < 4 * se, (got, p, se)
    assert abs(got - p) < 4 * float(ds.canopy_absorption_stderr.values[0]) + 1e-12
    np.testing.assert_allclose(sum(ds[f].values for f in FLUXES), 1.0, rtol=0, atol=1e-12)


def _stand(tmp_path, rng):
    """A template of small leaves around a short stem (two mesh groups), and placements turned,
    scaled and leaned, across a wall, a corner and outside the plot."""
    n = 300
    c = rng.uniform(-1, 1, (n, 1, 3)) * [0.9, 0.9, 0.6] + [0, 0, 1.4]
    tri = c + 0.12 * rng.normal(size=(n, 3, 3))
    stem_v = np.array([[-0.05, 0, 0], [0.05, 0, 0], [0.05, 0, 0.9], [-0.05, 0, 0.9]])
    v = np.concatenate([tri.reshape(-1, 3), stem_v])
    t = np.concatenate([np.arange(3 * n).reshape(-1, 3), 3 * n + np.array([[0, 1, 2], [0, 2, 3]])])
    g = np.r_[np.zeros(n, int), np.ones(2, int)]
    write_mesh(str(tmp_path / "tree.obj"), v, t, g, ["leaves", "stem"])
    rows = [(0.3, 0.2, 0.0, 0.0, 1.0, 0.0, 0.0), (2.0, 1.1, 0.0, 50.0, 0.8, 10.0, 90.0),
            (3.8, 2.9, 0.0, 120.0, 1.2, 0.0, 0.0), (-1.5, 1.7, 0.1, 200.0, 0.9, 25.0, 300.0),
            (1.2, 3.95, 0.0, 300.0, 1.1, 5.0, 10.0)]
    pl = _write_placements(tmp_path / "p.csv", rows)
    placed = {"kind": "instances", "name": "stand", "template": str(tmp_path / "tree.obj"),
              "materials": {"leaves": "leaf", "stem": "bark"}, "placements": pl}
    # the twin: every placement's triangles moved by hand, as one explicit mesh (wrapped by the
    # geometry like any mesh)
    P = read_placements(pl)
    R = rotation_matrices(P.rotation, P.tilt, P.tilt_azimuth)
    ev, et, eg = [], [], []
    for k in range(len(P)):
        ev.append(v @ (P.scale[k] * R[k]).T + P.xyz[k])
        et.append(t + k * v.shape[0])
        eg.append(g)
    write_mesh(str(tmp_path / "expanded.obj"), np.concatenate(ev), np.concatenate(et), np.concatenate(eg),
               ["leaves", "stem"])
    expanded = {"kind": "mesh", "name": "stand", "path": str(tmp_path / "expanded.obj"),
                "materials": {"leaves": "leaf", "stem": "bark"}}
    return placed, expanded


@pytest.mark.parametrize("leaf", ["lambertian", "fitted"])
def test_a_placed_stand_matches_its_expanded_twin(tmp_path, leaf):
    placed, expanded = _stand(tmp_path, np.random.default_rng(11))
    kw = dict(rho=0.4, tau=0.35, soil=0.15, sun=35.0, azimuth=70.0, diffuse=0.3, photons=80_000, plot=(4.0, 4.0))
    a, b = _scene([placed], **kw), _scene([expanded], **kw)
    if leaf == "fitted":           # the shipped maple: microfacet lobes seen in the turned leaf frames
        for d in (a, b):
            d["materials"]["leaf"] = {"kind": "fitted", "leaf": "maple"}
            d["spectral"] = {"bands": [550.0, 865.0]}
    a["simulation"]["absorption_by"] = "placement"
    ga, gb = build_geometry(load_scene(a)), build_geometry(load_scene(b))
    assert ga.lai() == pytest.approx(gb.lai(), rel=1e-12)
    assert ga.instanced_triangles == 302 * 5 and ga.resident_triangles == 302
    ra, rb = _run(a), _run(b)
    for v in ("canopy_absorption", "ground_absorption", "canopy_reflectance", "ground_irradiance_direct",
              "absorption_by_group"):
        x, y = ra[v].values, rb[v].values
        se = np.hypot(ra[f"{v}_stderr"].values, rb[f"{v}_stderr"].values)
        assert np.all(np.abs(x - y) < 4 * se + 1e-12), (v, x, y, se)
    np.testing.assert_allclose(sum(ra[f].values for f in FLUXES), 1.0, rtol=0, atol=1e-12)
    # the trees split the stand's absorption (leaves and stems) to rounding, and its leaf area
    np.testing.assert_allclose(ra.absorption_by_placement.sum("placement").values,
                               ra.absorption_by_group.sum("group").values, rtol=1e-12)
    assert float(ra.placement_leaf_area.sum()) == pytest.approx(ga.leaf_area(), rel=1e-12)
    # the uncollided beam meets the same surfaces: the same photons reach the ground unscattered
    np.testing.assert_allclose(ra.ground_irradiance_direct.values, rb.ground_irradiance_direct.values, rtol=2e-3)


@pytest.mark.parametrize("lad,lai,sun", [("spherical", 2.0, 30.0), ("erectophile", 1.0, 60.0)])
def test_direct_beam_beer_lambert_through_instances(tmp_path, lad, lai, sun):
    """A 1 x 1 m tile of random leaves placed 16 times, turned by multiples of 90 deg, fills a
    4 x 4 m plot: its uncollided ground irradiance against exp(-G LAI / cos) within Nilson's
    finite-leaf bound and the spread over 6 templates (the reference of
    ``test_trace.test_direct_beam_beer_lambert``)."""
    from canopyrt.geometry.lad import make_lad
    G = float(make_lad(lad).G(np.radians(sun)))
    rows = [(i + 0.5, j + 0.5, 0.0, 90.0 * ((i + 2 * j) % 4), 1.0, 0.0, 0.0) for i in range(4) for j in range(4)]
    pl = _write_placements(tmp_path / "p.csv", rows)
    vals, n = [], None
    for s in range(6):
        tile = _scene([{"kind": "random_leaves", "lai": lai, "lad": lad, "size": 0.03, "height": [0.2, 1.2],
                        "seed": 10 + s, "shape": "disk", "material": "leaf"}], plot=(1.0, 1.0))
        geo = build_geometry(load_scene(tile))
        n = geo.entries[0].leaves
        path = tmp_path / f"tile{s}.obj"
        write_mesh(str(path), geo.vertices - [0.5, 0.5, 0.0], geo.triangles)
        d = _scene([{"kind": "instances", "name": "tiles", "template": str(path), "material": "leaf",
                     "placements": pl}], plot=(4.0, 4.0), sun=sun, photons=20_000, seed=s + 1)
        vals.append(float(_run(d).ground_irradiance_direct.values[0]))
    a = lai / n
    mu = math.cos(math.radians(sun))
    beer = math.exp(-G * lai / mu)
    finite = (1 - a * G / mu) ** n
    se = np.std(vals, ddof=1) / math.sqrt(len(vals))
    assert abs(np.mean(vals) - beer) < 4 * se + abs(finite - beer) + 1e-4, (np.mean(vals), beer, se)


def test_hotspot_through_instances(tmp_path):
    """The principal-plane BRF of a placed stand peaks at the sun's zenith on the sun's side
    (``test_brf.test_principal_plane_hotspot_is_on_the_sun_side``), and matches the expanded twin."""
    placed, expanded = _stand(tmp_path, np.random.default_rng(2))
    brf = {"kind": "brf", "name": "brf", "planes": ["principal"], "zenith_range": [-60.0, 60.0, 30.0]}
    kw = dict(rho=0.45, tau=0.4, soil=0.1, sun=30.0, photons=40_000, plot=(4.0, 4.0), sensors=[brf])
    ra, rb = _run(_scene([placed], **kw)), _run(_scene([expanded], **kw))
    z = ra["brf_signed_zenith"].values
    x = ra["brf_brf"].isel(wavelength=0).values
    assert z[int(np.argmax(x))] == 30.0
    y = rb["brf_brf"].isel(wavelength=0).values
    se = np.hypot(ra["brf_brf_stderr"].isel(wavelength=0).values, rb["brf_brf_stderr"].isel(wavelength=0).values)
    assert np.all(np.abs(x - y) < 4 * se), (x, y, se)


# -- the scene entry --------------------------------------------------------------------------

def test_procedural_template_and_plan(tmp_path):
    pl = _write_placements(tmp_path / "p.csv", [(1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0), (3.0, 3.0, 0.0, 45.0, 2.0, 0.0, 0.0)])
    tree = {"crown": "ellipsoid", "crown_radius": 0.8, "crown_height": 1.5, "crown_base": 0.5, "leaf_area": 4.0,
            "lad": "spherical", "shape": "disk", "size": 0.05, "material": "leaf", "trunk_radius": 0.05,
            "trunk_material": "bark", "seed": 3}
    d = _scene([{"kind": "instances", "name": "trees", "template": tree, "placements": pl}], plot=(4.0, 4.0),
               rho=0.1, tau=0.05)
    sc = load_scene(d)
    geo = build_geometry(sc)
    # leaf area: the template's 4 m^2 times each placement's scale squared (1 + 4), over 16 m^2
    assert geo.lai() == pytest.approx(4.0 * 5.0 / 16.0, rel=1e-9)
    assert geo.lai("trees") == pytest.approx(geo.lai())
    # the top: the taller placement's, scale 2 (a turn about z keeps heights), below its crown's 2 x 2 m
    top = float(geo.templates[0].mesh.vertices[:, 2].max())
    assert geo.zmax() == pytest.approx(2.0 * top, rel=1e-12) and 3.8 < geo.zmax() <= 4.0
    # the G-function of the placed leaves: every leaf's normal turned by hand, area times scale^2
    mesh, P = geo.templates[0].mesh, geo.templates[0].placements
    keep = mesh.leaf >= 0
    n, a = mesh.normals()[keep], mesh.triangle_areas()[keep]
    R = rotation_matrices(P.rotation, P.tilt, P.tilt_azimuth)
    for zen, az in ((0.0, 0.0), (60.0, 30.0), (85.0, 200.0)):
        zr, ar = math.radians(zen), math.radians(az)
        view = np.array([math.sin(zr) * math.cos(ar), math.sin(zr) * math.sin(ar), math.cos(zr)])
        want = sum(P.scale[k] ** 2 * np.sum(a * np.abs((n @ R[k].T) @ view)) for k in range(2))
        want /= sum(P.scale[k] ** 2 * a.sum() for k in range(2))
        assert geo.g_function(zen, az)[0] == pytest.approx(want, rel=1e-12)
    from canopyrt.geometry.summary import scene_summary
    text = scene_summary(sc, geo)
    assert "2 placements" in text and "resident" in text
    bad = _scene([{"kind": "instances", "name": "trees", "template": dict(tree, leaf_area=None), "placements": pl}])
    del bad["canopy"][0]["template"]["leaf_area"]
    with pytest.raises(SceneError, match="leaf_area"):
        load_scene(bad)
    with pytest.raises(SceneError, match="placements"):
        load_scene(_scene([{"kind": "instances", "name": "trees", "template": tree,
                            "placements": str(tmp_path / "none.csv")}]))
    with pytest.raises(SceneError, match="inside template"):
        load_scene(_scene([{"kind": "instances", "name": "trees", "template": tree, "placements": pl,
                            "material": "leaf"}]))


def test_absorption_by_placement(tmp_path):
    """Per-tree absorption: three black horizontal leaves of scales 0.5, 1 and 0.8, shadows
    apart, each intercept s^2 A / (Lx Ly) of the direct beam (the binomial standard error); the
    trees sum to the canopy's absorption to rounding, and keep the table's ids."""
    v, t = _square("z")
    write_mesh(str(tmp_path / "leaf.obj"), v, t)
    rows = [(0.5, 0.6, 0.0, 0.0, 0.5, 7), (2.2, 0.9, 0.2, 30.0, 1.0, 3), (1.2, 2.3, 0.0, 70.0, 0.8, 11)]
    pl = _write_placements(tmp_path / "p.csv", rows, "x,y,z,rotation,scale,id")
    d = _scene([{"kind": "instances", "name": "leaf", "template": str(tmp_path / "leaf.obj"), "material": "leaf",
                 "placements": pl}], sun=20.0, photons=60_000)
    d["simulation"]["absorption_by"] = "placement"
    ds = _run(d)
    a = ds.absorption_by_placement.isel(wavelength=0).values
    np.testing.assert_array_equal(ds.placement_id.values, [7, 3, 11])
    for k, r in enumerate(rows):
        p = r[4] ** 2 / 9.0
        assert abs(a[k] - p) < 4 * math.sqrt(p * (1 - p) / 60_000), (k, a[k], p)
    assert a.sum() == pytest.approx(float(ds.canopy_absorption.values[0]), rel=1e-12)
    # without the option there is no per-tree block; with it and no instances, the scene says why
    assert "absorption_by_placement" not in _run(_scene(d["canopy"], photons=2_000))
    bad = _scene([], photons=1000)
    bad["simulation"]["absorption_by"] = "placement"
    with pytest.raises(SceneError, match="no \\[\\[canopy\\]\\] entry of kind"):
        load_scene(bad)


def test_the_shipped_hectare(tmp_path):
    """``scenes/forest_hectare.toml``: its placements are what the committed script writes, its
    LAI is each template's leaf area times the scales squared over the hectare, and a short run
    closes energy with the trees splitting the canopy's absorption."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, os.path.join(root, "scenes"))
    import make_forest_hectare as M
    M.main(["--out", str(tmp_path)])
    names = ("maples", "oaks", "spruces")
    for name in names:
        with open(os.path.join(root, "scenes", f"forest_hectare_{name}.csv")) as a, \
                open(tmp_path / f"forest_hectare_{name}.csv") as b:
            assert a.read() == b.read(), name
    sc = load_scene(os.path.join(root, "scenes", "forest_hectare.toml"))
    want = sum(e.template.leaf_area * float(np.sum(e.placements.scale ** 2)) for e in sc.canopy) / 1e4
    geo = build_geometry(sc)
    assert geo.lai() == pytest.approx(want, rel=1e-9)
    assert 1e8 < geo.instanced_triangles and geo.resident_triangles < 2e6
    ds = canopyrt.run(sc, photons=16_384, progress=False)
    np.testing.assert_allclose(sum(ds[f].values for f in FLUXES), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.absorption_by_placement.sum("placement").values, ds.canopy_absorption.values,
                               rtol=1e-12)
    assert sorted(ds.placement_id.values.tolist()) == list(range(500))
