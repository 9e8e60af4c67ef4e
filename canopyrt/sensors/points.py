"""What the quantum and line sensors share: positions inside the plot, heights above the
ground, and the result variables of a row of small upward-facing elements.

An element sensor has blocks ``<name>/down`` and ``<name>/direct`` (elements x bands): the
downward flux through each element and its uncollided-sunlight part. ``element_area()`` gives
each element's area (m^2); ``element_dims`` the result dimensions of one value per element
(``()`` for a single element)."""

from __future__ import annotations

import numpy as np

from ..config.reader import Node


def parse_point(node: Node, key: str, plot) -> tuple:
    x, y = node.floats(key, length=2, unit="m", hint=f"{key} = [x, y] inside the plot, metres")
    for v, side, axis in ((x, plot[0], "x"), (y, plot[1], "y")):
        if not 0.0 <= v <= side:
            raise node.error(key, f"{axis} = {v:g} m is outside the plot [0, {side:g}] m: "
                                  "give a position inside it")
    return x, y


def parse_height_above(node: Node) -> float:
    h = node.float("height", unit="m", hint="height of the sensor above the ground, metres")
    if h <= 0.0:
        raise node.error("height", f"{h:g} m is not above the ground: give a height > 0 m")
    return h


def add_element_blocks(sensor, layout, n: int) -> None:
    layout.add(f"{sensor.name}/down", n)
    layout.add(f"{sensor.name}/direct", n)


def element_offsets(sensor, layout, n: int):
    """``(down, direct)`` row offsets of each of the ``n`` elements."""
    nb = layout.nb
    d, s = layout[f"{sensor.name}/down"].offset, layout[f"{sensor.name}/direct"].offset
    return [(d + e * nb, s + e * nb) for e in range(n)]


def _shares(sensor, res) -> np.ndarray:
    return sensor.element_area() / res.plot_area


def _shape(sensor, a: np.ndarray):
    """Per-element values ``a`` (elements, ...) shaped for the sensor's dims (band first)."""
    a = np.moveaxis(a, 0, -1) if a.ndim > 1 else a
    return a[..., 0] if not sensor.element_dims else a


def put_element_variables(res, sensor, where: str) -> None:
    """``<name>_irradiance``, ``_irradiance_direct`` and ``_irradiance_diffuse``: downward flux
    per element over the incident irradiance (``where``: which elements, for the long name)."""
    lay, frac = res.layout, _shares(sensor, res)[:, None]
    dims = ("wavelength",) + sensor.element_dims
    down, direct = f"{sensor.name}/down", f"{sensor.name}/direct"
    m, s = res.stats(lambda v: lay.view(v, down) - lay.view(v, direct))
    res.put(res.var(sensor.name, "irradiance_diffuse"), dims, _shape(sensor, m / frac), _shape(sensor, s / frac),
            "downward irradiance other than uncollided sunlight")
    for block, quantity, what in ((down, "irradiance", "downward irradiance"),
                                  (direct, "irradiance_direct", "downward uncollided sunlight")):
        m = lay.view(res.mean, block) / frac
        s = lay.view(res.se, block) / frac
        res.put(res.var(sensor.name, quantity), dims, _shape(sensor, m), _shape(sensor, s),
                f"{what} {where} over the incident")


def put_element_ppfd(res, sensor, q) -> None:
    frac = _shares(sensor, res)
    for block, quantity, what in (("down", "ppfd", "PPFD"), ("direct", "ppfd_direct", "PPFD of uncollided sunlight")):
        name = f"{sensor.name}/{block}"
        m, s = res.weighted(lambda v: res.layout.view(v, name), q)
        m, s = m / frac, s / frac
        if not sensor.element_dims:
            m, s = m[0], s[0]
        res.put(res.var(sensor.name, quantity), sensor.element_dims, m, s,
                f"{what} on the {sensor.kind} sensor '{sensor.name}'", res.PPFD_UNIT)
