"""The two-sided leaf: reflection by the lit side's BRDF, transmission by the BTDF."""

from __future__ import annotations

import numpy as np

from .base import ALBEDO_CHECK_ANGLES, ALBEDO_TOLERANCE, BSDF  # noqa: F401 (re-exported)
from .brdf import MicrofacetBRDF, describe_side
from .dual_btdf import DualMicrofacetBTDF
from .kernels import dispatch
from .kernels.leaf import BACK, BTDF_AT, FRONT, LEAF_NPARAM, SIDE_NPARAM
from .lambertian import Lambertian



def _reflection_columns(side, name):
    if isinstance(side, MicrofacetBRDF):
        return side.params  # kd, ks, n, alpha_x, alpha_y, sigma, alpha_b, w_b, masking
    if isinstance(side, Lambertian):
        if np.any(side.params[:, 1] != 0.0):
            raise ValueError(
                f"{name} is a reflection model but {side!r} has a transmittance: give "
                f"Lambertian(rho) for the {name} side and put transmission in btdf")
        if np.any(side.params[:, 2] != side.params[:, 0]):
            raise ValueError(
                f"{name} is one side of the leaf but {side!r} has a separate rho_back: give "
                f"Lambertian(rho) for the {name} side (the other side is the other argument)")
        rho = side.params[:, :1]
        one = np.ones_like(rho)
        return np.hstack([rho, 0.0 * rho, 1.5 * one, 0.3 * one, 0.3 * one, 0.0 * one, 0.3 * one, 0.0 * one, one])
    raise TypeError(f"{name} must be a MicrofacetBRDF or a Lambertian, got {type(side).__name__}")


def _transmission_columns(btdf):
    if isinstance(btdf, DualMicrofacetBTDF):
        p = btdf.params
        return np.hstack([p, np.ones((p.shape[0], 1))])
    if isinstance(btdf, Lambertian):
        if np.any(btdf.params[:, 0] != 0.0) or np.any(btdf.params[:, 2] != 0.0):
            raise ValueError(
                f"btdf is a transmission model but {btdf!r} has a reflectance: give "
                "Lambertian(0.0, tau) and put reflection in front/back")
        tau = btdf.params[:, 1:2]
        one = np.ones_like(tau)
        return np.hstack([tau, 1.5 * one, 0.3 * one, 0.5 * one, 0.0 * one, 0.0 * one])
    raise TypeError(f"btdf must be a DualMicrofacetBTDF or a Lambertian, got {type(btdf).__name__}")


class Leaf(BSDF):
    """A leaf material: ``front`` and ``back`` reflection models and a ``btdf``.

    ``front``/``back``: :class:`MicrofacetBRDF` or :class:`Lambertian` (reflectance only) for light
    arriving on the ``+z`` / ``-z`` side (``back=None``: same as front); ``btdf``:
    :class:`DualMicrofacetBTDF` or ``Lambertian(0.0, tau)``. Band counts must agree (or be 1).

    A leaf whose directional albedo exceeds 1 (within a quadrature allowance of
    :data:`ALBEDO_TOLERANCE`) at any checked incidence, on either side, in any band, is refused
    with an error naming the band and its parameters; ``check=False`` skips the check.
    """

    _model = dispatch.LEAF

    def __init__(self, front, back=None, btdf=None, *, check=True):
        if back is None:
            back = front
        if btdf is None:
            raise ValueError("btdf is required: give a DualMicrofacetBTDF or Lambertian(0.0, tau)")
        parts = [_reflection_columns(front, "front"), _reflection_columns(back, "back"),
                 _transmission_columns(btdf)]
        n = max(p.shape[0] for p in parts)
        for name, p in zip(("front", "back", "btdf"), parts):
            if p.shape[0] not in (1, n):
                raise ValueError(f"{name} has {p.shape[0]} bands but another part has {n}")
        self._P = np.ascontiguousarray(np.hstack([np.broadcast_to(p, (n, p.shape[1])) for p in parts]))
        assert self._P.shape[1] == LEAF_NPARAM
        self._scalar = all(getattr(x, "_scalar") for x in (front, back, btdf))
        self.front, self.back, self.btdf = front, back, btdf
        if check:
            self._check_albedo()

    @property
    def anisotropic(self) -> bool:
        """Whether either side's reflection lobe is anisotropic (``alpha_y != alpha``)."""
        p = self._P
        return bool(np.any(p[:, FRONT + 3] != p[:, FRONT + 4]) or np.any(p[:, BACK + 3] != p[:, BACK + 4]))

    def _check_albedo(self):
        def describe(b):
            p = self._P[b]
            t = p[BTDF_AT:BTDF_AT + 5]
            return (f"front {describe_side(p[FRONT:FRONT + SIDE_NPARAM])}, back {describe_side(p[BACK:BACK + SIDE_NPARAM])}, "
                    f"btdf kL={t[0]:.4g} n={t[1]:.4g} alpha={t[2]:.4g} alpha2={t[3]:.4g} beta={t[4]:.4g}")
        self._refuse_albedo_above_one(("front", "back"), "leaf", describe,
                                      "Lower kd/ks/kL so that the leaf absorbs something.")

    def matched_lambertian(self):
        """The bi-Lambertian twin: per band, the same bihemispherical reflectance on each side
        and the same bihemispherical transmittance (equal from both sides by reciprocity)."""
        rf, tf = self.bihemispherical("front")
        rb, _ = self.bihemispherical("back")
        if self._scalar:
            rf, rb, tf = float(rf), float(rb), float(tf)
        return Leaf(Lambertian(rf), Lambertian(rb), Lambertian(0.0, tf), check=False)

    def __repr__(self):
        return f"Leaf(front={self.front!r}, back={self.back!r}, btdf={self.btdf!r})"
