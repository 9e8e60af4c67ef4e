"""BRF sensor: reflectance factors by peel-off toward view directions.

References (``tests/references/brf_analytic.py``, plain numpy, no canopyrt code):
* bare Lambertian soil: BRF = rho_g in every direction, all of it single scattering by the soil;
* horizontal Lambertian disks over a black soil, single scattering: the exact Boolean-model
  (Poisson disks) BRF with its hotspot, which tends to the turbid ``rho (1 - exp(-2 LAI)) / 2``
  for any sun and view as the disks shrink, with a closed-form bound on the hotspot excess;
* spherically oriented bi-Lambertian leaves, single scattering: the turbid formula with Ross's
  area scattering phase function, small leaves and a view far from the hotspot;
* reciprocity: BRF(sun, view) = BRF(view, sun) for reciprocal leaves and soil, all orders;
* energy: the BRF integrated over the upper hemisphere, ``(1/pi) int BRF mu dOmega``, is the
  scene albedo the tracer tallies from the photons escaping at the top.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import canopyrt
from canopyrt.config import load_scene
from references import brf_analytic as ref   # tests/references (see conftest.py)


def _scene(canopy, rho_g=0.0, sun=(30.0, 0.0), views=None, photons=100_000, max_order=None,
           leaf=(0.5, 0.3), plot=5.0, diffuse=0.0):
    sim = {"photons": photons, "seed": 7}
    if max_order:
        sim["max_order"] = max_order
    sensor = {"kind": "brf", "name": "brf"}
    if views is not None:
        sensor["views"] = [list(v) for v in views]
    return {"plot": {"size": [plot, plot]}, "spectral": {"bands": [650.0]},
            "materials": {"leaf": {"kind": "lambertian", "reflectance": leaf[0], "transmittance": leaf[1]},
                          "soil": {"kind": "lambertian", "reflectance": max(rho_g, 0.0)}},
            "canopy": list(canopy), "ground": {"material": "soil"},
            "illumination": {"sun_zenith": sun[0], "sun_azimuth": sun[1], "diffuse_fraction": diffuse},
            "sensors": [sensor], "simulation": sim}


def _layer(lad, lai=1.0, size=0.05, height=(0.0, 1.0)):
    return {"kind": "random_leaves", "name": "layer", "lai": lai, "height": list(height), "lad": lad,
            "shape": "disk", "size": size, "material": "leaf", "seed": 3}


def _brf(ds, part=""):
    v = ds[f"brf_brf{part}"].isel(wavelength=0).values
    s = ds[f"brf_brf{part}_stderr"].isel(wavelength=0).values
    return v, s


def test_bare_soil_is_lambertian_in_every_view():
    ds = canopyrt.run(_scene([], rho_g=0.25, photons=5_000, views=[(0, 0), (40, 90), (75, 200)]), progress=False)
    for part, want in (("", 0.25), ("_single_ground", 0.25), ("_single_canopy", 0.0), ("_multiple", 0.0)):
        np.testing.assert_allclose(_brf(ds, part)[0], want, rtol=1e-12, atol=1e-15)
    # the planes: default principal and orthogonal planes, -75..75 in 5 degree steps
    ds = canopyrt.run(_scene([], rho_g=0.25, photons=1_000), progress=False)
    assert ds.sizes["brf_view"] == 2 * 31
    np.testing.assert_allclose(ds["brf_brf"].values, 0.25, rtol=1e-12)


# (view zenith, relative azimuth) in degrees, sun at 30 degrees: nadir, across, forward, and
# close to the hotspot (where the finite leaves raise the BRF well above the turbid value)
VIEWS = [(0.0, 0.0), (50.0, 90.0), (20.0, 180.0), (35.0, 0.0)]


def test_horizontal_disks_single_scattering_exact_and_turbid():
    d = _scene([_layer("horizontal")], views=VIEWS, max_order=1, photons=200_000)
    ds = canopyrt.run(d, progress=False)
    mc, se = _brf(ds, "_single_canopy")
    np.testing.assert_allclose(_brf(ds)[0], mc, rtol=1e-12)       # black soil, order 1: all of it
    lai = float(ds.attrs["lai"])
    n = round(lai * 25.0 / (math.pi * 0.05 ** 2))
    sun = (math.radians(30.0), 0.0)
    turbid = 0.5 * (1 - math.exp(-2 * lai)) / 2
    for (z, a), m, s in zip(VIEWS, mc, se):
        view = (math.radians(z), math.radians(a))
        exact = ref.brf_single_horizontal_disks(sun, view, 0.5, lai, (0.0, 1.0), 0.05, n_leaves=n)
        # Monte Carlo error, plus 1 % for disks drawn as polygons and one leaf realisation
        assert abs(m - exact) <= 4 * s + 0.01 * exact, (z, a, m, exact, s)
        bound = ref.hotspot_excess_bound(sun, view, lai, (0.0, 1.0), 0.05)
        assert turbid - 4 * s <= m <= turbid * (1 + bound) + 4 * s + 0.01 * turbid, (z, a, m, turbid, bound)
    # the hotspot side is brighter than the turbid value by more than the noise
    assert mc[3] - turbid > 5 * se[3]


def test_spherical_leaves_follow_the_area_scattering_phase_function():
    # small leaves (1.5 cm) and views away from the hotspot; both reflection and transmission
    views = [(0.0, 0.0), (40.0, 180.0), (60.0, 90.0)]
    d = _scene([_layer("spherical", lai=1.0, size=0.015)], views=views, max_order=1, photons=200_000,
               leaf=(0.45, 0.35), plot=3.0)
    ds = canopyrt.run(d, progress=False)
    mc, se = _brf(ds, "_single_canopy")
    lai = float(ds.attrs["lai"])
    sun = (math.radians(30.0), 0.0)
    for (z, a), m, s in zip(views, mc, se):
        view = (math.radians(z), math.radians(a))
        want = ref.brf_single_turbid(sun, view, 0.45, 0.35, lai, "spherical")
        # stated hotspot allowance: twice the excess horizontal disks of the same radius would have
        # (tilted disks project to smaller ellipses, so their overlap is smaller)
        allow = 2 * ref.hotspot_excess_bound(sun, view, lai, (0.0, 1.0), 0.015)
        assert want - 4 * s - 0.01 * want <= m <= want * (1 + allow) + 4 * s + 0.01 * want, (z, a, m, want, allow)


def test_reciprocity_under_exchange_of_sun_and_view():
    canopy = [_layer("spherical", lai=1.5, size=0.04)]
    a = canopyrt.run(_scene(canopy, rho_g=0.2, sun=(20.0, 0.0), views=[(50.0, 60.0)], photons=150_000),
                     progress=False)
    b = canopyrt.run(_scene(canopy, rho_g=0.2, sun=(50.0, 60.0), views=[(20.0, 0.0)], photons=150_000),
                     progress=False)
    (ma,), (sa,) = _brf(a)
    (mb,), (sb,) = _brf(b)
    assert abs(ma - mb) <= 4 * math.hypot(sa, sb), (ma, mb, sa, sb)


# Gauss-Legendre in mu = cos(view zenith) over [cos 89 deg, 1] x 12 azimuths
_X, _WQ = np.polynomial.legendre.leggauss(8)
_MU_LO = math.cos(math.radians(89.0))
_MU = 0.5 * (_X + 1) * (1 - _MU_LO) + _MU_LO
_WMU = 0.5 * (1 - _MU_LO) * _WQ
HEMISPHERE = [(math.degrees(math.acos(m)), a) for m in _MU for a in (np.arange(12) + 0.5) * 30.0]


def _check_albedo(ds, band):
    """(1/pi) int BRF mu dOmega by the quadrature against the escaping photons' albedo. The
    grazing band beyond 89 degrees holds < 0.1 % of a smooth BRF's albedo; the hotspot peak
    between quadrature nodes is the main quadrature error (about 1 %)."""
    brf = ds["brf_brf"].isel(wavelength=band).values.reshape(8, 12)
    albedo = float(np.sum(brf.mean(axis=1) * _MU * _WMU) * 2.0)   # (1/pi) * 2 pi * azimuth mean
    escape = float(ds["canopy_reflectance"].isel(wavelength=band))
    se = float(ds["canopy_reflectance_stderr"].isel(wavelength=band))
    assert albedo == pytest.approx(escape, rel=0.02, abs=4 * se), (band, albedo, escape, se)


def test_brf_integrates_to_the_albedo_of_escaping_photons():
    d = _scene([_layer("spherical", lai=1.0, size=0.05)], rho_g=0.2, views=HEMISPHERE, photons=60_000)
    ds = canopyrt.run(d, progress=False)
    _check_albedo(ds, 0)
    # the parts add up to the total in every view
    parts = sum(ds[f"brf_brf_{p}"] for p in ("single_canopy", "single_ground", "multiple"))
    np.testing.assert_allclose(parts.values, ds["brf_brf"].values, rtol=1e-10)


def test_fitted_leaves_brf_integrates_to_the_albedo():
    # the peel-off uses the fitted BSDF's eval, the escaping photons its sampler: the two must
    # agree on the albedo
    d = _scene([_layer("spherical", lai=1.0, size=0.05)], rho_g=0.2, views=HEMISPHERE, photons=60_000)
    d["spectral"] = {"bands": [550.0, 865.0]}
    d["materials"]["leaf"] = {"kind": "fitted", "leaf": "maple"}
    ds = canopyrt.run(d, progress=False)
    for b in range(2):
        _check_albedo(ds, b)


def test_principal_plane_hotspot_is_on_the_sun_side():
    d = _scene([_layer("spherical", lai=2.0, size=0.08)], rho_g=0.1, photons=40_000)
    d["sensors"][0].update({"planes": ["principal"], "zenith_range": [-60.0, 60.0, 30.0]})
    ds = canopyrt.run(d, progress=False)
    z = ds["brf_signed_zenith"].values
    brf = ds["brf_brf"].isel(wavelength=0).values
    assert z[int(np.argmax(brf))] == 30.0   # the sun is at 30 degrees: the hotspot
    assert ds["brf_view_azimuth"].values[list(z).index(30.0)] == 0.0
    assert ds["brf_view_azimuth"].values[list(z).index(-30.0)] == 180.0


def test_brf_same_for_any_thread_count():
    d = _scene([_layer("spherical")], rho_g=0.2, views=[(10, 0), (45, 120)], photons=8_000)
    a = canopyrt.run(d, progress=False, threads=1, batch_size=512)
    b = canopyrt.run(d, progress=False, threads=2)
    np.testing.assert_array_equal(a["brf_brf"].values, b["brf_brf"].values)


def test_brf_config_errors():
    from canopyrt.config import SceneError
    for sensor, match in (({"planes": ["diagonal"]}, "principal"),
                          ({"views": [[95.0, 0.0]]}, "view zenith 95"),
                          ({"zenith_range": [10.0, -10.0, 5.0]}, "not a range"),
                          ({"zeniths": [0.0], "zenith_range": [0, 10, 5]}, "not both")):
        d = _scene([])
        d["sensors"][0].update(sensor)
        with pytest.raises(SceneError, match=match):
            load_scene(d)
