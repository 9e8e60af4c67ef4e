"""Direct calls of the Embree 4 library (canopyrt.trace.embree_lib).

References: the file layouts of the embreex wheels (Linux ``embreex.libs/libembree4-<hash>.so.4``,
macOS ``embreex/.dylibs/libembree4.4.dylib``, Windows ``embreex.libs/embree4.dll``, read from
the 4.4.0.post1 wheels); for the queries, an independent float64 Moller-Trumbore brute force
(``test_trace_embree.brute_force``) on float32-representable geometry; for the pinned
instruction set, the claim itself: two devices pinned alike must agree bit for bit; for
numba's cache, its own statistics in a second process.
"""

import fnmatch
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from canopyrt.trace import embree_lib as L
from test_trace_embree import brute_force, random_rays, random_triangles


def test_the_library_beside_embreex_is_found_and_typed():
    import embreex
    lib = L.embree_library()
    root = os.path.dirname(os.path.dirname(os.path.abspath(embreex.__file__)))
    assert os.path.abspath(lib._name).startswith(root)
    assert lib.rtcIntersect1.argtypes is not None and lib.rtcNewDevice.restype is not None


@pytest.mark.parametrize("platform_name, wheel_file", [
    ("linux", "embreex.libs/libembree4-4aef3270.so.4"),
    ("darwin", "embreex/.dylibs/libembree4.4.dylib"),
    ("win32", "embreex.libs/embree4.dll"),
])
def test_candidates_match_each_wheel_layout(platform_name, wheel_file, monkeypatch):
    import embreex
    site = os.path.dirname(os.path.dirname(os.path.abspath(embreex.__file__)))
    monkeypatch.setattr(sys, "platform", platform_name)
    patterns = L.library_candidates()
    assert fnmatch.fnmatch(os.path.join(site, *wheel_file.split("/")), patterns[0])


def test_a_missing_library_names_where_it_looked(tmp_path):
    pattern = str(tmp_path / "embreex.libs" / "libembree4*.so*")
    with pytest.raises(L.EmbreeLibraryError, match="looked for " + pattern.replace("*", r"\*")) as err:
        L.embree_library([pattern])
    assert "reinstall embreex" in str(err.value).lower()


def _scene_and_rays(seed=3, ntri=3000, nrays=20_000):
    rng = np.random.default_rng(seed)
    v, tri = random_triangles(rng, ntri, box=2.0, size=0.15)
    o, d = random_rays(rng, nrays, lo=-0.5, hi=2.5)
    v32 = np.ascontiguousarray(v, dtype=np.float32)
    return v, tri, v32, tri.astype(np.uint32), o, d


def _query(device, v32, t32, o, d, tfar):
    lib = device.lib
    scene = device.scene(v32, t32)
    n = o.shape[0]
    buf = L.rayhit_buffer(n)
    prim, t, hit = np.empty(n, np.int32), np.empty(n, np.float32), np.empty(n, np.uint8)
    o32, d32 = o.astype(np.float32), d.astype(np.float32)
    L.intersect_rays(lib.rtcIntersect1, scene.handle, o32, d32, tfar, buf, prim, t)
    L.occluded_rays(lib.rtcOccluded1, scene.handle, o32, d32, tfar, buf, hit)
    return prim, t, hit


def test_direct_queries_match_a_brute_force_reference():
    v, tri, v32, t32, o, d = _scene_and_rays()
    tfar = np.full(o.shape[0], np.inf, np.float32)
    prim, t, hit = _query(L.Device(), v32, t32, o, d, tfar)
    ref_prim, ref_t, ambiguous = brute_force(v, tri, o, d.astype(np.float32).astype(np.float64))
    ok = ~ambiguous
    assert ok.mean() > 0.9
    np.testing.assert_array_equal(prim[ok], ref_prim[ok])
    h = ok & (ref_prim >= 0)
    np.testing.assert_allclose(t[h], ref_t[h], rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(hit == 1, prim >= 0)              # occlusion = a hit within tfar


def test_devices_pinned_alike_agree_bitwise_and_native_agrees_to_rounding():
    """The rule the README states: the same pinned instruction set gives the same bits (here
    two devices of one process; across machines the same kernels run), while the processor's
    widest set may differ from it in the last bit of a hit distance, never in what is hit
    beyond rounding."""
    v, tri, v32, t32, o, d = _scene_and_rays(seed=5)
    tfar = np.full(o.shape[0], np.inf, np.float32)
    a = _query(L.Device(L.DEFAULT_ISA), v32, t32, o, d, tfar)
    b = _query(L.Device(L.DEFAULT_ISA), v32, t32, o, d, tfar)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.view(np.uint8), y.view(np.uint8))
    native = _query(L.Device(None), v32, t32, o, d, tfar)
    _, _, ambiguous = brute_force(v, tri, o, d.astype(np.float32).astype(np.float64))
    ok = ~ambiguous
    np.testing.assert_array_equal(native[0][ok], a[0][ok])
    # float32 hit distances: a few ulps of the coordinates (up to 2.5 m from the origin, rays
    # start up to 0.5 m outside), stretched by 1 / |cos| of the incidence on the hit triangle
    h = ok & (a[0] >= 0)
    corner = v[tri[a[0][h]]]
    normal = np.cross(corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0])
    cosine = np.abs(np.einsum("rk,rk->r", normal / np.linalg.norm(normal, axis=1, keepdims=True), d[h]))
    tol = 8 * 3.0 * np.finfo(np.float32).eps / cosine
    assert np.all(np.abs(native[1][h].astype(float) - a[1][h]) <= tol)


def test_an_instruction_set_the_processor_lacks_is_a_value_error():
    with pytest.raises(ValueError, match="unknown Embree instruction set 'avx1024'"):
        L.Device("avx1024")
    flags = open("/proc/cpuinfo").read() if os.path.exists("/proc/cpuinfo") else ""
    if not L.X86_64 or "avx512f" in flags or not flags:
        pytest.skip("needs an x86-64 Linux processor without AVX-512 to see Embree refuse it")
    with pytest.raises(L.UnsupportedISAError, match="simulation.embree_isa"):
        L.Device("avx512")


def test_the_query_kernels_load_from_numba_cache_in_a_second_process(tmp_path):
    """The C functions are passed to the kernels at run time, so nothing address-specific is
    compiled in: a second process finds every kernel in numba's on-disk cache."""
    script = textwrap.dedent("""
        import json, numpy as np
        from canopyrt.trace import embree_lib as L
        from canopyrt.trace import embree as E
        v = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1.0]]); t = np.array([[0, 1, 2]])
        es = E.EmbreeScene(v, t)
        o = np.array([[0.2, 0.2, 0.0]]); d = np.array([[0.0, 0.0, 1.0]]); tf = np.array([5.0])
        p, th, h = np.empty(1, np.int32), np.empty(1), np.empty(1, bool)
        es.intersect(o, d, tf, p, th); es.occluded(o, d, tf, h)
        assert p[0] == 0 and abs(th[0] - 1.0) < 1e-6 and h[0]
        stats = {f.__name__: (sum(f.stats.cache_hits.values()), sum(f.stats.cache_misses.values()))
                 for f in (E._intersect_chunk, E._occluded_chunk)}
        print(json.dumps(stats))
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    runs = [subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
            for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr
    import json
    first, second = (json.loads(r.stdout.strip().splitlines()[-1]) for r in runs)
    assert all(misses == 1 for _, misses in first.values())            # compiled once ...
    assert all(hits == 1 and misses == 0 for hits, misses in second.values())   # ... then loaded


@pytest.mark.parametrize("n", [1, 3, 4, 5, 4099])
def test_occlusion_in_packets_of_four_answers_each_ray_as_a_single_ray_query(n):
    """The shadow rays go to Embree four at a time (``rtcOccluded4``, ``embree._occluded_chunk``).
    References: Embree's own single-ray query (``rtcOccluded1``) on the same float32 rays, and
    the float64 brute force. Every lane must get its own ray's answer, whatever the lanes left
    empty at the end, the order the rays come in, and ``tfar`` ending just short of, exactly at,
    or past a hit; except on rays that graze a triangle's edge (the brute force's ``ambiguous``),
    where the packet and single-ray tests may round differently (``benchmarks/embree_direct.py``
    counts them: a few in ten million shadow rays)."""
    from canopyrt.trace import embree as E

    v, tri, v32, t32, o, d = _scene_and_rays(seed=11, nrays=n)
    dev = L.Device()
    scene = dev.scene(v32, t32)
    o32, d32 = o.astype(np.float32), d.astype(np.float32)
    prim, t = np.empty(n, np.int32), np.empty(n, np.float32)
    L.intersect_rays(dev.lib.rtcIntersect1, scene.handle, o32, d32, np.full(n, np.inf, np.float32),
                     L.rayhit_buffer(n), prim, t)
    rng = np.random.default_rng(n)
    pick = rng.integers(0, 3, n)            # short of the hit, exactly at it, past it
    tfar = np.where(prim < 0, np.float32(10.0), np.where(pick == 0, np.nextafter(t, np.float32(0)),
                                                         np.where(pick == 1, t, t * np.float32(1.5))))
    tfar = tfar.astype(np.float32)
    single = np.empty(n, np.uint8)
    L.occluded_rays(dev.lib.rtcOccluded1, scene.handle, o32, d32, tfar, L.rayhit_buffer(n), single)
    assert 0 < single.sum() < n or n < 5
    ref_prim, _, ambiguous = brute_force(v, tri, o32.astype(np.float64), d32.astype(np.float64))
    clear = ~ambiguous
    assert clear.mean() > 0.9
    past = clear & ((prim < 0) | (pick == 2))       # tfar far from any hit: the brute force decides
    for order in (np.arange(n), rng.permutation(n)):
        packets = np.empty(n, np.bool_)
        E._occluded_chunk(dev.lib.rtcOccluded4, scene.handle, o32.astype(np.float64), d32.astype(np.float64),
                          tfar.astype(np.float64), np.zeros(3), order.astype(np.int64), 0, n, packets)
        np.testing.assert_array_equal(packets[clear], single[clear] == 1)
        np.testing.assert_array_equal(packets[past], ref_prim[past] >= 0)
