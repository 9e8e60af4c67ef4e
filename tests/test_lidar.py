"""Lidar sensor: waveforms by peel-off toward a co-located receiver.

References (independent of the tracer):
* the lidar range equation for a Lambertian target filling the beam: received / emitted energy
  ``rho A cos(i) / (pi R^2)`` (receiver area ``A``, range ``R``, incidence ``i``), and the
  two-way time of flight ``2 R / c``;
* nadir first-order returns of a layer of spherically oriented bi-Lambertian leaves: the return
  ray retraces the incoming one (one-way attenuation), so ``R_canopy = (2 rho / 3)(1 - P_gap)``,
  ``R_ground = rho_g P_gap`` in apparent reflectance ``R = (received / emitted) pi R^2 / A``,
  and ``R_canopy / (2 rho / 3) + R_ground / rho_g = 1`` whatever the gap fraction (the factor
  2/3 is <cos^2> / <cos> over a spherical leaf-normal distribution);
* a receiver with a narrower field of view sees a subset of the multiply scattered light;
* convolution with a normalised pulse preserves energy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.constants import LIGHT_SPEED


def _scene(canopy=(), rho_g=0.3, photons=20_000, max_order=None, **lidar):
    leaf = {"kind": "lambertian", "reflectance": 0.4, "transmittance": 0.2}
    sensor = {"kind": "lidar", "name": "als", "position": [2.0, 2.0, 500.0], "wavelengths": [1064.0],
              "photons": photons, "pulse_fwhm": 0.0, "bin": 0.25}
    sensor.update(lidar)
    sim = {"photons": 0, "seed": 3}
    if max_order:
        sim["max_order"] = max_order
    return {"plot": {"size": [4.0, 4.0]}, "spectral": {"bands": [1064.0]},
            "materials": {"leaf": leaf, "soil": {"kind": "lambertian", "reflectance": rho_g}},
            "canopy": list(canopy), "ground": {"material": "soil"},
            "illumination": {"sun_zenith": 30.0}, "sensors": [sensor], "simulation": sim}


LAYER = {"kind": "random_leaves", "name": "layer", "lai": 1.0, "height": [1.0, 2.0], "lad": "spherical",
         "shape": "disk", "size": 0.05, "material": "leaf", "seed": 5}


@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_range_equation_flat_ground(tilt_deg):
    t = math.radians(tilt_deg)
    ds = canopyrt.run(_scene(direction=[math.sin(t), 0.0, -math.cos(t)], pulse_fwhm=4.0, bin=0.5),
                      progress=False)
    R = 500.0 / math.cos(t)
    area = math.pi * 0.1 ** 2
    expected = 0.3 * area * math.cos(t) / (math.pi * R * R)
    energy = float(ds["als_energy"].values.squeeze())
    assert energy == pytest.approx(expected, rel=0.01)
    # the delta-pulse waveform's mean time is 2R/c; at nadir all its energy lies in the two bins
    # whose centres enclose 2R/c (the footprint's path spread, r^2/R ~ 3e-5 m, is 1e-4 ns; tilted,
    # the footprint spreads the paths by +-2 r tan(tilt) ~ +-0.1 m, symmetric about R)
    delta = ds["als_waveform_delta"].isel(pulse=0, laser_wavelength=0).values
    time = ds["time"].values
    k = int(np.argmax(delta))
    assert abs(time[k] - 2 * R / LIGHT_SPEED) <= 0.25
    if tilt_deg == 0.0:
        assert np.count_nonzero(delta) <= 2
    # (a histogram's mean would sit at a bin centre, up to 0.125 ns off; the footprint's second-
    # order path terms, (2 r tan(tilt))^2 / R, are ~1e-3 ns)
    assert float((delta * time).sum() / delta.sum()) == pytest.approx(2 * R / LIGHT_SPEED, abs=5e-3)
    wave = ds["als_waveform"].isel(pulse=0, laser_wavelength=0).values
    assert abs(time[int(np.argmax(wave))] - 2 * R / LIGHT_SPEED) <= 0.5
    # all of it is first-order ground return
    by_hit = ds["als_waveform_by_hit"].isel(pulse=0, laser_wavelength=0).sum("time")
    assert float(by_hit.sel(hit="ground")) == pytest.approx(energy, rel=1e-12)
    assert float(ds["als_multiple_share"].squeeze()) == 0.0


@pytest.mark.parametrize("height", [500.0, 500.0187, 500.0375, 500.0562])
def test_ground_return_lies_on_the_ground(height):
    """The discrete ground return of a nadir pulse lies at z = 0 whatever the laser height's
    offset within a time bin (0.5 ns bins are 7.5 cm of range; the heights step a quarter bin).
    Reference: the range equation's geometry, ``z = height - c t / 2`` at ``t = 2 height / c``;
    tolerance 2 mm, the peak interpolation's bias on a 4 ns pulse sampled at 0.5 ns."""
    from canopyrt.sensors.waveform import returns_table

    ds = canopyrt.run(_scene(position=[2.0, 2.0, height], pulse_fwhm=4.0, bin=0.5, photons=2_000),
                      progress=False)
    r = returns_table(ds, "als")
    assert len(r) == 1 and r["hit"][0] == "ground"
    assert abs(float(r["z"][0])) < 2e-3


def _apparent(ds, part):
    """Apparent reflectance of one part of the delta-pulse waveform: each bin's energy times
    pi R^2 / A with its own range R = c t / 2."""
    w = ds["als_waveform_by_hit"].isel(pulse=0, laser_wavelength=0).sel(hit=part).values
    r = LIGHT_SPEED * ds["time"].values / 2
    return float(np.sum(w * math.pi * r * r) / (math.pi * 0.1 ** 2))


def test_nadir_single_scattering_spherical_layer():
    # a footprint of about the plot (4 m at 500 m), so that thousands of leaves average their
    # orientations: a few leaves in a narrow footprint need not have the ensemble's <cos^2>/<cos>
    ds = canopyrt.run(_scene([LAYER], photons=60_000, max_order=1, divergence=8e-3, fov=20e-3),
                      progress=False)
    rc, rg = _apparent(ds, "leaf"), _apparent(ds, "ground")
    assert 0.2 < rg / 0.3 < 0.9          # a real mix of canopy and ground returns
    assert rc / (2 * 0.4 / 3) + rg / 0.3 == pytest.approx(1.0, abs=0.02)


def test_narrow_fov_lowers_multiple_scattering():
    share = {}
    for fov in (1.0e-3, 20.0e-3):
        ds = canopyrt.run(_scene([LAYER], photons=30_000, fov=fov), progress=False)
        share[fov] = (float(ds["als_multiple_share"].squeeze()), float(ds["als_multiple_share_stderr"].squeeze()))
    (a, sa), (b, sb) = share[1.0e-3], share[20.0e-3]
    assert b - a > 3 * math.hypot(sa, sb)
    assert a > 0.0


def test_pulse_convolution_preserves_energy_and_parts_add_up():
    ds = canopyrt.run(_scene([LAYER], photons=10_000, pulse_fwhm=5.0, bin=0.5), progress=False)
    delta = ds["als_waveform_delta"].sum("time")
    wave = ds["als_waveform"].sum("time")
    np.testing.assert_allclose(wave.values, delta.values, rtol=1e-12)
    np.testing.assert_allclose(ds["als_waveform_by_order"].sum("order").values, ds["als_waveform"].values,
                               rtol=1e-10, atol=1e-30)
    np.testing.assert_allclose(ds["als_waveform_by_hit"].sum("hit").values, ds["als_waveform"].values,
                               rtol=1e-10, atol=1e-30)
    np.testing.assert_allclose(ds["als_energy"].values, (delta + ds["als_outside_window"]).values, rtol=1e-12)
    # the pulse widens the waveform: its time spread grows by the pulse's variance
    t = ds["time"].values

    def var(w):
        w = w / w.sum()
        m = (w * t).sum()
        return (w * (t - m) ** 2).sum()

    d = ds["als_waveform_delta"].isel(pulse=0, laser_wavelength=0).values
    c = ds["als_waveform"].isel(pulse=0, laser_wavelength=0).values
    sigma = 5.0 / (2 * math.sqrt(2 * math.log(2)))
    assert var(c) - var(d) == pytest.approx(sigma ** 2, rel=0.05)


def test_same_answer_for_any_thread_count_and_batch():
    a = canopyrt.run(_scene([LAYER], photons=5_000), progress=False, threads=1)
    b = canopyrt.run(_scene([LAYER], photons=5_000), progress=False, threads=2)
    np.testing.assert_array_equal(a["als_waveform_delta"].values, b["als_waveform_delta"].values)


def test_scan_patterns_and_per_pulse_coordinates():
    d = _scene(photons=2_000, scan={"kind": "grid", "spacing": [1.0, 0.5], "count": [2, 3]})
    ds = canopyrt.run(d, progress=False)
    assert ds.sizes["pulse"] == 6
    np.testing.assert_allclose(ds["als_x"].values, [2, 3, 2, 3, 2, 3])
    np.testing.assert_allclose(ds["als_y"].values, [2, 2, 2.5, 2.5, 3, 3])
    # bare ground: every pulse sees the same range equation
    np.testing.assert_allclose(ds["als_energy"].values, 0.3 * 0.01 / 500 ** 2, rtol=0.01)
    line = load_scene(_scene(scan={"kind": "line", "end": [3.0, 2.0, 400.0], "count": 3})).sensors[0]
    np.testing.assert_allclose(line.pulse_array()[:, :3], [[2, 2, 500], [2.5, 2, 450], [3, 2, 400]])


@pytest.mark.parametrize("change, match", [
    ({"wavelengths": [1550.0]}, "not a band of the scene"),
    ({"direction": [0.0, 0.0, 1.0]}, "does not point down"),
    ({"fov": 1e-4, "divergence": 1e-3}, "narrower than the beam divergence"),
    ({"window": [10.0, 10.1]}, "no whole bin"),
    ({"scan": {"kind": "spiral"}}, "unknown value 'spiral'"),
])
def test_lidar_errors_say_what_to_change(change, match):
    with pytest.raises(SceneError, match=match):
        load_scene(_scene(**change))


def test_laser_below_the_canopy_top_is_refused():
    with pytest.raises(ValueError, match="not above the scene top"):
        canopyrt.run(_scene([LAYER], position=[2.0, 2.0, 1.5]), progress=False)


def test_photons_zero_needs_a_lidar():
    d = _scene()
    d["sensors"] = []
    with pytest.raises(SceneError, match="0 traces nothing"):
        load_scene(d)


def test_lidar_band_dimension_holds_only_its_wavelengths():
    """A lidar at one band of a two-band scene has its own band dimension with that band only
    (no NaN cells for the band it does not emit), and its numbers are those of the same lidar in
    a scene of that band alone (the lidar traces the materials at its own wavelengths, and its
    random stream does not depend on the scene's other bands)."""
    one = canopyrt.run(_scene([LAYER], photons=4_000), progress=False)
    d = _scene([LAYER], photons=4_000)
    d["spectral"] = {"bands": [550.0, 1064.0]}
    both = canopyrt.run(d, progress=False)
    assert both["laser_wavelength"].values.tolist() == [1064.0]
    assert both["laser_wavelength"].attrs["units"] == "nm"
    for v in ("als_waveform", "als_energy_by_hit", "als_multiple_share", "als_scan_waveform"):
        assert "wavelength" not in both[v].dims and "laser_wavelength" in both[v].dims
        assert not np.isnan(both[v].values).any()
        np.testing.assert_array_equal(both[v].values, one[v].values)


def test_no_return_inside_the_window_is_said():
    """A window that closes before light can come back (the two-way time to the ground, 500 m
    down, is 3336 ns): every received joule is outside it (energy conservation between the two
    variables), the multiple-scattering share is undefined (NaN), and a NoReturnWarning says so."""
    from canopyrt.results.remote import NoReturnWarning

    with pytest.warns(NoReturnWarning, match=r"1 of 1 pulses received no energy .* at 1064 nm"):
        ds = canopyrt.run(_scene(photons=2_000, window=[0.0, 100.0]), progress=False)
    assert float(ds["als_energy_by_hit"].sum()) == 0.0
    assert float(ds["als_outside_window"].squeeze()) == float(ds["als_energy"].squeeze()) > 0
    assert np.isnan(ds["als_multiple_share"].values).all()
    assert "undefined" in ds["als_multiple_share"].attrs["comment"]


def test_a_lidar_only_scene_needs_no_illumination():
    # reference: the same scene with an [illumination] the lidar never uses gives bitwise the same
    # waveforms; without photons = 0 the missing table is an error naming it
    import copy

    from canopyrt.config import SceneError
    with_sun = _scene([LAYER], photons=3000)
    without = copy.deepcopy(with_sun)
    del without["illumination"]
    a = canopyrt.run(with_sun, progress=False)
    b = canopyrt.run(without, progress=False)
    np.testing.assert_array_equal(a["als_waveform"].values, b["als_waveform"].values)
    assert "sun beam" not in b.attrs["effects"] and "sun beam" not in a.attrs["effects"]
    assert b.attrs["sun_from"].startswith("no illumination")
    without["simulation"]["photons"] = 1000
    with pytest.raises(SceneError, match=r"illumination.*missing"):
        canopyrt.load_scene(without)
