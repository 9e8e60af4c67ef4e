"""What every leaf scattering model shares: the eval / pdf / sample triad over arrays.

A model holds a per-band parameter table and a model id (see :mod:`.kernels.dispatch`); the
numba loops do the work. Directions are unit vectors in the leaf's local frame (``z`` = normal,
front side ``+z``), pointing away from the surface: ``wi`` toward the light, ``wo`` toward the
observer. ``f`` is in 1/sr without the cosine; ``pdf`` is per steradian.

Shapes: ``wi`` and ``wo`` are ``(N, 3)`` or ``(3,)`` (broadcast); results are ``(N,)`` when every
parameter is a scalar and ``(N, bands)`` when parameters are given per band.
"""

from __future__ import annotations

import numpy as np

from .kernels import albedo, dispatch

_QUAD_NODES = 24  # Gauss-Legendre nodes per radial panel of the albedo rule
_SAMPLING_NODES = 64  # per dimension, for lobes too sharp for a direction grid
_QUAD_AZIMUTHS = 192  # azimuth nodes of the direction-space albedo rule

ALBEDO_CHECK_ANGLES = (0.0, 20.0, 40.0, 55.0, 70.0, 80.0, 87.0, 89.5)
"""Incidence zeniths (degrees) at which a new model's albedo is checked, on each lit side."""
ALBEDO_TOLERANCE = 2e-3
"""Quadrature allowance when refusing a model whose albedo exceeds 1."""
ALBEDO_CHECK_AZIMUTHS = (0.0, 30.0, 60.0, 90.0)
"""Incidence azimuths (degrees from the ``x`` axis) at which an anisotropic model is checked:
its lobe is symmetric about both axes, so a quarter turn covers every azimuth."""
_AZIMUTHS_ANISO = 8
"""Incidence azimuths of the bihemispherical mean of an anisotropic model."""
_CHECK_RULE = dict(nodes=8, azimuths=48, sampling_nodes=32, horizon_widths=60.0, grazing_cos=0.1)
"""The albedo rule of the construction check: a coarse direction grid (fast enough for 2,000
bands) that hands grazing incidence (beyond 84 deg) and narrow lobes near the horizon to the
sampling-space rule, which the coarse grid needs there (checked against Monte Carlo albedos in
``tests/test_hard_cases.py``)."""


def as_band_param(name, value, lo=None, hi=None, lo_open=False):
    """A parameter as a 1-D float64 array over bands, checked against its allowed range."""
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array over bands, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty: give a scalar or one value per band")
    for b, v in enumerate(arr):
        bad = not np.isfinite(v)
        if lo is not None:
            bad |= v <= lo if lo_open else v < lo
        if hi is not None:
            bad |= v > hi
        if bad:
            rng = f"{'(' if lo_open else '['}{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
            where = f" in band {b}" if arr.size > 1 else ""
            raise ValueError(f"{name} = {float(v)!r}{where} is outside its allowed range {rng}")
    return arr


def band_table(*specs):
    """Stack checked parameters into a ``(bands, k)`` table.

    ``specs``: tuples ``(name, value, lo, hi, lo_open)``. Scalars broadcast over bands.
    Returns ``(table, scalar)`` where ``scalar`` tells that every value was a plain scalar.
    """
    cols = [as_band_param(name, v, lo, hi, lo_open) for name, v, lo, hi, lo_open in specs]
    n = max(c.size for c in cols)
    for (name, *_), c in zip(specs, cols):
        if c.size not in (1, n):
            raise ValueError(
                f"band counts disagree: {name} has {c.size} values but another parameter has {n}; "
                "give every per-band parameter the same length (or a scalar)")
    table = np.ascontiguousarray(np.stack([np.broadcast_to(c, (n,)) for c in cols], axis=1))
    return table, all(np.ndim(s[1]) == 0 for s in specs)


def _directions(name, w):
    a = np.asarray(w, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3) or (3,), got {np.shape(w)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or Inf")
    norm = np.einsum("ij,ij->i", a, a)
    if np.any(np.abs(norm - 1.0) > 1e-6):
        k = int(np.argmax(np.abs(norm - 1.0)))
        raise ValueError(f"{name} must hold unit vectors; row {k} has length {np.sqrt(norm[k]):.6g}")
    return np.ascontiguousarray(a)


def pair_frames(wi, wo):
    a = _directions("wi", wi)
    b = _directions("wo", wo)
    if a.shape[0] != b.shape[0] and 1 not in (a.shape[0], b.shape[0]):
        raise ValueError(f"wi has {a.shape[0]} rows and wo has {b.shape[0]}: they must match or one be (3,)")
    return a, b, max(a.shape[0], b.shape[0])


def incidence(theta_i_deg, phi_i_deg=0.0, side=1.0):
    """Unit vectors toward the light at zenith ``theta_i_deg`` (degrees) from the ``side`` normal."""
    t = np.radians(np.atleast_1d(np.asarray(theta_i_deg, dtype=np.float64)))
    if np.any(~np.isfinite(t)) or np.any(t < 0) or np.any(t >= np.pi / 2):
        raise ValueError(f"incidence zenith must be in [0, 90) degrees, got {theta_i_deg!r}")
    p = np.radians(phi_i_deg)
    s = np.sin(t)
    return np.stack([s * np.cos(p), s * np.sin(p), side * np.cos(t)], axis=-1)


class BSDF:
    """Base of the leaf scattering models: the eval / pdf / sample triad and albedos."""

    _model: int
    _P: np.ndarray  # (bands, k) parameter table
    _scalar: bool  # every parameter was a scalar: drop the band axis in results

    @property
    def bands(self) -> int:
        """Number of spectral bands the parameters describe."""
        return self._P.shape[0]

    @property
    def params(self) -> np.ndarray:
        """The (bands, k) float64 parameter table passed to the numba kernels (read only)."""
        v = self._P.view()
        v.flags.writeable = False
        return v

    @property
    def model_id(self) -> int:
        """The id under which :mod:`canopyrt.bsdf.kernels.dispatch` knows this model."""
        return self._model

    def _shape(self, a):
        return a[:, 0] if self._scalar else a

    def eval_pdf(self, wi, wo):
        """``(f, pdf)``: the BSDF (1/sr) and the solid-angle density of :meth:`sample`."""
        a, b, n = pair_frames(wi, wo)
        f = np.empty((n, self.bands))
        p = np.empty((n, self.bands))
        dispatch.eval_map(self._model, self._P, a, b, f, p)
        return self._shape(f), self._shape(p)

    def eval(self, wi, wo):
        """The BSDF ``f(wi, wo)`` in 1/sr, without the cosine."""
        return self.eval_pdf(wi, wo)[0]

    def pdf(self, wi, wo):
        """Solid-angle pdf (1/sr) with which :meth:`sample` returns ``wo`` for ``wi``."""
        return self.eval_pdf(wi, wo)[1]

    def sample(self, wi, u, hero=None):
        """Sample outgoing directions.

        ``u``: (N, 3) uniform numbers in [0, 1): ``u[:, 0]`` picks the lobe, ``u[:, 1:]`` the
        direction. Returns ``wo`` (N, 3), ``weight`` (``f |wo.z| / pdf``; (N,) or (N, bands)) and
        ``pdf`` (N,). A failed sample (e.g. total internal reflection) has ``weight = pdf = 0``
        and ``wo = -wi``.

        With per-band parameters, ``hero=None`` (default) is hero-wavelength sampling: each
        sample draws the band that picks its direction uniformly (from ``u[:, 0]``) and ``pdf``
        is the band-averaged pdf, so every band's weight is unbiased. ``hero=k`` lets band ``k``
        pick every direction with its own pdf: cheaper, but unbiased for another band only
        where band ``k`` can sample all of it (e.g. not when band ``k`` has ``kL = 0`` and the
        other has ``kL > 0``).
        """
        uu = np.asarray(u, dtype=np.float64)
        if uu.ndim != 2 or uu.shape[1] != 3:
            raise ValueError(f"u must have shape (N, 3), got {uu.shape}")
        if not np.all((uu >= 0.0) & (uu < 1.0)):
            raise ValueError("u must be uniform numbers in [0, 1)")
        a = _directions("wi", wi)
        if a.shape[0] not in (1, uu.shape[0]):
            raise ValueError(f"wi has {a.shape[0]} rows but u has {uu.shape[0]}")
        if hero is None:
            hero = -1
        elif not 0 <= int(hero) < self.bands:
            raise ValueError(f"hero band {hero} does not exist: there are {self.bands} bands")
        n = uu.shape[0]
        wo = np.empty((n, 3))
        w = np.empty((n, self.bands))
        pdf = np.empty(n)
        dispatch.sample_map(self._model, self._P, int(hero), a, np.ascontiguousarray(uu), wo, w, pdf)
        return wo, self._shape(w), pdf

    @property
    def anisotropic(self) -> bool:
        """Whether the model depends on the incidence azimuth (an anisotropic reflection lobe)."""
        return False

    def _refuse_albedo_above_one(self, sides, what: str, describe, hint: str) -> None:
        """Raise ``ValueError`` if the directional albedo (reflectance + transmittance) exceeds 1
        (beyond :data:`ALBEDO_TOLERANCE`) at any of :data:`ALBEDO_CHECK_ANGLES` with light on
        any of ``sides``, in any band: a surface cannot scatter more light than it receives.
        An anisotropic model is checked from the azimuths :data:`ALBEDO_CHECK_AZIMUTHS` too.
        The message names ``what``, the band, the side, the angle and ``describe(band)``."""
        azimuths = ALBEDO_CHECK_AZIMUTHS if self.anisotropic else (0.0,)
        for side in sides:
            for phi in azimuths:
                r, t = self._albedo_parts(ALBEDO_CHECK_ANGLES, side_sign(side), phi_i_deg=phi,
                                          **_CHECK_RULE)
                a = r + t
                if np.any(a > 1.0 + ALBEDO_TOLERANCE):
                    j, b = np.unravel_index(np.argmax(a), a.shape)
                    at = f" from azimuth {phi:g} deg" if self.anisotropic else ""
                    raise ValueError(
                        f"{what} albedo {a[j, b]:.4f} > 1 in band {b}, light on the {side} side at "
                        f"{ALBEDO_CHECK_ANGLES[j]} deg{at} (reflectance {r[j, b]:.4f}, transmittance "
                        f"{t[j, b]:.4f}): it would scatter more light than it receives; parameters: "
                        f"{describe(b)}. {hint}")

    def _albedo_parts(self, theta_i_deg, side=1.0, nodes=_QUAD_NODES, azimuths=_QUAD_AZIMUTHS,
                      sampling_nodes=_SAMPLING_NODES, horizon_widths=albedo.HORIZON_WIDTHS,
                      grazing_cos=0.0, phi_i_deg=0.0):
        wi = incidence(theta_i_deg, phi_i_deg, side=side)
        x, wq = albedo.gauss_legendre_01(nodes)
        xs, ws = albedo.gauss_legendre_01(sampling_nodes)
        r = np.empty((wi.shape[0], self.bands))
        t = np.empty((wi.shape[0], self.bands))
        albedo.albedo_map(self._model, self._P, wi, x, wq, int(azimuths), xs, ws, float(horizon_widths),
                          float(grazing_cos), r, t)
        return r, t

    def _out(self, a, theta_i_deg):
        a = a[:, 0] if self._scalar else a
        return a[0] if np.ndim(theta_i_deg) == 0 else a

    def reflectance(self, theta_i_deg, side="front", phi_i_deg=0.0):
        """Directional-hemispherical reflectance at incidence ``theta_i_deg`` (degrees) from the
        azimuth ``phi_i_deg`` (degrees from the frame's ``x`` axis; only an anisotropic model
        depends on it)."""
        r, _ = self._albedo_parts(theta_i_deg, side_sign(side), phi_i_deg=phi_i_deg)
        return self._out(r, theta_i_deg)

    def transmittance(self, theta_i_deg, side="front", phi_i_deg=0.0):
        """Directional-hemispherical transmittance at incidence ``theta_i_deg`` (degrees) from
        the azimuth ``phi_i_deg`` (degrees)."""
        _, t = self._albedo_parts(theta_i_deg, side_sign(side), phi_i_deg=phi_i_deg)
        return self._out(t, theta_i_deg)

    def albedo(self, theta_i_deg, side="front", phi_i_deg=0.0):
        """Directional albedo (reflectance + transmittance) at incidence ``theta_i_deg`` from the
        azimuth ``phi_i_deg`` (degrees)."""
        r, t = self._albedo_parts(theta_i_deg, side_sign(side), phi_i_deg=phi_i_deg)
        return self._out(r + t, theta_i_deg)

    def bihemispherical(self, side="front", nodes=16):
        """Bihemispherical ``(reflectance, transmittance)`` under isotropic light on ``side``:
        ``2 int_0^1 X(mu) mu dmu`` by Gauss-Legendre in ``mu = cos(theta_i)`` (``nodes`` points),
        each directional value by a coarser direction rule than :meth:`albedo` (8 radial nodes
        per panel, 64 azimuths): accurate to ~1e-4 and fast enough for thousands of bands."""
        x, wq = albedo.gauss_legendre_01(nodes)
        theta = np.degrees(np.arccos(x))
        if self.anisotropic:
            # mean over the incidence azimuth: the lobe is symmetric about both axes (x -> -x,
            # y -> -y), so the midpoint rule on [0, 90] deg is the periodic midpoint rule over the
            # circle (exact for its Fourier terms below degree 4 * AZIMUTHS_ANISO)
            r = t = 0.0
            for k in range(_AZIMUTHS_ANISO):
                rk, tk = self._albedo_parts(theta, side_sign(side), nodes=8, azimuths=64,
                                            phi_i_deg=(k + 0.5) * 90.0 / _AZIMUTHS_ANISO)
                r, t = r + rk / _AZIMUTHS_ANISO, t + tk / _AZIMUTHS_ANISO
        else:
            r, t = self._albedo_parts(theta, side_sign(side), nodes=8, azimuths=64)
        k = 2.0 * wq * x
        rr, tt = k @ r, k @ t
        if self._scalar:
            return float(rr[0]), float(tt[0])
        return rr, tt


def side_sign(side):
    """``+1.0`` for ``'front'`` (or 1), ``-1.0`` for ``'back'`` (or -1)."""
    if side in ("front", 1, 1.0):
        return 1.0
    if side in ("back", -1, -1.0):
        return -1.0
    raise ValueError(f"side must be 'front' or 'back', got {side!r}")
