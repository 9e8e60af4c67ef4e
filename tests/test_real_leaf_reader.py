"""The PROSPECULAR workbook reader of the real-leaf study (experiments/real_leaf_fits/prospecular.py).

Reference: workbooks written here in the authors' layout (a geometry table naming, per leaf, its
species, source zenith and the workbook column of each view; one workbook per leaf, 2,101 rows
of wavelengths), with values that encode their own view, so the reader's mapping of columns to
angles is checked value by value; the azimuths are the tables' (source side 0, mirror side 180).
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

openpyxl = pytest.importorskip("openpyxl")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
spec = importlib.util.spec_from_file_location("prospecular", os.path.join(ROOT, "experiments", "real_leaf_fits",
                                                                          "prospecular.py"))
P = importlib.util.module_from_spec(spec)
spec.loader.exec_module(P)


def _book(path, sheets):
    wb = openpyxl.Workbook()
    wb.remove(wb.active)
    for title, rows in sheets.items():
        ws = wb.create_sheet(title)
        for r in rows:
            ws.append(list(r))
    wb.save(path)


def _principal_set(root):
    os.makedirs(os.path.join(root, "Principal plane"))
    head_az = ["Latin name", "BRF_file", "Chl", "EWT", "LMA", "Protein", "CBC", "SZA", "180° VAA", None, None, None,
               None, None, "0° VAA", None, None, None, None, None, None]
    head_zen = [None] * 8 + [f"{z}° VZA" for z in (60, 50, 40, 30, 20, 10, 0, 10, 20, 30, 40, 50, 60)]
    # leaf a (SZA 40): the view at 0 deg azimuth, 40 deg zenith is the source's and missing
    cols_a = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, None, 11, 12]
    cols_b = [1, 2, 3, 4, 5, 6, 7, 8, None, 9, 10, 11, 12]            # SZA 20
    rows = [head_az, head_zen, ["Acer", "a-40-01", 1, 1, 1, 1, 1, 40, *cols_a], [None, "b-20-01", 1, 1, 1, 1, 1, 20, *cols_b]]
    _book(os.path.join(root, P.SETS["principal"][1]), {"Readme": [["x"]], "Database": rows})
    views = {"a-40-01": cols_a, "b-20-01": cols_b}
    angles = [(180.0, z) for z in (60, 50, 40, 30, 20, 10)] + [(0.0, 0)] + [(0.0, z) for z in (10, 20, 30, 40, 50, 60)]
    for leaf, cols in views.items():
        order = sorted((c, a) for c, a in zip(cols, angles) if c is not None)
        # value = wavelength index + 1000 x zenith + 0.5 on the mirror side: each cell says its view
        data = [[i + 1000 * z + (0.5 if az == 180.0 else 0.0) for _, (az, z) in order] for i in range(2101)]
        _book(os.path.join(root, "Principal plane", f"{leaf}.xlsx"), {"Sheet1": data})


def test_principal_plane_columns_become_views(tmp_path):
    root = str(tmp_path / "Dataset")
    _principal_set(root)
    geo = P.geometry(root, "principal")
    assert set(geo) == {"a-40-01", "b-20-01"}
    species, sza, views = geo["a-40-01"]
    assert species == "Acer" and sza == 40.0 and len(views) == 12
    assert (9, 30.0, 0.0) in views and not any(z == 40.0 and a == 0.0 for _, z, a in views)
    assert geo["b-20-01"][0] == "Acer"                       # the species carries down its block
    out = str(tmp_path / "m.nc")
    assert P.convert(root, out, "principal", progress=False) == 2
    from canopyrt.fit import read_measurements

    ds = read_measurements(out)
    assert ds.attrs["quantity"] == "bcrf" and ds.sizes["wavelength"] == 2101
    for j in range(ds.sizes["view"]):
        z, az = float(ds["theta_o"].values[j]), float(ds["phi_o"].values[j])
        want = np.arange(2101) + 1000 * z + (0.5 if az == 180.0 else 0.0)
        np.testing.assert_array_equal(ds["bcrf"].values[j], want)
    assert set(np.asarray(ds["species"].values)) == {"Acer"}
    csv = str(tmp_path / "m.csv")
    P.convert(root, csv, "principal", ["b-20-01"], progress=False)
    back = read_measurements(csv)
    np.testing.assert_array_equal(back["bcrf"].values, ds["bcrf"].values[np.asarray(ds["sample"].values) == "b-20-01"])
