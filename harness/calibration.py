"""What a recorded log does not say and its data do: the IMU-GNSS time offset and the IMU's
mounting (``imu.time_offset_s: auto``, ``imu.mounting_rpy_deg: auto``).

- Time offset. A vehicle's motion is seen twice, by the IMU and by the GNSS. Its turn rate: by
  the gyros, about the local vertical
  (the rate vector resolved along the specific force's direction, averaged over
  ``VERTICAL_WINDOW_S``: the down axis at rest and on the ground, the lift's axis in a
  coordinated turn, where the rate vector is vertical too), and by the GNSS, as the rate of its
  course over the ground. The GNSS course rate over each interval between fixes is the mean of
  the true rate over it; the gyros' mean over the same interval, moved by a trial offset, fits it
  best (least squares, one scale factor free: a banked turn sees cos(bank) of the rate) at the
  offset to add to the IMU's time stamps. It is searched over +-``SEARCH_S`` on a grid of
  ``STEP_S``, then refined by a parabola through the best three; fixes slower than
  ``MIN_SPEED_MPS`` (no course) are left out. And the magnitude of its specific force (which
  no rotation changes): |f| of the accelerometers against |dv/dt - g| of the fixes' velocities,
  an instantaneous relation whatever the vehicle (an aircraft's course lags its heading in turn
  entries, its load factor does not). Of the two, the one that fits better gives the offset;
  ``offset_curve`` gives either's whole cost curve.
- Mounting. Levelled at rest (the first ``REST_S`` the vehicle stands, by its GNSS speed and
  quiet gyros: roll and pitch of the IMU
  against a vehicle taken as level there), then the yaw that turns the levelled horizontal
  specific force onto the GNSS's along- and cross-track accelerations (speed rate, and speed
  times course rate) over the first ``MOUNT_S`` of motion (a two-dimensional Procrustes fit;
  on the car drive the first minute gives the yaw to 3.3 deg, ten minutes to 0.03 deg).
  Right for a car or a vessel standing level; an aircraft standing nose-up on its gear gets its
  ground attitude as mounting, which the documentation says.
"""
from __future__ import annotations

import math

import numpy as np

from harness.errors import UserError
from harness.layout import Fix
from harness.units import G0_MPS2

SEARCH_S, STEP_S = 1.0, 0.005
MIN_SPEED_MPS = 3.0
VERTICAL_WINDOW_S = 2.0
MIN_INTERVALS = 20          # course-rate intervals needed for an offset
REST_S, MOUNT_S = 5.0, 600.0
MIN_TURN_RADPS = 0.02       # intervals turning at least this fast carry the offset's information


def _cumulative(t, x):
    """The integral of samples x (n,) over t, trapezoid rule, from t[0]."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))])


def vertical_rate(t, w, f):
    """The gyros' rate about the local vertical (down positive: a right turn is positive), rad/s:
    w resolved along minus the specific force's direction averaged over VERTICAL_WINDOW_S."""
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(VERTICAL_WINDOW_S / dt)))
    k = np.ones(n) / n
    fm = np.stack([np.convolve(f[:, i], k, "same") for i in range(3)], 1)
    down = -fm / np.maximum(np.linalg.norm(fm, axis=1), 1e-9)[:, None]
    return np.einsum("ij,ij->i", w, down)


def _course_rates(fixes):
    """(interval start, end, course rate rad/s) of consecutive valid fixes both faster than
    MIN_SPEED_MPS and no further apart than 1.5 median intervals."""
    g = fixes[fixes[:, Fix.VALID] > 0.5]
    if len(g) < 3:
        return np.empty((0, 3))
    t = g[:, Fix.T]
    speed = np.hypot(g[:, Fix.VN], g[:, Fix.VE])
    chi = np.arctan2(g[:, Fix.VE], g[:, Fix.VN])
    dt = np.diff(t)
    ok = (speed[1:] > MIN_SPEED_MPS) & (speed[:-1] > MIN_SPEED_MPS) & (dt > 0) & (dt <= 1.5 * np.median(dt))
    rate = ((np.diff(chi) + math.pi) % (2 * math.pi) - math.pi) / np.where(dt > 0, dt, 1.0)
    return np.column_stack([t[:-1], t[1:], rate])[ok]


def _force_intervals(fixes):
    """(interval start, end, |dv/dt - g|) of consecutive valid fixes (the specific force's
    magnitude the motion asks for, over each interval; gravity as the normal value there)."""
    g = fixes[fixes[:, Fix.VALID] > 0.5]
    if len(g) < 3:
        return np.empty((0, 3))
    t = g[:, Fix.T]
    dt = np.diff(t)
    ok = (dt > 0) & (dt <= 1.5 * np.median(dt))
    a = np.diff(g[:, Fix.VN:Fix.VD + 1], axis=0) / np.where(dt > 0, dt, 1.0)[:, None]
    a[:, 2] -= G0_MPS2
    return np.column_stack([t[:-1], t[1:], np.linalg.norm(a, axis=1)])[ok]


SIGNALS = ("turn", "force")
MIN_FORCE_STD_MPS2 = 0.3        # |a - g| varying less than this says nothing of the clock


def offset_curve(t, w, f, fixes, signal="turn", search=SEARCH_S, step=STEP_S):
    """(trial offsets, normalised residual of the best fit at each) for the IMU samples (t: the
    IMU's own stamps) and the fixes (on the same clock). ``signal`` turn: the vertical rate
    against the course rate (proportional fit); force: |f| against |dv/dt - g| (affine fit: a
    scale-factor and bias error of the accelerometers are free)."""
    if signal == "turn":
        iv, x_imu = _course_rates(fixes), vertical_rate(t, w, f)
    else:
        iv, x_imu = _force_intervals(fixes), np.linalg.norm(f, axis=1)
    cum = _cumulative(t, x_imu)
    offsets = np.arange(-search, search + 0.5 * step, step)
    iv = iv[(iv[:, 0] - search > t[0]) & (iv[:, 1] + search < t[-1])]
    informative = (np.abs(iv[:, 2]) > MIN_TURN_RADPS).sum() >= MIN_INTERVALS // 2 if signal == "turn" else \
        len(iv) and np.std(iv[:, 2]) >= MIN_FORCE_STD_MPS2
    if len(iv) < MIN_INTERVALS or not informative:
        return None
    y = iv[:, 2]
    cost = np.empty(offsets.size)
    for i, o in enumerate(offsets):
        # the IMU sample stamped s is at s + o on the GNSS's clock: the GNSS interval (a, b) is (a - o, b - o) on its
        x = (np.interp(iv[:, 1] - o, t, cum) - np.interp(iv[:, 0] - o, t, cum)) / (iv[:, 1] - iv[:, 0])
        if signal == "turn":
            r = y - (float(x @ y) / max(float(x @ x), 1e-30)) * x
        else:
            A = np.column_stack([x, np.ones_like(x)])
            r = y - A @ np.linalg.lstsq(A, y, rcond=None)[0]
        cost[i] = float(np.mean(r ** 2)) / float(np.var(y) if signal == "force" else np.mean(y ** 2))
    return offsets, cost


def time_offset(t, w, f, fixes):
    """(offset s to add to the IMU's stamps, {figures}): the minimum of the better-fitting of the
    two signals' cost curves (the turns for a ground vehicle, the load factor for an aircraft that
    manoeuvres), refined by a parabola through its best three points."""
    curves = {s: c for s in SIGNALS if (c := offset_curve(t, w, f, fixes, s)) is not None}
    if not curves:
        raise UserError(f"imu.time_offset_s: auto needs at least {MIN_INTERVALS} GNSS intervals inside the IMU log "
                        f"faster than {MIN_SPEED_MPS:g} m/s, half of them turning, or a specific force that varies by "
                        f"{MIN_FORCE_STD_MPS2:g} m/s^2: this log has neither; give the offset in seconds")
    signal = min(curves, key=lambda s: curves[s][1].min())
    offsets, cost = curves[signal]
    i = int(np.argmin(cost))
    best = float(offsets[i])
    if 0 < i < len(cost) - 1:
        c0, c1, c2 = cost[i - 1], cost[i], cost[i + 1]
        den = c0 - 2 * c1 + c2
        if den > 0:
            best += 0.5 * STEP_S * (c0 - c2) / den
    edge = i in (0, len(cost) - 1)
    return best, {"offset_s": round(best, 4), "signal": signal, "fit_residual": round(float(cost[i]), 4),
                  "residual_at_zero": round(float(np.interp(0.0, offsets, cost)), 4),
                  "search_s": SEARCH_S, "at_search_edge": bool(edge)}


REST_SPEED_MPS, REST_RATE_RADPS = 0.2, 0.05


def _standing(t, w, fixes):
    """IMU samples where the vehicle stands: between two consecutive fixes slower than
    REST_SPEED_MPS, with the gyros under REST_RATE_RADPS."""
    g = fixes[fixes[:, Fix.VALID] > 0.5]
    slow = np.hypot(g[:, Fix.VN], g[:, Fix.VE]) < REST_SPEED_MPS
    both = np.flatnonzero(slow[1:] & slow[:-1])
    out = np.zeros(t.size, bool)
    for k in both:
        lo, hi = np.searchsorted(t, [g[k, Fix.T], g[k + 1, Fix.T]])
        out[lo:hi] = True
    return out & (np.linalg.norm(w, axis=1) < REST_RATE_RADPS)


def mounting(t, w, f, fixes):
    """(roll, pitch, yaw) deg of the IMU -> body rotation (one rotation, imu.mounting_rpy_deg's
    convention), and {figures}."""
    from harness.ins.mechanization import dcm_from_euler, euler_321
    dt = float(np.median(np.diff(t)))
    rest = _standing(t, w, fixes)
    idx = np.flatnonzero(rest)
    if idx.size < int(1.0 / dt):
        raise UserError("imu.mounting_rpy_deg: auto levels the IMU where it stands, and this log never stands for a "
                        "second (GNSS speed under 0.2 m/s, gyros quiet): give the mounting")
    first = idx[idx < idx[0] + int(REST_S / dt)]
    fm = f[first].mean(axis=0)
    # the rotation taking the IMU's mean specific force at rest to (0, 0, -g): level
    up = -fm / np.linalg.norm(fm)                # the IMU's down axis, in IMU axes
    roll = math.atan2(up[1], up[2])
    pitch = -math.asin(max(-1.0, min(1.0, up[0])))
    L = dcm_from_euler(roll, pitch, 0.0)         # IMU axes -> levelled
    g = fixes[fixes[:, Fix.VALID] > 0.5]
    moving = g[np.hypot(g[:, Fix.VN], g[:, Fix.VE]) > MIN_SPEED_MPS]
    if len(moving) < MIN_INTERVALS:
        raise UserError("imu.mounting_rpy_deg: auto turns the IMU onto the GNSS track, and the log moves faster than "
                        f"{MIN_SPEED_MPS:g} m/s at fewer than {MIN_INTERVALS} fixes: give the mounting")
    t0 = moving[0, Fix.T]
    g = g[(g[:, Fix.T] >= t0) & (g[:, Fix.T] <= t0 + MOUNT_S)]
    tg = g[:, Fix.T]
    speed = np.hypot(g[:, Fix.VN], g[:, Fix.VE])
    chi = np.unwrap(np.arctan2(g[:, Fix.VE], g[:, Fix.VN]))
    tm = 0.5 * (tg[1:] + tg[:-1])
    a_along = np.diff(speed) / np.diff(tg)
    a_cross = 0.5 * (speed[1:] + speed[:-1]) * np.diff(chi) / np.diff(tg)
    keep = (speed[1:] > MIN_SPEED_MPS) & (speed[:-1] > MIN_SPEED_MPS)
    fl = f @ L.T                                  # levelled specific force
    cum = [_cumulative(t, fl[:, i]) for i in (0, 1)]
    mean_f = np.stack([(np.interp(tg[1:], t, c) - np.interp(tg[:-1], t, c)) / np.diff(tg) for c in cum], 1)
    A = np.column_stack([a_along, a_cross])[keep]   # body forward, right (a level vehicle)
    B = mean_f[keep]                                 # levelled IMU x, y
    # the yaw psi with B ~ R(-psi) A: the IMU's x axis psi to the right of the vehicle's forward
    s = float(np.sum(A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]))
    c = float(np.sum(A[:, 0] * B[:, 0] + A[:, 1] * B[:, 1]))
    yaw = math.atan2(-s, c)
    M = dcm_from_euler(0.0, 0.0, yaw) @ L        # IMU -> levelled -> body
    r, p, y = euler_321(M)
    res = B - A @ np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    return tuple(math.degrees(v) for v in (r, p, y)), {
        "mounting_rpy_deg": [round(math.degrees(v), 3) for v in (r, p, y)], "rest_s": round(first.size * dt, 2),
        "track_fit_rms_mps2": round(float(np.sqrt(np.mean(np.sum(res ** 2, 1)))), 4), "intervals": int(keep.sum()),
        "level_g_mps2": round(float(np.linalg.norm(fm)), 4), "g_mps2": G0_MPS2, "t_s": round(float(tm[0]), 3)}
