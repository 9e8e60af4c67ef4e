"""Chi-square goodness-of-fit of BSDF samplers against their pdf, over the whole sphere.

A small, reusable test helper (``from chi2 import ...``). The idea is the one of Mitsuba 3's
``chi2`` test harness (written here from scratch):

1. Bin the sphere into equal-area cells, uniform in ``mu = cos(theta)`` (in ``[-1, 1]``) and
   ``phi`` (in ``[0, 2 pi)``); ``d omega = d mu d phi`` so equal steps give equal areas.
2. Histogram the successful samples (``pdf > 0``) into the cells.
3. Integrate the claimed solid-angle pdf over every cell by an *adaptive* tensor Gauss-Legendre
   quadrature (see :func:`integrate_bins`): sharp lobes and bins straddling a lobe or a
   discontinuity are subdivided until the quadrature error is far below the Poisson noise of the
   cell's count.
4. Expected counts ``N * integral``; cells expecting fewer than ``min_expected`` samples are
   pooled into one; Pearson's statistic and its p-value from ``scipy.stats.chi2.sf``.

Failed samples (``pdf == 0``) are not histogrammed: the pdf of a sampler that can fail integrates
to the success probability ``P < 1``. The chi-square test is done conditionally on the number
``M`` of successes (expected counts ``N * integral * M / (N P)``, a rescaling within binomial
noise of 1, with ``cells - 1`` degrees of freedom), and :attr:`Chi2Result.integral_ok` tests
separately that ``M / N`` matches ``P = integral of the pdf over the sphere`` within binomial
error plus the quadrature's error estimate. Together the two checks test the full multinomial
(success/failure and where the successes land).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

TWO_PI = 2.0 * np.pi


def directions(mu, phi):
    """Unit vectors ``(N, 3)`` with ``z = mu`` and azimuth ``phi`` (radians)."""
    mu = np.asarray(mu, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    s = np.sqrt(np.clip(1.0 - mu * mu, 0.0, None))
    return np.stack([s * np.cos(phi), s * np.sin(phi), mu], axis=-1)


def bin_indices(wo, n_cos, n_phi):
    """Row-major cell index ``i_mu * n_phi + i_phi`` of every direction in ``wo`` (N, 3)."""
    mu = np.clip(wo[:, 2], -1.0, 1.0)
    phi = np.mod(np.arctan2(wo[:, 1], wo[:, 0]), TWO_PI)
    i = np.clip(np.floor((mu + 1.0) * 0.5 * n_cos).astype(np.int64), 0, n_cos - 1)
    j = np.clip(np.floor(phi / TWO_PI * n_phi).astype(np.int64), 0, n_phi - 1)
    return i * n_phi + j


def histogram(wo, n_cos, n_phi):
    """Counts per cell, shape ``(n_cos, n_phi)``."""
    idx = bin_indices(wo, n_cos, n_phi)
    return np.bincount(idx, minlength=n_cos * n_phi).reshape(n_cos, n_phi)


# --------------------------------------------------------------------------------------------
# adaptive quadrature over (mu, phi) cells
# --------------------------------------------------------------------------------------------

def _gauss_legendre_01(order):
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * (x + 1.0), 0.5 * w


@dataclass
class Quadrature:
    """Per-bin integrals and error estimates from :func:`integrate_bins`."""

    value: np.ndarray  # (n_mu, n_phi) integral of func over each bin (d omega = d mu d phi)
    error: np.ndarray  # (n_mu, n_phi) sum of |coarse - fine| over the accepted sub-cells
    evaluations: int  # number of integrand evaluations
    max_depth_hit: int  # sub-cells accepted only because the maximum depth was reached

    @property
    def total(self):
        return float(self.value.sum())

    @property
    def total_error(self):
        return float(self.error.sum())


def _cell_rule(func, mu0, mu1, ph0, ph1, xq, wq, chunk_points=1 << 21):
    """Tensor Gauss-Legendre rule on the rectangles ``[mu0, mu1] x [ph0, ph1]`` (arrays)."""
    q = xq.size
    out = np.empty(mu0.size)
    per = max(1, chunk_points // (q * q))
    w2 = wq[:, None] * wq[None, :]
    for s in range(0, mu0.size, per):
        sl = slice(s, s + per)
        dm = (mu1[sl] - mu0[sl])[:, None, None]
        dp = (ph1[sl] - ph0[sl])[:, None, None]
        mu = mu0[sl][:, None, None] + dm * xq[None, :, None]
        ph = ph0[sl][:, None, None] + dp * xq[None, None, :]
        mu, ph = np.broadcast_arrays(mu, ph)
        vals = np.asarray(func(directions(mu.reshape(-1), ph.reshape(-1))), dtype=np.float64)
        if vals.shape != (mu.size,):
            raise ValueError(f"integrand returned shape {vals.shape}, expected ({mu.size},)")
        if not np.all(np.isfinite(vals)):
            raise ValueError("integrand returned NaN or Inf")
        vals = vals.reshape(-1, q, q)
        out[sl] = (vals * w2).sum(axis=(1, 2)) * (dm * dp)[:, 0, 0]
    return out


def integrate_bins(func, mu_edges, phi_edges, tol, order=4, min_depth=1, max_depth=9):
    """Integrate ``func(wo) -> (N,)`` over every ``(mu, phi)`` bin, adaptively.

    ``mu_edges``, ``phi_edges``: increasing bin edges. ``tol(estimate)``: absolute tolerance of a
    whole bin as a function of the current estimate of its integral (array in, array out).
    Each cell (initially a bin) is estimated with an ``order x order`` Gauss-Legendre rule and
    as the sum of its four quarters; if the two differ by more than ``tol_bin * 2**-depth`` the
    quarters are refined in turn (the ``2**-depth`` share keeps the total error of a bin bounded
    by a small multiple of ``tol_bin`` even along a discontinuity, where each level needs about
    twice as many cells). The accepted value is the finer estimate; ``error`` adds up
    ``|coarse - fine|``, a conservative bound in smooth regions.
    """
    mu_edges = np.asarray(mu_edges, dtype=np.float64)
    phi_edges = np.asarray(phi_edges, dtype=np.float64)
    nm, nphi = mu_edges.size - 1, phi_edges.size - 1
    xq, wq = _gauss_legendre_01(order)
    im, ip = np.meshgrid(np.arange(nm), np.arange(nphi), indexing="ij")
    im, ip = im.ravel(), ip.ravel()
    mu0, mu1 = mu_edges[im], mu_edges[im + 1]
    ph0, ph1 = phi_edges[ip], phi_edges[ip + 1]
    binid = im * nphi + ip
    coarse = _cell_rule(func, mu0, mu1, ph0, ph1, xq, wq)
    evals = coarse.size * order * order
    value = np.zeros(nm * nphi)
    error = np.zeros(nm * nphi)
    forced = 0
    for depth in range(max_depth + 1):
        if binid.size == 0:
            break
        mm = 0.5 * (mu0 + mu1)
        pm = 0.5 * (ph0 + ph1)
        # children in the order (lo mu, lo phi), (lo, hi), (hi, lo), (hi, hi)
        cm0 = np.concatenate([mu0, mu0, mm, mm])
        cm1 = np.concatenate([mm, mm, mu1, mu1])
        cp0 = np.concatenate([ph0, pm, ph0, pm])
        cp1 = np.concatenate([pm, ph1, pm, ph1])
        cq = _cell_rule(func, cm0, cm1, cp0, cp1, xq, wq)
        evals += cq.size * order * order
        c = binid.size
        fine = cq[:c] + cq[c:2 * c] + cq[2 * c:3 * c] + cq[3 * c:]
        err = np.abs(fine - coarse)
        # current best estimate of every bin: accepted parts plus the still active cells
        est = value + np.bincount(binid, weights=fine, minlength=value.size)
        tol_cell = np.asarray(tol(np.abs(est)), dtype=np.float64)[binid] * 0.5 ** depth
        if depth == max_depth:
            accept = np.ones(c, dtype=bool)
            forced += int(np.count_nonzero(err > tol_cell))
        else:
            accept = err <= tol_cell
            if depth < min_depth:
                accept[:] = False
        np.add.at(value, binid[accept], fine[accept])
        np.add.at(error, binid[accept], err[accept])
        keep = ~accept
        keep4 = np.concatenate([keep, keep, keep, keep])
        binid = np.concatenate([binid, binid, binid, binid])[keep4]
        mu0, mu1, ph0, ph1 = cm0[keep4], cm1[keep4], cp0[keep4], cp1[keep4]
        coarse = cq[keep4]
    return Quadrature(value.reshape(nm, nphi), error.reshape(nm, nphi), evals, forced)


def sphere_edges(n_cos, n_phi):
    """Equal-area bin edges over the whole sphere: ``mu`` in [-1, 1], ``phi`` in [0, 2 pi]."""
    return np.linspace(-1.0, 1.0, n_cos + 1), np.linspace(0.0, TWO_PI, n_phi + 1)


def integrate_sphere(func, n_cos=40, n_phi=80, atol=1e-7, rtol=1e-6, **kw):
    """Integral of ``func`` over the sphere (or part of it: ``func`` may be zero elsewhere).

    Per-bin tolerance ``atol / bins + rtol * |bin|``. Returns a :class:`Quadrature`.
    """
    me, pe = sphere_edges(n_cos, n_phi)
    nb = n_cos * n_phi
    return integrate_bins(func, me, pe, lambda est: atol / nb + rtol * est, **kw)


# --------------------------------------------------------------------------------------------
# the chi-square test
# --------------------------------------------------------------------------------------------

@dataclass
class Chi2Result:
    """Outcome of :func:`chi2_test`; ``ok(alpha)`` tells whether both checks pass."""

    statistic: float
    dof: int
    pvalue: float
    n_samples: int  # N, samples drawn
    n_success: int  # M, samples with pdf > 0
    integral: float  # P, quadrature of the pdf over the sphere
    integral_tol: float  # allowed |M/N - P|
    quad_error: float  # the quadrature's own error estimate (sum over bins)
    observed: np.ndarray = field(repr=False)
    expected: np.ndarray = field(repr=False)  # N * per-bin integral (not rescaled)
    n_cells: int = 0  # cells entering the statistic (after pooling)
    n_pooled: int = 0  # bins pooled because they expect < min_expected
    impossible: int = 0  # samples in bins whose pdf integral is exactly 0
    evaluations: int = 0

    @property
    def integral_ok(self):
        return abs(self.n_success / self.n_samples - self.integral) <= self.integral_tol

    def ok(self, alpha=0.01):
        return self.pvalue > alpha and self.integral_ok and self.impossible == 0

    def report(self, top=6):
        """A human-readable summary with the cells that deviate most (for failure messages)."""
        n_cos, n_phi = self.observed.shape
        scale = self.n_success / max(self.expected.sum(), 1e-300)
        e = self.expected * scale
        z = (self.observed - e) / np.sqrt(np.maximum(e, 1.0))
        order = np.argsort(-np.abs(z), axis=None)[:top]
        lines = [
            f"chi2 = {self.statistic:.1f} with {self.dof} dof, p = {self.pvalue:.3g}; "
            f"{self.n_cells} cells ({self.n_pooled} bins pooled); "
            f"success fraction M/N = {self.n_success / self.n_samples:.6f} vs pdf integral "
            f"{self.integral:.6f} (allowed difference {self.integral_tol:.2g}, quadrature error "
            f"estimate {self.quad_error:.2g}); samples in zero-pdf bins: {self.impossible}",
            "most deviating bins (mu range, phi range deg, observed, expected, z):"]
        for k in order:
            i, j = divmod(int(k), n_phi)
            lines.append(
                f"  mu [{-1 + 2 * i / n_cos:+.3f}, {-1 + 2 * (i + 1) / n_cos:+.3f}] "
                f"phi [{360 * j / n_phi:.1f}, {360 * (j + 1) / n_phi:.1f}]: "
                f"{self.observed[i, j]} vs {e[i, j]:.1f} (z = {z[i, j]:+.2f})")
        return "\n".join(lines)


def pearson(observed, expected, min_expected=5.0):
    """Pearson's statistic with low-expectation pooling.

    Cells expecting fewer than ``min_expected`` counts are pooled into one cell; if that pooled
    cell still expects fewer than ``min_expected`` it is merged with the smallest regular cell.
    Returns ``(statistic, dof, cells, pooled)`` with ``dof = cells - 1`` (the total is fixed).
    """
    o = np.asarray(observed, dtype=np.float64).ravel()
    e = np.asarray(expected, dtype=np.float64).ravel()
    low = e < min_expected
    oo, ee = list(o[~low]), list(e[~low])
    n_pooled = int(np.count_nonzero(low))
    if n_pooled:
        po, pe = o[low].sum(), e[low].sum()
        if pe >= min_expected or not ee:
            oo.append(po)
            ee.append(pe)
        else:
            k = int(np.argmin(ee))
            oo[k] += po
            ee[k] += pe
    oo, ee = np.array(oo), np.array(ee)
    good = ee > 0
    stat = float(np.sum((oo[good] - ee[good]) ** 2 / ee[good]))
    if np.any(~good & (oo > 0)):
        stat = np.inf
    cells = int(np.count_nonzero(good))
    return stat, max(cells - 1, 1), cells, n_pooled


def chi2_test(wo, pdf_sampled, pdf_func, n_cos=40, n_phi=80, min_expected=5.0, quad_eps=0.05,
              order=3, max_depth=9, n_sigma=4.0):
    """Test that the successful samples ``wo`` are distributed as ``pdf_func``.

    ``wo`` (N, 3): sampled directions; ``pdf_sampled`` (N,): the pdf the sampler returned
    (``== 0`` marks a failed sample, left out of the histogram); ``pdf_func(wo) -> (K,)``: the
    claimed solid-angle density. ``quad_eps``: per-bin quadrature tolerance as a fraction of the
    bin's Poisson standard deviation ``sqrt(max(N I, 1))``, so quadrature error cannot move the
    statistic noticeably. The integral check allows ``n_sigma`` binomial standard errors plus
    three times the quadrature's error estimate.
    """
    wo = np.asarray(wo, dtype=np.float64)
    good = np.asarray(pdf_sampled) > 0.0
    n = wo.shape[0]
    m = int(np.count_nonzero(good))
    obs = histogram(wo[good], n_cos, n_phi)
    me, pe = sphere_edges(n_cos, n_phi)

    def tol(est):
        return quad_eps * np.sqrt(np.maximum(n * est, 1.0)) / n

    quad = integrate_bins(pdf_func, me, pe, tol, order=order, max_depth=max_depth)
    integral = quad.total
    expected = n * quad.value
    impossible = int(obs[quad.value <= 0.0].sum())
    scaled = expected * (m / expected.sum()) if expected.sum() > 0 else expected
    stat, dof, cells, pooled = pearson(obs, scaled, min_expected)
    pval = float(stats.chi2.sf(stat, dof)) if np.isfinite(stat) else 0.0
    p = min(max(integral, 0.0), 1.0)
    itol = n_sigma * np.sqrt(max(p * (1.0 - p), 1.0 / n) / n) + 3.0 * quad.total_error + 1e-9
    return Chi2Result(stat, dof, pval, n, m, integral, float(itol), quad.total_error, obs, expected,
                      cells, pooled, impossible, quad.evaluations)


def sample_chi2(bsdf, wi, n=1_000_000, seed=0, hero=0, band=None, **kw):
    """Draw ``n`` samples of ``bsdf.sample(wi, u, hero)`` with a fixed seed and run
    :func:`chi2_test` against ``bsdf.pdf(wi, .)`` (column ``band``, default ``hero``, when
    the parameters are per band). Returns ``(Chi2Result, wo, weight, pdf)``."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, 3))
    wi = np.asarray(wi, dtype=np.float64)
    wo, weight, pdf = bsdf.sample(wi, u, hero=hero)
    col = hero if band is None else band

    def pdf_func(w):
        p = bsdf.pdf(wi, w)
        return p if p.ndim == 1 else p[:, col]

    return chi2_test(wo, pdf, pdf_func, **kw), wo, weight, pdf
