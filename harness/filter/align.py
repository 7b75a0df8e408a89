"""Starting without truth, and knowing when the vehicle stands still.

- ``level``: roll and pitch from the mean specific force (Groves sec. 5.6.2: at rest the
  accelerometers read minus gravity).
- ``at_rest``: which samples of a stretch of IMU data are at rest (centred windows; for the
  stretch of a recorded log before its start).
- ``RestDetector``: the same test on a stream, causally (trailing windows), for zero-velocity
  updates on any source.
- ``Aligner``: collects body-axis IMU samples until a GNSS fix faster than the alignment speed
  arrives, then gives the attitude: levelled over the samples at rest (else the last second),
  heading from the GNSS course; or, given a recorded magnetometer's reading of a vehicle that
  stands (``mag_b``), on the first valid fix with the heading of that field levelled, plus the
  model's declination there (``magnetic_heading``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from harness.layout import Fix
from harness.units import G0_MPS2

REST_WINDOW_S = 1.0
REST_RATE_MAX = 0.02             # rad/s, mean |omega| over the window
REST_FORCE_DEV_MAX = 0.1         # m/s^2, mean deviation of f from its window mean
REST_G_TOL = 0.3                 # m/s^2, | |mean f| - g |
PREROLL_MAX = 3001               # samples kept for levelling
LEVEL_FALLBACK = 101             # samples levelled over when none is at rest


def level(f_mean):
    """Roll and pitch (rad) from the mean specific force at rest (body axes)."""
    fx, fy, fz = f_mean
    return np.arctan2(-fy, -fz), np.arctan2(fx, np.hypot(fy, fz))


def at_rest(w, a, dt, window_s=REST_WINDOW_S):
    """Samples at rest: over a sliding (centred) window the rate stays small and the specific
    force keeps its magnitude (1 g) and direction."""
    n = min(max(2, int(round(window_s / dt))), len(w))       # a stretch shorter than the window: one window
    k = np.ones(n) / n
    wn = np.convolve(np.linalg.norm(w, axis=1), k, "same")
    am = np.stack([np.convolve(a[:, i], k, "same") for i in range(3)], 1)
    dev = np.convolve(np.linalg.norm(a - am, axis=1), k, "same")
    return (wn < REST_RATE_MAX) & (dev < REST_FORCE_DEV_MAX) & (np.abs(np.linalg.norm(am, axis=1) - G0_MPS2) < REST_G_TOL)


@njit(cache=True)
def _rest_stream(w, a, dt, k0, every, n, wn_buf, a_buf, d_buf, state, out):
    """The trailing-window rest test, sample by sample: ring buffers of the last n |omega|, f and
    |f - mean f| (``state``: samples seen, ring position); each window's mean summed afresh in
    buffer order, so that the flags do not depend on how the stream is cut into chunks. A window
    not yet full, or holding a non-finite sample, is not at rest. The samples are w / dt and
    a / dt (increments and their interval; rates and 1); out[i] is set only where k0 + i is a
    multiple of ``every``."""
    for i in range(w.shape[0]):
        seen, pos = state[0], state[1]
        w0, w1, w2 = w[i, 0] / dt, w[i, 1] / dt, w[i, 2] / dt
        wn_buf[pos] = math.sqrt(w0 ** 2 + w1 ** 2 + w2 ** 2)
        for j in range(3):
            a_buf[pos, j] = a[i, j] / dt
        seen += 1
        full = seen >= n
        m0 = m1 = m2 = s_w = 0.0
        if full:
            for k in range(n):
                s_w += wn_buf[k]
                m0 += a_buf[k, 0]
                m1 += a_buf[k, 1]
                m2 += a_buf[k, 2]
            m0, m1, m2, s_w = m0 / n, m1 / n, m2 / n, s_w / n
            d_buf[pos] = math.sqrt((a_buf[pos, 0] - m0) ** 2 + (a_buf[pos, 1] - m1) ** 2 + (a_buf[pos, 2] - m2) ** 2)
        else:
            d_buf[pos] = math.nan
        rest = False
        if seen >= 2 * n - 1:
            dev = 0.0
            for k in range(n):
                dev += d_buf[k]
            dev /= n
            g = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            rest = s_w < REST_RATE_MAX and dev < REST_FORCE_DEV_MAX and abs(g - G0_MPS2) < REST_G_TOL
        out[i] = rest and (k0 + i) % every == 0
        state[0], state[1] = seen, (pos + 1) % n


class RestDetector:
    """``flags(w, a)``: at rest or not for each new sample, from the samples up to it (trailing
    windows of ``window_s``; the first ones are not at rest until the windows are full)."""

    def __init__(self, dt, window_s=REST_WINDOW_S):
        self.n = n = max(2, int(round(window_s / dt)))
        self.wn, self.a, self.d = np.zeros(n), np.zeros((n, 3)), np.zeros(n)
        self.state = np.zeros(2, np.int64)

    def flags(self, w, a):
        out = np.zeros(w.shape[0], np.bool_)
        _rest_stream(np.ascontiguousarray(w, float), np.ascontiguousarray(a, float), 1.0, 0, 1, self.n, self.wn, self.a,
                     self.d, self.state, out)
        return out

    def flags_of_increments(self, dtheta, dv, dt, k0, every, out):
        """``flags`` of the rates dtheta / dt and dv / dt into ``out``, only at the samples whose
        index k0 + i is a multiple of ``every`` (the zero-velocity updates' rate)."""
        _rest_stream(dtheta, dv, dt, k0, every, self.n, self.wn, self.a, self.d, self.state, out)


def level_over(w, f, dt):
    """Roll and pitch levelled over the samples at rest, else over the last ones."""
    rest = at_rest(w, f, dt) if len(w) > 1 else np.zeros(len(w), bool)
    use = f[rest] if rest.any() else f[-LEVEL_FALLBACK:]
    return level(use.mean(axis=0))


def course(fix):
    return np.arctan2(fix[Fix.VE], fix[Fix.VN])


def moving(fix, speed):
    return fix[Fix.VALID] > 0.5 and np.hypot(fix[Fix.VN], fix[Fix.VE]) > speed


def magnetic_heading(roll, pitch, mag_b, declination):
    """True heading (rad) of a body-axis field reading in the attitude (roll, pitch): the field's
    horizontal direction (Groves eq. 6.8), plus the declination."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    bx, by, bz = mag_b
    x = bx * cp + (by * sr + bz * cr) * sp
    y = by * cr - bz * sr
    return math.atan2(-y, x) + declination


class Aligner:
    """Body-axis IMU samples until the fix to align on; ``ready`` with at least ``min_s`` of them.
    ``mag_b`` and ``field`` (magfield.EarthField): the heading from the magnetometer instead."""

    def __init__(self, dt, speed, min_s=REST_WINDOW_S, preroll_w=None, preroll_f=None, mag_b=None, field=None):
        self.dt, self.speed = dt, speed
        self.mag_b, self.field = mag_b, field
        self.min_n = int(round(min_s / dt))
        self.w = np.empty((0, 3)) if preroll_w is None else np.asarray(preroll_w)[-PREROLL_MAX:]
        self.f = np.empty((0, 3)) if preroll_f is None else np.asarray(preroll_f)[-PREROLL_MAX:]
        self.given = preroll_f is not None and len(preroll_f) > 0

    def add(self, w, f):
        self.w = np.vstack([self.w, w])[-PREROLL_MAX:]
        self.f = np.vstack([self.f, f])[-PREROLL_MAX:]

    def ready(self, fix):
        go = fix[Fix.VALID] > 0.5 if self.mag_b is not None else moving(fix, self.speed)
        return go and (self.given or len(self.f) >= self.min_n)

    def attitude(self, fix):
        """(roll, pitch, yaw) rad: levelled, heading from the fix's course (or the magnetometer)."""
        roll, pitch = level_over(self.w, self.f, self.dt)
        if self.mag_b is None:
            return roll, pitch, course(fix)
        n, e, _ = self.field.at(fix[Fix.LAT], fix[Fix.LON], fix[Fix.H])
        yaw = magnetic_heading(roll, pitch, self.mag_b, math.atan2(e, n))
        return roll, pitch, (yaw + math.pi) % (2 * math.pi) - math.pi
