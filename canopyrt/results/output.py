"""Where results go: checked before any work is done, and never over what the user did not ask
to replace.

Invariant: a file is written only by renaming a complete temporary file (``<path>.part``, in the
same directory) onto its path, so a reader, a crash or a kill sees the old file or the new one,
never a mix; and only where :func:`prepare_output` agreed beforehand: nothing exists there yet,
or a file that ``replaceable`` recognises as one of canopyrt's own of the same kind, or any
regular file when the user said ``force``; never one of the run's inputs (its scene file and the
files the scene reads), ``force`` or not. A symbolic link is followed (its target is written,
the link stays); directories, devices, pipes and sockets are never replaced, ``force`` or not.
The directory must exist and accept a new file, which is tried before any work starts, so a bad
path costs a second, not a run. A stale ``<path>.part`` left by a killed process is removed by
the next :func:`prepare_output` of that path, and a failed write removes its own.
"""

from __future__ import annotations

import os
import stat

PART_SUFFIX = ".part"
"""Suffix of the temporary file a write goes through (``result.nc.part``)."""


class OutputError(ValueError):
    """An output path that cannot or may not be written; the message says what to change."""


def prepare_output(path, what: str = "-o", replaceable=None, force: bool = False,
                   force_option: str = "--force", inputs: dict | None = None) -> str:
    """Check that ``path`` may be written; return the real path the write must go to.

    ``what`` names the option in messages (``"-o"``, ``"--export"``). ``replaceable(real_path)``
    returns ``None`` for an existing file canopyrt may replace (one of its own results of the
    same kind), else a short description of what the file is (``"is the scene file"``); without
    it every existing file is refused. ``force`` replaces any existing regular file, except
    ``inputs`` (``{real path: what it is}``, e.g. :meth:`canopyrt.config.Scene.inputs`), which
    are never replaced. Raises :class:`OutputError` before anything is written.
    """
    shown = os.fspath(path)
    if not shown:
        raise OutputError(f"{what}: give a file name")
    real = os.path.realpath(shown)                 # a link's target: the link itself stays
    via = f" (a link to {real})" if real != os.path.abspath(shown) else ""
    if inputs and real in inputs:
        raise OutputError(f"{what} {shown}{via} is {inputs[real]}: canopyrt never writes over its "
                          "inputs; choose another file name")
    if os.path.isdir(real):
        raise OutputError(f"{what} {shown}{via} is a directory: give a file name inside it, e.g. "
                          f"{os.path.join(shown, 'result.nc')}")
    if os.path.lexists(real):
        mode = os.stat(real).st_mode
        if not stat.S_ISREG(mode):
            raise OutputError(f"{what} {shown}{via} is not a regular file (a device, pipe or "
                              "socket); canopyrt does not replace it: give a file name")
        if not force:
            reason = "exists" if replaceable is None else replaceable(real)
            if reason is not None:
                raise OutputError(f"{what} {shown}{via} {reason}; it is left as it is: choose "
                                  f"another file name, or add {force_option} to replace it")
    directory = os.path.dirname(real)
    if not os.path.isdir(directory):
        raise OutputError(f"{what} {shown}: the directory {directory} does not exist: create it "
                          "or choose another path")
    _remove_stale_part(real)
    _try_create(real, what, shown)
    return real


def part_path(real: str) -> str:
    """The temporary file a write of ``real`` goes through."""
    return real + PART_SUFFIX


def write_atomic(path, write) -> None:
    """Write ``path`` by ``write(temporary_path)``, then rename the temporary file onto it.

    On any failure or interruption (``KeyboardInterrupt`` included) the temporary file is
    removed and ``path`` is left as it was."""
    real = os.path.realpath(os.fspath(path))
    tmp = part_path(real)
    try:
        write(tmp)
        os.replace(tmp, real)
    except BaseException:
        if os.path.lexists(tmp):
            os.remove(tmp)
        raise


def write_netcdf_atomic(ds, path) -> None:
    """``ds.to_netcdf(path)`` (h5netcdf) through :func:`write_atomic`."""
    write_atomic(path, lambda tmp: ds.to_netcdf(tmp, engine="h5netcdf"))


def _remove_stale_part(real: str) -> None:
    tmp = part_path(real)
    if os.path.lexists(tmp) and stat.S_ISREG(os.lstat(tmp).st_mode):
        os.remove(tmp)          # left by a killed run of this same output: ours, and incomplete


def _try_create(real: str, what: str, shown: str) -> None:
    """Create and remove the temporary file once: the directory really takes a new file."""
    tmp = part_path(real)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except OSError as exc:
        raise OutputError(f"{what} {shown}: cannot write in {os.path.dirname(real)} "
                          f"({exc.strerror}); choose another path") from None
    os.close(fd)
    os.remove(tmp)


def netcdf_attrs(path: str) -> dict | None:
    """The global attributes of a NetCDF-4 (HDF5) file, or ``None`` if it is not one."""
    try:
        import h5py
        with h5py.File(path, "r") as f:
            return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    except Exception:  # noqa: BLE001 - anything unreadable is "not a NetCDF-4 file"
        return None
