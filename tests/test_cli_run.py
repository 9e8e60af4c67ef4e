"""``canopyrt run``: writes the NetCDF result, prints what it holds, and reports user errors
on one line with exit code 2."""

import os

import numpy as np
import xarray as xr

from canopyrt.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")


def test_run_writes_netcdf(tmp_path, capsys):
    out = tmp_path / "q.nc"
    assert main(["run", QUICK, "-o", str(out), "--photons", "3000", "--seed", "4", "--quiet",
                 "--threads", "2"]) == 0
    text = capsys.readouterr().out
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.attrs["photons"] == 3000 and ds.attrs["seed"] == 4
    # the printed numbers are the saved ones
    assert f"{ds.canopy_absorption.values[0]:.4f} +- {ds.canopy_absorption_stderr.values[0]:.4f}" in text
    total = ds.canopy_absorption + ds.ground_absorption + ds.canopy_reflectance + ds.truncated
    np.testing.assert_allclose(total.values, 1.0, atol=1e-9)
    assert "ground_irradiance_map" in ds and ds.ground_irradiance_map.dims == ("wavelength", "y", "x")


def test_run_user_errors(tmp_path, capsys):
    assert main(["run", QUICK, "--photons", "0", "-o", str(tmp_path / "x.nc")]) == 2
    assert "photons = 0 traces nothing" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert "no such scene file" in err and err.count("\n") == 1
    assert main(["run", QUICK, "--variant", "nope", "-o", str(tmp_path / "x.nc")]) == 2
    assert "no variant 'nope'" in capsys.readouterr().err


def test_run_lidar_only_scene(tmp_path, capsys):
    # a bare Lambertian ground under a nadir lidar: the summary's ground return is the range
    # equation rho A / (pi R^2) (independent reference: the lidar range equation)
    f = tmp_path / "lidar.toml"
    f.write_text('plot = { size = [4.0, 4.0] }\nspectral = { bands = [1064.0] }\n'
                 'materials.soil = { kind = "lambertian", reflectance = 0.3 }\n'
                 'ground = { material = "soil" }\nillumination = { sun_zenith = 0.0 }\n'
                 'simulation = { photons = 0 }\n'
                 '[[sensors]]\nkind = "lidar"\nname = "als"\nposition = [2.0, 2.0, 500.0]\n'
                 'wavelengths = [1064.0]\nphotons = 2000\n')
    out = tmp_path / "lidar.nc"
    assert main(["run", str(f), "-o", str(out), "--quiet", "--las"]) == 0
    text = capsys.readouterr().out
    assert "lidar passes only" in text and "lidar als: 1 pulse(s) x 2,000 photons" in text
    import xarray as xr
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        e = float(ds["als_energy"].squeeze())
    assert abs(e / (0.3 * 0.01 / 500 ** 2) - 1) < 0.01
    # one return, the ground: at z = 0 below the laser (range equation geometry: R = 500 m; 2 mm,
    # the peak interpolation bias, as in test_lidar.test_ground_return_lies_on_the_ground)
    import laspy     # in the test extra: missing, this fails rather than skips
    pts = laspy.read(tmp_path / "lidar_als_1064nm.las")
    assert len(pts.x) == 1
    assert abs(float(pts.z[0])) < 2e-3 and abs(float(pts.x[0]) - 2.0) < 0.01
    assert int(pts.classification[0]) == 2                 # ASPRS ground: what scattered last
    # an output named after the lidar does not repeat its name in the LAS file's
    assert main(["run", str(f), "-o", str(tmp_path / "als.nc"), "--quiet", "--las"]) == 0
    capsys.readouterr()
    assert (tmp_path / "als_1064nm.las").exists() and not (tmp_path / "als_als_1064nm.las").exists()
    # placed on the Earth: [plot] crs and origin shift the points and name the CRS (pyproj's
    # EPSG database is the reference); --laz compresses the same points
    f.write_text(f.read_text().replace("plot = { size = [4.0, 4.0] }",
                                       'plot = { size = [4.0, 4.0], crs = "EPSG:32633", origin = [500000.0, 5400000.0] }'))
    assert main(["run", str(f), "-o", str(tmp_path / "utm.nc"), "--quiet", "--laz",
                 "--detection-threshold", "0.01"]) == 0
    capsys.readouterr()
    import pyproj
    z = laspy.read(tmp_path / "utm_als_1064nm.laz")
    assert pyproj.CRS(z.header.parse_crs()).to_epsg() == 32633
    np.testing.assert_allclose([float(z.x[0]), float(z.y[0]), float(z.z[0])], [500002.0, 5400002.0, 0.0], atol=2e-3)
    assert main(["run", str(f), "-o", str(tmp_path / "t.nc"), "--quiet", "--detection-threshold", "0.01"]) == 2
    assert "give one of them" in capsys.readouterr().err


def test_las_needs_a_lidar(tmp_path, capsys):
    assert main(["run", QUICK, "--photons", "1000", "-o", str(tmp_path / "q.nc"), "--las", "--quiet"]) == 2
    assert "the scene has no lidar sensor" in capsys.readouterr().err


def test_verbosity(tmp_path, capsys):
    # -v adds diagnostics on stderr (what Embree runs on, how the photons are traced); --quiet
    # leaves stderr empty; by default neither diagnostics nor (for this short run) phases
    for flags, want in ((["-v"], True), ([], False), (["--quiet"], False)):
        assert main(["run", QUICK, "--photons", "2000", "-o", str(tmp_path / "q.nc"), "--force", *flags]) == 0
        err = capsys.readouterr().err
        assert ("canopyrt: Embree device" in err and "canopyrt: tracing photons 0 to 2000" in err) == want, err
        if "--quiet" in flags:
            assert err == ""
