"""The bi-Lambertian leaf: the usual assumption of canopy models, and the baseline."""

from __future__ import annotations

import numpy as np

from .base import BSDF, band_table
from .kernels import dispatch


class Lambertian(BSDF):
    """Diffuse reflectance ``rho`` and diffuse transmittance ``tau`` (both in [0, 1]).

    ``f = rho / pi`` on the lit side and ``tau / pi`` on the other; the same from either side.
    Parameters are scalars or arrays over bands.
    """

    _model = dispatch.LAMBERTIAN

    def __init__(self, rho, tau=0.0):
        self._P, self._scalar = band_table(("rho", rho, 0.0, 1.0, False), ("tau", tau, 0.0, 1.0, False))
        s = self._P[:, 0] + self._P[:, 1]
        if np.any(s > 1.0):
            b = int(np.argmax(s))
            raise ValueError(
                f"rho + tau = {s[b]:.6g} > 1 in band {b} (rho={self._P[b, 0]}, tau={self._P[b, 1]}): "
                "a leaf cannot scatter more than it receives")

    @property
    def rho(self):
        """Diffuse reflectance per band."""
        return float(self._P[0, 0]) if self._scalar else self._P[:, 0].copy()

    @property
    def tau(self):
        """Diffuse transmittance per band."""
        return float(self._P[0, 1]) if self._scalar else self._P[:, 1].copy()

    def __repr__(self):
        return f"Lambertian(rho={self.rho!r}, tau={self.tau!r})"
