"""The ``canopyrt`` command line: ``canopyrt COMMAND [ACTION] [options]``.

This module only dispatches: every command is a module of :mod:`canopyrt.commands` listed in
:data:`COMMANDS`, exposing ``add_parser(subparsers)`` and ``run(args)`` (see that package's
docstring). Commands planned by the architecture: ``run``, ``plan``, ``fit``, ``bsdf``,
``experiment``; all exist.

User errors (a :class:`canopyrt.commands.CommandError` or a ``ValueError`` raised while checking
parameters) are printed as one line ``canopyrt: error: ...`` on stderr with exit code 2, like
``argparse``'s own usage errors; an operating-system error (disk full, permission denied) is one
line with exit code 1. ``SIGTERM`` (what batch systems send at the wall-time limit) is handled
like Ctrl-C: a run writes its checkpoint and says how to resume; the exit code is 128 + the
signal number (130 for Ctrl-C, 143 for SIGTERM), and a closed output pipe (``| head``) ends the
command quietly (141). An unexpected error is one line that asks for a bug report; ``--traceback``
shows the full traceback instead of any of these lines.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from . import __version__
from .commands import CommandError
from .interrupts import Terminated, signal_number, sigterm_as_interrupt  # noqa: F401 (Terminated re-exported)

COMMANDS = ("canopyrt.commands.run", "canopyrt.commands.plan", "canopyrt.commands.experiment",
            "canopyrt.commands.bsdf", "canopyrt.commands.fit")
"""Modules providing the subcommands, in the order ``--help`` lists them."""

EXIT_USAGE = 2
"""Exit code for a user error (bad option or parameter), the same as argparse uses."""
EXIT_SYSTEM = 1
"""Exit code for an error of the system (disk full, permission denied) or of canopyrt itself."""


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
    for command in _leaf_parsers(parser):
        command.add_argument("-v", "--verbose", action="count", default=0,
                             help="also print diagnostics (where Embree was found, what the BVH holds, "
                                  "batches, checkpoints) on stderr")
    return parser


def _leaf_parsers(parser):
    """The parsers that take options: every (sub-)command without sub-actions of its own."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [parser]
    return [leaf for a in subs for p in dict.fromkeys(a.choices.values()) for leaf in _leaf_parsers(p)]


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit code
    (0 success, 1 system error, 2 user error, 128 + signal when interrupted). Usable from
    Python: ``main(["bsdf", "plot", "-o", "x.png"])``."""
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
    prog = getattr(args, "_prog", f"canopyrt {args.command}")
    from .progress import configured
    try:
        with sigterm_as_interrupt(), configured(getattr(args, "verbose", 0), getattr(args, "quiet", False)):
            code = int(run(args) or 0)
            sys.stdout.flush()            # here, where a closed pipe is still caught below
            return code
    except BrokenPipeError:
        # the reader of our output went away (``| head``): stop quietly, as Unix tools do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except KeyboardInterrupt as exc:
        if args.traceback:
            raise
        name = signal.Signals(signal_number(exc)).name
        print(f"{prog}: interrupted ({name}); nothing more was written", file=sys.stderr)
        return 128 + signal_number(exc)
    except (CommandError, ValueError) as exc:
        if args.traceback:
            raise
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        if args.traceback:
            raise
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_SYSTEM
    except Exception as exc:  # noqa: BLE001 - a bug: one line and how to report it
        if args.traceback:
            raise
        print(f"{prog}: internal error: {type(exc).__name__}: {_one_line(exc)}; this is a bug in "
              f"canopyrt {__version__}: please report it with the output of the same command "
              "run with `canopyrt --traceback ...`", file=sys.stderr)
        return EXIT_SYSTEM


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
