"""Photon starts: positions on the top plane, sun or sky, and the sky's direction distribution.

Photons start on the horizontal plane ``z = z_top`` at uniform ``(x, y)`` in the plot
``[0, Lx) x [0, Ly)``; uniform starts on a horizontal plane carry equal horizontal flux, so a
tally divided by the photon count is a fraction of the incident horizontal irradiance. A photon
is a sky photon with probability ``diffuse_fraction`` (the diffuse share of that irradiance) and
a sun photon otherwise.

Sky photons travel downward with a pdf proportional to ``L(theta) cos(theta)`` over the
hemisphere (``theta``: zenith angle of the incoming direction, ``mu = cos theta = -dz``), with

* isotropic sky, ``L = const``: cosine-weighted, ``pdf = mu / pi`` per steradian;
* CIE standard overcast sky (Moon & Spencer 1942; CIE S 011/E:2003 type 16),
  ``L(theta) proportional to (1 + 2 cos theta) / 3``: per ``d mu`` (after integrating the
  azimuth) the density is proportional to ``(1 + 2 mu) mu``, whose integral over ``[0, 1]`` is
  ``1/2 + 2/3 = 7/6``; so ``pdf = 3 mu (1 + 2 mu) / (7 pi)`` per steradian (a mixture of
  ``2 mu`` with weight 3/7 and ``3 mu^2`` with weight 4/7). It is sampled by inverting its CDF
  ``F(mu) = (3 mu^2 + 4 mu^3) / 7`` exactly (the real root of a cubic, see :func:`cie_mu`).

Random numbers: ``rng.uniform(seed, photon, event, dim)`` with the global photon index and
fixed dims: 0, 1 -> x, y; 2 -> sun or sky (sky if ``u < diffuse_fraction``); 3, 4 -> the sky
direction (cosine of the zenith angle, azimuth). Every photon's start depends on its index only,
not on how photons are split across calls.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import rng

SUN = 0  # kind_out values
SKY = 1

DIM_X = 0
DIM_Y = 1
DIM_KIND = 2
DIM_SKY_MU = 3
DIM_SKY_PHI = 4

_TWO_PI = 2.0 * math.pi
_MU_MIN = 2.0 ** -60  # the sky never returns a horizontal direction (dz < 0 strictly)


@njit(cache=True, nogil=True)
def cie_mu(u):
    """``mu`` in ``[0, 1]`` with ``F(mu) = (3 mu^2 + 4 mu^3) / 7 = u``, for ``u`` in ``[0, 1]``.

    With ``mu = t - 1/4`` the cubic ``4 mu^3 + 3 mu^2 - 7 u = 0`` becomes
    ``t^3 - (3/16) t + (1/32 - 7 u / 4) = 0``; with ``c = 56 u - 1`` (in ``[-1, 55]``) its root
    in ``[1/4, 5/4]`` is ``t = cos(acos(c) / 3) / 2`` for ``c <= 1`` (three real roots, the
    largest) and ``t = cosh(acosh(c) / 3) / 2`` for ``c > 1`` (one real root). One Newton step
    polishes the rounding of the closed form. For ``u < 2e-3`` (where ``acos`` near ``-1`` loses
    relative accuracy) Newton's method starts instead from the series ``a - 2 a^2 / 3``,
    ``a = sqrt(7 u / 3)``, so that small ``mu`` keep full relative precision.
    """
    if u < 2e-3:
        if u <= 0.0:
            return 0.0
        a = math.sqrt(7.0 * u / 3.0)
        mu = a * (1.0 - 2.0 * a / 3.0)
        for _ in range(3):
            mu -= ((4.0 * mu + 3.0) * mu * mu - 7.0 * u) / ((12.0 * mu + 6.0) * mu)
        return mu
    c = 56.0 * u - 1.0
    if c <= 1.0:
        t = 0.5 * math.cos(math.acos(c) / 3.0)
    else:
        t = 0.5 * math.cosh(math.acosh(c) / 3.0)
    mu = t - 0.25
    mu -= ((4.0 * mu + 3.0) * mu * mu - 7.0 * u) / ((12.0 * mu + 6.0) * mu)
    return min(max(mu, 0.0), 1.0)


@njit(cache=True, nogil=True)
def sky_direction(u1, u2, cie_overcast):
    """A downward travel direction ``(dx, dy, dz)``, ``dz < 0``, of a diffuse sky photon.

    ``u1``, ``u2``: uniform variates in ``[0, 1)`` (``u1`` sets the zenith angle, ``u2`` the
    azimuth ``2 pi u2`` radians). ``cie_overcast``: False for the isotropic sky (cosine-weighted
    directions), True for the CIE standard overcast sky. The density is :func:`sky_pdf`.
    Both maps are monotone in ``u1`` (``mu`` grows with ``1 - u1``); ``mu > 0`` always.
    """
    v = 1.0 - u1  # in (0, 1]
    if cie_overcast:
        mu = cie_mu(v)
    else:
        mu = math.sqrt(v)
    mu = max(mu, _MU_MIN)
    s = math.sqrt(max(0.0, (1.0 - mu) * (1.0 + mu)))
    phi = _TWO_PI * u2
    return s * math.cos(phi), s * math.sin(phi), -mu


@njit(cache=True, nogil=True)
def sky_pdf(dz, cie_overcast):
    """Solid-angle pdf (1/sr) of the travel direction with z component ``dz`` (0 if ``dz >= 0``).

    Isotropic: ``mu / pi``; CIE overcast: ``3 mu (1 + 2 mu) / (7 pi)``, ``mu = -dz``.
    """
    mu = -dz
    if mu <= 0.0:
        return 0.0
    if cie_overcast:
        return 3.0 * mu * (1.0 + 2.0 * mu) / (7.0 * math.pi)
    return mu / math.pi


@njit(cache=True, nogil=True)
def start_photons_kernel(seed, first, count, lx, ly, z_top, sx, sy, sz, diffuse_fraction,
                         cie_overcast, event, pos_out, dir_out, kind_out):
    """The loop behind :func:`start_photons` (no argument checks; callable from numba code)."""
    for i in range(count):
        p = first + i
        pos_out[i, 0] = rng.uniform(seed, p, event, DIM_X) * lx
        pos_out[i, 1] = rng.uniform(seed, p, event, DIM_Y) * ly
        pos_out[i, 2] = z_top
        if rng.uniform(seed, p, event, DIM_KIND) < diffuse_fraction:
            dx, dy, dz = sky_direction(rng.uniform(seed, p, event, DIM_SKY_MU),
                                       rng.uniform(seed, p, event, DIM_SKY_PHI), cie_overcast)
            dir_out[i, 0] = dx
            dir_out[i, 1] = dy
            dir_out[i, 2] = dz
            kind_out[i] = SKY
        else:
            dir_out[i, 0] = sx
            dir_out[i, 1] = sy
            dir_out[i, 2] = sz
            kind_out[i] = SUN


def start_photons(seed, first, count, plot, z_top, sun_dir, diffuse_fraction, cie_overcast,
                  pos_out, dir_out, kind_out, event=0):
    """Fill the starts of the photons with global indices ``first .. first + count - 1``.

    ``seed``, ``first``, ``count``, ``event``: non-negative integers (``event``: the event index
    given to :func:`canopyrt.trace.rng.uniform`, 0 for the start). ``plot``: ``(Lx, Ly)`` in m;
    ``z_top``: height of the start plane in m. ``sun_dir``: unit vector of the direction sunlight
    travels (``dz < 0``; not used when ``diffuse_fraction == 1``). ``diffuse_fraction``: share of
    sky photons, in ``[0, 1]``. ``cie_overcast``: sky model, False = isotropic, True = CIE
    standard overcast.

    Outputs (written in place, first ``count`` rows): ``pos_out`` float64 ``(>= count, 3)``,
    positions in m; ``dir_out`` float64 ``(>= count, 3)``, unit travel directions;
    ``kind_out`` int8 ``(>= count,)``, 0 = sun, 1 = sky. The rows of a photon depend only on its
    global index, so any split into calls gives the same bits.
    """
    seed, first, count, event = (_nonneg_int(n, v) for n, v in (
        ("seed", seed), ("first", first), ("count", count), ("event", event)))
    lx, ly = (float(v) for v in plot)
    if not (np.isfinite(lx) and np.isfinite(ly) and lx > 0.0 and ly > 0.0):
        raise ValueError(f"plot must be two positive sizes in m, got {tuple(plot)!r}")
    z_top = float(z_top)
    if not np.isfinite(z_top):
        raise ValueError(f"z_top must be finite, got {z_top!r}")
    f = float(diffuse_fraction)
    if not 0.0 <= f <= 1.0:
        raise ValueError(f"diffuse_fraction must be in [0, 1], got {f!r}")
    s = np.asarray(sun_dir, dtype=np.float64).reshape(-1)
    if s.shape != (3,):
        raise ValueError(f"sun_dir must be a 3-vector, got shape {np.shape(sun_dir)}")
    if f < 1.0 and not (np.all(np.isfinite(s)) and abs(float(s @ s) - 1.0) <= 1e-9 and s[2] < 0.0):
        raise ValueError(f"sun_dir must be a downward unit vector (dz < 0), got {s.tolist()!r}")
    for name, arr, dtype, ndim in (("pos_out", pos_out, np.float64, 2),
                                   ("dir_out", dir_out, np.float64, 2),
                                   ("kind_out", kind_out, np.int8, 1)):
        if not isinstance(arr, np.ndarray) or arr.dtype != dtype or arr.ndim != ndim:
            raise TypeError(f"{name} must be a {ndim}-D {np.dtype(dtype).name} numpy array")
        if arr.shape[0] < count or (ndim == 2 and arr.shape[1] != 3):
            want = f"({count}, 3)" if ndim == 2 else f"({count},)"
            raise ValueError(f"{name} has shape {arr.shape}, needs at least {want}")
        if not arr.flags.writeable:
            raise ValueError(f"{name} is read-only")
    start_photons_kernel(seed, first, count, lx, ly, z_top, float(s[0]), float(s[1]), float(s[2]),
                         f, bool(cie_overcast), event, pos_out, dir_out, kind_out)


def _nonneg_int(name, value):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if not 0 <= v < 2 ** 63:
        raise ValueError(f"{name} must be in [0, 2**63), got {v}")
    return v
