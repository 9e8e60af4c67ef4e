"""``canopyrt run ... --table leaves.csv|.parquet``: the per-element result as a table that joins
back to the user's mesh.

References: the table's rows are the NetCDF result's elements, value for value (the same run);
the per-band absorption of all rows sums to ``canopy_absorption`` (conservation); the ``face``
column joins each row to the mesh file, whose triangles' areas (computed here from the file with
trimesh, not by canopyrt) equal the rows' ``area_m2``; and an existing file that canopyrt did not
write is never replaced.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import trimesh
import xarray as xr

from canopyrt.cli import main
from canopyrt.geometry.mesh import write_mesh


def _scene(tmp_path, by="triangle", ppfd=True):
    """Ten tilted triangles of a mesh file (two straddling the plot's walls), bands tiling PAR."""
    rng = np.random.default_rng(5)
    v, t = [], []
    for k in range(10):
        c = rng.uniform(0.0, 2.0, 3) + np.array([0.0, 0.0, 0.4])
        if k < 2:
            c[:2] = [1.95, 0.05 + 1.9 * k]           # across x = 2 (and y = 0 for the first)
        e = rng.normal(size=(3, 3)) * 0.15
        v += list(c + e)
        t.append([3 * k, 3 * k + 1, 3 * k + 2])
    mesh = tmp_path / "plant.obj"
    write_mesh(str(mesh), np.array(v), np.array(t))
    text = f'''
plot = {{ size = [2.0, 2.0] }}
spectral = {{ bands = [450.0, 600.0], widths = [100.0, 200.0] }}
materials.leaf = {{ kind = "lambertian", reflectance = [0.08, 0.12], transmittance = [0.04, 0.1] }}
materials.soil = {{ kind = "lambertian", reflectance = 0.15 }}
ground = {{ material = "soil" }}
illumination = {{ sun_zenith = 30.0, sun_azimuth = 120.0, diffuse_fraction = 0.2{', ppfd = 1800.0' if ppfd else ''} }}
simulation = {{ photons = 20000, seed = 3, absorption_by = "{by}" }}
[[canopy]]
kind = "mesh"
name = "plant"
path = "{mesh}"
material = "leaf"
'''
    f = tmp_path / "plant.toml"
    f.write_text(text)
    return str(f), str(mesh)


def test_csv_rows_are_the_results_elements_and_join_to_the_file(tmp_path, capsys):
    scene, mesh = _scene(tmp_path)
    out, table = tmp_path / "r.nc", tmp_path / "leaves.csv"
    assert main(["run", scene, "-o", str(out), "--table", str(table), "--quiet"]) == 0
    assert f"wrote 10 triangles to {table}" in capsys.readouterr().out
    ds = xr.open_dataset(out, engine="h5netcdf")
    df = pd.read_csv(table)
    assert list(df.columns[:6]) == ["element", "entry", "placement", "leaf", "face", "group"]
    assert len(df) == ds.sizes["element"] == 10
    np.testing.assert_allclose(df["absorbed_450nm"], ds.absorption_by_element.values[0], rtol=1e-9)
    np.testing.assert_allclose(df["absorbed_ppfd_umol_m2_s"], ds.absorbed_ppfd.values, rtol=1e-9)
    np.testing.assert_allclose(df["sunlit_fraction_stderr"], ds.sunlit_fraction_stderr.values, rtol=1e-9)
    np.testing.assert_allclose([df["absorbed_450nm"].sum(), df["absorbed_600nm"].sum()],
                               ds.canopy_absorption.values, rtol=1e-8)
    # join on face: the file's own triangle areas (trimesh, unwrapped) are the rows' areas,
    # the two triangles cut by the plot's walls included
    from canopyrt.config import load_scene
    from canopyrt.geometry import build_geometry
    assert build_geometry(load_scene(scene)).ntriangles > 10        # the walls did cut some
    tm = trimesh.load(mesh, force="mesh", process=False)
    np.testing.assert_allclose(df["area_m2"], tm.area_faces[df["face"].to_numpy()], rtol=1e-9)
    assert sorted(df["face"]) == list(range(10)) and set(df["entry"]) == {"plant"}
    assert (df["placement"] == -1).all() and (df["leaf"] == -1).all()


def test_parquet_carries_the_provenance(tmp_path):
    pytest.importorskip("pyarrow")
    import json

    import pyarrow.parquet as pq

    scene, _ = _scene(tmp_path)
    out, table = tmp_path / "r.nc", tmp_path / "leaves.parquet"
    assert main(["run", scene, "-o", str(out), "--table", str(table), "--quiet"]) == 0
    ds = xr.open_dataset(out, engine="h5netcdf")
    meta = json.loads(pq.read_schema(table).metadata[b"canopyrt"])
    assert meta["scene_sha256"] == ds.attrs["scene_sha256"] and meta["seed"] == 3
    assert meta["element_kind"] == "triangle"
    df = pd.read_parquet(table)
    np.testing.assert_allclose(df["absorbed_600nm"], ds.absorption_by_element.values[1], rtol=0)


def test_table_refusals_say_what_to_change(tmp_path, capsys):
    scene, _ = _scene(tmp_path, by="group")
    assert main(["run", scene, "-o", str(tmp_path / "r.nc"), "--table", str(tmp_path / "t.csv"), "--quiet"]) == 2
    assert 'absorption_by = "leaf"' in capsys.readouterr().err
    scene, _ = _scene(tmp_path)
    assert main(["run", scene, "-o", str(tmp_path / "r.nc"), "--table", str(tmp_path / "t.xlsx"), "--quiet"]) == 2
    assert ".csv or .parquet" in capsys.readouterr().err
    mine = tmp_path / "mine.csv"
    mine.write_text("a,b\n1,2\n")
    assert main(["run", scene, "-o", str(tmp_path / "r.nc"), "--table", str(mine), "--quiet"]) == 2
    assert "is not a table canopyrt wrote" in capsys.readouterr().err
    assert mine.read_text() == "a,b\n1,2\n"                  # untouched, and nothing traced
    assert not (tmp_path / "r.nc").exists()
    # a table canopyrt wrote is replaced by a rerun, as the NetCDF result is
    t = tmp_path / "t.csv"
    assert main(["run", scene, "-o", str(tmp_path / "r.nc"), "--table", str(t), "--quiet"]) == 0
    assert main(["run", scene, "-o", str(tmp_path / "r.nc"), "--table", str(t), "--quiet", "--seed", "4"]) == 0
