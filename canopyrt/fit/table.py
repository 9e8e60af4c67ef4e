"""A long measurement table, read chunk by chunk into the dense (view, wavelength) grid.

Invariant: memory grows with the grid of distinct views and wavelengths (two float64 arrays of
``views x wavelengths``: the sums and counts that average repeated rows), never with the number
of rows; a table is read in chunks of :data:`CHUNK_ROWS` rows and each chunk is checked, cleaned
and added to the grid before the next is read. The result does not depend on the chunk size:
the checks are per row, the warnings count over the whole table (each said once, at the end, in
the order of the checks), and the grid is sorted at the end (views by ``(sample, theta_i,
theta_o, phi_o)``, wavelengths ascending).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

CHUNK_ROWS = 500_000
"""Rows read and checked at a time."""


class TableReader:
    """Add chunks (:class:`pandas.DataFrame` s with the long table's columns) with :meth:`add`;
    :meth:`finish` returns ``(views, wavelengths, values)`` after saying, through ``warn``, what
    was dropped, kept or averaged. ``where``: the table's name in messages; ``keys``, ``angles``,
    ``missing_text``, ``layout``, ``unit``: the measurement format's (from
    :mod:`canopyrt.fit.measurements`)."""

    def __init__(self, where, quantity, keys, angles, missing_text, layout, unit, warn):
        self.where, self.quantity, self.keys, self.angles = where, quantity, keys, angles
        self.missing_text, self.layout, self.unit, self.warn = missing_text, layout, unit, warn
        self.q = None
        self.total = 0
        self.n_missing = self.n_notnum = self.n_wavelength = self.n_infinite = self.n_negative = 0
        self.n_angles = {k: 0 for k in angles}
        self.n_out = 0                         # rows with any angle out of range
        self.negative_min = np.inf
        self.examples = {}                     # column -> first non-numeric texts
        self.bad = {}                          # column -> (non-numeric, not missing) counts
        self.view_index, self.views = {}, []
        self.wl_index, self.wls = {}, []
        self.sums = np.zeros((0, 0))
        self.species = {}                      # sample -> species (an optional column)
        self.counts = np.zeros((0, 0))

    # ------------------------------------------------------------------ columns and numbers

    def _columns(self, df):
        from .measurements import _pick_quantity

        df = df.copy()
        df.columns = [str(c).strip().lower() for c in df.columns]
        if df.columns.duplicated().any():
            dup = sorted(set(df.columns[df.columns.duplicated()]))
            raise ValueError(f"{self.where}: columns {dup} appear more than once")
        if self.q is None:
            self.q = _pick_quantity(set(df.columns), self.quantity, self.where)
        missing = [k for k in self.keys if k not in df.columns]
        if missing:
            raise ValueError(f"{self.where} lacks the columns {missing}; found columns {list(df.columns)}; "
                             f"{self.layout}")
        extra = ["species"] if "species" in df.columns else []
        return df[list(self.keys) + [self.q] + extra].reset_index(drop=True)

    def _numbers(self, df):
        """Sample names as text; the other columns as float64; masks of missing and non-numeric."""
        codes, uniques = pd.factorize(df["sample"], use_na_sentinel=True)
        names = np.array([str(u).strip() for u in uniques] + [""], dtype=object)
        missing = (codes < 0) | (names[codes] == "")
        cols = {"sample": names[codes]}
        notnum = np.zeros(len(df), dtype=bool)
        for k in self.keys[1:] + (self.q,):
            col = df[k]
            if col.dtype.kind in "fiu":
                num = col.to_numpy(dtype=np.float64)
                na = np.isnan(num)
                bad = np.zeros(len(df), dtype=bool)
            else:
                num = pd.to_numeric(col, errors="coerce").to_numpy(dtype=np.float64, copy=True)
                na = pd.isna(col).to_numpy().copy()
                bad = np.zeros(len(df), dtype=bool)
                retry = np.isnan(num) & ~na
                if retry.any():  # text with spaces, missing-value markers, or not a number
                    text = col[retry].astype(str).str.strip()
                    marker = text.str.lower().isin(self.missing_text).to_numpy()
                    again = pd.to_numeric(text.where(~marker, "nan"), errors="coerce").to_numpy(dtype=np.float64)
                    num[retry] = again
                    na[retry] = marker
                    bad[retry] = ~marker & np.isnan(again)
                if bad.any() and k not in self.examples:
                    self.examples[k] = list(col[bad].iloc[:3])
            b, n = self.bad.get(k, (0, 0))
            self.bad[k] = (b + int(bad.sum()), n + int((~na).sum()))
            missing |= na
            notnum |= bad
            cols[k] = num
        return cols, missing, notnum & ~missing

    # ------------------------------------------------------------------ one chunk

    def add(self, df) -> None:
        """Check, clean and add one chunk of rows."""
        df = self._columns(df)
        self.total += len(df)
        if len(df) == 0:
            return
        cols, missing, notnum = self._numbers(df)
        keep = ~(missing | notnum)
        self.n_missing += int(missing.sum())
        self.n_notnum += int(notnum.sum())
        ti, to, po = (cols[k] for k in self.angles)
        po = np.where(po == 360.0, 0.0, po)
        cols[self.angles[2]] = po
        out = np.zeros(len(df), dtype=bool)
        for k, ok in ((self.angles[0], (ti >= 0) & (ti < 90)), (self.angles[1], (to >= 0) & (to < 90)),
                      (self.angles[2], (po >= 0) & (po <= 360))):
            self.n_angles[k] += int((~ok & keep).sum())
            out |= ~ok
        self.n_out += int((out & keep).sum())
        keep &= ~out
        wl = cols["wavelength"]
        badwl = ~(np.isfinite(wl) & (wl > 0)) & keep
        self.n_wavelength += int(badwl.sum())
        keep &= ~badwl
        val = cols[self.q]
        inf = ~np.isfinite(val) & keep
        self.n_infinite += int(inf.sum())
        keep &= ~inf
        neg = keep & (val < 0)
        if neg.any():
            self.n_negative += int(neg.sum())
            self.negative_min = min(self.negative_min, float(val[neg].min()))
        if keep.any():
            if "species" in df.columns:
                self._species(cols["sample"][keep], df["species"].to_numpy()[keep])
            self._accumulate(cols["sample"][keep], ti[keep], to[keep], po[keep], wl[keep], val[keep])

    def _species(self, sample, species):
        pairs = pd.DataFrame({"s": sample, "k": pd.Series(species).astype(str).str.strip().to_numpy()})
        for s_, k in pairs.drop_duplicates().itertuples(index=False):
            if self.species.setdefault(s_, k) != k:
                raise ValueError(f"{self.where}: sample {s_!r} is listed under two species, "
                                 f"{self.species[s_]!r} and {k!r}: one per sample")

    def _accumulate(self, sample, ti, to, po, wl, val):
        views = pd.MultiIndex.from_arrays([sample, ti, to, po])
        vcodes, vuniq = pd.factorize(views)
        vmap = np.empty(len(vuniq), dtype=np.int64)
        for j, key in enumerate(vuniq):
            vmap[j] = self.view_index.setdefault(key, len(self.view_index))
            if vmap[j] == len(self.views):
                self.views.append(key)
        wcodes, wuniq = pd.factorize(wl)
        wmap = np.empty(len(wuniq), dtype=np.int64)
        for j, w in enumerate(wuniq):
            wmap[j] = self.wl_index.setdefault(float(w), len(self.wl_index))
            if wmap[j] == len(self.wls):
                self.wls.append(float(w))
        nv, nw = len(self.views), len(self.wls)
        if self.sums.shape[0] < nv or self.sums.shape[1] < nw:          # grow a full side by doubling
            shape = tuple(have if have >= need else max(need, 2 * have)
                          for have, need in zip(self.sums.shape, (nv, nw)))
            for name in ("sums", "counts"):
                old = getattr(self, name)
                new = np.zeros(shape)
                new[: old.shape[0], : old.shape[1]] = old
                setattr(self, name, new)
        gv, gw = vmap[vcodes], wmap[wcodes]
        np.add.at(self.sums, (gv, gw), val)
        np.add.at(self.counts, (gv, gw), 1.0)

    # ------------------------------------------------------------------ the end

    def finish(self):
        """Say what was done (warnings), and return ``(views, wavelengths, values)``: per view
        ``(sample, theta_i, theta_o, phi_o)``, sorted; wavelengths ascending; values
        ``(view, wavelength)``, the mean of repeated rows, NaN where not measured."""
        where, total, q = self.where, self.total, self.q
        if total == 0:
            raise ValueError(f"{where} holds no measurements (no rows): {self.layout}")
        for k, (bad, numbered) in self.bad.items():
            if bad and bad == numbered:
                raise ValueError(f"{where}: column {k!r} holds no numbers (e.g. {self.examples.get(k, [])}); "
                                 f"it must be numeric ({self.unit(k)}, with '.' as the decimal point)")
        dropped = []

        def said(k, reason):
            if k:
                self.warn(f"{where}: dropped {k} of {total} rows {reason}")
                dropped.append((k, reason))

        said(self.n_missing, "with missing (NaN or empty) values")
        if self.n_notnum:
            desc = "; ".join(f"{k}: e.g. {v}" for k, v in self.examples.items())
            said(self.n_notnum, f"with non-numeric values ({desc})")
        rng = {self.angles[0]: "[0, 90)", self.angles[1]: "[0, 90)", self.angles[2]: "[0, 360]"}
        if self.n_out:
            reasons = ", ".join(f"{n} with {k} outside {rng[k]} deg" for k, n in self.n_angles.items() if n)
            said(self.n_out, f"with angles out of range ({reasons})")
        said(self.n_wavelength, "with a wavelength that is not a positive number of nm")
        said(self.n_infinite, f"with an infinite {q}")
        if self.n_negative:
            # noise at absorbing wavelengths makes small negative readings legitimate: dropping them
            # would bias the fit upward there, so they are kept as measured
            self.warn(f"{where}: kept {self.n_negative} of {total} rows with a negative {q} "
                      f"(as low as {self.negative_min:.3g}): instrument noise at low signal is fitted "
                      "as measured; remove such rows first if they are errors")
        if not self.views:
            why = "; ".join(f"{k} {r}" for k, r in dropped)
            raise ValueError(f"{where}: no valid measurement is left after dropping all {total} rows "
                             f"({why}); fix the data: {self.layout}")
        nv, nw = len(self.views), len(self.wls)
        sums, counts = self.sums[:nv, :nw], self.counts[:nv, :nw]
        rep = counts > 1
        if rep.any():
            self.warn(f"{where}: {int(counts[rep].sum())} rows repeat {int(rep.sum())} (sample, theta_i, "
                      f"theta_o, phi_o, wavelength) combinations; their {q} values were averaged")
        order = sorted(range(nv), key=lambda j: self.views[j])
        worder = np.argsort(np.asarray(self.wls))
        with np.errstate(invalid="ignore", divide="ignore"):
            values = np.where(counts > 0, sums / np.where(counts > 0, counts, 1.0), np.nan)
        values = values[np.asarray(order)][:, worder]
        return [self.views[j] for j in order], np.asarray(self.wls)[worder], values
