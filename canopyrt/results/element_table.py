"""The per-element result as a flat table (one row per leaf or triangle) for plant models.

Invariant: a row holds one element of a result split by leaf or triangle
(``simulation.absorption_by``) and every number the result holds of it, with the ids that join
it back to its source (:data:`KEYS`: the canopy entry, the placed tree's id, the leaf index and
the input triangle, for a mesh its index in the file), and nothing else; units are in the column
names (``area_m2``, ``absorbed_ppfd_umol_m2_s``), since a CSV has no attributes. A Parquet
file also carries the result's provenance (scene, hash, seed, photons, version) in its schema
metadata under ``canopyrt``.
"""

from __future__ import annotations

import importlib.util
import json
import os

import numpy as np

KEYS = ("element", "entry", "placement", "leaf", "face", "group")
"""The first columns: the element's index in the result and the ids of where it came from."""

TABLE_SUFFIXES = (".csv", ".parquet")
PROVENANCE = ("scene", "scene_sha256", "seed", "photons", "canopyrt_version", "created", "sun_zenith_deg",
              "sun_azimuth_deg", "diffuse_fraction")


def element_frame(ds):
    """A :class:`pandas.DataFrame` of the elements of result ``ds`` (module docstring); columns
    :data:`KEYS`, ``area_m2``, ``x_m``, ``y_m``, ``z_m``, ``sunlit_fraction`` (and its
    ``_stderr``), ``absorbed_ppfd_umol_m2_s`` (with an incident PPFD or spectrum) and per band
    ``absorbed_<nm>nm`` (the fraction of the incident horizontal irradiance the element
    absorbs) with its ``_stderr``."""
    import pandas as pd

    if "absorption_by_element" not in ds:
        raise ValueError("the result has no per-element absorption: set [simulation] absorption_by = \"leaf\" "
                         "or \"triangle\" in the scene")
    groups = np.asarray(ds["group"].values, dtype=object)
    g = ds["element_group"].values
    cols = {
        "element": ds["element"].values,
        "entry": np.asarray(ds["element_entry"].values, dtype=object),
        "placement": ds["element_placement"].values,
        "leaf": ds["element_leaf"].values,
        "face": ds["element_face"].values,
        "group": np.where(g >= 0, groups[np.maximum(g, 0)] if groups.size else "", ""),
        "area_m2": ds["element_area"].values,
        "x_m": ds["element_x"].values,
        "y_m": ds["element_y"].values,
        "z_m": ds["element_z"].values,
        "sunlit_fraction": ds["sunlit_fraction"].values,
        "sunlit_fraction_stderr": ds["sunlit_fraction_stderr"].values,
    }
    if "absorbed_ppfd" in ds:
        cols["absorbed_ppfd_umol_m2_s"] = ds["absorbed_ppfd"].values
        cols["absorbed_ppfd_umol_m2_s_stderr"] = ds["absorbed_ppfd_stderr"].values
    a, s = ds["absorption_by_element"], ds["absorption_by_element_stderr"]
    for b, nm in enumerate(ds["wavelength"].values):
        cols[f"absorbed_{nm:g}nm"] = a.values[b]
        cols[f"absorbed_{nm:g}nm_stderr"] = s.values[b]
    return pd.DataFrame(cols)


def provenance(ds) -> dict:
    """The result attributes a table carries (Parquet metadata), plus the element kind."""
    out = {k: ds.attrs[k] for k in PROVENANCE if k in ds.attrs}
    out["element_kind"] = ds["element"].attrs.get("element_kind", "")
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in out.items()}


def check_table_path(path: str) -> str:
    """``path``'s format (``".csv"`` or ``".parquet"``); a ``ValueError`` saying what to give
    for another suffix, or for Parquet without pyarrow."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in TABLE_SUFFIXES:
        raise ValueError(f"--table {path}: give a .csv or .parquet file name")
    if ext == ".parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ValueError(f"--table {path}: Parquet needs pyarrow: pip install \"canopyrt[table]\", or write a "
                         ".csv table")
    return ext


def written_by_canopyrt(path: str) -> bool:
    """Whether ``path`` is a table :func:`write_table` wrote (so a rerun may replace it): a
    Parquet file with canopyrt's metadata, or a CSV whose header starts with :data:`KEYS`."""
    ext = os.path.splitext(path)[1].lower()
    try:
        if ext == ".parquet":
            import pyarrow.parquet as pq
            return b"canopyrt" in (pq.read_schema(path).metadata or {})
        with open(path, encoding="utf-8") as f:
            return f.readline().strip().split(",")[:len(KEYS)] == list(KEYS)
    except Exception:  # noqa: BLE001 - anything unreadable is not ours
        return False


def write_table(ds, path) -> None:
    """The :func:`element_frame` of ``ds`` into ``path`` (``.csv`` or ``.parquet``), written
    whole or not at all (:func:`canopyrt.results.output.write_atomic`)."""
    from .output import write_atomic

    ext = check_table_path(path)
    frame = element_frame(ds)
    if ext == ".csv":
        write_atomic(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.10g"))
        return
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"canopyrt"] = json.dumps(provenance(ds), default=str).encode()
    write_atomic(path, lambda tmp: pq.write_table(table.replace_schema_metadata(meta), tmp))
