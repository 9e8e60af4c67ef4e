"""Materials of a scene: bi-Lambertian sheets and fitted leaves, resolved to the scene's bands.

::

    [materials.leaf]
    kind = "lambertian"
    reflectance = 0.45            # front (+normal) side; number, list per band, or table file
    back_reflectance = 0.40       # optional, default = reflectance
    transmittance = 0.45          # optional, default 0 (opaque)

    [materials.maple]
    kind = "fitted"
    leaf = "maple"                # a shipped set (canopyrt.leaves), or: path = "params.nc"

    [materials.maple_flat]
    kind = "matched_lambertian"   # the bi-Lambertian twin of a fitted leaf: the same
    leaf = "maple"                # bihemispherical reflectance per side and transmittance per
                                  # band; or path = "params.nc", or of = "<fitted material>"
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import SceneError, closest, one_of
from .reader import Node
from .spectral import spectral_values

KINDS = ("lambertian", "fitted", "matched_lambertian")


@dataclass(frozen=True)
class LambertianMaterial:
    """Diffuse reflectance per side and diffuse transmittance, per band (fractions)."""

    name: str
    reflectance: np.ndarray
    back_reflectance: np.ndarray
    transmittance: np.ndarray
    sources: dict = field(default_factory=dict)
    kind: str = "lambertian"

    @property
    def opaque(self) -> bool:
        return bool(np.all(self.transmittance == 0.0))

    anisotropic = False

    def bsdf(self):
        """The :class:`canopyrt.bsdf.Lambertian` of this material over the scene's bands."""
        from ..bsdf import Lambertian
        return Lambertian(self.reflectance, self.transmittance, rho_back=self.back_reflectance)

    def describe(self) -> str:
        twin = f" (bi-Lambertian twin of {self.sources['twin_of']})" if "twin_of" in self.sources else ""

        def s(a):
            return f"{a[0]:.4g}" if np.all(a == a[0]) else f"{a.min():.4g}-{a.max():.4g}"
        back = "" if np.allclose(self.back_reflectance, self.reflectance, rtol=1e-6, atol=0) else \
            f", back reflectance {s(self.back_reflectance)}"
        return (f"lambertian{twin}: reflectance {s(self.reflectance)}{back}, transmittance "
                f"{s(self.transmittance)}")


@dataclass(frozen=True)
class FittedMaterial:
    """A fitted leaf: BRDF lobes per side and the dual-microfacet BTDF (Roth et al. 2021),
    its parameters interpolated at the scene's bands (an :class:`xarray.Dataset`)."""

    name: str
    parameters: object
    leaf: str | None = None
    path: str | None = None
    kind: str = "fitted"

    opaque = False

    def bsdf(self, check: bool = True):
        """The :class:`canopyrt.bsdf.Leaf` of this material over the scene's bands."""
        from ..bsdf import DualMicrofacetBTDF, Leaf
        from ..leaves import side_brdf

        p = {k: self.parameters[k].values for k in self.parameters.data_vars}
        # parts unchecked: the leaf's check covers each of them (see canopyrt.leaves.load_leaf)
        btdf = DualMicrofacetBTDF(p["kL"], p["n"], p["alpha"], p["alpha2"], p["beta"], check=False)
        return Leaf(side_brdf(p, "front"), side_brdf(p, "back"), btdf, check=check)

    @property
    def anisotropic(self) -> bool:
        """Whether a side's reflection lobe is anisotropic (its ``alpha_y`` differs from its
        ``alpha``): the tracer then turns the lobe with each leaf's midrib."""
        p = self.parameters
        return any(f"{s}_alpha_y" in p and bool(np.any(p[f"{s}_alpha_y"].values != p[f"{s}_alpha"].values))
                   for s in ("front", "back"))

    def describe(self) -> str:
        src = f"shipped set {self.leaf!r}" if self.leaf else self.path
        lobe = "anisotropic BRDF lobes (along/across the midrib)" if self.anisotropic else "BRDF lobes"
        p = self.parameters
        used = [what for k, what in (("sigma", "an Oren-Nayar base"), ("w_b", "a second lobe"))
                if any(f"{s}_{k}" in p and bool(np.any(p[f"{s}_{k}"].values != 0.0)) for s in ("front", "back"))]
        if used:
            lobe += " with " + " and ".join(used)
        return f"fitted leaf ({src}): {lobe} per side + dual-microfacet BTDF"


def parse_material(node: Node, name: str, wavelengths: np.ndarray):
    """One ``[materials.<name>]`` table."""
    kind = node.str("kind", choices=KINDS)
    if kind == "matched_lambertian":
        node.allow("kind", "of", "leaf", "path", context="a matched_lambertian material")
        given = [k for k in ("of", "leaf", "path") if node.has(k)]
        if len(given) != 1:
            raise node.error(None, "give one of leaf = \"<shipped set>\", path = \"<parameters.nc>\" "
                                   "or of = \"<fitted material of this scene>\" for a matched_lambertian "
                                   "material" + (f", not {' and '.join(given)}" if given else ""))
        if node.has("of"):
            of = node.str("of", hint="name of a fitted material of this scene")
            return _PendingTwin(name, of, node.key("of"))
        return twin_of(_fitted(node, name, wavelengths), name)
    if kind == "lambertian":
        node.allow("kind", "reflectance", "back_reflectance", "transmittance", context="a lambertian material")
        rho, s1 = spectral_values(node, "reflectance", wavelengths, what="reflectance")
        rho_b, s2 = spectral_values(node, "back_reflectance", wavelengths, default=np.nan,
                                    what="back reflectance")
        if not node.has("back_reflectance"):
            rho_b = rho.copy()
        tau, s3 = spectral_values(node, "transmittance", wavelengths, default=0.0, what="transmittance")
        for side, r, key in (("", rho, "reflectance"), ("back ", rho_b, "back_reflectance")):
            tot = r + tau
            if np.any(tot > 1.0):
                i = int(np.argmax(tot))
                raise node.error(None, f"{side}reflectance + transmittance = {tot[i]:.6g} > 1 at "
                                       f"{wavelengths[i]:g} nm ({key} {r[i]:.6g}, transmittance "
                                       f"{tau[i]:.6g}): a leaf cannot scatter more light than it "
                                       f"receives; lower one of them")
        sources = {k: s for k, s in (("reflectance", s1), ("back_reflectance", s2),
                                     ("transmittance", s3)) if s}
        return LambertianMaterial(name, rho, rho_b, tau, sources)
    node.allow("kind", "leaf", "path", context="a fitted material")
    return _fitted(node, name, wavelengths)


def _fitted(node: Node, name: str, wavelengths: np.ndarray):
    """A fitted leaf from ``leaf = "<shipped set>"`` or ``path = "<parameters.nc>"``."""
    if node.has("leaf") == node.has("path"):
        raise node.error(None, "give either leaf = \"<shipped set>\" or path = \"<parameters.nc>\" "
                               "for a fitted material, not " + ("both" if node.has("leaf") else "neither"))
    from .. import leaves

    if node.has("leaf"):
        leaf = node.str("leaf")
        names = leaves.available()
        if leaf.lower() not in names:
            raise node.error("leaf", f"unknown shipped leaf set {leaf!r}{closest(leaf, names)} "
                                     f"(available: {one_of(names)}); or give path = \"<parameters.nc>\"")
        try:
            ds = leaves.leaf_parameters(leaf.lower(), wavelengths)
        except ValueError as exc:
            raise node.error("leaf", f"{exc}; change the scene's bands") from None
        return FittedMaterial(name, ds, leaf=leaf.lower())
    full = node.path_value("path", what="leaf parameter file")
    ds = _read_parameter_file(node, full, wavelengths)
    return FittedMaterial(name, ds, path=full)


def _read_parameter_file(node: Node, full: str, wavelengths: np.ndarray):
    import xarray as xr

    from ..leaves import OPTIONAL, PARAMETERS

    try:
        with xr.open_dataset(full) as f:
            ds = f.load()
    except Exception as exc:  # noqa: BLE001 - any reader failure is the user's file
        raise node.error("path", f"cannot read {full} as NetCDF ({type(exc).__name__}: {exc}); "
                                 "give a file written by canopyrt fit or canopyrt.leaves") from None
    missing = [k for k in PARAMETERS if k not in ds.data_vars]
    if missing:
        raise node.error("path", f"{full} lacks the leaf parameters {', '.join(missing)}: a fitted "
                                 f"leaf file holds {', '.join(PARAMETERS)} over wavelength (nm)")
    if "wavelength" not in ds.coords:
        raise node.error("path", f"{full} has no 'wavelength' coordinate (nm)")
    grid = np.asarray(ds["wavelength"].values, dtype=np.float64)
    if np.unique(grid).size != grid.size:
        values, counts = np.unique(grid, return_counts=True)
        raise node.error("path", f"{full} gives wavelength {values[counts > 1][0]:g} nm more than once "
                                 f"({int((counts > 1).sum())} repeated): give each wavelength once")
    lo, hi = float(grid.min()), float(grid.max())
    outside = (wavelengths < lo) | (wavelengths > hi)
    if np.any(outside):
        raise node.error("path", f"band {wavelengths[outside][0]:g} nm is outside the range of "
                                 f"{full}, {lo:g}-{hi:g} nm: change the scene's bands or the file")
    names = list(PARAMETERS) + [k for k in OPTIONAL if k in ds.data_vars]
    ds = ds[names].astype(np.float64).sortby("wavelength")
    if grid.size == 1:
        out = ds.sel(wavelength=np.full(wavelengths.size, grid[0])).assign_coords(wavelength=wavelengths)
    else:
        out = ds.interp(wavelength=wavelengths)
    for k in names:
        if not np.all(np.isfinite(out[k].values)):
            raise node.error("path", f"parameter {k} in {full} is not finite at the scene's bands")
    _check_leaf(node, full, out, wavelengths)
    return out


def _check_leaf(node: Node, full: str, ds, wavelengths: np.ndarray) -> None:
    """The leaf a parameter file describes, at the scene's bands: each part's parameters in
    range and the whole leaf conserving energy, else an error naming the file, the part, the
    parameter and the wavelength."""
    import re

    from ..bsdf import DualMicrofacetBTDF, Leaf
    from ..leaves import side_brdf

    p = {k: ds[k].values for k in ds.data_vars}

    def at_nm(text):
        return re.sub(r"in band (\d+)", lambda m: f"at {wavelengths[int(m.group(1))]:g} nm", text)

    def part(label, prefix, make):
        """``prefix``: how the file names the part's parameters (``front_`` for ``front_alpha``),
        so that a message about ``alpha`` names the variable the file holds."""
        try:
            return make()
        except ValueError as exc:
            text = at_nm(str(exc))
            if prefix and re.match(r"[a-zA-Z]\w* = ", text):
                text = prefix + text
            raise node.error("path", f"{full}: {label}{text}") from None

    front = part("the front BRDF: ", "front_", lambda: side_brdf(p, "front"))
    back = part("the back BRDF: ", "back_", lambda: side_brdf(p, "back"))
    btdf = part("the BTDF (kL, n, alpha, alpha2, beta): ", "", lambda: DualMicrofacetBTDF(
        p["kL"], p["n"], p["alpha"], p["alpha2"], p["beta"], check=False))
    part("", "", lambda: Leaf(front, back, btdf))


@dataclass(frozen=True)
class _PendingTwin:
    name: str
    of: str
    path: str


def resolve_twins(materials: dict) -> dict:
    """Replace each ``matched_lambertian`` entry by the bi-Lambertian twin of the fitted material
    it names: per band, the fitted leaf's bihemispherical reflectance on each side and its
    bihemispherical transmittance (:meth:`canopyrt.bsdf.Leaf.matched_lambertian`)."""
    out = dict(materials)
    for name, m in materials.items():
        if not isinstance(m, _PendingTwin):
            continue
        src = materials.get(m.of)
        if src is None or isinstance(src, _PendingTwin):
            fitted = [k for k, v in materials.items() if getattr(v, "kind", "") == "fitted"]
            raise SceneError(m.path, f"{m.of!r} is not a fitted material of this scene"
                                     f"{closest(m.of, fitted)} (fitted materials: "
                                     f"{one_of(fitted) if fitted else 'none'})")
        if src.kind != "fitted":
            raise SceneError(m.path, f"{m.of!r} is a {src.kind} material; a matched_lambertian twin "
                                     "is made of a fitted one")
        out[name] = twin_of(src, name, f"material {m.of!r}")
    return out


def twin_of(fitted, name: str, label: str | None = None) -> LambertianMaterial:
    """The bi-Lambertian twin of a fitted material, per band (see :func:`resolve_twins`)."""
    twin = fitted.bsdf(check=False).matched_lambertian()
    rf = np.atleast_1d(twin.front.rho).astype(np.float64)
    rb = np.atleast_1d(twin.back.rho).astype(np.float64)
    tf = np.atleast_1d(twin.btdf.tau).astype(np.float64)
    src = label or (f"shipped set {fitted.leaf!r}" if fitted.leaf else fitted.path)
    return LambertianMaterial(name, rf, rb, tf, {"twin_of": src})


def combine_sides(front, back, path: str):
    """The two-sided material of a leaf whose front side is ``front`` and back side ``back``
    (both the same kind); transmission must agree (it is the same from both sides)."""
    if front is back:
        return front
    name = f"{front.name}|{back.name}"
    if front.kind != back.kind:
        raise SceneError(path, f"front material {front.name!r} is {front.kind} but back material "
                               f"{back.name!r} is {back.kind}: use materials of the same kind")
    if front.kind == "lambertian":
        if not np.allclose(front.transmittance, back.transmittance, rtol=0, atol=1e-12):
            raise SceneError(path, f"front {front.name!r} and back {back.name!r} have different "
                                   "transmittance; light passes a leaf the same way from both sides, "
                                   "so give both the same transmittance")
        return LambertianMaterial(name, front.reflectance, back.back_reflectance, front.transmittance,
                                  {**back.sources, **front.sources})
    btdf = ("kL", "n", "alpha", "alpha2", "beta")
    for k in btdf:
        if not np.allclose(front.parameters[k].values, back.parameters[k].values, rtol=0, atol=1e-12):
            raise SceneError(path, f"front {front.name!r} and back {back.name!r} have different BTDF "
                                   f"parameters ({k}); transmission is one property of the leaf")
    p = front.parameters.copy()
    for k in ("kd", "ks", "n", "alpha"):
        p[f"back_{k}"] = back.parameters[f"back_{k}"]
    return FittedMaterial(name, p, leaf=front.leaf, path=front.path)
