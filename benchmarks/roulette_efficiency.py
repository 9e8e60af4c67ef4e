"""What the Russian roulette weight buys: paths/s against accuracy per second (prints figures,
asserts nothing).

A photon whose largest band weight falls below ``simulation.roulette_weight`` survives with
probability weight / roulette_weight. A higher weight ends paths sooner, so more complete paths
per second, but the survivors carry more noise. What counts for a user is the *efficiency*
(figure of merit) of each result, ``FOM = 1 / (relative variance x seconds)``: the photons per
second it takes to reach a given accuracy, independent of the photon count. This script traces
each scene at the weights below, with 2 seeds each, and prints paths/s and each output's FOM
relative to the default weight (0.05): above 1 the weight pays off for that output, below 1 it
costs accuracy per second.

Scenes: the tracer's benchmark canopy (``benchmarks/trace_throughput.py``), the RAMI-style
``scenes/rami_hom03.toml``, ``scenes/quickstart.toml`` and ``scenes/maple_stand.toml`` (fitted
leaves, 15 PAR bands). Outputs: the per-band plot fluxes, the absorption profile and the
ground map (the mean relative variance over bands, layers and cells). Timings are noisy on a
shared machine (the FOM of one output varies by 10-20 % between reruns); the table's pattern is
what to read. About 5 minutes on 2 cores:

    python3 benchmarks/roulette_efficiency.py [--photons 1000000]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
WEIGHTS = (0.05, 0.25, 0.5, 0.75)
OUTPUTS = ("canopy_absorption", "ground_absorption", "canopy_reflectance", "ground_irradiance",
           "absorption_profile", "map")
SEEDS = (1, 2)


def scenes() -> dict:
    import trace_throughput
    from canopyrt.config import load_scene
    out = {"trace benchmark": load_scene(trace_throughput.scene_dict())}
    for name in ("rami_hom03", "quickstart", "maple_stand"):
        out[name] = load_scene(os.path.join(ROOT, "scenes", f"{name}.toml"))
    return out


def with_weight(scene, weight):
    import dataclasses
    return dataclasses.replace(scene, simulation=dataclasses.replace(scene.simulation, roulette_weight=weight))


def relative_variance(ds, name) -> float | None:
    """Mean squared relative standard error of variable ``name`` (for ``"map"``: the first
    irradiance map over (wavelength, y, x), all light) over its non-zero values."""
    if name == "map":
        maps = [v for v in ds.data_vars if ds[v].ndim == 3 and "irradiance" in v
                and not v.endswith("_stderr") and "direct" not in v and "diffuse" not in v]
        if not maps:
            return None
        name = maps[0]
    val, se = ds[name].values, ds[f"{name}_stderr"].values
    ok = np.abs(val) > 1e-6
    return float(np.mean((se[ok] / np.abs(val[ok])) ** 2)) if ok.any() else None


def main(argv=None) -> int:
    from canopyrt.commands import count_type

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=count_type(1), default=1_000_000)
    args = ap.parse_args(argv)
    sys.path.insert(0, HERE)
    import canopyrt
    from canopyrt.results.provenance import machine_description
    from figures import figure

    print(f"machine: {machine_description()}")
    print(f"command: python3 benchmarks/roulette_efficiency.py --photons {args.photons}")
    print(f"{args.photons:,} photons per run, seeds {SEEDS}, 2 threads; FOM relative to weight {WEIGHTS[0]}")
    head = "".join(f"{o[:14]:>16}" for o in OUTPUTS)
    for label, sc in scenes().items():
        canopyrt.run(sc, photons=50_000, seed=1, threads=2, progress=False)   # warm-up
        print(f"\n{label}\n  {'weight':>6}{'paths/s':>10}{'queries':>9}{head}")
        base = None
        for weight in WEIGHTS:
            s = with_weight(sc, weight)
            secs, qpp, var = [], [], {o: [] for o in OUTPUTS}
            for seed in SEEDS:
                ds = canopyrt.run(s, photons=args.photons, seed=seed, threads=2, progress=False)
                secs.append(ds.attrs["elapsed_s"])
                qpp.append(ds.attrs["rays_embree_queries"] / ds.attrs["photons"])
                for o in OUTPUTS:
                    v = relative_variance(ds, o)
                    if v is not None:
                        var[o].append(v)
            t = float(np.mean(secs))
            fom = {o: 1.0 / (np.mean(v) * t) for o, v in var.items() if v}
            base = base or fom
            cells = "".join(f"{fom[o] / base[o]:>16.2f}" if o in fom else f"{'':>16}" for o in OUTPUTS)
            print(f"  {weight:>6.2f}{args.photons / t:>10,.0f}{np.mean(qpp):>9.2f}{cells}", flush=True)
            if label == "trace benchmark":
                figure(f"roulette: trace benchmark paths/s at weight {weight:g}", args.photons / t, "paths/s")
                worst = min(fom[o] / base[o] for o in fom)
                figure(f"roulette: trace benchmark, lowest FOM ratio over outputs at weight {weight:g}",
                       worst, "1")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
