"""Where and with what a result was computed: for reports and benchmark printouts."""

from __future__ import annotations

import os
import platform


def cpu_model() -> str:
    """The CPU's model name (from ``/proc/cpuinfo`` where there is one)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_description() -> str:
    """``"<platform>, <cpu model>, <n> cores"``."""
    return f"{platform.platform()}, {cpu_model()}, {os.cpu_count()} cores"
