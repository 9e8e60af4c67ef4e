"""Test helper: an experiment's ``experiments/<name>/run.py`` loaded as a module (the scripts
are not a package), so tests can call its ``main`` with reduced arguments."""

import importlib.util
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_run_script(experiment: str):
    """The module of ``experiments/<experiment>/run.py``."""
    path = os.path.join(ROOT, "experiments", experiment, "run.py")
    spec = importlib.util.spec_from_file_location(f"{experiment}_run", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
