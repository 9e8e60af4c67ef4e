"""What a scene will cost is known before it is built, and a scene the machine cannot hold is
refused in a second with the estimate and what to change (canopyrt.trace.budget).

References: the builder itself (the estimated triangle count against the triangles
``build_geometry`` makes, which differ only by the leaves cut at the plot edges), the plan's
tally layout (the estimated tally row is at least the real one), and the machine's memory as
the operating system reports it (``os.sysconf``).
"""

import copy
import os
import time

import pytest

import canopyrt
from canopyrt.cli import main
from canopyrt.config import load_scene
from canopyrt.geometry import build_geometry
from canopyrt.trace import budget as B
from canopyrt.trace.plan import make_plan

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "scenes")
QUICK = os.path.join(SCENES, "quickstart.toml")


@pytest.mark.parametrize("name", ["quickstart", "rami_hom03", "oak_stand"])
def test_triangle_and_tally_estimates_against_the_built_scene(name):
    scene = load_scene(os.path.join(SCENES, f"{name}.toml"))
    b = B.estimate(scene)
    geo = build_geometry(scene)
    # leaves cut at the plot edges add a few triangles; meshes (none here) are sized by file
    assert 0.85 * geo.ntriangles <= b.triangles <= 1.05 * geo.ntriangles, (b.triangles, geo.ntriangles)
    real = make_plan(scene, geo).layout.length
    assert real <= b.tally_length <= real + 10 * scene.spectral.nbands * (2 * len(scene.canopy) + 1)


def test_the_machine_memory_is_what_the_system_says():
    mem = B.machine_memory()
    assert mem is None or mem == os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def quick(**changes):
    d = copy.deepcopy(load_scene(QUICK).config)
    for path, value in changes.items():
        node = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        node[keys[-1]] = value
    return d


LIDAR = {"kind": "lidar", "name": "als", "position": [2.5, 2.5, 100.0], "wavelengths": [865.0], "photons": 100}


@pytest.mark.parametrize("changes, says", [
    ({"canopy.0.lai": 1e9}, "canopy[0].lai"),
    ({"sensors": [{"kind": "ground_map", "name": "fine", "cell": 2.5e-3}]}, "sensor fine: 2,000 x 2,000 cells"),
    ({"sensors": [dict(LIDAR, bin=1e-7)]}, "sensor als: 1 pulses x"),
])
def test_what_the_machine_cannot_hold_is_refused_before_building(changes, says, monkeypatch):
    scene = load_scene(quick(**changes), base_dir=SCENES)
    import canopyrt.geometry as G
    monkeypatch.setattr(G, "build_geometry", lambda *a, **k: pytest.fail("built before the check"))
    t0 = time.perf_counter()
    with pytest.raises(B.ResourceError, match="of memory .* more than this machine's") as exc:
        canopyrt.run(scene, progress=False)
    assert says in str(exc.value) and "--allow-big" in str(exc.value)
    assert time.perf_counter() - t0 < 30


def test_allow_big_lets_a_run_through(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(B, "machine_memory", lambda: 2 ** 20)         # a 1 MiB machine
    out = tmp_path / "q.nc"
    assert main(["run", QUICK, "-o", str(out), "--photons", "2000", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "more than this machine's 1.0 MiB" in err and err.count("\n") == 1 and not out.exists()
    assert main(["run", QUICK, "-o", str(out), "--photons", "2000", "--quiet", "--allow-big"]) == 0
    assert out.exists()
    assert main(["plan", QUICK]) == 2 and "--allow-big" in capsys.readouterr().err
    assert main(["plan", QUICK, "--allow-big"]) == 0
    assert "memory (estimate): geometry" in capsys.readouterr().out


def test_a_run_of_weeks_is_refused_and_the_estimate_is_printed(monkeypatch):
    """A lidar grid of a million pulses at 2 million photons each: 2e12 photons, weeks at any
    rate the tracer has reached (README, "What it costs"): refused, naming the lidar."""
    grid = dict(LIDAR, photons=2_000_000, scan={"kind": "grid", "spacing": [0.001, 0.001], "count": [1000, 1000]})
    scene = load_scene(quick(sensors=[grid]), base_dir=SCENES)
    b = B.estimate(scene, threads=2)
    assert b.pulses == 10 ** 6 and b.photons == scene.simulation.photons + 2 * 10 ** 12
    assert b.seconds == pytest.approx(b.photons / (B.PATHS_PER_CORE_SECOND * 2))
    with pytest.raises(B.ResourceError, match=r"sensor als: 1,000,000 pulses x 2,000,000 photons"):
        B.check(scene, threads=2)
    B.check(scene, threads=2, allow_big=True)
