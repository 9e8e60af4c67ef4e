"""Fitting leaf BSDF models to goniometer measurements: ``from canopyrt.fit import fit_btdf``.

* Measurements (CSV layout in :mod:`canopyrt.fit.measurements`): :func:`read_measurements`,
  :func:`write_measurements`, :func:`measurement_directions`; synthetic GRIT-T measurements from
  parameter spectra: :func:`synthetic_goniometer`.
* Fits per wavelength (Levenberg-Marquardt, Roth et al. 2021 eq. 31): :func:`fit_btdf` for
  transmittance factors (dual-microfacet BTDF), :func:`fit_brdf` for reflectance factors
  (Lambertian + GGX lobe); reports: :func:`canopyrt.fit.report.fit_report`; which parameters the
  views cannot identify: :func:`identifiability`.
"""

from .brdf import fit_brdf
from .btdf import fit_btdf
from .identifiability import IdentifiabilityWarning, identifiability
from .measurements import measurement_directions, read_measurements, write_measurements
from .synthetic import synthetic_goniometer

__all__ = [
    "fit_btdf",
    "fit_brdf",
    "read_measurements",
    "write_measurements",
    "measurement_directions",
    "synthetic_goniometer",
    "identifiability",
    "IdentifiabilityWarning",
]
