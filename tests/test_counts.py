"""Photon counts as people write them (canopyrt.config.counts), on the command line and in Python.

Reference: exact decimal arithmetic. ``2.5e6`` is the integer 2,500,000 and ``1e30`` is 10**30
exactly (not the float nearest to it); anything with a fraction, a sign below the lower bound,
NaN, infinity or a boolean is not a count.
"""

import os

import pytest

import canopyrt
from canopyrt.cli import build_parser, main
from canopyrt.config.counts import MAX_COUNT, parse_count

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")


@pytest.mark.parametrize("value, expected", [
    ("1e9", 10 ** 9), ("1_000_000", 10 ** 6), ("2.5e6", 2_500_000), ("1000000", 10 ** 6),
    (" 42 ", 42), ("0", 0), ("1E3", 1000), ("+7", 7), ("-0", 0), ("1.000", 1), ("12.5e1", 125),
    (1e6, 10 ** 6), (2.5e6, 2_500_000), (3, 3), (str(MAX_COUNT), MAX_COUNT),
    ("9.223372036854775807e18", MAX_COUNT)])
def test_counts_people_write(value, expected):
    n = parse_count(value)
    assert n == expected and type(n) is int


@pytest.mark.parametrize("value, says", [
    ("1.5", "whole number, got 1.5"), (1.5, "whole number"), ("1e-3", "whole number"),
    ("-3", "cannot be negative"), (-3, "cannot be negative"), ("nan", "whole number"),
    (float("inf"), "whole number"), (True, "whole number"), ("1,000", "whole number"),
    ("1__000", "whole number"), ("_1", "whole number"), ("1_", "whole number"), ("0x10", "whole number"),
    ("", "whole number"), (None, "whole number"), ("1e30", "must be <="), (10 ** 30, "must be <="),
    (str(MAX_COUNT + 1), "must be <="), ("1e999999999", "must be <=")])
def test_what_is_not_a_count(value, says):
    with pytest.raises(ValueError, match=says):
        parse_count(value)


def test_lower_bound_is_named():
    with pytest.raises(ValueError, match=r"batch_size must be >= 1, got 0: give at least 1"):
        parse_count("0", "batch_size", lo=1)


@pytest.mark.parametrize("text, expected", [("1e9", 10 ** 9), ("1_000_000", 10 ** 6), ("2.5e6", 2_500_000)])
def test_cli_photons_and_batch_size(text, expected):
    args = build_parser().parse_args(["run", "scene.toml", "--photons", text, "--batch-size", text])
    assert args.photons == expected and args.batch_size == expected and type(args.photons) is int


@pytest.mark.parametrize("option, text, says", [
    ("--photons", "1.5", "whole number, got 1.5"), ("--photons", "-3", "cannot be negative"),
    ("--photons", "1e30", "must be <="), ("--batch-size", "0", "must be >= 1")])
def test_cli_refuses_what_is_not_a_count(option, text, says, capsys):
    assert main(["run", QUICK, option, text]) == 2           # argparse's usage-error code
    err = capsys.readouterr().err
    assert f"argument {option}: " in err and says in err and "Traceback" not in err


def test_python_api_refuses_a_fraction_before_tracing():
    with pytest.raises(ValueError, match="photons must be a whole number, got 1.5"):
        canopyrt.run(QUICK, photons=1.5, progress=False)
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        canopyrt.run(QUICK, photons=100, batch_size=0, progress=False)


def test_scene_photon_counts_obey_the_same_rule(tmp_path):
    """The scene file's simulation.photons: 1e6 is a count, 1e30 is refused by the same 64-bit
    bound as on the command line (it overflowed later before), 1.5 is not a count."""
    from canopyrt.config import SceneError, load_scene
    d = load_scene(QUICK).config
    base = os.path.join(ROOT, "scenes")
    assert load_scene(dict(d, simulation={"photons": 1e6}), base_dir=base).simulation.photons == 10 ** 6
    with pytest.raises(SceneError, match=r"simulation\.photons: must be <= 9223372036854775807"):
        load_scene(dict(d, simulation={"photons": 1e30}), base_dir=base)
    with pytest.raises(SceneError, match=r"simulation\.photons: must be an integer, got a number 1\.5"):
        load_scene(dict(d, simulation={"photons": 1.5}), base_dir=base)


def test_a_directory_given_as_the_scene(tmp_path, capsys):
    assert main(["run", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "is a directory, not a scene file" in err and err.count("\n") == 1
