"""A scenario's plan as ArduPlane's mission, and an aircraft's servo map.

The mission (MISSION_ITEM_INT rows: seq, frame, command, current, autocontinue, param1-4, x, y,
z), from truth.manoeuvres (the vocabulary ArduPlane's AUTO flies; anything else is refused at
load, checks.py):

- ``takeoff``: NAV_TAKEOFF to climb_m above the runway, at TAKEOFF_PITCH_DEG at least;
- ``route``: one NAV_WAYPOINT per waypoint, its altitude above the ellipsoid (ArduPilot's datum
  here: sitl.py);
- ``approach``: DO_LAND_START, then the final approach fix on the runway's centreline where the
  glide path is FAF_HEIGHT_M above the runway, then NAV_LAND at the touchdown point (ArduPlane
  descends the straight line between them);
- ``land``: the landing itself is NAV_LAND's; the brakes are the servo map's (below).

Item 0 is home (ArduPilot writes its own there).

The servo map (aircraft/<name>/harness.yaml ``ardupilot``): per ArduPilot output channel, the
JSBSim properties it drives and the linear map from its PWM range to theirs; ``brakes``: the
properties set to 1 while the aircraft is on its wheels with the throttle channel at idle (below
``idle_pwm``), and to 0 otherwise: ArduPlane has no wheel-brake output of its own in AUTO;
``brake_steering`` ({channel, gain}): on the wheels under power, that channel's deflection from
1500 us (as a fraction of 500) times ``gain`` brakes one wheel, the left above 1500: the nose
wheel steering a model lacks (JSBSim's c172x ignores its steering command).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from harness.errors import ScenarioError
from harness.truth.ground import Runway
from harness.units import RAD_TO_DEG

NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF, DO_LAND_START = 16, 21, 22, 189
FRAME_GLOBAL_INT, FRAME_RELATIVE_INT = 5, 6
TAKEOFF_PITCH_DEG = 8.0
FAF_HEIGHT_M = 100.0
FLOWN = ("takeoff", "route", "approach", "land")     # the manoeuvres a mission holds


@dataclass(frozen=True)
class Mission:
    items: tuple                 # MISSION_ITEM_INT's arguments after target system and component
    manoeuvre_of: tuple          # per item, the index of the manoeuvre it flies (-1: home)


def _item(seq, frame, cmd, lat, lon, alt, p1=0.0, p2=0.0, p3=0.0, p4=0.0):
    return (seq, frame, cmd, 0, 1, float(p1), float(p2), float(p3), float(p4),
            int(round(lat * RAD_TO_DEG * 1e7)), int(round(lon * RAD_TO_DEG * 1e7)), float(alt))


def build(manoeuvres, runway):
    """The Mission of a FlightSpec's manoeuvres (specs.Manoeuvre, SI); ``runway``: (lat rad, lon
    rad, height m, heading rad) of the start."""
    lat0, lon0, h0, hdg0 = runway
    items = [_item(0, FRAME_GLOBAL_INT, NAV_WAYPOINT, lat0, lon0, h0)]
    of = [-1]
    for i, m in enumerate(manoeuvres):
        if m.kind == "takeoff":
            items.append(_item(len(items), FRAME_RELATIVE_INT, NAV_TAKEOFF, lat0, lon0, m.climb, p1=TAKEOFF_PITCH_DEG))
            of.append(i)
        elif m.kind == "route":
            for lat, lon, alt in m.waypoints:
                items.append(_item(len(items), FRAME_GLOBAL_INT, NAV_WAYPOINT, lat, lon, alt))
                of.append(i)
        elif m.kind == "approach":
            lat, lon, h, hdg = m.runway if m.runway is not None else runway
            rw = Runway(lat, lon, h, hdg)
            faf = FAF_HEIGHT_M / math.tan(m.glide)
            items.append(_item(len(items), FRAME_GLOBAL_INT, DO_LAND_START, 0.0, 0.0, 0.0))
            of.append(i)
            flat, flon = rw.point(m.touchdown - faf, 0.0)
            items.append(_item(len(items), FRAME_GLOBAL_INT, NAV_WAYPOINT, flat, flon, h + FAF_HEIGHT_M))
            of.append(i)
            tlat, tlon = rw.point(m.touchdown, 0.0)
            items.append(_item(len(items), FRAME_GLOBAL_INT, NAV_LAND, tlat, tlon, h))
            of.append(i)
        elif m.kind != "land":
            raise ScenarioError("truth.manoeuvres", f"{m.kind}: ArduPlane's mission flies {', '.join(FLOWN)}")
    return Mission(tuple(items), tuple(of))


@dataclass(frozen=True)
class Servo:
    channel: int                 # 1-based
    properties: tuple
    pwm: tuple                   # (low, high) us
    to: tuple                    # the properties' values at low and high

    def value(self, pwm_us):
        lo, hi = self.pwm
        x = min(max((pwm_us - lo) / (hi - lo), 0.0), 1.0)
        return self.to[0] + x * (self.to[1] - self.to[0])


@dataclass(frozen=True)
class ServoMap:
    servos: tuple
    brakes: tuple = ()           # (left, right) wheel brake properties
    throttle_channel: int = 3
    idle_pwm: float = 1050.0
    params: tuple = ()           # parameter files shipped with the aircraft (paths), before the scenario's
    steer_channel: int = 0       # brake steering on the wheels: this channel's deflection from its middle ...
    steer_gain: float = 0.0      # ... times this brakes one wheel (above the middle: the first of ``brakes``)


def servo_map(aircraft, meta, folder=None):
    """The ServoMap of an aircraft's harness.yaml ``ardupilot`` block (``meta``: its dict, None
    when it has none)."""
    where = f"aircraft/{aircraft}/harness.yaml"
    if not meta or "servos" not in meta:
        raise ScenarioError("autopilot.type", f"'ardupilot': the {aircraft} has no ArduPilot servo map: give "
                            f"ardupilot: servos: in {where} (docs/ardupilot.md)")
    servos = []
    try:
        for s in meta["servos"]:
            props = s["properties"] if isinstance(s["properties"], list) else [s["properties"]]
            servos.append(Servo(int(s["channel"]), tuple(props), tuple(float(x) for x in s.get("pwm", (1000, 2000))),
                                tuple(float(x) for x in s["to"])))
    except (KeyError, TypeError, ValueError) as e:
        raise ScenarioError("autopilot.type", f"'ardupilot': {where}: ardupilot.servos: each needs channel, "
                            f"properties, to ({type(e).__name__}: {e})") from None
    params = tuple(str(folder / p) if folder is not None else p for p in meta.get("params", []))
    steer = meta.get("brake_steering") or {}
    brakes = tuple(meta.get("brakes", ()))
    if steer and len(brakes) != 2:
        raise ScenarioError("autopilot.type", f"'ardupilot': {where}: ardupilot.brake_steering needs brakes: "
                            "[left, right]")
    return ServoMap(tuple(servos), brakes, int(meta.get("throttle_channel", 3)), float(meta.get("idle_pwm", 1050.0)),
                    params, int(steer.get("channel", 0)), float(steer.get("gain", 0.0)))
