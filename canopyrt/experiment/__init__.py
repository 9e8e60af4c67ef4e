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
                   progress: bool = True, command: str | None = None, base_dir: str | None = None,
                   force: bool = False, photons: int | None = None, seed: int | None = None):
    """Validate every case, run (or reuse) them, write ``<out_dir>/experiment.nc`` and
    ``report.md``, and return the combined Dataset.

    The output directory is checked before anything runs: it must be (or become) a directory,
    and an ``experiment.nc`` or ``report.md`` already in it is replaced only when the
    ``experiment.nc`` there is a canopyrt experiment result (or ``force``); else ``ValueError``.
    ``photons``, ``seed``: override the experiment file's."""
    from ..results.output import write_netcdf_atomic
    from .report import write_report
    from .runner import cache_dir_for, combine, run_cases
    from .spec import load_experiment

    exp = load_experiment(path_or_dict, base_dir=base_dir, photons=photons, seed=seed)
    out = os.path.abspath(out_dir or os.path.join(exp.base_dir, f"{exp.name}_results"))
    _prepare_directory(out, force)
    results = run_cases(exp, cache_dir_for(exp, out), threads=threads, progress=progress)
    ds = combine(exp, results)
    ds.attrs.update(output_dir=out, cases=len(results), cases_traced=run_cases.last_traced,
                    cases_cached=len(results) - run_cases.last_traced)
    write_netcdf_atomic(ds, os.path.join(out, "experiment.nc"))
    write_report(exp, ds, out, command or f"canopyrt experiment {exp.source or '<dict>'}")
    return ds


def _prepare_directory(out: str, force: bool) -> None:
    """``out`` exists as a directory that takes new files, and holds nothing of the user's
    that the experiment would replace (see :func:`run_experiment`)."""
    from ..results.output import OutputError, netcdf_attrs, prepare_output

    if os.path.exists(out) and not os.path.isdir(out):
        raise OutputError(f"-o {out} is a file, not a directory: an experiment writes a directory "
                          "(experiment.nc, report.md, figures); give a directory name")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"-o {out}: cannot create the directory ({exc.strerror}); choose "
                          "another path") from None
    result = os.path.join(out, "experiment.nc")
    attrs = netcdf_attrs(result) if os.path.exists(result) else None
    ours = attrs is not None and str(attrs.get("title", "")).startswith("canopyrt experiment")
    for name in ("experiment.nc", "report.md"):
        path = os.path.join(out, name)
        if os.path.lexists(path) and not ours and not force:
            raise OutputError(f"{path} exists and is not from a canopyrt experiment (no canopyrt "
                              "experiment.nc beside it); it is left as it is: choose another "
                              "directory with -o, or add --force to replace it")
    prepare_output(result, "-o", replaceable=lambda path: None)     # writable, not a device


__all__ = ["run_experiment"]
