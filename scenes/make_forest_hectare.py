"""Write the placements of ``forest_hectare.toml``: a mixed hectare of maples, oaks and spruces.

    python3 scenes/make_forest_hectare.py [--trees 500] [--size 100] [--out scenes] [--force]

Trees stand at random positions at least ``--spacing`` metres apart (dart throwing: a candidate
closer than that to a tree already placed is drawn again), each species a share of the trees,
each tree turned at random about its stem, scaled by a lognormal factor (median 1, 12 % spread,
within 0.7-1.3) and leaning a few degrees toward a random azimuth. The three CSV files
(``forest_hectare_<species>.csv``: ``id, x, y, z, rotation, scale, tilt, tilt_azimuth``) are what
the scene's ``placements`` read; the ids run over the whole stand, so a tree's id names it in
``absorption_by_placement`` whatever its species. The same arguments give the same files (a
fixed seed). Existing files are kept unless ``--force``.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

SPECIES = (("maples", 0.36), ("oaks", 0.24), ("spruces", 0.40))
"""Species and their shares of the trees (the scene's instances entries, by name)."""


def positions(n: int, size: float, spacing: float, rng) -> np.ndarray:
    """``n`` points in ``[0, size)^2`` at least ``spacing`` apart on the periodic plot."""
    out = np.empty((0, 2))
    tries = 0
    while out.shape[0] < n:
        tries += 1
        if tries > 200 * n:
            raise SystemExit(f"cannot place {n} trees {spacing:g} m apart on {size:g} x {size:g} m: lower "
                             "--spacing or --trees")
        p = rng.uniform(0.0, size, 2)
        if out.shape[0]:
            d = np.abs(out - p)
            d = np.minimum(d, size - d)          # the plot is periodic: distances across the walls
            if np.min(np.hypot(d[:, 0], d[:, 1])) < spacing:
                continue
        out = np.vstack([out, p])
    return out


def stand(trees: int, size: float, spacing: float, seed: int) -> dict:
    """Per species, the rows ``(id, x, y, z, rotation, scale, tilt, tilt_azimuth)``."""
    rng = np.random.default_rng(seed)
    xy = positions(trees, size, spacing, rng)
    counts = [int(round(share * trees)) for _, share in SPECIES]
    counts[-1] = trees - sum(counts[:-1])
    species = np.repeat(np.arange(len(SPECIES)), counts)
    rng.shuffle(species)
    rotation = rng.uniform(0.0, 360.0, trees)
    scale = np.clip(np.exp(rng.normal(0.0, 0.12, trees)), 0.7, 1.3)
    tilt = np.abs(rng.normal(0.0, 3.0, trees))
    azimuth = rng.uniform(0.0, 360.0, trees)
    out = {}
    for k, (name, _) in enumerate(SPECIES):
        sel = np.flatnonzero(species == k)
        out[name] = [(int(i), xy[i, 0], xy[i, 1], 0.0, rotation[i], scale[i], tilt[i], azimuth[i]) for i in sel]
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", type=int, default=500)
    ap.add_argument("--size", type=float, default=100.0, help="plot side, m")
    ap.add_argument("--spacing", type=float, default=3.0, help="least distance between stems, m")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", default=os.path.dirname(os.path.abspath(__file__)))
    ap.add_argument("--prefix", default="forest_hectare")
    ap.add_argument("--force", action="store_true", help="overwrite existing files")
    a = ap.parse_args(argv)
    rows = stand(a.trees, a.size, a.spacing, a.seed)
    paths = {name: os.path.join(a.out, f"{a.prefix}_{name}.csv") for name in rows}
    there = [p for p in paths.values() if os.path.exists(p)]
    if there and not a.force:
        raise SystemExit(f"{', '.join(there)} exist: give --force to overwrite them, or another --out")
    os.makedirs(a.out, exist_ok=True)
    for name, r in rows.items():
        with open(paths[name], "w") as f:
            f.write(f"# {name} of {a.prefix}: written by scenes/make_forest_hectare.py --trees {a.trees} "
                    f"--size {a.size:g} --spacing {a.spacing:g} --seed {a.seed}\n")
            f.write("id,x,y,z,rotation,scale,tilt,tilt_azimuth\n")
            for row in r:
                f.write(f"{row[0]},{row[1]:.3f},{row[2]:.3f},{row[3]:g},{row[4]:.2f},{row[5]:.4f},{row[6]:.2f},"
                        f"{row[7]:.2f}\n")
        print(f"wrote {len(r)} {name} to {paths[name]}")


if __name__ == "__main__":
    main()
