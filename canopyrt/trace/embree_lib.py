"""The Embree 4 C library that the ``embreex`` wheel ships, called directly: from Python through
ctypes to build scenes, and from numba kernels for the ray queries.

Invariant: a query made here returns exactly what Embree computes for that ray on a device of
the given instruction set (ISA), nothing else: no float32 copies of whole batches, no Python per
ray. Two devices created with the same ``isa`` on any x86-64 machine give bitwise-equal answers;
a device left to choose its ISA (``isa=None``) uses the widest the processor has, whose float32
hit distances can differ from another ISA's in the last bit.

::

    lib = embree_library()                         # found beside embreex, or a clear error
    dev = Device(isa="sse4.2")
    scene = dev.scene(vertices32, triangles)        # committed
    intersect_rays(lib.rtcIntersect1, scene.handle, o, d, tfar, prim, t)   # numba, prange

Where the library lies (the wheels' own layout, by platform): Linux
``site-packages/embreex.libs/libembree4-<hash>.so.4`` (auditwheel), macOS
``site-packages/embreex/.dylibs/libembree4.4.dylib`` (delocate), Windows
``site-packages/embreex.libs/embree4.dll`` beside ``tbb12.dll`` (delvewheel).

The C functions reach numba as ctypes function objects passed as *arguments* (numba types them
by signature and passes the address at run time), so the kernels stay in numba's on-disk cache:
a second process compiles nothing. Baking an address into a kernel would defeat that cache.

Struct layout used by the kernels (Embree 4, one instance level, 16-byte aligned): an
``RTCRayHit`` is 24 float32 slots: ray ``org`` 0-2, ``tnear`` 3, ``dir`` 4-6, ``time`` 7,
``tfar`` 8, ``mask`` 9, ``id`` 10, ``flags`` 11; hit ``Ng`` 12-14, ``u`` 15, ``v`` 16,
``primID`` 17, ``geomID`` 18, ``instID`` 19; ``rtcOccluded1`` reads the first 12 (an
``RTCRay``) and sets ``tfar`` to ``-inf`` when the ray is blocked. An ``RTCRay4`` (for
``rtcOccluded4``, :func:`ray4_block`) holds the same twelve fields for four rays field by field
(slot ``4 * field + lane``), beside a ``valid`` mask of four int32 (-1: a ray, 0: an empty
lane), both 16-byte aligned.
"""

from __future__ import annotations

import ctypes
import glob
import os
import platform
import sys

import numpy as np
from numba import njit, prange

from ..progress import log

INVALID_ID = 0xFFFFFFFF
"""Embree's ``RTC_INVALID_GEOMETRY_ID``: no hit."""
RAYHIT_SLOTS = 24
"""float32 slots of one ``RTCRayHit`` (96 bytes)."""
ISAS = ("sse2", "sse4.2", "avx", "avx2", "avx512")
"""Instruction sets an x86-64 Embree device can be pinned to (``rtcNewDevice("isa=...")``)."""
X86_64 = platform.machine().lower() in ("x86_64", "amd64", "x64")
DEFAULT_ISA = "sse4.2" if X86_64 else None
"""The pinned default on x86-64: every such processor of the last fifteen years has SSE4.2
(x86-64-v2), so a cluster of mixed machines and a checkpoint resumed elsewhere give bitwise-equal
hits (``benchmarks/embree_direct.py`` measures what the pin costs against the processor's widest
set). Other processors (arm64) have one vector unit and are left to Embree (``None``)."""


def resolve_isa(name: str | None) -> str | None:
    """The device ISA of a scene's ``simulation.embree_isa``: ``None`` or ``"pinned"`` ->
    :data:`DEFAULT_ISA`; ``"native"`` -> ``None`` (Embree's choice); else the name itself."""
    if name is None or name == "pinned":
        return DEFAULT_ISA
    return None if name == "native" else name


def isa_label(isa: str | None) -> str:
    """How a result names the ISA its hits came from."""
    return isa if isa else f"native ({platform.machine() or 'unknown processor'})"

GEOMETRY_TRIANGLE, GEOMETRY_QUAD, GEOMETRY_INSTANCE = 0, 1, 121
BUFFER_INDEX, BUFFER_VERTEX = 0, 1
FORMAT_UINT3, FORMAT_UINT4, FORMAT_FLOAT3 = 0x5003, 0x5004, 0x9003
FORMAT_FLOAT3X4_COLUMN_MAJOR = 0x9234
BUILD_QUALITY = {"low": 0, "medium": 1, "high": 2}
ERRORS = {1: "unknown error", 2: "invalid argument", 3: "invalid operation", 4: "out of memory",
          5: "the processor does not support that instruction set", 6: "cancelled"}


class EmbreeLibraryError(RuntimeError):
    """The Embree 4 library is missing beside embreex, or an Embree call failed."""


class UnsupportedISAError(EmbreeLibraryError, ValueError):
    """The processor lacks the instruction set a device was pinned to (a choice the user can
    change, hence also a ``ValueError``)."""


def library_candidates() -> list[str]:
    """The places the Embree 4 library of the installed embreex wheel may be, most likely first
    (glob patterns, one per platform layout)."""
    import embreex

    pkg = os.path.dirname(os.path.abspath(embreex.__file__))
    libs = pkg + ".libs"
    if sys.platform == "darwin":
        return [os.path.join(pkg, ".dylibs", "libembree4*.dylib"), os.path.join(libs, "libembree4*.dylib")]
    if sys.platform == "win32":
        return [os.path.join(libs, "embree4*.dll"), os.path.join(pkg, "embree4*.dll")]
    return [os.path.join(libs, "libembree4*.so*"), os.path.join(pkg, "libembree4*.so*")]


_LIBRARY = {}   # path -> the loaded, typed library (loading twice gives the same handle anyway)

_SIGNATURES = {
    "rtcNewDevice": ([ctypes.c_char_p], ctypes.c_void_p),
    "rtcReleaseDevice": ([ctypes.c_void_p], None),
    "rtcGetDeviceError": ([ctypes.c_void_p], ctypes.c_int),
    "rtcNewScene": ([ctypes.c_void_p], ctypes.c_void_p),
    "rtcReleaseScene": ([ctypes.c_void_p], None),
    "rtcSetSceneBuildQuality": ([ctypes.c_void_p, ctypes.c_int], None),
    "rtcCommitScene": ([ctypes.c_void_p], None),
    "rtcNewGeometry": ([ctypes.c_void_p, ctypes.c_int], ctypes.c_void_p),
    "rtcSetSharedGeometryBuffer": ([ctypes.c_void_p, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_void_p,
                                    ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t], None),
    "rtcCommitGeometry": ([ctypes.c_void_p], None),
    "rtcAttachGeometry": ([ctypes.c_void_p, ctypes.c_void_p], ctypes.c_uint),
    "rtcReleaseGeometry": ([ctypes.c_void_p], None),
    "rtcSetGeometryInstancedScene": ([ctypes.c_void_p, ctypes.c_void_p], None),
    "rtcSetGeometryTransform": ([ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_void_p], None),
    # the queries: (scene, RTCRayHit* or RTCRay*, arguments* = NULL), called from numba
    "rtcIntersect1": ([ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p], None),
    "rtcOccluded1": ([ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p], None),
    # (valid*, scene, RTCRay4*, arguments* = NULL): four rays at once
    "rtcOccluded4": ([ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p], None),
}


def embree_library(candidates: list[str] | None = None):
    """The Embree 4 library beside embreex (a ``ctypes.CDLL`` with the functions used here
    typed); :class:`EmbreeLibraryError` naming every place looked when there is none."""
    patterns = library_candidates() if candidates is None else candidates
    found = [p for pattern in patterns for p in sorted(glob.glob(pattern))]
    if not found:
        raise EmbreeLibraryError("the Embree 4 library that embreex installs was not found; looked for "
                                 + ", ".join(patterns) + ". Reinstall embreex from its wheel "
                                 "(pip install --force-reinstall embreex): a build from source does not "
                                 "ship the library beside the package")
    path = found[0]
    if path not in _LIBRARY:
        if sys.platform == "win32":               # its tbb12.dll lies beside it
            os.add_dll_directory(os.path.dirname(path))
        try:
            lib = ctypes.CDLL(path)
        except OSError as exc:
            raise EmbreeLibraryError(f"cannot load the Embree library {path}: {exc}") from None
        for name, (args, res) in _SIGNATURES.items():
            f = getattr(lib, name)
            f.argtypes, f.restype = args, res
        _LIBRARY[path] = lib
        log.debug("Embree library: %s", path)
    return _LIBRARY[path]


class Device:
    """An Embree device pinned to ``isa`` (one of :data:`ISAS`, default :data:`DEFAULT_ISA`;
    ``None``: Embree chooses the widest the processor has). ``threads``: BVH build threads
    (0 = all cores)."""

    def __init__(self, isa: str | None = DEFAULT_ISA, threads: int = 0, library=None):
        if isa is not None and isa not in ISAS:
            raise ValueError(f"unknown Embree instruction set {isa!r}: give one of {', '.join(ISAS)} or None")
        if isa is not None and not X86_64:
            raise ValueError(f"Embree instruction sets can be pinned on x86-64 only; this processor is "
                             f"{platform.machine()}: use simulation.embree_isa = \"native\"")
        self.lib = library or embree_library()
        self.isa = isa
        config = f"threads={int(threads)}" + (f",isa={isa}" if isa else "")
        self.handle = self.lib.rtcNewDevice(config.encode())
        log.debug("Embree device (%s)%s", config, "" if self.handle else ": refused")
        if not self.handle:
            code = self.lib.rtcGetDeviceError(None)
            if code == 5:
                raise UnsupportedISAError(f"this processor does not support the instruction set {isa}: set "
                                          "simulation.embree_isa to \"pinned\" (the default), \"native\" or a "
                                          "set it has")
            raise EmbreeLibraryError(f"Embree could not create a device ({config}): "
                                     f"{ERRORS.get(code, f'error {code}')}")

    def check(self, what: str) -> None:
        """Raise :class:`EmbreeLibraryError` if the last call on this device failed."""
        code = self.lib.rtcGetDeviceError(self.handle)
        if code:
            raise EmbreeLibraryError(f"Embree failed to {what}: {ERRORS.get(code, f'error {code}')}")

    def scene(self, vertices, indices, quality: str = "medium") -> "Scene":
        """A committed scene of one mesh: ``vertices`` (V, 3) float32, ``indices`` (P, 3)
        uint32 triangles or (P, 4) uint32 quads; ``quality``: BVH build quality (low, medium,
        high). The vertices are copied into 16-byte rows (Embree's own layout); the indices are
        shared, and the returned :class:`Scene` keeps both alive."""
        return Scene(self, vertices, indices, quality)

    def instances(self, scene: "Scene", translations, quality: str = "medium") -> "Scene":
        """A committed scene of copies of ``scene`` moved by each of ``translations`` ((k, 3)
        float, m) as Embree instances (a two-level BVH): the geometry is held once. A hit's
        ``primID`` is the primitive of ``scene`` whatever copy it lies on (``instID`` says
        which); distances are those of the ray moved into the copy's frame (in float32)."""
        t = np.asarray(translations, dtype=np.float64)
        if t.ndim != 2 or t.shape[1] != 3 or not np.all(np.isfinite(t)):
            raise ValueError("translations must be a (k, 3) array of finite offsets (m)")
        return self.place([(scene, np.broadcast_to(np.eye(3), (t.shape[0], 3, 3)), t)], quality)

    def place(self, parts, quality: str = "medium") -> "Scene":
        """A committed scene of instances: ``parts`` is a list of ``(scene, linear, shift)``,
        each ``linear`` (k, 3, 3) and ``shift`` (k, 3) the affine maps ``x -> linear x + shift``
        of k copies of ``scene``. Instances are numbered (Embree's ``instID``) in the order of
        the parts, then of their copies. A hit's ``primID`` is the primitive of the copied scene;
        its distance is in units of the world ray (Embree moves the ray, not the distance)."""
        return InstanceScene(self, parts, quality)

    def __del__(self):
        if getattr(self, "handle", None):
            self.lib.rtcReleaseDevice(self.handle)
            self.handle = None


def _attach(lib, scene, geometry) -> None:
    """Commit ``geometry``, attach it to ``scene`` and drop our reference (the scene keeps one)."""
    lib.rtcCommitGeometry(geometry)
    lib.rtcAttachGeometry(scene, geometry)
    lib.rtcReleaseGeometry(geometry)


def _commit(device, scene, quality: str, what: str) -> None:
    """Build ``scene``'s BVH at ``quality``; raise if Embree failed to ``what``."""
    device.lib.rtcSetSceneBuildQuality(scene, BUILD_QUALITY[quality])
    device.lib.rtcCommitScene(scene)
    device.check(what)


class Scene:
    """One committed Embree scene on a :class:`Device`; ``handle`` is what the kernels take."""

    def __init__(self, device: Device, vertices, indices, quality: str = "medium"):
        v = np.asarray(vertices)
        ix = np.asarray(indices)
        if v.dtype != np.float32 or v.ndim != 2 or v.shape[1] != 3 or not v.flags.c_contiguous:
            raise ValueError("vertices must be a C-contiguous (V, 3) float32 array")
        if ix.dtype != np.uint32 or ix.ndim != 2 or ix.shape[1] not in (3, 4) or not ix.flags.c_contiguous:
            raise ValueError("indices must be a C-contiguous (P, 3) or (P, 4) uint32 array")
        if ix.size and int(ix.max()) >= v.shape[0]:
            raise ValueError("an index points past the last vertex")
        if quality not in BUILD_QUALITY:
            raise ValueError(f"quality must be one of {', '.join(BUILD_QUALITY)}, not {quality!r}")
        lib = device.lib
        self.device, self._keep = device, (v, ix)
        quads = ix.shape[1] == 4
        self.handle = lib.rtcNewScene(device.handle)
        if ix.shape[0]:
            g = lib.rtcNewGeometry(device.handle, GEOMETRY_QUAD if quads else GEOMETRY_TRIANGLE)
            v16 = np.zeros((v.shape[0], 4), np.float32)   # 16-byte vertices, as Embree lays out its own
            v16[:, :3] = v
            self._keep = (v16, ix)
            lib.rtcSetSharedGeometryBuffer(g, BUFFER_VERTEX, 0, FORMAT_FLOAT3, v16.ctypes.data, 0, 16, v.shape[0])
            lib.rtcSetSharedGeometryBuffer(g, BUFFER_INDEX, 0, FORMAT_UINT4 if quads else FORMAT_UINT3,
                                           ix.ctypes.data, 0, 4 * ix.shape[1], ix.shape[0])
            _attach(lib, self.handle, g)
        _commit(device, self.handle, quality, "build the scene")

    def __del__(self):
        if getattr(self, "handle", None):
            self.device.lib.rtcReleaseScene(self.handle)
            self.handle = None


class InstanceScene(Scene):
    """Instances of :class:`Scene` objects (see :meth:`Device.place`); keeps them alive."""

    def __init__(self, device: Device, parts, quality: str = "medium"):
        if quality not in BUILD_QUALITY:
            raise ValueError(f"quality must be one of {', '.join(BUILD_QUALITY)}, not {quality!r}")
        lib = device.lib
        self.device, self.children, self._keep = device, [], []
        self.count = 0
        xfms = []
        for scene, linear, shift in parts:
            lin = np.asarray(linear, dtype=np.float64)
            t = np.asarray(shift, dtype=np.float64)
            if t.ndim != 2 or t.shape[1] != 3 or lin.shape != (t.shape[0], 3, 3):
                raise ValueError("each part needs linear maps (k, 3, 3) and shifts (k, 3)")
            if not (np.all(np.isfinite(t)) and np.all(np.isfinite(lin))):
                raise ValueError("instance transforms must be finite")
            if scene.device is not device:
                raise ValueError("an instance and the scene it copies must be on the same device")
            # column-major 3x4: the linear map's columns, then the shift
            x = np.concatenate([np.swapaxes(lin, 1, 2).reshape(-1, 9), t], axis=1).astype(np.float32)
            xfms.append((scene, np.ascontiguousarray(x)))
            self.children.append(scene)
        self.handle = lib.rtcNewScene(device.handle)
        for scene, x in xfms:
            for row in x:
                g = lib.rtcNewGeometry(device.handle, GEOMETRY_INSTANCE)
                lib.rtcSetGeometryInstancedScene(g, scene.handle)
                lib.rtcSetGeometryTransform(g, 0, FORMAT_FLOAT3X4_COLUMN_MAJOR, row.ctypes.data)
                _attach(lib, self.handle, g)
                self.count += 1
            self._keep.append(x)
        _commit(device, self.handle, quality, "build the instance scene")


def rayhit_buffer(n: int) -> np.ndarray:
    """(n, :data:`RAYHIT_SLOTS`) float32 rows, each a 16-byte aligned ``RTCRayHit``."""
    raw = np.zeros(n * RAYHIT_SLOTS + 4, dtype=np.float32)
    skip = (-raw.ctypes.data % 16) // 4
    return raw[skip:skip + n * RAYHIT_SLOTS].reshape(n, RAYHIT_SLOTS)


@njit(cache=True, nogil=True)
def rayhit_row():
    """One 16-byte aligned ``RTCRayHit`` (float32 slots), made inside numba."""
    raw = np.zeros(RAYHIT_SLOTS + 4, dtype=np.float32)
    skip = ((16 - raw.ctypes.data % 16) % 16) // 4
    return raw[skip:skip + RAYHIT_SLOTS]


RAY4_SLOTS = 48
"""float32 slots of one ``RTCRay4`` (four rays, 192 bytes)."""


@njit(cache=True, nogil=True)
def ray4_block():
    """One 16-byte aligned ``RTCRay4`` (float32 slots) and its ``valid`` mask (int32, 4), made
    inside numba, every field zero."""
    raw = np.zeros(RAY4_SLOTS + 4 + 4, dtype=np.float32)
    skip = ((16 - raw.ctypes.data % 16) % 16) // 4
    return raw[skip:skip + RAY4_SLOTS], raw[skip + RAY4_SLOTS:skip + RAY4_SLOTS + 4].view(np.int32)


@njit(cache=True, nogil=True, inline="always")
def set_ray4(r, k, ox, oy, oz, dx, dy, dz, tfar):
    """Write a ray into lane ``k`` of the ``RTCRay4`` ``r`` (float32 slots)."""
    ri = r.view(np.uint32)
    r[k] = ox
    r[4 + k] = oy
    r[8 + k] = oz
    r[12 + k] = 0.0             # tnear
    r[16 + k] = dx
    r[20 + k] = dy
    r[24 + k] = dz
    r[28 + k] = 0.0             # time
    r[32 + k] = tfar
    ri[36 + k] = INVALID_ID     # mask: every geometry
    ri[40 + k] = 0              # id
    ri[44 + k] = 0              # flags


@njit(cache=True, nogil=True, inline="always")
def set_ray(b, ox, oy, oz, dx, dy, dz, tfar):
    """Write a ray into one ``RTCRayHit`` row (float32 slots) with no hit yet."""
    bi = b.view(np.uint32)
    b[0] = ox
    b[1] = oy
    b[2] = oz
    b[3] = 0.0                  # tnear
    b[4] = dx
    b[5] = dy
    b[6] = dz
    b[7] = 0.0                  # time
    b[8] = tfar
    bi[9] = INVALID_ID          # mask: every geometry
    bi[10] = 0                  # id
    bi[11] = 0                  # flags
    bi[17] = INVALID_ID         # primID
    bi[18] = INVALID_ID         # geomID


@njit(cache=True, nogil=True, parallel=True)
def intersect_rays(intersect1, scene, origins, directions, tfar, buf, prim_out, t_out):
    """Nearest hit within ``tfar`` of every ray, through ``intersect1`` (the library's
    ``rtcIntersect1``, passed as a ctypes function): ``prim_out`` the primitive index or -1,
    ``t_out`` the float32 hit distance (``tfar`` on a miss). ``origins``, ``directions``: (n, 3)
    float32 in the scene's frame; ``buf``: a :func:`rayhit_buffer` of at least n rows."""
    for i in prange(origins.shape[0]):
        b = buf[i]
        set_ray(b, origins[i, 0], origins[i, 1], origins[i, 2],
                directions[i, 0], directions[i, 1], directions[i, 2], tfar[i])
        intersect1(scene, b.ctypes.data, 0)
        if b.view(np.uint32)[18] != INVALID_ID:
            prim_out[i] = b.view(np.uint32)[17]
            t_out[i] = b[8]
        else:
            prim_out[i] = -1
            t_out[i] = tfar[i]


@njit(cache=True, nogil=True, parallel=True)
def occluded_rays(occluded1, scene, origins, directions, tfar, buf, hit_out):
    """Whether anything lies within ``tfar`` along every ray (``rtcOccluded1``): ``hit_out``
    1 or 0. Arguments as :func:`intersect_rays`."""
    for i in prange(origins.shape[0]):
        b = buf[i]
        set_ray(b, origins[i, 0], origins[i, 1], origins[i, 2],
                directions[i, 0], directions[i, 1], directions[i, 2], tfar[i])
        occluded1(scene, b.ctypes.data, 0)
        hit_out[i] = 1 if b[8] == -np.inf else 0
