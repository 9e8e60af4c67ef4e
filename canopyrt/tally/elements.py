"""Per-element tallies that stay small: sums and sums of squares per element, atom by atom.

Invariant: a run's photons fall into tally atoms (:data:`canopyrt.trace.plan.ATOM` photons);
an element's tally is the sum over atoms of what its events in that atom added, merged in atom
order (photon order), so the result depends on the seed and the photon count only. Atoms are
independent samples, so the standard error of an element's per-photon mean comes from the sum
``S`` and the sum of squares ``Q`` of its per-atom totals (the formula of
:func:`canopyrt.tally.statistics.block_stats` with every atom a block, expanded into sums): memory
is ``2 x elements x bands`` numbers (plus two per element for the intercepted sunlight), whatever
the photon count, instead of one row per block and per batch atom as the dense tallies keep.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _merge(atom, elem, absorbed, direct, order, S, Q, D, QD):
    """Add the events taken in ``order`` (sorted by atom, then element, stable) to the sums:
    per (atom, element) the events' total ``u``, then ``S += u``, ``Q += u^2`` (and ``D``,
    ``QD`` for the intercepted sunlight)."""
    nb = absorbed.shape[1]
    u = np.zeros(nb)
    n = order.shape[0]
    k = 0
    while k < n:
        i = order[k]
        a, e = atom[i], elem[i]
        for b in range(nb):
            u[b] = 0.0
        d = 0.0
        while k < n and atom[order[k]] == a and elem[order[k]] == e:
            j = order[k]
            for b in range(nb):
                u[b] += absorbed[j, b]
            d += direct[j]
            k += 1
        for b in range(nb):
            S[e, b] += u[b]
            Q[e, b] += u[b] * u[b]
        D[e] += d
        QD[e] += d * d


class ElementSums:
    """The per-element sums of a run of ``photons`` photons: ``S``, ``Q`` (E, nb) of the
    absorbed weight, ``D``, ``QD`` (E,) of the intercepted uncollided sunlight, and the last
    (partial) atom's totals, which the standard error weighs by that atom's photon count."""

    def __init__(self, photons: int, elements: int, nb: int, atom: int):
        self.photons = int(photons)
        self.atom = int(atom)
        self.natoms = -(-self.photons // self.atom)
        self.S = np.zeros((elements, nb))
        self.Q = np.zeros((elements, nb))
        self.D = np.zeros(elements)
        self.QD = np.zeros(elements)
        self.last = (np.zeros(0, np.int64), np.zeros((0, nb)), np.zeros(0))   # elements, absorbed, direct
        self.atoms_done = 0

    @property
    def nbytes(self) -> int:
        return int(self.S.nbytes + self.Q.nbytes + self.D.nbytes + self.QD.nbytes)

    def add(self, first_atom: int, events, atom_lo: int, atom_hi: int) -> None:
        """Merge the events of atoms ``atom_lo .. atom_hi - 1`` (global indices) of one batch
        whose first atom is ``first_atom``; ``events`` = ``(atom, element, absorbed, direct)``
        with the batch's atom indices. Atoms must arrive in order."""
        if atom_lo != self.atoms_done:
            raise RuntimeError(f"atoms {atom_lo}.. merged out of order (expected {self.atoms_done})")
        atom, elem, absorbed, direct = events
        g = atom + first_atom
        sel = np.flatnonzero((g >= atom_lo) & (g < atom_hi))
        order = sel[np.lexsort((elem[sel], g[sel]))]          # stable: each pair's events in kernel order
        _merge(g, elem, absorbed, direct, order, self.S, self.Q, self.D, self.QD)
        lastatom = self.natoms - 1
        if atom_lo <= lastatom < atom_hi:
            on = order[g[order] == lastatom]
            e, inv = np.unique(elem[on], return_inverse=True)
            tot = np.zeros((e.size, absorbed.shape[1]))
            np.add.at(tot, inv, absorbed[on])
            dt = np.zeros(e.size)
            np.add.at(dt, inv, direct[on])
            self.last = (e, tot, dt)
        self.atoms_done = atom_hi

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

    def stats(self):
        """``(absorbed mean (E, nb), its standard error, intercepted sunlight mean (E,), its
        standard error)``, per photon (fractions of the incident irradiance)."""
        photons = min(self.photons, self.atoms_done * self.atom)
        e, u, d = self.last
        m, s = self._stats(self.S, self.Q, e, u, photons)
        md, sd = self._stats(self.D[:, None], self.QD[:, None], e, d[:, None], photons)
        return m, s, md[:, 0], sd[:, 0]
