"""Tests of the fitted sample tilt (``tilt=True``, canopyrt.fit.tilt).

Independent reference: measurements of a tilted leaf made here from first principles, not
through the module: the leaf's normal ``N`` at a known tilt and azimuth, the views' directions
expressed in an orthonormal frame built on ``N`` by Gram-Schmidt (a different construction from the
module's Rodrigues rotation; an isotropic BRDF does not care about the frame's azimuth), the
value ``pi f(wi', wo') (wi . N) / cos(theta_i)`` through the public ``MicrofacetBRDF.eval``.
Tolerances: noise free, the tilt is recovered to 0.05 deg (Nelder-Mead's tolerance is 0.01 deg)
and the spectrum to 1 %; with noise, the recovered tilt lies within 4 of its reported standard
errors of the truth, those errors are the linearised ones of the joint model (tilt and spectrum,
by central differences of the generator) within 15 %, and a level leaf's tilt is zero within 4.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from canopyrt.bsdf import MicrofacetBRDF
from canopyrt.fit.brdf import fit_brdf
from canopyrt.fit.tilt import leaf_rotation, polar, to_leaf_frame

SETS = dict(kd=np.linspace(0.05, 0.35, 6), ks=np.ones(6), n=np.linspace(2.2, 1.6, 6),
            alpha=np.linspace(0.2, 0.35, 6))
"""The default fit's model (ks held at 1, the lobe's size set by n)."""


def normal(tilt, azimuth):
    d, a = math.radians(tilt), math.radians(azimuth)
    return np.array([math.sin(d) * math.cos(a), math.sin(d) * math.sin(a), math.cos(d)])


def hemisphere_views(theta_i=30.0, azimuths=range(0, 181, 30)):
    ti, to, po = [theta_i], [0.0], [0.0]
    for z in (10.0, 20.0, 30.0, 40.0, 50.0, 60.0):
        for a in azimuths:
            ti.append(theta_i)
            to.append(z)
            po.append(float(a))
    return np.array(ti), np.array(to), np.array(po)


def tilted_measurements(tilt, azimuth, snr=None, seed=0, sets=None):
    ti, to, po = hemisphere_views()
    t, o, p = np.radians(ti), np.radians(to), np.radians(po)
    wi = np.stack([np.sin(t), 0 * t, np.cos(t)], 1)
    wo = np.stack([np.sin(o) * np.cos(p), np.sin(o) * np.sin(p), np.cos(o)], 1)
    nz = normal(tilt, azimuth)
    e1 = np.array([1.0, 0.0, 0.0]) - nz[0] * nz          # Gram-Schmidt on x
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(nz, e1)
    frame = np.stack([e1, e2, nz])
    li, lo = wi @ frame.T, wo @ frame.T
    wl = np.arange(600.0, 606.0)
    v = np.pi * MicrofacetBRDF(**(sets or SETS), check=False).eval(li, lo).reshape(ti.size, wl.size)
    v = v * (li[:, 2] / wi[:, 2])[:, None]
    if snr is not None:
        v = v * (1.0 + np.random.default_rng(seed).standard_normal(v.shape) / snr)
    return xr.Dataset({"bcrf": (("view", "wavelength"), v, {"units": "1"})},
                      coords={"wavelength": wl, "sample": ("view", np.full(ti.size, "leaf")),
                              "theta_i": ("view", ti), "theta_o": ("view", to), "phi_o": ("view", po)},
                      attrs={"quantity": "bcrf", "source": "test"})


def test_the_rotation_takes_the_tilted_normal_to_z():
    for tilt, az in ((5.0, 70.0), (12.0, -150.0), (0.0, 0.0)):
        tx, ty = tilt * math.cos(math.radians(az)), tilt * math.sin(math.radians(az))
        r = leaf_rotation(tx, ty)
        assert np.allclose(r @ normal(tilt, az), [0.0, 0.0, 1.0], atol=1e-14)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-14) and np.linalg.det(r) == pytest.approx(1.0)
        assert polar(tx, ty, np.eye(2))[:2] == pytest.approx((tilt, az if tilt else 0.0))


def test_a_view_the_tilt_moves_behind_the_leaf_is_left_out():
    d = np.array([[0.0, 0.0, 1.0, math.sin(math.radians(88.0)), 0.0, math.cos(math.radians(88.0))]])
    _, v, scale = to_leaf_frame(d, np.array([[0.3]]), -5.0, 0.0)     # leaning 5 deg away from the view
    assert np.isnan(scale[0]) and np.isnan(v[0, 0])


def test_a_tilted_leaf_is_levelled_and_its_spectrum_recovered():
    ds = tilted_measurements(4.0, 70.0)
    flat = fit_brdf(ds, workers=1, progress=False)
    res = fit_brdf(ds, tilt=True, workers=1, progress=False)
    assert float(res["tilt"]) == pytest.approx(4.0, abs=0.05)
    assert float(res["tilt_azimuth"]) == pytest.approx(70.0, abs=1.0)
    for k, v in SETS.items():
        assert res[k].values == pytest.approx(v, rel=0.01), k
    assert res.attrs["fixed_ks"] == 1.0
    assert np.all(res["nrmse"].values < 1e-3)
    # the level fit cannot reach the tilted leaf's values (a check that the test sees the tilt)
    assert np.all(flat["nrmse"].values > 10 * res["nrmse"].values)
    assert res["tilt"].attrs["units"] == "deg" and res.attrs["tilt_fitted"] == 1


def _joint_model(theta):
    """All views x wavelengths of the generator for ``theta = (tx, ty, kd[6], n[6], alpha[6])``."""
    tx, ty = theta[:2]
    kd, n, alpha = np.asarray(theta[2:]).reshape(3, -1)
    return tilted_measurements(math.hypot(tx, ty), math.degrees(math.atan2(ty, tx)),
                               sets=dict(kd=kd, ks=np.ones(kd.size), n=n, alpha=alpha))["bcrf"].values.ravel()


def test_the_tilts_standard_errors_are_the_linearised_ones():
    """With Gaussian noise of one sigma, the tilt's covariance is ``sigma^2 (J^T J)^-1`` of the joint
    model (tilt and the three free parameters at each of the six wavelengths), J by central
    differences of this file's generator. The profile's curvature must give the same errors, along
    and across the tilt, within 15 % (the fit estimates sigma from its residuals: 258 views, 18+2
    parameters, so s / sigma scatters by ~5 %); the errors actually made lie within 4 of them."""
    tilt, az = 3.0, -40.0
    a = math.radians(az)
    theta = np.r_[tilt * math.cos(a), tilt * math.sin(a), SETS["kd"], SETS["n"], SETS["alpha"]]
    y = _joint_model(theta)
    jac = np.empty((y.size, theta.size))
    for k in range(theta.size):
        hi, lo = theta.copy(), theta.copy()
        hi[k] += 1e-5
        lo[k] -= 1e-5
        jac[:, k] = (_joint_model(hi) - _joint_model(lo)) / 2e-5
    sigma = float(y.mean()) / 200.0
    cov = sigma ** 2 * np.linalg.inv(jac.T @ jac)[:2, :2]
    ds = tilted_measurements(tilt, az)
    ds["bcrf"] = ds["bcrf"] + sigma * np.random.default_rng(5).standard_normal(ds["bcrf"].shape)
    res = fit_brdf(ds, tilt=True, workers=1, progress=False)
    d, b = float(res["tilt"]), math.radians(float(res["tilt_azimuth"]))
    u, v = np.array([math.cos(b), math.sin(b)]), np.array([-math.sin(b), math.cos(b)])
    along, across = float(res["tilt_stderr"]), d * math.radians(float(res["tilt_azimuth_stderr"]))
    assert along == pytest.approx(math.sqrt(u @ cov @ u), rel=0.15)
    assert across == pytest.approx(math.sqrt(v @ cov @ v), rel=0.15)
    err = d * u - theta[:2]
    assert abs(err @ u) < 4 * along and abs(err @ v) < 4 * across


def test_a_level_leafs_tilt_is_zero_within_its_error():
    res = fit_brdf(tilted_measurements(0.0, 0.0, snr=200.0, seed=11), tilt=True, workers=1,
                   progress=False)
    se = float(res["tilt_stderr"])
    assert np.isfinite(se) and float(res["tilt"]) < 4 * se


def test_a_tilt_fitted_to_principal_plane_views_is_flagged():
    # reference: the geometry (every view at phi_o 0 or 180 lies in the plane of incidence)
    from canopyrt.fit import IdentifiabilityWarning
    from canopyrt.fit.tilt import in_one_plane

    ds = tilted_measurements(0.0, 0.0)
    plane = ds.isel(view=np.isin(ds["phi_o"].values, (0.0, 180.0)))
    from canopyrt.fit import kernels as K

    assert in_one_plane(K.goniometer_dirs(plane["theta_i"].values, plane["theta_o"].values, plane["phi_o"].values,
                                          transmission=False))
    assert not in_one_plane(K.goniometer_dirs(ds["theta_i"].values, ds["theta_o"].values, ds["phi_o"].values,
                                              transmission=False))
    with pytest.warns(IdentifiabilityWarning, match="views in one plane"):
        fit_brdf(plane.isel(wavelength=[0]), tilt=True, workers=1, progress=False)
