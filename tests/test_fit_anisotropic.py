"""Fitting the anisotropic leaf BRDF (``anisotropic=True`` / ``--anisotropic``).

Independent reference: goniometer measurements made here through the public
``MicrofacetBRDF(..., alpha_y=...).eval`` (test_fit_tilt's generator, a level or tilted leaf).
Noise free, the fit recovers the generator's parameters to 1 % and fits to rounding; the
isotropic lobe cannot (its NRMSE is the anisotropy's). The fit kernels' Jacobian of every
layout is checked against central differences in test_fit_extended.py.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import xarray as xr

from canopyrt.cli import main
from canopyrt.fit import IdentifiabilityWarning
from canopyrt.fit.brdf import fit_brdf
from test_fit_tilt import tilted_measurements

ANISO = dict(kd=np.linspace(0.05, 0.35, 6), ks=np.ones(6), n=np.linspace(2.2, 1.6, 6),
             alpha=np.linspace(0.12, 0.2, 6), alpha_y=np.linspace(0.3, 0.45, 6))
"""A leaf whose glint spreads 2.3-2.5 times wider across the principal plane than along it."""


def test_an_anisotropic_leaf_is_recovered():
    ds = tilted_measurements(0.0, 0.0, sets=ANISO)
    res = fit_brdf(ds, anisotropic=True, workers=1, progress=False)
    assert res.attrs["model"] == "brdf-aniso" and res.attrs["parameters"] == "kd,ks,n,alpha,alpha_y"
    for k, v in ANISO.items():
        assert res[k].values == pytest.approx(v, rel=0.01), k
    assert np.all(res["nrmse"].values < 1e-6) and not res["at_bound"].any()
    iso = fit_brdf(ds, workers=1, progress=False)
    assert np.all(iso["nrmse"].values > 0.05)


def test_an_isotropic_leaf_gives_equal_roughnesses():
    """Also the engine's retry of a fit on a bound: from the common start, 501 nm here slides
    into the corner alpha 0.02 / alpha_y 1 (NRMSE 0.85) once n may reach 10; the retry from
    the neighbouring wavelength's answer finds the generator's leaf."""
    iso = dict(ANISO, alpha_y=ANISO["alpha"])
    res = fit_brdf(tilted_measurements(0.0, 0.0, sets=iso), anisotropic=True, workers=1, progress=False)
    assert res["alpha_y"].values == pytest.approx(res["alpha"].values, rel=0.01)
    assert res["alpha"].values == pytest.approx(ANISO["alpha"], rel=0.01)


def test_a_tilted_anisotropic_leaf_is_levelled():
    """Tilt and anisotropy together: the tilt to 0.1 deg, the spectra to 2 % (the generator's
    Gram-Schmidt frame and the module's shortest rotation differ by a turn about the normal of
    order tilt^2, 0.1 deg at 4 deg)."""
    ds = tilted_measurements(4.0, 70.0, sets=ANISO)
    res = fit_brdf(ds, anisotropic=True, tilt=True, workers=1, progress=False)
    assert float(res["tilt"]) == pytest.approx(4.0, abs=0.1)
    for k, v in ANISO.items():
        assert res[k].values == pytest.approx(v, rel=0.02), k


def test_principal_plane_views_cannot_separate_alpha_y_from_n():
    """In the principal plane alpha_y only scales the lobe (D's normalisation 1/(ax ay)), as n
    does through Fresnel: the identifiability warning names the pair."""
    ds = tilted_measurements(0.0, 0.0, sets=ANISO)
    ds = ds.isel(view=(ds["phi_o"].values % 180.0) == 0.0)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        fit_brdf(ds, anisotropic=True, workers=1, progress=False)
    msgs = [str(x.message) for x in w if issubclass(x.category, IdentifiabilityWarning)]
    assert any("n from alpha_y" in m or "alpha_y from n" in m for m in msgs), msgs


def test_cli_anisotropic(tmp_path, capsys):
    path = tmp_path / "m.nc"
    tilted_measurements(0.0, 0.0, sets=ANISO).to_netcdf(path)
    out = tmp_path / "p.nc"
    assert main(["fit", str(path), "-o", str(out), "--workers", "1", "--anisotropic", "--quiet"]) == 0, \
        capsys.readouterr().err
    with xr.open_dataset(out) as res:
        assert res["alpha_y"].values == pytest.approx(ANISO["alpha_y"], rel=0.01)
        assert "--anisotropic" in res.attrs["command"]
    assert (tmp_path / "p.md").exists()
    # options name the fifth parameter; a transmittance fit has no such lobe
    assert main(["fit", str(path), "-o", str(tmp_path / "q.nc"), "--anisotropic", "--fix", "alpha_y=0.3",
                 "--workers", "1", "--quiet", "--no-report"]) == 0
    with xr.open_dataset(tmp_path / "q.nc") as res:
        assert np.all(res["alpha_y"].values == 0.3)
    capsys.readouterr()
    bctf = tilted_measurements(0.0, 0.0).rename(bcrf="bctf").assign_attrs(quantity="bctf")
    bctf.to_netcdf(tmp_path / "t.nc")
    assert main(["fit", str(tmp_path / "t.nc"), "-o", str(tmp_path / "r.nc"), "--anisotropic"]) == 2
    assert "--anisotropic" in capsys.readouterr().err
