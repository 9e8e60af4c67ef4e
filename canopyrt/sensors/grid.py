"""What the map sensors share: a grid of square cells that divides the plot, and the
sunfleck thresholds of their PAR statistics."""

from __future__ import annotations

import numpy as np

from ..config.reader import Node
from ..results import cf

MAX_CELLS = 4_000_000


def parse_grid(node: Node, plot) -> tuple[float, int, int]:
    """``(cell, nx, ny)``: the ``cell`` key (m), which must divide both plot sides."""
    cell = node.float("cell", lo=0.0, lo_open=True, unit="m", hint="side of the square cells")
    n = []
    for side in plot:
        k = side / cell
        if abs(k - round(k)) > 1e-9 * max(1.0, k) or round(k) < 1:
            divisors = [side / m for m in range(1, 11) if side / m >= 1e-3][:4]
            raise node.error("cell", f"{cell:g} m does not divide the plot side {side:g} m into "
                                     f"whole cells: use a divisor such as "
                                     f"{', '.join(f'{d:g}' for d in divisors)} m")
        n.append(int(round(k)))
    if n[0] * n[1] > MAX_CELLS:
        raise node.error("cell", f"{cell:g} m gives {n[0] * n[1]} cells: use a larger cell")
    return cell, n[0], n[1]


def parse_thresholds(node: Node) -> tuple:
    """Sunfleck thresholds: shares of the incident PAR (sorted, > 0)."""
    t = node.floats("thresholds", [0.1, 0.25, 0.5], lo=0.0, lo_open=True,
                    hint="shares of the incident PAR, e.g. [0.1, 0.25, 0.5]")
    if not t:
        raise node.error("thresholds", "give at least one share of the incident PAR")
    return tuple(sorted(set(t)))


def put_cells(res, sensor, block: str, quantity: str, what: str) -> None:
    """Variable ``<sensor>_<quantity>`` (``wavelength``, y, x): the block per cell over the
    incident irradiance, with its standard error."""
    frac = sensor.cell * sensor.cell / res.plot_area
    dy, dx = res.grid_dims(sensor)
    name = f"{sensor.name}/{block}"
    m = res.layout.view(res.mean, name)
    s = res.layout.view(res.se, name)
    res.put(res.var(sensor.name, quantity), ("wavelength", dy, dx), _bands_first(m) / frac,
            _bands_first(s) / frac, what)


def put_diffuse_cells(res, sensor, total: str, direct: str) -> None:
    """``<sensor>_irradiance_diffuse``: the ``total`` block minus the ``direct`` one, its error
    from the photon blocks (the two are correlated)."""
    frac = sensor.cell * sensor.cell / res.plot_area
    dy, dx = res.grid_dims(sensor)
    lay, t, d = res.layout, f"{sensor.name}/{total}", f"{sensor.name}/{direct}"
    m, s = res.stats(lambda v: lay.view(v, t) - lay.view(v, d))
    res.put(res.var(sensor.name, "irradiance_diffuse"), ("wavelength", dy, dx), _bands_first(m) / frac,
            _bands_first(s) / frac, "downward irradiance other than uncollided sunlight (sky and "
            "scattered light) per cell over the incident irradiance")


def put_ppfd_cells(res, sensor, block: str, quantity: str, q, what: str) -> None:
    """``<sensor>_<quantity>``: the block's PPFD per cell (umol m-2 s-1), from the incident
    photon flux per band ``q``."""
    frac = sensor.cell * sensor.cell / res.plot_area
    name = f"{sensor.name}/{block}"
    m, s = res.weighted(lambda v: res.layout.view(v, name), q)
    res.put(res.var(sensor.name, quantity), res.grid_dims(sensor), m / frac, s / frac, what, res.PPFD_UNIT)


def add_grid_coords(res, sensor) -> None:
    dy, dx = res.grid_dims(sensor)
    res.coords[dx] = (dx, (np.arange(sensor.nx) + 0.5) * sensor.cell, cf.x_axis("cell centre x (east)"))
    res.coords[dy] = (dy, (np.arange(sensor.ny) + 0.5) * sensor.cell, cf.y_axis("cell centre y (north)"))


def _bands_first(a):
    return np.moveaxis(a, -1, 0)
