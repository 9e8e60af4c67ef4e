"""Spectra: photon units and PAR integration (:mod:`.par`)."""
