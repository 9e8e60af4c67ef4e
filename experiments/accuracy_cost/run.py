"""What accuracy costs: error against a high-photon reference, and wall time, for the choices a
user makes (photon count, scattering-order limit, spectral strategy, leaf model, leaf outline
resolution, threads), in the quick-start canopy and the maple stand with fitted leaves.

    python3 experiments/accuracy_cost/run.py                 # full: about 40 minutes on 2 cores
    python3 experiments/accuracy_cost/run.py --reduced --out /tmp/ac   # the test suite's version

For each scene a reference run (``REFERENCE`` photons, default settings) gives the "truth". Each
sweep changes one setting from the defaults (``BASE`` photons, no order limit, hero band / all
bands on one path, the scene's leaves, 16-sided disks, 2 threads) and records:

* wall time: the tracing time of the sun/sky pass plus the lidar pass (``elapsed_s`` of the
  result; geometry building is excluded, it is paid once per scene);
* the error of four quantities against the reference, each as a relative RMS difference
  (RMS over its elements of ``x - x_ref``, over the RMS of ``x_ref``): ground irradiance per band
  (``ground``), the ground map per band and cell (``map``), the absorption profile per band and
  layer (``profile``), and the scan-mean lidar waveform (``waveform``, one nadir pulse);
* next to it the noise: the same RMS of the combined Monte Carlo standard errors
  ``sqrt(se^2 + se_ref^2)``. An error near the noise is noise; an error well above it is bias
  (the setting changes the answer, not only its precision).

Writes ``report.md`` (tables, the command, the machine) and ``error_vs_time_<scene>.png``.
"""

from __future__ import annotations

import argparse
import copy
import datetime
import math
import os
import sys
import time
import tomllib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SCENES = os.path.join(HERE, "..", "..", "scenes")
QUANTITIES = ("ground", "map", "profile", "waveform")


def scenes(reduced: bool) -> dict:
    """The study's scenes as dicts: the quick-start canopy and (not reduced) the maple stand,
    each with a nadir lidar (one pulse) at one of its bands."""
    out = {}
    with open(os.path.join(SCENES, "quickstart.toml"), "rb") as fh:
        q = tomllib.load(fh)
    q["sensors"].append({"kind": "lidar", "name": "als", "position": [2.5, 2.5, 500.0],
                         "wavelengths": [865.0], "divergence": 4e-3, "fov": 6e-3, "pulse_fwhm": 2.0})
    out["quickstart"] = {"config": q, "base_dir": SCENES, "map": "ground", "bands": [550.0, 865.0]}
    if not reduced:
        with open(os.path.join(SCENES, "maple_stand.toml"), "rb") as fh:
            m = tomllib.load(fh)
        m.pop("variants", None)
        m["sensors"].append({"kind": "lidar", "name": "als", "position": [5.0, 5.0, 500.0],
                             "wavelengths": [550.0], "divergence": 8e-3, "fov": 12e-3, "pulse_fwhm": 4.0})
        out["maple stand"] = {"config": m, "base_dir": SCENES, "map": "understory", "bands": None}
    return out


def measure(spec: dict, photons: int, seed: int, threads: int = 2, change=None, one_band: bool = False):
    """Trace one setting; returns (wall s, {quantity: (value, stderr)})."""
    import canopyrt
    from canopyrt.config import load_scene

    cfg = copy.deepcopy(spec["config"])
    if change:
        change(cfg)
    cfg["sensors"][-1]["photons"] = photons
    cfg["simulation"]["photons"] = photons
    cfg["simulation"]["seed"] = seed
    if not one_band:
        ds = canopyrt.run(load_scene(cfg, base_dir=spec["base_dir"]), threads=threads, progress=False)
        return _wall(ds), _quantities(ds, spec["map"])
    # one band at a time: every band its own run with the same photon count
    lam = load_scene(cfg, base_dir=spec["base_dir"]).wavelengths
    parts, wall = [], 0.0
    for k, w in enumerate(lam):
        c = copy.deepcopy(cfg)
        c["spectral"] = {"bands": [float(w)]}
        for mat in c["materials"].values():       # per-band value lists: this band's value
            for key, v in list(mat.items()):
                if isinstance(v, list) and len(v) == lam.size and all(isinstance(x, (int, float)) for x in v):
                    mat[key] = [v[k]]
        lid = c["sensors"][-1]
        if float(w) not in [float(x) for x in lid["wavelengths"]]:
            c["sensors"] = c["sensors"][:-1]        # this band's run has no lidar
        ds = canopyrt.run(load_scene(c, base_dir=spec["base_dir"]), threads=threads, progress=False)
        wall += _wall(ds)
        parts.append(ds)
    return wall, _concat_bands(parts, spec["map"])


def _wall(ds) -> float:
    t = float(ds.attrs.get("elapsed_s", 0.0))
    return t + sum(float(v) for k, v in ds.attrs.items() if k.startswith("lidar_") and k.endswith("_elapsed_s"))


def _band_variables(map_name) -> dict:
    """Quantity -> result variable of the per-band quantities (band is their first axis)."""
    from canopyrt.results.dataset import sensor_variable
    return {"ground": "ground_irradiance", "map": sensor_variable(map_name, "irradiance"),
            "profile": "absorption_profile"}


def _waveform(ds):
    """The scan-mean waveform at the lidar's band, and its standard error."""
    return (ds["als_scan_waveform"].isel(laser_wavelength=0).values,       # the lidar has one band
            ds["als_scan_waveform_stderr"].isel(laser_wavelength=0).values)


def _quantities(ds, map_name) -> dict:
    q = {k: (ds[v].values, ds[f"{v}_stderr"].values) for k, v in _band_variables(map_name).items()}
    q["waveform"] = _waveform(ds)
    return q


def _concat_bands(parts, map_name) -> dict:
    """The quantities of one-band runs joined along the band axis (the waveform from the run
    that has the lidar)."""
    q = {k: (np.concatenate([p[v].values for p in parts], axis=0),
             np.concatenate([p[f"{v}_stderr"].values for p in parts], axis=0))
         for k, v in _band_variables(map_name).items()}
    q["waveform"] = next(_waveform(p) for p in parts if "als_scan_waveform" in p)
    return q


def errors(q: dict, ref: dict) -> dict:
    """``{quantity: (relative RMS error, relative RMS noise)}`` against the reference."""
    out = {}
    for k in QUANTITIES:
        x, s = (np.asarray(a, dtype=float) for a in q[k])
        r, sr = (np.asarray(a, dtype=float) for a in ref[k])
        if x.shape != r.shape:          # a waveform on another time grid cannot be compared
            out[k] = (math.nan, math.nan)
            continue
        scale = math.sqrt(float(np.nanmean(r * r)))
        out[k] = (math.sqrt(float(np.nanmean((x - r) ** 2))) / scale,
                  math.sqrt(float(np.nanmean(s * s + sr * sr))) / scale)
    return out


def sweeps(spec: dict, name: str, reduced: bool):
    """``(sweep, label, kwargs)`` rows for one scene."""
    photons = (1_000, 3_000, 10_000, 30_000) if reduced else (1_000, 10_000, 100_000, 1_000_000, 10_000_000)
    base = 30_000 if reduced else 1_000_000
    rows = [("photons", f"{n:.0e}".replace("e+0", "e"), dict(photons=n)) for n in photons]

    def order(k):
        def f(cfg):
            cfg["simulation"]["max_order"] = k
        return f

    for k in ((1, 2, 3) if reduced else (1, 2, 3, 5)):
        rows.append(("order limit", str(k), dict(photons=base, change=order(k))))
    rows.append(("order limit", "none (Russian roulette)", dict(photons=base)))
    if not reduced:
        rows.append(("spectral", "all bands on one path (hero band for fitted leaves)", dict(photons=base)))
        rows.append(("spectral", "one band at a time", dict(photons=base, one_band=True)))
    leaf = [c for c in spec["config"]["canopy"] if "material" in c][0]
    mat = spec["config"]["materials"][leaf["material"]]
    if mat.get("kind") == "fitted":
        def twin(cfg, m=leaf["material"], src=mat):
            cfg["materials"][m] = {"kind": "matched_lambertian", "leaf": src["leaf"]}
        rows.append(("leaf model", "fitted (the reference's)", dict(photons=base)))
        rows.append(("leaf model", "matched Lambertian twin", dict(photons=base, change=twin)))
    if leaf.get("shape", "disk") == "disk":
        def sides(n):
            def f(cfg):
                for c in cfg["canopy"]:
                    c["sides"] = n
            return f
        for n in ((4, 8, 32) if reduced else (4, 6, 8, 16, 32)):
            rows.append(("disk sides", str(n), dict(photons=base, change=sides(n))))
    if not reduced:
        rows.append(("threads", "1", dict(photons=base, threads=1, seed=7777)))
        rows.append(("threads", "2", dict(photons=base, threads=2, seed=7777)))   # same seed: same bits
    return rows


def main(argv=None) -> int:
    from canopyrt import __version__
    from canopyrt.results.provenance import machine_description

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reduced", action="store_true", help="the quick-start canopy only, few photons")
    ap.add_argument("--out", default=HERE)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    reference = 300_000 if args.reduced else 30_000_000
    t_start = time.perf_counter()
    results = {}
    for name, spec in scenes(args.reduced).items():
        print(f"== {name}: reference run of {reference:,} photons", flush=True)
        wall_ref, ref = measure(spec, reference, seed=999)
        rows = []
        for i, (sweep, label, kw) in enumerate(sweeps(spec, name, args.reduced)):
            kw = {"seed": 1000 + i, **kw}
            wall, q = measure(spec, **kw)
            err = errors(q, ref)
            rows.append(dict(sweep=sweep, label=label, photons=kw["photons"], wall=wall, err=err))
            print(f"   {sweep:12s} {label:45s} {wall:8.2f} s  " +
                  "  ".join(f"{k} {100 * e:.3g}% (noise {100 * n:.3g}%)" for k, (e, n) in err.items()), flush=True)
        results[name] = dict(ref_wall=wall_ref, rows=rows)
        _figure(name, rows, os.path.join(args.out, f"error_vs_time_{name.replace(' ', '_')}.png"))
    _report(results, args, reference, time.perf_counter() - t_start, __version__, machine_description())
    return 0


def photon_slope(rows, quantity="map") -> float:
    """Log-log slope of the photon sweep's error against the photon count."""
    pts = [(r["photons"], r["err"][quantity][0]) for r in rows if r["sweep"] == "photons"]
    x = np.log([p for p, _ in pts])
    y = np.log([e for _, e in pts])
    return float(np.polyfit(x, y, 1)[0])


def _figure(name, rows, path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2).ravel()
    markers = {"photons": "o-", "order limit": "s", "spectral": "D", "leaf model": "^", "disk sides": "v",
               "threads": "x"}
    for ax, q in zip(axes, QUANTITIES):
        for sweep in dict.fromkeys(r["sweep"] for r in rows):
            rs = [r for r in rows if r["sweep"] == sweep and np.isfinite(r["err"][q][0])]
            if not rs:
                continue
            ax.plot([r["wall"] for r in rs], [100 * r["err"][q][0] for r in rs], markers.get(sweep, "o"),
                    label=sweep)
            if sweep == "photons":
                ax.plot([r["wall"] for r in rs], [100 * r["err"][q][1] for r in rs], ":", color="grey",
                        label="Monte Carlo noise (photons)")
        ax.set(xscale="log", yscale="log", xlabel="wall time (s, 2 cores)", ylabel="relative RMS error (%)",
               title=f"{name}: {q}")
        ax.legend(fontsize="x-small")
    fig.savefig(path, dpi=100)


def _report(results, args, reference, total, version, machine):
    cmd = f"python3 experiments/accuracy_cost/run.py {' '.join(sys.argv[1:])}".strip()
    lines = ["# What accuracy costs", "",
             f"- command: `{cmd}` ({total / 60:.1f} minutes)",
             f"- canopyrt {version}; machine: {machine}",
             f"- date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}",
             f"- reference: {reference:,} photons per scene with the default settings; each row changes "
             "one setting; errors are relative RMS differences to the reference, with the noise (the "
             "combined Monte Carlo standard errors, same RMS) beside them: **bias** is an error of more "
             "than three times its noise",
             "- wall time: tracing only (sun/sky pass plus the lidar pass), 2 threads unless the row says "
             "otherwise", ""]
    for name, res in results.items():
        rows = res["rows"]
        lines += [f"## {name}", "", f"Reference run: {res['ref_wall']:.1f} s. "
                  f"Photon sweep: error slope {photon_slope(rows, 'map'):+.2f} (map), "
                  f"{photon_slope(rows, 'ground'):+.2f} (ground) against the photon count on log-log "
                  "axes (pure noise: -0.5).", "",
                  f"![error against wall time](error_vs_time_{name.replace(' ', '_')}.png)", "",
                  "| sweep | setting | photons | wall s | " + " | ".join(f"{q} error (noise) %" for q in QUANTITIES)
                  + " | bias in |", "|---|---|---|---|" + "---|" * len(QUANTITIES) + "---|"]
        for r in rows:
            cells = []
            bias = []
            for q in QUANTITIES:
                e, n = r["err"][q]
                cells.append("n/a" if not np.isfinite(e) else f"{100 * e:.3g} ({100 * n:.2g})")
                if np.isfinite(e) and e > 3 * n:
                    bias.append(q)
            lines.append(f"| {r['sweep']} | {r['label']} | {r['photons']:,} | {r['wall']:.2f} | "
                         + " | ".join(cells) + f" | {', '.join(bias) or '-'} |")
        lines.append("")
    with open(os.path.join(args.out, "report.md"), "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    raise SystemExit(main())
