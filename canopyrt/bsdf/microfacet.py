"""GGX / Smith microfacet building blocks as numba scalar functions.

These are the real implementation used by every BSDF of :mod:`canopyrt.bsdf` and by the
tracer's kernels: call them from your own ``@njit`` code. Vectors are passed as three floats
in the local frame (``z`` = the interface normal); directions point away from the surface.

Conventions follow ``canopyrt/bsdf/leaf-bsdf.md``:

* ``ggx_d(h, alpha)``: the GGX normal distribution, 1/sr, zero for ``h.z <= 0``.
* ``smith_lambda(w, alpha)``: Smith's Lambda for GGX, with the angle of ``w`` taken to its own
  side's normal (so ``|w.z|``); numerically stable, ``inf`` for a tangent ``w``.
* ``g2_transmission``: height-correlated masking-shadowing across an interface,
  ``Beta(1 + Lambda_i, 1 + Lambda_o)``, computed through ``lgamma`` (never overflows).
* ``g2_reflection``: height-correlated masking-shadowing for reflection.
* ``fresnel_dielectric(c, eta)``: unpolarized Fresnel reflectance for the cosine ``c`` to the
  *facet* normal and relative index ``eta`` (transmitted side over incident side); 1 under total
  internal reflection.
* ``sample_vndf``: visible-normal sampling (Heitz 2018, "Sampling the GGX distribution of visible
  normals", JCGT 7(4)).
* ``refraction_half_vector``: the generalized half vector of a refraction (Walter et al. 2007).
* ``refract`` and ``reflect`` about a facet normal.
* ``ggx_d_aniso``, ``smith_lambda_aniso``, ``sample_vndf_aniso``, ``vndf_pdf_aniso``: the same
  for an anisotropic GGX surface, roughness ``ax`` along the frame's ``x`` axis and ``ay``
  along ``y`` (Heitz 2014, "Understanding the masking-shadowing function", JCGT 3(2), sec. 5;
  the visible normals by the same stretch). With ``ax == ay`` they equal the isotropic ones up
  to rounding; the isotropic functions stay the ones used for an isotropic surface.
"""

from __future__ import annotations

import math

from numba import njit

INV_PI = 1.0 / math.pi
TWO_PI = 2.0 * math.pi


@njit(cache=True)
def ggx_d(hx, hy, hz, alpha):
    """GGX distribution ``D(h)`` (1/sr) of unit facet normal ``h``; 0 for ``h.z <= 0``.

    Written as ``alpha^2 / (pi (hx^2 + hy^2 + alpha^2 hz^2)^2)``, which equals the textbook
    ``1 / (pi alpha^2 cos^4 (1 + tan^2 / alpha^2)^2)`` and has no ``tan`` to overflow.
    """
    if hz <= 0.0:
        return 0.0
    a2 = alpha * alpha
    t = hx * hx + hy * hy + a2 * hz * hz
    if t <= 0.0:
        return 0.0
    return a2 / (math.pi * t * t)


@njit(cache=True)
def smith_lambda(wx, wy, wz, alpha):
    """Smith's ``Lambda(w)`` for GGX, the angle of ``w`` measured to its own side's normal.

    Stable form ``x / (2 (1 + sqrt(1 + x)))`` with ``x = alpha^2 tan^2(theta_w)``; returns
    ``inf`` for a tangent direction (``w.z == 0``), so that ``G1 = 0`` there.
    """
    s2 = wx * wx + wy * wy
    if s2 <= 0.0:
        return 0.0
    if wz == 0.0:
        return math.inf
    t = alpha * math.sqrt(s2) / abs(wz)  # alpha tan(theta_w), without squaring a tiny w.z
    if t > 1e15:
        # sqrt(1 + t^2) = t + 1/(2t) + ...: Lambda = (t - 1)/2 to double precision
        return 0.5 * t - 0.5
    x = t * t
    return x / (2.0 * (1.0 + math.sqrt(1.0 + x)))


@njit(cache=True)
def smith_g1(wx, wy, wz, alpha):
    """Smith masking ``G1(w) = 1 / (1 + Lambda(w))`` (0 for a tangent ``w``)."""
    lam = smith_lambda(wx, wy, wz, alpha)
    if lam == math.inf:
        return 0.0
    return 1.0 / (1.0 + lam)


@njit(cache=True)
def g2_transmission(lam_i, lam_o):
    """Height-correlated masking-shadowing for transmission, ``Beta(1 + lam_i, 1 + lam_o)``.

    Computed as ``exp(lgamma(p) + lgamma(q) - lgamma(p + q))``: ``Gamma`` itself overflows at
    grazing angles where ``Lambda`` is large. Returns 0 when either ``Lambda`` is infinite.
    """
    if lam_i == math.inf or lam_o == math.inf:
        return 0.0
    p = 1.0 + lam_i
    q = 1.0 + lam_o
    return math.exp(math.lgamma(p) + math.lgamma(q) - math.lgamma(p + q))


@njit(cache=True)
def g2_reflection(lam_i, lam_o):
    """Height-correlated masking-shadowing for reflection, ``1 / (1 + lam_i + lam_o)``."""
    if lam_i == math.inf or lam_o == math.inf:
        return 0.0
    return 1.0 / (1.0 + lam_i + lam_o)


@njit(cache=True)
def fresnel_dielectric(c, eta):
    """Unpolarized dielectric Fresnel reflectance.

    ``c``: cosine between the incident direction and the **facet** normal (its absolute value is
    used); ``eta``: index of the far side over the index of the near side (use ``1/eta`` when
    light leaves the leaf). Returns 1 under total internal reflection and at ``c == 0``.
    """
    c = abs(c)
    if c > 1.0:
        c = 1.0
    if c <= 0.0:
        return 1.0
    g2 = eta * eta - 1.0 + c * c
    if g2 <= 0.0:
        return 1.0
    g = math.sqrt(g2)
    a = (g - c) / (g + c)
    b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
    f = 0.5 * a * a * (1.0 + b * b)
    if f > 1.0:
        return 1.0
    return f


@njit(cache=True)
def sample_vndf(wx, wy, wz, alpha, u1, u2):
    """Sample a facet normal from the GGX distribution of normals visible from ``w``.

    ``w`` must have ``w.z > 0``; ``u1, u2`` uniform in [0, 1). Returns ``(hx, hy, hz)`` with
    density ``D_w(h) = G1(w) max(0, w.h) D(h) / w.z``. Method of Heitz (2018): stretch ``w`` to
    the unit-roughness configuration, sample the projected hemisphere, unstretch.
    """
    # stretched view direction
    vx = alpha * wx
    vy = alpha * wy
    vz = wz
    inv = 1.0 / math.sqrt(vx * vx + vy * vy + vz * vz)
    vx *= inv
    vy *= inv
    vz *= inv
    # orthonormal basis (t1, t2, v)
    lensq = vx * vx + vy * vy
    if lensq > 0.0:
        il = 1.0 / math.sqrt(lensq)
        t1x = -vy * il
        t1y = vx * il
        t1z = 0.0
    else:
        t1x = 1.0
        t1y = 0.0
        t1z = 0.0
    t2x = vy * t1z - vz * t1y
    t2y = vz * t1x - vx * t1z
    t2z = vx * t1y - vy * t1x
    # uniform point on the unit disk, warped onto the visible half
    r = math.sqrt(u1)
    phi = TWO_PI * u2
    p1 = r * math.cos(phi)
    p2 = r * math.sin(phi)
    s = 0.5 * (1.0 + vz)
    p2 = (1.0 - s) * math.sqrt(max(0.0, 1.0 - p1 * p1)) + s * p2
    p3 = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
    nx = p1 * t1x + p2 * t2x + p3 * vx
    ny = p1 * t1y + p2 * t2y + p3 * vy
    nz = p1 * t1z + p2 * t2z + p3 * vz
    return unstretch(nx, ny, nz, alpha, alpha)


@njit(cache=True)
def unstretch(nx, ny, nz, ax, ay):
    """The facet normal of a surface of roughness ``(ax, ay)`` whose unit-roughness (stretched)
    image is ``n``: ``normalize(ax nx, ay ny, max(0, nz))``."""
    hx = ax * nx
    hy = ay * ny
    hz = max(0.0, nz)
    inv = 1.0 / math.sqrt(hx * hx + hy * hy + hz * hz)
    return hx * inv, hy * inv, hz * inv


@njit(cache=True)
def vndf_pdf(wx, wy, wz, hx, hy, hz, alpha):
    """Density of :func:`sample_vndf`: ``G1(w) max(0, w.h) D(h) / w.z`` (1/sr over ``h``)."""
    if wz <= 0.0:
        return 0.0
    wh = wx * hx + wy * hy + wz * hz
    if wh <= 0.0:
        return 0.0
    return smith_g1(wx, wy, wz, alpha) * wh * ggx_d(hx, hy, hz, alpha) / wz


@njit(cache=True)
def refract(wx, wy, wz, hx, hy, hz, eta):
    """Refract ``w`` (pointing away from the surface, ``w.h > 0``) through the facet ``h``.

    ``eta``: index of the far side over the index of the side of ``w``. Returns
    ``(ok, tx, ty, tz)``; ``ok`` is False under total internal reflection.
    """
    c = wx * hx + wy * hy + wz * hz
    inv_eta = 1.0 / eta
    sin2t = inv_eta * inv_eta * max(0.0, 1.0 - c * c)
    if sin2t >= 1.0:
        return False, 0.0, 0.0, 0.0
    ct = math.sqrt(1.0 - sin2t)
    k = inv_eta * c - ct
    return True, -inv_eta * wx + k * hx, -inv_eta * wy + k * hy, -inv_eta * wz + k * hz


@njit(cache=True)
def reflect(wx, wy, wz, hx, hy, hz):
    """Mirror ``w`` about the facet normal ``h``: ``2 (w.h) h - w``."""
    c = 2.0 * (wx * hx + wy * hy + wz * hz)
    return c * hx - wx, c * hy - wy, c * hz - wz


@njit(cache=True)
def refraction_half_vector(ix, iy, iz, ox, oy, oz, eta_i, eta_o):
    """Generalized half vector of a refraction between ``i`` (index ``eta_i``) and ``o``
    (index ``eta_o``), both pointing away from the interface (Walter et al. 2007, eq. 16).

    Returns ``(hx, hy, hz, nrm2)``: ``h = -normalize(eta_i i + eta_o o)`` oriented to
    ``h.z >= 0``, and ``nrm2 = |eta_i i + eta_o o|^2`` (the squared denominator of the
    refraction Jacobian, ``(eta_i i.h + eta_o o.h)^2``). ``nrm2 == 0`` when undefined.
    """
    hx = -(eta_i * ix + eta_o * ox)
    hy = -(eta_i * iy + eta_o * oy)
    hz = -(eta_i * iz + eta_o * oz)
    nrm2 = hx * hx + hy * hy + hz * hz
    if nrm2 <= 0.0:
        return 0.0, 0.0, 1.0, 0.0
    inv = 1.0 / math.sqrt(nrm2)
    if hz < 0.0:
        inv = -inv
    return hx * inv, hy * inv, hz * inv, nrm2


@njit(cache=True)
def ggx_d_aniso(hx, hy, hz, ax, ay):
    """Anisotropic GGX ``D(h) = 1 / (pi ax ay (hx^2/ax^2 + hy^2/ay^2 + hz^2)^2)`` (1/sr); 0 for
    ``h.z <= 0``. Normalised: the projected facet area ``int D(h) h.z dh`` is 1."""
    if hz <= 0.0:
        return 0.0
    sx = hx / ax
    sy = hy / ay
    t = sx * sx + sy * sy + hz * hz
    if t <= 0.0:
        return 0.0
    return 1.0 / (math.pi * ax * ay * t * t)


@njit(cache=True)
def smith_lambda_aniso(wx, wy, wz, ax, ay):
    """Smith's ``Lambda(w)`` for anisotropic GGX: the isotropic form with the roughness of
    ``w``'s azimuth, ``alpha(phi)^2 tan^2 = (ax^2 wx^2 + ay^2 wy^2) / wz^2``; ``inf`` for a
    tangent ``w``, 0 along the normal."""
    px = ax * wx
    py = ay * wy
    s2 = px * px + py * py
    if s2 <= 0.0:
        return 0.0
    if wz == 0.0:
        return math.inf
    t = math.sqrt(s2) / abs(wz)
    if t > 1e15:
        return 0.5 * t - 0.5
    x = t * t
    return x / (2.0 * (1.0 + math.sqrt(1.0 + x)))


@njit(cache=True)
def sample_vndf_aniso(wx, wy, wz, ax, ay, u1, u2):
    """Sample a facet normal of an anisotropic GGX surface visible from ``w`` (``w.z > 0``):
    stretch ``w`` by ``(ax, ay, 1)`` to the unit-roughness surface, sample its visible normals
    (:func:`sample_vndf` with roughness 1), unstretch by the same factors. Density
    :func:`vndf_pdf_aniso`."""
    nx, ny, nz = sample_vndf(ax * wx, ay * wy, wz, 1.0, u1, u2)
    return unstretch(nx, ny, nz, ax, ay)


@njit(cache=True)
def vndf_pdf_aniso(wx, wy, wz, hx, hy, hz, ax, ay):
    """Density of :func:`sample_vndf_aniso`: ``G1(w) max(0, w.h) D(h) / w.z`` (1/sr over ``h``)."""
    if wz <= 0.0:
        return 0.0
    wh = wx * hx + wy * hy + wz * hz
    if wh <= 0.0:
        return 0.0
    lam = smith_lambda_aniso(wx, wy, wz, ax, ay)
    if lam == math.inf:
        return 0.0
    return wh * ggx_d_aniso(hx, hy, hz, ax, ay) / ((1.0 + lam) * wz)
