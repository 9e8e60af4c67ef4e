"""The bi-Lambertian leaf: the usual assumption of canopy models, and the baseline."""

from __future__ import annotations

import numpy as np

from .base import BSDF, band_table
from .kernels import dispatch


class Lambertian(BSDF):
    """Diffuse reflectance per side and one diffuse transmittance (all in [0, 1]).

    ``rho``: reflectance for light arriving on the front (``+z``, adaxial) side, ``wi.z > 0``;
    ``rho_back``: for light arriving on the back (``-z``, abaxial) side, ``wi.z < 0``
    (``None``: the same as ``rho``, the classic bi-Lambertian leaf); ``tau``: transmittance, the
    same from both sides (reciprocity). ``f = r / pi`` for reflection, with ``r`` the lit side's
    reflectance (``wi`` and ``wo`` on the same side, so ``f(wi, wo) = f(wo, wi)``), and
    ``tau / pi`` for transmission. ``rho + tau`` and ``rho_back + tau`` must not exceed 1.
    Parameters are scalars or arrays over bands.
    """

    _model = dispatch.LAMBERTIAN

    def __init__(self, rho, tau=0.0, rho_back=None):
        if rho_back is None:
            table, self._scalar = band_table(("rho", rho, 0.0, 1.0, False), ("tau", tau, 0.0, 1.0, False))
            table = np.hstack([table, table[:, :1]])
        else:
            table, self._scalar = band_table(("rho", rho, 0.0, 1.0, False), ("tau", tau, 0.0, 1.0, False),
                                             ("rho_back", rho_back, 0.0, 1.0, False))
        self._P = np.ascontiguousarray(table)
        for name, k in (("rho", 0), ("rho_back", 2)):
            s = self._P[:, k] + self._P[:, 1]
            if np.any(s > 1.0):
                b = int(np.argmax(s))
                raise ValueError(
                    f"{name} + tau = {s[b]:.6g} > 1 in band {b} ({name}={self._P[b, k]}, "
                    f"tau={self._P[b, 1]}): a leaf cannot scatter more than it receives; "
                    f"lower {name} or tau so that {name} + tau <= 1")

    def _get(self, k):
        return float(self._P[0, k]) if self._scalar else self._P[:, k].copy()

    @property
    def rho(self):
        """Diffuse reflectance per band for light on the front (``+z``) side."""
        return self._get(0)

    @property
    def tau(self):
        """Diffuse transmittance per band (the same from both sides)."""
        return self._get(1)

    @property
    def rho_back(self):
        """Diffuse reflectance per band for light on the back (``-z``) side."""
        return self._get(2)

    def __repr__(self):
        two_sided = bool(np.any(self._P[:, 2] != self._P[:, 0]))
        back = f", rho_back={self.rho_back!r}" if two_sided else ""
        return f"Lambertian(rho={self.rho!r}, tau={self.tau!r}{back})"
