"""Is the flight what was asked? A monitor beside the autopilot that notes, as one-line warnings
for summary.json, a manoeuvre whose target is not reached, an airspeed falling towards the stall
and a pitch oscillation in a level hold. It only watches; it changes nothing of the flight.

Tolerances: a climb or descent slower than half its commanded rate, or not finished by the end
of the run; a turn, S-turn or doublet whose bank falls short of the command by more than
BANK_TOL_DEG, or a turn not finished; a held heading that drifts by more than
HEADING_TOL_DEG once settled; an airspeed below STALL_MARGIN times the aircraft's stall speed
(aircraft/<name>/harness.yaml ``stall_speed_kts``), else below LOW_SPEED_FRACTION of the trim
speed; a pitch that swings more than PITCH_SWING_DEG peak to peak over PITCH_WINDOW_S in a hold.
The ends of a flight (takeoff, approach, landing, taxi, parked) are slow, on wheels and not level
by design: they are not watched.
"""
from __future__ import annotations

from collections import deque

from harness.truth.autopilot import wrap_angle
from harness.units import KTS_TO_MPS, RAD_TO_DEG

BANK_TOL_DEG = 3.0
HEADING_TOL_DEG = 5.0
SETTLE_S = 15.0
STALL_MARGIN = 1.1
LOW_SPEED_FRACTION = 0.6
PITCH_SWING_DEG = 4.0
PITCH_WINDOW_S = 20.0
ALT_SWING_M = 1.0
HEIGHT_SETTLE_S = 60.0           # a hold's height is watched after this long (a jet captures slowly)
NZ_LIMITS_G = (-1.52, 3.8)
NZ_LEVEL_DEV_G = 0.5
RATE_FRACTION = 0.5
UNWATCHED = ("takeoff", "approach", "land", "taxi", "parked")    # the ends of a flight: slow, on wheels, not level


class FlightMonitor:
    def __init__(self, aircraft, stall_speed_kts, trim_speed):
        self.aircraft = aircraft
        if stall_speed_kts:
            self.slow, self.slow_what = STALL_MARGIN * stall_speed_kts * KTS_TO_MPS, \
                f"near the {aircraft}'s stall speed ({stall_speed_kts:g} kt)"
        else:
            self.slow, self.slow_what = LOW_SPEED_FRACTION * trim_speed, \
                f"below {LOW_SPEED_FRACTION:.0%} of the trim airspeed ({trim_speed / KTS_TO_MPS:.0f} kt)"
        self.notes = []
        self.i = None
        self.slowest = None              # (speed, t) below the limit
        self.pitch = _Window(PITCH_WINDOW_S)   # pitch over the last PITCH_WINDOW_S of the current hold
        self.height = _Window(PITCH_WINDOW_S)  # and height
        self.swung = self.porpoised = False
        self.nz_out = None                     # (nz, t, kind) beyond the limits, the worst
        self.nz_level = None                   # (nz, t, kind) off 1 g in a climb, descent or hold, the worst

    # ------------------------------------------------------------ per autopilot step
    def step(self, t, g, phi, theta, psi, alt, climb, speed, nz=1.0):
        """``g``: the Guidance, after its update for this step; ``nz`` the load factor (g)."""
        if g.i != self.i:
            self._close(t, alt, psi, ended=False)
            self._open(t, g, alt)
        m = g.plan[g.i] if g.i < len(g.plan) else None
        kind = m.kind if m is not None else ("parked" if g.on_ground else "hold")
        if kind in UNWATCHED:
            return
        if not NZ_LIMITS_G[0] <= nz <= NZ_LIMITS_G[1] and (self.nz_out is None or abs(nz - 1) > abs(self.nz_out[0] - 1)):
            self.nz_out = (nz, t, kind)
        if kind in ("hold", "climb", "descend") and abs(nz - 1.0) > NZ_LEVEL_DEV_G and \
                (self.nz_level is None or abs(nz - 1) > abs(self.nz_level[0] - 1)):
            self.nz_level = (nz, t, kind)
        self.max_bank = max(self.max_bank, abs(phi))
        if kind in ("hold", "climb", "descend") and t - self.t0 > SETTLE_S:
            self.max_heading_dev = max(self.max_heading_dev, abs(wrap_angle(psi - g.heading_hold)))
        if speed < self.slow and (self.slowest is None or speed < self.slowest[0]):
            self.slowest = (speed, t)
        if kind == "hold" and not self.swung:
            self.pitch.add(t, theta)
            if t - self.t0 > SETTLE_S and self.pitch.span() >= 0.9 * PITCH_WINDOW_S:
                swing = self.pitch.swing() * RAD_TO_DEG
                if swing > PITCH_SWING_DEG:
                    self.swung = True
                    self.notes.append(f"pitch oscillates {swing:.1f} deg peak to peak in the hold at t = {t:.0f} s: the "
                                      f"autopilot gains (aircraft/{self.aircraft}/harness.yaml) do not suit this flight")
        if kind == "hold" and not self.porpoised:
            self.height.add(t, alt)
            if t - self.t0 > HEIGHT_SETTLE_S and self.height.span() >= 0.9 * PITCH_WINDOW_S:
                swing = self.height.swing()
                if swing > ALT_SWING_M:
                    self.porpoised = True
                    self.notes.append(f"height swings {swing:.1f} m peak to peak in the hold at t = {t:.0f} s (a "
                                      f"porpoise, more than {ALT_SWING_M:g} m): turbulence, or autopilot gains "
                                      f"(aircraft/{self.aircraft}/harness.yaml: climb_kp, alt_kp) that do not damp it")

    def _open(self, t, g, alt):
        self.i = g.i
        self.m = g.plan[g.i] if g.i < len(g.plan) else None
        self.t0, self.alt0 = t, alt
        self.max_bank = 0.0
        self.max_heading_dev = 0.0
        self.held = g.heading_hold
        self.pitch = _Window(PITCH_WINDOW_S)
        self.height = _Window(PITCH_WINDOW_S)

    def _close(self, t, alt, psi, ended):
        """Judge the manoeuvre that just finished (or that the end of the run cut short)."""
        if self.i is None:
            return
        m = self.m
        span = f"t = {self.t0:.0f}-{t:.0f} s"
        if m is not None and m.kind in ("climb", "descend"):
            rate = abs(alt - self.alt0) / max(t - self.t0, 1e-9)
            what = f"{m.kind} to {m.alt:g} m at {m.rate:g} m/s"
            if ended:
                self.notes.append(f"{what}: not reached by the end of the run ({alt:.0f} m at t = {t:.0f} s, "
                                  f"{rate:.1f} m/s on average)")
            elif rate < RATE_FRACTION * m.rate and abs(m.alt - self.alt0) > 20.0:
                self.notes.append(f"{what}: flew {rate:.1f} m/s on average ({span})")
        if m is not None and m.kind in ("turn", "s_turns", "roll_doublet"):
            if self.max_bank * RAD_TO_DEG < m.bank * RAD_TO_DEG - BANK_TOL_DEG and not (ended and t - self.t0 < 10.0):
                self.notes.append(f"{m.kind.replace('_', ' ')} at {m.bank * RAD_TO_DEG:g} deg of bank: reached "
                                  f"{self.max_bank * RAD_TO_DEG:.1f} deg ({span})")
            if m.kind == "turn" and ended:
                self.notes.append(f"turn to heading {m.heading * RAD_TO_DEG:g} deg: not finished by the end of the run "
                                  f"(heading {psi * RAD_TO_DEG % 360:.0f} deg)")
        if (m is None or m.kind in ("hold", "climb", "descend")) and self.max_heading_dev * RAD_TO_DEG > HEADING_TOL_DEG:
            self.notes.append(f"heading drifted {self.max_heading_dev * RAD_TO_DEG:.1f} deg from the held "
                              f"{self.held * RAD_TO_DEG % 360:.0f} deg ({span})")

    def finish(self, t, alt, psi):
        """The warnings of the whole flight (called once, at its end)."""
        self._close(t, alt, psi, ended=True)
        self.i = None
        if self.nz_out is not None:
            nz, ts, kind = self.nz_out
            self.notes.insert(0, f"load factor {nz:.2f} g at t = {ts:.0f} s, flying {kind}: beyond the normal category's "
                              f"limits ({NZ_LIMITS_G[0]:g} to +{NZ_LIMITS_G[1]:g} g, CS-23 / 14 CFR 23.337)")
        if self.nz_level is not None:
            nz, ts, kind = self.nz_level
            self.notes.append(f"load factor {nz:.2f} g at t = {ts:.0f} s, flying {kind}: more than {NZ_LEVEL_DEV_G:g} g "
                              f"from level flight's 1 g (autopilot gains in aircraft/{self.aircraft}/harness.yaml)")
        if self.slowest is not None:
            v, ts = self.slowest
            self.notes.insert(0, f"airspeed fell to {v / KTS_TO_MPS:.0f} kt at t = {ts:.0f} s, {self.slow_what}")
        return list(self.notes)


class _Window:
    """Largest minus smallest value over a sliding time window, in O(1) per sample: the times
    in the window, and monotonic queues of (t, value) whose heads are its maximum and minimum
    (each sample enters and leaves each queue once)."""

    def __init__(self, length_s):
        self.length = length_s
        self.times, self.hi, self.lo = deque(), deque(), deque()

    def add(self, t, x):
        start = t - self.length
        times, hi, lo = self.times, self.hi, self.lo
        times.append(t)
        while times[0] < start:
            times.popleft()
        while hi and hi[-1][1] <= x:
            hi.pop()
        hi.append((t, x))
        while hi[0][0] < start:
            hi.popleft()
        while lo and lo[-1][1] >= x:
            lo.pop()
        lo.append((t, x))
        while lo[0][0] < start:
            lo.popleft()

    def span(self):
        """Time covered by the samples in the window, s."""
        return self.times[-1] - self.times[0] if self.times else 0.0

    def swing(self):
        return self.hi[0][1] - self.lo[0][1]
