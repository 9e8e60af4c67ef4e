"""Light stopped by a limit is reported, never hidden (canopyrt.trace.losses, canopyrt run).

References: energy conservation (what no tally took is in ``truncated``: with ``max_order = 1``
the absorbed, reflected and truncated shares add up to 1 exactly), and the counts themselves
(a result whose counters say photons got stuck must produce a sentence naming that cause).
"""

import os
import warnings

import numpy as np
import pytest
import xarray as xr

import canopyrt
from canopyrt.cli import main
from canopyrt.config import load_scene
from canopyrt.trace.losses import LOSS_LIMIT, LostLightWarning, losses

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "scenes", "quickstart.toml")


def result(truncated, stuck=0, orders=0, photons=10_000):
    return xr.Dataset({"truncated": ("wavelength", np.asarray(truncated, float))},
                      attrs={"photons": photons, "rays_stuck_photons": stuck, "rays_order_truncations": orders})


def test_each_cause_is_named_only_above_the_limit():
    assert losses(result([0.0, 0.0])) == []
    assert losses(result([LOSS_LIMIT / 2], orders=3)) == []                  # below the limit: silent
    (msg,) = losses(result([0.02, 0.05], orders=900))
    assert "5 % of the incident light" in msg and "max_order" in msg
    (msg,) = losses(result([0.3], stuck=3000))
    assert "3,000 of 10,000 photons (30 %) could not finish" in msg and "height range" in msg
    stuck_msg, order_msg = losses(result([0.3], stuck=3000, orders=10))
    assert "could not finish" in stuck_msg and "with the stuck photons" in order_msg
    assert losses(result([0.3], stuck=0, orders=0, photons=0)) == []          # lidar-only runs


@pytest.fixture(scope="module")
def single_scattering_scene():
    d = load_scene(QUICK).config
    d["simulation"]["max_order"] = 1
    return load_scene(d, base_dir=os.path.join(ROOT, "scenes"))


def test_a_run_with_max_order_warns_and_conserves_energy(single_scattering_scene):
    with pytest.warns(LostLightWarning, match="max_order"):
        ds = canopyrt.run(single_scattering_scene, photons=3000, seed=2, progress=False)
    total = ds.canopy_absorption + ds.ground_absorption + ds.canopy_reflectance + ds.truncated
    np.testing.assert_allclose(total.values, 1.0, atol=1e-12)
    assert float(ds.truncated.max()) > LOSS_LIMIT


def test_the_full_run_warns_about_nothing():
    with warnings.catch_warnings():
        warnings.simplefilter("error", LostLightWarning)
        ds = canopyrt.run(QUICK, photons=3000, seed=2, progress=False)
    assert float(ds.truncated.max()) == 0.0 and ds.attrs["rays_stuck_photons"] == 0


def test_cli_prints_the_loss_and_strict_fails(tmp_path, capsys):
    scene = tmp_path / "single.toml"
    scene.write_text(open(QUICK).read().replace("[simulation]", "[simulation]\nmax_order = 1"))
    out = tmp_path / "s.nc"
    assert main(["run", str(scene), "-o", str(out), "--photons", "3000", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "truncated" in captured.out                          # shown in the summary
    assert captured.err.count("warning:") == 1 and "max_order" in captured.err
    assert main(["run", str(scene), "-o", str(out), "--photons", "3000", "--quiet", "--strict"]) == 3
    assert out.exists()                                          # the result is still written


def test_too_few_photons_for_a_standard_error_says_so(capsys):
    """Standard errors come from independent blocks of 256 photons (at least two): fewer
    photons give NaN errors, and the run says why instead of printing NaN in silence."""
    with pytest.warns(UserWarning, match="fewer than two blocks of 256"):
        ds = canopyrt.run(QUICK, photons=256, seed=2, progress=False)
    assert np.isnan(ds.canopy_absorption_stderr.values).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = canopyrt.run(QUICK, photons=257, seed=2, progress=False)
    assert np.isfinite(ds.canopy_absorption_stderr.values).all()


# ----------------------------------------------------------------------------- before the run
# Reference for stuck_share: a direct simulation of its definition (canopyrt.trace.losses): a
# photon leaves the bottom of the layer upward in a uniformly random direction, its free path is
# exponential with rate u G(mu), and it is stuck when it has crossed more than MAX_WALLS grid
# lines of the periodic plot (counted exactly, with floor, from a random start) before a leaf
# stops it or it leaves the layer. The quadrature must agree within 4 binomial standard errors.

@pytest.mark.parametrize("lad_name, thickness, lai, plot", [
    ("spherical", 1e6, 1.0, (10.0, 4.0)),
    ("horizontal", 2e5, 0.5, (3.0, 3.0)),
    ("erectophile", 5e5, 3.0, (20.0, 10.0)),
])
def test_stuck_share_matches_a_direct_simulation(lad_name, thickness, lai, plot):
    from canopyrt.geometry.lad import make_lad
    from canopyrt.trace.kernels import MAX_WALLS
    from canopyrt.trace.losses import stuck_share

    lad = make_lad(lad_name)
    u = lai / thickness
    rng = np.random.default_rng(17)
    n = 200_000
    mu, phi = rng.uniform(0, 1, n), rng.uniform(0, 2 * np.pi, n)
    x0, y0 = rng.uniform(0, plot[0], n), rng.uniform(0, plot[1], n)
    sin = np.sqrt(1 - mu * mu)
    free = rng.exponential(1.0, n) / (u * lad.G(np.arccos(mu)))
    ends = np.minimum(free, thickness / mu)                # a leaf, or the layer's top
    x1, y1 = x0 + ends * sin * np.cos(phi), y0 + ends * sin * np.sin(phi)
    walls = (np.abs(np.floor(x1 / plot[0]) - np.floor(x0 / plot[0]))
             + np.abs(np.floor(y1 / plot[1]) - np.floor(y0 / plot[1])))
    p = float(np.mean(walls > MAX_WALLS))
    se = np.sqrt(p * (1 - p) / n)
    assert 0.01 < p < 0.99                                 # an informative case
    assert abs(stuck_share(thickness, u, lad, plot) - p) < 4 * se + 1e-6


def _layer_toml(height, lai=1.0) -> str:
    """The quick-start scene with its leaf layer's height range and LAI replaced."""
    text = open(QUICK).read()
    assert "lai = 2.0\nheight = [0.5, 1.5]" in text
    return text.replace("lai = 2.0\nheight = [0.5, 1.5]", f"lai = {lai!r}\nheight = [{height[0]!r}, {height[1]!r}]")


def _layer_scene(height, lai=1.0):
    import tomllib
    return load_scene(tomllib.loads(_layer_toml(height, lai)), base_dir=os.path.join(ROOT, "scenes"))


@pytest.mark.parametrize("height", [[0.5, 1e9], [0.5, 1e6]])
def test_a_layer_spread_too_thin_is_refused_before_the_run(height, tmp_path, capsys):
    """The issue's cases: [0.5, 1e9] lost every photon after 125 s, [0.5, 1e6] 1,766 of 2,000;
    both are refused before anything is built, naming the key, by the API and the CLI."""
    from canopyrt.config import SceneError

    with pytest.raises(SceneError, match=r"canopy\[0\]\.height: .* wall-crossing limit"):
        canopyrt.run(_layer_scene(height), photons=1000, progress=False)
    f = tmp_path / "thin.toml"
    f.write_text(_layer_toml(height))
    for cmd in (["run", str(f), "-o", str(tmp_path / "t.nc"), "--quiet"], ["plan", str(f)]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert "canopy[0].height" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "t.nc").exists()


def test_shipped_scenes_and_a_tall_sparse_layer_are_not_refused():
    """Real canopies lose nothing that way: every shipped scene passes, and so does a sparse
    layer 30 m tall (a grass-free savanna), whose predicted share is below the reporting limit."""
    import glob

    from canopyrt.geometry.lad import make_lad
    from canopyrt.trace.losses import check_reach, stuck_share

    for path in glob.glob(os.path.join(ROOT, "scenes", "*.toml")):
        check_reach(load_scene(path))
    assert stuck_share(30.0, 0.1 / 30.0, make_lad("spherical"), (10.0, 10.0)) < LOSS_LIMIT
    check_reach(_layer_scene([0.0, 30.0], lai=0.1))
