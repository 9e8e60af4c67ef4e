"""Roth et al. (2021), Fig. 10: the dual-microfacet specular BTDF against a single rough interface.

The specular part of the dual-microfacet leaf BTDF (``kL = 0``, ``beta = 0``: no diffuse part, no
absorption) is compared in the principal plane with the BTDF of one rough dielectric interface
(Walter et al. 2007, GGX, :func:`canopyrt.bsdf.walter_btdf`) with the same ``n`` and ``alpha``,
for light at 0, 30, 60 and 80 deg incidence (solid, dashed, dash-dot, dotted; blue = dual,
red = Walter). Plotted is ``f |cos theta_o|`` (1/sr) against the signed exit zenith: positive on
the side of the straight-through direction (``phi_o = 180 deg``, where ``-wi`` is, at
``+theta_i``), negative on the light's side (``phi_o = 0``). For Walter's interface the exit
direction is inside the medium.

Walter's BTDF carries the ``n^2`` of radiance entering a denser medium, so that
``int f |cos| dw`` is the transmitted flux fraction. Walter's published plots (and so the paper's
Fig. 10) are multiplied by the radiance scaling ``(n_i/n_o)^2 = 1/n^2``; that is the default here
(``--walter-scale radiance``); ``--walter-scale flux`` plots the BTDF as is. The paper also
scaled the curves to Walter's uncalibrated measurements; no such factor is applied here.

The script prints, per incidence, each curve's peak location and the transmitted fraction
``int f |cos theta_o| dw_o`` (dual: :meth:`DualMicrofacetBTDF.dht` and a direct quadrature as a
cross-check; Walter: direct quadrature), and checks the paper's two remarks: the dual model
transmits less at high incidence, and its peaks lie closer to the straight-through direction.

    python3 experiments/fig10_dual_vs_walter/fig10.py [--n 1.5 --alpha 0.5 --alpha2 0.5] [-o fig10.png]
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

try:
    import canopyrt  # noqa: F401
except ImportError:  # run from a source checkout without installing
    sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))

from canopyrt.bsdf import DualMicrofacetBTDF, walter_btdf  # noqa: E402
from canopyrt.results.bsdf_plots import principal_plane_data  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
THETA_I = (0.0, 30.0, 60.0, 80.0)
STYLES = ("-", "--", "-.", ":")
HIGH_INCIDENCE = 60.0  # "higher illumination incident zenith angles": 60 and 80 deg here


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--n", type=float, default=1.5, help="refractive index (both models)")
    p.add_argument("--alpha", type=float, default=0.5, help="GGX roughness (both models)")
    p.add_argument("--alpha2", type=float, default=0.5,
                   help="dual model: weight of the slab rough on the front face")
    p.add_argument("--theta-i", dest="theta_i", type=float, nargs="+", default=list(THETA_I),
                   metavar="DEG", help="incidence zenith angles (degrees); styles cycle "
                                       "solid, dashed, dash-dot, dotted")
    p.add_argument("--walter-scale", choices=("radiance", "flux"), default="radiance",
                   help="radiance: Walter's curve times 1/n^2 as in his plots and the paper's "
                        "Fig. 10; flux: Walter's BTDF as is")
    p.add_argument("--log", action="store_true", help="logarithmic y axis")
    p.add_argument("--points", type=int, default=1439,
                   help="points along the principal plane (spacing 180/(points+1) deg)")
    p.add_argument("--quad", type=int, default=384,
                   help="Gauss-Legendre nodes in cos(theta_o) (and midpoints in phi_o) for the "
                        "hemisphere quadrature; also run at half this to show convergence")
    p.add_argument("-o", "--output", default=os.path.join(HERE, "fig10.png"), help="PNG to write")
    p.add_argument("--dpi", type=float, default=130.0)
    return p.parse_args(argv)


def hemisphere_integral(fn, theta_i_deg, nodes):
    """``int f |cos to| dwo`` over the lower hemisphere for ``wi`` at ``theta_i_deg``:
    Gauss-Legendre in ``mu = cos to`` on (0, 1), midpoint rule in ``phi`` on (0, pi) (the
    integrand is symmetric about the plane of incidence), times 2."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    mu, wmu = 0.5 * (x + 1.0), 0.5 * w
    nphi = nodes
    phi = (np.arange(nphi) + 0.5) * math.pi / nphi
    m, p = np.meshgrid(mu, phi, indexing="ij")
    s = np.sqrt(1.0 - m * m)
    wo = np.stack([s * np.cos(p), s * np.sin(p), -m], axis=-1).reshape(-1, 3)
    t = math.radians(theta_i_deg)
    wi = np.array([math.sin(t), 0.0, math.cos(t)])
    f = fn(wi, wo).reshape(m.shape)
    return 2.0 * (math.pi / nphi) * float(np.sum(wmu[:, None] * m * f))


def peak(x, y):
    """Location (deg) of the maximum of ``y`` refined by a parabola through its neighbours."""
    k = int(np.argmax(y))
    if 0 < k < len(y) - 1:
        y0, y1, y2 = y[k - 1], y[k], y[k + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0.0:
            return float(x[k] + 0.5 * (x[1] - x[0]) * (y0 - y2) / den)
    return float(x[k])


def main(argv=None):
    args = parse_args(argv)
    try:
        dual = DualMicrofacetBTDF(kL=0.0, n=args.n, alpha=args.alpha, alpha2=args.alpha2, beta=0.0)
        walter_btdf(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]), args.n, args.alpha)
        for t in args.theta_i:
            if not 0.0 <= t < 90.0:
                raise ValueError(f"--theta-i {t:g} is outside [0, 90) degrees")
    except ValueError as exc:
        print(f"fig10: error: {exc}", file=sys.stderr)
        return 2
    scale = 1.0 / args.n**2 if args.walter_scale == "radiance" else 1.0

    def walter(wi, wo):
        return walter_btdf(wi, wo, args.n, args.alpha)

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    rows = []
    for j, t in enumerate(args.theta_i):
        ls = STYLES[j % len(STYLES)]
        xd, yd = principal_plane_data(dual, t, "btdf", n=args.points)
        xw, yw = principal_plane_data(walter, t, "btdf", n=args.points)
        yw = yw * scale
        ax.plot(xd, yd, color="tab:blue", linestyle=ls, linewidth=1.6)
        ax.plot(xw, yw, color="tab:red", linestyle=ls, linewidth=1.6)
        rows.append({
            "theta_i": t,
            "peak_dual": peak(xd, yd), "peak_walter": peak(xw, yw),
            "max_dual": float(yd.max()), "max_walter": float(yw.max()),
            "dht_dual": float(dual.dht(t)),
            "quad_dual": hemisphere_integral(dual.eval, t, args.quad),
            "quad_dual_half": hemisphere_integral(dual.eval, t, args.quad // 2),
            "walter": hemisphere_integral(walter, t, args.quad),
            "walter_half": hemisphere_integral(walter, t, args.quad // 2),
        })
    ax.set_xlim(-90, 90)
    ax.set_xticks(np.arange(-90, 91, 15))
    if args.log:
        ax.set_yscale("log")
        ax.set_ylim(bottom=1e-3 * max(max(r["max_dual"], r["max_walter"]) for r in rows))
    else:
        ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("signed exit zenith θo in the principal plane (deg)\n"
                  "> 0: φo = 180° (straight-through side; -wi is at +θi),  < 0: φo = 0° (light's side)")
    wlab = "Walter × 1/n²" if scale != 1.0 else "Walter"
    ax.set_ylabel("f × |cos θo| (1/sr)")
    handles = [Line2D([], [], color="tab:blue", label="dual microfacet (specular: kL = 0, β = 0)"),
               Line2D([], [], color="tab:red", label=f"{wlab}: single rough interface (2007)")]
    handles += [Line2D([], [], color="black", linestyle=STYLES[j % len(STYLES)], label=f"θi = {t:g}°")
                for j, t in enumerate(args.theta_i)]
    ax.legend(handles=handles, fontsize=8, loc="upper left")
    ax.set_title(f"Principal-plane BTDF × cos, dual microfacet vs Walter et al. (Roth et al. 2021, "
                 f"Fig. 10)\nn = {args.n:g}, α = {args.alpha:g}, α2 = {args.alpha2:g}", fontsize=10)
    fig.savefig(args.output, dpi=args.dpi)

    print(f"Fig. 10: n = {args.n:g}, alpha = {args.alpha:g}, alpha2 = {args.alpha2:g}; "
          f"Walter curves {'x 1/n^2 (radiance scaling)' if scale != 1 else 'unscaled (flux)'}")
    print("peak = signed exit zenith (deg) of the maximum of f|cos|, straight-through at +theta_i;")
    print("T = int f|cos| dw (transmitted flux fraction); T_dual from dht(), [quadrature, half-res];"
          " T_W = Walter by quadrature [half-res]")
    hdr = (f"{'theta_i':>7} {'peak_dual':>9} {'peak_W':>8} {'T_dual':>8} {'T_dual quad':>19} "
           f"{'T_W':>7} {'T_W half':>8} {'T_W/n^2':>8}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(f"{r['theta_i']:7.1f} {r['peak_dual']:9.2f} {r['peak_walter']:8.2f} {r['dht_dual']:8.4f} "
              f"{r['quad_dual']:9.4f} [{r['quad_dual_half']:7.4f}] {r['walter']:7.4f} "
              f"{r['walter_half']:8.4f} {r['walter'] / args.n**2:8.4f}")

    high = [r for r in rows if r["theta_i"] >= HIGH_INCIDENCE]
    oblique = [r for r in rows if r["theta_i"] > 0.0]
    less_flux = all(r["dht_dual"] < r["walter"] for r in high)
    less_rad = all(r["dht_dual"] < r["walter"] / args.n**2 for r in high)
    closer = all(abs(r["peak_dual"] - r["theta_i"]) < abs(r["peak_walter"] - r["theta_i"]) for r in oblique)
    yes = {True: "holds", False: "does NOT hold"}
    print()
    print(f"Paper: 'the dual model transmits less at high incidence' (theta_i >= {HIGH_INCIDENCE:g}): "
          f"{yes[less_flux]} against Walter's flux fraction; {yes[less_rad]} against Walter x 1/n^2")
    print("        at every incidence, dual < Walter (flux): "
          f"{yes[all(r['dht_dual'] < r['walter'] for r in rows)]}")
    print(f"Paper: 'the dual peaks are closer to the straight-through direction' (theta_i > 0): "
          f"{yes[closer]}  (|peak - theta_i|: "
          + ", ".join(f"{r['theta_i']:g}: {abs(r['peak_dual'] - r['theta_i']):.1f} vs "
                      f"{abs(r['peak_walter'] - r['theta_i']):.1f}" for r in oblique) + ")")
    print(f"wrote {os.path.abspath(args.output)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
