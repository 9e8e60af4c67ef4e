"""Tallies as the engine and the results both see them: named blocks of an atom's tally row
(:mod:`~canopyrt.tally.layout`), the horizontal shapes whose crossings the event kernel counts
(:mod:`~canopyrt.tally.crossings`), and means with standard errors from independent photon
blocks (:mod:`~canopyrt.tally.statistics`). Below both :mod:`canopyrt.trace` and
:mod:`canopyrt.results`, importing neither."""
