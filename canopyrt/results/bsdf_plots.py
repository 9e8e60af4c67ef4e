"""Plots of a leaf BSDF over the exit hemisphere, in the style of Roth et al. (2021), Figs. 7 and 14.

Geometry (``canopyrt/bsdf/leaf-bsdf.md``, goniometer convention): the light is at zenith ``theta_i``
and azimuth 0 on the lit side, ``wi = (sin ti, 0, s cos ti)`` with ``s = +1`` for light on the
front (``+z``) and ``-1`` on the back. The exit direction is
``wo = (sin to cos po, sin to sin po, z)`` with ``z = -s cos to`` for transmission (BTDF, the
far hemisphere) and ``z = +s cos to`` for reflection (BRDF, the lit hemisphere). The
straight-through direction ``-wi`` (transmission) and the mirror direction (reflection) are both
at ``(to, po) = (ti, 180 deg)``.

* :func:`hemisphere_grid` evaluates a model on a cell-centred ``(theta_o, phi_o)`` grid,
* :func:`polar_grid` draws one polar panel per incidence angle (radius = exit zenith 0-90 deg,
  angle = exit azimuth, colour = BSDF in 1/sr), with a shared colour bar,
* :func:`principal_plane_data` / :func:`principal_plane` give ``f |cos to|`` against the signed
  exit zenith in the principal plane (positive on the ``po = 180 deg`` side).

``model`` is anything with ``eval(wi, wo)`` (the :mod:`canopyrt.bsdf` classes) or a plain callable
``f(wi, wo)`` (e.g. ``lambda wi, wo: walter_btdf(wi, wo, 1.5, 0.5)``). matplotlib is imported
lazily, and figures are drawn on an Agg canvas without touching ``pyplot``'s global state:
save them with ``fig.savefig(path)``.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field

import numpy as np

from ..bsdf.base import side_sign

KINDS = ("btdf", "brdf")
"""``"btdf"``: exit on the far side (transmission); ``"brdf"``: exit on the lit side (reflection)."""

_KIND_LABEL = {"btdf": "BTDF", "brdf": "BRDF"}
_KIND_TITLE = {"btdf": "Transmission", "brdf": "Reflection"}
_MARK_LABEL = {"btdf": "straight-through direction (-wi)", "brdf": "mirror direction"}
_LINESTYLES = ("-", "--", "-.", ":")


# ----------------------------------------------------------------------------------- geometry

def _check_kind(kind):
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    return kind


def _kinds(kind):
    """A kind or a sequence of kinds as a tuple of checked kinds."""
    ks = (kind,) if isinstance(kind, str) else tuple(kind)
    if not ks:
        raise ValueError("give at least one kind ('btdf' or 'brdf')")
    return tuple(_check_kind(k) for k in ks)


def _check_theta_i(theta_i_deg):
    t = float(theta_i_deg)
    if not (math.isfinite(t) and 0.0 <= t < 90.0):
        raise ValueError(f"incidence zenith theta_i must be in [0, 90) degrees, got {theta_i_deg!r}")
    return t


def _theta_list(theta_i_deg_list):
    vals = np.atleast_1d(np.asarray(theta_i_deg_list, dtype=np.float64))
    if vals.ndim != 1 or vals.size == 0:
        raise ValueError("give one or more incidence zenith angles theta_i (degrees)")
    return [_check_theta_i(t) for t in vals]


def incident_direction(theta_i_deg, side="front"):
    """Unit vector toward the light at zenith ``theta_i_deg`` (degrees), azimuth 0, on ``side``."""
    t = math.radians(_check_theta_i(theta_i_deg))
    return np.array([math.sin(t), 0.0, side_sign(side) * math.cos(t)])


def exit_directions(theta_o_deg, phi_o_deg, kind="btdf", side="front"):
    """Exit unit vectors for zeniths ``theta_o_deg`` and azimuths ``phi_o_deg`` (degrees,
    broadcast against each other), on the far (``btdf``) or lit (``brdf``) side of the leaf
    for light on ``side``. Returns an array of shape ``broadcast(theta, phi).shape + (3,)``."""
    s = side_sign(side) * (-1.0 if _check_kind(kind) == "btdf" else 1.0)
    t = np.radians(np.asarray(theta_o_deg, dtype=np.float64))
    p = np.radians(np.asarray(phi_o_deg, dtype=np.float64))
    t, p = np.broadcast_arrays(t, p)
    st = np.sin(t)
    return np.stack([st * np.cos(p), st * np.sin(p), s * np.cos(t)], axis=-1)


def _evaluate(model, wi, wo, band):
    """BSDF values (1/sr) of ``model`` for one ``wi`` (3,) and ``wo`` (N, 3): one band, (N,)."""
    fn = getattr(model, "eval", None)
    f = np.asarray(fn(wi, wo) if fn is not None else model(wi, wo), dtype=np.float64)
    band = int(band)
    if f.ndim == 2:
        if not 0 <= band < f.shape[1]:
            raise ValueError(f"band {band} does not exist: the model has {f.shape[1]} bands")
        return f[:, band]
    if band != 0:
        raise ValueError(f"band {band} does not exist: the model has a single band (use band 0)")
    return f


# ----------------------------------------------------------------------------------- data

@dataclass
class HemisphereGrid:
    """A BSDF evaluated on a cell-centred grid over one exit hemisphere.

    ``values[i, j]`` (1/sr) belongs to exit zenith ``theta_deg[i]`` and azimuth ``phi_deg[j]``
    (cell centres, degrees; the cell edges are ``theta_edges``/``phi_edges``); ``wi`` (3,) and
    ``wo`` (n_theta, n_phi, 3) are the directions used. Unpacks as ``theta, phi, values``.
    """

    theta_i_deg: float
    kind: str
    side: str
    theta_deg: np.ndarray
    phi_deg: np.ndarray
    values: np.ndarray
    wi: np.ndarray
    wo: np.ndarray
    theta_edges: np.ndarray = field(repr=False)
    phi_edges: np.ndarray = field(repr=False)

    def __iter__(self):
        return iter((self.theta_deg, self.phi_deg, self.values))

    def peak(self):
        """``(theta_deg, phi_deg, value)`` of the largest value on the grid."""
        i, j = np.unravel_index(int(np.argmax(self.values)), self.values.shape)
        return float(self.theta_deg[i]), float(self.phi_deg[j]), float(self.values[i, j])


def hemisphere_grid(model, theta_i_deg, kind="btdf", band=0, *, side="front", n_theta=90, n_phi=180):
    """Evaluate ``model`` for light at ``theta_i_deg`` on an ``n_theta x n_phi`` grid of exit
    directions (cell centres: zenith in (0, 90), azimuth in (0, 360) degrees) on the far
    (``kind="btdf"``) or lit (``"brdf"``) hemisphere. Returns a :class:`HemisphereGrid`."""
    kind = _check_kind(kind)
    side_name = "front" if side_sign(side) > 0 else "back"
    n_theta, n_phi = int(n_theta), int(n_phi)
    if n_theta < 1 or n_phi < 3:
        raise ValueError(f"grid too small: n_theta={n_theta} (>= 1), n_phi={n_phi} (>= 3)")
    t_edges = np.linspace(0.0, 90.0, n_theta + 1)
    p_edges = np.linspace(0.0, 360.0, n_phi + 1)
    theta = 0.5 * (t_edges[1:] + t_edges[:-1])
    phi = 0.5 * (p_edges[1:] + p_edges[:-1])
    wi = incident_direction(theta_i_deg, side)
    wo = exit_directions(theta[:, None], phi[None, :], kind, side)
    vals = _evaluate(model, wi, wo.reshape(-1, 3), band).reshape(n_theta, n_phi)
    return HemisphereGrid(float(theta_i_deg), kind, side_name, theta, phi, vals, wi, wo, t_edges, p_edges)


def principal_plane_data(model, theta_i_deg, kind="btdf", band=0, *, side="front", n=719, cosine=True):
    """The principal-plane cut: ``(x_deg, y)`` with ``x`` the signed exit zenith in (-90, 90)
    degrees, positive on the ``po = 180 deg`` side (where the straight-through / mirror direction
    lies, at ``x = +theta_i``), negative on the ``po = 0`` side; ``y = f |cos to|`` (1/sr) or
    ``f`` when ``cosine=False``. ``n`` points, spaced ``180 / (n + 1)`` degrees (the default
    719: quarter degrees), include 0 when ``n`` is odd and exclude the grazing ends."""
    kind = _check_kind(kind)
    n = int(n)
    if n < 3:
        raise ValueError(f"n must be >= 3 points, got {n}")
    x = np.linspace(-90.0, 90.0, n + 2)[1:-1]
    wi = incident_direction(theta_i_deg, side)
    wo = exit_directions(np.abs(x), np.where(x > 0, 180.0, 0.0), kind, side)
    f = _evaluate(model, wi, wo, band)
    return x, (f * np.abs(wo[:, 2]) if cosine else f)


# ----------------------------------------------------------------------------------- figures

def _new_figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _default_ncols(n):
    rows = math.ceil(n / 4)
    return math.ceil(n / rows)


def _model_label(model, width):
    """The model's repr wrapped to about ``width`` characters per line."""
    text = repr(model) if hasattr(model, "eval") else getattr(model, "__name__", "model")
    return textwrap.fill(text, width=max(40, int(width)), break_long_words=False)


def _norm(log, vmin, vmax):
    from matplotlib.colors import LogNorm, Normalize

    if log:
        return LogNorm(vmin=vmin, vmax=vmax)
    return Normalize(vmin=vmin, vmax=vmax)


def polar_grid(model, theta_i_deg_list, kind="btdf", band=0, *, side="front", n_theta=90, n_phi=180,
               ncols=None, log=False, vmax=None, cmap="viridis", title=None, panel_size=2.9,
               figsize=None):
    """Polar plots of ``model`` over the exit hemisphere, one panel per incidence angle.

    ``theta_i_deg_list``: incidence zeniths (degrees, light at azimuth 0 on ``side``);
    ``kind``: ``"btdf"``, ``"brdf"`` or a sequence of both (one block of rows per kind, each with
    its own colour bar); ``band``: which band of a per-band model. Radius = exit zenith
    (0-90 deg), angle = exit azimuth, colour = BSDF (1/sr), on a scale shared by the panels of a
    kind (linear from 0, or logarithmic with ``log=True``: from the smallest positive value, at
    most four decades below the top; ``vmax`` fixes the top). A cross marks the straight-through
    (transmission) or mirror (reflection) direction, a star the light's own zenith and azimuth.
    Returns a matplotlib ``Figure``; the evaluated grids are in
    ``fig.canopyrt_grids[(kind, theta_i)]`` (:class:`HemisphereGrid`).
    """
    import matplotlib.lines as mlines

    kinds = _kinds(kind)
    thetas = _theta_list(theta_i_deg_list)
    n = len(thetas)
    ncols = _default_ncols(n) if ncols is None else max(1, min(int(ncols), n))
    rows = math.ceil(n / ncols)
    if figsize is None:
        figsize = (panel_size * ncols + 1.4, (panel_size + 0.35) * rows * len(kinds) + 0.9)
    fig = _new_figure(figsize)
    subfigs = fig.subfigures(len(kinds), 1, squeeze=False)[:, 0]
    fig.canopyrt_grids = {}

    for sub, k in zip(subfigs, kinds):
        grids = [hemisphere_grid(model, t, k, band, side=side, n_theta=n_theta, n_phi=n_phi) for t in thetas]
        for g in grids:
            fig.canopyrt_grids[(k, g.theta_i_deg)] = g
        top = float(vmax) if vmax is not None else max(float(np.max(g.values)) for g in grids)
        if not top > 0.0:
            top = 1.0  # an all-zero hemisphere (e.g. a BRDF asked for transmission)
        bottom = 0.0
        if log:  # from the smallest positive value shown, at most four decades below the top
            pos = [float(np.min(g.values[g.values > 0])) for g in grids if np.any(g.values > 0)]
            bottom = max(top * 1e-4, min(pos)) if pos else top * 1e-3
            if not bottom < top:
                bottom = top * 1e-3
        norm = _norm(log, bottom, top)
        axes = sub.subplots(rows, ncols, squeeze=False, subplot_kw={"projection": "polar"})
        mesh = None
        for idx, ax in enumerate(axes.ravel()):
            if idx >= n:
                ax.set_visible(False)
                continue
            g = grids[idx]
            vals = np.clip(g.values, bottom, None) if log else g.values
            mesh = ax.pcolormesh(np.radians(g.phi_edges), g.theta_edges, vals, norm=norm, cmap=cmap,
                                 shading="flat", rasterized=True)
            ax.plot([math.pi], [g.theta_i_deg], linestyle="none", marker="x", markersize=8,
                    markeredgewidth=2.0, color="red")
            ax.plot([0.0], [g.theta_i_deg], linestyle="none", marker="*", markersize=9,
                    markerfacecolor="white", markeredgecolor="black", markeredgewidth=0.7)
            ax.set_ylim(0.0, 90.0)
            ax.set_yticks([30.0, 60.0, 90.0])
            ax.set_yticklabels(["30°", "60°", ""], fontsize=7, color="white")
            ax.set_rlabel_position(112.5)
            ax.set_xticks(np.radians(np.arange(0, 360, 45)))
            ax.set_xticklabels([f"{d}°" for d in range(0, 360, 45)], fontsize=7)
            ax.grid(True, color="white", alpha=0.45, linewidth=0.6)
            ax.set_title(f"θi = {g.theta_i_deg:g}°", fontsize=10)
        unit = f"{_KIND_LABEL[k]} (1/sr)"
        sub.colorbar(mesh, ax=axes.ravel()[:n].tolist(), label=unit, shrink=0.9)
        sub.suptitle(f"{_KIND_TITLE[k]}: {_KIND_LABEL[k]}, light on the {grids[0].side} side "
                     f"(radius: exit zenith θo, angle: exit azimuth φo)", fontsize=9)

    handles = [
        mlines.Line2D([], [], linestyle="none", marker="x", markeredgewidth=2.0, color="red",
                      label=" / ".join(_MARK_LABEL[k] for k in kinds)),
        mlines.Line2D([], [], linestyle="none", marker="*", markerfacecolor="white",
                      markeredgecolor="black", label="light's zenith and azimuth (φ = 0)"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    band_txt = f", band {band}" if band else ""
    fig.suptitle(title if title is not None else _model_label(model, 13 * figsize[0]) + band_txt,
                 fontsize=10)
    return fig


def principal_plane(model, theta_i_deg_list, kind="btdf", band=0, *, side="front", cosine=True, n=719,
                    log=False, title=None, figsize=None):
    """Line plots of ``f |cos to|`` (or ``f`` with ``cosine=False``) against the signed exit zenith
    in the principal plane (:func:`principal_plane_data`), one curve per incidence angle and one
    axes per kind (``"btdf"``, ``"brdf"`` or both). The straight-through / mirror direction of each
    curve (``x = +theta_i``) is marked with a cross. Returns a matplotlib ``Figure``; the curves are
    in ``fig.canopyrt_curves[(kind, theta_i)] = (x_deg, y)``."""
    from matplotlib import colormaps

    kinds = _kinds(kind)
    thetas = _theta_list(theta_i_deg_list)
    if figsize is None:
        figsize = (7.0, 3.6 * len(kinds) + 0.4)
    fig = _new_figure(figsize)
    axes = fig.subplots(len(kinds), 1, squeeze=False)[:, 0]
    colours = colormaps["viridis"](np.linspace(0.0, 0.85, len(thetas)))
    fig.canopyrt_curves = {}
    for ax, k in zip(axes, kinds):
        for j, t in enumerate(thetas):
            x, y = principal_plane_data(model, t, k, band, side=side, n=n, cosine=cosine)
            fig.canopyrt_curves[(k, t)] = (x, y)
            ls = _LINESTYLES[j % len(_LINESTYLES)]
            ax.plot(x, y, linestyle=ls, color=colours[j], label=f"θi = {t:g}°")
            yt = np.interp(t, x, y)
            ax.plot([t], [yt], marker="x", color=colours[j], linestyle="none")
        where = "straight-through" if k == "btdf" else "mirror"
        ax.set_xlabel(f"signed exit zenith θo (deg); > 0: φo = 180° ({where} side), < 0: φo = 0°")
        ylab = f"{_KIND_LABEL[k]} × |cos θo| (1/sr)" if cosine else f"{_KIND_LABEL[k]} (1/sr)"
        ax.set_ylabel(ylab)
        ax.set_xlim(-90.0, 90.0)
        ax.set_xticks(np.arange(-90, 91, 15))
        if log:
            ax.set_yscale("log")
        else:
            ax.set_ylim(bottom=0.0)
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{_KIND_TITLE[k]} in the principal plane, light on the "
                     f"{'front' if side_sign(side) > 0 else 'back'} side "
                     f"(× marks the {where} direction)", fontsize=9)
        ax.legend(fontsize=8)
    band_txt = f", band {band}" if band else ""
    fig.suptitle(title if title is not None else _model_label(model, 12 * figsize[0]) + band_txt,
                 fontsize=9)
    return fig
