"""Navigation in the control loop (autopilot.flies_on: estimate): the autopilot flies on the
navigator's estimate, in lockstep.

Each autopilot period the loop here takes the feed's next short chunk (the IMU epochs of one
autopilot period: JSBSim flew them on the commands of the estimate at their start), hands it to
the navigator, and gives the navigator's estimate at its last epoch, with the body rate the gyros
measured there, to the autopilot for its next update (truth/jsbsim.py ``steer``). The truth still
drives every sensor and the grading. The short chunks and their estimates are joined into the
loop's usual chunks (``batch`` epochs) before anything grades or writes them, so that grading and
the sinks cost what they cost in the open loop.

Safety: while the aircraft flies on it, a navigator that fails (raises, returns a non-finite
estimate) or diverges (its position more than DIVERGED_M or its velocity more than
DIVERGED_MPS from the truth: no longer a navigation solution) ends the flight. The chunks before
are handed on, then ``errors.FlightEnded`` names when and why; the stepper keeps the flight up to
there and the run fails with that line (exit 1). So does a flight that hits the ground on its
estimate (truth/jsbsim.py).
"""
from __future__ import annotations

import math

import numpy as np

from harness.errors import FlightEnded, RunError
from harness.feeds import concat
from harness.filter.navigator import Estimate
from harness.layout import Err9, Nav9
from harness.sensors.imu import all_finite

DIVERGED_M = 50_000.0          # an estimate this far from the truth has diverged ...
DIVERGED_MPS = 100.0           # ... or one this fast off it
EARTH_R_M = 6.371e6


class Lockstep:
    """The loop's chunks and estimates, navigated one autopilot period at a time.

    Parameters
    ----------
    source : the JSBSim truth source (not flown ahead): ``steer(nav, w_body)``.
    mounting : (3, 3) IMU axes -> body axes.
    dt : the IMU interval, s; ``batch`` epochs per chunk handed on.
    """

    def __init__(self, source, mounting, dt, batch):
        self.source = source
        self.mounting = np.asarray(mounting, float)
        self.mounted = not np.array_equal(self.mounting, np.eye(3))
        self.dt = dt
        self.batch = max(1, int(batch))
        self.started = False

    def start(self, nav0, w0_imu):
        """The estimate the navigator starts from (t = 0), for the autopilot's first update."""
        self._steer(np.asarray(nav0, float).tolist(), np.asarray(w0_imu, float).tolist())

    def _steer(self, nav, w_imu):
        """nav: a list of floats (the autopilot reads them one by one); w_imu: the body rate the
        gyros give, IMU axes (a list)."""
        if not self.started and all(map(math.isfinite, nav)):
            self.started = True
        self.source.steer(nav, (self.mounting @ np.array(w_imu)).tolist() if self.mounted else w_imu)

    def chunks(self, feed, navigator):
        """(chunk, estimate) pairs of ``batch`` epochs, as the open loop's are."""
        chunks, ests, n, dt = [], [], 0, self.dt
        # a simulated feed's periods (feeds/simulated.py) are joined without copying them, and so
        # are the estimates, written into buffers of the batch
        subs, joined = (feed.periods(self.batch), feed.join_periods) if hasattr(feed, "periods") else \
            (feed.chunks(), concat)
        cov = navigator.has_covariance
        room = self.batch + max(1, getattr(feed, "chunk", 1))
        nav_buf = P9_buf = None
        try:
            for sub in subs:
                if nav_buf is None:
                    nav_buf = np.empty((room, Nav9.N))
                    P9_buf = np.empty((room, Err9.SIZE, Err9.SIZE)) if cov else None
                c = sub.size
                out = (nav_buf[n:n + c], P9_buf[n:n + c] if cov else None) if n + c <= room else None
                est, last = self._navigate(navigator, sub, out)
                chunks.append(sub)
                ests.append(est)
                n += c
                self._steer(last, [x / dt for x in sub.dtheta[-1].tolist()])
                if n >= self.batch:
                    yield joined(chunks), join(ests, nav_buf, P9_buf)
                    chunks, ests, n, nav_buf = [], [], 0, None
        except FlightEnded:
            if chunks:                     # the flight up to the end, then the reason
                yield joined(chunks), join(ests, nav_buf, P9_buf)
            raise
        if chunks:
            yield joined(chunks), join(ests, nav_buf, P9_buf)

    def _navigate(self, navigator, sub, out=None):
        t = float(sub.t[-1])
        try:
            est = navigator.step(sub, out) if out is not None else navigator.step(sub)
        except RunError as e:
            if not self.started:
                raise
            raise FlightEnded(t, f"flying on the estimate, the navigator failed at t = {t:.2f} s: {e}") from None
        nav = est.nav
        finite = all_finite(nav)                       # (the common case in one test)
        if not finite:
            fin = np.isfinite(nav).all(axis=1)
            if self.started and not fin.all():
                bad = int(np.argmax(~fin))
                raise FlightEnded(float(sub.t[bad]), f"flying on the estimate, the navigation solution became "
                                  f"non-finite at t = {sub.t[bad]:.3f} s")
            finite = bool(fin[-1])
        last = nav[-1].tolist()
        if finite:
            self._diverged(last, sub.truth[-1].tolist(), t)
        return est, last

    @staticmethod
    def _diverged(nav, truth, t):
        """Every autopilot period: a spherical Earth is plenty for a 50 km threshold."""
        lat, lon, h, vn, ve, vd = nav[:Nav9.VD + 1]
        tlat, tlon, th, tvn, tve, tvd = truth[:Nav9.VD + 1]
        dn = (lat - tlat) * EARTH_R_M
        de = (lon - tlon) * EARTH_R_M * math.cos(tlat)
        off_m = math.sqrt(dn * dn + de * de + (h - th) ** 2)
        off_mps = math.sqrt((vn - tvn) ** 2 + (ve - tve) ** 2 + (vd - tvd) ** 2)
        if (off_m > DIVERGED_M or off_mps > DIVERGED_MPS) and math.isfinite(th):
            raise FlightEnded(t, f"flying on the estimate, the navigator diverged at t = {t:.2f} s: its position "
                              f"{off_m / 1000:.1f} km and its velocity {off_mps:.0f} m/s from the truth (beyond "
                              f"{DIVERGED_M / 1000:g} km or {DIVERGED_MPS:g} m/s)")


def join(ests, nav_buf=None, P9_buf=None):
    """One Estimate of consecutive ones; their nav and P9 the buffers' first rows where they
    were written there (``Lockstep.chunks``)."""
    if len(ests) == 1:
        return ests[0]

    def cat(name, buf=None):
        parts = [getattr(e, name) for e in ests]
        if buf is not None and all(p.base is buf for p in parts):      # (written there in order)
            return buf[:sum(p.shape[0] for p in parts)]
        if all(p is None for p in parts):
            return None
        return np.concatenate([p for p in parts if p is not None])

    return Estimate(nav=cat("nav", nav_buf), P9=cat("P9", P9_buf), innov=cat("innov"), nodes=cat("nodes"),
                    aid=cat("aid"))

