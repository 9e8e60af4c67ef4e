"""Shipped leaf parameter sets: Norway maple, American sweetgum, northern red oak.

::

    from canopyrt.leaves import available, leaf_parameters, load_leaf
    available()                                   # ['maple', 'sweetgum', 'oak']
    ds = leaf_parameters("oak")                   # xarray.Dataset, 400..2500 nm at 1 nm
    ds = leaf_parameters("oak", [550.0, 865.5])   # interpolated to these wavelengths (nm)
    leaf = load_leaf("maple", [450, 550, 650])    # canopyrt.bsdf.Leaf with 3 bands

Each set holds, per wavelength, a BRDF lobe per side (:class:`canopyrt.bsdf.MicrofacetBRDF`:
``front_kd, front_ks, front_n, front_alpha`` for the adaxial ``+z`` side, ``back_*`` for the
abaxial side) and the dual-microfacet BTDF of Roth et al. (2021)
(:class:`canopyrt.bsdf.DualMicrofacetBTDF`: ``kL, n, alpha, alpha2, beta``).

**The shipped sets are surrogates, not fits of measurements** (attribute ``surrogate = 1``): the
published goniometer data were not available. Their hemispherical reflectance and transmittance
are PROSPECT-D's for species-typical inputs and their angular parameters follow the trends
Roth et al. report; :mod:`canopyrt.leaves.build` documents the construction and regenerates the
files, and says how to replace them with fits of real measurements
(``canopyrt fit`` / :func:`canopyrt.fit.fit_btdf`, saved with the same variable names).
"""

from __future__ import annotations

import os

import numpy as np
import xarray as xr

__all__ = ["available", "leaf_parameters", "load_leaf", "PARAMETERS", "OPTIONAL", "side_brdf", "DATA_DIR"]

DATA_DIR = os.path.join(os.path.dirname(__file__), "data")
"""Directory of the shipped ``<name>.nc`` files."""

_NAMES = ("maple", "sweetgum", "oak")

PARAMETERS = ("front_kd", "front_ks", "front_n", "front_alpha", "back_kd", "back_ks", "back_n",
              "back_alpha", "kL", "n", "alpha", "alpha2", "beta")
"""The model parameters every set holds (all dimensionless, over ``wavelength`` in nm)."""
EXTENSION = ("alpha_y", "sigma", "alpha_b", "w_b", "masking")
"""A side's optional BRDF parameters (:class:`canopyrt.bsdf.MicrofacetBRDF`) and what their
absence means: ``alpha_y``, the GGX roughness across the leaf's midrib (its ``alpha`` is then the
roughness along it; absent: isotropic, ``alpha_y = alpha``); ``sigma``, Oren and Nayar's
roughness of the diffuse base (absent: 0, Lambertian); ``alpha_b`` and ``w_b``, the second
lobe's roughness and share of the specular term (absent: no second lobe); ``masking``, the lobes'
masking roughness as a multiple of their own (absent: 1, the lobe's own surface)."""
OPTIONAL = tuple(f"{side}_{k}" for side in ("front", "back") for k in EXTENSION)
"""Parameters a set may hold beyond :data:`PARAMETERS` (see :data:`EXTENSION`)."""


def side_brdf(p, side: str):
    """The :class:`canopyrt.bsdf.MicrofacetBRDF` of ``side`` (``"front"`` or ``"back"``) of a
    parameter mapping ``p`` (name -> value or per-band array), unchecked (the leaf's own check
    covers it)."""
    from ..bsdf import MicrofacetBRDF

    def opt(k, default):
        return p[f"{side}_{k}"] if f"{side}_{k}" in p else default

    w_b = opt("w_b", 0.0)
    return MicrofacetBRDF(p[f"{side}_kd"], p[f"{side}_ks"], p[f"{side}_n"], p[f"{side}_alpha"],
                          alpha_y=opt("alpha_y", None), sigma=opt("sigma", 0.0),
                          alpha_b=opt("alpha_b", None), w_b=w_b, masking=opt("masking", 1.0),
                          check=False)

_cache: dict[str, xr.Dataset] = {}


def available() -> list[str]:
    """Names of the shipped parameter sets: ``['maple', 'sweetgum', 'oak']``."""
    return [n for n in _NAMES if os.path.exists(os.path.join(DATA_DIR, f"{n}.nc"))]


def _load(name: str) -> xr.Dataset:
    if not isinstance(name, str) or name.lower() not in _NAMES:
        raise ValueError(f"unknown leaf parameter set {name!r}: available are "
                         f"{', '.join(repr(n) for n in _NAMES)}")
    name = name.lower()
    if name not in _cache:
        path = os.path.join(DATA_DIR, f"{name}.nc")
        if not os.path.exists(path):
            raise FileNotFoundError(
                f"{path} is missing: regenerate the shipped sets with "
                "'python3 -m canopyrt.leaves.build'")
        with xr.open_dataset(path, engine="h5netcdf") as f:
            ds = f.load()
        # stored as float32 to keep the files small: compute in float64
        for k in list(ds.data_vars):
            if ds[k].dtype.kind == "f":
                ds[k] = ds[k].astype(np.float64)
        ds = ds.assign_coords(wavelength=ds["wavelength"].astype(np.float64))
        _cache[name] = ds
    return _cache[name]


def leaf_parameters(name: str, wavelengths=None) -> xr.Dataset:
    """The parameter set ``name`` as an :class:`xarray.Dataset` over ``wavelength`` (nm).

    ``wavelengths=None``: the stored grid, 400..2500 nm at 1 nm. Otherwise a scalar or 1-D
    sequence of wavelengths in nm within [400, 2500]; the parameters are interpolated linearly
    (the integer flag ``energy_matched`` is 1 only where both neighbouring stored bands have it).
    Values are float64; attributes carry the provenance (``surrogate``, PROSPECT inputs, method).
    """
    ds = _load(name)
    if wavelengths is None:
        return ds.copy(deep=True)
    lam = np.asarray(wavelengths, dtype=np.float64)
    scalar = lam.ndim == 0
    lam = np.atleast_1d(lam)
    if lam.ndim != 1 or lam.size == 0:
        raise ValueError(f"wavelengths must be a scalar or a 1-D sequence in nm, got shape "
                         f"{np.shape(wavelengths)}")
    grid = ds["wavelength"].values
    lo, hi = float(grid[0]), float(grid[-1])
    bad = ~np.isfinite(lam) | (lam < lo) | (lam > hi)
    if np.any(bad):
        raise ValueError(f"wavelength {lam[bad][0]!r} nm is outside the range of the '{name}' "
                         f"set, {lo:g}-{hi:g} nm: give wavelengths in nm within it")
    out = {}
    for k, v in ds.data_vars.items():
        if v.dims != ("wavelength",):
            continue
        y = v.values
        if v.dtype.kind in "iub":
            i = np.clip(np.searchsorted(grid, lam, side="right") - 1, 0, grid.size - 1)
            j = np.clip(np.searchsorted(grid, lam, side="left"), 0, grid.size - 1)
            val = np.minimum(y[i], y[j]).astype(v.dtype)
        else:
            val = np.interp(lam, grid, y)
        out[k] = xr.Variable("wavelength", val, v.attrs)
    res = xr.Dataset(out, coords={"wavelength": ("wavelength", lam, ds["wavelength"].attrs)},
                     attrs=dict(ds.attrs))
    return res.isel(wavelength=0) if scalar else res


def load_leaf(name: str, wavelengths, check: bool = True):
    """A :class:`canopyrt.bsdf.Leaf` of set ``name`` with one band per wavelength (nm).

    ``wavelengths``: scalar (a single-band leaf with scalar parameters) or 1-D sequence in nm
    within [400, 2500]. ``check``: run the Leaf's albedo check (about 0.05 s per band; every
    stored 1-nm band passed it when the set was built, so ``check=False`` is safe on that grid).
    """
    from ..bsdf import DualMicrofacetBTDF, Leaf

    ds = leaf_parameters(name, wavelengths)

    p = {k: (float(v.values) if v.ndim == 0 else v.values) for k, v in ds.data_vars.items()}
    # the parts unchecked: the leaf's own check covers each of them (every part's albedo is at
    # most the leaf's, light on the same side)
    btdf = DualMicrofacetBTDF(p["kL"], p["n"], p["alpha"], p["alpha2"], p["beta"], check=False)
    return Leaf(side_brdf(p, "front"), side_brdf(p, "back"), btdf, check=check)
