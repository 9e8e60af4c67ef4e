"""Lidar waveform post-processing: pulse convolution, discrete returns, Gaussian decomposition
and relative-height (RH) metrics, on numpy arrays and on the :class:`xarray.Dataset` of a run.

Conventions
-----------
- Time ``t`` in ns since emission, at bin centres with a uniform spacing ``bin`` (ns). A return
  at time ``t`` lies at range ``c t / 2`` (m) from the laser, at ``position + direction c t / 2``,
  with the speed of light ``c = 0.299792458`` m/ns.
- A waveform holds received energy per emitted energy in each time bin (dimensionless, "1 (per
  bin)"): its sum over the bins is the received fraction of the emitted energy, whatever the bin
  width. Amplitudes are values per bin; energies are sums over bins.
- The pulse is Gaussian in time, given by its full width at half maximum ``fwhm`` (ns);
  ``fwhm = 0`` is a delta pulse.

For a lidar sensor named ``als`` a run holds ``als_waveform`` (dims ``pulse``,
``laser_wavelength`` (the lidar's own wavelengths, nm), ``time`` for the first lidar of a scene,
``als_pulse``, ``als_laser_wavelength`` and ``als_time`` for later ones; results written before
the lidar had its own band dimension use ``wavelength``, and are read the same way;
already convolved with the pulse, attrs ``pulse_fwhm`` and ``bin`` in ns),
``als_waveform_delta`` (delta-pulse waveform), ``als_waveform_by_hit`` (a ``hit`` coordinate
holding ``"leaf"``, ``"wood"``, ``"ground"``: what scattered last), and per-pulse coordinates
``als_x``, ``als_y``, ``als_z`` (laser position, m) and ``als_dx``, ``als_dy``, ``als_dz``
(unit beam direction).
:func:`returns_table` and :func:`waveform_metrics` work on that layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..constants import LIGHT_SPEED
from .base import variable_name

FWHM_TO_SIGMA = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))
"""Standard deviation of a Gaussian per unit full width at half maximum."""

DEFAULT_RELATIVE_THRESHOLD = 1e-3
"""Default detection threshold of :func:`find_returns`, as a fraction of the waveform maximum."""

RETURN_DTYPE = np.dtype([("time", "f8"), ("amplitude", "f8"), ("energy", "f8"),
                         ("peak_bin", "i8")])
"""Fields of :func:`find_returns`: ``time`` (ns), ``amplitude`` (per bin), ``energy``
(dimensionless, sum over the return's bins) and ``peak_bin`` (index of the peak bin)."""


# ----------------------------------------------------------------------------- pulse

def gaussian_pulse_kernel(fwhm_ns: float, bin_ns: float) -> np.ndarray:
    """Discrete, normalised kernel of a Gaussian pulse.

    Tap ``k`` (``k = -K..K``, centred on the middle element) is the integral of the Gaussian of
    full width at half maximum ``fwhm_ns`` (ns) over the bin ``[(k - 1/2) bin_ns, (k + 1/2)
    bin_ns]``, computed from differences of the error function. The Gaussian is truncated at
    +/- 4 standard deviations (``K`` is the smallest number of bins that reaches 4 sigma) and
    the taps are renormalised so that they sum to 1 (to rounding). ``fwhm_ns = 0`` gives
    ``[1.0]`` (a delta pulse).

    Returns a float64 array of odd length ``2 K + 1``, symmetric about its centre.
    """
    fwhm = float(fwhm_ns)
    dt = float(bin_ns)
    if not dt > 0.0:
        raise ValueError(f"bin width must be > 0 ns, got bin_ns={bin_ns}")
    if fwhm < 0.0 or not math.isfinite(fwhm):
        raise ValueError(f"pulse FWHM must be >= 0 ns (0 for a delta pulse), got {fwhm_ns}")
    if fwhm == 0.0:
        return np.ones(1)
    sigma = fwhm * FWHM_TO_SIGMA
    cut = 4.0 * sigma
    half = max(int(math.ceil(cut / dt - 0.5)), 0)
    root2s = math.sqrt(2.0) * sigma

    def cdf(x: float) -> float:
        x = min(max(x, -cut), cut)                      # truncation at +/- 4 sigma
        return 0.5 * math.erf(x / root2s)

    taps = [cdf((k + 0.5) * dt) - cdf((k - 0.5) * dt) for k in range(-half, half + 1)]
    kernel = np.asarray(taps, dtype=np.float64)
    kernel /= math.fsum(kernel)
    # put the rounding residue on the centre tap so that the taps sum to 1 as closely as
    # float64 allows, keeping the kernel symmetric
    kernel[half] += 1.0 - math.fsum(kernel)
    return kernel


def convolve_pulse(delta_waveform, fwhm_ns: float, bin_ns: float, axis: int = -1) -> np.ndarray:
    """Convolve a delta-pulse waveform with a Gaussian pulse along ``axis``.

    ``delta_waveform``: array of energy per bin (any shape); ``fwhm_ns``: pulse full width at
    half maximum (ns, 0 returns a copy); ``bin_ns``: bin width (ns). The kernel is
    :func:`gaussian_pulse_kernel`. The output has the input's shape with 'same' alignment: a
    delta in bin ``k`` gives the kernel centred on bin ``k``.

    Edges: energy that the pulse would spread before the first bin is added to the first bin,
    and energy after the last bin to the last bin, so the sum over ``axis`` is always preserved
    (to rounding), also for signals near the window edges. The edge bins then hold the folded
    tails and are not pulse-shaped.
    """
    x = np.asarray(delta_waveform, dtype=np.float64)
    kernel = gaussian_pulse_kernel(fwhm_ns, bin_ns)
    if x.ndim == 0:
        raise ValueError("waveform must have at least one dimension (time)")
    if kernel.size == 1:
        return x.copy()
    x = np.moveaxis(x, axis, -1)
    n = x.shape[-1]
    if n == 0:
        return np.moveaxis(x.copy(), -1, axis)
    half = kernel.size // 2
    full = np.zeros(x.shape[:-1] + (n + 2 * half,))
    for j, tap in enumerate(kernel):                    # full linear convolution
        full[..., j:j + n] += tap * x
    out = full[..., half:half + n].copy()
    out[..., 0] += full[..., :half].sum(axis=-1)        # fold spill-over into the edge bins
    out[..., -1] += full[..., half + n:].sum(axis=-1)
    return np.moveaxis(out, -1, axis)


# ----------------------------------------------------------------------------- returns

def _uniform_bin(time: np.ndarray) -> float:
    """Bin width (ns) of a uniform time axis; ValueError otherwise."""
    if time.ndim != 1:
        raise ValueError(f"time must be one-dimensional, got shape {time.shape}")
    if time.size < 2:
        raise ValueError("time needs at least 2 bins to define the bin width")
    step = np.diff(time)
    dt = float(step.mean())
    if not dt > 0.0 or np.max(np.abs(step - dt)) > 1e-6 * dt:
        raise ValueError("time must be increasing bin centres with a uniform spacing (ns)")
    return dt


def _as_waveform(waveform, time) -> tuple[np.ndarray, np.ndarray, float]:
    w = np.asarray(waveform, dtype=np.float64)
    t = np.asarray(time, dtype=np.float64)
    if w.ndim != 1 or w.shape != t.shape:
        raise ValueError(f"waveform and time must be 1-D arrays of the same length, "
                         f"got shapes {w.shape} and {t.shape}")
    return w, t, _uniform_bin(t)


def _peak_candidates(w: np.ndarray, thr: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local maxima above ``thr``: (middle bin, first bin, last bin) of each (flat) top.

    Runs of equal values are treated as one sample, so a flat top counts once, at its middle."""
    n = w.size
    change = np.flatnonzero(np.diff(w) != 0.0) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change - 1, [n - 1]])
    v = w[starts]
    left = np.concatenate([[-np.inf], v[:-1]])
    right = np.concatenate([v[1:], [-np.inf]])
    peak = (v > left) & (v > right) & (v > thr)
    s, e = starts[peak], ends[peak]
    return (s + e) // 2, s, e


def _interpolate_peak(w: np.ndarray, t: np.ndarray, first: int, last: int,
                      dt: float) -> tuple[float, float]:
    """Sub-bin time (ns) and amplitude of the peak whose top spans bins ``first..last``."""
    i = first
    if last > first:                                    # flat top: its middle
        return float(0.5 * (t[first] + t[last])), float(w[first])
    if i == 0 or i == w.size - 1:
        return float(t[i]), float(w[i])
    a, b, c = w[i - 1], w[i], w[i + 1]
    if a > 0.0 and c > 0.0:
        # parabola through the logarithms: exact for a sampled Gaussian
        la, lb, lc = math.log(a), math.log(b), math.log(c)
        den = la - 2.0 * lb + lc
        delta = 0.5 * (la - lc) / den if den < 0.0 else 0.0
        return float(t[i] + delta * dt), float(math.exp(lb - 0.25 * (la - lc) * delta))
    den = a - 2.0 * b + c
    delta = 0.5 * (a - c) / den if den < 0.0 else 0.0
    return float(t[i] + delta * dt), float(b - 0.25 * (a - c) * delta)


def find_returns(waveform, time, threshold: float | None = None,
                 min_separation_ns: float | None = None,
                 relative: float = DEFAULT_RELATIVE_THRESHOLD) -> np.ndarray:
    """Discrete returns of one waveform by peak detection.

    Parameters
    ----------
    waveform : 1-D array, energy per bin (dimensionless, per emitted energy).
    time : 1-D array, bin centres (ns), uniform spacing ``bin``.
    threshold : detection threshold (same unit as ``waveform``, per bin). Default
        ``relative * max(waveform)``. Bins at or below it belong to no return. For Monte Carlo
        waveforms with visible noise give a value above the noise.
    relative : the default threshold's fraction of the waveform's maximum (1e-3).
    min_separation_ns : peaks closer than this (ns) are merged into the stronger one. Default
        two bins; for pulse-convolved waveforms the pulse FWHM is a natural choice
        (:func:`returns_table` uses ``max(pulse_fwhm, 2 bin)``).

    Method
    ------
    Candidates are the local maxima above ``threshold`` (a flat top counts once). Taking them
    from the highest down, a candidate is kept when it is at least ``min_separation_ns`` from
    every kept one; the others merge into their neighbours. The waveform is split between two
    adjacent kept returns at the lowest bin between them (that bin shared half and half), so
    every bin above the threshold belongs to exactly one return and the energies add up to the
    waveform's energy above the threshold (the total for ``threshold=0`` and non-negative
    waveforms). The time and amplitude of a return come from a parabola through the logarithms
    of the peak bin and its two neighbours (exact for a sampled Gaussian; a parabola through the
    values themselves if a neighbour is not positive; the bin centre on a flat top or at the
    window edge).

    Returns
    -------
    Structured array of dtype :data:`RETURN_DTYPE` (``time`` ns, ``amplitude`` per bin,
    ``energy``, ``peak_bin``), sorted by time; empty if nothing exceeds the threshold.
    """
    w, t, dt = _as_waveform(waveform, time)
    out = np.zeros(0, dtype=RETURN_DTYPE)
    if w.size == 0 or not np.any(np.isfinite(w)):
        return out
    if not np.all(np.isfinite(w)):
        raise ValueError("waveform contains NaN or infinite values")
    wmax = float(w.max())
    if threshold is None:
        if wmax <= 0.0:
            return out
        if not 0.0 < relative < 1.0:
            raise ValueError(f"relative threshold must be in (0, 1), a fraction of the waveform's "
                             f"maximum, got {relative}")
        thr = relative * wmax
    else:
        thr = float(threshold)
    sep = 2.0 * dt if min_separation_ns is None else float(min_separation_ns)

    idx, first, last = _peak_candidates(w, thr)
    if idx.size == 0:
        return out
    times = np.empty(idx.size)
    amps = np.empty(idx.size)
    for k in range(idx.size):
        times[k], amps[k] = _interpolate_peak(w, t, int(first[k]), int(last[k]), dt)

    kept: list[int] = []
    for k in np.argsort(-w[idx], kind="stable"):        # strongest first
        if all(abs(times[k] - times[j]) >= sep for j in kept):
            kept.append(int(k))
    kept.sort(key=lambda k: idx[k])
    peaks = idx[kept]

    above = np.where(w > thr, w, 0.0)
    csum = np.concatenate([[0.0], np.cumsum(above)])    # csum[i] = sum of above[:i]
    # valley between adjacent kept peaks: lowest bin (first one if tied)
    valleys = [int(p + np.argmin(w[p:q + 1])) for p, q in zip(peaks[:-1], peaks[1:])]
    energy = np.empty(peaks.size)
    lo_edge, lo_half = 0, 0.0
    for r in range(peaks.size):
        if r < len(valleys):
            m = valleys[r]
            hi_edge, hi_half = m, 0.5 * above[m]
        else:
            hi_edge, hi_half = w.size, 0.0
        energy[r] = csum[hi_edge] - csum[lo_edge] + lo_half + hi_half
        if r < len(valleys):
            lo_edge, lo_half = m + 1, 0.5 * above[m]

    out = np.zeros(peaks.size, dtype=RETURN_DTYPE)
    out["time"] = times[kept]
    out["amplitude"] = amps[kept]
    out["energy"] = energy
    out["peak_bin"] = peaks
    return out


def ground_time(waveform, time, ground=None, threshold: float | None = None,
                min_separation_ns: float | None = None) -> float:
    """Time (ns) of the ground return of one waveform.

    With ``ground`` (the part of the waveform whose last scattering was on the ground, same
    bins as ``waveform``) it is the time of the strongest (largest-energy) return of that part.
    Otherwise it is the time of the last (latest) return of ``waveform`` found by
    :func:`find_returns` with ``threshold`` and ``min_separation_ns``. NaN if there is none
    (e.g. no light reached the ground).
    """
    if ground is not None:
        r = find_returns(ground, time, threshold, min_separation_ns)
        return float(r["time"][np.argmax(r["energy"])]) if r.size else math.nan
    r = find_returns(waveform, time, threshold, min_separation_ns)
    return float(r["time"][-1]) if r.size else math.nan


# ----------------------------------------------------------------------------- decomposition

@dataclass(frozen=True)
class GaussianComponents:
    """Result of :func:`gaussian_decomposition`, components sorted by centre.

    ``centre`` (ns), ``amplitude`` (peak value per bin), ``sigma`` (ns, standard deviation of
    the sampled profile), ``energy`` (``amplitude sigma sqrt(2 pi) / bin``, the component's sum
    over bins) and their standard errors ``*_se`` (from the fit covariance; absolute when the
    noise level was given, else scaled by the reduced chi-square). ``redchi``: reduced
    chi-square; ``success``: whether the optimiser converged; ``fit``: the
    :class:`lmfit.minimizer.MinimizerResult` (None without components).
    """

    centre: np.ndarray
    centre_se: np.ndarray
    amplitude: np.ndarray
    amplitude_se: np.ndarray
    sigma: np.ndarray
    sigma_se: np.ndarray
    energy: np.ndarray
    energy_se: np.ndarray
    redchi: float
    success: bool
    fit: Any = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.centre.size)

    def evaluate(self, time) -> np.ndarray:
        """Sum of the components at ``time`` (ns), per bin."""
        t = np.asarray(time, dtype=np.float64)
        return _gauss_sum(t, self.amplitude, self.centre, self.sigma)


def _gauss_sum(t, amp, mu, sig) -> np.ndarray:
    out = np.zeros(np.shape(t))
    for a, m, s in zip(amp, mu, sig):
        out += a * np.exp(-0.5 * ((t - m) / s) ** 2)
    return out


def gaussian_decomposition(waveform, time, n_max: int = 8, threshold: float | None = None,
                           min_separation_ns: float | None = None, noise=None,
                           sigma_min_ns: float | None = None) -> GaussianComponents:
    """Fit a sum of Gaussians to one waveform (least squares, lmfit).

    The model is ``sum_k a_k exp(-(t - mu_k)^2 / (2 sigma_k^2))`` evaluated at the bin centres
    (values per bin). It starts from the returns of :func:`find_returns` (with ``threshold``
    and ``min_separation_ns``), keeping the ``n_max`` most energetic: ``mu`` = return time,
    ``a`` = return amplitude, ``sigma`` from energy / amplitude. Bounds: ``a >= 0``, ``mu``
    inside the time window, ``sigma_min_ns <= sigma <=`` half the window (``sigma_min_ns``
    default a quarter bin).

    ``noise``: standard deviation of the waveform per bin (scalar or array like ``waveform``).
    When given, residuals are weighted by it and the standard errors are absolute; otherwise
    they are scaled by the reduced chi-square.

    Returns :class:`GaussianComponents` (empty when no return is found).
    """
    import lmfit

    w, t, dt = _as_waveform(waveform, time)
    if int(n_max) < 1:
        raise ValueError(f"n_max must be >= 1, got {n_max}")
    rets = find_returns(w, t, threshold, min_separation_ns)
    if rets.size == 0:
        e = np.zeros(0)
        return GaussianComponents(e, e, e, e, e, e, e, e, math.nan, True, None)
    rets = np.sort(rets[np.argsort(-rets["energy"], kind="stable")[:int(n_max)]], order="time")
    smin = 0.25 * dt if sigma_min_ns is None else float(sigma_min_ns)
    smax = max(0.5 * (t[-1] - t[0]), 2.0 * smin)
    if noise is None:
        weight = np.ones_like(w)
    else:
        sd = np.broadcast_to(np.asarray(noise, dtype=np.float64), w.shape)
        if np.any(sd <= 0.0):
            raise ValueError("noise standard deviation must be > 0 in every bin")
        weight = 1.0 / sd

    params = lmfit.Parameters()
    amax = 10.0 * max(float(np.max(np.abs(w))), 1e-300)
    root2pi = math.sqrt(2.0 * math.pi)
    for k, r in enumerate(rets):
        amp0 = max(float(r["amplitude"]), 1e-300)
        sig0 = float(np.clip(r["energy"] * dt / (amp0 * root2pi), smin * 1.01, smax * 0.99))
        params.add(f"a{k}", value=min(amp0, amax * 0.99), min=0.0, max=amax)
        params.add(f"mu{k}", value=float(r["time"]), min=float(t[0]), max=float(t[-1]))
        params.add(f"s{k}", value=sig0, min=smin, max=smax)
        params.add(f"e{k}", expr=f"a{k}*s{k}*{root2pi!r}/{dt!r}")
    n = rets.size

    def residual(p):
        v = p.valuesdict()
        model = _gauss_sum(t, [v[f"a{k}"] for k in range(n)], [v[f"mu{k}"] for k in range(n)],
                           [v[f"s{k}"] for k in range(n)])
        return (model - w) * weight

    res = lmfit.minimize(residual, params, method="leastsq", scale_covar=noise is None)

    def col(prefix, se=False):
        vals = []
        for k in range(n):
            par = res.params[f"{prefix}{k}"]
            vals.append((par.stderr if par.stderr is not None else math.nan) if se else par.value)
        return np.asarray(vals, dtype=np.float64)

    order = np.argsort(col("mu"))
    comps = {name: col(p, se)[order] for name, p, se in (
        ("centre", "mu", False), ("centre_se", "mu", True), ("amplitude", "a", False),
        ("amplitude_se", "a", True), ("sigma", "s", False), ("sigma_se", "s", True),
        ("energy", "e", False), ("energy_se", "e", True))}
    return GaussianComponents(**comps, redchi=float(res.redchi), success=bool(res.success),
                              fit=res)


# ----------------------------------------------------------------------------- RH metrics

def rh_metrics(waveform, time, ground_time: float, percentiles=(50, 98),
               cos_zenith: float = 1.0) -> np.ndarray:
    """Relative heights RH_p (m above the ground return) of one waveform.

    Convention (GEDI / LVIS): the waveform energy is accumulated from the bottom (the latest
    time) upward, and RH_p is the height above the ground at which ``p`` % of the energy lies
    below. The height of time ``t`` is ``c (ground_time - t) / 2 * cos_zenith`` (m), with
    ``ground_time`` (ns) the ground return (e.g. from :func:`ground_time`) and ``cos_zenith``
    the cosine of the beam's zenith angle (1 for a nadir beam; ``-dz`` of a downward beam), so
    energy below the ground return (half a ground pulse) gives negative heights for small ``p``:
    RH0 is the bottom of the signal, RH100 its top.

    The whole array is used (crop it to the signal first if needed); negative values (noise)
    count as 0, and each bin's energy is spread uniformly over the bin, so the cumulative is
    piecewise linear in time. ``percentiles`` in % (0-100). Returns float64 heights (m), one
    per percentile; NaN if the waveform holds no energy or ``ground_time`` is NaN.
    """
    w, t, dt = _as_waveform(waveform, time)
    p = np.atleast_1d(np.asarray(percentiles, dtype=np.float64))
    if np.any((p < 0.0) | (p > 100.0)):
        raise ValueError(f"percentiles must lie in [0, 100] %, got {percentiles}")
    w = np.where(np.isfinite(w) & (w > 0.0), w, 0.0)
    if not math.isfinite(ground_time) or not np.any(w > 0.0):
        return np.full(p.shape, math.nan)
    # cumulative energy below (later than) each bin edge, from the bottom edge upward
    below = np.concatenate([[0.0], np.cumsum(w[::-1])])
    edge = np.concatenate([[t[-1] + 0.5 * dt], t[::-1] - 0.5 * dt])   # time of those edges
    q = p / 100.0 * below[-1]
    first = int(np.argmax(below > 0.0))                 # first edge above which energy lies
    k = np.maximum(np.searchsorted(below, q, side="left"), first)
    k = np.clip(k, 1, below.size - 1)
    frac = (q - below[k - 1]) / (below[k] - below[k - 1])
    t_q = edge[k - 1] + frac * (edge[k] - edge[k - 1])
    return LIGHT_SPEED * (float(ground_time) - t_q) / 2.0 * float(cos_zenith)


# ----------------------------------------------------------------------------- xarray

def _band_dim(da) -> str | None:
    """The wavelength dimension of a lidar variable: ``laser_wavelength``,
    ``<name>_laser_wavelength``, or ``wavelength`` (results of older versions)."""
    return next((str(d) for d in da.dims if str(d) == "wavelength" or str(d).endswith("laser_wavelength")),
                None)


def _lidar_parts(ds, name: str):
    """``(waveform, time dim, pulse dim, band dim, time, bin, pulse_fwhm)`` of lidar sensor
    ``name``.

    The pulse and time dimensions are ``<name>_pulse`` and ``<name>_time``, or ``pulse`` and
    ``time`` (the first lidar of a scene); the pulse dimension is the one the per-pulse
    coordinate ``<name>_x`` lies on; the band dimension is :func:`_band_dim`'s."""
    var = variable_name(name, "waveform")
    if var not in ds:
        lidar = sorted(str(v)[:-len("_waveform")] for v in ds.data_vars
                       if str(v).endswith("_waveform"))
        raise ValueError(f"no variable {var!r} in the dataset; lidar sensors in it: "
                         f"{lidar or 'none'}")
    da = ds[var]
    bdim = _band_dim(da)
    others = [d for d in da.dims if d != bdim]
    if bdim is None or len(others) != 2:
        raise ValueError(f"{var} must have dims (pulse, laser_wavelength, time), got {da.dims}")
    xvar = f"{name}_x"
    if xvar in ds.variables and len(ds[xvar].dims) == 1 and ds[xvar].dims[0] in others:
        pdim = ds[xvar].dims[0]
    else:
        pdim = next((d for d in others if str(d).endswith("pulse")), others[0])
    tdim = next(d for d in others if d != pdim)
    time = np.asarray(ds[tdim].values, dtype=np.float64)
    dt = float(da.attrs.get("bin", _uniform_bin(time)))
    fwhm = float(da.attrs.get("pulse_fwhm", 0.0))
    return da, tdim, pdim, bdim, time, dt, fwhm


def _ground_part(ds, name: str):
    """The part of the waveform whose last scattering was on the ground (the ``hit="ground"``
    slice of ``<name>_waveform_by_hit``), or None."""
    by_hit = variable_name(name, "waveform_by_hit")
    if by_hit in ds and "hit" in ds[by_hit].dims:
        labels = [str(h) for h in ds["hit"].values]
        if "ground" in labels:
            return ds[by_hit].isel(hit=labels.index("ground")), f"{by_hit} (hit = ground)"
    return None, "last return"


def _select_wavelengths(da, bdim: str, wavelength):
    if wavelength is None:
        return da
    wl = np.atleast_1d(np.asarray(wavelength, dtype=np.float64))
    try:
        return da.sel({bdim: wl})
    except KeyError:
        raise ValueError(f"wavelength {wavelength} nm not in the result; available: "
                         f"{da[bdim].values.tolist()} nm") from None


def returns_table(ds, name: str, wavelength=None, threshold: float | None = None,
                  min_separation_ns: float | None = None, wrap: bool = False,
                  relative_threshold: float | None = None):
    """Discrete returns of every pulse and wavelength of lidar sensor ``name`` as a DataFrame.

    Uses ``<name>_waveform`` (the pulse-convolved waveform; NaN waveforms give no returns) and
    :func:`find_returns` with ``threshold`` (per bin; default ``relative_threshold`` times each
    waveform's maximum, ``relative_threshold`` by default the sensor's ``detection_threshold``,
    the waveform's attribute, else 1e-3) and ``min_separation_ns``
    (default ``max(pulse_fwhm, 2 bin)``). ``wavelength``: nm, one value or several (default
    all). ``wrap``: wrap x, y into the periodic plot ``[0, Lx) x [0, Ly)`` given by the
    dataset attribute ``plot_size_m``; otherwise positions lie on the straight, unfolded beam.

    Columns: ``pulse`` (index), ``wavelength`` (nm), ``return_number`` (1 = first, in time
    order, per pulse and wavelength), ``number_of_returns``, ``time_ns``, ``range_m``
    (``c t / 2``), ``x``, ``y``, ``z`` (m, ``laser position + direction * range``),
    ``amplitude`` (per bin), ``energy`` (received per emitted energy) and ``hit`` (what
    scattered last in the return's peak time bin: ``leaf``, ``wood`` or ``ground``, the class
    with the most energy there in ``<name>_waveform_by_hit``; empty when the dataset lacks it).
    """
    import pandas as pd

    da, tdim, pdim, bdim, time, dt, fwhm = _lidar_parts(ds, name)
    da = _select_wavelengths(da, bdim, wavelength).transpose(pdim, bdim, tdim)
    sep = max(fwhm, 2.0 * dt) if min_separation_ns is None else float(min_separation_ns)
    rel = float(da.attrs.get("detection_threshold", DEFAULT_RELATIVE_THRESHOLD)
                if relative_threshold is None else relative_threshold)
    pulses = np.asarray(ds[pdim].values)
    pos = np.column_stack([_pulse_coord(ds, f"{name}_{c}", pdim) for c in ("x", "y", "z")])
    dirs = np.column_stack([_pulse_coord(ds, f"{name}_{c}", pdim) for c in ("dx", "dy", "dz")])
    wls = np.asarray(da[bdim].values, dtype=np.float64)
    data = np.asarray(da.values, dtype=np.float64)
    by_hit, labels = None, None
    if variable_name(name, "waveform_by_hit") in ds:     # what scattered last, per time bin
        bh = _select_wavelengths(ds[variable_name(name, "waveform_by_hit")], bdim, wavelength)
        by_hit = np.asarray(bh.transpose(pdim, bdim, "hit", tdim).values, dtype=np.float64)
        labels = np.asarray(ds["hit"].values).astype(str)
    rows = {k: [] for k in ("pulse", "wavelength", "return_number", "number_of_returns",
                            "time_ns", "amplitude", "energy", "hit", "_ip")}
    for ip in range(data.shape[0]):
        for iw in range(data.shape[1]):
            r = find_returns(data[ip, iw], time, threshold, sep, rel)
            m = r.size
            rows["pulse"].append(np.full(m, pulses[ip]))
            rows["wavelength"].append(np.full(m, wls[iw]))
            rows["return_number"].append(np.arange(1, m + 1))
            rows["number_of_returns"].append(np.full(m, m))
            rows["time_ns"].append(r["time"])
            rows["amplitude"].append(r["amplitude"])
            rows["energy"].append(r["energy"])
            if by_hit is not None:    # the class with the most energy in the return's peak bin
                k = np.clip(np.rint((np.asarray(r["time"]) - time[0]) / dt).astype(np.int64), 0, time.size - 1)
                rows["hit"].append(labels[np.argmax(by_hit[ip, iw][:, k], axis=0)] if m else np.zeros(0, str))
            else:
                rows["hit"].append(np.full(m, ""))
            rows["_ip"].append(np.full(m, ip))
    cols = {k: np.concatenate(v) if v else np.zeros(0) for k, v in rows.items()}
    ip = cols.pop("_ip").astype(np.int64)
    rng = LIGHT_SPEED * cols["time_ns"] / 2.0
    xyz = pos[ip] + dirs[ip] * rng[:, None]
    if wrap:
        if "plot_size_m" not in ds.attrs:
            raise ValueError("wrap=True needs the dataset attribute plot_size_m (Lx, Ly in m)")
        lx, ly = (float(v) for v in np.asarray(ds.attrs["plot_size_m"])[:2])
        xyz[:, 0] = np.mod(xyz[:, 0], lx)
        xyz[:, 1] = np.mod(xyz[:, 1], ly)
    df = pd.DataFrame({
        "pulse": cols["pulse"].astype(pulses.dtype if pulses.size else np.int64),
        "wavelength": cols["wavelength"],
        "return_number": cols["return_number"].astype(np.int64),
        "number_of_returns": cols["number_of_returns"].astype(np.int64),
        "time_ns": cols["time_ns"], "range_m": rng,
        "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
        "amplitude": cols["amplitude"], "energy": cols["energy"], "hit": cols["hit"].astype(str)})
    return df


def _pulse_coord(ds, var: str, pdim: str) -> np.ndarray:
    if var not in ds.variables:
        raise ValueError(f"the dataset lacks the per-pulse variable {var!r} (dims ({pdim},))")
    return np.asarray(ds[var].values, dtype=np.float64).reshape(-1)


def _rh_name(name: str, p: float) -> str:
    label = f"{int(p)}" if float(p).is_integer() else f"{p:g}".replace(".", "_")
    return variable_name(name, f"rh{label}")


def waveform_metrics(ds, name: str, percentiles=(50, 98), threshold: float | None = None,
                     min_separation_ns: float | None = None):
    """Relative-height metrics per pulse and wavelength of lidar sensor ``name``.

    For each waveform in ``<name>_waveform``: the ground time (ns) is the strongest return of
    the ground part when the dataset has one (the ``hit = "ground"`` slice of
    ``<name>_waveform_by_hit``), else the last return of the waveform
    (:func:`ground_time`, with ``threshold`` and ``min_separation_ns``, default
    ``max(pulse_fwhm, 2 bin)``); then :func:`rh_metrics` with ``cos_zenith = -dz`` of the
    pulse (the beam is taken to look down onto flat ground).

    Returns a Dataset with dims (pulse, laser wavelength), both named as in the input: ``<name>_rh<p>`` (m above ground, one per percentile, e.g. ``als_rh50``,
    ``als_rh98``; ``als_rh97_5`` for 97.5) and ``<name>_ground_time`` (ns), keeping the
    per-pulse coordinates of the input; the attribute ``ground_from`` says where the ground
    time came from. NaN waveforms give NaN.
    """
    import xarray as xr

    da, tdim, pdim, bdim, time, dt, fwhm = _lidar_parts(ds, name)
    da = da.transpose(pdim, bdim, tdim)
    gda, source = _ground_part(ds, name)
    ground = None if gda is None else np.asarray(gda.transpose(pdim, bdim, tdim).values,
                                                 dtype=np.float64)
    sep = max(fwhm, 2.0 * dt) if min_separation_ns is None else float(min_separation_ns)
    cosz = -_pulse_coord(ds, f"{name}_dz", pdim)
    pct = np.atleast_1d(np.asarray(percentiles, dtype=np.float64))
    data = np.asarray(da.values, dtype=np.float64)
    npulse, nwl = data.shape[:2]
    tg = np.full((npulse, nwl), math.nan)
    rh = np.full((pct.size, npulse, nwl), math.nan)
    for ip in range(npulse):
        for iw in range(nwl):
            g = None if ground is None else ground[ip, iw]
            tg[ip, iw] = ground_time(data[ip, iw], time, g, threshold, sep)
            rh[:, ip, iw] = rh_metrics(data[ip, iw], time, tg[ip, iw], pct, cosz[ip])
    coords = {k: v for k, v in da.coords.items() if tdim not in v.dims}
    for c in ("x", "y", "z", "dx", "dy", "dz"):         # per-pulse variables, if not coords
        var = f"{name}_{c}"
        if var in ds.variables and var not in coords and ds[var].dims == (pdim,):
            coords[var] = ds[var]
    out = xr.Dataset(coords=coords)
    for p, vals in zip(pct, rh):
        out[_rh_name(name, p)] = xr.DataArray(
            vals, dims=(pdim, bdim),
            attrs={"units": "m", "long_name": f"relative height RH{p:g} above the ground return",
                   "description": f"height above ground below which {p:g} % of the waveform "
                                  "energy lies (cumulative from the bottom)",
                   "ground_from": source})
    out[variable_name(name, "ground_time")] = xr.DataArray(
        tg, dims=(pdim, bdim),
        attrs={"units": "ns", "long_name": "time of the ground return", "ground_from": source})
    return out
