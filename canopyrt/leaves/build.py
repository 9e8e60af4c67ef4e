"""Build the shipped leaf parameter sets (surrogates): ``python3 -m canopyrt.leaves.build``.

What this script makes
======================
One NetCDF file per species in ``canopyrt/leaves/data/<name>.nc`` (the leaf parameter set:
variables over ``wavelength`` = 400..2500 nm in 1-nm steps):

* BRDF lobe per side (:class:`canopyrt.bsdf.MicrofacetBRDF`): ``front_kd, front_ks, front_n,
  front_alpha`` (adaxial side, ``+z``) and ``back_kd, back_ks, back_n, back_alpha`` (abaxial);
* BTDF (:class:`canopyrt.bsdf.DualMicrofacetBTDF`, Roth et al. 2021): ``kL, n, alpha, alpha2,
  beta``;
* diagnostics: ``target_reflectance``/``target_transmittance`` (PROSPECT-D), ``energy_matched``
  (1 where the leaf reproduces them, 0 where Table II's bounds made that impossible),
  ``transmittance_excess`` (leaf minus PROSPECT bihemispherical transmittance),
  ``specular_fraction_target`` and ``specular_fraction_nadir`` (paper eq. 32 at 0 deg),
  ``albedo_max`` (largest directional albedo over the Leaf check's incidence angles, both sides).

Why surrogates
==============
Roth et al. (2021, IEEE TGRS, doi:10.1109/TGRS.2021.3052877) measured and fitted Norway maple,
American sweetgum and northern red oak, but their data (doi:10.21227/yjek-2059) are not
reachable from here. The sets are therefore *constructed*, not fitted:

1. **Energy** (how much is reflected and transmitted, per wavelength) comes from the PROSPECT-D
   leaf model (Feret et al. 2017, package ``prosail``) with the species-typical inputs in
   :data:`SPECIES` (reasoning below).
2. **Angular shape** (how the energy is distributed over directions) comes from smooth design
   spectra of the BTDF's ``n, alpha, alpha2`` and a target specular fraction that follow the
   trends of the paper's Sec. V (Figs. 12, 15), inside Table II's bounds
   (``kL`` [0.003, 0.6], ``n`` [1, 2.5], ``alpha`` [0.2, 3], ``alpha2`` [0.2, 0.8], ``beta``
   [0.001, 4]); and, for reflection, from spectrally flat GGX lobes (Bousquet et al. 2005 found
   the specular part of leaf BRDFs nearly flat spectrally, a Fresnel term with ``n ~ 1.5`` and
   roughness 0.1-0.5).
3. **Matching**: per wavelength ``beta`` is solved so that the nadir specular fraction is the
   target, then ``kL`` and ``kd`` are solved so that the leaf's bihemispherical transmittance
   and reflectance (:meth:`canopyrt.bsdf.Leaf.bihemispherical`, the same quadrature the
   matched-Lambertian twin uses) equal PROSPECT's transmittance and reflectance. The
   Lambertian terms enter those integrals linearly, so ``kL = T_P - S_T`` and
   ``kd = R_P - S_R`` with ``S`` the integrals of the directional parts alone (exactly, not by
   iteration). Both sides are matched to the same PROSPECT reflectance (PROSPECT's plate model
   has no adaxial/abaxial difference); the back lobe is rougher and weaker, so ``back_kd`` is
   larger (its ``S_R`` is integrated for the back lobe alone, which agrees with the leaf's
   back-side integral to ~1e-10). ``beta`` is solved on a coarser grid (5 nm) and interpolated;
   next to the bands where no match exists it is raised by bisection until ``kL`` reaches its
   bound exactly. Where Table II's bounds make the match impossible (``kL`` would have to fall
   below 0.003, i.e. PROSPECT's transmittance is below ``0.003 +`` the smallest specular part
   reachable with ``beta <= 4``; only in the strongly absorbing blue, about 400-455 nm),
   ``kL = 0.003`` and ``beta = 4``, ``energy_matched = 0`` and ``transmittance_excess`` says by
   how much the leaf transmits more than PROSPECT (at most a few 0.001).
4. **Albedo**: every band passes the :class:`canopyrt.bsdf.Leaf` albedo check (the script
   constructs the per-band leaf without ``check=False``). The ``beta`` solve keeps the
   directional albedo at the check's incidence angles, on both sides, below
   :data:`ALBEDO_LIMIT`: with constant ``kd`` and ``kL`` the albedo is largest where the
   specular transmission peaks (nadir) or the specular reflection grows (grazing), so in the
   weakly absorbing NIR plateau (PROSPECT absorbs only 4-8 %) this caps the specular fraction
   (at about 0.1-0.2) and raises ``beta`` there; it is also why the BRDF ``ks`` are below 1.

The PROSPECT-D inputs (see :data:`SPECIES`)
===========================================
``N`` (mesophyll structure), ``cab``/``car`` (chlorophyll a+b / carotenoids, ug/cm2), ``cbrown``
(brown pigments, 0 for fresh green leaves), ``cw`` (equivalent water thickness, g/cm2 = cm),
``cm`` (dry matter per area, g/cm2), ``ant`` (anthocyanins, ug/cm2). Ordered by what the paper
reports (Sec. II, III): maple is the thinnest and most transmissive (lowest ``N``, ``cm``, ``cw``),
oak has the thickest cuticle and is stiff and the least transmissive (highest ``N`` and ``cm``),
sweetgum is thin, glossy and flexible with the strongest water absorption at 1550 nm (highest
``cw``). They are plausible round values for temperate deciduous sun leaves chosen to respect
that ordering, not measurements of these species (``cm`` 0.0045-0.008 g/cm2 is a leaf mass per
area of 45-80 g/m2). The chlorophyll is at the low end of sunlit-leaf values (25-28 ug/cm2,
against a typical 30-60) on purpose: with
``kL >= 0.003`` and ``beta <= 4`` a nadir specular fraction of 0.8 at 670 nm (the paper's key
finding) needs a 670-nm transmittance of about 0.013 or more, which PROSPECT-D gives only for
``cab`` below about 30 at these ``N``. Carotenoids are about a fifth of ``cab``; anthocyanins are
small (mature green August leaves; sweetgum slightly more).

How to replace the surrogates with real fits
============================================
Fit goniometer measurements with ``canopyrt fit <bctf.csv> --model btdf -o btdf.nc`` and
``canopyrt fit <bcrf.csv> --model brdf -o brdf_front.nc`` (and the abaxial BCRF for the back), or
``canopyrt.fit.fit_btdf`` / ``fit_brdf`` in Python; resample the results to 400..2500 nm at
1 nm, rename the BRDF variables with the ``front_``/``back_`` prefixes, keep the BTDF names
``kL, n, alpha, alpha2, beta``, set the attribute ``surrogate = 0`` with the data source, check
that ``canopyrt.bsdf.Leaf`` accepts every band, and save as ``data/<name>.nc`` with
``engine="h5netcdf"``. :func:`canopyrt.leaves.leaf_parameters` reads any file with these names.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

import numpy as np
import xarray as xr

from .. import __version__
from ..bsdf import DualMicrofacetBTDF, Leaf, MicrofacetBRDF
from ..bsdf.leaf import ALBEDO_CHECK_ANGLES

WAVELENGTHS = np.arange(400.0, 2501.0)
"""The shipped grid (nm)."""

BOUNDS = {"kL": (0.003, 0.6), "n": (1.0, 2.5), "alpha": (0.2, 3.0), "alpha2": (0.2, 0.8),
          "beta": (0.001, 4.0)}
"""Table II of Roth et al. (2021): lower and upper bounds of the BTDF parameters."""

KL_MARGIN = 0.0005
"""The ``beta`` solve keeps ``kL >= 0.003 + KL_MARGIN`` so that interpolating ``beta`` from the
solve grid to 1 nm cannot push ``kL`` below Table II's bound where a match is possible."""

ALBEDO_LIMIT = 0.99
"""The ``beta`` solve keeps the nadir directional albedo (either side) at or below this."""

BETA_NODES = np.array([0.001, 1.0, 2.0, 3.0, 4.0])
"""Values of ``beta`` at which the directional integrals are computed for the solve; the log of
each integral is interpolated in ``beta`` by the degree-4 polynomial through them (it is close
to linear: ``-d log S / d beta`` is a mean path factor ``1/cos`` between 1 and 1.5)."""

PROSPECT_ALPHA = 40.0
"""``prosail.run_prospect``'s incidence solid-angle parameter (degrees), its default."""

SPECIES = {
    "maple": {
        "species": "Acer platanoides (Norway maple)",
        "prospect": {"n": 1.35, "cab": 28.0, "car": 6.0, "cbrown": 0.0, "cw": 0.0090,
                     "cm": 0.0045, "ant": 0.3},
        "reasoning": "thinnest, matte, most transmissive leaf of the three (paper Secs. II-III): "
                     "lowest N, dry matter and water",
        # design of the BTDF's angular parameters (see design_spectra)
        "n_vis": 1.50, "n_nir": 1.64, "n_2500": 1.50, "n_chl": 0.04, "n_water": 0.12,
        "alpha_vis": 1.20, "alpha_min": 0.70, "alpha_swir": 1.30,
        "alpha2_vis": 0.50, "alpha2_nir": 0.40,
        "sf_nir": 0.12, "sf_670": 0.84, "sf_1940": 0.55,
        # BRDF lobes, spectrally flat (Bousquet et al. 2005): front = adaxial, back = abaxial
        "front": {"ks": 0.30, "n": 1.50, "alpha": 0.35},
        "back": {"ks": 0.20, "n": 1.45, "alpha": 0.50},
    },
    "sweetgum": {
        "species": "Liquidambar styraciflua (American sweetgum)",
        "prospect": {"n": 1.55, "cab": 25.0, "car": 5.5, "cbrown": 0.0, "cw": 0.0130,
                     "cm": 0.0060, "ant": 0.8},
        "reasoning": "thin, glossy and flexible; the strongest water absorption at 1550 nm "
                     "(paper Sec. III): intermediate N, highest water",
        "n_vis": 1.52, "n_nir": 1.66, "n_2500": 1.52, "n_chl": 0.05, "n_water": 0.12,
        "alpha_vis": 1.10, "alpha_min": 0.60, "alpha_swir": 1.80,
        "alpha2_vis": 0.55, "alpha2_nir": 0.45,
        "sf_nir": 0.20, "sf_670": 0.90, "sf_1940": 0.62,
        "front": {"ks": 0.35, "n": 1.50, "alpha": 0.20},
        "back": {"ks": 0.20, "n": 1.45, "alpha": 0.45},
    },
    "oak": {
        "species": "Quercus rubra (northern red oak)",
        "prospect": {"n": 1.85, "cab": 26.0, "car": 6.0, "cbrown": 0.0, "cw": 0.0110,
                     "cm": 0.0080, "ant": 0.5},
        "reasoning": "glossy, stiff, thickest cuticle, least transmissive (paper Secs. II-III): "
                     "highest N and dry matter",
        "n_vis": 1.54, "n_nir": 1.68, "n_2500": 1.54, "n_chl": 0.04, "n_water": 0.12,
        "alpha_vis": 1.20, "alpha_min": 0.70, "alpha_swir": 1.30,
        "alpha2_vis": 0.50, "alpha2_nir": 0.40,
        "sf_nir": 0.15, "sf_670": 0.84, "sf_1940": 0.55,
        "front": {"ks": 0.45, "n": 1.50, "alpha": 0.20},
        "back": {"ks": 0.25, "n": 1.45, "alpha": 0.50},
    },
}
"""Per species: the PROSPECT-D inputs and the design constants of the angular parameters.

The BTDF design constants (used by :func:`design_spectra`): ``n_vis`` (index in the visible),
``n_nir`` (NIR plateau), ``n_2500`` (end of the gradual SWIR drop), ``n_chl`` (bump at the red
chlorophyll band), ``n_water`` (spike at 1930 nm); ``alpha_vis`` (roughness in the visible),
``alpha_min`` (dip just before the NIR, ~740 nm), ``alpha_swir`` (value reached at 2500 nm);
``alpha2_vis``/``alpha2_nir``; target nadir specular fractions ``sf_nir`` (NIR plateau),
``sf_670`` (the red chlorophyll band), ``sf_1940`` (the water band). BRDF lobes: ``ks, n, alpha``
per side (flat over wavelength). Sweetgum: the most specular (paper Fig. 15) and the roughest
in the SWIR (Fig. 12), and a glossy front (small ``alpha``); oak: glossy front; maple: matte.
"""


# ----------------------------------------------------------------------------- design spectra

def _step(lam, centre, width):
    """Smooth step from 0 to 1 around ``centre`` (nm) over about ``2 width``."""
    return 0.5 * (1.0 + np.tanh((lam - centre) / width))


def _bump(lam, centre, width):
    """Gaussian bump of height 1 at ``centre`` (nm), standard deviation ``width``."""
    return np.exp(-0.5 * ((lam - centre) / width) ** 2)


def prospect(name, wavelengths=WAVELENGTHS):
    """PROSPECT-D hemispherical ``(reflectance, transmittance)`` of a species at ``wavelengths``
    (nm, on the 1-nm grid 400..2500), from the inputs in :data:`SPECIES`."""
    import prosail

    p = SPECIES[name]["prospect"]
    wl, r, t = prosail.run_prospect(p["n"], p["cab"], p["car"], p["cbrown"], p["cw"], p["cm"],
                                    ant=p["ant"], prospect_version="D", alpha=PROSPECT_ALPHA)
    idx = np.searchsorted(wl, wavelengths)
    if np.any(wl[idx] != wavelengths):
        raise ValueError("wavelengths must lie on PROSPECT's 1-nm grid 400..2500 nm")
    return np.asarray(r[idx], float), np.asarray(t[idx], float)


def design_spectra(name, wavelengths=WAVELENGTHS):
    """The designed angular BTDF parameters and target nadir specular fraction.

    Returns a dict of arrays over ``wavelengths`` (nm): ``n``, ``alpha``, ``alpha2`` and
    ``sf_target``. The shapes follow Roth et al. (2021) Sec. V:

    * ``n``: ``n_vis`` in the visible, a small bump at the red chlorophyll band (the paper: ``n``
      correlates slightly with absorption there), a rise to ``n_nir`` at the red edge, a gradual
      drop through the SWIR to ``n_2500``, and a spike at the 1930-nm water band. 1.5-1.8,
      "higher than expected" as the paper says.
    * ``alpha``: ``alpha_vis`` in the visible, a dip to ``alpha_min`` before the NIR (~740 nm),
      then rising through the NIR and SWIR to ``alpha_swir`` (sweetgum the most).
    * ``alpha2``: ``alpha2_vis`` in the visible, ``alpha2_nir`` from the red edge on.
    * ``sf_target``: the nadir specular fraction rises with the leaf's absorptance
      ``A = 1 - R - T`` (PROSPECT-D): diffuse, multiply scattered light is absorbed more than
      the single-pass directional part, which is why the paper's Fig. 15 peaks in the red
      chlorophyll band and (less) in the water bands. With ``a = (A - A_min) / (A_ref - A_min)``
      clipped to [0, 1]: ``sf_nir + (sf_670 - sf_nir) a_670^3`` below ~1000 nm and
      ``sf_nir + (sf_1940 - sf_nir) a_1940^2`` above, blended smoothly.
    """
    s = SPECIES[name]
    lam = np.asarray(wavelengths, float)
    n = (s["n_vis"] + s["n_chl"] * _bump(lam, 675.0, 25.0)
         + (s["n_nir"] - s["n_vis"]) * _step(lam, 715.0, 15.0)
         - (s["n_nir"] - s["n_2500"]) * np.clip((lam - 1300.0) / 1200.0, 0.0, 1.0) ** 1.5
         + s["n_water"] * _bump(lam, 1930.0, 45.0))
    rise = np.clip((lam - 760.0) / (2500.0 - 760.0), 0.0, 1.0)
    alpha = (s["alpha_vis"] - (s["alpha_vis"] - s["alpha_min"]) * _step(lam, 690.0, 18.0)
             + (s["alpha_swir"] - s["alpha_min"]) * rise ** 1.3)
    alpha2 = s["alpha2_vis"] + (s["alpha2_nir"] - s["alpha2_vis"]) * _step(lam, 715.0, 20.0)

    r_all, t_all = prospect(name, WAVELENGTHS)
    a_all = 1.0 - r_all - t_all
    a_min = a_all.min()
    a_670 = a_all[WAVELENGTHS == 670.0][0]
    a_1940 = a_all[WAVELENGTHS == 1940.0][0]
    r, t = prospect(name, lam)
    a = 1.0 - r - t
    a_vis = np.clip((a - a_min) / (a_670 - a_min), 0.0, 1.0)
    a_sw = np.clip((a - a_min) / (a_1940 - a_min), 0.0, 1.0)
    w = _step(lam, 1000.0, 40.0)
    sf = (s["sf_nir"] + (1.0 - w) * (s["sf_670"] - s["sf_nir"]) * a_vis ** 3
          + w * (s["sf_1940"] - s["sf_nir"]) * a_sw ** 2)
    return {"n": n, "alpha": alpha, "alpha2": alpha2, "sf_target": sf}


# ----------------------------------------------------------------------------- the solves

def _lobes(name, nb):
    """Front and back BRDF lobe parameters (flat), as arrays over ``nb`` bands."""
    s = SPECIES[name]
    return ({k: np.full(nb, float(v)) for k, v in s["front"].items()},
            {k: np.full(nb, float(v)) for k, v in s["back"].items()})


def solve_beta(name, wavelengths, log=print):
    """Solve ``beta`` per band (nm ``wavelengths``) for the target nadir specular fraction.

    For each band, the bihemispherical specular transmittance ``S(beta)`` (quadrature with 8
    incidence nodes) and the specular DHT ``D(theta, side; beta)`` at the Leaf check's incidence
    angles on both sides are computed at :data:`BETA_NODES` and their logs interpolated in
    ``beta``. On a fine ``beta`` grid, with ``kL(beta) = T_P - S(beta)``, the nadir specular
    fraction ``sf(beta) = D(0) / (D(0) + kL)`` (it decreases with ``beta``) and the directional
    albedo ``R_side(theta) + kL + D(theta, side)`` (``R_side = R_P - S_R + lobe reflectance``, the
    reflection of the energy-matched lobe), ``beta`` is the value whose ``sf`` is closest to the
    target among those with ``0.003 + KL_MARGIN <= kL <= 0.6`` and every albedo
    ``<= ALBEDO_LIMIT``. If none qualifies: among those with a valid ``kL`` the one of the
    smallest largest albedo, else ``beta = 4`` (the most absorbing). Returns ``(beta, design)``.
    """
    lam = np.asarray(wavelengths, float)
    d = design_spectra(name, lam)
    r_p, t_p = prospect(name, lam)
    front, back = _lobes(name, lam.size)
    angles = np.array(ALBEDO_CHECK_ANGLES)
    # directional reflectance of each side with kd = R_P - S_R: (angles, bands)
    refl = []
    for lobe in (front, back):
        lb = MicrofacetBRDF(0.0, lobe["ks"][0], lobe["n"][0], lobe["alpha"][0], check=False)
        refl.append(r_p[None, :] - lb.bihemispherical()[0] + lb.reflectance(angles)[:, None])
    refl = np.concatenate(refl)  # (2 * angles, bands): front then back
    log_s, log_d = [], []
    for b in BETA_NODES:
        t0 = time.time()
        m = DualMicrofacetBTDF(0.0, d["n"], d["alpha"], d["alpha2"], b, check=False)
        log_s.append(np.log(np.maximum(m.bihemispherical(nodes=8)[1], 1e-300)))
        dd = np.concatenate([m.dht(angles, "front"), m.dht(angles, "back")])
        log_d.append(np.log(np.maximum(dd, 1e-300)))
        log(f"  {name}: beta = {b:g} integrals for {lam.size} bands in {time.time() - t0:.0f} s")
    grid = np.linspace(BOUNDS["beta"][0], BOUNDS["beta"][1], 2000)
    P = np.polynomial.polynomial
    vand = P.polyvander(grid, BETA_NODES.size - 1)  # (grid, deg + 1)

    def interp(vals):  # vals: list over nodes of (...) arrays -> (grid, ...)
        v = np.array(vals)
        coef = P.polyfit(BETA_NODES, v.reshape(v.shape[0], -1), BETA_NODES.size - 1)
        return np.exp(vand @ coef).reshape((grid.size,) + v.shape[1:])

    S = interp(log_s)  # (grid, bands)
    D = interp(log_d)  # (grid, 2 * angles, bands)
    kl = t_p[None, :] - S
    d0 = D[:, 0, :]  # nadir, front
    sf = d0 / np.maximum(d0 + kl, 1e-300)
    amax = (refl[None, :, :] + kl[:, None, :] + D).max(axis=1)
    kl_ok = (kl >= BOUNDS["kL"][0] + KL_MARGIN) & (kl <= BOUNDS["kL"][1])
    ok = kl_ok & (amax <= ALBEDO_LIMIT)
    cost = np.where(ok, np.abs(sf - d["sf_target"][None, :]), np.inf)
    fallback = np.where(kl_ok, amax, np.inf)
    cost = np.where(ok.any(axis=0)[None, :], cost, fallback)
    beta = grid[np.argmin(cost, axis=0)]
    beta[~kl_ok.any(axis=0)] = BOUNDS["beta"][1]
    return beta, d


def build_species(name, solve_step=5.0, check=True, log=print, wavelengths=WAVELENGTHS):
    """Construct the parameter set of species ``name`` (an xarray.Dataset over ``wavelengths``).

    ``solve_step`` (nm): spacing of the ``beta`` solve (interpolated linearly to the output
    grid); the energy match (``kL``, ``kd``) and all diagnostics are computed at every output
    band. ``check=False`` skips constructing the checked :class:`~canopyrt.bsdf.Leaf`;
    ``wavelengths`` (nm, on the 1-nm grid, default 400..2500) thins the output grid. Both are for
    development only: the shipped files use the defaults.
    """
    lam = np.asarray(wavelengths, float)
    nb = lam.size
    r_p, t_p = prospect(name, lam)
    solve_lam = np.arange(lam[0], lam[-1] + 0.5, solve_step)
    if lam.size < 2 or np.median(np.diff(lam)) >= solve_step:  # development: thinned output
        solve_lam = lam
    elif solve_lam[-1] != lam[-1]:
        solve_lam = np.append(solve_lam, lam[-1])
    beta_c, _ = solve_beta(name, solve_lam, log=log)
    beta = np.interp(lam, solve_lam, beta_c)
    d = design_spectra(name, lam)
    front, back = _lobes(name, nb)

    # energy match: directional parts alone (kd = kL = 0), same quadrature as Leaf.bihemispherical
    t0 = time.time()
    btdf0 = DualMicrofacetBTDF(0.0, d["n"], d["alpha"], d["alpha2"], beta, check=False)
    f0 = MicrofacetBRDF(0.0, front["ks"], front["n"], front["alpha"], check=False)
    b0 = MicrofacetBRDF(0.0, back["ks"], back["n"], back["alpha"], check=False)
    s_rf, s_t = Leaf(f0, b0, btdf0, check=False).bihemispherical("front")
    # the back lobe alone: same result as the leaf's back-side reflection to ~1e-10, far cheaper
    s_rb = b0.bihemispherical()[0]
    log(f"  {name}: bihemispherical integrals of {nb} bands in {time.time() - t0:.0f} s")
    kl_need = t_p - s_t
    # beta interpolated from the solve grid can leave kL just below its bound next to the bands
    # where the match is impossible: raise beta there until kL reaches the bound (or beta = 4)
    edge = np.flatnonzero((kl_need < BOUNDS["kL"][0]) & (beta < BOUNDS["beta"][1]))
    if edge.size:
        beta[edge], s_rf[edge], s_t[edge] = _raise_beta(
            d, front, back, beta[edge], t_p[edge], edge)
        kl_need = t_p - s_t
        log(f"  {name}: beta raised at {edge.size} bands next to the unmatched ones")
    kl = np.clip(kl_need, *BOUNDS["kL"])
    matched = (kl_need >= BOUNDS["kL"][0]) & (kl_need <= BOUNDS["kL"][1])
    front["kd"] = np.clip(r_p - s_rf, 0.0, 1.0)
    back["kd"] = np.clip(r_p - s_rb, 0.0, 1.0)
    matched &= (r_p - s_rf >= 0.0) & (r_p - s_rb >= 0.0)
    excess = kl + s_t - t_p

    btdf = DualMicrofacetBTDF(kl, d["n"], d["alpha"], d["alpha2"], beta, check=False)
    fr = MicrofacetBRDF(front["kd"], front["ks"], front["n"], front["alpha"], check=False)
    bk = MicrofacetBRDF(back["kd"], back["ks"], back["n"], back["alpha"], check=False)
    t0 = time.time()
    leaf = Leaf(fr, bk, btdf, check=False)
    angles = np.array(ALBEDO_CHECK_ANGLES)
    amax = np.maximum(leaf.albedo(angles, "front").max(axis=0), leaf.albedo(angles, "back").max(axis=0))
    sf0 = btdf.specular_fraction(0.0)
    log(f"  {name}: albedo diagnostics in {time.time() - t0:.0f} s; max albedo {amax.max():.4f} "
        f"at {lam[np.argmax(amax)]:.0f} nm; unmatched bands: {int((~matched).sum())} "
        f"({_ranges(lam[~matched])})")
    if check:
        t0 = time.time()
        Leaf(fr, bk, btdf)  # raises ValueError naming the band if any albedo exceeds 1
        log(f"  {name}: Leaf albedo check passed for all {nb} bands in {time.time() - t0:.0f} s")

    return _dataset(name, lam, front, back, btdf, r_p, t_p, matched, excess, d["sf_target"],
                    sf0, amax, solve_step)


def _bare_integrals(d, front, back, beta, idx):
    """Bihemispherical front reflectance and transmittance of the directional parts alone
    (``kd = kL = 0``) at the bands ``idx``, for the given ``beta`` there."""
    btdf0 = DualMicrofacetBTDF(0.0, d["n"][idx], d["alpha"][idx], d["alpha2"][idx], beta, check=False)
    f0 = MicrofacetBRDF(0.0, front["ks"][idx], front["n"][idx], front["alpha"][idx], check=False)
    b0 = MicrofacetBRDF(0.0, back["ks"][idx], back["n"][idx], back["alpha"][idx], check=False)
    return Leaf(f0, b0, btdf0, check=False).bihemispherical("front")


def _raise_beta(d, front, back, beta, t_p, idx, iterations=30):
    """Smallest ``beta`` in [``beta``, 4] per band with ``T_P - S_T(beta) >= 0.003`` (kL at
    its bound), by bisection (``S_T`` decreases with ``beta``); 4 where even that is too little.
    Returns ``(beta, S_R front, S_T)`` at the bands ``idx``."""
    target = BOUNDS["kL"][0] + 2e-7
    lo, hi = beta.copy(), np.full_like(beta, BOUNDS["beta"][1])
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        _, s_t = _bare_integrals(d, front, back, mid, idx)
        enough = t_p - s_t >= target
        hi = np.where(enough, mid, hi)
        lo = np.where(enough, lo, mid)
    s_r, s_t = _bare_integrals(d, front, back, hi, idx)
    return hi, s_r, s_t


def _ranges(x):
    """Compact text of a sorted set of integers (nm), e.g. '400-452, 690'."""
    x = np.asarray(x, int)
    if x.size == 0:
        return "none"
    out, start, prev = [], x[0], x[0]
    for v in x[1:]:
        if v != prev + 1:
            out.append(f"{start}-{prev}" if prev > start else f"{start}")
            start = v
        prev = v
    out.append(f"{start}-{prev}" if prev > start else f"{start}")
    return ", ".join(out)


# ----------------------------------------------------------------------------- output

VARIABLE_ATTRS = {
    "front_kd": ("1", "front (adaxial) BRDF Lambertian reflectance kd"),
    "front_ks": ("1", "front (adaxial) BRDF specular scale ks"),
    "front_n": ("1", "front (adaxial) BRDF surface refractive index"),
    "front_alpha": ("1", "front (adaxial) BRDF GGX roughness"),
    "back_kd": ("1", "back (abaxial) BRDF Lambertian reflectance kd"),
    "back_ks": ("1", "back (abaxial) BRDF specular scale ks"),
    "back_n": ("1", "back (abaxial) BRDF surface refractive index"),
    "back_alpha": ("1", "back (abaxial) BRDF GGX roughness"),
    "kL": ("1", "BTDF Lambertian transmittance coefficient kL"),
    "n": ("1", "BTDF refractive index n"),
    "alpha": ("1", "BTDF GGX roughness alpha"),
    "alpha2": ("1", "BTDF weight of the front-rough slab alpha2"),
    "beta": ("1", "BTDF optical depth beta"),
    "target_reflectance": ("1", "PROSPECT-D hemispherical reflectance (energy-match target)"),
    "target_transmittance": ("1", "PROSPECT-D hemispherical transmittance (energy-match target)"),
    "energy_matched": ("1", "1 where the leaf's bihemispherical R and T equal the targets, "
                            "0 where Table II bounds prevented it"),
    "transmittance_excess": ("1", "leaf bihemispherical transmittance minus the target"),
    "specular_fraction_target": ("1", "designed nadir specular fraction (paper eq. 32)"),
    "specular_fraction_nadir": ("1", "nadir specular fraction of the shipped BTDF (eq. 32)"),
    "albedo_max": ("1", "largest directional albedo over the Leaf check angles, both sides"),
}
"""Units and long names of the stored variables."""

def _dataset(name, lam, front, back, btdf, r_p, t_p, matched, excess, sf_t, sf0, amax,
             solve_step):
    import prosail

    s = SPECIES[name]
    data = {f"front_{k}": front[k] for k in ("kd", "ks", "n", "alpha")}
    data.update({f"back_{k}": back[k] for k in ("kd", "ks", "n", "alpha")})
    data.update({"kL": btdf.kL, "n": btdf.n, "alpha": btdf.alpha, "alpha2": btdf.alpha2,
                 "beta": btdf.beta, "target_reflectance": r_p, "target_transmittance": t_p,
                 "energy_matched": matched.astype(np.int8), "transmittance_excess": excess,
                 "specular_fraction_target": sf_t, "specular_fraction_nadir": sf0,
                 "albedo_max": amax})
    ds = xr.Dataset({k: ("wavelength", np.asarray(v)) for k, v in data.items()},
                    coords={"wavelength": ("wavelength", lam, {"units": "nm",
                                                               "long_name": "wavelength"})})
    for k, (units, long_name) in VARIABLE_ATTRS.items():
        ds[k].attrs.update(units=units, long_name=long_name)
    p = s["prospect"]
    unmatched = _ranges(lam[matched == 0])
    ds.attrs.update({
        "name": name,
        "species": s["species"],
        "surrogate": 1,
        "title": f"canopyrt shipped leaf parameter set: {s['species']} (surrogate)",
        "description": (
            "SURROGATE, not a fit of measurements. Hemispherical reflectance and transmittance "
            "from PROSPECT-D with the inputs below; angular BTDF parameters designed inside Roth "
            "et al. (2021) Table II bounds after the trends of their Sec. V; spectrally flat GGX "
            "BRDF lobes (Bousquet et al. 2005). kL and kd are solved per wavelength so that the "
            "leaf's bihemispherical transmittance and reflectance (both sides) equal PROSPECT-D's."),
        "prospect_model": "PROSPECT-D (Feret et al. 2017) via prosail.run_prospect",
        "prospect_package_version": getattr(prosail, "__version__", "unknown"),
        "prospect_N": p["n"], "prospect_cab": p["cab"], "prospect_car": p["car"],
        "prospect_cbrown": p["cbrown"], "prospect_cw": p["cw"], "prospect_cm": p["cm"],
        "prospect_ant": p["ant"], "prospect_alpha": PROSPECT_ALPHA,
        "prospect_units": "N 1; cab, car, ant ug/cm2; cbrown 1; cw g/cm2 (cm); cm g/cm2; "
                          "alpha deg",
        "prospect_inputs_reasoning": s["reasoning"] + "; chlorophyll at the low end of sunlit "
                                     "leaves so that a 670-nm specular fraction >= 0.8 fits "
                                     "Table II bounds (see canopyrt/leaves/build.py)",
        "method": (
            "1) PROSPECT-D R_P, T_P. 2) designed n, alpha, alpha2 and target nadir specular "
            "fraction sf (rising with PROSPECT absorptance; peaks at 670 nm and, smaller, in the "
            "water bands). 3) beta solved on a "
            f"{solve_step:g}-nm grid (interpolated to 1 nm) for the target sf, keeping "
            f"kL >= {BOUNDS['kL'][0] + KL_MARGIN:g} and the directional albedo at the Leaf "
            f"check's incidence angles, both sides, <= {ALBEDO_LIMIT}; beta = 4 where kL would "
            "fall below 0.003 (raised by bisection at the edge bands). "
            "4) kL = T_P - S_T and kd = R_P - S_R per 1-nm band, S the bihemispherical "
            "integrals of the directional parts (canopyrt.bsdf.Leaf.bihemispherical), clipped "
            "to kL in [0.003, 0.6], kd >= 0. 5) canopyrt.bsdf.Leaf albedo check passed at every "
            "band."),
        "angular_design": "; ".join(
            f"{k}={s[k]}" for k in ("n_vis", "n_nir", "n_2500", "n_chl", "n_water", "alpha_vis",
                                    "alpha_min", "alpha_swir", "alpha2_vis", "alpha2_nir",
                                    "sf_nir", "sf_670", "sf_1940")),
        "brdf_front": f"ks={s['front']['ks']} n={s['front']['n']} alpha={s['front']['alpha']}",
        "brdf_back": f"ks={s['back']['ks']} n={s['back']['n']} alpha={s['back']['alpha']}",
        "table_ii_bounds": "kL [0.003, 0.6], n [1, 2.5], alpha [0.2, 3], alpha2 [0.2, 0.8], "
                           "beta [0.001, 4]",
        "energy_unmatched_nm": unmatched,
        "how_to_replace": (
            "Fit goniometer measurements: canopyrt fit bctf.csv --model btdf -o btdf.nc and "
            "canopyrt fit bcrf_front.csv --model brdf (and the abaxial side) or "
            "canopyrt.fit.fit_btdf / fit_brdf; resample to 400-2500 nm at 1 nm; store the BTDF "
            "as kL, n, alpha, alpha2, beta and the BRDF as front_kd, front_ks, front_n, "
            "front_alpha, back_kd, back_ks, back_n, back_alpha; set surrogate=0 and the data "
            "source; make sure canopyrt.bsdf.Leaf accepts every band; save as "
            "canopyrt/leaves/data/<name>.nc with engine='h5netcdf'."),
        "references": (
            "Roth et al. 2021, IEEE TGRS, doi:10.1109/TGRS.2021.3052877; Feret et al. 2017, "
            "Remote Sens. Environ. 193:204 (PROSPECT-D); Bousquet et al. 2005, Remote Sens. "
            "Environ. 98:201 (leaf BRDF)"),
        "canopyrt_version": __version__,
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "built_by": "python3 -m canopyrt.leaves.build",
    })
    return ds


def write(ds, path):
    """Write a parameter set as compressed float32 NetCDF (h5netcdf); returns ``path``."""
    enc = {}
    for k, v in ds.data_vars.items():
        e = {"zlib": True, "complevel": 4}
        if v.dtype.kind == "f":
            e["dtype"] = "float32"
        enc[k] = e
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    ds.to_netcdf(path, engine="h5netcdf", encoding=enc)
    return path


def main(argv=None):
    """Command line: build the sets (all species by default) into ``canopyrt/leaves/data``."""
    ap = argparse.ArgumentParser(prog="python3 -m canopyrt.leaves.build",
                                 description="Build the shipped surrogate leaf parameter sets.")
    ap.add_argument("names", nargs="*", metavar="NAME",
                    help=f"species to build, of {', '.join(SPECIES)} (default: all)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "data"),
                    help="output directory")
    ap.add_argument("--solve-step", type=float, default=5.0,
                    help="wavelength step (nm) of the beta solve")
    ap.add_argument("--no-check", action="store_true",
                    help="skip the final Leaf albedo check (development only)")
    args = ap.parse_args(argv)
    unknown = [n for n in args.names if n not in SPECIES]
    if unknown:
        ap.error(f"unknown species {', '.join(unknown)}: choose from {', '.join(SPECIES)}")
    args.names = args.names or list(SPECIES)
    for name in args.names:
        t0 = time.time()
        print(f"building {name} ...", flush=True)
        ds = build_species(name, args.solve_step, check=not args.no_check,
                           log=lambda m: print(m, flush=True))
        path = write(ds, os.path.join(args.out, f"{name}.nc"))
        print(f"wrote {path} ({os.path.getsize(path) / 1024:.0f} kB) in {time.time() - t0:.0f} s",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
