"""Experiments: one file, many runs, differences with error bars.

::

    from canopyrt.experiment import run_experiment
    ds = run_experiment("experiments/leaf_model/experiment.toml", out_dir="out")

An experiment file names a base scene, variants that change parts of it, sweeps over values,
the photon budget and the result variables to compare with a reference variant (see
:mod:`canopyrt.experiment.spec`). The answer is one Dataset over ``variant`` and the sweep
axes, with ``<var>_diff``, ``<var>_diff_stderr`` and ``<var>_significant``, plus ``report.md``.
Runs are cached by resolved scene, seed and photon count, so reruns and interrupted
experiments only trace what is missing.
"""

from __future__ import annotations

import os


def run_experiment(path_or_dict, out_dir: str | None = None, threads: int | None = None,
                   progress: bool = True, command: str | None = None, base_dir: str | None = None):
    """Validate every case, run (or reuse) them, write ``<out_dir>/experiment.nc`` and
    ``report.md``, and return the combined Dataset."""
    from .report import write_report
    from .runner import cache_dir_for, combine, run_cases
    from .spec import load_experiment

    exp = load_experiment(path_or_dict, base_dir=base_dir)
    out = os.path.abspath(out_dir or os.path.join(exp.base_dir, f"{exp.name}_results"))
    os.makedirs(out, exist_ok=True)
    results = run_cases(exp, cache_dir_for(exp, out), threads=threads, progress=progress)
    ds = combine(exp, results)
    ds.attrs.update(output_dir=out, cases=len(results), cases_traced=run_cases.last_traced,
                    cases_cached=len(results) - run_cases.last_traced)
    ds.to_netcdf(os.path.join(out, "experiment.nc"), engine="h5netcdf")
    write_report(exp, ds, out, command or f"canopyrt experiment {exp.source or '<dict>'}")
    return ds


__all__ = ["run_experiment"]
