"""Physical constants shared across the package."""

LIGHT_SPEED = 0.299792458
"""Speed of light in vacuum, m/ns (air's refractive index, 1.0003, is neglected)."""
