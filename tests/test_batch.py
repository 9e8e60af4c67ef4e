"""The batch kernel (canopyrt.trace.batch): a batch traced to its end inside one numba call.

Reference: the wavefront loop written out in Python in this test from the engine's own
kernels, query by query (segment limits, the Embree query through ``EmbreeScene.intersect``,
the events, the peel-off shadow rays, compaction), as the engine ran it before the loop moved
into numba. Both must give bitwise the same tallies and counters; the ray log must hold
exactly the rays the counters say were queried (a conservation check).
"""

import numpy as np
import pytest

from canopyrt.config import load_scene
from canopyrt.trace import engine as E
from canopyrt.trace import kernels as K
from canopyrt.trace.peel import peel_buffers, peel_kernel, peel_targets
from canopyrt.trace.plan import ATOM, make_plan
from canopyrt.trace.records import EVENT_DTYPE, SKY, compact, new_photons
from canopyrt.trace.workspace import Workspace
from canopyrt.trace.sources import start_photons_kernel

LAYER = {"kind": "random_leaves", "name": "layer", "lai": 2.0, "height": [0.5, 1.5], "lad": "spherical",
         "shape": "disk", "size": 0.05, "material": "leaf", "seed": 5}


def _scene(sensors):
    return load_scene({"plot": {"size": [3.0, 3.0]}, "spectral": {"bands": [550.0, 865.0]},
                       "materials": {"leaf": {"kind": "lambertian", "reflectance": [0.1, 0.45],
                                              "transmittance": [0.05, 0.4]},
                                     "soil": {"kind": "lambertian", "reflectance": [0.1, 0.2]}},
                       "canopy": [LAYER], "ground": {"material": "soil"},
                       "illumination": {"sun_zenith": 35.0, "sun_azimuth": 120.0, "diffuse_fraction": 0.3},
                       "sensors": sensors, "simulation": {"photons": 4096, "seed": 11}})


def _python_loop(ctx, first, count):
    """The wavefront loop in Python, one kernel and one Embree query at a time."""
    plan, lay, nb = ctx.plan, ctx.plan.layout, ctx.plan.nbands
    lx, ly = ctx.plot
    kind = np.zeros(count, np.int8)
    ph = new_photons(count, first, False)
    s = plan.sun_direction
    start_photons_kernel(ctx.seed, first, count, lx, ly, plan.z_top, float(s[0]), float(s[1]), float(s[2]),
                         plan.diffuse_fraction, plan.cie_overcast, 0, ph["pos"], ph["dir"], kind)
    ph["flags"] |= np.where(kind == 1, SKY, 0)
    peel = plan.peel is not None
    events = np.empty(count if peel else 0, EVENT_DTYPE)
    ev_w = np.empty((count if peel else 0, nb))
    n_events = np.zeros(1, np.int64)
    w = np.ones((count, nb))
    prim, thit, tfar, endkind = np.empty(count, np.int32), np.empty(count), np.empty(count), np.empty(count, np.int64)
    inst = np.empty(count, np.int32)
    acc = np.zeros((-(-count // ATOM), lay.length))
    counters = np.zeros(K.NCOUNTERS, np.int64)
    mats = plan.materials
    scene = (mats.model, mats.params, mats.ground, mats.wood, float(lx), float(ly), float(plan.z_top),
             float(plan.halo), float(plan.eps), int(ctx.seed), int(plan.max_order), float(plan.rr_threshold))
    tally = (ctx.engine_off, int(nb), float(plan.layer_dz), int(lay.nlayers), plan.crossings)
    split = (ctx.slots, *ctx.element_maps, E.NO_ELEMENT_LOG)
    _, occluded1, handle, offset, _ = ctx.embree_args
    n = count
    while n > 0:
        pos, dirn = np.ascontiguousarray(ph["pos"][:n]), np.ascontiguousarray(ph["dir"][:n])
        K.segment_limits(pos, dirn, n, lx, ly, plan.z_top, plan.halo, tfar, endkind)
        ctx.embree.intersect(pos, dirn, tfar[:n], prim[:n], thit[:n], inst_out=inst[:n])
        counters[K.C_QUERIES] += n
        K.bounce(n, ph, w, prim, inst, thit, tfar, endkind, ctx.surfaces, scene, tally, split, acc, first, ATOM, np.empty(nb),
                 counters, (peel, events, ev_w, n_events))
        if peel and n_events[0]:
            peel_kernel(occluded1, handle, offset, int(n_events[0]), events, ev_w, acc, *peel_targets(plan),
                        mats.model, mats.params, mats.ground, nb, plan.eps, float(lx), float(ly), plan.halo,
                        plan.z_top, *peel_buffers(plan, count))
            counters[K.C_SHADOW] += int(n_events[0])
            n_events[0] = 0
        n = compact(n, ph, w)
    return acc, counters


@pytest.mark.parametrize("sensors", [
    [{"kind": "ground_map", "name": "floor", "cell": 0.5}],
    [{"kind": "brf", "name": "brf", "views": [[0.0, 0.0], [40.0, 90.0], [60.0, 300.0]]}],
])
def test_the_numba_loop_equals_the_python_loop_bitwise(sensors):
    scene = _scene(sensors)
    ws = Workspace()
    geo = ws.geometry(scene)
    plan = make_plan(scene, geo)
    ctx = E.BatchContext(geo, plan, ws.embree(scene, geo), scene.simulation.seed)
    first, count = 3 * ATOM, 2000              # a batch that does not start at photon 0
    acc, counters = E.trace_range(ctx, first, count)
    ref_acc, ref_counters = _python_loop(ctx, first, count)
    np.testing.assert_array_equal(acc, ref_acc)
    np.testing.assert_array_equal(counters, ref_counters)
    assert counters[K.C_QUERIES] > 2 * count      # several bounces went by inside the one call
    if plan.peel is not None:
        assert counters[K.C_SHADOW] > 0


def test_the_ray_log_holds_every_queried_ray():
    scene = _scene([])
    ws = Workspace()
    geo = ws.geometry(scene)
    plan = make_plan(scene, geo)
    ctx = E.BatchContext(geo, plan, ws.embree(scene, geo), scene.simulation.seed)
    log = E.ray_log(100_000)
    acc, counters = E.trace_range(ctx, 0, 1000, ray_log=log)
    queries = E.logged_queries(log)
    assert sum(o.shape[0] for o, _, _ in queries) == counters[K.C_QUERIES]
    assert queries[0][0].shape[0] == 1000                         # the first query: every photon
    np.testing.assert_allclose(np.linalg.norm(queries[0][1], axis=1), 1.0, rtol=1e-12)
    small = E.ray_log(500)                                         # too small: logging stops, tracing not
    acc2, counters2 = E.trace_range(ctx, 0, 1000, ray_log=small)
    np.testing.assert_array_equal(acc2, acc)
    assert E.logged_queries(small) == []
