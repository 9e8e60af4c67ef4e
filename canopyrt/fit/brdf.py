"""Fitting the Lambertian + GGX leaf BRDF to goniometer reflectance factors (BCRF)."""

from __future__ import annotations

import xarray as xr

from .engine import BRDF, BRDF_ANISO, BRDF_ANISO_EXT, BRDF_EXT, fit_spectra

DEFAULT_INIT = dict(BRDF.init)
"""Initial values: kd 0.05, ks 0.3, n 1.5, alpha 0.3."""
DEFAULT_BOUNDS = {p: (BRDF.lower[p], BRDF.upper[p]) for p in BRDF.params}
"""Bounds: kd [0, 0.6], ks [0, 1], n [1, 10], alpha [0.02, 1].

Chosen for leaves: kd is a leaf's diffuse reflectance (below ~0.6 at any wavelength), ks a
scale of the Fresnel-weighted lobe (0..1), n the surface's index for the Fresnel term (up to
the bsdf library's own limit, 10: with ``ks`` held at 1 it is the lobe's size, see :data:`HELD`), alpha the
GGX roughness (0.02: nearly a mirror, where the 15-deg view grid can no longer resolve the lobe;
1: nearly diffuse). The starting point is a dark, moderately glossy leaf in the visible.
"""
HELD = dict(BRDF.held)
"""Held unless freed: ``ks = 1``. Measurements with one source zenith per leaf cannot tell ``ks``
from ``n`` (both set the lobe's size; ``n`` adds only the Fresnel factor's slow change across
the views), so the fit holds the scale at 1 and lets ``n`` alone set the size, the form of
Bousquet et al. (2005) and PROSPECULAR (Li et al. 2023). On 30 measured leaves of the PROSPECULAR
hemispherical set this fits as well as ``ks`` and ``n`` both free (in the principal plane, whose
few views cannot separate them, both free fit closer but sit on a bound at 31 % of the
wavelengths against 4 %) and better than ``n`` held at 1.5, whose ``ks <= 1`` caps the lobe
(``experiments/real_leaf_fits/``); ``n`` is then an effective index (up to 10 is allowed, a
normal-incidence Fresnel reflectance of 0.67: the surface's hairs and waxes reflect more than a
smooth cuticle). On those leaves an upper bound of 5 held ``n`` on it at 5 % of the wavelengths
(four leaves' near-infrared spectra); with 10, at 1 %. ``free=("ks",)`` fits the scale too.
"""


def fit_brdf(measurements, wavelengths=None, sample=None, init=None, bounds=None,
             stability=True, stability_threshold=0.1, smooth_nm=0, remove_outliers=False,
             workers=None, progress=True, fixed=None, tie=None, tie_by="sample",
             tie_smooth_nm=None, tilt=False, free=None, exclude_near_source=0.0,
             anisotropic=False, extended=False, fold=False) -> xr.Dataset:
    """Fit :class:`~canopyrt.bsdf.MicrofacetBRDF` ``(kd, ks, n, alpha)`` per wavelength, ``ks`` held
    at 1 unless freed (:data:`HELD`; ``free=("ks",)``, or ``tie``/``fixed`` naming it).

    The model value of a view is the BCRF ``pi * f_R(wi, wo)`` (dimensionless) with the
    observer on the source's side (``wo.z > 0``, mirror direction at ``phi_o = 180``). Arguments,
    processing and the returned dataset (fit-result dataset, parameters ``kd, ks, n, alpha``) are those
    of :func:`canopyrt.fit.fit_btdf`, with the defaults :data:`DEFAULT_INIT` and
    :data:`DEFAULT_BOUNDS`; the stability procedure watches ``n`` here too. Measurements must
    hold ``bcrf`` (reflectance factors).

    ``exclude_near_source`` (degrees, default 0: none) leaves out the views within that angle of
    the source's direction, where the goniometer shades what it measures (the detector's and the
    arm's shadow on the spot seen); 15 suits a goniometer like the PROSPECULAR one. The result's
    ``views_excluded`` counts them, its ``exclude_near_source_deg`` attribute gives the angle.

    ``anisotropic=True`` fits the anisotropic lobe (:data:`canopyrt.fit.engine.BRDF_ANISO`):
    ``alpha`` is then the roughness along the principal plane (the goniometer's ``x`` axis,
    ``phi_o = 0/180``) and ``alpha_y`` the one across it, as
    ``MicrofacetBRDF(kd, ks, n, alpha, alpha_y=...)`` takes them; the leaf's axis (its midrib, or
    a fold) must lie in the principal plane or across it. Curved and folded leaves spread their
    glint more across the fold: on 30 measured leaves (``experiments/real_leaf_fits/``) this
    lowered the median NRMSE by a sixth over the hemisphere. Bounds and start of ``alpha_y`` are
    those of ``alpha``. In the principal plane ``alpha_y`` only scales the lobe (the
    distribution's normalisation), as ``n`` does: a principal-plane set alone cannot separate
    them, and the identifiability warning says so.

    ``extended=True`` adds the parameters of the extended leaf BRDF
    (``MicrofacetBRDF(..., sigma, alpha_b, w_b, masking)``): Oren and Nayar's roughness ``sigma``
    of the diffuse base (0..1.5 rad), a second, isotropic lobe of roughness ``alpha_b`` holding the
    share ``w_b`` of the specular term, and the lobes' masking roughness ``masking`` as a multiple
    of their own (1..1000; a tie searches it on its logarithm, and judges its bounds there). They
    are held at their neutral values (0, moot, 0, 1: the plain model) unless ``free``, ``tie`` or
    ``fixed`` names them. A surface's roughness is the
    same at every wavelength and one wavelength's views determine it only weakly, so tie it:
    ``fit_brdf(..., extended=True, tie="sigma")`` gives each leaf one ``sigma``: on 30 measured
    leaves over the hemisphere, with ``anisotropic=True, tilt=True, exclude_near_source=15``, it
    lowered the median NRMSE from 0.030 to 0.027 with 98 % of the wavelengths usable
    (``experiments/real_leaf_fits/``). A second lobe with its roughness tied too
    (``tie=("sigma", "alpha_b"), free=("w_b",)``) fits closer still (0.024) but leaves its share
    on 0 at about 15 % of the wavelengths.
    ``tie=("sigma", "masking")`` gives each leaf one rough base and one masking, found jointly:
    structures coarser than the glinting facets (hairs, the epidermal cells' relief) hide the
    glint toward grazing views, where the plain lobe's ``1 / (cos_i cos_o)`` makes it rise. On 30
    measured leaves of the PROSPECULAR principal plane (no tilt, ``exclude_near_source=15``) it
    lowered the median NRMSE from 0.027 (``sigma`` alone) to 0.013 with 96 % of the wavelengths
    usable, in 104 s for the 30 leaves x 2,101 wavelengths on 2 cores.

    ``fold=True`` fits each sample's fold too (:mod:`canopyrt.fit.fold`): the leaf as two flat
    halves leaning apart across its midrib, each seen by the detector in proportion to the area it
    shows, one fold per sample found from many wavelengths after the tilt (``tilt=True``; a level
    mean normal without it). Variables ``fold`` (each half's lean from the mean normal) and
    ``fold_azimuth`` (the fold line's azimuth, 0-180, counted like ``phi_o``), degrees, with their
    standard errors; the parameters are then those of either half. Only views off the principal
    plane identify a fold.
    """
    if extended:
        spec = BRDF_ANISO_EXT if anisotropic else BRDF_EXT
    else:
        spec = BRDF_ANISO if anisotropic else BRDF
    return fit_spectra(spec, measurements, wavelengths=wavelengths, sample=sample, init=init,
                       bounds=bounds, stability=stability,
                       stability_threshold=stability_threshold, smooth_nm=smooth_nm,
                       remove_outliers=remove_outliers, workers=workers, progress=progress, fixed=fixed,
                       tie=tie, tie_by=tie_by, tie_smooth_nm=tie_smooth_nm, tilt=tilt, free=free,
                       exclude_near_source=exclude_near_source, fold=fold)
