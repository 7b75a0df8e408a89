"""A whole flight's ends: the runway frame, and the guidance of the takeoff, approach, landing and
taxi manoeuvres (autopilot.Guidance hands these kinds to ``Phases``). What the wheels need is
flown by autopilot.Autopilot in its ground mode (nose-wheel steering, brakes, throttle).

- takeoff: full power, brakes off, roll on the runway's centreline; at the rotation speed the nose
  comes up to the rotation pitch; once off the ground, a climb-out on the centreline at the climb
  speed (climb rate traded for speed) to ``climb`` above the runway.
- approach: onto the extended centreline (a course towards a point LOOKAHEAD_M ahead on it) and
  down the glide path to the aim point, at the approach speed, to the flare height.
- land: idle power, a flare that brings the sink rate down with the height, then on the ground a
  rollout on the centreline braking to a stop.
- taxi: turn to a heading and roll a distance along it at a walking-pace speed, then stop.

Speeds, pitches and heights per aircraft come from aircraft/<name>/harness.yaml ``ground``
(aircraft.GroundParams). SI units and radians inside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from harness.truth.autopilot import Command, wrap_angle

LOOKAHEAD_M = 400.0          # the course to the centreline aims this far ahead on it
GLIDE_GAIN = 0.15            # climb rate (m/s) per m below the glide path
MAX_DESCENT_MPS = 5.0
ROTATE_RATE = math.radians(3.0)      # pitch rate of the rotation, rad/s
STOPPED_MPS = 0.3
BRAKE_RAMP_S = 3.0


@dataclass(frozen=True)
class Runway:
    """A straight line on the ground: its start (geodetic) and heading; ``frame`` gives a position's
    distance along it (x) and to its right (y), flat-Earth about the start."""
    lat: float
    lon: float
    height: float
    heading: float

    def frame(self, lat, lon):
        from harness.ins.earth import radii
        r_n, r_e = radii(self.lat)
        n = (lat - self.lat) * (r_n + self.height)
        e = (lon - self.lon) * (r_e + self.height) * math.cos(self.lat)
        c, s = math.cos(self.heading), math.sin(self.heading)
        return n * c + e * s, -n * s + e * c

    def point(self, x, y):
        """(lat, lon) rad of the point x along the runway and y to its right (``frame``'s inverse)."""
        from harness.ins.earth import offset_geodetic
        c, s = math.cos(self.heading), math.sin(self.heading)
        lat, lon, _ = offset_geodetic(self.lat, self.lon, self.height, (x * c - y * s, x * s + y * c, 0.0))
        return float(lat), float(lon)


def course_to_line(line, st, lookahead=LOOKAHEAD_M):
    """The track (rad) that brings the aircraft onto ``line`` and along it."""
    _, y = line.frame(st.lat, st.lon)
    return line.heading - math.atan2(y, lookahead)


class Phases:
    """Guidance for the ground and terminal manoeuvres. ``step`` returns (Command, finished)."""

    KINDS = ("takeoff", "approach", "land", "taxi")

    def __init__(self, params, runway=None):
        self.p = params
        self.runway = runway          # the start's runway (on_ground), else None
        self.line = None              # the line flown by the current manoeuvre
        self.phase = 0
        self.t_phase = 0.0
        self.pitch_cmd = 0.0

    def start(self, m, st):
        """A new manoeuvre begins in state ``st``."""
        self.phase, self.t_phase = 0, st.t
        if m.kind == "takeoff":
            self.line = Runway(st.lat, st.lon, st.h - st.agl, st.psi if self.runway is None else self.runway.heading)
            self.pitch_cmd = st.theta
        elif m.kind == "approach":
            self.line = Runway(*m.runway) if m.runway is not None else self.runway
        elif m.kind == "taxi":
            self.line = Runway(st.lat, st.lon, st.h - st.agl, m.heading)
        # land keeps the approach's line

    def step(self, m, st, guidance):
        return getattr(self, "_" + m.kind)(m, st, guidance)

    def _next_phase(self, st):
        self.phase += 1
        self.t_phase = st.t

    # ------------------------------------------------------------------ takeoff
    def _takeoff(self, m, st, g):
        p = self.p
        if self.phase < 2:
            if self.phase == 0 and st.speed >= p.rotate_speed:
                self._next_phase(st)
            if self.phase == 1:
                self.pitch_cmd = min(p.rotate_pitch, self.pitch_cmd + ROTATE_RATE * g.dt)
                if not st.on_ground and st.agl_wheels > 3.0:
                    self._next_phase(st)
            if self.phase < 2:
                return Command(ground=True, heading=course_to_line(self.line, st, 60.0), throttle=1.0,
                               pitch=self.pitch_cmd if self.phase == 1 else None), False
        height = st.h - self.line.height
        if height >= m.climb:
            g.heading_hold, g.alt_hold = self.line.heading, st.h
            return None, True
        climb = max(0.5, min(2.0 * p.climb_rate, p.climb_rate + 0.5 * (st.speed - p.climb_speed)))
        return Command(bank=g.bank_for_track(course_to_line(self.line, st), st), climb=climb,
                       speed=p.climb_speed, throttle=1.0), False

    # ------------------------------------------------------------------ approach
    def _approach(self, m, st, g):
        p = self.p
        x, _ = self.line.frame(st.lat, st.lon)
        if st.agl_wheels <= p.flare_height or st.on_ground:
            g.heading_hold = self.line.heading
            return None, True
        tan_g = math.tan(m.glide)
        h_path = self.line.height + max(0.0, m.touchdown - x) * tan_g
        leg = g.legs[g.leg] if g.leg >= 0 else None
        if leg is not None and h_path > leg.h_cap:         # level at the route's last height until the glide path
            h_path, tan_g = leg.h_cap, 0.0
        climb = -st.gs * tan_g + GLIDE_GAIN * (h_path - st.h)
        climb = max(-MAX_DESCENT_MPS, min(1.0, climb))
        if leg is not None and leg.arc is not None and leg.on_arc(*leg.frame(st.lat, st.lon)):
            bank = g.steer_leg(leg, st, g.max_bank)          # the fly-by turn onto the final from a route
        else:
            bank = g.bank_for_track(course_to_line(self.line, st), st)
        return Command(bank=bank, climb=climb, speed=p.approach_speed), False

    # ------------------------------------------------------------------ land
    def _land(self, m, st, g):
        if self.phase == 0:
            if st.on_ground:
                self._next_phase(st)
            else:
                sink = max(0.3, min(3.0, 0.3 * st.agl_wheels))
                return Command(bank=g.bank_for_track(course_to_line(self.line, st), st), climb=-sink,
                               throttle=0.0), False
        if st.gs < STOPPED_MPS:
            return None, True
        brake = m.brake * min(1.0, max(0.0, st.t - self.t_phase - 1.0) / BRAKE_RAMP_S)
        return Command(ground=True, heading=course_to_line(self.line, st, 60.0), throttle=0.0, brake=brake), False

    # ------------------------------------------------------------------ taxi
    def _taxi(self, m, st, g):
        x, _ = self.line.frame(st.lat, st.lon)
        left = m.distance - x
        stop = left <= st.gs * st.gs / (2.0 * self.p.taxi_decel)
        if self.phase == 0 and stop:
            self._next_phase(st)
        if self.phase == 1:
            if st.gs < STOPPED_MPS:
                return None, True
            return Command(ground=True, heading=course_to_line(self.line, st, 20.0), throttle=0.0,
                           brake=0.5), False
        # turn onto the line's heading first (slowly), then roll along it
        err = abs(wrap_angle(m.heading - st.psi))
        speed = m.speed if err < math.radians(20.0) else min(m.speed, 2.5)
        return Command(ground=True, heading=course_to_line(self.line, st, 20.0) if err < math.radians(45.0)
                       else m.heading, ground_speed=speed), False
