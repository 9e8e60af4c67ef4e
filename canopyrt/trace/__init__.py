"""The photon tracer: Embree intersection, numba wavefront kernels, counter-based RNG.

:func:`canopyrt.run` is the entry point. Modules: :mod:`.rng` (counter-based random numbers),
:mod:`.sources` (sun and sky photon starts), :mod:`.embree` (the Embree boundary),
:mod:`.materials` (material tables), :mod:`.plan` (effects and tally layout), :mod:`.kernels`
(the per-iteration numba kernels), :mod:`.engine` (batches, threads, ordered sums),
:mod:`.run` (scene in, Dataset out).
"""
