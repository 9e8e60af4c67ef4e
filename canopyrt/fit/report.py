"""The report of a leaf BSDF fit: figures like Roth et al. (2021), Figs. 11-12, and a markdown summary.

:func:`fit_report` takes a fit result (the dataset :func:`canopyrt.fit.fit_btdf` /
:func:`canopyrt.fit.fit_brdf` return: one variable per parameter and its ``_stderr``,
``correlation``, ``nrmse``, ``nrmse_by_source``, ``success``, ``restarts``, ``nfev`` over
``wavelength`` in nm, optionally with a leading ``sample`` dimension) and writes, in ``out_dir``:

* ``<stem>.md``: the command and inputs, the mean NRMSE over 450-2300 nm overall and per source
  zenith (the paper's Table III), the share of successful fits, the largest parameter
  correlations at 450, 550, 650, 850, 1060, 1550 and 2050 nm (Table IV), the parameter ranges
  and the provenance (canopyrt version, machine, date); one section per sample;
* ``<stem>_nrmse.png`` (Fig. 11: NRMSE against wavelength, one line per source zenith) and
  ``<stem>_parameters.png`` (Fig. 12: each parameter against wavelength with its standard-error
  band; wavelengths whose fit failed are shaded); with several samples, one pair of figures per
  sample, ``<stem>_<sample>_nrmse.png`` and ``<stem>_<sample>_parameters.png``.

The numbers behind the tables are also available without writing anything:
:func:`mean_nrmse`, :func:`mean_nrmse_by_source`, :func:`success_share`,
:func:`correlation_table`, :func:`parameter_ranges`.

NRMSE is the root-mean-square difference between model and measurement divided by the mean
measurement (dimensionless), as in the paper. matplotlib is imported lazily and the figures are
drawn on an Agg canvas without touching ``pyplot``'s global state.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import re
import warnings

import numpy as np

NRMSE_RANGE_NM = (450.0, 2300.0)
"""Wavelength range (nm, inclusive) of the mean NRMSE, as in the paper's Table III (the detector
noise below 450 nm and above 2300 nm is left out)."""

CORRELATION_WAVELENGTHS_NM = (450.0, 550.0, 650.0, 850.0, 1060.0, 1550.0, 2050.0)
"""Wavelengths (nm) of the correlation table, as in the paper's Table IV."""

CORRELATION_TOLERANCE_NM = 5.0
"""A fitted wavelength within this distance (nm) of a table wavelength stands in for it."""

CORRELATION_THRESHOLD = 0.3
"""Parameter pairs with ``|r|`` at least this large at some table wavelength get a column."""

CORRELATION_MIN_PAIRS = 6
"""The correlation table shows at least this many pairs (the strongest), as the paper's six."""

_BOUND_RTOL = 1e-6
_LINESTYLES = ("-", "--", "-.", ":")


# ----------------------------------------------------------------------------------- helpers

def parameter_names(result):
    """The fitted parameter names of ``result``, in order: the ``parameters`` attribute (comma
    list), else the ``param`` coordinate of ``correlation``, else every variable with a matching
    ``_stderr`` variable."""
    text = str(result.attrs.get("parameters", "")).strip()
    if text:
        return [p.strip() for p in text.split(",") if p.strip()]
    if "param" in result.coords:
        return [str(p) for p in result["param"].values]
    return [v[: -len("_stderr")] for v in result.data_vars
            if str(v).endswith("_stderr") and str(v)[: -len("_stderr")] in result.data_vars]


def per_sample(result):
    """``[(name, one-sample result)]``: one entry per sample of a leading ``sample`` dimension,
    else one entry named after the ``sample`` attribute (or ``None``)."""
    if "sample" in result.dims:
        names = [str(s) for s in result["sample"].values]
        return [(name, result.isel(sample=i)) for i, name in enumerate(names)]
    name = result.attrs.get("sample")
    return [(str(name) if name not in (None, "") else None, result)]


def _wavelengths(res):
    return np.asarray(res["wavelength"].values, dtype=np.float64)


def _in_range(wl, lo_hi):
    lo, hi = lo_hi
    return (wl >= lo) & (wl <= hi)


def _fmt(x, digits=4):
    """A number for a table: ``-`` for NaN/None, else ``digits`` significant digits."""
    if x is None:
        return "-"
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(x):
        return "-"
    if x == 0.0:
        return "0"
    return f"{x:.{digits}g}"


def _fmt_r(r):
    """A correlation coefficient with sign and two decimals, ``-`` for NaN."""
    return f"{float(r):+.2f}" if r is not None and math.isfinite(float(r)) else "-"


def _fmt_wl(w):
    return f"{float(w):g}"


def _runs(mask):
    """``[(start, stop)]`` index ranges (stop exclusive) where the boolean ``mask`` is True."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], m.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def _ranges_text(wl, mask, limit=12):
    """The wavelengths where ``mask`` holds as compact ranges: ``"350-372, 1405 nm"``."""
    parts = []
    for a, b in _runs(mask):
        parts.append(_fmt_wl(wl[a]) if b - a == 1 else f"{_fmt_wl(wl[a])}-{_fmt_wl(wl[b - 1])}")
    if not parts:
        return "none"
    more = f" and {len(parts) - limit} more ranges" if len(parts) > limit else ""
    return ", ".join(parts[:limit]) + more + " nm"


def _success(res):
    """Usable fits: converged (``success``) and no fitted parameter at a bound (``at_bound``)."""
    ok = (np.asarray(res["success"].values).astype(bool) if "success" in res
          else np.ones(res.sizes["wavelength"], dtype=bool))
    if "at_bound" in res:
        ok = ok & ~np.asarray(res["at_bound"].values).astype(bool)
    return ok


# ----------------------------------------------------------------------------------- numbers

def mean_nrmse(result, wavelength_range=NRMSE_RANGE_NM):
    """Mean of ``nrmse`` (dimensionless) over the fitted wavelengths inside ``wavelength_range``
    (nm, inclusive; default 450-2300 nm as in the paper's Table III), ignoring NaN (fits that
    produced no value). Returns a float (NaN when no finite value is in range), or a dict
    ``{sample: float}`` when ``result`` has a ``sample`` dimension."""
    if "sample" in result.dims:
        return {name: mean_nrmse(r, wavelength_range) for name, r in per_sample(result)}
    wl = _wavelengths(result)
    vals = np.asarray(result["nrmse"].values, dtype=np.float64)[_in_range(wl, wavelength_range)]
    vals = vals[np.isfinite(vals)]
    return float(np.mean(vals)) if vals.size else float("nan")


def mean_nrmse_by_source(result, wavelength_range=NRMSE_RANGE_NM):
    """``{theta_i (deg): mean NRMSE over wavelength_range}`` from ``nrmse_by_source`` (NaN
    ignored) for a one-sample result; ``{}`` if the result has no ``nrmse_by_source``."""
    if "nrmse_by_source" not in result:
        return {}
    wl = _wavelengths(result)
    sel = _in_range(wl, wavelength_range)
    da = result["nrmse_by_source"].transpose("wavelength", "theta_i")
    vals = np.asarray(da.values, dtype=np.float64)[sel]
    out = {}
    for j, t in enumerate(np.asarray(da["theta_i"].values, dtype=np.float64)):
        col = vals[:, j]
        col = col[np.isfinite(col)]
        out[float(t)] = float(np.mean(col)) if col.size else float("nan")
    return out


def success_share(result):
    """Fraction (0..1) of fitted wavelengths whose fit is usable: converged (``success``) with
    no fitted parameter at a bound (``at_bound``); a dict per sample when ``result`` has a
    ``sample`` dimension."""
    if "sample" in result.dims:
        return {name: success_share(r) for name, r in per_sample(result)}
    ok = _success(result)
    return float(np.mean(ok)) if ok.size else float("nan")


def flag_share(result, flag: str):
    """Fraction (0..1) of fitted wavelengths where the boolean variable ``flag`` (``success``:
    converged; ``at_bound``) is true; NaN without it; a dict per sample with a ``sample``
    dimension."""
    if "sample" in result.dims:
        return {name: flag_share(r, flag) for name, r in per_sample(result)}
    if flag not in result or not result.sizes["wavelength"]:
        return float("nan")
    return float(np.mean(np.asarray(result[flag].values).astype(bool)))


def _pairs(names):
    return [(names[i], names[j]) for i in range(len(names)) for j in range(i + 1, len(names))]


def correlation_table(result, wavelengths=CORRELATION_WAVELENGTHS_NM, tolerance=CORRELATION_TOLERANCE_NM,
                      threshold=CORRELATION_THRESHOLD, min_pairs=CORRELATION_MIN_PAIRS):
    """The largest parameter correlations at the table wavelengths (the paper's Table IV), for a
    one-sample result.

    Each wavelength of ``wavelengths`` (nm) is represented by the nearest fitted wavelength within
    ``tolerance`` nm, or left out. The pair columns are those with ``|r| >= threshold`` at one or
    more of the rows, topped up with the next strongest pairs to at least ``min_pairs`` columns,
    ordered by decreasing mean ``|r|`` over the rows. Returns a dict: ``rows`` (list of dicts with
    ``target`` and ``wavelength`` in nm, ``values`` = ``{pair: r}`` over all pairs, ``top`` = the
    pair with the largest finite ``|r|`` or ``None``), ``pairs`` (the chosen columns, as
    ``(p, q)`` tuples), ``mean`` (``{pair: mean r over rows}``)."""
    names = parameter_names(result)
    pairs = _pairs(names)
    wl = _wavelengths(result)
    rows = []
    if "correlation" in result and wl.size and pairs:
        corr = result["correlation"].transpose("wavelength", "param", "param2")
        pidx = {str(p): i for i, p in enumerate(corr["param"].values)}
        qidx = {str(p): i for i, p in enumerate(corr["param2"].values)}
        mat = np.asarray(corr.values, dtype=np.float64)
        for target in wavelengths:
            k = int(np.argmin(np.abs(wl - float(target))))
            if abs(wl[k] - float(target)) > tolerance:
                continue
            values = {}
            for p, q in pairs:
                r = mat[k, pidx[p], qidx[q]] if p in pidx and q in qidx else np.nan
                values[(p, q)] = float(r)
            finite = [(abs(r), pq) for pq, r in values.items() if math.isfinite(r)]
            top = max(finite)[1] if finite else None
            rows.append({"target": float(target), "wavelength": float(wl[k]), "values": values,
                         "top": top})

    def mean_abs(pq):
        v = [abs(r["values"][pq]) for r in rows if math.isfinite(r["values"][pq])]
        return float(np.mean(v)) if v else -1.0

    def max_abs(pq):
        v = [abs(r["values"][pq]) for r in rows if math.isfinite(r["values"][pq])]
        return max(v) if v else -1.0

    ranked = sorted(pairs, key=lambda pq: (-mean_abs(pq), pairs.index(pq)))
    chosen = [pq for pq in ranked if max_abs(pq) >= threshold]
    for pq in sorted(pairs, key=lambda pq: (-max_abs(pq), pairs.index(pq))):
        if len(chosen) >= min_pairs:
            break
        if pq not in chosen and max_abs(pq) >= 0.0:
            chosen.append(pq)
    chosen.sort(key=lambda pq: (-mean_abs(pq), pairs.index(pq)))
    mean = {}
    for pq in chosen:
        v = [r["values"][pq] for r in rows if math.isfinite(r["values"][pq])]
        mean[pq] = float(np.mean(v)) if v else float("nan")
    return {"rows": rows, "pairs": chosen, "mean": mean}


def parameter_ranges(result):
    """Per parameter of a one-sample result: ``{name: dict}`` with ``min``, ``median``, ``max``
    over the successful fits (all fits if none succeeded; NaN ignored), ``lower``/``upper`` (the
    fit bounds from the ``lower_<p>``/``upper_<p>`` attributes, NaN if absent), ``at_bound`` (how
    many fitted wavelengths lie on a bound, relative 1e-6) and ``median_stderr``."""
    ok = _success(result)
    out = {}
    for p in parameter_names(result):
        v = np.asarray(result[p].values, dtype=np.float64)
        use = v[ok] if ok.any() else v
        use = use[np.isfinite(use)]
        lo = float(result.attrs.get(f"lower_{p}", np.nan))
        hi = float(result.attrs.get(f"upper_{p}", np.nan))
        fin = v[np.isfinite(v)]
        at = 0
        for b in (lo, hi):
            if math.isfinite(b):
                at += int(np.count_nonzero(np.abs(fin - b) <= _BOUND_RTOL * max(1.0, abs(b))))
        se = np.asarray(result[f"{p}_stderr"].values, dtype=np.float64) if f"{p}_stderr" in result else np.array([])
        se = se[np.isfinite(se)]
        out[p] = {"min": float(np.min(use)) if use.size else float("nan"),
                  "median": float(np.median(use)) if use.size else float("nan"),
                  "max": float(np.max(use)) if use.size else float("nan"),
                  "lower": lo, "upper": hi, "at_bound": at,
                  "median_stderr": float(np.median(se)) if se.size else float("nan")}
    return out


# ----------------------------------------------------------------------------------- figures

def _new_figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _cell_edges(wl):
    """Edges halfway between wavelengths (the outer ones half a spacing out), for shading."""
    if wl.size == 1:
        return np.array([wl[0] - 0.5, wl[0] + 0.5])
    mid = 0.5 * (wl[1:] + wl[:-1])
    return np.concatenate([[wl[0] - (mid[0] - wl[0])], mid, [wl[-1] + (wl[-1] - mid[-1])]])


def _shade_failures(ax, wl, ok, label=True):
    edges = _cell_edges(wl)
    first = True
    for a, b in _runs(~ok):
        ax.axvspan(edges[a], edges[b], color="tab:red", alpha=0.15, lw=0,
                   label="fit failed" if (label and first) else None)
        first = False


def _title(kind, sample, result):
    model = str(result.attrs.get("model", "")).upper() or "model"
    who = f"sample {sample}" if sample else str(result.attrs.get("source", "")) or "fit"
    return f"{model} fit, {who}: {kind}"


def _use_log(values):
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v) & (v > 0)]
    return v.size > 1 and float(v.max()) / float(v.min()) > 30.0


def nrmse_figure(result, measurements=None, sample=None, log=None):
    """Fig. 11 style: NRMSE (dimensionless) against wavelength (nm) for a one-sample result,
    one line per source zenith (``nrmse_by_source``) and the overall ``nrmse`` in black (and
    ``nrmse_sample``, RMSE over the sample's mean, dotted red: it does not explode where the
    signal vanishes); the
    range outside 450-2300 nm is greyed, failed fits shaded. ``log``: logarithmic y axis (default:
    when the values span more than a factor 30). With ``measurements`` (format of
    :func:`canopyrt.fit.read_measurements`), a lower panel shows the mean measured value per
    source zenith, to tell a poor fit from a weak signal. Returns a matplotlib ``Figure``."""
    from matplotlib import colormaps

    wl = _wavelengths(result)
    ok = _success(result)
    meas = _measurement_means(measurements, sample, wl) if measurements is not None else None
    fig = _new_figure((8.0, 6.6 if meas is not None else 4.4))
    if meas is not None:
        ax, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=(2.2, 1.0))
    else:
        ax, ax2 = fig.subplots(1, 1), None
    marker = "o" if wl.size <= 40 else None
    thetas = np.array([])
    if "nrmse_by_source" in result:
        da = result["nrmse_by_source"].transpose("wavelength", "theta_i")
        thetas = np.asarray(da["theta_i"].values, dtype=np.float64)
    # one colour and line style per source zenith, the same in both panels
    every = np.unique(np.concatenate([thetas, list(meas[2]) if meas is not None else []]))
    palette = colormaps["viridis"](np.linspace(0.0, 0.85, max(1, every.size)))
    style = {float(t): (palette[j], _LINESTYLES[j % len(_LINESTYLES)]) for j, t in enumerate(every)}
    all_vals = [np.asarray(result["nrmse"].values, dtype=np.float64)]
    for j, t in enumerate(thetas):
        y = np.asarray(da.values[:, j], dtype=np.float64)
        if not np.isfinite(y).any():
            continue       # a source zenith of another sample (a multi-sample result's shared axis)
        all_vals.append(y)
        c, ls = style[float(t)]
        ax.plot(wl, y, color=c, linestyle=ls, lw=1.0, marker=marker, ms=3, label=f"θi = {t:g}°")
    ax.plot(wl, all_vals[0], color="black", lw=1.2, marker=marker, ms=3, label="all views")
    if "nrmse_sample" in result:       # the same residuals over one scale: finite where the signal vanishes
        ax.plot(wl, np.asarray(result["nrmse_sample"].values, dtype=np.float64), color="tab:red", lw=1.0,
                ls=":", label="all views, RMSE / the sample's mean")
    if log is None:
        log = _use_log(np.concatenate(all_vals))
    if log:
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0.0)
    _shade_failures(ax, wl, ok)
    lo, hi = NRMSE_RANGE_NM
    if wl.min() < lo:
        ax.axvspan(wl.min(), lo, color="grey", alpha=0.12, lw=0, label="outside 450-2300 nm")
    if wl.max() > hi:
        ax.axvspan(hi, wl.max(), color="grey", alpha=0.12, lw=0,
                   label=None if wl.min() < lo else "outside 450-2300 nm")
    ax.set_ylabel("NRMSE (RMSE / mean)")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(fontsize=8, ncols=2)
    ax.set_title(_title("NRMSE against wavelength (cf. Roth et al. 2021, Fig. 11)", sample, result),
                 fontsize=9)
    if ax2 is not None:
        q, mwl, means = meas
        mmark = "o" if mwl.size <= 40 else None
        for t, y in means.items():
            c, ls = style[float(t)]
            ax2.plot(mwl, y, color=c, linestyle=ls, lw=1.0, marker=mmark, ms=3, label=f"θi = {t:g}°")
        ax2.set_ylabel(f"mean measured {q.upper()}")
        ax2.grid(True, alpha=0.3)
        ax2.set_ylim(bottom=0.0)
        ax2.legend(fontsize=7, ncols=2)
        ax2.set_xlabel("wavelength (nm)")
    else:
        ax.set_xlabel("wavelength (nm)")
    return fig


def _measurement_means(measurements, sample, wl):
    """``(quantity, wavelengths, {theta_i: mean measured value})`` over the measured wavelengths
    within the fitted range ``wl`` (nm), for the views of ``sample`` (all views if ``sample`` is
    None or not among them); None when the measurements hold neither bctf nor bcrf."""
    q = str(measurements.attrs.get("quantity", "bctf"))
    if q not in measurements:
        q = "bctf" if "bctf" in measurements else ("bcrf" if "bcrf" in measurements else None)
    if q is None:
        return None
    ds = measurements
    if sample is not None and "sample" in ds.coords:
        keep = np.asarray(ds["sample"].values).astype(str) == str(sample)
        if keep.any():
            ds = ds.isel(view=np.flatnonzero(keep))
    mwl = np.asarray(ds["wavelength"].values, dtype=np.float64)
    inside = (mwl >= wl.min()) & (mwl <= wl.max()) if wl.size else np.ones(mwl.shape, bool)
    data = np.asarray(ds[q].transpose("view", "wavelength").values, dtype=np.float64)[:, inside]
    ti = np.asarray(ds["theta_i"].values, dtype=np.float64)
    out = {}
    for t in np.unique(ti):
        with _quiet_nanmean():
            out[float(t)] = np.nanmean(data[ti == t], axis=0)
    return q, mwl[inside], out


class _quiet_nanmean:
    """Silence numpy's 'Mean of empty slice' warning (all-NaN wavelengths give NaN)."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)
        return self

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


_PARAM_LABEL = {"kL": "kL (Lambertian transmittance)", "n": "n (refractive index)",
                "alpha": "α (GGX roughness)", "alpha2": "α2 (weight of the rough-front slab)",
                "beta": "β (optical depth)", "kd": "kd (diffuse reflectance)",
                "ks": "ks (specular scale)", "alpha_y": "α_y (GGX roughness across)",
                "sigma": "σ (Oren-Nayar roughness, rad)", "alpha_b": "α_b (second lobe's roughness)",
                "w_b": "w_b (second lobe's share)", "masking": "masking (× the lobe's roughness)"}


def _attr_float(result, key, default):
    try:
        v = float(result.attrs.get(key, default))
    except (TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


def parameters_figure(result, sample=None):
    """Fig. 12 style: each fitted parameter against wavelength (nm) for a one-sample result, with
    a ±1 standard-error band (``<p>_stderr``, over the usable fits only and clipped to the fit
    bounds), the fit bounds as dashed lines and fits that are not usable (not converged, or a
    parameter at a bound) shaded red. Returns a matplotlib ``Figure``."""
    names = parameter_names(result)
    wl = _wavelengths(result)
    ok = _success(result)
    ncols = 3 if len(names) > 4 else 2
    nrows = max(1, math.ceil(len(names) / ncols))
    fig = _new_figure((4.0 * ncols, 3.0 * nrows + 0.4))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    marker = "o" if wl.size <= 40 else None
    for ax, p in zip(axes, names):
        y = np.asarray(result[p].values, dtype=np.float64)
        ax.plot(wl, y, color="tab:blue", lw=1.1, marker=marker, ms=3, label=p)
        if f"{p}_stderr" in result:
            # the band only where the fit is usable, and clipped to the fit bounds: a failed or
            # pinned fit's standard error means nothing and can reach 1e15, which would set the axis
            se = np.asarray(result[f"{p}_stderr"].values, dtype=np.float64)
            good = np.isfinite(se) & np.isfinite(y) & ok
            lo_b, hi_b = (_attr_float(result, f"{k}_{p}", d) for k, d in (("lower", -np.inf), ("upper", np.inf)))
            if good.any():
                ax.fill_between(wl, np.maximum(y - np.where(good, se, 0), lo_b),
                                np.minimum(y + np.where(good, se, 0), hi_b), where=good,
                                color="tab:blue", alpha=0.25, lw=0, label="± 1 std. error")
        # the fit bounds, drawn when they are near the values (a far bound would squash the curve)
        fin = y[np.isfinite(y)]
        ylo, yhi = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0)
        reach = 0.5 * max(yhi - ylo, 0.1 * max(abs(ylo), abs(yhi)), 1e-12)
        first = True
        for key in ("lower", "upper"):
            b = result.attrs.get(f"{key}_{p}")
            try:
                b = float(b)
            except (TypeError, ValueError):
                continue
            if math.isfinite(b) and ylo - reach <= b <= yhi + reach:
                ax.axhline(b, color="grey", ls="--", lw=0.8, label="fit bound" if first else None)
                first = False
        _shade_failures(ax, wl, ok)
        ax.ticklabel_format(axis="y", useOffset=False)
        if yhi - ylo < 1e-6 * max(1.0, abs(yhi)):       # a held or tied value: a readable span about it
            pad = max(0.05 * abs(yhi), 0.01)
            ax.set_ylim(ylo - pad, yhi + pad)
        ax.set_title(_PARAM_LABEL.get(p, p), fontsize=9)
        ax.set_xlabel("wavelength (nm)")
        ax.grid(True, alpha=0.3)
    for ax in axes[len(names):]:
        ax.set_visible(False)
    if names:
        axes[0].legend(fontsize=7)  # every panel has the same lines, bands and shading
    fig.suptitle(_title("parameters against wavelength (cf. Roth et al. 2021, Fig. 12)", sample, result),
                 fontsize=9)
    return fig


# ----------------------------------------------------------------------------------- markdown

def _safe(name):
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("_") or "sample"


def _md_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _pair_label(pq):
    return f"{pq[0]}, {pq[1]}"


def _inputs_section(result, measurements, command):
    a = result.attrs
    lines = ["## Inputs", ""]
    if command:
        lines += ["Command:", "", "```", str(command), "```", ""]
    rows = [("model", a.get("model", "?")), ("parameters", a.get("parameters", ",".join(parameter_names(result)))),
            ("source", a.get("source", "?"))]
    if "sample" in result.dims:
        rows.append(("samples", ", ".join(str(s) for s in result["sample"].values)))
    elif a.get("sample") not in (None, ""):
        rows.append(("sample", a.get("sample")))
    wl = _wavelengths(result)
    if wl.size:
        step = np.diff(wl)
        step_txt = f", step {_fmt_wl(np.median(step))} nm" if step.size else ""
        rows.append(("fitted wavelengths", f"{wl.size} ({_fmt_wl(wl[0])}-{_fmt_wl(wl[-1])} nm{step_txt})"))
    sm = a.get("smoothing_nm", 0)
    rows.append(("moving average", f"{_fmt(sm)} nm" if sm not in (None, "", 0, 0.0) else "none"))
    rows.append(("IQR outlier removal", "yes" if str(a.get("outlier_removal", 0)) in ("1", "True", "true") else "no"))
    thr = a.get("stability_threshold")
    rows.append(("stability threshold on n", "off" if thr in (None, "", 0, 0.0) else _fmt(thr)))
    inits = [f"{p} = {_fmt(a[f'init_{p}'])}" for p in parameter_names(result) if f"init_{p}" in a
             and f"fixed_{p}" not in a]
    if inits:
        rows.append(("initial values", ", ".join(inits)))
    if measurements is not None:
        ma = measurements.attrs
        q = str(ma.get("quantity", ""))
        rows.append(("measurements", f"{ma.get('source', '?')} ({q.upper() or '?'}, "
                                     f"{measurements.sizes.get('view', 0)} views, "
                                     f"{measurements.sizes.get('wavelength', 0)} wavelengths)"))
        if "theta_i" in measurements.coords:
            ti = np.asarray(measurements["theta_i"].values, dtype=np.float64)
            counts = ", ".join(f"{t:g}° ({int(np.count_nonzero(ti == t))} views)" for t in np.unique(ti))
            rows.append(("source zeniths", counts))
        if "sample" in measurements.coords:
            rows.append(("measured samples", ", ".join(sorted({str(s) for s in measurements["sample"].values}))))
    lines.append(_md_table(("item", "value"), rows))
    return lines


def _sample_section(name, res, figures, level="##"):
    lines = []
    head = f"{level} Sample {name}" if name is not None else f"{level} Fit quality"
    lines += [head, ""]
    sub = level + "#"
    wl = _wavelengths(res)
    ok = _success(res)
    lo, hi = NRMSE_RANGE_NM
    inrange = _in_range(wl, NRMSE_RANGE_NM)
    m = mean_nrmse(res)
    # Table III
    lines += [f"{sub} Mean NRMSE, {lo:g}-{hi:g} nm (cf. Table III)", ""]
    n_in = int(np.count_nonzero(inrange & np.isfinite(np.asarray(res["nrmse"].values, dtype=float))))
    if n_in:
        rows = [("all views", _fmt(m), n_in)]
        for t, v in mean_nrmse_by_source(res).items():
            rows.append((f"θi = {t:g}°", _fmt(v), n_in))
        lines.append(_md_table(("views", "mean NRMSE", "wavelengths"), rows))
    else:
        allm = mean_nrmse(res, (-np.inf, np.inf))
        lines.append(f"No fitted wavelength lies in {lo:g}-{hi:g} nm; the mean NRMSE over all "
                     f"{wl.size} fitted wavelengths is {_fmt(allm)}.")
    lines.append("")
    # success
    share = success_share(res)
    lines += [f"{sub} Fit success", "",
              f"Successful fits: {int(ok.sum())} of {ok.size} wavelengths ({100 * share:.1f} %)."
              if ok.size else "No wavelength was fitted."]
    if ok.size and "at_bound" in res:
        lines.append(f"Converged: {100 * flag_share(res, 'success'):.1f} %; with a fitted parameter at a "
                     f"bound: {100 * flag_share(res, 'at_bound'):.1f} % (successful: converged and at no bound).")
    if ok.size and not ok.all():
        lines.append(f"Failed at: {_ranges_text(wl, ~ok)}.")
    if "restarts" in res:
        r = np.asarray(res["restarts"].values)
        lines.append(f"Stability restarts: {int(np.count_nonzero(r > 0))} wavelengths restarted, "
                     f"{int(r.sum())} restarts in all.")
    if "nfev" in res:
        nf = np.asarray(res["nfev"].values, dtype=float)
        if nf.size:
            lines.append(f"Function evaluations per wavelength: median {np.median(nf):g}, max {nf.max():g}.")
    if "views_excluded" in res:
        lines.append(f"Views left out near the source (within {_fmt(res.attrs.get('exclude_near_source_deg'))}° "
                     f"of its direction, where the instrument shades the spot it measures): "
                     f"{int(res['views_excluded'].values)}.")
    lines.append("")
    # what the views cannot identify
    if "correlation" in res and "param" in res.coords:
        from .identifiability import identifiability

        held = [p for p in str(res.attrs.get("held", "")).split(",") if p]
        fixed = [f"{p} = {_fmt(res.attrs[f'fixed_{p}'])}" for p in parameter_names(res)
                 if f"fixed_{p}" in res.attrs and p not in held]
        found = identifiability(res)
        lines += [f"{sub} Identifiability", ""]
        if held:
            lines.append("Held by the model (not fitted): " + ", ".join(
                f"{p} = {_fmt(res.attrs[f'fixed_{p}'])}" for p in held if f"fixed_{p}" in res.attrs)
                + f" (--free {' '.join(held)} to fit: one source zenith cannot tell it from n).")
        if fixed:
            lines.append(f"Fixed (not fitted): {', '.join(fixed)}.")
        if "tilt" in res:
            lines.append(_tilt_text(res))
        if "fold" in res:
            lines.append(_fold_text(res))
        lines += [f"- {f.message()}" for f in found] if found else [
            "The views separate every fitted parameter: no pair has |r| >= 0.95, and none lies on a bound, "
            "at half the wavelengths or more."]
        lines.append("")
    # Table IV
    tab = correlation_table(res)
    lines += [f"{sub} Largest parameter correlations (cf. Table IV)", ""]
    if tab["rows"]:
        header = ["wavelength (nm)", *[_pair_label(pq) for pq in tab["pairs"]], "strongest pair"]
        rows = []
        for r in tab["rows"]:
            wtxt = _fmt_wl(r["target"])
            if abs(r["wavelength"] - r["target"]) > 1e-9:
                wtxt += f" (fit at {_fmt_wl(r['wavelength'])})"
            top = r["top"]
            toptxt = f"{_pair_label(top)} ({r['values'][top]:+.3f})" if top else "-"
            rows.append([wtxt, *[_fmt_r(r["values"][pq]) for pq in tab["pairs"]], toptxt])
        rows.append(["mean", *[_fmt_r(tab["mean"][pq]) for pq in tab["pairs"]], ""])
        lines.append(_md_table(header, rows))
        lines += ["", f"Columns: pairs with |r| >= {CORRELATION_THRESHOLD:g} at one or more of these "
                      f"wavelengths (at least the {CORRELATION_MIN_PAIRS} strongest), by decreasing mean |r|; "
                      f"a table wavelength is represented by the nearest fitted one within "
                      f"{CORRELATION_TOLERANCE_NM:g} nm."]
    else:
        lines.append("None of 450, 550, 650, 850, 1060, 1550, 2050 nm was fitted (within "
                     f"{CORRELATION_TOLERANCE_NM:g} nm), or the result has no correlations.")
    lines.append("")
    # ranges
    pr = parameter_ranges(res)
    lines += [f"{sub} Parameter ranges", ""]
    rows = [(p, _fmt(d["min"]), _fmt(d["median"]), _fmt(d["max"]), _fmt(d["median_stderr"]),
             f"{_fmt(d['lower'])} .. {_fmt(d['upper'])}", d["at_bound"]) for p, d in pr.items()]
    lines.append(_md_table(("parameter", "min", "median", "max", "median std. error", "bounds",
                            "wavelengths at a bound"), rows))
    lines += ["", "(min / median / max over the successful fits.)", ""]
    # figures
    if figures:
        lines += [f"{sub} Figures", ""]
        for label, path in figures:
            lines.append(f"![{label}]({os.path.basename(path)})")
            lines.append("")
    return lines


def _tilt_text(res):
    """One sentence on the sample's fitted tilt (:mod:`canopyrt.fit.tilt`)."""
    d, a = float(res["tilt"].values), float(res["tilt_azimuth"].values)
    sd, sa = float(res["tilt_stderr"].values), float(res["tilt_azimuth_stderr"].values)
    err = (lambda v: f" ± {v:.2f}°" if np.isfinite(v) else "")
    return (f"Sample tilt (fitted, one value for all wavelengths): {d:.2f}°{err(sd)} toward azimuth "
            f"{a:.1f}°{err(sa)} (0° = toward the source); the parameters are in the leaf's own frame.")


def _fold_text(res):
    """One sentence on the sample's fitted fold (:mod:`canopyrt.fit.fold`)."""
    d, a = float(res["fold"].values), float(res["fold_azimuth"].values)
    sd, sa = float(res["fold_stderr"].values), float(res["fold_azimuth_stderr"].values)
    err = (lambda v: f" ± {v:.2f}°" if np.isfinite(v) else "")
    return (f"Sample fold (fitted, one value for all wavelengths): each half leans {d:.2f}°{err(sd)} from "
            f"the mean normal, about a line at azimuth {a:.1f}°{err(sa)} (0° = toward the source); the "
            "parameters are those of either flat half.")


def _provenance(result):
    from .. import __version__

    cpus = os.cpu_count()
    rows = [("canopyrt (report)", __version__),
            ("canopyrt (fit)", result.attrs.get("canopyrt_version", "?")),
            ("fit created", result.attrs.get("created", "?")),
            ("report written", _dt.datetime.now().astimezone().isoformat(timespec="seconds")),
            ("machine", f"{platform.node() or '?'} ({platform.system()} {platform.release()}, "
                        f"{platform.machine()}, {cpus} CPUs)"),
            ("python", platform.python_version())]
    return ["## Provenance", "", _md_table(("item", "value"), rows), ""]


MAX_SAMPLE_FIGURES = 12
"""With more samples than this, ``figures="auto"`` writes the summary figure only."""


def summary_figure(result):
    """For a result with a ``sample`` dimension: per sample, the median NRMSE over 450-2300 nm
    (``nrmse`` and, where present, ``nrmse_sample``) and the share of usable fits, samples sorted
    by NRMSE; and per parameter its median over the samples' usable fits against wavelength with
    the 10-90 % range. Returns a matplotlib ``Figure``."""
    names = parameter_names(result)
    rows = per_sample(result)
    lo_nm, hi_nm = NRMSE_RANGE_NM

    def med(r, var):
        if var not in r:
            return np.nan
        wl = _wavelengths(r)
        v = np.asarray(r[var].values, dtype=np.float64)[_in_range(wl, NRMSE_RANGE_NM)]
        v = v[np.isfinite(v)]
        return float(np.median(v)) if v.size else np.nan

    stats = sorted(((med(r, "nrmse"), med(r, "nrmse_sample"), success_share(r), n) for n, r in rows),
                   key=lambda t: (not np.isfinite(t[0]), t[0]))
    ncols = 3 if len(names) > 4 else 2
    nrows = 1 + max(1, math.ceil(len(names) / ncols))
    fig = _new_figure((4.0 * ncols, 2.8 * nrows + 0.6))
    grid = fig.add_gridspec(nrows, ncols)
    ax = fig.add_subplot(grid[0, :])
    x = np.arange(len(stats))
    ax.plot(x, [t[0] for t in stats], "o", ms=3, color="black", label="median NRMSE (RMSE / mean)")
    if any(np.isfinite(t[1]) for t in stats):
        ax.plot(x, [t[1] for t in stats], "s", ms=3, color="tab:red", mfc="none",
                label="median RMSE / the sample's mean")
    ax.set_ylabel(f"median over {lo_nm:g}-{hi_nm:g} nm")
    ax.set_xlabel(f"samples ({len(stats)}), sorted by median NRMSE")
    ax.grid(True, alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(x, [100 * t[2] for t in stats], "-", lw=0.8, color="tab:green", label="usable fits (%)")
    ax2.set_ylim(0, 105)
    ax2.set_ylabel("usable fits (%)", color="tab:green")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    wl = _wavelengths(result)
    for k, p in enumerate(names):
        a = fig.add_subplot(grid[1 + k // ncols, k % ncols])
        v = np.stack([np.where(_success(r), np.asarray(r[p].values, dtype=np.float64), np.nan) for _, r in rows])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            q10, q50, q90 = np.nanpercentile(v, [10, 50, 90], axis=0)
        a.fill_between(wl, q10, q90, color="tab:blue", alpha=0.25, lw=0, label="10-90 % of samples")
        a.plot(wl, q50, color="tab:blue", lw=1.0, label="median")
        a.set_title(_PARAM_LABEL.get(p, p), fontsize=9)
        a.set_xlabel("wavelength (nm)")
        a.grid(True, alpha=0.3)
        if k == 0:
            a.legend(fontsize=7)
    fig.suptitle(_title("samples at a glance (usable fits: converged, at no bound)", None, result), fontsize=9)
    return fig


def fit_report(result, measurements=None, out_dir=".", stem="fit", *, command=None, dpi=110,
               figures="auto"):
    """Write the figures and the markdown report of a fit result; returns ``{name: path}``.

    ``result``: a fit result dataset (see the module docstring); a leading ``sample`` dimension
    gives one section (and one pair of figures) per sample. ``measurements``: optionally the
    measurement dataset that was fitted (adds its description to the inputs section and a
    measured-signal panel to the NRMSE figure). ``out_dir``: existing or creatable folder;
    ``stem``: file name stem. ``command``: the command line to quote (default: the result's
    ``command`` attribute). ``dpi``: figure resolution.

    ``figures``: ``"all"`` (two figures per sample), ``"summary"`` (for several samples, one
    figure of them all: :func:`summary_figure`, and the per-sample table) or ``"auto"``
    (``"summary"`` above :data:`MAX_SAMPLE_FIGURES` samples, else ``"all"``).

    Keys of the returned dict: ``"markdown"``; per sample, ``"nrmse"``/``"parameters"``
    (single sample) or ``"nrmse/<sample>"``/``"parameters/<sample>"`` (several samples, all
    figures); ``"summary"`` (several samples, summary only)."""
    if figures not in ("auto", "all", "summary"):
        raise ValueError(f"figures must be 'auto', 'all' or 'summary', not {figures!r}")
    if "nrmse" not in result or "wavelength" not in result.dims:
        raise ValueError("this is not a fit result: it needs an 'nrmse' variable over 'wavelength' "
                         "(the dataset fit_btdf / fit_brdf return)")
    missing = [p for p in parameter_names(result) if p not in result]
    if missing:
        raise ValueError(f"the fit result lacks the parameter variables {', '.join(missing)}")
    os.makedirs(out_dir, exist_ok=True)
    if command is None:
        command = result.attrs.get("command")
    multi = "sample" in result.dims
    if figures == "auto":
        figures = "summary" if multi and result.sizes["sample"] > MAX_SAMPLE_FIGURES else "all"
    summary = multi and figures == "summary"
    paths = {}
    sections = []
    if summary:
        f_sum = os.path.join(out_dir, f"{stem}_summary.png")
        summary_figure(result).savefig(f_sum, dpi=dpi)
        paths["summary"] = f_sum
    for name, res in ([] if summary else per_sample(result)):
        suffix = f"_{_safe(name)}" if multi else ""
        f_nrmse = os.path.join(out_dir, f"{stem}{suffix}_nrmse.png")
        fig = nrmse_figure(res, measurements, sample=name)
        fig.savefig(f_nrmse, dpi=dpi)
        f_par = os.path.join(out_dir, f"{stem}{suffix}_parameters.png")
        fig = parameters_figure(res, sample=name)
        fig.savefig(f_par, dpi=dpi)
        key = f"/{name}" if multi else ""
        paths[f"nrmse{key}"] = f_nrmse
        paths[f"parameters{key}"] = f_par
        figs = [("NRMSE against wavelength", f_nrmse), ("parameters against wavelength", f_par)]
        sections += _sample_section(name if multi or name else None, res, figs)
    model = str(result.attrs.get("model", "")).upper() or "leaf BSDF"
    lines = [f"# {model} fit report: {stem}", ""]
    if multi:
        rows = [(name, _fmt(mean_nrmse(r)), f"{100 * success_share(r):.1f} %") for name, r in per_sample(result)]
        if summary:
            rows = [(*row, f"{100 * flag_share(r, 'success'):.1f} %", f"{100 * flag_share(r, 'at_bound'):.1f} %")
                    for row, (_, r) in zip(rows, per_sample(result))]
            lines += [f"![samples at a glance]({os.path.basename(paths['summary'])})", "",
                      f"{result.sizes['sample']} samples: one summary figure (per-sample figures with "
                      "figures='all', or canopyrt fit --report-figures all).", ""]
            head = ("sample", "mean NRMSE 450-2300 nm", "successful fits", "converged", "a parameter at a bound")
        else:
            head = ("sample", "mean NRMSE 450-2300 nm", "successful fits")
        if "views_excluded" in result:
            head = (*head, f"views left out within {_fmt(result.attrs.get('exclude_near_source_deg'))}° of the source")
            rows = [(*row, str(int(r["views_excluded"].values))) for row, (_, r) in zip(rows, per_sample(result))]
        lines += ["Samples fitted:", "", _md_table(head, rows), ""]
    lines += _inputs_section(result, measurements, command)
    lines.append("")
    lines += sections
    lines += _provenance(result)
    md = os.path.join(out_dir, f"{stem}.md")
    with open(md, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines).rstrip() + "\n")
    paths = {"markdown": md, **paths}
    return paths
