"""The command line never destroys a user's file, survives interruptions, and shows no traceback.

References: the bytes of every file canopyrt must leave alone, compared before and after; the
uninterrupted run of the same scene, seed and photon count (an interrupted and resumed run must
equal it bit for bit); the exit codes of POSIX shells (128 + signal number: 130 Ctrl-C, 143
SIGTERM, 141 closed pipe); and the scene file's own validation (a value the scene refuses, the
command line refuses too).
"""

import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

import canopyrt
from canopyrt.cli import Terminated, main
from canopyrt.config import SceneError, load_scene
from canopyrt.trace import reduce as R

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")
UNIT = R.UNIT_ATOMS * 256                       # photons per unit (checkpoint granularity)


def run(*argv, photons=3000):
    return main(["run", QUICK, "--photons", str(photons), "--quiet", *map(str, argv)])


def one_line(err: str) -> str:
    lines = [s for s in err.splitlines() if s.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def usage_error(err: str) -> str:
    """argparse's usage lines, then one error line (no traceback)."""
    assert "Traceback" not in err and err.strip().startswith("usage: canopyrt"), err
    return err.strip().splitlines()[-1]


@pytest.fixture
def no_tracing(monkeypatch):
    """Fail the test if tracing starts (the checks must come first)."""
    import canopyrt.trace.run as T

    def traced(*a, **k):
        raise AssertionError("tracing started before the output was checked")
    monkeypatch.setattr(T, "run", traced)


def test_the_scene_file_is_never_an_output(tmp_path, capsys, no_tracing):
    scene = tmp_path / "victim.toml"
    shutil.copy(QUICK, scene)
    before = scene.read_bytes()
    for extra in ([], ["--force"]):
        assert main(["run", str(scene), "-o", str(scene), "--photons", "2000", "--quiet", *extra]) == 2
        assert "is the scene file" in one_line(capsys.readouterr().err)
        assert scene.read_bytes() == before


def test_a_foreign_file_is_refused_and_a_link_writes_its_target(tmp_path, capsys):
    notes = tmp_path / "notes.nc"
    notes.write_text("my notes")
    link = tmp_path / "link.nc"
    link.symlink_to(notes)
    for target in (notes, link):
        assert run("-o", target) == 2
        msg = one_line(capsys.readouterr().err)
        assert "not a canopyrt result" in msg and "--force" in msg
        assert notes.read_text() == "my notes" and link.is_symlink()
    assert run("-o", link, "--force") == 0          # asked for: the target is replaced, the link stays
    assert link.is_symlink() and os.readlink(link) == str(notes)
    with xr.open_dataset(notes, engine="h5netcdf") as ds:
        assert ds.attrs["photons"] == 3000
    assert not os.path.exists(str(notes) + ".part")


def test_a_result_of_the_same_scene_is_replaced_another_scene_is_not(tmp_path, capsys):
    out = tmp_path / "prev.nc"
    assert run("-o", out, "--seed", 4) == 0
    assert run("-o", out, "--seed", 5) == 0         # the same scene: replaced, as asked
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        assert ds.attrs["seed"] == 5
    f = tmp_path / "other.toml"                     # the same scene with the sun elsewhere
    text = open(QUICK).read()
    assert "sun_zenith = 30.0" in text
    f.write_text(text.replace("sun_zenith = 30.0", "sun_zenith = 50.0"))
    assert load_scene(f).sha256 != load_scene(QUICK).sha256
    before = out.read_bytes()
    assert main(["run", str(f), "-o", str(out), "--photons", "2000", "--quiet"]) == 2
    assert "another scene" in one_line(capsys.readouterr().err)
    assert out.read_bytes() == before


def test_unwritable_paths_fail_before_tracing(tmp_path, capsys, no_tracing):
    (tmp_path / "adir").mkdir()
    cases = {str(tmp_path / "adir"): "is a directory",
             str(tmp_path / "missing" / "x.nc"): "does not exist"}
    if os.path.isdir("/proc/self"):
        cases["/proc/x.nc"] = "cannot write in /proc"
    if os.path.exists("/dev/full"):
        cases["/dev/full"] = "not a regular file"
    for path, says in cases.items():
        assert run("-o", path) == 2, path
        assert says in one_line(capsys.readouterr().err)
    if os.path.exists("/dev/full"):
        assert not os.path.isfile("/dev/full")        # still the device, not a NetCDF file


def interrupt_at(monkeypatch, unit, exc=KeyboardInterrupt):
    original = R.BlockSums.merge

    def merge(self, u, *a, **k):
        if u == unit:
            raise exc()
        return original(self, u, *a, **k)
    monkeypatch.setattr(R.BlockSums, "merge", merge)
    return original


@pytest.mark.parametrize("exc, code", [(KeyboardInterrupt, 130), (Terminated, 143)])
def test_an_interrupted_rerun_keeps_the_finished_result(tmp_path, capsys, monkeypatch, exc, code):
    photons = 6 * UNIT + 500
    out = tmp_path / "prev.nc"
    checkpoint = tmp_path / "prev.checkpoint.nc"
    assert run("-o", out, "--seed", 3, photons=2000) == 0
    before = out.read_bytes()
    original = interrupt_at(monkeypatch, 4, exc)
    assert run("-o", out, "--seed", 3, "--checkpoint-every", 2, photons=photons) == code
    msg = one_line(capsys.readouterr().err)
    assert f"interrupted after {4 * UNIT:,} of {photons:,} photons" in msg
    assert f"--resume {out}" in msg and f"--photons {photons}" in msg
    assert out.read_bytes() == before                         # the finished result is untouched
    with xr.open_dataset(checkpoint, engine="h5netcdf") as part:
        assert part.attrs["complete"] == 0 and part.attrs["photons_done"] == 4 * UNIT
    monkeypatch.setattr(R.BlockSums, "merge", original)
    # starting over by mistake would throw the checkpoint away: refused, with both ways out
    assert run("-o", out, "--seed", 3, photons=photons) == 2
    msg = one_line(capsys.readouterr().err)
    assert "--resume" in msg and "--force" in msg and checkpoint.exists()
    assert run("--resume", out, "--seed", 3, photons=photons) == 0
    assert not checkpoint.exists() and not os.path.exists(str(out) + ".part")
    whole = canopyrt.run(QUICK, photons=photons, seed=3, progress=False)
    with xr.open_dataset(out, engine="h5netcdf") as ds:
        for v in ("canopy_absorption", "ground_irradiance_map", "absorption_profile"):
            np.testing.assert_array_equal(ds[v].values, whole[v].values, err_msg=v)


def test_resume_accepts_the_checkpoint_path_and_force_starts_over(tmp_path, capsys, monkeypatch):
    photons = 4 * UNIT
    out = tmp_path / "r.nc"
    original = interrupt_at(monkeypatch, 2)
    assert run("-o", out, "--checkpoint-every", 1, photons=photons) == 130
    capsys.readouterr()
    monkeypatch.setattr(R.BlockSums, "merge", original)
    assert run("-o", out, "--force", photons=photons) == 0           # starts over
    assert not (tmp_path / "r.checkpoint.nc").exists()
    interrupt_at(monkeypatch, 2)
    assert run("-o", out, "--checkpoint-every", 1, photons=photons) == 130
    monkeypatch.setattr(R.BlockSums, "merge", original)
    assert run("--resume", tmp_path / "r.checkpoint.nc", photons=photons) == 0
    assert out.exists() and not (tmp_path / "r.checkpoint.nc").exists()


def test_a_stale_part_file_is_cleaned(tmp_path):
    out = tmp_path / "x.nc"
    part = tmp_path / "x.nc.part"
    part.write_bytes(b"left by a killed run")
    assert run("-o", out) == 0
    assert out.exists() and not part.exists()


def test_ctrl_c_and_sigterm_before_tracing_are_one_line(monkeypatch, capsys):
    import canopyrt.config as C
    for exc, code, name in ((KeyboardInterrupt, 130, "SIGINT"), (Terminated, 143, "SIGTERM")):
        def stop(*a, **k):
            raise exc()
        monkeypatch.setattr(C, "load_scene", stop)
        assert run() == code
        assert f"interrupted ({name})" in one_line(capsys.readouterr().err)


def test_an_unexpected_error_is_one_line_unless_asked(monkeypatch, capsys):
    import canopyrt.trace.run as T

    def boom(*a, **k):
        raise RuntimeError("boom")
    monkeypatch.setattr(T, "run", boom)
    assert run() == 1
    msg = one_line(capsys.readouterr().err)
    assert "internal error: RuntimeError: boom" in msg and "--traceback" in msg
    with pytest.raises(RuntimeError, match="boom"):
        main(["--traceback", "run", QUICK, "--photons", "100", "--quiet"])


@pytest.mark.parametrize("key, option, value", [
    ("seed", "--seed", -1), ("seed", "--seed", 2 ** 64), ("seed", "--seed", 99999999999999999999999),
    ("batch_size", "--batch-size", 0), ("photons", "--photons", -5), ("photons", "--photons", 1.5)])
def test_cli_options_obey_the_scene_rules(key, option, value, tmp_path, capsys):
    d = load_scene(QUICK).config
    d["simulation"][key] = value
    with pytest.raises(SceneError):                  # the scene refuses it ...
        load_scene(d, base_dir=os.path.join(ROOT, "scenes"))
    assert main(["run", QUICK, option, str(value), "--quiet", "-o", str(tmp_path / "x.nc")]) == 2
    assert f"argument {option}" in usage_error(capsys.readouterr().err)    # ... and so does the CLI


@pytest.mark.parametrize("option", ["--checkpoint-every", "--threads", "--dask-workers"])
def test_counts_of_units_and_workers_are_at_least_one(option, tmp_path, capsys):
    assert main(["run", QUICK, option, "0", "--quiet", "-o", str(tmp_path / "x.nc")]) == 2
    assert "must be >= 1" in usage_error(capsys.readouterr().err)


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")
def test_plan_and_experiment_outputs_are_checked_first(tmp_path, capsys):
    assert main(["plan", QUICK, "--export", "/proc/x.obj"]) == 2
    assert "cannot write in /proc" in one_line(capsys.readouterr().err)
    exp = os.path.join(ROOT, "experiments", "leaf_model_sun", "experiment.toml")
    existing = tmp_path / "results.txt"
    existing.write_text("keep me")
    assert main(["experiment", exp, "-o", str(existing), "--quiet"]) == 2
    assert "is a file, not a directory" in one_line(capsys.readouterr().err)
    assert existing.read_text() == "keep me"
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "report.md").write_text("my report")
    assert main(["experiment", exp, "-o", str(folder), "--quiet"]) == 2
    assert "--force" in one_line(capsys.readouterr().err)
    assert (folder / "report.md").read_text() == "my report"


def test_fit_never_replaces_a_file_that_is_not_a_fit(tmp_path, capsys):
    meas = tmp_path / "m.csv"
    meas.write_text("sample,theta_i,theta_o,phi_o,wavelength,bctf\n")
    notes = tmp_path / "notes.nc"
    notes.write_text("keep me")
    assert main(["fit", str(meas), "-o", str(notes), "--quiet"]) == 2
    assert "not a canopyrt fit result" in one_line(capsys.readouterr().err)
    assert notes.read_text() == "keep me"
    for extra in ([], ["--force"]):
        assert main(["fit", str(meas), "-o", str(meas), "--quiet", *extra]) == 2
        assert "is the measurement file" in one_line(capsys.readouterr().err)


# -- real processes: signals and pipes as a shell or a batch system delivers them -------------

def start(out, *extra):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "canopyrt.cli", "run", QUICK, "-o", str(out),
                             "--quiet", *extra], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_to_a_real_run_writes_the_checkpoint(tmp_path, signum, code):
    out = tmp_path / "long.nc"
    checkpoint = tmp_path / "long.checkpoint.nc"
    p = start(out, "--photons", "1e9", "--checkpoint-every", "4")
    deadline = time.monotonic() + 300
    while not checkpoint.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert checkpoint.exists(), p.communicate()
    p.send_signal(signum)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == code, stderr
    msg = one_line(stderr)
    assert "continue with: canopyrt run" in msg and "--resume" in msg
    with xr.open_dataset(checkpoint, engine="h5netcdf") as part:
        assert part.attrs["complete"] == 0 and part.attrs["photons_done"] > 0
    assert not out.exists() and not os.path.exists(str(out) + ".part")
    assert not os.path.exists(str(checkpoint) + ".part")


@pytest.mark.slow
def test_a_closed_pipe_ends_quietly(tmp_path):
    out = tmp_path / "piped.nc"
    p = start(out, "--photons", "2000")
    p.stdout.close()                                # the reader went away (`| head -1` done)
    stderr = p.stderr.read()
    p.wait(timeout=300)
    assert p.returncode == 141 and "Traceback" not in stderr and "BrokenPipe" not in stderr, stderr
    assert out.exists()                             # the result was written before the summary


def signalling_writer(monkeypatch, signum, at):
    """Replace the NetCDF writer by one that sends ``signum`` to this process at the start of its
    calls numbered ``at`` (1 = the first), then writes as the real one; returns the record of
    calls (``finished``: the calls that wrote to the end). ``monkeypatch.undo()`` restores it."""
    from canopyrt.results import output

    real = output.write_netcdf_atomic
    calls = {"n": 0, "finished": []}

    def writer(ds, path):
        calls["n"] += 1
        n = calls["n"]
        if n in at:
            os.kill(os.getpid(), signum)
        real(ds, path)
        calls["finished"].append(n)

    monkeypatch.setattr(output, "write_netcdf_atomic", writer)
    return calls


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_a_checkpoint_write_lets_it_finish(tmp_path, capsys, monkeypatch, signum, code):
    """Ctrl-C or SIGTERM that arrives while a periodic checkpoint is being written waits for the
    write to finish (a library interrupted mid-call can leave half-built objects whose clean-up
    fails at exit, printing a traceback after the one-line message), then stops the run: the
    checkpoint is whole and the run resumes from it to the uninterrupted result."""
    photons = 6 * UNIT
    out = tmp_path / "w.nc"
    calls = signalling_writer(monkeypatch, signum, (2,))      # in the second periodic checkpoint
    assert run("-o", out, "--checkpoint-every", 1, photons=photons) == code
    assert 2 in calls["finished"], calls          # the interrupted write ran to its end
    msg = one_line(capsys.readouterr().err)
    assert "interrupted after" in msg and "--resume" in msg
    monkeypatch.undo()                            # the real writer again
    assert run("--resume", tmp_path / "w.checkpoint.nc", photons=photons) == 0
    whole = tmp_path / "whole.nc"
    assert run("-o", whole, photons=photons) == 0
    with xr.open_dataset(out, engine="h5netcdf") as a, xr.open_dataset(whole, engine="h5netcdf") as b:
        np.testing.assert_array_equal(a["canopy_absorption"].values, b["canopy_absorption"].values)


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_second_signal_during_the_final_save_lets_it_finish(tmp_path, capsys, monkeypatch, signum, code):
    """An impatient second Ctrl-C (or a SIGTERM after it) that arrives while the interrupted run
    writes its last checkpoint waits for that write: the run still ends with the one-line message,
    the checkpoint holds the photons the message counts, and resuming from it gives the
    uninterrupted run's result bit for bit (the reference: the uninterrupted run itself)."""
    photons = 6 * UNIT
    out = tmp_path / "w.nc"
    # the first signal in the second periodic write, the second in the final save
    calls = signalling_writer(monkeypatch, signum, (2, 3))
    assert run("-o", out, "--checkpoint-every", 1, photons=photons) == code
    assert calls["finished"] == [1, 2, 3], calls      # the final save ran to its end
    msg = one_line(capsys.readouterr().err)
    assert "interrupted after" in msg and "--resume" in msg
    checkpoint = tmp_path / "w.checkpoint.nc"
    with xr.open_dataset(checkpoint, engine="h5netcdf") as ck:
        done = int(ck.attrs["checkpoint_units_done"]) * UNIT    # every unit holds UNIT photons here
    assert f"after {done:,} " in msg, (done, msg)
    monkeypatch.undo()                            # the real writer again
    assert run("--resume", checkpoint, photons=photons) == 0
    whole = tmp_path / "whole.nc"
    assert run("-o", whole, photons=photons) == 0
    with xr.open_dataset(out, engine="h5netcdf") as a, xr.open_dataset(whole, engine="h5netcdf") as b:
        np.testing.assert_array_equal(a["canopy_absorption"].values, b["canopy_absorption"].values)
