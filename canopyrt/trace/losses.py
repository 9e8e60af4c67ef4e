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

Before a run, :func:`check_reach` predicts the stuck share from the scene alone and refuses a
procedural canopy that would lose more than :data:`REFUSE_SHARE` of its photons that way (a leaf
layer spread over a height range far larger than the plot, e.g. ``height = [0.5, 1e9]``): such a
run takes long and answers nothing. The prediction (:func:`stuck_share`): a photon moving at
``mu = cos(zenith)`` through a layer of plot-averaged leaf area density ``u`` (m2 m-3) and
projection function ``G(mu)``, at azimuth ``phi``, meets ``c(phi) = |cos phi| / Lx + |sin phi| / Ly``
walls per horizontal metre; it is stuck when its free path exceeds ``D / sin(zenith)`` with
``D(phi) = MAX_WALLS / c(phi)`` without leaving the layer. For a photon leaving the bottom of a
layer of thickness ``H`` upward in a uniformly random direction (the worst start: it has the
whole layer ahead; other canopy entries and meshes only lower the share)

    share = (1 / 2 pi) integral over phi of
            integral over mu in [0, mu_max] of exp(-u G(mu) D / sin(zenith)) dmu,
    mu_max(phi) = H / sqrt(H^2 + D^2).
"""

from __future__ import annotations

LOSS_LIMIT = 1e-4
"""Share of the incident light (or of the photons) above which a loss is reported."""
REFUSE_SHARE = 1e-2
"""Predicted stuck share of a layer's photon events above which a scene is refused before the run."""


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


def stuck_share(thickness: float, density: float, lad, plot: tuple[float, float]) -> float:
    """Predicted share of photon events, in uniformly random directions inside a layer of
    ``thickness`` (m) and plot-averaged leaf area ``density`` (m2 m-3) of leaves with angle
    distribution ``lad`` (a :class:`~canopyrt.geometry.lad.LeafAngleDistribution`), that end
    stuck at the wall-crossing limit on a plot of ``plot`` = (Lx, Ly) m (module docstring)."""
    import numpy as np

    from .kernels import MAX_WALLS

    if not thickness > 0:
        return 0.0
    lx, ly = plot
    xg, wg = np.polynomial.legendre.leggauss(64)
    phi = 0.25 * np.pi * (xg + 1.0)                 # [0, pi/2]: c(phi) has that period in |cos|, |sin|
    reach = MAX_WALLS / (np.cos(phi) / lx + np.sin(phi) / ly)        # D(phi), m
    mu_max = thickness / np.hypot(thickness, reach)
    mu = 0.5 * mu_max[:, None] * (xg[None, :] + 1.0)                  # (phi, mu) nodes
    sin = np.sqrt(1.0 - mu * mu)
    g = np.asarray(lad.G(np.arccos(mu)), dtype=np.float64)
    inner = 0.5 * mu_max * np.sum(wg * np.exp(-density * g * reach[:, None] / sin), axis=1)
    return float(0.5 * np.sum(wg * inner))        # mean over phi in [0, pi/2]: (1/2) sum w_k f_k

def _layers(scene):
    """``(index, key, (z0, z1), plot-averaged leaf area density, lad)`` per procedural canopy
    entry; trees spread their leaf area over their crowns' whole height range."""
    from ..config.canopy import RandomLeaves, Trees
    from ..geometry.lad import make_lad
    from .budget import crown_rows, leaf_area

    area = scene.plot.area
    for i, e in enumerate(scene.canopy):
        if isinstance(e, RandomLeaves):
            z, key = e.height, "height"
        elif isinstance(e, Trees):
            rows = crown_rows(e)
            z, key = (min(r[4] for r in rows), max(r[4] + r[3] for r in rows)), "crown_height"
        else:
            continue
        if z[1] > z[0]:
            lad = e.leaf.lad
            yield i, key, z, leaf_area(e, area) / (area * (z[1] - z[0])), make_lad(lad.name, lad.mu, lad.nu)


def check_reach(scene) -> None:
    """Refuse (:class:`~canopyrt.config.SceneError` at the entry's height key) a procedural
    canopy whose predicted stuck share (:func:`stuck_share`) exceeds :data:`REFUSE_SHARE`."""
    from ..config import SceneError

    for i, key, (z0, z1), density, lad in _layers(scene):
        share = stuck_share(z1 - z0, density, lad, scene.plot.size)
        if share > REFUSE_SHARE:
            err = SceneError(f"canopy[{i}].{key}", f"its leaves spread over {z0:g}-{z1:g} m (leaf area density "
                             f"{density:.3g} m2 m-3 on average over the plot): about {100 * share:.3g} % of the "
                             "photons scattered in it would cross the plot walls without meeting a leaf until the "
                             "wall-crossing limit stops them, and every flux would miss their light; give the "
                             "height range the leaves really fill")
            raise err.located(scene.source) if scene.source else err
