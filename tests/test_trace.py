"""The tracer against independent answers: energy closure, exact bare-soil and conservative
cases, Beer-Lambert for the uncollided beam, bitwise determinism, periodicity, hero-band versus
one-band runs, the reported standard errors against the spread over seeds, and hard cases."""

import copy
import functools
import math

import numpy as np
import pytest

import canopyrt
from canopyrt.config import load_scene
from canopyrt.geometry import build_geometry

FLUXES = ("canopy_absorption", "ground_absorption", "canopy_reflectance", "truncated")


def scene(canopy, bands=(550.0,), rho=0.45, tau=0.45, soil=0.2, plot=(2.0, 2.0), sun=30.0,
          azimuth=0.0, diffuse=0.0, sky="isotropic", photons=20_000, seed=1, max_order=None,
          materials=None):
    nb = len(bands)
    mats = {"leaf": {"kind": "lambertian", "reflectance": [rho] * nb if np.isscalar(rho) else list(rho),
                     "transmittance": [tau] * nb if np.isscalar(tau) else list(tau)},
            "soil": {"kind": "lambertian", "reflectance": [soil] * nb if np.isscalar(soil) else list(soil)}}
    mats.update(materials or {})
    d = {"plot": {"size": list(plot)}, "spectral": {"bands": list(bands)}, "materials": mats,
         "canopy": canopy, "ground": {"material": "soil"},
         "illumination": {"sun_zenith": sun, "sun_azimuth": azimuth, "diffuse_fraction": diffuse, "sky": sky},
         "simulation": {"photons": photons, "seed": seed}}
    if max_order:
        d["simulation"]["max_order"] = max_order
    return d


def leaves(lai=1.0, lad="spherical", size=0.03, height=(0.2, 1.2), seed=1, shape="disk", material="leaf"):
    return {"kind": "random_leaves", "lai": lai, "lad": lad, "size": size, "height": list(height),
            "seed": seed, "shape": shape, "material": material}


def run(d, **kw):
    return canopyrt.run(load_scene(d), progress=False, **kw)


def closure(ds):
    return sum(ds[v].values for v in FLUXES)


def test_energy_closure_lambertian():
    ds = run(scene([leaves(lai=2.0)], bands=(550.0, 865.0), rho=(0.1, 0.45), tau=(0.05, 0.45), diffuse=0.3))
    # conservation: every photon's weight ends absorbed, reflected or truncated (sum = 1 per band)
    np.testing.assert_allclose(closure(ds), 1.0, rtol=0, atol=1e-9)
    assert ds.attrs["rays_microfacet_events"] == 0
    assert np.all(ds.truncated.values == 0)
    # the profile and the groups partition the canopy absorption; the ground map averages to the
    # plot's ground irradiance
    np.testing.assert_allclose(ds.absorption_profile.sum("height"), ds.canopy_absorption, rtol=1e-12)
    np.testing.assert_allclose(ds.absorption_by_group.sum("group"), ds.canopy_absorption, rtol=1e-12)


def test_energy_closure_fitted_and_order_limit():
    mats = {"maple": {"kind": "fitted", "leaf": "maple"}}
    d = scene([leaves(lai=2.0, material="maple", shape="maple")], bands=(450.0, 550.0, 865.0),
              materials=mats, photons=5000)
    ds = run(d)
    np.testing.assert_allclose(closure(ds), 1.0, rtol=0, atol=1e-9)
    assert ds.attrs["rays_microfacet_events"] > 0
    d["simulation"]["max_order"] = 1
    ds1 = run(d)
    np.testing.assert_allclose(closure(ds1), 1.0, rtol=0, atol=1e-9)
    assert np.all(ds1.truncated.values > 0)
    # single scattering reflects less than all orders
    assert np.all(ds1.canopy_reflectance.values < ds.canopy_reflectance.values)


def test_conservative_canopy_reflects_everything():
    # rho + tau = 1 and a white soil: nothing is absorbed, so all light leaves the top (RAMI's
    # "purist corner"); weights never change, so the reflectance is 1 to rounding
    ds = run(scene([leaves(lai=1.0)], rho=0.5, tau=0.5, soil=1.0, photons=4000))
    np.testing.assert_allclose(ds.canopy_reflectance.values, 1.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ds.canopy_absorption.values, 0.0, atol=1e-9)


def test_bare_soil_exact():
    # LAI 0: every photon reaches the ground uncollided, the soil reflects rho_g and it escapes
    ds = run(scene([], soil=0.3, photons=3000))
    np.testing.assert_allclose(ds.ground_irradiance.values, 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.ground_irradiance_direct.values, 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.canopy_reflectance.values, 0.3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds.ground_absorption.values, 0.7, rtol=0, atol=1e-12)
    ds = run(scene([leaves(lai=0.0)], soil=0.3, photons=1000, diffuse=0.5))
    np.testing.assert_allclose(ds.ground_irradiance.values, 1.0, atol=1e-12)


G0 = {"spherical": lambda t: 0.5 * np.ones_like(t)}


@pytest.mark.parametrize("lad,lai,sun", [("spherical", 1.0, 0.0), ("spherical", 3.0, 60.0),
                                         ("planophile", 2.0, 30.0), ("erectophile", 5.0, 30.0),
                                         ("erectophile", 1.0, 60.0)])
def test_direct_beam_beer_lambert(lad, lai, sun):
    """Uncollided ground irradiance against exp(-G LAI / cos) (Beer-Lambert; G analytic).

    Reference: P = (1 - a G / (A cos))^N for N independent leaves of area a (Nilson 1971),
    whose difference from Beer-Lambert is the finite-leaf bound; the canopy realisation adds
    noise of its own, so the standard error comes from the spread over 6 canopies (6 seeds)."""
    from canopyrt.geometry.lad import make_lad
    G = float(make_lad(lad).G(np.radians(sun)))
    vals = []
    for s in range(6):
        ds = run(scene([leaves(lai=lai, lad=lad, seed=10 + s)], sun=sun, photons=20_000, seed=s + 1))
        vals.append(float(ds.ground_irradiance_direct.values[0]))
    geo = build_geometry(load_scene(scene([leaves(lai=lai, lad=lad, seed=10)], sun=sun)))
    n = geo.entries[0].leaves
    a = lai * 4.0 / n
    mu = math.cos(math.radians(sun))
    beer = math.exp(-G * lai / mu)
    finite = (1 - a * G / (4.0 * mu)) ** n
    se = np.std(vals, ddof=1) / math.sqrt(len(vals))
    assert abs(np.mean(vals) - beer) < 4 * se + abs(finite - beer) + 1e-4, (np.mean(vals), beer, se)


def test_deterministic_for_any_batch_and_threads():
    d = scene([leaves(lai=2.0)], bands=(550.0, 865.0), rho=(0.1, 0.45), tau=(0.05, 0.45), photons=5000,
              diffuse=0.4)
    ref = run(d, batch_size=256, threads=1)
    for bs, th in [(1024, 2), (4096, 1), (5000, 3), (768, 2)]:
        ds = run(d, batch_size=bs, threads=th)
        for v in ref.data_vars:
            assert np.array_equal(ref[v].values, ds[v].values), (v, bs, th)
    other = run(d, seed=2)
    assert not np.array_equal(other.canopy_absorption.values, ref.canopy_absorption.values)


def test_periodic_shift(tmp_path):
    # the same canopy shifted by half a plot (through a mesh, wrapped by the geometry) gives the
    # same fluxes within the Monte Carlo error: the plot has no edges
    from canopyrt.geometry.mesh import write_mesh
    geo = build_geometry(load_scene(scene([leaves(lai=2.0, size=0.1)])))
    path = tmp_path / "c.obj"
    write_mesh(str(path), geo.vertices, geo.triangles)
    base = scene([{"kind": "mesh", "path": str(path), "material": "leaf"}], photons=40_000)
    shifted = copy.deepcopy(base)
    shifted["canopy"][0]["translate"] = [1.0, 1.0, 0.0]
    a, b = run(base), run(shifted)
    for v in ("canopy_absorption", "ground_irradiance_direct", "canopy_reflectance"):
        se = math.hypot(float(a[f"{v}_stderr"][0]), float(b[f"{v}_stderr"][0]))
        assert abs(float(a[v][0]) - float(b[v][0])) < 4 * se, v


def test_hero_band_matches_single_bands():
    # fitted oak leaves traced with 3 bands on one path (hero band + band-averaged pdf) against
    # each band traced alone (its own sampling, another seed): equal within 4 standard errors
    mats = {"oak": {"kind": "fitted", "leaf": "oak"}}
    bands = (500.0, 680.0, 850.0)
    d = scene([leaves(lai=2.0, material="oak")], bands=bands, materials=mats, photons=20_000, soil=0.1)
    multi = run(d)
    for i, lam in enumerate(bands):
        one = copy.deepcopy(d)
        one["spectral"]["bands"] = [lam]
        one["materials"]["leaf"] = {"kind": "lambertian", "reflectance": 0.4, "transmittance": 0.4}  # unused
        one["materials"]["soil"]["reflectance"] = [0.1]
        ds = run(one, seed=7)
        for v in ("canopy_absorption", "canopy_reflectance", "ground_irradiance"):
            se = math.hypot(float(multi[f"{v}_stderr"][i]), float(ds[f"{v}_stderr"][0]))
            assert abs(float(multi[v][i]) - float(ds[v][0])) < 4 * se, (v, lam)


def test_stderr_matches_spread_over_seeds():
    d = scene([leaves(lai=2.0)], photons=4096, diffuse=0.3)
    runs = [run(d, seed=s) for s in range(1, 31)]
    for v in ("canopy_absorption", "ground_irradiance", "canopy_reflectance"):
        vals = np.array([float(r[v][0]) for r in runs])
        rep = np.mean([float(r[f"{v}_stderr"][0]) for r in runs])
        ratio = np.std(vals, ddof=1) / rep
        assert 0.7 < ratio < 1.4, (v, ratio)


@pytest.mark.parametrize("case", ["sun0", "sun89", "coplanar", "touching", "big_leaf", "mixed_sizes",
                                  "along_wall", "far_mesh"])
def test_hard_cases_keep_closure(case, tmp_path):
    canopy = [leaves(lai=1.5)]
    kw = {}
    if case == "sun0":
        kw["sun"] = 0.0
    elif case == "sun89":
        kw["sun"] = 89.0
    elif case == "coplanar":
        canopy = [leaves(lai=3.0, lad="horizontal", height=(0.7, 0.7), size=0.1)]
    elif case == "touching":
        canopy = [leaves(lai=1.0, lad="vertical", height=(0.0, 0.3), size=0.15)]
    elif case == "big_leaf":
        canopy = [leaves(lai=1.0, size=1.5, lad="planophile", height=(0.5, 3.0))]
    elif case == "mixed_sizes":   # 0.1 mm and 10 m leaves in one 10 x 10 m scene
        kw["plot"] = (10.0, 10.0)
        canopy = [leaves(lai=2e-5, size=1e-4, seed=2, height=(0.5, 1.0)),
                  leaves(lai=math.pi, size=10.0, seed=3, lad="planophile", height=(0.0, 20.0))]
    elif case == "along_wall":
        kw.update(sun=60.0, azimuth=0.0)   # travel parallel to the x walls
    elif case == "far_mesh":
        from canopyrt.geometry.mesh import write_mesh
        geo = build_geometry(load_scene(scene([leaves(lai=1.0)])))
        write_mesh(str(tmp_path / "far.obj"), geo.vertices + np.array([1e5, 1e5, 0.0]), geo.triangles)
        canopy = [{"kind": "mesh", "path": str(tmp_path / "far.obj"), "material": "leaf"}]
    ds = run(scene(canopy, photons=4000, diffuse=0.2, **kw))
    if case == "mixed_sizes":
        assert ds.attrs["lai"] > math.pi - 1e-6
    for v in ds.data_vars:
        assert np.all(np.isfinite(ds[v].values)), v
    np.testing.assert_allclose(closure(ds), 1.0, rtol=0, atol=1e-9)
    assert ds.attrs["rays_stuck_photons"] == 0


def test_result_contract_and_netcdf(tmp_path):
    ds = run(scene([leaves()], bands=(550.0, 865.0), photons=2000) | {
        "sensors": [{"kind": "ground_map", "name": "under", "cell": 0.5}]})
    for v in ("canopy_absorption", "ground_absorption", "canopy_reflectance", "ground_irradiance",
              "ground_irradiance_direct", "absorption_profile", "absorption_by_group", "under_irradiance"):
        assert v in ds and f"{v}_stderr" in ds, v
    assert ds.under_irradiance.dims == ("wavelength", "y", "x") and ds.under_irradiance.shape == (2, 4, 4)
    # the cells average to the plot's ground irradiance (each cell is normalised by its area)
    np.testing.assert_allclose(ds.under_irradiance.mean(("x", "y")), ds.ground_irradiance, rtol=1e-12)
    for a in ("photons", "seed", "canopyrt_version", "scene_sha256", "elapsed_s", "effects"):
        assert a in ds.attrs, a
    assert ds.canopy_absorption.attrs["units"].startswith("1") and ds.wavelength.attrs["units"] == "nm"
    path = tmp_path / "r.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    import xarray as xr
    back = xr.open_dataset(path, engine="h5netcdf")
    np.testing.assert_array_equal(back.canopy_absorption.values, ds.canopy_absorption.values)


def _references():
    from references import canopy_analytic   # tests/references (see conftest.py)
    return canopy_analytic


@functools.lru_cache(maxsize=None)
def two_stream_run(band, lai, weight):
    """The run of test_horizontal_leaves_two_stream's scene with ``simulation.roulette_weight``
    ``weight`` (0.05 is the default) and the exact two-stream answer for its leaves,
    ``(ds, expected)``. Cached: the NIR, LAI 3 run at the default weight serves both tests below
    (a run is deterministic, so sharing it changes no result)."""
    ref = _references()
    opt = getattr(ref, f"RAMI_{band}")
    d = scene([leaves(lai=lai, lad="horizontal", size=0.0125, height=(0.0, 5.0), seed=4)],
              rho=opt["rho"], tau=opt["tau"], soil=opt["rho_g"], plot=(2.0, 2.0), sun=30.0,
              photons=200_000)
    d["simulation"]["roulette_weight"] = weight
    geo = build_geometry(load_scene(d))
    a = geo.triangle_areas().sum() / geo.entries[0].leaves
    k = ref.extinction_finite_leaves(a, 4.0)
    return run(d), ref.two_stream_horizontal(opt["rho"], opt["tau"], opt["rho_g"], lai, k=k)


@pytest.mark.parametrize("band", ["RED", "NIR"])
@pytest.mark.parametrize("lai", [1.0, 3.0])
def test_horizontal_leaves_two_stream(band, lai):
    """Multiple scattering: horizontal leaves make an exact two-stream problem (extinction k per
    unit LAI in every direction; tests/references/canopy_analytic.py solves it by matrix
    exponentials). Small disks (diameter 1/200 of the layer depth, where the hotspot
    correlation of finite leaves is below the tolerance) with RAMI's leaf and soil optics; the
    tolerance is 1 % of the reference plus 3 Monte Carlo standard errors."""
    ds, exp = two_stream_run(band, lai, 0.05)
    for ours, theirs in (("canopy_reflectance", "albedo"), ("canopy_absorption", "canopy_absorption"),
                         ("ground_irradiance", "ground_irradiance"), ("ground_absorption", "ground_absorption")):
        got, se = float(ds[ours][0]), float(ds[f"{ours}_stderr"][0])
        assert abs(got - exp[theirs]) < 0.01 * exp[theirs] + 3 * se, (ours, got, exp[theirs], se)


@pytest.mark.parametrize("weight", [0.01, 0.75])
def test_roulette_weight_keeps_two_stream_answer(weight):
    """``simulation.roulette_weight`` changes the noise and the cost, never the expectation:
    Russian roulette is a fair game. Reference: the exact two-stream solution for horizontal
    leaves (as in test_horizontal_leaves_two_stream), NIR leaves at LAI 3, where photons
    scatter most and roulette is played most; tolerance 1 % of the reference plus 3 standard
    errors. Energy closes exactly per photon at any weight (roulette's gains and losses are
    tallied where they happen)."""
    ds, exp = two_stream_run("NIR", 3.0, weight)
    assert f"Russian roulette below weight {weight:g}" in ds.attrs["effects"]
    np.testing.assert_allclose(closure(ds), 1.0, atol=1e-9)
    for ours, theirs in (("canopy_reflectance", "albedo"), ("canopy_absorption", "canopy_absorption"),
                         ("ground_irradiance", "ground_irradiance")):
        got, se = float(ds[ours][0]), float(ds[f"{ours}_stderr"][0])
        assert abs(got - exp[theirs]) < 0.01 * exp[theirs] + 3 * se, (ours, got, exp[theirs], se)
    # a higher weight ends paths sooner: fewer Embree queries per photon, more roulette kills
    base, _ = two_stream_run("NIR", 3.0, 0.05)
    fewer = ds.attrs["rays_embree_queries"] < base.attrs["rays_embree_queries"]
    assert fewer == (weight > 0.05)
    assert (ds.attrs["rays_roulette_kills"] > base.attrs["rays_roulette_kills"]) == (weight > 0.05)
