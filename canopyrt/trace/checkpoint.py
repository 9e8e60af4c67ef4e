"""Checkpoints of a long run: the merged block sums so far, written into the result file.

A checkpoint is the result NetCDF of the photons traced so far (every variable normalised by
``photons_done``; attribute ``complete = 0``) plus the raw state: ``checkpoint_blocks``
(block, tally), ``checkpoint_sizes``, ``checkpoint_counters`` and the attributes
``checkpoint_units_done``, ``checkpoint_photons``, ``checkpoint_seed``,
``checkpoint_scene_sha256`` and ``checkpoint_tally_layout`` (which tally lives where in a row);
with per-element tallies also their sums (``checkpoint_element_S``, ...:
:meth:`canopyrt.tally.elements.ElementSums.state`).
It is written atomically (a temporary file, then a rename), so a crash leaves the previous
checkpoint whole. :func:`load_checkpoint` refuses a file of another scene, seed, photon count or
tally layout, or a damaged one, with a message that says what to do.
"""

from __future__ import annotations

import os

import numpy as np


class CheckpointError(ValueError):
    """A checkpoint that cannot continue this run."""


CHECKPOINT_SUFFIX = ".checkpoint.nc"
"""The checkpoint of ``run.nc`` is ``run.checkpoint.nc``, beside it."""


def checkpoint_path(output: str) -> str:
    """Where ``canopyrt run -o output`` keeps its checkpoint: next to the result, never in it,
    so that a finished result is never replaced by a partial one."""
    root, ext = os.path.splitext(os.fspath(output))
    return root + CHECKPOINT_SUFFIX if ext == ".nc" else os.fspath(output) + CHECKPOINT_SUFFIX


def output_of_checkpoint(path: str) -> str | None:
    """The result path whose checkpoint ``path`` is (``run.checkpoint.nc`` -> ``run.nc``), or
    ``None`` when ``path`` is not named like a checkpoint."""
    path = os.fspath(path)
    return path[:-len(CHECKPOINT_SUFFIX)] + ".nc" if path.endswith(CHECKPOINT_SUFFIX) else None


def describe(attrs: dict | None, scene_sha256: str) -> str:
    """What a NetCDF file with global attributes ``attrs`` is to a run of the scene with hash
    ``scene_sha256``: ``"result"`` (a finished result of this scene), ``"checkpoint"`` (an
    interrupted run of it), or a phrase saying what else it is (``"is not a canopyrt result"``)."""
    if attrs is None:
        return "is not a canopyrt result (not a NetCDF-4 file)"
    if "canopyrt_version" not in attrs or "scene_sha256" not in attrs:
        return "is not a canopyrt result of a run"
    sha = attrs.get("checkpoint_scene_sha256", attrs["scene_sha256"])
    if sha != scene_sha256:
        return "is the result of another scene (or of another version of this scene)"
    return "checkpoint" if "checkpoint_units_done" in attrs else "result"


def checkpoint_dataset(ds, sums, seed: int, scene_sha256: str, layout: str):
    """``ds`` (the partial result) with the state of ``sums`` attached; ``layout``: the
    :meth:`~canopyrt.tally.layout.TallyLayout.signature` of the rows the blocks hold."""
    out = ds.copy()
    out["checkpoint_blocks"] = (("checkpoint_block", "checkpoint_tally"), sums.blocks)
    out["checkpoint_sizes"] = (("checkpoint_block",), sums.sizes)
    out["checkpoint_counters"] = (("checkpoint_counter",), sums.counters.astype(np.int64))
    if sums.elements is not None:
        for key, arr in sums.elements.state().items():
            dims = (("checkpoint_last",) if key.startswith("last") else ("checkpoint_element",))
            out[f"checkpoint_element_{key}"] = (dims + ("checkpoint_band",) * (arr.ndim - 1), arr)
    out.attrs.update({"complete": int(sums.units_done == sums.nunits),
                      "photons_done": int(sums.photons_done),
                      "checkpoint_units_done": int(sums.units_done), "checkpoint_photons": int(sums.photons),
                      "checkpoint_seed": int(seed), "checkpoint_scene_sha256": scene_sha256,
                      "checkpoint_tally_layout": layout})
    return out


def stored_run(path: str):
    """``(photons, seed)`` the checkpoint in ``path`` was started with, or None when there is no
    readable checkpoint there (:func:`load_checkpoint` then says what is wrong)."""
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="h5netcdf") as f:
            a = dict(f.attrs)
    except Exception:   # noqa: BLE001 - missing or damaged: load_checkpoint explains
        return None
    if "checkpoint_photons" not in a or "checkpoint_seed" not in a:
        return None
    return int(a["checkpoint_photons"]), int(a["checkpoint_seed"])


def load_checkpoint(path: str, photons: int, seed: int, scene_sha256: str, length: int, layout: str):
    """The :class:`~canopyrt.trace.reduce.BlockSums` stored in ``path`` for this run, whose tally
    rows have ``length`` entries laid out as ``layout`` says (a
    :meth:`~canopyrt.tally.layout.TallyLayout.signature`): a checkpoint whose rows hold the
    tallies elsewhere (another canopyrt version) is refused, never misread."""
    import xarray as xr

    from .reduce import BlockSums

    if not os.path.exists(path):
        raise CheckpointError(f"{path}: no such checkpoint; run without --resume to start the run")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as f:
            f = f.load()
    except Exception as exc:   # noqa: BLE001 - any read failure means a damaged file
        raise CheckpointError(f"{path}: cannot read the checkpoint ({type(exc).__name__}: {exc}); it is "
                              "damaged: delete it and run without --resume") from None
    a = f.attrs
    if "checkpoint_blocks" not in f or "checkpoint_units_done" not in a:
        raise CheckpointError(f"{path}: holds no checkpoint state (a finished result, or not a canopyrt "
                              "checkpoint); run without --resume, or give the file an interrupted run wrote")
    for what, got, want in (("scene", a.get("checkpoint_scene_sha256"), scene_sha256),
                            ("seed", int(a.get("checkpoint_seed", -1)), int(seed)),
                            ("photon count", int(a.get("checkpoint_photons", -1)), int(photons))):
        if got != want:
            raise CheckpointError(f"{path}: the checkpoint is of another {what} ({got!r}, this run {want!r}); "
                                  "resume with the scene, seed and photon count it was started with, or "
                                  "run without --resume")
    if a.get("checkpoint_tally_layout") != layout:
        raise CheckpointError(f"{path}: the checkpoint's tallies are laid out differently from this run's "
                              "(written by another canopyrt version); run without --resume to start again")
    sums = BlockSums(photons, length)
    blocks = np.asarray(f["checkpoint_blocks"].values)
    if blocks.shape != sums.blocks.shape:
        raise CheckpointError(f"{path}: the checkpoint's tallies have shape {blocks.shape}, this run "
                              f"{sums.blocks.shape}: it was written by another version or scene; run "
                              "without --resume")
    sums.blocks[:] = blocks
    sums.sizes[:] = f["checkpoint_sizes"].values
    sums.counters[:] = f["checkpoint_counters"].values
    sums.units_done = int(a["checkpoint_units_done"])
    stored = {k[len("checkpoint_element_"):]: f[k].values for k in f.data_vars if k.startswith("checkpoint_element_")}
    sums.element_state = stored or None      # the run's element sums restore from it (engine.attach_elements)
    return sums
