"""Synthetic goniometer measurements on the GRIT-T pattern of Roth et al. (2021).

The pattern: source zeniths 0, 15, 30, 45 deg (source on the front side at azimuth 0); per
source, view zeniths 15, 30, 45, 60 deg at azimuths 0, 30, ..., 330 deg plus the nadir view
(``theta_o = 0``, stored with ``phi_o = 0``) once: 49 views per source, 196 in all. Geometry and
dataset layout as in :mod:`canopyrt.fit.measurements`.

Noise model: multiplicative Gaussian, ``value = clean * (1 + e / SNR(lambda))`` with ``e ~ N(0,
1)`` independent per view and wavelength, so ``SNR = signal / noise standard deviation``. The
paper's levels (Sec. III: SNR below 10 under 450 nm and above 2000 nm, above 500 in between) are
:func:`paper_snr`. Values are not clipped: at very low SNR a value can come out negative, as a
real measurement can.
"""

from __future__ import annotations

import re

import numpy as np
import xarray as xr

from ..bsdf import DualMicrofacetBTDF, MicrofacetBRDF
from .measurements import make_dataset, view_directions

SOURCE_ZENITHS = (0.0, 15.0, 30.0, 45.0)
VIEW_ZENITHS = (15.0, 30.0, 45.0, 60.0)
VIEW_AZIMUTHS = tuple(float(a) for a in range(0, 360, 30))

MODEL_PARAMS = {
    "btdf": ("kL", "n", "alpha", "alpha2", "beta"),
    "brdf": ("kd", "ks", "n", "alpha"),
}
VARIED = {"btdf": ("kL", "beta"), "brdf": ("kd", "ks")}
_BOUNDED = ("kL", "kd", "ks")  # coefficients that must stay <= 1 after the leaf scaling

# the paper_snr curve: plateau, the steps just outside it, and the tails
SNR_PLATEAU = 500.0
SNR_BAND = (450.0, 2000.0)  # nm, SNR = 500 inside (both ends included)
SNR_EDGE = 10.0  # SNR reached TRANSITION_NM outside the band
TRANSITION_NM = 10.0
SNR_TAIL = {350.0: 5.0, 2500.0: 5.0}
SNR_MIN = 1.0


def _cos_step(x):
    """0 at x <= 0, 1 at x >= 1, cosine in between (continuous slope at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def paper_snr(wavelength):
    """Signal-to-noise ratio (signal / noise std) of the GRIT-T measurements vs wavelength (nm).

    Built to follow Roth et al. (2021), Sec. III ("SNRs less than 10 for wavelengths below 450 nm
    and above 2000 nm, while the remaining spectrum exhibited SNRs greater than 500"):

    * 450 <= lambda <= 2000 nm: 500;
    * 440-450 nm and 2000-2010 nm: ``log(SNR)`` falls from log(500) to log(10) along a half cosine
      (slope continuous at the plateau), the paper's SNR being a 10-nm sliding-window figure;
    * below 440 nm: log-linear from 10 at 440 nm to 5 at 350 nm; above 2010 nm: log-linear from
      10 at 2010 nm to 5 at 2500 nm; extrapolated the same way beyond, never below 1.
    """
    wl = np.asarray(wavelength, dtype=np.float64)
    lo, hi = SNR_BAND
    lp, le = np.log(SNR_PLATEAU), np.log(SNR_EDGE)
    out = np.full(wl.shape, lp)
    # short-wave side
    a = lo - TRANSITION_NM
    m = wl < lo
    out = np.where(m & (wl >= a), lp - (lp - le) * _cos_step((lo - wl) / TRANSITION_NM), out)
    slope = (le - np.log(SNR_TAIL[350.0])) / (a - 350.0)
    out = np.where(wl < a, le - slope * (a - wl), out)
    # long-wave side
    b = hi + TRANSITION_NM
    m = wl > hi
    out = np.where(m & (wl <= b), lp - (lp - le) * _cos_step((wl - hi) / TRANSITION_NM), out)
    slope = (le - np.log(SNR_TAIL[2500.0])) / (2500.0 - b)
    out = np.where(wl > b, le - slope * (wl - b), out)
    snr = np.where((wl >= lo) & (wl <= hi), SNR_PLATEAU, np.maximum(np.exp(out), SNR_MIN))
    return float(snr) if snr.ndim == 0 else snr


def grit_t_pattern(source_zeniths=SOURCE_ZENITHS):
    """Per-view angles ``(theta_i, theta_o, phi_o)`` (degrees) of the GRIT-T pattern, ordered by
    ``(theta_i, theta_o, phi_o)``: per source zenith the nadir view first, then the 48 views on
    the 15-60 deg zenith rings at 30-deg azimuth steps."""
    ti, to, po = [], [], []
    for s in source_zeniths:
        ti.append(float(s))
        to.append(0.0)
        po.append(0.0)
        for z in VIEW_ZENITHS:
            for a in VIEW_AZIMUTHS:
                ti.append(float(s))
                to.append(z)
                po.append(a)
    return np.array(ti), np.array(to), np.array(po)


def _param_spectra(params, model, wavelengths, side):
    """Parameter arrays over the wavelengths, and the wavelengths (nm)."""
    names = MODEL_PARAMS[model]
    if isinstance(params, xr.Dataset):
        found = {}
        for p in names:
            for key in (p, f"{side}_{p}"):
                if key in params:
                    found[p] = params[key]
                    break
        missing = [p for p in names if p not in found]
        if missing:
            alt = " or ".join(f"{side}_{p}" for p in missing)
            raise ValueError(
                f"the parameter dataset lacks {missing} (also looked for {alt}); a {model} needs "
                f"{list(names)} over 'wavelength'")
        for p, da in found.items():
            extra = [d for d in da.dims if d != "wavelength"]
            if extra:
                raise ValueError(
                    f"parameter {p!r} has the extra dims {extra}: select one, e.g. "
                    f"params.sel({extra[0]}=...)")
        wl_ds = None
        if any("wavelength" in da.dims for da in found.values()):
            wl_ds = np.asarray(params["wavelength"].values, dtype=np.float64)
        if wavelengths is None:
            if wl_ds is None:
                raise ValueError("the parameters have no wavelength axis: give wavelengths=")
            wavelengths = wl_ds
        wavelengths = _check_wavelengths(wavelengths)
        out = {}
        for p, da in found.items():
            if "wavelength" in da.dims:
                if (wavelengths.min() < wl_ds.min()) or (wavelengths.max() > wl_ds.max()):
                    raise ValueError(
                        f"wavelengths {wavelengths.min()}-{wavelengths.max()} nm reach outside the "
                        f"parameter spectra ({wl_ds.min()}-{wl_ds.max()} nm)")
                vals = np.interp(wavelengths, wl_ds, np.asarray(da.values, dtype=np.float64))
            else:
                vals = np.full(wavelengths.shape, float(da.values))
            out[p] = vals
        return out, wavelengths
    if not isinstance(params, dict):
        raise TypeError("params must be a dict of name -> scalar or array over wavelengths, or "
                        f"an xarray.Dataset, not {type(params).__name__}")
    missing = [p for p in names if p not in params]
    unknown = [p for p in params if p not in names]
    if missing or unknown:
        raise ValueError(f"a {model} needs the parameters {list(names)}; missing {missing}"
                         + (f", unknown {unknown}" if unknown else ""))
    arrays = {p: np.asarray(params[p], dtype=np.float64) for p in names}
    sized = {p: a.size for p, a in arrays.items() if a.ndim > 0}
    if wavelengths is None:
        if sized:
            raise ValueError(f"parameters {sorted(sized)} are arrays: give the wavelengths (nm) "
                             "they belong to with wavelengths=")
        wavelengths = np.arange(350.0, 2501.0, 1.0)
    wavelengths = _check_wavelengths(wavelengths)
    out = {}
    for p, a in arrays.items():
        if a.ndim == 0:
            out[p] = np.full(wavelengths.shape, float(a))
        elif a.ndim == 1 and a.size == wavelengths.size:
            out[p] = a.copy()
        else:
            raise ValueError(f"parameter {p!r} has shape {a.shape}; give a scalar or one value "
                             f"per wavelength ({wavelengths.size})")
    return out, wavelengths


def _check_wavelengths(wavelengths):
    wl = np.atleast_1d(np.asarray(wavelengths, dtype=np.float64))
    if wl.ndim != 1 or wl.size == 0:
        raise ValueError("wavelengths must be a non-empty 1-D array (nm)")
    if not np.all(np.isfinite(wl)) or np.any(wl <= 0):
        raise ValueError("wavelengths must be positive finite numbers (nm)")
    if np.any(np.diff(wl) <= 0):
        raise ValueError("wavelengths must be strictly ascending (nm)")
    return wl


def _snr(noise, wavelengths):
    if noise is None:
        return np.full(wavelengths.shape, np.inf), "none"
    if isinstance(noise, str):
        if noise != "paper":
            raise ValueError(f"noise must be None, 'paper' or an SNR number, not {noise!r}")
        return paper_snr(wavelengths), "paper"
    snr = np.asarray(noise, dtype=np.float64)
    if snr.ndim == 0:
        snr = np.full(wavelengths.shape, float(snr))
    elif snr.shape != wavelengths.shape:
        raise ValueError(f"noise as an array needs one SNR per wavelength ({wavelengths.size}), "
                         f"got shape {snr.shape}")
    if not np.all(snr > 0):
        raise ValueError("the SNR (noise=) must be > 0 (use noise=None for noise-free data)")
    return snr, "snr"


def synthetic_goniometer(params, model="btdf", wavelengths=None, noise="paper",
                         leaf_variation=0.0, sample="synthetic", seed=0, side="front"):
    """Measurements (a measurement dataset, as :func:`read_measurements` returns) generated from parameter spectra on the GRIT-T pattern.

    ``params``: dict of parameter name -> scalar or array over ``wavelengths``, or an
    :class:`xarray.Dataset` with those variables over ``wavelength`` (fit results of :func:`fit_btdf`, or
    a shipped leaf set of :mod:`canopyrt.leaves`; for a BRDF the names ``<side>_kd`` etc. are accepted),
    interpolated linearly to ``wavelengths`` if those are given. ``model``: ``"btdf"``
    (:class:`~canopyrt.bsdf.DualMicrofacetBTDF`: kL, n, alpha, alpha2, beta; values are BCTF =
    pi * eval) or ``"brdf"`` (:class:`~canopyrt.bsdf.MicrofacetBRDF`: kd, ks, n, alpha; BCRF).
    Parameters are checked against their ranges but not for energy conservation (the models'
    ``check=False``): the fit bounds admit sets whose albedo exceeds 1, and so may the data.
    ``wavelengths``: nm, ascending; default the dataset's, or 350-2500 nm at 1 nm for scalars.
    ``noise``: ``None`` (noise-free), ``"paper"`` (:func:`paper_snr`), or an SNR (number, or one
    per wavelength); see the module docstring. ``leaf_variation``: relative standard deviation of
    a random factor ``1 + leaf_variation * N(0, 1)`` (clipped at 0) applied to kL and beta (BTDF)
    or kd and ks (BRDF), drawn independently per parameter once per source angle (a new leaf per
    source angle, as in the paper); kL, kd, ks are then capped at 1. ``seed``: of the numpy
    random generator; the leaf factors are drawn before the noise, so the noise realization does
    not depend on ``leaf_variation``.

    The result carries, as coordinates over ``wavelength``, ``snr`` (inf when noise-free) and
    ``true_<p>`` (the parameters used, before leaf variation); attributes record ``model``,
    ``noise``, ``seed``, ``leaf_variation`` and the factors drawn, ``leaf_scale_<p>`` (one per
    source angle, in the order of ``source_zeniths``).
    """
    if model not in MODEL_PARAMS:
        raise ValueError(f"model must be 'btdf' or 'brdf', not {model!r}")
    if side not in ("front", "back"):
        raise ValueError(f"side must be 'front' or 'back', not {side!r}")
    leaf_variation = float(leaf_variation)
    if not (np.isfinite(leaf_variation) and leaf_variation >= 0):
        raise ValueError(f"leaf_variation must be >= 0 (relative std), not {leaf_variation}")
    spectra, wl = _param_spectra(params, model, wavelengths, side)
    snr, noise_kind = _snr(noise, wl)
    cls = DualMicrofacetBTDF if model == "btdf" else MicrofacetBRDF
    quantity = "bctf" if model == "btdf" else "bcrf"
    try:
        # ranges only: Table II's bounds admit sets that transmit more than all the light
        # (kL = 0.5 beside a clear lobe), and the fitting tests need data at those corners
        cls(**spectra, check=False)
    except ValueError as err:
        msg = re.sub(r"in band (\d+)", lambda m: f"at {wl[int(m.group(1))]:g} nm", str(err))
        raise ValueError(f"{msg}: correct the {model} parameters there") from None

    rng = np.random.default_rng(seed)
    varied = VARIED[model]
    scales = {p: np.maximum(1.0 + leaf_variation * rng.standard_normal(len(SOURCE_ZENITHS)), 0.0)
              for p in varied}
    ti, to, po = grit_t_pattern()
    wi, wo = view_directions(ti, to, po, quantity)
    values = np.empty((ti.size, wl.size))
    for k, s in enumerate(SOURCE_ZENITHS):
        sel = ti == s
        par = dict(spectra)
        if leaf_variation > 0:
            for p in varied:
                par[p] = spectra[p] * scales[p][k]
                if p in _BOUNDED:
                    par[p] = np.minimum(par[p], 1.0)
        values[sel] = np.pi * cls(**par, check=False).eval(wi[sel], wo[sel])
    if noise_kind != "none":
        values = values * (1.0 + rng.standard_normal(values.shape) / snr[None, :])

    attrs = {
        "model": model,
        "noise": noise_kind if noise_kind != "snr" else (
            f"snr={float(snr[0]):g}" if np.all(snr == snr[0]) else "snr=per-wavelength"),
        "seed": int(seed),
        "leaf_variation": leaf_variation,
        "source_zeniths": np.array(SOURCE_ZENITHS),
        "pattern": "GRIT-T: source zeniths 0,15,30,45 deg; views nadir + zeniths 15-60 deg "
                   "x azimuths 0-330 deg (30 deg steps)",
    }
    for p in varied:
        attrs[f"leaf_scale_{p}"] = scales[p] if leaf_variation > 0 else np.ones(len(SOURCE_ZENITHS))
    ds = make_dataset(np.full(ti.size, str(sample)), ti, to, po, wl, values, quantity,
                      "synthetic", attrs)
    ds.coords["snr"] = ("wavelength", snr, {
        "units": "1", "long_name": "signal-to-noise ratio (signal / noise std) used"})
    for p, v in spectra.items():
        ds.coords[f"true_{p}"] = ("wavelength", v, {"long_name": f"true {p} (no leaf variation)"})
    return ds
