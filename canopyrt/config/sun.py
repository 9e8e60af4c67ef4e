"""The sun's position from a time and a place (pvlib's NREL SPA), for ``[illumination]``::

    [illumination]
    time = 2026-06-21T12:00:00+02:00     # TOML date-time with its UTC offset (or a string)
    latitude = 46.5                      # degrees north
    longitude = 6.6                      # degrees east
    altitude = 400.0                     # metres (optional, for atmospheric refraction)
"""

from __future__ import annotations

import datetime

from .errors import SceneError


def parse_time(path: str, value) -> datetime.datetime:
    """A timezone-aware datetime from a TOML date-time or an ISO 8601 string."""
    if isinstance(value, str):
        try:
            value = datetime.datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            raise SceneError(path, f"{value!r} is not an ISO 8601 date-time: write it like "
                                   "2026-06-21T12:00:00+02:00") from None
    if isinstance(value, datetime.date) and not isinstance(value, datetime.datetime):
        raise SceneError(path, "give a date and a time of day, e.g. 2026-06-21T12:00:00+02:00")
    if not isinstance(value, datetime.datetime):
        raise SceneError(path, f"must be a date-time such as 2026-06-21T12:00:00+02:00, got {value!r}")
    if value.tzinfo is None:
        raise SceneError(path, f"{value.isoformat()} has no UTC offset: add one (e.g. +02:00, or Z for UTC) "
                               "so that the sun position is unambiguous")
    return value


def sun_position(time: datetime.datetime, latitude: float, longitude: float, altitude: float = 0.0):
    """``(zenith, azimuth)`` in degrees (azimuth clockwise from north) of the sun's apparent
    position (refraction included) by the NREL solar position algorithm (Reda & Andreas 2004)
    as pvlib implements it."""
    import pandas as pd
    from pvlib import solarposition

    t = pd.DatetimeIndex([pd.Timestamp(time)])
    sp = solarposition.get_solarposition(t, latitude, longitude, altitude=altitude, method="nrel_numpy")
    return float(sp["apparent_zenith"].iloc[0]), float(sp["azimuth"].iloc[0])
