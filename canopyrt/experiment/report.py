"""``report.md`` and figures of an experiment: each compared variable per case, its difference
to the reference with the standard error, and whether it is significant."""

from __future__ import annotations

import datetime
import itertools
import os

import numpy as np

from ..results.provenance import machine_description
from .runner import SIGNIFICANCE, axis_names

MAX_BANDS_LISTED = 6
"""With more bands than this the tables show the band mean (weighted by band width)."""
MAX_ENTRIES_LISTED = 24
"""A dimension longer than this (leaves, cells) is summarised by its mean, not listed."""


def _entries_reduce(val, se, dif, dse, dims):
    """Mean over every dimension longer than :data:`MAX_ENTRIES_LISTED` (besides ``variant``,
    the sweep axes and the bands), NaN entries left out; the errors in quadrature as if the
    entries were independent. Returns the four arrays, the dimensions reduced and, per
    variant, how many entries differ significantly from the reference on their own."""
    long = [d for d in val.dims if d not in ("variant", "wavelength", *dims) and val.sizes[d] > MAX_ENTRIES_LISTED]
    if not long:
        return val, se, dif, dse, [], {}
    sig = ((np.abs(dif) > SIGNIFICANCE * dse) & (dse > 0))
    counts = {str(v): (int(sig.sel(variant=v).sum()), int(sig.sel(variant=v).size)) for v in val["variant"].values}
    n = val.notnull().sum(long)

    def mean(a):
        return a.sum(long, skipna=True) / n

    def quad(a):
        return np.sqrt((a ** 2).sum(long, skipna=True)) / n
    return mean(val), quad(se), mean(dif), quad(dse), long, counts


def _band_reduce(da, widths):
    if "wavelength" not in da.dims or da.sizes["wavelength"] <= MAX_BANDS_LISTED:
        return da, False
    w = widths if widths is not None else np.ones(da.sizes["wavelength"])
    w = da["wavelength"].copy(data=np.asarray(w, dtype=float))
    return (da * w).sum("wavelength") / w.sum(), True


def _se_band_reduce(da, widths):
    if "wavelength" not in da.dims or da.sizes["wavelength"] <= MAX_BANDS_LISTED:
        return da
    w = widths if widths is not None else np.ones(da.sizes["wavelength"])
    w = da["wavelength"].copy(data=np.asarray(w, dtype=float))
    # bands of one run share photons: their errors are correlated, so add them linearly (an upper bound)
    return (da * w).sum("wavelength") / w.sum()


def write_report(exp, ds, out_dir: str, command: str) -> str:
    """Write ``report.md`` (and ``<var>.png`` for swept experiments) into ``out_dir``."""
    from .. import __version__

    os.makedirs(out_dir, exist_ok=True)
    widths = exp.cases[0].scene.spectral.widths
    dims = axis_names(exp.axes)
    lines = [f"# Experiment {exp.name}", "",
             f"- command: `{command}`",
             f"- canopyrt {__version__}; machine: {machine_description()}",
             f"- date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}",
             f"- reference variant: `{exp.reference}`; variants: {', '.join(f'`{v}`' for v in exp.variants)}",
             f"- photons per case: {_photons(exp.cases[0])}; independent seeds per case (base seed {exp.seed})",
             f"- a difference is **significant** when it exceeds {SIGNIFICANCE:g} standard errors "
             "(errors of the two independent runs added in quadrature)", ""]
    if exp.sweep:
        lines.append("Sweep: " + "; ".join(f"`{k}` = {exp.coordinate(k)}" for k in exp.sweep))
        lines.append("")
    points = list(itertools.product(*[ds[d].values for d in dims])) if dims else [()]
    for var in exp.compare:
        val, banded = _band_reduce(ds[var], widths)
        se = _se_band_reduce(ds[f"{var}_stderr"], widths)
        dif, _ = _band_reduce(ds[f"{var}_diff"], widths)
        dse = _se_band_reduce(ds[f"{var}_diff_stderr"], widths)
        lines.append(f"## {var}" + (" (mean over bands, weighted by band width)" if banded else ""))
        lines.append("")
        lines.append(f"{ds[var].attrs.get('long_name', '')} [{unit_text(ds[var])}]")
        lines.append("")
        val, se, dif, dse, long, counts = _entries_reduce(val, se, dif, dse, dims)
        if long:
            sizes = " x ".join(f"{ds.sizes[d]:,} {d}s" for d in long)
            lines.append(f"Over {sizes}: the table shows their mean (entries without a value left out; its "
                         "error treats the entries as independent); entries that differ significantly on their "
                         "own: " + ", ".join(f"`{v}` {k:,} of {n:,}" for v, (k, n) in counts.items()
                                             if v != exp.reference) + ".")
            lines.append("")
        extra = [d for d in val.dims if d not in ("variant", *dims)]
        head = dims + extra + ["variant", "value", "difference to reference", "relative", "significant"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        extra_vals = list(itertools.product(*[val[d].values for d in extra])) if extra else [()]
        for pt in points:
            for ev in extra_vals:
                sel = {**dict(zip(dims, pt)), **dict(zip(extra, ev))}
                for v in exp.variants:
                    s = {**sel, "variant": v}
                    m, e = float(val.sel(s)), float(se.sel(s))
                    cells = [f"{x:g}" if isinstance(x, (float, int, np.floating)) else str(x) for x in pt] \
                        + [f"{x:g}" if isinstance(x, float) else str(x) for x in ev]
                    if v == exp.reference:
                        cells += [f"`{v}`", _pm(m, e), "(reference)", "", ""]
                    else:
                        d, de = float(dif.sel(s)), float(dse.sel(s))
                        r = m - d                      # the reference's value
                        rel = f"{100 * d / r:+.2f} ± {100 * de / abs(r):.2f} %" if r != 0 else ""
                        sig = abs(d) > SIGNIFICANCE * de and de > 0
                        cells += [f"`{v}`", _pm(m, e), _pm(d, de, sign=True), rel,
                                  "yes" if sig else "no"]
                    lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
        if dims:
            png = f"{var}.png"
            _figure(exp, val, se, dims, var, os.path.join(out_dir, png), unit_text(ds[var]))
            lines.append(f"![{var} against {dims[0]}]({png})")
            lines.append("")
    path = os.path.join(out_dir, "report.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    return path


def _figure(exp, val, se, dims, var, path, units=""):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    x = dims[0]
    fixed = {d: val[d].values[0] for d in dims[1:]}
    for v in exp.variants:
        m = val.sel(variant=v, **fixed)
        e = se.sel(variant=v, **fixed)
        other = [d for d in m.dims if d != x]
        if other:   # a line per band, or per combination of the other dims (the first ones only)
            combos = list(itertools.product(*[m[d].values for d in other]))[:MAX_BANDS_LISTED]
            for combo in combos:
                at = dict(zip(other, combo))
                ax.errorbar(m[x].values, m.sel(at).values, yerr=e.sel(at).values,
                            marker="o", capsize=3, label=f"{v}, {', '.join(_label(c) for c in combo)}")
        else:
            ax.errorbar(m[x].values, m.values, yerr=e.values, marker="o", capsize=3, label=v)
    xu = val[x].attrs.get("units")
    ax.set(xlabel=f"{x} ({exp.axes[0]})" + (f" [{xu}]" if xu else ""), ylabel=f"{var} [{units}]" if units else var,
           title=var + (f" at {fixed}" if fixed else ""))
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=110)


def unit_text(da) -> str:
    """A variable's units for people: the CF unit, with what a ``"1"`` is a fraction of."""
    u, c = da.attrs.get("units", ""), da.attrs.get("comment", "")
    return f"{u}, {c}" if u == "1" and c else u


def _label(x) -> str:
    """A coordinate value for a legend: numbers compact, anything else as text."""
    return f"{x:g}" if isinstance(x, (int, float, np.integer, np.floating)) else str(x)


def _pm(m: float, e: float, sign: bool = False) -> str:
    """``value ± error``: fixed point for values of order 1e-3 and above, scientific below."""
    big = max(abs(m), abs(e))
    if big == 0.0 or big >= 1e-3:
        return f"{m:+.5f} ± {e:.5f}" if sign else f"{m:.5f} ± {e:.5f}"
    return f"{m:+.4e} ± {e:.2e}" if sign else f"{m:.4e} ± {e:.2e}"


def _photons(case) -> str:
    """The photon budget of a case: sun/sky photons and, per lidar, pulses x photons."""
    out = [f"{case.photons:,} sun/sky"]
    for s in case.scene.sensors:
        if s.own_passes:
            out.append(f"lidar {s.name}: {len(s.pulses)} pulses x {s.photons:,}")
    return "; ".join(out)
