"""Under-canopy PAR: fitted leaves against their bi-Lambertian twins in four canopies.

    python3 experiments/par_under_canopy/run.py            # full: 4 experiments x 8 cases
    python3 experiments/par_under_canopy/run.py --photons 20000 --out /tmp/par   # a quick version

Runs the experiment files beside this script (``canopyrt experiment`` would do the same, one
at a time), then writes ``report.md`` and ``transmitted_par.png`` here (or in ``--out``): the
summary table per canopy and sky, the conclusions in words (from the numbers, by this script),
the command and the machine. Each experiment's own report is in ``results/<canopy>/``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CANOPIES = ("maple", "oak", "sweetgum", "rami")
TITLES = {"maple": "maple stand", "oak": "oak stand", "sweetgum": "sweetgum stand",
          "rami": "RAMI-style disks, maple leaves"}


def main(argv=None) -> int:
    from canopyrt import __version__
    from canopyrt.commands import count_type
    from canopyrt.experiment import run_experiment
    from canopyrt.results.provenance import machine_description

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=count_type(1), help="photons per case (default: the files' 300,000)")
    ap.add_argument("--out", default=HERE, help="where report.md and the figure go (default: here)")
    ap.add_argument("--canopies", nargs="+", default=list(CANOPIES), choices=CANOPIES)
    args = ap.parse_args(argv)
    rows = []
    results = {}
    for name in args.canopies:
        exp_path = os.path.join(HERE, f"{name}.toml")
        data = None
        if args.photons:
            import tomllib
            with open(exp_path, "rb") as fh:
                data = tomllib.load(fh)
            data["photons"] = args.photons
            if isinstance(data.get("scene"), str):
                data["scene"] = os.path.join(HERE, data["scene"])
        out = os.path.join(args.out, "results", name)
        print(f"== {name}", flush=True)
        ds = run_experiment(data if data else exp_path, out_dir=out, progress=False, base_dir=HERE,
                            command=f"python3 experiments/par_under_canopy/run.py {' '.join(sys.argv[1:])}")
        print(f"   {ds.attrs['cases']} cases", flush=True)
        results[name] = ds
        for sky in ds["sky"].values:
            s = ds.sel(sky=sky)
            lam, fit = (float(s.transmitted_par.sel(variant=v)) for v in ("lambertian", "fitted"))
            d = float(s.transmitted_par_diff.sel(variant="fitted"))
            de = float(s.transmitted_par_diff_stderr.sel(variant="fitted"))
            rows.append(dict(canopy=name, sky=str(sky), lam=lam, fit=fit, d=d, de=de,
                             rel=100 * d / lam, rel_se=100 * de / lam,
                             sig=bool(s.transmitted_par_significant.sel(variant="fitted")),
                             diff_lam=float(s.ground_par_diffuse_share.sel(variant="lambertian")),
                             diff_fit=float(s.ground_par_diffuse_share.sel(variant="fitted")),
                             cv_lam=float(s.understory_par_cv.sel(variant="lambertian")),
                             cv_fit=float(s.understory_par_cv.sel(variant="fitted")),
                             fleck_lam=float(s.understory_sunfleck_fraction.sel(variant="lambertian").isel(understory_threshold=-1)),
                             fleck_fit=float(s.understory_sunfleck_fraction.sel(variant="fitted").isel(understory_threshold=-1))))
    photons = results[args.canopies[0]].attrs["photons_per_case"]
    _figure(rows, os.path.join(args.out, "transmitted_par.png"))
    lines = ["# Under-canopy PAR: fitted leaves against their bi-Lambertian twins", ""]
    lines += _conclusions(rows)
    lines += ["", f"- command: `python3 experiments/par_under_canopy/run.py {' '.join(sys.argv[1:])}`",
              f"- canopyrt {__version__}; machine: {machine_description()}",
              f"- date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}",
              f"- {photons:,} photons per case, independent seeds; PAR = 15 bands of 20 nm over 400-700 nm, "
              "flat incident photon spectrum; sun cases 20 % diffuse (isotropic), overcast = CIE standard overcast",
              "- the shipped leaf sets are surrogates (PROSPECT-D energy, angular parameters after Roth et al.); "
              "see `canopyrt.leaves`", "",
              "| canopy | sky | transmitted PAR, Lambertian | fitted | fitted - Lambertian | relative | significant (3 s.e.) "
              "| diffuse share at ground (L / F) | spatial CV (L / F) | area > 50 % of incident PAR (L / F) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {TITLES[r['canopy']]} | {r['sky']} | {r['lam']:.4f} | {r['fit']:.4f} | "
                     f"{r['d']:+.4f} ± {r['de']:.4f} | {r['rel']:+.2f} ± {r['rel_se']:.2f} % | "
                     f"{'yes' if r['sig'] else 'no'} | {r['diff_lam']:.3f} / {r['diff_fit']:.3f} | "
                     f"{r['cv_lam']:.3f} / {r['cv_fit']:.3f} | {r['fleck_lam']:.3f} / {r['fleck_fit']:.3f} |")
    lines += ["", "The spatial CV is over the 0.5 m cells of the ground map and includes their Monte Carlo "
              "noise; the per-canopy reports in `results/<canopy>/report.md` have every compared variable "
              "with its error, including the vertical profiles of absorbed PAR.", "",
              "![transmitted PAR](transmitted_par.png)", ""]
    with open(os.path.join(args.out, "report.md"), "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    print(f"wrote {os.path.join(args.out, 'report.md')}")
    return 0


def _conclusions(rows) -> list[str]:
    sig = [r for r in rows if r["sig"]]
    biggest = max(rows, key=lambda r: abs(r["rel"]))
    out = ["**Conclusions** (written by `run.py` from the table below):", ""]
    out.append(f"- Fitted leaves change the PAR transmitted to the ground by at most "
               f"{biggest['rel']:+.1f} % (± {biggest['rel_se']:.1f} %) of the bi-Lambertian value "
               f"({TITLES[biggest['canopy']]}, {biggest['sky']}).")
    if sig:
        ups = sum(r["d"] > 0 for r in sig)
        out.append(f"- The difference is significant (beyond 3 standard errors) in {len(sig)} of {len(rows)} "
                   f"cases; in {ups} of them the fitted leaves let more PAR through, in {len(sig) - ups} less.")
    else:
        out.append(f"- None of the {len(rows)} differences exceeds 3 standard errors: at this photon count the "
                   "leaf model does not measurably change the mean PAR under these canopies.")
    for sky in dict.fromkeys(r["sky"] for r in rows):
        rs = [r for r in rows if r["sky"] == sky]
        rels = ", ".join(f"{r['rel']:+.1f} %" for r in rs)
        names = ", ".join(TITLES[r["canopy"]] for r in rs)
        out.append(f"- {sky}: relative differences {rels} ({names}).")
    return out


def _figure(rows, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    skies = list(dict.fromkeys(r["sky"] for r in rows))
    canopies = list(dict.fromkeys(r["canopy"] for r in rows))
    for i, c in enumerate(canopies):
        rs = [r for r in rows if r["canopy"] == c]
        x = np.arange(len(skies)) + (i - (len(canopies) - 1) / 2) * 0.12
        ax.errorbar(x, [r["rel"] for r in rs], yerr=[r["rel_se"] for r in rs], marker="o", capsize=3,
                    ls="none", label=TITLES[c])
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(skies)), skies)
    ax.set(ylabel="transmitted PAR, fitted vs Lambertian (%)",
           title="PAR reaching the ground: fitted leaves relative to their bi-Lambertian twins")
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
