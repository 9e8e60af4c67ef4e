"""Photon counts as people write them: ``1e9``, ``1_000_000``, ``2.5e6``.

Invariant: :func:`parse_count` returns a Python ``int`` equal to the exact decimal value that was
written, or raises ``ValueError`` with a sentence that says what is wrong and what to write
instead. A count must be a whole number (``2.5e6`` is 2,500,000; ``1.5`` and ``1e-3`` are not
counts), within ``[lo, hi]``; ``hi`` defaults to the largest photon index the tracer can hold
(a 64-bit integer). Strings are read as decimal numbers, so ``"1e30"`` is exactly 10**30 (and
refused as too large) rather than the float 1.0000000000000000199e30; underscores may group digits
as in Python and TOML (``1_000_000``), but not lead, trail or double. Booleans, NaN and infinity
are refused. Floats (as TOML gives ``photons = 1e6``) count when their value is whole.
"""

from __future__ import annotations

import math
import re
from decimal import Decimal

MAX_COUNT = 2 ** 63 - 1
"""Largest count: photon indices are 64-bit integers in the tracer's random streams."""

_NUMBER = re.compile(r"[+-]?\d+(?:_\d+)*(?:\.(?:\d+(?:_\d+)*)?)?(?:[eE][+-]?\d+)?")
"""A decimal number with optional fraction, exponent and single underscores between digits."""


def parse_count(value, what: str = "photons", lo: int = 0, hi: int = MAX_COUNT) -> int:
    """``value`` (an int, a float or a string such as ``"1e9"``) as an exact ``int`` count.

    ``what`` names the quantity in the error messages (e.g. ``"--photons"``). Raises
    ``ValueError`` for anything that is not a whole number in ``[lo, hi]``.
    """
    if isinstance(value, bool):
        raise ValueError(f"{what} must be a whole number, got {value!r}")
    if isinstance(value, int):
        exact = Decimal(value)
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{what} must be a whole number, got {value!r}")
        exact = Decimal(repr(value))            # the shortest decimal that reads back as value
    elif isinstance(value, str):
        text = value.strip()
        if not _NUMBER.fullmatch(text):
            raise ValueError(f"{what} must be a whole number such as 1000000, 1e6 or 1_000_000, "
                             f"got {value!r}")
        exact = Decimal(text.replace("_", ""))
    else:
        raise ValueError(f"{what} must be a whole number, got {type(value).__name__} {value!r}")
    if exact != exact.to_integral_value():
        raise ValueError(f"{what} must be a whole number, got {_show(value)} (a count has no "
                         "fraction)")
    if exact < lo:              # compared as decimals: int() of 1e999999999 would not finish
        reason = "it cannot be negative" if exact < 0 else f"give at least {lo:,}"
        raise ValueError(f"{what} must be >= {lo:,}, got {_show(value)}: {reason}")
    if exact > hi:
        raise ValueError(f"{what} must be <= {hi:,} ({hi:.3g}), got {_show(value)}")
    return int(exact)


def _show(value) -> str:
    return value.strip() if isinstance(value, str) else repr(value)
