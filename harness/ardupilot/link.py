"""The MAVLink side of ArduPilot in the loop, on loopback: the harness is its ground station.

``Link.poll`` runs once per physics frame, before the frame is answered (SITL is waiting then,
so what is sent is in its socket when it resumes, at a known point of its time). It reads what
ArduPilot sent and moves the flight on, each step once the one before was acknowledged:

1. ArduPilot's heartbeat: its system id.
2. The mission (mission.py): MISSION_COUNT, then one MISSION_ITEM_INT per request, to its ACK.
3. Ready: EKF3 reports a horizontal position and velocity (EKF_STATUS_REPORT's flags) from the
   harness's fixes for READY_S of run time.
4. Armed (MAV_CMD_COMPONENT_ARM_DISARM), then AUTO (its custom mode 10): ArduPlane takes off.

A step not done within its time (run time: the lockstep's, not the wall's) ends the run naming
it and ArduPilot's last STATUSTEXT.

``gps`` sends one of the harness's fixes as GPS_INPUT (GPS1_TYPE 14): the fix's ellipsoidal
height as ArduPilot's altitude, its velocity, its reported sigmas as the accuracies, its DOPs
and satellites; an invalid fix (an outage) is not sent, so ArduPilot's GPS times out as a real
one does.

ArduPilot's estimate: GLOBAL_POSITION_INT (position, velocity) with the latest ATTITUDE, one
row per position message (none before EKF3 has a position), on the run's clock: SITL's clock
moves only with the JSON timestamps, so time_boot_ms / 1000 is run time plus a constant, measured
from the messages against the frame SITL had just taken (``clock_offset_s``). EKF_STATUS_REPORT's flags and
test ratios (innovations against their gates: not state variances, so no NEES) are kept for
summary.json.
"""
from __future__ import annotations

import math

import numpy as np

from harness.errors import FlightEnded
from harness.layout import Fix, Nav9
from harness.units import DEG_TO_RAD, RAD_TO_DEG

AUTO_MODE = 10                  # ArduPlane's custom mode AUTO
HEARTBEAT_S = 30.0              # run time for each step before the run ends naming it
MISSION_S = 30.0
READY_S = 5.0                   # EKF3's position flags held this long before arming
READY_BY_S = 180.0
ARM_S = 30.0
RETRY_S = 2.0                   # a command or the mission count sent again after this much run time
EKF_POS_HORIZ_ABS, EKF_VELOCITY_HORIZ, EKF_CONST_POS_MODE = 16, 2, 128
GPS_WEEK = 2400                 # GPS_INPUT's week (2026): ArduPilot's clock only
ROWS_GROW = 4096                # estimate rows per buffer growth
CLOCK_SAMPLES = 200             # messages that measure SITL's clock against the run's
TEXTS = 200                     # ArduPilot's last STATUSTEXT messages kept for summary.json


class Link:
    """The ground-station end. ``mission``: mission.Mission; ``gps_tow0``: GPS time of week at
    t = 0, s."""

    def __init__(self, mission, gps_tow0=0.0):
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
        self.port = self.conn.port.getsockname()[1]
        self.mav = self.conn.mav
        self.mission = mission
        self.tow0 = gps_tow0
        self.target = None
        self.stage = "heartbeat"
        self.since = 0.0              # run time the stage began
        self.sent_at = -1e9           # run time of the last (re)send
        self.ready_since = None
        self.armed = False
        self.mode = None
        self.texts = []               # (t, severity, text): ArduPilot's STATUSTEXT
        self.att = None               # the last ATTITUDE: (time_boot_ms, roll, pitch, yaw)
        self.rows = np.empty((ROWS_GROW, 1 + Nav9.N))
        self.n = 0
        self.ekf = []                 # (t, flags, vel, pos_h, pos_v, compass) of EKF_STATUS_REPORT
        self.mission_seq = []         # (t, seq): MISSION_CURRENT's changes
        self.times = {}               # stage -> run time it was reached
        self.gps_sent = 0
        self.t_sent = 0.0             # the run time of the state SITL last took (``poll``'s t)
        self.offsets, self.offset = [], 0.0
        self.refusals = 0             # the mission refused and sent again (while ArduPilot boots)

    # ------------------------------------------------------------------ per frame
    def poll(self, t):
        """Read what ArduPilot sent in answer to the state of run time t; move the flight on; end
        the run if a step overran."""
        self.t_sent = t
        recv = self.conn.recv_match
        while True:
            m = recv(blocking=False)
            if m is None:
                break
            self._take(m, t)
        self._advance(t)

    def _take(self, m, t):
        kind = m.get_type()
        if kind == "GLOBAL_POSITION_INT":
            self._clock(m.time_boot_ms)
            self._position(m)
        elif kind == "ATTITUDE":
            self._clock(m.time_boot_ms)
            self.att = (m.time_boot_ms, m.roll, m.pitch, m.yaw)
        elif kind == "HEARTBEAT":
            if m.get_srcComponent() != 1 or m.type == 6:        # (a ground station's own)
                return
            if self.target is None:
                self.target = m.get_srcSystem()
            self.armed = bool(m.base_mode & 128)
            self.mode = m.custom_mode
        elif kind == "EKF_STATUS_REPORT":
            self.ekf.append((t, m.flags, m.velocity_variance, m.pos_horiz_variance, m.pos_vert_variance,
                             m.compass_variance))
        elif kind == "STATUSTEXT":
            self.texts.append((round(t, 2), m.severity, m.text.strip()))
        elif kind == "MISSION_CURRENT":
            if not self.mission_seq or self.mission_seq[-1][1] != m.seq:
                self.mission_seq.append((t, m.seq))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and self.stage == "mission":
            if 0 <= m.seq < len(self.mission.items):
                self.mav.mission_item_int_send(self.target, 1, *self.mission.items[m.seq])
        elif kind == "MISSION_ACK" and self.stage == "mission":
            if m.type != 0 and t - self.since < MISSION_S:     # (a booting ArduPilot has no mission storage yet)
                self.sent_at = t
                self.refusals += 1
                return
            if m.type != 0:
                raise FlightEnded(t, f"ArduPilot refused the mission at t = {t:.2f} s (MAV_MISSION_RESULT "
                                  f"{m.type}){self._last_text()}")
            self._next("ready", t)

    def _clock(self, time_boot_ms):
        """SITL's clock minus the run's: from each message's time against the frame just answered
        (SITL's clock moves only with the frames, so the difference is constant)."""
        if len(self.offsets) < CLOCK_SAMPLES:
            self.offsets.append(time_boot_ms / 1000.0 - self.t_sent)
            self.offset = float(np.median(self.offsets))

    def _position(self, m):
        if m.lat == 0 and m.lon == 0:         # no position yet (EKF3 without an origin)
            return
        if self.n == self.rows.shape[0]:
            self.rows = np.concatenate([self.rows, np.empty((ROWS_GROW, self.rows.shape[1]))])
        r = self.rows[self.n]
        r[0] = m.time_boot_ms / 1000.0
        r[1 + Nav9.LAT], r[1 + Nav9.LON] = m.lat * 1e-7 * DEG_TO_RAD, m.lon * 1e-7 * DEG_TO_RAD
        r[1 + Nav9.H] = m.alt / 1000.0
        r[1 + Nav9.VN], r[1 + Nav9.VE], r[1 + Nav9.VD] = m.vx / 100.0, m.vy / 100.0, m.vz / 100.0
        if self.att is not None:
            r[1 + Nav9.ROLL:] = self.att[1:]
        else:
            r[1 + Nav9.ROLL:] = np.nan
        self.n += 1

    def _next(self, stage, t):
        self.times[stage] = round(t, 3)
        self.stage, self.since, self.sent_at = stage, t, -1e9

    def _due(self, t):
        if t - self.sent_at >= RETRY_S:
            self.sent_at = t
            return True
        return False

    def _advance(self, t):
        st, waited = self.stage, t - self.since
        if st == "heartbeat":
            if self.target is not None:
                self._next("mission", t)
            elif waited > HEARTBEAT_S:
                raise FlightEnded(t, f"no heartbeat from ArduPilot within {HEARTBEAT_S:g} s of run time")
        elif st == "mission":
            if self._due(t):
                self.mav.mission_count_send(self.target, 1, len(self.mission.items))
            if waited > MISSION_S:
                raise FlightEnded(t, f"ArduPilot did not take the mission within {MISSION_S:g} s"
                                  f"{self._last_text()}")
        elif st == "ready":
            if self._ekf_ready():
                self.ready_since = t if self.ready_since is None else self.ready_since
                if t - self.ready_since >= READY_S:
                    self._next("arm", t)
            else:
                self.ready_since = None
            if t > READY_BY_S:
                raise FlightEnded(t, f"ArduPilot's EKF3 reported no position from the harness's fixes by t = "
                                  f"{READY_BY_S:g} s{self._last_text()}")
        elif st == "arm":
            if self.armed:
                self._next("auto", t)
            elif self._due(t):
                self.mav.command_long_send(self.target, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            if waited > ARM_S:
                raise FlightEnded(t, f"ArduPilot did not arm within {ARM_S:g} s{self._last_text()}")
        elif st == "auto":
            if self.mode == AUTO_MODE:
                self._next("flying", t)
            elif self._due(t):
                self.mav.command_long_send(self.target, 1, 176, 0, 1, AUTO_MODE, 0, 0, 0, 0, 0)
            if waited > ARM_S:
                raise FlightEnded(t, f"ArduPilot did not enter AUTO within {ARM_S:g} s{self._last_text()}")

    def _ekf_ready(self):
        if not self.ekf:
            return False
        flags = self.ekf[-1][1]
        return bool(flags & EKF_POS_HORIZ_ABS and flags & EKF_VELOCITY_HORIZ and not flags & EKF_CONST_POS_MODE)

    def _last_text(self):
        return f" (its last message: {self.texts[-1][2]!r})" if self.texts else ""

    # ------------------------------------------------------------------ GNSS
    def gps(self, fix):
        """One of the harness's fixes (layout.Fix) as GPS_INPUT; an invalid one is not sent."""
        if self.target is None or not fix[Fix.VALID]:
            return
        tow = self.tow0 + fix[Fix.T]
        week = GPS_WEEK + int(tow // 604800.0)
        sig_h = math.sqrt(max(fix[Fix.R_PN], fix[Fix.R_PE]))
        sig_v = math.sqrt(fix[Fix.R_PD])
        sig_s = math.sqrt(max(fix[Fix.R_VN], fix[Fix.R_VE], fix[Fix.R_VD]))
        hdop = fix[Fix.HDOP] if math.isfinite(fix[Fix.HDOP]) else 1.0
        vdop = fix[Fix.VDOP] if math.isfinite(fix[Fix.VDOP]) else 1.5
        sats = int(fix[Fix.SATS]) if math.isfinite(fix[Fix.SATS]) else 12
        self.mav.gps_input_send(int(round(fix[Fix.T] * 1e6)), 0, 0, int(round((tow % 604800.0) * 1000.0)), week, 3,
                                int(round(fix[Fix.LAT] * RAD_TO_DEG * 1e7)), int(round(fix[Fix.LON] * RAD_TO_DEG * 1e7)),
                                float(fix[Fix.H]), float(hdop), float(vdop), float(fix[Fix.VN]), float(fix[Fix.VE]),
                                float(fix[Fix.VD]), float(sig_s), float(sig_h), float(sig_v), sats)
        self.gps_sent += 1

    # ------------------------------------------------------------------ results
    def estimate(self, start=0):
        """ArduPilot's estimate from its row ``start`` on: (n - start, 1 + Nav9.N), run time then
        Nav9 (SI), in time order (a copy: the clock offset taken off)."""
        rows = self.rows[start:self.n].copy()
        rows[:, 0] -= self.offset
        return rows

    def summary(self):
        ekf = np.array([e[2:] for e in self.ekf]) if self.ekf else np.empty((0, 4))
        out = {"stages_t_s": dict(self.times), "gps_input_sent": self.gps_sent, "estimate_rows": int(self.n),
               "mission_refusals": self.refusals, "clock_offset_s": round(self.offset, 4),
               "clock_offset_spread_s": round(float(np.ptp(self.offsets)), 4) if self.offsets else None,
               "statustext": [list(x) for x in self.texts[-TEXTS:]]}
        if len(ekf):
            out["ekf_status"] = {"reports": int(len(ekf)),
                                 "max_test_ratio": {k: round(float(ekf[:, i].max()), 3) for i, k in
                                                    enumerate(("velocity", "pos_horiz", "pos_vert", "compass"))},
                                 "last_flags": int(self.ekf[-1][1])}
        return out

    def close(self):
        try:
            self.conn.close()
        except OSError:
            pass
