"""Fitting the dual-microfacet leaf BTDF to goniometer transmittance factors (BCTF)."""

from __future__ import annotations

import xarray as xr

from .engine import BTDF, fit_spectra

DEFAULT_INIT = dict(BTDF.init)
"""Initial values, Roth et al. (2021) Table II: kL 0.3, n 1.5, alpha 1, alpha2 0.4, beta 1."""
DEFAULT_BOUNDS = {p: (BTDF.lower[p], BTDF.upper[p]) for p in BTDF.params}
"""Bounds, Table II: kL [0.003, 0.6], n [1, 2.5], alpha [0.2, 3], alpha2 [0.2, 0.8],
beta [0.001, 4]."""


def fit_btdf(measurements, wavelengths=None, sample=None, init=None, bounds=None,
             stability=True, stability_threshold=0.1, smooth_nm=0, remove_outliers=False,
             workers=None, progress=True, fixed=None, tie=None, tie_by="sample",
             tie_smooth_nm=None, tilt=False, free=None) -> xr.Dataset:
    """Fit :class:`~canopyrt.bsdf.DualMicrofacetBTDF` ``(kL, n, alpha, alpha2, beta)`` per wavelength.

    The model value of a view is the BCTF ``pi * f_T(wi, wo)`` (dimensionless); all source and
    view angles of a sample are fitted together per wavelength (Roth et al. 2021, eq. 31) with
    lmfit's Levenberg-Marquardt (``leastsq``). Details of every step (smoothing, outliers, the
    stability procedure, the success flag, parallel chunks): :mod:`canopyrt.fit.engine`.

    Parameters
    ----------
    measurements
        A path to a ``.csv`` (long layout of :mod:`canopyrt.fit.measurements`) or ``.nc`` file,
        a :class:`pandas.DataFrame` with those columns, or a measurement dataset
        (``bctf`` over ``(view, wavelength)``, per-view ``sample, theta_i, theta_o, phi_o`` in
        degrees, ``wavelength`` in nm), e.g. from :func:`canopyrt.fit.synthetic_goniometer`.
        A dataset already in that format is used as is; anything else goes through
        :func:`canopyrt.fit.read_measurements` (with its checks and warnings).
    wavelengths
        ``None`` (every measured wavelength), a ``(lo, hi)`` tuple (nm, inclusive), or a list of
        measured wavelengths (nm).
    sample
        ``None``: every sample in the data (one sample: a plain result; several: a leading
        ``sample`` dimension); a name: that sample only; a list of names: those, with a
        ``sample`` dimension.
    init, bounds
        Overrides of :data:`DEFAULT_INIT` and :data:`DEFAULT_BOUNDS` (Table II), e.g.
        ``init={"n": 1.4}``, ``bounds={"beta": (0.001, 6)}``; other parameters keep the defaults.
    fixed
        Parameters held at a value at every wavelength instead of fitted, e.g. ``{"n": 1.5}``
        (within the bounds); their standard error is 0.
    tie, tie_by
        A parameter given one value for every wavelength (e.g. ``tie="n"``), the one that fits
        the whole spectrum best (:mod:`canopyrt.fit.tie`: a profile fit over 64 wavelengths,
        then the spectrum fitted with it held), per sample (``tie_by="sample"``), per species
        (``"species"``: a per-view ``species`` coordinate) or for all samples together
        (``"all"``); attributes ``tied_<name>``, ``tied_<name>_stderr`` and ``tie_group``.
        Several names (``tie=("sigma", "alpha_b")``) are tied together, found jointly (a
        Gauss-Newton search on the profile over 24 wavelengths, from the best point of a coarse
        grid; standard errors from its Gauss-Newton Hessian).
        With ``tie_smooth_nm`` (nm) the parameter is a smooth spectrum instead: each sample's free
        fit at its usable wavelengths, averaged over that width, interpolated between, then held
        while the others are fitted again.
    free
        Names of parameters the model holds by default that are to be fitted (the BRDF holds
        ``ks = 1``: :data:`canopyrt.fit.brdf.HELD`); the BTDF holds none.
    tilt
        Fit each sample's tilt too (:mod:`canopyrt.fit.tilt`): the leaf's mean normal leaning from
        the goniometer's axis, the same at every wavelength, found from 16 wavelengths together
        before the spectrum is fitted in the leaf's own frame. Variables ``tilt`` and
        ``tilt_azimuth`` (degrees, azimuth counted like ``phi_o`` from the source) with their
        ``*_stderr``. For leaves that were not level in the holder: a specular peak short of or
        beyond the mirror zenith, views at ``phi_o`` and ``360 - phi_o`` that differ.
    stability, stability_threshold
        The paper's multi-regression stability procedure (restart from the midpoint with the
        previous wavelength's parameters when ``|delta n| > stability_threshold``, at most 3
        times; the last restart is kept). The threshold is in units of ``n`` (default 0.1).
    smooth_nm
        Width (nm) of the moving average along wavelength applied to each view before fitting;
        the paper used 10. 0 = none.
    remove_outliers
        Drop, per wavelength and source angle, views below ``Q1 - 1.5 IQR`` (the paper's rule).
    workers
        Processes; ``None`` = one per core (at most one per 24 wavelengths); 1 = in-process.
        Each worker fits a contiguous chunk of wavelengths in order.
    progress
        Show a tqdm progress bar over wavelengths.

    Returns
    -------
    xarray.Dataset
        Format (2): over ``wavelength`` (nm) the parameters ``kL, n, alpha, alpha2, beta``
        (dimensionless; ``n`` relative to air) and their ``*_stderr``, ``correlation``
        (wavelength, param, param2), ``nrmse`` and ``nrmse_by_source`` (wavelength, theta_i),
        ``success`` (converged), ``at_bound`` (a fitted parameter on a bound), ``restarts``,
        ``nfev``; attributes with the model, bounds, initial values, fixed values
        (``fixed_<name>``) and processing options. Failed fits are flagged ``success=False``,
        never raised.

    Notes
    -----
    Local minima. The specular term is the geometric mean of the two slab BTDFs, so it vanishes
    wherever one slab cannot connect ``wi`` and ``wo``: refraction out of the leaf deviates a ray
    by at most ``90 deg - asin(1/n)``, so e.g. for nadir incidence the 60-deg views see specular
    light only for ``n >= 2`` (45-deg views for ``n >= sqrt 2``), switching on as
    ``~ sqrt(n - 2)``. ``X^2(n)`` then has cusps, and for rough, attenuating leaves whose ``n``
    lies just above such a threshold a fit from ``n = 1.5`` can stop just below it (in this
    project's checks: 6 of 300 parameter sets drawn uniformly inside Table II, all with ``n``
    just above sqrt 2 or 2 and ``alpha > 1.4``, e.g. 5 of the 32 sets with ``2 < n < 2.2`` and
    ``alpha > 1.4``; such a fit still reports success). A start above the
    threshold (``init={"n": 2.2}``) recovers them; the stability procedure reduces the resulting
    jumps of ``n`` between neighbouring wavelengths.

    Example
    -------
    >>> params = fit_btdf("measurements.csv")            # doctest: +SKIP
    >>> params["n"].sel(wavelength=550.0); params["nrmse"]  # doctest: +SKIP
    """
    return fit_spectra(BTDF, measurements, wavelengths=wavelengths, sample=sample, init=init,
                       bounds=bounds, stability=stability,
                       stability_threshold=stability_threshold, smooth_nm=smooth_nm,
                       remove_outliers=remove_outliers, workers=workers, progress=progress, fixed=fixed,
                       tie=tie, tie_by=tie_by, tie_smooth_nm=tie_smooth_nm, tilt=tilt, free=free)
