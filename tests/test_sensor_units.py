"""Sensors are units and tally rows are named blocks.

A new sensor kind is one module: here one class in this file, registered with
``canopyrt.sensors.register``, that the scene format, the plan, the event kernel and the results
then handle without any change elsewhere. Reference (a conservation law): a horizontal plane
above every leaf is crossed downward exactly once by every incident photon (weight 1) and
upward exactly once by every photon that escapes, so its downward flux is exactly 1 and its upward
flux is ``canopy_reflectance`` to rounding (the same additions; a photon that crosses the plane
and then a wall escapes one segment later, so the order of the additions can differ).

The layout tests check the named blocks against a brute-force count of which block owns each
entry of a row (every entry exactly one block, offsets in insertion order, ``Block.index``
against numpy's ``ravel_multi_index``).
"""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import canopyrt
from canopyrt.config import SceneError, load_scene
from canopyrt.sensors import SENSOR_KINDS, Sensor, register
from canopyrt.tally import crossings
from canopyrt.tally.layout import TallyLayout


@dataclass(frozen=True)
class SkyWindow(Sensor):
    """Test kind: the flux crossing the whole plot's plane at ``height``, down and up."""

    name: str
    height: float
    side: float
    kind: ClassVar[str] = "test_sky_window"

    @classmethod
    def parse(cls, node, name, plot):
        node.allow("kind", "name", "height", context="a test_sky_window sensor")
        if plot[0] != plot[1]:
            raise node.error(None, "needs a square plot")
        return cls(name, node.float("height", lo=0.0, lo_open=True, unit="m"), plot[0])

    @property
    def top(self):
        return self.height

    def tally(self, layout):
        layout.add(f"{self.name}/down")
        layout.add(f"{self.name}/up")

    def crossings(self, layout):
        return [crossings.grid(self.height, self.side, 1, 1, layout[f"{self.name}/down"].offset,
                               layout[f"{self.name}/up"].offset)]

    def variables(self, res):
        for part in ("down", "up"):
            block = f"{self.name}/{part}"
            res.put(f"{self.name}_{part}", ("wavelength",), res.layout.view(res.mean, block),
                    res.layout.view(res.se, block), f"flux crossing the plane {part}ward")


@pytest.fixture
def sky_window():
    register(SkyWindow)
    yield SkyWindow
    del SENSOR_KINDS[SkyWindow.kind]


def _scene(sensors, diffuse=0.3):
    return load_scene({
        "plot": {"size": [3.0, 3.0]}, "spectral": {"bands": [550.0, 865.0]},
        "materials": {"leaf": {"kind": "lambertian", "reflectance": [0.1, 0.45], "transmittance": [0.05, 0.4]},
                      "soil": {"kind": "lambertian", "reflectance": [0.1, 0.2]}},
        "canopy": [{"kind": "random_leaves", "name": "layer", "lai": 2.0, "height": [0.5, 1.5],
                    "lad": "spherical", "shape": "disk", "size": 0.05, "material": "leaf", "seed": 5}],
        "ground": {"material": "soil"},
        "illumination": {"sun_zenith": 35.0, "sun_azimuth": 120.0, "diffuse_fraction": diffuse},
        "sensors": sensors, "simulation": {"photons": 8192, "seed": 11}})


def test_a_new_kind_is_one_class(sky_window):
    scene = _scene([{"kind": "test_sky_window", "name": "sky", "height": 1.8},
                    {"kind": "ground_map", "name": "floor", "cell": 1.0}])
    ds = canopyrt.run(scene, progress=False, threads=2)
    np.testing.assert_array_equal(ds["sky_down"].values, 1.0)            # every photon once, weight 1
    np.testing.assert_allclose(ds["sky_up"].values, ds["canopy_reflectance"].values, rtol=1e-12)
    np.testing.assert_allclose(ds["sky_up_stderr"].values, ds["canopy_reflectance_stderr"].values, rtol=1e-9)
    # the shipped kinds beside it are unchanged: the ground map's cells sum to the ground irradiance
    np.testing.assert_allclose(ds["floor_irradiance"].mean(("y", "x")).values, ds["ground_irradiance"].values,
                               rtol=1e-12)
    assert "test_sky_window 'sky'" not in ds.attrs["effects"]       # no describe(): nothing claimed


def test_a_new_kind_parses_like_the_others(sky_window):
    with pytest.raises(SceneError, match=r"sensors\[0\]\.heigth"):
        _scene([{"kind": "test_sky_window", "height": 1.8, "heigth": 2.0}])
    with pytest.raises(SceneError, match="test_sky_window"):   # the kinds listed include it
        _scene([{"kind": "test_sky_windo", "height": 1.8}])


def test_the_registry_refuses_a_clash_and_a_kind_without_a_parser():
    with pytest.raises(ValueError, match="already registered"):
        register(type("Other", (Sensor,), {"kind": "ground_map", "parse": classmethod(lambda c, n, m, p: None)}))
    with pytest.raises(TypeError, match="no parse"):
        register(type("NoParse", (Sensor,), {"kind": "test_no_parse"}))
    assert "test_no_parse" not in SENSOR_KINDS


def test_blocks_tile_the_row_in_insertion_order():
    rng = np.random.default_rng(4)
    lay = TallyLayout(3)
    shapes = {f"b{k}": tuple(int(d) for d in rng.integers(1, 5, size=rng.integers(0, 3))) for k in range(12)}
    for name, dims in shapes.items():
        lay.add(name, *dims)
    owner = np.zeros(lay.length, dtype=np.int64)
    for k, b in enumerate(lay.blocks()):
        assert b.shape == shapes[b.name] + (3,)
        view = lay.view(owner, b.name)
        assert view.shape == b.shape and np.shares_memory(view, owner)
        view += k + 1                                            # every entry the block owns
        for cell in np.ndindex(*b.shape[:-1]):
            assert b.index(*cell) == b.offset + np.ravel_multi_index(cell + (0,), b.shape) if cell else True
    counts = np.bincount(owner, minlength=len(shapes) + 1)
    assert counts[0] == 0                                        # no gaps
    assert [int(c) for c in counts[1:]] == [b.size for b in lay.blocks()]    # no overlaps
    assert np.all(np.diff(owner) >= 0)                           # in insertion order
    # the same blocks in another order are another layout
    other = TallyLayout(3)
    for name in reversed(list(shapes)):
        other.add(name, *shapes[name])
    assert other.length == lay.length and other.signature() != lay.signature()


def test_layout_mistakes_are_refused():
    lay = TallyLayout(2)
    lay.add("a", 3)
    with pytest.raises(ValueError, match="already"):
        lay.add("a")
    with pytest.raises(KeyError, match="no tally block 'b'"):
        lay["b"]
    with pytest.raises(IndexError):
        lay["a"].index(3)
    with pytest.raises(ValueError):
        TallyLayout(0)


def test_crossing_shapes_are_checked():
    with pytest.raises(ValueError, match="height 0"):
        crossings.grid(1.0, 1.0, 2, 2, 0, ground=True)
    with pytest.raises(ValueError, match="height > 0"):
        crossings.grid(0.0, 1.0, 2, 2, 0)
    with pytest.raises(ValueError, match="unit vector"):
        crossings.rect(1.0, 0.0, 0.0, 1.0, 1.0, 0.5, 0.1, 0)
    assert crossings.table([]).shape == (0,)
