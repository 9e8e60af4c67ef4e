"""Counter-based random numbers: a uniform variate as a pure function of four integers.

``uniform(seed, photon, event, dim)`` hashes the tuple ``(seed, photon, event, dim)`` to a
double in ``[0, 1)``. There is no generator state, so a photon's random numbers depend only on
the seed, its global index, the event (bounce) number and the dimension within the event, never
on batch size, thread count or how the photons are split across calls or machines.

The hash (documented here because results depend on it bit for bit):

* ``mix(x) = fmix(x + GOLDEN)`` where ``GOLDEN = 0x9E3779B97F4A7C15`` (2**64 / golden ratio) and
  ``fmix`` is the SplitMix64 output finaliser (Steele, Lea & Flood 2014, "Fast splittable
  pseudorandom number generators", OOPSLA; Stafford's "Mix13" constants)::

      x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9
      x = (x ^ (x >> 27)) * 0x94D049BB133111EB
      x =  x ^ (x >> 31)

  all in uint64 arithmetic modulo 2**64.
* the words are chained, ``h = mix(seed); h = mix(h ^ photon); h = mix(h ^ event);
  h = mix(h ^ dim)``, and the double is ``(h >> 11) * 2**-53``: 53 random bits, at most
  ``1 - 2**-53``, never 1.0.

Every ``mix`` is a bijection of the 64-bit words, so for a fixed prefix (seed, photon, event)
distinct dims give distinct hashes, and so on up the chain; unlike a sum or xor of the words
multiplied by constants, the chain is not symmetric in its arguments (``(p, e)`` and ``(e, p)``
give unrelated values). Inputs are non-negative integers below 2**63 (photon indices up to
2**63 - 1; ``event`` and ``dim`` are small in practice).

The tracer's conventions for ``event`` and ``dim`` are set by its callers (see
:mod:`canopyrt.trace.sources` for the photon starts, event 0 by default).
"""

from __future__ import annotations

import numpy as np
from numba import njit

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
M1 = np.uint64(0xBF58476D1CE4E5B9)
M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
TWO_M53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, nogil=True)
def mix(x):
    """One step of the hash: the SplitMix64 finaliser of ``x + GOLDEN`` (uint64 -> uint64)."""
    z = np.uint64(x) + GOLDEN
    z = (z ^ (z >> _S30)) * M1
    z = (z ^ (z >> _S27)) * M2
    return z ^ (z >> _S31)


@njit(cache=True, nogil=True)
def prefix(seed, photon, event):
    """The 64-bit hash state after ``(seed, photon, event)``; ``dim`` is mixed in last."""
    h = mix(np.uint64(seed))
    h = mix(h ^ np.uint64(photon))
    return mix(h ^ np.uint64(event))


@njit(cache=True, nogil=True)
def to_unit(h):
    """The top 53 bits of a uint64 as a double in ``[0, 1)``."""
    return np.float64(h >> _S11) * TWO_M53


@njit(cache=True, nogil=True)
def uniform(seed, photon, event, dim):
    """Uniform variate in ``[0, 1)`` (53 random bits) for the tuple ``(seed, photon, event, dim)``.

    All four arguments are integers ``>= 0`` (int64 or uint64). Pure: the same tuple always
    gives the same bits.
    """
    return to_unit(mix(prefix(seed, photon, event) ^ np.uint64(dim)))


@njit(cache=True, nogil=True)
def uniform3(seed, photon, event):
    """``(u0, u1, u2)``: the same bits as ``uniform(seed, photon, event, d)`` for ``d = 0, 1, 2``."""
    h = prefix(seed, photon, event)
    return (to_unit(mix(h)), to_unit(mix(h ^ np.uint64(1))), to_unit(mix(h ^ np.uint64(2))))


# --------------------------------------------------------------------------------------------
# numpy version (vectorised, an implementation independent of the numba one)
# --------------------------------------------------------------------------------------------

def _as_u64(name, value):
    a = np.asarray(value)
    if a.dtype.kind not in "iu":
        raise TypeError(f"{name} must hold integers, got dtype {a.dtype}")
    if a.dtype.kind == "i" and a.size and int(a.min()) < 0:
        raise ValueError(f"{name} must be >= 0, got {int(a.min())}")
    return a.astype(np.uint64)


def _mix_np(x):
    with np.errstate(over="ignore"):
        z = x + GOLDEN
        z = (z ^ (z >> _S30)) * M1
        z = (z ^ (z >> _S27)) * M2
    return z ^ (z >> _S31)


def uniform_array(seed, photons, event, dim):
    """Vectorised :func:`uniform` in numpy: bitwise the same values.

    ``seed``, ``photons``, ``event`` and ``dim`` are non-negative integers or integer arrays,
    broadcast together; returns a float64 array of the broadcast shape (0-d for all scalars).
    """
    s, p, e, d = np.broadcast_arrays(*(_as_u64(n, v) for n, v in (
        ("seed", seed), ("photons", photons), ("event", event), ("dim", dim))))
    h = _mix_np(np.array(s, dtype=np.uint64))  # copies: broadcast views are read-only
    h = _mix_np(h ^ p)
    h = _mix_np(h ^ e)
    h = _mix_np(h ^ d)
    return (h >> _S11).astype(np.float64) * TWO_M53
