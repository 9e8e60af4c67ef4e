"""Read the PROSPECULAR multi-angular leaf measurements into canopyrt's measurement format.

    python3 experiments/real_leaf_fits/prospecular.py DATASET_DIR -o leaves.nc [--set principal]
    python3 experiments/real_leaf_fits/prospecular.py DATASET_DIR -o leaves.csv --samples dj-40-01,dj-40-02

The data (Li, Sun, Lu and Omasa 2023, "PROSPECULAR: a model for simulating multi-angular spectral
properties of leaves by coupling PROSPECT with a specular function", Remote Sensing of
Environment 297, 113754) are the bidirectional reflectance factors of single leaves measured on a
goniometer, 400-2500 nm at 1 nm, in two sets:

* ``principal``: 491 leaves of 13 species, in the principal plane (view zenith 0-60 deg in steps
  of 10 on both sides of the normal), one source zenith per leaf (20, 30, 40 or 50 deg);
* ``hemispherical``: 160 leaves of 5 species, 41 views over the hemisphere (azimuths 0-180 deg in
  steps of 30, zeniths 10-60 deg), one source zenith per leaf.

They are public (the authors' repository keeps the measured ``.xlsx`` files in its git history,
July 2023) but carry no licence: canopyrt ships none of them, and this script reads them from
the directory you give, the ``Dataset`` folder of that repository, which holds
``Principal plane/`` and ``Hemisperical space/`` (the authors' spelling) with one workbook per
leaf (2,101 rows of wavelengths, one column per view) and the two geometry workbooks
``Principal plane Dataset_biochemical and geometry information.xlsx`` and
``Hemisperical space Dataset_geometry information.xlsx`` (per leaf: species, source zenith and
which column of the leaf's workbook holds which view).

Azimuths: the geometry tables count the view azimuth from the source's side (the view at azimuth
0 and the source zenith is missing: the source sits there), so the specular direction is at 180
deg, as canopyrt's ``phi_o`` (counted from the source azimuth, mirror direction at 180). They
are copied unchanged. The values are reflectance factors, canopyrt's ``bcrf`` (pi x BRDF).

Writes a measurement file canopyrt fit reads: NetCDF (``.nc``, compact) or the long CSV
(``.csv``, one row per value, with an extra ``species`` column); needs ``openpyxl``.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys

import numpy as np

SETS = {
    "principal": ("Principal plane", "Principal plane Dataset_biochemical and geometry information.xlsx",
                  "Database"),
    "hemispherical": ("Hemisperical space", "Hemisperical space Dataset_geometry information.xlsx", "Dataset"),
}
WAVELENGTHS = np.arange(400.0, 2501.0)
"""The workbooks' rows: 400-2500 nm at 1 nm."""


def _rows(path: str, sheet: str | None = None):
    import openpyxl

    wb = openpyxl.load_workbook(path, read_only=True, data_only=True)
    try:
        ws = wb[sheet] if sheet else wb.worksheets[0]
        return [list(r) for r in ws.iter_rows(values_only=True)]
    finally:
        wb.close()


def _angle(label) -> float:
    """``'60° VZA'`` -> 60.0; a number stays a number."""
    if isinstance(label, (int, float)):
        return float(label)
    return float(str(label).split("°")[0])


def geometry(dataset_dir: str, which: str) -> dict:
    """``{leaf: (species, source zenith, [(column, view zenith, view azimuth), ...])}`` of one set
    from its geometry workbook (columns 0-based in the leaf's workbook)."""
    folder, book, sheet = SETS[which]
    rows = _rows(os.path.join(dataset_dir, book), sheet)
    if which == "principal":
        first = 8                                   # columns from here: the views
        head_az, head_zen = rows[0], rows[1]
        az, side = [], None
        for c in range(first, len(head_zen)):
            if head_az[c] is not None:
                side = _angle(head_az[c])
            az.append(side)
        zen = [_angle(v) if v is not None else None for v in head_zen[first:]]
        body, sza_col = rows[2:], 7
    else:
        first = 4
        az = [_angle(v) if v is not None else None for v in rows[0][first:]]
        zen = [_angle(v) if v is not None else None for v in rows[1][first:]]
        body, sza_col = rows[2:], 2
    out, species = {}, None
    for r in body:
        if r[0]:
            species = str(r[0]).strip()
        if not r[1]:
            continue
        views = [(int(k) - 1, zen[j], 0.0 if zen[j] == 0.0 else az[j])
                 for j, k in enumerate(r[first:first + len(zen)]) if k is not None and zen[j] is not None]
        out[str(r[1]).strip()] = (species, float(r[sza_col]), views)
    return out


def spread_over_species(pairs, count: int) -> list:
    """``count`` leaf names from ``(leaf, species)`` pairs, taken in turn from each species
    (species and leaves in name order), so a subset covers the species as evenly as it can."""
    by = {}
    for leaf_name, species in pairs:
        by.setdefault(species, set()).add(leaf_name)
    by = {k: sorted(v) for k, v in by.items()}
    out, i = [], 0
    while len(out) < count and any(i < len(v) for v in by.values()):
        for k in sorted(by):
            if i < len(by[k]) and len(out) < count:
                out.append(by[k][i])
        i += 1
    return out


def leaf(dataset_dir: str, which: str, name: str, views) -> np.ndarray:
    """``(views, 2101)`` reflectance factors of one leaf, in the order of ``views``."""
    rows = _rows(os.path.join(dataset_dir, SETS[which][0], f"{name}.xlsx"))
    table = np.array([[np.nan if v is None else float(v) for v in r] for r in rows], dtype=np.float64)
    if table.shape[0] != WAVELENGTHS.size:
        raise ValueError(f"{name}.xlsx has {table.shape[0]} rows, expected {WAVELENGTHS.size} (400-2500 nm at 1 nm)")
    return table[:, [c for c, _, _ in views]].T


def convert(dataset_dir: str, out: str, which: str = "principal", samples=None, progress=True) -> int:
    """Write the leaves of set ``which`` (all, or the names in ``samples``) to ``out`` (.nc or
    .csv); returns the number of leaves written."""
    geo = geometry(dataset_dir, which)
    names = list(geo) if not samples else list(samples)
    missing = [n for n in names if n not in geo]
    if missing:
        raise SystemExit(f"not in the {which} set's geometry table: {', '.join(missing[:5])}")
    it = names
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(names, desc=f"reading {which}", unit="leaf")
    if out.endswith(".csv"):
        with open(out, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["sample", "species", "theta_i", "theta_o", "phi_o", "wavelength", "bcrf"])
            for n in it:
                species, sza, views = geo[n]
                vals = leaf(dataset_dir, which, n, views)
                for (_, vz, va), row in zip(views, vals):
                    w.writerows((n, species, sza, vz, va, int(wl), repr(float(v)))
                                for wl, v in zip(WAVELENGTHS, row) if np.isfinite(v))
        return len(names)
    from canopyrt.fit.measurements import make_dataset, write_measurements

    cols = {k: [] for k in ("sample", "species", "theta_i", "theta_o", "phi_o")}
    values = []
    for n in it:
        species, sza, views = geo[n]
        values.append(leaf(dataset_dir, which, n, views))
        for _, vz, va in views:
            for k, v in zip(cols, (n, species, sza, vz, va)):
                cols[k].append(v)
    ds = make_dataset(cols["sample"], cols["theta_i"], cols["theta_o"], cols["phi_o"], WAVELENGTHS,
                      np.concatenate(values), "bcrf", f"PROSPECULAR {which} set ({dataset_dir})")
    ds.coords["species"] = ("view", np.asarray(cols["species"], dtype=object))
    write_measurements(ds, out)
    return len(names)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset_dir", help="the Dataset folder of the PROSPECULAR repository")
    ap.add_argument("-o", "--output", required=True, help="measurement file to write (.nc or .csv)")
    ap.add_argument("--set", dest="which", choices=sorted(SETS), default="principal")
    ap.add_argument("--samples", default=None, help="comma-separated leaf names (default: all of the set)")
    args = ap.parse_args(argv)
    if os.path.exists(args.output):
        print(f"{args.output} exists: choose another name (nothing is overwritten)", file=sys.stderr)
        return 2
    n = convert(args.dataset_dir, args.output, args.which, args.samples.split(",") if args.samples else None)
    print(f"wrote {n} leaves of the {args.which} set to {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
