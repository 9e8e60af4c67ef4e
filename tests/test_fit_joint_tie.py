"""The joint search of several tied parameters (``canopyrt.fit.tie.profile_values``): a
Gauss-Newton search on the profile with variable projection's gradient and Hessian.

Independent references:
* an exact quadratic profile, whose minimum and linearised standard errors are known in closed form;
* a linear least-squares problem, whose profile over the tied unknowns is computed here by brute
  force (numpy's ``lstsq`` for the others at every point, central differences across points): its
  gradient and half Hessian are what :func:`reduced_terms` must give;
* least-squares profiles built to trip each of the search's guards, with known minima: one even in
  a tied value (as Oren-Nayar's model is in ``sigma``), whose bound is a stationary point, reached
  from the start grid, from a start on that bound, and by a step that overshoots it;
* the real fit's profile, brute force: sums of squares of fits with the tied parameters *fixed* on a
  grid around the joint search's answer, a quadratic fitted through them. The search must sit at that
  quadratic's minimum and report its curvature's standard errors.
"""

from __future__ import annotations

import numpy as np
import pytest

from canopyrt.fit.brdf import fit_brdf
from canopyrt.fit.tie import profile_values, reduced_terms
from test_fit_tilt import SETS, tilted_measurements


def quadratic(a, big_a, c):
    """``evaluate`` of the profile ``X^2(v) = c + (v - a)^T A (v - a)``: its value, gradient and half
    Hessian."""
    def evaluate(v):
        d = np.asarray(v, float) - a
        return c + d @ big_a @ d, 2.0 * big_a @ d, big_a
    return evaluate


def test_joint_search_of_a_quadratic():
    """The minimum ``a`` and the standard errors of linearised least squares, ``sqrt(s^2 (A^-1)_jj)``
    with ``s^2 = c / (observations - fitted)``; a minimum beyond a bound: the value on it, its error
    unknown, the other the minimum along the bound, its error conditional on the first
    (``sqrt(s^2 / A_jj)``). The values to a tenth of a standard error, where the search stops."""
    a = np.array([0.3, 0.7])
    big_a = np.array([[400.0, 120.0], [120.0, 90.0]])
    v, se = profile_values(quadratic(a, big_a, 5.0), [0.5, 0.5], [0.0, 0.0], [1.0, 1.0], 110, 10)
    f = quadratic(a, big_a, 5.0)(v)[0]                     # s^2 at the point found
    np.testing.assert_allclose(se, np.sqrt(f / 100.0 * np.diag(np.linalg.inv(big_a))), rtol=1e-9)
    # the search stops once the minimum is predicted within a tenth of a standard error
    np.testing.assert_array_less(np.abs(v - a), 0.1 * se)
    shifted = quadratic(np.array([-0.2, 0.7]), big_a, 5.0)
    v, se = profile_values(shifted, [0.5, 0.5], [0.0, 0.0], [1.0, 1.0], 110, 10)
    # on the bound v0 = 0 the profile's minimum over v1 is at 0.7 - (120 / 90) 0.2
    assert v[0] == 0.0 and np.isnan(se[0])
    assert abs(v[1] - (0.7 - 120.0 / 90.0 * 0.2)) < 0.1 * se[1]
    assert se[1] == pytest.approx(np.sqrt(shifted(v)[0] / 100.0 / 90.0), rel=1e-9)


def test_a_stationary_start_on_a_bound_is_left():
    """A profile even in v0 has a zero gradient at ``v0 = 0`` whatever v1: a search started there
    must still find the minimum at v0 = 0.12 (the start grid keeps off the bound: of its points on
    the bound and off it, one on it, v0 = 0, would have the lowest X^2)."""
    v, se = profile_values(even_profile(1.0), [0.0, 0.0], [0.0, 0.0], [1.5, 1.0], 40, 2)
    assert np.all(np.isfinite(se))
    np.testing.assert_array_less(np.abs(v - [0.12, 0.4]), 0.1 * se)


def even_profile(weight_t):
    """``evaluate`` of a least-squares profile even in v0 (it depends on ``v0^2``, as Oren-Nayar's
    model on ``sigma``), its minimum at (0.12, 0.4); ``weight_t`` scales its residual in v1."""
    def evaluate(v):
        s, t = float(v[0]) ** 2, float(v[1])
        r = np.array([s - 0.0144, weight_t * (t - 0.4), 0.3 * (s - 0.0144) + 0.1 * (t - 0.4), 0.02])
        j = np.array([[2 * v[0], 0.0], [0.0, weight_t], [0.6 * v[0], 0.1], [0.0, 0.0]])
        return float(r @ r), 2.0 * j.T @ r, j.T @ j
    return evaluate


def test_a_start_on_a_stationary_bound_is_moved_inside():
    """The given start (0, 0.4) has a lower X^2 than every point of the start grid (v1 far from 0.4
    costs much); on the bound v0 = 0 its gradient is zero, so the search must move it inside to
    find v0 = 0.12."""
    evaluate = even_profile(10.0)
    v, se = profile_values(evaluate, [0.0, 0.4], [0.0, 0.0], [1.5, 1.0], 40, 2)
    assert np.all(np.isfinite(se))
    np.testing.assert_array_less(np.abs(v - [0.12, 0.4]), 0.1 * se)


def test_a_bound_is_approached_from_inside():
    """A profile even in v0 through Oren-Nayar's shape ``h(s) = s / (s + 0.33)``, ``s = v0^2``
    (convex near 0, concave beyond): from the start (1.125, 0.4), best of all (v1 is weighted
    heavily), the first Gauss-Newton step overshoots v0 = 0. Clipped there it would stay (a zero
    gradient); sent only most of the way, the search finds v0 = 0.12."""
    def h(s):
        return s / (s + 0.33)

    def evaluate(v):
        s, t = float(v[0]) ** 2, float(v[1])
        r = np.array([h(s) - h(0.0144), 100.0 * (t - 0.4), 0.02])
        j = np.array([[2 * v[0] * 0.33 / (s + 0.33) ** 2, 0.0], [0.0, 100.0], [0.0, 0.0]])
        return float(r @ r), 2.0 * j.T @ r, j.T @ j
    v, se = profile_values(evaluate, [1.125, 0.4], [0.0, 0.0], [1.5, 1.0], 30, 2)
    assert np.all(np.isfinite(se))
    np.testing.assert_array_less(np.abs(v - [0.12, 0.4]), 0.1 * se)


def test_reduced_terms_are_the_linear_profile_s_derivatives():
    """r(x, t) = M x + N t - y: the profile X^2(t) = min_x |r|^2 (lstsq at every t), differentiated by
    central differences, against the variable-projection gradient and half Hessian at the optimum."""
    rng = np.random.default_rng(7)
    big_m, big_n, y = rng.normal(size=(30, 4)), rng.normal(size=(30, 2)), rng.normal(size=30)

    def profile(t):
        rhs = y - big_n @ t
        x = np.linalg.lstsq(big_m, rhs, rcond=None)[0]
        r = big_m @ x - rhs
        return float(r @ r), r

    t0, h = np.array([0.3, -0.8]), 1e-4
    _, r0 = profile(t0)
    g, a = reduced_terms(r0, big_m, big_n)
    grad = [(profile(t0 + h * e)[0] - profile(t0 - h * e)[0]) / (2 * h) for e in np.eye(2)]
    hess = np.array([[(profile(t0 + h * (ei + ej))[0] - profile(t0 + h * (ei - ej))[0]
                       - profile(t0 - h * (ei - ej))[0] + profile(t0 - h * (ei + ej))[0]) / (4 * h * h)
                      for ej in np.eye(2)] for ei in np.eye(2)])
    np.testing.assert_allclose(g, grad, rtol=1e-6)
    np.testing.assert_allclose(2.0 * a, hess, rtol=1e-5)
    # nothing refitted: the plain Gauss-Newton terms
    g, a = reduced_terms(r0, np.empty((30, 0)), big_n)
    np.testing.assert_allclose(a, big_n.T @ big_n)


NOISY = dict(SETS, sigma=np.full(6, 0.3), masking=np.full(6, 4.0))
"""test_fit_tilt's leaf on an Oren-Nayar base (0.3 rad) with a masked glint (4)."""


def test_the_joint_tie_is_the_brute_force_profile_s_minimum():
    """Measurements with 1 % noise (SNR 100): the tie ("sigma", "masking") against the profile
    computed by brute force, fits with both fixed on a 5 x 5 grid (spacing: the search's own standard
    errors; masking on its logarithm, the search's variable), X^2 = sum of rmse^2 x views over the six
    wavelengths, a quadratic through those 25 points. The search's values are that quadratic's
    minimum to a tenth of a standard error, and its standard errors the quadratic's,
    ``sqrt(2 s^2 (H^-1)_jj)`` with ``s^2 = X^2 / dof``, to 10 %."""
    ds = tilted_measurements(0.0, 0.0, snr=100, seed=3, sets=NOISY)
    views = ds.sizes["view"]
    res = fit_brdf(ds, extended=True, tie=("sigma", "masking"), workers=1, progress=False)
    s0, c0 = float(res.attrs["tied_sigma"]), float(res.attrs["tied_masking"])
    se_s, se_c = float(res.attrs["tied_sigma_stderr"]), float(res.attrs["tied_masking_stderr"])
    assert 0.1 < s0 < 0.6 and 2.0 < c0 < 8.0           # near the generator's 0.3 and 4, with noise
    u0, se_u = np.log(c0), se_c / c0

    steps = np.arange(-2, 3)
    rows, x2 = [], []
    for i in steps:
        for j in steps:
            s, u = s0 + i * se_s, u0 + j * se_u
            fixed = fit_brdf(ds, extended=True, fixed={"sigma": s, "masking": float(np.exp(u))},
                             workers=1, progress=False)
            rows.append([1.0, s, u, s * s, s * u, u * u])
            x2.append(float(np.sum(fixed["rmse"].values ** 2) * views))
    q = np.linalg.lstsq(np.array(rows), np.array(x2), rcond=None)[0]
    hess = np.array([[2 * q[3], q[4]], [q[4], 2 * q[5]]])
    centre = np.linalg.solve(hess, -q[1:3])
    assert abs(centre[0] - s0) < 0.1 * se_s and abs(centre[1] - u0) < 0.1 * se_u
    x2_min = min(x2)
    dof = ds["bcrf"].size - ds.sizes["wavelength"] * 3 - 2       # kd, n, alpha per wavelength; two tied
    se_ref = np.sqrt(2.0 * x2_min / dof * np.diag(np.linalg.inv(hess)))
    np.testing.assert_allclose([se_s, se_u], se_ref, rtol=0.1)
