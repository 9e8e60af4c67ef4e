"""Throughput of the leaf BSDF models: samples/s (``sample``, which also returns the pdf) and
evaluations/s (``eval_pdf``), on one thread and on all threads.

Models: ``Lambertian`` (the baseline), ``MicrofacetBRDF``, ``DualMicrofacetBTDF`` and the full
``Leaf`` (``MicrofacetBRDF`` front and back + ``DualMicrofacetBTDF``), with the paper's Table II
initial BTDF values (kL 0.3, n 1.5, alpha 1.0, alpha2 0.4, beta 1.0). Each is timed two ways:

* ``class``: the public methods ``model.sample(wi, u)`` and ``model.eval_pdf(wi, wo)`` (input
  checks, allocation and reshaping included);
* ``kernel``: ``canopyrt.bsdf.kernels.dispatch.sample_map`` / ``eval_map`` called directly with
  preallocated outputs, which separates the Python overhead from the numba work.

Inputs: ``--n`` (default 2e6) incidence directions uniform over the whole sphere (both sides of
the leaf), uniform ``u`` in [0, 1)^3 and, for evaluation, exit directions uniform over the sphere
(half reflection, half transmission); fixed seed. Each timing is the best of ``--repeats`` rounds
after a warm-up (rounds cycle through all configurations, so load from other processes is spread
evenly); the load average is printed, as other work on the machine lowers every figure.
Ratios are to Lambertian on the same path and thread count.

    python3 benchmarks/bsdf_throughput.py [--n 2000000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

try:
    import canopyrt  # noqa: F401
except ImportError:  # run from a source checkout without installing
    sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))

import numba  # noqa: E402

from canopyrt.bsdf import DualMicrofacetBTDF, Lambertian, Leaf, MicrofacetBRDF  # noqa: E402
from canopyrt.bsdf.kernels import dispatch  # noqa: E402
from canopyrt.results.provenance import cpu_model  # noqa: E402

TARGET_LEAF_PER_CORE = 2.0  # M samples/s, leaf sample + pdf on one thread


def models():
    """The benchmarked models, Lambertian first (the ratios' baseline)."""
    brdf = MicrofacetBRDF(kd=0.05, ks=0.3, n=1.5, alpha=0.3)
    btdf = DualMicrofacetBTDF(kL=0.3, n=1.5, alpha=1.0, alpha2=0.4, beta=1.0)
    return [
        ("Lambertian", Lambertian(0.4, 0.4)),
        ("MicrofacetBRDF", brdf),
        ("DualMicrofacetBTDF", btdf),
        ("Leaf", Leaf(brdf, MicrofacetBRDF(kd=0.08, ks=0.2, n=1.5, alpha=0.5), btdf)),
    ]


def sphere(rng, n):
    """Unit vectors uniform on the sphere, away from the exactly-grazing |z| < 1e-6."""
    z = rng.uniform(-1.0, 1.0, n)
    z = np.where(np.abs(z) < 1e-6, 1e-6, z)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    s = np.sqrt(1.0 - z * z)
    return np.ascontiguousarray(np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=float, default=2e6, help="directions per batch")
    p.add_argument("--repeats", type=int, default=5, help="timed runs per figure (best is kept)")
    p.add_argument("--seed", type=int, default=20240601)
    args = p.parse_args(argv)
    n = int(args.n)
    rng = np.random.default_rng(args.seed)
    wi = sphere(rng, n)
    wo = sphere(rng, n)
    u = np.ascontiguousarray(rng.random((n, 3)))

    max_threads = numba.config.NUMBA_NUM_THREADS
    thread_counts = sorted({1, max_threads})
    print("machine:")
    print(f"  CPU      {cpu_model()}")
    print(f"  cores    {os.cpu_count()} logical (os.cpu_count), numba threads available: {max_threads}"
          f", threading layer: {numba.config.THREADING_LAYER}")
    print(f"  software python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}")
    print(f"batch: {n:,} directions, best of {args.repeats} after a warm-up; "
          "wi and wo uniform on the sphere, u uniform")
    print()

    # Every (model, threads, path, operation) is timed once per round and rounds repeat, so that
    # each figure's best-of is drawn from moments spread over the whole run: a burst of load from
    # another process then hurts no configuration more than the others.
    cases = []  # (key, threads, fn)
    for name, m in models():
        P = np.ascontiguousarray(m.params.copy())  # writable, as the classes pass it
        mid, nb = m.model_id, m.bands
        wo_out, w_out, pdf_out = np.empty((n, 3)), np.empty((n, nb)), np.empty(n)
        f_out, p_out = np.empty((n, nb)), np.empty((n, nb))
        fns = {
            ("class", "sample"): (lambda m=m: m.sample(wi, u)),
            ("class", "eval"): (lambda m=m: m.eval_pdf(wi, wo)),
            ("kernel", "sample"): (lambda mid=mid, P=P, a=wo_out, b=w_out, c=pdf_out:
                                   dispatch.sample_map(mid, P, 0, wi, u, a, b, c)),
            ("kernel", "eval"): (lambda mid=mid, P=P, a=f_out, b=p_out:
                                 dispatch.eval_map(mid, P, wi, wo, a, b)),
        }
        for threads in thread_counts:
            for (path, op), fn in fns.items():
                cases.append(((name, threads, path, op), threads, fn))
        # sanity: the direct kernel does what the class does
        dispatch.sample_map(mid, P, 0, wi, u, wo_out, w_out, pdf_out)
        wo_c, _, pdf_c = m.sample(wi[:1000], u[:1000])
        assert np.array_equal(wo_c, wo_out[:1000]) and np.array_equal(pdf_c, pdf_out[:1000])

    load0 = os.getloadavg()[0]
    best = {}
    for _, threads, fn in cases:  # warm-up: load or compile every kernel
        numba.set_num_threads(threads)
        fn()
    for _ in range(args.repeats):
        for key, threads, fn in cases:
            numba.set_num_threads(threads)
            t0 = time.perf_counter()
            fn()
            best[key] = min(best.get(key, float("inf")), time.perf_counter() - t0)
    load1 = os.getloadavg()[0]
    results = {}  # (name, threads, path) -> (Msamples/s, Mevals/s)
    for (name, threads, path, op), t in best.items():
        s_, e_ = results.get((name, threads, path), (None, None))
        rate = n / t / 1e6
        results[(name, threads, path)] = (rate, e_) if op == "sample" else (s_, rate)
    numba.set_num_threads(max_threads)

    hdr = (f"{'model':<20} {'threads':>7} {'path':<7} {'Msamples/s':>11} {'Mevals/s':>9} "
           f"{'sample ratio':>13} {'eval ratio':>11}")
    print(hdr)
    print("-" * len(hdr))
    for threads in thread_counts:
        for path in ("class", "kernel"):
            base_s, base_e = results[("Lambertian", threads, path)]
            for name, _ in models():
                s, e = results[(name, threads, path)]
                print(f"{name:<20} {threads:>7} {path:<7} {s:11.2f} {e:9.2f} {s / base_s:13.3f} "
                      f"{e / base_e:11.3f}")
        print()
    if max_threads > 1:
        print("parallel speed-up (all threads / 1 thread, kernel path):")
        for name, _ in models():
            s1, e1 = results[(name, 1, "kernel")]
            sn, en = results[(name, max_threads, "kernel")]
            print(f"  {name:<20} sample x{sn / s1:.2f}, eval x{en / e1:.2f} on {max_threads} threads")
        print()
    busy = max(load0, load1) > 0.5 * (os.cpu_count() or 1)
    print(f"load average (1 min) before/after: {load0:.2f} / {load1:.2f}"
          + ("  -- WARNING: the machine was busy; figures are lower bounds" if busy else ""))
    leaf = results[("Leaf", 1, "kernel")][0]
    leaf_cls = results[("Leaf", 1, "class")][0]
    status = "met" if leaf >= TARGET_LEAF_PER_CORE else "NOT met"
    print(f"Leaf sample+pdf per core >= {TARGET_LEAF_PER_CORE:.1f} M/s: {status} ({leaf:.2f} M/s)"
          f"   [kernel path, 1 thread; through Leaf.sample(): {leaf_cls:.2f} M/s]")
    from figures import figure
    figure("BSDF: Leaf sample + pdf, 1 thread", leaf, "M/s", TARGET_LEAF_PER_CORE)
    for name, _ in models():
        if name != "Leaf":
            figure(f"BSDF: {name} sample + pdf, 1 thread", results[(name, 1, "kernel")][0], "M/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
