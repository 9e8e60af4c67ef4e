"""The shipped scenes: every file (and every variant) validates, builds, and gives the LAI it
states; ``canopyrt plan`` prints the summary, exports and draws it, and reports mistakes on one
line with exit code 2."""

import glob
import os

import numpy as np
import pytest

from canopyrt.cli import main
from canopyrt.config import load_scene
from canopyrt.geometry import build_geometry

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = sorted(glob.glob(os.path.join(ROOT, "scenes", "*.toml")))
EXPECTED = {"quickstart", "rami_hom03", "maple_stand", "oak_stand", "sweetgum_stand", "forest_hectare"}


def test_expected_scenes_ship():
    assert EXPECTED <= {os.path.splitext(os.path.basename(p))[0] for p in SCENES}


@pytest.mark.parametrize("path", SCENES, ids=[os.path.basename(p) for p in SCENES])
def test_scene_validates(path):
    s = load_scene(path)
    for v in (None, *s.variants):
        load_scene(path, variant=v)


SMALL = [p for p in SCENES if os.path.basename(p) in ("quickstart.toml", "rami_hom03.toml")]
STANDS = [p for p in SCENES if p.endswith("_stand.toml")]


def _check_lai(path, variant=None):
    s = load_scene(path, variant=variant)
    geo = build_geometry(s)
    asked = sum(e.lai for e in s.canopy if getattr(e, "lai", None) is not None)
    # reference: the LAI the file asks for (leaf area over plot area, within 0.5 %)
    assert abs(geo.lai() / asked - 1.0) < 0.005
    for e in geo.entries:
        if e.requested_lai is not None:
            assert abs(e.lai / e.requested_lai - 1.0) < 0.005
    inside = (geo.vertices[:, :2] >= 0).all() and (geo.vertices[:, 0] <= s.plot.size[0]).all() \
        and (geo.vertices[:, 1] <= s.plot.size[1]).all()
    assert inside and np.isfinite(geo.vertices).all()
    return s, geo


@pytest.mark.parametrize("path", SMALL, ids=[os.path.basename(p) for p in SMALL])
def test_small_scenes_build(path):
    _check_lai(path)


def test_rami_planophile_variant():
    s, geo = _check_lai(os.path.join(ROOT, "scenes", "rami_hom03.toml"), "planophile")
    # planophile G(0) = 8 / (3 pi) = 0.8488 (de Wit); ~9500 leaves: standard error ~0.003
    assert abs(geo.g_function(0.0)[0] - 8 / (3 * np.pi)) < 0.015


@pytest.mark.slow
@pytest.mark.parametrize("path", STANDS, ids=[os.path.basename(p) for p in STANDS])
def test_stands_build(path):
    s, geo = _check_lai(path)
    assert any(e.woody_area > 0 for e in geo.entries)   # the stands have trunks


def test_plan_prints_summary(capsys, tmp_path):
    path = os.path.join(ROOT, "scenes", "quickstart.toml")
    out_obj = tmp_path / "q.obj"
    png = tmp_path / "q.png"
    assert main(["plan", path, "--export", str(out_obj), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    s = load_scene(path)
    geo = build_geometry(s)
    for text in ("LAI 2.0000 (asked 2)", f"{geo.entries[0].leaves:,} leaves", f"{geo.ntriangles:,} triangles",
                 "bands: 2 (550, 865 nm)", "memory (estimate)", "leaf: lambertian", "ground [ground_map]: 1 m cells, 5 x 5"):
        assert text in out, text
    assert png.stat().st_size > 10_000
    from canopyrt.geometry.mesh import load_mesh
    m = load_mesh(str(out_obj))
    np.testing.assert_allclose(m.area(), geo.triangle_areas().sum(), rtol=1e-9)


def test_plan_reports_errors_on_one_line(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    text = open(os.path.join(ROOT, "scenes", "quickstart.toml")).read().replace("lai = 2.0", "lia = 2.0")
    bad.write_text(text)
    assert main(["plan", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "bad.toml: canopy[0].lia: unknown key 'lia'" in err and "did you mean 'lai'?" in err
