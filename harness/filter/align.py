"""Starting without truth, and knowing when the vehicle stands still.

- ``level``: roll and pitch from the mean specific force (Groves sec. 5.6.2: at rest the
  accelerometers read minus gravity).
- ``at_rest``: which samples of a stretch of IMU data are at rest (centred windows; for the
  stretch of a recorded log before its start).
- ``RestDetector``: the same test on a stream, causally (trailing windows), for zero-velocity
  updates on any source.
- ``Aligner``: collects body-axis IMU samples until a GNSS fix faster than the alignment speed
  arrives, then gives the attitude: levelled over the samples at rest (else the last second),
  heading from the GNSS course.
"""
from __future__ import annotations

import numpy as np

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
    n = max(2, int(round(window_s / dt)))
    k = np.ones(n) / n
    wn = np.convolve(np.linalg.norm(w, axis=1), k, "same")
    am = np.stack([np.convolve(a[:, i], k, "same") for i in range(3)], 1)
    dev = np.convolve(np.linalg.norm(a - am, axis=1), k, "same")
    return (wn < REST_RATE_MAX) & (dev < REST_FORCE_DEV_MAX) & (np.abs(np.linalg.norm(am, axis=1) - G0_MPS2) < REST_G_TOL)


def _trailing_mean(x, n):
    """Mean of the n rows ending at each row; NaN where the window is not full of finite rows."""
    bad = ~np.isfinite(x)
    zero = np.zeros((1,) + x.shape[1:])
    c = np.cumsum(np.concatenate([zero, np.where(bad, 0.0, x)]), axis=0)
    nb = np.cumsum(np.concatenate([zero, bad.astype(float)]), axis=0)
    out = np.full(x.shape, np.nan)
    ok = (nb[n:] - nb[:-n]) == 0
    out[n - 1:] = np.where(ok, (c[n:] - c[:-n]) / n, np.nan)
    return out


class RestDetector:
    """``flags(w, a)``: at rest or not for each new sample, from the samples up to it (trailing
    windows of ``window_s``; the first ones are not at rest until the windows are full)."""

    def __init__(self, dt, window_s=REST_WINDOW_S):
        self.n = max(2, int(round(window_s / dt)))
        self.keep = 2 * self.n - 2
        self.w = np.empty((0, 3))
        self.a = np.empty((0, 3))

    def flags(self, w, a):
        n = self.n
        ew = np.vstack([self.w, w])
        ea = np.vstack([self.a, a])
        wn = _trailing_mean(np.linalg.norm(ew, axis=1), n)
        am = _trailing_mean(ea, n)
        dev = _trailing_mean(np.linalg.norm(ea - am, axis=1), n)
        rest = (wn < REST_RATE_MAX) & (dev < REST_FORCE_DEV_MAX) & \
            (np.abs(np.linalg.norm(am, axis=1) - G0_MPS2) < REST_G_TOL)
        self.w, self.a = ew[-self.keep:], ea[-self.keep:]
        return rest[-w.shape[0]:] if w.shape[0] else np.zeros(0, bool)


def level_over(w, f, dt):
    """Roll and pitch levelled over the samples at rest, else over the last ones."""
    rest = at_rest(w, f, dt) if len(w) > 1 else np.zeros(len(w), bool)
    use = f[rest] if rest.any() else f[-LEVEL_FALLBACK:]
    return level(use.mean(axis=0))


def course(fix):
    return np.arctan2(fix[Fix.VE], fix[Fix.VN])


def moving(fix, speed):
    return fix[Fix.VALID] > 0.5 and np.hypot(fix[Fix.VN], fix[Fix.VE]) > speed


class Aligner:
    """Body-axis IMU samples until the fix to align on; ``ready`` with at least ``min_s`` of them."""

    def __init__(self, dt, speed, min_s=REST_WINDOW_S, preroll_w=None, preroll_f=None):
        self.dt, self.speed = dt, speed
        self.min_n = int(round(min_s / dt))
        self.w = np.empty((0, 3)) if preroll_w is None else np.asarray(preroll_w)[-PREROLL_MAX:]
        self.f = np.empty((0, 3)) if preroll_f is None else np.asarray(preroll_f)[-PREROLL_MAX:]
        self.given = preroll_f is not None and len(preroll_f) > 0

    def add(self, w, f):
        self.w = np.vstack([self.w, w])[-PREROLL_MAX:]
        self.f = np.vstack([self.f, f])[-PREROLL_MAX:]

    def ready(self, fix):
        return moving(fix, self.speed) and (self.given or len(self.f) >= self.min_n)

    def attitude(self, fix):
        """(roll, pitch, yaw) rad: levelled, heading from the fix's course."""
        roll, pitch = level_over(self.w, self.f, self.dt)
        return roll, pitch, course(fix)
