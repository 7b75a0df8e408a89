"""JSBSim's integration rules, as the truth conventions and the continuity check need them.

FGPropagate advances each state with a linear multistep rule chosen by a property
(``simulation/integrator/{rate,position}/{rotational,translational}``, JSBSim's eIntegrateType):
x_k+1 = x_k + dt sum_j c_j xdot_k-j. Defaults: rectangular Euler for attitude, Adams-Bashforth 2
for velocity, 3 for position. Past derivatives start equal to the first one (JSBSim fills its
history at initialisation).

- ``Past`` keeps the last rows of a quantity from chunk to chunk; ``combine`` gives
  sum_j c_j x_k-j per row: the effective specific force and rate of a step (truth/jsbsim.py)
  under whichever rule a script selects.
- ``Continuity`` checks each step of the ECI position and velocity against the rule that made it.
  What the rule does not explain was set from outside the equations of motion: a re-trim, a
  reset, a script setting position or velocity, a centre of gravity moved by a mass change. It
  gives the first such step, so that the truth ends there instead of passing the jump off as
  navigation error.
"""
from __future__ import annotations

import numpy as np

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


def rule_name(kind):
    return RULES[int(kind)][0] if int(kind) in RULES else f"JSBSim integrator {int(kind)}"


def coefficients(kinds):
    """(K, DEPTH) coefficients for the rule id of each row (ids without a multistep form: Euler)."""
    kinds = np.asarray(kinds)
    out = np.zeros((kinds.shape[0], DEPTH))
    for kind in np.unique(kinds):
        c = RULES.get(int(kind), RULES[1])[1]
        out[kinds == kind, :len(c)] = c
    return out


class Past:
    """The last DEPTH rows of a (K, 3) quantity, oldest first; before the first row, the first row
    repeated (JSBSim's initial history) or zeros."""

    def __init__(self, zero=False):
        self.rows = None
        self.zero = zero            # before the first row: zeros instead

    def full(self, x):
        """DEPTH past rows then x."""
        if self.rows is None:
            self.rows = np.zeros((DEPTH, x.shape[1])) if self.zero else np.repeat(x[:1], DEPTH, axis=0)
        return np.concatenate([self.rows, x])

    def keep(self, full):
        self.rows = full[-DEPTH:].copy()


def combine(full, kinds):
    """sum_j c_j x_k-j for the last K rows of ``full`` (``Past.full``), K = len(kinds)."""
    c = coefficients(kinds)
    k = c.shape[0]
    out = np.zeros((k, full.shape[1]))
    for j in range(DEPTH):
        if np.any(c[:, j]):
            out += c[:, j:j + 1] * full[DEPTH - j:DEPTH - j + k]
    return out


class Continuity:
    """``check`` each chunk of ECI rows in flight order; it returns the first row whose step from
    the row before is not JSBSim's rule, else None."""

    def __init__(self):
        self.last = None        # (r, v, a) of the last row seen, ft, ft/s, ft/s^2
        self.v_past, self.a_past = Past(), Past()

    def check(self, r_ft, v_fps, a_fps2, dt, rule_pos, rule_vel):
        """Rows (K, 3) of ECI position, velocity and acceleration (JSBSim's ``uidot``), and the
        rule ids in force at each row. Returns (row, position residual m, velocity residual m/s)
        of the first unexplained step, or None."""
        offset = 0
        if self.last is None and r_ft.shape[0]:
            # the first row starts the record; before it, JSBSim's history repeats it
            self.last = (r_ft[0], v_fps[0], a_fps2[0])
            self.v_past.rows = np.repeat(v_fps[:1], DEPTH, axis=0)
            self.a_past.rows = np.repeat(a_fps2[:1], DEPTH, axis=0)
            r_ft, v_fps, a_fps2 = r_ft[1:], v_fps[1:], a_fps2[1:]
            rule_pos, rule_vel = rule_pos[1:], rule_vel[1:]
            offset = 1
        if r_ft.shape[0] == 0:
            return None
        # step k goes from the row before (the previous chunk's last for k = 0) to row k
        r0, v0, a0 = self.last
        base_r, base_v, base_a = (np.vstack([x0, x[:-1]]) for x0, x in ((r0, r_ft), (v0, v_fps), (a0, a_fps2)))
        fv, fa = self.v_past.full(base_v), self.a_past.full(base_a)
        r_pred = base_r + dt * combine(fv, rule_pos)
        v_pred = base_v + dt * combine(fa, rule_vel)
        self.v_past.keep(fv)
        self.a_past.keep(fa)
        self.last = (r_ft[-1], v_fps[-1], a_fps2[-1])
        er = np.linalg.norm(r_ft - r_pred, axis=1) * FT_TO_M
        ev = np.linalg.norm(v_fps - v_pred, axis=1) * FT_TO_M
        bad = np.flatnonzero((er > JUMP_POSITION_M) | (ev > JUMP_VELOCITY_MPS))
        if bad.size == 0:
            return None
        i = bad[0]
        return offset + i, float(er[i]), float(ev[i])
