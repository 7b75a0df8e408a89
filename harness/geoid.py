"""The EGM96 geoid, for heights above mean sea level (MAVLink's MSL fields).

PROJ's grid ``egm96_15.gtx`` (15 arc-minute, bilinear) read through pyproj. No package on PyPI
ships it; Debian's ``proj-data`` does (``/usr/share/proj``, which ``make`` installs where apt is
available), and PROJ's own data path (``PROJ_DATA``, ``PROJ_LIB``, pyproj's folder) is searched
too. Without the grid the geoid height is taken as zero, the ellipsoid standing for sea level,
and ``missing()`` says what to install (one summary.json warning).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

GRID = "egm96_15.gtx"
SYSTEM_DIRS = ("/usr/share/proj", "/usr/local/share/proj")
INSTALL_HINT = ("the EGM96 grid egm96_15.gtx was not found (Debian/Ubuntu: apt-get install proj-data; or put it in "
                "PROJ_DATA): MSL altitudes in MAVLink are the ellipsoidal heights (about 30 m off at 45.5 N 73.6 W)")

_transformer = None
_searched = False


def _find():
    """A pyproj transformer giving N (m) as the height output of (lon, lat, 0), or None."""
    global _transformer, _searched
    if _searched:
        return _transformer
    _searched = True
    try:
        import pyproj
        from pyproj import datadir
    except ImportError:
        return None
    dirs = [os.environ.get("PROJ_DATA"), os.environ.get("PROJ_LIB"), *SYSTEM_DIRS]
    for d in dirs:
        if d and (Path(d) / GRID).is_file():
            datadir.append_data_dir(d)
            break
    try:
        # vgridshift with +multiplier=1 adds the grid's value: from h = 0 it returns N itself
        _transformer = pyproj.Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=vgridshift +grids={GRID} +multiplier=1 +step +proj=unitconvert +xy_in=rad +xy_out=deg")
    except pyproj.exceptions.ProjError:
        _transformer = None
    return _transformer


def available() -> bool:
    return _find() is not None


def missing():
    """The one-line warning for a run that writes MSL heights without the grid, or None."""
    return None if available() else INSTALL_HINT


def height_m(lat_rad, lon_rad):
    """EGM96 geoid height N above the WGS-84 ellipsoid (m); 0 without the grid."""
    t = _find()
    if t is None:
        return 0.0
    n = t.transform(math.degrees(lon_rad), math.degrees(lat_rad), 0.0)[2]
    return float(n) if math.isfinite(n) else 0.0


def msl_m(lat_rad, lon_rad, h_m):
    """Height above mean sea level (EGM96) from the height above the ellipsoid: h - N."""
    return h_m - height_m(lat_rad, lon_rad)
