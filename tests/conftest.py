"""Test-suite setup: the analytic references in ``tests/references`` are importable as
``references`` in every pytest import mode."""

import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)


import contextlib

import pytest


@pytest.fixture
def interrupted_at_unit(monkeypatch):
    """``with interrupted_at_unit(k):`` makes merging unit ``k`` raise ``KeyboardInterrupt``
    (Ctrl-C between units, as a signal would arrive), and undoes it when the block ends."""
    import canopyrt.trace.reduce as R

    @contextlib.contextmanager
    def at(unit_to_stop: int):
        original = R.BlockSums.merge

        def interrupt(self, unit, *a, **k):
            if unit == unit_to_stop:
                raise KeyboardInterrupt
            return original(self, unit, *a, **k)

        monkeypatch.setattr(R.BlockSums, "merge", interrupt)
        try:
            yield
        finally:
            monkeypatch.setattr(R.BlockSums, "merge", original)
    return at
