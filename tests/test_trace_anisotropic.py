"""The tracer turns an anisotropic leaf lobe with each leaf's midrib.

Scene: one horizontal leaf larger than the periodic 1 x 1 m plot (so it covers every point of
it), over a black ground, lit by the sun alone. Every photon meets the leaf once: what it
reflects leaves the canopy upward, what it transmits is absorbed by the ground. So, exactly:

* the canopy reflectance is the leaf's directional-hemispherical reflectance for the sun's
  direction in the leaf's frame (``x`` along the midrib), ``Leaf.reflectance(theta, side,
  phi_i_deg)``, a deterministic quadrature of :mod:`canopyrt.bsdf` (tested there against Monte
  Carlo and direct quadrature); the tracer's value agrees within 4 of its standard errors plus the
  quadrature's 1e-3 allowance;
* the BRF toward a view is ``pi f(wi, wo)`` in the leaf's frame (single scattering off one flat
  surface), ``Leaf.eval``, to 4 standard errors of the peel-off estimate.

The midrib is read from the built geometry (``Geometry.leaf_axes``, which the outline's
placement writes), the frame is built here from it and the leaf's normal, independently of the
tracer's :func:`canopyrt.trace.kernels.leaf_frame`. The sun is placed along the midrib and across
it, where the lobe differs by far more than the tolerance; with the roughnesses swapped the two
answers swap. An imported mesh (the plot's square, ``midrib = "v"``) meets the same references
with the frame built from the midrib written into its texture coordinates.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.geometry import build_geometry
from canopyrt.leaves import PARAMETERS
from canopyrt.sensors.brf import direction

SIDE = dict(kd=0.05, ks=1.0, n=1.6)
SUN_ZENITH = 70.0
"""Low sun: the reflectance of the lobes below changes by 0.03 within 20 deg of the midrib."""
BTDF = dict(kL=0.1, n=1.4, alpha=0.5, alpha2=0.3, beta=0.5)
VIEWS = [(0.0, 0.0), (40.0, 30.0), (50.0, 200.0), (30.0, 290.0)]


def leaf_file(path, alpha, alpha_y):
    """A fitted-leaf parameter file: the same anisotropic lobe on both sides."""
    wl = np.array([500.0, 600.0])
    v = {}
    for s in ("front", "back"):
        v.update({f"{s}_kd": SIDE["kd"], f"{s}_ks": SIDE["ks"], f"{s}_n": SIDE["n"], f"{s}_alpha": alpha,
                  f"{s}_alpha_y": alpha_y})
    v.update(BTDF)
    assert set(PARAMETERS) <= set(v)
    ds = xr.Dataset({k: ("wavelength", np.full(wl.size, x)) for k, x in v.items()}, coords={"wavelength": wl})
    ds.to_netcdf(path)
    return str(path)


def scene(path, sun_azimuth, photons=100_000, canopy=None):
    leaf = {"kind": "random_leaves", "name": "sheet", "lai": 2.0, "lad": "horizontal", "size": 0.8,
            "height": [0.5, 0.5], "shape": "disk", "sides": 32, "material": "leaf", "seed": 5}
    return {"plot": {"size": [1.0, 1.0]}, "spectral": {"bands": [550.0]},
            "materials": {"leaf": {"kind": "fitted", "path": path},
                          "soil": {"kind": "lambertian", "reflectance": 0.0}},
            "canopy": canopy or [leaf], "ground": {"material": "soil"},
            "illumination": {"sun_zenith": SUN_ZENITH, "sun_azimuth": sun_azimuth, "diffuse_fraction": 0.0},
            "sensors": [{"kind": "brf", "name": "brf", "planes": [], "views": [list(v) for v in VIEWS]}],
            "simulation": {"photons": photons, "seed": 3}}


def leaf_frame(geo):
    """(x = midrib, y = n x midrib, z = n) of the one leaf, built here from the geometry."""
    assert geo.leaf_axes.shape == (1, 3)
    n = geo.normals()[0]
    assert np.allclose(geo.normals(), n) and abs(n[2]) == pytest.approx(1.0)
    a = geo.leaf_axes[0]
    assert abs(a @ n) < 1e-12 and np.linalg.norm(a) == pytest.approx(1.0)
    return np.stack([a, np.cross(n, a), n])


@pytest.mark.parametrize("roughness", [(0.05, 0.8), (0.8, 0.05)], ids=["narrow-along", "wide-along"])
def test_reflectance_and_brf_follow_the_midrib(tmp_path, roughness):
    path = leaf_file(tmp_path / "leaf.nc", *roughness)
    sc = load_scene(scene(path, 0.0))
    geo = build_geometry(sc)
    frame = leaf_frame(geo)
    along_and_across(path, frame, sc.materials["leaf"].bsdf())


def along_and_across(path, frame, bsdf, canopy=None):
    """Trace the scene with the sun along the midrib (``frame[0]``) and across it: the canopy
    reflectance against the leaf's own for the sun's direction in ``frame``, and each view's
    BRF against ``pi f``; the lobe must tell along from across."""
    m = frame[0]
    axis_azimuth = math.degrees(math.atan2(m[0], m[1]))               # clockwise from +y
    got = {}
    for label, turn in (("along", 0.0), ("across", 90.0)):
        sc = load_scene(scene(path, axis_azimuth + turn, canopy=canopy))
        li = frame @ -sc.illumination.sun_direction()
        side = "front" if li[2] > 0 else "back"
        phi = math.degrees(math.atan2(li[1], li[0]))
        ref = float(bsdf.reflectance(SUN_ZENITH, side, phi_i_deg=phi)[0])
        ds = canopyrt.run(sc, progress=False)
        r = float(ds["canopy_reflectance"].values[0])
        se = float(ds["canopy_reflectance_stderr"].values[0])
        assert abs(r - ref) <= 4.0 * se + 1e-3, (label, r, se, ref)
        got[label] = ref
        # the BRF toward each view: pi f in the leaf frame
        brf = ds["brf_brf"].isel(wavelength=0).values
        brf_se = ds["brf_brf_stderr"].isel(wavelength=0).values
        for k in range(len(VIEWS)):
            wo = direction(float(ds["brf_view_zenith"].values[k]), float(ds["brf_view_azimuth"].values[k]))
            f = float(bsdf.eval(li, frame @ wo).ravel()[0])
            assert abs(brf[k] - math.pi * f) <= 4.0 * brf_se[k] + 1e-9, (label, k, brf[k], brf_se[k], math.pi * f)
    # the lobe is anisotropic enough for the test to tell along from across
    assert abs(got["along"] - got["across"]) > 0.05, got


def test_a_mesh_with_an_anisotropic_material_is_refused(tmp_path):
    from canopyrt.geometry.mesh import write_mesh

    path = leaf_file(tmp_path / "leaf.nc", 0.05, 0.8)
    v = np.array([[0.1, 0.1, 0.5], [0.9, 0.1, 0.5], [0.5, 0.9, 0.5]])
    write_mesh(str(tmp_path / "m.obj"), v, np.array([[0, 1, 2]]))
    d = scene(path, 0.0, canopy=[{"kind": "mesh", "path": str(tmp_path / "m.obj"), "material": "leaf"}])
    with pytest.raises(SceneError, match="anisotropic.*midrib.*isotropic material"):
        build_geometry(load_scene(d))


def test_isotropic_scenes_keep_onb_frames(tmp_path):
    """Where no material is anisotropic no triangle carries a midrib (its frame stays onb's and
    isotropic results stay what they were); where one is, its leaves' triangles carry it."""
    from canopyrt.trace.embree import EmbreeScene
    from canopyrt.trace.engine import _triangle_table

    for alpha_y, has in ((0.08, False), (0.5, True)):
        sc = load_scene(scene(leaf_file(tmp_path / f"l{alpha_y}.nc", 0.08, alpha_y), 0.0))
        geo = build_geometry(sc)
        rec = _triangle_table(geo, EmbreeScene(geo.vertices, geo.triangles, periodic=sc.plot.size))
        assert rec.dtype.itemsize == 32
        assert np.all(np.isfinite(rec["spin"])) == has and (np.all(np.isnan(rec["spin"])) != has)


MESH_MIDRIB_DEG = 30.0
"""The mesh's texture ``v`` axis, counter-clockwise from +x: the midrib it is given."""


def uv_sheet(path):
    """The plot's square as one horizontal two-triangle mesh at 0.5 m whose texture ``v`` grows
    along :data:`MESH_MIDRIB_DEG`: ``u = x cos a + y sin a``, ``v = -x sin a + y cos a`` with
    ``a`` 90 deg less, so that ``dP/dv = (-sin a, cos a, 0)`` is the midrib."""
    a = math.radians(MESH_MIDRIB_DEG - 90.0)          # u along a, v along a + 90 deg
    xy = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    lines = [f"v {x} {y} 0.5" for x, y in xy]
    lines += [f"vt {x * math.cos(a) + y * math.sin(a)} {-x * math.sin(a) + y * math.cos(a)}" for x, y in xy]
    lines += ["f 1/1 2/2 3/3", "f 1/1 3/3 4/4"]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_a_mesh_takes_its_midribs_from_its_texture(tmp_path):
    """The same references as the leaf's, for an imported mesh with ``midrib = "v"``: its one
    sheet covers the plot, and the frame is built from the midrib written into the texture."""
    path = leaf_file(tmp_path / "leaf.nc", 0.05, 0.8)
    mesh = {"kind": "mesh", "name": "sheet", "path": uv_sheet(tmp_path / "sheet.obj"), "material": "leaf",
            "midrib": "v"}
    sc = load_scene(scene(path, 0.0, canopy=[mesh]))
    geo = build_geometry(sc)
    m = np.array([math.cos(math.radians(MESH_MIDRIB_DEG)), math.sin(math.radians(MESH_MIDRIB_DEG)), 0.0])
    assert geo.triangle_axes.shape == (2, 3)
    assert "midribs along the texture's v axis on 2 of 2 triangles" in geo.entries[0].notes
    np.testing.assert_allclose(np.abs(geo.triangle_axes @ m), 1.0, atol=1e-12)
    n = np.array([0.0, 0.0, 1.0])
    assert np.allclose(geo.normals(), n)
    along_and_across(path, np.stack([m, np.cross(n, m), n]), sc.materials["leaf"].bsdf(), canopy=[mesh])


def test_a_mesh_midrib_needs_texture_coordinates(tmp_path):
    from canopyrt.geometry.mesh import write_mesh

    path = leaf_file(tmp_path / "leaf.nc", 0.05, 0.8)
    v = np.array([[0.1, 0.1, 0.5], [0.9, 0.1, 0.5], [0.5, 0.9, 0.5]])
    write_mesh(str(tmp_path / "m.obj"), v, np.array([[0, 1, 2]]))
    d = scene(path, 0.0, canopy=[{"kind": "mesh", "path": str(tmp_path / "m.obj"), "material": "leaf",
                                  "midrib": "v"}])
    with pytest.raises(SceneError, match=r"midrib.*no usable texture coordinates"):
        build_geometry(load_scene(d))
    d["canopy"][0]["midrib"] = "w"
    with pytest.raises(SceneError, match="midrib"):
        load_scene(d)
