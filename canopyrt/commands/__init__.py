"""Subcommands of the ``canopyrt`` command line (see :mod:`canopyrt.cli`).

Each command lives in its own module here and exposes two functions:

* ``add_parser(subparsers)``: add its parser to the ``argparse`` sub-parser action of the
  top-level parser (and its own sub-actions, if any), and ``set_defaults(_run=run)``;
* ``run(args) -> int``: do the work for the parsed ``args`` and return the exit code.

Modules must import their heavy dependencies (numba kernels, matplotlib) inside ``run`` so that
``canopyrt --help`` stays fast. A user error is reported by raising :class:`CommandError` (or a
``ValueError`` from the library): the dispatcher prints it on one line and exits with code 2.
"""


class CommandError(Exception):
    """A mistake the user can fix (bad option value, missing file): printed without traceback."""
