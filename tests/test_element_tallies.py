"""Absorbed light per leaf and per triangle (``simulation.absorption_by = "leaf"`` / ``"triangle"``)
against independent answers.

References:
- conservation: the elements' absorption sums to the canopy's, per band, to rounding (both are
  sums of the same events), and a leaf's triangles sum to the leaf;
- a single horizontal leaf of area ``A`` over black soil in the sun absorbs ``(1 - rho - tau)
  A / (Lx Ly)`` of the incident horizontal irradiance (bi-Lambertian: every photon that hits
  it keeps ``rho + tau`` of its weight and leaves for good), and ``(1 - albedo(theta_s)) A /
  (Lx Ly)`` for a fitted leaf (``Leaf.albedo``, the BSDF's directional-hemispherical
  reflectance plus transmittance by quadrature); it is wholly sunlit;
- the sunlit share of a horizontal square leaf under an identical one ``h`` above it: the exact
  overlap of the two shadows, ``min(1, h tan(theta_s) / a)`` for side ``a`` and the sun's
  azimuth along a side (0 at nadir sun);
- the standard errors against the spread of the values over independent seeds (chi-square per
  degree of freedom near 1);
- bitwise the same for any batch size and thread count, as the dense tallies, on a Dask cluster,
  and when an interrupted run resumes from its checkpoint (the local run is the reference);
- the absorbed PPFD of a horizontal leaf, ``sum_b Q_b (1 - rho_b - tau_b)`` per unit leaf area,
  and its standard error against the binomial one and against the spread over seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import canopyrt
from canopyrt.config import load_scene
from canopyrt.geometry.mesh import write_mesh

FLUXES = ("canopy_absorption", "ground_absorption", "canopy_reflectance", "truncated")


def _scene(canopy, by="leaf", bands=(550.0, 650.0), rho=(0.3, 0.1), tau=(0.2, 0.05), soil=0.2, sun=30.0,
           azimuth=0.0, diffuse=0.3, photons=60_000, seed=1, plot=(2.0, 2.0), leaf=None):
    mats = {"leaf": leaf or {"kind": "lambertian", "reflectance": list(rho), "transmittance": list(tau)},
            "soil": {"kind": "lambertian", "reflectance": soil}}
    return {"plot": {"size": list(plot)}, "spectral": {"bands": list(bands)}, "materials": mats, "canopy": canopy,
            "ground": {"material": "soil"},
            "illumination": {"sun_zenith": sun, "sun_azimuth": azimuth, "diffuse_fraction": diffuse},
            "simulation": {"photons": photons, "seed": seed, "absorption_by": by}}


LAYER = [{"kind": "random_leaves", "lai": 1.5, "lad": "spherical", "size": 0.12, "height": [0.2, 1.2],
          "material": "leaf", "seed": 4}]


def _run(d, **kw):
    return canopyrt.run(load_scene(d), progress=False, **kw)


def test_elements_sum_to_the_canopy_and_do_not_depend_on_batches():
    ds = _run(_scene(LAYER))
    a = ds.absorption_by_element
    assert a.dims == ("wavelength", "element") and a.sizes["element"] > 100
    np.testing.assert_allclose(a.sum("element").values, ds.canopy_absorption.values, rtol=1e-12)
    np.testing.assert_allclose(float(ds.element_area.sum()) / 4.0, 1.5, rtol=1e-9)     # the LAI, leaf by leaf
    other = _run(_scene(LAYER), batch_size=768, threads=1)
    for v in ds.data_vars:
        assert np.array_equal(ds[v].values, other[v].values, equal_nan=True), v
    # by triangle: the same photons, so each leaf's triangles sum to the leaf (to rounding)
    tri = _run(_scene(LAYER, by="triangle"))
    np.testing.assert_allclose(tri.canopy_absorption.values, ds.canopy_absorption.values, rtol=1e-12)
    leaf = tri.element_leaf.values
    summed = np.stack([np.bincount(leaf, weights=tri.absorption_by_element.values[b], minlength=a.sizes["element"])
                       for b in range(2)])
    np.testing.assert_allclose(summed, a.values, rtol=1e-9, atol=1e-15)


def _square(tmp_path, name, zs, side=1.0, centre=(1.0, 1.0)):
    """Horizontal square leaves of ``side`` at heights ``zs`` over ``centre``, as one mesh."""
    h = side / 2
    cx, cy = centre
    v, t = [], []
    for k, z in enumerate(zs):
        v += [[cx - h, cy - h, z], [cx + h, cy - h, z], [cx + h, cy + h, z], [cx - h, cy + h, z]]
        t += [[4 * k, 4 * k + 1, 4 * k + 2], [4 * k, 4 * k + 2, 4 * k + 3]]
    path = tmp_path / name
    write_mesh(str(path), np.array(v, dtype=float), np.array(t))
    return [{"kind": "mesh", "name": "leaves", "path": str(path), "material": "leaf"}]


@pytest.mark.parametrize("sun", [0.0, 40.0])
def test_a_single_lambertian_leaf_absorbs_its_share(tmp_path, sun):
    canopy = _square(tmp_path, "one.obj", [1.0])
    d = _scene(canopy, by="triangle", rho=(0.3, 0.1), tau=(0.2, 0.05), soil=0.0, sun=sun, diffuse=0.0,
               photons=80_000)
    ds = _run(d)
    p = 1.0 / 4.0                                   # A / (Lx Ly): the leaf's share of the beam
    for b, k in enumerate((0.5, 0.85)):             # 1 - rho - tau per band
        got = float(ds.absorption_by_element.isel(wavelength=b).sum())
        se = k * math.sqrt(p * (1 - p) / 80_000)    # each photon absorbs k or nothing
        assert abs(got - k * p) < 4 * se, (b, got, k * p)
    lit = ds.sunlit_fraction.values
    area = ds.element_area.values
    share = float(np.sum(lit * area) / area.sum())
    assert abs(share - 1.0) < 4 * math.sqrt((1 - p) / (p * 80_000)), share


def test_a_single_fitted_leaf_absorbs_one_minus_its_albedo(tmp_path):
    from canopyrt.leaves import load_leaf

    sun = 35.0
    canopy = _square(tmp_path, "one.obj", [1.0])
    d = _scene(canopy, by="triangle", soil=0.0, sun=sun, diffuse=0.0, photons=100_000,
               leaf={"kind": "fitted", "leaf": "maple"})
    ds = _run(d)
    leaf = load_leaf("maple", [550.0, 650.0])
    albedo = np.asarray(leaf.albedo(sun, side="front")).reshape(-1)
    want = (1.0 - albedo) * 0.25
    got = ds.absorption_by_element.sum("element").values
    se = np.sqrt((ds.absorption_by_element_stderr ** 2).sum("element").values)
    assert np.all(np.abs(got - want) < 4 * se + 1e-4), (got, want, se)


@pytest.mark.parametrize("sun,share", [(0.0, 0.0), (45.0, 0.5), (70.0, 1.0)])
def test_the_sunlit_share_of_a_shaded_leaf_is_the_shadows_overlap(tmp_path, sun, share):
    # lower leaf at 1 m, an identical one 0.5 m above it; sun from the east (azimuth 90): the
    # upper shadow slides along x by h tan(theta) = 0.5 tan(theta)
    canopy = _square(tmp_path, "two.obj", [1.0, 1.5])
    d = _scene(canopy, by="triangle", bands=(550.0,), rho=(0.1,), tau=(0.05,), sun=sun, azimuth=90.0, diffuse=0.0,
               photons=80_000, plot=(3.0, 3.0))
    ds = _run(d)
    lit, se, area = ds.sunlit_fraction.values, ds.sunlit_fraction_stderr.values, ds.element_area.values
    z = ds.element_z.values
    low = np.isclose(z, 1.0)
    assert low.sum() == 2 and (~low).sum() == 2
    got = float(np.sum((lit * area)[low]) / area[low].sum())
    err = float(np.sqrt(np.sum((se * area)[low] ** 2)) / area[low].sum())
    assert abs(got - share) < 4 * err + 1e-12, (got, share, err)
    top = float(np.sum((lit * area)[~low]) / area[~low].sum())      # the upper leaf is wholly sunlit
    assert abs(top - 1.0) < 4 * float(np.sqrt(np.sum((se * area)[~low] ** 2)) / area[~low].sum())


def test_standard_errors_match_the_spread_over_seeds():
    runs = [_run(_scene(LAYER, photons=20_000, seed=s)) for s in range(1, 9)]
    x = np.stack([r.absorption_by_element.isel(wavelength=0).values for r in runs])
    se = np.stack([r.absorption_by_element_stderr.isel(wavelength=0).values for r in runs])
    keep = x.mean(axis=0) > 0
    dev = x[:, keep] - x[:, keep].mean(axis=0)
    chi2 = float(np.sum(dev ** 2 / np.mean(se[:, keep] ** 2, axis=0)) / (keep.sum() * (len(runs) - 1)))
    # chi-square per degree of freedom of about 1,000 degrees: within a few sqrt(2 / dof) of 1
    assert 0.85 < chi2 < 1.15, chi2


def test_placed_trees_split_by_leaf(tmp_path):
    (tmp_path / "p.csv").write_text("x,y,rotation,scale,id\n0.5,0.5,0,1,7\n1.5,1.4,90,0.8,9\n")
    tree = {"crown": "ellipsoid", "crown_radius": 0.4, "crown_height": 0.8, "crown_base": 0.3, "leaf_area": 0.6,
            "lad": "spherical", "shape": "disk", "size": 0.05, "material": "leaf", "seed": 2}
    d = _scene([{"kind": "instances", "name": "trees", "template": tree, "placements": str(tmp_path / "p.csv")}])
    ds = _run(d)
    np.testing.assert_allclose(ds.absorption_by_element.sum("element").values, ds.canopy_absorption.values,
                               rtol=1e-12)
    place = ds.element_placement.values
    assert set(place.tolist()) == {7, 9} and (place == 7).sum() == (place == 9).sum()
    # each tree's leaf area: 0.6 m^2 times its scale squared
    np.testing.assert_allclose([ds.element_area.values[place == 7].sum(), ds.element_area.values[place == 9].sum()],
                               [0.6, 0.6 * 0.64], rtol=1e-9)


def test_absorbed_ppfd_of_a_horizontal_leaf(tmp_path):
    # A horizontal leaf intercepts the horizontal irradiance per unit of its area, whatever the
    # sun's zenith, and absorbs 1 - rho - tau of it per band: its absorbed PPFD is
    # sum_b Q_b (1 - rho_b - tau_b), Q_b the bands' incident photon flux (a flat spectrum: the
    # PPFD shared by band width). Each photon absorbs K or nothing, with p = A / (Lx Ly) of them
    # hitting, so the standard error is K sqrt(p (1 - p) / N) / p.
    path = tmp_path / "tri.obj"
    write_mesh(str(path), np.array([[0.5, 0.5, 1.0], [1.5, 0.5, 1.0], [0.5, 1.5, 1.0]]), np.array([[0, 1, 2]]))
    canopy = [{"kind": "mesh", "name": "leaves", "path": str(path), "material": "leaf"}]
    n = 80_000
    d = _scene(canopy, by="triangle", bands=(475.0, 625.0), rho=(0.1, 0.3), tau=(0.05, 0.2), soil=0.0, sun=35.0,
               diffuse=0.0, photons=n)
    d["spectral"]["widths"] = [150.0, 150.0]
    d["illumination"]["ppfd"] = 1500.0
    ds = _run(d)
    want = 750.0 * 0.85 + 750.0 * 0.5
    p = 0.125                                   # A / (Lx Ly)
    se = want * math.sqrt(p * (1 - p) / n) / p
    got, got_se = float(ds.absorbed_ppfd.values[0]), float(ds.absorbed_ppfd_stderr.values[0])
    assert ds.absorbed_ppfd.attrs["units"] == "umol m-2 s-1"
    assert abs(got - want) < 4 * se, (got, want, se)
    # the reported error from the per-atom sums of squares: 312 atoms, so within ~4 x 4 %
    assert abs(got_se / se - 1.0) < 0.16, (got_se, se)
    # and it is the PAR-weighted absorption per leaf area
    q = np.array([750.0, 750.0])
    np.testing.assert_allclose(got, float(q @ ds.absorption_by_element.values[:, 0]) * 4.0 / 0.5, rtol=1e-12)


def test_absorbed_ppfd_errors_match_the_spread_over_seeds():
    runs = []
    for s in range(1, 9):
        d = _scene(LAYER, bands=(475.0, 625.0), photons=20_000, seed=s)
        d["spectral"]["widths"] = [150.0, 150.0]
        d["illumination"]["ppfd"] = 1000.0
        runs.append(_run(d))
    x = np.stack([r.absorbed_ppfd.values for r in runs])
    se = np.stack([r.absorbed_ppfd_stderr.values for r in runs])
    keep = x.mean(axis=0) > 0
    dev = x[:, keep] - x[:, keep].mean(axis=0)
    chi2 = float(np.sum(dev ** 2 / np.mean(se[:, keep] ** 2, axis=0)) / (keep.sum() * (len(runs) - 1)))
    assert 0.85 < chi2 < 1.15, chi2


UNITS3 = 3 * 128 * 256 + 1000         # three whole units and a partial one


def _same(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)


def test_on_a_dask_cluster_bitwise_the_local_run():
    pytest.importorskip("distributed")
    d = _scene(LAYER, photons=UNITS3)
    _same(_run(d, dask_workers=2), _run(d))


def test_an_interrupted_run_resumes_to_the_same_elements(tmp_path, interrupted_at_unit):
    from canopyrt.trace.checkpoint import CheckpointError
    from canopyrt.trace.run import RunInterrupted

    d = _scene(LAYER, photons=UNITS3)
    out = str(tmp_path / "run.nc")
    with interrupted_at_unit(2), pytest.raises(RunInterrupted):
        _run(d, checkpoint=out, checkpoint_every=1)
    import xarray as xr
    with xr.open_dataset(out, engine="h5netcdf") as part:
        part = part.load()
    assert part.attrs["checkpoint_units_done"] == 2 and "checkpoint_element_S" in part
    _same(_run(d, checkpoint=out, resume=True), _run(d))
    # a checkpoint without the element sums cannot continue a per-leaf run
    bare = part.drop_vars([v for v in part.data_vars if v.startswith("checkpoint_element_")])
    bare.encoding = {}
    bare.to_netcdf(tmp_path / "bare.nc", engine="h5netcdf")
    with pytest.raises(CheckpointError, match="without them"):
        _run(d, checkpoint=str(tmp_path / "bare.nc"), resume=True)


def test_triangles_join_back_to_the_mesh_file(tmp_path):
    # faces 0 and 2 of the file are leaves; face 1 has zero area (dropped on loading) and face 2
    # straddles the plot's corner, so wrapping cuts it into pieces: still one element, with its
    # whole area (the triangle's, by hand) and its index in the file
    v = np.array([[0.2, 0.2, 1.0], [0.8, 0.2, 1.0], [0.2, 0.8, 1.0],        # face 0: area 0.18
                  [0.5, 0.5, 1.0], [0.6, 0.6, 1.0], [0.7, 0.7, 1.0],        # face 1: collinear
                  [1.7, 1.7, 1.2], [2.5, 1.7, 1.2], [1.7, 2.5, 1.2]])       # face 2: area 0.32, across x = y = 2
    path = tmp_path / "m.obj"
    write_mesh(str(path), v, np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]]))
    canopy = [{"kind": "mesh", "name": "leaves", "path": str(path), "material": "leaf", "degenerate": "drop"}]
    ds = _run(_scene(canopy, by="triangle", photons=20_000))
    assert ds.sizes["element"] == 2
    np.testing.assert_array_equal(ds.element_face.values, [0, 2])
    np.testing.assert_allclose(ds.element_area.values, [0.18, 0.32], rtol=1e-12)
    assert list(ds.element_entry.values) == ["leaves", "leaves"]
    np.testing.assert_allclose(ds.absorption_by_element.sum("element").values, ds.canopy_absorption.values,
                               rtol=1e-12)


def test_leaf_split_of_a_scene_without_leaves_says_what_to_give(tmp_path):
    from canopyrt.config import SceneError

    with pytest.raises(SceneError, match="triangle"):
        _run(_scene(_square(tmp_path, "one.obj", [1.0]), by="leaf", photons=1000))
