"""The University of Minnesota UAV lab's flight-data file (.mat, MATLAB 5; ``umn_mat``), as its
flights are published with NorthStarUAS/insgnss_tools: ``flight_data`` holds one array per
field, every one at the flight computer's frame rate (50 Hz), ``flight_info`` the aircraft and
the date. Time: ``time`` (s, the flight computer's clock).

- IMU: ``p q r`` (rad/s), ``ax ay az`` (m/s^2, specific force), body axes (forward, right,
  down), instantaneous samples; rows before the IMU's first output (all zero) are dropped.
- GNSS: the frames where ``GPS_TOW`` changes (the fields repeat between updates), at the frame
  that received them; before the first fix the fields hold 0 or the default 45 N 93 W, and a fix
  needs a time of week and 4 satellites (``satVisible``). ``lat lon`` (deg), ``alt`` (m, taken as
  the height above the ellipsoid: the receiver's), ``vn ve vd`` (m/s); no accuracies (the
  scenario's gnss.pos_sigma_m and vel_sigma_mps stand in).
- Barometer: ``Ps`` (kPa) at each frame. Magnetometer: ``hx hy hz`` (normalised: only the
  direction is used). Air data: ``ias`` (m/s: negative at rest, a dynamic-pressure offset),
  ``aoa aos`` (rad); the true airspeed from ``Ps`` on the standard day's temperature.
- The estimate: the onboard 15-state filter, ``navlat navlon`` (rad), ``navalt``, ``navvn ..``,
  ``phi theta psi`` (rad), where ``navValid`` is 0 (valid) and the latitude is set.
"""
from __future__ import annotations

from datetime import datetime

import numpy as np

from harness.errors import UserError
from harness.flightlog import (FlightLog, ImuStream, air_rows, baro_rows, fixes, increasing, mag_rows, nav_rows,
                               tas_from_ias)

MIN_SATS = 4


def read(path):
    import scipy.io
    try:
        m = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)
        fd = m["flight_data"]
    except Exception as e:                              # loadmat raises what it meets in a bad file
        raise UserError(f"{path}: not a UMN flight-data .mat (flight_data) ({type(e).__name__}: {e})") from None
    need = ("time", "p", "q", "r", "ax", "ay", "az")
    miss = [k for k in need if not hasattr(fd, k)]
    if miss:
        raise UserError(f"{path}: flight_data has no {', '.join(miss)}")
    a = lambda k: np.asarray(getattr(fd, k), float) if hasattr(fd, k) else None          # noqa: E731
    t = a("time")
    log = FlightLog(file=path, format="umn_mat", imu={}, gnss={}, baro={}, mag={}, air={}, notes=[],
                    nav_name="onboard 15-state filter", gnss_sigmas=False)
    w = np.stack([a("p"), a("q"), a("r")], 1)
    f = np.stack([a("ax"), a("ay"), a("az")], 1)
    on = np.flatnonzero(np.any(w != 0, 1) | np.any(f != 0, 1))
    if not on.size:
        raise UserError(f"{path}: the IMU fields are all zero")
    log.imu[0] = ImuStream(*increasing(t[on[0]:], w[on[0]:], f[on[0]:]), "instant", "p q r ax ay az")
    tow = a("GPS_TOW")
    if tow is not None:
        new = np.flatnonzero((np.diff(tow, prepend=tow[0] - 1) != 0) & (tow > 0))
        sats = a("satVisible")[new] if hasattr(fd, "satVisible") else np.full(new.size, np.nan)
        vel = np.stack([a("vn")[new], a("ve")[new], a("vd")[new]], 1)
        log.gnss[0] = fixes(t[new], sats >= MIN_SATS, a("lat")[new], a("lon")[new], a("alt")[new], vel,
                            np.nan, np.nan, np.nan, sats)
    ps = a("Ps")
    if ps is not None:
        log.baro[0] = baro_rows(*increasing(t[on[0]:], ps[on[0]:] * 1e3))
    if hasattr(fd, "hx"):
        b = np.stack([a("hx"), a("hy"), a("hz")], 1)
        ok = np.linalg.norm(b, axis=1) > 1e-6
        log.mag[0] = mag_rows(*increasing(t[ok], b[ok]))
    if hasattr(fd, "ias"):
        ias = a("ias")[on[0]:]
        tas = tas_from_ias(ias, ps[on[0]:] * 1e3 if ps is not None else None)
        log.air[0] = air_rows(t[on[0]:], ias, tas, a("aoa")[on[0]:] if hasattr(fd, "aoa") else None,
                              a("aos")[on[0]:] if hasattr(fd, "aos") else None)
    if hasattr(fd, "navlat"):
        ok = (a("navValid") == 0) & (a("navlat") != 0)
        log.nav = nav_rows(t[ok], a("navlat")[ok], a("navlon")[ok], a("navalt")[ok],
                           np.stack([a("navvn")[ok], a("navve")[ok], a("navvd")[ok]], 1),
                           a("phi")[ok], a("theta")[ok], (a("psi")[ok] + np.pi) % (2 * np.pi) - np.pi)
    info = m.get("flight_info")
    date = getattr(info, "date", None) if info is not None else None
    try:
        d = datetime.strptime(str(date), "%d-%b-%Y %H:%M:%S")
        log.year = d.year + (d.timetuple().tm_yday - 1) / 365.25
    except (TypeError, ValueError):
        pass
    return log
