"""Runs that stop when their outputs are accurate enough.

Invariant: a run with targets traces its photons unit by unit (32,768 photons, in unit order)
and a pass stops after the first unit at which every target on its outputs holds; whether a
target holds is judged from the merged block sums of the units so far and nothing else
(:mod:`canopyrt.trace.reduce` deals atoms to the blocks in turn, so every prefix of units is a
run of its own with all blocks filled). The result therefore depends on the scene, the seed and
the targets only: bitwise the same on any thread count, batch size or Dask cluster, and after a
resume. Photon counts are caps: when a target still does not hold there, the run stops and says so.

Two kinds of pass take targets. The sun and sky photons are judged on the outputs of the
scene-wide tallies and the sensors that read them (``ground_irradiance``, a map's
``<name>_irradiance``, ...). A lidar's pulses are traced in rounds, one unit of every pulse a
round, and judged together after each round on that lidar's outputs (``<name>_waveform`` over all
pulses, time bins and bands, ``<name>_scan_waveform``, ...): every pulse keeps the same photon
count, the cap being the sensor's ``photons`` per pulse.

A target is a relative standard error (:func:`canopyrt.tally.accuracy.relative_error`) per
output, an output being a result variable with a standard error beside it; ``"*"`` sets one for
every output, and then an output without any signal (every cell zero: a lidar's
``outside_window`` when the window holds every return) has nothing to judge and is left out.
A sensor that casts its own rays after the passes (``hemispherical``: visibility rays) adds them
in chunks until the targets on its outputs hold, its ``rays`` being the cap
(:meth:`~canopyrt.sensors.hemispherical.Hemispherical.measure`).
"""

from __future__ import annotations

import json
import math
import warnings



class TargetsNotMetWarning(UserWarning):
    """A run with targets reached its photon cap before every target held."""


class Judge:
    """``judge(state) -> bool``: whether every target of ``wanted`` (``{output: relative error}``)
    holds for ``dataset(state)``, the outputs of one pass from what it has merged so far (the
    sun's :class:`~canopyrt.trace.reduce.BlockSums`, a lidar's list of them, a measuring
    sensor's partial Dataset). Outputs in ``implicit`` (set by ``"*"``) hold when they have no
    signal. Keeps the last verdict's relative errors in ``errors``."""

    def __init__(self, wanted: dict, implicit: frozenset, dataset):
        self.wanted, self.implicit, self.dataset = dict(wanted), frozenset(implicit), dataset
        self.errors: dict = {}

    def __call__(self, state) -> bool:
        from ..tally.accuracy import relative_error

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")        # a prefix may have too few photons for some band
            ds = self.dataset(state)
        self.errors = {n: relative_error(ds, n) for n in self.wanted}
        return self.met

    def holds(self, name: str) -> bool:
        e = self.errors.get(name, math.nan)
        return (math.isfinite(e) and e <= self.wanted[name]) or (not math.isfinite(e) and name in self.implicit
                                                                 and name in self.errors)

    @property
    def met(self) -> bool:
        """Whether every target held at the last verdict (none judged yet: not met)."""
        return bool(self.errors) and all(self.holds(n) for n in self.wanted)


class TargetRun:
    """The judges of one run: ``sun`` (a :class:`Judge` of the sun and sky pass, or None),
    ``lidar`` (``{sensor name: Judge}``) and ``measured`` (``{sensor name: Judge}`` of the
    sensors that cast their own rays), split from the run's
    :class:`~canopyrt.config.targets.Targets` over the outputs each makes (``sun_outputs``;
    ``lidar_outputs``, ``measured_outputs``: ``{sensor name: [output, ...]}``; and how each
    pass's merged state becomes a Dataset, ``sun_dataset(sums)``, ``lidar_dataset[name](list of
    sums)``). A target naming an output that nothing makes is a
    :class:`~canopyrt.config.SceneError` at ``simulation.target.<name>``."""

    def __init__(self, targets, sun_outputs, sun_dataset, lidar_outputs: dict, lidar_dataset: dict,
                 measured_outputs: dict | None = None):
        self.targets = targets
        measured_outputs = measured_outputs or {}
        names = (list(sun_outputs) + [n for v in lidar_outputs.values() for n in v]
                 + [n for v in measured_outputs.values() for n in v])
        wanted = targets.wanted(names)
        given = targets.as_dict()
        implicit = frozenset(n for n in wanted if n not in given)

        def part(of):
            return {n: t for n, t in wanted.items() if n in of}

        sun = part(sun_outputs)
        self.sun = Judge(sun, implicit, sun_dataset) if sun else None
        self.lidar = {s: Judge(part(o), implicit, lidar_dataset[s]) for s, o in lidar_outputs.items() if part(o)}
        self.measured = {s: Judge(part(o), implicit, lambda ds: ds) for s, o in measured_outputs.items() if part(o)}

    @property
    def judges(self) -> list:
        return ([self.sun] if self.sun is not None else []) + list(self.lidar.values()) + list(self.measured.values())

    @property
    def met(self) -> bool:
        return all(j.met for j in self.judges)

    def attrs(self) -> dict:
        """Result attributes: the targets, whether they were met, the relative errors reached."""
        errors = {n: e for j in self.judges for n, e in j.errors.items()}
        return {"target": json.dumps(self.targets.as_dict(), sort_keys=True),
                "target_met": int(self.met),
                "target_errors": json.dumps({n: round(e, 6) for n, e in sorted(errors.items())})}

    def warn_unmet(self, caps: dict) -> None:
        """Warn when a pass reached its cap (``caps``: ``{"sun": photons, lidar name: photons per
        pulse, measuring sensor's name: rays}``) before its targets held."""
        for key, j in (("sun", self.sun), *self.lidar.items(), *self.measured.items()):
            if j is None or j.met:
                continue
            worst = sorted(((e / j.wanted[n] if math.isfinite(e) else math.inf, n, e)
                            for n, e in j.errors.items() if not j.holds(n)), reverse=True)
            said = ", ".join(f"{n} at {100 * e:.3g} % (target {100 * j.wanted[n]:.3g} %)" if math.isfinite(e)
                             else f"{n} without signal (target {100 * j.wanted[n]:.3g} %)" for _, n, e in worst[:3])
            if key == "sun":
                where, fix = f"the cap of {caps[key]:,} photons", "raise simulation.photons (the cap)"
            elif key in self.lidar:
                where, fix = f"lidar {key}'s cap of {caps[key]:,} photons per pulse", f"raise lidar {key}'s photons (the cap)"
            else:
                where, fix = f"sensor {key}'s cap of {caps[key]:,} rays", f"raise sensor {key}'s rays (the cap)"
            warnings.warn(f"the targets were not met within {where}: {said}; {fix} or loosen the targets",
                          TargetsNotMetWarning, stacklevel=3)


def target_run(targets, scene, geo, plan, seed: int, photons: int, lidar_plans: dict) -> TargetRun:
    """The :class:`TargetRun` of ``targets`` for a run of ``scene`` (``photons`` sun and sky
    photons; ``lidar_plans``: ``{sensor name: (sensor index, lidar plan)}``)."""
    import xarray as xr

    from ..results.dataset import trace_dataset
    from ..results.remote import add_lidar
    from ..tally.accuracy import outputs
    from .engine import totals_of
    from .reduce import BlockSums

    def sun_dataset(sums):
        return trace_dataset(scene, geo, plan, totals_of(sums, 0.0, 1), seed)

    def lidar_dataset_of(sensor, index, lp):
        def dataset(sums_list):
            ds = xr.Dataset()
            add_lidar(ds, sensor, index, lp, [totals_of(s, 0.0, 1) for s in sums_list])
            return ds
        return dataset

    def names(dataset, sums):      # the outputs, from empty block sums (no photon traced)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return outputs(dataset(sums))

    sun_outputs = names(sun_dataset, BlockSums(photons, plan.layout.length)) if photons > 0 else []
    lidar_outputs, lidar_dataset = {}, {}
    for s in scene.sensors:
        if s.own_passes:
            index, lp = lidar_plans[s.name]
            lidar_dataset[s.name] = lidar_dataset_of(s, index, lp)
            zero = [BlockSums(s.photons, lp.layout.length)] * len(s.pulses)
            lidar_outputs[s.name] = names(lidar_dataset[s.name], zero)
    measured = {s.name: s.outputs() for s in scene.sensors if s.outputs()}
    return TargetRun(targets, sun_outputs, sun_dataset, lidar_outputs, lidar_dataset, measured)
