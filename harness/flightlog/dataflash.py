"""ArduPilot DataFlash (.bin), read with pymavlink's DFReader. Time: ``TimeUS`` (microseconds
since boot) or, in logs before ArduPilot 3.4, ``TimeMS`` (milliseconds since boot); a GPS
message's boot time is ``TimeUS``, or ``T`` in the old logs, whose ``TimeMS`` is the GPS's
milliseconds of the week.

- IMU: ``IMU``, ``IMU2``, ``IMU3`` (old logs) or ``IMU`` with its instance field ``I`` (new):
  ``GyrX..Z`` (rad/s) and ``AccX..Z`` (m/s^2), body axes (the board orientation applied),
  filtered samples at the logging rate, not integrals (sampling instant: what happened between
  them is lost). Where the log has ``IMT`` (integrated: ``DelT`` s, ``DelA`` rad, ``DelV`` m/s)
  those means are used instead.
- GNSS: ``GPS`` / ``GPS2`` (or ``I``): ``Status`` >= 3 valid, ``Lat``, ``Lng`` (deg), ``Alt``
  (m, MSL: EGM96 added), ``Spd`` (m/s) along ``GCrs`` (deg), ``VZ`` (m/s, down positive);
  accuracies from ``GPA`` (``HAcc``, ``VAcc``, ``SAcc``) where logged, else none (the scenario's
  gnss.pos_sigma_m and vel_sigma_mps stand in).
- Barometer: ``BARO`` / ``BAR2`` (or ``I``): ``Press`` (Pa).
- Magnetometer: ``MAG`` / ``MAG2`` / ``MAG3`` (or ``I``): ``MagX..Z`` in milligauss, body axes,
  the offsets applied.
- Air data: ``ARSP``: ``Airspeed`` (m/s, indicated), true airspeed from the barometer's pressure.
- The estimate: ``XKF1`` (EKF3, core ``C`` 0), ``NKF1`` (EKF2) or ``EKF1`` (the first EKF):
  ``Roll``, ``Pitch``, ``Yaw`` (deg), ``VN..VD`` (m/s), ``PN..PD`` (m from the EKF origin). The
  origin is ``ORGN`` type 0 where logged; older logs do not log it, and it is then taken as the
  median of (GPS fix - EKF position) over the first 20 valid fixes once the EKF has a position
  (a note says so: the estimate's mean position error over those fixes is zero by construction).
"""
from __future__ import annotations

import contextlib
import io
import math
import os
import sys
import tempfile

import numpy as np

from harness.errors import UserError
from harness.ins.earth import ned_error_m, offset_geodetic
from harness.flightlog import (FlightLog, ImuStream, air_rows, baro_rows, ellipsoidal, fixes, increasing, mag_rows,
                               nav_rows, tas_from_ias, year_of_gps)
from harness.layout import BaroRow, Fix

FIX_3D = 3
ORIGIN_FIXES = 20
WANTED = ["IMU", "IMU2", "IMU3", "IMT", "IMT2", "IMT3", "GPS", "GPS2", "GPA", "GPA2", "BARO", "BAR2", "BAR3",
          "MAG", "MAG2", "MAG3", "ARSP", "XKF1", "NKF1", "EKF1", "ORGN"]


@contextlib.contextmanager
def _silenced(into):
    """The process's stdout and stderr file descriptors sent to a temporary file for the block
    (DFReader's C indexer prints a line per damaged byte straight to them), its text kept in
    ``into``."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            for stream in (sys.stdout, sys.stderr):
                stream.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            into.write(tmp.read().decode(errors="replace"))


class _Table:
    """One message type's rows: DFReader's decoded elements, its multipliers applied per column."""

    def __init__(self, fmt, elements):
        self.fmt, self.el = fmt, elements

    def has(self, name):
        return name in self.fmt.colhash

    def col(self, name):
        if name not in self.fmt.colhash:
            return np.full(len(self.el), np.nan)
        i = self.fmt.colhash[name]
        v = np.array([e[i] for e in self.el], float)
        mult = self.fmt.msg_mults[i]
        if mult is not None:
            v = v / (1.0 / mult) if 0.0 < mult < 1.0 else v * mult     # as DFReader does (1e-7 as / 1e7)
        return v

    def boot_s(self):
        """Seconds since boot: TimeUS, else a GPS message's T, else TimeMS."""
        if self.has("TimeUS"):
            return self.col("TimeUS") * 1e-6
        if self.fmt.name.startswith("GPS") and self.has("T"):
            return self.col("T") * 1e-3
        return self.col("TimeMS") * 1e-3

    def rows(self, keep):
        return _Table(self.fmt, [e for e, k in zip(self.el, keep) if k])


def _split(tab, numbered):
    """{instance: table}: by the instance field I where it has one, else ``numbered`` (IMU2: 1)."""
    if tab.has("I"):
        i = tab.col("I").astype(int)
        return {int(k): tab.rows(i == k) for k in np.unique(i)}
    return {numbered: tab}


SAME_KEY = {"IMU": "IMU", "IMT": "IMT", "GPS": "GPS", "GPA": "GPA", "BAR": "BARO", "MAG": "MAG"}


def read(path):
    from pymavlink import DFReader
    per = {}
    wanted = set(WANTED)
    said = io.StringIO()                      # DFReader prints what it skips ("bad header"): said once, below
    with _silenced(said), contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
        try:
            r = DFReader.DFReader_binary(str(path), zero_time_base=False)
        except Exception as e:                          # DFReader raises what it meets in a bad file
            raise UserError(f"{path}: not a readable DataFlash log ({type(e).__name__}: {e})") from None
        while True:
            try:
                m = r.recv_msg()
            except Exception as e:
                raise UserError(f"{path}: a damaged DataFlash message ({type(e).__name__}: {e})") from None
            if m is None:
                break
            name = m.fmt.name
            if name in wanted:
                per.setdefault(name, (m.fmt, []))[1].append(m._elements)
    if not per:
        raise UserError(f"{path}: not a DataFlash log the harness reads: none of its messages is "
                        f"{', '.join(WANTED[:7])} ...")
    rows = {}
    for name, (fmt, els) in per.items():
        tab = _Table(fmt, els)
        if name == "XKF1" and tab.has("C"):
            tab = tab.rows(tab.col("C") == 0)
        stem = name.rstrip("0123456789") if name not in ("EKF1", "XKF1", "NKF1") else name
        key = SAME_KEY.get(stem, stem)
        for k, t in _split(tab, int(name[len(stem):] or 1) - 1).items():
            rows.setdefault(key, {})[k] = t
    log = FlightLog(file=path, format="dataflash", imu={}, gnss={}, baro={}, mag={}, air={}, notes=[])
    skipped = said.getvalue().count("bad header")
    if skipped:
        log.notes.append(f"{path.name}: DFReader skipped {skipped} damaged stretch(es) of the log ('bad header')")
    _imu(rows, log)
    _gnss(rows, log)
    for k, tb in rows.get("BARO", {}).items():
        log.baro[k] = baro_rows(*increasing(tb.boot_s(), tb.col("Press")))
    for k, tb in rows.get("MAG", {}).items():
        t, b = increasing(tb.boot_s(), np.stack([tb.col(c) for c in ("MagX", "MagY", "MagZ")], 1))
        log.mag[k] = mag_rows(t, b * 1e-3)
    for k, tb in rows.get("ARSP", {}).items():
        t, ias = increasing(tb.boot_s(), tb.col("Airspeed"))
        p = None
        if 0 in log.baro and len(log.baro[0]):
            b = log.baro[0]
            p = np.interp(t, b[:, BaroRow.T], b[:, BaroRow.PRESSURE])
        log.air[k] = air_rows(t, ias, tas_from_ias(ias, p))
    _nav(rows, log)
    return log


def _cols(tb, *names):
    return (tb.boot_s(), *[tb.col(n) for n in names])


def _imu(rows, log):
    imt = rows.get("IMT", {})
    for k, rs in rows.get("IMU", {}).items():
        if k in imt:
            t, dt, ax, ay, az, vx, vy, vz = _cols(imt[k], "DelT", "DelAX", "DelAY", "DelAZ", "DelVX", "DelVY", "DelVZ")
            ok = dt > 0
            t, w, f = increasing(t[ok], np.stack([ax, ay, az], 1)[ok] / dt[ok, None],
                                 np.stack([vx, vy, vz], 1)[ok] / dt[ok, None])
            log.imu[k] = ImuStream(t, w, f, "mean", f"IMT {k}")
            continue
        t, gx, gy, gz, ax, ay, az = _cols(rs, "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ")
        t, w, f = increasing(t, np.stack([gx, gy, gz], 1), np.stack([ax, ay, az], 1))
        log.imu[k] = ImuStream(t, w, f, "instant", f"IMU {k}")
    if log.imu and not imt:
        rate = 1.0 / float(np.median(np.diff(log.imu[min(log.imu)].t)))
        log.notes.append(f"{log.file.name}: ArduPilot logs its IMU as filtered samples at {rate:.0f} Hz, not "
                         "integrals (no IMT messages): the motion between them is interpolated, which a strapdown "
                         "INS does not see in flight")


def _gnss(rows, log):
    gpa = rows.get("GPA", {})
    for k, rs in rows.get("GPS", {}).items():
        t, status, lat, lon, alt, spd, crs, vz, sats, hdop, week, ms = _cols(
            rs, "Status", "Lat", "Lng", "Alt", "Spd", "GCrs", "VZ", "NSats", "HDop", "GWk", "GMS")
        if not rs.has("GWk"):                                          # the old names
            _, week, ms = _cols(rs, "Week", "TimeMS")
        valid = status >= FIX_3D
        c = np.radians(crs)
        vel = np.stack([spd * np.cos(c), spd * np.sin(c), vz], 1)
        h = ellipsoidal(lat, lon, alt)
        sh = sv = sg = np.nan
        if k in gpa:
            tg, ha, va, sa = _cols(gpa[k], "HAcc", "VAcc", "SAcc")
            sh, sv, sg = (np.interp(t, tg, x) for x in (ha, va, sa))
        cols = increasing(t, valid, lat, lon, h, vel, np.broadcast_to(sh, t.shape), np.broadcast_to(sv, t.shape),
                          np.broadcast_to(sg, t.shape), sats, hdop)
        log.gnss[k] = fixes(*cols)
        log.gnss_sigmas = log.gnss_sigmas and k in gpa
        ok = valid & (week > 0)
        if ok.any() and log.year is None:
            i = int(np.flatnonzero(ok)[0])
            log.year = year_of_gps(week[i], ms[i] * 1e-3)


def _nav(rows, log):
    for name, title in (("XKF1", "EKF3"), ("NKF1", "EKF2"), ("EKF1", "EKF")):
        rs = rows.get(name, {}).get(0)
        if rs is not None and len(rs.el):
            break
    else:
        return
    log.nav_name = f"ArduPilot {title}"
    t, roll, pitch, yaw, vn, ve, vd, pn, pe, pd = increasing(*_cols(rs, "Roll", "Pitch", "Yaw", "VN", "VE", "VD",
                                                                    "PN", "PE", "PD"))
    origin = None
    for tb in rows.get("ORGN", {}).values():
        ok = np.flatnonzero((tb.col("Type") == 0) & (tb.col("Lat") != 0))
        if ok.size:
            i = ok[-1]
            la, lo, al = tb.col("Lat")[i:i + 1], tb.col("Lng")[i:i + 1], tb.col("Alt")[i:i + 1]
            origin = (math.radians(la[0]), math.radians(lo[0]), float(ellipsoidal(la, lo, al)[0]))
    if origin is None:
        origin = _origin_from_gnss(log, t, pn, pe, pd)
    if origin is None:
        lat = lon = h = np.full(t.size, np.nan)
    else:
        lat, lon, h = offset_geodetic(*origin, (pn, pe, pd))
    wrap = lambda a: (np.radians(a) + math.pi) % (2 * math.pi) - math.pi          # noqa: E731
    log.nav = nav_rows(t, lat, lon, h, np.stack([vn, ve, vd], 1), wrap(roll), np.radians(pitch), wrap(yaw))


def _origin_from_gnss(log, t, pn, pe, pd):
    g = log.gnss.get(0)
    has = np.flatnonzero(np.abs(pn) + np.abs(pe) > 0)
    if g is None or not has.size:
        return None
    v = g[(g[:, Fix.VALID] > 0.5) & (g[:, Fix.T] >= t[has[0]]) & (g[:, Fix.T] <= t[-1])][:ORIGIN_FIXES]
    if not len(v):
        return None
    lat0, lon0, h0 = (float(np.median(v[:, c])) for c in (Fix.LAT, Fix.LON, Fix.H))
    # each fix is the origin plus the EKF's NED position then: the origin, from a first guess at the fixes' median
    gps = ned_error_m(v[:, Fix.LAT], v[:, Fix.LON], v[:, Fix.H], lat0, lon0, h0)
    ekf = np.stack([np.interp(v[:, Fix.T], t, p) for p in (pn, pe, pd)], 1)
    lat, lon, h = offset_geodetic(lat0, lon0, h0, np.median(gps - ekf, axis=0))
    log.notes.append(f"{log.file.name}: the log holds no EKF origin (ORGN): taken from the first {len(v)} GPS fixes "
                     "after the EKF has a position, so the autopilot's mean position error over them is zero")
    return lat, lon, h
