"""How accurate an output is, as one number: its relative standard error.

Invariant: an output's accuracy is the relative standard error of its mean, ``stderr / |mean|``:
of a scalar, per band, the worst band; of a map, profile, set of views or waveform, the root mean
square over its cells (or bins, views, pulses) per band, then the worst band. Cells whose
``|mean|`` is below :data:`SIGNAL_FLOOR` of the largest in their band are left out (the tail of a
waveform, the shadowless corner of a map: their relative error is large and says nothing of the
signal). Monte Carlo standard errors fall as ``1 / sqrt(photons)``, so an output of relative
error ``e`` after ``n`` photons needs ``n (e / target)^2`` photons for ``target``.
"""

from __future__ import annotations

import math

import numpy as np

SIGNAL_FLOOR = 0.01
"""Cells below this fraction of their band's largest ``|mean|`` are not counted."""

BAND_DIMS = ("wavelength",)
"""The band dimension of scene-wide and sensor outputs; a lidar's ends with ``laser_wavelength``."""


def _band_dim(da):
    return next((d for d in da.dims if d in BAND_DIMS or str(d).endswith("laser_wavelength")), None)


def outputs(ds) -> list[str]:
    """The outputs of a result: every variable with a standard error beside it, except
    ``truncated`` (light a limit stopped: zero unless a limit was set)."""
    return [str(v) for v in ds.data_vars
            if not str(v).endswith("_stderr") and f"{v}_stderr" in ds and str(v) != "truncated"]


def relative_error(ds, name: str, floor: float = SIGNAL_FLOOR) -> float:
    """The relative standard error of output ``name`` of ``ds`` (module docstring); NaN when
    it has no cell with a signal (all zero or NaN)."""
    da, se = ds[name], ds[f"{name}_stderr"]
    band = _band_dim(da)
    m = np.abs(np.asarray(da.transpose(band, ...).values if band else da.values[None, ...], dtype=np.float64))
    s = np.asarray(se.transpose(band, ...).values if band else se.values[None, ...], dtype=np.float64)
    worst = math.nan
    for mb, sb in zip(m.reshape(m.shape[0], -1), s.reshape(s.shape[0], -1)):
        ok = np.isfinite(mb) & np.isfinite(sb)
        if not ok.any() or not np.max(mb[ok]) > 0.0:
            continue
        keep = ok & (mb > floor * np.max(mb[ok]))
        rms = float(np.sqrt(np.mean((sb[keep] / mb[keep]) ** 2)))
        worst = rms if math.isnan(worst) else max(worst, rms)
    return worst


def photons_for(error: float, photons: int, target: float) -> float:
    """Photons that bring an output of relative error ``error`` after ``photons`` photons to
    ``target`` (``inf`` for an output without signal)."""
    if not target > 0.0:
        raise ValueError(f"a target relative error must be > 0, got {target}")
    if not math.isfinite(error):
        return math.inf
    return photons * (error / target) ** 2
