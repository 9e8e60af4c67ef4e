"""A pilot's cost estimate (canopyrt.trace.pilot).

References: the pilot's own definition, worked by hand here: a run's tracing time is the pilot's
time per photon times the run's photons (sun and sky photons; each lidar's pulses x photons per
pulse), and a pilot cut to at most 65,536 sun photons and one lidar pulse of at most 5,000.
"""

from __future__ import annotations

import os

import pytest
import xarray as xr

import canopyrt.trace.run as trace_run
from canopyrt.config import load_scene
from canopyrt.trace import pilot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")


def lidar_scene(photons=20_000, count=6):
    return load_scene({
        "plot": {"size": [4.0, 4.0]}, "spectral": {"bands": [1064.0]},
        "materials": {"soil": {"kind": "lambertian", "reflectance": 0.3}}, "ground": {"material": "soil"},
        "illumination": {"sun_zenith": 30.0}, "simulation": {"photons": 100_000},
        "sensors": [{"kind": "lidar", "name": "als", "position": [1.0, 2.0, 500.0], "wavelengths": [1064.0],
                     "photons": photons, "scan": {"kind": "line", "end": [3.0, 2.0, 500.0], "count": count}}]})


def test_pilot_is_cut_and_scaled(monkeypatch):
    seen = {}

    def fake_run(scene, photons, **kw):      # a pilot that took 0.5 s for its sun photons, 0.25 s for the pulse
        seen["scene"], seen["photons"] = scene, photons
        return xr.Dataset(attrs={"elapsed_s": 0.5, "lidar_als_elapsed_s": 0.25})

    monkeypatch.setattr(trace_run, "run", fake_run)
    e = pilot.estimate(lidar_scene(), photons=1_000_000)
    (als,) = seen["scene"].sensors
    assert seen["photons"] == 65_536 and len(als.pulses) == 1 and als.photons == 5_000
    assert e.sun_rate == pytest.approx(65_536 / 0.5, rel=1e-12)
    assert e.sun_s == pytest.approx(1_000_000 * 0.5 / 65_536, rel=1e-12)
    assert e.lidar_s["als"] == pytest.approx(0.25 / 5_000 * 6 * 20_000, rel=1e-12)
    assert e.total_s == pytest.approx(e.setup_s + e.sun_s + e.lidar_s["als"], rel=1e-12)
    # a small lidar is piloted whole: its estimate is what the pilot's pulse took, times the pulses
    e = pilot.estimate(lidar_scene(photons=1_000, count=1), photons=1_000)
    assert seen["photons"] == 1_000 and seen["scene"].sensors[0].photons == 1_000
    assert e.lidar_s["als"] == pytest.approx(0.25, rel=1e-12) and e.sun_s == pytest.approx(0.5, rel=1e-12)


def test_pilot_of_a_whole_run_predicts_its_tracing_time():
    # a run no bigger than the pilot is the pilot: its tracing estimate is the time it took
    scene = load_scene(QUICK)
    e = pilot.estimate(scene, photons=40_000)
    assert e.sun_rate > 0 and e.setup_s >= 0
    assert e.sun_s == pytest.approx(40_000 / e.sun_rate, rel=1e-12)
    assert e.pilot_s == pytest.approx(e.setup_s + e.sun_s, rel=1e-9)
