"""PX4 ULog (.ulg), read with pyulog. Time: each topic's ``timestamp`` (microseconds of PX4's
clock: boot time on hardware, the host's Unix time in SITL), or ``timestamp_sample`` where a
topic has it and it is set (the sensor's sampling instant rather than the publication).

- IMU, instance 0: ``sensor_combined``, what EKF2 runs on: body axes (the board rotation and the
  calibration applied), ``gyro_rad`` and ``accelerometer_m_s2`` are the means over
  ``gyro_integral_dt`` / ``accelerometer_integral_dt`` (us) ending at ``timestamp`` (sampling
  mean); the accelerometer's own instant is ``timestamp + accelerometer_timestamp_relative``
  (INT32_MAX: not updated), on which it is interpolated onto the gyro's.
  Instances 1 and up: ``vehicle_imu`` (PX4 1.12 and later: each IMU's calibrated, integrated
  ``delta_angle`` / ``delta_velocity`` over their ``_dt``). Older logs have the other IMUs only
  as raw ``sensor_gyro`` / ``sensor_accel`` (sensor axes, uncalibrated): refused.
  Dropped samples (logger overruns) show as gaps, filled by the recorded feed with a warning.
- GNSS, instance 0: ``vehicle_gps_position`` (the selected or blended receiver); instance k:
  ``sensor_gps`` k. Older logs give ``lat``/``lon`` in 1e-7 deg and ``alt``/``alt_ellipsoid`` in
  mm, newer ones ``latitude_deg``, ``altitude_ellipsoid_m``; the ellipsoidal height is used
  (the MSL one plus EGM96 where it is 0; PX4 SITL writes the same number in both, taken as it
  is, as EKF2's own heights in such a log are). Valid:
  ``fix_type`` >= 3; sigmas: ``eph``, ``epv`` (m) and ``s_variance_m_s`` (a speed accuracy in m/s
  despite its name), as EKF2 takes them.
- Barometer, instance 0: ``vehicle_air_data.baro_pressure_pa``; instance k: ``sensor_baro`` k,
  whose ``pressure`` was in hPa before PX4 1.13 (told apart by its size, a note says so).
- Magnetometer: ``vehicle_magnetometer`` (calibrated, body axes, gauss) by instance.
- Air data: ``airspeed_validated`` (else ``airspeed``): indicated and true airspeed; no vanes.
- The estimate (EKF2): ``vehicle_global_position`` (lat, lon, ellipsoidal height), the velocity
  of ``vehicle_local_position``, the attitude of ``vehicle_attitude`` (body-to-NED quaternion
  w, x, y, z), on the global position's times; without it, ``vehicle_local_position`` about its
  reference where ``xy_global`` is set, and attitude alone (positions NaN) where it is not.
"""
from __future__ import annotations

import numpy as np

from harness.errors import UserError
from harness.ins.earth import offset_geodetic
from harness.flightlog import (FlightLog, ImuStream, air_rows, baro_rows, ellipsoidal, euler_of_quaternion, fixes,
                               increasing, interp_angle, mag_rows, nav_rows, year_of_unix)

TOPICS = ["sensor_combined", "vehicle_imu", "vehicle_gps_position", "sensor_gps", "vehicle_air_data", "sensor_baro",
          "vehicle_magnetometer", "airspeed", "airspeed_validated", "vehicle_global_position",
          "vehicle_local_position", "vehicle_attitude", "sensor_gyro"]
US = 1e-6
REL_INVALID = 2147483647          # sensor_combined's "accelerometer not updated"
FIX_3D = 3
HPA_MAX = 2000.0                  # a sensor_baro pressure below it is in hPa (PX4 before 1.13)


def _topics(u):
    out = {}
    for d in u.data_list:
        out.setdefault(d.name, {})[d.multi_id] = d.data
    return out


def _t(d):
    """The topic's times (s): timestamp_sample where it is set, else timestamp."""
    t = d["timestamp"].astype(float)
    if "timestamp_sample" in d:
        ts = d["timestamp_sample"].astype(float)
        t = np.where(ts > 0, ts, t)
    return t * US


def _vec(d, name, n=3):
    return np.stack([d[f"{name}[{i}]"].astype(float) for i in range(n)], 1)


def _xyz(d):
    return np.stack([d[k].astype(float) for k in ("x", "y", "z")], 1)


def read(path):
    try:
        from pyulog import ULog
    except ImportError:
        raise UserError("reading a ULog needs pyulog (pip install pyulog)") from None
    try:
        u = ULog(str(path), TOPICS)
    except Exception as e:                                  # pyulog raises whatever it meets in a bad file
        raise UserError(f"{path}: not a readable ULog ({type(e).__name__}: {e})") from None
    tp = _topics(u)
    notes = []
    log = FlightLog(file=path, format="ulog", imu={}, gnss={}, baro={}, mag={}, air={}, notes=notes,
                    nav_name="EKF2")
    _imu(tp, log)
    _gnss(tp, log)
    _baro(tp, log)
    for k, d in tp.get("vehicle_magnetometer", {}).items():
        log.mag[k] = mag_rows(*increasing(_t(d), _vec(d, "magnetometer_ga")))
    air = tp.get("airspeed_validated") or tp.get("airspeed") or {}
    for k, d in air.items():
        t, ias, tas = increasing(_t(d), d["indicated_airspeed_m_s"].astype(float), d["true_airspeed_m_s"].astype(float))
        log.air[k] = air_rows(t, ias, tas)
    _nav(tp, log)
    utc = [d["time_utc_usec"] for d in tp.get("vehicle_gps_position", {}).values() if "time_utc_usec" in d]
    if utc and (utc[0] > 0).any():
        log.year = year_of_unix(utc[0][utc[0] > 0][0] * US)
    return log


def _imu(tp, log):
    sc = tp.get("sensor_combined", {}).get(0)
    if sc is not None:
        t = sc["timestamp"].astype(float) * US
        w = _vec(sc, "gyro_rad")
        f = _vec(sc, "accelerometer_m_s2")
        rel = sc["accelerometer_timestamp_relative"].astype(np.int64)
        ok = rel != REL_INVALID
        if (rel[ok] != 0).any() or not ok.all():
            ta = t[ok] + rel[ok] * US
            ta, fa = increasing(ta, f[ok])
            f = np.stack([np.interp(t, ta, fa[:, i]) for i in range(3)], 1)
        t, w, f = increasing(t, w, f)
        log.imu[0] = ImuStream(t, w, f, "mean", "sensor_combined")
        dt = sc["gyro_integral_dt"].astype(float) * US
        span = t[-1] - t[0] if t.size > 1 else 0.0
        if span > 0 and dt.size > 1 and dt[1:].sum() < 0.9 * span:
            log.notes.append(f"{log.file.name}: sensor_combined covers {100 * dt[1:].sum() / span:.0f} % of its span "
                             "(logged below the IMU's rate, or dropped): the intervals between its samples are "
                             "filled by interpolation")
    for k, d in tp.get("vehicle_imu", {}).items():
        t = _t(d)
        da, dv = _vec(d, "delta_angle"), _vec(d, "delta_velocity")
        dta, dtv = d["delta_angle_dt"].astype(float) * US, d["delta_velocity_dt"].astype(float) * US
        good = (dta > 0) & (dtv > 0)
        t, w, f = increasing(t[good], da[good] / dta[good, None], dv[good] / dtv[good, None])
        log.imu[k + 1 if 0 in log.imu else k] = ImuStream(t, w, f, "mean", f"vehicle_imu {k}")
    if not log.imu and tp.get("sensor_gyro"):
        raise UserError(f"{log.file.name}: no sensor_combined or vehicle_imu; its sensor_gyro/sensor_accel are in "
                        "the sensors' own axes, uncalibrated, and not read")


def _baro(tp, log):
    """Instance 0: the selected barometer (vehicle_air_data); then each sensor_baro."""
    sel = tp.get("vehicle_air_data", {}).get(0)
    if sel is not None:
        log.baro[0] = baro_rows(*increasing(_t(sel), sel["baro_pressure_pa"].astype(float)))
    base = 1 if sel is not None else 0
    for k, d in sorted(tp.get("sensor_baro", {}).items()):
        p = d["pressure"].astype(float)
        if p.size and np.median(p) < HPA_MAX:
            p = p * 100.0
            log.stream_notes[("baro", k + base)] = [f"{log.file.name}: sensor_baro {k}'s pressure is in hPa (PX4 "
                                                    "before 1.13): taken x 100"]
        log.baro[k + base] = baro_rows(*increasing(_t(d), p))


def _gnss_one(d):
    if "latitude_deg" in d:
        lat, lon = d["latitude_deg"].astype(float), d["longitude_deg"].astype(float)
        msl, ell = d["altitude_msl_m"].astype(float), d["altitude_ellipsoid_m"].astype(float)
    else:
        lat, lon = d["lat"].astype(float) * 1e-7, d["lon"].astype(float) * 1e-7
        msl, ell = d["alt"].astype(float) * 1e-3, d["alt_ellipsoid"].astype(float) * 1e-3
    valid = d["fix_type"].astype(int) >= FIX_3D
    # no ellipsoidal height (0): MSL + EGM96; the same number in both (a simulator's, without a geoid):
    # taken as it is, as EKF2's own global position is in such a log
    h = ellipsoidal(lat, lon, msl) if valid.any() and np.all(ell[valid] == 0) else ell
    vel = np.stack([d[f"vel_{c}_m_s"].astype(float) for c in "ned"], 1)
    valid &= d["vel_ned_valid"].astype(bool) if "vel_ned_valid" in d else True
    t, *cols = increasing(_t(d), valid, lat, lon, h, vel, d["eph"].astype(float), d["epv"].astype(float),
                          d["s_variance_m_s"].astype(float), d["satellites_used"].astype(float),
                          d["hdop"].astype(float), d["vdop"].astype(float))
    return fixes(t, *cols)


def _gnss(tp, log):
    g = tp.get("vehicle_gps_position", {}).get(0)
    if g is not None:
        log.gnss[0] = _gnss_one(g)
    for k, d in tp.get("sensor_gps", {}).items():
        log.gnss[k + 1 if g is not None else k] = _gnss_one(d)


def _nav(tp, log):
    att = tp.get("vehicle_attitude", {}).get(0)
    if att is None:
        return
    ta, q = increasing(_t(att), _vec(att, "q", 4))
    r, p, y = euler_of_quaternion(q)
    lp = tp.get("vehicle_local_position", {}).get(0)
    gp = tp.get("vehicle_global_position", {}).get(0)
    if gp is not None:
        t, lat, lon, ell = increasing(_t(gp), gp["lat"].astype(float), gp["lon"].astype(float),
                                      gp["alt_ellipsoid"].astype(float))
        msl = increasing(_t(gp), gp["alt"].astype(float))[1]
        h = ell if np.any(ell != 0) else ellipsoidal(lat, lon, msl)
        lat, lon = np.radians(lat), np.radians(lon)
    elif lp is not None:
        t, x, yy, z, glob, rlat, rlon, ralt = increasing(_t(lp), *(lp[k].astype(float) for k in (
            "x", "y", "z", "xy_global", "ref_lat", "ref_lon", "ref_alt")))
        lat, lon, h = offset_geodetic(np.radians(rlat), np.radians(rlon), ellipsoidal(rlat, rlon, ralt), (x, yy, z))
        lat, lon, h = (np.where(glob > 0, v, np.nan) for v in (lat, lon, h))
    else:
        t, lat, lon, h = ta, *(np.full(ta.size, np.nan) for _ in range(3))
    vel = np.full((t.size, 3), np.nan)
    if lp is not None:
        tl, v = increasing(_t(lp), np.stack([lp[k].astype(float) for k in ("vx", "vy", "vz")], 1))
        inside = (t >= tl[0]) & (t <= tl[-1])
        for i in range(3):
            vel[inside, i] = np.interp(t[inside], tl, v[:, i])
    inside = (t >= ta[0]) & (t <= ta[-1])
    t, lat, lon, h, vel = t[inside], lat[inside], lon[inside], h[inside], vel[inside]
    log.nav = nav_rows(t, lat, lon, h, vel, interp_angle(t, ta, r), np.interp(t, ta, p), interp_angle(t, ta, y))
