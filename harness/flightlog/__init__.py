"""Autopilot and flight-computer logs as sources: PX4 ULog (``ulog``, read with pyulog),
ArduPilot DataFlash (``dataflash``, pymavlink's DFReader), MAVLink telemetry logs (``tlog``,
pymavlink) and the University of Minnesota UAV lab's flight-data file (``umn_mat``, scipy).

One reader per format turns a log into a ``FlightLog``: its IMU instances, GNSS fixes,
barometers, magnetometers, air data and the autopilot's own estimate, each at its own rate and
on the log's own clock, in SI units, body axes (forward, right, down) and NED. What each format
needs (units, axes, time bases, integration intervals, dropped samples) is handled in its
module and listed in the manual (docs/recorded.md). A log is read once per run however many
sections name it (``read`` keeps the last few).

The arrays use the layouts of the rest of the harness: the IMU as logs.py's (t, w, f) rows,
fixes as ``layout.Fix``, the aiding sensors as ``BaroRow``, ``MagRow``, ``AirRow`` (the truth
columns NaN: a log has none), the estimate as a reference (t, then ``Nav9``).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from harness.errors import ScenarioError, UserError
from harness.layout import AirRow, BaroRow, Fix, MagRow, Nav9

FORMATS = ("ulog", "dataflash", "tlog", "umn_mat")
SUFFIX = {".ulg": "ulog", ".bin": "dataflash", ".tlog": "tlog", ".mat": "umn_mat"}


@dataclass
class ImuStream:
    """One IMU of a log: times (s, the log's clock), body rates (rad/s) and specific forces
    (m/s^2), body axes; ``sampling`` mean (rows are means over the interval ending at their
    time: integrated outputs) or instant (filtered samples)."""
    t: np.ndarray
    w: np.ndarray
    f: np.ndarray
    sampling: str
    source: str                        # the log's message or topic


@dataclass
class FlightLog:
    file: Path
    format: str
    imu: dict                          # instance -> ImuStream
    gnss: dict                         # instance -> (n, Fix.N), the log's clock; valid fixes and not
    baro: dict                         # instance -> (n, BaroRow.N)
    mag: dict                          # instance -> (n, MagRow.N), gauss (the direction is what is used)
    air: dict                          # instance -> (n, AirRow.N)
    nav: Optional[np.ndarray] = None   # (n, 1 + Nav9.N): the autopilot's estimate, t then Nav9
    nav_name: str = ""                 # what made it (EKF2, EKF3, ...)
    gnss_sigmas: bool = True           # whether the fixes carry the receiver's own accuracies
    year: Optional[float] = None       # the flight's date as a decimal year, where the log tells it
    time_system: Optional[str] = None  # timescales.TIME_SYSTEMS of the clock, None: the log's own
    notes: list = field(default_factory=list)    # what the reader had to do with this log (warnings)
    stream_notes: dict = field(default_factory=dict)   # (kind, instance) -> notes of that stream alone

    def notes_for(self, used):
        """The log's notes and those of the streams ``used`` ((kind, instance) pairs)."""
        return self.notes + [n for u in used for n in self.stream_notes.get(u, [])]

    def stream(self, kind, instance, key):
        """The ``instance`` of ``kind`` (imu, gnss, baro, mag, air); refused under the scenario
        ``key``, naming what the log has."""
        have = getattr(self, kind)
        if instance in have:
            return have[instance]
        what = {"imu": "IMU", "gnss": "GNSS receiver", "baro": "barometer", "mag": "magnetometer",
                "air": "air-data sensor"}[kind]
        if not have:
            raise ScenarioError(key, f"{self.file.name} holds no {what} data ({self.format})")
        raise ScenarioError(key, f"{self.file.name} has no {what} instance {instance}; it has "
                            f"{', '.join(str(k) for k in sorted(have))}")


def format_of(path, fmt=None):
    """The log format a section names, or the one its file's suffix says."""
    return fmt or SUFFIX.get(Path(path).suffix.lower())


KEEP = 4                               # logs kept, the last read (a run reads one log for several sections)
_kept = {}                             # key -> FlightLog, oldest first
_kept_lock = threading.Lock()          # (a campaign's runs read in threads)


def _read(path, fmt):
    from importlib import import_module
    mod = import_module(f"harness.flightlog.{'umn' if fmt == 'umn_mat' else fmt}")
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: no such log")
    return mod.read(p)


def key(path, fmt):
    """What a kept log is known by: the file (resolved), the format, its size and modification time."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        raise UserError(f"{p}: no such log") from None
    return str(p.resolve()), fmt, (st.st_size, st.st_mtime_ns)


def keep(k, log):
    """Keep ``log`` under ``key`` ``k`` (also one read in another process: feeds/readahead.py)."""
    with _kept_lock:
        _kept.pop(k, None)
        _kept[k] = log
        while len(_kept) > KEEP:
            del _kept[next(iter(_kept))]


def read(path, fmt) -> FlightLog:
    """The log at ``path`` (kept by its size and modification time)."""
    k = key(path, fmt)
    with _kept_lock:
        log = _kept.get(k)
    if log is None:
        log = _read(k[0], fmt)
    keep(k, log)
    return log


# ---------------------------------------------------------------- helpers for the readers
def fixes(t, valid, lat_deg, lon_deg, h, vel, sig_h, sig_v, sig_vel, sats=None, hdop=None, vdop=None):
    """(n, Fix.N) fixes from columns: positions in degrees and metres (ellipsoidal), NED
    velocities (n, 3), 1-sigma horizontal and vertical position and per-axis velocity (NaN:
    not reported; the scenario's gnss.pos_sigma_m then stands in)."""
    n = len(t)
    out = np.full((n, Fix.N), np.nan)
    out[:, Fix.T] = t
    out[:, Fix.VALID] = np.asarray(valid, float)
    out[:, Fix.LAT] = np.radians(lat_deg)
    out[:, Fix.LON] = np.radians(lon_deg)
    out[:, Fix.H] = h
    out[:, Fix.VN:Fix.VD + 1] = vel
    sh, sv, sg = (np.broadcast_to(np.asarray(x, float), (n,)) for x in (sig_h, sig_v, sig_vel))
    out[:, Fix.R_PN] = out[:, Fix.R_PE] = sh ** 2
    out[:, Fix.R_PD] = sv ** 2
    out[:, Fix.R_VN] = out[:, Fix.R_VE] = out[:, Fix.R_VD] = sg ** 2
    for col, x in ((Fix.SATS, sats), (Fix.HDOP, hdop), (Fix.VDOP, vdop)):
        if x is not None:
            out[:, col] = x
    return out


def baro_rows(t, pressure_pa):
    from harness.sensors.atmosphere import pressure_altitude
    rows = np.full((len(t), BaroRow.N), np.nan)
    rows[:, BaroRow.T] = t
    rows[:, BaroRow.PRESSURE] = pressure_pa
    rows[:, BaroRow.ALT] = pressure_altitude(np.asarray(pressure_pa, float))
    return rows


def mag_rows(t, b_gauss):
    rows = np.full((len(t), MagRow.N), np.nan)
    rows[:, MagRow.T] = t
    rows[:, MagRow.MX:MagRow.MZ + 1] = b_gauss
    return rows


def air_rows(t, ias, tas, alpha=None, beta=None):
    rows = np.full((len(t), AirRow.N), np.nan)
    rows[:, AirRow.T] = t
    rows[:, AirRow.IAS] = ias
    rows[:, AirRow.TAS] = tas
    if alpha is not None:
        rows[:, AirRow.ALPHA] = alpha
        rows[:, AirRow.BETA] = beta
    return rows


def tas_from_ias(ias, p_pa=None):
    """True airspeed from an indicated one (taken as calibrated) at static pressure p_pa on a
    standard day's temperature for that pressure; sea level where the log has no pressure."""
    from harness.sensors import atmosphere
    ias = np.asarray(ias, float)
    if p_pa is None:
        return ias.copy()
    h = atmosphere.pressure_altitude(np.asarray(p_pa, float))
    T, p = atmosphere.temperature_pressure(h)
    return np.where(ias > 0, atmosphere.true_airspeed(np.maximum(ias, 0.0), T, p), ias)


def nav_rows(t, lat_rad, lon_rad, h, vel, roll, pitch, yaw):
    out = np.empty((len(t), 1 + Nav9.N))
    out[:, 0] = t
    n = out[:, 1:]
    n[:, Nav9.LAT], n[:, Nav9.LON], n[:, Nav9.H] = lat_rad, lon_rad, h
    n[:, Nav9.VN:Nav9.VD + 1] = vel
    n[:, Nav9.ROLL], n[:, Nav9.PITCH], n[:, Nav9.YAW] = roll, pitch, yaw
    return out


def euler_of_quaternion(q):
    """(roll, pitch, yaw) rad of body-to-NED quaternions (n, 4) w, x, y, z."""
    w, x, y, z = (q[:, i] for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def interp_angle(t, ts, a):
    """Angles a at times ts interpolated onto t across the +-pi wrap (unwrapped over the finite
    ones; NaN outside ts)."""
    a = np.array(a, float)
    ok = np.isfinite(a)
    a[ok] = np.unwrap(a[ok])
    return (np.interp(t, ts, a, left=np.nan, right=np.nan) + math.pi) % (2 * math.pi) - math.pi


def ellipsoidal(lat_deg, lon_deg, msl_m):
    """Heights above the ellipsoid from heights above mean sea level (EGM96; as they are, with
    the geoid's warning elsewhere, where the grid is missing)."""
    from harness import geoid
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    if not np.size(lat):
        return np.asarray(msl_m, float)
    ok = np.isfinite(lat) & np.isfinite(lon)
    N = geoid.height_m(float(np.median(lat[ok])), float(np.median(lon[ok]))) if ok.any() else 0.0
    return np.asarray(msl_m, float) + N


def year_of_gps(week, sow):
    """Decimal year of a GPS week and seconds of week."""
    from datetime import datetime, timedelta, timezone
    d = datetime(1980, 1, 6, tzinfo=timezone.utc) + timedelta(weeks=float(week), seconds=float(sow))
    start = datetime(d.year, 1, 1, tzinfo=d.tzinfo)
    return d.year + (d - start).total_seconds() / (365.25 * 86400.0)


def year_of_unix(s):
    from datetime import datetime, timezone
    d = datetime.fromtimestamp(float(s), timezone.utc)
    start = datetime(d.year, 1, 1, tzinfo=timezone.utc)
    return d.year + (d - start).total_seconds() / (365.25 * 86400.0)


def increasing(t, *arrays):
    """Rows in strictly increasing time: a log's repeated or out-of-order stamps dropped."""
    t = np.asarray(t, float)
    ok = np.isfinite(t)
    t2 = np.where(ok, t, -np.inf)
    prev = np.concatenate([[-np.inf], np.maximum.accumulate(t2)[:-1]]) if t.size else t2
    keep = ok & (t2 > prev)
    return (t[keep], *[a[keep] for a in arrays])
