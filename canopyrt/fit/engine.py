"""The per-wavelength Levenberg-Marquardt engine behind :func:`~canopyrt.fit.fit_btdf` and
:func:`~canopyrt.fit.fit_brdf` (Roth et al. 2021, Sec. V).

For every wavelength, all views of one sample (every source and view angle) are fitted at once,
minimizing the paper's eq. 31, ``X^2 = sum (measured - modelled)^2`` over the views measured at
that wavelength (NaN views are skipped), with lmfit's ``leastsq`` (MINPACK Levenberg-Marquardt;
bounds through lmfit's sine transform). The model values and the Jacobian come from the numba
kernels of :mod:`canopyrt.fit.kernels`; lmfit is given the Jacobian (``Dfun``), so a fit costs
a few milliseconds.

Processing steps, in this order:

1. **Smoothing** (``smooth_nm > 0``): a moving average along wavelength per view, over all samples
   whose wavelength lies within ``+-smooth_nm/2`` of the centre (11 samples for ``smooth_nm=10``
   at 1-nm spacing; fewer at the ends of the data, none across a view's missing values, which stay
   missing). It is applied to the whole measured range *before* the fitted wavelengths are
   selected, so the first and last fitted wavelengths are smoothed with their neighbours.
2. **Outlier removal** (``remove_outliers=True``): per wavelength and source angle, the views whose
   value is below ``Q1 - 1.5 IQR`` of that source angle's values are dropped (set to NaN). The
   paper removed "outliers in the data below the 25th percentile interquartile range": low values
   of the measured data (a view whose field of view was not filled), not residuals. The high side
   is *not* tested: the specular peak is a genuine, and the most informative, high tail.
   Limitation of the rule: a strong specular peak widens the IQR of a source angle's values until
   the fence falls below zero (e.g. nadir source, peak/diffuse ratio ~50), and then no drop-out
   is caught there; it is effective for fairly diffuse samples and oblique sources.
3. **Fit** per wavelength from the initial values (Table II defaults for the BTDF), then the
   **multi-regression stability procedure** (``stability=True``): iterating over wavelengths in
   ascending order, when ``|n - n_previous| > stability_threshold`` (``n_previous``: the final
   ``n`` of the previous wavelength), the fit is restarted from the midpoint between the previous
   wavelength's parameters and the current ones, up to ``MAX_RESTARTS = 3`` times, stopping as
   soon as ``n`` is within the threshold. The result kept is that of the **last** restart: the
   procedure aims for consistent spectra (paper: "seeks input parameters that result in
   consistent results across wavelengths"), and along the long, flat valleys of the
   strongly correlated parameters (``kL``-``n``, ``n``-``beta``, Table IV) the restarts reach
   nearly equal ``X^2`` at parameters closer to the neighbours'; keeping the lowest ``X^2``
   would pick among those by noise. A restart whose fit raises or returns non-finite parameters
   is not kept. The default threshold 0.1 is about a tenth of ``n``'s Table II range above 1
   and several times the standard error of ``n`` at the paper's SNR > 500.
   Before that, a fit that ends on a bound (below) is tried once more from the previous
   wavelength's parameters, and the lower ``X^2`` is kept (with or without ``stability``): from
   the common start lmfit's bound transform can bend the path into a corner (one roughness at
   its lower bound, the other at its upper, seen on noise-free anisotropic leaves once ``n`` may
   reach 10) while the neighbour's answer lies in the right valley.
4. **Outputs** per wavelength (the fit-result dataset): the parameters; their standard errors
   (``sqrt`` of the diagonal of lmfit's covariance, scaled by the reduced chi-square; NaN when
   lmfit cannot estimate it); these assume the same noise on every view, as eq. 31 does: with
   noise proportional to the signal (a constant SNR) the few views of the specular peak
   dominate ``X^2`` and the actual scatter of ``n`` and ``alpha`` is larger than the standard
   error (about 2x for a moderately peaked leaf, up to ~8x for a peak 50x the diffuse level at
   SNR 500, in this project's tests); the correlation matrix (NaN when unavailable); ``nrmse`` = RMSE /
   mean measured value over all fitted views and ``nrmse_by_source`` per source angle (NaN when
   the mean is not positive or no view is left); ``rmse`` (absolute) and ``nrmse_sample`` = RMSE /
   the sample's mean measured value over all its fitted wavelengths and views, one scale per
   sample, so that it stays finite and small where the signal vanishes (a detector's last
   nanometres, where ``nrmse`` divides by a mean near 0 and explodes); ``restarts`` (extra
   fits: the stability restarts, and the retry of a fit that ended on a bound from the
   neighbouring wavelength's answer, kept if its chi-square is lower); ``nfev`` (residual
   evaluations of all fits at that wavelength, as lmfit counts them: each Jacobian,
   three model evaluations, is not counted); ``success``: the fit converged (MINPACK ``ier``
   1-4, finite parameters); ``at_bound``, its own flag: a fitted parameter lies within
   ``PIN_RTOL`` (0.1 %) of the bound range from a bound (pinned: the data would have it
   elsewhere, and its standard error means nothing). A fit is usable where it converged and is
   not at a bound. Fits that fail (singular Jacobian, too few views, a tiny or negative signal at
   absorbing wavelengths) finish and are flagged ``success=False``; nothing raises.
5. **Fixed parameters** (``fixed={name: value}``): held at the value given at every wavelength
   (lmfit ``vary=False``); the others are fitted. Their standard error is 0 and their
   correlations NaN; they are never at a bound. Fix what the views cannot identify (one source
   zenith per leaf cannot separate a BRDF's ``n`` from ``ks``). A model may **hold** parameters
   by default (``ModelSpec.held``: the BRDF holds ``ks = 1``), fixed in the same way unless the
   caller names them in ``free=``, ``fixed=`` or ``tie=``; the result's ``held`` attribute lists
   them.
6. **Views near the source** (``exclude_near_source=deg``, reflectance only): views whose
   direction lies within ``deg`` of the source's direction are left out of every fit (NaN). There
   the goniometer's own detector and arm shade the spot they look at: on the PROSPECULAR leaves
   the views within ~15 deg of the source read darker than the fitted leaf, 3-5 % in the median
   outside the water bands (``experiments/real_leaf_fits/residuals.py``). The result's
   ``views_excluded`` counts them per sample.
7. **Tilt** (``tilt=True``): each sample's tilt is fitted first (:mod:`canopyrt.fit.tilt`) and
   the sample's views and values (smoothed, outliers removed) are turned into the leaf's frame
   before they are fitted (and before a tie's profile search).
8. **Fold** (``fold=True``, reflectance only): then each sample's fold is fitted about that tilt
   (:mod:`canopyrt.fit.fold`), and the views become the two halves' (``dirs`` of 14 columns:
   each half's directions and weight, which the BCRF kernels sum), on the values rescaled as for
   the tilt alone; at no fold the fit is the tilt's.

Parallel runs: the wavelengths are split into ``workers`` contiguous chunks, each processed
sequentially by its own chain of tasks (blocks of ``BLOCK`` wavelengths, each block started
from the last parameters of the one before) in a :class:`concurrent.futures.ProcessPoolExecutor`.
On Linux the processes are forked (the kernels are compiled in the parent first; the workers run
only serial numba code and MINPACK, never a numba threading layer, so forking is safe even after
the parent used parallel numba code); elsewhere the platform's default start method is used
(``spawn``: the kernels load from numba's on-disk cache, and a calling script needs the usual
``if __name__ == "__main__":`` guard). The stability procedure runs within each chain; at a
chunk seam the chain restarts, primed by ``SEAM_OVERLAP`` wavelengths before the seam that are
fitted again and discarded, so the first wavelength of a chunk is compared with a neighbour as
in a sequential run (results can differ from a one-worker run only through the chains' different
histories). ``workers=1`` runs in-process.
"""

from __future__ import annotations

import concurrent.futures as cf
import datetime as _dt
import math
import multiprocessing
import os
import sys
import warnings
from dataclasses import dataclass

import lmfit
import numpy as np
import xarray as xr

from . import kernels as K

MAX_RESTARTS = 3
"""Restarts of the stability procedure per wavelength (the paper's three iterations)."""
PIN_RTOL = 1e-3
"""A parameter within this fraction of ``upper - lower`` from a bound counts as pinned."""
START_RTOL = 1e-3
"""Starting values are moved at least this fraction of ``upper - lower`` inside the bounds: a
parameter started exactly on a bound cannot move under lmfit's sine bounds transform."""
MAX_NFEV = 400
"""Residual evaluations allowed per fit (lmfit ``max_nfev``); a fit that needs more fails."""
BLOCK = 16
"""Wavelengths per task sent to a worker process (progress-bar granularity)."""
SEAM_OVERLAP = 6
"""Wavelengths fitted before a chunk seam (and discarded) to prime the stability chain."""
MIN_CHUNK = 24
"""With ``workers=None``, at most one worker per this many wavelengths."""
IQR_FACTOR = 1.5
"""Outlier fence: values below ``Q1 - IQR_FACTOR * (Q3 - Q1)`` are dropped."""


@dataclass(frozen=True)
class ModelSpec:
    """What the engine needs to know about a model."""

    model: str  # "btdf" | "brdf" | "brdf-aniso" | "brdf-ext" | "brdf-aniso-ext"
    quantity: str  # "bctf" | "bcrf"
    params: tuple
    init: dict
    lower: dict
    upper: dict
    long_names: dict
    stability_param: str = "n"
    held: tuple = ()
    """``((name, value), ...)``: parameters held at a value unless the caller frees them
    (``free=``, ``tie=`` or ``fixed=`` naming them): the model's own choice for what one source
    zenith cannot identify."""
    log_scale: tuple = ()
    """Parameters whose bounds span decades (positive lower bound): a tie's search runs over
    their logarithm, and "on a bound" is judged on that scale (:func:`log_scaled`)."""


BTDF = ModelSpec(
    model="btdf", quantity="bctf", params=K.BTDF_PARAMS,
    init={"kL": 0.3, "n": 1.5, "alpha": 1.0, "alpha2": 0.4, "beta": 1.0},
    lower={"kL": 0.003, "n": 1.0, "alpha": 0.2, "alpha2": 0.2, "beta": 0.001},
    upper={"kL": 0.6, "n": 2.5, "alpha": 3.0, "alpha2": 0.8, "beta": 4.0},
    long_names={"kL": "Lambertian transmittance coefficient", "n": "refractive index",
                "alpha": "GGX roughness of the rough face",
                "alpha2": "weight of the slab rough on the front face",
                "beta": "optical depth of the Beer attenuation"},
)
"""Dual-microfacet BTDF, initial values and bounds of the paper's Table II."""

BRDF = ModelSpec(
    model="brdf", quantity="bcrf", params=K.BRDF_PARAMS,
    init={"kd": 0.05, "ks": 0.3, "n": 1.5, "alpha": 0.3},
    lower={"kd": 0.0, "ks": 0.0, "n": 1.0, "alpha": 0.02},
    upper={"kd": 0.6, "ks": 1.0, "n": 10.0, "alpha": 1.0},
    long_names={"kd": "diffuse (Lambertian) reflectance", "ks": "specular scale",
                "n": "surface refractive index (Fresnel)", "alpha": "GGX roughness"},
    held=(("ks", 1.0),),
)
"""Lambertian + GGX BRDF; defaults documented in :func:`canopyrt.fit.fit_brdf`."""

BRDF_ANISO = ModelSpec(
    model="brdf-aniso", quantity="bcrf", params=K.BRDF_ANISO_PARAMS,
    init={**BRDF.init, "alpha_y": BRDF.init["alpha"]},
    lower={**BRDF.lower, "alpha_y": BRDF.lower["alpha"]},
    upper={**BRDF.upper, "alpha_y": BRDF.upper["alpha"]},
    long_names={**BRDF.long_names, "alpha": "GGX roughness along the principal plane (x)",
                "alpha_y": "GGX roughness across the principal plane (y)"},
    held=BRDF.held,
)
"""Lambertian + anisotropic GGX BRDF: :data:`BRDF` with a roughness along the goniometer's
principal plane (``alpha``, the frame's ``x`` axis, ``phi_o = 0/180``) and one across it
(``alpha_y``); the leaf's axis is taken to lie in the principal plane."""

MASKING_MAX = 1000.0
"""Upper bound of the fitted ``masking`` (a multiple of the lobe's roughness), the bsdf library's
own limit: on measured leaves whose glint fades fast toward grazing views the fit settles near
100-200 (``experiments/real_leaf_fits/``), where ``G2`` is nearly
``2 / (masking alpha (tan theta_i + tan theta_o))`` and ``n`` restores the lobe's size."""

_LOBES = dict(
    init={"sigma": 0.0, "alpha_b": 0.6, "w_b": 0.0, "masking": 1.0},
    lower={"sigma": 0.0, "alpha_b": 0.02, "w_b": 0.0, "masking": 1.0},
    upper={"sigma": 1.5, "alpha_b": 1.0, "w_b": 1.0, "masking": MASKING_MAX},
    long_names={"sigma": "Oren-Nayar roughness of the diffuse base (rad)",
                "alpha_b": "GGX roughness of the second lobe",
                "w_b": "share of the specular term in the second lobe",
                "masking": "masking roughness of the lobes, a multiple of their own"},
    held=(("sigma", 0.0), ("alpha_b", 0.6), ("w_b", 0.0), ("masking", 1.0)),
)
"""The extension's parameters: start, bounds (sigma up to 1.5 rad, beyond which Oren and Nayar's
A and B barely change; masking from 1, the lobe's own surface, to :data:`MASKING_MAX`) and holds
(the neutral values: a Lambertian base, no second lobe, the lobe's own masking)."""


def _extended(spec, model):
    return ModelSpec(
        model=model, quantity="bcrf", params=spec.params + K.BRDF_LOBE_PARAMS,
        init={**spec.init, **_LOBES["init"]}, lower={**spec.lower, **_LOBES["lower"]},
        upper={**spec.upper, **_LOBES["upper"]}, long_names={**spec.long_names, **_LOBES["long_names"]},
        held=spec.held + _LOBES["held"], log_scale=("masking",))


BRDF_EXT = _extended(BRDF, "brdf-ext")
""":data:`BRDF` extended by an Oren-Nayar base (``sigma``) and a second isotropic lobe
(``alpha_b``, ``w_b``) and a masking roughness (``masking``), all four held at their neutral values
unless freed, tied or fixed."""
BRDF_ANISO_EXT = _extended(BRDF_ANISO, "brdf-aniso-ext")
""":data:`BRDF_ANISO` extended as :data:`BRDF_EXT`."""

SPECS = {"btdf": BTDF, "brdf": BRDF, "brdf-aniso": BRDF_ANISO, "brdf-ext": BRDF_EXT,
         "brdf-aniso-ext": BRDF_ANISO_EXT}
_KERNELS = {name: ((K.bctf_residual, K.bctf_jacobian) if spec.quantity == "bctf" else
                   (K.bcrf_residual, K.bcrf_jacobian)) for name, spec in SPECS.items()}
"""Residual and Jacobian kernels per model: one pair per measured quantity (the BCRF kernels
tell the layouts apart by the parameter vector's length)."""


# --------------------------------------------------------------------------------- preprocessing


def moving_average(values, wavelengths, width_nm):
    """Moving average along the last axis (wavelength, nm) of ``values``, NaN-aware.

    Each output is the mean of the finite inputs whose wavelength lies within ``+-width_nm / 2``
    of its own (inclusive); NaN inputs stay NaN and do not contribute. Works for any (ascending)
    wavelength spacing. ``width_nm <= 0`` returns a copy.
    """
    v = np.array(values, dtype=np.float64)
    if width_nm is None or width_nm <= 0 or v.shape[-1] < 2:
        return v
    wl = np.asarray(wavelengths, dtype=np.float64)
    half = 0.5 * float(width_nm) * (1.0 + 1e-9) + 1e-9
    lo = np.searchsorted(wl, wl - half, side="left")
    hi = np.searchsorted(wl, wl + half, side="right")
    ok = np.isfinite(v)
    z = np.where(ok, v, 0.0)
    shape = v.shape[:-1] + (1,)
    cs = np.concatenate([np.zeros(shape), np.cumsum(z, axis=-1)], axis=-1)
    cn = np.concatenate([np.zeros(shape), np.cumsum(ok, axis=-1)], axis=-1)
    s = cs[..., hi] - cs[..., lo]
    c = cn[..., hi] - cn[..., lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = s / c
    out[~ok] = np.nan
    return out


def low_outliers(values, groups, factor=IQR_FACTOR):
    """Boolean mask (same shape as ``values``, (view, wavelength)) of low outliers.

    Per wavelength and per group of views (``groups``: one label per view, e.g. the source
    zenith), a finite value is an outlier when it is below ``Q1 - factor * (Q3 - Q1)`` of the
    group's finite values at that wavelength (groups with fewer than 4 values are left alone).
    """
    v = np.asarray(values, dtype=np.float64)
    g = np.asarray(groups)
    mask = np.zeros(v.shape, dtype=bool)
    for label in np.unique(g):
        sel = g == label
        sub = v[sel]
        count = np.isfinite(sub).sum(axis=0)
        if not np.any(count >= 4):
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            q1, q3 = np.nanpercentile(sub, [25.0, 75.0], axis=0)
        fence = q1 - factor * (q3 - q1)
        out = (sub < fence[None, :]) & (count >= 4)[None, :]
        mask[sel] = out
    return mask


# --------------------------------------------------------------------------------- one fit


class _Fitter:
    """Fits one model to one wavelength's views; holds the geometry and bounds (picklable data)."""

    def __init__(self, model, dirs, source_index, n_sources, lower, upper, free=None):
        self.spec = SPECS[model]
        self.names = self.spec.params
        self.np = len(self.names)
        self.free = np.ones(self.np, dtype=bool) if free is None else np.asarray(free, dtype=bool)
        self.nfree = int(self.free.sum())
        # a free second lobe makes the least squares multimodal (see _fit_wavelength)
        self.two_lobes = any(self.free[j] for j, k in enumerate(self.names) if k in ("alpha_b", "w_b"))
        self.held = None       # values of the fixed parameters at the wavelength being fitted
        self.residual_kernel, self.jacobian_kernel = _KERNELS[model]
        self.dirs = np.ascontiguousarray(dirs, dtype=np.float64)
        self.source_index = np.asarray(source_index, dtype=np.int64)
        self.n_sources = int(n_sources)
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        span = self.upper - self.lower
        self.start_lo = self.lower + START_RTOL * span
        self.start_hi = self.upper - START_RTOL * span
        self.log_scale = np.array([k in self.spec.log_scale for k in self.names], dtype=bool)

    def failure(self, nfev=0):
        npar = self.np
        return {"p": np.full(npar, np.nan), "se": np.full(npar, np.nan),
                "corr": np.full((npar, npar), np.nan), "nrmse": np.nan,
                "nrmse_src": np.full(self.n_sources, np.nan), "rmse": np.nan, "success": False,
                "at_bound": False, "nfev": int(nfev), "chi2": np.inf}

    def prepare(self, y):
        """Select the measured views of one wavelength; False when too few remain."""
        valid = np.isfinite(y)
        self.m = int(valid.sum())
        if self.m < self.nfree + 1:
            return False
        self.d = np.ascontiguousarray(self.dirs[valid])
        self.y = np.ascontiguousarray(y[valid], dtype=np.float64)
        self.src = self.source_index[valid]
        self.pbuf = np.empty(self.np)
        self.rbuf = np.empty(self.m)
        self.jbuf = np.empty((self.m, self.np))
        return True

    def _residual(self, params):
        pb = self.pbuf
        for j, name in enumerate(self.names):
            pb[j] = params[name].value
        self.residual_kernel(self.d, self.y, pb, self.rbuf)
        return self.rbuf.copy()

    def _jacobian(self, params):
        pb = self.pbuf
        for j, name in enumerate(self.names):
            pb[j] = params[name].value
        self.jacobian_kernel(self.d, pb, self.jbuf)
        # lmfit wants the columns of the varying parameters only
        return self.jbuf if self.nfree == self.np else np.ascontiguousarray(self.jbuf[:, self.free])

    def fit(self, start):
        """One lmfit ``leastsq`` fit from ``start`` (the fitted parameters clipped inside the
        bounds; a fixed one exactly at its value); a result dict."""
        start = np.asarray(start, dtype=np.float64)
        held = start if self.held is None else self.held          # a restart's midpoint moves no fixed value
        start = np.where(self.free, np.clip(start, self.start_lo, self.start_hi), held)
        params = lmfit.Parameters()
        for j, name in enumerate(self.names):
            params.add(name, value=float(start[j]), min=float(self.lower[j]),
                       max=float(self.upper[j]), vary=bool(self.free[j]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mini = lmfit.Minimizer(self._residual, params, nan_policy="raise")
            out = mini.leastsq(Dfun=self._jacobian, max_nfev=MAX_NFEV)
        p = np.array([out.params[name].value for name in self.names], dtype=np.float64)
        if not np.all(np.isfinite(p)):
            return self.failure(out.nfev)
        npar, k = self.np, self.nfree
        se = np.where(self.free, np.nan, 0.0)
        corr = np.full((npar, npar), np.nan)
        cov = getattr(out, "covar", None)
        if out.errorbars and cov is not None and np.shape(cov) == (k, k):
            cov = np.asarray(cov, dtype=np.float64)
            d = np.diag(cov)
            good = np.isfinite(d) & (d >= 0)
            sf = np.full(k, np.nan)
            sf[good] = np.sqrt(d[good])
            with np.errstate(invalid="ignore", divide="ignore"):
                cf_ = cov / np.outer(sf, sf)
            cf_[~np.isfinite(cf_)] = np.nan
            np.fill_diagonal(cf_, np.where(good, 1.0, np.nan))
            se[self.free] = sf
            corr[np.ix_(self.free, self.free)] = cf_
        # residual, NRMSE at the final parameters (from the kernel, not lmfit's buffers)
        r = np.empty(self.m)
        chi2 = float(self.residual_kernel(self.d, self.y, p, r))
        nrmse = _nrmse(r, self.y)
        by_src = np.full(self.n_sources, np.nan)
        for s in range(self.n_sources):
            sel = self.src == s
            if sel.any():
                by_src[s] = _nrmse(r[sel], self.y[sel])
        pinned = bool(np.any(self.free & pinned_at(p, self.lower, self.upper, self.log_scale)))
        return {"p": p, "se": se, "corr": corr, "nrmse": nrmse, "nrmse_src": by_src,
                "rmse": math.sqrt(float(np.mean(r * r))), "success": bool(out.success), "at_bound": pinned,
                "nfev": int(out.nfev), "chi2": chi2}


def log_scaled(v, lower, upper, log_scale):
    """``(v, lower, upper)`` on the scale "on a bound" is judged on: the logarithm for the
    parameters flagged in ``log_scale`` (a :attr:`ModelSpec.log_scale` mask), as given for the rest."""
    v, lower, upper = (np.asarray(x, dtype=np.float64) for x in (v, lower, upper))
    ls = np.asarray(log_scale, dtype=bool)
    if not ls.any():
        return v, lower, upper
    with np.errstate(divide="ignore", invalid="ignore"):
        return (np.where(ls, np.log(np.maximum(v, lower)), v), np.where(ls, np.log(lower), lower),
                np.where(ls, np.log(upper), upper))


def pinned_at(p, lower, upper, log_scale):
    """Which of ``p`` lie within :data:`PIN_RTOL` of their bound range from a bound (on the
    logarithmic scale for the ``log_scale`` ones)."""
    v, lo, hi = log_scaled(p, lower, upper, log_scale)
    pin = PIN_RTOL * (hi - lo)
    return (v - lo < pin) | (hi - v < pin)


def _nrmse(r, y):
    """RMSE / mean of the measured values; NaN if that mean is not positive."""
    if r.size == 0:
        return np.nan
    mean = float(np.mean(y))
    if not (mean > 0.0):
        return np.nan
    return math.sqrt(float(np.mean(r * r))) / mean


def _fit_wavelength(fitter, y, init, prev, stability, threshold, k_stab):
    """Fit one wavelength with the stability procedure; result dict with ``restarts``."""
    try:
        if not fitter.prepare(y):
            res = fitter.failure()
            res["restarts"] = 0
            return res
        res = fitter.fit(init)
    except Exception:  # noqa: BLE001 - a failed fit is a result, never an error
        res = fitter.failure()
        res["restarts"] = 0
        return res
    nfev = res["nfev"]
    restarts = retried = 0
    if (res["at_bound"] or fitter.two_lobes) and prev is not None and np.all(np.isfinite(prev)):
        # a fit that ends on a bound may have slid into a corner from the common start (lmfit's
        # bound transform bends the path), and two free specular lobes may end up in each
        # other's roles: try again from the neighbouring wavelength's answer, keep the lower
        # chi-square
        try:
            new = fitter.fit(prev)
        except Exception:  # noqa: BLE001
            new = None
        if new is not None:
            nfev += new["nfev"]
            retried = 1
            if np.all(np.isfinite(new["p"])) and new["chi2"] < res["chi2"]:
                res = new
    if stability and prev is not None and np.all(np.isfinite(prev)) and np.all(np.isfinite(res["p"])):
        while restarts < MAX_RESTARTS and abs(res["p"][k_stab] - prev[k_stab]) > threshold:
            start = 0.5 * (prev + res["p"])
            restarts += 1
            try:
                new = fitter.fit(start)
            except Exception:  # noqa: BLE001
                new = None
            if new is None:
                break
            nfev += new["nfev"]
            if not np.all(np.isfinite(new["p"])):
                break
            res = new
    res["nfev"] = nfev
    res["restarts"] = restarts + retried
    return res


def run_block(task):
    """Fit a contiguous block of wavelengths in order (worker entry point; picklable ``task``).

    ``task`` keys: ``model``, ``dirs`` (m, 6), ``source_index`` (m,), ``n_sources``, ``values``
    (m, nb), ``init``, ``lower``, ``upper`` (arrays in parameter order), ``stability``,
    ``threshold``, ``prev`` (parameters of the wavelength before the block, or None).
    Returns a dict of stacked arrays over the block plus ``last`` (final parameters).
    """
    return _run_block(task, None)


def _run_block(task, callback):
    spec = SPECS[task["model"]]
    fitter = _Fitter(task["model"], task["dirs"], task["source_index"], task["n_sources"],
                     task["lower"], task["upper"], task.get("free"))
    init = np.asarray(task["init"], dtype=np.float64)
    k_stab = spec.params.index(spec.stability_param)
    values = np.asarray(task["values"], dtype=np.float64)
    nb = values.shape[1]
    npar = len(spec.params)
    out = {"p": np.empty((nb, npar)), "se": np.empty((nb, npar)), "corr": np.empty((nb, npar, npar)),
           "nrmse": np.empty(nb), "nrmse_src": np.empty((nb, fitter.n_sources)), "rmse": np.empty(nb),
           "chi2": np.empty(nb), "m": np.empty(nb, dtype=np.int64),
           "success": np.empty(nb, dtype=bool), "at_bound": np.empty(nb, dtype=bool),
           "restarts": np.empty(nb, dtype=np.int64), "nfev": np.empty(nb, dtype=np.int64)}
    prev = task.get("prev")
    prev = None if prev is None else np.asarray(prev, dtype=np.float64)
    held = task.get("held")          # (nb,) values of the smoothly tied parameter, or None
    k_held = task.get("held_index")
    starts = task.get("starts")      # (nb, npar) a start per wavelength (a warm start), or None
    fitter.held = init.copy()
    for j in range(nb):
        start = init if starts is None else np.where(np.isfinite(starts[j]), starts[j], init)
        if held is not None:
            start = init.copy()
            start[k_held] = held[j]
            fitter.held = start.copy()
        res = _fit_wavelength(fitter, values[:, j], start, prev, task["stability"],
                              task["threshold"], k_stab)
        res["m"] = int(np.isfinite(values[:, j]).sum())
        for key in out:
            out[key][j] = res[key]
        if np.all(np.isfinite(res["p"])):
            prev = res["p"]
        if callback is not None:
            callback(j)
    out["last"] = prev
    return out


# --------------------------------------------------------------------------------- driver


def _default_workers(n_wl):
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(cores, math.ceil(n_wl / MIN_CHUNK)))


def _warm_up(model):
    """Compile (or load from cache) the numba kernels before forking workers."""
    spec = SPECS[model]
    res, jac = _KERNELS[model]
    d = K.goniometer_dirs([30.0], [15.0], [180.0], transmission=spec.quantity == "bctf")
    p = np.array([spec.init[k] for k in spec.params])
    res(d, np.zeros(1), p, np.empty(1))
    jac(d, p, np.empty((1, len(p))))


class _Chains:
    """Schedule contiguous chunks of wavelengths as chains of blocks; collect the results."""

    def __init__(self, n_wl, n_chains):
        edges = np.linspace(0, n_wl, n_chains + 1).round().astype(int)
        self.chunks = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]

    def first_blocks(self):
        """``[(chain, start, stop, keep_from)]``: each chain's first block (with seam priming)."""
        blocks = []
        for c, (a, b) in enumerate(self.chunks):
            s = max(0, a - SEAM_OVERLAP) if c > 0 else a
            blocks.append((c, s, min(b, s + BLOCK + (a - s)), a))
        return blocks

    def next_block(self, chain, stop):
        b = self.chunks[chain][1]
        if stop >= b:
            return None
        return (chain, stop, min(b, stop + BLOCK), stop)


def _run_fits(model, dirs, source_index, n_sources, values, init, lower, upper, stability,
              threshold, workers, progress, executor_box, desc, free=None, held=None, starts=None):
    """Fit every column of ``values`` (view, wavelength); stacked result arrays. ``starts``
    (wavelength, parameter): each column's own start instead of ``init`` (NaN: ``init``'s)."""
    n_wl = values.shape[1]
    npar = len(SPECS[model].params)
    out = {"p": np.full((n_wl, npar), np.nan), "se": np.full((n_wl, npar), np.nan),
           "corr": np.full((n_wl, npar, npar), np.nan), "nrmse": np.full(n_wl, np.nan),
           "nrmse_src": np.full((n_wl, n_sources), np.nan), "rmse": np.full(n_wl, np.nan),
           "chi2": np.full(n_wl, np.inf), "m": np.zeros(n_wl, dtype=np.int64),
           "success": np.zeros(n_wl, dtype=bool), "at_bound": np.zeros(n_wl, dtype=bool),
           "restarts": np.zeros(n_wl, dtype=np.int64), "nfev": np.zeros(n_wl, dtype=np.int64)}
    base = {"model": model, "dirs": dirs, "source_index": source_index, "n_sources": n_sources,
            "init": init, "lower": lower, "upper": upper, "stability": bool(stability),
            "threshold": float(threshold), "free": free,
            "held_index": None if held is None else held[0]}
    held_v = None if held is None else np.asarray(held[1], dtype=np.float64)

    def part(a, b):
        """The task fields of wavelength columns ``a:b``."""
        return {"values": np.ascontiguousarray(values[:, a:b]),
                "held": None if held_v is None else held_v[a:b],
                "starts": None if starts is None else np.asarray(starts, dtype=np.float64)[a:b]}
    from tqdm.auto import tqdm

    _warm_up(model)
    if workers <= 1 or n_wl < 2:
        with tqdm(total=n_wl, desc=desc, unit="wl", disable=not progress, leave=True) as bar:
            task = dict(base, **part(0, n_wl), prev=None)
            res = _run_block(task, lambda j: bar.update(1))
        for key in out:
            out[key][:] = res[key]
        return out

    chains = _Chains(n_wl, workers)
    if executor_box.get("pool") is None:
        try:
            ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else None)
            executor_box["pool"] = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        except (OSError, ValueError, NotImplementedError):
            executor_box["pool"] = None
    pool = executor_box.get("pool")
    if pool is None:  # no processes available: run in-process
        return _run_fits(model, dirs, source_index, n_sources, values, init, lower, upper,
                         stability, threshold, 1, progress, executor_box, desc, free, held, starts)

    def submit(block, prev):
        c, s, e, keep = block
        task = dict(base, **part(s, e), prev=prev)
        pending[pool.submit(run_block, task)] = block

    pending = {}
    filled = np.zeros(n_wl, dtype=bool)
    broken = False
    with tqdm(total=n_wl, desc=desc, unit="wl", disable=not progress, leave=True) as bar:
        try:
            for block in chains.first_blocks():
                submit(block, None)
        except Exception:  # noqa: BLE001 - e.g. BrokenProcessPool: finish in-process below
            broken = True
        while pending:
            done, _ = cf.wait(list(pending), return_when=cf.FIRST_COMPLETED)
            for fut in done:
                c, s, e, keep = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception:  # noqa: BLE001 - a worker died: finish in-process below
                    broken = True
                    continue
                off = keep - s
                for key in out:
                    out[key][keep:e] = res[key][off:]
                filled[keep:e] = True
                bar.update(e - keep)
                nxt = chains.next_block(c, e)
                if nxt is not None and not broken:
                    try:
                        submit(nxt, res["last"])
                    except Exception:  # noqa: BLE001
                        broken = True
        if broken:
            executor_box["pool"] = None
            pool.shutdown(wait=False, cancel_futures=True)
            i = 0
            while i < n_wl:
                if filled[i]:
                    i += 1
                    continue
                j = i
                while j < n_wl and not filled[j]:
                    j += 1
                prev = out["p"][i - 1] if i > 0 and np.all(np.isfinite(out["p"][i - 1])) else None
                res = _run_block(dict(base, **part(i, j), prev=prev), lambda k: bar.update(1))
                for key in out:
                    out[key][i:j] = res[key]
                filled[i:j] = True
                i = j
    return out


# --------------------------------------------------------------------------------- public engine


def _check_params(spec, init, bounds, fixed=None, free=None, tie=None):
    """``(init, lower, upper, free, held)`` in parameter order, from the model's defaults and the
    caller's ``init``, ``bounds`` and ``fixed`` (a fixed parameter starts, and stays, at its
    value, which must lie within its bounds). The model's ``held`` parameters are fixed too,
    unless ``free`` (names), ``tie`` or ``fixed`` names them; ``held`` lists those so held."""
    names = spec.params
    free_names = [free] if isinstance(free, str) else list(free or ())
    bad = [k for k in free_names if k not in names]
    if bad:
        raise ValueError(f"free= has unknown parameters {bad}; the {spec.model.upper()} parameters are "
                         f"{', '.join(names)}")
    both = [k for k in free_names if k in (fixed or {})]
    if both:
        raise ValueError(f"{', '.join(both)} both fixed and freed: give it to one of fixed= or free=")
    released = set(free_names) | set([tie] if isinstance(tie, str) else list(tie or ())) | set(fixed or {})
    held = {k: v for k, v in spec.held if k not in released}
    if held:
        fixed = dict(held, **(fixed or {}))
    for what, d in (("init", init), ("bounds", bounds), ("fixed", fixed)):
        if d is None:
            continue
        if not isinstance(d, dict):
            raise TypeError(f"{what}= must be a dict keyed by parameter name ({', '.join(names)}), "
                            f"not {type(d).__name__}")
        bad = [k for k in d if k not in names]
        if bad:
            raise ValueError(f"{what}= has unknown parameters {bad}; the {spec.model.upper()} "
                             f"parameters are {', '.join(names)}")
    ini = dict(spec.init)
    lo = dict(spec.lower)
    hi = dict(spec.upper)
    for k, v in (bounds or {}).items():
        try:
            a, b = (float(x) for x in v)
        except (TypeError, ValueError):
            raise ValueError(f"bounds[{k!r}] must be a (lower, upper) pair of numbers, "
                             f"not {v!r}") from None
        if not (np.isfinite(a) and np.isfinite(b) and a < b):
            raise ValueError(f"bounds[{k!r}] = ({a:g}, {b:g}) must be finite with lower < upper")
        lo[k], hi[k] = a, b
    for k, v in (init or {}).items():
        try:
            ini[k] = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"init[{k!r}] must be a number, not {v!r}") from None
    for k, v in held.items():
        if not lo[k] <= v <= hi[k]:
            raise ValueError(f"the {spec.model.upper()} model holds {k} at {v:g} unless it is freed, and your "
                             f"bounds [{lo[k]:g}, {hi[k]:g}] exclude it: give free=('{k}',) (--free {k}) to fit it")
    for k, v in (fixed or {}).items():
        try:
            ini[k] = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"fixed[{k!r}] must be a number, not {v!r}") from None
        if not (np.isfinite(ini[k]) and lo[k] <= ini[k] <= hi[k]):
            raise ValueError(f"fixed {k} = {v!r} lies outside its bounds [{lo[k]:g}, {hi[k]:g}]: fix it "
                             f"inside, or widen bounds[{k!r}]")
    if fixed and len(fixed) == len(names):
        raise ValueError(f"every parameter is fixed ({', '.join(names)}): leave at least one to fit")
    for k in names:
        if not (lo[k] <= ini[k] <= hi[k]):
            raise ValueError(f"initial {k} = {ini[k]:g} lies outside its bounds [{lo[k]:g}, "
                             f"{hi[k]:g}]: change init[{k!r}] or bounds[{k!r}]")
    return ([ini[k] for k in names], [lo[k] for k in names], [hi[k] for k in names],
            [k not in (fixed or {}) for k in names], list(held))


def _is_measurement_dataset(ds, q):
    if not isinstance(ds, xr.Dataset) or q not in ds.data_vars:
        return False
    if set(ds[q].dims) != {"view", "wavelength"}:
        return False
    for k in ("sample", "theta_i", "theta_o", "phi_o"):
        if k not in ds.coords and k not in ds.data_vars:
            return False
        if ds[k].dims != ("view",):
            return False
    return "wavelength" in ds.coords and ds["wavelength"].dims == ("wavelength",)


def _load(measurements, spec):
    """The measurement dataset holding ``spec.quantity``."""
    other = "bcrf" if spec.quantity == "bctf" else "bctf"
    if _is_measurement_dataset(measurements, spec.quantity):
        ds = measurements
        wl = ds["wavelength"].values
        if wl.size > 1 and np.any(np.diff(wl) <= 0):
            ds = ds.sortby("wavelength")
        return ds
    if isinstance(measurements, xr.Dataset) and spec.quantity not in measurements \
            and other in measurements:
        raise ValueError(_wrong_quantity(spec, other))
    # paths (CSV, NetCDF), DataFrames and datasets that need normalizing go through the reader
    # (imported on use: a measurement dataset never needs it, nor pandas)
    from .measurements import read_measurements

    try:
        ds = read_measurements(measurements, quantity=spec.quantity)
    except ValueError as err:
        try:
            alt = read_measurements(measurements, quantity=other)
        except Exception:  # noqa: BLE001
            raise err from None
        del alt
        raise ValueError(_wrong_quantity(spec, other)) from None
    return ds


def _wrong_quantity(spec, other):
    fn = "fit_brdf" if spec.model == "btdf" else "fit_btdf"
    return (f"the measurements hold {other!r}, not {spec.quantity!r}: fit_{spec.model} fits "
            f"{'transmittance (bctf)' if spec.quantity == 'bctf' else 'reflectance (bcrf)'} "
            f"factors; use {fn} for {other!r}")


def _select_wavelengths(all_wl, wavelengths):
    """Indices of the fitted wavelengths in ``all_wl`` (None, (lo, hi) tuple, or a list)."""
    all_wl = np.asarray(all_wl, dtype=np.float64)
    rng_txt = f"{all_wl[0]:g}-{all_wl[-1]:g} nm ({all_wl.size} wavelengths)"
    if wavelengths is None:
        return np.arange(all_wl.size)
    if isinstance(wavelengths, tuple) and len(wavelengths) == 2:
        lo, hi = (float(x) for x in wavelengths)
        if lo > hi:
            raise ValueError(f"wavelengths=(lo, hi) needs lo <= hi, got ({lo:g}, {hi:g})")
        idx = np.flatnonzero((all_wl >= lo - 1e-9) & (all_wl <= hi + 1e-9))
        if idx.size == 0:
            raise ValueError(f"no measured wavelength lies in {lo:g}-{hi:g} nm; "
                             f"the data cover {rng_txt}")
        return idx
    req = np.atleast_1d(np.asarray(wavelengths, dtype=np.float64))
    if req.ndim != 1 or req.size == 0:
        raise ValueError("wavelengths must be None, a (lo, hi) tuple in nm, or a list of "
                         "wavelengths (nm)")
    pos = np.searchsorted(all_wl, req)
    idx = np.empty(req.size, dtype=np.int64)
    missing = []
    for i, (w, j) in enumerate(zip(req, pos)):
        best = None
        for c in (j - 1, j):
            if 0 <= c < all_wl.size and abs(all_wl[c] - w) <= 1e-6 * max(1.0, abs(w)):
                best = c
        if best is None:
            missing.append(w)
        else:
            idx[i] = best
    if missing:
        shown = ", ".join(f"{w:g}" for w in missing[:5]) + (" ..." if len(missing) > 5 else "")
        raise ValueError(f"wavelengths {shown} nm were not measured; the data cover {rng_txt} "
                         "(give a (lo, hi) tuple to fit a range)")
    return np.unique(idx)


def _samples(ds, sample):
    names = list(dict.fromkeys(str(s) for s in np.asarray(ds["sample"].values)))
    if sample is None:
        return names, False
    chosen = [sample] if isinstance(sample, str) else [str(s) for s in sample]
    bad = [s for s in chosen if s not in names]
    if bad:
        raise ValueError(f"sample(s) {bad} not in the measurements; they hold {names}")
    return chosen, not isinstance(sample, str)


def fit_spectra(spec, measurements, wavelengths=None, sample=None, init=None, bounds=None,
                stability=True, stability_threshold=0.1, smooth_nm=0, remove_outliers=False,
                workers=None, progress=True, fixed=None, tie=None, tie_by="sample", tie_smooth_nm=None,
                tilt=False, free=None, exclude_near_source=0.0, fold=False):
    """Fit ``spec``'s model per wavelength (see the module docstring); returns the fit-result dataset.

    Arguments as :func:`canopyrt.fit.fit_btdf`; ``spec`` is :data:`BTDF`, :data:`BRDF` or
    :data:`BRDF_ANISO` (or its name).
    """
    if isinstance(spec, str):
        spec = SPECS[spec]
    ini, lo, hi, free, held_names = _check_params(spec, init, bounds, fixed, free, tie)
    threshold = float(stability_threshold)
    if stability and not (threshold > 0 and np.isfinite(threshold)):
        raise ValueError(f"stability_threshold must be a positive number (|delta n| between "
                         f"neighbouring wavelengths), not {stability_threshold!r}; use "
                         "stability=False to turn the procedure off")
    smooth_nm = float(smooth_nm or 0.0)
    if not (smooth_nm >= 0 and np.isfinite(smooth_nm)):
        raise ValueError(f"smooth_nm must be >= 0 nm (0 = no smoothing), not {smooth_nm!r}")
    if workers is not None:
        workers = int(workers)
        if workers < 1:
            raise ValueError(f"workers must be >= 1 (or None for one per core), not {workers}")

    near = _check_near_source(spec, exclude_near_source)
    if fold and spec.quantity != "bcrf":
        raise ValueError("fold=True fits a folded sample's reflectance (two halves seen at once); "
                         "a transmittance fit takes the leaf as one facet: leave fold off")
    ds = _load(measurements, spec)
    q = spec.quantity
    from .measurements import warn_if_mirrored

    warn_if_mirrored(ds, q)
    all_wl = np.asarray(ds["wavelength"].values, dtype=np.float64)
    idx = _select_wavelengths(all_wl, wavelengths)
    names, multi = _samples(ds, sample)
    if sample is None and len(names) > 1:
        multi = True
    values_all = np.asarray(ds[q].transpose("view", "wavelength").values, dtype=np.float64)
    view_sample = np.asarray(ds["sample"].values).astype(str)
    ti_all = np.asarray(ds["theta_i"].values, dtype=np.float64)
    dirs_all = K.goniometer_dirs(ti_all, ds["theta_o"].values, ds["phi_o"].values,
                                 transmission=(q == "bctf"))
    n_wl = idx.size
    if workers is None:
        workers = _default_workers(n_wl)
    workers = max(1, min(workers, n_wl))

    kept = {}          # a tied fit's profile search prepares every sample first: kept for the fits

    def inputs(name):
        """``(dirs, source index, sources, values (view, fitted wavelength))`` of one sample."""
        if name in kept:
            return kept.pop(name)
        sel = view_sample == name
        vals = values_all[sel]
        if smooth_nm > 0:
            vals = moving_average(vals, all_wl, smooth_nm)
        vals = vals[:, idx]
        if remove_outliers:
            vals = np.where(low_outliers(vals, ti_all[sel]), np.nan, vals)
        if near > 0:
            close = near_source(dirs_all[sel], near)
            vals = np.where(close[:, None], np.nan, vals)
            excluded[name] = int(np.count_nonzero(close))
        sources = np.unique(ti_all[sel])
        measured = dirs_all[sel], np.searchsorted(sources, ti_all[sel]), sources, vals
        prepared = measured
        if tilt:
            prepared, tilts[name] = _level(spec, measured, ini, lo, hi, free, workers, box)
        if fold:
            t = tilts[name][:2] if tilt else (0.0, 0.0)
            prepared, folds[name] = _fold(spec, measured, t, ini, lo, hi, free, workers, box)
        return prepared

    tied = {}
    tilts = {}         # sample: (tx, ty, covariance) of the fitted tilt (canopyrt.fit.tilt)
    folds = {}         # sample: (gx, gy, covariance) of the fitted fold (canopyrt.fit.fold)
    excluded = {}      # sample: views left out near the source
    results = []
    box = {"pool": None}
    try:
        if tie is not None and tie_smooth_nm is None:
            kept.update({n: inputs(n) for n in names})
            tied = _tied_values(spec, tie, tie_by, ds, names, kept, ini, lo, hi, free, workers, box, progress)
        elif tie_smooth_nm is not None:
            if len(_check_tie(spec, tie, free)) != 1:
                raise ValueError("tie_smooth_nm= smooths one parameter's spectrum: tie one parameter")
            if tie_by != "sample" or not (float(tie_smooth_nm) > 0):
                raise ValueError("tie_smooth_nm= (a width in nm > 0) smooths each sample's own spectrum: "
                                 "give tie_by='sample'")
        for name in names:
            dirs, src_index, sources, vals = inputs(name)
            ini_s, free_s, tied_s, held = ini, free, None, None
            if tie_smooth_nm is not None:
                k = spec.params.index(tie if isinstance(tie, str) else list(tie)[0])
                spectrum = _smooth_spectrum(spec, dirs, src_index, sources, vals, all_wl[idx], k, ini, lo, hi,
                                            free, stability, threshold, workers, box, float(tie_smooth_nm))
                free_s = [f and j != k for j, f in enumerate(free)]
                held = (k, spectrum)
                tied_s = (k, spectrum, np.nan, float(tie_smooth_nm))
            elif name in tied:
                ks, vs, ses, group = tied[name]
                ini_s = list(ini)
                for k, v in zip(ks, vs):
                    ini_s[k] = float(v)
                free_s = [f and j not in ks for j, f in enumerate(free)]
                tied_s = (ks, vs, ses, group)
            desc = f"fit {spec.model}" + (f" {name}" if len(names) > 1 else "")
            raw = _run_fits(spec.model, dirs, src_index, sources.size, vals, ini_s, lo, hi,
                            stability, threshold, workers, progress, box, desc, free_s, held)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)          # a sample without any value
                scale = float(np.nanmean(vals))
            raw["nrmse_sample"] = raw["rmse"] / scale if scale > 0 else np.full(n_wl, np.nan)
            results.append(_to_dataset(spec, raw, all_wl[idx], sources, name, ds, ini_s, lo, hi,
                                       smooth_nm, remove_outliers, stability, threshold, free, tied_s,
                                       tilts.get(name), folds.get(name)))
            if held_names:      # fixed by the model's default, not by the caller (fixed_<name> has the value)
                results[-1].attrs["held"] = ",".join(held_names)
            if near > 0:
                results[-1].attrs["exclude_near_source_deg"] = near
                results[-1]["views_excluded"] = ((), excluded.get(name, 0), {
                    "units": "1", "long_name": f"views within {near:g} deg of the source direction, "
                                               "left out of the fits (the instrument's shadow)"})
    finally:
        if box.get("pool") is not None:
            box["pool"].shutdown(wait=True, cancel_futures=True)
    from .identifiability import IdentifiabilityWarning, identifiability

    for name, res in zip(names, results):
        for finding in identifiability(res):
            warnings.warn(finding.message(name if len(names) > 1 else None), IdentifiabilityWarning, stacklevel=3)
    if not multi:
        return results[0]
    out = xr.concat(results, dim=xr.DataArray(names, dims="sample", name="sample"),
                    join="outer", combine_attrs="drop_conflicts")
    out.attrs = dict(results[0].attrs)
    out.attrs["sample"] = ",".join(names)
    out["success"] = out["success"].fillna(False).astype(bool)
    out["at_bound"] = out["at_bound"].fillna(False).astype(bool)
    return out


def _check_near_source(spec, deg) -> float:
    """``exclude_near_source`` as a float; errors say what to change."""
    try:
        deg = float(deg or 0.0)
    except (TypeError, ValueError):
        raise ValueError(f"exclude_near_source must be an angle in degrees (0 = keep every view), "
                         f"not {deg!r}") from None
    if not (0.0 <= deg < 90.0):
        raise ValueError(f"exclude_near_source must lie in [0, 90) deg (0 = keep every view), not {deg:g}")
    if deg > 0 and spec.quantity != "bcrf":
        raise ValueError("exclude_near_source applies to reflectance (the detector shades the spot it "
                         "sees from the source's side); a transmittance view is never near the source: "
                         "leave it at 0")
    return deg


def near_source(dirs, deg):
    """Whether each view ``(wi, wo)`` of ``dirs`` ``(m, 6)`` looks from within ``deg`` degrees of the
    source's direction (the angle between ``wi`` and ``wo``)."""
    c = np.sum(dirs[:, :3] * dirs[:, 3:], axis=1)
    return c >= math.cos(math.radians(deg)) - 1e-12


def _check_tie(spec, tie, free) -> list:
    """The indices of the parameters ``tie`` names (a name or a sequence of names); errors say
    what to change."""
    names_t = [tie] if isinstance(tie, str) else list(tie or ())
    bad = [k for k in names_t if k not in spec.params]
    if not names_t or bad or len(set(names_t)) != len(names_t):
        raise ValueError(f"tie= takes parameters of the {spec.model.upper()} model ({', '.join(spec.params)}), "
                         f"each once, not {tie!r}")
    ks = [spec.params.index(k) for k in names_t]
    both = [spec.params[k] for k in ks if not free[k]]
    if both:
        raise ValueError(f"{both[0]} is both fixed and tied: give it to one of fixed= or tie=")
    return ks


def _smooth_spectrum(spec, dirs, src_index, sources, vals, wl, k, ini, lo, hi, free, stability, threshold,
                     workers, box, width_nm):
    """Parameter ``k``'s spectrum for a smooth tie: the free fit's values at its usable
    wavelengths (converged, at no bound), averaged over ``width_nm`` (:func:`moving_average`),
    interpolated over the others; the start value where no wavelength is usable."""
    raw = _run_fits(spec.model, dirs, src_index, sources.size, vals, ini, lo, hi, stability, threshold,
                    workers, False, box, "", free)
    v = np.where(raw["success"] & ~raw["at_bound"], raw["p"][:, k], np.nan)
    sm = moving_average(v[None, :], wl, width_nm)[0]
    ok = np.isfinite(sm)
    if not ok.any():
        return np.full(wl.size, float(ini[k]))
    return np.interp(wl, wl[ok], sm[ok])


def _tied_values(spec, tie, tie_by, ds, names, prepared, ini, lo, hi, free, workers, box, progress):
    """``{sample: (parameter indices, values, standard errors, group)}`` of the tied parameters
    (:mod:`canopyrt.fit.tie`; ``prepared``: each sample's fit inputs), one value each per group
    of samples (several parameters are found jointly): each sample (``tie_by="sample"``),
    each species (``"species"``: the measurements' per-view ``species`` coordinate) or all
    (``"all"``)."""
    from .tie import profile_value, profile_values, search_columns

    ks = _check_tie(spec, tie, free)
    if tie_by == "sample":
        groups = {n: [n] for n in names}
    elif tie_by == "all":
        groups = {"all": list(names)}
    elif tie_by == "species":
        if "species" not in ds.coords and "species" not in ds:
            raise ValueError("tie_by='species' needs a per-view 'species' coordinate in the measurements "
                             "(a 'species' column in the CSV)")
        species = np.asarray(ds["species"].values).astype(str)
        view_sample = np.asarray(ds["sample"].values).astype(str)
        groups = {}
        for n in names:
            kinds = sorted(set(species[view_sample == n]))
            if len(kinds) != 1:
                raise ValueError(f"sample {n} has views of {len(kinds)} species ({', '.join(kinds)}): one expected")
            groups.setdefault(kinds[0], []).append(n)
    else:
        raise ValueError(f"tie_by must be 'sample', 'species' or 'all', not {tie_by!r}")
    fixed_free = np.array([f and j not in ks for j, f in enumerate(free)], dtype=bool)
    logs = np.array([spec.params[k] in spec.log_scale for k in ks], dtype=bool)
    out = {}
    for group, members in groups.items():
        cols = {n: search_columns(prepared[n][3].shape[1], len(ks)) for n in members}

        def refits(u, members=members, cols=cols):
            """Each member's search wavelengths refitted with the tied values at ``u`` (the
            search's variables: the logarithm of a log-scale parameter)."""
            start = np.asarray(ini, dtype=np.float64).copy()
            start[ks] = np.where(logs, np.exp(u), u)
            for n in members:
                dirs, src, sources, vals = prepared[n]
                y = vals[:, cols[n]]
                raw = _run_fits(spec.model, dirs, src, sources.size, y, start, lo, hi, False, 1.0,
                                workers, False, box, "", fixed_free)
                yield dirs, y, raw

        def chi2(u):
            return sum(float(np.sum(raw["chi2"][np.isfinite(raw["chi2"])])) for _, _, raw in refits(u))

        def terms(u):
            """``(X^2, gradient, half Gauss-Newton Hessian)`` of the profile at ``u``."""
            scale = np.where(logs, np.exp(u), 1.0)        # d/du = v d/dv on a log scale
            parts = [_profile_terms(spec, dirs, y, raw, ks, scale, fixed_free, lo, hi)
                     for dirs, y, raw in refits(u)]
            return tuple(sum(x) for x in zip(*parts))

        obs = sum(int(np.isfinite(prepared[n][3][:, cols[n]]).sum()) for n in members)
        fitted = sum(cols[n].size for n in members) * int(fixed_free.sum()) + len(ks)
        start, lower, upper = log_scaled([ini[k] for k in ks], [lo[k] for k in ks], [hi[k] for k in ks], logs)
        if len(ks) == 1:
            u, se = profile_value(lambda x: chi2(np.array([x])), float(lower[0]), float(upper[0]), obs, fitted)
            us, ses = np.array([u]), np.array([se])
        else:
            us, ses = profile_values(terms, start, lower, upper, obs, fitted)
        vs = np.where(logs, np.exp(us), us)
        ses = np.where(logs, ses * vs, ses)            # the delta method: se(v) = v se(log v)
        for n in members:
            out[n] = (ks, vs, ses, group)
    return out


def _profile_terms(spec, dirs, y, raw, ks, scale, refitted, lo, hi):
    """``(X^2, g, A)``: one sample's share of the profile, its gradient and half Gauss-Newton Hessian
    in the tied parameters ``ks`` (their Jacobian columns times ``scale``), from its refits ``raw``
    of the views ``y`` (view, wavelength): :func:`canopyrt.fit.tie.reduced_terms` at each refit's
    optimum, the ``refitted`` parameters there not on a bound being the ones projected out."""
    from .tie import reduced_terms

    residual_kernel, jacobian_kernel = _KERNELS[spec.model]
    log_scale = np.array([k in spec.log_scale for k in spec.params], dtype=bool)
    total, g, a = 0.0, np.zeros(len(ks)), np.zeros((len(ks), len(ks)))
    for j in range(y.shape[1]):
        p, c = raw["p"][j], raw["chi2"][j]
        if not (np.isfinite(c) and np.all(np.isfinite(p))):
            continue                        # a failed refit: not in X^2 either
        ok = np.isfinite(y[:, j])
        d = np.ascontiguousarray(dirs[ok])
        r, jac = np.empty(d.shape[0]), np.empty((d.shape[0], p.size))
        residual_kernel(d, np.ascontiguousarray(y[ok, j]), p, r)
        jacobian_kernel(d, p, jac)
        moved = refitted & ~pinned_at(p, lo, hi, log_scale)        # one on a bound stays there
        gj, aj = reduced_terms(r, jac[:, moved], jac[:, ks] * scale)
        total += float(c)
        g += gj
        a += aj
    return total, g, a


_ONE_PLANE = {
    "tilt": "a tilt across it is not identified and one within it trades against the lobe's shape, so the "
            "fitted tilt absorbs model error",
    "fold": "a fold's two halves lean across the plane and out of it alike, so the fitted fold absorbs "
            "model error",
}
"""Why a sample geometry fitted to views in one plane is not the sample's (the warning's words)."""


def _level(spec, measured, ini, lo, hi, free, workers, box):
    """``(inputs in the leaf's frame, (tx, ty, covariance))``: one sample's fit inputs turned by
    its fitted tilt (:mod:`canopyrt.fit.tilt`)."""
    from .tilt import to_leaf_frame

    return _sample_geometry(spec, measured, to_leaf_frame, "tilt", ini, lo, hi, free, workers, box)


def _fold(spec, measured, t, ini, lo, hi, free, workers, box):
    """``(inputs as the sample's two halves, (gx, gy, covariance))``: one sample's fit inputs
    as the halves of its fitted fold about the tilt ``t`` (:mod:`canopyrt.fit.fold`)."""
    from .fold import facet_dirs

    def halves(dirs, values, gx, gy):
        return facet_dirs(dirs, values, t[0], t[1], gx, gy)
    return _sample_geometry(spec, measured, halves, "fold", ini, lo, hi, free, workers, box)


def _sample_geometry(spec, measured, frame, what, ini, lo, hi, free, workers, box):
    """``(inputs through frame, (x, y, covariance))``: a sample's geometry (its tilt or fold, a
    vector ``(x, y)`` in degrees) fitted as the profile over a few wavelengths
    (:func:`canopyrt.fit.tilt.profile_tilt`), and the sample's fit inputs ``measured`` (in the
    goniometer's frame) seen through it. ``frame(dirs, values, x, y)`` gives the kernels'
    directions, the values rescaled to the leaf's irradiance and that scale, whose mean square
    divides the profile (the values' own size changes with the geometry)."""
    from .identifiability import IdentifiabilityWarning
    from .tilt import in_one_plane, profile_tilt, search_columns

    dirs, src, sources, vals = measured
    if in_one_plane(dirs):
        warnings.warn(f"{what}=True with views in one plane (the principal plane): {_ONE_PLANE[what]}; fit a "
                      f"{what} only to views off the plane (a hemispherical set)",
                      IdentifiabilityWarning, stacklevel=5)
    cols = search_columns(vals.shape[1])
    sub = vals[:, cols]

    warm = {"p": None}     # each wavelength's fit starts where the previous step's ended

    def chi2(x, y):
        d, v, scale = frame(dirs, sub, x, y)
        raw = _run_fits(spec.model, d, src, sources.size, v, ini, lo, hi, False, 1.0, workers, False,
                        box, "", free, starts=warm["p"])
        warm["p"] = raw["p"]
        c = raw["chi2"]
        return float(np.sum(c[np.isfinite(c)])) / float(np.nanmean(scale * scale))

    obs = int(np.isfinite(sub).sum())
    fitted = cols.size * int(sum(bool(f) for f in free)) + 2
    x, y, cov = profile_tilt(chi2, obs, fitted)
    d, v, _scale = frame(dirs, vals, x, y)
    return (d, src, sources, v), (x, y, cov)


def _to_dataset(spec, raw, wl, sources, name, ds, ini, lo, hi, smooth_nm, remove_outliers,
                stability, threshold, free=None, tied=None, tilt=None, fold=None):
    from .. import __version__

    names = list(spec.params)
    data = {}
    coords = {"wavelength": ("wavelength", wl, {"units": "nm", "long_name": "wavelength"}),
              "theta_i": ("theta_i", sources, {"units": "deg", "long_name": "source zenith"}),
              "param": ("param", names), "param2": ("param2", names)}
    for j, p in enumerate(names):
        data[p] = ("wavelength", raw["p"][:, j], {"units": "1", "long_name": spec.long_names[p]})
        data[p + "_stderr"] = ("wavelength", raw["se"][:, j], {
            "units": "1", "long_name": f"standard error of {p} (lmfit covariance, scaled by the "
                                       "reduced chi-square; 0 when fixed)"})
    data["correlation"] = (("wavelength", "param", "param2"), raw["corr"], {
        "units": "1", "long_name": "parameter correlation matrix (lmfit)"})
    data["nrmse"] = ("wavelength", raw["nrmse"], {
        "units": "1", "long_name": "RMSE / mean measured value over all fitted views"})
    data["nrmse_by_source"] = (("wavelength", "theta_i"), raw["nrmse_src"], {
        "units": "1", "long_name": "RMSE / mean measured value per source zenith"})
    data["rmse"] = ("wavelength", raw["rmse"], {
        "units": "1", "long_name": "RMSE over all fitted views (reflectance or transmittance factor)"})
    data["nrmse_sample"] = ("wavelength", raw["nrmse_sample"], {
        "units": "1", "long_name": "RMSE / the sample's mean measured value over all fitted wavelengths "
                                   "and views (does not grow where the signal vanishes)"})
    data["success"] = ("wavelength", raw["success"].astype(bool), {
        "long_name": "the fit converged (MINPACK ier 1-4, finite parameters)"})
    data["at_bound"] = ("wavelength", raw["at_bound"].astype(bool), {
        "long_name": "a fitted parameter lies within 0.1 % of its bound range from a bound "
                     "(of its logarithm's, for the log_scale attribute's parameters)"})
    data["restarts"] = ("wavelength", raw["restarts"].astype(np.int64), {
        "long_name": "stability-procedure restarts used"})
    data["nfev"] = ("wavelength", raw["nfev"].astype(np.int64), {
        "long_name": "residual evaluations (all fits at this wavelength)"})
    attrs = {"model": spec.model, "sample": name, "parameters": ",".join(names)}
    if spec.log_scale:
        attrs["log_scale"] = ",".join(spec.log_scale)
    for j, p in enumerate(names):
        attrs[f"init_{p}"] = float(ini[j])
        attrs[f"lower_{p}"] = float(lo[j])
        attrs[f"upper_{p}"] = float(hi[j])
        if free is not None and not free[j]:
            attrs[f"fixed_{p}"] = float(ini[j])
    if tied is not None and not isinstance(tied[0], (int, np.integer)):   # one value each: the profile fit
        ks, vs, ses, group = tied
        for k, v, se in zip(ks, vs, ses):
            p = names[k]
            data[p + "_stderr"] = ("wavelength", np.full(wl.size, float(se)), {
                "units": "1", "long_name": f"standard error of the tied {p} (profile curvature)"})
            attrs[f"tied_{p}"] = float(v)
            attrs[f"tied_{p}_stderr"] = float(se)
        attrs["tie_group"] = str(group)
    elif tied is not None:                               # a smooth spectrum
        k, v, se, width = tied
        p = names[k]
        data[p + "_stderr"] = ("wavelength", np.full(wl.size, np.nan), {
            "units": "1", "long_name": f"none: {p} is the free fit's spectrum averaged over {width:g} nm, held"})
        attrs[f"tied_{p}"] = "smooth"
        attrs["tie_smooth_nm"] = float(width)
    if tilt is not None:
        from .tilt import polar

        d, a, sd, sa = polar(*tilt)
        for key, value, text in (("tilt", d, "the sample's tilt: its mean normal's zenith in the goniometer's frame"),
                                 ("tilt_azimuth", a, "azimuth of the sample's tilt, counted like phi_o from "
                                                     "the source (0: leaning toward the source)")):
            data[key] = ((), value, {"units": "deg", "long_name": text + " (fitted; the parameters are "
                                                                  "in the leaf's own frame)"})
            data[key + "_stderr"] = ((), sd if key == "tilt" else sa, {
                "units": "deg", "long_name": f"standard error of {key} (profile curvature)"})
        attrs["tilt_fitted"] = 1
    if fold is not None:
        from .fold import fold_polar

        d, a, sd, sa = fold_polar(*fold)
        for key, value, se, text in (
                ("fold", d, sd, "the sample's fold: the half-angle between each half's normal and the mean normal"),
                ("fold_azimuth", a, sa, "azimuth of the fold's line (the midrib), in [0, 180), counted like "
                                        "phi_o from the source")):
            data[key] = ((), value, {"units": "deg", "long_name": text + " (fitted; the parameters are "
                                                                  "those of either flat half)"})
            data[key + "_stderr"] = ((), se, {"units": "deg",
                                              "long_name": f"standard error of {key} (profile curvature)"})
        attrs["fold_fitted"] = 1
    attrs.update({
        "smoothing_nm": float(smooth_nm),
        "outlier_removal": int(bool(remove_outliers)),
        "stability_threshold": float(threshold) if stability else 0.0,
        "canopyrt_version": __version__,
        "source": str(ds.attrs.get("source", "")),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    })
    return xr.Dataset(data, coords=coords, attrs=attrs)
