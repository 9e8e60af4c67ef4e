"""The tracer and the peel-off BRF use a fitted leaf's Oren-Nayar base, second lobe and masking.

Scene and references as in test_trace_anisotropic.py: one horizontal leaf covering the periodic
plot over a black ground, lit by the sun alone, so the canopy reflectance is the leaf's own
directional-hemispherical reflectance (``Leaf.reflectance``, a deterministic quadrature of
:mod:`canopyrt.bsdf`, within 4 standard errors plus its 1e-3 allowance) and the BRF toward a view
is ``pi f`` (``Leaf.eval``, within 4 standard errors). The leaf file gives each side its own
``sigma``, ``alpha_b`` and ``w_b`` (and the front its ``masking``); with them left out the leaf is the plain one and its BRF
toward the source differs by more than the tolerance, so the test sees the extension.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

import canopyrt
from canopyrt.config import load_scene
from canopyrt.geometry import build_geometry
from canopyrt.leaves import OPTIONAL, PARAMETERS
from canopyrt.sensors.brf import direction
from test_trace_anisotropic import BTDF, leaf_frame, scene

SIDES = {"front": dict(kd=0.3, ks=1.0, n=1.5, alpha=0.15, sigma=0.6, alpha_b=0.6, w_b=0.4, masking=3.0),
         "back": dict(kd=0.2, ks=1.0, n=1.4, alpha=0.3, sigma=0.3, alpha_b=0.08, w_b=0.5)}
SUN_AZIMUTH = 30.0


def leaf_file(path, extended=True):
    wl = np.array([500.0, 600.0])
    v = {f"{s}_{k}": x for s, p in SIDES.items() for k, x in p.items()
         if extended or f"{s}_{k}" not in OPTIONAL}
    v.update(BTDF)
    assert set(PARAMETERS) <= set(v) and (not extended or set(v) - set(PARAMETERS) <= set(OPTIONAL))
    xr.Dataset({k: ("wavelength", np.full(wl.size, x)) for k, x in v.items()},
               coords={"wavelength": wl}).to_netcdf(path)
    return str(path)


def test_rough_base_and_second_lobe_in_the_tracer(tmp_path):
    path = leaf_file(tmp_path / "leaf.nc")
    d = scene(path, SUN_AZIMUTH)
    d["sensors"][0]["views"] += [[60.0, SUN_AZIMUTH], [60.0, SUN_AZIMUTH + 180.0]]   # the sun's plane
    sc = load_scene(d)
    assert "Oren-Nayar base and a second lobe" in sc.materials["leaf"].describe()
    bsdf = sc.materials["leaf"].bsdf()
    frame = leaf_frame(build_geometry(sc))
    li = frame @ -sc.illumination.sun_direction()
    side = "front" if li[2] > 0 else "back"
    ref = float(bsdf.reflectance(70.0, side, phi_i_deg=math.degrees(math.atan2(li[1], li[0])))[0])
    ds = canopyrt.run(sc, progress=False)
    r, se = float(ds["canopy_reflectance"].values[0]), float(ds["canopy_reflectance_stderr"].values[0])
    assert abs(r - ref) <= 4.0 * se + 1e-3, (r, se, ref)
    brf = ds["brf_brf"].isel(wavelength=0).values
    brf_se = ds["brf_brf_stderr"].isel(wavelength=0).values
    plain = load_scene(scene(leaf_file(tmp_path / "plain.nc", extended=False), SUN_AZIMUTH)).materials["leaf"].bsdf()
    seen = []
    for k in range(brf.size):
        wo = frame @ direction(float(ds["brf_view_zenith"].values[k]), float(ds["brf_view_azimuth"].values[k]))
        f = float(bsdf.eval(li, wo).ravel()[0])
        assert abs(brf[k] - math.pi * f) <= 4.0 * brf_se[k] + 1e-9, (k, brf[k], brf_se[k], math.pi * f)
        seen.append(abs(math.pi * (f - float(plain.eval(li, wo).ravel()[0]))) / brf_se[k])
    assert max(seen) > 10.0, seen        # the plain leaf would fail these views
