"""Time systems of recorded logs, and putting one file's time stamps on another's scale.

``gps_1980``: GPS seconds since 1980-01-06 (RTKLIB's GPST, rtklibexplorer's time tags);
``gps_sow``: GPS seconds of week (KF-GINS, i2Nav); ``unix``: UTC seconds since 1970 (most
loggers), which GPS time leads by the leap seconds since 1980 (18 s since 2017); ``relative``:
an arbitrary zero, taken as it is. A file's system is the scenario's (``imu.time_system``,
``gnss.time_system``) or its format's own; a file of unknown system is taken as it is.
"""
from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

TIME_SYSTEMS = ("gps_sow", "gps_1980", "unix", "relative")
WEEK_S = 604800.0
UNIX_TO_GPS_S = 315964800.0            # 1980-01-06T00:00:00Z in Unix seconds
# GPS - UTC from each date on (IERS Bulletin C; no leap second since 2017-01-01)
_LEAPS = ((1981, 7), (1982, 7), (1983, 7), (1985, 7), (1988, 1), (1990, 1), (1991, 1), (1992, 7), (1993, 7),
          (1994, 7), (1996, 1), (1997, 7), (1999, 1), (2006, 1), (2009, 1), (2012, 7), (2015, 7), (2017, 1))
LEAP_UNIX_S = np.array([datetime(y, m, 1, tzinfo=timezone.utc).timestamp() for y, m in _LEAPS])


def leap_seconds(t_unix):
    """GPS - UTC (s) at Unix times."""
    return np.searchsorted(LEAP_UNIX_S, t_unix, side="right").astype(float)


def gps_from_unix(t):
    return t - UNIX_TO_GPS_S + leap_seconds(t)


def unix_from_gps(t):
    u = t + UNIX_TO_GPS_S
    return u - leap_seconds(u - leap_seconds(u))


def convert(t, system, to, anchor):
    """Times ``t`` of ``system`` on the scale ``to``. ``anchor``: a time on the scale ``to``
    (the IMU log's first) giving the week a seconds-of-week time falls in. Unknown (None) or
    relative on either side: unchanged."""
    t = np.asarray(t, float)
    if system == to or None in (system, to) or "relative" in (system, to):
        return t
    if system == "unix":
        t, system = gps_from_unix(t), "gps_1980"
    if to == "gps_sow":
        return t - np.floor(t[0] / WEEK_S) * WEEK_S if t.size else t        # one week count: no fold inside the file
    # to an absolute scale: a seconds-of-week time takes the anchor's week (the nearest of three)
    if system == "gps_sow":
        a = anchor if to == "gps_1980" else gps_from_unix(np.array([anchor]))[0]
        week0 = np.floor(a / WEEK_S) * WEEK_S
        best = min((week0 + k * WEEK_S for k in (-1, 0, 1)), key=lambda w: abs(w + (t[0] if t.size else 0.0) - a))
        t = t + best
    return unix_from_gps(t) if to == "unix" else t
