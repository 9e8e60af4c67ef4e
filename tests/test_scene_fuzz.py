"""Scene validation never fails in any other way than a SceneError that names a key.

Reference: the contract of ``canopyrt.config.load_scene``: for *any* dict it either returns a
Scene or raises ``SceneError`` (whose message starts with a key path or the file). The dicts are
a valid scene with every table in use (random leaves and trees, all sensor kinds, PPFD,
variants) whose values hypothesis replaces, deletes, or adds beside, with values around the
valid ranges and of every wrong type (NaN, infinities, huge and tiny numbers, negative zero,
empty and nested lists, tables, booleans, strings, dates). 2,000 examples, derandomized so that
the run is the same every time.
"""

import contextlib
import copy
import datetime
import math
import os
import signal

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from canopyrt.config import SceneError, load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "scenes")

BASE = {
    "name": "fuzz",
    "plot": {"size": [4.0, 4.0]},
    "spectral": {"range": [400.0, 700.0, 100.0]},
    "materials": {
        "leaf": {"kind": "lambertian", "reflectance": [0.08, 0.1, 0.07], "transmittance": 0.05,
                 "back_reflectance": 0.1},
        "bark": {"kind": "lambertian", "reflectance": 0.15},
        "soil": {"kind": "lambertian", "reflectance": 0.12},
    },
    "canopy": [
        {"kind": "random_leaves", "lai": 1.0, "height": [0.5, 1.5], "lad": "spherical", "shape": "disk",
         "size": 0.05, "material": "leaf", "seed": 2},
        {"kind": "trees", "crown": "ellipsoid", "crown_radius": 1.0, "crown_height": 1.5, "crown_base": 1.0,
         "positions": "grid", "count": 2, "lai": 0.5, "trunk_radius": 0.05, "trunk_material": "bark",
         "lad": {"kind": "beta", "mu": 2.77, "nu": 1.17}, "shape": "square", "size": 0.04,
         "material": {"front": "leaf", "back": "leaf"}},
    ],
    "ground": {"material": "soil"},
    "illumination": {"sun_zenith": 30.0, "sun_azimuth": 180.0, "diffuse_fraction": 0.2,
                     "sky": "cie_overcast", "ppfd": 1500.0, "spectrum": "flat"},
    "sensors": [
        {"kind": "ground_map", "name": "floor", "cell": 1.0},
        {"kind": "plane_map", "name": "mid", "height": 1.0, "cell": 2.0},
        {"kind": "hemispherical", "name": "lai2200", "position": [2.0, 2.0], "rays": 500},
        {"kind": "quantum", "name": "q", "position": [1.0, 1.0], "height": 0.2},
        {"kind": "line", "name": "cepto", "start": [0.5, 0.5], "end": [3.5, 0.5], "height": 0.1, "count": 8},
        {"kind": "brf", "name": "brf", "views": [[0.0, 0.0], [30.0, 90.0]]},
        {"kind": "lidar", "name": "als", "position": [2.0, 2.0, 50.0], "wavelengths": [550.0],
         "photons": 100, "scan": {"kind": "line", "end": [3.0, 2.0, 50.0], "count": 2}},
    ],
    "simulation": {"photons": 1000, "seed": 1, "max_order": 5, "batch_size": 500, "roulette_weight": 0.1},
    "variants": {"planophile": {"canopy": [{"lad": "planophile"}]}},
}

NUMBERS = st.sampled_from([0, 1, -1, 2, 3, 7, 100, 10 ** 9, 10 ** 30, 2 ** 63, -(2 ** 63), 0.0, -0.0, 0.5,
                           1.5, -0.5, 1e-300, 1e-9, 1e6, 1e9, 1e300, math.inf, -math.inf, math.nan,
                           90.0, 89.999, 180.0, 360.0, 400.0, 700.0, 1e-4])
SCALARS = st.one_of(NUMBERS, st.integers(-10, 10 ** 6), st.floats(allow_nan=True, allow_infinity=True),
                    st.booleans(), st.text(max_size=12), st.just(""),
                    st.sampled_from(["leaf", "soil", "bark", "grid", "random", "spherical", "disk", "beta",
                                     "lambertian", "fitted", "line", "grid", "principal", "nope.csv",
                                     "../../etc/passwd", "scenes", "floor"]),
                    st.just(datetime.datetime(2026, 6, 21, 12, 0, tzinfo=datetime.timezone.utc)),
                    st.just(datetime.date(2026, 6, 21)))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=6)


def key_paths(node, prefix=()):
    """Every (path) to a value in the nested dict/list ``node``."""
    out = []
    if isinstance(node, dict):
        items = node.items()
    elif isinstance(node, list):
        items = enumerate(node)
    else:
        return out
    for k, v in items:
        out.append(prefix + (k,))
        out += key_paths(v, prefix + (k,))
    return out


PATHS = key_paths(BASE)

LOAD_SECONDS = 20
"""Loading any scene dict takes well under a second; a value that makes it take longer (a grid of
1e9 trees once did, for minutes) fails the example instead of hanging the suite."""


@contextlib.contextmanager
def time_limit(seconds):
    if not hasattr(signal, "SIGALRM"):          # not on Windows: no limit
        yield
        return

    def expired(signum, frame):
        raise AssertionError(f"load_scene took more than {seconds} s")
    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def apply(d, path, action, value):
    """Apply one edit; raises KeyError when an earlier edit removed or replaced a container on
    the way (the caller then skips the edit)."""
    parent = d
    for k in path[:-1]:
        parent = parent[k]
    if not isinstance(parent, (dict, list)):
        raise KeyError(path)
    last = path[-1]
    if action == "replace":
        parent[last] = value
    elif action == "delete":
        if isinstance(parent, dict):
            del parent[last]
        else:
            parent.pop(last)
    elif action == "add" and isinstance(parent, dict):
        parent[f"{last}_extra" if isinstance(last, str) else "extra"] = value


@settings(max_examples=2000, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(edits=st.lists(st.tuples(st.sampled_from(PATHS), st.sampled_from(["replace", "replace", "delete", "add"]),
                                VALUES), min_size=1, max_size=3))
def test_load_scene_returns_a_scene_or_raises_scene_error(edits):
    d = copy.deepcopy(BASE)
    for path, action, value in edits:
        try:
            apply(d, path, action, value)
        except (KeyError, IndexError, TypeError):
            pass                      # an earlier edit removed or replaced the parent: skip
    with time_limit(LOAD_SECONDS):
        try:
            load_scene(d, base_dir=SCENES)
        except SceneError as err:       # anything else fails the test, with hypothesis's example
            text = str(err)
            assert err.path is not None and text.strip(), text
            assert "np.float64(" not in text and "np.int64(" not in text, text    # no numpy reprs


def test_the_base_scene_is_valid():
    """The fuzzed scene starts valid (else every example would only test one error)."""
    scene = load_scene(copy.deepcopy(BASE), base_dir=SCENES)
    assert {s.kind for s in scene.sensors} == {"ground_map", "plane_map", "hemispherical", "quantum",
                                               "line", "brf", "lidar"}
