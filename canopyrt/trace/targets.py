"""Runs that stop when their outputs are accurate enough.

Invariant: a run with targets traces its sun and sky photons unit by unit, in unit order, and
stops after the first unit at which every target holds; whether a target holds is judged from
the merged block sums of the units so far and nothing else (:mod:`canopyrt.trace.reduce` deals
atoms to the blocks in turn, so every prefix of units is a run of its own with all blocks
filled). The result therefore depends on the scene, the seed and the targets only: bitwise the
same on any thread count, batch size or Dask cluster, and after a resume. The run's photon count
is a cap: when the targets still do not hold there, the run stops and says so.

A target is a relative standard error (:func:`canopyrt.tally.accuracy.relative_error`) per
output, the variables of the result that have a standard error (``ground_irradiance``, a map's
``<name>_irradiance``, ...); ``"*"`` sets one for every output. The lidar's outputs (their own
passes) and the hemispherical sensors' (their own rays, not photons) take no targets.
"""

from __future__ import annotations

import json
import math
import warnings

from ..config.targets import Targets


class TargetsNotMetWarning(UserWarning):
    """A run with targets reached its photon cap before every target held."""


class Judge:
    """``judge(sums) -> bool``: whether every target holds for the merged ``sums`` (a
    :class:`~canopyrt.trace.reduce.BlockSums`), by the outputs the result would have. Keeps the
    last verdict's relative errors in ``errors`` and the units judged in ``units``."""

    def __init__(self, targets: Targets, scene, geo, plan, seed: int):
        self.targets, self.scene, self.geo, self.plan, self.seed = targets, scene, geo, plan, seed
        self.wanted = None
        self.errors = {}
        self.units = 0

    def __call__(self, sums) -> bool:
        from ..results.dataset import trace_dataset
        from ..tally.accuracy import outputs, relative_error
        from .engine import totals_of

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")           # a prefix may have too few photons for some band
            ds = trace_dataset(self.scene, self.geo, self.plan, totals_of(sums, 0.0, 1), self.seed)
        if self.wanted is None:
            self.wanted = self.targets.wanted(outputs(ds))
        self.errors = {n: relative_error(ds, n) for n in self.wanted}
        self.units = sums.units_done
        return self.met

    def _holds(self, name: str) -> bool:
        e = self.errors[name]
        return math.isfinite(e) and e <= self.wanted[name]

    @property
    def met(self) -> bool:
        """Whether every target held at the last verdict (none judged yet: not met)."""
        return self.wanted is not None and all(self._holds(n) for n in self.errors)

    def attrs(self) -> dict:
        """Result attributes: the targets, whether they were met, the relative errors reached."""
        return {"target": json.dumps(self.targets.as_dict(), sort_keys=True),
                "target_met": int(self.met),
                "target_errors": json.dumps({n: round(e, 6) for n, e in sorted(self.errors.items())})}

    def warn_unmet(self, photons: int) -> None:
        if self.met:
            return
        worst = sorted(((e / self.wanted[n] if math.isfinite(e) else math.inf, n, e)
                        for n, e in self.errors.items()), reverse=True)
        said = ", ".join(f"{n} at {100 * e:.3g} % (target {100 * self.wanted[n]:.3g} %)"
                         for _, n, e in worst[:3] if not self._holds(n))
        warnings.warn(f"the targets were not met within the cap of {photons:,} photons: {said}; raise "
                      "simulation.photons (the cap) or loosen the targets", TargetsNotMetWarning, stacklevel=3)
