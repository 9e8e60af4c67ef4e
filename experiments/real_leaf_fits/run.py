"""How canopyrt's leaf BRDF fit does on real measured leaves, and what its options change.

    python3 experiments/real_leaf_fits/run.py DATASET_DIR [--leaves 30] [--set principal]

``DATASET_DIR`` is the ``Dataset`` folder of the PROSPECULAR repository (see ``prospecular.py``
beside this script: the measured workbooks are public but unlicensed, so canopyrt ships none of
them and nothing is fetched; they are read from where you put them). ``--leaves`` leaves, spread
over the species, are converted to a measurement file in a temporary folder and fitted over all
their 2,101 wavelengths (400-2500 nm) with ``canopyrt.fit.fit_brdf`` on all cores, thirteen ways (a fourteenth on request):

* ``ks and n free``: every parameter fitted at every wavelength (``free=("ks",)``);
* ``n fixed at 1.5, ks free``: the cuticle's refractive index held instead (``fixed={"n": 1.5}``);
* ``default: ks held at 1``: the fit's default, the lobe's size set by ``n`` alone
  (:data:`canopyrt.fit.brdf.HELD`), which one source zenith per leaf can identify;
* ``default, tilt fitted``: the same with each leaf's tilt fitted (``tilt=True``): its mean
  normal leaning from the goniometer's axis, one value per leaf (:mod:`canopyrt.fit.tilt`);
* ``..., near-source views left out``: the default and the tilted fit again without the views
  within :data:`NEAR_SOURCE_DEG` of the source (``exclude_near_source``), where the instrument
  shades the spot it measures;
* ``anisotropic, ...``: the anisotropic lobe (``anisotropic=True``: roughness ``alpha`` along the
  principal plane, ``alpha_y`` across it), without and with the tilt, near-source views left out;
* ``..., Oren-Nayar base, sigma one per leaf``: the default and the last on a rough diffuse base
  (``extended=True, tie="sigma"``), near-source views left out: Oren and Nayar's roughness, one
  value per leaf (a property of its surface, the same at every wavelength), found by the profile
  over 64 wavelengths (:mod:`canopyrt.fit.tie`);
* ``the same with each leaf's fold fitted``: the last with the leaf as two flat halves leaning
  apart across its midrib (``fold=True``, :mod:`canopyrt.fit.fold`), one fold per leaf found
  after its tilt;
* ``..., Oren-Nayar base and masking, one each per leaf``: the default and the anisotropic, tilted
  fit on a rough base with the lobes' masking roughness (``tie=("sigma", "masking")``, found
  jointly, the masking's search on its logarithm): structures coarser than the glinting facets
  hide them toward grazing views;
* ``the same with a second lobe, ...`` (only with ``--only``, see :data:`ON_REQUEST`): a second
  GGX lobe beside it, its roughness tied per leaf with ``sigma`` (found jointly), its share
  ``w_b`` fitted per wavelength.

Per configuration: the wall time, the median over leaves of the median NRMSE over 450-2300 nm,
the share of wavelengths that converged, that are usable (converged and at no bound) and that
end with a parameter on a bound. Writes ``report_<set>.md`` and ``nrmse_by_configuration_<set>.png``
beside this script (or in ``--out``); the candidate lobes are compared by ``candidates.py``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import tempfile
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

NEAR_SOURCE_DEG = 15.0
"""Views within this angle of the source are left out in the configurations that say so: on these
leaves they read darker than the fitted leaf, 3-5 % in the median outside the water bands (the
goniometer's shadow on the spot it measures; ``residuals.py`` measures it)."""

CONFIGS = {
    "ks and n free": {"free": ("ks",)},
    "n fixed at 1.5, ks free": {"fixed": {"n": 1.5}, "free": ("ks",)},
    "default: ks held at 1": {},
    "default, tilt fitted": {"tilt": True},
    "default, near-source views left out": {"exclude_near_source": NEAR_SOURCE_DEG},
    "default, tilt fitted, near-source views left out": {"tilt": True, "exclude_near_source": NEAR_SOURCE_DEG},
    "anisotropic, near-source views left out": {"anisotropic": True, "exclude_near_source": NEAR_SOURCE_DEG},
    "anisotropic, tilt fitted, near-source views left out": {"anisotropic": True, "tilt": True,
                                                              "exclude_near_source": NEAR_SOURCE_DEG},
    "default, near-source views left out, Oren-Nayar base, sigma one per leaf": {
        "exclude_near_source": NEAR_SOURCE_DEG, "extended": True, "tie": "sigma"},
    "anisotropic, tilt fitted, near-source views left out, Oren-Nayar base, sigma one per leaf": {
                                                             "anisotropic": True, "tilt": True,
                                                             "exclude_near_source": NEAR_SOURCE_DEG,
                                                             "extended": True, "tie": "sigma"},
    "the same with each leaf's fold fitted": {
        "anisotropic": True, "tilt": True, "fold": True, "exclude_near_source": NEAR_SOURCE_DEG,
        "extended": True, "tie": "sigma"},
    "default, near-source views left out, Oren-Nayar base and masking, one each per leaf": {
        "exclude_near_source": NEAR_SOURCE_DEG, "extended": True, "tie": ("sigma", "masking")},
    "anisotropic, tilt fitted, near-source views left out, Oren-Nayar base and masking, one each per leaf": {
        "anisotropic": True, "tilt": True, "exclude_near_source": NEAR_SOURCE_DEG, "extended": True,
        "tie": ("sigma", "masking")},
    "the same with a second lobe, its roughness one per leaf, its share per wavelength": {
        "anisotropic": True, "tilt": True, "exclude_near_source": NEAR_SOURCE_DEG, "extended": True,
        "tie": ("sigma", "alpha_b"), "free": ("w_b",), "init": {"w_b": 0.2}},
}

ON_REQUEST = ("the same with a second lobe, its roughness one per leaf, its share per wavelength",)
"""Configurations run only when ``--only`` names them: every per-wavelength fit with a free second
lobe is started twice (19 minutes for 30 leaves over the hemisphere on 2 cores), and the principal
plane cannot identify its tilt."""


def cpu_seconds():
    """``(machine, own)``: CPU seconds the whole machine has been busy (``/proc/stat``, NaN where
    there is none) and those of this process and its finished children (the fit's workers)."""
    import resource

    own = sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
              for f in ("ru_utime", "ru_stime"))
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
        busy = (v[0] + v[1] + v[2] + v[5] + v[6] + v[7]) / os.sysconf("SC_CLK_TCK")   # all but idle, iowait
    except (OSError, ValueError, IndexError):
        busy = float("nan")
    return busy, own


def leaves_of(dataset_dir, which, count):
    """``count`` leaf names of the set, spread over its species."""
    import prospecular

    geo = prospecular.geometry(dataset_dir, which)
    return prospecular.spread_over_species(((n, sp) for n, (sp, _, _) in geo.items()), count)


def bounds_hit(res):
    """Which fitted parameter ends on which bound, as a share of all fits (as the engine's
    ``at_bound``: within ``PIN_RTOL`` of the bound range, of its logarithm's for the result's
    ``log_scale`` parameters), e.g. ``"n upper 6.1 %"``."""
    from canopyrt.fit.engine import PIN_RTOL, log_scaled

    parts = []
    logs = str(res.attrs.get("log_scale", "")).split(",")
    for p in str(res.attrs["parameters"]).split(","):
        if f"fixed_{p}" in res.attrs:
            continue
        v, lo, hi = log_scaled(res[p].values, float(res.attrs[f"lower_{p}"]), float(res.attrs[f"upper_{p}"]),
                               p in logs)
        lo, hi = float(lo), float(hi)
        tol = PIN_RTOL * (hi - lo)
        for side, hit in (("lower", v - lo < tol), ("upper", hi - v < tol)):
            share = np.count_nonzero(hit & np.isfinite(v)) / v.size
            if share >= 0.0005:
                parts.append(f"{p} {side} {100 * share:.1f} %")
    return ", ".join(parts) or "none"


def tied_values(res, name):
    """``(name, values per leaf, lower bound, upper bound)`` of a parameter tied per leaf."""
    from canopyrt.fit.report import per_sample

    v = np.array([float(np.nanmedian(r[name].values)) for _, r in per_sample(res)])
    return name, v, float(res.attrs[f"lower_{name}"]), float(res.attrs[f"upper_{name}"])


def on_bounds(v, lo, hi, log_scale=False):
    """``(at the lower, at the upper)`` masks of values ``v`` in ``[lo, hi]``, as the engine judges a
    bound (within ``PIN_RTOL`` of the range, of its logarithm's for a log-scale parameter)."""
    from canopyrt.fit.engine import PIN_RTOL, log_scaled

    x, a, b = log_scaled(v, lo, hi, log_scale)
    tol = PIN_RTOL * (float(b) - float(a))
    return x - a < tol, b - x < tol


def _median(v):
    """The median of the finite values of ``v``; NaN (quietly) when there is none."""
    v = np.asarray(v, float)
    return float(np.median(v[np.isfinite(v)])) if np.isfinite(v).any() else float("nan")


def summary(res):
    from canopyrt.fit.report import flag_share, per_sample, success_share

    med, conv, usable, bound = [], [], [], []
    for _, r in per_sample(res):
        d = r.sel(wavelength=slice(450, 2300))
        v = d["nrmse"].values
        med.append(float(np.nanmedian(v)) if np.isfinite(v).any() else np.nan)
        conv.append(flag_share(d, "success"))
        usable.append(success_share(d))
        bound.append(flag_share(d, "at_bound"))
    tilt = np.atleast_1d(res["tilt"].values) if "tilt" in res else np.array([np.nan])
    fold = np.atleast_1d(res["fold"].values) if "fold" in res else np.array([np.nan])
    return {"bounds hit": bounds_hit(res.sel(wavelength=slice(450, 2300))),
            "median tilt (deg)": _median(tilt), "median fold (deg)": _median(fold),
            "median NRMSE": float(np.nanmedian(med)), "90th pct NRMSE": float(np.nanpercentile(med, 90)),
            "converged": float(np.mean(conv)), "usable": float(np.mean(usable)), "on a bound": float(np.mean(bound)),
            "views excluded": ((int(np.min(res["views_excluded"].values)), int(np.max(res["views_excluded"].values)))
                               if "views_excluded" in res and res.attrs.get("exclude_near_source_deg", 0) else None)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset_dir")
    ap.add_argument("--leaves", type=int, default=30)
    ap.add_argument("--set", dest="which", default="principal", choices=("principal", "hemispherical"))
    ap.add_argument("--out", default=HERE)
    ap.add_argument("--only", default=None,
                    help="configuration names separated by ';' (default: all but those of ON_REQUEST)")
    args = ap.parse_args(argv)
    configs = ({k: v for k, v in CONFIGS.items() if k not in ON_REQUEST} if not args.only
               else {k.strip(): CONFIGS[k.strip()] for k in args.only.split(";")})
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import prospecular
    from canopyrt.fit import IdentifiabilityWarning, fit_brdf

    os.makedirs(args.out, exist_ok=True)      # before the fits: their report must have somewhere to go
    leaves = leaves_of(args.dataset_dir, args.which, args.leaves)
    rows, spectra, ties, folds = [], {}, {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        meas = os.path.join(tmp, "leaves.nc")
        t0 = time.perf_counter()
        prospecular.convert(args.dataset_dir, meas, args.which, leaves, progress=False)
        t_read = time.perf_counter() - t0
        for name, kw in configs.items():
            busy0, own0 = cpu_seconds()
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", IdentifiabilityWarning)
                res = fit_brdf(meas, progress=False, **kw)
            took = time.perf_counter() - t0
            busy1, own1 = cpu_seconds()
            other = max(0.0, (busy1 - busy0) - (own1 - own0))   # CPU seconds other processes took meanwhile
            rows.append((name, took, other, summary(res)))
            if kw.get("tie"):
                tie = (kw["tie"],) if isinstance(kw["tie"], str) else kw["tie"]
                ties[name] = [tied_values(res, p) for p in tie]
            if kw.get("fold"):
                folds[name] = tuple(np.atleast_1d(res[k].values) for k in ("fold", "fold_stderr", "fold_azimuth"))
            spectra[name] = (res["wavelength"].values, np.nanmedian(res["nrmse"].values, axis=0))
            print(f"{name}: {took:.0f} s (others {other:.0f} CPU s), " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k}: {v}"
                                                          for k, v in rows[-1][3].items()), flush=True)
    fig, ax = plt.subplots(figsize=(8, 5.5))
    colours = plt.cm.tab20(np.r_[0:20:2, 1:20:2] / 20.0 + 0.025)     # 20 distinct: dark shades first
    for k, (name, (wl, y)) in enumerate(spectra.items()):
        ax.plot(wl, y, lw=1.0, label=name, color=colours[k % 20])
    ax.set_yscale("log")
    ax.set_xlabel("wavelength (nm)")
    ax.set_ylabel("median NRMSE over the leaves")
    ax.axvspan(400, 450, color="grey", alpha=0.12, lw=0)
    ax.axvspan(2300, 2500, color="grey", alpha=0.12, lw=0, label="outside 450-2300 nm")
    ax.grid(True, alpha=0.3, which="both")
    # below the axes: ten curves leave no corner free
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    ax.set_title(f"Leaf BRDF fitted to {len(leaves)} measured leaves ({args.which} set)", fontsize=9)
    fig.tight_layout()
    png = os.path.join(args.out, f"nrmse_by_configuration_{args.which}.png")
    fig.savefig(png, dpi=110)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# The leaf BRDF fit on real measured leaves", "",
             f"Produced by `python3 experiments/real_leaf_fits/run.py DATASET_DIR --leaves {args.leaves} --set "
             f"{args.which}` on {platform.machine()} ({os.cpu_count()} cores), {stamp}. Data: the PROSPECULAR "
             f"{args.which} set (Li, Sun, Lu and Omasa 2023), read from the user's copy (not shipped); "
             f"{len(leaves)} leaves spread over the species, all 2,101 wavelengths (400-2500 nm), one source "
             f"zenith per leaf. Reading the workbooks took {t_read:.0f} s.", "",
             "| configuration | wall time | other processes' CPU | median NRMSE 450-2300 nm (median over leaves) | "
             "90th percentile | converged | usable (converged, at no bound) | a parameter on a bound | which | "
             "median tilt | median fold |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {n} | {t:.0f} s | " + ("-" if not np.isfinite(ld) else f"{ld:.0f} s")
              + f" | {s['median NRMSE']:.4f} | {s['90th pct NRMSE']:.4f} | {100 * s['converged']:.1f} % | "
              f"{100 * s['usable']:.1f} % | {100 * s['on a bound']:.1f} % | {s['bounds hit']} | "
              + ("-" if not np.isfinite(s["median tilt (deg)"]) else f"{s['median tilt (deg)']:.1f} deg") + " | "
              + ("-" if not np.isfinite(s["median fold (deg)"]) else f"{s['median fold (deg)']:.1f} deg") + " |"
              for n, t, ld, s in rows]
    lines += ["", "Other processes' CPU: the CPU seconds the rest of the machine used while the configuration ran "
                  f"(its {os.cpu_count()} cores' busy time from /proc/stat less this run's own): near 0, the wall "
                  "time is the fit's own; a large share of the wall time means the fit was sharing the cores."]
    excluded = [s["views excluded"] for _, _, _, s in rows if s["views excluded"] is not None]
    if excluded:
        lo, hi = min(e[0] for e in excluded), max(e[1] for e in excluded)
        lines += ["", f"Left out near the source: the views within {NEAR_SOURCE_DEG:g} deg of the source's direction "
                      f"({lo}-{hi} per leaf), where the goniometer shades the spot it measures "
                      "(`residuals.py` shows the model's residuals there and just beyond)."]
    from canopyrt.fit.engine import BRDF_EXT

    log_params = BRDF_EXT.log_scale
    for name, found in ties.items():
        how = ("the profile over 64 wavelengths" if len(found) == 1 else
               f"{' and '.join(p for p, *_ in found)} found jointly, the profile over 24 wavelengths")
        parts = []
        for p, v, lo, hi in found:
            low, high = on_bounds(v, lo, hi, p in log_params)
            parts.append(f"{p} median {np.median(v):.3g} (range {np.min(v):.2g}-{np.max(v):.2g}; "
                         f"{int(np.sum(low))} of {v.size} leaves at the lower bound {lo:g}, "
                         f"{int(np.sum(high))} at the upper {hi:g})")
        lines += ["", f"`{name}`: one value per leaf ({how}, `canopyrt.fit.tie`): " + "; ".join(parts)
                  + ". A tied value on the lower bound is the plain model (those leaves' views ask for no "
                    "rough base, second lobe or coarser masking; the `which` column counts their wavelengths). The "
                    "per-wavelength fits do not vary a tied value, so it never makes one of them 'on a bound'."]
    for name, (fold, se, line) in folds.items():
        lines += ["", f"`{name}`: each leaf's fold (`canopyrt.fit.fold`, one per leaf, after its tilt): each half "
                      f"leans {np.median(fold):.1f} deg from the mean normal in the median (range "
                      f"{np.min(fold):.1f}-{np.max(fold):.1f} deg; {int(np.sum(fold < 0.5))} of {fold.size} leaves "
                      f"below 0.5 deg), with a median standard error of {np.nanmedian(se):.2f} deg "
                      f"({int(np.sum(~np.isfinite(se)))} without one: a flat profile or the 20 deg limit); the fold "
                      f"lines lie at azimuths {', '.join(f'{a:.0f}' for a in np.sort(line))} deg (0 and 180: along "
                      "the principal plane)."]
    if args.which == "principal" and any(kw.get("anisotropic") for kw in configs.values()):
        lines += ["", "In the principal plane the anisotropic lobe's `alpha_y` only scales the in-plane lobe (the "
                      "distribution's normalisation), as `n` does through Fresnel: the fit warns that these views "
                      "cannot separate them, and the anisotropic rows show what that freedom absorbs, not the "
                      "leaves' anisotropy."]
    if args.which == "principal" and any(kw.get("tilt") for kw in configs.values()):
        lines += ["", "With views in the principal plane only, the tilt is not identified (the fit warns: a tilt "
                      "across the plane does not change these views, and one within it trades against the lobe's "
                      "shape). The tilted fit's lower NRMSE here comes from leaning each leaf by the median tilt "
                      "above to mimic a specular lobe that falls off beyond the mirror faster than GGX's: read it "
                      "as the model's error, not as the leaves' mounting."]
    if args.which == "principal" and any(kw.get("fold") for kw in configs.values()):
        lines += ["", "Nor is a fold (the fit warns): its two halves lean across the plane and out of it alike, "
                      "and the fold row's folds are what the lobe's shape left over."]
    lines += ["", f"![median NRMSE against wavelength]({os.path.basename(png)})", "",
              "Leaves: " + ", ".join(leaves) + ".", "",
              "Targets of issue 23 (for the model the project adopts): median NRMSE <= 0.02 over 450-2300 nm with "
              ">= 95 % of the wavelengths converged and at no bound the user did not set; 30 leaves x 2101 "
              "wavelengths in <= 5 minutes on 2 cores."]
    md = os.path.join(args.out, f"report_{args.which}.md")
    with open(md, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {md}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
