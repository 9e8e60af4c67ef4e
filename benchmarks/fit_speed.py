"""Speed of the leaf BTDF fit: 450-2300 nm at 1 nm (1851 wavelengths) of the GRIT-T pattern
(4 source zeniths x 49 views = 196 views per wavelength), noisy synthetic data at the paper's SNR.

Data: :func:`canopyrt.fit.synthetic_goniometer` with ``noise="paper"`` (SNR 500 from 450 to
2000 nm, falling below 10 above 2000 nm) and smooth, leaf-like parameter spectra inside Table II
(``kL`` low in the visible and high in the near infrared with dips in the water bands, ``n``
1.35-1.6, ``alpha`` 0.5-1.2, ``alpha2`` 0.45-0.65, ``beta`` 0.4-1.8); fixed seed.

The fit is the default :func:`canopyrt.fit.fit_btdf` (Table II start, stability procedure on,
no smoothing, no outlier removal), once with ``workers=1`` (in-process) and once with all cores
(``workers=None``), each timed from the call to the returned dataset (process start-up included).
The numba kernels are compiled (or loaded from the cache) in a short warm-up fit first. Prints
wall times, fits per second, the mean number of residual evaluations, stability restarts, the
share of successful fits, the mean NRMSE over 450-2300 nm and the target line
``fit 1851 wavelengths <= 60 s: met/NOT met (x s)`` for the all-cores run.

    python3 benchmarks/fit_speed.py [--workers N] [--skip-serial]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from canopyrt.fit.btdf import fit_btdf  # noqa: E402
from canopyrt.fit.synthetic import synthetic_goniometer  # noqa: E402

TARGET_S = 60.0


def _bump(wl, centre, width):
    return np.exp(-0.5 * ((wl - centre) / width) ** 2)


def leaf_like_spectra(wl):
    """Smooth parameter spectra (dict of arrays over ``wl`` in nm) inside Table II's bounds."""
    red_edge = 1.0 / (1.0 + np.exp(-(wl - 715.0) / 18.0))
    water = 0.55 * _bump(wl, 1450.0, 60.0) + 0.8 * _bump(wl, 1940.0, 80.0) + 0.25 * _bump(wl, 1200.0, 40.0)
    kL = np.clip(0.05 + 0.38 * red_edge * (1.0 - water) + 0.04 * _bump(wl, 550.0, 30.0), 0.01, 0.59)
    n = 1.45 + 0.1 * red_edge - 0.08 * (wl - 450.0) / 1850.0 + 0.08 * water
    alpha = 0.9 - 0.35 * _bump(wl, 680.0, 60.0) + 0.25 * (wl - 450.0) / 1850.0
    alpha2 = 0.6 - 0.12 * red_edge
    beta = 0.5 + 1.2 * _bump(wl, 620.0, 70.0) + 0.6 * water
    return {"kL": kL, "n": n, "alpha": alpha, "alpha2": alpha2, "beta": beta}


def _summary(res, dt):
    wl = res["wavelength"].values
    band = (wl >= 450) & (wl <= 2300)
    return (f"{dt:6.1f} s  ({res.sizes['wavelength'] / dt:6.1f} wavelengths/s)  "
            f"nfev mean {float(res['nfev'].mean()):5.1f}  restarts {int(res['restarts'].sum()):4d}  "
            f"success {float(res['success'].mean()) * 100:5.1f} %  "
            f"mean NRMSE {float(np.nanmean(res['nrmse'].values[band])):.4f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="processes for the parallel run (default: all cores)")
    ap.add_argument("--skip-serial", action="store_true", help="time only the parallel run")
    args = ap.parse_args(argv)

    wl = np.arange(450.0, 2301.0, 1.0)
    ds = synthetic_goniometer(leaf_like_spectra(wl), model="btdf", wavelengths=wl, noise="paper", seed=2021)
    print(f"data: {ds.sizes['view']} views x {ds.sizes['wavelength']} wavelengths "
          f"({wl[0]:g}-{wl[-1]:g} nm), paper SNR; cores: {os.cpu_count()}; "
          f"load average: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    fit_btdf(ds, wavelengths=(450.0, 460.0), workers=1, progress=False)  # warm-up (numba)

    if not args.skip_serial:
        t = time.perf_counter()
        serial = fit_btdf(ds, workers=1, progress=False)
        print("workers=1     :", _summary(serial, time.perf_counter() - t))
    t = time.perf_counter()
    par = fit_btdf(ds, workers=args.workers, progress=False)
    dt = time.perf_counter() - t
    label = f"workers={args.workers or 'all'}"
    print(f"{label:<14}:", _summary(par, dt))
    n = par.sizes["wavelength"]
    print(f"fit {n} wavelengths <= {TARGET_S:g} s: {'met' if dt <= TARGET_S else 'NOT met'} ({dt:.1f} s)")
    from figures import figure
    figure(f"fit: BTDF spectrum of {n} wavelengths, {label}", dt, "s", TARGET_S, "<=")


if __name__ == "__main__":
    main()
