"""``canopyrt fit``: fit a leaf BSDF model to goniometer measurements, wavelength by wavelength.

    canopyrt fit measurements.csv -o params.nc                       # 450-2300 nm ... all measured
    canopyrt fit oak.csv -o oak.nc --wavelengths 450:2300 --smooth-nm 10 --remove-outliers
    canopyrt fit refl.nc -o refl_params.nc --model brdf --wavelengths 550,670,850
    canopyrt fit oak.csv -o oak.nc --init n=1.4 alpha=0.5 --bounds n=1:2 --workers 2

Reads the measurements (CSV or NetCDF, layout in :mod:`canopyrt.fit.measurements`), fits the
dual-microfacet BTDF (``bctf`` data) or the Lambertian + GGX BRDF (``bcrf`` data) at every selected
wavelength (:func:`canopyrt.fit.fit_btdf` / :func:`canopyrt.fit.fit_brdf`), writes the parameter
spectra as NetCDF (the fit result dataset; its ``command`` attribute holds the command line) and,
unless ``--no-report``, a report next to it (:func:`canopyrt.fit.report.fit_report`: NRMSE and
parameter figures like Roth et al. 2021, Figs. 11-12, and ``<stem>.md`` with Tables III-IV style
summaries). Prints a short summary at the end.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import warnings

from . import CommandError

PARAMETERS = {"btdf": ("kL", "n", "alpha", "alpha2", "beta"), "brdf": ("kd", "ks", "n", "alpha"),
              "brdf-aniso": ("kd", "ks", "n", "alpha", "alpha_y"),
              "brdf-ext": ("kd", "ks", "n", "alpha", "sigma", "alpha_b", "w_b", "masking"),
              "brdf-aniso-ext": ("kd", "ks", "n", "alpha", "alpha_y", "sigma", "alpha_b", "w_b", "masking")}
"""Fitted parameters per model (the names of the fit result's variables); ``brdf-aniso`` is the
BRDF with ``--anisotropic``, ``-ext`` the BRDF with ``--extended``."""

MODEL_OF_QUANTITY = {"bctf": "btdf", "bcrf": "brdf"}
"""The model fitted by default to each measured quantity."""

SAMPLE_LIST_LIMIT = 12


# ----------------------------------------------------------------------------------- parsing

class WavelengthSpec:
    """A parsed ``--wavelengths`` value: a range ``lo:hi`` (every measured wavelength in it), a
    grid ``lo:hi:step`` (``lo, lo + step, ... <= hi``) or an explicit list ``a,b,c`` (nm).
    :meth:`select` maps it onto the measured wavelengths."""

    def __init__(self, text, lo=None, hi=None, step=None, values=None):
        self.text, self.lo, self.hi, self.step, self.values = text, lo, hi, step, values

    @property
    def kind(self):
        return "list" if self.values is not None else ("grid" if self.step is not None else "range")

    def targets(self):
        """The requested wavelengths (nm) of a grid or list (None for a range)."""
        import numpy as np

        if self.values is not None:
            return np.asarray(self.values, dtype=np.float64)
        if self.step is not None:
            n = int(math.floor((self.hi - self.lo) / self.step + 1e-9)) + 1
            return self.lo + self.step * np.arange(n)
        return None

    def select(self, measured, tolerance=0.5):
        """The measured wavelengths (nm, ascending, unique) this spec picks from ``measured``.

        Range: all measured wavelengths in ``[lo, hi]``. Grid: for each grid point, the nearest
        measured wavelength within ``step / 2`` (grid points without one are skipped). List: for
        each value the nearest measured wavelength within ``tolerance`` nm, else a
        :class:`~canopyrt.commands.CommandError` naming the nearest one. Raises a
        ``CommandError`` if nothing is selected."""
        import numpy as np

        wl = np.asarray(measured, dtype=np.float64)
        if wl.size == 0:
            raise CommandError("the measurements hold no wavelength")
        span = f"{wl.min():g}-{wl.max():g} nm"
        if self.kind == "range":
            out = wl[(wl >= self.lo) & (wl <= self.hi)]
        else:
            tol = self.step / 2.0 if self.kind == "grid" else tolerance
            picked = []
            for t in self.targets():
                k = int(np.argmin(np.abs(wl - t)))
                if abs(wl[k] - t) <= tol + 1e-9:
                    picked.append(wl[k])
                elif self.kind == "list":
                    raise CommandError(f"--wavelengths {self.text}: {t:g} nm was not measured (the "
                                       f"nearest measured wavelength is {wl[k]:g} nm; the data cover "
                                       f"{span})")
            out = np.unique(np.asarray(picked, dtype=np.float64))
        if out.size == 0:
            raise CommandError(f"--wavelengths {self.text} selects no measured wavelength: the "
                               f"measurements cover {span}")
        return out


def parse_wavelengths(text):
    """Parse a ``--wavelengths`` value (nm): ``"lo:hi"``, ``"lo:hi:step"`` or ``"a,b,c"`` (a
    single number is a one-element list). Raises ``CommandError`` with what to change."""
    s = str(text).strip()
    usage = "use lo:hi (e.g. 450:2300), lo:hi:step (e.g. 450:2300:10) or a list (e.g. 550,670,850), in nm"
    if not s:
        raise CommandError(f"--wavelengths is empty: {usage}")
    try:
        if ":" in s:
            parts = [p.strip() for p in s.split(":")]
            if len(parts) not in (2, 3) or not all(parts):
                raise ValueError
            nums = [float(p) for p in parts]
            if not all(math.isfinite(x) for x in nums):
                raise ValueError
        else:
            parts = [p.strip() for p in s.split(",")]
            if not all(parts):
                raise ValueError
            nums = [float(p) for p in parts]
            if not all(math.isfinite(x) for x in nums):
                raise ValueError
    except ValueError:
        raise CommandError(f"--wavelengths {s!r} is not understood: {usage}") from None
    if ":" not in s:
        if any(x <= 0 for x in nums):
            raise CommandError(f"--wavelengths {s}: wavelengths must be > 0 nm")
        return WavelengthSpec(s, values=sorted(set(nums)))
    lo, hi = nums[0], nums[1]
    if not 0 < lo <= hi:
        raise CommandError(f"--wavelengths {s}: need 0 < lo <= hi (nm), got lo = {lo:g}, hi = {hi:g}")
    step = None
    if len(nums) == 3:
        step = nums[2]
        if not step > 0:
            raise CommandError(f"--wavelengths {s}: the step must be > 0 nm, got {step:g}")
    return WavelengthSpec(s, lo=lo, hi=hi, step=step)


def _canonical(name, model, option, item):
    names = PARAMETERS[model]
    for p in names:
        if name == p:
            return p
    for p in names:
        if name.lower() == p.lower():
            return p
    raise CommandError(f"{option} {item}: the {model} model has no parameter {name!r}; its parameters "
                       f"are {', '.join(names)}")


def _number(text, option, item):
    try:
        x = float(text)
    except ValueError:
        raise CommandError(f"{option} {item}: {text.strip()!r} is not a number") from None
    if not math.isfinite(x):
        raise CommandError(f"{option} {item}: the value must be finite, got {text.strip()!r}")
    return x


def _items(values):
    """Flatten ``action="append", nargs="+"`` lists."""
    out = []
    for v in values or ():
        out.extend([v] if isinstance(v, str) else list(v))
    return out


def parse_init(items, model, option="--init"):
    """``["n=1.4", "alpha=0.5"]`` -> ``{"n": 1.4, "alpha": 0.5}`` for ``model`` (``"btdf"`` or
    ``"brdf"``); names are matched ignoring case. Raises ``CommandError`` naming the bad item
    and ``option`` (``--init`` or ``--fix``)."""
    out = {}
    for item in _items(items):
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise CommandError(f"{option} {item}: expected NAME=VALUE, e.g. {option} n=1.4")
        p = _canonical(name.strip(), model, option, item)
        out[p] = _number(value, option, item)
    return out


def parse_bounds(items, model):
    """``["n=1:2"]`` -> ``{"n": (1.0, 2.0)}`` for ``model``; ``lo < hi`` required. Raises
    ``CommandError`` naming the bad item."""
    out = {}
    for item in _items(items):
        name, sep, value = item.partition("=")
        lo_hi = value.split(":")
        if not sep or not name.strip() or len(lo_hi) != 2 or not all(x.strip() for x in lo_hi):
            raise CommandError(f"--bounds {item}: expected NAME=LO:HI, e.g. --bounds n=1:2.5")
        p = _canonical(name.strip(), model, "--bounds", item)
        lo, hi = (_number(x, "--bounds", item) for x in lo_hi)
        if not lo < hi:
            raise CommandError(f"--bounds {item}: the lower bound must be below the upper one")
        out[p] = (lo, hi)
    return out


def add_parser(subparsers):
    """Add ``fit`` to the top-level sub-parser action."""
    p = subparsers.add_parser(
        "fit", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        help="fit a leaf BTDF/BRDF to goniometer measurements",
        description="Fit the dual-microfacet BTDF (transmission, bctf) or the Lambertian + GGX BRDF "
                    "(reflection, bcrf) to goniometer measurements, one Levenberg-Marquardt fit per "
                    "wavelength over all source and view angles (Roth et al. 2021, eq. 31). Writes the "
                    "parameter spectra as NetCDF and a report (figures + markdown) next to them.")
    p.add_argument("measurements", metavar="MEASUREMENTS",
                   help="measurement file: CSV (columns sample, theta_i, theta_o, phi_o, wavelength, "
                        "bctf or bcrf) or NetCDF (.nc)")
    p.add_argument("-o", "--output", default="params.nc", help="NetCDF file to write the fit result to")
    p.add_argument("--wavelengths", default=None, metavar="SPEC",
                   help="wavelengths to fit, nm: lo:hi (every measured one in the range), lo:hi:step, "
                        "or a list a,b,c (default: all measured)")
    p.add_argument("--model", choices=("btdf", "brdf"), default=None,
                   help="model to fit (default: btdf for bctf data, brdf for bcrf data)")
    p.add_argument("--sample", default=None, metavar="NAME",
                   help="fit only this sample (default: every sample, each on its own)")
    g = p.add_argument_group("fit options")
    g.add_argument("--smooth-nm", dest="smooth_nm", type=float, default=0.0, metavar="NM",
                   help="moving-average window over wavelength applied to the data first (the paper "
                        "used 10); 0 = none")
    g.add_argument("--remove-outliers", dest="remove_outliers", action="store_true",
                   help="drop IQR outliers among the views at each wavelength before fitting")
    g.add_argument("--no-stability", dest="stability", action="store_false",
                   help="turn off the multi-regression stability restarts")
    g.add_argument("--stability-threshold", dest="stability_threshold", type=float, default=0.1,
                   metavar="DN", help="restart a fit whose n differs by more than this from the "
                                      "previous wavelength's")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="parallel worker processes/threads (default: the fit's own choice)")
    g.add_argument("--init", action="append", nargs="+", default=None, metavar="NAME=VALUE",
                   help="initial value of a parameter (default: Table II of the paper), e.g. n=1.4")
    g.add_argument("--bounds", action="append", nargs="+", default=None, metavar="NAME=LO:HI",
                   help="bounds of a parameter (default: Table II of the paper), e.g. n=1:2.5")
    g.add_argument("--fix", action="append", nargs="+", default=None, metavar="NAME=VALUE",
                   help="hold a parameter at a value at every wavelength instead of fitting it, e.g. "
                        "n=1.5 (what the views cannot identify: see the report's identifiability)")
    g.add_argument("--free", nargs="+", default=None, metavar="NAME",
                   help="fit a parameter the model holds by default (the BRDF holds ks at 1: its lobe's "
                        "size is set by n), e.g. --free ks")
    g.add_argument("--tie", default=None, metavar="NAME[,NAME]",
                   help="give a parameter one value for every wavelength, the one that fits the whole "
                        "spectrum best (a profile fit), e.g. n; several, comma-separated, are found jointly")
    g.add_argument("--tie-by", dest="tie_by", choices=("sample", "species", "all"), default="sample",
                   help="with --tie: one value per sample, per species (a species column) or for all")
    g.add_argument("--tie-smooth-nm", dest="tie_smooth_nm", type=float, default=None, metavar="NM",
                   help="with --tie: a smooth spectrum instead of one value, the free fit averaged over NM nm")
    g.add_argument("--tilt", action="store_true",
                   help="fit each sample's tilt too (the leaf leaning from the goniometer's axis, one "
                        "value for all wavelengths); the parameters are then in the leaf's own frame")
    g.add_argument("--fold", action="store_true",
                   help="BRDF: fit each sample's fold too (its two halves leaning apart across the midrib, "
                        "one value for all wavelengths, after the tilt); the parameters are then either half's")
    g.add_argument("--anisotropic", action="store_true",
                   help="BRDF: fit the anisotropic lobe, roughness alpha along the principal plane and "
                        "alpha_y across it (curved or folded leaves; the leaf's axis in the principal plane)")
    g.add_argument("--extended", action="store_true",
                   help="BRDF: add Oren-Nayar's roughness sigma of the diffuse base and a second lobe "
                        "(alpha_b, its share w_b), held at 0 / none unless freed or tied: e.g. --tie sigma")
    g.add_argument("--exclude-near-source", dest="exclude_near_source", type=float, default=0.0, metavar="DEG",
                   help="leave out the reflectance views within DEG degrees of the source's direction, where "
                        "the goniometer shades the spot it measures (e.g. 15; default 0: keep every view)")
    r = p.add_argument_group("output")
    r.add_argument("--report-dir", dest="report_dir", default=None, metavar="DIR",
                   help="folder for the report (default: the output's folder)")
    r.add_argument("--no-report", dest="report", action="store_false", help="write no report")
    r.add_argument("--report-figures", dest="report_figures", choices=("auto", "all", "summary"), default="auto",
                   help="two figures per sample (all), one figure of all samples (summary), or summary "
                        "above 12 samples (auto)")
    r.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    r.add_argument("--force", action="store_true",
                   help="replace an existing -o file that is not a canopyrt fit result")
    p.set_defaults(_run=run, _prog="canopyrt fit")


def command_line(args):
    """The ``canopyrt fit ...`` command line equivalent to the parsed ``args`` (a string)."""
    argv = ["canopyrt", "fit", str(args.measurements), "-o", str(args.output)]
    if args.wavelengths is not None:
        argv += ["--wavelengths", str(args.wavelengths)]
    if args.model is not None:
        argv += ["--model", args.model]
    if args.sample is not None:
        argv += ["--sample", str(args.sample)]
    if args.smooth_nm:
        argv += ["--smooth-nm", f"{args.smooth_nm:g}"]
    if args.remove_outliers:
        argv.append("--remove-outliers")
    if not args.stability:
        argv.append("--no-stability")
    if args.stability_threshold != 0.1:
        argv += ["--stability-threshold", f"{args.stability_threshold:g}"]
    if args.workers is not None:
        argv += ["--workers", str(args.workers)]
    if args.init:
        argv += ["--init", *_items(args.init)]
    if args.bounds:
        argv += ["--bounds", *_items(args.bounds)]
    if getattr(args, "fix", None):
        argv += ["--fix", *_items(args.fix)]
    if getattr(args, "free", None):
        argv += ["--free", *args.free]
    if getattr(args, "tie", None):
        argv += ["--tie", args.tie] + (["--tie-by", args.tie_by] if args.tie_by != "sample" else [])
        if getattr(args, "tie_smooth_nm", None) is not None:
            argv += ["--tie-smooth-nm", f"{args.tie_smooth_nm:g}"]
    if getattr(args, "tilt", False):
        argv.append("--tilt")
    if getattr(args, "fold", False):
        argv.append("--fold")
    if getattr(args, "anisotropic", False):
        argv.append("--anisotropic")
    if getattr(args, "extended", False):
        argv.append("--extended")
    if getattr(args, "exclude_near_source", 0.0):
        argv += ["--exclude-near-source", f"{args.exclude_near_source:g}"]
    if args.report_dir is not None:
        argv += ["--report-dir", str(args.report_dir)]
    if not args.report:
        argv.append("--no-report")
    if getattr(args, "report_figures", "auto") != "auto":
        argv += ["--report-figures", args.report_figures]
    if args.quiet:
        argv.append("--quiet")
    return shlex.join(argv)


# ----------------------------------------------------------------------------------- plumbing
# Looked up at run time so that tests can replace them (monkeypatch) and `canopyrt --help` stays fast.

def _read_measurements(path):
    from ..fit.measurements import read_measurements

    return read_measurements(path)


def _fit_function(model):
    """The fit function of ``model``: ``fit_btdf`` or ``fit_brdf``."""
    try:
        if model == "btdf":
            from ..fit.btdf import fit_btdf as fn
        else:
            from ..fit.brdf import fit_brdf as fn
    except ImportError as exc:  # pragma: no cover - only while the fit engine is missing
        raise CommandError(f"the {model} fit is not available in this installation ({exc})") from exc
    return fn


def _warning_printer(prog):
    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        print(f"{prog}: warning: {text}", file=sys.stderr)
    return show


def _check_options(args):
    from ..results.output import netcdf_attrs, prepare_output

    if not os.path.exists(args.measurements):
        raise CommandError(f"measurement file {args.measurements} does not exist")
    if os.path.isdir(args.measurements):
        raise CommandError(f"{args.measurements} is a folder: give a .csv or .nc measurement file")

    def replaceable(path):
        a = netcdf_attrs(path)
        ours = a is not None and "canopyrt_version" in a and "parameters" in a and "model" in a
        return None if ours else "is not a canopyrt fit result"
    out = prepare_output(args.output, "-o", replaceable=replaceable, force=args.force,
                         inputs={os.path.realpath(args.measurements): "the measurement file"})
    if not (math.isfinite(args.smooth_nm) and args.smooth_nm >= 0):
        raise CommandError(f"--smooth-nm must be >= 0 nm (0 = no smoothing), got {args.smooth_nm:g}")
    if not (math.isfinite(args.stability_threshold) and args.stability_threshold > 0):
        raise CommandError(f"--stability-threshold must be > 0, got {args.stability_threshold:g} "
                           f"(use --no-stability to turn the restarts off)")
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers must be >= 1, got {args.workers}")
    return out


SCALED_MEDIAN = 20.0
"""A median measured value above this is not a reflectance factor (leaf BCRF and BCTF are
mostly 0.01-1; specular peaks reach a few tens, but not the median of a whole data set)."""


def _check_fittable(meas, quantity, model, wl, source, k=None) -> None:
    """Refuse, before fitting, data no wavelength of which can be fitted: too few views per
    sample for the ``k`` parameters fitted (default: all the model's), no positive value, or
    values that are not reflectance factors (e.g. scaled by 1e6)."""
    import numpy as np

    k = len(PARAMETERS[model]) if k is None else int(k)
    samples = np.asarray(meas["sample"].values).astype(str)
    v = np.asarray(meas[quantity].sel(wavelength=wl).values, dtype=np.float64) if len(wl) else np.empty((0, 0))
    finite = np.isfinite(v)
    per_sample = {s: int(finite[samples == s].sum(axis=0).max(initial=0)) for s in np.unique(samples)}
    best = max(per_sample.values(), default=0)
    if best <= k:
        raise CommandError(f"{source}: at most {best} view(s) per wavelength in any sample, but the {model} "
                           f"model fits {k} parameters: a fit needs more views than parameters (measure "
                           "more view and source angles, or combine samples under one name)")
    positive = v[finite & (v > 0)]
    if positive.size == 0:
        raise CommandError(f"{source}: no {quantity} value is above 0 at the fitted wavelengths: nothing "
                           "to fit (check the value column and the wavelength selection)")
    median = float(np.median(v[finite]))
    if median > SCALED_MEDIAN:
        raise CommandError(f"{source}: the median {quantity} is {median:.4g}, which is not a reflectance "
                           "factor (leaf values are mostly 0.01-1): give pi x BSDF, e.g. undo a scaling "
                           "(x 1e6, or percent x 100)")


def _check_fitted(result, model, source) -> None:
    """Refuse a result in which no wavelength was fitted (all parameters NaN)."""
    import numpy as np

    nw = result.sizes["wavelength"]
    values = np.stack([np.asarray(result[p].transpose("wavelength", ...).values, dtype=np.float64).reshape(nw, -1)
                       for p in PARAMETERS[model]], axis=-1)
    ok = np.isfinite(values).all(axis=-1).any(axis=-1)
    if not ok.any():
        raise CommandError(f"{source}: no wavelength could be fitted (every fit ended without finite "
                           "parameters); nothing was written. Check that the views cover several source "
                           "and view angles and that the values are reflectance factors")


def _select_sample(meas, name):
    import numpy as np

    samples = [str(s) for s in np.asarray(meas["sample"].values)]
    present = sorted(set(samples))
    if name not in present:
        shown = ", ".join(present[:SAMPLE_LIST_LIMIT]) + (" ..." if len(present) > SAMPLE_LIST_LIMIT else "")
        raise CommandError(f"--sample {name}: no such sample in the measurements; they hold {shown}")
    keep = np.flatnonzero(np.asarray(samples) == name)
    return meas.isel(view=keep)


def _defaults(model):
    """``(init, bounds)``: the fit's default initial values and bounds (Table II), or empty dicts
    if the fit module does not publish them."""
    from ..fit.engine import SPECS

    spec = SPECS[model]
    return dict(spec.init), {p: (spec.lower[p], spec.upper[p]) for p in spec.params}


def check_start(model, init, bounds, fixed=None):
    """Check that every parameter's initial value (``--init`` or the default) and fixed value
    (``--fix``) lies inside its bounds (``--bounds`` or the default), and that one parameter at
    least is left to fit; a ``CommandError`` says which option to change."""
    d_init, d_bounds = _defaults(model)
    fixed = fixed or {}
    if fixed and len(fixed) == len(PARAMETERS[model]):
        raise CommandError(f"--fix holds every parameter of the {model} model: leave at least one to fit")
    for p, x in fixed.items():
        lo, hi = (float(v) for v in bounds.get(p, d_bounds.get(p)))
        if not lo <= x <= hi:
            where = f"--bounds {p}={lo:g}:{hi:g}" if p in bounds else f"the default bounds {lo:g}..{hi:g} of {p}"
            raise CommandError(f"--fix {p}={x:g} lies outside {where}: fix it inside, or give --bounds {p}=LO:HI")
    init = {**init, **fixed}
    for p in PARAMETERS[model]:
        x = init.get(p, d_init.get(p))
        lo_hi = bounds.get(p, d_bounds.get(p))
        if x is None or lo_hi is None:
            continue
        lo, hi = (float(v) for v in lo_hi)
        if lo <= x <= hi:
            continue
        start = f"--init {p}={x:g}" if p in init else f"the default initial value {p} = {x:g}"
        where = f"--bounds {p}={lo:g}:{hi:g}" if p in bounds else f"the default bounds {lo:g}..{hi:g} of {p}"
        fix = (f"give --init {p}=VALUE inside them" if p not in init else
               f"change --init {p} or give --bounds {p}=LO:HI" if p not in bounds else
               f"change --init {p} or --bounds {p}")
        raise CommandError(f"{start} lies outside {where}: {fix}")


def _fit_kwargs(wavelengths, args, init, bounds, fixed=None):
    """Keyword arguments for the fit function from the options."""
    kw = {"wavelengths": wavelengths, "smooth_nm": args.smooth_nm,
          "remove_outliers": bool(args.remove_outliers),
          "stability": bool(args.stability), "stability_threshold": args.stability_threshold,
          "progress": not args.quiet}
    if args.sample is not None:
        kw["sample"] = args.sample
    if args.workers is not None:
        kw["workers"] = args.workers
    if init:
        kw["init"] = init
    if bounds:
        kw["bounds"] = bounds
    if fixed:
        kw["fixed"] = fixed
    if getattr(args, "tie", None):
        names = args.tie.split(",")
        kw["tie"], kw["tie_by"] = (names[0] if len(names) == 1 else tuple(names)), args.tie_by
        if getattr(args, "tie_smooth_nm", None) is not None:
            kw["tie_smooth_nm"] = args.tie_smooth_nm
    if getattr(args, "tilt", False):
        kw["tilt"] = True
    if getattr(args, "fold", False):
        kw["fold"] = True
    if getattr(args, "exclude_near_source", 0.0):
        kw["exclude_near_source"] = args.exclude_near_source
    if getattr(args, "anisotropic", False):
        kw["anisotropic"] = True
    if getattr(args, "extended", False):
        kw["extended"] = True
    if getattr(args, "free", None):
        kw["free"] = tuple(args.free)
    return kw


def _netcdf_ready(ds):
    """A copy of ``ds`` whose attributes NetCDF can store (bools as 0/1, None as "", lists as
    comma lists); boolean variables are left to xarray, which stores them as int8 and reads them
    back as bool."""
    import numpy as np

    ds = ds.copy()

    def clean(attrs):
        for k, v in list(attrs.items()):
            if isinstance(v, (bool, np.bool_)):
                attrs[k] = int(v)
            elif v is None:
                attrs[k] = ""
            elif isinstance(v, (list, tuple)):
                attrs[k] = ",".join(str(x) for x in v)
            elif isinstance(v, dict):
                attrs[k] = str(v)

    clean(ds.attrs)
    for name in ds.variables:
        clean(ds[name].attrs)
    return ds


def _summary(result, wl, model, paths, out):
    from ..fit.report import flag_share, mean_nrmse, per_sample, success_share

    lines = []
    rng = f"{wl.min():g}-{wl.max():g} nm" if wl.size > 1 else f"{wl[0]:g} nm"
    for name, res in per_sample(result):
        who = f"sample {name}: " if name is not None else ""
        m = mean_nrmse(res)
        mtxt = f"mean NRMSE 450-2300 nm {m:.4g}" if math.isfinite(m) else "no wavelength in 450-2300 nm"
        flags = (f" (converged {100 * flag_share(res, 'success'):.1f} %, a parameter at a bound "
                 f"{100 * flag_share(res, 'at_bound'):.1f} %)" if "at_bound" in res else "")
        lines.append(f"{who}fitted {res.sizes['wavelength']} wavelengths ({rng}) with the {model} model, "
                     f"{100 * success_share(res):.1f} % successful{flags}, {mtxt}")
    lines.append(f"wrote {out}")
    if paths:
        lines.append("report: " + ", ".join(str(p) for p in paths.values()))
    return lines


def run(args) -> int:
    """``canopyrt fit``: read, fit, write the NetCDF result and the report, print a summary."""
    import numpy as np

    from ..results.output import write_netcdf_atomic

    out = _check_options(args)
    spec = parse_wavelengths(args.wavelengths) if args.wavelengths is not None else None

    prog = getattr(args, "_prog", "canopyrt fit")
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _warning_printer(prog)
        try:
            meas = _read_measurements(args.measurements)
        except (OSError, KeyError, TypeError) as exc:
            raise CommandError(f"cannot read {args.measurements}: {exc}") from exc
        except ValueError as exc:
            where = "" if os.path.basename(args.measurements) in str(exc) else f"{args.measurements}: "
            raise CommandError(f"{where}{exc}") from exc

        quantity = str(meas.attrs.get("quantity", "bctf" if "bctf" in meas else "bcrf"))
        model = args.model or MODEL_OF_QUANTITY.get(quantity)
        if model is None:
            raise CommandError(f"{args.measurements}: unknown quantity {quantity!r}; give --model")
        if MODEL_OF_QUANTITY.get(quantity, model) != model:
            want = MODEL_OF_QUANTITY[quantity]
            what = "transmission (bctf)" if quantity == "bctf" else "reflection (bcrf)"
            raise CommandError(f"--model {model} does not fit {what} measurements: use --model {want} "
                               f"(or leave --model out)")
        if getattr(args, "anisotropic", False):
            if model != "brdf":
                raise CommandError("--anisotropic is a reflection lobe's option: it applies to reflectance "
                                   "(bcrf) data and --model brdf")
            model = "brdf-aniso"
        if getattr(args, "fold", False) and not model.startswith("brdf"):
            raise CommandError("--fold fits a folded sample's reflectance (two halves seen at once): it "
                               "applies to reflectance (bcrf) data and --model brdf")
        if getattr(args, "extended", False):
            if not model.startswith("brdf"):
                raise CommandError("--extended is a reflection model's option: it applies to reflectance "
                                   "(bcrf) data and --model brdf")
            model += "-ext"
        init = parse_init(args.init, model)
        bounds = parse_bounds(args.bounds, model)
        fixed = parse_init(getattr(args, "fix", None), model, "--fix")
        check_start(model, init, bounds, fixed)
        if getattr(args, "free", None):
            args.free = [_canonical(k.strip(), model, "--free", k) for k in args.free]
            both = [k for k in args.free if k in fixed]
            if both:
                raise CommandError(f"--free {both[0]} and --fix {both[0]}=...: a parameter is freed or fixed, not both")
        near = getattr(args, "exclude_near_source", 0.0)
        if near and model == "btdf":
            raise CommandError(f"--exclude-near-source {near:g}: a transmittance view is never near the source "
                               "(the detector is behind the leaf); it applies to reflectance (--model brdf)")
        if near and not (math.isfinite(near) and 0 < near < 90):
            raise CommandError(f"--exclude-near-source {near:g}: give an angle between 0 and 90 degrees")
        if getattr(args, "tie_smooth_nm", None) is not None and not getattr(args, "tie", None):
            raise CommandError("--tie-smooth-nm needs --tie NAME: the parameter whose spectrum to smooth")
        if getattr(args, "tie", None):
            names = [_canonical(k.strip(), model, "--tie", k) for k in args.tie.split(",") if k.strip()]
            for k in names:
                if k in fixed:
                    raise CommandError(f"--tie {k} and --fix {k}=...: a parameter is tied or fixed, not both")
            if len(set(names)) != len(names):
                raise CommandError(f"--tie {args.tie}: name each parameter once")
            args.tie = ",".join(names)
            smooth = getattr(args, "tie_smooth_nm", None)
            if smooth is not None and len(names) > 1:
                raise CommandError(f"--tie-smooth-nm smooths one parameter's spectrum, not {args.tie}: tie one")
            if smooth is not None and (not math.isfinite(smooth) or smooth <= 0 or args.tie_by != "sample"):
                raise CommandError(f"--tie-smooth-nm {smooth:g}: give a width > 0 nm, with --tie-by sample "
                                   "(each sample's own spectrum is smoothed)")
            if args.tie_by == "species" and "species" not in meas.coords:
                raise CommandError(f"--tie-by species: {args.measurements} has no species column (one per sample)")

        if args.sample is not None:
            meas = _select_sample(meas, args.sample)
        measured = np.asarray(meas["wavelength"].values, dtype=np.float64)
        wl = spec.select(measured) if spec is not None else measured

        _check_fittable(meas, quantity, model, wl, args.measurements, len(PARAMETERS[model]) - len(fixed))
        fn = _fit_function(model)
        kwargs = _fit_kwargs(wl, args, init, bounds, fixed)
        result = fn(meas, **kwargs)
        _check_fitted(result, model, args.measurements)

    command = command_line(args)
    result = result.assign_attrs(command=command)
    try:
        write_netcdf_atomic(_netcdf_ready(result), out)
    except (OSError, ValueError, TypeError) as exc:
        raise CommandError(f"cannot write {args.output}: {exc}") from exc

    paths = {}
    if args.report:
        report_dir = args.report_dir if args.report_dir is not None else os.path.dirname(out)
        stem = os.path.splitext(os.path.basename(out))[0]
        from ..fit.report import fit_report

        try:
            paths = fit_report(result, meas, out_dir=report_dir, stem=stem, command=command,
                               figures=getattr(args, "report_figures", "auto"))
        except OSError as exc:
            raise CommandError(f"cannot write the report to {report_dir}: {exc}") from exc
    if not args.quiet:
        fitted = np.asarray(result["wavelength"].values, dtype=np.float64)
        for line in _summary(result, fitted, model, paths, out):
            print(line)
    return 0
