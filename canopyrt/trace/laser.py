"""Photon starts of a laser pulse: a Gaussian beam from a point above the canopy.

The far-field intensity of the beam falls as ``exp(-2 theta^2 / w^2)`` with the angle
``theta`` from the beam axis and ``w`` half the full divergence at 1/e^2; so each of the two
angular offsets across the beam is normal with standard deviation ``sigma = divergence / 4``
(rad). A photon leaves the laser in such a direction, flies in free space to the top plane of
the scene (``z = z_top``) and starts there, with its path length so far in ``dist_out`` (m) and
``shift_out``: how far its position was moved (by whole plot sizes) to bring it into the
periodic plot, so that ``pos + shift`` is its position in the unrolled, infinite canopy.

Random numbers: ``rng.uniform(seed, photon, 0, dim)`` with dims 0, 1 (radius and angle of the
Box-Muller pair).
"""

from __future__ import annotations

import math

from numba import njit

from . import rng
from .kernels import onb


@njit(cache=True, nogil=True)
def start_laser_kernel(seed, first, count, lx, ly, z_top, laser, sigma, pos_out, dir_out,
                       dist_out, shift_out):
    """Starts of photons ``first .. first + count - 1`` of a pulse; ``laser``: ``(x, y, z, dx,
    dy, dz)`` position (m, ``z > z_top``) and unit beam direction (``dz < 0``); ``sigma``: rad."""
    ax, ay, az = laser[3], laser[4], laser[5]
    t1, t2 = onb(ax, ay, az)
    for i in range(count):
        p = first + i
        u1 = rng.uniform(seed, p, 0, 0)
        u2 = rng.uniform(seed, p, 0, 1)
        r = sigma * math.sqrt(-2.0 * math.log(1.0 - u1))
        a = 2.0 * math.pi * u2
        ex = r * math.cos(a)
        ey = r * math.sin(a)
        dx = ax + ex * t1[0] + ey * t2[0]
        dy = ay + ex * t1[1] + ey * t2[1]
        dz = az + ex * t1[2] + ey * t2[2]
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        dx /= n
        dy /= n
        dz /= n
        t = (z_top - laser[2]) / dz
        x = laser[0] + t * dx
        y = laser[1] + t * dy
        wx = x - lx * math.floor(x / lx)
        wy = y - ly * math.floor(y / ly)
        pos_out[i, 0] = wx
        pos_out[i, 1] = wy
        pos_out[i, 2] = z_top
        dir_out[i, 0] = dx
        dir_out[i, 1] = dy
        dir_out[i, 2] = dz
        dist_out[i] = t
        shift_out[i, 0] = x - wx
        shift_out[i, 1] = y - wy
