"""Every CLI mistake outside the scene file is one line that names the option or file and what
to change, never a traceback or a numpy repr (``np.float64(0.5)``), exit code 2.

Reference: the values given on the command line and in the files (each message must quote what
the user wrote, e.g. ``n = 0.5``, and name the option or file it came from)."""

import os

import pytest

from canopyrt.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")
HEADER = "sample,theta_i,theta_o,phi_o,wavelength,bctf\n"
FILES = {
    "empty.csv": HEADER,
    "nan.csv": HEADER + "a,0,10,0,550,nan\na,0,20,0,550,inf\n",
    "angles.csv": HEADER + "a,0,100,0,550,0.1\na,95,20,0,550,0.1\n",
    "nocol.csv": "sample,theta_i,theta_o,phi_o,wavelength\na,0,10,0,550\n",
    "six.csv": HEADER + "".join(f"a,0,{z},0,550,0.1\n" for z in (10, 20, 30, 40, 50, 60)),
}


@pytest.mark.parametrize("args, names", [
    (["fit", "empty.csv"], ["empty.csv", "no rows"]),
    (["fit", "nan.csv"], ["nan.csv", "no valid measurement", "infinite"]),
    (["fit", "angles.csv"], ["angles.csv", "theta_i outside [0, 90) deg"]),
    (["fit", "nocol.csv"], ["nocol.csv", "'bctf'"]),
    (["fit", "six.csv", "--init", "n=abc"], ["--init n=abc", "'abc'"]),
    (["fit", "six.csv", "--init", "n=0.5"], ["--init n=0.5", "bounds"]),
    (["fit", "six.csv", "--bounds", "n=3:2"], ["--bounds n=3:2", "lower bound"]),
    (["fit", "six.csv", "--wavelengths", "900:1000"], ["--wavelengths 900:1000", "550-550 nm"]),
    (["fit", "six.csv", "--smooth-nm", "-1"], ["--smooth-nm", "-1"]),
    (["bsdf", "plot", "--kL", "2"], ["kL = 2.0", "--kL"]),
    (["bsdf", "plot", "--n", "0.5"], ["n = 0.5", "--n"]),
    (["bsdf", "plot", "--theta-i", "95"], ["--theta-i 95", "[0, 90)"]),
    (["bsdf", "plot", "--kL", "1", "--n", "1.0001", "--alpha", "1e-9", "--alpha2", "0", "--beta", "1e-12"],
     ["BTDF albedo", "kL=1 ", "options --kL, --beta"]),
    (["bsdf", "plot", "--model", "leaf", "--kd", "0.5", "--kL", "0.6"], ["leaf albedo", "kd=0.5", "--kd"]),
    (["plan", QUICK, "--export", "/proc/x.obj"], ["--export /proc/x.obj"]),
    (["plan", QUICK, "--export", "missing-dir/x.obj"], ["--export", "missing-dir", "does not exist"]),
    (["run", QUICK, "--seed", "1e30"], ["--seed", "1e30"]),
    (["run", QUICK, "--threads", "0"], ["--threads", "0"]),
    (["experiment", "missing.toml"], ["missing.toml"]),
])
def test_cli_mistake_is_one_line(args, names, tmp_path, capsys, monkeypatch):
    for name, text in FILES.items():
        (tmp_path / name).write_text(text)
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if "warning:" not in line and "usage:" not in line
             and not line.startswith(" ")]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "np.float64(" not in err and "np.int64(" not in err and "array(" not in err
    for name in names:
        assert name in lines[0], (name, lines[0])
    assert not os.path.exists(tmp_path / "params.nc")            # nothing written on a refusal
