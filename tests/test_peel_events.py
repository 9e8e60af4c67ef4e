"""The BRF's shadow rays, event by event (canopyrt.trace.peel.brf_events).

Reference: for scattering events placed at random in a small periodic canopy (points in the
canopy and on the ground, random leaf normals, both lit sides, all three parts: single
scattering by the canopy, by the ground, multiple), each view's contribution from the
bi-Lambertian closed form (``w rho |n . ws| / mu_v`` on the side the light came from,
``w tau |n . ws| / mu_v`` through the leaf, ``w rho_ground`` from the ground) and its
visibility from the public :func:`canopyrt.trace.visibility.visible` (the batched route: all
rays sorted together, walls crossed round by round). ``brf_events`` must add exactly those
contributions, view by view, to each event's atom; the plot is small against the views' slant,
so many shadow rays cross a wall before they reach the top.
"""

from __future__ import annotations

import numpy as np

from canopyrt.config import load_scene
from canopyrt.trace import kernels as K
from canopyrt.trace.peel import PART_MULTIPLE, PART_SINGLE_CANOPY, PART_SINGLE_GROUND, brf_events, peel_targets
from canopyrt.trace.plan import make_plan
from canopyrt.trace.records import EVENT_DTYPE, HIT_GROUND, HIT_LEAF
from canopyrt.trace.visibility import visible
from canopyrt.trace.workspace import Workspace

RHO, TAU, SOIL = 0.42, 0.37, 0.2


def _built():
    scene = {
        "name": "peel-events", "plot": {"size": [2.0, 2.0]}, "spectral": {"bands": [550.0, 865.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": [RHO, RHO + 0.1], "transmittance": [TAU, TAU]},
                      "soil": {"kind": "lambertian", "reflectance": [SOIL, SOIL]}},
        "canopy": [{"kind": "random_leaves", "name": "leaves", "lai": 1.5, "shape": "disk", "size": 0.08,
                    "height": [0.3, 1.2], "lad": "spherical", "material": "leaf", "seed": 4}],
        "ground": {"material": "soil"},
        "illumination": {"sun_zenith": 30.0, "sun_azimuth": 180.0, "diffuse_fraction": 0.0},
        "sensors": [{"kind": "brf", "name": "brf"}],
    }
    scene = load_scene(scene)
    ws = Workspace()                # what canopyrt.run builds before it traces
    geo = ws.geometry(scene)
    return geo, make_plan(scene, geo), ws.embree(scene, geo)


def _events(rng, n, leaf_material, lx, ly):
    ev = np.zeros(n, EVENT_DTYPE)
    ground = rng.random(n) < 0.3
    ev["point"][:, 0] = rng.random(n) * lx
    ev["point"][:, 1] = rng.random(n) * ly
    ev["point"][:, 2] = np.where(ground, 0.0, rng.uniform(0.3, 1.2, n))
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    ev["normal"] = np.where(ground[:, None], [0.0, 0.0, 1.0], normal)
    ev["spin"] = np.nan
    wi = rng.normal(size=(n, 3))
    wi[:, 2] = np.abs(wi[:, 2]) * np.where(rng.random(n) < 0.7, 1.0, -1.0)   # mostly from above
    wi[ground, 2] = np.abs(wi[ground, 2])
    ev["wi"] = wi / np.linalg.norm(wi, axis=1, keepdims=True)
    ev["atom"] = rng.integers(0, 4, n)
    ev["material"] = np.where(ground, -1, leaf_material)
    ev["order"] = rng.integers(1, 4, n)
    ev["hit"] = np.where(ground, HIT_GROUND, HIT_LEAF)
    return ev


def test_brf_events_add_each_visible_view_its_closed_form_contribution():
    geo, plan, emb = _built()
    lx, ly = geo.plot
    nb = plan.nbands
    mats = plan.materials
    leaf = int(np.asarray(geo.material)[0])
    rho = mats.params[leaf, :, 0]
    tau = mats.params[leaf, :, 1]
    np.testing.assert_allclose(rho, [RHO, RHO + 0.1])
    rng = np.random.default_rng(7)
    n = 400
    ev = _events(rng, n, leaf, lx, ly)
    w = rng.uniform(0.2, 1.0, (n, nb))
    views, view_off = peel_targets(plan)[1:3]
    nv = views.shape[0]
    acc = np.zeros((4, plan.layout.length))
    _, occluded4, handle, offset, _ = emb.kernel_args()
    brf_events(occluded4, handle, offset, n, ev, w, views, view_off, mats.model, mats.params, mats.ground, nb,
               float(plan.eps), float(lx), float(ly), float(plan.halo), float(plan.z_top), acc)

    # the reference: closed-form contributions, visibility through the batched route
    ground = ev["hit"] == HIT_GROUND
    nrm, wi = ev["normal"], ev["wi"]
    cn = nrm @ views.T                                          # (n, nv): n . ws
    same_side = np.sign(np.einsum("rk,rk->r", nrm, wi))[:, None] * cn > 0
    leaf_f = np.where(same_side[:, :, None], rho[None, None, :], tau[None, None, :])
    contrib = np.where(ground[:, None, None], w[:, None, :] * mats.ground[None, None, :],
                       w[:, None, :] * leaf_f * np.abs(cn)[:, :, None] / views[None, :, 2, None])
    side = np.where(ground[:, None], 1.0, np.sign(cn))
    origin = ev["point"][:, None, :] + float(plan.eps) * side[:, :, None] * nrm[:, None, :]
    origin[..., 2] = np.where(ground[:, None], float(plan.eps), np.maximum(origin[..., 2], 0.0))
    o = origin.reshape(-1, 3)
    d = np.ascontiguousarray(np.broadcast_to(views, (n, nv, 3)).reshape(-1, 3))
    seen = visible(o, d, emb, geo.plot, float(plan.halo), float(plan.z_top)).reshape(n, nv)
    part = np.where(ev["order"] >= 2, PART_MULTIPLE, np.where(ground, PART_SINGLE_GROUND, PART_SINGLE_CANOPY))
    ref = np.zeros_like(acc)
    for r in range(n):
        for v in np.flatnonzero(seen[r]):
            base = view_off[v] + part[r] * nb
            ref[ev["atom"][r], base:base + nb] += contrib[r, v]
    np.testing.assert_allclose(acc, ref, rtol=1e-12, atol=0.0)

    # the case the test is for: many rays cross a wall before they reach the top, some are blocked
    t, kind = np.empty(n * nv), np.empty(n * nv, np.int64)
    K.segment_limits(o, d, n * nv, float(lx), float(ly), float(plan.z_top), float(plan.halo), t, kind)
    assert np.sum((kind == K.END_WALL_X) | (kind == K.END_WALL_Y)) > 500
    assert 0.2 < seen.mean() < 0.9
