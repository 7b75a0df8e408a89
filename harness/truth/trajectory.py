"""Truth from a trajectory file, by inverse kinematics.

A trajectory is epochs of position, NED velocity and attitude: truth.csv's columns (with their
header), or Groves' profile format (no header: t, lat deg, lon deg, height m, vN, vE, vD m/s,
roll, pitch, yaw deg). For each step k -> k+1 the body rate and specific force are the ones that
carry the INS of ins/mechanization.py exactly from epoch k to epoch k+1:

- rotation: C_k+1 = exp(-[w_in dt]) C_k exp([a]) gives a = log(C_k^T exp([w_in dt]) C_k+1),
  w_in at the step's midpoint; the row's rate is a / dt (the ideal IMU then hands the INS's
  coning algorithm exactly this rotation, see sensors/imu.py);
- velocity: v_k+1 = v_k + (I - [w_in dt / 2]) C_k s + (g - (2 w_ie + w_en) x v) dt at the
  midpoint gives the sculling-corrected increment s; the sculling relation
  s = u + theta x u / 2 + (theta_prev x u + u_prev x theta) / 12 is linear in the raw increment
  u, which is solved step by step. The row's specific force is u / dt.

The INS fed these increments reproduces the file's velocity and attitude to rounding and its
position to the consistency of the file's own positions with its velocities.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from harness.errors import UserError
from harness.ins import earth
from harness.ins.mechanization import dcm_from_euler
from harness.layout import TRUTH_COLS, TRUTH_F, TRUTH_NAV9, TRUTH_W, Truth
from harness.specs import TrajectorySpec
from harness.truth.replay import RecordedTruth
from harness.units import DEG_TO_RAD, G0_MPS2

TRUTH_HEADER = TRUTH_COLS
# a trajectory array's columns: t, then the Nav9 row (degrees become radians on reading)
TRAJ_T, TRAJ_LAT, TRAJ_LON, TRAJ_H, TRAJ_V, TRAJ_ROLL, TRAJ_PITCH, TRAJ_YAW = 0, 1, 2, 3, slice(4, 7), 7, 8, 9
TRAJ_DEG = [TRAJ_LAT, TRAJ_LON, TRAJ_ROLL, TRAJ_PITCH, TRAJ_YAW]


def read(path, where="truth.file", rezero=True):
    """(N, 10) t, lat, lon (rad), h, vN, vE, vD, roll, pitch, yaw (rad), checked; t from 0
    (``rezero``: a trajectory flown as truth) or as the file has it (a log's reference)."""
    from pathlib import Path

    from harness import tables
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{where}: file not found: {path}")
    what = "a trajectory (truth.csv's columns, or Groves' 10 columns)"
    nums, lines = tables.lines_of(p, what)
    if not lines:
        raise UserError(f"{path}: empty; {what} needs at least 3 epochs")
    header = tables.split(lines[0], ",")
    skip = 1 if any(c.strip().isalpha() or "_" in c for c in header) else 0
    if skip:
        missing = [c for c in TRUTH_HEADER if c not in header]
        if missing:
            raise UserError(f"{path}: missing column(s) {', '.join(missing)}; a trajectory has truth.csv's columns "
                            f"({', '.join(TRUTH_HEADER)}) or Groves' 10 columns without a header")
        cols = [header.index(c) for c in TRUTH_HEADER]
    else:
        cols = list(range(10))
    a, nums = tables.parse(p, what, nums[skip:], lines[skip:], cols, TRUTH_HEADER, ",", min_rows=3)
    tables.within(p, a[:, TRAJ_LAT], nums, TRUTH_HEADER[TRAJ_LAT], -90, 90, "deg")
    tables.within(p, a[:, TRAJ_H], nums, TRUTH_HEADER[TRAJ_H], -1000, 1e5, "m")
    tables.within(p, np.abs(a[:, TRAJ_V]), nums, "velocity", 0, 1e4, "m/s")
    tables.increasing(p, a[:, TRAJ_T], nums, TRUTH_HEADER[TRAJ_T])
    dt = np.diff(a[:, 0])
    step = np.median(dt)
    if np.any(np.abs(dt - step) > 1e-3 * step):
        i = int(np.argmax(np.abs(dt - step) > 1e-3 * step)) + 1
        raise UserError(f"{path}: epochs are not evenly spaced ({dt[i - 1]:g} s after t = {a[i - 1, 0]:g} s, the "
                        f"rest {step:g} s); resample it to one rate")
    a[:, TRAJ_DEG] *= DEG_TO_RAD
    if rezero:
        a[:, TRAJ_T] -= a[0, TRAJ_T]
    return a


def inverse_kinematics(traj, gravity_model=earth.GRAVITY_J2):
    """Truth rows (N, Truth.N) whose rates and specific forces carry the INS along ``traj``."""
    n = traj.shape[0]
    dt = float(np.median(np.diff(traj[:, TRAJ_T])))
    lat, h, v = traj[:, TRAJ_LAT], traj[:, TRAJ_H], traj[:, TRAJ_V]
    from scipy.spatial.transform import Rotation          # for trajectory files only (0.3 s to import)
    C = dcm_from_euler(traj[:, TRAJ_ROLL], traj[:, TRAJ_PITCH], traj[:, TRAJ_YAW])
    lat_m, h_m = 0.5 * (lat[:-1] + lat[1:]), 0.5 * (h[:-1] + h[1:])
    v_m = 0.5 * (v[:-1] + v[1:])
    r_n, r_e = earth.radii_vec(lat_m)
    w_ie = np.stack([earth.OMEGA_IE * np.cos(lat_m), np.zeros_like(lat_m), -earth.OMEGA_IE * np.sin(lat_m)], 1)
    w_en = np.stack([v_m[:, 1] / (r_e + h_m), -v_m[:, 0] / (r_n + h_m), -v_m[:, 1] * np.tan(lat_m) / (r_e + h_m)], 1)
    w_in = (w_ie + w_en) * dt
    g = np.array([earth.gravity_n_py(a, b, gravity_model) for a, b in zip(lat_m, h_m)])
    # rotation of each step
    R = Rotation.from_matrix(np.einsum("kji,kjl->kil", C[:-1], Rotation.from_rotvec(w_in).as_matrix() @ C[1:]))
    alpha = R.as_rotvec()
    # the INS's coning-corrected rotation equals alpha when the IMU gives theta (sensors/imu.py)
    prev = np.vstack([np.zeros((1, 3)), alpha[:-1]])
    theta = alpha - np.cross(prev, alpha) / 12.0
    # sculling-corrected increment in body axes
    dvn = v[1:] - v[:-1] - (g - np.cross(2 * w_ie + w_en, v_m)) * dt
    # (I - [w_in/2]x)^-1 x ~ x + [w_in/2]x x (second order is below 1e-12 here)
    half = 0.5 * w_in
    x = dvn + np.cross(half, dvn) + np.cross(half, np.cross(half, dvn))
    s = np.einsum("kji,kj->ki", C[:-1], x)
    u = _unscull(theta, s)
    rows = np.zeros((n, Truth.N))
    rows[:, Truth.T] = traj[:, TRAJ_T]
    rows[:, TRUTH_NAV9] = traj[:, TRAJ_LAT:TRAJ_YAW + 1]
    rows[:-1, TRUTH_W] = alpha / dt
    rows[:-1, TRUTH_F] = u / dt
    rows[-1, TRUTH_W], rows[-1, TRUTH_F] = rows[-2, TRUTH_W], rows[-2, TRUTH_F]
    return rows, 1.0 / dt


@njit(cache=True)
def _unscull(theta, s):
    """Solve s = u + th x u / 2 + (th_prev x u + u_prev x th) / 12 for u, step by step."""
    n = theta.shape[0]
    u = np.zeros((n, 3))
    tp = np.zeros(3)
    up = np.zeros(3)
    M = np.empty((3, 3))
    b = np.empty(3)
    for k in range(n):
        t = theta[k]
        # M = I + [t/2 + tp/12]x
        a0, a1, a2 = 0.5 * t[0] + tp[0] / 12.0, 0.5 * t[1] + tp[1] / 12.0, 0.5 * t[2] + tp[2] / 12.0
        M[0, 0], M[0, 1], M[0, 2] = 1.0, -a2, a1
        M[1, 0], M[1, 1], M[1, 2] = a2, 1.0, -a0
        M[2, 0], M[2, 1], M[2, 2] = -a1, a0, 1.0
        b[0] = s[k, 0] - (up[1] * t[2] - up[2] * t[1]) / 12.0
        b[1] = s[k, 1] - (up[2] * t[0] - up[0] * t[2]) / 12.0
        b[2] = s[k, 2] - (up[0] * t[1] - up[1] * t[0]) / 12.0
        x = np.linalg.solve(M, b)
        for i in range(3):
            u[k, i] = x[i]
            tp[i] = t[i]
            up[i] = x[i]
    return u


# what the implied IMU may reach: beyond WARN a warning naming the epoch (a jump in the file, most
# likely: no airframe or IMU sees it), beyond REFUSE exit 2 (the file cannot be a motion)
F_WARN_MPS2, F_REFUSE_MPS2 = 10.0 * G0_MPS2, 100.0 * G0_MPS2
W_WARN_RADPS, W_REFUSE_RADPS = 400.0 * DEG_TO_RAD, 5000.0 * DEG_TO_RAD


def physical(rows, name):
    """Warnings (a list) for the epochs whose implied specific force or rate is beyond what an
    airframe and its IMU see; UserError beyond what any motion could be."""
    out = []
    for what, cols, warn, refuse, unit, scale in (("specific force", TRUTH_F, F_WARN_MPS2, F_REFUSE_MPS2, "g", G0_MPS2),
                                                  ("body rate", TRUTH_W, W_WARN_RADPS, W_REFUSE_RADPS, "deg/s",
                                                   DEG_TO_RAD)):
        mag = np.linalg.norm(rows[:, cols], axis=1)
        k = int(np.argmax(mag))
        if mag[k] > refuse:
            raise UserError(f"truth.file: {name}: the {what} the file implies reaches {mag[k] / scale:.3g} {unit} at "
                            f"t = {rows[k, Truth.T]:g} s (at most {refuse / scale:g} {unit}): its positions, "
                            "velocities or attitudes jump there")
        over = np.flatnonzero(mag > warn)
        if over.size:
            out.append(f"truth.file: {name}: the {what} the file implies reaches {mag[k] / scale:.3g} {unit} at t = "
                       f"{rows[k, Truth.T]:g} s ({over.size} epoch(s) above {warn / scale:g} {unit}, the first at t = "
                       f"{rows[over[0], Truth.T]:g} s): a jump in the file, most likely; the IMU is fed it")
    return out


def load(spec: TrajectorySpec):
    """The trajectory source as recorded truth (replayed by truth/replay.py)."""
    traj = read(spec.file, "truth.file")
    rows, rate = inverse_kinematics(traj, spec.gravity_model)
    return RecordedTruth(rows, rate, ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                         f"trajectory {spec.file.name} ({traj[-1, TRAJ_T]:.0f} s at {rate:g} Hz)", "trajectory",
                         None, True, tuple(physical(rows, spec.file.name)))
