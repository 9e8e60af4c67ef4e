"""Tests of the fitted sample fold (``fold=True``, canopyrt.fit.fold).

Independent reference: measurements of a folded leaf made here from first principles, not
through the module: two flat halves whose normals lean ``delta`` to either side of a fold line
at azimuth ``beta`` (normals built from zenith and azimuth, frames by Gram-Schmidt, as in
test_fit_tilt), each lit by ``E (wi . N_f)`` and filling the detector's view in proportion to the
area it shows the observer (``wo . N_f``), so that the reflectance factor is
``sum_f (wo . N_f) pi f(wi_f, wo_f) (wi . N_f) / (sum_f (wo . N_f) cos theta_i)`` through the
public ``MicrofacetBRDF.eval``. The facet kernels are checked against a sum of one-facet kernel
calls (exact) and their Jacobian against central differences. Tolerances: noise free, the fold
is recovered to 0.1 deg (Nelder-Mead's tolerance is 0.01 deg), its line to 1 deg and the
spectrum to 1 %; a flat leaf's fold stays below 0.1 deg.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from canopyrt.bsdf import MicrofacetBRDF
from canopyrt.fit import kernels as K
from canopyrt.fit.brdf import fit_brdf
from canopyrt.fit.fold import facet_dirs, fold_polar
from canopyrt.fit.identifiability import IdentifiabilityWarning
from canopyrt.fit.tilt import to_leaf_frame
from test_fit_tilt import SETS, hemisphere_views, normal


def frame_of(n):
    e1 = np.array([1.0, 0.0, 0.0]) - n[0] * n          # Gram-Schmidt on x
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(n, e1), n])


def folded_measurements(delta, beta, sources=(20.0, 40.0), sets=None):
    """A leaf folded by ``delta`` (deg) each way about a line at azimuth ``beta`` (module docstring);
    ``delta = 0``: flat and level."""
    ti, to, po = [], [], []
    for s in sources:
        a, b, c = hemisphere_views(s, range(0, 360, 30))      # the whole azimuth circle
        ti += list(a)
        to += list(b)
        po += list(c)
    ti, to, po = np.array(ti), np.array(to), np.array(po)
    t, o, p = np.radians(ti), np.radians(to), np.radians(po)
    wi = np.stack([np.sin(t), 0 * t, np.cos(t)], 1)
    wo = np.stack([np.sin(o) * np.cos(p), np.sin(o) * np.sin(p), np.cos(o)], 1)
    wl = np.arange(600.0, 606.0)
    brdf = MicrofacetBRDF(**(sets or SETS), check=False)
    num = np.zeros((ti.size, wl.size))
    den = np.zeros(ti.size)
    for az in (beta - 90.0, beta + 90.0):
        n = normal(delta, az)
        f = frame_of(n)
        li, lo = wi @ f.T, wo @ f.T
        ok = (li[:, 2] > 0) & (lo[:, 2] > 0)
        val = np.pi * brdf.eval(li, lo).reshape(ti.size, wl.size)
        shown = np.where(ok, lo[:, 2], 0.0)
        num += (shown * np.where(ok, li[:, 2], 0.0))[:, None] * val
        den += shown
    v = num / (den * wi[:, 2])[:, None]
    return xr.Dataset({"bcrf": (("view", "wavelength"), v, {"units": "1"})},
                      coords={"wavelength": wl, "sample": ("view", np.full(ti.size, "leaf")),
                              "theta_i": ("view", ti), "theta_o": ("view", to), "phi_o": ("view", po)},
                      attrs={"quantity": "bcrf", "source": "test"})


def goniometer(ds):
    return K.goniometer_dirs(ds["theta_i"].values, ds["theta_o"].values, ds["phi_o"].values, transmission=False)


def fold_vector(delta, beta):
    """The module's fold vector of a fold ``delta`` about a line at azimuth ``beta``."""
    return delta * math.sin(math.radians(beta)), -delta * math.cos(math.radians(beta))


def test_the_facets_reproduce_the_folded_leaf():
    # the module's facets and weights, through the kernel, against the first-principles generator
    ds = folded_measurements(7.0, 35.0)
    y = np.asarray(ds["bcrf"].values)
    d, v, scale = facet_dirs(goniometer(ds), y, 0.0, 0.0, *fold_vector(7.0, 35.0))
    assert np.all(np.isfinite(scale))
    out = np.empty(d.shape[0])
    for j in range(y.shape[1]):
        p = np.array([SETS[k][j] for k in ("kd", "ks", "n", "alpha")])
        K.bcrf_model(d, p, out)
        np.testing.assert_allclose(out, v[:, j], rtol=1e-12)


def test_without_a_fold_the_halves_are_the_tilted_leaf():
    ds = folded_measurements(0.0, 0.0)
    dirs, y = goniometer(ds), np.asarray(ds["bcrf"].values)
    d, v, scale = facet_dirs(dirs, y, 3.0, -2.0, 0.0, 0.0)
    d1, v1, s1 = to_leaf_frame(dirs, y, 3.0, -2.0)
    np.testing.assert_array_equal(d[:, 6], 0.5)
    np.testing.assert_array_equal(d[:, 13], 0.5)
    np.testing.assert_allclose(d[:, :6], d1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(d[:, 7:13], d1, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(v, v1)
    np.testing.assert_array_equal(scale, s1)


def test_a_half_the_observer_sees_from_behind_adds_nothing():
    # a grazing view (85 deg) on the side a 10-degree half leans away from
    t, o = math.radians(30.0), math.radians(85.0)
    dirs = np.array([[math.sin(t), 0.0, math.cos(t), -math.sin(o), 0.0, math.cos(o)]])
    d, v, scale = facet_dirs(dirs, np.array([[0.3]]), 0.0, 0.0, 10.0, 0.0)
    assert d[0, 6] == 0.0 and d[0, 13] > 0.0 and np.isfinite(v[0, 0])


@pytest.mark.parametrize("layout", [("kd", "ks", "n", "alpha"), ("kd", "ks", "n", "alpha", "alpha_y"),
                                    ("kd", "ks", "n", "alpha", "sigma", "alpha_b", "w_b", "masking")])
def test_the_facet_kernels_are_the_weighted_sum_of_one_facet_calls(layout):
    ds = folded_measurements(6.0, 120.0)
    d, _, _ = facet_dirs(goniometer(ds), np.asarray(ds["bcrf"].values), 2.0, 1.0, *fold_vector(6.0, 120.0))
    values = {"kd": 0.2, "ks": 0.8, "n": 1.7, "alpha": 0.3, "alpha_y": 0.45, "sigma": 0.4, "alpha_b": 0.12,
              "w_b": 0.3, "masking": 2.0}
    p = np.array([values[k] for k in layout])
    m = d.shape[0]
    whole, a, b = np.empty(m), np.empty(m), np.empty(m)
    K.bcrf_model(d, p, whole)
    K.bcrf_model(np.ascontiguousarray(d[:, :6]), p, a)
    K.bcrf_model(np.ascontiguousarray(d[:, 7:13]), p, b)
    np.testing.assert_allclose(whole, d[:, 6] * a + d[:, 13] * b, rtol=1e-14, atol=1e-16)
    jac = np.empty((m, p.size))
    K.bcrf_jacobian(d, p, jac)
    for j in range(p.size):
        h = 1e-6 * max(1.0, abs(p[j]))
        up, dn = p.copy(), p.copy()
        up[j] += h
        dn[j] -= h
        fu, fd = np.empty(m), np.empty(m)
        K.bcrf_model(d, up, fu)
        K.bcrf_model(d, dn, fd)
        np.testing.assert_allclose(jac[:, j], (fu - fd) / (2 * h), rtol=2e-4, atol=2e-6)


def test_a_folded_leaf_is_unfolded():
    ds = folded_measurements(6.0, 30.0)
    res = fit_brdf(ds, fold=True, workers=1, progress=False)
    assert float(res["fold"]) == pytest.approx(6.0, abs=0.1)
    assert float(res["fold_azimuth"]) == pytest.approx(30.0, abs=1.0)
    assert res.attrs["fold_fitted"] == 1
    for k in ("kd", "n", "alpha"):
        np.testing.assert_allclose(res[k].values, SETS[k], rtol=0.01)
    flat = fit_brdf(ds, workers=1, progress=False)
    assert float(res["nrmse"].max()) < 1e-3 < float(flat["nrmse"].min())


def test_a_flat_leaf_stays_flat():
    res = fit_brdf(folded_measurements(0.0, 0.0), fold=True, tilt=True, workers=1, progress=False)
    assert float(res["fold"]) < 0.1 and float(res["tilt"]) < 0.1
    for k in ("kd", "n", "alpha"):
        np.testing.assert_allclose(res[k].values, SETS[k], rtol=1e-3)


def test_the_fold_line_is_an_azimuth_in_0_to_180():
    for beta in (10.0, 100.0, 170.0):
        gx, gy = fold_vector(5.0, beta)
        for sign in (1.0, -1.0):          # g and -g are the same fold
            d, a, _, _ = fold_polar(sign * gx, sign * gy, np.eye(2))
            assert d == pytest.approx(5.0) and a == pytest.approx(beta)


def test_a_fold_in_the_principal_plane_is_warned_about_and_transmittance_refused():
    ds = folded_measurements(0.0, 0.0)
    plane = ds.isel(view=np.flatnonzero(np.isin(ds["phi_o"].values, (0.0, 180.0))))
    with pytest.warns(IdentifiabilityWarning, match="fold=True with views in one plane"):
        fit_brdf(plane.isel(wavelength=slice(0, 2)), fold=True, workers=1, progress=False)
    from canopyrt.fit.engine import fit_spectra

    bctf = ds.rename(bcrf="bctf").assign_attrs(quantity="bctf")
    with pytest.raises(ValueError, match="fold=True fits a folded sample's reflectance"):
        fit_spectra("btdf", bctf, fold=True, workers=1, progress=False)


def test_fold_from_the_command_line(tmp_path, capsys):
    # reference: the library's folded fit of the same data (fit_brdf(fold=True)), and the fold the
    # measurements were made with (the generator above)
    from canopyrt.cli import main
    from canopyrt.fit.measurements import write_measurements

    meas = folded_measurements(6.0, 30.0).isel(wavelength=slice(0, 3))
    src = tmp_path / "m.nc"
    write_measurements(meas, str(src))
    out = tmp_path / "p.nc"
    assert main(["fit", str(src), "-o", str(out), "--fold", "--workers", "1", "--quiet"]) == 0
    lib = fit_brdf(meas, fold=True, workers=1, progress=False)
    with xr.open_dataset(out, engine="h5netcdf") as got:
        assert float(got["fold"]) == pytest.approx(float(lib["fold"]), abs=1e-9)
        assert float(got["fold"]) == pytest.approx(6.0, abs=0.1)
        assert float(got["fold_azimuth"]) == pytest.approx(30.0, abs=1.0)
        assert "--fold" in got.attrs["command"] and got.attrs["fold_fitted"] == 1
    text = (tmp_path / "p.md").read_text()
    assert "Sample fold (fitted" in text
    bctf = tmp_path / "t.nc"
    write_measurements(meas.rename(bcrf="bctf").assign_attrs(quantity="bctf"), str(bctf))
    capsys.readouterr()
    assert main(["fit", str(bctf), "-o", str(tmp_path / "t_fit.nc"), "--fold", "--quiet"]) == 2
    assert "--fold fits a folded sample's reflectance" in capsys.readouterr().err
