"""Flight plan guidance and a small Python-side autopilot (bank, climb rate, airspeed holds in the
air; steering, brakes and throttle on the ground).

Guidance turns the manoeuvre list into a ``Command`` per autopilot step (bank angle, climb rate,
airspeed in the air; a heading to steer, a ground speed or throttle, brakes on the ground); the
takeoff, approach, landing and taxi manoeuvres are ground.Phases'. The autopilot closes PID loops
on aileron, elevator, throttle and a yaw damper on the rudder, and on the ground steers the nose
wheel and rudder. It runs at ``truth.autopilot_hz``, a divisor of the truth rate. SI units and
radians inside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from harness.units import DEG_TO_RAD, G0_MPS2 as G0

ROUTE_LOOKAHEAD_S = 3.0          # a route's leg is steered onto towards a point this many seconds ahead on it ...
ROUTE_LOOKAHEAD_MIN_M = 150.0    # ... and at least this far
CLIMB_ACCEL_MPS2 = 1.5          # the autopilot's climb-rate command slews at most this fast (0.15 g)
TURN_BANK_FRACTION = 0.75        # a route's fly-by turns are planned at this fraction of its bank, for wind


def wrap_angle(a):
    """An angle (rad) wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class State:
    """What the autopilot sees of the aircraft (SI, rad)."""
    t: float
    lat: float
    lon: float
    h: float                  # m above the ellipsoid
    agl: float                # CG above the terrain, m
    agl_wheels: float         # wheels above the terrain (agl less the CG's height on its wheels), m
    phi: float
    theta: float
    psi: float
    p: float
    q: float
    r: float
    climb: float              # m/s, up
    speed: float              # calibrated airspeed, m/s
    gs: float                 # ground speed, m/s
    track: float              # rad
    on_ground: bool           # a wheel carries load


@dataclass
class Command:
    """One autopilot step's targets. In the air: bank, climb rate, airspeed (None: the trim's),
    throttle (None: the speed loop's), pitch (None: the climb loop's). On the ground: the heading
    to steer, the ground speed (None: throttle as given), the brakes, the pitch (None: elevator
    neutral)."""
    bank: float = 0.0
    climb: float = 0.0
    speed: Optional[float] = None
    throttle: Optional[float] = None
    pitch: Optional[float] = None
    ground: bool = False
    heading: float = 0.0
    ground_speed: Optional[float] = None
    brake: float = 0.0


class Guidance:
    """Walks the manoeuvre list (specs.Manoeuvre, SI); ``update`` returns (bank_cmd rad,
    climb_cmd m/s, done flag)."""

    def __init__(self, manoeuvres, gains, heading0, alt0, phases, dt, on_ground=False, legs=((), ())):
        self.plan = list(manoeuvres)
        self.legs, self.first_leg = legs      # truth/path.legs: the plan's legs, and each manoeuvre's first
        self.leg = -1                         # the leg flown now (path.csv's leg), or -1
        self.g = gains
        self.i = -1
        self.heading_hold = heading0
        self.alt_hold = alt0
        self.t_start = 0.0
        self.phase = 0
        self.max_bank = gains.max_bank_deg * DEG_TO_RAD
        self.phases = phases
        self.dt = dt
        self.on_ground = on_ground          # where the plan is: the last ground manoeuvre's end, or the start

    def bank_for_track(self, course, st):
        """Bank (rad) that turns the ground track towards ``course``."""
        return max(-self.max_bank, min(self.max_bank, self.g.heading_kp * wrap_angle(course - st.track)))

    def _next(self, st):
        t, heading, alt = st.t, st.psi, st.h
        self.i += 1
        self.t_start = t
        self.phase = 0
        self.leg = -1
        if self.i < len(self.plan):
            m = self.plan[self.i]
            if m.kind == "route":
                self.leg = self.first_leg[self.i]
            if m.kind in self.phases.KINDS:
                self.phases.start(m, st)
                self.on_ground = m.kind in ("land", "taxi")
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

    def _route(self, m, st):
        """A route's leg: steer onto it and along it (``steer_leg``), turn onto the next leg where
        its fly-by turn begins (truth/path.turn_onto: R tan(dpsi / 2) before the waypoint), follow
        the height profile; None past the last waypoint (or where the turn onto an approach's
        final begins)."""
        last = self.first_leg[self.i] + len(m.waypoints) - 2
        bank_max = min(m.bank, self.max_bank)
        # the last waypoint is flown by too when an approach follows: onto its final
        then = self.plan[self.i + 1].kind if self.i + 1 < len(self.plan) else None
        while True:
            leg = self.legs[self.leg]
            x, _ = leg.frame(st.lat, st.lon)
            nxt = self.legs[self.leg + 1] if self.leg < last or then == "approach" else None
            if x >= leg.length - (nxt.arc[1] if nxt is not None and nxt.arc is not None else 0.0):
                if self.leg == last:
                    self.heading_hold, self.alt_hold = leg.course, leg.h_end
                    return None
                self.leg += 1
                continue
            break
        climb = st.gs * leg.grade * (0.0 <= x <= leg.length) + self.g.alt_kp * (leg.height(x) - st.h)
        return Command(bank=self.steer_leg(leg, st, bank_max), climb=max(-m.max_rate, min(m.max_rate, climb)))

    def steer_leg(self, leg, st, bank_max, lookahead=None):
        """Bank (rad) that flies the leg (truth/path.Leg): in its fly-by turn, the turn's bank for
        the ground speed plus a course onto the arc; else a course towards a point ahead on the line."""
        x, y = leg.frame(st.lat, st.lon)
        ahead = lookahead if lookahead is not None else max(ROUTE_LOOKAHEAD_MIN_M, ROUTE_LOOKAHEAD_S * st.gs)
        if leg.on_arc(x, y):
            xt, tangent = leg.arc_xtrack(x, y)
            sign, radius = leg.arc[3], leg.arc[2]
            bank = (sign * math.atan(st.gs * st.gs / (G0 * radius))
                    + self.g.heading_kp * wrap_angle(float(tangent) - math.atan2(float(xt), ahead) - st.track))
        else:
            bank = self.g.heading_kp * wrap_angle(leg.course - math.atan2(y, ahead) - st.track)
        return max(-bank_max, min(bank_max, bank))

    def _hold_heading(self, heading):
        return max(-self.max_bank, min(self.max_bank, self.g.heading_kp * wrap_angle(self.heading_hold - heading)))

    def _hold_alt(self, alt, rate=3.0):
        return max(-rate, min(rate, self.g.alt_kp * (self.alt_hold - alt)))

    def update(self, st):
        """The Command for state ``st`` (State), and whether the plan is done."""
        t, heading, alt = st.t, st.psi, st.h
        if self.i < 0:
            self._next(st)
        while True:
            if self.i >= len(self.plan):
                if self.on_ground:             # parked: brakes on, idle
                    return Command(ground=True, heading=heading, throttle=0.0, brake=1.0), True
                return Command(bank=self._hold_heading(heading), climb=self._hold_alt(alt)), True
            m = self.plan[self.i]
            el = t - self.t_start
            if m.kind == "route":
                cmd = self._route(m, st)
                if cmd is None:
                    self._next(st)
                    continue
                return cmd, False
            if m.kind in self.phases.KINDS:
                self.leg = self.first_leg[self.i] if m.kind == "approach" else -1
                cmd, finished = self.phases.step(m, st, self)
                if finished:
                    self.leg = -1
                    self._next(st)
                    continue
                return cmd, False
            if m.kind == "hold":
                if el >= m.duration:
                    self._next(st)
                    continue
                return Command(bank=self._hold_heading(heading), climb=self._hold_alt(alt)), False
            if m.kind == "turn":
                self.turn_left -= self.turn_sign * wrap_angle(heading - self.last_heading)
                self.last_heading = heading
                if self.turn_left <= 2.0 * DEG_TO_RAD:
                    self.heading_hold = m.heading
                    self._next(st)
                    continue
                # roll out proportionally over the last ~ (bank in deg / 2) degrees of heading
                b = m.bank
                lead = 0.5 * m.bank
                cmd = b * min(1.0, max(0.2, self.turn_left / lead))
                return Command(bank=self.turn_sign * cmd, climb=self._hold_alt(alt)), False
            if m.kind in ("climb", "descend"):
                err = m.alt - alt
                if abs(err) < 2.0:
                    self.alt_hold = m.alt
                    self._next(st)
                    continue
                rate = max(-m.rate, min(m.rate, self.g.alt_kp * err))
                return Command(bank=self._hold_heading(heading), climb=rate), False
            if m.kind == "s_turns":
                n = int(el // m.half_period)
                if n >= 2 * m.count:
                    self._next(st)
                    continue
                sign = 1.0 if n % 2 == 0 else -1.0
                return Command(bank=sign * m.bank, climb=self._hold_alt(alt)), False
            if m.kind == "roll_doublet":
                if el >= m.duration + 5.0:
                    self.heading_hold = heading
                    self._next(st)
                    continue
                half = 0.5 * m.duration
                sign = 1.0 if el < half else (-1.0 if el < m.duration else 0.0)
                return Command(bank=sign * m.bank, climb=self._hold_alt(alt)), False
            raise AssertionError(m.kind)


class Autopilot:
    """PID inner loops. ``update`` returns (aileron, elevator, rudder, throttle, steering, left
    brake, right brake), JSBSim's normalised commands."""

    def __init__(self, gains, dt, theta_trim, elevator_trim, throttle_trim, speed_cmd):
        self.g = gains
        self.dt = dt
        self.theta0 = theta_trim
        self.elev0 = elevator_trim
        self.thr0 = throttle_trim
        self.speed_cmd = speed_cmd
        self.i_roll = self.i_pitch = self.i_climb = self.i_speed = self.i_gs = 0.0
        self.climb_cmd = 0.0              # the climb rate asked, slew-limited (m/s)
        self.r_wash = 0.0
        self.max_pitch = gains.max_pitch_deg * DEG_TO_RAD

    def update(self, cmd, st):
        if cmd.ground:
            return self._ground(cmd, st)
        g, dt = self.g, self.dt
        e = cmd.bank - st.phi
        self.i_roll = max(-0.3, min(0.3, self.i_roll + g.roll_ki * e * dt))
        ail = g.roll_kp * e - g.roll_kd * st.p + self.i_roll
        if cmd.pitch is None:
            # the climb rate asked changes at most CLIMB_ACCEL_MPS2: a climb or descent is entered
            # at a load factor of about 1 +/- CLIMB_ACCEL_MPS2 / g, not by a step in pitch
            step = CLIMB_ACCEL_MPS2 * dt
            self.climb_cmd = max(self.climb_cmd - step, min(self.climb_cmd + step, cmd.climb))
            ec = self.climb_cmd - st.climb
            self.i_climb = max(-0.2, min(0.2, self.i_climb + g.climb_ki * ec * dt))
            # more pitch in a bank to hold the climb rate: the climb loop's integrator does the rest
            theta_cmd = self.theta0 + g.climb_kp * ec + self.i_climb
        else:
            theta_cmd = cmd.pitch
        theta_cmd = max(-self.max_pitch, min(self.max_pitch, theta_cmd))
        elev = self._pitch(theta_cmd, st)
        self.r_wash += (st.r - self.r_wash) * min(1.0, dt / 2.0)   # 2 s washout: leave steady turn rate
        # JSBSim's positive rudder yaws the nose left (trailing edge left): oppose the yaw rate
        rud = g.yaw_damper * (st.r - self.r_wash)
        if cmd.throttle is None:
            es = (cmd.speed if cmd.speed is not None else self.speed_cmd) - st.speed
            self.i_speed = max(-0.5, min(0.5, self.i_speed + g.speed_ki * es * dt))
            thr = self.thr0 + g.speed_kp * es + self.i_speed
        else:
            thr = cmd.throttle
        return _clip(ail), _clip(elev), _clip(rud), _clip(thr, 0.0, 1.0), 0.0, 0.0, 0.0

    def _pitch(self, theta_cmd, st):
        ep = theta_cmd - st.theta
        self.i_pitch = max(-0.5, min(0.5, self.i_pitch + self.g.pitch_ki * ep * self.dt))
        return self.elev0 - (self.g.pitch_kp * ep - self.g.pitch_kd * st.q + self.i_pitch)

    def _ground(self, cmd, st):
        """On the wheels: steer (nose wheel and rudder) to the heading, wings level, throttle to the
        ground speed, brakes as commanded (and when too fast), elevator neutral or to a pitch."""
        g, dt = self.g, self.dt
        turn = g.steer_kp * wrap_angle(cmd.heading - st.psi) - g.steer_kd * st.r     # > 0: to the right
        ail = -g.roll_kp * st.phi - g.roll_kd * st.p
        brake = cmd.brake
        if cmd.ground_speed is not None:
            es = cmd.ground_speed - st.gs
            self.i_gs = max(-0.3, min(0.6, self.i_gs + g.taxi_ki * es * dt))
            thr = g.taxi_kp * es + self.i_gs
            if es < -1.5:
                brake = max(brake, min(1.0, 0.2 * -es))
        else:
            thr = cmd.throttle if cmd.throttle is not None else 0.0
        if cmd.pitch is not None:
            elev = self._pitch(cmd.pitch, st)
        else:
            self.i_pitch = 0.0
            elev = 0.0
        # the air loops start afresh from what the ground left
        self.i_roll = self.i_climb = self.i_speed = 0.0
        self.climb_cmd = st.climb
        self.r_wash = st.r
        # nose wheel (where the model steers it), rudder (positive yaws left), and the brake on the
        # side to turn to, which is what turns a light aircraft at walking pace
        diff = min(g.max_diff_brake, g.diff_brake * abs(turn)) * min(1.0, st.gs / 2.0)    # none at rest: pinned
        left, right = (brake + diff, brake) if turn < 0 else (brake, brake + diff)
        return (_clip(ail), _clip(elev), _clip(-turn), _clip(thr, 0.0, 1.0), _clip(turn),
                _clip(left, 0.0, 1.0), _clip(right, 0.0, 1.0))


def _clip(x, lo=-1.0, hi=1.0):
    return lo if x < lo else (hi if x > hi else x)
