"""The ``canopyrt`` command line: ``canopyrt COMMAND [ACTION] [options]``.

This module only dispatches: every command is a module of :mod:`canopyrt.commands` listed in
:data:`COMMANDS`, exposing ``add_parser(subparsers)`` and ``run(args)`` (see that package's
docstring). Commands planned by the architecture: ``run``, ``plan``, ``fit``, ``bsdf``,
``experiment``; all exist.

User errors (a :class:`canopyrt.commands.CommandError` or a ``ValueError`` raised while checking
parameters) are printed as one line ``canopyrt: error: ...`` on stderr with exit code 2, like
``argparse``'s own usage errors; ``--traceback`` shows the full traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .commands import CommandError

COMMANDS = ("canopyrt.commands.run", "canopyrt.commands.plan", "canopyrt.commands.experiment",
            "canopyrt.commands.bsdf", "canopyrt.commands.fit")
"""Modules providing the subcommands, in the order ``--help`` lists them."""

EXIT_USAGE = 2
"""Exit code for a user error (bad option or parameter), the same as argparse uses."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every command of :data:`COMMANDS` attached."""
    parser = argparse.ArgumentParser(
        prog="canopyrt",
        description="Monte Carlo photon tracing in plant canopies with fitted leaf BSDFs.")
    parser.add_argument("--version", action="version", version=f"canopyrt {__version__}")
    parser.add_argument("--traceback", action="store_true",
                        help="show the full Python traceback on errors (for bug reports)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit code
    (0 success, 2 user error). Usable from Python: ``main(["bsdf", "plot", "-o", "x.png"])``."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors: keep argparse's code
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else EXIT_USAGE)
    run = getattr(args, "_run", None)
    if run is None:  # a command module that did not set its run function (or action)
        print(f"canopyrt {args.command}: give an action; see `canopyrt {args.command} -h`", file=sys.stderr)
        return EXIT_USAGE
    try:
        return int(run(args) or 0)
    except (CommandError, ValueError) as exc:
        if args.traceback:
            raise
        msg = " ".join(str(exc).split())  # one line
        prog = getattr(args, "_prog", f"canopyrt {args.command}")
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
