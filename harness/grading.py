"""Grading an estimate against the truth, chunk by chunk: errors, sigmas and NEES.

- errors (layout.Err9): position in NED metres, NED velocity, Euler-angle differences wrapped
  to +/-pi (nav minus truth);
- sigmas: the square roots of the covariance's diagonal, the attitude ones as Euler-angle
  sigmas J P_psi J^T with J = d(euler)/d(psi) by central differences;
- NEES of position, velocity and attitude (9 dof) with the attitude error psi from the
  rotations, C_est = (I - [psi x]) C_true. NaN wherever the reference lacks something (a
  recorded reference without attitude) or the navigator has not started.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.spatial.transform import Rotation

from harness.ins import earth
from harness.layout import ATT, POS, VEL, Err9, Nav9

EULER_ZYX = [Nav9.YAW, Nav9.PITCH, Nav9.ROLL]
_EPS = 1e-6


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def errors(nav, truth):
    """nav minus truth (c, Err9)."""
    err = np.empty((nav.shape[0], Err9.SIZE))
    err[:, POS] = earth.ned_error_m(nav[:, Nav9.LAT], nav[:, Nav9.LON], nav[:, Nav9.H],
                                    truth[:, Nav9.LAT], truth[:, Nav9.LON], truth[:, Nav9.H])
    err[:, VEL] = nav[:, VEL] - truth[:, VEL]
    err[:, ATT] = wrap(nav[:, ATT] - truth[:, ATT])
    return err


def grade(nav, truth, P9):
    """(err (c, 9), sig (c, 9), nees (c,)) of a chunk; sig and nees NaN without a covariance."""
    c = nav.shape[0]
    err = errors(nav, truth)
    sig = np.full((c, Err9.SIZE), np.nan)
    nees = np.full(c, np.nan)
    if P9 is None:
        return err, sig, nees
    ok = np.isfinite(nav).all(axis=1) & np.isfinite(P9).all(axis=(1, 2))
    if not ok.any():
        return err, sig, nees
    P, n = P9[ok], nav[ok]
    s = np.sqrt(np.maximum(np.einsum("kii->ki", P), 0.0))
    C_est = Rotation.from_euler("ZYX", n[:, EULER_ZYX])
    J = np.empty((n.shape[0], 3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = _EPS
        ep = (Rotation.from_rotvec(-d) * C_est).as_euler("ZYX")[:, ::-1]
        em = (Rotation.from_rotvec(d) * C_est).as_euler("ZYX")[:, ::-1]
        J[:, :, i] = wrap(ep - em) / (2 * _EPS)
    Patt = np.einsum("kij,kjl,kml->kim", J, P[:, ATT, ATT], J)
    s[:, ATT] = np.sqrt(np.maximum(np.einsum("kii->ki", Patt), 0.0))
    sig[ok] = s
    tr = truth[ok]
    have = np.isfinite(tr).all(axis=1)
    if have.any():
        C_true = Rotation.from_euler("ZYX", tr[have][:, EULER_ZYX])
        psi = (C_true * C_est[np.flatnonzero(have)].inv()).as_rotvec()
        e = np.concatenate([err[ok][have][:, POS], err[ok][have][:, VEL], psi], axis=1)
        v = np.einsum("ki,ki->k", e, np.linalg.solve(P[have], e[:, :, None])[:, :, 0])
        idx = np.flatnonzero(ok)[have]
        nees[idx] = v
    return err, sig, nees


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
    fixes: np.ndarray                  # (m, Fix.N)
    fix_at: np.ndarray                 # (c,) the row of ``fixes`` at the end of interval j, or -1
    innov: Optional[np.ndarray]        # (m, Innov.N) the navigator's updates, or None
    pulses: Optional[np.ndarray] = None
    raw: Optional[np.ndarray] = None
    has_cov: bool = False

    @property
    def size(self):
        return self.t.size


def report(k0, t, truth, imu, est, fixes, fix_at, pulses=None, raw=None):
    """Grade a navigator's Estimate for the epochs at t."""
    nav = est.nav
    nav[:, ATT] = wrap(nav[:, ATT])
    err, sig, nees = grade(nav, truth, est.P9)
    return Report(k0=k0, t=t, truth=truth, imu=imu, nav=nav, sig=sig, err=err, nees=nees, fixes=fixes,
                  fix_at=fix_at, innov=est.innov, pulses=pulses, raw=raw, has_cov=est.P9 is not None)
