"""Run an experiment's cases (reusing cached runs), combine them, and compare to the reference."""

from __future__ import annotations

import os

import numpy as np
import xarray as xr

from ..results import cf

SIGNIFICANCE = 3.0
"""A difference is called significant when it exceeds this many standard errors."""


def cache_dir_for(exp, out_dir: str | None) -> str:
    return os.path.join(out_dir or exp.base_dir, ".canopyrt-cache")


def run_cases(exp, cache_dir: str, threads: int | None = None, progress: bool = True) -> list:
    """Each case's result Dataset, in case order. A case whose result is in ``cache_dir``
    (keyed by resolved scene, seed and photon count) is read, not traced; a traced one is
    written there at once, so an interrupted experiment resumes where it stopped."""
    from ..trace.run import run
    from ..trace.workspace import Workspace

    workspace = Workspace()           # cases that differ only in light or sensors build their canopy once
    os.makedirs(cache_dir, exist_ok=True)
    results = []
    traced = 0
    cases = exp.cases
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(cases), desc="cases", unit="case", position=0)
    try:
        for case in cases:
            path = os.path.join(cache_dir, f"{case.key}.nc")
            if os.path.exists(path):
                with xr.open_dataset(path, engine="h5netcdf") as f:
                    ds = f.load()
            else:
                ds = run(case.scene, photons=case.photons, seed=case.seed, threads=threads,
                         progress=progress, workspace=workspace)
                traced += 1
                tmp = path + ".part"
                ds.to_netcdf(tmp, engine="h5netcdf")
                os.replace(tmp, path)      # only whole results enter the cache
            results.append(ds)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    run_cases.last_traced = traced
    return results


def axis_names(axes: list[str]) -> list[str]:
    """Dimension names of sweep axes: the last part of each key path (``sun_zenith``), or the
    whole path with ``.``/``[]`` as ``_`` where last parts repeat."""
    import re
    last = [re.split(r"[.\[\]]+", a.strip("]"))[-1] for a in axes]
    if len(set(last)) == len(last):
        return last
    return [re.sub(r"[^A-Za-z0-9_]+", "_", a).strip("_") for a in axes]


AXIS_UNITS = {"sun_zenith": "degree", "sun_azimuth": "degree", "diffuse_fraction": "1", "lai": "m2 m-2",
              "height": "m", "size": "m", "cell": "m", "photons": "1", "ppfd": "umol m-2 s-1",
              "roulette_weight": "1", "max_order": "1", "reflectance": "1", "transmittance": "1"}
"""Units of the sweep axes people sweep most, by the last part of their key path."""


def axis_attrs(key_path: str) -> dict:
    """A sweep axis's attributes: its key path, a long name, and its units where known."""
    import re
    last = re.split(r"[.\[\]]+", key_path.strip("]"))[-1]
    out = {"key_path": key_path, "long_name": f"swept scene key {key_path}"}
    if last in AXIS_UNITS:
        out["units"] = AXIS_UNITS[last]
    if key_path in ("illumination.sun_zenith", "illumination.sun_azimuth"):
        out["standard_name"] = f"solar_{last[4:]}_angle"        # CF's names (azimuth clockwise from north)
    return out


def combine(exp, results: list) -> xr.Dataset:
    """One Dataset over (``variant``, sweep axes, ...) of the compared variables and their
    standard errors, with ``<var>_diff`` (variant minus reference), ``<var>_diff_stderr``
    (independent runs: the standard errors added in quadrature) and ``<var>_significant``."""
    axes = exp.axes
    variants = list(exp.variants)
    shape_pts = [len(v) for v in exp.sweep.values()]
    data = {}
    keep = []
    for v in exp.compare:
        keep += [v, f"{v}_stderr"]
    per_variant = {}
    i = 0
    for vname in variants:
        npts = int(np.prod(shape_pts)) if shape_pts else 1
        per_variant[vname] = results[i:i + npts]
        i += npts
    dims = axis_names(axes)
    for var in keep:
        arrs = []
        for vname in variants:
            items = per_variant[vname]          # sweep points in product (C) order
            one = items[0][var]
            if axes:
                arr = np.stack([r[var].values for r in items]).reshape(shape_pts + list(one.shape))
                coords = {d: (d, np.asarray(exp.coordinate(k)), axis_attrs(k)) for d, k in zip(dims, axes)}
                coords.update({d: one[d] for d in one.dims if d in one.coords})     # with their attributes
                da = xr.DataArray(arr, dims=dims + list(one.dims), coords=coords, attrs=one.attrs)
            else:
                da = one
            arrs.append(da)
        data[var] = xr.concat(arrs, dim=xr.DataArray(variants, dims="variant", name="variant"))
    ds = xr.Dataset(data)
    for var in exp.compare:
        ref = ds[var].sel(variant=exp.reference)
        rse = ds[f"{var}_stderr"].sel(variant=exp.reference)
        d = ds[var] - ref
        se = np.sqrt(ds[f"{var}_stderr"] ** 2 + rse ** 2)
        se = se.where(ds["variant"] != exp.reference, 0.0)
        same = {k: ds[var].attrs[k] for k in ("units", "comment") if k in ds[var].attrs}
        d.attrs = {**same, "long_name": f"{var} minus the reference variant {exp.reference!r}"}
        se.attrs = {**same, "long_name": f"standard error of {var}_diff (independent runs)"}
        ds[f"{var}_diff"] = d
        ds[f"{var}_diff_stderr"] = se
        ds[f"{var}_significant"] = cf.flag((np.abs(d) > SIGNIFICANCE * se) & (se > 0), "significant",
                                           f"whether {var}_diff exceeds {SIGNIFICANCE:g} standard errors")
    from .. import __version__
    first = results[0]
    ds.coords["variant"].attrs["long_name"] = "variant of the scene (leaf scattering, ...); the reference is " \
                                              f"{exp.reference!r}"
    ds.attrs.update({
        "title": f"canopyrt experiment {exp.name}",
        "experiment_source": exp.source or "",
        "reference": exp.reference,
        "canopyrt_version": __version__,
        "photons_per_case": int(exp.cases[0].photons),
        "seed": int(exp.seed),
        "significance_threshold_stderr": SIGNIFICANCE,
        "case_seeds": [int(c.seed) for c in exp.cases],
        "case_scene_sha256": [c.scene.sha256 for c in exp.cases],
        "effects_reference": first.attrs.get("effects", ""),
    })
    return cf.conform(ds)
