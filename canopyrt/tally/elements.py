"""Per-element tallies that stay small: sums and sums of squares per element, unit by unit.

Invariant: a run's photons fall into tally atoms (:data:`canopyrt.trace.plan.ATOM` photons) and
the atoms into units (:data:`canopyrt.trace.reduce.UNIT_ATOMS`). An element's tally is built from
its per-atom totals ``u`` (what its events in one atom added): a unit's events become one
:class:`UnitPartial` (per element touched: ``sum u``, ``sum u^2``, ...) by :func:`unit_partial`,
and the partials are added to the run's sums in unit order (:meth:`ElementSums.merge`). Whoever
traced a unit (a local thread or a Dask worker) and however its photons were batched, its events
per (atom, element) are the same in the same order, so the result depends on the seed and the
photon count only, bitwise.

Atoms are independent samples, so the standard error of an element's per-photon mean comes
from the sum ``S`` and the sum of squares ``Q`` of its per-atom totals (the block formula of
:func:`canopyrt.tally.statistics.block_stats` with every atom a block, expanded into sums). A
weighted sum over bands (the absorbed PPFD: band photon fluxes ``weights``) has its own sum of
squares ``QW``, since bands of one path are correlated. Memory is ``2 x elements x bands + 3 x
elements`` numbers (the intercepted sunlight ``D``, ``QD`` and ``QW``), whatever the photon
count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass
class UnitPartial:
    """What one unit adds, per element it touched (``elements``, sorted, unique): ``S``, ``Q``
    (k, nb) the sum and sum of squares of the per-atom absorbed totals, ``D``, ``QD`` (k,) those
    of the intercepted uncollided sunlight, ``QW`` (k,) the sum of squares of the weighted
    per-atom totals (zeros without weights), and ``last``: ``(elements, absorbed, direct)`` the
    totals of the run's last atom when this unit holds it (else None)."""

    unit: int
    elements: np.ndarray
    S: np.ndarray
    Q: np.ndarray
    D: np.ndarray
    QD: np.ndarray
    QW: np.ndarray
    last: tuple | None = None


@njit(cache=True, nogil=True)
def _reduce(atom, elem, absorbed, direct, order, weights, lastatom, S, Q, D, QD, QW, last_u, last_d):
    """Walk the events in ``order`` (sorted by element, then atom, stable): per (element, atom)
    the events' total ``u``; per element (row ``r`` of the outputs, in order) add ``u``, ``u^2``
    and ``(u . weights)^2``; the run's last atom's ``u`` goes to ``last_u``, ``last_d`` too."""
    nb = absorbed.shape[1]
    nw = weights.shape[0]
    u = np.zeros(nb)
    n = order.shape[0]
    k = 0
    r = -1
    prev = -1
    while k < n:
        i = order[k]
        a, e = atom[i], elem[i]
        if e != prev:
            r += 1
            prev = e
        for b in range(nb):
            u[b] = 0.0
        d = 0.0
        while k < n and atom[order[k]] == a and elem[order[k]] == e:
            j = order[k]
            for b in range(nb):
                u[b] += absorbed[j, b]
            d += direct[j]
            k += 1
        uw = 0.0
        for b in range(nb):
            S[r, b] += u[b]
            Q[r, b] += u[b] * u[b]
            if nw:
                uw += u[b] * weights[b]
        D[r] += d
        QD[r] += d * d
        QW[r] += uw * uw
        if a == lastatom:
            for b in range(nb):
                last_u[r, b] = u[b]
            last_d[r] = d


def unit_partial(unit: int, events, photons: int, atom: int, weights=None) -> UnitPartial:
    """The :class:`UnitPartial` of ``unit`` from its events ``(atom, element, absorbed (n, nb),
    direct (n,))`` (global atom indices, in the order the kernels logged them; every event in
    the unit's atoms) in a run of ``photons`` photons with atoms of ``atom`` photons;
    ``weights`` (nb,): the band weights of :attr:`ElementSums.weights`, or None."""
    at, elem, absorbed, direct = events
    nb = absorbed.shape[1]
    order = np.lexsort((at, elem))            # stable: each (element, atom)'s events in kernel order
    elements = np.unique(elem)
    k = elements.size
    w = np.zeros(0) if weights is None else np.asarray(weights, dtype=np.float64)
    lastatom = -(-int(photons) // int(atom)) - 1
    out = [np.zeros((k, nb)), np.zeros((k, nb)), np.zeros(k), np.zeros(k), np.zeros(k)]
    last_u, last_d = np.zeros((k, nb)), np.zeros(k)
    _reduce(at.astype(np.int64), elem.astype(np.int64), absorbed, direct, order, w, lastatom, *out, last_u, last_d)
    last = None
    if at.size and np.any(at == lastatom):
        on = np.isin(elements, elem[at == lastatom])
        last = (elements[on], last_u[on], last_d[on])
    return UnitPartial(int(unit), elements, *out, last)


class ElementSums:
    """The per-element sums of a run of ``photons`` photons over ``elements`` elements and
    ``nb`` bands (module docstring); ``weights`` (nb,): band weights of a weighted sum whose
    error is kept too (the band photon fluxes, umol m-2 s-1, giving the absorbed PPFD), or
    None; ``table``: the :class:`~canopyrt.trace.elements.ElementTable` the result describes
    the elements with."""

    STATE = ("S", "Q", "D", "QD", "QW")

    def __init__(self, photons: int, elements: int, nb: int, atom: int, unit_atoms: int, weights=None,
                 table=None):
        self.photons = int(photons)
        self.atom = int(atom)
        self.unit_atoms = int(unit_atoms)
        self.natoms = -(-self.photons // self.atom)
        self.weights = None if weights is None else np.asarray(weights, dtype=np.float64)
        self.table = table
        self.S = np.zeros((elements, nb))
        self.Q = np.zeros((elements, nb))
        self.D = np.zeros(elements)
        self.QD = np.zeros(elements)
        self.QW = np.zeros(elements)
        self.last = (np.zeros(0, np.int64), np.zeros((0, nb)), np.zeros(0))   # elements, absorbed, direct
        self.units_done = 0

    @property
    def nbytes(self) -> int:
        return int(sum(getattr(self, f).nbytes for f in self.STATE))

    @staticmethod
    def bytes_per_element(nb: int) -> int:
        """Bytes of the sums per element in ``nb`` bands: ``S`` and ``Q`` per band, ``D``, ``QD``, ``QW``."""
        return 8 * (2 * int(nb) + 3)

    @property
    def atoms_done(self) -> int:
        return min(self.natoms, self.units_done * self.unit_atoms)

    def partial(self, unit: int, events) -> UnitPartial:
        """:func:`unit_partial` of this run."""
        return unit_partial(unit, events, self.photons, self.atom, self.weights)

    def merge(self, p: UnitPartial) -> None:
        """Add unit ``p.unit``'s partial (units must arrive in order)."""
        if p.unit != self.units_done:
            raise RuntimeError(f"element sums: unit {p.unit} merged out of order (expected {self.units_done})")
        e = p.elements
        self.S[e] += p.S
        self.Q[e] += p.Q
        self.D[e] += p.D
        self.QD[e] += p.QD
        self.QW[e] += p.QW
        if p.last is not None:
            self.last = p.last
        self.units_done += 1

    def _stats(self, S, Q, last_e, last_u, photons):
        """Mean per photon and its standard error over the atoms merged so far."""
        k = self.atoms_done
        n = photons
        mean = S / n
        if k < 2:
            return mean, np.full_like(mean, np.nan)
        full = self.atom
        n_last = n - (k - 1) * full if k == self.natoms else full
        # sum over atoms of (u_a - n_a m)^2 = Q - 2 m sum(n_a u_a) + m^2 sum(n_a^2)
        nu = full * S
        if n_last != full and last_e.size:
            nu[last_e] -= (full - n_last) * last_u
        n2 = (k - 1) * full * full + n_last * n_last
        dev = np.maximum(Q - 2.0 * mean * nu + mean * mean * n2, 0.0)
        return mean, np.sqrt(k / (k - 1) * dev) / n

    @property
    def photons_done(self) -> int:
        return min(self.photons, self.atoms_done * self.atom)

    def stats(self):
        """``(absorbed mean (E, nb), its standard error, intercepted sunlight mean (E,), its
        standard error)``, per photon (fractions of the incident irradiance)."""
        e, u, d = self.last
        m, s = self._stats(self.S, self.Q, e, u, self.photons_done)
        md, sd = self._stats(self.D[:, None], self.QD[:, None], e, d[:, None], self.photons_done)
        return m, s, md[:, 0], sd[:, 0]

    def weighted_stats(self):
        """``(mean (E,), standard error)`` of ``sum_b weights_b x absorbed_b`` per photon."""
        if self.weights is None:
            raise ValueError("these element sums keep no weighted sum (no band weights were given)")
        e, u, _ = self.last
        m, s = self._stats((self.S @ self.weights)[:, None], self.QW[:, None], e, (u @ self.weights)[:, None],
                           self.photons_done)
        return m[:, 0], s[:, 0]

    def state(self) -> dict:
        """The arrays a checkpoint stores (with :attr:`units_done`): the sums and the last atom's."""
        e, u, d = self.last
        return {**{f: getattr(self, f) for f in self.STATE}, "last_elements": e, "last_absorbed": u,
                "last_direct": d}

    def restore(self, state: dict, units_done: int) -> None:
        """Continue from a :meth:`state` after ``units_done`` units (a resumed run)."""
        for f in self.STATE:
            got = np.asarray(state[f])
            if got.shape != getattr(self, f).shape:
                raise ValueError(f"element sums {f}: stored shape {got.shape}, this run {getattr(self, f).shape}")
            getattr(self, f)[...] = got
        self.last = (np.asarray(state["last_elements"], np.int64), np.asarray(state["last_absorbed"], np.float64),
                     np.asarray(state["last_direct"], np.float64))
        self.units_done = int(units_done)
