"""Telling the user what a run is doing: phases that take long, and diagnostics on request.

Invariant: a phase that ends within :data:`QUIET_SECONDS` says nothing; one that takes longer
says what it is doing once that time has passed, and how long it took when it ends. Tracing
itself has its own progress bar (tqdm); phases are what comes before it (building a canopy
entry, building Embree's BVH, compiling the numba kernels on a first run).

Phases are part of the progress display, like the tracing bar: on stderr whenever progress is
on (``progress=True``; the command line's default, off with ``--quiet``). Diagnostics (where
Embree was found and on which instruction set, what the BVH holds, batch sizes, checkpoint
writes, the cluster, how long each phase took) go through Python's :mod:`logging` under the
logger ``canopyrt`` at ``DEBUG``; the command line shows them with ``-v``
(:func:`configured`), and a program that imports canopyrt routes them as it configures logging.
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


@contextmanager
def configured(verbose: int = 0, quiet: bool = False):
    """While the block runs (a command of the command line), canopyrt's log records go to
    stderr as ``canopyrt: ...`` lines: warnings only with ``quiet``, ``INFO`` and up by default,
    diagnostics too (``DEBUG``) with ``verbose``. The logger is as it was afterwards."""
    saved = log.level, log.propagate
    handler = _Stderr()
    handler.setFormatter(logging.Formatter(FORMAT))
    log.addHandler(handler)
    log.setLevel(logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO)
    log.propagate = False
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(saved[0])
        log.propagate = saved[1]


class _Stderr(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is when a record comes (a test's captured
    stream, a notebook's), not to the stream of the moment it was made."""

    def __init__(self):
        super().__init__()

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):        # logging.StreamHandler sets it; the property decides
        pass


def _say(message: str) -> None:
    print(f"canopyrt: {message}", file=sys.stderr, flush=True)


@contextmanager
def phase(what: str, enabled: bool = True, after: float = QUIET_SECONDS):
    """``with phase("building the Embree scene"):`` says ``canopyrt: building the Embree
    scene ...`` if the block is still running after ``after`` seconds, then its duration
    (its duration is always logged at ``DEBUG``)."""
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
        log.debug("%s: %.2f s", what, took)
