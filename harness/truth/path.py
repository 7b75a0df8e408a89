"""The desired path: the legs a flight plan defines, each in its own flat frame.

A leg is a straight line over the ground with a height profile: a track-to-fix leg of a
``route`` (from one waypoint to the next, the height along the straight line between their
altitudes), or the final approach segment of an ``approach`` (the runway's extended centreline,
the height on the glide path down to the aim point ``touchdown`` past the runway's start).

Each leg's frame is flat about its start (the Runway convention of truth/ground.py): x along the
leg's course, y to its right, both linear in latitude and longitude. Because the map is linear,
cross-track distances of two points differ by exactly the cross-track component of their
separation, so total system error = navigation system error + flight technical error holds to
rounding (the path definition error is zero by definition: the path *is* this line). Over a leg
of 20 km the flat frame departs from the great circle by under 0.1 m at mid-latitudes.

Path errors (ICAO Doc 9613, Performance-based Navigation Manual, Part A 2.2; RTCA DO-236C):
- TSE = true position - desired position (cross-track: the true position's y; vertical: the
  true height less the desired height),
- FTE = estimated position - desired position (what the autopilot sees and steers out),
- NSE = true position - estimated position, so TSE = NSE + FTE.
The desired point is the point of the path abeam the *estimated* position: where the system
thinks it is along the leg. Flying on the truth, estimate and truth are one: NSE = 0, TSE = FTE.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness.units import FT_TO_M

WGS84_A = 20925646.32546 * FT_TO_M                   # harness.ins.earth's (JSBSim's) ellipsoid, without numba
WGS84_E2 = 1.0 - (20855486.5951 * FT_TO_M / WGS84_A) ** 2
FAR_M = 1e9                    # "no end" of a final approach's height profile before the runway


@dataclass(frozen=True)
class Leg:
    """A leg: its frame's origin (lat, lon rad, height m), course (rad), length (m; x from 0 to
    length), and height profile h(x) = h_end + grade (clip(x, x_lo, length) - length)."""
    index: int                 # the leg's number in the flight plan (path.csv's leg)
    manoeuvre: int             # the manoeuvre that flies it (its index in truth.manoeuvres)
    kind: str                  # "tf" (a route's leg) | "final" (an approach)
    lat: float
    lon: float
    h0: float
    course: float
    length: float
    h_end: float
    grade: float               # dh/dx
    x_lo: float                # where the profile starts (0, or -FAR_M for a final approach)
    rnp: float | None          # m, or None
    arc: tuple | None = None   # the fly-by turn onto this leg from the previous one (``turn_onto``), or None
    h_cap: float = math.inf    # a final approach after a route: level at the route's last height until the glide path

    @property
    def _k(self):
        """The frame's constants, made at first use (where the flight is: see _scales)."""
        k = self.__dict__.get("_kk")
        if k is None:
            k = _scales(self.lat, self.h0) + (math.cos(self.course), math.sin(self.course))
            object.__setattr__(self, "_kk", k)
        return k

    def frame(self, lat, lon):
        """(x along, y to the right), m; arrays or floats."""
        sn, se, c, s = self._k
        n = (lat - self.lat) * sn
        e = (lon - self.lon) * se
        return n * c + e * s, -n * s + e * c

    def point(self, x, y=0.0):
        """(lat, lon) of frame point (x, y)."""
        sn, se, c, s = self._k
        return self.lat + (x * c - y * s) / sn, self.lon + (x * s + y * c) / se

    def height(self, x):
        """The desired height (m) at x along the leg (an array, or a float: the autopilot's, every period)."""
        if isinstance(x, float):
            h = self.h_end + self.grade * (min(max(x, self.x_lo), self.length) - self.length)
            return min(h, self.h_cap)
        h = self.h_end + self.grade * (np.clip(x, self.x_lo, self.length) - self.length)
        return np.minimum(h, self.h_cap) if self.h_cap < math.inf else h

    def on_arc(self, x, y):
        """Whether frame points (x, y) are in the turn onto this leg: past the turn's start on the
        previous leg and before its end on this one."""
        if self.arc is None:
            return np.zeros(np.shape(x), bool) if np.ndim(x) else False
        xq, d, radius, sign, ux, uy = self.arc
        return (x < xq + d) & ((x - (xq - d * ux)) * ux + (y + d * uy) * uy > 0.0)

    def arc_xtrack(self, x, y):
        """Cross-track distance (m, > 0 right of the path) of frame points on the turn, and the
        tangent course (rad, true) there."""
        xq, d, radius, sign, ux, uy = self.arc
        cx, cy = xq + d, sign * radius
        r = np.hypot(x - cx, y - cy)
        theta = np.arctan2(y - cy, x - cx)
        return sign * (radius - r), self.course + theta + sign * 0.5 * math.pi

    def arc_point(self, x, y):
        """(x, y) of the turn's point nearest frame points (x, y)."""
        xq, d, radius, sign, ux, uy = self.arc
        cx, cy = xq + d, sign * radius
        r = np.maximum(np.hypot(x - cx, y - cy), 1e-9)
        return cx + radius * (x - cx) / r, cy + radius * (y - cy) / r


def _scales(lat, h):
    """(m per rad of latitude, m per rad of longitude) at latitude lat, height h (WGS-84)."""
    from harness.ins.earth import radii       # numba: loaded where the flight is, not before it forks
    r_n, r_e = radii(lat)
    return r_n + h, (r_e + h) * math.cos(lat)


def _course_length(a, b):
    """Course (rad) and length (m) from geodetic point a to b, (lat, lon, h), in a's flat frame
    (WGS-84 radii in closed form here: the legs are made before a flight forks, without numba)."""
    s2 = math.sin(a[0]) ** 2
    d = 1.0 - WGS84_E2 * s2
    sn = WGS84_A * (1.0 - WGS84_E2) / (d * math.sqrt(d)) + a[2]
    se = (WGS84_A / math.sqrt(d) + a[2]) * math.cos(a[0])
    n, e = (b[0] - a[0]) * sn, (b[1] - a[1]) * se
    return math.atan2(e, n), math.hypot(n, e)


def legs(manoeuvres, start_runway=None, turn_radius=None):
    """Every leg of a flight plan (specs.Manoeuvre), in order, and per manoeuvre the index of its
    first leg (or -1). ``start_runway``: the start's runway (lat, lon, height, heading), for an
    approach that names none. ``turn_radius(m)``: a route's fly-by turn radius (m), from which
    each leg after a waypoint begins with its turn (``turn_onto``); None: sharp corners."""
    out, first = [], []
    prev = None                    # the leg before, when the plan flies straight on from it
    for i, m in enumerate(manoeuvres):
        radius = turn_radius(m) if turn_radius is not None and m.kind == "route" else None
        if m.kind == "route":
            first.append(len(out))
            for k, (a, b) in enumerate(zip(m.waypoints[:-1], m.waypoints[1:])):
                course, length = _course_length(a, b)
                leg = Leg(len(out), i, "tf", a[0], a[1], a[2], course, length, b[2],
                          (b[2] - a[2]) / length if length > 0 else 0.0, 0.0, m.rnp)
                out.append(turn_onto(leg, out[-1], radius) if k and radius else leg)
            prev = radius
        elif m.kind == "approach":
            rw = m.runway if m.runway is not None else start_runway
            first.append(len(out))
            lat, lon, h, heading = rw
            # down the glide path to the aim point, level on the runway after it
            leg = Leg(len(out), i, "final", lat, lon, h, heading, m.touchdown, h, -math.tan(m.glide), -FAR_M, m.rnp)
            if prev and out and out[-1].kind == "tf" and out[-1].manoeuvre == i - 1:
                leg = turn_onto(leg, out[-1], prev, i)
            out.append(leg)
            prev = None
        else:
            first.append(-1)
            prev = None
    return out, first


CORNER_OFF_M = 50.0            # a route's last waypoint may lie this far off the final approach's centreline


def turn_onto(leg, before, radius, manoeuvre=None):
    """``leg`` beginning with the fly-by turn of ``radius`` from ``before``: an arc tangent to
    both lines, starting R tan(dpsi / 2) before the corner (the previous leg's end) and ending as
    far after it (ARINC 424's fly-by transition with a fixed radius)."""
    import dataclasses
    turn = math.remainder(leg.course - before.course, 2.0 * math.pi)          # > 0: to the right
    if abs(turn) < 1e-3:
        return leg
    end_lat, end_lon = before.point(before.length)
    xq, yq = leg.frame(end_lat, end_lon)
    if abs(yq) > CORNER_OFF_M:
        from harness.errors import ScenarioError
        raise ScenarioError(f"truth.manoeuvres.{manoeuvre - 1}.waypoints", f"the route's last waypoint lies "
                            f"{abs(yq):.0f} m off the approach's extended centreline: put it on the centreline "
                            f"(within {CORNER_OFF_M:g} m), where the turn onto the final begins")
    d = radius * math.tan(0.5 * abs(turn))
    rel = before.course - leg.course
    cap = before.h_end if leg.kind == "final" else math.inf       # the glide path is met from level flight
    return dataclasses.replace(leg, arc=(xq, d, radius, 1.0 if turn > 0 else -1.0, math.cos(rel), math.sin(rel)),
                               h_cap=cap)


COLUMNS = 11     # errors' columns: the six errors, the desired point (3), the estimate's along-track, the leg's RNP


def errors(leg_of, legs_, lat_t, lon_t, h_t, lat_e, lon_e, h_e):
    """Per epoch on a leg (``leg_of`` >= 0): cross-track and vertical TSE, NSE, FTE (m), the
    desired point (lat, lon rad, height m) abeam the estimate, the along-track distance of the
    estimate (m) and the leg's RNP (m, NaN: none). Rows of epochs off every leg are NaN."""
    n = len(leg_of)
    out = np.full((n, COLUMNS), np.nan)
    for j in np.unique(leg_of[leg_of >= 0]):
        sel = np.flatnonzero(leg_of == j)
        leg = legs_[int(j)]
        xt, yt = leg.frame(lat_t[sel], lon_t[sel])
        xe, ye = leg.frame(lat_e[sel], lon_e[sel])
        px, py = xe.copy(), np.zeros_like(xe)            # the desired point: abeam the estimate
        at, ae = yt.copy(), ye.copy()                    # cross-track of the truth and of the estimate
        arc = leg.on_arc(xe, ye)                         # in the turn onto the leg: from the arc
        if arc.any():
            at[arc], _ = leg.arc_xtrack(xt[arc], yt[arc])
            ae[arc], _ = leg.arc_xtrack(xe[arc], ye[arc])
            px[arc], py[arc] = leg.arc_point(xe[arc], ye[arc])
        h_des = leg.height(xe)
        out[sel, 0], out[sel, 1], out[sel, 2] = at, at - ae, ae                 # cross-track TSE, NSE, FTE
        out[sel, 3], out[sel, 4], out[sel, 5] = h_t[sel] - h_des, h_t[sel] - h_e[sel], h_e[sel] - h_des
        out[sel, 6], out[sel, 7] = leg.point(px, py)
        out[sel, 8], out[sel, 9] = h_des, xe
        out[sel, 10] = np.nan if leg.rnp is None else leg.rnp
    return out
