"""Third-party MAVLink clients against a streamed run: MAVSDK (its wheel ships the library
it wraps) and MAVProxy (1.8.75, installed by the Makefile without its GUI dependencies). Every wait
polls a condition against a deadline; nothing sleeps a fixed time for another process."""
import json
import os
import subprocess
import sys
import threading
import time
from collections import Counter

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from conftest import ROOT, free_udp_port  # noqa: E402

mav = mavutil.mavlink
PARAMS = {"HRN_SEED": 1.0, "HRN_DURATION": 40.0, "HRN_IMU_RATE": 100.0, "HRN_GNSS_RATE": 1.0}

CONSUMER_LAG = "Dropping subscription callbacks"       # MAVSDK: a subscriber is not keeping up


def _until(cond, timeout_s, proc=None):
    """Poll cond() until true or the deadline (or the process ended, then one last look)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        if proc is not None and proc.poll() is not None:
            return cond()
        time.sleep(0.05)
    return cond()


def _start_run(out, url, duration_s, realtime):
    return subprocess.Popen([sys.executable, "-m", "harness", "run", "--duration", str(duration_s), "--no-plots",
                             "--quiet", "--out", str(out), "--mavlink", url, "--realtime", str(realtime),
                             "--set", "mavlink.truth=true"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_mavsdk_reads_telemetry_home_and_parameters_of_both_systems(tmp_path):
    import mavsdk                  # the test extra's: a missing client fails rather than skips
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry
    logs = []
    mavsdk.log_subscribe(lambda level, msg, f, line: logs.append((int(level), msg)) or True)
    port = free_udp_port()
    m = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert m.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    # GIVEN a 40 s run streamed at 8x real time to MAVSDK, the truth as system 2
    proc = _start_run(tmp_path / "run", f"udpout:127.0.0.1:{port}", 40, 8)
    try:
        assert _until(lambda: m.system_count() == 2, 60, proc), "MAVSDK did not see both systems"
        systems = {s.get_system_id(): s for s in m.get_systems()}
        assert set(systems) == {1, 2}
        got, keep = {}, []
        for sid, sy in systems.items():
            tel = Telemetry(sy)
            keep.append(tel)
            for what in ("position", "attitude_euler", "gps_info", "home"):
                getattr(tel, "subscribe_" + what)(lambda v, ud, k=(sid, what): got.setdefault(k, v))
        # WHEN MAVSDK subscribes: every stream delivers for both systems, home included
        assert _until(lambda: len(got) == 8, 30, proc), sorted(got)
        for sid in (1, 2):
            pos, home, gps, att = (got[(sid, w)] for w in ("position", "home", "gps_info", "attitude_euler"))
            assert pos.latitude_deg == pytest.approx(45.5, abs=0.05) and pos.absolute_altitude_m > 900
            assert home.latitude_deg == pytest.approx(45.5, abs=1e-3)
            assert home.longitude_deg == pytest.approx(-73.6, abs=1e-3)
            assert gps.fix_type.name == "FIX_3D" and gps.num_satellites > 4
            assert -180 <= att.yaw_deg <= 180 and att.yaw_deg == pytest.approx(90, abs=10)
        # and its parameter plugin reads each system's parameters, from that system, at once
        for sid, sy in systems.items():
            par = Param(sy)
            keep.append(par)
            values = {p.name: p.value for p in par.get_all_params().float_params}
            assert len(values) == 6 and all(values[k] == v for k, v in PARAMS.items()), (sid, values)
        assert proc.wait(timeout=120) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        m.destroy()
    answers = json.loads((tmp_path / "run" / "summary.json").read_text())["mavlink"]["answers"]
    assert answers["param_list"] == 2 and answers["param_read"] == 0      # one list per system: no retries
    # no warnings about what it received; MAVSDK's note that this test's own Python callbacks fell behind
    # (a busy machine: the consumer, not the stream) says nothing of the stream
    warned = [msg for lvl, msg in logs if lvl >= 2 and not msg.startswith(CONSUMER_LAG)]
    assert not warned, warned


@pytest.mark.slow
def test_mavproxy_detects_both_vehicles_reads_parameters_and_home(tmp_path):
    import MAVProxy  # noqa: F401  (the Makefile's: missing, the test fails rather than skips)
    port = free_udp_port()
    mp = subprocess.Popen([sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}", "--daemon",
                           "--non-interactive", "--target-system=1"], cwd=tmp_path, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    lines = []
    reader = threading.Thread(target=lambda: [lines.append(x) for x in mp.stdout], daemon=True)
    reader.start()
    try:
        assert _until(lambda: any("Waiting for heartbeat" in x for x in lines), 60, mp), "".join(lines)
        # streamed for 20 s of wall time: the parameters are awaited while it streams (a loaded
        # machine starts MAVProxy's fetch later), not after it
        proc = _start_run(tmp_path / "run", f"udpout:127.0.0.1:{port}", 240, 12)
        text = lambda: "".join(lines)                                            # noqa: E731
        assert _until(lambda: "Received 6 parameters" in text(), 60, proc), text()
        assert proc.wait(timeout=180) == 0, proc.stderr.read()
    finally:
        mp.kill()
        mp.wait()
        reader.join(5)
    out = "".join(lines)
    assert "Detected vehicle 1:1" in out and "Detected vehicle 2:1" in out, out
    assert "FTP" not in out                 # its MAVLink FTP parameter fetch is refused at once, not timed out
    log = mavutil.mavlink_connection(str(tmp_path / "mav.tlog"))
    seen, asked = Counter(), 0
    while (msg := log.recv_match()) is not None:
        seen[(msg.get_srcSystem(), msg.get_type())] += 1
        if msg.get_type() == "COMMAND_LONG" and (msg.command == mav.MAV_CMD_GET_HOME_POSITION or (
                msg.command == mav.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == mav.MAVLINK_MSG_ID_HOME_POSITION)):
            asked += 1
    assert seen[(1, "HOME_POSITION")] >= 1 and seen[(1, "PARAM_VALUE")] == 6
    assert asked <= 3                         # home came (at the start or when asked): no asking on and on (main: 61)
