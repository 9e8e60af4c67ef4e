"""Materials as the scatter kernel reads them: a model id and a per-band parameter table each."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bsdf.kernels import dispatch
from ..bsdf.kernels.leaf import LEAF_NPARAM

NPARAM = LEAF_NPARAM
"""Columns of the packed table: the widest model row (the two-sided leaf)."""


@dataclass
class MaterialTable:
    """``model`` (nmat,) int64 model ids of :mod:`canopyrt.bsdf.kernels.dispatch`; ``params``
    (nmat, nbands, NPARAM) float64; ``names``; ``ground`` (nbands,) ground reflectance;
    ``lambertian``: every leaf material is bi-Lambertian (all bands ride on one path);
    ``wood`` (nmat,) int8: 1 for opaque materials (bark, wood), 0 for leaves."""

    model: np.ndarray
    params: np.ndarray
    names: list
    ground: np.ndarray
    lambertian: bool
    wood: np.ndarray

    def bands(self, index) -> "MaterialTable":
        """The same materials restricted to the bands ``index`` (a list of band indices)."""
        idx = np.asarray(index, dtype=np.int64)
        return MaterialTable(self.model, np.ascontiguousarray(self.params[:, idx]), self.names,
                             np.ascontiguousarray(self.ground[idx]), self.lambertian, self.wood)

    @property
    def kinds(self) -> list[str]:
        return ["lambertian" if m == dispatch.LAMBERTIAN else "fitted" for m in self.model]


def pack_materials(materials: list, ground, nbands: int) -> MaterialTable:
    """Pack the geometry's effective materials (``Geometry.materials``) and the ground."""
    n = max(len(materials), 1)
    model = np.zeros(n, dtype=np.int64)
    params = np.zeros((n, nbands, NPARAM), dtype=np.float64)
    names = []
    wood = np.zeros(n, dtype=np.int8)
    for i, m in enumerate(materials):
        wood[i] = 1 if getattr(m, "opaque", False) else 0
        b = m.bsdf() if m.kind != "fitted" else m.bsdf(check=False)
        P = np.broadcast_to(b._P, (nbands, b._P.shape[1]))
        model[i] = b._model
        params[i, :, :P.shape[1]] = P
        names.append(m.name)
    ground_rho = np.broadcast_to(np.asarray(ground.reflectance, dtype=np.float64), (nbands,)).copy()
    lamb = bool(np.all(model[:len(materials)] == dispatch.LAMBERTIAN)) if materials else True
    return MaterialTable(model, params, names, ground_rho, lamb, wood)
