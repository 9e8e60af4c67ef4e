"""Where a scene lies on the Earth: its coordinate reference system and the plot origin in it.

Invariant: a scene's own frame is x east, y north, z up, in metres, with the ground at z = 0
and the plot's corner at the origin. A projected CRS maps it to the world by a shift alone:
world = ``origin + (x, y, z)``. That holds only for a CRS whose axes are metres (a UTM zone, a
national grid in metres, optionally with a vertical datum in metres); a geographic CRS (degrees)
or one in feet would turn metres into the wrong unit, so both are refused here rather than
written into a LAS file that every reader would misplace.

``crs`` is what the user wrote: an authority code (``"EPSG:32633"``, ``"EPSG:32633+5773"``) or
OGC WKT. Turning a code into WKT needs pyproj (the ``lidar`` extra), which carries the EPSG
database with it, so no network is needed. WKT given as text is used as written when pyproj is
missing.
"""

from __future__ import annotations

import re

LOCAL_WKT = ('LOCAL_CS["canopyrt scene frame (metres; x east, y north, z up from the ground)",'
             'LOCAL_DATUM["canopyrt plot origin",0],UNIT["metre",1],'
             'AXIS["X",EAST],AXIS["Y",NORTH],AXIS["Z",UP]]')
"""The coordinate system of a scene without a ``crs``: its own frame (OGC WKT 1)."""

_CODE = re.compile(r"^[A-Za-z]+:\d+(\+\d+)?$")
_WKT_KEYWORDS = ("PROJCS", "PROJCRS", "PROJECTEDCRS", "COMPD_CS", "COMPOUNDCRS", "LOCAL_CS",
                 "ENGCRS", "ENGINEERINGCRS", "GEOGCS", "GEOGCRS", "GEOGRAPHICCRS", "BOUNDCRS")
_METRE = ("metre", "meter", "m")


def _pyproj():
    try:
        import pyproj
    except ImportError:
        return None
    return pyproj


def check_crs(text: str) -> str:
    """``text`` if it names a CRS whose horizontal axes are metres; a ``ValueError`` saying
    what to change otherwise. Without pyproj only the form is checked (a code or WKT)."""
    t = text.strip()
    is_code = bool(_CODE.match(t))
    if not is_code and not t.upper().startswith(_WKT_KEYWORDS):
        raise ValueError(f"{text!r} is neither an authority code such as \"EPSG:32633\" nor OGC WKT")
    pyproj = _pyproj()
    if pyproj is None:
        return t
    try:
        crs = pyproj.CRS.from_user_input(t)
    except pyproj.exceptions.CRSError as err:
        raise ValueError(f"{text!r} is not a coordinate system pyproj knows: {err}") from None
    units = [a.unit_name.lower() for a in crs.axis_info]
    if crs.is_geographic or not units or any(u not in _METRE for u in units[:2]):
        raise ValueError(f"{text!r} ({crs.name}) has axes in {', '.join(sorted(set(units))) or 'no unit'}: "
                         "the scene's frame is in metres, so give a projected CRS in metres "
                         "(e.g. the UTM zone of the site, \"EPSG:326<zone>\" north or \"EPSG:327<zone>\" south)")
    return t


def crs_wkt(text: str | None) -> str:
    """OGC WKT of ``text`` (:data:`LOCAL_WKT` for None): WKT as given, a code through pyproj
    (WKT 1 when the CRS has one, as LAS readers expect, else WKT 2)."""
    if not text:
        return LOCAL_WKT
    t = check_crs(text)
    if not _CODE.match(t):
        return t
    pyproj = _pyproj()
    if pyproj is None:
        raise ImportError(f"turning the code {t!r} into WKT needs pyproj: pip install \"canopyrt[lidar]\" "
                          "(or give the CRS as WKT text)")
    crs = pyproj.CRS.from_user_input(t)
    return crs.to_wkt("WKT1_GDAL") or crs.to_wkt()
