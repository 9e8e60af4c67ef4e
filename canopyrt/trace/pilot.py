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
import math
import time
import warnings
from dataclasses import dataclass, field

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
    lidar name, its pulses x photons at its pilot rate (``lidar_photon_s``: seconds per photon
    of one pulse); ``pilot_s``: what the pilot took; ``pilot_photons``: its sun and sky photons;
    ``lidar_pilot_photons``: per lidar, the photons of its one pilot pulse."""

    setup_s: float
    sun_s: float
    sun_rate: float
    lidar_s: dict
    pilot_s: float
    pilot_photons: int = 0
    lidar_pilot_photons: dict = field(default_factory=dict)
    lidar_photon_s: dict = field(default_factory=dict)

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
    return pilot(scene, photons, seed, threads, workspace)[1]


def pilot(scene, photons: int, seed: int = 1, threads: int | None = None, workspace=None):
    """``(dataset, estimate)``: the pilot's result (its outputs and their standard errors, for
    :mod:`canopyrt.tally.accuracy`) and :func:`estimate`'s prediction."""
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
    lidar_s, lidar_pp, lidar_ps = {}, {}, {}
    for s in scene.sensors:
        if s.own_passes:
            took = float(ds.attrs.get(f"lidar_{s.name}_elapsed_s", 0.0))
            traced += took
            lidar_pp[s.name] = min(s.photons, PILOT_LIDAR_PHOTONS)
            lidar_ps[s.name] = took / lidar_pp[s.name]
            lidar_s[s.name] = lidar_ps[s.name] * len(s.pulses) * s.photons
    return ds, Estimate(max(0.0, wall - traced), sun_s, sun_rate, lidar_s, wall, pilot_photons, lidar_pp, lidar_ps)


@dataclass(frozen=True)
class OutputCost:
    """What one output needs for each target: ``error`` its relative standard error in the
    pilot; ``source`` ``"sun"`` (sun and sky photons) or the lidar's name (photons per pulse);
    ``photons[t]`` and ``seconds[t]`` per target ``t`` (seconds: tracing those photons, plus
    the run's fixed part for the sun's)."""

    name: str
    error: float
    source: str
    photons: dict
    seconds: dict


def output_costs(scene, ds, est: Estimate, targets=(0.01, 0.003)) -> list[OutputCost]:
    """Per output of the pilot's result ``ds``: the photons and time that reach each of
    ``targets`` (relative standard errors; :mod:`canopyrt.tally.accuracy`), most expensive at
    the first target first. A lidar's photons are per pulse; its scan outputs pool all pulses,
    so they need the pilot pulse's photons over the pulse count."""
    from ..tally.accuracy import photons_for

    rows = []
    for name, err, source, n0, pooled in _pilot_outputs(scene, ds, est):
        if source == "sun":
            per = 1.0 / est.sun_rate if est.sun_rate > 0 else math.nan
            runs, fixed = 1, est.setup_s
        elif source in est.lidar_photon_s:
            per = est.lidar_photon_s[source]
            runs, fixed = len(next(s for s in scene.sensors if s.name == source).pulses), 0.0
        else:                      # a sensor's own visibility rays: not timed apart from the rest
            per, runs, fixed = math.nan, 1, 0.0
        n = {t: photons_for(err, n0, t) / pooled for t in targets}
        rows.append(OutputCost(name, err, source, n, {t: fixed + n[t] * runs * per for t in targets}))
    first = targets[0]
    return sorted(rows, key=lambda r: (not math.isfinite(r.seconds[first]),
                                       -r.seconds[first] if math.isfinite(r.seconds[first]) else 0.0))


def _pilot_outputs(scene, ds, est: Estimate):
    """``(output, relative error, source, pilot count, pulses pooled)`` per output of the
    pilot's result ``ds`` with photons or rays behind it: ``source`` ``"sun"``, a lidar's name
    (count: photons per pulse) or the name of a sensor casting its own rays (count: its rays);
    ``pulses pooled`` the scan's pulse count for a lidar's scan outputs (over all pulses), else 1."""
    from ..results.remote import lidar_dims
    from ..tally.accuracy import outputs, relative_error

    owner = {}
    for j, s in enumerate(x for x in scene.sensors if x.own_passes):
        for d in lidar_dims(j, s.name):
            owner[d] = (s, lidar_dims(j, s.name)[0])
    measured = {n: s for s in scene.sensors for n in s.outputs()}
    for name in outputs(ds):
        if name in measured:
            s = measured[name]
            yield name, relative_error(ds, name), s.name, s.rays, 1
            continue
        found = next((owner[d] for d in ds[name].dims if d in owner), None)
        if found is None:
            if est.pilot_photons:
                yield name, relative_error(ds, name), "sun", est.pilot_photons, 1
            continue
        s, pulse_dim = found
        n0 = est.lidar_pilot_photons.get(s.name, 0)
        if n0:
            pooled = 1 if pulse_dim in ds[name].dims else len(s.pulses)
            yield name, relative_error(ds, name), s.name, n0, pooled


def photons_to_targets(targets, scene, ds, est: Estimate) -> dict:
    """The photons at which every target of ``targets`` (a
    :class:`~canopyrt.config.targets.Targets`) should hold, from the pilot's result ``ds`` and
    estimate ``est``: ``{"sun": sun and sky photons, <lidar name>: photons per pulse, <name of a
    sensor casting its own rays>: its rays}`` for the passes the targets judge, in whole units of
    32,768 photons (a target run stops at a unit's end) or the sensor's ``ray_grain``, not
    capped (``inf`` for an output without signal). Naming an output the run does not have is the
    run's own :class:`~canopyrt.config.SceneError`."""
    from ..tally.accuracy import outputs, photons_for
    from .plan import ATOM
    from .reduce import UNIT_ATOMS

    wanted = targets.wanted(outputs(ds))
    given = targets.as_dict()
    need = {}
    for name, err, source, n0, pooled in _pilot_outputs(scene, ds, est):
        if name in wanted and (math.isfinite(err) or name in given):
            need[source] = max(need.get(source, 0.0), photons_for(err, n0, wanted[name]) / pooled)
    unit = UNIT_ATOMS * ATOM
    grain = {s.name: s.ray_grain for s in scene.sensors if s.outputs()}   # rays: whole chunks
    return {k: math.inf if not math.isfinite(v) else max(1, math.ceil(v / grain.get(k, unit))) * grain.get(k, unit)
            for k, v in need.items()}


@dataclass(frozen=True)
class TargetCost:
    """What a run's targets cost in one pass: ``source`` (``"sun"``, a lidar's or a measuring
    sensor's name), ``what`` its count in words, ``need`` (:func:`photons_to_targets`), ``cap``
    (the scene's count for that pass), ``seconds`` (tracing ``need``, NaN when not timed apart)
    and ``planned_s`` (what the pilot's estimate counted for the pass at the cap)."""

    source: str
    what: str
    need: float
    cap: int
    seconds: float
    planned_s: float

    def capped_s(self) -> float:
        """Tracing time of ``min(need, cap)``."""
        return self.seconds * min(1.0, self.cap / self.need) if self.need > 0 else 0.0


def target_costs(targets, scene, ds, est: Estimate) -> list[TargetCost]:
    """Per pass the targets judge: the counts and tracing times that reach them (from the
    pilot's result ``ds`` and estimate ``est``)."""
    out = []
    for source, n in photons_to_targets(targets, scene, ds, est).items():
        if source == "sun":
            per = 1.0 / est.sun_rate if est.sun_rate > 0 else math.nan
            out.append(TargetCost(source, "sun and sky photons", n, scene.simulation.photons, n * per, est.sun_s))
            continue
        sensor = next(s for s in scene.sensors if s.name == source)
        if source in est.lidar_photon_s:
            out.append(TargetCost(source, f"photons per pulse of lidar {source}", n, sensor.photons,
                                  n * len(sensor.pulses) * est.lidar_photon_s[source], est.lidar_s[source]))
        else:
            out.append(TargetCost(source, f"rays of sensor {source}", n, sensor.rays, math.nan, 0.0))
    return out
