"""The simulated feed whose IMU epochs are ArduPilot's physics frames.

Per IMU epoch (one JSON frame, in lockstep): JSBSim flies the interval on the controls of
ArduPilot's last servo frame (mission.ServoMap); the IMU model measures it with the scenario's
errors and the receiver makes the fixes due (feeds/simulated.py, one epoch at a time); the fixes
go to ArduPilot as GPS_INPUT and the epoch's state as the JSON line (the measured rates and
specific force, the IMU's axes; the truth's position, velocity and attitude for SITL's own
barometer and compass, and JSBSim's calibrated airspeed for its pitot); then ArduPilot's next
servo frame, and what it sent on MAVLink (link.py) up to it. The epochs are joined into the
loop's usual chunks, so the harness's own navigator, the grading and the sinks see the same
measured data ArduPilot flew on, in the run's usual chunks.

The measured IMU of an epoch is the mean over its interval (what the harness's sensor gives);
SITL holds each frame's values until the next (its IMU backend samples them at its own rate), so
ArduPilot's EKF3 sees them about one and a half IMU intervals late, as it would a real sensor's
filtered output.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from harness.ardupilot import sitl as S
from harness.ardupilot.link import Link
from harness.feeds import concat
from harness.feeds.simulated import SimulatedFeed
from harness.layout import AirRow, Nav9
from harness.units import FT_TO_M, KTS_TO_MPS, RAD_TO_DEG

SCALE_M_PER_DEG = 111318.84502145034     # ArduPilot's LOCATION_SCALING_FACTOR, per degree (AP_Common/Location)
PA_PER_M = 12.0                           # static pressure per metre of height near sea level (SIM_BARO_RND is in m)
MGAUSS_PER_UT = 10.0                      # SIM_MAG_RND is in milligauss
AIRBORNE_S = 5.0                          # wheels off this long, then on: a touchdown
HARD_LANDING_MPS = 3.0                    # a sink rate at touchdown beyond this is warned (a light aircraft's gear)
SEVERITY_ERROR = 3                        # MAVLink severities up to ERROR are warned
RANGE_MAX_M = 100.0                       # the rangefinder's range beyond which it reads this


MISSING = ("'ardupilot' needs an ArduPlane SITL binary: set autopilot.ardupilot.binary or HARNESS_ARDUPILOT to one "
           "(built from ArduPilot's sources: ./waf configure --board sitl; ./waf plane; docs/ardupilot.md)")


def components(sc, path, source):
    """ArduPilotFeed's own arguments for a scenario (``path``: its file) and its JSBSim source:
    the binary and the parameter files resolved (refused naming the key where missing), the servo
    map of the aircraft, the mission of its plan."""
    from harness.ardupilot import mission as M
    from harness.errors import ScenarioError
    ap = sc.autopilot.ardupilot
    here = Path(path).resolve().parent         # (SITL runs in a folder of its own: every path absolute)
    exe = S.binary(ap.binary)
    key = "autopilot.ardupilot.binary" if ap.binary is not None else S.BINARY_ENV
    if exe is None:
        raise ScenarioError("autopilot.type", MISSING)
    if ap.binary is not None and not exe.is_absolute():
        exe = here / exe
    exe = exe.resolve()
    if not exe.is_file() or not os.access(exe, os.X_OK) or not exe.stat().st_mode & 0o111:
        raise ScenarioError(key, f"{exe}: {'no such file' if not exe.exists() else 'not an executable file'}; "
                            + MISSING.split(": ", 1)[1])
    info = source.info
    servos = M.servo_map(source.aircraft, info.ardupilot if info is not None else None,
                         info.meta_dir if info is not None else None)
    files = [Path(p).resolve() for p in servos.params]
    for f in files:
        if not f.is_file():
            raise ScenarioError("autopilot.type", f"'ardupilot': aircraft/{source.aircraft}/harness.yaml names "
                                f"the parameter file {f.name}, which is not there")
    if ap.params is not None:
        f = Path(ap.params).expanduser()
        f = f if f.is_absolute() else here / f
        if not f.is_file():
            raise ScenarioError("autopilot.ardupilot.params", f"file not found: {ap.params!r} (looked beside the "
                                "scenario)")
        files.append(f.resolve())
    spec = source.spec
    plan = M.build(spec.manoeuvres, (spec.lat, spec.lon, spec.alt, spec.runway_heading))
    # the receiver's latency as EKF3's GPS delay (0 would make it assume its 200 ms default)
    extra = {"GPS1_DELAY_MS": max(1, int(round(sc.gnss.latency_s * 1000.0)))}
    # SITL's own barometer and compass measure the truth: with the scenario's white noise where
    # it simulates those sensors (their biases and drifts are the harness's alone: docs/ardupilot.md)
    if sc.baro.enabled:
        extra["SIM_BARO_RND"] = round(sc.baro.noise_pa / PA_PER_M, 4)
    if sc.mag.enabled:
        extra["SIM_MAG_RND"] = round(sc.mag.noise_ut * MGAUSS_PER_UT, 3)
    return {"sitl": S.Sitl(exe, files, None, ap.speedup, extra, key), "servos": servos, "mission": plan,
            "gps_tow0": sc.gnss.pseudorange.gps_time_s}


class ArduPilotFeed(SimulatedFeed):
    """SimulatedFeed's arguments (``chunk_epochs``: the joined chunks' epochs), then ``sitl``
    (sitl.Sitl, not started), ``servos`` (mission.ServoMap), ``mission`` (mission.Mission),
    ``gps_tow0`` (GPS time of week at t = 0)."""

    def __init__(self, source, errors, receiver, gnss, *, sitl, servos, mission, gps_tow0, chunk_epochs, **kw):
        super().__init__(source, errors, receiver, gnss, chunk_epochs=1, **kw)
        self.batch = max(1, int(chunk_epochs))
        self.sitl, self.servos, self.mission = sitl, servos, mission
        self.physics = self.link = None
        self.tow0 = gps_tow0
        pm = source.fdm.get_property_manager()
        self._controls = [(s.value, s.channel - 1, [pm.get_node(p, True).set_double_value for p in s.properties])
                          for s in servos.servos]
        self._brakes = [pm.get_node(p, True).set_double_value for p in servos.brakes]
        self._gear = pm.get_node("forces/fbz-gear-lbs", True).get_double_value
        self._vc = pm.get_node("velocities/vc-kts", True).get_double_value
        self._agl = pm.get_node("position/h-agl-ft", True).get_double_value
        self._thr = servos.throttle_channel - 1
        self._seq = 0                  # the MISSION_CURRENT changes marked so far
        self._ias = None               # the air data's last measured airspeed (None: JSBSim's, exact)
        self._air_since = None         # the run time the wheels left the ground (None: on them)
        self.touchdowns = []           # (t, sink rate m/s) of each landing
        self.autopilot_name = "ArduPilot EKF3"
        self.reference_at = None       # graded against the truth (the sink's own)
        self.autopilot = self.estimate_rows    # the autopilot's estimate beside ours, as it grows (outputs/autopilot.py)

    def estimate_rows(self, start=0):
        """ArduPilot's rows from row ``start`` on (link.Link.estimate; before the start, none)."""
        return self.link.estimate(start) if self.link is not None else np.empty((0, 1 + Nav9.N))

    def _start(self):
        row = self._last                      # the truth's first row (layout.Truth): ArduPilot's home
        lat, lon, h = row[1:4]
        self._home = (lat, lon, h)
        self.sitl.home = (lat * RAD_TO_DEG, lon * RAD_TO_DEG, h, (self.initial_imu.truth[Nav9.YAW] * RAD_TO_DEG) % 360.0)
        self.physics = S.Physics()
        self.link = Link(self.mission, self.tow0)
        self.sitl.start(self.physics.port, self.link.port)

    def _state(self, t, w, f, nav):
        lat0, lon0, h0 = self._home
        lat, lon = nav[Nav9.LAT] * RAD_TO_DEG, nav[Nav9.LON] * RAD_TO_DEG
        north = (lat - lat0 * RAD_TO_DEG) * SCALE_M_PER_DEG
        east = (lon - lon0 * RAD_TO_DEG) * SCALE_M_PER_DEG * math.cos((nav[Nav9.LAT] + lat0) / 2)
        return S.state_line(round(t, 9), [float(x) for x in w], [float(x) for x in f],
                            [float(north), float(east), float(h0 - nav[Nav9.H])],
                            [float(x) for x in nav[Nav9.VN:Nav9.VD + 1]],
                            [float(x) for x in nav[Nav9.ROLL:Nav9.YAW + 1]],
                            self._ias if self._ias is not None else self._vc() * KTS_TO_MPS, self._range(nav))

    def _range(self, nav):
        """SITL's first rangefinder: the CG's height above the terrain along the body's down axis
        (exact: the one sensor the harness does not model), within RANGE_MAX_M."""
        c = math.cos(nav[Nav9.ROLL]) * math.cos(nav[Nav9.PITCH])
        agl = self._agl() * FT_TO_M
        return min(agl / c, RANGE_MAX_M) if c > 0.1 else RANGE_MAX_M

    def _exchange(self, t, line):
        """Answer the frame with ``line``; then the next frame's servos applied and what ArduPilot
        sent up to it read."""
        self.physics.send(line)
        pwm = self.physics.frame(t, self.sitl)
        self.link.poll(t)
        for value, ch, setters in self._controls:
            if pwm[ch]:
                v = value(pwm[ch])
                for s in setters:
                    s(v)
        if self._brakes:
            sm, wheels = self.servos, self._gear() != 0.0
            if wheels and 0 < pwm[self._thr] < sm.idle_pwm:
                left = right = 1.0
            elif wheels and sm.steer_gain and pwm[sm.steer_channel - 1]:
                x = sm.steer_gain * (pwm[sm.steer_channel - 1] - 1500.0) / 500.0
                left, right = max(x, 0.0), max(-x, 0.0)
            else:
                left = right = 0.0
            self._brakes[0](left)
            for s in self._brakes[1:]:
                s(right)
        self._mark()

    def _mark(self):
        """The manoeuvre each new mission item flies begins (the source's marks, the run's windows)."""
        seq = self.link.mission_seq
        while self._seq < len(seq):
            t, item = seq[self._seq]
            self._seq += 1
            of = self.mission.manoeuvre_of
            if 0 <= item < len(of) and of[item] >= 0:
                marks = self.source.marks
                if not marks or marks[-1][1] != of[item]:
                    marks.append((float(t), int(of[item])))

    def chunks(self):
        if self._last is None:
            self.initial()
        self._start()
        first = self.initial_imu
        self.physics.frame(0.0, self.sitl, S.START_S)
        self.link.poll(0.0)
        self._exchange(0.0, self._state(0.0, first.w, first.f, first.truth))
        buf, dt = [], self.dt
        for ch in super().chunks():           # one epoch each
            t = float(ch.t[0])
            if ch.sensors is not None and len(ch.sensors.get("airdata", ())):
                self._ias = float(ch.sensors["airdata"][-1, AirRow.IAS])     # the pitot: the harness's air data
            for fix in ch.fixes:
                self.link.gps(fix)
            self._exchange(t, self._state(t, ch.dtheta[0] / dt, ch.dv[0] / dt, ch.truth[0]))
            self._touchdowns(ch)
            buf.append(ch)
            if len(buf) == self.batch:
                yield concat(buf)
                buf = []
        if buf:
            yield concat(buf)

    def initial(self):
        self.initial_imu = super().initial()
        return self.initial_imu

    def _touchdowns(self, ch):
        """Each touchdown's sink rate (the truth's vertical speed as the wheels first take weight
        after at least AIRBORNE_S in the air), for the hard-landing warning."""
        wheels = self._gear() != 0.0
        t = float(ch.t[-1])
        if not wheels:
            self._air_since = t if self._air_since is None else self._air_since
        elif self._air_since is not None:
            if t - self._air_since >= AIRBORNE_S:
                self.touchdowns.append((t, float(ch.truth[-1, Nav9.VD])))
            self._air_since = None

    def warnings(self):
        out = super().warnings()
        for t, vd in self.touchdowns:
            if vd > HARD_LANDING_MPS:
                out.append(f"ArduPilot landed the {self.source.aircraft} at t = {t:.1f} s sinking at {vd:.1f} m/s, "
                           f"beyond {HARD_LANDING_MPS:g} m/s (a hard landing: its landing parameters, "
                           "aircraft/<name>/ardupilot.parm)")
        if self.link is not None:
            bad = [x for x in self.link.texts if x[1] <= SEVERITY_ERROR]
            if bad:
                out.append(f"ArduPilot reported {len(bad)} error{'s' if len(bad) > 1 else ''}, the first at t = "
                           f"{bad[0][0]:.1f} s: {bad[0][2]!r} (summary.json ardupilot.statustext)")
        return out

    def summary(self):
        s = super().summary()
        if self.link is not None:
            s["ardupilot"] = {**self.link.summary(), "touchdowns": [{"t_s": round(t, 3), "sink_mps": round(vd, 3)}
                                                                    for t, vd in self.touchdowns],
                              "frames": self.physics.frames, "resends": self.physics.resends,
                              "skipped_frames": self.physics.skipped, "frame_rate_hz": self.physics.rate_hz}
            if os.environ.get(S.KEEP_ENV) and self.sitl.dir is not None:
                s["ardupilot"]["folder"] = str(self.sitl.dir)        # (kept: its console output and DataFlash log)
        return s

    def close(self):
        if self.link is not None:
            self.link.close()
        if self.physics is not None:
            self.physics.close()
        self.sitl.stop()
        super().close()
