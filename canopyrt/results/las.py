"""Export of lidar returns to LAS point clouds (ASPRS LAS 1.4) with laspy.

laspy is an optional dependency: ``pip install "canopyrt[lidar]"``. It is imported only when a
function here is called, so ``import canopyrt.results.las`` works without it.

What a written file holds, per point (one discrete return):

- ``x``, ``y``, ``z`` in m: the scene's coordinates plus ``origin`` (where the plot's corner lies
  in the CRS: easting, northing, elevation; the scene's ``[plot] origin``), stored with a scale
  of ``scale_m`` (default 1 mm) and an offset of the floor of the smallest coordinate;
- ``return_number`` (1 = first in time) and ``number_of_returns`` of its pulse;
- ``classification`` (ASPRS): from what scattered last in the return's peak (the table's ``hit``
  column), ground 2 and leaves and wood 5 (high vegetation) unless ``classes`` maps them
  otherwise; 0 (never classified) without a ``hit`` column;
- ``gps_time`` (s, point formats with a time field only): the pulse's emission at
  ``pulse / pulse_rate`` (the lidar's ``pulse_rate``, default 100 kHz, a typical airborne
  scanner) plus the return's time of flight, so a scan's points are in time order;
- the header: ``system_identifier`` "canopyrt simulation", ``generating_software``
  "canopyrt <version>", the WKT bit set and a WKT coordinate system record (point formats 6-10
  require one): the scene's ``[plot] crs`` (an EPSG code through pyproj, or WKT as given), by
  default a local engineering system in metres (x east, y north, z up: the scene's own frame);
- ``intensity`` = ``round(energy / intensity_scale)`` as uint16, with ``intensity_scale`` (energy
  per intensity count; default the largest energy / 65535) stored in the header in a VLR with
  user id ``"canopyrt"``, record id 1, holding one little-endian float64 (read it with
  :func:`read_intensity_scale`);
- extra-byte dimensions ``energy`` (float64, received per emitted energy, exact) and
  ``wavelength`` (float64, nm).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..config.crs import crs_wkt
from .output import write_atomic

VLR_USER_ID = "canopyrt"
"""User id of the VLR that stores the intensity scale."""

VLR_INTENSITY_SCALE = 1
"""Record id of the VLR that stores the intensity scale (one little-endian float64)."""

_MAX_RETURNS = {False: 7, True: 15}                     # legacy point formats 0-5 / formats 6-10

CLASSES = {"ground": 2, "leaf": 5, "wood": 5}
"""ASPRS classes of the returns by what scattered last (2 ground, 5 high vegetation)."""

PULSE_RATE_HZ = 100_000.0
"""Pulses per second used for ``gps_time`` unless given: a typical airborne laser scanner."""


def _laspy():
    try:
        import laspy
    except ImportError as err:
        raise ImportError('writing LAS files needs laspy; install it with '
                          'pip install "canopyrt[lidar]" (or pip install laspy)') from err
    return laspy


def write_las(returns, path, wavelength=None, point_format: int = 6, scale_m: float = 0.001,
              intensity_scale: float | None = None, classes: dict | None = None,
              pulse_rate: float = PULSE_RATE_HZ, crs: str | None = None,
              origin=(0.0, 0.0, 0.0)) -> Path:
    """Write discrete returns to a LAS 1.4 file.

    Parameters
    ----------
    returns : pandas.DataFrame with columns ``pulse`` (int), ``time_ns`` (ns), ``x``, ``y``,
        ``z`` (m) and ``energy`` (received per emitted energy), and optionally ``wavelength``
        (nm), as made by :func:`canopyrt.sensors.waveform.returns_table`.
    path : output file (``.las``; ``.laz`` needs a LAZ backend such as lazrs).
    wavelength : nm; which wavelength to write when the table holds several (a LAS point has
        one intensity). Not needed when it holds one.
    point_format : LAS point format id (default 6). Formats 0-5 hold at most 7 returns per
        pulse, formats 6-10 at most 15.
    scale_m : coordinate resolution (m).
    intensity_scale : energy per intensity count; default ``max(energy) / 65535``.
    classes : ASPRS class per ``hit`` label (default :data:`CLASSES`).
    pulse_rate : pulses per second of the scan, for ``gps_time`` (s).
    crs : the coordinate system: an authority code (``"EPSG:32633"``, needs pyproj) or OGC WKT
        (default :data:`~canopyrt.config.crs.LOCAL_WKT`, the scene's own frame).
    origin : (easting, northing[, elevation]) in m added to the scene's coordinates.

    ``return_number`` and ``number_of_returns`` are recomputed per pulse from ``time_ns``
    (first = earliest). Points are written ordered by pulse, then return number. Returns the
    path written.
    """
    laspy = _laspy()
    df = _select(returns, wavelength)
    fmt = laspy.PointFormat(int(point_format))
    df = df.sort_values(["pulse", "time_ns"], kind="stable").reset_index(drop=True)
    pulse = df["pulse"].to_numpy()
    ret_num = (df.groupby("pulse", sort=False).cumcount() + 1).to_numpy(np.int64)
    n_ret = df.groupby("pulse", sort=False)["pulse"].transform("size").to_numpy(np.int64)
    limit = _MAX_RETURNS[fmt.id >= 6]
    if n_ret.size and n_ret.max() > limit:
        raise ValueError(f"a pulse has {int(n_ret.max())} returns but point format {fmt.id} "
                         f"holds at most {limit}; use point_format=6 (up to 15) or raise the "
                         "detection threshold")

    energy = df["energy"].to_numpy(np.float64)
    if intensity_scale is None:
        emax = float(energy.max()) if energy.size else 0.0
        intensity_scale = emax / 65535.0 if emax > 0.0 else 1.0
    scale = float(intensity_scale)
    if not scale > 0.0:
        raise ValueError(f"intensity_scale must be > 0 (energy per count), got {intensity_scale}")

    o = np.zeros(3)
    o[:len(origin)] = np.asarray(origin, dtype=np.float64)
    if len(origin) not in (2, 3) or not np.all(np.isfinite(o)):
        raise ValueError(f"origin must be [easting, northing] or [easting, northing, elevation] in m, got {origin}")
    xyz = df[["x", "y", "z"]].to_numpy(np.float64) + o
    if not np.all(np.isfinite(xyz)):
        raise ValueError("returns have non-finite coordinates; drop them before writing")
    if not pulse_rate > 0.0:
        raise ValueError(f"pulse_rate must be > 0 pulses per second, got {pulse_rate}")
    header = laspy.LasHeader(version="1.4", point_format=fmt)
    from .. import __version__
    header.system_identifier = "canopyrt simulation"
    header.generating_software = f"canopyrt {__version__}"[:32]
    header.global_encoding.wkt = True
    header.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr(crs_wkt(crs)))
    header.scales = np.full(3, float(scale_m))
    header.offsets = np.floor(xyz.min(axis=0)) if xyz.size else np.zeros(3)
    header.add_extra_dims([
        laspy.ExtraBytesParams(name="energy", type=np.float64,
                               description="received/emitted energy"),
        laspy.ExtraBytesParams(name="wavelength", type=np.float64, description="nm")])
    header.vlrs.append(laspy.VLR(user_id=VLR_USER_ID, record_id=VLR_INTENSITY_SCALE,
                                 description="intensity scale (energy/count)",
                                 record_data=struct.pack("<d", scale)))
    las = laspy.LasData(header)
    las.x = xyz[:, 0]
    las.y = xyz[:, 1]
    las.z = xyz[:, 2]
    las.intensity = np.clip(np.rint(energy / scale), 0, 65535).astype(np.uint16)
    las.return_number = ret_num
    las.number_of_returns = n_ret
    if "gps_time" in fmt.dimension_names:
        las.gps_time = pulse.astype(np.float64) / float(pulse_rate) + df["time_ns"].to_numpy(np.float64) * 1e-9
    if "hit" in df:
        table = {**CLASSES, **(classes or {})}
        las.classification = np.array([table.get(h, 0) for h in df["hit"].astype(str)], dtype=np.uint8)
    las.energy = energy
    wl = df["wavelength"].to_numpy(np.float64) if "wavelength" in df else np.full(len(df), np.nan)
    las.wavelength = wl
    path = Path(path)
    compress = path.suffix.lower() == ".laz"

    def write(tmp):     # to a stream: given a path, laspy takes compression from its suffix alone
        with open(tmp, "wb") as f:
            las.write(f, do_compress=compress)
    write_atomic(path, write)
    return path


def written_by_canopyrt(path) -> bool:
    """Whether ``path`` is a LAS file that :func:`write_las` wrote (it carries canopyrt's VLR)."""
    import laspy
    try:
        with laspy.open(str(path)) as f:
            return any(v.user_id == VLR_USER_ID for v in f.header.vlrs)
    except Exception:  # noqa: BLE001 - unreadable: not ours
        return False


def _select(returns, wavelength):
    needed = {"pulse", "time_ns", "x", "y", "z", "energy"}
    missing = needed - set(returns.columns)
    if missing:
        raise ValueError(f"returns table lacks column(s) {sorted(missing)}; make it with "
                         "canopyrt.sensors.waveform.returns_table")
    if "wavelength" not in returns.columns:
        return returns
    wls = np.unique(returns["wavelength"].to_numpy(np.float64))
    if wavelength is None:
        if wls.size > 1:
            raise ValueError(f"the returns cover several wavelengths {wls.tolist()} nm; "
                             "choose one with wavelength=...")
        return returns
    sel = np.isclose(returns["wavelength"].to_numpy(np.float64), float(wavelength),
                     rtol=0.0, atol=1e-6)
    if not sel.any():
        raise ValueError(f"no returns at wavelength {wavelength} nm; available: {wls.tolist()} nm")
    return returns[sel]


def read_intensity_scale(las_or_path) -> float:
    """Intensity scale (energy per intensity count) stored by :func:`write_las`.

    ``las_or_path``: a path or an opened :class:`laspy.LasData` / header. Energy of a point
    = ``intensity * scale`` (to half a count; the extra dimension ``energy`` is exact).
    """
    laspy = _laspy()
    if isinstance(las_or_path, (str, Path)):
        with laspy.open(str(las_or_path)) as f:
            header = f.header
    else:
        header = getattr(las_or_path, "header", las_or_path)
    for vlr in header.vlrs:
        if vlr.user_id == VLR_USER_ID and vlr.record_id == VLR_INTENSITY_SCALE:
            return float(struct.unpack("<d", bytes(vlr.record_data)[:8])[0])
    raise ValueError("the LAS file holds no canopyrt intensity-scale VLR")


def write_returns_las(ds, name: str, path, wavelength=None, threshold: float | None = None,
                      min_separation_ns: float | None = None, wrap: bool = False,
                      relative_threshold: float | None = None, **las_options) -> Path:
    """Detect the returns of lidar sensor ``name`` in a run's Dataset and write them to LAS.

    :func:`canopyrt.sensors.waveform.returns_table` with ``wavelength`` (nm; needed when the
    lidar has returns at several; bands it does not use hold NaN and give none),
    ``threshold``, ``relative_threshold`` (default: the sensor's ``detection_threshold``),
    ``min_separation_ns`` and ``wrap``, then :func:`write_las` with ``las_options``
    (``point_format``, ``scale_m``, ``intensity_scale``, ``classes``, ``pulse_rate``, ``crs``,
    ``origin``); ``pulse_rate``, ``crs`` and ``origin`` default to the run's (the lidar's
    ``pulse_rate``, the scene's ``[plot] crs`` and ``origin``). Returns the path.
    """
    from ..sensors.base import variable_name
    from ..sensors.waveform import returns_table

    _laspy()                                            # fail early, before the detection
    df = returns_table(ds, name, wavelength=wavelength, threshold=threshold,
                       min_separation_ns=min_separation_ns, wrap=wrap,
                       relative_threshold=relative_threshold)
    attrs = ds[variable_name(name, "waveform")].attrs
    las_options.setdefault("pulse_rate", float(attrs.get("pulse_rate", PULSE_RATE_HZ)))
    las_options.setdefault("crs", ds.attrs.get("plot_crs") or None)
    las_options.setdefault("origin", tuple(np.asarray(ds.attrs.get("plot_origin_m", (0.0, 0.0, 0.0)),
                                                      dtype=np.float64).reshape(-1)))
    return write_las(df, path, wavelength=wavelength, **las_options)
