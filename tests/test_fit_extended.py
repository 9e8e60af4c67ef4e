"""Fitting the extended leaf BRDF (``extended=True`` / ``--extended``): Oren-Nayar's ``sigma``, a
second lobe (``alpha_b``, ``w_b``) and the lobes' masking roughness (``masking``).

Independent reference: goniometer measurements made here through the public
``MicrofacetBRDF(..., sigma=, alpha_b=, w_b=).eval`` (test_fit_tilt's generator: one source
zenith of 30 deg, 43 views over the hemisphere). Noise free, the fit recovers the generator's
parameters and fits to rounding. The fit kernels' Jacobian (every layout: isotropic,
anisotropic, each extended) is checked against central differences of the fit kernels' own
model, within the kernel's forward-difference truncation.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from canopyrt.cli import main
from canopyrt.fit import IdentifiabilityWarning
from canopyrt.fit import kernels as K
from canopyrt.fit.brdf import fit_brdf
from test_fit_tilt import SETS, hemisphere_views, tilted_measurements

ROUGH = dict(SETS, sigma=np.full(6, 0.5))
"""test_fit_tilt's leaf with an Oren-Nayar base of roughness 0.5 rad at every wavelength."""
TWO = dict(SETS, alpha=np.full(6, 0.08), alpha_b=np.full(6, 0.6), w_b=np.linspace(0.2, 0.5, 6))
"""A sharp glint (alpha 0.08) beside a broad sheen holding 20-50 % of the specular term."""


JACOBIAN_POINTS = {
    4: ([0.1, 1.0, 1.7, 0.15], [0.02, 0.6, 2.5, 0.6]),
    5: ([0.1, 1.0, 1.7, 0.15, 0.4], [0.02, 0.6, 2.5, 0.6, 0.08]),
    8: ([0.1, 1.0, 1.7, 0.15, 0.5, 0.6, 0.3, 1.4], [0.3, 0.7, 2.5, 0.5, 1.2, 0.05, 0.8, 6.0]),
    9: ([0.1, 1.0, 1.7, 0.15, 0.4, 0.5, 0.6, 0.3, 2.0], [0.02, 0.6, 2.5, 0.6, 0.08, 0.9, 0.2, 0.6, 1.2]),
}
"""Two parameter vectors of each layout of ``K.BRDF_LAYOUTS`` (told apart by length)."""


@pytest.mark.parametrize("layout", sorted(JACOBIAN_POINTS))
def test_jacobian_matches_central_differences(layout):
    dirs = K.goniometer_dirs(*hemisphere_views(), transmission=False)
    names = next(x for x in K.BRDF_LAYOUTS if len(x) == layout)
    for p in map(np.array, JACOBIAN_POINTS[layout]):
        jac = np.empty((dirs.shape[0], layout))
        K.bcrf_jacobian(dirs, p, jac)
        for j in range(layout):
            h = 1e-6 * max(1.0, abs(p[j]))
            up, dn = p.copy(), p.copy()
            up[j] += h
            dn[j] -= h
            a, b = np.empty(dirs.shape[0]), np.empty(dirs.shape[0])
            K.bcrf_model(dirs, up, a)
            K.bcrf_model(dirs, dn, b)
            ref = (a - b) / (2 * h)
            # the kernel's forward differences (step 1e-7) are off by h f''/2: 1e-5 of the column
            np.testing.assert_allclose(jac[:, j], ref, rtol=1e-4, atol=1e-5 * np.abs(ref).max(),
                                       err_msg=f"column {names[j]}")


def test_the_kernel_model_is_the_bsdf_library_s():
    """The fit kernels' BCRF is pi times MicrofacetBRDF.eval for every layout."""
    from canopyrt.bsdf import MicrofacetBRDF

    dirs = K.goniometer_dirs(*hemisphere_views(), transmission=False)
    wi, wo = dirs[:, :3], dirs[:, 3:]
    for p, kw in (([0.1, 1.0, 1.7, 0.15, 0.5, 0.6, 0.3, 2.5], dict(alpha_y=None)),
                  ([0.1, 0.9, 1.7, 0.15, 0.4, 0.5, 0.6, 0.3, 1.6], {})):
        out = np.empty(dirs.shape[0])
        K.bcrf_model(dirs, np.array(p), out)
        if len(p) == 8:
            b = MicrofacetBRDF(*p[:4], None, *p[4:])
        else:
            b = MicrofacetBRDF(*p)
        np.testing.assert_allclose(out, np.pi * b.eval(wi, wo), rtol=1e-12)


def test_held_extension_is_the_plain_fit():
    """Nothing freed: sigma, alpha_b, w_b and masking stay at their neutral values and the fit is
    the plain BRDF's, to the optimiser's rounding."""
    ds = tilted_measurements(0.0, 0.0)
    plain = fit_brdf(ds, workers=1, progress=False)
    ext = fit_brdf(ds, extended=True, workers=1, progress=False)
    assert ext.attrs["model"] == "brdf-ext"
    assert set(ext.attrs["held"].split(",")) == {"ks", "sigma", "alpha_b", "w_b", "masking"}
    assert np.all(ext["sigma"].values == 0.0) and np.all(ext["w_b"].values == 0.0)
    assert np.all(ext["masking"].values == 1.0)
    for k in ("kd", "n", "alpha"):
        np.testing.assert_allclose(ext[k].values, plain[k].values, rtol=1e-6)


def test_a_rough_base_is_recovered_free_and_tied():
    ds = tilted_measurements(0.0, 0.0, sets=ROUGH)
    with pytest.warns(IdentifiabilityWarning, match="kd from sigma|sigma from kd"):
        # one wavelength's views barely tell the base's level from its groove term
        free = fit_brdf(ds, extended=True, free=("sigma",), workers=1, progress=False)
    assert free["sigma"].values == pytest.approx(0.5, rel=0.01)
    assert np.all(free["nrmse"].values < 1e-6) and not free["at_bound"].any()
    tied = fit_brdf(ds, extended=True, tie="sigma", workers=1, progress=False)
    assert np.all(tied["sigma"].values == tied["sigma"].values[0])
    assert float(tied["sigma"].values[0]) == pytest.approx(0.5, rel=1e-3)
    for k in ("kd", "n", "alpha"):
        assert tied[k].values == pytest.approx(ROUGH[k], rel=1e-3), k
    # the Lambertian base cannot: its misfit is the groove term's, smallest at the darkest kd (0.05)
    assert np.all(fit_brdf(ds, workers=1, progress=False)["nrmse"].values > 0.005)


MASKED = dict(SETS, masking=np.full(6, 4.0))
"""test_fit_tilt's leaf whose glint is masked by a surface four times rougher than its facets."""


def test_a_masking_roughness_is_recovered_tied():
    """One masking per leaf from the views of one source zenith: the generator's 4, and its
    other parameters, to the profile's tolerance; the plain lobe cannot fit these views."""
    ds = tilted_measurements(0.0, 0.0, sets=MASKED)
    tied = fit_brdf(ds, extended=True, tie="masking", workers=1, progress=False)
    assert np.all(tied["masking"].values == tied["masking"].values[0])
    assert float(tied["masking"].values[0]) == pytest.approx(4.0, rel=1e-3)
    for k in ("kd", "n", "alpha"):
        assert tied[k].values == pytest.approx(MASKED[k], rel=1e-3), k
    assert np.all(tied["nrmse"].values < 1e-5)
    assert np.all(fit_brdf(ds, workers=1, progress=False)["nrmse"].values > 10 * tied["nrmse"].values.max())


def two_source_measurements(sets, zeniths=(20.0, 50.0)):
    """A level leaf seen from test_fit_tilt's 43 views at each source zenith of ``zeniths``."""
    from canopyrt.bsdf import MicrofacetBRDF

    ti, to, po = (np.concatenate(x) for x in zip(*(hemisphere_views(z) for z in zeniths)))
    dirs = K.goniometer_dirs(ti, to, po, transmission=False)
    v = np.pi * MicrofacetBRDF(**sets, check=False).eval(dirs[:, :3], dirs[:, 3:])
    return xr.Dataset({"bcrf": (("view", "wavelength"), v, {"units": "1"})},
                      coords={"wavelength": np.arange(600.0, 606.0), "sample": ("view", np.full(ti.size, "leaf")),
                              "theta_i": ("view", ti), "theta_o": ("view", to), "phi_o": ("view", po)},
                      attrs={"quantity": "bcrf", "source": "test"})


def test_a_second_lobe_is_recovered_from_two_source_zeniths():
    """With one source zenith a broad second lobe trades against kd and n (the identifiability
    warning says so); two zeniths separate them."""
    with pytest.warns(IdentifiabilityWarning, match="w_b"):
        fit_brdf(tilted_measurements(0.0, 0.0, sets=TWO), extended=True, free=("alpha_b", "w_b"),
                 workers=1, progress=False)
    res = fit_brdf(two_source_measurements(TWO), extended=True, free=("alpha_b", "w_b"), workers=1,
                   progress=False, init={"alpha": 0.1, "w_b": 0.3})
    for k in ("kd", "n", "alpha", "alpha_b", "w_b"):
        assert res[k].values == pytest.approx(TWO[k], rel=0.01), k
    assert np.all(res["nrmse"].values < 1e-6)


def test_cli_extended(tmp_path, capsys):
    path = tmp_path / "m.nc"
    tilted_measurements(0.0, 0.0, sets=ROUGH).to_netcdf(path)
    out = tmp_path / "p.nc"
    assert main(["fit", str(path), "-o", str(out), "--workers", "1", "--extended", "--tie", "sigma",
                 "--quiet", "--no-report"]) == 0, capsys.readouterr().err
    with xr.open_dataset(out) as res:
        assert float(res["sigma"].values[0]) == pytest.approx(0.5, rel=1e-3)
        assert "--extended" in res.attrs["command"] and res.attrs["model"] == "brdf-ext"
    capsys.readouterr()
    bctf = tilted_measurements(0.0, 0.0).rename(bcrf="bctf").assign_attrs(quantity="bctf")
    bctf.to_netcdf(tmp_path / "t.nc")
    assert main(["fit", str(tmp_path / "t.nc"), "-o", str(tmp_path / "r.nc"), "--extended"]) == 2
    assert "--extended" in capsys.readouterr().err


TIED = dict(SETS, alpha=np.full(6, 0.08), sigma=np.full(6, 0.4), alpha_b=np.full(6, 0.5),
            w_b=np.linspace(0.2, 0.5, 6))
"""A rough leaf whose surface roughnesses are the same at every wavelength, its sheen's share not."""


def test_two_tied_roughnesses_are_found_jointly():
    """tie=("sigma", "alpha_b"): one value of each per leaf from the joint profile, the share
    w_b fitted per wavelength; noise free, the generator's leaf to 1e-3."""
    ds = two_source_measurements(TIED)
    res = fit_brdf(ds, extended=True, tie=("sigma", "alpha_b"), free=("w_b",), workers=1, progress=False,
                   init={"alpha": 0.1, "sigma": 0.2, "alpha_b": 0.3, "w_b": 0.3})
    for k in ("sigma", "alpha_b"):
        assert np.all(res[k].values == res[k].values[0]) and float(res.attrs[f"tied_{k}"]) == res[k].values[0]
        assert float(res.attrs[f"tied_{k}"]) == pytest.approx(TIED[k][0], rel=1e-3), k
    for k in ("kd", "n", "alpha", "w_b"):
        assert res[k].values == pytest.approx(TIED[k], rel=1e-3), k


def test_cli_ties_several_parameters(tmp_path, capsys):
    path = tmp_path / "m.nc"
    two_source_measurements(TIED).to_netcdf(path)
    out = tmp_path / "p.nc"
    base = ["fit", str(path), "--workers", "1", "--extended", "--quiet", "--no-report"]
    assert main(base + ["-o", str(out), "--tie", "sigma,alpha_b", "--free", "w_b", "--init", "alpha=0.1",
                        "sigma=0.2", "alpha_b=0.3", "w_b=0.3"]) == 0, capsys.readouterr().err
    with xr.open_dataset(out) as res:
        assert float(res.attrs["tied_sigma"]) == pytest.approx(0.4, rel=1e-3)
        assert float(res.attrs["tied_alpha_b"]) == pytest.approx(0.5, rel=1e-3)
        assert "--tie sigma,alpha_b" in res.attrs["command"]
    capsys.readouterr()
    for bad, says in ((["--tie", "sigma,sigma"], "once"), (["--tie", "sigma,alpha_b", "--tie-smooth-nm", "50"], "one")):
        assert main(base + ["-o", str(tmp_path / "q.nc")] + bad) == 2
        assert says in capsys.readouterr().err


def test_a_log_scale_bound_is_judged_on_the_logarithm():
    """masking's bounds span three decades (1..1000): 1.4 is log(1.4) = 0.34 from the lower bound
    on a log range of log(1000) = 6.9, far beyond the 0.1 % that counts as on it, though a linear
    judgement (0.4 against 1.0) would call it pinned; 1.005 (0.005 < 0.0069) is on it."""
    from canopyrt.fit.engine import BRDF_EXT, pinned_at

    assert BRDF_EXT.log_scale == ("masking",)
    got = pinned_at([1.4, 1.005, 995.0, 400.0], [1.0] * 4, [1000.0] * 4, [True] * 4)
    assert list(got) == [False, True, True, False]
    assert list(pinned_at([1.4], [1.0], [1000.0], [False])) == [True]
