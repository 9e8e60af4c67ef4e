"""Hemispherical (LAI-2000/2200-style) sensors: gap fraction per zenith ring from visibility
rays, and the effective LAI by Miller's integral.

A sensor at ``(x, y, height)`` looks up. For each ring ``[a, b]`` (degrees of view zenith) it
casts rays spread evenly over the ring's solid angle (``cos theta`` uniform in
``[cos b, cos a]``, azimuth uniform) through the periodic canopy to the top of the scene; the
gap fraction is the share that meet no triangle. Effective LAI (Miller 1967):
``L_e = 2 int_0^{pi/2} -ln P(theta) cos(theta) sin(theta) d theta``, here a quadrature over the
rings whose cells split the hemisphere at the midpoints between rings (first from 0, last to 90
deg), so that a canopy with spherical leaves and Beer-Lambert gaps gives ``L_e = LAI``.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from ..trace.visibility import visible


def ring_cells(rings) -> np.ndarray:
    """Quadrature cells (deg): ``(n, 2)`` bounds splitting 0-90 deg at the midpoints between rings."""
    r = np.asarray(rings, dtype=np.float64)
    edges = np.concatenate([[0.0], 0.5 * (r[1:, 0] + r[:-1, 1]), [90.0]])
    return np.column_stack([edges[:-1], edges[1:]])


def miller_lai(gap: np.ndarray, rings, gap_se: np.ndarray | None = None):
    """Effective LAI from ring gap fractions and its standard error (delta method)."""
    r = np.asarray(rings, dtype=np.float64)
    centre = np.radians(r.mean(axis=1))
    cells = np.radians(ring_cells(rings))
    weight = np.cos(cells[:, 0]) - np.cos(cells[:, 1])           # integral of sin over the cell
    p = np.clip(np.asarray(gap, dtype=np.float64), 1e-12, 1.0)
    lai = float(2.0 * np.sum(-np.log(p) * np.cos(centre) * weight))
    if gap_se is None:
        return lai
    se = float(2.0 * math.sqrt(np.sum((np.cos(centre) * weight * np.asarray(gap_se) / p) ** 2)))
    return lai, se


def gap_fractions(sensor, embree, plot, halo: float, z_top: float, eps: float, seed: int):
    """``(gap, n_rays)`` per ring of ``sensor`` (a :class:`canopyrt.config.sensors.Hemispherical`)
    through the scene in ``embree`` (with its halo copies of width ``halo``)."""
    lx, ly = plot
    rings = np.asarray(sensor.rings, dtype=np.float64)
    per = max(sensor.rays // len(rings), 1)
    # the sensor's stream follows from its name by a fixed hash (Python's hash() of a str
    # changes from process to process), so results repeat across runs and machines
    rng = np.random.default_rng([int(seed), 0x4E4D, zlib.crc32(sensor.name.encode("utf-8"))])
    gaps, counts = [], []
    for a, b in np.radians(rings):
        mu = rng.uniform(math.cos(b), math.cos(a), per)
        phi = rng.uniform(0.0, 2.0 * math.pi, per)
        s = np.sqrt(np.maximum(0.0, 1.0 - mu * mu))
        d = np.column_stack([s * np.cos(phi), s * np.sin(phi), mu])
        pos = np.tile([sensor.x, sensor.y, min(sensor.height + eps, z_top)], (per, 1))
        open_sky = visible(pos, d, embree, plot, halo, z_top)
        gaps.append(open_sky.mean())
        counts.append(per)
    return np.asarray(gaps), np.asarray(counts)
