"""What a run will cost, from a short pilot of the same scene.

Invariant: a pilot traces the scene exactly as a run would (same canopy, sensors, engine and
threads), only fewer photons: at most :data:`PILOT_PHOTONS` sun and sky photons and, per lidar,
one pulse of at most :data:`PILOT_LIDAR_PHOTONS`. Tracing time is proportional to the photons
traced (a photon's cost does not depend on how many others there are), so the run's tracing time
is the pilot's rate times the run's photons; what does not grow with photons (building the canopy
and its BVH, compiling the kernels on a first run, the sensors that cast their own rays, writing
the result) is the pilot's remaining wall time, counted once. A pilot that traces all the run's
photons is the run, and its estimate is what it took.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass

PILOT_PHOTONS = 65_536
"""Sun and sky photons of a pilot at most (two units of 32,768: the engine at full speed)."""

PILOT_LIDAR_PHOTONS = 5_000
"""Photons of a pilot's one lidar pulse at most."""


@dataclass(frozen=True)
class Estimate:
    """A run's predicted wall time (s) and what it comes from.

    ``setup_s``: the part that does not grow with photons (as measured in the pilot, which
    shares the caller's workspace: a canopy already built costs nothing again); ``sun_s``: the
    sun and sky photons at the pilot's ``sun_rate`` (paths/s, 0 without them); ``lidar_s``: per
    lidar name, its pulses x photons at its pilot rate; ``pilot_s``: what the pilot took."""

    setup_s: float
    sun_s: float
    sun_rate: float
    lidar_s: dict
    pilot_s: float

    @property
    def total_s(self) -> float:
        return self.setup_s + self.sun_s + sum(self.lidar_s.values())


def _pilot_scene(scene):
    """The scene with each lidar cut to one pulse of at most :data:`PILOT_LIDAR_PHOTONS`."""
    sensors = [dataclasses.replace(s, pulses=s.pulses[:1], photons=min(s.photons, PILOT_LIDAR_PHOTONS))
               if s.own_passes else s for s in scene.sensors]
    return dataclasses.replace(scene, sensors=sensors)


def estimate(scene, photons: int, seed: int = 1, threads: int | None = None, workspace=None) -> Estimate:
    """Trace a pilot of ``scene`` (a loaded :class:`~canopyrt.config.Scene`) and predict the
    wall time of a run of ``photons`` sun and sky photons with all its lidar pulses."""
    from .run import run

    pilot_photons = min(int(photons), PILOT_PHOTONS)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # a pilot's noise and losses are not the run's
        ds = run(_pilot_scene(scene), photons=pilot_photons, seed=seed, threads=threads, progress=False,
                 workspace=workspace)
    wall = time.perf_counter() - t0
    traced = float(ds.attrs.get("elapsed_s", 0.0)) if pilot_photons > 0 else 0.0
    sun_rate = pilot_photons / traced if pilot_photons > 0 and traced > 0 else 0.0
    sun_s = photons / sun_rate if sun_rate > 0 else 0.0
    lidar_s = {}
    for s in scene.sensors:
        if s.own_passes:
            took = float(ds.attrs.get(f"lidar_{s.name}_elapsed_s", 0.0))
            traced += took
            per_photon = took / min(s.photons, PILOT_LIDAR_PHOTONS)
            lidar_s[s.name] = per_photon * len(s.pulses) * s.photons
    return Estimate(max(0.0, wall - traced), sun_s, sun_rate, lidar_s, wall)
