"""Light per leaf over a clear summer day: daily absorbed PAR of every leaf of the maple stand,
fitted maple leaves against their bi-Lambertian twins.

    python3 experiments/leaf_light_day/run.py                                     # full: 2 x 15 hours
    python3 experiments/leaf_light_day/run.py --photons 20000 --every 3 --out /tmp/day     # a quick one

The day is 21 June 2026 at 46.5 N, 6.6 E, 400 m (CEST, UTC+2). Each hour from 06:00 to 21:00
is one case: the sun at the hour's midpoint (NREL SPA, through the scene's ``illumination.time``),
the hour's mean clear-sky global and diffuse irradiance (pvlib's Ineichen model with its
Linke turbidity climatology, one-minute steps), the diffuse share ``DHI / GHI`` as the scene's
``diffuse_fraction`` and the PPFD ``GHI x k``, with ``k`` the PAR photons per joule of the ASTM
G173 global spectrum. Hours whose midpoint sun is lower than 5 degrees are left out (their
share of the day's light is reported). Every leaf's daily absorbed PAR (mol m-2 d-1, per unit
of its one-sided area) is the sum over the hours of its absorbed PPFD times 3,600 s.

This script writes ``experiment.toml`` (the cases, so ``canopyrt experiment`` can rerun them),
runs it (the cases' results and the combined ``experiment.nc`` go to ``day_results/``, which
is not committed), then writes ``report.md`` and ``leaf_par_by_height.png`` beside itself (or
in ``--out``) and the per-leaf table ``day_results/leaf_daily_par.csv``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SITE = {"latitude": 46.5, "longitude": 6.6, "altitude": 400.0}
DAY = "2026-06-21"
UTC_OFFSET = "+02:00"
MAX_ZENITH = 85.0
"""Hours whose midpoint sun is lower than 90 - this degrees are left out."""
HEIGHT_CLASSES = 5
PHOTONS = 2_000_000


def par_photons_per_joule() -> float:
    """``k``: PAR photons (umol) per joule of broadband global irradiance, from the ASTM G173
    global spectrum (pvlib's table): the 400-700 nm photon flux over the 280-4000 nm irradiance."""
    from canopyrt.spectra.par import PAR_RANGE, photon_flux_density, reference_spectrum

    lam, e = reference_spectrum("astm_g173_global")
    par = (lam >= PAR_RANGE[0]) & (lam <= PAR_RANGE[1])
    return float(np.trapezoid(photon_flux_density(lam[par], e[par]), lam[par]) / np.trapezoid(e, lam))


def clear_sky_hours(every: int = 1) -> tuple[list, float]:
    """The day's hours (every ``every``-th) as ``[{label, time, hours, zenith, ghi, dhi, ppfd,
    diffuse_fraction}]`` (W m-2 means over the hours each case stands for), and the share of
    the day's global irradiance in the hours left out (sun below 5 degrees at their midpoint)."""
    import pandas as pd
    import pvlib

    loc = pvlib.location.Location(SITE["latitude"], SITE["longitude"], tz="Etc/GMT-2", altitude=SITE["altitude"])
    minutes = pd.date_range(f"{DAY} 00:00", periods=24 * 60, freq="1min", tz="Etc/GMT-2")
    cs = loc.get_clearsky(minutes + pd.Timedelta(seconds=30))          # minute midpoints
    day_total = float(cs["ghi"].sum())
    k = par_photons_per_joule()
    hours, kept = [], 0.0
    for h in range(0, 24, every):
        span = slice(h * 60, min(24, h + every) * 60)
        mid = minutes[0] + pd.Timedelta(hours=h + min(every, 24 - h) / 2)
        zen = float(loc.get_solarposition(pd.DatetimeIndex([mid]))["apparent_zenith"].iloc[0])
        ghi, dhi = float(cs["ghi"].iloc[span].mean()), float(cs["dhi"].iloc[span].mean())
        if zen >= MAX_ZENITH or ghi <= 0.0:
            continue
        kept += float(cs["ghi"].iloc[span].sum())
        hours.append({"label": mid.strftime("%H:%M"), "time": mid.strftime("%Y-%m-%dT%H:%M:%S") + UTC_OFFSET,
                      "hours": float(min(every, 24 - h)), "zenith": zen, "ghi": ghi, "dhi": dhi,
                      "ppfd": ghi * k, "diffuse_fraction": min(1.0, dhi / ghi)})
    return hours, 1.0 - kept / day_total


def experiment_toml(hours: list, photons: int) -> str:
    """The experiment file of the day's cases."""
    first = hours[0]
    lines = ["# Written by experiments/leaf_light_day/run.py (do not edit: rerun it). Each case is one hour",
             f"# of a clear {DAY} at {SITE['latitude']} N, {SITE['longitude']} E: the sun at the hour's midpoint,",
             "# the hour's clear-sky diffuse share and PPFD (pvlib Ineichen, ASTM G173 PAR photons per joule).",
             "#   canopyrt experiment experiments/leaf_light_day/experiment.toml -o day_results",
             'scene = "../../scenes/maple_stand.toml"', 'reference = "lambertian"',
             'compare = ["absorbed_ppfd", "sunlit_fraction", "canopy_absorption", "absorption_by_group"]',
             f"photons = {photons}", "",
             "[base]",
             '"simulation.absorption_by" = "leaf"',
             "sensors = []",
             f'illumination = {{ time = "{first["time"]}", latitude = {SITE["latitude"]}, '
             f'longitude = {SITE["longitude"]}, altitude = {SITE["altitude"]}, '
             f'diffuse_fraction = {first["diffuse_fraction"]:.6f}, ppfd = {first["ppfd"]:.4f} }}', "",
             "[variants.fitted]", 'materials.maple = { kind = "fitted", leaf = "maple" }', "",
             "[variants.lambertian]", 'materials.maple = { kind = "matched_lambertian", leaf = "maple" }', "",
             "[sweep.hour]", 'key = "illumination"', "values = ["]
    for h in hours:
        lines.append(f'    {{ time = "{h["time"]}", diffuse_fraction = {h["diffuse_fraction"]:.6f}, '
                     f'ppfd = {h["ppfd"]:.4f} }},')
    lines += ["]", "labels = [" + ", ".join(f'"{h["label"]}"' for h in hours) + "]", ""]
    return "\n".join(lines)


def daily(ds, hours: list):
    """Per variant and leaf the daily absorbed PAR (mol m-2 d-1) and its standard error (the
    hours are independent runs: errors in quadrature)."""
    dt = np.array([3600.0 * h["hours"] for h in hours]) * 1e-6
    p, s = ds["absorbed_ppfd"], ds["absorbed_ppfd_stderr"]
    tot = (p * xr_weights(dt, p)).sum("hour")
    err = np.sqrt(((s * xr_weights(dt, s)) ** 2).sum("hour"))
    return tot, err


def xr_weights(dt, like):
    import xarray as xr
    return xr.DataArray(dt, dims="hour", coords={"hour": like["hour"]})


def height_classes(z, n=HEIGHT_CLASSES):
    """Equal-height classes over the leaves' centres: edges (n + 1,) and each leaf's class."""
    edges = np.linspace(float(z.min()), float(z.max()), n + 1)
    return edges, np.clip(np.searchsorted(edges, z, side="right") - 1, 0, n - 1)


def main(argv=None) -> int:
    from canopyrt import __version__
    from canopyrt.commands import count_type
    from canopyrt.experiment import run_experiment
    from canopyrt.experiment.spec import load_experiment
    from canopyrt.results.provenance import machine_description

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=count_type(1), default=PHOTONS, help=f"photons per hour (default {PHOTONS:,})")
    ap.add_argument("--every", type=count_type(1, hi=24), default=1, help="hours per case (default 1)")
    ap.add_argument("--out", default=HERE, help="where report.md, the figure and experiment.toml go (default: here)")
    args = ap.parse_args(argv)
    hours, left_out = clear_sky_hours(args.every)
    exp_path = os.path.join(args.out, "experiment.toml")
    text = experiment_toml(hours, args.photons)
    if args.out != HERE:
        text = text.replace('scene = "../../scenes/maple_stand.toml"',
                            f'scene = "{os.path.join(HERE, "..", "..", "scenes", "maple_stand.toml")}"')
    with open(exp_path, "w") as f:
        f.write(text)
    results = os.path.join(args.out, "day_results")
    command = f"python3 experiments/leaf_light_day/run.py {' '.join(argv if argv is not None else sys.argv[1:])}".strip()
    ds = run_experiment(exp_path, out_dir=results, progress=False, command=command)
    exp = load_experiment(exp_path)
    import xarray as xr
    cache = os.path.join(results, ".canopyrt-cache")
    with xr.open_dataset(os.path.join(cache, f"{exp.cases[0].key}.nc"), engine="h5netcdf") as one:
        coords = {k: one[k].values for k in ("element_z", "element_area", "element_leaf", "element_x", "element_y")}
    beam = []                   # per hour, what each leaf would intercept of the beam unshaded
    for case in exp.cases[:len(hours)]:
        with xr.open_dataset(os.path.join(cache, f"{case.key}.nc"), engine="h5netcdf") as one:
            beam.append(one["element_beam_unshaded"].values)
    coords["beam"] = np.array(beam)
    coords["quadrature"] = _quadrature_ratios(cache, exp.cases)
    tot, err = daily(ds, hours)
    z, area = coords["element_z"], coords["element_area"]
    edges, cls = height_classes(z)
    incident = sum(h["ppfd"] * 3600.0 * h["hours"] for h in hours) * 1e-6
    rows = _classes(tot, err, ds, z, area, cls, edges, coords["beam"])
    _table(tot, err, coords, os.path.join(results, "leaf_daily_par.csv"))
    _figure(ds, hours, tot, cls, edges, rows, os.path.join(args.out, "leaf_par_by_height.png"))
    lines = _report(rows, tot, err, area, hours, incident, left_out, ds, coords["quadrature"])
    lines += ["", f"- command: `{command}`", f"- canopyrt {__version__}; machine: {machine_description()}",
              f"- date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}",
              f"- {args.photons:,} photons per hour and variant, independent seeds; {len(hours)} cases per variant; "
              "the maple stand's 15 bands of 20 nm over 400-700 nm, flat incident photon spectrum at each hour's PPFD",
              "- the shipped leaf sets are surrogates (PROSPECT-D energy, angular parameters after Roth et al.); "
              "see `canopyrt.leaves`",
              f"- per-leaf daily values: `{os.path.relpath(os.path.join(results, 'leaf_daily_par.csv'), args.out)}` "
              "(written by this script, not committed)", ""]
    with open(os.path.join(args.out, "report.md"), "w") as f:
        f.write("\n".join(lines))
    print(f"wrote {os.path.join(args.out, 'report.md')}")
    return 0


def _classes(tot, err, ds, z, area, cls, edges, beam) -> list:
    """Per height class and variant: leaf area share, area-weighted mean daily PAR and its
    error (leaves taken as independent), per-leaf quantiles, the share of the per-leaf spread
    that Monte Carlo noise explains, and the sunlit share at 13:30 (the uncollided sunlight
    the class intercepts over what it would unshaded: ``sum lit b / sum b``)."""
    noon = int(np.argmin([abs(int(h.split(":")[0]) + int(h.split(":")[1]) / 60 - 13.5) for h in ds["hour"].values]))
    rows = []
    for c in range(len(edges) - 1):
        sel = cls == c
        a = area[sel]
        row = {"class": c, "lo": edges[c], "hi": edges[c + 1], "leaves": int(sel.sum()), "area": float(a.sum() / area.sum())}
        for v in ("lambertian", "fitted"):
            x = tot.sel(variant=v).values[sel]
            e = err.sel(variant=v).values[sel]
            row[v] = float(np.sum(a * x) / a.sum())
            row[f"{v}_se"] = float(np.sqrt(np.sum((a * e) ** 2)) / a.sum())
            row[f"{v}_q"] = np.quantile(x, [0.1, 0.5, 0.9])
            lit = ds["sunlit_fraction"].sel(variant=v).isel(hour=noon).values[sel]
            b = beam[noon][sel]
            ok = np.isfinite(lit) & (b > 0)
            row[f"{v}_lit"] = float(np.sum(b[ok] * lit[ok]) / b[ok].sum()) if ok.any() else float("nan")
            row[f"{v}_noise"] = float(np.mean(e ** 2) / np.var(x)) if np.var(x) > 0 else float("nan")
        row["diff"] = row["fitted"] - row["lambertian"]
        row["diff_se"] = float(np.hypot(row["fitted_se"], row["lambertian_se"]))
        rows.append(row)
    return rows


def _quadrature_ratios(cache, cases) -> np.ndarray:
    """Per case, the leaves' errors added in quadrature over the exact error of their sum (the
    leaf group's dense tally, from independent blocks), in the middle band: how far treating the
    leaves as independent is from the truth (above 1: their estimates are anticorrelated, since
    a photon absorbed by one leaf is not absorbed by another)."""
    import xarray as xr

    out = []
    for case in cases:
        with xr.open_dataset(os.path.join(cache, f"{case.key}.nc"), engine="h5netcdf") as one:
            b = one.sizes["wavelength"] // 2
            quad = float(np.sqrt((one["absorption_by_element_stderr"].isel(wavelength=b) ** 2).sum()))
            exact = float(one["absorption_by_group_stderr"].isel(wavelength=b).sel(group="maples"))
            out.append(quad / exact)
    return np.array(out)


def _table(tot, err, coords, path) -> None:
    import pandas as pd

    frame = pd.DataFrame({"leaf": coords["element_leaf"], "x_m": coords["element_x"], "y_m": coords["element_y"],
                          "z_m": coords["element_z"], "area_m2": coords["element_area"],
                          "daily_par_fitted_mol_m2_d": tot.sel(variant="fitted").values,
                          "daily_par_fitted_mol_m2_d_stderr": err.sel(variant="fitted").values,
                          "daily_par_lambertian_mol_m2_d": tot.sel(variant="lambertian").values,
                          "daily_par_lambertian_mol_m2_d_stderr": err.sel(variant="lambertian").values})
    frame.to_csv(path, index=False, float_format="%.9g")


def _figure(ds, hours, tot, cls, edges, rows, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    t = np.array([int(h["label"][:2]) + int(h["label"][3:]) / 60 for h in hours])
    q = np.array([h["ppfd"] for h in hours])
    dif = q * np.array([h["diffuse_fraction"] for h in hours])
    ax1.fill_between(t, 0, dif, color="0.8", label="incident, diffuse")
    ax1.fill_between(t, dif, q, color="gold", alpha=0.5, label="incident, direct")
    p = ds["absorbed_ppfd"]
    top, bottom = cls == len(edges) - 2, cls == 0
    for v, style in (("fitted", "-"), ("lambertian", "--")):
        for sel, name, colour in ((top, "top", "tab:green"), (bottom, "bottom", "tab:brown")):
            y = p.sel(variant=v).values[:, sel].mean(axis=1)
            ax1.plot(t, y, style, color=colour, label=f"absorbed per leaf area, {name} class, {v}")
    ax1.set_xlabel("hour (CEST)")
    ax1.set_ylabel("PPFD (umol m-2 s-1)")
    ax1.set_title(f"clear {DAY}, {SITE['latitude']} N: incident and absorbed PAR")
    ax1.legend(fontsize=7)
    data, pos, colours = [], [], []
    for c in range(len(edges) - 1):
        for j, (v, colour) in enumerate((("lambertian", "tab:blue"), ("fitted", "tab:orange"))):
            data.append(tot.sel(variant=v).values[cls == c])
            pos.append(c + (j - 0.5) * 0.35)
            colours.append(colour)
    sideways = ({"orientation": "horizontal"} if tuple(int(x) for x in matplotlib.__version__.split(".")[:2]) >= (3, 10)
                else {"vert": False})              # the keyword changed in matplotlib 3.10
    bp = ax2.boxplot(data, positions=pos, widths=0.3, whis=(10, 90), showfliers=False, patch_artist=True, **sideways)
    for patch, colour in zip(bp["boxes"], colours):
        patch.set_facecolor(colour)
        patch.set_alpha(0.6)
    ax2.set_yticks(range(len(edges) - 1))
    ax2.set_yticklabels([f"{r['lo']:.1f}-{r['hi']:.1f} m" for r in rows])
    ax2.set_xlabel("daily absorbed PAR per unit leaf area (mol m-2 d-1)")
    ax2.set_ylabel("leaf height class")
    ax2.set_title("per leaf, by height: Lambertian (blue), fitted (orange)\nboxes 25-75 %, whiskers 10-90 % of the leaves",
                  fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _report(rows, tot, err, area, hours, incident, left_out, ds, quadrature) -> list:
    mean = {v: float(np.sum(area * tot.sel(variant=v).values) / area.sum()) for v in ("lambertian", "fitted")}
    se = {v: float(np.sqrt(np.sum((area * err.sel(variant=v).values) ** 2)) / area.sum()) for v in mean}
    rel_err = float(np.median(err.sel(variant="fitted").values / np.maximum(tot.sel(variant="fitted").values, 1e-300)))
    top, bottom = rows[-1], rows[0]
    biggest = max(rows, key=lambda r: abs(r["diff"]) / max(r["diff_se"], 1e-300))
    sig = [r for r in rows if abs(r["diff"]) > 3 * r["diff_se"]]
    lines = ["# Light per leaf over a clear summer day: fitted maple leaves against bi-Lambertian twins", "",
             "**Conclusions** (written by `run.py` from the numbers below):", "",
             f"- The day brings {incident:.1f} mol m-2 of PAR onto the stand ({len(hours)} hours from "
             f"{hours[0]['label']} to {hours[-1]['label']} CEST; the hours left out, sun below "
             f"{90 - MAX_ZENITH:g} degrees, carry {100 * left_out:.2f} % of the day's light).",
             f"- A leaf absorbs on average {mean['lambertian']:.3f} (± {se['lambertian']:.3f}) mol m-2 d-1 with "
             f"bi-Lambertian leaves and {mean['fitted']:.3f} (± {se['fitted']:.3f}) with fitted ones "
             f"({100 * (mean['fitted'] / mean['lambertian'] - 1):+.1f} %).",
             f"- Leaves of the top class ({top['lo']:.1f}-{top['hi']:.1f} m) absorb {top['fitted']:.1f} mol m-2 d-1, "
             f"those of the bottom class ({bottom['lo']:.1f}-{bottom['hi']:.1f} m) {bottom['fitted']:.1f} "
             f"(fitted leaves); at 13:30 the top class's leaves intercept {100 * top['fitted_lit']:.0f} % of the "
             f"sunlight they would unshaded, the bottom's {100 * bottom['fitted_lit']:.0f} % (their sunlit share).",
             f"- The largest difference between the leaf models is in the {biggest['lo']:.1f}-{biggest['hi']:.1f} m "
             f"class: {biggest['diff']:+.3f} ± {biggest['diff_se']:.3f} mol m-2 d-1 "
             f"({100 * biggest['diff'] / biggest['lambertian']:+.1f} %); "
             + (f"{len(sig)} of {len(rows)} classes differ by more than 3 standard errors."
                if sig else "no class differs by more than 3 standard errors."),
             f"- Per leaf, the daily value's standard error is {100 * rel_err:.1f} % (median over leaves); Monte "
             f"Carlo noise makes {100 * min(r['fitted_noise'] for r in rows):.1f} to "
             f"{100 * max(r['fitted_noise'] for r in rows):.1f} % of the variance of the per-leaf values within a "
             "height class (fitted leaves), the rest is the canopy's own spread of leaf light.", "",
             "Class means are leaf-area weighted; their standard errors add the leaves' errors in quadrature, "
             "the hours and variants being independent runs. The leaves of one run are not independent: for "
             f"all leaves together that gives {quadrature.min():.1f} to {quadrature.max():.1f} times the exact "
             "error of their sum (the leaf group's tally, from independent photon blocks; the leaves' estimates "
             "are anticorrelated, a photon absorbed by one leaf being lost to the others), so the class errors "
             "here overstate the noise and the differences called significant are so a fortiori. The sunlit "
             "shares of the two leaf models agree, as they must: the uncollided beam does not depend on how "
             "leaves scatter.", "",
             "![daily leaf PAR by height](leaf_par_by_height.png)", "",
             "| height class | leaves | leaf area share | Lambertian (mol m-2 d-1) | fitted | fitted - Lambertian | "
             "relative | per-leaf 10 / 50 / 90 % (L) | (F) | sunlit at 13:30 (L / F) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ql, qf = r["lambertian_q"], r["fitted_q"]
        lines.append(f"| {r['lo']:.1f}-{r['hi']:.1f} m | {r['leaves']:,} | {r['area']:.3f} | {r['lambertian']:.3f} | "
                     f"{r['fitted']:.3f} | {r['diff']:+.3f} ± {r['diff_se']:.3f} | "
                     f"{100 * r['diff'] / r['lambertian']:+.1f} % | {ql[0]:.2f} / {ql[1]:.2f} / {ql[2]:.2f} | "
                     f"{qf[0]:.2f} / {qf[1]:.2f} / {qf[2]:.2f} | {r['lambertian_lit']:.2f} / {r['fitted_lit']:.2f} |")
    lines += ["", "| hour (CEST, midpoint) | sun zenith (deg) | GHI (W m-2) | diffuse share | PPFD (umol m-2 s-1) |",
              "|---|---|---|---|---|"]
    for h in hours:
        lines.append(f"| {h['label']} | {h['zenith']:.1f} | {h['ghi']:.0f} | {h['diffuse_fraction']:.3f} | {h['ppfd']:.0f} |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
