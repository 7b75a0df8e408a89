"""MAVLink telemetry logs (.tlog: each message after the 8-byte Unix time it was received),
read with pymavlink. The vehicle is the lowest system id that sends an IMU message (a harness
tlog's system 1 is the estimate with the measured sensors, system 2 the truth).

Time: the vehicle's boot time, from ``time_boot_ms`` or ``time_usec``. MAVLink lets
``time_usec`` be Unix time or time since boot: a value past 2001 (1e15 us) is Unix time, put on
the boot clock by the vehicle's SYSTEM_TIME pairs (else by the receive times of its
time_boot_ms messages). A message without a time of its own (VFR_HUD) takes its receive time on
the same clock.

- IMU: HIGHRES_IMU (m/s^2, rad/s; instance ``id``) or SCALED_IMU, SCALED_IMU2, SCALED_IMU3
  (mG, mrad/s): instantaneous samples at the stream's rate (telemetry rates: tens of Hz at best).
- GNSS: GPS_INPUT (NED velocity, accuracies) where sent, else GPS_RAW_INT / GPS2_RAW: fix_type >=
  3 valid, 1e-7 deg, alt in mm MSL (``alt_ellipsoid`` where set), ground speed along the course
  and no vertical velocity: it is differenced from the heights (its sigma from ``v_acc``), with
  ``h_acc``, ``v_acc``, ``vel_acc`` (mm, mm/s) as the accuracies where they are set.
- Barometer: SCALED_PRESSURE, SCALED_PRESSURE2, 3 (``press_abs`` hPa), else HIGHRES_IMU's
  ``abs_pressure`` where its fields_updated bit says so.
- Magnetometer: HIGHRES_IMU's ``xmag..`` (gauss) where updated, else SCALED_IMU's (mgauss).
- Air data: VFR_HUD ``airspeed`` (indicated) at its receive time; no vanes.
- The estimate: GLOBAL_POSITION_INT (1e-7 deg, alt mm MSL, vx vy vz cm/s NED) with ATTITUDE
  (rad) interpolated onto its times.
"""
from __future__ import annotations

import numpy as np

from harness.errors import UserError
from harness.flightlog import (FlightLog, ImuStream, air_rows, baro_rows, ellipsoidal, fixes, increasing,
                               interp_angle, mag_rows, nav_rows, tas_from_ias, year_of_unix)
from harness.layout import BaroRow, Fix

UNIX_US_MIN = 1e15                # a time_usec past 2001-09: Unix time, not boot time
FIX_3D = 3
MG = 1e-3 * 9.80665               # milli-g, m/s^2
HIGHRES_MAG_BITS = 0b111000000    # fields_updated: xmag, ymag, zmag
HIGHRES_PRESSURE_BIT = 0b1000000000
IMU_TYPES = ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3")
TYPES = [*IMU_TYPES, "GPS_RAW_INT", "GPS2_RAW", "GPS_INPUT", "SCALED_PRESSURE", "SCALED_PRESSURE2",
         "SCALED_PRESSURE3", "VFR_HUD", "GLOBAL_POSITION_INT", "ATTITUDE", "SYSTEM_TIME"]


def read(path):
    from pymavlink import mavutil
    try:
        conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    except Exception as e:
        raise UserError(f"{path}: not a readable tlog ({type(e).__name__}: {e})") from None
    msgs = {}
    try:
        while True:
            m = conn.recv_match(type=TYPES, blocking=False)
            if m is None:
                break
            msgs.setdefault(m.get_srcSystem(), {}).setdefault(m.get_type(), []).append(m)
    finally:
        conn.close()
    with_imu = sorted(s for s, by in msgs.items() if any(t in by for t in IMU_TYPES))
    if not with_imu:
        raise UserError(f"{path}: no IMU messages (HIGHRES_IMU or SCALED_IMU) in this tlog")
    sysid = with_imu[0]
    by = msgs[sysid]
    log = FlightLog(file=path, format="tlog", imu={}, gnss={}, baro={}, mag={}, air={}, notes=[],
                    nav_name=f"MAVLink system {sysid}")
    if len(with_imu) > 1:
        log.notes.append(f"{path.name}: systems {with_imu} send IMU messages; system {sysid} is read")
    clock = _Clock(by)
    _imu(by, clock, log)
    _gnss(by, clock, log)
    _baro(by, clock, log)
    vfr = by.get("VFR_HUD", [])
    if vfr:
        t, ias = increasing(clock.received(vfr), np.array([m.airspeed for m in vfr], float))
        p = None
        if 0 in log.baro and len(log.baro[0]):
            p = np.interp(t, log.baro[0][:, BaroRow.T], log.baro[0][:, BaroRow.PRESSURE])
        log.air[0] = air_rows(t, ias, tas_from_ias(ias, p))
    _nav(by, clock, log)
    st = by.get("SYSTEM_TIME", [])
    if st and st[0].time_unix_usec > UNIX_US_MIN:
        log.year = year_of_unix(st[0].time_unix_usec * 1e-6)
    return log


class _Clock:
    """The vehicle's boot seconds of a message's time fields and of its receive time."""

    def __init__(self, by):
        st = [m for m in by.get("SYSTEM_TIME", []) if m.time_unix_usec > UNIX_US_MIN]
        self.unix_minus_boot = float(np.median([m.time_unix_usec * 1e-6 - m.time_boot_ms * 1e-3 for m in st])) \
            if st else None
        boot = [m for t in ("ATTITUDE", "GLOBAL_POSITION_INT", "SCALED_PRESSURE") for m in by.get(t, [])]
        self.received_minus_boot = float(np.median([m._timestamp - m.time_boot_ms * 1e-3 for m in boot])) \
            if boot else None

    def usec(self, msgs):
        t = np.array([m.time_usec for m in msgs], float)
        unix = t > UNIX_US_MIN
        if unix.any():
            if self.unix_minus_boot is None:
                raise UserError("a tlog whose time_usec is Unix time and that has no SYSTEM_TIME: its messages "
                                "cannot be put on one clock")
            return np.where(unix, t * 1e-6 - self.unix_minus_boot, t * 1e-6)
        return t * 1e-6

    @staticmethod
    def boot_ms(msgs):
        return np.array([m.time_boot_ms for m in msgs], float) * 1e-3

    def received(self, msgs):
        t = np.array([m._timestamp for m in msgs], float)
        return t - (self.received_minus_boot if self.received_minus_boot is not None else t[0] if t.size else 0.0)


def _imu(by, clock, log):
    hi = by.get("HIGHRES_IMU", [])
    for k in sorted({getattr(m, "id", 0) for m in hi}):
        ms = [m for m in hi if getattr(m, "id", 0) == k]
        t = clock.usec(ms)
        w = np.array([(m.xgyro, m.ygyro, m.zgyro) for m in ms], float)
        f = np.array([(m.xacc, m.yacc, m.zacc) for m in ms], float)
        log.imu[k] = ImuStream(*increasing(t, w, f), "instant", f"HIGHRES_IMU {k}")
        mag = [m for m in ms if m.fields_updated & HIGHRES_MAG_BITS]
        if mag:
            log.mag.setdefault(k, mag_rows(*increasing(clock.usec(mag), np.array(
                [(m.xmag, m.ymag, m.zmag) for m in mag], float))))
    for i, name in enumerate(IMU_TYPES[1:]):
        ms = by.get(name, [])
        if not ms or i in log.imu:
            continue
        t = clock.boot_ms(ms)
        w = np.array([(m.xgyro, m.ygyro, m.zgyro) for m in ms], float) * 1e-3
        f = np.array([(m.xacc, m.yacc, m.zacc) for m in ms], float) * MG
        log.imu[i] = ImuStream(*increasing(t, w, f), "instant", name)
        log.mag.setdefault(i, mag_rows(*increasing(t, np.array([(m.xmag, m.ymag, m.zmag) for m in ms], float) * 1e-3)))
    if log.imu:
        rate = 1.0 / float(np.median(np.diff(log.imu[min(log.imu)].t)))
        log.notes.append(f"{log.file.name}: a tlog's IMU is telemetry, instantaneous samples at {rate:.0f} Hz: the "
                         "motion between them is interpolated")


def _gnss(by, clock, log):
    gi = by.get("GPS_INPUT", [])
    for k in sorted({m.gps_id for m in gi}):
        ms = [m for m in gi if m.gps_id == k]
        t = clock.usec(ms)
        a = lambda name: np.array([getattr(m, name) for m in ms], float)          # noqa: E731
        lat, lon = a("lat") * 1e-7, a("lon") * 1e-7
        sig = [np.where(a(n) > 0, a(n), np.nan) for n in ("horiz_accuracy", "vert_accuracy", "speed_accuracy")]
        log.gnss[k] = fixes(*increasing(t, a("fix_type") >= FIX_3D, lat, lon, ellipsoidal(lat, lon, a("alt")),
                                        np.stack([a("vn"), a("ve"), a("vd")], 1), *sig, a("satellites_visible"),
                                        a("hdop"), a("vdop")))
    for k, name in enumerate(("GPS_RAW_INT", "GPS2_RAW")):
        ms = by.get(name, [])
        if not ms or k in log.gnss:
            continue
        t = clock.usec(ms)
        a = lambda f: np.array([getattr(m, f, 0) for m in ms], float)             # noqa: E731
        lat, lon = a("lat") * 1e-7, a("lon") * 1e-7
        ell = a("alt_ellipsoid") * 1e-3
        h = np.where(ell != 0, ell, ellipsoidal(lat, lon, a("alt") * 1e-3))
        valid = a("fix_type") >= FIX_3D
        c = np.radians(a("cog") * 1e-2)
        spd = a("vel") * 1e-2
        t, valid, lat, lon, h, spd, c, sh, sv, sg, sats, eph, epv = increasing(
            t, valid, lat, lon, h, spd, c, *(np.where(a(n) > 0, a(n) * 1e-3, np.nan) for n in ("h_acc", "v_acc", "vel_acc")),
            a("satellites_visible"), a("eph"), a("epv"))
        vd = np.full(t.size, np.nan)
        ok = np.flatnonzero(valid)
        if ok.size > 1:
            vd[ok] = -np.gradient(h[ok], t[ok])
        vel = np.stack([spd * np.cos(c), spd * np.sin(c), vd], 1)
        f = fixes(t, valid & np.isfinite(vd), lat, lon, h, vel, sh, sv, sg, sats, eph * 1e-2, epv * 1e-2)
        step = np.gradient(t) if t.size > 1 else np.ones(t.size)
        f[:, Fix.R_VD] = 2.0 * sv ** 2 / np.maximum(step, 1e-3) ** 2
        log.gnss[k] = f
        if not any("GPS_RAW_INT" in n for n in log.notes):
            log.notes.append(f"{log.file.name}: {name} has no vertical velocity: it is differenced from the heights")
    log.gnss_sigmas = bool(gi)


def _baro(by, clock, log):
    for k, name in enumerate(("SCALED_PRESSURE", "SCALED_PRESSURE2", "SCALED_PRESSURE3")):
        ms = by.get(name, [])
        if ms:
            log.baro[k] = baro_rows(*increasing(clock.boot_ms(ms), np.array([m.press_abs for m in ms], float) * 100.0))
    if 0 not in log.baro:
        ms = [m for m in by.get("HIGHRES_IMU", []) if m.fields_updated & HIGHRES_PRESSURE_BIT]
        if ms:
            log.baro[0] = baro_rows(*increasing(clock.usec(ms), np.array([m.abs_pressure for m in ms], float) * 100.0))


def _nav(by, clock, log):
    gp, att = by.get("GLOBAL_POSITION_INT", []), by.get("ATTITUDE", [])
    if not gp or not att:
        return
    t, lat, lon, alt, vx, vy, vz = increasing(clock.boot_ms(gp), *(np.array([getattr(m, f) for m in gp], float)
                                                                    for f in ("lat", "lon", "alt", "vx", "vy", "vz")))
    ta, r, p, y = increasing(clock.boot_ms(att), *(np.array([getattr(m, f) for m in att], float)
                                                    for f in ("roll", "pitch", "yaw")))
    inside = (t >= ta[0]) & (t <= ta[-1])
    t, lat, lon, alt, vx, vy, vz = (x[inside] for x in (t, lat, lon, alt, vx, vy, vz))
    lat, lon = lat * 1e-7, lon * 1e-7
    h = ellipsoidal(lat, lon, alt * 1e-3)
    log.nav = nav_rows(t, np.radians(lat), np.radians(lon), h, np.stack([vx, vy, vz], 1) * 1e-2,
                       interp_angle(t, ta, r), np.interp(t, ta, p), interp_angle(t, ta, y))
