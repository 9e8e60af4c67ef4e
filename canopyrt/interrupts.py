"""Interruptions of a run: Ctrl-C and SIGTERM, seen the same way everywhere.

Invariant: within :func:`sigterm_as_interrupt`, ``SIGTERM`` (what batch systems such as SLURM
send at the wall-time limit) raises :class:`Terminated`, a ``KeyboardInterrupt``, so every place
that saves work on Ctrl-C saves it on ``SIGTERM`` too; :func:`signal_number` tells the two apart
afterwards (exit code ``128 +`` it). Within :func:`deferred_interrupts` both signals only note
that they came, so what is being written there is written whole. Both are no-ops outside the
main thread, where Python cannot install signal handlers.
"""

from __future__ import annotations

import contextlib
import signal
import threading


class Terminated(KeyboardInterrupt):
    """``SIGTERM`` received, raised in the main thread like Ctrl-C's ``KeyboardInterrupt``."""

    signum = signal.SIGTERM


def signal_number(exc: BaseException) -> int:
    """The signal behind an interruption: ``SIGTERM`` for :class:`Terminated`, else ``SIGINT``."""
    return int(getattr(exc, "signum", signal.SIGINT))


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block, ``SIGTERM`` raises :class:`Terminated` in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated()
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def deferred_interrupts():
    """Ctrl-C and SIGTERM wait until the block is done; the names of those that came are in the
    yielded list."""
    received = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def note(signum, frame):
        received.append(signal.Signals(signum).name)
    previous = {s: signal.signal(s, note) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
