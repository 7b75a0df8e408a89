"""Flight plan guidance and a small Python-side autopilot (bank, climb rate, airspeed holds).

Guidance turns the manoeuvre list into three commands (bank angle, climb rate, airspeed);
the autopilot closes PID loops on aileron, elevator, throttle and a yaw damper on the rudder.
It runs at ``truth.autopilot_hz``, a divisor of the truth rate. SI units and radians inside.
"""
from __future__ import annotations

import math

from harness.units import DEG_TO_RAD


def wrap_angle(a):
    """An angle (rad) wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Guidance:
    """Walks the manoeuvre list (specs.Manoeuvre, SI); ``update`` returns (bank_cmd rad,
    climb_cmd m/s, done flag)."""

    def __init__(self, manoeuvres, gains, heading0, alt0):
        self.plan = list(manoeuvres)
        self.g = gains
        self.i = -1
        self.heading_hold = heading0
        self.alt_hold = alt0
        self.t_start = 0.0
        self.phase = 0
        self.max_bank = gains.max_bank_deg * DEG_TO_RAD

    def _next(self, t, heading, alt):
        self.i += 1
        self.t_start = t
        self.phase = 0
        if self.i < len(self.plan):
            m = self.plan[self.i]
            if m.kind in ("hold", "climb", "descend"):
                self.heading_hold = heading if m.kind == "hold" else self.heading_hold
            if m.kind == "hold":
                self.alt_hold = alt
            if m.kind == "turn":
                target = m.heading
                err = wrap_angle(target - heading)
                if m.direction == "left" and err > 0:
                    err -= 2 * math.pi
                elif m.direction == "right" and err < 0:
                    err += 2 * math.pi
                self.turn_sign = 1.0 if err >= 0 else -1.0
                self.turn_left = abs(err)          # heading still to go, rad
                self.last_heading = heading

    def _hold_heading(self, heading):
        return max(-self.max_bank, min(self.max_bank, self.g.heading_kp * wrap_angle(self.heading_hold - heading)))

    def _hold_alt(self, alt, rate=3.0):
        return max(-rate, min(rate, self.g.alt_kp * (self.alt_hold - alt)))

    def update(self, t, heading, alt, bank):
        if self.i < 0:
            self._next(t, heading, alt)
        while True:
            if self.i >= len(self.plan):
                return self._hold_heading(heading), self._hold_alt(alt), True
            m = self.plan[self.i]
            el = t - self.t_start
            if m.kind == "hold":
                if el >= m.duration:
                    self._next(t, heading, alt)
                    continue
                return self._hold_heading(heading), self._hold_alt(alt), False
            if m.kind == "turn":
                self.turn_left -= self.turn_sign * wrap_angle(heading - self.last_heading)
                self.last_heading = heading
                if self.turn_left <= 2.0 * DEG_TO_RAD:
                    self.heading_hold = m.heading
                    self._next(t, heading, alt)
                    continue
                # roll out proportionally over the last ~ (bank in deg / 2) degrees of heading
                b = m.bank
                lead = 0.5 * m.bank
                cmd = b * min(1.0, max(0.2, self.turn_left / lead))
                return self.turn_sign * cmd, self._hold_alt(alt), False
            if m.kind in ("climb", "descend"):
                err = m.alt - alt
                if abs(err) < 2.0:
                    self.alt_hold = m.alt
                    self._next(t, heading, alt)
                    continue
                rate = max(-m.rate, min(m.rate, self.g.alt_kp * err))
                return self._hold_heading(heading), rate, False
            if m.kind == "s_turns":
                n = int(el // m.half_period)
                if n >= 2 * m.count:
                    self._next(t, heading, alt)
                    continue
                sign = 1.0 if n % 2 == 0 else -1.0
                return sign * m.bank, self._hold_alt(alt), False
            if m.kind == "roll_doublet":
                if el >= m.duration + 5.0:
                    self.heading_hold = heading
                    self._next(t, heading, alt)
                    continue
                half = 0.5 * m.duration
                sign = 1.0 if el < half else (-1.0 if el < m.duration else 0.0)
                return sign * m.bank, self._hold_alt(alt), False
            raise AssertionError(m.kind)


class Autopilot:
    """PID inner loops. ``update`` returns (aileron, elevator, rudder, throttle) commands."""

    def __init__(self, gains, dt, theta_trim, elevator_trim, throttle_trim, speed_cmd):
        self.g = gains
        self.dt = dt
        self.theta0 = theta_trim
        self.elev0 = elevator_trim
        self.thr0 = throttle_trim
        self.speed_cmd = speed_cmd
        self.i_roll = self.i_pitch = self.i_climb = self.i_speed = 0.0
        self.r_wash = 0.0
        self.max_pitch = gains.max_pitch_deg * DEG_TO_RAD

    def update(self, bank_cmd, climb_cmd, phi, theta, p, q, r, climb, speed):
        g, dt = self.g, self.dt
        e = bank_cmd - phi
        self.i_roll = max(-0.3, min(0.3, self.i_roll + g.roll_ki * e * dt))
        ail = g.roll_kp * e - g.roll_kd * p + self.i_roll
        ec = climb_cmd - climb
        self.i_climb = max(-0.2, min(0.2, self.i_climb + g.climb_ki * ec * dt))
        # more pitch in a bank to hold the climb rate: the climb loop's integrator does the rest
        theta_cmd = self.theta0 + g.climb_kp * ec + self.i_climb
        theta_cmd = max(-self.max_pitch, min(self.max_pitch, theta_cmd))
        ep = theta_cmd - theta
        self.i_pitch = max(-0.5, min(0.5, self.i_pitch + g.pitch_ki * ep * dt))
        elev = self.elev0 - (g.pitch_kp * ep - g.pitch_kd * q + self.i_pitch)
        self.r_wash += (r - self.r_wash) * min(1.0, dt / 2.0)   # 2 s washout: leave steady turn rate
        rud = -g.yaw_damper * (r - self.r_wash)
        es = self.speed_cmd - speed
        self.i_speed = max(-0.5, min(0.5, self.i_speed + g.speed_ki * es * dt))
        thr = self.thr0 + g.speed_kp * es + self.i_speed
        clip = lambda x, lo=-1.0, hi=1.0: lo if x < lo else (hi if x > hi else x)
        return clip(ail), clip(elev), clip(rud), clip(thr, 0.0, 1.0)
