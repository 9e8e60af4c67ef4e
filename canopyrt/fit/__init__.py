"""Fitting leaf BSDF models to goniometer measurements: ``from canopyrt.fit import ...``.

Measurements (format (1) dataset, CSV layout in :mod:`canopyrt.fit.measurements`):
:func:`read_measurements`, :func:`write_measurements`, :func:`measurement_directions`;
synthetic GRIT-T measurements from parameter spectra: :func:`synthetic_goniometer`.
"""

from .measurements import measurement_directions, read_measurements, write_measurements
from .synthetic import synthetic_goniometer

__all__ = [
    "read_measurements",
    "write_measurements",
    "measurement_directions",
    "synthetic_goniometer",
]
