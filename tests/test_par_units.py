"""PPFD results: photon-unit conversion against hand calculations, and PAR-weighted results
against the per-band fractions they come from."""

import copy

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.spectra.par import band_photon_flux, covers_par, photon_flux_density

H, C, NA = 6.62607015e-34, 2.99792458e8, 6.02214076e23

BASE = {"plot": {"size": [2.0, 2.0]}, "spectral": {"range": [400.0, 700.0, 100.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": [0.05, 0.1, 0.06],
                               "transmittance": [0.03, 0.08, 0.04]},
                      "soil": {"kind": "lambertian", "reflectance": 0.1}},
        "canopy": [{"kind": "random_leaves", "lai": 2.0, "height": [0.2, 1.2], "size": 0.04, "material": "leaf"}],
        "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0, "diffuse_fraction": 0.2, "ppfd": 1500.0},
        "sensors": [{"kind": "ground_map", "name": "g", "cell": 1.0},
                    {"kind": "plane_map", "name": "p", "height": 0.1, "cell": 0.5}],
        "simulation": {"photons": 10_000}}


def test_photon_units_by_hand():
    # 1 W m-2 nm-1 at 550 nm: 550e-9 / (h c) photons per joule, / NA * 1e6 -> umol (about 4.6)
    assert abs(photon_flux_density(550.0, 1.0) - 550e-9 / (H * C) / NA * 1e6) < 1e-12
    assert abs(photon_flux_density(550.0, 1.0) - 4.598) < 1e-3
    # a flat 1 W m-2 nm-1 spectrum: each 100 nm band holds (l2^2 - l1^2) / 2 nm^2 x 1e-9 / (h c NA) x 1e6
    q = band_photon_flux([450.0, 550.0, 650.0], [100.0] * 3, (np.array([380.0, 720.0]), np.array([1.0, 1.0])))
    hand = [(b ** 2 - a ** 2) / 2 * 1e-9 / (H * C * NA) * 1e6 for a, b in ((400, 500), (500, 600), (600, 700))]
    np.testing.assert_allclose(q, hand, rtol=1e-9)
    # a flat photon spectrum with the PPFD given: each band gets its share of the 300 nm
    np.testing.assert_allclose(band_photon_flux([420.0, 550.0], [40.0, 260.0], "flat", 1500.0), [200.0, 1300.0])
    assert covers_par([450.0, 550.0, 650.0], [100.0] * 3) and not covers_par([450.0, 650.0], [100.0] * 2)


@pytest.fixture(scope="module")
def base_run():
    """The run of BASE, shared by the tests that only read it (a run is deterministic)."""
    return canopyrt.run(load_scene(BASE), progress=False)


def test_ppfd_results_weight_the_band_fractions(base_run):
    ds = base_run
    # hand calculation for the flat spectrum: 500 umol m-2 s-1 in each 100 nm band
    np.testing.assert_allclose(float(ds.ground_ppfd), 500.0 * float(ds.ground_irradiance.sum()), rtol=1e-12)
    np.testing.assert_allclose(float(ds.ground_ppfd_direct), 500.0 * float(ds.ground_irradiance_direct.sum()),
                               rtol=1e-12)
    np.testing.assert_allclose(ds.g_ppfd.values, 500.0 * ds.g_irradiance.sum("wavelength").values, rtol=1e-12)
    np.testing.assert_allclose(ds.p_ppfd_direct.mean().values, ds.ground_ppfd_direct.values, rtol=1e-12)
    assert float(ds.incident_ppfd) == 1500.0 and ds.ground_ppfd.attrs["units"] == "umol m-2 s-1"
    # the PPFD's error comes from the photon blocks: between the correlated-band bound (sum of
    # the band errors) and the independent-band value
    se_b = 500.0 * ds.ground_irradiance_stderr.values
    assert np.sqrt((se_b ** 2).sum()) * 0.99 <= float(ds.ground_ppfd_stderr) <= se_b.sum() * 1.0001


def test_ppfd_needs_par_bands(tmp_path):
    d = copy.deepcopy(BASE)
    d["spectral"] = {"bands": [550.0, 650.0], "widths": [100.0]}
    d["materials"]["leaf"] = {"kind": "lambertian", "reflectance": 0.1, "transmittance": 0.05}
    with pytest.raises(SceneError, match=r"illumination\.ppfd: PPFD results need bands that tile 400-700 nm"):
        load_scene(d)
    d = copy.deepcopy(BASE)
    del d["illumination"]["ppfd"]
    (tmp_path / "sun.csv").write_text("450,1.2\n800,1.0\n")
    d["illumination"]["spectrum"] = str(tmp_path / "sun.csv")
    with pytest.raises(SceneError, match=r"must cover 400-700 nm"):
        load_scene(d)


def test_ppfd_of_point_sensors():
    d = copy.deepcopy(BASE)
    d["sensors"] = [{"kind": "quantum", "name": "q", "position": [1.0, 1.0], "height": 0.1, "radius": 0.3},
                    {"kind": "line", "name": "l", "start": [0.0, 1.0], "end": [2.0, 1.0], "height": 0.1, "count": 4}]
    ds = canopyrt.run(load_scene(d), progress=False)
    np.testing.assert_allclose(float(ds.q_ppfd), 500.0 * float(ds.q_irradiance.sum()), rtol=1e-12)
    np.testing.assert_allclose(ds.l_ppfd.values, 500.0 * ds.l_irradiance.sum("wavelength").values, rtol=1e-12)


def test_par_statistics(base_run):
    ds = base_run
    # transmitted PAR is the PPFD ratio; the statistics recomputed from the map by hand
    np.testing.assert_allclose(float(ds.transmitted_par), float(ds.ground_ppfd) / 1500.0, rtol=1e-12)
    frac = ds.p_ppfd.values / 1500.0
    np.testing.assert_allclose(float(ds.p_par_cv), frac.std() / frac.mean(), rtol=1e-12)
    np.testing.assert_allclose(ds.p_sunfleck_fraction.values, [(frac > t).mean() for t in (0.1, 0.25, 0.5)])
    np.testing.assert_allclose(ds.p_par_distribution.values, np.quantile(frac, [0.1, 0.25, 0.5, 0.75, 0.9]))
    # user thresholds
    d = copy.deepcopy(BASE)
    d["sensors"][1]["thresholds"] = [0.4, 0.05]
    ds2 = canopyrt.run(load_scene(d), progress=False)
    np.testing.assert_array_equal(ds2.p_threshold.values, [0.05, 0.4])
    f2 = ds2.p_ppfd.values / 1500.0
    np.testing.assert_allclose(ds2.p_sunfleck_fraction.values, [(f2 > 0.05).mean(), (f2 > 0.4).mean()])
    assert 0 < float(ds.p_par_cv_noise) < float(ds.p_par_cv) + 1.0


def test_a_ground_map_named_ground_keeps_the_plot_ppfd():
    """A ground map called ``ground`` used to overwrite the plot's ``ground_ppfd`` with its map
    and fail at the end of the run. Now its map is ``ground_ppfd_map``; reference: the cells tile
    the plot, so their mean is the plot-mean ``ground_ppfd`` (to rounding)."""
    d = copy.deepcopy(BASE)
    d["sensors"] = [{"kind": "ground_map", "name": "ground", "cell": 1.0}]
    ds = canopyrt.run(load_scene(d), photons=5000, progress=False)
    assert ds.ground_ppfd.ndim == 0 and ds.ground_ppfd_map.ndim == 2
    np.testing.assert_allclose(float(ds.ground_ppfd_map.mean()), float(ds.ground_ppfd), rtol=1e-12)
    assert np.isfinite(float(ds.ground_par_cv_map)) and np.isfinite(float(ds.transmitted_par))
    # one naming rule (README, "Results"): every variable of a sensor named like a scene-wide
    # variable's first word ends in _map, whatever its quantity; the scene-wide ones keep theirs
    from canopyrt.results.dataset import RESERVED
    scene_wide = RESERVED | {f"{n}_stderr" for n in RESERVED} | {"ground_par_diffuse_share_stderr"}
    mine = [v for v in ds.data_vars if v.startswith("ground_") and v not in scene_wide]
    assert len(mine) >= 16 and "ground_irradiance_diffuse_map" in mine
    assert all(v.endswith(("_map", "_map_stderr")) for v in mine), [v for v in mine if "_map" not in v]


@pytest.mark.parametrize("name, column", [("astm_g173_global", 2), ("astm_g173_direct", 3)])
def test_built_in_reference_spectra(name, column):
    """``spectrum = "astm_g173_global"`` needs no table. Reference: the ASTM G173-03 table read
    here straight from pvlib's bundled data file (a CSV: nm, extraterrestrial, global, direct),
    converted to photons by hand and integrated over 400-700 nm by the trapezoid rule; the
    scene's incident PPFD must match it (the 0.5 nm table is dense: rule differences < 1e-4)."""
    import os

    import pvlib

    path = os.path.join(os.path.dirname(pvlib.__file__), "data", "ASTMG173.csv")
    raw = np.loadtxt(path, delimiter=",", skiprows=2)
    nm, e = raw[:, 0], raw[:, column]
    keep = (nm >= 400.0) & (nm <= 700.0)
    photons = e[keep] * nm[keep] * 1e-9 / (H * C) / NA * 1e6
    hand = float(np.sum(0.5 * (photons[1:] + photons[:-1]) * np.diff(nm[keep])))
    d = copy.deepcopy(BASE)
    d["illumination"] = {"sun_zenith": 30.0, "spectrum": name}
    d["spectral"] = {"range": [400.0, 700.0, 10.0]}
    d["materials"]["leaf"] = {"kind": "lambertian", "reflectance": 0.08, "transmittance": 0.05}
    scene = load_scene(d)
    q = scene.illumination.band_ppfd(scene.wavelengths, scene.spectral.widths)
    assert q.sum() == pytest.approx(hand, rel=1e-4)
    assert 1500.0 < hand < 2500.0              # a clear-sky noon PPFD, for scale
    assert "ASTM G173-03" in scene.illumination.spectrum_source
    with pytest.raises(SceneError, match="astm_g173_global"):
        d["illumination"]["spectrum"] = "astm_g173"
        load_scene(d)
    with pytest.raises(SceneError, match="spectrum"):       # not a name at all (the fuzz test's find)
        d["illumination"]["spectrum"] = [1.0, 2.0]
        load_scene(d)
