"""What the views can identify (canopyrt.fit.identifiability).

References: measurements generated from the public MicrofacetBRDF class (pi x eval) on two
goniometer layouts. In the principal plane with one source zenith (the layout of the PROSPECULAR
leaves), ks and n of the BRDF are nearly interchangeable: the Fresnel factor's angular shape is
sampled at one incidence only, so the fit's own covariance has |r(ks, n)| near 1 (checked here
against the linearized covariance from the class's finite-difference Jacobian); with sources at
several zeniths it is not. A leaf without a specular lobe puts ks on its lower bound.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from canopyrt.bsdf import MicrofacetBRDF
from canopyrt.fit import IdentifiabilityWarning, fit_brdf, identifiability
from canopyrt.fit import kernels as K
from canopyrt.fit.measurements import make_dataset

TRUE = dict(kd=0.15, ks=0.4, n=1.5, alpha=0.3)


def _principal_plane(sources, true=TRUE, wl=(500.0, 501.0, 502.0), snr=400, seed=1):
    ti, to, po = [], [], []
    for s in sources:
        for z in range(0, 70, 10):
            for side in ((0.0, 180.0) if z else (0.0,)):
                if side == 0.0 and z == s:
                    continue                      # the source's own direction is not measured
                ti.append(s)
                to.append(float(z))
                po.append(side)
    d = K.goniometer_dirs(np.array(ti, float), np.array(to, float), np.array(po), transmission=False)
    y = np.pi * MicrofacetBRDF(true["kd"], true["ks"], true["n"], true["alpha"], check=False).eval(d[:, :3], d[:, 3:])
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((y.size, len(wl))) / snr if snr else np.zeros((y.size, len(wl)))
    values = y[:, None] * (1 + noise)
    return make_dataset(["leaf"] * len(ti), ti, to, po, list(wl), values, "bcrf", "test"), d, y


def test_one_source_zenith_cannot_separate_ks_from_n():
    ds, d, y = _principal_plane([40.0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = fit_brdf(ds, workers=1, progress=False, free=("ks",))
    found = identifiability(res)
    pairs = [f.params for f in found if f.kind == "correlated"]
    assert ("ks", "n") in pairs, found
    msgs = [str(w.message) for w in caught if issubclass(w.category, IdentifiabilityWarning)]
    assert any("cannot separate ks from n" in m and "--fix n=VALUE" in m for m in msgs), msgs
    # the fit's correlation is the linearized one of the model at the optimum
    p = np.array([float(res[k].values[0]) for k in ("kd", "ks", "n", "alpha")])
    J = np.empty((len(d), 4))
    for j in range(4):
        a, b = p.copy(), p.copy()
        a[j] += 1e-6
        b[j] -= 1e-6
        J[:, j] = np.pi * (MicrofacetBRDF(*a, check=False).eval(d[:, :3], d[:, 3:])
                           - MicrofacetBRDF(*b, check=False).eval(d[:, :3], d[:, 3:])) / 2e-6
    cov = np.linalg.inv(J.T @ J)
    r = cov[1, 2] / np.sqrt(cov[1, 1] * cov[2, 2])
    assert float(res["correlation"].values[0, 1, 2]) == pytest.approx(r, abs=0.01)
    assert abs(r) >= 0.95
    # with n fixed nothing is left to report about it
    res = fit_brdf(ds, workers=1, progress=False, fixed={"n": 1.5}, free=("ks",))
    assert not [f for f in identifiability(res) if "n" in f.params]


def test_several_source_zeniths_can_and_a_missing_lobe_sits_on_its_bound():
    ds, _, _ = _principal_plane([0.0, 20.0, 40.0, 60.0])
    res = fit_brdf(ds, workers=1, progress=False, free=("ks",))
    assert not [f for f in identifiability(res) if f.kind == "correlated"], identifiability(res)
    flat, _, _ = _principal_plane([20.0, 40.0], dict(TRUE, ks=0.0), snr=None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        res = fit_brdf(flat, workers=1, progress=False, free=("ks",))
    (f,) = [f for f in identifiability(res) if f.kind == "at_bound" and f.params == ("ks",)]
    assert f.value == 0.0 and f.share == 1.0
    assert "ks lies on its bound 0 at 100 % of the wavelengths" in f.message()
