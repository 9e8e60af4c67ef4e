"""Leaf scattering models, usable alone: ``from canopyrt.bsdf import DualMicrofacetBTDF``.

Depends on numpy and numba only. Models: :class:`DualMicrofacetBTDF` (fitted leaf
transmission, Roth et al. 2021), :class:`MicrofacetBRDF` (Lambertian + GGX reflection),
:class:`Lambertian` (bi-Lambertian), :class:`Leaf` (a two-sided leaf combining them), and
:func:`walter_btdf` (a single rough dielectric interface, Walter et al. 2007). The numba scalar
building blocks are in :mod:`canopyrt.bsdf.microfacet` and the model kernels in
:mod:`canopyrt.bsdf.kernels`, for use in other ``@njit`` code.
"""

from .brdf import MicrofacetBRDF
from .dual_btdf import DualMicrofacetBTDF
from .lambertian import Lambertian
from .leaf import Leaf
from .walter import walter_btdf

__all__ = ["DualMicrofacetBTDF", "MicrofacetBRDF", "Lambertian", "Leaf", "walter_btdf"]
