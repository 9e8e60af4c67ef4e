"""Subcommands of the ``canopyrt`` command line (see :mod:`canopyrt.cli`).

Each command lives in its own module here and exposes two functions:

* ``add_parser(subparsers)``: add its parser to the ``argparse`` sub-parser action of the
  top-level parser (and its own sub-actions, if any), and ``set_defaults(_run=run)``;
* ``run(args) -> int``: do the work for the parsed ``args`` and return the exit code.

Modules must import their heavy dependencies (numba kernels, matplotlib) inside ``run`` so that
``canopyrt --help`` stays fast. A user error is reported by raising :class:`CommandError` (or a
``ValueError`` from the library): the dispatcher prints it on one line and exits with code 2.
"""


import argparse


MAX_THREADS = 4096
"""Most threads or worker processes an option accepts (a typo guard, not a machine limit)."""


def count_type(lo: int = 0, hi: int | None = None, what: str = "the count"):
    """An ``argparse`` ``type`` for counts written as people write them (``1e9``,
    ``1_000_000``, ``2.5e6``; see :mod:`canopyrt.config.counts`), in ``[lo, hi]`` (``hi``
    default: the largest 64-bit count); ``what`` names the value in messages."""
    from ..config.counts import MAX_COUNT, parse_count

    def parse(text: str) -> int:
        try:
            return parse_count(text, what, lo=lo, hi=MAX_COUNT if hi is None else hi)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = "count"          # argparse names the type in some messages
    return parse


def duration(seconds: float) -> str:
    """A wall time as people read it: ``12.3 s``, ``4.5 min``, ``2.1 h``."""
    if seconds < 90:
        return f"{seconds:.1f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


class CommandError(Exception):
    """A mistake the user can fix (bad option value, missing file): printed without traceback."""
