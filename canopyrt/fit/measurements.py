"""Goniometer measurements: reading, checking, writing, and their directions.

CSV layout (long format, one row per measured value, header line required)::

    sample,theta_i,theta_o,phi_o,wavelength,bctf
    maple-1,0,0,0,450,0.0712
    maple-1,0,15,0,450,0.0698
    ...

* ``sample``: a name for the leaf / measurement cycle (text; several samples may share a file).
* ``theta_i``: source zenith in degrees, ``0 <= theta_i < 90``. The source is on the leaf's front
  side at azimuth 0: ``wi = (sin ti, 0, cos ti)`` in the leaf frame (``z`` = leaf normal, front
  side ``+z``, directions pointing away from the leaf).
* ``theta_o``: view zenith in degrees, ``0 <= theta_o < 90``, measured from the normal of the side
  the observer is on.
* ``phi_o``: view azimuth in degrees, ``0 <= phi_o <= 360`` (360 is the same as 0), counted from
  the source azimuth. Transmission (``bctf``): the observer is on the back side,
  ``wo = (sin to cos po, sin to sin po, -cos to)`` and the straight-through direction is
  ``phi_o = 180``. Reflection (``bcrf``): ``wo = (sin to cos po, sin to sin po, +cos to)``, the
  mirror direction is ``phi_o = 180``.
* ``wavelength``: nm.
* ``species`` (optional): the sample's species, for fits that tie a parameter across the samples
  of a species (``tie_by="species"``); one per sample.
* ``bctf`` (transmission) **or** ``bcrf`` (reflection): the biconical transmittance or reflectance
  factor, dimensionless, ``= pi * BSDF`` (BSDF in 1/sr); small negative values (instrument noise
  at low signal) are kept as measured.

Column names are matched ignoring case and surrounding spaces; extra columns are ignored; lines
at the top of the file starting with ``#`` are skipped (room for notes on the instrument).
A view is one ``(sample, theta_i, theta_o, phi_o)``; the wavelengths need not be the same for
every view (missing combinations become NaN).

The same data as an :class:`xarray.Dataset` (the *measurement dataset*): dims ``("view", "wavelength")``;
coordinates ``wavelength`` (nm, ascending) and, per view, ``sample``, ``theta_i``, ``theta_o``,
``phi_o`` (degrees); one data variable ``bctf`` or ``bcrf`` (view, wavelength), NaN where not
measured; attributes ``quantity`` and ``source``. Such a dataset is stored as NetCDF (``.nc``).
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

QUANTITIES = ("bctf", "bcrf")
ANGLES = ("theta_i", "theta_o", "phi_o")
VIEW_KEYS = ("sample",) + ANGLES
KEYS = VIEW_KEYS + ("wavelength",)
NETCDF_SUFFIXES = (".nc", ".nc4", ".netcdf", ".h5", ".hdf5")
CSV_SUFFIXES = (".csv", ".txt")
_MISSING_TEXT = ("", "nan", "-nan", "+nan", "na", "n/a", "nat", "null", "none", "<na>", "#n/a")

LONG_NAMES = {
    "bctf": "biconical transmittance factor (pi * BTDF)",
    "bcrf": "biconical reflectance factor (pi * BRDF)",
}
_LAYOUT = ("expected long format, one row per measurement, with columns "
           "sample, theta_i, theta_o, phi_o, wavelength and bctf (transmission) or bcrf "
           "(reflection); angles in degrees, wavelength in nm (see canopyrt.fit.measurements)")


class MeasurementWarning(UserWarning):
    """Rows of a measurement table were dropped or merged while reading it."""


def _warn(msg):
    """Warn, attributing the warning to the first caller outside canopyrt.fit."""
    here = os.path.dirname(os.path.abspath(__file__))
    level, frame = 2, sys._getframe(1)
    while frame is not None and os.path.dirname(os.path.abspath(frame.f_code.co_filename)) == here:
        level += 1
        frame = frame.f_back
    warnings.warn(msg, MeasurementWarning, stacklevel=level)


# ----------------------------------------------------------------------------- reading


def read_measurements(source, quantity=None) -> xr.Dataset:
    """Read goniometer measurements into the measurement dataset (module docstring).

    ``source``: path (``str`` / ``Path``) of a CSV file in the long layout of the module docstring
    or of a NetCDF file (``.nc``) holding such a dataset; or an :class:`xarray.Dataset` in that
    format; or a :class:`pandas.DataFrame` with the CSV columns. ``quantity``: ``"bctf"``
    (transmittance factor), ``"bcrf"`` (reflectance factor) or ``None`` to take whichever of the two
    is present.

    Checks, each with a message saying what was wrong: missing columns (a ``ValueError`` naming
    them); rows with non-numeric or missing (NaN) values, angles outside ``0 <= theta_i < 90``,
    ``0 <= theta_o < 90``, ``0 <= phi_o <= 360`` (``phi_o = 360`` becomes 0), wavelengths that are
    not positive, and infinite reflectance factors are dropped with a
    :class:`MeasurementWarning` counting them; negative values (noise at low signal) are kept,
    with a warning counting them; repeated ``(sample, theta_i, theta_o, phi_o,
    wavelength)`` rows are averaged (warning); if no row is left, ``ValueError``.

    Returns views sorted by ``(sample, theta_i, theta_o, phi_o)``, wavelengths ascending, NaN
    where a view was not measured at a wavelength. For a dataset input, other variables and
    coordinates over ``wavelength`` only (e.g. ``snr``, ``true_kL`` of synthetic data) and the
    attributes are kept.
    """
    extra = {}
    attrs = {}
    if isinstance(source, xr.Dataset):
        df, extra, attrs, q = _dataset_to_frame(source, quantity)
        name = str(source.attrs.get("source", "xarray.Dataset"))
        quantity = q
    elif isinstance(source, pd.DataFrame):
        df = source.copy()
        name = str(source.attrs.get("source", "pandas.DataFrame"))
    elif isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.exists():
            raise FileNotFoundError(f"measurement file {str(path)!r} does not exist")
        if path.is_dir():
            raise ValueError(f"{str(path)!r} is a directory: give a .csv or .nc measurement file")
        name = path.name
        suffix = path.suffix.lower()
        if suffix in NETCDF_SUFFIXES:
            ds = _open_netcdf(path)
            df, extra, attrs, quantity = _dataset_to_frame(ds, quantity, where=str(path))
            if attrs.get("source") not in (None, name):
                attrs["original_source"] = attrs["source"]
        elif suffix in CSV_SUFFIXES or suffix == "":
            df = _read_csv(path)
        else:
            raise ValueError(
                f"cannot tell the format of {str(path)!r} from its suffix {suffix!r}: use .csv "
                f"(long table) or .nc (NetCDF dataset)")
    else:
        raise TypeError(
            "read_measurements takes a path to a .csv or .nc file, an xarray.Dataset or a "
            f"pandas.DataFrame, not {type(source).__name__}")
    ds = _normalize(df, quantity, name)
    for key, val in attrs.items():
        if key not in ("quantity", "source"):
            ds.attrs[key] = val
    for key, da in extra.items():
        ds.coords[key] = da.reindex(wavelength=ds["wavelength"].values)
    return ds


def _open_netcdf(path):
    try:
        with xr.open_dataset(path, engine="h5netcdf") as opened:
            return opened.load()
    except Exception as first:  # not NetCDF-4 / HDF5: try xarray's other engines (NetCDF-3)
        try:
            with xr.open_dataset(path) as opened:
                return opened.load()
        except Exception:
            raise ValueError(f"cannot read {str(path)!r} as a NetCDF file ({first}); write it with "
                             "canopyrt.fit.write_measurements or give a .csv") from None


def _read_csv(path):
    """The CSV table as an iterator of DataFrame chunks of :data:`~canopyrt.fit.table.CHUNK_ROWS`
    rows (memory independent of the file's length)."""
    from .table import CHUNK_ROWS

    skip = 0
    with open(path, encoding="utf-8-sig") as fh:
        for line in fh:
            if line.lstrip().startswith("#"):
                skip += 1
            else:
                break
    kw = dict(skiprows=skip, skipinitialspace=True, encoding="utf-8-sig")
    try:
        header = pd.read_csv(path, nrows=0, **kw).columns
        # sample names stay text (no "NA" -> NaN); the other columns parse as numbers with the
        # usual missing-value markers; unparsable columns stay text and are checked later
        markers = sorted({m for t in _MISSING_TEXT for m in (t, t.upper(), t.capitalize())}
                         | {"NaN", "N/A", "<NA>"})
        dtype = {c: str for c in header if str(c).strip().lower() == "sample"}
        na_values = {c: markers for c in header if c not in dtype}
        reader = pd.read_csv(path, dtype=dtype, keep_default_na=False, na_values=na_values,
                             chunksize=CHUNK_ROWS, **kw)
    except pd.errors.EmptyDataError:
        raise ValueError(f"{path} is empty: {_LAYOUT}") from None
    except pd.errors.ParserError as err:
        raise ValueError(f"{path} is not a readable CSV table ({err}); {_LAYOUT}") from None

    def chunks():
        with reader:
            try:
                yield from reader
            except pd.errors.ParserError as err:
                raise ValueError(f"{path} is not a readable CSV table ({err}); {_LAYOUT}") from None
    return chunks()


def _pick_quantity(names, quantity, where):
    if quantity is not None:
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be 'bctf', 'bcrf' or None, not {quantity!r}")
        if quantity not in names:
            raise ValueError(
                f"{where} has no {quantity!r} column; found columns {sorted(names)}; {_LAYOUT}")
        return quantity
    present = [q for q in QUANTITIES if q in names]
    if len(present) == 2:
        raise ValueError(
            f"{where} has both 'bctf' and 'bcrf': choose one with quantity='bctf' or 'bcrf'")
    if not present:
        raise ValueError(
            f"{where} has neither a 'bctf' (transmittance factor) nor a 'bcrf' (reflectance "
            f"factor) column; found columns {sorted(names)}; {_LAYOUT}")
    return present[0]


def _dataset_to_frame(ds, quantity, where="the dataset"):
    """A measurement dataset as a long table in chunks of views (NaN values = not measured,
    silently left out): ``(chunks, extra coordinates over wavelength, attributes, quantity)``."""
    names = set(ds.data_vars) | set(ds.coords)
    if quantity is None and ds.attrs.get("quantity") in QUANTITIES and ds.attrs["quantity"] in ds:
        quantity = ds.attrs["quantity"]
    q = _pick_quantity(names, quantity, where)
    da = ds[q]
    if set(da.dims) != {"view", "wavelength"}:
        raise ValueError(
            f"{where}: variable {q!r} has dims {da.dims}, expected ('view', 'wavelength')")
    missing = [k for k in KEYS if k not in ds.coords and k not in ds.data_vars]
    if missing:
        raise ValueError(
            f"{where} lacks the coordinates {missing} (found {sorted(names)}); a measurement "
            "dataset has dims (view, wavelength), coords wavelength (nm) and per view sample, "
            "theta_i, theta_o, phi_o (degrees)")
    for k in VIEW_KEYS:
        if ds[k].dims != ("view",):
            raise ValueError(f"{where}: {k!r} must be over 'view', it has dims {ds[k].dims}")
    if ds["wavelength"].dims != ("wavelength",):
        raise ValueError(f"{where}: 'wavelength' must be a coordinate over 'wavelength'")
    da = da.transpose("view", "wavelength")
    nv, nw = da.shape
    values = np.asarray(da.values)
    from .table import CHUNK_ROWS

    def chunk(a, b):
        """Views ``a:b`` as long rows."""
        k = b - a
        cols = {
            "sample": np.repeat(np.asarray(ds["sample"].values[a:b]).astype(str), nw),
            "theta_i": np.repeat(np.asarray(ds["theta_i"].values[a:b]), nw),
            "theta_o": np.repeat(np.asarray(ds["theta_o"].values[a:b]), nw),
            "phi_o": np.repeat(np.asarray(ds["phi_o"].values[a:b]), nw),
            "wavelength": np.tile(np.asarray(ds["wavelength"].values), k),
            q: values[a:b].reshape(-1),
        }
        if "species" in ds.coords and ds["species"].dims == ("view",):
            cols["species"] = np.repeat(np.asarray(ds["species"].values[a:b]).astype(str), nw)
        df = pd.DataFrame(cols)
        if values.dtype.kind in "fc":
            df = df[~pd.isna(df[q]).to_numpy()]
        return df

    step = max(1, CHUNK_ROWS // max(nw, 1))          # views per chunk: memory independent of the views
    chunks = [chunk(0, 0)] if nv == 0 else (chunk(a, min(nv, a + step)) for a in range(0, nv, step))
    extra = {}
    for k, v in list(ds.coords.items()) + list(ds.data_vars.items()):
        if k not in KEYS and k != q and v.dims == ("wavelength",):
            extra[k] = v.drop_vars([c for c in v.coords if c != "wavelength"])
    return chunks, extra, dict(ds.attrs), q


def _normalize(chunks, quantity, name):
    """Check and clean a long table (a DataFrame, or an iterable of DataFrame chunks: a CSV read
    in pieces, :mod:`canopyrt.fit.table`); return the dataset."""
    from .table import TableReader

    reader = TableReader(name, quantity, KEYS, ANGLES, _MISSING_TEXT, _LAYOUT, _unit, _warn)
    for df in ([chunks] if isinstance(chunks, pd.DataFrame) else chunks):
        reader.add(df)
    views, wavelengths, values = reader.finish()
    sample, ti, to, po = (np.asarray([v[j] for v in views]) for j in range(4))
    ds = make_dataset(sample, ti.astype(np.float64), to.astype(np.float64), po.astype(np.float64),
                      wavelengths, values, reader.q, name)
    if reader.species:            # the optional species column: one per sample (tie_by="species")
        ds.coords["species"] = ("view", np.array([reader.species[str(x)] for x in sample], dtype=object),
                                {"long_name": "species of the sample"})
    return ds


def _unit(k):
    return "nm" if k == "wavelength" else "1" if k in QUANTITIES else "degrees"


def make_dataset(sample, theta_i, theta_o, phi_o, wavelength, values, quantity, source,
                 attrs=None) -> xr.Dataset:
    """Assemble a measurement dataset from per-view arrays (length ``view``),
    ``wavelength`` (nm, ascending) and ``values`` (view, wavelength). No checks beyond shapes."""
    if quantity not in QUANTITIES:
        raise ValueError(f"quantity must be 'bctf' or 'bcrf', not {quantity!r}")
    values = np.asarray(values, dtype=np.float64)
    nv = len(theta_i)
    if values.shape != (nv, len(wavelength)):
        raise ValueError(f"values have shape {values.shape}, expected ({nv}, {len(wavelength)})")
    deg = {"units": "degree"}
    ds = xr.Dataset(
        {quantity: (("view", "wavelength"), values,
                    {"units": "1", "long_name": LONG_NAMES[quantity]})},
        coords={
            "wavelength": ("wavelength", np.asarray(wavelength, dtype=np.float64),
                           {"units": "nm", "long_name": "wavelength"}),
            "sample": ("view", np.asarray(sample).astype(str).astype(object),
                       {"long_name": "sample (leaf / measurement cycle)"}),
            "theta_i": ("view", np.asarray(theta_i, dtype=np.float64),
                        dict(deg, long_name="source zenith angle")),
            "theta_o": ("view", np.asarray(theta_o, dtype=np.float64),
                        dict(deg, long_name="view zenith angle")),
            "phi_o": ("view", np.asarray(phi_o, dtype=np.float64),
                      dict(deg, long_name="view azimuth from the source azimuth")),
        },
        attrs={"quantity": quantity, "source": str(source)})
    if attrs:
        ds.attrs.update(attrs)
    return ds


# ----------------------------------------------------------------------------- writing


def _quantity_of(ds):
    q = ds.attrs.get("quantity")
    if q in QUANTITIES and q in ds:
        return q
    present = [k for k in QUANTITIES if k in ds]
    if len(present) != 1:
        raise ValueError("the dataset must hold exactly one of the variables 'bctf', 'bcrf' "
                         f"(found {sorted(ds.data_vars)}); set ds.attrs['quantity']")
    return present[0]


def write_measurements(ds, path):
    """Write a measurement dataset to ``path``: ``.csv`` gives the long table of the
    module docstring (NaN values, i.e. unmeasured combinations, are left out; other variables
    and attributes are not kept), ``.nc`` a NetCDF file (h5netcdf) with everything. Returns the
    path as a :class:`pathlib.Path`."""
    if not isinstance(ds, xr.Dataset):
        raise TypeError(f"write_measurements takes an xarray.Dataset, not {type(ds).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    q = _quantity_of(ds)
    missing = [k for k in KEYS if k not in ds.coords and k not in ds.data_vars]
    if missing:
        raise ValueError(f"the dataset lacks the coordinates {missing}: not a measurement dataset")
    if suffix in CSV_SUFFIXES:
        da = ds[q].transpose("view", "wavelength")
        nv, nw = da.shape
        df = pd.DataFrame({
            "sample": np.repeat(np.asarray(ds["sample"].values).astype(str), nw),
            "theta_i": np.repeat(ds["theta_i"].values, nw),
            "theta_o": np.repeat(ds["theta_o"].values, nw),
            "phi_o": np.repeat(ds["phi_o"].values, nw),
            "wavelength": np.tile(ds["wavelength"].values, nv),
            q: da.values.reshape(-1),
        })
        df = df[np.isfinite(df[q].to_numpy(dtype=np.float64))]
        df.to_csv(path, index=False)
    elif suffix in NETCDF_SUFFIXES:
        out = ds.copy()
        out["sample"] = out["sample"].astype(str).astype(object)
        out.to_netcdf(path, engine="h5netcdf")
    else:
        raise ValueError(f"cannot tell the format from the suffix {suffix!r} of {str(path)!r}: "
                         "use .csv or .nc")
    return path


# ----------------------------------------------------------------------------- geometry


def view_directions(theta_i, theta_o, phi_o, quantity="bctf"):
    """``(wi, wo)``, each ``(N, 3)``, in the leaf frame from angles in degrees: ``wi = (sin ti,
    0, cos ti)``; ``wo = (sin to cos po, sin to sin po, -cos to)`` for ``"bctf"`` (observer behind
    the leaf), ``+cos to`` for ``"bcrf"``."""
    if quantity not in QUANTITIES:
        raise ValueError(f"quantity must be 'bctf' or 'bcrf', not {quantity!r}")
    ti = np.radians(np.asarray(theta_i, dtype=np.float64))
    to = np.radians(np.asarray(theta_o, dtype=np.float64))
    po = np.radians(np.asarray(phi_o, dtype=np.float64))
    ti, to, po = np.broadcast_arrays(np.atleast_1d(ti), np.atleast_1d(to), np.atleast_1d(po))
    sign = -1.0 if quantity == "bctf" else 1.0
    wi = np.stack([np.sin(ti), np.zeros_like(ti), np.cos(ti)], axis=-1)
    wo = np.stack([np.sin(to) * np.cos(po), np.sin(to) * np.sin(po), sign * np.cos(to)], axis=-1)
    return wi, wo


def measurement_directions(ds, quantity=None):
    """``(wi, wo)`` arrays ``(view, 3)`` of a measurement dataset in the leaf frame (``z`` = leaf
    normal, directions pointing away from the leaf): transmission (``bctf``) views have
    ``wo.z < 0``, reflection (``bcrf``) views ``wo.z > 0``. ``quantity`` overrides the dataset's."""
    q = quantity or _quantity_of(ds)
    return view_directions(ds["theta_i"].values, ds["theta_o"].values, ds["phi_o"].values, q)


MIRRORED_BELOW = 0.9
"""A forward / backward brightness ratio (median over the samples) below this looks mirrored."""


def forward_ratio(ds, quantity=None):
    """``(ratio, samples)``: the median over samples of how much brighter the views on the far
    side of the normal from the source (``cos phi_o < -0.75``, within 41 deg of ``phi_o = 180``:
    the mirror or straight-through side) are than those on the source's side (``cos phi_o >
    0.75``), at view zeniths
    of 30 deg or more and source zeniths of 20 deg or more (per sample: the median over
    wavelengths of the ratio of the two sides' means); NaN with no sample measured on both sides.
    Leaves scatter forward, so it is above 1 (1.35 median, 0.92 lowest, over the 491 principal-plane
    leaves of the PROSPECULAR set; 1.6 over its 160 hemispherical ones): below
    :data:`MIRRORED_BELOW` the azimuths were most likely counted from the other side."""
    q = quantity or _quantity_of(ds)
    v = np.asarray(ds[q].transpose("view", "wavelength").values, dtype=np.float64)
    names = np.asarray(ds["sample"].values).astype(str)
    ti, to = np.asarray(ds["theta_i"].values, float), np.asarray(ds["theta_o"].values, float)
    c = np.cos(np.radians(np.asarray(ds["phi_o"].values, float)))
    oblique = (to >= 30.0) & (ti >= 20.0)
    ratios = []
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for name in np.unique(names):
            fw = (names == name) & oblique & (c < -0.75)
            bk = (names == name) & oblique & (c > 0.75)
            if fw.any() and bk.any():
                r = np.nanmedian(np.nanmean(v[fw], axis=0) / np.nanmean(v[bk], axis=0))
                if np.isfinite(r):
                    ratios.append(r)
    return (float(np.median(ratios)) if ratios else float("nan")), len(ratios)


def warn_if_mirrored(ds, quantity=None) -> None:
    """A :class:`MeasurementWarning` when :func:`forward_ratio` says the azimuths look mirrored."""
    r, n = forward_ratio(ds, quantity)
    if r < MIRRORED_BELOW:
        _warn(f"the data look azimuth-mirrored: over {n} sample(s) the views near phi_o = 0 (the source's "
              f"side) are {1 / r:.2f} times as bright as those near phi_o = 180 (median), where a leaf "
              "scatters forward; in canopyrt phi_o counts from the source azimuth and the mirror (or "
              "straight-through) direction is phi_o = 180: if your instrument counts from the other side, "
              "convert with phi_o -> (180 - phi_o) mod 360")
