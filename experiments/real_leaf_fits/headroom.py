"""How far could any leaf BRDF go on these leaves? The adopted fit's headroom, measured.

    python3 experiments/real_leaf_fits/headroom.py DATASET_DIR [--leaves 30] [--step 50]

The study's target (median NRMSE <= 0.02 over 450-2300 nm) is not met over the hemisphere.
This script starts from the fit adopted when it was written (called "adopted" below),
``fit_brdf(anisotropic=True, tilt=True, exclude_near_source=15)``; the rough base and the fold
canopyrt adopts now are two of the extensions it refits (item 5). It asks what the data would
allow, on ``--leaves`` leaves of the PROSPECULAR hemispherical set (read from your copy, as
``run.py`` does), from that fit's residuals every ``--step`` nm:

1. **Noise.** The measured spectra's scatter about a smooth spectrum (Savitzky-Golay, quadratic,
   21 nm), relative to the mean, per view: what no model of the angles can remove.
2. **What a residual is made of.** Per leaf, the correlation between wavelengths of the residuals
   over the views: near 1, a leaf's misfit is one angular pattern at every wavelength.
3. **A ladder of free smooth terms.** The residuals of each leaf and wavelength fitted, by linear
   least squares, with the associated Legendre functions ``P_l^m(cos theta_o) cos(m phi_o)`` up
   to degree ``L`` (2, 5, 9, 14 terms beside the constant, which is ``kd``'s, per wavelength);
   and with one free value per view
   shared by all of a leaf's wavelengths. Fitted to the residuals after the fit, not jointly
   with it: the NRMSE a model with that many more free parameters would reach is at most this.
4. **One pattern per leaf** (:func:`patterns`). Geometry is the same at every wavelength, so a
   leaf's own shape shows as one angular pattern at all of them: the residuals less such a
   pattern (a gain per view, a shape of the diffuse term per view or smooth, a factor on the lobe
   per view), chosen on half the wavelengths and scored on the others (does the leaf keep it?),
   and chosen on four fifths of the views and scored on the rest (could a BRDF, smooth in the
   directions, predict it?).
5. **Extensions refitted.** Each leaf and wavelength refitted with scipy's bounded least squares,
   the leaf's fitted tilt held, starting from the adopted fit's parameters (the extension's
   neutral value reproduces the adopted model, so a refit can only lower its NRMSE):

   * ``adopted``: the adopted model itself, refitted by the same code (the baseline);
   * ``oren-nayar``: the Lambertian term replaced by Oren and Nayar's (qualitative model,
     roughness ``sigma`` in 0..1.5 per wavelength), brighter toward the source at grazing;
   * ``second lobe``: a second, isotropic GGX lobe with the same ``n``, its own roughness
     ``alpha2`` and share ``w`` (two more per wavelength): a sharp cuticle glint beside a broad one;
   * ``tied``: both, with the two roughnesses one per leaf (surface properties, the same at every
     wavelength; a 4 x 4 grid chosen on every third wavelength) and only the share per wavelength;
   * ``fold``: the leaf as two halves leaning ``+-delta`` across a fold at azimuth ``beta`` (two
     more per leaf, a grid of 6 x 6 chosen on every third wavelength), each half weighted by its
     area seen from the view;
   * ``all three``: the three together (seven per wavelength and two per leaf beyond the tilt).

   Each extension's fits are counted as not using it (its parameters at their neutral values:
   the adopted model) or as having a parameter on its far bound (the data would take it
   beyond, :func:`extension_state`). For the adopted model and the per-wavelength extensions
   also the NRMSE of views held out of the fit (five folds of each leaf's views, every third
   wavelength; ``tied`` with its per-leaf roughnesses chosen from all views): freedom that
   describes the leaf predicts its other views; freedom that only bends the model through the
   views it was given does not.

Writes ``headroom_hemispherical.md`` beside this script (or in ``--out``).
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from residuals import NEAR_SOURCE_DEG  # noqa: E402  (the adopted fit's, as residuals.py uses it)

NOISE_WINDOW_NM = 21
LADDER_DEGREES = (1, 2, 3, 4)
FOLD_DELTAS = (2.0, 4.0, 6.0, 8.0, 10.0, 12.0)
FOLD_AZIMUTHS = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0)
SIGMA_MAX = 1.5


# --------------------------------------------------------------------------------- what the data allow

def spectral_noise(bcrf, wavelengths):
    """Median over 450-2300 nm of the RMS over views of ``bcrf - smooth(bcrf)``, relative to the
    mean over views (``bcrf`` ``(views, wavelengths)`` at 1 nm)."""
    from scipy.signal import savgol_filter

    y = np.asarray(bcrf, float)
    r = y - savgol_filter(y, NOISE_WINDOW_NM, 2, axis=1)
    rel = np.sqrt(np.mean(r * r, axis=0)) / np.mean(y, axis=0)
    band = (wavelengths >= 450.0) & (wavelengths <= 2300.0)
    return float(np.median(rel[band]))


def legendre_basis(theta_o_deg, phi_o_deg, degree):
    """``P_l^m(cos theta_o) cos(m phi_o)`` for ``0 <= m <= l <= degree`` (columns)."""
    from scipy.special import lpmv

    x = np.cos(np.radians(theta_o_deg))
    ph = np.radians(phi_o_deg)
    return np.array([lpmv(m, l, x) * np.cos(m * ph) for l in range(degree + 1) for m in range(l + 1)]).T


def ladder(table, leaves, wls):
    """``{extra terms: median over leaves of the median NRMSE}``: the residuals less their least
    squares fit by :func:`legendre_basis` per leaf and wavelength; ``"per view"``: less one value
    per view shared by all wavelengths of a leaf (:func:`pattern_residual` on its own)."""
    out = {0: [], "per view": []}
    for d in LADDER_DEGREES:
        out[sum(l + 1 for l in range(d + 1)) - 1] = []
    for s in leaves:
        per = {k: [] for k in out}
        sel = table["leaf"] == s
        for w in wls:
            m = sel & (table["wl"] == w)
            r = table["rel"][m]
            per[0].append(np.sqrt(np.mean(r * r)))
            for d in LADDER_DEGREES:
                b = legendre_basis(table["theta_o"][m], table["phi_o"][m], d)   # its constant is kd's
                c, *_ = np.linalg.lstsq(b, r, rcond=None)
                rr = r - b @ c
                per[b.shape[1] - 1].append(np.sqrt(np.mean(rr * rr)))
        _, _, f = leaf_matrices(table, s, wls, ("rel",))
        r = f["rel"]
        per["per view"] = [_median_rms(pattern_residual(r, [np.ones_like(r)], np.eye(r.shape[1])))]
        for k in out:
            out[k].append(np.median(per[k]))
    return {k: float(np.median(v)) for k, v in out.items()}


def wavelength_correlation(table, leaves, wls):
    """Median over leaves of the correlation matrix, between ``wls``, of a leaf's residuals."""
    mats = []
    for s in leaves:
        sel = table["leaf"] == s
        mats.append(np.corrcoef(np.array([table["rel"][sel & (table["wl"] == w)] for w in wls])))
    return np.median(np.array(mats), axis=0)


# --------------------------------------------------------------------------------- one pattern per leaf

PATTERN_DEGREES = (1, 2, 3, 4)
CV_FOLDS = 5
"""Held-out views: each leaf's views dealt into this many folds (view ``k`` to fold ``k mod 5``),
each predicted by the fit to the others."""


def view_folds(n):
    """The fold of each of ``n`` views (:data:`CV_FOLDS`)."""
    return np.arange(n) % CV_FOLDS


def leaf_matrices(table, leaf, wls, names=("rel", "meas", "kd", "spec")):
    """``(views theta_o, phi_o, {field: (wavelengths, views) array})`` of one leaf, for the
    views it has at every one of ``wls`` (the table's fields ``names``)."""
    sel = table["leaf"] == leaf
    key = table["theta_o"] * 1000.0 + table["phi_o"]
    common = None
    for w in wls:
        here = set(key[sel & (table["wl"] == w)])
        common = here if common is None else common & here
    views = np.array(sorted(common))
    first = sel & (table["wl"] == wls[0])
    where = np.searchsorted(np.sort(key[first]), views)
    angles = [table[c][first][np.argsort(key[first])][where] for c in ("theta_o", "phi_o")]
    fields = {}
    for f in names:
        mat = np.empty((len(wls), views.size))
        for i, w in enumerate(wls):
            m = sel & (table["wl"] == w)
            order = np.argsort(key[m])
            k, v = key[m][order], table[f][m][order]
            mat[i] = v[np.searchsorted(k, views)]
        fields[f] = mat
    return angles[0], angles[1], fields


def pattern_residual(r, scales, basis, fit_w=None, fit_v=None):
    """``r`` ``(wavelengths, views)`` less its least squares fit by ``sum_j scales[j] * (basis
    @ c_j)``: one angular pattern per scale, the same at every wavelength, drawn from the columns
    of ``basis`` ``(views, terms)`` (the identity: one free value per view). The coefficients
    are chosen on the wavelengths ``fit_w`` and views ``fit_v`` (masks; all by default), the
    residual returned everywhere (elsewhere a prediction)."""
    nw, nv = r.shape
    fit_w = np.ones(nw, bool) if fit_w is None else fit_w
    fit_v = np.ones(nv, bool) if fit_v is None else fit_v
    design = np.concatenate([sc[:, :, None] * basis[None, :, :] for sc in scales], axis=2)
    a = design[np.ix_(fit_w, fit_v)].reshape(-1, design.shape[2])
    c, *_ = np.linalg.lstsq(a, r[np.ix_(fit_w, fit_v)].ravel(), rcond=None)
    return r - design @ c


def _median_rms(e):
    """The median over wavelengths (rows) of the RMS over views: a leaf's median NRMSE when
    ``e`` is relative to the leaf's mean."""
    return float(np.median(np.sqrt(np.mean(e * e, axis=1))))


def patterns(table, leaves, wls):
    """``{row: (free values per leaf, NRMSE fitted, NRMSE of the other wavelengths, NRMSE of
    views held out)}`` (medians over leaves of the median over wavelengths; ``None`` where a
    column has no meaning): what one angular pattern per leaf, the same at every wavelength,
    removes from the adopted fit's residuals. The pattern multiplies the measured value (a
    gain per view), the diffuse part ``kd`` (a shape of the diffuse term), or each of the
    diffuse part and the lobe; free per view, or smooth (:func:`legendre_basis` up to each
    degree of :data:`PATTERN_DEGREES`, its constant included; the two parts' shapes from degree
    2). *Other wavelengths*: chosen on every other wavelength, scored on the rest (a pattern the
    leaf keeps, or one fitted to a wavelength's own misfit). *Views held out*: chosen on the
    other :data:`CV_FOLDS` - 1 folds of the views (view ``k`` in fold ``k mod 5``), at every
    wavelength, scored on the fold left out (a pattern smooth enough for the other views to
    predict, as a BRDF's would be)."""
    rows = {"adopted model": [], "a gain per view": [], "a diffuse shape per view": [],
            "a diffuse shape and a lobe factor per view": []}
    for d in PATTERN_DEGREES:
        rows[f"a smooth diffuse shape, degree {d}"] = []
    for d in PATTERN_DEGREES[1:]:
        rows[f"a smooth diffuse shape and lobe factor, degree {d}"] = []
    free = {name: [] for name in rows}
    for s in leaves:
        to, po, f = leaf_matrices(table, s, wls)
        r, nv = f["rel"], to.size
        even = np.arange(len(wls)) % 2 == 0
        kd = f["kd"]
        eye = np.eye(nv)
        specs = {"a gain per view": ([f["meas"]], eye), "a diffuse shape per view": ([kd], eye),
                 "a diffuse shape and a lobe factor per view": ([kd, f["spec"]], eye)}
        for d in PATTERN_DEGREES:
            specs[f"a smooth diffuse shape, degree {d}"] = ([kd], legendre_basis(to, po, d))
        for d in PATTERN_DEGREES[1:]:
            specs[f"a smooth diffuse shape and lobe factor, degree {d}"] = ([kd, f["spec"]],
                                                                             legendre_basis(to, po, d))
        rows["adopted model"].append((_median_rms(r), _median_rms(r[~even]), _median_rms(r)))
        free["adopted model"].append(0)
        for name, (scales, basis) in specs.items():
            free[name].append(len(scales) * basis.shape[1])
            fitted = _median_rms(pattern_residual(r, scales, basis))
            other = _median_rms(pattern_residual(r, scales, basis, fit_w=even)[~even])
            held = None
            if basis is not eye:
                folds = view_folds(nv)
                e = np.empty_like(r)
                for k in range(CV_FOLDS):
                    test = folds == k
                    e[:, test] = pattern_residual(r, scales, basis, fit_v=~test)[:, test]
                held = _median_rms(e)
            rows[name].append((fitted, other, held))
    out = {}
    for name, vals in rows.items():
        cols = list(zip(*vals))
        out[name] = (int(np.median(free[name])),) + tuple(None if c[0] is None else float(np.median(c)) for c in cols)
    return out


# --------------------------------------------------------------------------------- extensions

def facets(dirs, tx, ty, delta=0.0, beta=0.0):
    """The leaf's halves as ``(leaf-frame dirs, cos_i'/cos_i, weight per view)``: one facet of tilt
    ``(tx, ty)``, or two leaning ``+-delta`` (degrees) across a fold at azimuth ``beta``, each
    weighted by its area seen from the view (``max(0, cos theta_o')``; 0 where a half turns
    away from the source or the observer)."""
    from canopyrt.fit.tilt import to_leaf_frame

    b = math.radians(beta)
    ux, uy = -math.sin(b), math.cos(b)
    signs = (0.0,) if delta == 0.0 else (1.0, -1.0)
    out = []
    for s in signs:
        d2, _, scale = to_leaf_frame(dirs, np.ones(len(dirs)), tx + s * delta * ux, ty + s * delta * uy)
        ok = np.isfinite(scale)
        d2 = np.where(ok[:, None], d2, np.array([0.0, 0.0, 1.0, 0.0, 0.0, 1.0]))
        irr = np.where(ok, 1.0 / np.where(ok, scale, 1.0), 0.0)
        seen = np.where(ok, np.maximum(d2[:, 5], 0.0), 0.0) if delta else np.ones(len(dirs))
        out.append((np.ascontiguousarray(d2), irr, seen))
    return out


def oren_nayar_factor(d2, sigma):
    """Oren and Nayar's qualitative factor ``A + B max(0, cos dphi) sin(a) tan(b)`` (1 at
    ``sigma = 0``) for leaf-frame direction pairs ``d2`` ``(m, 6)``."""
    s2 = sigma * sigma
    a, b = 1.0 - 0.5 * s2 / (s2 + 0.33), 0.45 * s2 / (s2 + 0.09)
    wi, wo = d2[:, :3], d2[:, 3:]
    ti = np.arccos(np.clip(wi[:, 2], -1.0, 1.0))
    to = np.arccos(np.clip(wo[:, 2], -1.0, 1.0))
    si, so = np.hypot(wi[:, 0], wi[:, 1]), np.hypot(wo[:, 0], wo[:, 1])
    ok = (si > 1e-9) & (so > 1e-9)
    cphi = np.where(ok, (wi[:, 0] * wo[:, 0] + wi[:, 1] * wo[:, 1]) / np.where(ok, si * so, 1.0), 0.0)
    return a + b * np.maximum(0.0, cphi) * np.sin(np.maximum(ti, to)) * np.tan(np.minimum(ti, to))


EXTRAS = {
    # name: (extra parameter names, lower, upper, neutral values, other starts)
    "adopted": ((), (), (), (), ()),
    "oren-nayar": (("sigma",), (0.0,), (SIGMA_MAX,), (0.0,), ((0.8,),)),
    "second lobe": (("alpha2", "w"), (0.02, 0.0), (1.0, 1.0), (0.3, 0.0), ((0.6, 0.3), (0.08, 0.3))),
    "share": (("w",), (0.0,), (1.0,), (0.0,), ((0.3,),)),      # the second lobe's share alone
}
TIED_SIGMAS = (0.0, 0.25, 0.5, 1.0)
TIED_ALPHA2 = (0.06, 0.15, 0.35, 0.7)


def model(parts, p, extra):
    """The leaf's BCRF in the goniometer's frame for the adopted parameters ``p`` (kd, ks, n,
    alpha, alpha_y) and the extension's ``extra``."""
    from canopyrt.fit import kernels as K

    num = den = 0.0
    m = np.empty(parts[0][0].shape[0])
    for d2, irr, seen in parts:
        K.bcrf_model(d2, np.array([0.0, 1.0, p[2], p[3], p[4]]), m)
        spec = m.copy()
        diffuse = p[0] * (oren_nayar_factor(d2, extra["sigma"]) if "sigma" in extra else 1.0)
        if "w" in extra:
            K.bcrf_model(d2, np.array([0.0, 1.0, p[2], extra["alpha2"], extra["alpha2"]]), m)
            spec = (1.0 - extra["w"]) * spec + extra["w"] * m
        num = num + seen * (diffuse + spec) * irr
        den = den + seen
    return num / den


def refit(parts, y, p0, kinds, lower, upper, held=None, train=None):
    """``(nrmse, extra values, what became of them (:func:`extension_state`), residuals)`` of
    the best refit of one leaf and wavelength: the adopted fit's free parameters (kd, n, alpha,
    alpha_y; ks held at 1) and the extras of ``kinds``, from the adopted answer with the extras
    neutral, then from their other starts; ``held``: extras held at a value
    (``{"sigma": 0.5}``); ``train``: fit to these views only (a mask), the residuals of all
    views returned (the others are then predictions)."""
    from scipy.optimize import least_squares

    names, lo, hi, neutral = [], [], [], []
    for k in kinds:
        names += EXTRAS[k][0]
        lo += EXTRAS[k][1]
        hi += EXTRAS[k][2]
        neutral += EXTRAS[k][3]
    starts = [list(neutral)]          # then each kind's other starts, the rest neutral
    at = 0
    for k in kinds:
        size = len(EXTRAS[k][0])
        for o in EXTRAS[k][4]:
            starts.append(neutral[:at] + list(o) + neutral[at + size:])
        at += size
    free = [0, 2, 3, 4]
    ql = np.r_[lower[free], lo]
    qh = np.r_[upper[free], hi]

    use = np.ones(y.size, bool) if train is None else train

    def everywhere(q):
        p = p0.copy()
        p[free] = q[:4]
        return model(parts, p, dict(held or {}, **dict(zip(names, q[4:])))) - y

    def resid(q):
        return everywhere(q)[use]

    best = None
    for extra in starts:
        q0 = np.clip(np.r_[p0[free], extra], ql + 1e-9 * (qh - ql), qh - 1e-9 * (qh - ql))
        sol = least_squares(resid, q0, bounds=(ql, qh), x_scale="jac")
        if best is None or sol.cost < best.cost:
            best = sol
    return float(np.sqrt(np.mean(best.fun ** 2)) / np.mean(y[use])), best.x[4:], \
        extension_state(names, best.x[4:], lo, hi, neutral), everywhere(best.x)


UNUSED, IN_USE, FAR_BOUND = "unused", "in use", "far bound"


def extension_state(names, x, lo, hi, neutral):
    """What a refit made of its added parameters: :data:`FAR_BOUND` when one sits on a bound
    that is not its neutral value (the data would take it beyond), :data:`UNUSED` when every one
    sits at its neutral value (the adopted model: Oren-Nayar's ``sigma`` 0, the second lobe's
    share ``w`` 0, which leaves its ``alpha2`` without meaning), :data:`IN_USE` otherwise."""
    x, lo, hi, neutral = (np.asarray(v, float) for v in (x, lo, hi, neutral))
    pin = 1e-3 * (hi - lo)
    at_neutral = np.abs(x - neutral) < pin
    moot = np.zeros(x.size, bool)
    if "alpha2" in names and "w" in names and at_neutral[names.index("w")]:
        moot[names.index("alpha2")] = True
    on_bound = (x - lo < pin) | (hi - x < pin)
    if np.any(on_bound & ~at_neutral & ~moot):
        return FAR_BOUND
    return UNUSED if np.all(at_neutral | moot) else IN_USE




def held_out_nrmse(parts, y, p0, kinds, lower, upper, held=None):
    """The NRMSE of views predicted by fits that did not see them (:data:`CV_FOLDS` folds):
    what an extension's extra freedom buys beyond the views it was fitted to."""
    folds = view_folds(y.size)
    pred = np.empty(y.size)
    for k in range(CV_FOLDS):
        test = folds == k
        pred[test] = refit(parts, y, p0, kinds, lower, upper, held, train=~test)[3][test]
    return float(np.sqrt(np.mean(pred ** 2)) / np.mean(y))


# --------------------------------------------------------------------------------- driver

def leaf_views(ds, res, leaf):
    """``(sub-dataset, goniometer dirs of the views fitted, kept mask, tilt vector, result)``."""
    from canopyrt.fit import kernels as K
    from canopyrt.fit.engine import near_source

    sub = ds.isel(view=np.asarray(ds["sample"].values).astype(str) == leaf)
    r = res.sel(sample=leaf)
    ti, to, po = (np.asarray(sub[k].values, float) for k in ("theta_i", "theta_o", "phi_o"))
    dirs = K.goniometer_dirs(ti, to, po, transmission=False)
    keep = ~near_source(dirs, NEAR_SOURCE_DEG)
    t, a = float(r["tilt"]), math.radians(float(r["tilt_azimuth"]))
    return sub, dirs[keep], keep, (t * math.cos(a), t * math.sin(a)), r


def extensions(ds, res, leaves, wls, progress=True):
    """``{name: (median over leaves of the median NRMSE, share of fits with an extra on a
    bound, median fold per leaf or None)}``."""
    from tqdm import tqdm

    from canopyrt.fit.engine import BRDF_ANISO

    names = str(res.attrs["parameters"]).split(",")
    lower = np.array([BRDF_ANISO.lower[k] for k in names])
    upper = np.array([BRDF_ANISO.upper[k] for k in names])
    choose = wls[::3]
    rows = {k: [] for k in ("adopted", "oren-nayar", "second lobe", "tied", "fold", "all three")}
    bound = {k: [] for k in rows}
    folds, tied = [], []
    cv = {k: [] for k in ("adopted", "oren-nayar", "second lobe", "tied", "all three")}
    for s in tqdm(leaves, desc="refitting", unit="leaf", disable=not progress):
        sub, dirs, keep, (tx, ty), r = leaf_views(ds, res, s)
        ys = {w: np.asarray(sub["bcrf"].sel(wavelength=w).values, float)[keep] for w in wls}
        start = np.array([BRDF_ANISO.init[k] for k in names])
        p0s = {}
        for w in wls:
            p = np.array([float(r[k].sel(wavelength=w)) for k in names])
            p0s[w] = np.where(np.isfinite(p), p, start)     # a failed adopted fit: its common start
            p0s[w][1] = 1.0
        level = facets(dirs, tx, ty)

        def over(parts, kinds, these=wls, held=None):
            got = [refit(parts, ys[w], p0s[w], kinds, lower, upper, held) for w in these]
            return [g[0] for g in got], [g[2] for g in got]

        def predicted(parts, kinds, held=None):
            return np.median([held_out_nrmse(parts, ys[w], p0s[w], kinds, lower, upper, held) for w in choose])

        for k, kinds in (("adopted", ("adopted",)), ("oren-nayar", ("oren-nayar",)),
                         ("second lobe", ("second lobe",))):
            nr, b = over(level, kinds)
            rows[k].append(np.median(nr))
            bound[k] += b
        score = {(sg, a2): np.mean(np.square(over(level, ("share",), choose, {"sigma": sg, "alpha2": a2})[0]))
                 for sg in TIED_SIGMAS for a2 in TIED_ALPHA2}
        sg, a2 = min(score, key=score.get)
        nr, b = over(level, ("share",), held={"sigma": sg, "alpha2": a2})
        rows["tied"].append(np.median(nr))
        bound["tied"] += b
        tied.append((sg, a2))
        cv["tied"].append(predicted(level, ("share",), {"sigma": sg, "alpha2": a2}))
        score = {(0.0, 0.0): np.mean(np.square(over(level, ("adopted",), choose)[0]))}
        for d in FOLD_DELTAS:
            for be in FOLD_AZIMUTHS:
                score[(d, be)] = np.mean(np.square(over(facets(dirs, tx, ty, d, be), ("adopted",), choose)[0]))
        fold = min(score, key=score.get)
        folds.append(fold)
        parts = facets(dirs, tx, ty, *fold)
        nr, _ = over(parts, ("adopted",))
        rows["fold"].append(np.median(nr))
        bound["fold"].append(UNUSED if fold[0] == 0.0 else FAR_BOUND if fold[0] == FOLD_DELTAS[-1] else IN_USE)
        nr, b = over(parts, ("oren-nayar", "second lobe"))
        rows["all three"].append(np.median(nr))
        bound["all three"] += b
        for k, kinds, geometry in (("adopted", ("adopted",), level), ("oren-nayar", ("oren-nayar",), level),
                                   ("second lobe", ("second lobe",), level),
                                   ("all three", ("oren-nayar", "second lobe"), parts)):
            cv[k].append(predicted(geometry, kinds))
    out = {k: (float(np.median(v)),
               100.0 * float(np.mean([b == UNUSED for b in bound[k]])) if bound[k] else 100.0,
               100.0 * float(np.mean([b == FAR_BOUND for b in bound[k]])) if bound[k] else 0.0,
               float(np.median(cv[k])) if k in cv else None) for k, v in rows.items()}
    return out, folds, tied


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset_dir")
    ap.add_argument("--leaves", type=int, default=30)
    ap.add_argument("--step", type=int, default=50, help="nm between the wavelengths analysed (a multiple of 10)")
    ap.add_argument("--out", default=HERE)
    args = ap.parse_args(argv)
    if args.step <= 0 or args.step % 10:
        ap.error("--step: a positive multiple of 10 nm (the adopted fit's grid)")

    from residuals import adopted_fit, residual_table, write_report

    t0 = time.time()
    leaves, ds, res = adopted_fit(args.dataset_dir, args.leaves)
    wls = [float(w) for w in np.arange(450.0, 2301.0, float(args.step))]
    rows = [r for r in residual_table(ds, res, leaves, wls) if not r[6]]
    table = {"leaf": np.array([r[0] for r in rows]), "wl": np.array([r[1] for r in rows], float),
             "theta_o": np.array([r[2] for r in rows], float), "phi_o": np.array([r[3] for r in rows], float),
             "rel": np.array([r[5] for r in rows], float), "meas": np.array([r[7] for r in rows], float),
             "kd": np.array([r[8] for r in rows], float), "spec": np.array([r[9] for r in rows], float)}

    wl_all = np.asarray(ds["wavelength"].values, float)
    samples = np.asarray(ds["sample"].values).astype(str)
    noise = float(np.median([spectral_noise(ds["bcrf"].values[samples == s], wl_all) for s in leaves]))
    # the analysed wavelengths nearest the green, the near-infrared plateau, and the SWIR
    corr_wls = sorted({min(wls, key=lambda w: abs(w - t)) for t in (550.0, 860.0, 1250.0, 1650.0, 2200.0)})
    corr = np.atleast_2d(wavelength_correlation(table, leaves, corr_wls))
    steps = ladder(table, leaves, wls)
    kept = patterns(table, leaves, wls)
    ext, folds, tied = extensions(ds, res, leaves, wls)
    wall = time.time() - t0

    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# How far could a leaf BRDF go on these leaves?", "",
             f"Produced by `python3 experiments/real_leaf_fits/headroom.py DATASET_DIR --leaves {args.leaves} "
             f"--step {args.step}` on {platform.machine()} ({os.cpu_count()} cores), {stamp}, {wall:.0f} s. "
             f"The PROSPECULAR hemispherical set (Li, Sun, Lu and Omasa 2023, the user's copy), {len(leaves)} "
             f"leaves; the adopted fit `fit_brdf(anisotropic=True, tilt=True, exclude_near_source=15)` every "
             f"10 nm over 450-2300 nm, analysed every {args.step} nm ({len(wls)} wavelengths; the views "
             "within 15 deg of the source left out, as by the fit). NRMSE = RMSE / mean measured value "
             "of a leaf and wavelength; each figure is the median over leaves of the median over "
             "wavelengths, as in the study's target (<= 0.02).", "",
             "## Noise", "",
             f"The measured spectra scatter about a smooth spectrum (Savitzky-Golay, quadratic, "
             f"{NOISE_WINDOW_NM} nm) by {100 * noise:.2f} % of the mean (median over leaves and "
             "wavelengths): the instrument's noise is far below the misfit, which is the angles' "
             "structure, not noise.", "",
             "## A leaf's misfit is one angular pattern", "",
             "Median over leaves of the correlation, between wavelengths, of a leaf's residuals over "
             "its views:", "",
             "| | " + " | ".join(f"{w:g} nm" for w in corr_wls) + " |", "|---|" + "---|" * len(corr_wls)]
    for w, row in zip(corr_wls, corr):
        lines.append(f"| {w:g} nm | " + " | ".join(f"{c:.2f}" for c in row) + " |")
    lines += ["", "## Free smooth terms added to the adopted model", "",
              "The residuals of each leaf and wavelength less their least squares fit by associated "
              "Legendre functions of the view (`P_l^m(cos theta_o) cos(m phi_o)`, the constant left to "
              "`kd`); fitted after the model rather than with it, so a model with that many more free "
              "parameters could do at most this well:", "",
              "| extra free terms per wavelength | median NRMSE |", "|---|---|"]
    for k, v in steps.items():
        if k != "per view":
            lines.append(f"| {k} | {v:.4f} |")
    lines += [f"| one free value per view, shared by the leaf's wavelengths (about 35 per leaf) | "
              f"{steps['per view']:.4f} |", "",
              "## What is left: each leaf's own pattern, the same at every wavelength", "",
              "The residuals of each leaf less one angular pattern, the same at every wavelength, fitted "
              "by least squares to all of the leaf's wavelengths at once: a gain on the measured value "
              "per view; a shape of the diffuse term per view (the pattern times `kd`); that and a factor "
              "on the lobe per view; or a smooth shape of the diffuse term, alone or with a smooth factor "
              "on the lobe (associated Legendre functions up to a degree, the constant included). "
              "*Other wavelengths*: the pattern chosen on every other analysed wavelength and scored on "
              "the rest. *Views held out*: chosen, at every "
              f"wavelength, on {CV_FOLDS - 1} of {CV_FOLDS} folds of the leaf's views and scored on the "
              "fold left out, as a BRDF would have to predict them (a free value per view predicts "
              "nothing of another view). The adopted model's row is its residuals themselves.", "",
              "| removed from the residuals | free values per leaf | median NRMSE, fitted | other "
              "wavelengths | views held out |", "|---|---|---|---|---|"]
    for name, (nfree, fitted, other, held) in kept.items():
        lines.append(f"| {name} | {nfree} | {fitted:.4f} | {other:.4f} | "
                     f"{'-' if held is None else f'{held:.4f}'} |")
    lines += ["", "## Extensions of the lobe and of the leaf, refitted", "",
              "Each leaf and wavelength refitted with the extension (scipy's bounded least squares, "
              "the leaf's fitted tilt held, starting from the adopted fit; the extension's neutral "
              "value is the adopted model):", "",
              "| model | parameters beyond the adopted fit | median NRMSE | fits not using the extension | "
              "fits with an added parameter on its far bound | views held out: median NRMSE |",
              "|---|---|---|---|---|---|"]
    extra = {"adopted": "-", "oren-nayar": "sigma per wavelength", "second lobe": "alpha2, w per wavelength",
             "tied": "w per wavelength; sigma, alpha2 per leaf",
             "fold": "delta, beta per leaf", "all three": "sigma, alpha2, w per wavelength; delta, beta per leaf"}
    for k, (v, unused, far, c) in ext.items():
        cells = "- | -" if k == "adopted" else f"{unused:.0f} % | {far:.0f} %"
        lines.append(f"| {k} | {extra[k]} | {v:.4f} | {cells} | {'-' if c is None else f'{c:.4f}'} |")
    deltas = np.array([f[0] for f in folds])
    lines += ["", f"Views held out: each leaf's views dealt into {CV_FOLDS} folds, each fold predicted by the "
              "refit to the other four, at every third analysed wavelength (the fold of `all three` and "
              "the roughnesses of `tied` were chosen with all views): the error on views a fit did not "
              "see, which extra freedom lowers only where it describes the leaf.",
              "", "`tied`: Oren-Nayar's roughness and the second lobe's, properties of the surface the same "
              "at every wavelength, one per leaf (a grid of "
              f"{len(TIED_SIGMAS)} x {len(TIED_ALPHA2)} chosen on every third wavelength), only the second "
              "lobe's share per wavelength (not used: the share at 0; far bound: at 1). Chosen: median sigma "
              f"{np.median([t[0] for t in tied]):g}, median alpha2 {np.median([t[1] for t in tied]):g}.",
              "", f"Folds chosen: {int(np.sum(deltas > 0))} of {len(folds)} leaves folded, median half-angle "
              f"{np.median(deltas):g} deg (grid {FOLD_DELTAS[0]:g}-{FOLD_DELTAS[-1]:g} deg; a level leaf is the "
              "extension not used, the largest fold its far bound).", "",
              "Leaves: " + ", ".join(leaves) + "."]
    write_report(args.out, "headroom_hemispherical.md", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
