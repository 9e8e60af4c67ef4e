"""Result variables of the lidar passes: waveforms per pulse (the BRF's are the brf sensor's,
:mod:`canopyrt.sensors.brf`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import xarray as xr

from ..sensors.base import variable_name
from . import cf
from .dataset import block_statistics

ORDER_LABELS = ("1", "2", "3+")
HIT_LABELS = ("leaf", "wood", "ground")


def lidar_dims(index: int, name: str) -> tuple[str, str, str]:
    """``(pulse, time, band)`` dimension names of the ``index``-th lidar sensor of a scene:
    ``pulse``, ``time`` and ``laser_wavelength`` for the first, ``<name>_pulse``,
    ``<name>_time`` and ``<name>_laser_wavelength`` for the others. A lidar has its own band
    dimension, holding only the wavelengths it emits: its variables have no cells for the scene's
    other bands (which would be NaN, and as many times the memory as the scene has bands)."""
    if index == 0:
        return "pulse", "time", "laser_wavelength"
    return f"{name}_pulse", f"{name}_time", f"{name}_laser_wavelength"


class NoReturnWarning(UserWarning):
    """A lidar pulse received no energy inside its time window at some wavelength: its
    ``multiple_share`` (a ratio to that energy) is undefined and NaN."""


def _multiple_share(lay, t):
    """Share of the received energy from orders >= 2, per band, and its standard error (a
    ratio of block sums: delta method)."""
    wave = lay.view(t.blocks, "lidar/waveform")               # (blocks, order, hit, time, band)
    multi = wave[:, 1:].sum(axis=(1, 2, 3))
    tot = wave.sum(axis=(1, 2, 3))
    M, T = multi.sum(axis=0), tot.sum(axis=0)
    ok = T > 0                                       # else no energy: the share is undefined
    r = np.where(ok, M / np.where(ok, T, 1.0), np.nan)
    k = t.blocks.shape[0]
    if k < 2:
        return r, np.full_like(r, np.nan)
    dev = multi - r * tot
    return r, np.where(ok, np.sqrt(k / (k - 1) * (dev ** 2).sum(axis=0)) / np.where(ok, T, 1.0), np.nan)


def add_lidar(ds: xr.Dataset, sensor, index: int, lp, runs) -> None:
    """Add lidar sensor ``sensor`` (the ``index``-th of the scene) to ``ds`` in place.

    ``lp``: the sensor's plan; ``runs``: one :class:`~canopyrt.trace.engine.TraceTotals` per
    pulse. Waveforms are received energy per emitted energy per time bin, over (pulse, laser
    wavelength, time) (dims from :func:`lidar_dims`; the band dimension holds the lidar's own
    wavelengths only):
    ``<name>_waveform`` (convolved with the Gaussian pulse), ``<name>_waveform_delta`` (as
    traced: a delta pulse; each arrival is shared between the two bins whose centres enclose
    its time, so energy and mean time are exact), ``<name>_waveform_by_order`` (``order``: 1, 2, 3+) and
    ``<name>_waveform_by_hit`` (``hit``: what scattered last, leaf, wood or ground), each with
    ``_stderr``; per pulse ``<name>_energy`` (all received energy), ``<name>_energy_by_hit`` and
    ``<name>_energy_by_order`` (within the window), ``<name>_multiple_share``
    (its share from orders >= 2) and ``<name>_outside_window`` (energy arriving outside the
    time window, not in the waveforms); and over the whole scan (all pulses' photons pooled:
    the mean over pulses) ``<name>_scan_waveform``, ``<name>_scan_energy_by_hit`` and
    ``<name>_scan_multiple_share``. A share whose pulse received nothing inside the window is
    NaN (undefined), and said with a :class:`NoReturnWarning`.
    """
    from ..sensors.waveform import convolve_pulse
    import warnings

    lay = lp.layout
    name = sensor.name
    pd, td, bd = lidar_dims(index, name)
    pt = lp.peel
    pulses = sensor.pulse_array()
    fwhm, step = sensor.pulse_fwhm, sensor.bin

    def conv(x):   # time is the second-to-last axis of the layout's lidar view
        return convolve_pulse(x, fwhm, step, axis=-2)

    # name: (function of the tally rows -> (..., [split,] time, band), dims of one pulse, what)
    parts = {
        "waveform": (lambda v: conv(lay.view(v, "lidar/waveform").sum(axis=(-4, -3))), (td, bd),
                     "received energy per emitted energy per bin"),
        "waveform_delta": (lambda v: lay.view(v, "lidar/waveform").sum(axis=(-4, -3)), (td, bd),
                           "received energy per emitted energy per bin, delta pulse"),
        "waveform_by_order": (lambda v: conv(lay.view(v, "lidar/waveform").sum(axis=-3)), ("order", td, bd),
                              "waveform by scattering order"),
        "waveform_by_hit": (lambda v: conv(lay.view(v, "lidar/waveform").sum(axis=-4)), ("hit", td, bd),
                            "waveform by what scattered last"),
        "energy": (lambda v: lay.view(v, "lidar/waveform").sum(axis=(-4, -3, -2)) + lay.view(v, "lidar/outside"), (bd,),
                   "received energy per emitted energy"),
        "energy_by_hit": (lambda v: lay.view(v, "lidar/waveform").sum(axis=(-4, -2)), ("hit", bd),
                          "received energy per emitted energy within the window, by what scattered last"),
        "energy_by_order": (lambda v: lay.view(v, "lidar/waveform").sum(axis=(-3, -2)), ("order", bd),
                            "received energy per emitted energy within the window, by scattering order"),
        "outside_window": (lambda v: lay.view(v, "lidar/outside"), (bd,),
                           "received energy per emitted energy arriving outside the time window"),
    }
    ds.coords[td] = (td, pt.t0 + (np.arange(pt.nt) + 0.5) * step, {
        "units": "ns", "long_name": f"time since emission of lidar '{name}' (bin centre)", "bin": step})
    ds.coords[pd] = (pd, np.arange(pulses.shape[0]), {"long_name": f"pulse index of lidar '{name}'"})
    ds.coords[bd] = (bd, np.asarray(lp.wavelengths, dtype=np.float64), {
        **cf.WAVELENGTH, "long_name": f"wavelength of lidar '{name}'"})
    for j, (c, desc) in enumerate(zip("xyz", ("east", "north", "height"))):
        ds.coords[f"{name}_{c}"] = (pd, pulses[:, j], {"units": "m", "long_name": f"laser position ({desc})"})
        ds.coords[f"{name}_d{c}"] = (pd, pulses[:, 3 + j], {"units": "1", "long_name": f"beam direction, {c}"})
    ds.coords["order"] = ("order", np.array(ORDER_LABELS, dtype=object), {"long_name": "scattering order"})
    ds.coords["hit"] = ("hit", np.array(HIT_LABELS, dtype=object), {"long_name": "what scattered last"})
    base = {"pulse_fwhm": fwhm, "bin": step, "divergence": sensor.divergence, "fov": sensor.fov,
            "receiver_radius": sensor.receiver_radius, "photons_per_pulse": int(runs[0].photons),
            "detection_threshold": sensor.detection_threshold, "pulse_rate": sensor.pulse_rate,
            "note": "pulse_fwhm, bin in ns; divergence, fov in rad; receiver_radius in m; pulse_rate "
                    "in Hz; detection_threshold: of discrete returns, per strongest bin"}
    for key, (fn, dims, desc) in parts.items():
        ms = [block_statistics(t, fn) for t in runs]
        unit = {"units": "1", "comment": cf.RECEIVED + (", per time bin" if key.startswith("waveform") else "")}
        dd = (pd,) + dims
        m = np.stack([x[0] for x in ms])
        s = np.stack([x[1] for x in ms])
        var = xr.Variable(dd, m, {**base, **unit, "long_name": desc})
        err = xr.Variable(dd, s, {**unit, "long_name": f"Monte Carlo standard error of {name}_{key}"})
        front = (pd,) + tuple(d for d in dims if d in ("order", "hit"))
        ds[variable_name(name, key)] = var.transpose(*front, bd, ...)
        ds[variable_name(name, key) + "_stderr"] = err.transpose(*front, bd, ...)
    # the scan: all pulses' photons pooled (their blocks are independent), i.e. the mean over pulses
    pool = replace(runs[0], blocks=sum(t.blocks for t in runs), sizes=sum(t.sizes for t in runs),
                   photons=sum(t.photons for t in runs))
    for key in ("waveform", "energy_by_hit", "multiple_share"):
        if key == "multiple_share":
            m, s = _multiple_share(lay, pool)
            dims, desc, unit = (bd,), "share of the received energy from orders >= 2", {"units": "1"}
        else:
            fn, dims, desc = parts[key]
            m, s = block_statistics(pool, fn)
            unit = {"units": "1", "comment": cf.RECEIVED + (", per time bin" if key == "waveform" else "")}
        front = tuple(d for d in dims if d in ("order", "hit"))
        var = xr.Variable(dims, m, {**base, **unit, "long_name": f"mean over the scan's pulses: {desc}"})
        err = xr.Variable(dims, s, {**unit, "long_name": f"Monte Carlo standard error of {name}_scan_{key}"})
        ds[variable_name(name, f"scan_{key}")] = var.transpose(*front, bd, ...)
        ds[variable_name(name, f"scan_{key}") + "_stderr"] = err.transpose(*front, bd, ...)
    sh = [_multiple_share(lay, t) for t in runs]
    share = np.stack([x[0] for x in sh])
    empty = np.isnan(share)
    note = "NaN where the pulse received no energy inside the time window (the share is undefined)"
    ds[variable_name(name, "multiple_share")] = ((pd, bd), share, {
        "units": "1", "long_name": "share of the received energy from scattering orders >= 2", "comment": note})
    ds[variable_name(name, "multiple_share") + "_stderr"] = ((pd, bd), np.stack([x[1] for x in sh]), {
        "units": "1", "long_name": "Monte Carlo standard error (delta method over the photon blocks)"})
    ds[variable_name(name, "scan_multiple_share")].attrs["comment"] = note
    if empty.any():
        n = int(empty.any(axis=1).sum())
        warnings.warn(f"lidar '{name}': {n:,} of {share.shape[0]:,} pulses received no energy inside the "
                      f"time window at {', '.join(f'{w:g}' for w in np.asarray(lp.wavelengths)[empty.any(axis=0)])} "
                      "nm, so their multiple_share is NaN (undefined); if light should return, check the "
                      "sensor's window, its fov and where the beam points",
                      NoReturnWarning, stacklevel=2)
