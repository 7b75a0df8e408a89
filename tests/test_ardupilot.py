"""ArduPilot in the loop (autopilot.type: ardupilot; harness/ardupilot): the JSON link's frame
rules, the mission, the servo map, the refusals, the whole path against a stand-in SITL
(fake_sitl.py: its misbehaviours, which the real binary cannot be made to show on demand), and
ArduPlane itself flying the shipped circuit where its binary is set (HARNESS_ARDUPILOT)."""
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from harness import config
from harness.ardupilot import mission as M
from harness.ardupilot import sitl as S
from harness.errors import FlightEnded, ScenarioError
from harness.truth.ground import Runway
from conftest import ROOT, assert_one_line_error, harness, real_arduplane, use_fake_arduplane

SCENARIO = ROOT / "scenarios" / "ardupilot-circuit.yaml"
REAL = real_arduplane()
NO_BINARY = "ArduPlane SITL binary not set (HARNESS_ARDUPILOT): build it from ArduPilot's sources (docs/ardupilot.md)"


@pytest.fixture
def fake(tmp_path, monkeypatch):
    return use_fake_arduplane(tmp_path, monkeypatch)


# ---------------------------------------------------------------- the JSON link
class _Sitl:
    """What Physics asks of the process while it waits."""
    def __init__(self):
        self.gone = ""

    def ended(self):
        return self.gone

    def tail(self):
        return "last words"


def _servo(sock, port, count, pwm=1500):
    sock.sendto(S.SERVO16.pack(S.MAGIC16, 200, count, *([pwm] * 16)), ("127.0.0.1", port))


def test_a_resent_frame_is_not_answered_again_and_a_count_going_back_is_a_restart():
    # GIVEN the physics end and a sender standing in for SITL
    phys, sitl = S.Physics(), _Sitl()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    try:
        # WHEN frame 7 comes, is answered, and comes again before frame 8
        _servo(sock, phys.port, 7, 1600)
        assert phys.frame(0.0, sitl, 5.0)[0] == 1600
        line = S.state_line(0.005, [0.0, 0.0, 0.1], [0.0, 0.0, -9.8], [1.0, 2.0, -3.0], [4.0, 0.0, 0.0],
                            [0.0, 0.1, 1.5], 40.0)
        phys.send(line)
        assert sock.recv(4096) == line
        _servo(sock, phys.port, 7)
        _servo(sock, phys.port, 9, 1700)
        # THEN the resend is counted, neither answered (the answer sent is on its way: a second one
        # would be taken for the next frame's) nor returned; the next frame is, and the count it
        # skipped is counted
        assert phys.frame(0.005, sitl, 5.0)[0] == 1700
        sock.setblocking(False)                  # (a loopback datagram is queued before sendto returns)
        with pytest.raises(BlockingIOError):
            sock.recv(4096)
        sock.settimeout(2.0)
        assert (phys.frames, phys.resends, phys.skipped) == (2, 1, 1)
        # AND a count lower than the last is SITL restarted: the flight ends naming it
        _servo(sock, phys.port, 3)
        with pytest.raises(FlightEnded, match="restarted .* from 9 to 3"):
            phys.frame(0.01, sitl, 5.0)
        # AND a datagram that is not a servo frame is ignored; a dead process ends the wait
        sock.sendto(b"hello", ("127.0.0.1", phys.port))
        sitl.gone = "ArduPilot exited 1"
        with pytest.raises(FlightEnded, match="exited 1 at t = 0.02 s"):
            phys.frame(0.02, sitl, 5.0)
    finally:
        phys.close()
        sock.close()


def test_the_state_line_is_compact_json_between_newlines():
    # SITL's parser drops a line with spaces after its separators (ArduPilot's SIM_JSON.cpp)
    line = S.state_line(1.5, [0.1, 0.2, 0.3], [0.0, 0.0, -9.8], [1.0, 2.0, -3.0], [4.0, 5.0, 6.0],
                        [0.01, 0.02, 1.0], float("nan"))
    text = line.decode()
    assert text.startswith("\n") and text.endswith("\n") and " " not in text
    msg = json.loads(text)
    assert msg["imu"]["accel_body"] == [0.0, 0.0, -9.8] and msg["position"] == [1.0, 2.0, -3.0]
    assert "airspeed" not in msg                     # (no pitot value: SITL computes its own)
    assert S.SERVO16.size == 40 and S.SERVO32.size == 72


# ---------------------------------------------------------------- the mission and the servo map
def test_the_mission_flies_the_plan_and_lands_on_the_glide_path():
    # GIVEN the shipped scenario's plan as the run has it (SI)
    from harness.build import manoeuvres
    sc = config.load(SCENARIO)[0]
    ini = sc.truth.initial
    runway = (math.radians(ini.lat_deg), math.radians(ini.lon_deg), ini.alt_m, math.radians(ini.heading_deg))
    plan = manoeuvres(sc.truth.manoeuvres)
    m = M.build(plan, runway)
    cmds = [it[2] for it in m.items]
    # THEN: home, the takeoff, one waypoint per route point, the landing's start, its fix and NAV_LAND
    n_wp = len(sc.truth.manoeuvres[1].waypoints)
    assert cmds == [M.NAV_WAYPOINT, M.NAV_TAKEOFF] + [M.NAV_WAYPOINT] * n_wp + [M.DO_LAND_START, M.NAV_WAYPOINT,
                                                                               M.NAV_LAND]
    assert [it[0] for it in m.items] == list(range(len(m.items)))
    assert m.manoeuvre_of == (-1, 0) + (1,) * n_wp + (2, 2, 2)
    assert m.items[1][-1] == sc.truth.manoeuvres[0].climb_m          # above the runway
    # AND the touchdown point is touchdown_m along the runway, the fix on its centreline where the
    # glide path is FAF_HEIGHT_M up
    rw = Runway(*runway)
    fix, land = m.items[-2], m.items[-1]
    to_rad = lambda it: (math.radians(it[9] * 1e-7), math.radians(it[10] * 1e-7))      # noqa: E731
    xl, yl = rw.frame(*to_rad(land))
    xf, yf = rw.frame(*to_rad(fix))
    app = sc.truth.manoeuvres[2]
    assert xl == pytest.approx(app.touchdown_m, abs=0.05) and abs(yl) < 0.05 and land[-1] == ini.alt_m
    assert abs(yf) < 0.05 and fix[-1] - land[-1] == M.FAF_HEIGHT_M
    assert math.degrees(math.atan2(fix[-1] - land[-1], xl - xf)) == pytest.approx(app.glide_deg, abs=0.01)


def test_the_c172x_servo_map_turns_pwm_into_its_controls():
    from harness.truth import aircraft
    from harness.truth.jsbsim import root_dir
    info = aircraft.find("c172x", root_dir())
    sm = M.servo_map("c172x", info.ardupilot, info.meta_dir)
    by = {p: s for s in sm.servos for p in s.properties}
    assert by["fcs/aileron-cmd-norm"].value(2000) == 1.0 and by["fcs/aileron-cmd-norm"].value(1500) == 0.0
    assert by["fcs/throttle-cmd-norm"].value(1000) == 0.0 and by["fcs/throttle-cmd-norm"].value(2500) == 1.0
    # the nose wheel turns against the rudder's sign (JSBSim: positive rudder yaws left, positive steering right)
    assert by["fcs/rudder-cmd-norm"].value(1800) == pytest.approx(-by["fcs/steer-cmd-norm"].value(1800))
    assert all(os.path.isfile(p) for p in sm.params)
    with pytest.raises(ScenarioError, match="no ArduPilot servo map"):
        M.servo_map("f16", None)


# ---------------------------------------------------------------- refusals
def test_without_a_binary_every_ardupilot_scenario_exits_2_saying_what_to_set(monkeypatch, tmp_path):
    monkeypatch.delenv(S.BINARY_ENV, raising=False)
    for cmd in ("run", "validate"):
        p = harness(cmd, str(SCENARIO), *(["--out", str(tmp_path / "o")] if cmd == "run" else []))
        assert_one_line_error(p, SCENARIO, "autopilot.type", "HARNESS_ARDUPILOT")
        assert "./waf" in p.stderr
    assert not (tmp_path / "o").exists()
    plain, junk = tmp_path / "plain", tmp_path / "junk"
    plain.write_text("not a program\n")
    junk.write_bytes(b"\x00\x01 not a program")
    junk.chmod(0o755)
    for exe, said in ((plain, "not an executable file"), (junk, "does not start")):
        p = harness("run", str(SCENARIO), "--out", str(tmp_path / "o"), "--set", f"autopilot.ardupilot.binary={exe}")
        assert_one_line_error(p, SCENARIO, "autopilot.ardupilot.binary", said)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("sets, key, allowed", [
    (["autopilot.flies_on=estimate"], "autopilot.flies_on", "its own EKF3"),
    (["imu.rate_hz=50"], "imu.rate_hz", "100 Hz and up"),
    (["gnss.enabled=false"], "gnss.enabled", "GPS_INPUT"),
    (["truth.initial.on_ground=false"], "truth.manoeuvres.0", "on_ground: true"),     # (the file's takeoff)
    (["truth.manoeuvres=[{type: takeoff}, {type: hold, duration_s: 10}]"], "truth.manoeuvres.1",
     "takeoff, route, approach, land"),
    (["truth.autopilot_hz=25"], "truth.autopilot_hz", "its own loop rate"),
])
def test_what_arduplane_cannot_fly_is_refused_naming_the_key(tmp_path, sets, key, allowed):
    p = harness("run", str(SCENARIO), "--out", str(tmp_path / "o"), *[x for s in sets for x in ("--set", s)])
    assert_one_line_error(p, SCENARIO if key == "truth.manoeuvres.0" else "--set", key, allowed)


def test_ardupilot_keys_without_ardupilot_and_an_ardupilot_campaign_are_refused(tmp_path):
    p = harness("run", "scenarios/circuit.yaml", "--out", str(tmp_path / "o"), "--set", "autopilot.ardupilot.speedup=10")
    assert_one_line_error(p, "--set", "autopilot.ardupilot.speedup", "autopilot.type ardupilot")
    p = harness("montecarlo", str(SCENARIO), "--runs", "2", "--out", str(tmp_path / "mc"))
    assert_one_line_error(p, SCENARIO, "autopilot.type", "harness run --seed")


# ---------------------------------------------------------------- the whole path, stand-in SITL
def _run(tmp_path, name="run", duration=30, *extra):
    out = tmp_path / name
    p = harness("run", str(SCENARIO), "--out", str(out), "--no-plots", "--duration", str(duration), *extra)
    return p, out


def _no_fake_left(tmp_path):
    """Every stand-in process the runs started has gone."""
    pids = [int(x) for x in (tmp_path / "pids").read_text().split()] if (tmp_path / "pids").exists() else []
    assert pids
    for pid in pids:
        for _ in range(200):                       # (a killed process is reaped by its parent's wait)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.01)
        else:
            raise AssertionError(f"stand-in SITL {pid} still running")


def test_the_loop_runs_the_protocol_and_grades_the_autopilots_estimate(tmp_path, fake):
    # GIVEN the stand-in SITL, its clock 0.3 s ahead of the timestamps and one frame sent twice
    fake("clock:0.3")
    p, out = _run(tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    a = s["ardupilot"]
    # THEN one frame per IMU epoch (a resend, which the stand-in makes as SITL does when an answer takes
    # over a second, as on a busy machine, is answered and not stepped), the mission taken, armed and in
    # AUTO; GPS_INPUT at the receiver's rate
    assert a["frames"] == 30 * 200 + 2 and a["frame_rate_hz"] == 200
    assert list(a["stages_t_s"]) == ["mission", "ready", "arm", "auto", "flying"]
    assert a["gps_input_sent"] == 30 * 5
    # AND its clock's offset is measured, so its estimate (the truth it was sent, to GLOBAL_POSITION_INT's
    # centimetres) is graded at the right times: a 0.3 s error would leave metres at the runway's speeds
    assert a["clock_offset_s"] == pytest.approx(0.3, abs=1e-3)
    ap = s["autopilot"]
    assert ap["epochs"] > 250 and ap["vs_reference"]["theirs"]["horiz_rms_m"] < 0.02
    rows = np.genfromtxt(out / "autopilot_nav.csv", delimiter=",", names=True)
    assert rows.size == ap["epochs"] and np.all(np.diff(rows["t_s"]) > 0)
    _no_fake_left(tmp_path)
    # AND a resend is counted and not answered twice (the stand-in checks that no stale state follows)
    fake("resend:100")
    p, out = _run(tmp_path, "resend", 5)
    assert p.returncode == 0, p.stderr[-2000:]
    assert json.loads((out / "summary.json").read_text())["ardupilot"]["resends"] >= 1


@pytest.mark.parametrize("how, said", [("die:1000", "ArduPilot exited 3"), ("restart:1000", "ArduPilot restarted"),
                                       ("hang:1000", "ArduPilot hung"), ("crash:1000", "ArduPilot crashed")])
def test_a_dead_hung_or_restarted_autopilot_ends_the_run_in_one_line(tmp_path, fake, monkeypatch, how, said):
    fake(how)
    monkeypatch.setenv(S.HUNG_ENV, "2")
    p, out = _run(tmp_path, duration=20)
    # THEN exit 1, one line naming what happened and when, the flight up to there kept, nothing left running
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and said in lines[0] and "t = 5.00 s" in lines[0] and "Traceback" not in p.stderr, lines
    assert (out / "nav.csv").is_file() and json.loads((out / "summary.json").read_text())["ended"]["t_s"] < 5.01
    _no_fake_left(tmp_path)


def test_a_killed_harness_takes_its_autopilot_with_it(tmp_path, fake):
    # GIVEN a run under way with the stand-in SITL
    fake()
    proc = subprocess.Popen([sys.executable, "-m", "harness", "run", str(SCENARIO), "--out", str(tmp_path / "k"),
                             "--quiet"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pids = tmp_path / "pids"
    for _ in range(3000):
        if pids.exists() and pids.read_text().strip():
            break
        time.sleep(0.01)
    import tempfile
    left = [p for p in Path(tempfile.gettempdir()).glob(f"harness-ardupilot-{proc.pid}-*")]
    assert left
    # WHEN the harness is killed outright
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    # THEN the kernel ends the autopilot too (PR_SET_PDEATHSIG)
    _no_fake_left(tmp_path)
    # AND the next run removes the folder the killed one left (named with its process, which is gone;
    # another test's run may have removed it first)
    p, _ = _run(tmp_path, "next", 1)
    assert p.returncode == 0, p.stderr[-2000:]
    assert not any(x.exists() for x in left)


# ---------------------------------------------------------------- ArduPlane itself
@pytest.mark.slow
@pytest.mark.skipif(REAL is None, reason=NO_BINARY)
def test_arduplane_flies_the_circuit_on_the_harness_sensors_and_its_ekf3_is_graded(tmp_path):
    # GIVEN the shipped circuit with ArduPlane's SITL (HARNESS_ARDUPILOT), as the user types it
    p, out = _run(tmp_path, "real", 640)
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    a, texts = s["ardupilot"], [x[2] for x in s["ardupilot"]["statustext"]]
    print(json.dumps({k: a[k] for k in ("stages_t_s", "frames", "resends", "clock_offset_s")}), texts[-6:])
    # THEN it takes the mission, takes off, flies every waypoint and lands (its own messages)
    assert a["frames"] == 640 * 200 + 2 and a["skipped_frames"] == 0 and abs(a["clock_offset_s"]) < 0.05
    assert any(t.startswith("Takeoff complete") for t in texts) and "Mission: 9 Land" in texts
    assert "Auto disarmed" in texts
    # AND the truth says so: up to the circuit's height, down on the runway near the touchdown point, stopped
    truth = np.genfromtxt(out / "truth.csv", delimiter=",", names=True)
    assert truth["alt_m"].max() > 330
    ini = config.load(SCENARIO)[0].truth.initial
    rw = Runway(math.radians(ini.lat_deg), math.radians(ini.lon_deg), ini.alt_m, math.radians(ini.heading_deg))
    x, y = rw.frame(math.radians(truth["lat_deg"][-1]), math.radians(truth["lon_deg"][-1]))
    assert 0 < x < 1500 and abs(y) < 30, (x, y)
    assert truth["alt_m"][-1] - ini.alt_m < 2 and np.hypot(truth["vn_mps"][-1], truth["ve_mps"][-1]) < 1
    # AND it touched down once, not hard, and nothing was warned
    assert len(a["touchdowns"]) == 1 and a["touchdowns"][0]["sink_mps"] < 3 and not s["warnings"], (a["touchdowns"],
                                                                                                  s["warnings"])
    # AND EKF3 and the harness's filter are both graded against the truth on the same sensors:
    # ours tighter with the tactical IMU and GNSS than EKF3 with its GPS-delay model and baro height
    vs = s["autopilot"]["vs_reference"]
    assert vs["theirs"]["horiz_rms_m"] < 3 and vs["ours"]["horiz_rms_m"] < 1, vs
    assert vs["outages"][0]["rows"] > 500
