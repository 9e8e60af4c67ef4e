"""Brute-force Monte Carlo of each slab of the dual-microfacet BTDF against the package's slab terms.

Independent reference: a photon simulation written here in plain numpy, sharing no code with
``canopyrt.bsdf`` (own GGX distribution, own Smith Lambda, own Fresnel from the s/p amplitude
coefficients, own facet sampler, own refraction). It follows the physics of the two slabs in
``canopyrt/bsdf/leaf-bsdf.md``:

* slab A (rough entry, smooth exit): a facet normal ``h`` is drawn and weighted to the
  visible-normal density of ``wi``; the photon keeps ``1 - F(wi.h; n)``, refracts through the
  facet into the leaf, is masked on the way down (height-correlated: the weight is multiplied
  by ``G2(wi, d) / G1(wi) = Beta(1 + L_i, 1 + L_d) (1 + L_i)``), then crosses the smooth back face
  with ``1 - F(|d.z|; 1/n)`` and Snell's law;
* slab B (smooth entry, rough exit): ``1 - F(wi.z; n)`` and Snell into the leaf, then a facet
  of the back face is drawn for the reversed internal direction ``u = -e`` with relative index
  ``1/n`` (total internal reflection at the facet kills the photon), ``1 - F(u.h; 1/n)``,
  refraction out and the masking of the exit direction as above.

Facet normals are *not* drawn by visible-normal sampling (the package's algorithm) but from the
defensive mixture ``(1 - e) D(h) h.z + e / (2 pi)`` and weighted by the ratio of the
visible-normal density ``G1(w) max(0, w.h) D(h) / w.z`` to that mixture; the uniform part keeps
the weights bounded (``D(h) h.z`` alone gives a weight ~ ``tan(theta_h)``, of infinite variance).

Exit directions are histogrammed on 12 x 24 equal-area bins in ``(|cos theta_o|, phi_o)``. The
package side is ``f_A |wo.z|`` or ``f_B |wo.z|`` from ``DualMicrofacetBTDF.slab_terms``
integrated over each bin by composite Gauss-Legendre quadrature. Per bin the difference is
judged by a z-score with the Monte Carlo standard error of the weighted histogram
(``sum w^2``) plus a small relative allowance for the quadrature, whose own error is checked to
be far below it (``test_quadrature_converged``).
"""

import math

import numpy as np
import pytest
from scipy import stats
from scipy.special import gammaln

from canopyrt.bsdf import DualMicrofacetBTDF

N_PHOTONS = 4_000_000
CHUNK = 500_000
N_MU, N_PHI = 12, 24  # equal-area bins: |cos theta_o| in [0, 1], phi_o in [0, 2 pi)
FLUX_MIN = 1e-3  # bins holding more than this fraction of the flux are tested one by one
Z_MAX = 5.0
QUAD_REL = 1e-4  # relative allowance for the per-bin quadrature (its error is < 1e-5, see below)
EPS_UNIFORM = 0.2  # share of the uniform-hemisphere component of the facet sampler


# ---------------------------------------------------------------- independent photon simulation

def fresnel(cos_i, eta):
    """Unpolarised Fresnel reflectance, ``eta = n_t / n_i``, from the s and p amplitudes."""
    cos_i = np.clip(cos_i, 0.0, 1.0)
    sin2_t = (1.0 - cos_i**2) / eta**2
    tir = sin2_t >= 1.0
    cos_t = np.sqrt(np.clip(1.0 - sin2_t, 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
        rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return np.where(tir | (cos_i <= 0.0), 1.0, 0.5 * (rs**2 + rp**2))


def smith_lambda(w, alpha):
    """GGX Smith Lambda; the angle is that of ``w`` to the normal of its own side (``|w.z|``)."""
    t2 = (w[..., 0] ** 2 + w[..., 1] ** 2) / w[..., 2] ** 2
    return 0.5 * (np.sqrt(1.0 + alpha**2 * t2) - 1.0)


def ggx_ndf(h, alpha):
    c2 = h[..., 2] ** 2
    t2 = (1.0 - c2) / c2
    return 1.0 / (np.pi * alpha**2 * c2**2 * (1.0 + t2 / alpha**2) ** 2)


def sample_facets(rng, n, alpha):
    """``n`` facet normals from ``(1 - e) D(h) h.z + e / (2 pi)``; returns ``(h, density)``.

    ``D(h) h.z``: ``tan^2 theta_h = alpha^2 x / (1 - x)``, ``phi`` uniform. Uniform hemisphere:
    ``cos theta_h`` uniform."""
    x1, x2, x3 = rng.random(n), rng.random(n), rng.random(n)
    cz = np.where(x3 < EPS_UNIFORM, 1.0 - x1, 1.0 / np.sqrt(1.0 + alpha**2 * x1 / (1.0 - x1)))
    sz = np.sqrt(np.clip(1.0 - cz**2, 0.0, None))
    phi = 2.0 * np.pi * x2
    h = np.stack([sz * np.cos(phi), sz * np.sin(phi), cz], axis=-1)
    dens = (1.0 - EPS_UNIFORM) * ggx_ndf(h, alpha) * cz + EPS_UNIFORM / (2.0 * np.pi)
    return h, dens


def visible_facets(rng, w, n, alpha):
    """Facets weighted to the visible-normal density of ``w`` (``w.z > 0``): ``(h, w.h, weight)``."""
    h, dens = sample_facets(rng, n, alpha)
    c = h @ w
    g1 = 1.0 / (1.0 + smith_lambda(w, alpha))
    wt = np.where(c > 0.0, g1 * c * ggx_ndf(h, alpha) / (w[2] * dens), 0.0)
    return h, np.clip(c, 0.0, 1.0), wt


def rough_crossing(rng, w, n, eta, alpha):
    """Light arriving along ``-w`` (``w.z > 0`` points back to where it came from) crosses a
    rough interface of macro normal ``+z`` into a medium of relative index ``eta = n_t / n_i``.

    Returns the transmitted directions ``t`` (going down, ``t.z < 0``) and the photon weights:
    visible-normal weight, ``1 - F``, zero on total internal reflection or if ``t`` goes up,
    and the exit masking ``G2(w, t) / G1(w)``."""
    h, c, wt = visible_facets(rng, w, n, alpha)
    wt = wt * (1.0 - fresnel(c, eta))
    r = 1.0 / eta
    k = 1.0 - r**2 * (1.0 - c**2)
    t = -r * w[None, :] + (r * c - np.sqrt(np.clip(k, 0.0, None)))[:, None] * h
    ok = (k > 0.0) & (t[:, 2] < 0.0) & (wt > 0.0)
    t[~ok] = (0.0, 0.0, -1.0)  # dead photons: any valid direction, weight 0
    lam_w = smith_lambda(w, alpha)
    lam_t = smith_lambda(t, alpha)
    g2 = np.exp(gammaln(1.0 + lam_w) + gammaln(1.0 + lam_t) - gammaln(2.0 + lam_w + lam_t))
    return t, np.where(ok, wt * g2 * (1.0 + lam_w), 0.0)


def photons_slab_a(rng, wi, n, eta, alpha):
    """Slab A, ``wi.z > 0``: rough entry (air -> leaf), smooth exit with Fresnel and Snell."""
    d, wt = rough_crossing(rng, wi, n, eta, alpha)
    wt = wt * (1.0 - fresnel(-d[:, 2], 1.0 / eta))
    s2 = eta**2 * (d[:, 0] ** 2 + d[:, 1] ** 2)
    wo = np.stack([eta * d[:, 0], eta * d[:, 1], -np.sqrt(np.clip(1.0 - s2, 0.0, None))], axis=-1)
    return wo, np.where(s2 < 1.0, wt, 0.0)


def photons_slab_b(rng, wi, n, eta, alpha):
    """Slab B, ``wi.z > 0``: smooth entry (Fresnel, Snell), rough exit (leaf -> air)."""
    t0 = 1.0 - fresnel(np.array(wi[2]), eta)
    s2 = (wi[0] ** 2 + wi[1] ** 2) / eta**2
    u = np.array([wi[0] / eta, wi[1] / eta, math.sqrt(1.0 - s2)])  # u = -e
    wo, wt = rough_crossing(rng, u, n, 1.0 / eta, alpha)
    return wo, wt * t0


def bin_index(wo):
    mu = np.abs(wo[:, 2])
    phi = np.mod(np.arctan2(wo[:, 1], wo[:, 0]), 2.0 * np.pi)
    i = np.minimum((mu * N_MU).astype(np.int64), N_MU - 1)
    j = np.minimum((phi * (N_PHI / (2.0 * np.pi))).astype(np.int64), N_PHI - 1)
    return i * N_PHI + j


def simulate(slab, wi, eta, alpha, seed, mirror=False):
    """Histogram of ``f |wo.z|`` integrated per bin and its standard error, from photons.

    ``mirror``: light from the back (``wi.z < 0``); the leaf is simulated in the mirrored frame
    (the entry face on top) and the exit directions are mirrored back."""
    rng = np.random.default_rng(seed)
    w_in = np.array([wi[0], wi[1], -wi[2]]) if mirror else np.asarray(wi, float)
    run = photons_slab_a if slab == "A" else photons_slab_b
    s1 = np.zeros(N_MU * N_PHI)
    s2 = np.zeros(N_MU * N_PHI)
    done = 0
    while done < N_PHOTONS:
        m = min(CHUNK, N_PHOTONS - done)
        wo, wt = run(rng, w_in, m, eta, alpha)
        if mirror:
            wo[:, 2] = -wo[:, 2]
        k = bin_index(wo)
        s1 += np.bincount(k, weights=wt, minlength=s1.size)
        s2 += np.bincount(k, weights=wt * wt, minlength=s2.size)
        done += m
    mean = s1 / N_PHOTONS
    var = np.clip(s2 / N_PHOTONS - mean**2, 0.0, None) / N_PHOTONS
    # the total: every photon lands in one bin, so its weight over all bins is just w
    tot = mean.sum()
    var_tot = max(s2.sum() / N_PHOTONS - tot**2, 0.0) / N_PHOTONS
    return mean, np.sqrt(var), tot, math.sqrt(var_tot)


# ------------------------------------------------------------------- package side, per bin

def jump_mu(slab, wi, eta):
    """``|cos theta_o|`` at which the slab BTDF jumps to zero, or None.

    A facet normal must point into the upper half (``h.z > 0``); GGX has ``D -> alpha^2 / pi``
    at ``h.z -> 0``, so the lobe ends abruptly where the half vector needed turns horizontal.
    Slab A: ``h ~ -(wi + eta d)`` with ``|d.z| = sqrt(1 - (1 - mu^2) / eta^2)``, horizontal at
    ``eta |d.z| = wi.z``, i.e. ``mu^2 = 1 - eta^2 + wi.z^2``. Slab B: ``h ~ -(eta u + wo)``,
    horizontal at ``mu = eta u.z``. Both are circles of constant ``mu``: the quadrature splits there.
    """
    wiz = abs(wi[2])
    if slab == "A":
        m2 = 1.0 - eta**2 + wiz**2
        mu = math.sqrt(m2) if m2 > 0.0 else None
    else:
        mu = math.sqrt(eta**2 - (1.0 - wiz**2))
    return mu if mu is not None and 0.0 < mu < 1.0 else None


def bin_quadrature(sub=8, order=6, side=-1.0, breaks=()):
    """Nodes ``wo`` (on the ``side`` hemisphere) and weights (their sum over a bin is its solid
    angle) of a composite Gauss-Legendre rule per bin: ``sub`` panels in ``theta_o`` (the polar
    angle, in which ``f |wo.z|`` is smooth up to the pole, unlike in ``mu``), split further at the
    ``mu`` values in ``breaks``, times ``sub`` panels in ``phi_o``; ``order`` nodes per panel."""
    x, w = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    rows_t, rows_w = [], []
    for i in range(N_MU):
        lo, hi = i / N_MU, (i + 1) / N_MU
        edges = np.linspace(lo, hi, sub + 1)
        edges = np.unique(np.concatenate([edges, [b for b in breaks if lo < b < hi]]))
        th = np.arccos(edges)[::-1]  # increasing theta
        t_nodes, t_w = [], []
        for a, b in zip(th[:-1], th[1:]):
            t = a + (b - a) * x
            t_nodes.append(t)
            t_w.append((b - a) * w * np.sin(t))
        rows_t.append(np.concatenate(t_nodes))
        rows_w.append(np.concatenate(t_w))
    q_t = max(r.size for r in rows_t)
    # pad rows to a common length with zero-weight nodes
    T = np.array([np.pad(r, (0, q_t - r.size), constant_values=0.5) for r in rows_t])
    WT = np.array([np.pad(r, (0, q_t - r.size)) for r in rows_w])
    cell = (np.arange(sub)[:, None] + x[None, :]).ravel() / sub
    P = (np.arange(N_PHI)[:, None] + cell[None, :]) * (2.0 * np.pi / N_PHI)  # (N_PHI, q_p)
    WP = np.broadcast_to(np.tile(w, sub) / sub * (2.0 * np.pi / N_PHI), P.shape)
    TT, PP = np.broadcast_arrays(T[:, None, :, None], P[None, :, None, :])
    s = np.sin(TT)
    wo = np.stack([s * np.cos(PP), s * np.sin(PP), side * np.cos(TT)], axis=-1)
    wq = WT[:, None, :, None] * WP[None, :, None, :]
    nb = N_MU * N_PHI
    return wo.reshape(nb, -1, 3), wq.reshape(nb, -1)


def package_bins(which, wi, eta, alpha, side=-1.0, sub=8, order=6, term="slab"):
    """``integral over each bin of f |wo.z| dwo`` for the package's ``f_A`` or ``f_B``
    (``term='slab'``) or its full ``eval`` with ``alpha2 = 1`` (A) / ``0`` (B) (``term='eval'``)."""
    mu = jump_mu("A" if (which == "A") == (side < 0) else "B", wi, eta)
    wo, wq = bin_quadrature(sub, order, side, () if mu is None else (mu,))
    flat = wo.reshape(-1, 3)
    a2 = 1.0 if which == "A" else 0.0
    model = DualMicrofacetBTDF(kL=0.0, n=eta, alpha=alpha, alpha2=a2, beta=0.0)
    if term == "slab":
        fa, fb, t = model.slab_terms(np.asarray(wi, float), flat)
        assert np.allclose(t, 1.0)
        f = fa if which == "A" else fb
    else:
        f = model.eval(np.asarray(wi, float), flat)
    g = (f * np.abs(flat[:, 2])).reshape(wo.shape[:2])
    return (g * wq).sum(axis=1)


def incidence(theta_deg, phi_deg=0.0, side=1.0):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), side * math.cos(t)])


def compare(mc, se, ref, label):
    """Per-bin z-scores on the bins holding more than FLUX_MIN of the flux, the pooled remainder,
    and a chi-square over the tested bins. Returns a short summary string."""
    total = ref.sum()
    big = ref > FLUX_MIN * total
    sig = np.sqrt(se**2 + (QUAD_REL * ref) ** 2)
    z = (mc - ref) / np.where(sig > 0, sig, np.inf)
    zb = z[big]
    worst = int(np.argmax(np.abs(zb)))
    rest_mc, rest_ref = mc[~big].sum(), ref[~big].sum()
    rest_se = math.sqrt((se[~big] ** 2).sum())
    z_rest = (rest_mc - rest_ref) / max(rest_se + QUAD_REL * rest_ref, 1e-300)
    chi2 = float((zb**2).sum())
    p = float(stats.chi2.sf(chi2, zb.size))
    rel = np.abs(mc[big] / ref[big] - 1.0)
    msg = (f"{label}: {big.sum()} bins tested, max |z| = {abs(zb[worst]):.2f} "
           f"(mc {mc[big][worst]:.5g} vs ref {ref[big][worst]:.5g}), max rel diff {rel.max():.3%}, "
           f"pooled small bins z = {z_rest:.2f}, chi2 = {chi2:.1f}/{zb.size} (p = {p:.3g})")
    assert np.all(np.abs(zb) < Z_MAX), msg
    assert abs(z_rest) < Z_MAX, msg
    assert p > 1e-4, msg
    return msg


# ------------------------------------------------------------------------------------- tests

# (n, alpha, theta_i in degrees); light from the front at azimuth 0
FRONT_CASES = [
    (1.6, 0.5, 30.0),  # the design page's verification case
    (1.6, 0.5, 0.0),
    (1.6, 0.5, 60.0),
    (2.5, 0.2, 30.0),  # sharp lobe
    (1.2, 3.0, 30.0),  # very rough, low index: the lobes end abruptly (see jump_mu)
    (1.2, 3.0, 60.0),
    (1.4, 1.0, 60.0),
]
BACK = dict(eta=1.6, alpha=0.5, ti=40.0, phi_i=35.0)  # light from the back, off the x-z plane

_SIMS = {}


def front_run(slab, eta, alpha, ti):
    """Cached photon histogram and package integrals for a front-side case (deterministic seed)."""
    key = (slab, eta, alpha, ti)
    if key not in _SIMS:
        wi = incidence(ti)
        seed = 1000 + 2 * FRONT_CASES.index((eta, alpha, ti)) + (slab == "B")
        _SIMS[key] = simulate(slab, wi, eta, alpha, seed), package_bins(slab, wi, eta, alpha)
    return _SIMS[key]


def back_run(alpha2):
    """Light from the back with ``alpha2 = 1`` (front face rough: the light meets a smooth entry
    and a rough exit, slab B mirrored) or ``alpha2 = 0`` (slab A mirrored)."""
    key = ("back", alpha2)
    if key not in _SIMS:
        wi = incidence(BACK["ti"], BACK["phi_i"], side=-1.0)
        mirrored = "B" if alpha2 == 1.0 else "A"
        which = "A" if alpha2 == 1.0 else "B"  # slab_terms entry: A = the slab rough on the front face
        sim = simulate(mirrored, wi, BACK["eta"], BACK["alpha"], seed=31 + int(alpha2), mirror=True)
        ref_eval = package_bins(which, wi, BACK["eta"], BACK["alpha"], side=1.0, term="eval")
        ref_slab = package_bins(which, wi, BACK["eta"], BACK["alpha"], side=1.0, term="slab")
        _SIMS[key] = sim, ref_eval, ref_slab
    return _SIMS[key]


@pytest.mark.parametrize("slab", ["A", "B"])
@pytest.mark.parametrize("eta, alpha, ti", FRONT_CASES)
def test_slab_histogram_front(slab, eta, alpha, ti):
    """Photon histogram of one slab vs ``f_A |wo.z|`` / ``f_B |wo.z|`` from ``slab_terms``
    integrated per bin, and the photons' total vs the package's integral over the hemisphere."""
    (mc, se, tot, tot_se), ref = front_run(slab, eta, alpha, ti)
    print(compare(mc, se, ref, f"slab {slab} n={eta} alpha={alpha} ti={ti}"))
    assert abs(tot - ref.sum()) < Z_MAX * tot_se + QUAD_REL * ref.sum(), (tot, tot_se, ref.sum())


@pytest.mark.parametrize("alpha2", [1.0, 0.0])
def test_light_from_back(alpha2):
    """Light from the back (``wi.z < 0``, azimuth 35 deg): the model mirrors ``z`` and swaps
    ``alpha2 <-> 1 - alpha2``. With ``alpha2 = 1`` (front face rough) the light meets a smooth
    entry (the back face) and a rough exit (the front face): slab B of the mirrored geometry,
    simulated here in the mirrored frame and mirrored back; ``alpha2 = 0`` gives slab A mirrored.
    Compared per bin with the full ``eval`` (``kL = beta = 0``), which must also equal the
    ``slab_terms`` entry of the slab rough on the front (``alpha2 = 1``) / back face."""
    (mc, se, tot, tot_se), ref_eval, ref_slab = back_run(alpha2)
    np.testing.assert_allclose(ref_slab, ref_eval, rtol=1e-12, atol=1e-15)
    print(compare(mc, se, ref_eval, f"back side alpha2={alpha2}"))
    assert abs(tot - ref_eval.sum()) < Z_MAX * tot_se + QUAD_REL * ref_eval.sum()


DHT_CASES = [("A",) + c for c in FRONT_CASES] + [("B",) + c for c in FRONT_CASES] + [
    ("back", 1.0), ("back", 0.0)]


@pytest.mark.parametrize("case", DHT_CASES, ids=lambda c: "-".join(map(str, c)))
def test_dht_equals_slab_total(case):
    """``DualMicrofacetBTDF(kL=0, n, alpha, alpha2=1, beta=0).dht(ti)`` is the total of slab A,
    ``alpha2=0`` that of slab B (and from the back, the mirrored slabs). References: the
    photons' total (within 5 standard errors) and the per-bin quadrature of ``f |wo.z|`` summed
    over the hemisphere (deterministic, converged to < 1e-8, see ``test_quadrature_converged``),
    which must agree with ``dht`` to 1e-4 as on the design page ("to 1e-4 in total
    transmittance")."""
    if case[0] == "back":
        alpha2 = case[1]
        (_, _, tot, tot_se), ref, _ = back_run(alpha2)
        model = DualMicrofacetBTDF(kL=0.0, n=BACK["eta"], alpha=BACK["alpha"], alpha2=alpha2, beta=0.0)
        dht = model.dht(BACK["ti"], side="back")
    else:
        slab, eta, alpha, ti = case
        (_, _, tot, tot_se), ref = front_run(slab, eta, alpha, ti)
        model = DualMicrofacetBTDF(kL=0.0, n=eta, alpha=alpha, alpha2=1.0 if slab == "A" else 0.0,
                                   beta=0.0)
        dht = model.dht(ti)
    msg = f"dht {dht:.6f}, photons {tot:.6f} +- {tot_se:.6f}, integral of the slab {ref.sum():.6f}"
    assert abs(tot - dht) < Z_MAX * tot_se + QUAD_REL * dht, msg
    assert abs(dht - ref.sum()) < 1e-4, msg


@pytest.mark.parametrize("slab, expected", [("A", 0.757), ("B", 0.566)])
def test_design_page_totals(slab, expected):
    """The design page's verification numbers (n=1.6, alpha=0.5, ti=30: 0.757 and 0.566, quoted
    to three digits) are reproduced by this file's simulation, and by the package's ``dht``."""
    (_, _, tot, tot_se), ref = front_run(slab, 1.6, 0.5, 30.0)
    assert abs(tot - expected) < 5e-4 + Z_MAX * tot_se, (tot, tot_se)
    assert abs(ref.sum() - expected) < 5e-4, ref.sum()
    dht = DualMicrofacetBTDF(kL=0.0, n=1.6, alpha=0.5, alpha2=1.0 if slab == "A" else 0.0,
                             beta=0.0).dht(30.0)
    assert abs(dht - expected) < 5e-4, dht


@pytest.mark.parametrize("alpha", [0.2, 0.5, 3.0])
@pytest.mark.parametrize("theta", [0.0, 60.0, 85.0])
def test_own_sampler_normalisation(alpha, theta):
    """Check of the simulation itself (no package code): the visible-normal weights of the
    facet sampler integrate to one, ``integral G1(w) max(0, w.h) D(h) / w.z dh = 1``, within
    5 standard errors, and stay bounded (finite variance)."""
    rng = np.random.default_rng(5 + int(theta) + int(10 * alpha))
    w = incidence(theta)
    _, _, wt = visible_facets(rng, w, 400_000, alpha)
    m, s = wt.mean(), wt.std() / math.sqrt(wt.size)
    assert abs(m - 1.0) < Z_MAX * s, (m, s)
    assert wt.max() < 200.0


@pytest.mark.parametrize("slab, eta, alpha, ti", [("A", 2.5, 0.2, 30.0), ("B", 1.2, 3.0, 30.0),
                                                  ("A", 1.2, 3.0, 30.0), ("B", 1.2, 3.0, 60.0)])
def test_quadrature_converged(slab, eta, alpha, ti):
    """The per-bin quadrature used above (8 x 8 panels of 6 x 6 Gauss-Legendre nodes per bin,
    split at the jump of the lobe) agrees with a finer rule (16 x 16 panels of 10 x 10 nodes)
    far inside the QUAD_REL allowance on the tested bins, and to < 1e-7 in total."""
    wi = incidence(ti)
    coarse = package_bins(slab, wi, eta, alpha)
    fine = package_bins(slab, wi, eta, alpha, sub=16, order=10)
    big = fine > FLUX_MIN * fine.sum()
    err = np.abs(coarse[big] / fine[big] - 1.0).max()
    assert err < 0.25 * QUAD_REL, err
    assert abs(coarse.sum() - fine.sum()) < 1e-7
