"""Where the adopted fit still misses measured leaves: its residuals view by view.

    python3 experiments/real_leaf_fits/residuals.py DATASET_DIR [--leaves 30] [--wavelengths 550,860,1650,1950]

Fits ``--leaves`` leaves of the PROSPECULAR hemispherical set (read from your copy, as ``run.py``
does) with the model the study adopts, ``canopyrt.fit.fit_brdf(anisotropic=True, tilt=True,
exclude_near_source=15)``, every 10 nm from 450 to 2300 nm (the tilt from 16 of them), and
evaluates the fitted model at every measured view in each leaf's own frame
(:func:`canopyrt.fit.tilt.to_leaf_frame`, the fit's own rescaling). The residual of a view is
``(model - measured) / mean measured`` of its leaf and wavelength. Reported per wavelength:

* the median over leaves per view, as a table over view zenith and azimuth (what all leaves
  share: a model error, or the instrument's);
* the same against the angle between view and source (the shade the goniometer casts);
* the RMS of the shared part against the RMS of all residuals (how much of the NRMSE is common
  to the leaves, and how much each leaf's own).

Writes ``residuals_hemispherical.md`` beside this script (or in ``--out``).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import tempfile
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

NEAR_SOURCE_DEG = 15.0


def residual_table(ds, res, leaves, wavelengths):
    """Rows ``(leaf, wavelength, theta_o, phi_o, angle to source, residual, near, measured,
    diffuse, specular)`` of every view: the residual (model - measured), the measured value and
    the model's two parts (the diffuse term, the model less its lobe, which is ``kd`` for a
    Lambertian base; and the lobe alone, the model with ``kd = 0``) each relative to the leaf's
    mean over the views the fit used; ``near``: a view within :data:`NEAR_SOURCE_DEG` of the source, which the
    fit left out."""
    from canopyrt.fit import kernels as K
    from canopyrt.fit.engine import near_source
    from canopyrt.fit.tilt import to_leaf_frame

    names = str(res.attrs["parameters"]).split(",")
    rows = []
    for s in leaves:
        sub = ds.isel(view=np.asarray(ds["sample"].values).astype(str) == s)
        r = res.sel(sample=s) if "sample" in res.dims else res
        ti, to, po = (np.asarray(sub[k].values, float) for k in ("theta_i", "theta_o", "phi_o"))
        dirs = K.goniometer_dirs(ti, to, po, transmission=False)
        keep = ~near_source(dirs, NEAR_SOURCE_DEG)
        t, a = float(r["tilt"]), np.radians(float(r["tilt_azimuth"]))
        g = np.degrees(np.arccos(np.clip(np.cos(np.radians(ti)) * np.cos(np.radians(to))
                                         + np.sin(np.radians(ti)) * np.sin(np.radians(to)) * np.cos(np.radians(po)),
                                         -1.0, 1.0)))
        for w in wavelengths:
            y = np.asarray(sub["bcrf"].sel(wavelength=w).values, float)
            d2, y2, _ = to_leaf_frame(dirs, y, t * np.cos(a), t * np.sin(a))
            p = np.array([float(r[k].sel(wavelength=w)) for k in names])
            m = np.empty(d2.shape[0])
            K.bcrf_model(d2, p, m)
            lobe = np.empty(d2.shape[0])
            K.bcrf_model(d2, np.where(np.array(names) == "kd", 0.0, p), lobe)
            ok = np.isfinite(y2)
            mean = np.mean(y2[ok & keep])
            rows += [(s, w, to[k], po[k], g[k], (m[k] - y2[k]) / mean, not keep[k], y2[k] / mean,
                      (m[k] - lobe[k]) / mean, lobe[k] / mean) for k in np.flatnonzero(ok)]
    return rows


def adopted_fit(dataset_dir, count):
    """``(leaves, measurements, fit)``: ``count`` leaves of the hemispherical set (spread over
    the species, read from ``dataset_dir``) and the adopted fit of them every 10 nm over
    450-2300 nm (the tilt from 16 of those wavelengths)."""
    import xarray as xr

    import prospecular
    from canopyrt.fit import fit_brdf
    from run import leaves_of

    leaves = leaves_of(dataset_dir, "hemispherical", count)
    with tempfile.TemporaryDirectory() as tmp:
        meas = os.path.join(tmp, "leaves.nc")
        prospecular.convert(dataset_dir, meas, "hemispherical", leaves, progress=False)
        ds = xr.open_dataset(meas).load()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fit_brdf(ds, wavelengths=np.arange(450.0, 2301.0, 10.0), anisotropic=True, tilt=True,
                       exclude_near_source=NEAR_SOURCE_DEG, progress=False)
    return leaves, ds, res


def write_report(out, name, lines):
    """Write ``lines`` as the markdown file ``name`` in the folder ``out`` (made if missing) and
    print them; its path."""
    os.makedirs(out, exist_ok=True)
    md = os.path.join(out, name)
    with open(md, "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {md}")
    return md


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset_dir")
    ap.add_argument("--leaves", type=int, default=30)
    ap.add_argument("--wavelengths", default="550,860,1650,1950", help="nm, multiples of 10 in 450-2300")
    ap.add_argument("--out", default=HERE)
    args = ap.parse_args(argv)
    wls = [float(x) for x in args.wavelengths.split(",")]
    if any(w % 10 or not 450 <= w <= 2300 for w in wls):
        ap.error("--wavelengths: give multiples of 10 nm within 450-2300 (the fitted grid)")

    leaves, ds, res = adopted_fit(args.dataset_dir, args.leaves)
    rows = residual_table(ds, res, leaves, wls)
    near = np.array([r[6] for r in rows], bool)
    g_all, rel_all, wl_all = (np.array([r[k] for r in rows], float) for k in (4, 5, 1))
    rows = [r for r in rows if not r[6]]
    leaf = np.array([r[0] for r in rows])
    wl, to, po, g, rel = (np.array([r[k] for r in rows], float) for k in range(1, 6))

    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# Residuals of the adopted fit, view by view", "",
             f"Produced by `python3 experiments/real_leaf_fits/residuals.py DATASET_DIR --leaves {args.leaves} "
             f"--wavelengths {args.wavelengths}` on {platform.machine()} ({os.cpu_count()} cores), {stamp}. "
             f"The PROSPECULAR hemispherical set (Li, Sun, Lu and Omasa 2023, the user's copy), {len(leaves)} "
             "leaves; the fit `fit_brdf(anisotropic=True, tilt=True, exclude_near_source=15)` every 10 nm "
             "over 450-2300 nm; residual = (model - measured) / the leaf's mean measured value, in %, "
             "in each leaf's own frame. Views within 15 deg of the source are left out, as by the fit.", ""]
    lines += ["## What the leaves share, and what is each leaf's own", "",
              "| wavelength | RMS of all residuals | RMS of the median over leaves per view | shared share |",
              "|---|---|---|---|"]
    for w in wls:
        sel = wl == w
        views = {}
        for t, p, x in zip(to[sel], po[sel], rel[sel]):
            views.setdefault((t, p), []).append(x)
        shared = np.array([np.median(v) for v in views.values() if len(v) >= len(leaves) // 2])
        tot = float(np.sqrt(np.mean(rel[sel] ** 2)))
        sh = float(np.sqrt(np.mean(shared ** 2)))
        lines.append(f"| {w:g} nm | {100 * tot:.1f} % | {100 * sh:.1f} % | {100 * sh ** 2 / tot ** 2:.0f} % of the "
                     "mean square |")
    lines += ["", "## By the angle between view and source (median over leaves and views, %)", "",
              "| angle to the source | views | " + " | ".join(f"{w:g} nm" for w in wls) + " |",
              "|---|---|" + "---|" * len(wls)]
    cells = [f"{100 * np.median(rel_all[near & (wl_all == w)]):+.1f}" if np.any(near & (wl_all == w)) else "-"
             for w in wls]
    lines.append(f"| 0-{NEAR_SOURCE_DEG:g} deg (left out of the fit) | {int(np.sum(near & (wl_all == wls[0])))} | "
                 + " | ".join(cells) + " |")
    bins = np.arange(15.0, 100.0, 10.0)
    for lo in bins:
        sel = (g >= lo) & (g < lo + 10.0)
        if not sel.any():
            continue
        cells = [f"{100 * np.median(rel[sel & (wl == w)]):+.1f}" if np.any(sel & (wl == w)) else "-" for w in wls]
        lines.append(f"| {lo:g}-{lo + 10:g} deg | {int(np.sum(sel & (wl == wls[0])))} | " + " | ".join(cells) + " |")
    lines += ["", "At the views left out (model minus measurement, % of the leaf's mean; positive: the view reads "
                  "darker than the model):", "",
              "| wavelength | median | 10th-90th percentile | darker than the model |", "|---|---|---|---|"]
    for w in wls:
        v = 100 * rel_all[near & (wl_all == w)]
        if v.size:
            p10, p50, p90 = np.percentile(v, [10, 50, 90])
            lines.append(f"| {w:g} nm | {p50:+.1f} | {p10:+.1f} to {p90:+.1f} | {100 * np.mean(v > 0):.0f} % |")
    for w in wls:
        sel = wl == w
        zs, azs = sorted(set(to[sel])), sorted(set(po[sel]))
        lines += ["", f"## {w:g} nm: median over leaves, by view zenith (rows) and azimuth from the source (columns), %",
                  "", "| theta_o \\ phi_o | " + " | ".join(f"{a:g}" for a in azs) + " |",
                  "|---|" + "---|" * len(azs)]
        for z in zs:
            cells = []
            for a in azs:
                v = rel[sel & (to == z) & (po == a)]
                cells.append(f"{100 * np.median(v):+.1f}" if v.size >= len(leaves) // 2 else "")
            lines.append(f"| {z:g} | " + " | ".join(cells) + " |")
    lines += ["", "Leaves: " + ", ".join(sorted(set(leaf))) + "."]
    write_report(args.out, "residuals_hemispherical.md", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
