"""Grading an estimate against the truth, chunk by chunk: errors, sigmas and NEES.

- errors (layout.Err9): position in NED metres, NED velocity, Euler-angle differences wrapped
  to +/-pi (nav minus truth);
- sigmas: the square roots of the covariance's diagonal, the attitude ones as Euler-angle
  sigmas J P_psi J^T with J = d(euler)/d(psi) by central differences;
- NEES of position, velocity and attitude (9 dof) with the attitude error psi from the
  rotations, C_est = (I - [psi x]) C_true; where the reference has no attitude (a recorded RTK
  reference), of position and velocity (6 dof), and of position alone (3 dof) where it has no
  velocity either: each row's dof beside it. NaN where the reference has no position or the
  navigator has not started.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numba import njit

from harness.ins import earth
from harness.ins.mechanization import dcm_from_euler_into
from harness.layout import ATT, POS, VEL, Err9, Nav9

ERR9_N = int(Err9.SIZE)          # numba allocates with plain ints
REF_VAR_N = int(Err9.ROLL)       # a reference's own variances: position (NED) and velocity
_NO_REF_VAR = np.zeros((0, REF_VAR_N))    # an exact reference (truth): nothing added, nothing allocated


wrap = earth.wrap_pi


def errors(nav, truth):
    """nav minus truth (c, Err9)."""
    err = np.empty((nav.shape[0], Err9.SIZE))
    err[:, POS] = earth.ned_error_m(nav[:, Nav9.LAT], nav[:, Nav9.LON], nav[:, Nav9.H],
                                    truth[:, Nav9.LAT], truth[:, Nav9.LON], truth[:, Nav9.H])
    err[:, VEL] = nav[:, VEL] - truth[:, VEL]
    err[:, ATT] = wrap(nav[:, ATT] - truth[:, ATT])
    return err


def grade(nav, truth, P9, truth_var=None):
    """(err (c, 9), sig (c, 9), nees (c,), nees_dof (c,)) of a chunk; sig and nees NaN without a
    covariance; nees_dof 9, 6 or 3 by what the truth of the row has (0: no NEES). ``truth_var``
    (c, 6): the reference's own variances of position (NED, m^2) and velocity, where it is a
    measurement (GNSS fixes): the NEES is of the estimate minus the reference, whose covariance
    is the estimate's plus the reference's."""
    c = nav.shape[0]
    err = errors(nav, truth)
    sig = np.full((c, Err9.SIZE), np.nan)
    nees = np.full(c, np.nan)
    dof = np.zeros(c, np.int8)
    if P9 is not None:
        tv = np.ascontiguousarray(truth_var, float) if truth_var is not None else _NO_REF_VAR
        _sigmas_nees(nav, truth, P9, tv, err, sig, nees, dof)
    return err, sig, nees, dof


@njit(cache=True)
def _rotvec(R):
    """The rotation vector of the (3, 3) rotation R, through its quaternion (Shepperd)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr >= max(R[0, 0], R[1, 1], R[2, 2]):
        w = 0.5 * math.sqrt(1.0 + tr)
        x, y, z = (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        x = 0.5 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, y, z = (R[2, 1] - R[1, 2]) / (4 * x), (R[0, 1] + R[1, 0]) / (4 * x), (R[0, 2] + R[2, 0]) / (4 * x)
    elif R[1, 1] >= R[2, 2]:
        y = 0.5 * math.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        w, x, z = (R[0, 2] - R[2, 0]) / (4 * y), (R[0, 1] + R[1, 0]) / (4 * y), (R[1, 2] + R[2, 1]) / (4 * y)
    else:
        z = 0.5 * math.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        w, x, y = (R[1, 0] - R[0, 1]) / (4 * z), (R[0, 2] + R[2, 0]) / (4 * z), (R[1, 2] + R[2, 1]) / (4 * z)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    f = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0 / w
    return x * f, y * f, z * f


@njit(cache=True)
def _quad_inv(P, e, L):
    """e^T P^-1 e through the Cholesky factor L of P (both L and e overwritten); NaN when P is
    not positive definite (a state with no uncertainty at all: its NEES is not defined)."""
    n = e.size
    for j in range(n):
        s = P[j, j]
        for q in range(j):
            s -= L[j, q] * L[j, q]
        if not s > 1e-300:
            return np.nan
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = P[i, j]
            for q in range(j):
                s -= L[i, q] * L[j, q]
            L[i, j] = s / L[j, j]
    v = 0.0
    for i in range(n):                     # y = L^-1 e in place of e, and e^T P^-1 e = y^T y
        s = e[i]
        for q in range(i):
            s -= L[i, q] * e[q]
        e[i] = s / L[i, i]
        v += e[i] * e[i]
    return v


@njit(cache=True)
def _finite(row, lo, hi):
    for i in range(lo, hi):
        if not math.isfinite(row[i]):
            return False
    return True


@njit(cache=True)
def _sigmas_nees(nav, truth, P9, truth_var, err, sig, nees, dof):
    """Per row with a finite estimate and covariance: the sigmas (Euler-angle ones through the
    Jacobian of the angles to a small rotation of C_est in the navigation frame) and the NEES of what the
    truth has: (dr, dv, psi) with psi from C_true C_est^T where it is whole, (dr, dv) where it
    has no attitude, dr where it has position alone."""
    C = np.empty((3, 3))
    Ct = np.empty((3, 3))
    Rd = np.empty((3, 3))
    J = np.empty((3, 3))
    e = np.empty(ERR9_N)
    L = np.empty((ERR9_N, ERR9_N))
    Pk = np.empty((ERR9_N, ERR9_N))
    for k in range(nav.shape[0]):
        ok = True
        for i in range(Nav9.N):
            if not math.isfinite(nav[k, i]):
                ok = False
        for i in range(Err9.SIZE):
            for j in range(Err9.SIZE):
                if not math.isfinite(P9[k, i, j]):
                    ok = False
        if not ok:
            continue
        for i in range(Err9.SIZE):
            sig[k, i] = math.sqrt(max(P9[k, i, i], 0.0))
        # the Euler angles' Jacobian to the small rotation -psi in the navigation frame (C' = exp([d x]) C,
        # d = -psi): d(roll, pitch, yaw) = -A d, A from the Euler rates' kinematics (Groves eq. 2.58)
        cy, sy = math.cos(nav[k, Nav9.YAW]), math.sin(nav[k, Nav9.YAW])
        cp, tp = math.cos(nav[k, Nav9.PITCH]), math.tan(nav[k, Nav9.PITCH])
        J[0, 0], J[0, 1], J[0, 2] = -cy / cp, -sy / cp, 0.0
        J[1, 0], J[1, 1], J[1, 2] = sy, -cy, 0.0
        J[2, 0], J[2, 1], J[2, 2] = -tp * cy, -tp * sy, -1.0
        dcm_from_euler_into(nav[k, Nav9.ROLL], nav[k, Nav9.PITCH], nav[k, Nav9.YAW], C)
        for r in range(3):
            s = 0.0
            for a_ in range(3):
                for b_ in range(3):
                    s += J[r, a_] * P9[k, Err9.ROLL + a_, Err9.ROLL + b_] * J[r, b_]
            sig[k, Err9.ROLL + r] = math.sqrt(max(s, 0.0))
        if not _finite(truth[k], Nav9.LAT, Nav9.H + 1):
            continue
        M = P9[k]
        if truth_var.shape[0]:               # the covariance of nav - truth: the reference's own variance added
            for i in range(ERR9_N):
                for j in range(ERR9_N):
                    Pk[i, j] = P9[k, i, j]
            for i in range(REF_VAR_N):
                if math.isfinite(truth_var[k, i]):
                    Pk[i, i] += truth_var[k, i]
            M = Pk
        n = Err9.VN
        if _finite(truth[k], Nav9.VN, Nav9.VD + 1):
            n = Err9.ROLL
            if _finite(truth[k], Nav9.ROLL, Nav9.YAW + 1):
                n = ERR9_N
        if n < ERR9_N:                       # no attitude (or velocity) in the truth: the blocks it has
            for i in range(n):
                e[i] = err[k, i]
            nees[k] = _quad_inv(M[:n, :n], e[:n], L[:n, :n])
            dof[k] = n
            continue
        dcm_from_euler_into(truth[k, Nav9.ROLL], truth[k, Nav9.PITCH], truth[k, Nav9.YAW], Ct)
        for r in range(3):
            for q in range(3):
                Rd[r, q] = Ct[r, 0] * C[q, 0] + Ct[r, 1] * C[q, 1] + Ct[r, 2] * C[q, 2]   # C_true C_est^T
        for i in range(Err9.ROLL):
            e[i] = err[k, i]
        e[Err9.ROLL], e[Err9.PITCH], e[Err9.YAW] = _rotvec(Rd)
        nees[k] = _quad_inv(M, e, L)
        dof[k] = ERR9_N


@dataclass
class Report:
    """What the sinks get for the epochs of a chunk (epoch 0 is a report of its own)."""
    k0: int                            # the epochs are k0+1 .. k0+c (k0 = -1: epoch 0)
    t: np.ndarray                      # (c,) s
    truth: np.ndarray                  # (c, Nav9) at the IMU, NaN where unknown
    imu: np.ndarray                    # (c, Imu6) measured rate and specific force, the IMU's axes
    nav: np.ndarray                    # (c, Nav9) the estimate, NaN before the navigator started
    sig: np.ndarray                    # (c, Err9) its 1-sigma, NaN without a covariance
    err: np.ndarray                    # (c, Err9) nav minus truth
    nees: np.ndarray                   # (c,)
    nees_dof: np.ndarray               # (c,) int8: 9, 6 (no attitude truth), 3 (position truth only), 0: none
    fixes: np.ndarray                  # (m, Fix.N)
    fix_at: np.ndarray                 # (c,) the row of ``fixes`` at the end of interval j, or -1
    innov: Optional[np.ndarray]        # (m, Innov.N) the navigator's updates, or None
    pulses: Optional[np.ndarray] = None
    raw: Optional[np.ndarray] = None
    has_cov: bool = False
    nodes: Optional[np.ndarray] = None   # the navigator's smoother nodes (filter/smoother.py), if any
    sensors: Optional[dict] = None       # the aiding sensors' rows of the chunk (feeds.Chunk.sensors)
    aid: Optional[np.ndarray] = None     # (c, layout.AidOut) the filter's aiding states, if any
    leg: Optional[np.ndarray] = None     # (c,) int64: the leg of the desired path flown (truth/path.py), or -1
    path: Optional[np.ndarray] = None    # (c, truth/path.COLUMNS) the path errors (truth/path.errors), or None
    integrity: Optional[np.ndarray] = None       # (e, layout.Integ) the receiver's RAIM (feeds.Chunk.integrity)
    nav_integrity: Optional[np.ndarray] = None   # (e, layout.Integ) the navigator's own monitor, if any
    faults: Optional[np.ndarray] = None          # faults.csv's rows (feeds.Chunk.faults)

    @property
    def size(self):
        return self.t.size


def report(k0, t, truth, imu, est, fixes, fix_at, pulses=None, raw=None, sensors=None, leg=None, legs=(),
           flown_on_estimate=False, truth_var=None, integrity=None, faults=None):
    """Grade a navigator's Estimate for the epochs at t; on a leg of the desired path (``leg``,
    of ``legs``), the path errors of the position the autopilot flew on too: the estimate's, or
    the truth's (then the navigation system error is nil)."""
    nav = est.nav
    nav[:, ATT] = wrap(nav[:, ATT])
    err, sig, nees, dof = grade(nav, truth, est.P9, truth_var)
    return Report(k0=k0, t=t, truth=truth, imu=imu, nav=nav, sig=sig, err=err, nees=nees, nees_dof=dof, fixes=fixes,
                  fix_at=fix_at, innov=est.innov, pulses=pulses, raw=raw, has_cov=est.P9 is not None,
                  nodes=est.nodes, sensors=sensors, aid=est.aid, leg=leg,
                  path=_path(leg, legs, truth, nav if flown_on_estimate else truth) if leg is not None and legs else None,
                  integrity=integrity, nav_integrity=getattr(est, "integrity", None), faults=faults)


def _path(leg, legs, truth, nav):
    if not (leg >= 0).any():
        return None
    from harness.truth import path
    return path.errors(leg, legs, truth[:, Nav9.LAT], truth[:, Nav9.LON], truth[:, Nav9.H], nav[:, Nav9.LAT],
                       nav[:, Nav9.LON], nav[:, Nav9.H])
