"""Tree crowns: ellipsoids, cones and cylinders standing on a base height."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CROWN_SHAPES = ("ellipsoid", "cone", "cylinder")


@dataclass(frozen=True)
class Crown:
    """A crown of ``shape`` centred on ``(x, y)``, from height ``base`` to ``base + height``
    (metres), of horizontal ``radius`` (metres; a cone's radius is at its base)."""

    shape: str
    x: float
    y: float
    base: float
    height: float
    radius: float

    def __post_init__(self):
        if self.shape not in CROWN_SHAPES:
            raise ValueError(f"unknown crown shape {self.shape!r}: use one of {CROWN_SHAPES}")
        if not (self.radius > 0 and self.height > 0 and self.base >= 0):
            raise ValueError(f"crown needs radius > 0, height > 0 and base >= 0 (metres), got "
                             f"radius={self.radius}, height={self.height}, base={self.base}")

    @property
    def volume(self) -> float:
        """Crown volume, m^3."""
        v = math.pi * self.radius ** 2 * self.height
        return {"ellipsoid": 2.0 / 3.0, "cone": 1.0 / 3.0, "cylinder": 1.0}[self.shape] * v

    def radius_at(self, z) -> np.ndarray:
        """Horizontal radius of the crown at height ``z`` (0 outside its vertical extent)."""
        z = np.asarray(z, dtype=np.float64)
        s = (z - self.base) / self.height  # 0 at the base, 1 at the top
        inside = (s >= 0.0) & (s <= 1.0)
        if self.shape == "ellipsoid":
            r = self.radius * np.sqrt(np.clip(1.0 - (2.0 * s - 1.0) ** 2, 0.0, None))
        elif self.shape == "cone":
            r = self.radius * (1.0 - s)
        else:
            r = np.full_like(s, self.radius)
        return np.where(inside, r, 0.0)

    def contains(self, points) -> np.ndarray:
        """Whether each of ``points`` (n, 3) lies inside the crown (boundary included)."""
        p = np.asarray(points, dtype=np.float64)
        z = p[..., 2]
        s = (z - self.base) / self.height
        inside_z = (s >= 0.0) & (s <= 1.0)
        d2 = (p[..., 0] - self.x) ** 2 + (p[..., 1] - self.y) ** 2
        r = self.radius_at(z)
        return inside_z & (d2 <= r * r)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniformly distributed in the crown's volume, (n, 3)."""
        out = np.empty((0, 3))
        accept = self.volume / (math.pi * self.radius ** 2 * self.height)
        while out.shape[0] < n:
            m = int((n - out.shape[0]) / accept * 1.1) + 16
            r = self.radius * np.sqrt(rng.random(m))
            phi = 2.0 * math.pi * rng.random(m)
            z = self.base + self.height * rng.random(m)
            p = np.column_stack([self.x + r * np.cos(phi), self.y + r * np.sin(phi), z])
            out = np.vstack([out, p[self.contains(p)]])
        return out[:n]
