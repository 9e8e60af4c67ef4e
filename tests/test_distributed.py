"""Scale-out and long runs (real Dask, worker processes on this machine). The independent
answer is the local run: the same seed and photon count must give the same numbers, bit for
bit, on a 2-worker cluster, when a worker is killed mid-run, and when an interrupted run is
resumed from its checkpoint. A checkpoint of another run is refused."""

import os
import signal

import distributed  # in the test extra: missing, these tests fail rather than skip
import numpy as np
import pytest

import canopyrt
from canopyrt.config import load_scene
from canopyrt.trace import reduce as R
from canopyrt.trace.checkpoint import CheckpointError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")
PHOTONS = 10 * R.UNIT_ATOMS * 256 + 1000      # 10 whole units and a partial one


def _same(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)


@pytest.fixture(scope="module")
def local():
    return canopyrt.run(QUICK, photons=PHOTONS, seed=3, progress=False)


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_local_cluster_equals_local_run(local):
    _same(canopyrt.run(QUICK, photons=PHOTONS, seed=3, progress=False, dask_workers=2), local)


def test_killed_worker_gives_the_same_result(local, client):
    from canopyrt.results.dataset import trace_dataset
    from canopyrt.trace.distributed import trace_on_cluster
    from canopyrt.trace.plan import make_plan
    from canopyrt.trace.workspace import Workspace

    scene = load_scene(QUICK)
    geo = Workspace().geometry(scene)
    plan = make_plan(scene, geo)
    pids = client.run(os.getpid)
    killed = []

    def kill_one(sums):
        if sums.units_done == 2 and not killed:
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)              # the nanny restarts it; its tasks are rerun
            killed.append(pid)

    totals = trace_on_cluster(client, scene, plan, PHOTONS, 3, on_unit=kill_one, progress=False)
    assert killed
    ds = trace_dataset(scene, geo, plan, totals, 3)
    for v in ("canopy_absorption", "ground_irradiance", "ground_irradiance_map", "absorption_profile"):
        np.testing.assert_array_equal(ds[v].values, local[v].values, err_msg=v)


def test_interrupted_run_resumes_to_the_same_result(local, tmp_path, interrupted_at_unit):
    out = str(tmp_path / "run.nc")
    from canopyrt.trace.run import RunInterrupted
    with interrupted_at_unit(5), pytest.raises(RunInterrupted) as ei:
        canopyrt.run(QUICK, photons=PHOTONS, seed=3, progress=False, checkpoint=out, checkpoint_every=2)
    assert ei.value.photons_done == 5 * R.UNIT_ATOMS * 256
    import xarray as xr
    with xr.open_dataset(out, engine="h5netcdf") as part:
        assert part.attrs["complete"] == 0 and part.attrs["photons_done"] == ei.value.photons_done
        assert part.attrs["photons"] == ei.value.photons_done
    resumed = canopyrt.run(QUICK, photons=PHOTONS, seed=3, progress=False, checkpoint=out, resume=True)
    _same(resumed, local)
    # without photons and seed, the resumed run takes those the checkpoint was started with
    _same(canopyrt.run(QUICK, progress=False, checkpoint=out, resume=True), local)
    # a checkpoint of another run is refused, with what to do
    with pytest.raises(CheckpointError, match="another seed"):
        canopyrt.run(QUICK, photons=PHOTONS, seed=4, progress=False, checkpoint=out, resume=True)
    d = load_scene(QUICK).config
    d["illumination"]["sun_zenith"] = 40.0
    with pytest.raises(CheckpointError, match="another scene"):
        canopyrt.run(load_scene(d, base_dir=os.path.join(ROOT, "scenes")), photons=PHOTONS, seed=3,
                     progress=False, checkpoint=out, resume=True)
    # a checkpoint whose rows hold the tallies elsewhere (another version) is refused, not misread
    import xarray as xr
    with xr.open_dataset(out, engine="h5netcdf") as part:
        moved = part.load()
    moved.attrs["checkpoint_tally_layout"] = "0123456789abcdef"
    moved.to_netcdf(tmp_path / "moved.nc", engine="h5netcdf")
    with pytest.raises(CheckpointError, match="laid out differently"):
        canopyrt.run(QUICK, photons=PHOTONS, seed=3, progress=False, checkpoint=str(tmp_path / "moved.nc"),
                     resume=True)
    bad = tmp_path / "bad.nc"
    bad.write_bytes(b"not a netcdf file")
    with pytest.raises(CheckpointError, match="damaged"):
        canopyrt.run(QUICK, photons=PHOTONS, seed=3, progress=False, checkpoint=str(bad), resume=True)


def test_checkpoints_are_written_while_running(tmp_path, monkeypatch):
    # every 3 units the partial result replaces the file whole (atomic rename, no .part left)
    out = str(tmp_path / "run.nc")
    seen = []
    import canopyrt.results.output as O
    original = O.write_netcdf_atomic

    def spy(ds, path):
        original(ds, path)
        seen.append(int(ds.attrs["checkpoint_units_done"]))
    monkeypatch.setattr(O, "write_netcdf_atomic", spy)
    canopyrt.run(QUICK, photons=PHOTONS, seed=3, progress=False, checkpoint=out, checkpoint_every=3)
    assert seen == [3, 6, 9]
    assert not os.path.exists(out + ".part")


def test_cli_dask_workers_and_resume_errors(tmp_path, capsys, local):
    from canopyrt.cli import main
    import xarray as xr
    out = tmp_path / "d.nc"
    assert main(["run", QUICK, "--photons", str(PHOTONS), "--seed", "3", "--dask-workers", "2", "-o", str(out),
                 "--quiet"]) == 0
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        np.testing.assert_array_equal(ds["canopy_absorption"].values, local["canopy_absorption"].values)
        assert "checkpoint_blocks" not in ds          # a finished result carries no checkpoint state
    assert main(["run", QUICK, "--photons", str(PHOTONS), "--seed", "3", "--resume", str(out), "--quiet"]) == 2
    assert "is a finished result: nothing to resume" in capsys.readouterr().err
    assert main(["run", QUICK, "--scheduler", "tcp://x:1", "--dask-workers", "2", "--quiet"]) == 2
    assert "not both" in capsys.readouterr().err


def test_lidar_pulses_and_brf_on_the_cluster_equal_the_local_run():
    d = {"plot": {"size": [4.0, 4.0]}, "spectral": {"bands": [1064.0]},
         "materials": {"leaf": {"kind": "lambertian", "reflectance": 0.45, "transmittance": 0.4},
                       "soil": {"kind": "lambertian", "reflectance": 0.3}},
         "canopy": [{"kind": "random_leaves", "lai": 1.0, "height": [1.0, 2.0], "size": 0.05, "material": "leaf"}],
         "ground": {"material": "soil"}, "illumination": {"sun_zenith": 30.0},
         "sensors": [{"kind": "brf", "name": "brf", "views": [[0.0, 0.0], [40.0, 90.0]]},
                     {"kind": "lidar", "name": "als", "position": [1.0, 1.0, 500.0], "wavelengths": [1064.0],
                      "photons": 40_000, "scan": {"kind": "grid", "spacing": [1.0, 1.0], "count": [3, 1]}}],
         "simulation": {"photons": 40_000, "seed": 2}}
    a = canopyrt.run(d, progress=False)
    b = canopyrt.run(d, progress=False, dask_workers=2)
    _same(a, b)


def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys):
    """Nothing listens on port 1 of the loopback address: the run ends after the connect
    timeout with one line naming the address, exit code 1, and no output file."""
    from canopyrt.cli import main
    out = tmp_path / "never.nc"
    assert main(["run", QUICK, "--photons", "2000", "--scheduler", "tcp://127.0.0.1:1", "-o", str(out),
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:1" in err and err.count("\n") == 1
    assert "Traceback" not in err and not out.exists()
