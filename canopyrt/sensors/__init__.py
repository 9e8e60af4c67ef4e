"""Sensors that need more than the photon tallies: :mod:`.hemispherical` (gap fraction per
view-zenith ring and effective LAI, from visibility rays)."""
