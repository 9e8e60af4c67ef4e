"""Tree templates placed many times: one mesh held once, seen wherever a placement puts it.

A *template* is a mesh in its own frame (a tree standing at the origin, ``z`` up). A *placement*
maps it into the scene by the affine map

    world = t + s R local,        R = R_tilt(tilt, tilt_azimuth) R_z(rotation)

with ``t = (x, y, z)`` in metres, ``s > 0`` a uniform scale, ``R_z`` a turn by ``rotation``
degrees about the vertical (counterclockwise seen from above, as a mesh entry's ``rotate``) and
``R_tilt`` a lean of ``tilt`` degrees from the vertical toward the azimuth ``tilt_azimuth``
(degrees clockwise from north, ``+y``, as the sun's azimuth: the template's top moves that
way). ``R`` is a proper rotation, so a triangle's
right-hand normal maps to ``R n`` and its area to ``s^2`` times its area; the scale is uniform
so that normals stay normals.

The periodic plot (:mod:`canopyrt.trace.halo`): a ray travels inside the extended box
``[-h, Lx + h] x [-h, Ly + h]`` before it wraps. :func:`periodic_images` lists every copy
``t + (i Lx, j Ly, 0)`` of a placement whose bounds meet that box, so inside the box the
instances are exactly the infinite periodic stand: each piece of every tree is seen once, wherever
the tree stands (across a wall or a corner, or outside the plot altogether), and no light is lost
or counted twice. The tracer holds each template once (Embree's two-level BVH); memory grows with
the templates, not the trees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Placements", "PLACEMENT_COLUMNS", "read_placements", "rotation_matrices", "periodic_images",
           "placed_bounds", "describe"]

PLACEMENT_COLUMNS = ("x", "y", "z", "rotation", "scale", "tilt", "tilt_azimuth", "id")
"""The columns of a placements table: ``x``, ``y`` (m) required; ``z`` (m, default 0),
``rotation`` (deg, default 0), ``scale`` (default 1), ``tilt`` and ``tilt_azimuth`` (deg,
default 0), ``id`` (a whole number naming the tree in per-tree results; default: the row number
from 0)."""

MAX_PLACEMENTS = 10_000_000
"""Most placements one entry may have (each becomes up to a few Embree instances)."""


@dataclass(frozen=True)
class Placements:
    """Where a template stands: one row per tree (see the module docstring for the map).

    ``ids`` (N,) int64, ``xyz`` (N, 3) m, ``rotation``, ``tilt``, ``tilt_azimuth`` (N,) deg,
    ``scale`` (N,) > 0."""

    ids: np.ndarray
    xyz: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    tilt: np.ndarray
    tilt_azimuth: np.ndarray

    def __post_init__(self):
        n = self.ids.shape[0]
        for name in ("rotation", "scale", "tilt", "tilt_azimuth"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"placements: {name} must have one value per placement ({n})")
        if self.xyz.shape != (n, 3):
            raise ValueError(f"placements: xyz must have shape ({n}, 3), got {self.xyz.shape}")
        if n and not (np.all(np.isfinite(self.xyz)) and np.all(np.isfinite(self.rotation))
                      and np.all(np.isfinite(self.tilt)) and np.all(np.isfinite(self.tilt_azimuth))):
            raise ValueError("placements: coordinates and angles must be finite")
        if n and not np.all((self.scale > 0) & np.isfinite(self.scale)):
            raise ValueError("placements: every scale must be a finite number > 0")
        if np.unique(self.ids).size != n:
            raise ValueError("placements: ids must be distinct")

    @classmethod
    def of(cls, xyz, rotation=0.0, scale=1.0, tilt=0.0, tilt_azimuth=0.0, ids=None) -> "Placements":
        """Placements from arrays (scalars broadcast; ``ids`` default ``0 .. N-1``)."""
        p = np.atleast_2d(np.asarray(xyz, dtype=np.float64))
        if p.shape[1] == 2:
            p = np.column_stack([p, np.zeros(p.shape[0])])
        n = p.shape[0]

        def col(v):
            return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)))

        i = np.arange(n, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64).reshape(n)
        return cls(i, p, col(rotation), col(scale), col(tilt), col(tilt_azimuth))

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def linear(self) -> np.ndarray:
        """(N, 3, 3) linear parts ``s R``."""
        return self.scale[:, None, None] * self.rotations()

    def rotations(self) -> np.ndarray:
        """(N, 3, 3) rotations ``R``."""
        return rotation_matrices(self.rotation, self.tilt, self.tilt_azimuth)

    def apply(self, k: int, points: np.ndarray) -> np.ndarray:
        """``points`` (..., 3) of the template moved by placement ``k``."""
        return points @ self.linear()[k].T + self.xyz[k]


def _cos_sin(deg):
    """cos and sin of ``deg`` degrees (arrays), exact at multiples of 90 degrees."""
    d = np.asarray(deg, dtype=np.float64)
    r = np.radians(d)
    c, s = np.cos(r), np.sin(r)
    q = np.mod(d, 360.0)
    for at, (ce, se) in ((0.0, (1.0, 0.0)), (90.0, (0.0, 1.0)), (180.0, (-1.0, 0.0)), (270.0, (0.0, -1.0))):
        c = np.where(q == at, ce, c)
        s = np.where(q == at, se, s)
    return c, s


def rotation_matrices(rotation_deg, tilt_deg, tilt_azimuth_deg) -> np.ndarray:
    """(N, 3, 3) ``R_tilt R_z`` (module docstring). Multiples of 90 degrees are exact, so no
    turn and no tilt give the exact identity."""
    n = np.broadcast(np.asarray(rotation_deg), np.asarray(tilt_deg), np.asarray(tilt_azimuth_deg)).shape
    r, t, a = (np.broadcast_to(np.asarray(x, dtype=np.float64), n).ravel()
               for x in (rotation_deg, tilt_deg, tilt_azimuth_deg))
    cr, sr = _cos_sin(r)
    rz = np.zeros((r.size, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cr, -sr, sr, cr, 1.0
    # Rodrigues about the horizontal axis k = z x d, d = (sin a, cos a, 0) the compass
    # direction of the lean: z turns toward d
    ca, sa = _cos_sin(a)
    kx, ky = -ca, sa
    ct, st = _cos_sin(t)
    vt = 1.0 - ct
    rt = np.empty((r.size, 3, 3))
    rt[:, 0, 0] = ct + kx * kx * vt
    rt[:, 0, 1] = kx * ky * vt
    rt[:, 0, 2] = ky * st
    rt[:, 1, 0] = kx * ky * vt
    rt[:, 1, 1] = ct + ky * ky * vt
    rt[:, 1, 2] = -kx * st
    rt[:, 2, 0] = -ky * st
    rt[:, 2, 1] = kx * st
    rt[:, 2, 2] = ct
    return rt @ rz


def placed_bounds(lo, hi, placements: Placements) -> tuple[np.ndarray, np.ndarray]:
    """World bounds (N, 3) ``lo``, ``hi`` of a template with bounds ``lo``, ``hi`` (3,) under
    each placement: the box of the eight moved corners (it contains the moved mesh)."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    moved = np.einsum("nij,cj->nci", placements.linear(), corners) + placements.xyz[:, None, :]
    return moved.min(axis=1), moved.max(axis=1)


def periodic_images(lo, hi, plot, halo) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every periodic copy of N boxes (world bounds ``lo``, ``hi`` (N, 3)) that meets the
    extended box ``[-halo, Lx + halo] x [-halo, Ly + halo]`` (closed): ``(k, i, j)``, the
    box's index and the copy's shift ``(i Lx, j Ly)``, in placement order, then ``j``, then ``i``.
    A box touching the extended box only on its boundary is kept (the caller's rays may end
    there)."""
    lx, ly = float(plot[0]), float(plot[1])
    h = float(halo)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    # shifts with lo + i Lx <= Lx + h and hi + i Lx >= -h
    i0 = np.ceil((-h - hi[:, 0]) / lx).astype(np.int64)
    i1 = np.floor((lx + h - lo[:, 0]) / lx).astype(np.int64)
    j0 = np.ceil((-h - hi[:, 1]) / ly).astype(np.int64)
    j1 = np.floor((ly + h - lo[:, 1]) / ly).astype(np.int64)
    ni = np.maximum(i1 - i0 + 1, 0)
    nj = np.maximum(j1 - j0 + 1, 0)
    count = ni * nj
    total = int(count.sum())
    if total > 50 * MAX_PLACEMENTS:
        raise ValueError(f"the placements would need {total:,} periodic instances: trees far larger than "
                         "the plot, or a plot far smaller than the trees")
    k = np.repeat(np.arange(lo.shape[0]), count)
    r = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
    njk = np.repeat(ni, count)
    i = np.repeat(i0, count) + r % np.maximum(njk, 1)
    j = np.repeat(j0, count) + r // np.maximum(njk, 1)
    return k, i, j


def read_placements(full: str, where: str = "placements") -> Placements:
    """The placements table of a CSV file (columns :data:`PLACEMENT_COLUMNS`, a header line;
    ``#`` starts a comment). Raises ``ValueError`` saying which row and column are wrong."""
    import pandas as pd

    try:
        df = pd.read_csv(full, comment="#", skipinitialspace=True)
    except Exception as exc:  # noqa: BLE001 - any parser failure is the user's file
        raise ValueError(f"cannot read {full} as CSV ({exc})") from None
    df.columns = [str(c).strip() for c in df.columns]
    for c in df.columns:
        if c not in PLACEMENT_COLUMNS:
            from ..config.errors import closest
            raise ValueError(f"unknown column {c!r} in {full}{closest(c, PLACEMENT_COLUMNS)} (columns: "
                             f"{', '.join(PLACEMENT_COLUMNS)}; x and y required)")
    for c in ("x", "y"):
        if c not in df.columns:
            raise ValueError(f"{full} lacks the column {c!r}: give a header line such as "
                             "'x,y,z,rotation,scale' (m, m, m, deg, -)")
    if len(df) == 0:
        raise ValueError(f"{full} lists no placements")
    if len(df) > MAX_PLACEMENTS:
        raise ValueError(f"{full} lists {len(df):,} placements; at most {MAX_PLACEMENTS:,}")
    defaults = {"z": 0.0, "rotation": 0.0, "scale": 1.0, "tilt": 0.0, "tilt_azimuth": 0.0}
    cols = {}
    for c in ("x", "y", *defaults):
        if c not in df.columns:
            cols[c] = np.full(len(df), defaults[c])
            continue
        v = pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ValueError(f"row {bad[0] + 1} of {full}: {c} = {df[c].iloc[bad[0]]!r} is not a finite number")
        cols[c] = v
    bad = np.flatnonzero(cols["scale"] <= 0)
    if bad.size:
        raise ValueError(f"row {bad[0] + 1} of {full}: scale = {cols['scale'][bad[0]]:g} must be > 0")
    bad = np.flatnonzero(np.abs(cols["tilt"]) >= 90)
    if bad.size:
        raise ValueError(f"row {bad[0] + 1} of {full}: tilt = {cols['tilt'][bad[0]]:g} deg: a tree leans "
                         "less than 90 deg from the vertical")
    if "id" in df.columns:
        v = pd.to_numeric(df["id"], errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(v) | (v != np.round(v)))
        if bad.size:
            raise ValueError(f"row {bad[0] + 1} of {full}: id = {df['id'].iloc[bad[0]]!r} is not a whole number")
        ids = v.astype(np.int64)
        u, first, counts = np.unique(ids, return_index=True, return_counts=True)
        if np.any(counts > 1):
            dup = int(u[counts > 1][0])
            rows = np.flatnonzero(ids == dup)[:2] + 1
            raise ValueError(f"{full}: id {dup} is given twice (rows {rows[0]} and {rows[1]}); ids name trees "
                             "in per-tree results and must be distinct")
    else:
        ids = np.arange(len(df), dtype=np.int64)
    return Placements(ids, np.column_stack([cols["x"], cols["y"], cols["z"]]), cols["rotation"], cols["scale"],
                      cols["tilt"], cols["tilt_azimuth"])


def describe(placements: Placements) -> str:
    """One line: how many, and the range of their scales and turns."""
    s = placements.scale
    n = len(placements)
    out = f"{n:,} placement{'s' if n != 1 else ''}"
    if n and (s.min() != 1.0 or s.max() != 1.0):
        out += f", scale {s.min():.3g}-{s.max():.3g}"
    if n and np.any(placements.tilt != 0):
        out += f", tilted up to {np.abs(placements.tilt).max():.3g} deg"
    return out

