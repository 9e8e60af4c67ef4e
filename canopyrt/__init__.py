"""canopyrt: Monte Carlo photon tracing in plant canopies with fitted leaf BSDFs."""

__version__ = "0.1.0"
