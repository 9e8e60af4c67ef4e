"""The ``canopyrt bsdf plot`` command and the BSDF plotting helpers behind it.

References: the image checks use only matplotlib's own PNG reader; the grid checks compare
against ``model.eval`` at directions rebuilt here from the goniometer convention of
``canopyrt/bsdf/leaf-bsdf.md`` (``wi = (sin ti, 0, cos ti)``, exit ``(sin to cos po,
sin to sin po, -/+ cos to)``), not through the plotting module. Nothing here is random.
"""

import math

import numpy as np
import pytest

from canopyrt.bsdf import DualMicrofacetBTDF, Leaf, MicrofacetBRDF
from canopyrt.cli import main
from canopyrt.results.bsdf_plots import hemisphere_grid, polar_grid, principal_plane_data

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _check_png(path, min_px=200):
    """A readable PNG of non-trivial size whose pixels are not all the same."""
    import matplotlib.image as mpimg

    assert path.exists(), f"{path} was not written"
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    assert path.stat().st_size > 10_000
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    assert img.shape[0] >= min_px and img.shape[1] >= min_px
    assert float(np.std(img[..., :3])) > 0.01  # something was drawn
    return img


def _wi(theta_deg, side=1.0):
    t = math.radians(theta_deg)
    return np.array([math.sin(t), 0.0, side * math.cos(t)])


def _wo(theta_deg, phi_deg, zsign):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), zsign * math.cos(t)])


# ---------------------------------------------------------------------------- the command

def test_plot_writes_png(tmp_path, capsys):
    out = tmp_path / "x.png"
    code = main(["bsdf", "plot", "--theta-i", "0", "30", "60", "--resolution", "30", "-o", str(out)])
    assert code == 0
    img = _check_png(out)
    assert img.shape[1] > img.shape[0]  # one row of three panels: wider than tall
    assert str(out) in capsys.readouterr().out


@pytest.mark.parametrize("extra", [["--model", "leaf", "--log", "--side", "back"],
                                   ["--model", "leaf", "--plane"],
                                   ["--model", "brdf", "--plane", "--log"],
                                   ["--model", "leaf", "--alpha-r", "0.1", "--alpha-y-r", "0.5"],
                                   ["--model", "brdf", "--sigma", "0.5", "--alpha-b", "0.6", "--w-b", "0.3"]])
def test_plot_other_models(tmp_path, extra):
    out = tmp_path / "y.png"
    assert main(["bsdf", "plot", *extra, "--theta-i", "0", "45", "--resolution", "20",
                 "--dpi", "80", "-o", str(out)]) == 0
    _check_png(out)


@pytest.mark.parametrize("argv, names", [
    (["--n", "0.5"], ("n =", "--n")),
    (["--model", "brdf", "--alpha-r", "0"], ("alpha =", "--alpha-r")),
    (["--model", "brdf", "--alpha-y-r", "-1"], ("alpha_y =", "--alpha-y-r")),
    (["--model", "brdf", "--sigma", "-0.5"], ("sigma =", "--sigma")),
    (["--model", "brdf", "--w-b", "0.3"], ("alpha_b",)),
    (["--model", "leaf", "--kd", "0.6", "--kL", "0.6", "--beta", "0"], ("albedo",)),
    (["--theta-i", "95"], ("--theta-i",)),
])
def test_bad_parameter_exit_2(tmp_path, capsys, argv, names):
    out = tmp_path / "bad.png"
    assert main(["bsdf", "plot", *argv, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    for name in names:
        assert name in err
    assert not out.exists()


def test_usage_errors_exit_2(capsys):
    assert main([]) == 2
    assert main(["bsdf"]) == 2
    assert main(["bsdf", "plot", "--model", "nope"]) == 2
    assert main(["bsdf", "plot", "-h"]) == 0
    assert "--theta-i" in capsys.readouterr().out


# ---------------------------------------------------------------------------- the grid data

@pytest.mark.parametrize("kind, side", [("btdf", "front"), ("brdf", "front"), ("btdf", "back")])
def test_grid_equals_direct_eval(kind, side):
    leaf = Leaf(MicrofacetBRDF(0.05, 0.3, 1.5, 0.3), btdf=DualMicrofacetBTDF(0.3, 1.5, 1.0, 0.4, 1.0))
    s = 1.0 if side == "front" else -1.0
    zsign = -s if kind == "btdf" else s
    g = hemisphere_grid(leaf, 35.0, kind, side=side, n_theta=12, n_phi=24)
    theta, phi, values = g
    assert values.shape == (12, 24)
    assert np.all(np.diff(theta) > 0) and theta[0] > 0 and theta[-1] < 90
    assert np.all(values > 0)  # every cell of a lit leaf scatters something (diffuse floor)
    wi = _wi(35.0, s)
    for i in range(0, 12, 3):
        for j in range(0, 24, 5):
            ref = leaf.eval(wi, _wo(theta[i], phi[j], zsign))[0]
            assert values[i, j] == pytest.approx(ref, rel=1e-12)


def test_grid_picks_band():
    """Per-band parameters: band b of the grid is column b of ``model.eval``."""
    m = DualMicrofacetBTDF([0.1, 0.3], [1.4, 1.6], [0.3, 0.8], 0.4, [0.5, 1.5])
    theta, phi, values = hemisphere_grid(m, 20.0, band=1, n_theta=6, n_phi=8)
    wi = _wi(20.0)
    for i, j in [(0, 0), (3, 4), (5, 7)]:
        assert values[i, j] == pytest.approx(m.eval(wi, _wo(theta[i], phi[j], -1.0))[0, 1], rel=1e-12)


def test_polar_grid_figure_data_and_labels():
    m = DualMicrofacetBTDF(0.3, 1.5, 0.3, 0.4, 1.0)
    fig = polar_grid(m, [0, 30], "btdf", n_theta=30, n_phi=60)
    g0 = fig.canopyrt_grids[("btdf", 0.0)]
    theta, phi, values = g0
    for i, j in [(0, 0), (5, 17), (29, 59)]:
        assert values[i, j] == pytest.approx(m.eval(_wi(0.0), _wo(theta[i], phi[j], -1.0))[0], rel=1e-12)
    titles = [ax.get_title() for ax in fig.get_axes()]
    assert "θi = 0°" in titles and "θi = 30°" in titles
    labels = [ax.get_ylabel() for ax in fig.get_axes()]
    assert "BTDF (1/sr)" in labels  # the shared colour bar carries the unit


def test_btdf_peak_straight_through():
    """A smooth-ish leaf (alpha 0.3) sends most light straight through: at normal incidence the
    BTDF is largest at exit zenith ~0 (the paper's Fig. 14: strongest specular peak at nadir);
    at 30 deg incidence its maximum lies in the plane of incidence on the far side (po = 180)."""
    m = DualMicrofacetBTDF(0.3, 1.5, 0.3, 0.4, 1.0)
    t, p, v = hemisphere_grid(m, 0.0, n_theta=90, n_phi=180).peak()
    assert t < 1.0  # the first ring of 1-degree cells
    assert v > 10 * 0.3 / math.pi  # a real specular peak over the diffuse floor kL/pi
    t, p, v = hemisphere_grid(m, 30.0, n_theta=90, n_phi=180).peak()
    assert abs(p - 180.0) <= 2.0 and 0.0 < t < 90.0


def test_principal_plane_sign_convention():
    """x > 0 is the po = 180 side: the straight-through direction -wi sits at x = +theta_i."""
    m = DualMicrofacetBTDF(0.3, 1.5, 0.5, 0.4, 1.0)
    x, y = principal_plane_data(m, 30.0, "btdf", n=179)  # 179 interior points: 1-degree steps, -89..89
    k = int(np.argmin(np.abs(x - 30.0)))
    assert x[k] == pytest.approx(30.0)
    wi = _wi(30.0)
    assert y[k] == pytest.approx(m.eval(wi, -wi)[0] * math.cos(math.radians(30.0)), rel=1e-12)
    k = int(np.argmin(np.abs(x + 30.0)))
    assert y[k] == pytest.approx(m.eval(wi, _wo(30.0, 0.0, -1.0))[0] * math.cos(math.radians(30.0)),
                                 rel=1e-12)
    _, f = principal_plane_data(m, 30.0, "btdf", n=179, cosine=False)
    assert np.allclose(y, f * np.cos(np.radians(x)), rtol=1e-12, atol=0)


def test_plot_helpers_reject_bad_input():
    m = DualMicrofacetBTDF(0.3, 1.5, 0.3, 0.4, 1.0)
    with pytest.raises(ValueError, match="theta_i"):
        hemisphere_grid(m, 90.0)
    with pytest.raises(ValueError, match="kind"):
        hemisphere_grid(m, 0.0, "bssrdf")
    with pytest.raises(ValueError, match="band"):
        hemisphere_grid(m, 0.0, band=1)


def test_parameter_error_shows_value_as_typed(tmp_path, capsys):
    """Suspected (cosmetic) bug in canopyrt/bsdf/base.py::as_band_param, kept here on purpose:
    the range error formats the value with ``!r``, which under numpy 2 prints
    ``n = np.float64(0.5)`` instead of ``n = 0.5``. Reference: the value given on the command line."""
    assert main(["bsdf", "plot", "--n", "0.5", "-o", str(tmp_path / "bad.png")]) == 2
    err = capsys.readouterr().err
    assert "n = 0.5 " in err, err
