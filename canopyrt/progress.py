"""Saying what a long phase is doing, so that no run leaves its user waiting blind.

Invariant: a phase that ends within :data:`QUIET_SECONDS` prints nothing; one that takes longer
says on stderr what it is doing once that time has passed, and how long it took when it ends.
Tracing itself has its own progress bar (tqdm); this is for the phases before it (building a
canopy entry, building Embree's BVH, compiling the numba kernels on a first run).
"""

from __future__ import annotations

import sys
import threading
import time
from contextlib import contextmanager

QUIET_SECONDS = 2.0


@contextmanager
def phase(what: str, enabled: bool = True, after: float = QUIET_SECONDS):
    """``with phase("building the Embree scene"):`` prints ``canopyrt: building the Embree
    scene ...`` if the block is still running after ``after`` seconds, then its duration."""
    if not enabled:
        yield
        return
    said = threading.Event()

    def say():
        said.set()
        print(f"canopyrt: {what} ...", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    timer = threading.Timer(after, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        if said.is_set():
            print(f"canopyrt: {what}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
