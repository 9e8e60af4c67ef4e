"""Photosynthetically active radiation (400-700 nm): photon units and band weights.

A scene that gives the incident PPFD (``[illumination] ppfd``, umol m-2 s-1 on a horizontal
plane) and/or the incident spectrum (``spectrum``: ``"flat"`` = equal photon flux per nm, the
built-in ``"astm_g173_global"`` or ``"astm_g173_direct"`` (ASTM G173-03 from pvlib), or a
two-column table of spectral irradiance, nm and W m-2 nm-1) gets PPFD results: each band's
incident photon flux ``Q_b`` (umol m-2 s-1) weights that band's fraction, so a map's PPFD is
``sum_b fraction_b Q_b``.
"""

from __future__ import annotations

import numpy as np

from ..constants import LIGHT_SPEED

PAR_RANGE = (400.0, 700.0)
"""nm."""
H = 6.62607015e-34        # J s (exact, SI 2019)
C = LIGHT_SPEED * 1e9     # m / s (exact: the same double as 2.99792458e8)
NA = 6.02214076e23        # 1 / mol (exact)
UMOL_PER_J_NM = 1e-9 / (H * C) / NA * 1e6
"""Photon flux (umol s-1) of 1 W at 1 nm wavelength: multiply by the wavelength in nm
(about 4.6 umol J-1 at 550 nm)."""


def reference_spectrum(name: str):
    """``(wavelength nm, W m-2 nm-1)`` of a built-in reference spectrum: ``"astm_g173_global"``
    or ``"astm_g173_direct"``, the ASTM G173-03 tables that pvlib ships (read from its package
    data: no network)."""
    from pvlib.spectrum import get_reference_spectra

    column = {"astm_g173_global": "global", "astm_g173_direct": "direct"}[name]
    table = get_reference_spectra(standard="ASTM G173-03")
    return (np.asarray(table.index, dtype=np.float64), np.asarray(table[column], dtype=np.float64))


def photon_flux_density(wavelength_nm, irradiance_w_m2_nm):
    """Spectral irradiance (W m-2 nm-1) to spectral photon flux density (umol m-2 s-1 nm-1)."""
    return np.asarray(irradiance_w_m2_nm, dtype=np.float64) * np.asarray(wavelength_nm, dtype=np.float64) \
        * UMOL_PER_J_NM


def band_photon_flux(centres, widths, spectrum=None, ppfd=None, samples: int = 64) -> np.ndarray:
    """Incident photon flux (umol m-2 s-1) in each band's part of 400-700 nm.

    ``spectrum``: ``None`` or ``"flat"`` (equal photon flux per nm), or ``(wavelength nm, W m-2
    nm-1)`` arrays (linear interpolation, integrated with ``samples`` points per band).
    ``ppfd``: scale so the bands sum to it (required for ``"flat"``)."""
    c = np.asarray(centres, dtype=np.float64)
    w = np.asarray(widths, dtype=np.float64)
    lo = np.maximum(c - w / 2, PAR_RANGE[0])
    hi = np.minimum(c + w / 2, PAR_RANGE[1])
    span = np.clip(hi - lo, 0.0, None)
    if spectrum is None or (isinstance(spectrum, str) and spectrum == "flat"):
        q = span.copy()                                   # photons per nm constant
    else:
        lam_t, e_t = (np.asarray(a, dtype=np.float64) for a in spectrum)
        q = np.zeros_like(span)
        for b in np.nonzero(span > 0)[0]:
            x = np.linspace(lo[b], hi[b], samples)
            q[b] = np.trapezoid(photon_flux_density(x, np.interp(x, lam_t, e_t)), x)
    if ppfd is not None:
        tot = q.sum()
        q = q * (float(ppfd) / tot) if tot > 0 else q
    elif spectrum is None or isinstance(spectrum, str):
        raise ValueError("a flat spectrum needs the incident ppfd to set its level")
    return q


def covers_par(centres, widths) -> bool:
    """Whether the bands tile 400-700 nm without a gap."""
    c = np.asarray(centres, dtype=np.float64)
    w = np.asarray(widths, dtype=np.float64)
    lo, hi = c - w / 2, c + w / 2
    order = np.argsort(lo)
    reach = PAR_RANGE[0]
    for a, b in zip(lo[order], hi[order]):
        if a > reach + 1e-9:
            break
        reach = max(reach, b)
    return reach >= PAR_RANGE[1] - 1e-9
