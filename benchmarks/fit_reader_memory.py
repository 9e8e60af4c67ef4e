"""Peak memory and time of reading a large measurement CSV (``canopyrt.fit.read_measurements``).

The table has the size of the PROSPECULAR principal-plane set: 491 samples x 12 views x 2,101
wavelengths (400-2500 nm) = 12.4 million rows of ``sample, theta_i, theta_o, phi_o, wavelength,
bcrf``, written once to a temporary file (about 0.9 GB; made-up reflectance factors, fixed seed;
the file is removed afterwards). The read runs in a fresh Python process, whose peak resident
memory (``ru_maxrss``) and wall time are printed, with the target line
``peak memory <= 1 GB for a 12 M-row file: met/NOT met``.

    python3 benchmarks/fit_reader_memory.py [--samples 491] [--keep FILE]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGET_MB = 1024.0

CHILD = """
import resource, sys, time
sys.path.insert(0, {root!r})
from canopyrt.fit.measurements import read_measurements
t = time.perf_counter()
ds = read_measurements({path!r})
dt = time.perf_counter() - t
print(ds.sizes["view"], ds.sizes["wavelength"], dt, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
"""


def write_table(path: str, samples: int, seed: int = 1) -> int:
    """The made-up table; returns its number of rows."""
    rng = np.random.default_rng(seed)
    wl = np.arange(400, 2501)
    views = [(0.0 if z == 0 else az, float(z)) for az in (180.0, 0.0) for z in range(0, 70, 10)
             if not (az == 180.0 and z == 0) and not (az == 0.0 and z == 40)]
    rows = 0
    with open(path, "w") as f:
        f.write("sample,theta_i,theta_o,phi_o,wavelength,bcrf\n")
        for s in range(samples):
            base = rng.uniform(0.05, 0.5, wl.size)
            for az, z in views:
                vals = base * (1.0 + 0.3 * rng.random(wl.size))
                f.write("".join(f"leaf-{s:03d},40,{z:g},{az:g},{w},{v:.6f}\n" for w, v in zip(wl, vals)))
                rows += wl.size
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=491)
    ap.add_argument("--keep", default=None, help="write the table here and keep it (default: a temporary file)")
    args = ap.parse_args(argv)
    tmp = None
    path = args.keep
    if path is None:
        tmp = tempfile.TemporaryDirectory()
        path = os.path.join(tmp.name, "table.csv")
    try:
        t = time.perf_counter()
        rows = write_table(path, args.samples)
        print(f"wrote {rows:,} rows ({os.path.getsize(path) / 1e9:.2f} GB) in {time.perf_counter() - t:.0f} s")
        out = subprocess.run([sys.executable, "-c", CHILD.format(root=ROOT, path=path)], capture_output=True,
                             text=True, check=True)
        views, nwl, dt, peak = out.stdout.split()
        peak = float(peak)
        print(f"read {rows:,} rows into {views} views x {nwl} wavelengths in {float(dt):.1f} s; "
              f"peak resident memory {peak:,.0f} MB (the process, Python and its imports included)")
        verdict = "met" if peak <= TARGET_MB else "NOT met"
        print(f"peak memory <= 1 GB for a {rows / 1e6:.1f} M-row file: {verdict} ({peak:,.0f} MB)")
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
