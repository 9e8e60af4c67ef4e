"""Airborne lidar waveforms: fitted leaves against their bi-Lambertian twins in three stands.

    python3 experiments/lidar_waveforms/run.py                  # full: 3 experiments x 4 cases
    python3 experiments/lidar_waveforms/run.py --photons 2000 --out /tmp/lidar   # a quick version

Runs the experiment files beside this script (``canopyrt experiment <stand>.toml`` runs one of
them the same way), then writes ``report.md`` and ``waveforms.png`` here (or in ``--out``):
canopy and ground returns, RH50/RH98 and the multiple-scattering share per stand, footprint and
wavelength, with Monte Carlo standard errors, the conclusions in words (from the numbers, by this
script), the command and the machine. Each experiment's own report is in ``results/<stand>/``.

Uncertainties: returns and shares come from independent photon blocks (see ``canopyrt.run``);
the RH metrics' errors from 40 replicas of each pulse's waveform with every bin perturbed by its
standard error (independent normal noise per bin: an approximation, since one photon's returns
spread over several bins).
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
STANDS = ("maple", "oak", "sweetgum")
REPLICAS = 40
NEGLIGIBLE_RETURN = 0.02      # relative difference of returns below which an effect is "negligible"
NEGLIGIBLE_RH = 0.1           # m
FIGURE_BANDS = (550.0, 1064.0)
BANDS = (550.0, 1064.0, 1550.0)


def _rh(ds, wave, rng):
    """Mean over pulses of RH50 and RH98 (m) per wavelength, and their bootstrap errors."""
    from canopyrt.sensors.waveform import waveform_metrics

    def metrics(w):
        d = ds.copy()
        d["als_waveform"] = w
        m = waveform_metrics(d, "als")
        return np.stack([m["als_rh50"].mean("pulse").values, m["als_rh98"].mean("pulse").values])

    base = metrics(ds[wave])
    se = ds[f"{wave}_stderr"].fillna(0.0)
    reps = [metrics(ds[wave] + se * rng.standard_normal(se.shape)) for _ in range(REPLICAS)]
    return base, np.std(reps, axis=0, ddof=1)


def main(argv=None) -> int:
    from canopyrt import __version__
    from canopyrt.commands import count_type
    from canopyrt.experiment import run_experiment
    from canopyrt.experiment.runner import cache_dir_for, run_cases
    from canopyrt.experiment.spec import load_experiment
    from canopyrt.results.provenance import machine_description

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=count_type(1), help="photons per pulse (default: the files' 20,000)")
    ap.add_argument("--out", default=HERE, help="where report.md and the figure go (default: here)")
    ap.add_argument("--stands", nargs="+", default=list(STANDS), choices=STANDS)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(2020)
    rows, curves = [], {}
    for stand in args.stands:
        path = os.path.join(HERE, f"{stand}.toml")
        import tomllib
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        data["scene"] = os.path.join(HERE, data["scene"])
        if args.photons:
            data["base"]["sensors"][0]["photons"] = args.photons
        out = os.path.join(args.out, "results", stand)
        print(f"== {stand}", flush=True)
        run_experiment(data, out_dir=out, progress=False, base_dir=HERE,
                       command=f"python3 experiments/lidar_waveforms/run.py {' '.join(sys.argv[1:])}")
        exp = load_experiment(data, base_dir=HERE)
        cases = run_cases(exp, cache_dir_for(exp, out), progress=False)   # all from the cache now
        by = {(c.variant, exp.labels["footprint"][exp.sweep["footprint"].index(c.point[0])]): ds
              for c, ds in zip(exp.cases, cases)}
        for foot in exp.labels["footprint"]:
            res = {}
            for v in ("lambertian", "fitted"):
                ds = by[(v, foot)]
                e = ds["als_scan_energy_by_hit"]
                es = ds["als_scan_energy_by_hit_stderr"]
                canopy = (e.sel(hit="leaf") + e.sel(hit="wood")).values
                canopy_se = np.hypot(es.sel(hit="leaf"), es.sel(hit="wood")).values
                rh, rh_se = _rh(ds, "als_waveform", rng)
                res[v] = dict(canopy=canopy, canopy_se=canopy_se, ground=e.sel(hit="ground").values,
                              ground_se=es.sel(hit="ground").values, rh=rh, rh_se=rh_se,
                              ms=ds["als_scan_multiple_share"].values, ms_se=ds["als_scan_multiple_share_stderr"].values)
                ground = ds["als_waveform_by_hit"].sel(hit="ground").mean("pulse")
                curves[(stand, foot, v)] = (ds["time"].values,
                                            {w: ds["als_scan_waveform"].sel(laser_wavelength=w).values for w in FIGURE_BANDS},
                                            {w: float(ground["time"][int(ground.sel(laser_wavelength=w).argmax("time"))])
                                             for w in FIGURE_BANDS})
            lam = ds["laser_wavelength"].values
            L, F = res["lambertian"], res["fitted"]
            for j, w in enumerate(lam):
                rel = lambda a, b, sa, sb: (100 * (b - a) / a, 100 * math.hypot(sb / a, b * sa / a ** 2))  # noqa: E731
                rc = rel(L["canopy"][j], F["canopy"][j], L["canopy_se"][j], F["canopy_se"][j])
                rg = rel(L["ground"][j], F["ground"][j], L["ground_se"][j], F["ground_se"][j])
                rows.append(dict(stand=stand, foot=foot, lam=w, rc=rc, rg=rg,
                                 rh50=(L["rh"][0, j], F["rh"][0, j] - L["rh"][0, j], math.hypot(L["rh_se"][0, j], F["rh_se"][0, j])),
                                 rh98=(L["rh"][1, j], F["rh"][1, j] - L["rh"][1, j], math.hypot(L["rh_se"][1, j], F["rh_se"][1, j])),
                                 ms=(L["ms"][j], L["ms_se"][j], F["ms"][j], F["ms_se"][j])))
    _figure(curves, args.stands, os.path.join(args.out, "waveforms.png"))
    _report(rows, args, os.path.join(args.out, "report.md"), __version__, machine_description())
    return 0


def _backscatter(stands):
    """``(stand, nm, [ratio at 0, 30, 60 deg])``: a fitted leaf's retro-direction BSDF over its
    matched Lambertian twin's, from the shipped leaf sets."""
    from canopyrt.leaves import load_leaf

    out = []
    for stand in stands:
        leaf = load_leaf(stand, list(BANDS))
        twin = leaf.matched_lambertian()
        ratios = []
        for th in (0.0, 30.0, 60.0):
            t = math.radians(th)
            wi = np.array([math.sin(t), 0.0, math.cos(t)])
            ratios.append(np.asarray(leaf.eval(wi, wi)).ravel() / np.asarray(twin.eval(wi, wi)).ravel())
        for k, lam in enumerate(BANDS):
            out.append((stand, lam, [r[k] for r in ratios]))
    return out


def _figure(curves, stands, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from canopyrt.constants import LIGHT_SPEED

    feet = sorted({k[1] for k in curves}, key=lambda s: float(s.split()[0]))
    fig = Figure(figsize=(4.4 * len(feet), 3.6 * len(stands)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(stands), len(feet), squeeze=False)
    colours = dict(zip(FIGURE_BANDS, ("tab:green", "tab:red")))
    for i, stand in enumerate(stands):
        for j, foot in enumerate(feet):
            ax = axes[i, j]
            for v, style in (("lambertian", "-"), ("fitted", "--")):
                t, waves, tg = curves[(stand, foot, v)]
                for w, wave in waves.items():
                    h = LIGHT_SPEED * (tg[w] - t) / 2.0       # height above the ground return's peak
                    ax.plot(wave / (t[1] - t[0]) * 1e9, h, style, color=colours[w], label=f"{v}, {w:g} nm")
            ax.set(title=f"{stand}, footprint {foot}", xlabel="received / emitted energy per ns (1e-9)",
                   ylabel="height above the ground return (m)", ylim=(-2.0, None))
            ax.legend(fontsize="small")
    fig.savefig(path, dpi=110)


def _report(rows, args, path, version, machine):
    cmd = f"python3 experiments/lidar_waveforms/run.py {' '.join(sys.argv[1:])}".strip()
    lines = ["# Airborne lidar waveforms: fitted leaves against bi-Lambertian twins", "",
             f"- command: `{cmd}`",
             f"- canopyrt {version}; machine: {machine}",
             f"- date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}",
             "- scenes: the shipped maple, oak and sweetgum stands (10 m plots that repeat sideways, "
             "fitted leaves or their matched bi-Lambertian twins: same hemispherical reflectance per side "
             "and transmittance), bands 550, 1064, 1550 nm, bark 0.15 and soil 0.12 in every band",
             "- lidar: nadir, 500 m above ground, Gaussian beam of 0.6 mrad (footprint about 0.3 m) or "
             "40 mrad (about 20 m, larger than the plot: the footprint sees the repeating stand), 4 ns "
             "pulse, receiver radius 0.1 m, field of view 1 or 60 mrad, 16 pulses on a 2.5 m grid, "
             f"{args.photons or 20_000:,} photons per pulse, all scattering orders",
             "- canopy return: energy whose last scattering was on a leaf or wood; ground return: on the "
             "ground; differences are fitted minus Lambertian relative to Lambertian, ± one standard error "
             "(independent runs)", ""]
    lines += ["## What the numbers say", ""]
    worst_c = max(rows, key=lambda r: abs(r["rc"][0]))
    worst_g = max(rows, key=lambda r: abs(r["rg"][0]))
    worst_h = max(rows, key=lambda r: max(abs(r["rh50"][1]), abs(r["rh98"][1])))
    sig_c = [r for r in rows if abs(r["rc"][0]) > 3 * r["rc"][1]]
    dh = max(abs(worst_h["rh50"][1]), abs(worst_h["rh98"][1]))
    lines.append(f"- Canopy returns differ by at most {worst_c['rc'][0]:+.2f} ± {worst_c['rc'][1]:.2f} % "
                 f"({worst_c['stand']}, {worst_c['foot']}, {worst_c['lam']:g} nm); {len(sig_c)} of {len(rows)} "
                 "cases differ by more than 3 standard errors.")
    lines.append(f"- Ground returns differ by at most {worst_g['rg'][0]:+.2f} ± {worst_g['rg'][1]:.2f} % "
                 f"({worst_g['stand']}, {worst_g['foot']}, {worst_g['lam']:g} nm).")
    lines.append(f"- RH50 and RH98 move by at most {dh:.3f} m ({worst_h['stand']}, {worst_h['foot']}, "
                 f"{worst_h['lam']:g} nm).")
    ms_diff = max(rows, key=lambda r: abs(r["ms"][2] - r["ms"][0]))
    lines.append(f"- The multiple-scattering share changes most at {ms_diff['stand']}, {ms_diff['foot']}, "
                 f"{ms_diff['lam']:g} nm: {ms_diff['ms'][0]:.3f} (Lambertian) against {ms_diff['ms'][2]:.3f} (fitted).")
    # an effect is clearly not negligible when it exceeds the threshold by more than 2 standard errors
    big = [r for r in rows if abs(r["rc"][0]) - 2 * r["rc"][1] > 100 * NEGLIGIBLE_RETURN
           or abs(r["rg"][0]) - 2 * r["rg"][1] > 100 * NEGLIGIBLE_RETURN
           or abs(r["rh50"][1]) - 2 * r["rh50"][2] > NEGLIGIBLE_RH
           or abs(r["rh98"][1]) - 2 * r["rh98"][2] > NEGLIGIBLE_RH]
    verdict = "agrees" if not big else f"does not agree in {len(big)} of {len(rows)} cases"
    ms_sig = [r for r in rows if abs(r["ms"][2] - r["ms"][0]) > 3 * math.hypot(r["ms"][1], r["ms"][3])]
    lines.append(f"- Roth et al. 2020 (Remote Sensing 12(18):2909, DIRSIG) found leaf BSDF effects negligible for "
                 f"airborne lidar at 550, 1064 and 1550 nm. Counting returns within {100 * NEGLIGIBLE_RETURN:g} % "
                 f"and heights within {NEGLIGIBLE_RH:g} m as negligible (unless a difference exceeds that by more "
                 f"than 2 standard errors), this simulation **{verdict}**: the largest return difference is "
                 f"{max(abs(worst_c['rc'][0]), abs(worst_g['rg'][0])):.2f} % and the largest height shift "
                 f"{dh:.3f} m. The fitted leaves do change the share of multiply scattered light in the "
                 f"returns significantly (more than 3 standard errors) in {len(ms_sig)} of {len(rows)} cases, "
                 "an effect of the leaves' directional scattering that the RH metrics and total returns hardly show.")
    by_band = {}
    for r in rows:
        by_band.setdefault(r["lam"], []).append(r["rc"][0])
    if 1064.0 in by_band and all(np.mean(np.abs(by_band[1064.0])) < np.mean(np.abs(v)) for k, v in by_band.items() if k != 1064.0):
        lines.append("- On average over the stands the canopy returns change least at 1064 nm. The table below shows why: a single fitted "
                     "leaf's backscatter (toward the direction the light came from) over its Lambertian twin's is "
                     "above 1 at normal incidence (the specular lobe points back) and below 1 on tilted leaves, "
                     "and furthest from 1 at 550 and 1550 nm, where surface reflection is a larger share of what "
                     "the leaf reflects; planophile maples, with many leaves facing the beam, partly compensate.")
    lines += ["", "Backscatter of one leaf, fitted over Lambertian twin, `f(wi, wi) / f_twin(wi, wi)` (front side):", "",
              "| stand | nm | incidence 0 deg | 30 deg | 60 deg |", "|---|---|---|---|---|"]
    for stand, lam, ratios in _backscatter(sorted({r["stand"] for r in rows})):
        lines.append(f"| {stand} | {lam:g} | " + " | ".join(f"{x:.3f}" for x in ratios) + " |")
    lines += ["", "## Results", ""]
    lines += ["| stand | footprint | nm | canopy return | ground return | RH50 (m) | ΔRH50 (m) | RH98 (m) | ΔRH98 (m) "
              "| multiple share, Lambertian | multiple share, fitted |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['stand']} | {r['foot']} | {r['lam']:g} | {r['rc'][0]:+.2f} ± {r['rc'][1]:.2f} % | "
            f"{r['rg'][0]:+.2f} ± {r['rg'][1]:.2f} % | {r['rh50'][0]:.2f} | {r['rh50'][1]:+.3f} ± {r['rh50'][2]:.3f} | "
            f"{r['rh98'][0]:.2f} | {r['rh98'][1]:+.3f} ± {r['rh98'][2]:.3f} | "
            f"{r['ms'][0]:.4f} ± {r['ms'][1]:.4f} | {r['ms'][2]:.4f} ± {r['ms'][3]:.4f} |")
    lines += ["", "![scan-mean waveforms at 550 and 1064 nm, fitted (dashed) and Lambertian (solid)](waveforms.png)"]
    lines.append("")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    raise SystemExit(main())
