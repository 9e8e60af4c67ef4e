"""Long phases say what they do (canopyrt.progress.phase): a phase still running after its
threshold prints what it is doing and then how long it took; a short one prints nothing.
Reference: the messages themselves (no timing is asserted beyond "after" having passed)."""

import time

from canopyrt.progress import phase


def test_a_long_phase_says_what_it_does_and_a_short_one_is_silent(capsys):
    with phase("building a thing", after=0.0):
        said = ""
        for _ in range(500):                      # until the timer thread has spoken (at most 5 s)
            said += capsys.readouterr().err
            if said:
                break
            time.sleep(0.01)
    said += capsys.readouterr().err
    assert said.startswith("canopyrt: building a thing ...")
    assert "canopyrt: building a thing: done in " in said
    with phase("a quick thing", after=60.0):
        pass
    with phase("a disabled thing", enabled=False, after=0.0):
        time.sleep(0.05)
    assert capsys.readouterr().err == ""



def test_the_command_line_leaves_logging_as_it_found_it(capsys, tmp_path):
    # a command with --quiet quiets canopyrt's logger for its own run only: a library phase after
    # it still says what it does (reference: the same message as above)
    import logging
    import os

    from canopyrt.cli import main
    logger = logging.getLogger("canopyrt")
    before = logger.level, logger.propagate, list(logger.handlers)
    quick = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes", "quickstart.toml")
    assert main(["run", quick, "--photons", "1000", "-o", str(tmp_path / "q.nc"), "--quiet"]) == 0
    capsys.readouterr()
    assert (logger.level, logger.propagate, list(logger.handlers)) == before
    with phase("building another thing", after=0.0):
        time.sleep(0.2)
    assert "canopyrt: building another thing: done in " in capsys.readouterr().err
