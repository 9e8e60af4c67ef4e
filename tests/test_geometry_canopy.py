"""Built canopies against independent answers: the LAI asked for, the leaf angle distribution
(Kolmogorov-Smirnov), the analytic G-function, crowns that hold every leaf, periodic wrapping
that keeps every part of a leaf once, and OBJ/PLY round trips of a built scene."""

import math

import numpy as np
import pytest
from scipy import stats

from canopyrt.config import load_scene
from canopyrt.geometry import build_geometry
from canopyrt.geometry.crowns import Crown


def scene(canopy, plot=(4.0, 4.0), **extra):
    d = {
        "plot": {"size": list(plot)},
        "spectral": {"bands": [550.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": 0.4, "transmittance": 0.4},
                      "soil": {"kind": "lambertian", "reflectance": 0.2},
                      "bark": {"kind": "lambertian", "reflectance": 0.15}},
        "canopy": canopy,
        "ground": {"material": "soil"},
        "illumination": {"sun_zenith": 30.0},
    }
    d.update(extra)
    return load_scene(d)


def leaves(lai=2.0, lad="spherical", shape="disk", size=0.05, height=(0.0, 2.0), seed=1, **kw):
    return dict(kind="random_leaves", lai=lai, lad=lad, shape=shape, size=size, height=list(height),
                material="leaf", seed=seed, **kw)


def per_leaf_normals(geo):
    """One front normal per leaf (all triangles of a leaf are coplanar), from the triangles."""
    n = geo.normals()
    first = np.unique(geo.leaf[geo.leaf >= 0], return_index=True)[1]
    return n[geo.leaf >= 0][first]


@pytest.mark.parametrize("shape", ["disk", "square", "maple", "sweetgum", "oak"])
def test_lai_achieved(shape):
    # reference: the request. Leaf area is summed from the wrapped triangles' cross products here.
    geo = build_geometry(scene([leaves(lai=1.7, shape=shape, size=0.06)]))
    c = geo.corners()
    area = 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1).sum()
    assert abs(area / 16.0 / 1.7 - 1.0) < 0.005
    assert abs(geo.entries[0].lai / 1.7 - 1.0) < 0.005


# Analytic G at 0/30/60 deg: closed forms at nadir (planophile 8/(3 pi), erectophile 4/(3 pi),
# uniform 2/pi, spherical 1/2 everywhere) and the tabulated values of the RAMI literature.
G_REF = {
    "spherical": (0.5, 0.5, 0.5),
    "planophile": (8 / (3 * math.pi), 0.7381, 0.4729),
    "erectophile": (4 / (3 * math.pi), 0.4514, 0.5088),
    "uniform": (2 / math.pi, 0.5947, 0.4908),
}


@pytest.mark.parametrize("lad", list(G_REF))
def test_g_function_and_lad(lad):
    geo = build_geometry(scene([leaves(lai=3.0, lad=lad, size=0.05)], plot=(3.0, 3.0)))
    n = per_leaf_normals(geo)
    N = n.shape[0]
    # leaf normals follow g(theta): Kolmogorov-Smirnov against the distribution's own cdf
    theta = np.arccos(np.clip(n[:, 2], -1, 1))
    dist = load_scene_lad(lad)
    assert stats.kstest(theta, dist.cdf).pvalue > 1e-3
    # azimuths uniform
    phi = np.mod(np.arctan2(n[:, 1], n[:, 0]), 2 * np.pi)
    assert stats.kstest(phi, stats.uniform(0, 2 * np.pi).cdf).pvalue > 1e-3
    # G of the built canopy vs analytic: tolerance 4 Monte Carlo standard errors of a mean
    # over N equal-area leaves (plus 1e-4 for the 4-digit tabulated values)
    G = geo.g_function([0.0, 30.0, 60.0])
    for k, (t, ref) in enumerate(zip((0.0, 30.0, 60.0), G_REF[lad])):
        v = np.array([math.sin(math.radians(t)), 0.0, math.cos(math.radians(t))])
        se = np.std(np.abs(n @ v)) / math.sqrt(N)
        assert abs(G[k] - ref) < 4 * se + 1e-4, (lad, t, G[k], ref, se)


def load_scene_lad(name):
    from canopyrt.geometry.lad import make_lad
    return make_lad(name)


def test_beta_lad_normals():
    geo = build_geometry(scene([leaves(lad={"kind": "beta", "mu": 2.0, "nu": 3.0})]))
    theta = np.arccos(per_leaf_normals(geo)[:, 2])
    # x = 2 theta / pi follows Beta(nu, mu) in Goel & Strebel's convention
    assert stats.kstest(2 * theta / np.pi, stats.beta(3.0, 2.0).cdf).pvalue > 1e-3


def test_leaves_stay_in_layer_and_plot():
    # a layer 0.5-1.5 m: every vertex inside it (the leaves fit: diameter 0.1 m), x, y in the plot
    geo = build_geometry(scene([leaves(height=(0.5, 1.5))]))
    v = geo.vertices
    assert v[:, 2].min() >= 0.5 - 1e-12 and v[:, 2].max() <= 1.5 + 1e-12
    assert v[:, 0].min() >= 0 and v[:, 0].max() <= 4.0 and v[:, 1].min() >= 0 and v[:, 1].max() <= 4.0
    # leaf centres uniform in height: area-weighted mean vertex height is the layer middle
    a = geo.triangle_areas()
    zc = geo.corners()[:, :, 2].mean(axis=1)
    mean = (a * zc).sum() / a.sum()
    assert abs(mean - 1.0) < 0.02   # SE of a mean over ~5000 leaves of U(0.55, 1.45): ~0.004


def test_thin_layer_and_ground():
    # a layer thinner than the leaves: leaves centred in it, none below the ground
    geo = build_geometry(scene([leaves(lai=0.5, height=(0.0, 0.01), size=0.1)]))
    assert geo.vertices[:, 2].min() >= -1e-12
    # horizontal leaves at one height: all coplanar at z = 1
    geo = build_geometry(scene([leaves(lai=2.0, lad="horizontal", height=(1.0, 1.0))]))
    np.testing.assert_allclose(geo.vertices[:, 2], 1.0, atol=1e-12)
    assert np.all(geo.normals()[:, 2] > 1 - 1e-12)


def test_periodic_each_part_once():
    # leaves larger than the plot's cells and overhanging every edge: the wrapped area equals
    # the count times the leaf area (conservation), and nothing lies outside the plot
    s = scene([leaves(lai=1.0, size=0.3)], plot=(1.0, 2.0))
    geo = build_geometry(s)
    n_leaves = geo.entries[0].leaves
    size = 0.3 * math.sqrt(2.0 / (n_leaves * math.pi * 0.09))   # the rescaled size
    assert abs(geo.triangle_areas().sum() - n_leaves * math.pi * size ** 2) < 1e-9
    assert geo.vertices[:, 0].max() <= 1.0 and geo.vertices[:, 1].max() <= 2.0
    assert geo.vertices[:, :2].min() >= 0.0
    # pieces of one leaf keep its area: per leaf, pieces sum to the leaf's area
    per = np.bincount(geo.leaf, weights=geo.triangle_areas())
    np.testing.assert_allclose(per, math.pi * size ** 2, rtol=1e-9)


def test_one_leaf_larger_than_plot():
    s = scene([leaves(lai=5.0, size=1.0, lad="horizontal", height=(1.0, 1.0))], plot=(1.0, 1.0))
    geo = build_geometry(s)
    assert geo.entries[0].leaves == 2   # round(5 / pi)
    np.testing.assert_allclose(geo.lai(), 5.0, rtol=1e-9)


def test_deterministic():
    a = build_geometry(scene([leaves()]))
    b = build_geometry(scene([leaves()]))
    c = build_geometry(scene([leaves(seed=2)]))
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.triangles, b.triangles)
    assert not np.array_equal(a.vertices[:10], c.vertices[:10])


TREES = dict(kind="trees", crown="ellipsoid", crown_radius=0.8, crown_height=1.6, crown_base=1.0,
             positions="grid", count=4, lai=1.0, lad="spherical", shape="maple", size=0.04,
             material="leaf", seed=5)


def inside_some_crown(points, crowns, plot):
    """Brute force: a point is in a crown if one of its periodic images is."""
    ok = np.zeros(len(points), bool)
    for dx in (-plot[0], 0.0, plot[0]):
        for dy in (-plot[1], 0.0, plot[1]):
            p = points + np.array([dx, dy, 0.0])
            for c in crowns:
                ok |= c.contains(p)
    return ok


@pytest.mark.parametrize("crown", ["ellipsoid", "cone", "cylinder"])
def test_trees_leaves_inside_crowns(crown):
    s = scene([dict(TREES, crown=crown)], plot=(4.0, 4.0))
    geo = build_geometry(s)
    # grid of 2 x 2 trees at cell centres
    crowns = [Crown(crown, x, y, 1.0, 1.6, 0.8) for x in (1.0, 3.0) for y in (1.0, 3.0)]
    assert inside_some_crown(geo.vertices, crowns, (4.0, 4.0)).all()
    np.testing.assert_allclose(geo.lai(), 1.0, rtol=1e-9)
    # the crowns are filled, not only their middle: leaf centres spread to 90 % of the radius
    c = geo.corners().mean(axis=1)
    r = np.hypot((c[:, 0] % 2.0) - 1.0, (c[:, 1] % 2.0) - 1.0)
    assert r.max() > 0.7


def test_trees_from_csv_with_trunks(tmp_path):
    (tmp_path / "trees.csv").write_text("x,y,crown_radius,trunk_radius\n1.0,1.0,0.5,0.05\n3.5,2.0,0.9,0.1\n")
    t = dict(TREES, positions="trees.csv", trunk_material="bark", leaf_area_density=2.0)
    del t["count"], t["lai"]
    d = {"plot": {"size": [4.0, 4.0]}, "spectral": {"bands": [550.0]},
         "materials": {"leaf": {"kind": "lambertian", "reflectance": 0.4, "transmittance": 0.4},
                       "soil": {"kind": "lambertian", "reflectance": 0.2},
                       "bark": {"kind": "lambertian", "reflectance": 0.15}},
         "canopy": [t], "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0}}
    geo = build_geometry(load_scene(d, base_dir=str(tmp_path)))
    # leaf area = density x crown volume (ellipsoid 2/3 pi r^2 h), independent of leaf size
    vol = 2 / 3 * math.pi * 1.6 * (0.5 ** 2 + 0.9 ** 2)
    np.testing.assert_allclose(geo.entries[0].leaf_area, 2.0 * vol, rtol=1e-9)
    # trunks: opaque, lateral area 2 pi r h of a 12-sided prism, from the ground to the crown base
    a12 = lambda r: 12 * 2 * r * math.sin(math.pi / 12) * 1.0   # noqa: E731  prism side area, h = 1 m
    np.testing.assert_allclose(geo.entries[0].woody_area, a12(0.05) + a12(0.1), rtol=1e-9)
    assert "canopy0_trunks" in geo.group_names
    t_id = geo.group_names.index("canopy0_trunks")
    tn = geo.normals()[geo.group == t_id]
    assert np.allclose(tn[:, 2], 0.0, atol=1e-12)   # vertical walls


def test_bare_ground():
    geo = build_geometry(scene([]))
    assert geo.ntriangles == 0 and geo.lai() == 0.0
    geo = build_geometry(scene([leaves(lai=0.0)]))
    assert geo.ntriangles == 0


@pytest.mark.parametrize("ext", ["obj", "ply"])
def test_built_scene_round_trip(tmp_path, ext):
    # a built canopy exported and imported as a mesh entry gives the same triangles and LAI
    from canopyrt.geometry.mesh import write_mesh
    geo = build_geometry(scene([leaves(lai=0.5, shape="oak")]))
    path = tmp_path / f"canopy.{ext}"
    write_mesh(str(path), geo.vertices, geo.triangles, geo.group, geo.group_names)
    back = build_geometry(scene([{"kind": "mesh", "path": str(path), "material": "leaf"}]))
    assert back.ntriangles == geo.ntriangles
    np.testing.assert_allclose(back.lai(), geo.lai(), rtol=1e-6)
    # same triangles in the same order (float32-free formats keep ~1e-9 m)
    np.testing.assert_allclose(back.corners(), geo.corners(), atol=1e-6)
    np.testing.assert_allclose(back.normals(), geo.normals(), atol=1e-4)


def test_mesh_material_mapping(tmp_path):
    obj = ("o crown\nv 1 1 1\nv 2 1 1\nv 1 2 1\nf 1 2 3\n"
           "o stem\nv 1 1 0\nv 1.1 1 0\nv 1 1 1\nf 4 5 6\n")
    (tmp_path / "tree.obj").write_text(obj)
    ent = {"kind": "mesh", "path": str(tmp_path / "tree.obj"), "materials": {"crown": "leaf", "stem": "bark"}}
    geo = build_geometry(scene([ent]))
    names = [geo.material_names[m] for m in geo.material]
    groups = [geo.group_names[g] for g in geo.group]
    assert sorted(zip(groups, names)) == [("canopy0/crown", "leaf"), ("canopy0/stem", "bark")]
    # leaf area counts the leaf triangle only (0.5 m^2); the bark one is woody (0.05 m^2)
    np.testing.assert_allclose(geo.entries[0].leaf_area, 0.5)
    np.testing.assert_allclose(geo.entries[0].woody_area, 0.05)
    from canopyrt.config import SceneError
    with pytest.raises(SceneError, match=r"canopy\[0\]\.materials\.crwn: 'crwn' is not a mesh group .* did you mean 'crown'"):
        build_geometry(scene([dict(ent, materials={"crwn": "leaf", "stem": "bark"})]))
    with pytest.raises(SceneError, match=r"canopy\[0\]\.materials: mesh groups 'stem' .* have no material"):
        build_geometry(scene([dict(ent, materials={"crown": "leaf"})]))


def test_degenerate_mesh_errors(tmp_path):
    from canopyrt.config import SceneError
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(SceneError, match=r"canopy\[0\]"):
        build_geometry(scene([{"kind": "mesh", "path": str(tmp_path / "empty.obj"), "material": "leaf"}]))
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 4\n")
    geo = build_geometry(scene([{"kind": "mesh", "path": str(tmp_path / "bad.obj"), "material": "leaf"}]))
    assert geo.ntriangles == 1 and "dropped 0 triangles with non-finite vertices and 1 with zero area" in geo.entries[0].notes[0]
    with pytest.raises(SceneError, match=r"canopy\[0\]: .*1 triangle.* zero area"):
        build_geometry(scene([{"kind": "mesh", "path": str(tmp_path / "bad.obj"), "material": "leaf",
                               "degenerate": "error"}]))


def test_mesh_below_the_ground(tmp_path):
    """No photon goes below z = 0 (the ground plane is opaque), so triangles wholly below it are
    dropped with a note and do not count as leaf area; a mesh wholly below is an error that
    says how far to raise it. Reference: the triangle areas written into the file (0.5 m^2 each)."""
    from canopyrt.config import SceneError
    obj = ("o up\nv 1 1 1\nv 2 1 1\nv 1 2 1\nf 1 2 3\n"          # above: kept
           "o down\nv 1 1 -1\nv 2 1 -1\nv 1 2 -1\nf 4 5 6\n"     # wholly below: dropped
           "o cross\nv 1 1 -0.5\nv 2 1 -0.5\nv 1 1 0.5\nf 7 8 9\n")  # crosses z = 0: kept
    (tmp_path / "t.obj").write_text(obj)
    geo = build_geometry(scene([{"kind": "mesh", "path": str(tmp_path / "t.obj"), "material": "leaf"}]))
    assert geo.ntriangles == 2
    np.testing.assert_allclose(geo.entries[0].leaf_area, 1.0)
    assert any("dropped 1 triangles wholly below the ground" in n for n in geo.entries[0].notes)
    (tmp_path / "buried.obj").write_text("v 1 1 -3\nv 2 1 -3\nv 1 2 -2\nf 1 2 3\n")
    with pytest.raises(SceneError, match=r"canopy\[0\]: the mesh .*buried.obj lies wholly below the "
                                         r"ground \(highest z = -2 m.*translate = \[0, 0, 3\]"):
        build_geometry(scene([{"kind": "mesh", "path": str(tmp_path / "buried.obj"), "material": "leaf"}]))


def test_disk_sides_set_the_outline_and_keep_the_leaf_area():
    # the leaf area is pi size^2 whatever the polygon (independent: the triangle areas summed)
    base = {"plot": {"size": [2.0, 2.0]}, "spectral": {"bands": [550.0]},
            "materials": {"leaf": {"kind": "lambertian", "reflectance": 0.1, "transmittance": 0.05},
                          "soil": {"kind": "lambertian", "reflectance": 0.1}},
            "ground": {"material": "soil"}, "illumination": {"sun_zenith": 0.0}}
    from canopyrt.config import SceneError, load_scene
    from canopyrt.geometry import build_geometry
    from canopyrt.geometry.shapes import leaf_mesh
    for sides in (4, 8, 32):
        v, t = leaf_mesh("disk", 0.05, sides)
        assert t.shape[0] in (sides, sides - 2)
        d = dict(base, canopy=[{"kind": "random_leaves", "lai": 1.0, "height": [0.0, 1.0], "size": 0.05,
                                "sides": sides, "material": "leaf"}])
        geo = build_geometry(load_scene(d))
        n_leaves = int(geo.leaf.max()) + 1
        per_leaf = np.bincount(geo.leaf)
        # every leaf has its polygon's triangles; leaves cut at the plot edges have more pieces
        assert per_leaf.min() == t.shape[0] and n_leaves > 100
        assert abs(geo.lai() - 1.0) < 1e-9
    d = dict(base, canopy=[{"kind": "random_leaves", "lai": 1.0, "height": [0.0, 1.0], "size": 0.05,
                            "shape": "square", "sides": 8, "material": "leaf"}])
    with pytest.raises(SceneError, match="sets the vertices of a disk outline"):
        load_scene(d)
