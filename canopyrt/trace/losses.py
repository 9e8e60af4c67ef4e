"""Light a run did not follow to its end: said, never hidden.

Invariant: every photon either ends in a tally it belongs to (absorbed, reflected to the sky,
absorbed by the ground) or in ``truncated``, and what reached ``truncated`` is explained here. Two
causes put weight there: the scattering-order limit ``simulation.max_order`` (asked for: a known
bias of the fluxes), and the wall-crossing limit (:data:`~canopyrt.trace.kernels.MAX_WALLS`): a
photon that crosses the periodic plot walls that often without meeting anything runs nearly
horizontally through an empty layer and is stopped ("stuck"). :func:`losses` turns a result's
``truncated`` and its counters into one sentence per cause whose share of the incident light
exceeds :data:`LOSS_LIMIT`, naming the cause and what to change; ``canopyrt.run`` issues them as
:class:`LostLightWarning` and ``canopyrt run --strict`` fails on them.
"""

from __future__ import annotations

LOSS_LIMIT = 1e-4
"""Share of the incident light (or of the photons) above which a loss is reported."""


class LostLightWarning(UserWarning):
    """A share of the light above :data:`LOSS_LIMIT` was stopped before it ended naturally."""


def losses(ds) -> list[str]:
    """The sentences describing what ``ds`` (a run's result) lost, empty if nothing mattered."""
    import numpy as np

    photons = int(ds.attrs.get("photons", 0))
    if photons <= 0 or "truncated" not in ds:
        return []
    out = []
    stuck = int(ds.attrs.get("rays_stuck_photons", 0))
    orders = int(ds.attrs.get("rays_order_truncations", 0))
    share = float(np.max(ds["truncated"].values)) if ds["truncated"].size else 0.0
    if stuck and stuck / photons > LOSS_LIMIT:
        from .kernels import MAX_WALLS
        out.append(f"{stuck:,} of {photons:,} photons ({100 * stuck / photons:.3g} %) could not finish: "
                   f"they crossed the plot walls {MAX_WALLS:,} times without meeting anything (nearly "
                   "horizontal paths through an empty layer, e.g. a canopy height range much larger "
                   "than its leaves fill); their light is in `truncated` and missing from every "
                   "flux: narrow the canopy's height range or enlarge its leaf area density")
    if orders and share > LOSS_LIMIT:
        both = " (with the stuck photons above)" if stuck else ""
        out.append(f"{100 * share:.3g} % of the incident light (largest band) was stopped by "
                   f"simulation.max_order{both}: the fluxes are biased low by that much (a choice, "
                   "not noise); leave max_order out for unbiased fluxes")
    elif share > LOSS_LIMIT and not stuck:
        out.append(f"{100 * share:.3g} % of the incident light is in `truncated` without a known cause")
    return out
