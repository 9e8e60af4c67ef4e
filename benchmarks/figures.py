"""One machine-readable line per benchmark figure, for ``benchmarks/run_all.py``.

A benchmark prints its human-readable report and, for each headline figure, a line

    FIGURE {"name": ..., "value": ..., "unit": ..., "target": ..., "op": ">=", "met": true}

(``target``/``op``/``met`` are null for figures without a target). ``run_all.py`` collects
these lines from every script's output into one table.
"""

from __future__ import annotations

import json


def figure(name: str, value: float, unit: str, target: float | None = None, op: str = ">=",
           note: str = "") -> None:
    """Print the ``FIGURE`` line of one figure (``op``: how the value must compare to the target)."""
    met = None
    if target is not None:
        met = bool({">=": value >= target, "<=": value <= target}[op])
    print("FIGURE " + json.dumps({"name": name, "value": float(value), "unit": unit,
                                  "target": target, "op": op if target is not None else None,
                                  "met": met, "note": note}), flush=True)
