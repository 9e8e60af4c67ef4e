"""Which fitted parameters the measured views can tell apart.

Invariant: a verdict comes from the fit result alone, wavelength by wavelength: from the
correlation matrix of the converged fits (lmfit's covariance at the optimum) and from where the
fitted parameters lie against their bounds. Two parameters the views cannot separate have a
correlation near +-1 (changing one can be undone by the other, e.g. a BRDF's ``ks`` and ``n``
when each leaf was lit from one source zenith: both scale the specular lobe, ``n`` only through
the Fresnel factor's angular shape, which one source angle barely samples); a parameter the data
would put beyond its bounds sits on a bound. Either is reported when it holds at a share of at
least :data:`SHARE` of the fitted wavelengths, and named with what to do (``--fix``, wider
bounds). Fixed parameters are not judged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .engine import PIN_RTOL

CORRELATION = 0.95
"""``|r|`` at or above which two parameters count as inseparable at a wavelength."""
SHARE = 0.5
"""Share of the fitted wavelengths at which a finding must hold to be reported."""


class IdentifiabilityWarning(UserWarning):
    """The measured views cannot identify a fitted parameter (see :func:`identifiability`)."""


@dataclass(frozen=True)
class Finding:
    """One verdict: ``kind`` ``"correlated"`` (``params`` a pair; ``value`` the median ``|r|``
    where it is at least the threshold)
    or ``"at_bound"`` (``params`` one name; ``value`` the bound it sits on most); ``share`` the
    fraction of the fitted wavelengths at which it holds."""

    kind: str
    params: tuple
    share: float
    value: float

    def message(self, sample=None) -> str:
        who = f"sample {sample}: " if sample is not None else ""
        pct = f"{100 * self.share:.0f} % of the wavelengths"
        if self.kind == "correlated":
            a, b = self.params
            return (f"{who}the views cannot separate {a} from {b} (|correlation| >= {CORRELATION:g} at {pct}, "
                    f"median {self.value:.3f}): fix one of them (e.g. --fix {b}=VALUE, fixed={{'{b}': VALUE}}) "
                    "or measure more source zeniths")
        (a,) = self.params
        return (f"{who}{a} lies on its bound {self.value:g} at {pct}: the data would put it beyond; "
                f"fix it (--fix {a}=VALUE) or widen its bounds if the value beyond is physical")


def identifiability(result, correlation: float = CORRELATION, share: float = SHARE) -> list:
    """The :class:`Finding` s of a one-sample fit result (``correlation`` over ``param``,
    ``param2``; the parameters with their ``lower_``/``upper_``/``fixed_`` attributes), most
    widespread first. A result with a ``sample`` dimension: ``{sample: [Finding, ...]}``."""
    if "sample" in result.dims:
        return {str(s): identifiability(result.sel(sample=s), correlation, share)
                for s in np.asarray(result["sample"].values)}
    names = [str(p) for p in np.asarray(result["param"].values)]
    free = [p for p in names if f"fixed_{p}" not in result.attrs]
    fitted = np.isfinite(np.stack([np.asarray(result[p].values, dtype=np.float64) for p in names])).all(axis=0)
    n = int(fitted.sum())
    if n == 0:
        return []
    out = []
    conv = fitted & (np.asarray(result["success"].values).astype(bool) if "success" in result else True)
    corr = np.asarray(result["correlation"].transpose("wavelength", "param", "param2").values, dtype=np.float64)
    for i, a in enumerate(names):
        for j in range(i + 1, len(names)):
            b = names[j]
            if a not in free or b not in free:
                continue
            r = corr[conv, i, j]
            r = r[np.isfinite(r)]
            hits = np.abs(r) >= correlation
            if r.size and hits.sum() / n >= share:
                out.append(Finding("correlated", (a, b), float(hits.sum() / n), float(np.median(np.abs(r[hits])))))
    for p in free:
        lo, hi = float(result.attrs[f"lower_{p}"]), float(result.attrs[f"upper_{p}"])
        v = np.asarray(result[p].values, dtype=np.float64)[fitted]
        tol = PIN_RTOL * (hi - lo)
        at_lo, at_hi = np.abs(v - lo) < tol, np.abs(hi - v) < tol
        for mask, bound in ((at_lo, lo), (at_hi, hi)):
            if mask.sum() / n >= share:
                out.append(Finding("at_bound", (p,), float(mask.sum() / n), bound))
    return sorted(out, key=lambda f: -f.share)
