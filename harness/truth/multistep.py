"""JSBSim's integration rules, as the truth conventions and the continuity check need them.

FGPropagate advances each state with a linear multistep rule chosen by a property
(``simulation/integrator/{rate,position}/{rotational,translational}``, JSBSim's eIntegrateType):
x_k+1 = x_k + dt sum_j c_j xdot_k-j. Defaults: rectangular Euler for attitude, Adams-Bashforth 2
for velocity, 3 for position. Past derivatives start equal to the first one (JSBSim fills its
history at initialisation).

- ``convert`` turns a step's body rate and specific force into what JSBSim applies over the
  step under the rules in force (truth/jsbsim.py): the rate the attitude rule integrates, the
  force the velocity rule integrates, each past force turned exactly into the step's axes.
- ``Continuity`` checks each step of the ECI position and velocity against the rule that made it.
  What the rule does not explain was set from outside the equations of motion: a re-trim, a
  reset, a script setting position or velocity, a centre of gravity moved by a mass change. It
  gives the first such step, so that the truth ends there instead of passing the jump off as
  navigation error.

Both run as numba kernels over a chunk's rows, with their few rows of history kept between chunks.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from harness.units import FT_TO_M

# eIntegrateType -> (name, coefficients on xdot_k, xdot_k-1, ...)
RULES = {
    1: ("rectangular Euler", (1.0,)),
    2: ("trapezoidal", (0.5, 0.5)),
    3: ("Adams-Bashforth 2", (1.5, -0.5)),
    4: ("Adams-Bashforth 3", (23 / 12, -16 / 12, 5 / 12)),
    5: ("Adams-Bashforth 4", (55 / 24, -59 / 24, 37 / 24, -9 / 24)),
    9: ("Adams-Bashforth 5", (1901 / 720, -2774 / 720, 2616 / 720, -1274 / 720, 251 / 720)),
}
DEPTH = max(len(c) for _, c in RULES.values())
JUMP_POSITION_M = 1e-3          # per step beyond the rule: far above rounding (1e-9 m), below any real jump
JUMP_VELOCITY_MPS = 1e-3
COEF = np.zeros((10, DEPTH))    # by rule id; ids without a multistep form (0, 6-8) as rectangular Euler
COEF[:, 0] = 1.0
for _kind, (_, _c) in RULES.items():
    COEF[_kind, :] = 0.0
    COEF[_kind, :len(_c)] = _c


def rule_name(kind):
    return RULES[int(kind)][0] if int(kind) in RULES else f"JSBSim integrator {int(kind)}"


@njit(cache=True)
def _turn(vx, vy, vz, ax, ay, az):
    """v resolved in axes turned by the rotation vector a: exp(-[a x]) v, exact."""
    th2 = ax * ax + ay * ay + az * az
    if th2 < 1e-16:
        s, c = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s, c = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    cx, cy, cz = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx          # a x v
    ccx, ccy, ccz = ay * cz - az * cy, az * cx - ax * cz, ax * cy - ay * cx      # a x (a x v)
    return vx - s * cx + c * ccx, vy - s * cy + c * ccy, vz - s * cz + c * ccz


@njit(cache=True)
def _effective(f, w, rule_att, rule_vel, dt, coef, hist_f, hist_w, hist_a, out_f, out_w):
    """Per row k: w_eff = sum_j c_j w_k-j scaled so that one step turns the body by
    2 atan(|w_eff| dt / 2) (rectangular Euler then normalisation); f_eff = sum_j c_j f_k-j, each
    f_k-j turned into b_k by the rotations of the steps between, then seen in the mid-step axes.
    hist_*: the DEPTH rows before (oldest first) of the raw f and w and of the step rotations."""
    d = hist_f.shape[0]
    for k in range(f.shape[0]):
        ca = coef[int(rule_att[k])]
        wx, wy, wz = ca[0] * w[k, 0], ca[0] * w[k, 1], ca[0] * w[k, 2]
        for j in range(1, d):
            if ca[j] != 0.0:
                wx += ca[j] * hist_w[d - j, 0]
                wy += ca[j] * hist_w[d - j, 1]
                wz += ca[j] * hist_w[d - j, 2]
        x = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
        if x > 1e-9:
            sc = 2.0 * math.atan(0.5 * x) / x
            wx, wy, wz = wx * sc, wy * sc, wz * sc
        cv = coef[int(rule_vel[k])]
        fx, fy, fz = cv[0] * f[k, 0], cv[0] * f[k, 1], cv[0] * f[k, 2]
        tx = ty = tz = 0.0
        for j in range(1, d):
            if cv[j] == 0.0:
                break
            tx, ty, tz = tx + hist_a[d - j, 0], ty + hist_a[d - j, 1], tz + hist_a[d - j, 2]
            px, py, pz = _turn(hist_f[d - j, 0], hist_f[d - j, 1], hist_f[d - j, 2], tx, ty, tz)
            fx, fy, fz = fx + cv[j] * px, fy + cv[j] * py, fz + cv[j] * pz
        ax, ay, az = wx * dt, wy * dt, wz * dt
        out_f[k, 0], out_f[k, 1], out_f[k, 2] = _turn(fx, fy, fz, 0.5 * ax, 0.5 * ay, 0.5 * az)
        out_w[k, 0], out_w[k, 1], out_w[k, 2] = wx, wy, wz
        for j in range(d - 1):
            for i in range(3):
                hist_f[j, i], hist_w[j, i], hist_a[j, i] = hist_f[j + 1, i], hist_w[j + 1, i], hist_a[j + 1, i]
        for i in range(3):
            hist_f[d - 1, i], hist_w[d - 1, i] = f[k, i], w[k, i]
        hist_a[d - 1, 0], hist_a[d - 1, 1], hist_a[d - 1, 2] = ax, ay, az


class Effective:
    """The history ``convert`` makes each chunk's force and rate effective with, in flight order
    (its kernel changes it in place): before the first row JSBSim's history holds the first
    row's force and rate, and no rotation."""

    def __init__(self, dt):
        self.dt = dt
        self.hist = None

    def start(self, f, w):
        """The history before the first row, of its force and rate (SI, body axes)."""
        self.hist = (np.repeat(f[:1], DEPTH, axis=0), np.repeat(w[:1], DEPTH, axis=0), np.zeros((DEPTH, 3)))


def convert(raw, si, effective, f_col, w_col, att_col, vel_col, out):
    """``to_si`` of raw rows into ``out`` (``si``: its arguments between raw and out), then their
    effective force and rate (``_effective``, the history in ``effective``) in out's force and
    rate columns (from f_col and w_col, three each) with the rules in raw's columns att_col and
    vel_col, in one kernel (the lockstep converts four rows at a time). Returns to_si's bad row
    (then nothing is made effective)."""
    if effective.hist is None:                     # the first rows start the history
        bad = to_si(raw, *si, out)
        if bad >= 0:
            return bad
        effective.start(out[:, f_col:f_col + 3], out[:, w_col:w_col + 3])
    return _convert(raw, *si, out, f_col, w_col, att_col, vel_col, effective.dt, COEF, *effective.hist)


@njit(cache=True)
def _convert(raw, t0, n_truth, ft_cols, f_cols, mass_col, f_scale, ft_to_m, air_from, air_scale, h_min, out, f_col,
             w_col, att_col, vel_col, dt, coef, hist_f, hist_w, hist_a):
    bad = to_si(raw, t0, n_truth, ft_cols, f_cols, mass_col, f_scale, ft_to_m, air_from, air_scale, h_min, out)
    if bad >= 0:
        return bad
    out_f, out_w = np.empty((raw.shape[0], 3)), np.empty((raw.shape[0], 3))
    _effective(out[:, f_col:f_col + 3].copy(), out[:, w_col:w_col + 3].copy(), raw[:, att_col].copy(),
               raw[:, vel_col].copy(), dt, coef, hist_f, hist_w, hist_a, out_f, out_w)
    out[:, f_col:f_col + 3] = out_f
    out[:, w_col:w_col + 3] = out_w
    return -1


@njit(cache=True)
def _first_jump(r, v, a, dt, rule_pos, rule_vel, coef, hist_v, hist_a, last_r, tol_r, tol_v, res):
    """The first row whose step from the row before is not the rules' (res: position and velocity
    residuals, same units as r and v), else -1. hist_v, hist_a: v and a of the DEPTH rows up to
    the one before (newest last); last_r its position. All updated as the rows pass."""
    d = hist_v.shape[0]
    for k in range(r.shape[0]):
        cp, cv = coef[int(rule_pos[k])], coef[int(rule_vel[k])]
        er = ev = 0.0
        for i in range(3):
            rp, vp = last_r[i], hist_v[d - 1, i]
            for j in range(d):
                rp += dt * cp[j] * hist_v[d - 1 - j, i]
                vp += dt * cv[j] * hist_a[d - 1 - j, i]
            er += (r[k, i] - rp) ** 2
            ev += (v[k, i] - vp) ** 2
        er, ev = math.sqrt(er), math.sqrt(ev)
        if er > tol_r or ev > tol_v:
            res[0], res[1] = er, ev
            return k
        for j in range(d - 1):
            for i in range(3):
                hist_v[j, i], hist_a[j, i] = hist_v[j + 1, i], hist_a[j + 1, i]
        for i in range(3):
            hist_v[d - 1, i], hist_a[d - 1, i], last_r[i] = v[k, i], a[k, i], r[k, i]
    return -1


class Continuity:
    """``check`` each chunk of ECI rows in flight order; it returns the first row whose step from
    the row before is not JSBSim's rule, else None."""

    def __init__(self):
        self.state = None           # (hist_v, hist_a, last_r), ft, ft/s, ft/s^2

    def check(self, r_ft, v_fps, a_fps2, dt, rule_pos, rule_vel):
        """Rows (K, 3) of ECI position, velocity and acceleration (JSBSim's ``uidot``), and the
        rule ids in force at each row. Returns (row, position residual m, velocity residual m/s)
        of the first unexplained step, or None."""
        offset = 0
        if self.state is None:
            if r_ft.shape[0] == 0:
                return None
            # the first row starts the record; before it, JSBSim's history repeats it
            self.state = (np.repeat(v_fps[:1], DEPTH, axis=0).copy(), np.repeat(a_fps2[:1], DEPTH, axis=0).copy(),
                          r_ft[0].copy())
            r_ft, v_fps, a_fps2, rule_pos, rule_vel = r_ft[1:], v_fps[1:], a_fps2[1:], rule_pos[1:], rule_vel[1:]
            offset = 1
        if r_ft.shape[0] == 0:
            return None
        res = np.zeros(2)
        k = _first_jump(np.ascontiguousarray(r_ft, dtype=float), np.ascontiguousarray(v_fps, dtype=float),
                        np.ascontiguousarray(a_fps2, dtype=float), dt, np.ascontiguousarray(rule_pos, dtype=float),
                        np.ascontiguousarray(rule_vel, dtype=float), COEF, *self.state,
                        JUMP_POSITION_M / FT_TO_M, JUMP_VELOCITY_MPS / FT_TO_M, res)
        if k < 0:
            return None
        return offset + k, float(res[0] * FT_TO_M), float(res[1] * FT_TO_M)


@njit(cache=True)
def to_si(raw, t0, n_truth, ft_cols, f_cols, mass_col, f_scale, ft_to_m, air_from, air_scale, h_min, out):
    """Raw JSBSim rows into truth rows (truth/jsbsim.py ``convert``), every column as its numpy
    form computes it (the same bits), in one pass: time less t0, the feet columns in metres, the
    force columns over the mass times f_scale, the air columns (``air_from`` on, in out after
    n_truth) times their scales. Returns the first row that is not finite or lies below h_min
    (column 3 of out: the height), else -1."""
    n_air = air_scale.shape[0]
    for k in range(raw.shape[0]):
        for c in range(n_truth):
            out[k, c] = raw[k, c]
        out[k, 0] = raw[k, 0] - t0
        for c in ft_cols:
            out[k, c] = raw[k, c] * ft_to_m
        for c in f_cols:
            out[k, c] = raw[k, c] / raw[k, mass_col] * f_scale
        for c in range(n_air):
            out[k, n_truth + c] = raw[k, air_from + c] * air_scale[c]
    for k in range(raw.shape[0]):
        if not out[k, 3] >= h_min:
            return k
        for c in range(out.shape[1]):
            if not math.isfinite(out[k, c]):
                return k
    return -1
