"""Numerically unbreakable: the leaf scattering models never return NaN, Inf or negative values.

The reference here is the contract of ``canopyrt/bsdf/leaf-bsdf.md`` ("Hard cases the model must
survive" and "Conventions"): for every allowed parameter and every pair of unit directions,
``eval``, ``pdf`` and the sampler's weight and pdf are finite and >= 0; tangent directions
(``z == 0``) give 0; a sample's weight is ``f |wo.z| / pdf`` with ``f`` and ``pdf`` from
``eval_pdf`` at the returned direction (so eval, pdf and sample agree); a failed sample has
``weight = pdf = 0`` and ``wo = -wi``. Parameters outside their ranges, malformed directions and
uniforms, and leaves whose albedo exceeds 1 are refused with a ValueError naming the culprit.

Exercised on a deterministic grid of extreme parameters and directions (cosines down to 1e-7,
exactly opposite, mirror and tangent directions, uniforms 0 and nextafter(1, 0)) and by
derandomized hypothesis property tests over wide parameter ranges. The grid and property models
are built with ``check=False``: they include parameter sets that scatter more than all the light
(``kL = 1`` beside a clear lobe) on purpose, since the kernels must survive any parameter in
range; that such sets are refused at construction is tested at the end, against Monte Carlo
albedos from the models' own samplers (the mean sampling weight is the albedo, unbiased).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from canopyrt.bsdf import DualMicrofacetBTDF, Lambertian, Leaf, MicrofacetBRDF, walter_btdf
from canopyrt.bsdf.leaf import ALBEDO_CHECK_ANGLES, ALBEDO_TOLERANCE

ONE_MINUS = np.nextafter(1.0, 0.0)
WEIGHT_BOUND = 1e3  # a generous bound on any sampling weight (bounded weights: design page)
# except for an Oren-Nayar base, whose f grows as tan of the smaller zenith of wi and wo while the
# diffuse lobe is cosine-sampled: its weight kd ON / p_diffuse is bounded by a multiple of
# 1 + tan(theta_i) (ON <= A + B tan(min(theta_i, theta_o)); design page, "Oren-Nayar base")


def weight_limit(model, wi):
    """The weight bound per sample: :data:`WEIGHT_BOUND`, times ``1 + tan(theta_i)`` for a
    model with a rough (Oren-Nayar) diffuse base."""
    sides = [model.front, model.back] if isinstance(model, Leaf) else [model]
    rough = any(isinstance(b, MicrofacetBRDF) and np.any(np.asarray(b.sigma) > 0.0) for b in sides)
    if not rough:
        return np.full(wi.shape[0], WEIGHT_BOUND)
    z = np.abs(wi[:, 2])
    return WEIGHT_BOUND * (1.0 + np.sqrt(np.maximum(0.0, 1.0 - z * z)) / np.maximum(z, 1e-300))

# ---------------------------------------------------------------------------------------------
# the grid
# ---------------------------------------------------------------------------------------------

COS = [1.0, 0.5, 1e-3, 1e-5, 1e-7]
AZ = [0.0, 0.7, math.pi / 2, math.pi, 4.0]
N_GRID = [1.0, 1.0 + 1e-9, 1.0001, 2.5, 4.0]
ALPHA_GRID = [1e-4, 0.2, 3.0, 10.0]
ALPHA2_GRID = [0.0, 0.5, 1.0]
BETA_GRID = [0.0, 4.0, 50.0]
KL_GRID = [0.0, 0.3]
ALPHA_Y_GRID = [None, 1e-4, 10.0]  # None: isotropic (alpha_y = alpha)
SIGMA_GRID = [0.0, 1e-6, 0.5, 10.0]  # Oren-Nayar roughness of the diffuse base
LOBE_B_GRID = [(1e-4, 1e-9), (1e-4, 0.5), (10.0, 0.5), (0.3, 1.0)]  # second lobe (alpha_b, w_b)
MASKING_GRID = [1.0 + 1e-9, 2.5, 20.0, 1e3]  # masking roughness, a multiple of the lobes' own


def grid_directions():
    """Unit directions on both sides at the grid cosines and azimuths, plus tangent ones."""
    d = []
    for sign in (1.0, -1.0):
        for c in COS:
            for a in (AZ if c < 1.0 else [0.0]):
                s = math.sqrt(1.0 - c * c)
                d.append((s * math.cos(a), s * math.sin(a), sign * c))
    for a in (0.0, 0.7, math.pi):
        d.append((math.cos(a), math.sin(a), 0.0))
    return np.array(d)


DIRS = grid_directions()
TANGENT = DIRS[:, 2] == 0.0


def grid_pairs():
    """All ordered pairs of grid directions, plus for each wi: wo = -wi exactly, the mirror
    (reflection) direction and the straight-through direction mirrored, (x, y, -z)."""
    i, o = np.meshgrid(np.arange(len(DIRS)), np.arange(len(DIRS)), indexing="ij")
    wi = DIRS[i.ravel()]
    wo = DIRS[o.ravel()]
    m = DIRS * np.array([-1.0, -1.0, 1.0])
    t = DIRS * np.array([1.0, 1.0, -1.0])
    return np.vstack([wi, DIRS, DIRS, DIRS]), np.vstack([wo, -DIRS, m, t])


WI_PAIRS, WO_PAIRS = grid_pairs()


def btdf_grid():
    rows = list(itertools.product(KL_GRID, N_GRID, ALPHA_GRID, ALPHA2_GRID, BETA_GRID))
    return np.array(rows)  # columns kL, n, alpha, alpha2, beta


def brdf_grid():
    """Columns kd, ks, n, alpha, alpha_y, sigma, alpha_b, w_b, masking: each roughness isotropic
    (alpha_y = alpha) and paired with the grid's extremes across (a mirror one way and nearly
    flat-diffuse the other); each of those once with the one-lobe Lambertian-based model
    (sigma = w_b = 0, masking 1) and once with a rough base, a second lobe and a masking cycled
    through their grids (a mirror-sharp or flat second lobe, a share just above 0, a half, all of
    it; masking from just above the lobe's own to the largest allowed)."""
    base = [(kd, ks, n, a, a if ay is None else ay)
            for kd, ks, n, a, ay in itertools.product([0.0, 0.3], [0.0, 0.5, 1.0], N_GRID, ALPHA_GRID,
                                                      ALPHA_Y_GRID)]
    rows = [r + (0.0, r[3], 0.0, 1.0) for r in base]
    rows += [r + (SIGMA_GRID[k % len(SIGMA_GRID)],) + LOBE_B_GRID[(k // 5) % len(LOBE_B_GRID)]
             + (MASKING_GRID[(k // 3) % len(MASKING_GRID)],) for k, r in enumerate(base)]
    return np.array(rows)


LAMB_GRID = np.array([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.4, 0.3), (0.5, 0.5), (0.0, 0.2)])

BTDF_P = btdf_grid()
BRDF_P = brdf_grid()


def leaf_rows():
    """Leaf parameter sets: every BTDF grid row with front/back BRDF rows cycled through the
    BRDF grid (front and back differ)."""
    rows = []
    nb = len(BRDF_P)
    for k, t in enumerate(BTDF_P):
        # front: the one-lobe rows at even k, their rough two-lobe twins at odd k
        rows.append((BRDF_P[(k % (nb // 2) + (k % 2) * (nb // 2)) % nb], BRDF_P[(7 * k + 3) % nb], t))
    return rows


LEAF_ROWS = leaf_rows()


def fmt(p):
    return "(" + ", ".join(f"{float(x):.10g}" for x in p) + ")"


def make_btdf(p):
    return DualMicrofacetBTDF(kL=p[0], n=p[1], alpha=p[2], alpha2=p[3], beta=p[4], check=False)


def make_brdf(p):
    return MicrofacetBRDF(*p, check=False)


def make_leaf(front, back, t):
    return Leaf(make_brdf(front), make_brdf(back), make_btdf(t), check=False)


def all_btdf_bands():
    return DualMicrofacetBTDF(kL=BTDF_P[:, 0], n=BTDF_P[:, 1], alpha=BTDF_P[:, 2],
                              alpha2=BTDF_P[:, 3], beta=BTDF_P[:, 4], check=False)


def all_brdf_bands():
    return MicrofacetBRDF(*BRDF_P.T, check=False)


def all_leaf_bands():
    f = np.array([r[0] for r in LEAF_ROWS])
    b = np.array([r[1] for r in LEAF_ROWS])
    return Leaf(MicrofacetBRDF(*f.T, check=False), MicrofacetBRDF(*b.T, check=False), all_btdf_bands(),
                check=False)


def grid_u(rng, k):
    """k random uniforms plus every corner of {0, 0.5, nextafter(1, 0)}^3 (27 rows)."""
    corners = np.array(list(itertools.product([0.0, 0.5, ONE_MINUS], repeat=3)))
    return np.vstack([corners, rng.random((k, 3))])


# ---------------------------------------------------------------------------------------------
# shared invariant checks
# ---------------------------------------------------------------------------------------------

def as2d(a):
    a = np.asarray(a)
    return a[:, None] if a.ndim == 1 else a


def check_eval(f, p, wi, wo, kind):
    """f, pdf finite and >= 0; zero for tangent directions and for the wrong geometry."""
    f, p = as2d(f), as2d(p)
    assert np.all(np.isfinite(f)), f"non-finite f at {np.argwhere(~np.isfinite(f))[:5]}"
    assert np.all(np.isfinite(p)), f"non-finite pdf at {np.argwhere(~np.isfinite(p))[:5]}"
    assert np.all(f >= 0.0), f"negative f at {np.argwhere(f < 0)[:5]}"
    assert np.all(p >= 0.0), f"negative pdf at {np.argwhere(p < 0)[:5]}"
    zi, zo = wi[:, 2], wo[:, 2]
    zero = (zi == 0.0) | (zo == 0.0)
    if kind == "T":
        zero |= zi * zo > 0.0
    elif kind == "R":
        zero |= zi * zo < 0.0
    assert np.all(f[zero] == 0.0) and np.all(p[zero] == 0.0)


def check_samples(model, wi, u, kind, stats=None, label=""):
    """The sampler's contract for one-band models: unit wo, finite weight and pdf >= 0,
    weight = f |wo.z| / pdf and pdf = pdf(wi, wo) where pdf > 0 (eval at the returned wo),
    weight = pdf = 0 and wo = -wi for failures, weight below WEIGHT_BOUND."""
    wi = np.broadcast_to(wi, u.shape).copy()
    wo, w, pdf = model.sample(wi, u)
    assert wo.shape == u.shape and w.shape == pdf.shape == (u.shape[0],)
    assert np.all(np.isfinite(wo)) and np.all(np.isfinite(w)) and np.all(np.isfinite(pdf)), label
    assert np.all(w >= 0.0) and np.all(pdf >= 0.0), label
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1.0, atol=1e-12, err_msg=label)
    ok = pdf > 0.0
    assert np.all(w[~ok] == 0.0), label
    np.testing.assert_array_equal(wo[~ok], -wi[~ok], err_msg=label)
    # tangent incidence never gives a sample
    assert not np.any(ok & (wi[:, 2] == 0.0)), label
    if np.any(ok):
        a, b = wi[ok], wo[ok]
        assert np.all(b[:, 2] != 0.0), label
        if kind == "T":
            assert np.all(a[:, 2] * b[:, 2] < 0.0), label
        elif kind == "R":
            assert np.all(a[:, 2] * b[:, 2] > 0.0), label
        f, p = model.eval_pdf(a, b)
        np.testing.assert_allclose(w[ok], f * np.abs(b[:, 2]) / p, rtol=1e-12, err_msg=label)
        np.testing.assert_allclose(pdf[ok], p, rtol=1e-12, err_msg=label)
    wmax = float(w.max()) if w.size else 0.0
    over = bool(np.any(w >= weight_limit(model, wi)))
    if stats is not None:
        if wmax > stats.get("max", (0.0,))[0]:
            stats["max"] = (wmax, label)
        stats["fail"] = stats.get("fail", 0) + int(np.sum(~ok))
        stats["n"] = stats.get("n", 0) + u.shape[0]
        stats.setdefault("over", []).extend([label] if over else [])
    else:
        assert not over, f"weight {wmax:.4g} over its bound ({WEIGHT_BOUND:g}) for {label}"
    return wmax


WEIGHT_STATS: dict[str, dict] = {}


def report(name, s):
    """Print (visible with pytest -s or -rP) the largest weight seen in a sampling test."""
    print(f"{name}: max weight {s['max'][0]:.6g} at {s['max'][1]}; "
          f"{s['fail']} of {s['n']} samples failed (pdf 0)")


# ---------------------------------------------------------------------------------------------
# grid: eval / pdf
# ---------------------------------------------------------------------------------------------

def test_grid_eval_btdf():
    """All 360 BTDF grid parameter sets (one band each) over all grid direction pairs."""
    b = all_btdf_bands()
    f, p = b.eval_pdf(WI_PAIRS, WO_PAIRS)
    check_eval(f, p, WI_PAIRS, WO_PAIRS, "T")
    fa, fb, t = b.slab_terms(WI_PAIRS, WO_PAIRS)
    for x in (fa, fb, t):
        assert np.all(np.isfinite(x)) and np.all(x >= 0.0)
    assert np.all(t <= 1.0)


def test_grid_eval_brdf():
    b = all_brdf_bands()
    f, p = b.eval_pdf(WI_PAIRS, WO_PAIRS)
    check_eval(f, p, WI_PAIRS, WO_PAIRS, "R")


def test_grid_eval_lambertian():
    b = Lambertian(LAMB_GRID[:, 0], LAMB_GRID[:, 1])
    f, p = b.eval_pdf(WI_PAIRS, WO_PAIRS)
    check_eval(f, p, WI_PAIRS, WO_PAIRS, "RT")


def test_grid_eval_leaf():
    lf = all_leaf_bands()
    f, p = lf.eval_pdf(WI_PAIRS, WO_PAIRS)
    check_eval(f, p, WI_PAIRS, WO_PAIRS, "RT")
    lam = Leaf(Lambertian(0.0), Lambertian(0.5), Lambertian(0.0, 0.5))
    f, p = lam.eval_pdf(WI_PAIRS, WO_PAIRS)
    check_eval(f, p, WI_PAIRS, WO_PAIRS, "RT")


@pytest.mark.parametrize("n", N_GRID)
@pytest.mark.parametrize("alpha", ALPHA_GRID)
def test_grid_eval_walter(n, alpha):
    """walter_btdf: finite, >= 0, and 0 unless wi.z > 0 > wo.z (light from air into the medium)."""
    f = walter_btdf(WI_PAIRS, WO_PAIRS, n, alpha)
    assert f.shape == (len(WI_PAIRS),)
    assert np.all(np.isfinite(f)) and np.all(f >= 0.0)
    assert np.all(f[~((WI_PAIRS[:, 2] > 0) & (WO_PAIRS[:, 2] < 0))] == 0.0)


# ---------------------------------------------------------------------------------------------
# grid: sampling
# ---------------------------------------------------------------------------------------------

SAMPLES_PER_DIR = 40


def _sample_grid(models, kind, name, seed):
    rng = np.random.default_rng(seed)
    s: dict = {}
    for label, m in models:
        u = grid_u(rng, SAMPLES_PER_DIR)
        wi = np.repeat(DIRS, u.shape[0], axis=0)
        uu = np.tile(u, (len(DIRS), 1))
        check_samples(m, wi, uu, kind, s, label)
    WEIGHT_STATS[name] = s
    report(name, s)
    over = s.get("over", [])
    assert not over, (f"{len(over)} of {len(models)} parameter sets give weights >= "
                      f"{WEIGHT_BOUND:g}; max {s['max'][0]:.4g} at {s['max'][1]}; first: {over[:3]}")
    return s


def test_grid_sample_btdf():
    models = [(f"BTDF(kL,n,alpha,alpha2,beta)={fmt(p)}", make_btdf(p)) for p in BTDF_P]
    _sample_grid(models, "T", "DualMicrofacetBTDF", 1)


def test_grid_sample_brdf():
    models = [(f"BRDF(kd,ks,n,alpha,alpha_y,sigma,alpha_b,w_b,masking)={fmt(p)}", make_brdf(p)) for p in BRDF_P]
    _sample_grid(models, "R", "MicrofacetBRDF", 2)


def test_grid_sample_lambertian():
    models = [(f"Lambertian{fmt(p)}", Lambertian(*p)) for p in LAMB_GRID]
    _sample_grid(models, "RT", "Lambertian", 3)


def test_grid_sample_leaf():
    models = [(f"Leaf(front={fmt(a)}, back={fmt(b)}, btdf={fmt(t)})", make_leaf(a, b, t))
              for a, b, t in LEAF_ROWS]
    models.append(("Leaf(Lambertian)", Leaf(Lambertian(0.3), Lambertian(0.0), Lambertian(0.0, 0.6))))
    _sample_grid(models, "RT", "Leaf", 4)


def test_grid_sample_btdf_only_weight_bound():
    """BTDF with kL = 0 picks slab A with probability alpha2, slab B otherwise, so each weight is
    f|cos|/(p_A pdf_A + p_B pdf_B) <= (alpha2 fA + (1-alpha2) fB)|cos| / (...) <= max of the
    single-slab weights (1 - F)(1 - F) G2 / G1 <= 1 (design page, "Sampling"). With kL > 0 and
    specular share s, the weight is bounded by about 1/(1 - p_d); check both."""
    rng = np.random.default_rng(5)
    worst = {}
    for p in BTDF_P:
        m = make_btdf(p)
        u = grid_u(rng, SAMPLES_PER_DIR)
        wi = np.repeat(DIRS, u.shape[0], axis=0)
        wo, w, pdf = m.sample(wi, np.tile(u, (len(DIRS), 1)))
        key = "kL=0" if p[0] == 0 else "kL>0"
        if w.max() > worst.get(key, (0.0, None))[0]:
            worst[key] = (float(w.max()), fmt(p))
    print(f"BTDF max weights: {worst}")
    assert worst["kL=0"][0] <= 1.0 + 1e-9, worst
    assert worst["kL>0"][0] < WEIGHT_BOUND, worst


@pytest.mark.parametrize("case", ["btdf_kL1_n1.0001_a1e-3", "leaf_kL0_alpha2_0"])
def test_weight_bounded_at_grazing_incidence(case):
    """Regression cases at grazing incidence (reference: the design page's claim that weights
    stay bounded). Lobe probabilities once came from the macro-normal Fresnel, which
    underestimates a rough face's specular transmittance by orders of magnitude at grazing
    light, so the rarely chosen lobe carried weights up to ~1e6 (growing like 1/wi.z); they now
    use an upper estimate (projected facet area), and the weights must stay small."""
    if case.startswith("btdf"):
        m = DualMicrofacetBTDF(kL=1.0, n=1.0001, alpha=1e-3, alpha2=0.0, beta=0.0, check=False)
        wi = np.array([math.sqrt(1 - 1e-14), 0.0, 1e-7])
    else:
        # an ordinary leaf (passes the albedo check); weights used to grow like 1/wi.z
        m = Leaf(MicrofacetBRDF(0.1, 0.3, 1.5, 0.3, check=False), None, DualMicrofacetBTDF(0.0, 1.5, 0.3, 0.0, 1.0, check=False))
        wi = np.array([math.sqrt(1 - 1e-10), 0.0, 1e-5])
    rng = np.random.default_rng(8)
    u = rng.random((20000, 3))
    u[:10000, 0] = ONE_MINUS  # force the rarely chosen lobe
    wo, w, pdf = m.sample(wi, u)
    assert np.all(np.isfinite(w)) and np.all(w >= 0.0)
    assert w.max() < WEIGHT_BOUND, f"max weight {w.max():.4g} for {m!r} at wi={wi}"


def test_grid_sample_multiband_hero():
    """Hero-band sampling on the 360-band BTDF: every band's weight f_b |wo.z| / pdf_hero is
    finite and >= 0, for a few hero bands."""
    b = all_btdf_bands()
    rng = np.random.default_rng(6)
    u = grid_u(rng, 4)
    wi = np.repeat(DIRS, u.shape[0], axis=0)
    uu = np.tile(u, (len(DIRS), 1))
    for hero in (0, 37, 121, 250, 359):
        wo, w, pdf = b.sample(wi, uu, hero=hero)
        assert np.all(np.isfinite(w)) and np.all(w >= 0.0)
        ok = pdf > 0
        f = b.eval(wi[ok], wo[ok])
        np.testing.assert_allclose(w[ok], f * np.abs(wo[ok, 2:3]) / pdf[ok, None], rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# grid: DHT and specular fraction
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("side", ["front", "back"])
def test_grid_dht_specular_fraction(side):
    """DHT finite and in [0, 1] for kL = 0; with kL > 0 the Lambertian lobe adds exactly kL, so
    DHT - kL (the specular DHT, which integrates f_A^a2 f_B^(1-a2) <= a2 f_A + (1-a2) f_B, each
    slab conserving energy) is in [0, 1]; the specular fraction is in [0, 1].
    (A kL + specular DHT above 1 is a leaf-level problem, refused by Leaf's albedo check.)
    DHT is a deterministic quadrature over the sampler; its documented accuracy is the leaf
    module's ALBEDO_TOLERANCE (the mixture weights are not smooth for sharp lobes), so the lower
    bound kL is checked to that allowance (worst seen: kL - 5.8e-4 at n=2.5, alpha=10, 60 deg)."""
    # the grid is symmetric under alpha2 <-> 1 - alpha2, which is what the back side does, so
    # the back side runs on every third band only (to keep the file fast)
    P = BTDF_P if side == "front" else BTDF_P[::3]
    b = DualMicrofacetBTDF(*P.T, check=False)
    theta = [0.0, 60.0, 89.9]
    dht = b.dht(theta, side)
    sf = b.specular_fraction(theta, side)
    assert dht.shape == sf.shape == (3, len(P))
    assert np.all(np.isfinite(dht)) and np.all(np.isfinite(sf))
    kl = P[:, 0]
    spec = dht - kl[None, :]
    assert np.all(spec >= -ALBEDO_TOLERANCE), spec.min()
    assert np.all(spec <= 1.0 + 1e-9), spec.max()
    assert np.all(dht[:, kl == 0] <= 1.0 + 1e-9)
    assert np.all((sf >= 0.0) & (sf <= 1.0))
    # scalar models agree with the banded one (spot check) and return finite scalars
    for k in (0, 100, len(P) - 1):
        one = make_btdf(P[k])
        for t in theta:
            v = one.dht(t, side)
            assert np.isfinite(v) and 0.0 <= one.specular_fraction(t, side) <= 1.0


def test_grid_leaf_albedo_finite():
    """Leaf directional reflectance/transmittance finite and >= 0, both sides, at normal and
    grazing incidence (every third leaf of the grid, to keep the run short)."""
    rows = LEAF_ROWS[::3]
    f = np.array([r[0] for r in rows])
    b = np.array([r[1] for r in rows])
    t = np.array([r[2] for r in rows])
    lf = Leaf(MicrofacetBRDF(*f.T, check=False), MicrofacetBRDF(*b.T, check=False), DualMicrofacetBTDF(*t.T, check=False), check=False)
    for side in ("front", "back"):
        r = lf.reflectance([0.0, 89.9], side)
        t = lf.transmittance([0.0, 89.9], side)
        assert np.all(np.isfinite(r)) and np.all(np.isfinite(t))
        assert np.all(r >= 0.0) and np.all(t >= 0.0)


# ---------------------------------------------------------------------------------------------
# property-based tests
# ---------------------------------------------------------------------------------------------

PROP = settings(derandomize=True, database=None, max_examples=100, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@st.composite
def directions(draw):
    """A unit direction: cosine log-uniform down to 1e-12, or 1, or 0 (tangent); either side."""
    kind = draw(st.sampled_from(["log", "lin", "normal", "tangent"]))
    if kind == "log":
        c = 10.0 ** draw(st.floats(-12.0, 0.0))
    elif kind == "lin":
        c = draw(st.floats(0.0, 1.0))
    elif kind == "normal":
        c = 1.0
    else:
        c = 0.0
    sign = draw(st.sampled_from([1.0, -1.0]))
    phi = draw(st.floats(0.0, 2 * math.pi))
    s = math.sqrt(max(0.0, 1.0 - c * c))
    return np.array([s * math.cos(phi), s * math.sin(phi), sign * c])


@st.composite
def pairs(draw):
    """(wi, wo) with wo independent, or -wi, or the mirror or the (x, y, -z) direction."""
    wi = draw(directions())
    rel = draw(st.sampled_from(["free", "opposite", "mirror", "through"]))
    if rel == "free":
        wo = draw(directions())
    elif rel == "opposite":
        wo = -wi
    elif rel == "mirror":
        wo = wi * np.array([-1.0, -1.0, 1.0])
    else:
        wo = wi * np.array([1.0, 1.0, -1.0])
    return wi, wo


log_alpha = st.floats(-4.0, 2.0).map(lambda x: 10.0 ** x)
index = st.one_of(st.sampled_from([1.0, 1.0 + 1e-12, 1.0 + 1e-9, 1.0001, 10.0]),
                  st.floats(1.0, 10.0))
unit01 = st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0))
depth = st.one_of(st.sampled_from([0.0, 1e-300, 1e6]), st.floats(0.0, 1e3),
                  st.floats(-3.0, 6.0).map(lambda x: 10.0 ** x))
seeds = st.integers(0, 2**32 - 1)


def prop_u(seed):
    return grid_u(np.random.default_rng(seed), 24)


def check_model_at(model, wi, wo, seed, kind):
    f, p = model.eval_pdf(wi, wo)
    check_eval(f, p, wi[None, :], wo[None, :], kind)
    u = prop_u(seed)
    check_samples(model, wi, u, kind, label=repr(model))


@PROP
@given(kL=unit01, n=index, alpha=log_alpha, alpha2=unit01, beta=depth, wio=pairs(), seed=seeds)
def test_property_btdf(kL, n, alpha, alpha2, beta, wio, seed):
    check_model_at(DualMicrofacetBTDF(kL, n, alpha, alpha2, beta, check=False), *wio, seed, "T")


@PROP
@given(kd=unit01, ks=unit01, n=index, alpha=log_alpha, wio=pairs(), seed=seeds)
def test_property_brdf(kd, ks, n, alpha, wio, seed):
    check_model_at(MicrofacetBRDF(kd, ks, n, alpha, check=False), *wio, seed, "R")


@PROP
@given(rho=unit01, frac=unit01, wio=pairs(), seed=seeds)
def test_property_lambertian(rho, frac, wio, seed):
    check_model_at(Lambertian(rho, frac * (1.0 - rho)), *wio, seed, "RT")


@PROP
@given(kd=unit01, ks=unit01, n=index, alpha=log_alpha, kd2=unit01, ks2=unit01, n2=index,
       alpha_b=log_alpha, kL=unit01, nt=index, at=log_alpha, alpha2=unit01, beta=depth,
       wio=pairs(), seed=seeds)
def test_property_leaf(kd, ks, n, alpha, kd2, ks2, n2, alpha_b, kL, nt, at, alpha2, beta, wio, seed):
    lf = Leaf(MicrofacetBRDF(kd, ks, n, alpha, check=False), MicrofacetBRDF(kd2, ks2, n2, alpha_b, check=False),
              DualMicrofacetBTDF(kL, nt, at, alpha2, beta, check=False), check=False)
    check_model_at(lf, *wio, seed, "RT")


@PROP
@given(n=index, alpha=log_alpha, wio=pairs())
def test_property_walter(n, alpha, wio):
    wi, wo = wio
    f = walter_btdf(wi, wo, n, alpha)
    assert f.shape == (1,) and np.isfinite(f[0]) and f[0] >= 0.0
    if not (wi[2] > 0.0 > wo[2]):
        assert f[0] == 0.0


@settings(derandomize=True, database=None, max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(kd=unit01, ks=unit01, n=index, alpha=log_alpha, kL=unit01, nt=index, at=log_alpha,
       alpha2=unit01, beta=st.floats(0.0, 5.0))
def test_property_leaf_albedo_check(kd, ks, n, alpha, kL, nt, at, alpha2, beta):
    """Leaf(check=True) either refuses the parameters with a ValueError naming the band, or its
    directional albedo stays <= 1 + ALBEDO_TOLERANCE at the checked angles on both sides."""
    parts = (MicrofacetBRDF(kd, ks, n, alpha, check=False), None, DualMicrofacetBTDF(kL, nt, at, alpha2, beta, check=False))
    try:
        lf = Leaf(*parts)
    except ValueError as e:
        assert "band 0" in str(e)
        unchecked = Leaf(*parts, check=False)
        a = np.concatenate([unchecked.albedo(list(ALBEDO_CHECK_ANGLES), s) for s in ("front", "back")])
        assert a.max() > 1.0 + ALBEDO_TOLERANCE
        return
    for s in ("front", "back"):
        a = lf.albedo(list(ALBEDO_CHECK_ANGLES), s)
        assert np.all(np.isfinite(a)) and np.all(a <= 1.0 + ALBEDO_TOLERANCE)


# ---------------------------------------------------------------------------------------------
# bad input: clear ValueErrors naming the parameter
# ---------------------------------------------------------------------------------------------

GOOD_BTDF = dict(kL=0.1, n=1.5, alpha=0.3, alpha2=0.5, beta=1.0)
GOOD_BRDF = dict(kd=0.1, ks=0.3, n=1.5, alpha=0.3)

BAD_BTDF = [
    ("n", 0.99), ("n", 0.0), ("n", -1.5), ("alpha", 0.0), ("alpha", -0.1), ("alpha2", -1e-9),
    ("alpha2", 1.0 + 1e-9), ("kL", -0.1), ("kL", 1.5), ("beta", -1.0), ("beta", -1e-300),
] + [(k, v) for k in GOOD_BTDF for v in (math.nan, math.inf, -math.inf)]


@pytest.mark.parametrize("name,value", BAD_BTDF, ids=[f"{k}={v}" for k, v in BAD_BTDF])
def test_bad_btdf_parameter(name, value):
    kw = dict(GOOD_BTDF, **{name: value})
    with pytest.raises(ValueError, match=rf"^{name} = "):
        DualMicrofacetBTDF(**kw)
    # also inside a band array: the message names the parameter and the band
    kw = dict(GOOD_BTDF, **{name: [GOOD_BTDF[name], value]})
    with pytest.raises(ValueError, match=rf"^{name} = .* in band 1"):
        DualMicrofacetBTDF(**kw)


BAD_BRDF = [("kd", -0.1), ("kd", 1.1), ("ks", -0.1), ("ks", 2.0), ("n", 0.5), ("alpha", 0.0),
            ("alpha", -2.0), ("masking", 0.5), ("masking", 1e4), ("masking", math.nan)] + [(k, math.nan) for k in GOOD_BRDF]


@pytest.mark.parametrize("name,value", BAD_BRDF, ids=[f"{k}={v}" for k, v in BAD_BRDF])
def test_bad_brdf_parameter(name, value):
    with pytest.raises(ValueError, match=rf"^{name} = "):
        MicrofacetBRDF(**dict(GOOD_BRDF, **{name: value}))


@pytest.mark.parametrize("rho,tau,name", [(-0.1, 0.0, "rho"), (1.1, 0.0, "rho"), (0.2, -0.1, "tau"),
                                          (math.nan, 0.0, "rho"), (0.0, math.nan, "tau")])
def test_bad_lambertian_parameter(rho, tau, name):
    with pytest.raises(ValueError, match=rf"^{name} = "):
        Lambertian(rho, tau)


def test_lambertian_albedo_above_one_names_band():
    with pytest.raises(ValueError, match=r"rho \+ tau = 1\.2 > 1 in band 0"):
        Lambertian(0.6, 0.6)
    with pytest.raises(ValueError, match=r"in band 2"):
        Lambertian([0.3, 0.4, 0.7], [0.3, 0.4, 0.5])


def test_band_count_mismatch():
    with pytest.raises(ValueError, match=r"band counts disagree: kL has 2 values"):
        DualMicrofacetBTDF(kL=[0.1, 0.2], n=[1.4, 1.5, 1.6], alpha=0.3, alpha2=0.5, beta=0.1)
    with pytest.raises(ValueError, match=r"band counts disagree: (kd|ks) has"):
        MicrofacetBRDF(kd=[0.1, 0.2], ks=[0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"band counts disagree: rho has 2"):
        Lambertian([0.1, 0.2], [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"btdf has 3 bands but another part has 2|front has 2 bands"):
        Leaf(Lambertian([0.1, 0.2]), None, Lambertian(0.0, [0.1, 0.2, 0.3]))
    with pytest.raises(ValueError, match=r"^n must be a scalar or a 1-D array"):
        DualMicrofacetBTDF(kL=0.1, n=[[1.4, 1.5]], alpha=0.3, alpha2=0.5, beta=0.1)
    with pytest.raises(ValueError, match=r"^alpha is empty"):
        MicrofacetBRDF(0.1, 0.1, 1.5, [])


MODELS = {
    "btdf": lambda: DualMicrofacetBTDF(**GOOD_BTDF),
    "brdf": lambda: MicrofacetBRDF(**GOOD_BRDF),
    "lambertian": lambda: Lambertian(0.4, 0.3),
    "leaf": lambda: Leaf(MicrofacetBRDF(**GOOD_BRDF), None, DualMicrofacetBTDF(**GOOD_BTDF)),
}

WI_OK = np.array([0.0, 0.6, 0.8])
WO_OK = np.array([[0.0, 0.0, -1.0], [0.6, 0.0, -0.8]])


@pytest.mark.parametrize("model", list(MODELS))
def test_bad_directions(model):
    m = MODELS[model]()
    for meth in (m.eval, m.pdf, m.eval_pdf):
        with pytest.raises(ValueError, match=r"^wi must hold unit vectors"):
            meth([0.0, 0.0, 2.0], WO_OK)
        with pytest.raises(ValueError, match=r"^wi must hold unit vectors"):
            meth([0.0, 0.0, 1.0 + 1e-5], WO_OK)
        with pytest.raises(ValueError, match=r"^wi must hold unit vectors"):
            meth([0.0, 0.0, 0.0], WO_OK)
        with pytest.raises(ValueError, match=r"^wo must hold unit vectors"):
            meth(WI_OK, [[0.0, 0.0, -1.0], [0.0, 0.5, -0.5]])
        with pytest.raises(ValueError, match=r"^wi contains NaN"):
            meth([math.nan, 0.0, 1.0], WO_OK)
        with pytest.raises(ValueError, match=r"^wo contains NaN or Inf"):
            meth(WI_OK, [math.inf, 0.0, -1.0])
        with pytest.raises(ValueError, match=r"^wi must have shape"):
            meth([0.0, 1.0], WO_OK)
        with pytest.raises(ValueError, match=r"^wo must have shape"):
            meth(WI_OK, np.zeros((2, 3, 1)))
        with pytest.raises(ValueError, match=r"^wi has 3 rows and wo has 2"):
            meth(np.tile(WI_OK, (3, 1)), WO_OK)
    with pytest.raises(ValueError, match=r"^wi must hold unit vectors"):
        m.sample([0.0, 0.0, 2.0], np.full((2, 3), 0.5))


@pytest.mark.parametrize("model", list(MODELS))
def test_bad_uniforms(model):
    m = MODELS[model]()
    good = np.full((4, 3), 0.5)
    for bad_value in (1.0, -1e-300, 1.5, math.nan, math.inf):
        u = good.copy()
        u[2, 1] = bad_value
        with pytest.raises(ValueError, match=r"^u must be uniform numbers in \[0, 1\)"):
            m.sample(WI_OK, u)
    for shape in ((4,), (4, 2), (4, 3, 1), (3, 4)):
        with pytest.raises(ValueError, match=r"^u must have shape \(N, 3\)"):
            m.sample(WI_OK, np.full(shape, 0.5))
    with pytest.raises(ValueError, match=r"^wi has 2 rows but u has 4"):
        m.sample(np.tile(WI_OK, (2, 1)), good)
    with pytest.raises(ValueError, match=r"^hero band 1 does not exist"):
        m.sample(WI_OK, good, hero=1)
    with pytest.raises(ValueError, match=r"^hero band -1 does not exist"):
        m.sample(WI_OK, good, hero=-1)
    # the extreme allowed values are accepted
    wo, w, pdf = m.sample(WI_OK, np.array([[0.0, 0.0, 0.0], [ONE_MINUS] * 3]))
    assert np.all(np.isfinite(w)) and np.all(w >= 0)


def test_bad_walter_input():
    with pytest.raises(ValueError, match=r"^n = "):
        walter_btdf(WI_OK, WO_OK, 0.9, 0.3)
    with pytest.raises(ValueError, match=r"^n = "):
        walter_btdf(WI_OK, WO_OK, math.nan, 0.3)
    with pytest.raises(ValueError, match=r"^alpha = "):
        walter_btdf(WI_OK, WO_OK, 1.5, 0.0)
    with pytest.raises(ValueError, match=r"^alpha = "):
        walter_btdf(WI_OK, WO_OK, 1.5, -math.inf)
    with pytest.raises(ValueError, match=r"^wi must hold unit vectors"):
        walter_btdf([0.0, 0.0, 0.5], WO_OK, 1.5, 0.3)
    with pytest.raises(ValueError, match=r"^wo must have shape"):
        walter_btdf(WI_OK, [0.0, -1.0], 1.5, 0.3)


def test_bad_side_and_angle():
    m = DualMicrofacetBTDF(**GOOD_BTDF)
    with pytest.raises(ValueError, match=r"^side must be 'front' or 'back'"):
        m.dht(10.0, side="top")
    for t in (90.0, -1.0, math.nan):
        with pytest.raises(ValueError, match=r"^incidence zenith"):
            m.dht(t)


def test_leaf_albedo_above_one_refused_names_band():
    """rho + tau = 1.2 for light on either side: refused, naming the band, the side and the
    parameters; a per-band leaf names the offending band."""
    with pytest.raises(ValueError, match=r"leaf albedo 1\.2\d* > 1 in band 0, light on the front"):
        Leaf(Lambertian(0.6), None, Lambertian(0.0, 0.6))
    with pytest.raises(ValueError, match=r"> 1 in band 1, light on the back side"):
        Leaf(Lambertian([0.3, 0.2]), Lambertian([0.3, 0.6]), Lambertian(0.0, [0.3, 0.6]))
    with pytest.raises(ValueError, match=r"> 1 in band 2"):      # parts unchecked: the leaf tells
        Leaf(MicrofacetBRDF([0.1, 0.1, 0.5], 1.0, 4.0, 0.3, check=False), None,
             DualMicrofacetBTDF([0.1, 0.2, 0.5], 1.0001, 0.2, 0.5, 0.0, check=False))
    # an energy-conserving leaf passes, and check=False lets the caller take responsibility
    Leaf(Lambertian(0.5), None, Lambertian(0.0, 0.5))
    Leaf(Lambertian(0.6), None, Lambertian(0.0, 0.6), check=False)


def test_leaf_bad_parts():
    with pytest.raises(ValueError, match=r"^btdf is required"):
        Leaf(Lambertian(0.3))
    with pytest.raises(ValueError, match=r"^front is a reflection model"):
        Leaf(Lambertian(0.3, 0.2), None, Lambertian(0.0, 0.3))
    with pytest.raises(ValueError, match=r"^btdf is a transmission model"):
        Leaf(Lambertian(0.3), None, Lambertian(0.2, 0.3))
    with pytest.raises(TypeError, match=r"^btdf must be"):
        Leaf(Lambertian(0.3), None, MicrofacetBRDF(0.1, 0.1))
    with pytest.raises(TypeError, match=r"^front must be"):
        Leaf(DualMicrofacetBTDF(**GOOD_BTDF), None, Lambertian(0.0, 0.3))


# ---------------------------------------------------------------------------------------------
# every model refuses, at construction, parameters that scatter more light than they receive
# ---------------------------------------------------------------------------------------------

def mc_albedo(model, side, n=20000, seed=0):
    """(mean, standard error) of the sampling weight ``f |cos| / pdf`` at each checked angle:
    an unbiased Monte Carlo estimate of the directional albedo, independent of the quadrature
    the constructor's check uses."""
    rng = np.random.default_rng(seed)
    sign = 1.0 if side == "front" else -1.0
    means, ses = [], []
    for t in np.radians(ALBEDO_CHECK_ANGLES):
        wi = np.array([np.sin(t), 0.0, sign * np.cos(t)])
        w = np.asarray(model.sample(wi, rng.random((n, 3)))[1], dtype=np.float64)
        means.append(w.mean())
        ses.append(w.std() / np.sqrt(n))
    return np.array(means), np.array(ses)


def test_the_btdf_alone_refuses_transmitting_more_than_all_the_light():
    """The case that slipped through: kL = 1 beside a specular lobe of nearly full transmission
    (its DHT was 1.99999). The message names the model, band, side, angle and parameters."""
    kw = dict(kL=1.0, n=1.0001, alpha=1e-9, alpha2=0.0, beta=1e-12)
    with pytest.raises(ValueError, match=r"^BTDF albedo (1\.9\d*|2\.0+) > 1 in band 0, light on the front side "
                                         r"at 0\.0 deg .*kL=1 n=1\.0001 .* Lower kL"):
        DualMicrofacetBTDF(**kw)
    m, se = mc_albedo(DualMicrofacetBTDF(**kw, check=False), "front")
    assert m[0] - 5 * se[0] > 1.9                     # the sampler agrees: it is not a quadrature slip
    with pytest.raises(ValueError, match=r"in band 1, light on the front side"):
        DualMicrofacetBTDF(kL=[0.1, 0.5], n=1.5, alpha=0.05, alpha2=[0.5, 1.0], beta=0.0)
    with pytest.raises(ValueError, match=r"^BRDF albedo .* in band 0, light on the front side .*kd=1 ks=1"):
        MicrofacetBRDF(kd=1.0, ks=1.0, n=4.0, alpha=0.3)
    DualMicrofacetBTDF(**kw, check=False)             # the caller may take responsibility


CHECK_ACCURACY = 0.03
"""How far the construction check's quadrature may be from the true albedo: measured against
40,000-sample Monte Carlo albedos over 240 random parameter sets, the worst were 0.024 (a BTDF
with alpha = 2.3 at 55 deg) and 0.026 before grazing incidence went to the sampling-space rule
(a BRDF lobe of width 0.06 at 89.5 deg; the old coarse grid missed up to 0.5 there)."""


@pytest.mark.parametrize("model", ["btdf", "brdf"])
def test_refusal_matches_monte_carlo_albedo(model):
    """Over random parameter sets across the allowed ranges (fixed seed; about a fifth of the
    BTDF sets transmit more than all the light): a set is accepted only if its Monte Carlo
    albedo stays <= 1 + tolerance at every checked angle and side, and refused only if it
    exceeds 1 + tolerance somewhere (each within 5 standard errors and CHECK_ACCURACY)."""
    rng = np.random.default_rng(2026)
    refused = 0
    count = 120
    for _ in range(count):
        if model == "btdf":
            p = dict(kL=rng.uniform(0, 1), n=1 + 10 ** rng.uniform(-4, 0.5), alpha=10 ** rng.uniform(-3, 0.5),
                     alpha2=rng.uniform(0, 1), beta=10 ** rng.uniform(-4, 1))
            make, sides = DualMicrofacetBTDF, ("front", "back")
        else:
            p = dict(kd=rng.uniform(0, 1), ks=rng.uniform(0, 1), n=1 + 10 ** rng.uniform(-3, 0.5),
                     alpha=10 ** rng.uniform(-3, 0.5))
            make, sides = MicrofacetBRDF, ("front",)
        try:
            make(**p)
            accepted = True
        except ValueError as exc:
            assert "band 0" in str(exc) and "deg" in str(exc)
            accepted = False
        unchecked = make(**p, check=False)
        est = [mc_albedo(unchecked, s) for s in sides]
        lo = max((m - 5 * se).max() for m, se in est)
        hi = max((m + 5 * se).max() for m, se in est)
        if accepted:
            assert lo <= 1 + ALBEDO_TOLERANCE + CHECK_ACCURACY, (p, lo)
        else:
            refused += 1
            assert hi >= 1 + ALBEDO_TOLERANCE - CHECK_ACCURACY, (p, hi)
    assert 0 < refused < count                        # both outcomes were exercised
