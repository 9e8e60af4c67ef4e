"""Telling the user what a run is doing: phases that take long, and diagnostics on request.

Invariant: a phase that ends within :data:`QUIET_SECONDS` says nothing; one that takes longer
says what it is doing once that time has passed, and how long it took when it ends. Tracing
itself has its own progress bar (tqdm); phases are what comes before it (building a canopy
entry, building Embree's BVH, compiling the numba kernels on a first run).

Everything goes through Python's :mod:`logging`, under the logger ``canopyrt``: phases at
``INFO``, diagnostics (where Embree was found and on which instruction set, what the BVH holds,
batch sizes, checkpoint writes, the cluster) at ``DEBUG``. The command line sets the level with
:func:`configure` (``--quiet``: warnings only, ``-v``: diagnostics too). A program that imports
canopyrt and configures no logging of its own still sees the phases of a run with
``progress=True`` on stderr, as the command line shows them; once it configures logging, its
handlers and levels decide.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from contextlib import contextmanager

QUIET_SECONDS = 2.0

log = logging.getLogger("canopyrt")
"""The package's logger; modules log diagnostics with ``log.debug`` (or a child logger)."""

FORMAT = "canopyrt: %(message)s"


def configure(verbose: int = 0, quiet: bool = False) -> None:
    """Send canopyrt's log records to stderr as ``canopyrt: ...`` lines: warnings only with
    ``quiet``, phases (``INFO``) by default, diagnostics too (``DEBUG``) with ``verbose``.
    Called once by the command line; idempotent."""
    level = logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO
    for h in list(log.handlers):
        if getattr(h, "_canopyrt", False):
            log.removeHandler(h)
    handler = _Stderr()
    handler.setFormatter(logging.Formatter(FORMAT))
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False


class _Stderr(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is when a record comes (a test's captured
    stream, a notebook's), not to the stream of the moment it was made."""

    _canopyrt = True

    def __init__(self):
        super().__init__()

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):        # logging.StreamHandler sets it; the property decides
        pass


def _say(message: str) -> None:
    if log.hasHandlers():                # the command line's handler, or the program's own
        log.info(message)
    else:                                # a program that set up no logging: stderr, as the CLI
        print(f"canopyrt: {message}", file=sys.stderr, flush=True)


@contextmanager
def phase(what: str, enabled: bool = True, after: float = QUIET_SECONDS):
    """``with phase("building the Embree scene"):`` says ``canopyrt: building the Embree
    scene ...`` if the block is still running after ``after`` seconds, then its duration
    (always logged at ``DEBUG``)."""
    if not enabled:
        yield
        return
    said = threading.Event()

    def say():
        said.set()
        _say(f"{what} ...")

    t0 = time.perf_counter()
    timer = threading.Timer(after, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        took = time.perf_counter() - t0
        if said.is_set():
            _say(f"{what}: done in {took:.1f} s")
        else:
            log.debug("%s: %.2f s", what, took)
