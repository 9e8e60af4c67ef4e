"""The scene's bands and the per-band values materials are given in."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SceneError
from .reader import Node


@dataclass(frozen=True)
class Spectral:
    """Band centres ``wavelengths`` (nm, increasing) and band ``widths`` (nm, or ``None``
    when the scene gives centres only)."""

    wavelengths: np.ndarray
    widths: np.ndarray | None

    @property
    def nbands(self) -> int:
        return int(self.wavelengths.size)

    def to_dict(self) -> dict:
        d = {"bands": self.wavelengths.tolist()}
        if self.widths is not None:
            d["widths"] = self.widths.tolist()
        return d


MAX_BANDS = 10000


def parse_spectral(node: Node) -> Spectral:
    """``[spectral]``: ``bands = [...]`` (centres, nm, optional ``widths``) or
    ``range = [start, stop, step]``: bands of width ``step`` tiling ``[start, stop]``, centred at
    ``start + step/2, ..., stop - step/2`` (so ``[400, 700, 10]`` is 30 bands, 405..695 nm)."""
    node.allow("bands", "range", "widths")
    if node.has("bands") == node.has("range"):
        raise node.error(None, "give either bands = [centres in nm] or range = [start, stop, step] "
                               "(nm), not " + ("both" if node.has("bands") else "neither"))
    if node.has("bands"):
        lam = np.asarray(node.floats("bands", lo=0.0, lo_open=True, unit="nm"), dtype=np.float64)
        if lam.size == 0:
            raise node.error("bands", "is empty: list at least one band centre in nm")
        if np.any(np.diff(lam) <= 0):
            i = int(np.argmax(np.diff(lam) <= 0))
            raise node.error("bands", f"must be strictly increasing, but {lam[i + 1]:g} nm follows "
                                      f"{lam[i]:g} nm: sort them and remove duplicates")
        widths = None
        if node.has("widths"):
            w = node.floats("widths", lo=0.0, lo_open=True, unit="nm")
            if len(w) == 1:
                w = w * lam.size
            if len(w) != lam.size:
                raise node.error("widths", f"has {len(w)} values for {lam.size} bands: give one "
                                           "width per band, or a single width for all")
            widths = np.asarray(w, dtype=np.float64)
    else:
        if node.has("widths"):
            raise node.error("widths", "comes from range's step; remove widths or use bands = [...]")
        start, stop, step = node.floats("range", length=3, lo=0.0,
                                        hint="range = [start, stop, step] in nm")
        if not (stop > start and step > 0):
            raise node.error("range", f"needs stop > start and step > 0, got [{start:g}, {stop:g}, "
                                      f"{step:g}]")
        n = (stop - start) / step
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise node.error("range", f"step {step:g} nm does not divide {start:g}-{stop:g} nm into "
                                      "whole bands: choose a step that divides the range")
        n = int(round(n))
        if n > MAX_BANDS:
            raise node.error("range", f"gives {n} bands (more than {MAX_BANDS}): use a larger step")
        lam = start + step * (np.arange(n) + 0.5)
        widths = np.full(n, step)
    if lam.size > MAX_BANDS:
        raise node.error("bands", f"has {lam.size} bands (more than {MAX_BANDS})")
    return Spectral(lam, widths)


def spectral_values(node: Node, key: str, wavelengths: np.ndarray, default=None, *,
                    lo: float = 0.0, hi: float = 1.0, what: str = "value"):
    """Per-band values of ``key``: a number (all bands), a list (one per band) or a two-column
    table file (wavelength in nm, value), interpolated linearly at the band centres.

    Returns ``(values (nbands,), source)``: ``source`` is the resolved table path or ``None``.
    """
    nb = wavelengths.size
    if not node.has(key):
        if default is None:
            node.require(key, f"{what}: a number, a list with one per band, or a table file")
        return np.full(nb, float(default)), None
    v = node.raw(key)
    path = node.key(key)
    if isinstance(v, str):
        full = node.resolve_file(path, v, what=f"{what} table")
        table = read_table(path, full)
        lam_t, val_t = table[:, 0], table[:, 1]
        outside = (wavelengths < lam_t[0]) | (wavelengths > lam_t[-1])
        if np.any(outside):
            b = wavelengths[outside][0]
            raise SceneError(path, f"band {b:g} nm is outside the table's range {lam_t[0]:g}-"
                                   f"{lam_t[-1]:g} nm in {v!r}: extend the table or change the bands")
        vals = np.interp(wavelengths, lam_t, val_t)
        bad = (vals < lo) | (vals > hi)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise SceneError(path, f"{what} {vals[i]:.6g} at {wavelengths[i]:g} nm (from {v!r}) is "
                                   f"outside [{lo:g}, {hi:g}]; fix the table (fractions, not percent)")
        return vals, full
    if isinstance(v, (list, tuple)):
        vals = node.floats(key, lo=lo, hi=hi)
        if len(vals) != nb:
            raise SceneError(path, f"has {len(vals)} values but the scene has {nb} bands: give one "
                                   "per band (or one number for all bands)")
        return np.asarray(vals, dtype=np.float64), None
    return np.full(nb, node.float(key, lo=lo, hi=hi)), None


def read_table(path: str, full: str) -> np.ndarray:
    """A two-column numeric table (wavelength nm, value): comma, semicolon, tab or space
    separated, ``#`` comments, an optional header line. Rows sorted by wavelength."""
    rows = []
    try:
        with open(full, encoding="utf-8") as fh:
            for lineno, line in enumerate(fh, 1):
                line = line.split("#", 1)[0].strip()
                if not line:
                    continue
                parts = line.replace(",", " ").replace(";", " ").replace("\t", " ").split()
                try:
                    nums = [float(p) for p in parts]
                except ValueError:
                    if not rows:
                        continue  # header line
                    raise SceneError(path, f"line {lineno} of {full} is not numeric: {line!r}") from None
                if len(nums) < 2:
                    raise SceneError(path, f"line {lineno} of {full} has {len(nums)} column(s); the "
                                           "table needs two: wavelength (nm) and value")
                rows.append(nums[:2])
    except UnicodeDecodeError:
        raise SceneError(path, f"{full} is not a text table: give a two-column text file "
                               "(wavelength in nm, value)") from None
    if len(rows) < 1:
        raise SceneError(path, f"{full} holds no numeric rows: give two columns, wavelength (nm) and value")
    t = np.asarray(rows, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise SceneError(path, f"{full} contains non-finite numbers")
    t = t[np.argsort(t[:, 0], kind="stable")]
    if np.any(np.diff(t[:, 0]) == 0):
        raise SceneError(path, f"{full} lists a wavelength twice: keep one row per wavelength")
    return t
