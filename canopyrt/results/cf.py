"""The CF conventions (CF-1.10) of result files: what readers of NetCDF in the field expect.

Invariant: in a result canopyrt writes, every ``units`` attribute is one a CF unit parser
(UDUNITS-2) accepts, with what a dimensionless ``"1"`` is a fraction of said in ``comment``;
every variable and coordinate has a ``long_name`` (or a ``standard_name``); every standard
error ``<var>_stderr`` is named in its variable's ``ancillary_variables``; the plot's axes carry
``axis`` (X east, Y north; the height of the absorption profile Z, ``positive = "up"``); band
centres are ``radiation_wavelength``; flags are integers with ``flag_values`` and
``flag_meanings``, never booleans. :func:`conform` applies what the writers of single variables
cannot know (the links between variables, the global ``Conventions``) and is the last step before
a result is handed out.
"""

from __future__ import annotations

import numpy as np

CONVENTIONS = "CF-1.10"

FRACTION = "fraction of the incident horizontal irradiance"
"""What the dimensionless fluxes of the sun/sky pass are a fraction of (their ``comment``)."""

RECEIVED = "received energy over the energy the pulse emitted"
"""What the dimensionless lidar waveforms and energies are (their ``comment``)."""

WAVELENGTH = {"units": "nm", "standard_name": "radiation_wavelength"}

STANDARD_NAMES = {"canopy_reflectance": "surface_albedo",
                  "ground_ppfd": "surface_downwelling_photosynthetic_photon_flux_in_air"}
"""CF standard names of the scene-wide variables that have one (the canopy's top is CF's
"surface", the lower boundary of the atmosphere; the ground PPFD is at the soil surface under
the canopy, the only height CF names a PPFD for). A ``brf`` sensor's BRF (no diffuse light) is
``surface_bidirectional_reflectance`` (:mod:`canopyrt.sensors.brf`); an experiment's sun-angle
axes are ``solar_zenith_angle`` and ``solar_azimuth_angle``."""


def x_axis(long_name: str) -> dict:
    return {"units": "m", "axis": "X", "long_name": long_name}


def y_axis(long_name: str) -> dict:
    return {"units": "m", "axis": "Y", "long_name": long_name}


def flag(da, meaning: str, long_name: str):
    """A boolean DataArray as a CF flag: int8 0/1 with ``flag_values`` and ``flag_meanings``."""
    out = da.astype(np.int8)
    out.attrs = {"long_name": long_name, "flag_values": np.array([0, 1], dtype=np.int8),
                 "flag_meanings": f"not_{meaning} {meaning}"}
    return out


def conform(ds):
    """Link every ``<var>_stderr`` from ``<var>`` (``ancillary_variables``) and set the global
    ``Conventions``; returns ``ds`` (changed in place)."""
    ds.attrs["Conventions"] = CONVENTIONS
    for name, standard in STANDARD_NAMES.items():
        if name in ds.data_vars:
            ds[name].attrs["standard_name"] = standard
    for name in list(ds.data_vars):
        err = f"{name}_stderr"
        if err in ds.data_vars:
            links = ds[name].attrs.get("ancillary_variables", "").split()
            if err not in links:
                ds[name].attrs["ancillary_variables"] = " ".join(links + [err])
    return ds
