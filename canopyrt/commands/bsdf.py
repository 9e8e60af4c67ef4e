"""``canopyrt bsdf``: look at leaf scattering models without running a scene.

``canopyrt bsdf plot`` draws a model over the exit hemisphere (polar panels, one per incidence
angle, as in Roth et al. 2021, Figs. 7 and 14) or in the principal plane (``--plane``):

    canopyrt bsdf plot                                   # dual-microfacet BTDF, Table II values
    canopyrt bsdf plot --alpha 0.3 --theta-i 0 30 60 -o btdf.png
    canopyrt bsdf plot --model leaf --plane -o leaf_pp.png
"""

from __future__ import annotations

import argparse

from . import CommandError

# The paper's Table II initial values (Roth et al. 2021) for the BTDF, and a typical leaf BRDF.
BTDF_DEFAULTS = {"kL": 0.3, "n": 1.5, "alpha": 1.0, "alpha2": 0.4, "beta": 1.0}
BRDF_DEFAULTS = {"kd": 0.05, "ks": 0.3, "n_r": 1.5, "alpha_r": 0.3}
THETA_I_DEFAULT = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0)

# Parameter names in the classes' error messages -> the option that sets them.
_BTDF_OPTS = {"kL": "--kL", "n": "--n", "alpha": "--alpha", "alpha2": "--alpha2", "beta": "--beta"}
_BRDF_OPTS = {"kd": "--kd", "ks": "--ks", "n": "--n-r", "alpha": "--alpha-r", "alpha_y": "--alpha-y-r",
              "sigma": "--sigma", "alpha_b": "--alpha-b", "w_b": "--w-b", "masking": "--masking"}


def add_parser(subparsers):
    """Add ``bsdf`` and its actions to the top-level sub-parser action."""
    p = subparsers.add_parser("bsdf", help="plot and inspect leaf BSDF models",
                              description="Plot and inspect leaf BSDF models.")
    actions = p.add_subparsers(dest="bsdf_action", metavar="ACTION", required=True)

    fmt = argparse.ArgumentDefaultsHelpFormatter
    plot = actions.add_parser(
        "plot", formatter_class=fmt, help="polar or principal-plane plot of a BSDF",
        description="Plot a BSDF over the exit hemisphere: one polar panel per incidence angle "
                    "(radius = exit zenith, angle = exit azimuth, colour = BSDF in 1/sr), or "
                    "f|cos| in the principal plane with --plane. Light comes from azimuth 0.")
    plot.add_argument("--model", choices=("btdf", "brdf", "leaf"), default="btdf",
                      help="btdf: dual-microfacet transmission; brdf: Lambertian + GGX reflection; "
                           "leaf: both (reflection and transmission rows)")
    g = plot.add_argument_group("BTDF parameters (dual-microfacet, Roth et al. 2021; defaults: "
                                "the paper's Table II initial values)")
    g.add_argument("--kL", "--kl", dest="kL", type=float, default=BTDF_DEFAULTS["kL"],
                   help="Lambertian transmittance coefficient, 0..1")
    g.add_argument("--n", type=float, default=BTDF_DEFAULTS["n"], help="leaf refractive index, >= 1")
    g.add_argument("--alpha", type=float, default=BTDF_DEFAULTS["alpha"], help="GGX roughness, > 0")
    g.add_argument("--alpha2", type=float, default=BTDF_DEFAULTS["alpha2"],
                   help="weight of the slab rough on the front face, 0..1")
    g.add_argument("--beta", type=float, default=BTDF_DEFAULTS["beta"], help="optical depth, >= 0")
    r = plot.add_argument_group("BRDF parameters (Lambertian + GGX, per side; the leaf uses them "
                                "on both sides)")
    r.add_argument("--kd", type=float, default=BRDF_DEFAULTS["kd"], help="diffuse reflectance, 0..1")
    r.add_argument("--ks", type=float, default=BRDF_DEFAULTS["ks"], help="specular scale, 0..1")
    r.add_argument("--n-r", dest="n_r", type=float, default=BRDF_DEFAULTS["n_r"],
                   help="surface refractive index for the Fresnel term, >= 1")
    r.add_argument("--alpha-r", dest="alpha_r", type=float, default=BRDF_DEFAULTS["alpha_r"],
                   help="GGX roughness of the reflection lobe, > 0 (along x, with --alpha-y-r)")
    r.add_argument("--alpha-y-r", dest="alpha_y_r", type=float, default=None,
                   help="GGX roughness across x (along y), > 0: an anisotropic lobe (default: --alpha-r)")
    r.add_argument("--sigma", type=float, default=0.0,
                   help="Oren-Nayar roughness of the diffuse base in radians, >= 0 (0: Lambertian)")
    r.add_argument("--alpha-b", dest="alpha_b", type=float, default=None,
                   help="GGX roughness of a second reflection lobe, > 0 (with --w-b)")
    r.add_argument("--w-b", dest="w_b", type=float, default=0.0,
                   help="share of the specular term in the second lobe, 0..1 (0: one lobe)")
    r.add_argument("--masking", type=float, default=1.0,
                   help="masking roughness of the lobes as a multiple of their own, >= 1 (1: the lobe's own surface)")
    v = plot.add_argument_group("view")
    v.add_argument("--theta-i", dest="theta_i", type=float, nargs="+", default=list(THETA_I_DEFAULT),
                   metavar="DEG", help="incidence zenith angles in degrees, each in [0, 90)")
    v.add_argument("--side", choices=("front", "back"), default="front", help="side the light is on")
    v.add_argument("--plane", action="store_true",
                   help="principal-plane line plot of f|cos theta_o| instead of polar panels")
    v.add_argument("--log", action="store_true", help="logarithmic colour / y scale")
    v.add_argument("--resolution", type=int, default=90, metavar="N",
                   help="exit-zenith cells of the polar grid (azimuth cells: 2N)")
    v.add_argument("-o", "--output", default="bsdf.png",
                   help="image file to write (PNG; the extension picks the format)")
    v.add_argument("--dpi", type=float, default=120.0, help="resolution of the image")
    plot.set_defaults(_run=run, _prog="canopyrt bsdf plot")


def _build(cls, opts, albedo_options, **kw):
    """Construct a model, naming the command-line option in a parameter error (for an albedo
    above 1: ``albedo_options``, the options that lower it)."""
    try:
        return cls(**kw)
    except ValueError as exc:
        msg = str(exc)
        name = msg.split(" ", 1)[0]
        if name in opts and msg.startswith(f"{name} ="):
            hint = f" (option {opts[name]})"
        else:
            hint = f" (options {albedo_options})" if "albedo" in msg else ""
        raise CommandError(f"{msg}{hint}") from exc


def make_model(args):
    """The model ``args`` describe and the kinds to plot: ``(model, kinds)``."""
    from ..bsdf import DualMicrofacetBTDF, Leaf, MicrofacetBRDF

    btdf = brdf = None
    if args.model in ("btdf", "leaf"):
        btdf = _build(DualMicrofacetBTDF, _BTDF_OPTS, "--kL, --beta", kL=args.kL, n=args.n, alpha=args.alpha,
                      alpha2=args.alpha2, beta=args.beta)
    if args.model in ("brdf", "leaf"):
        brdf = _build(MicrofacetBRDF, _BRDF_OPTS, "--kd, --ks", kd=args.kd, ks=args.ks, n=args.n_r, alpha=args.alpha_r,
                      alpha_y=getattr(args, "alpha_y_r", None), sigma=getattr(args, "sigma", 0.0),
                      alpha_b=getattr(args, "alpha_b", None), w_b=getattr(args, "w_b", 0.0),
                      masking=getattr(args, "masking", 1.0))
    if args.model == "btdf":
        return btdf, ("btdf",)
    if args.model == "brdf":
        return brdf, ("brdf",)
    try:
        leaf = Leaf(brdf, btdf=btdf)
    except ValueError as exc:
        raise CommandError(f"{exc} (options --kd/--ks reflect, --kL/--beta transmit)") from exc
    return leaf, ("brdf", "btdf")


def run(args) -> int:
    """``canopyrt bsdf plot``: build the model, draw it, write ``args.output``."""
    if args.bsdf_action != "plot":  # pragma: no cover - argparse only allows known actions
        raise CommandError(f"unknown action {args.bsdf_action!r}")
    from ..results.output import prepare_output
    out = prepare_output(args.output, "-o", replaceable=lambda path: None)   # an image: replaceable
    if not args.dpi > 0:
        raise CommandError(f"--dpi must be > 0, got {args.dpi}")
    if args.resolution < 2:
        raise CommandError(f"--resolution must be >= 2, got {args.resolution}")
    for t in args.theta_i:
        if not 0.0 <= t < 90.0:
            raise CommandError(f"--theta-i {t:g} is outside [0, 90) degrees")

    from ..results import bsdf_plots

    model, kinds = make_model(args)
    if args.plane:
        fig = bsdf_plots.principal_plane(model, args.theta_i, kinds, side=args.side, log=args.log)
    else:
        fig = bsdf_plots.polar_grid(model, args.theta_i, kinds, side=args.side, log=args.log,
                                    n_theta=args.resolution, n_phi=2 * args.resolution)
    try:
        fig.savefig(out, dpi=args.dpi)
    except (OSError, ValueError) as exc:
        raise CommandError(f"cannot write {args.output}: {exc}") from exc
    what = "principal-plane plot" if args.plane else "polar plot"
    print(f"wrote {what} of {model!r} to {out}")
    return 0
