"""ArduPilot's SITL as a real component: the process, and its JSON physics link.

The process. ``Sitl`` starts the user's binary (``autopilot.ardupilot.binary`` or
``HARNESS_ARDUPILOT``) in a temporary folder of its own (its EEPROM, logs and output), with:

- ``--model json:127.0.0.1`` and ``--sim-port-out`` the harness's physics port;
- ``--serial0 udpclient:127.0.0.1:<port>``: its MAVLink to the harness (link.py); SERIAL1-8
  ``none``, so that it opens no TCP port for a ground station;
- ``--home`` the runway, its height the ellipsoidal height of the scenario (ArduPilot takes it as
  its altitude datum, and is given the receiver's ellipsoidal heights, so heights compare as they
  are);
- ``--defaults`` the scenario's parameter file, then the harness's own (``HARNESS_PARAMS``: what
  the harness needs, applied last, so no user file can undo it).

Every port is on loopback. The one socket SITL does not bind itself is its JSON sender, whose
ephemeral port the kernel binds on every address (ArduPilot's SIM_JSON.cpp has no bind): what
reaches that port from elsewhere it reads as a state (docs/ardupilot.md). The process is a new session with the parent-death signal set
(``PR_SET_PDEATHSIG``): ``stop`` ends its group, and if the harness itself is killed the kernel
ends ArduPilot with it.

The link (ArduPilot's libraries/SITL/SIM_JSON.cpp and examples/JSON/readme.md). ArduPilot sends
one servo frame per physics step (uint16 magic 18458, uint16 frame rate, uint32 frame count,
uint16 pwm[16]; magic 29569 with 32 channels) to the physics port and waits for one JSON line;
``Physics.frame`` returns the next new frame's PWM:

- a frame with the count already answered is a resend (SITL resends after a second of wall time
  without an answer: the harness was slow, compiling or paused): it is counted and not
  answered, as ArduPilot's own example backends do. The answer already sent reaches SITL
  (loopback loses nothing); a second one would wait in its socket and be taken as the next
  frame's, putting the two sides one frame out of step for the rest of the flight (a run paused
  for 3 s flew another flight before this rule). An answer truly lost is a hung autopilot below;
- a count lower than the last is SITL restarted (the protocol's reset): within a run that is a
  new autopilot in mid-flight, so the run ends naming it (errors.FlightEnded);
- a count that skips is counted (``skipped``; SITL counts frames it received an answer to, so on
  loopback it does not happen);
- no frame for ``HUNG_S`` (SITL resends every second while it waits), or the process gone: the
  run ends with the reason and the last lines ArduPilot printed (exit 1).

The JSON line is compact (``separators=(",", ":")``): SITL's parser silently drops a line with
spaces after the separators.
"""
from __future__ import annotations

import ctypes
import math
import os
import re
import select
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
from pathlib import Path

from harness.errors import FlightEnded, ScenarioError
from harness.procs import remove_leftovers

BINARY_ENV = "HARNESS_ARDUPILOT"
HUNG_ENV = "HARNESS_ARDUPILOT_HUNG_S"   # wall seconds without a frame before ArduPilot counts as hung
KEEP_ENV = "HARNESS_ARDUPILOT_KEEP"     # set: SITL's folder (its output, EEPROM, logs) is kept and named
SERVO16, SERVO32 = struct.Struct("<HHI16H"), struct.Struct("<HHI32H")
MAGIC16, MAGIC32 = 18458, 29569
_MAGIC16, _MAGIC32 = MAGIC16.to_bytes(2, "little"), MAGIC32.to_bytes(2, "little")     # (a frame's first bytes)
START_S = 60.0          # wall seconds for a starting SITL's first frame
HUNG_S = 10.0           # wall seconds without a frame: ArduPilot hung (a waiting SITL resends every 1 s)
STOP_S = 5.0            # wall seconds for SIGTERM before SIGKILL
SERIALS = 8             # SERIAL1 .. SERIAL8 set to none
DIR_RE = re.compile(r"harness-ardupilot-(?P<pid>\d+)-.*")     # a run's SITL folder, named with its process
PR_SET_PDEATHSIG = 1
CRASHED = "segmentation fault"      # what SITL prints as it crashes (then it runs its stack-dump scripts)

# What the harness needs, applied after the scenario's file (the documented list: docs/ardupilot.md)
HARNESS_PARAMS = {
    "GPS1_TYPE": 14,            # GPS from MAVLink GPS_INPUT: the harness's receiver
    "GPS2_TYPE": 0,
    "GPS_AUTO_SWITCH": 0,
    "SIM_GPS_DISABLE": 1,       # SITL's own GPS simulation off
    "SIM_IMU_COUNT": 1,         # one IMU: the harness's
    "INS_ENABLE_MASK": 1,
    "SIM_DRIFT_SPEED": 0,       # SITL's own gyro drift off
    "SIM_DRIFT_TIME": 0,
    "SIM_ACC1_RND": 0, "SIM_GYR1_RND": 0,       # SITL's own IMU noise off (what is left: docs/ardupilot.md)
    "SIM_ACC1_BIAS_X": 0, "SIM_ACC1_BIAS_Y": 0, "SIM_ACC1_BIAS_Z": 0,
    "SIM_GYR1_BIAS_X": 0, "SIM_GYR1_BIAS_Y": 0, "SIM_GYR1_BIAS_Z": 0,
    "SIM_VIB_FREQ_X": 0, "SIM_VIB_FREQ_Y": 0, "SIM_VIB_FREQ_Z": 0, "SIM_VIB_MOT_MAX": 0,
    "SIM_BARO_RND": 0, "SIM_MAG_RND": 0, "SIM_ARSPD_RND": 0,    # SITL's baro, compass and pitot: exact
    "SIM_WIND_SPD": 0, "SIM_WIND_TURB": 0,       # SITL's wind acts on its own models only: JSBSim flies the air
    "AHRS_EKF_TYPE": 3, "EK3_ENABLE": 1, "EK2_ENABLE": 0,
    "ARMING_CHECK": 0,          # no RC, no calibration: the harness arms once EKF3 reports a position
    "THR_FAILSAFE": 0, "FS_GCS_ENABL": 0, "FS_SHORT_ACTN": 3, "FS_LONG_ACTN": 3,
    "RC_OPTIONS": 0,
    "SR0_POSITION": 10, "SR0_EXTRA1": 10, "SR0_EXTRA3": 2, "SR0_EXT_STAT": 1,   # the estimate, 10 Hz
    "SR0_RAW_SENS": 0, "SR0_RC_CHAN": 0, "SR0_RAW_CTRL": 0, "SR0_EXTRA2": 0, "SR0_ADSB": 0, "SR0_PARAMS": 10,
    "LOG_DISARMED": 0,
}


def binary(given):
    """The ArduPlane SITL binary: ``given`` (the scenario's, resolved), else HARNESS_ARDUPILOT;
    None when neither names one."""
    if given is not None:
        return Path(given)
    env = os.environ.get(BINARY_ENV)
    return Path(env).expanduser() if env else None


def _die_with_parent():
    """In the child before exec: SIGKILL when the harness dies, whatever kills it."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def params_file(path, params):
    """Write ``params`` (name -> value) as an ArduPilot defaults file."""
    Path(path).write_text("".join(f"{k} {v:g}\n" if isinstance(v, float) else f"{k} {v}\n"
                                  for k, v in params.items()))


class Sitl:
    """The process. ``home``: (lat deg, lon deg, alt m, heading deg); ``defaults``: the scenario's
    parameter files, applied before the harness's; ``speedup``: SITL's SIM_SPEEDUP (its pacing
    limit against the wall clock; the lockstep is as fast as the slower side anyway)."""

    def __init__(self, exe, defaults, home, speedup, extra_params=None, key=BINARY_ENV):
        self.exe = Path(exe)
        self.key = key                 # where the binary came from, for a message
        self.defaults = [Path(p) for p in defaults]
        self.home = home
        self.speedup = speedup
        self.extra = dict(extra_params or {})
        self.proc = None
        self.dir = None
        self.out = None

    def start(self, physics_port, mavlink_port):
        if not os.environ.get(KEEP_ENV):           # (the folders of runs killed outright: their process is gone)
            remove_leftovers(tempfile.gettempdir(), DIR_RE)
        self.dir = Path(tempfile.mkdtemp(prefix=f"harness-ardupilot-{os.getpid()}-"))
        own = self.dir / "harness.parm"
        params_file(own, {**HARNESS_PARAMS, **self.extra})
        lat, lon, alt, hdg = self.home
        args = [str(self.exe), "--model", "json:127.0.0.1", "--speedup", f"{self.speedup:g}",
                "--home", f"{lat:.9f},{lon:.9f},{alt:.3f},{hdg:.2f}",
                "--sim-port-out", str(physics_port), "--serial0", f"udpclient:127.0.0.1:{mavlink_port}",
                "--defaults", ",".join(str(p) for p in [*self.defaults, own])]
        for i in range(1, SERIALS + 1):
            args += [f"--serial{i}", "none"]
        # the instance moves SITL's own fixed ports (its RC and simulator inputs) off another run's
        args += ["-I", str(physics_port % 100)]
        self.out = open(self.dir / "sitl.txt", "w+b")
        try:
            self.proc = subprocess.Popen(args, cwd=self.dir, stdin=subprocess.DEVNULL, stdout=self.out,
                                         stderr=subprocess.STDOUT, start_new_session=True,
                                         preexec_fn=_die_with_parent)
        except OSError as e:
            self.stop()
            raise ScenarioError(self.key, f"{self.exe} does not start: {e.strerror or e}") from None

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def tail(self, n=3):
        """Its last n lines of output, joined (for a message), or ''."""
        if self.out is None:
            return ""
        try:
            self.out.flush()
            self.out.seek(0, os.SEEK_END)
            size = self.out.tell()
            self.out.seek(max(0, size - 4000))
            lines = [ln.strip() for ln in self.out.read().decode("utf-8", "replace").splitlines() if ln.strip()]
        except (OSError, ValueError):
            return ""
        return " | ".join(lines[-n:])

    def ended(self):
        """Why the process is gone, or crashed and is writing its stack ('' while it runs)."""
        if self.proc is None:
            return ""
        if self.alive():
            tail = self.tail(6)
            return f"ArduPilot crashed (its last output: {tail})" if CRASHED in tail else ""
        rc = self.proc.returncode
        how = f"killed by signal {-rc}" if rc < 0 else f"exited {rc}"
        tail = self.tail()
        return f"ArduPilot {how}" + (f" (its last output: {tail})" if tail else "")

    def stop(self):
        """End the process group and remove its folder (SIGKILL; with KEEP_ENV, SIGTERM and STOP_S
        for SITL to close its log, then SIGKILL, and the folder kept); safe to call twice."""
        p, self.proc = self.proc, None
        if p is not None and p.poll() is None:
            # SITL waiting for a frame takes seconds over SIGTERM; its log matters only when kept
            keep = bool(os.environ.get(KEEP_ENV))
            try:
                os.killpg(p.pid, signal.SIGTERM if keep else signal.SIGKILL)
                p.wait(STOP_S if keep else None)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            except ProcessLookupError:
                pass
        if self.out is not None:
            self.out.close()
            self.out = None
        if self.dir is not None and not os.environ.get(KEEP_ENV):
            shutil.rmtree(self.dir, ignore_errors=True)
            self.dir = None


class Physics:
    """The physics end of the JSON link: a UDP socket on 127.0.0.1 (``port``); ``frame`` the
    next new servo frame, ``send`` the state line that answers it."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.count = None          # the frame count last answered
        self.peer = None
        self.rate_hz = 0           # the frame rate SITL last asked for
        self.frames = self.resends = self.skipped = 0
        self.hung_s = float(os.environ.get(HUNG_ENV) or HUNG_S)

    def close(self):
        self.sock.close()

    def frame(self, t, sitl, wait_s=None):
        """The PWM (a tuple, microseconds, channel 1 first) of ArduPilot's next new frame, at run
        time t (for messages); ``wait_s`` wall seconds at most (HUNG_S, or HUNG_ENV's)."""
        wait_s = self.hung_s if wait_s is None else wait_s
        while True:
            ready, _, _ = select.select([self.sock], [], [], min(wait_s, 1.0))
            if not ready:
                why = sitl.ended()
                if why:
                    raise FlightEnded(t, f"{why} at t = {t:.2f} s")
                wait_s -= 1.0
                if wait_s <= 0:
                    tail = sitl.tail()
                    raise FlightEnded(t, f"ArduPilot hung at t = {t:.2f} s: no servo frame for {self.hung_s:g} s of wall "
                                      "time" + (f" (its last output: {tail})" if tail else ""))
                continue
            data, peer = self.sock.recvfrom(256)
            if len(data) == SERVO16.size and data[:2] == _MAGIC16:
                _, rate, count, *pwm = SERVO16.unpack(data)
            elif len(data) == SERVO32.size and data[:2] == _MAGIC32:
                _, rate, count, *pwm = SERVO32.unpack(data)
            else:
                continue                   # not ArduPilot's
            self.peer, self.rate_hz = peer, rate
            if self.count is not None:
                if count == self.count:    # a resend: our answer was late, and is on its way
                    self.resends += 1
                    continue
                if count < self.count:
                    raise FlightEnded(t, f"ArduPilot restarted at t = {t:.2f} s (its frame count went from "
                                      f"{self.count} to {count}): a new autopilot in mid-flight")
                self.skipped += count - self.count - 1
            self.count = count
            self.frames += 1
            return pwm

    def send(self, line):
        self.sock.sendto(line, self.peer)


def state_line(t, gyro, accel, ned, vel, rpy, airspeed, rng=math.nan):
    """The JSON line answering a frame: run time s, body rates rad/s and specific force m/s^2
    (the IMU's axes), position m NED from home, velocity m/s NED, roll pitch yaw rad, and, where
    finite, the airspeed m/s (calibrated) for SITL's pitot and the range m for its first
    rangefinder. Formatted by hand (a float's repr is JSON's number; every value here is finite:
    the feed checks the IMU, the truth is JSBSim's)."""
    (gx, gy, gz), (ax, ay, az), (n, e, d), (vn, ve, vd), (r, p, y) = gyro, accel, ned, vel, rpy
    air = f',"airspeed":{airspeed!r}' if math.isfinite(airspeed) else ""
    if math.isfinite(rng):
        air += f',"rng_1":{rng!r}'
    return (f'\n{{"timestamp":{t!r},"imu":{{"gyro":[{gx!r},{gy!r},{gz!r}],"accel_body":[{ax!r},{ay!r},{az!r}]}},'
            f'"position":[{n!r},{e!r},{d!r}],"velocity":[{vn!r},{ve!r},{vd!r}],"attitude":[{r!r},{p!r},{y!r}]'
            f'{air}}}\n').encode()
