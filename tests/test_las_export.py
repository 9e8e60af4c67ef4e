"""Export of lidar returns to LAS: write, read back with laspy, compare with what was written.

References: the input table itself (coordinates to the 1 mm storage resolution, counts and
pulse membership exactly), and per-pulse return counts computed here independently with numpy.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from canopyrt.results import las as L


@pytest.fixture
def laspy():
    import laspy          # in the test extra: missing, these tests fail rather than skip
    return laspy


def returns_frame(seed=3, n_pulses=40, max_returns=4):
    """Random returns: 1..max_returns per pulse, two wavelengths, rows in shuffled order."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(n_pulses):
        for wl in (660.0, 1064.0):
            m = int(rng.integers(1, max_returns + 1))
            times = np.sort(rng.uniform(50.0, 250.0, m))
            for tt in times:
                rows.append(dict(pulse=p, wavelength=wl, time_ns=tt,
                                 x=rng.uniform(-3.0, 25.0), y=rng.uniform(100.0, 130.0),
                                 z=rng.uniform(0.0, 35.0), energy=rng.uniform(1e-5, 0.2)))
    df = pd.DataFrame(rows)
    return df.sample(frac=1.0, random_state=seed).reset_index(drop=True)


def test_write_and_read_back(laspy, tmp_path):
    df = returns_frame()
    path = L.write_las(df, tmp_path / "r.las", wavelength=1064.0)
    sel = df[df["wavelength"] == 1064.0].sort_values(["pulse", "time_ns"])
    las = laspy.read(str(path))
    assert len(las.points) == len(sel)
    np.testing.assert_allclose(np.asarray(las.x), sel["x"], rtol=0, atol=1e-3)
    np.testing.assert_allclose(np.asarray(las.y), sel["y"], rtol=0, atol=1e-3)
    np.testing.assert_allclose(np.asarray(las.z), sel["z"], rtol=0, atol=1e-3)
    # return numbering: independent count of returns per pulse, first = earliest
    pulses, counts = np.unique(sel["pulse"].to_numpy(), return_counts=True)
    # gps_time: the pulse's emission at 100 kHz plus the return's time of flight
    gps = np.asarray(las.gps_time)
    np.testing.assert_allclose(gps, sel["pulse"].to_numpy(float) / 1e5 + sel["time_ns"].to_numpy() * 1e-9,
                               rtol=0, atol=1e-12)
    assert np.all(np.diff(gps) > 0)                       # a scan's points in time order
    n_ret = np.asarray(las.number_of_returns)
    r_num = np.asarray(las.return_number)
    owner = sel["pulse"].to_numpy()
    for p, c in zip(pulses, counts):
        m = owner == p
        assert np.all(n_ret[m] == c)
        assert sorted(r_num[m]) == list(range(1, c + 1))
    # energy: exact in the extra dimension, to half a count through the intensity scale
    np.testing.assert_array_equal(np.asarray(las.energy), sel["energy"].to_numpy())
    np.testing.assert_array_equal(np.asarray(las.wavelength), 1064.0)
    scale = L.read_intensity_scale(path)
    assert scale == pytest.approx(sel["energy"].max() / 65535, rel=1e-15)
    assert int(np.max(las.intensity)) == 65535
    err = np.abs(np.asarray(las.intensity) * scale - sel["energy"].to_numpy())
    assert err.max() <= 0.5 * scale * (1 + 1e-9)
    assert L.read_intensity_scale(las) == scale


def test_point_formats_and_limits(laspy, tmp_path):
    df = returns_frame(seed=5, n_pulses=6, max_returns=3)
    one = df[df["wavelength"] == 660.0]
    las0 = laspy.read(str(L.write_las(one, tmp_path / "f0.las", point_format=0)))
    assert las0.header.point_format.id == 0 and len(las0.points) == len(one)
    assert "gps_time" not in las0.point_format.dimension_names
    las1 = laspy.read(str(L.write_las(one, tmp_path / "f1.las", point_format=1,
                                      intensity_scale=1e-5)))
    ordered = one.sort_values(["pulse", "time_ns"])["energy"].to_numpy()
    np.testing.assert_array_equal(np.asarray(las1.intensity), np.rint(ordered / 1e-5))
    srt = one.sort_values(["pulse", "time_ns"])
    np.testing.assert_allclose(np.asarray(las1.gps_time),
                               srt["pulse"].to_numpy(float) / 1e5 + srt["time_ns"].to_numpy() * 1e-9, rtol=0, atol=1e-12)
    many = pd.DataFrame(dict(pulse=0, time_ns=np.arange(9.0), x=0.0, y=0.0, z=np.arange(9.0),
                             energy=0.1))                       # 9 returns in one pulse
    with pytest.raises(ValueError, match="at most 7"):
        L.write_las(many, tmp_path / "x.las", point_format=1)
    assert laspy.read(str(L.write_las(many, tmp_path / "m.las"))).number_of_returns.max() == 9
    with pytest.raises(ValueError, match="several wavelengths"):
        L.write_las(df, tmp_path / "y.las")
    with pytest.raises(ValueError, match="lacks column"):
        L.write_las(df.drop(columns="energy"), tmp_path / "z.las", wavelength=660.0)


def test_missing_laspy_message(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "laspy", None)            # makes `import laspy` fail
    with pytest.raises(ImportError, match=r'pip install "canopyrt\[lidar\]"'):
        L.write_las(returns_frame(n_pulses=2), tmp_path / "a.las", wavelength=660.0)


def two_pulse_result():
    """A hand-made run result: two nadir pulses from z = 20 m, a leaf return at 8 m (energy 0.1)
    and the ground at 0 m (0.05), Gaussian pulses of FWHM 2 ns."""
    c, dt, fwhm, z0 = 0.299792458, 0.25, 2.0, 20.0
    s = fwhm / (2 * math.sqrt(2 * math.log(2)))
    t = (np.arange(800) + 0.5) * dt
    wave = np.zeros((2, 1, t.size))
    for p in range(2):
        for h, e in ((8.0, 0.1), (0.0, 0.05)):
            tt = 2 * (z0 - h) / c
            wave[p, 0] += e * np.exp(-0.5 * ((t - tt) / s) ** 2) * dt / (s * math.sqrt(2 * math.pi))
    coords = {"als_pulse": [0, 1], "wavelength": [1064.0], "als_time": t,
              "als_x": ("als_pulse", [1.0, 2.0]), "als_y": ("als_pulse", [3.0, 4.0]),
              "als_z": ("als_pulse", [z0, z0]), "als_dx": ("als_pulse", [0.0, 0.0]),
              "als_dy": ("als_pulse", [0.0, 0.0]), "als_dz": ("als_pulse", [-1.0, -1.0])}
    by_hit = np.zeros((2, 3, 1, t.size))        # pulse, hit (leaf, wood, ground), band, time
    for p in range(2):
        for h, e, k in ((8.0, 0.1, 0), (0.0, 0.05, 2)):   # the 8 m return from leaves, the 0 m one the ground
            tt = 2 * (z0 - h) / c
            by_hit[p, k, 0] += e * np.exp(-0.5 * ((t - tt) / s) ** 2) * dt / (s * math.sqrt(2 * math.pi))
    coords["hit"] = ["leaf", "wood", "ground"]
    ds = xr.Dataset({"als_waveform": (("als_pulse", "wavelength", "als_time"), wave,
                                      {"pulse_fwhm": fwhm, "bin": dt}),
                     "als_waveform_by_hit": (("als_pulse", "hit", "wavelength", "als_time"), by_hit)},
                    coords=coords)
    return ds


def test_write_returns_las_from_dataset(laspy, tmp_path):
    # the LAS points must sit at the heights the hand-made waveforms put them
    ds = two_pulse_result()
    las = laspy.read(str(L.write_returns_las(ds, "als", tmp_path / "ds.las")))
    assert len(las.points) == 4
    # ASPRS classes from what scattered last: high vegetation 5, ground 2
    np.testing.assert_array_equal(np.asarray(las.classification), [5, 2, 5, 2])
    # what LAS 1.4 readers (PDAL, QGIS) need for point format 6: the WKT bit and a WKT CRS record
    assert las.header.global_encoding.wkt
    wkt = [v for v in las.header.vlrs if v.user_id == "LASF_Projection" and v.record_id == 2112]
    assert len(wkt) == 1 and "LOCAL_CS" in wkt[0].string
    assert las.header.system_identifier.startswith("canopyrt")
    assert las.header.generating_software.startswith("canopyrt")
    np.testing.assert_allclose(np.asarray(las.z), [8.0, 0.0, 8.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(np.asarray(las.x), [1.0, 1.0, 2.0, 2.0], atol=1e-3)
    np.testing.assert_array_equal(np.asarray(las.return_number), [1, 2, 1, 2])
    np.testing.assert_allclose(np.asarray(las.energy), [0.1, 0.05, 0.1, 0.05], rtol=0.01)
    ds2 = xr.concat([ds, ds.assign_coords(wavelength=[660.0])], dim="wavelength")
    with pytest.raises(ValueError, match="several wavelengths"):
        L.write_returns_las(ds2, "als", tmp_path / "w.las")
    assert len(laspy.read(str(L.write_returns_las(ds2, "als", tmp_path / "w.las",
                                                  wavelength=660.0))).points) == 4
    # a band the lidar does not use (NaN waveform) gives no returns and needs no choice
    ds3 = xr.concat([ds, (ds * np.nan).assign_coords(wavelength=[550.0])], dim="wavelength")
    assert len(laspy.read(str(L.write_returns_las(ds3, "als", tmp_path / "n.las"))).points) == 4


def test_detection_threshold(laspy, tmp_path):
    # reference: the two returns' peak heights are in the ratio of their energies, 0.05 / 0.1
    # (equal widths), so a threshold of 0.6 of the strongest bin keeps the leaf return alone
    # and 0.4 keeps both; the lidar's detection_threshold attribute is the default
    ds = two_pulse_result()
    assert len(laspy.read(str(L.write_returns_las(ds, "als", tmp_path / "a.las",
                                                  relative_threshold=0.4))).points) == 4
    one = laspy.read(str(L.write_returns_las(ds, "als", tmp_path / "b.las", relative_threshold=0.6)))
    np.testing.assert_allclose(np.asarray(one.z), [8.0, 8.0], atol=2e-3)
    ds["als_waveform"].attrs["detection_threshold"] = 0.6
    assert len(laspy.read(str(L.write_returns_las(ds, "als", tmp_path / "c.las"))).points) == 2


def test_crs_origin_and_laz(laspy, tmp_path):
    # reference: pyproj's EPSG database (the CRS read back is the one asked for) and the
    # table itself shifted by the origin; LAZ holds the same points as LAS (lossless)
    import pyproj

    df = returns_frame(seed=7, n_pulses=5)
    origin = (500_000.0, 5_400_000.0, 120.0)
    a = laspy.read(str(L.write_las(df, tmp_path / "a.las", wavelength=660.0, crs="EPSG:32633", origin=origin)))
    sel = df[df["wavelength"] == 660.0].sort_values(["pulse", "time_ns"])
    for k, c in enumerate("xyz"):
        np.testing.assert_allclose(np.asarray(getattr(a, c)), sel[c] + origin[k], rtol=0, atol=1e-3)
    assert a.header.global_encoding.wkt
    assert pyproj.CRS(a.header.parse_crs()).to_epsg() == 32633
    z = laspy.read(str(L.write_las(df, tmp_path / "a.laz", wavelength=660.0, crs="EPSG:32633", origin=origin)))
    assert z.header.point_format.id == a.header.point_format.id
    with open(tmp_path / "a.laz", "rb") as f:     # LAZ: the point format id has bit 7 set
        f.seek(104)
        assert f.read(1)[0] & 0x80
    for c in ("X", "Y", "Z", "intensity", "classification", "return_number", "gps_time"):
        np.testing.assert_array_equal(np.asarray(z[c]), np.asarray(a[c]))
    with pytest.raises(ValueError, match="origin"):
        L.write_las(df, tmp_path / "b.las", wavelength=660.0, origin=(1.0,))


@pytest.mark.parametrize("crs, error", [
    ("EPSG:4326", "degree"),             # geographic: metres would be read as degrees
    ("EPSG:2263", "foot"),               # a state plane in US feet
    ("not a crs", "neither"),
    ("EPSG:999999", "pyproj"),
])
def test_scene_crs_is_checked(crs, error):
    from canopyrt.config import SceneError, load_scene

    scene = {"plot": {"size": [4.0, 4.0], "crs": crs}, "spectral": {"bands": [1064.0]},
             "materials": {"soil": {"kind": "lambertian", "reflectance": 0.3}},
             "ground": {"material": "soil"}}
    with pytest.raises(SceneError, match=error) as info:
        load_scene(scene)
    assert "plot.crs" in str(info.value)


def test_scene_origin_forms():
    from canopyrt.config import SceneError, load_scene

    base = {"spectral": {"bands": [1064.0]}, "materials": {"soil": {"kind": "lambertian", "reflectance": 0.3}},
            "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0}}
    s = load_scene({**base, "plot": {"size": [4.0, 4.0], "crs": "EPSG:32633", "origin": [5e5, 5.4e6]}})
    assert s.plot.origin == (5e5, 5.4e6, 0.0) and s.plot.crs == "EPSG:32633"
    assert load_scene({**base, "plot": {"size": [4.0, 4.0], "origin": [1.0, 2.0, 3.0]}}).plot.origin == (1.0, 2.0, 3.0)
    with pytest.raises(SceneError, match="plot.origin"):
        load_scene({**base, "plot": {"size": [4.0, 4.0], "origin": [1.0, 2.0, 3.0, 4.0]}})


@pytest.mark.skipif(__import__("shutil").which("pdal") is None,
                    reason="PDAL's command line is not installed (the package index has only its "
                           "Python bindings' source, which need the PDAL library: conda install pdal)")
def test_pdal_reads_the_file(laspy, tmp_path):
    # reference: PDAL itself, the reader QGIS uses: it must accept the file, count its points and
    # report the coordinate system written
    import json
    import subprocess

    df = returns_frame(seed=2, n_pulses=4)
    path = L.write_las(df, tmp_path / "p.las", wavelength=660.0, crs="EPSG:32633", origin=(5e5, 5.4e6))
    out = subprocess.run(["pdal", "info", "--metadata", str(path)], capture_output=True, text=True, check=True)
    meta = json.loads(out.stdout)["metadata"]
    assert meta["count"] == int((df["wavelength"] == 660.0).sum())
    assert "32633" in json.dumps(meta.get("srs", {}))
