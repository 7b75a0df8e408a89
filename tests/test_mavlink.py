"""MAVLink: a real receiver on loopback (raw UDP socket, parsed by pymavlink), tlog, replay,
parameter and command protocols, HIL, bad URLs."""
import json
import os
import socket
import subprocess
import sys
import threading
from collections import Counter

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from harness.outputs import mavlink as hm  # noqa: E402
from conftest import assert_one_line_error, free_udp_port, harness  # noqa: E402

mav = mavutil.mavlink


class Receiver:
    """Collects raw datagrams on 127.0.0.1 and can answer the sender. Its socket asks for a 4 MB
    buffer (the kernel may cap it): on a loaded machine this thread can be off the CPU for a
    second while the run streams, and a lost datagram would be the test's, not the harness's."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.packets, self.peer, self.stop = [], None, False
        self.arrived = threading.Condition()
        self.on_first = None
        self.once = {}                     # message type: what to do when the first one arrives
        self.parser = mav.MAVLink(None)
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self):
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            with self.arrived:
                self.packets.append(data)
                self.arrived.notify_all()
            if self.peer is None:
                self.peer = addr
                if self.on_first:
                    self.on_first(self)
            if self.once:
                for m in self.parser.parse_buffer(data) or []:
                    act = self.once.pop(m.get_type(), None)
                    if act:
                        act(self)

    def send(self, msg):
        self.sock.sendto(msg.pack(mav.MAVLink(None, srcSystem=255, srcComponent=190)), self.peer)

    def close(self):
        self.stop = True
        self.thread.join(2)
        self.sock.close()

    def wait_for(self, n, timeout=60.0):
        """Wait until n datagrams have arrived (the sender is done; loopback only delays them)."""
        with self.arrived:
            self.arrived.wait_for(lambda: len(self.packets) >= n, timeout)
        return len(self.packets)

    def messages(self):
        p = mav.MAVLink(None)
        p.robust_parsing = True
        out = []
        for d in self.packets:
            out += p.parse_buffer(d) or []
        return out


def _command(target, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    return mav.MAVLink_command_long_message(target, 1, cmd, 0, *p)


def _requests(rx):
    # a ground station's first questions, to each system: the parameter list, one parameter by
    # name, the autopilot version, home, a GPS_RAW_INT now, and an unknown command
    for target in (1, 2):
        rx.send(mav.MAVLink_param_request_list_message(target, 1))
        rx.send(_command(target, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        rx.send(_command(target, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION))
        rx.send(_command(target, 31999))
    rx.send(mav.MAVLink_param_request_read_message(1, 1, b"HRN_SEED", -1))
    rx.send(mav.MAVLink_param_request_list_message(3, 1))                  # a system that is not there
    rx.send(_command(1, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GPS_RAW_INT))      # no fix yet


@pytest.fixture(scope="module")
def streamed(tmp_path_factory):
    # GIVEN a 30 s run streamed at 5x real time with the truth as system 2 and an outage at 10-15 s
    out = tmp_path_factory.mktemp("mav") / "run"
    rx = Receiver()
    rx.on_first = _requests
    # GPS_RAW_INT asked for again once a fix has come
    rx.once["GPS_RAW_INT"] = lambda r: r.send(_command(1, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GPS_RAW_INT))
    p = harness("run", "--duration", "30", "--no-plots", "--quiet", "--out", str(out),
                "--mavlink", f"udpout:127.0.0.1:{rx.port}", "--realtime", "5",
                "--set", "mavlink.truth=true", "--set", "gnss.outages=[{start_s: 10, end_s: 15}]")
    assert p.returncode == 0, p.stderr
    rx.wait_for(len(hm.read_tlog(out / "run.tlog")))        # every packet sent is in the tlog
    rx.close()
    return out, rx


def test_every_interface_message_arrives_at_its_rate(streamed):
    out, rx = streamed
    msgs = rx.messages()
    c = Counter((m.get_srcSystem(), m.get_type()) for m in msgs)
    rates = {"HEARTBEAT": 1, "SYS_STATUS": 1, "ATTITUDE": 50, "GLOBAL_POSITION_INT": 10, "GPS_RAW_INT": 1,
             "HIGHRES_IMU": 50, "VFR_HUD": 10, "ATTITUDE_QUATERNION": 10, "LOCAL_POSITION_NED": 10, "SYSTEM_TIME": 1}
    for sysid in (1, 2):
        for name, hz in rates.items():
            assert c[(sysid, name)] == pytest.approx(30 * hz, rel=0.05), (sysid, name, c[(sysid, name)])
    assert c[(1, "ESTIMATOR_STATUS")] > 0 and c[(1, "DEBUG_VECT")] > 0
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
    assert hb[0].type == mav.MAV_TYPE_FIXED_WING and hb[0].get_srcComponent() == 1
    # timestamps are simulation time
    att = [m for m in msgs if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1]
    assert att[-1].time_boot_ms == 30000
    # the last position equals the last row of nav.csv
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1][-1]
    last = np.loadtxt(out / "nav.csv", delimiter=",", skiprows=1)[-1]
    assert abs(gpi.lat * 1e-7 - last[1]) <= 1e-7 and abs(gpi.lon * 1e-7 - last[2]) <= 1e-7


def test_gps_fix_type_is_zero_exactly_inside_outages(streamed):
    _, rx = streamed
    gps = [m for m in rx.messages() if m.get_type() == "GPS_RAW_INT" and m.get_srcSystem() == 1]
    for m in gps:
        t = m.time_usec * 1e-6
        inside = 10.0 <= t <= 15.0
        assert (m.fix_type == 0) == inside, t
        assert (m.satellites_visible == 0) == inside and (inside or m.eph < 1000)


def test_tlog_holds_exactly_the_sent_packets_and_replay_resends_them(streamed, tmp_path):
    out, rx = streamed
    tl = hm.read_tlog(out / "run.tlog")
    stamps = [t for t, _ in tl]
    assert all(b >= a for a, b in zip(stamps, stamps[1:]))
    assert [b for _, b in tl] == rx.packets                 # nothing lost, nothing extra
    # pymavlink's own tlog reader reads it
    m = mavutil.mavlink_connection(str(out / "run.tlog"))
    n = 0
    while m.recv_match() is not None:
        n += 1
    assert n == len(tl)
    # replay sends the same bytes again
    rx2 = Receiver()
    p = harness("replay", str(out / "run.tlog"), "--mavlink", f"udpout:127.0.0.1:{rx2.port}", "--realtime", "20")
    rx2.wait_for(len(tl))
    rx2.close()
    assert p.returncode == 0, p.stderr
    assert rx2.packets == [b for _, b in tl]


def test_parameter_and_command_protocols_answer_from_the_addressed_system(streamed):
    out, rx = streamed
    msgs = rx.messages()
    for sysid in (1, 2):
        mine = [m for m in msgs if m.get_srcSystem() == sysid]
        params = [m for m in mine if m.get_type() == "PARAM_VALUE"]
        names = {m.param_id for m in params}
        assert names == {"HRN_SEED", "HRN_DURATION", "HRN_IMU_RATE", "HRN_GNSS_RATE", "HRN_IMU_GRADE", "HRN_FILTER"}
        assert all(m.param_count == 6 for m in params)
        # system 1: the list and the read by name; system 2: its list only (nothing for system 3)
        assert len(params) == (7 if sysid == 1 else 6)
        acks = [m for m in mine if m.get_type() == "COMMAND_ACK"]
        assert all((m.target_system, m.target_component) == (255, 190) for m in acks)
        req = [m.result for m in acks if m.command == mav.MAV_CMD_REQUEST_MESSAGE]
        ok, later = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED
        assert req == ([ok, ok, later, ok] if sysid == 1 else [ok, ok])    # GPS_RAW_INT: before a fix, then after
        assert [m.result for m in acks if m.command == 31999] == [mav.MAV_RESULT_UNSUPPORTED]
        ver = [m for m in mine if m.get_type() == "AUTOPILOT_VERSION"]
        assert len(ver) == 1 and ver[0].flight_sw_version == hm.version_word(hm.package_version())
        assert ver[0].flight_sw_version >> 16 > 0 and ver[0].uid == sysid
        # home: once at the start, once on request
        assert sum(m.get_type() == "HOME_POSITION" for m in mine) == 2
    # GPS_RAW_INT on request: one more than the fixes of the run
    gps = [m for m in msgs if m.get_type() == "GPS_RAW_INT" and m.get_srcSystem() == 1]
    assert len(gps) == 31
    s = json.loads((out / "summary.json").read_text())["mavlink"]["answers"]
    assert s == {"param_list": 2, "param_read": 1, "commands": 8}


@pytest.fixture(scope="module")
def intervals(tmp_path_factory):
    # GIVEN a 30 s run at 10x real time whose ground station asks, at its first packet, for
    # interval changes (some possible, some not) on both systems
    out = tmp_path_factory.mktemp("iv") / "run"
    rx = Receiver()
    us = lambda hz: 1e6 / hz                # noqa: E731
    asks = [(1, "GPS_RAW_INT", us(5)), (1, "HIGHRES_IMU", us(20)), (1, "VFR_HUD", -1), (1, "ATTITUDE", us(1000)),
            (1, "HIL_SENSOR", us(10)), (1, "ATTITUDE", -7), (2, "ATTITUDE", us(25)), (2, "HOME_POSITION", us(1)),
            (2, "DEBUG_VECT", us(2)), (2, "GLOBAL_POSITION_INT", 0)]
    rx.on_first = lambda r: [r.send(_command(s, mav.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(mav, f"MAVLINK_MSG_ID_{n}"),
                                             v)) for s, n, v in asks] + \
        [r.send(_command(1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GPS_RAW_INT))]
    p = harness("run", "--duration", "30", "--no-plots", "--quiet", "--out", str(out),
                "--mavlink", f"udpout:127.0.0.1:{rx.port}", "--realtime", "10", "--set", "mavlink.truth=true")
    assert p.returncode == 0, p.stderr
    rx.wait_for(len(hm.read_tlog(out / "run.tlog")))
    rx.close()
    par = mav.MAVLink(None)
    stamped = [(t, par.decode(bytearray(b))) for t, b in hm.read_tlog(out / "run.tlog")]
    return stamped, asks


def test_set_message_interval_is_acknowledged_as_it_is_applied(intervals):
    stamped, asks = intervals
    acks = [(t, m) for t, m in stamped if m.get_type() == "COMMAND_ACK"]
    expect = {(1, "GPS_RAW_INT"): mav.MAV_RESULT_ACCEPTED, (1, "HIGHRES_IMU"): mav.MAV_RESULT_ACCEPTED,
              (1, "VFR_HUD"): mav.MAV_RESULT_ACCEPTED, (1, "ATTITUDE"): mav.MAV_RESULT_DENIED,
              (1, "HIL_SENSOR"): mav.MAV_RESULT_UNSUPPORTED, (2, "ATTITUDE"): mav.MAV_RESULT_ACCEPTED,
              (2, "HOME_POSITION"): mav.MAV_RESULT_ACCEPTED, (2, "DEBUG_VECT"): mav.MAV_RESULT_UNSUPPORTED,
              (2, "GLOBAL_POSITION_INT"): mav.MAV_RESULT_ACCEPTED}
    got = [(m.get_srcSystem(), m.result) for t, m in acks if m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL]
    want = [(s, expect[(s, n)] if (n, v) != ("ATTITUDE", -7) else mav.MAV_RESULT_DENIED) for s, n, v in asks]
    assert got == want
    t_ack = max(t for t, _ in acks) * 1e-6
    # each answer is followed by MESSAGE_INTERVAL with the interval in force
    mi = [m for _, m in stamped if m.get_type() == "MESSAGE_INTERVAL"]
    assert len(mi) == len(asks) + 1
    iv = {(m.get_srcSystem(), m.message_id): m.interval_us for m in mi}
    assert iv[(1, mav.MAVLINK_MSG_ID_GPS_RAW_INT)] == 200000 and iv[(1, mav.MAVLINK_MSG_ID_VFR_HUD)] == -1
    assert iv[(1, mav.MAVLINK_MSG_ID_ATTITUDE)] == 20000 and iv[(1, mav.MAVLINK_MSG_ID_HIL_SENSOR)] == 0
    assert iv[(2, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)] == 100000
    # measured rates after the acknowledgements, in simulation time, against what was acknowledged
    span = 30.0 - (t_ack + 1.0)
    rates = {(1, "GPS_RAW_INT"): 5, (1, "HIGHRES_IMU"): 20, (1, "VFR_HUD"): 0, (1, "ATTITUDE"): 50,
             (1, "HIL_SENSOR"): 0, (2, "ATTITUDE"): 25, (2, "HOME_POSITION"): 1, (2, "GLOBAL_POSITION_INT"): 10,
             (2, "HIGHRES_IMU"): 50, (2, "GPS_RAW_INT"): 1}
    for (sysid, name), hz in rates.items():
        n = sum(1 for t, m in stamped if t * 1e-6 > t_ack + 1.0 and m.get_srcSystem() == sysid and m.get_type() == name)
        assert n == pytest.approx(hz * span, rel=0.05, abs=1.0), (sysid, name, n, hz * span)


def test_udpin_serves_every_peer_or_only_the_first(tmp_path):
    for peers in ("all", "first"):
        port = free_udp_port()
        sc = tmp_path / f"{peers}.yaml"
        sc.write_text(f"name: u\nmavlink: {{url: 'udpin:127.0.0.1:{port}', peers: {peers}}}\n")
        proc = subprocess.Popen([sys.executable, "-m", "harness", "run", str(sc), "--duration", "20", "--no-plots",
                                 "--quiet", "--out", str(tmp_path / peers), "--realtime", "8"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
        hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(
            mav.MAVLink(None, srcSystem=255, srcComponent=190))
        got = {}
        for sock in (a, b):                 # one after the other: b is heard only once a is served
            sock.settimeout(0.2)
            got[sock] = 0
            while got[sock] == 0 and proc.poll() is None:
                sock.sendto(hb, ("127.0.0.1", port))
                try:
                    sock.recvfrom(65536)
                    got[sock] += 1
                except socket.timeout:
                    if sock is b and peers == "first" and got[a] > 20:
                        break               # b is not served; the summary's warning shows it was heard
                    got[a] += _drain(a)
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        got[a] += _drain(a)
        got[b] += _drain(b)
        assert got[a] > 100
        assert (got[b] > 100) if peers == "all" else (got[b] == 0), (peers, got[b])
        warn = json.loads((tmp_path / peers / "summary.json").read_text())["warnings"]
        assert any("not served" in w for w in warn) == (peers == "first")
        a.close()
        b.close()


def _drain(sock):
    n = 0
    sock.settimeout(0.0)
    try:
        while True:
            sock.recvfrom(65536)
            n += 1
    except (BlockingIOError, socket.timeout):
        pass
    sock.settimeout(0.2)
    return n


def test_streaming_to_nobody_completes(tmp_path):
    port = free_udp_port()                                # a port nobody listens on
    p = harness("run", "--duration", "10", "--no-plots", "--quiet", "--out", str(tmp_path / "o"),
                "--mavlink", f"udpout:127.0.0.1:{port}", "--realtime", "0")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "o" / "run.tlog").stat().st_size > 0


@pytest.mark.parametrize("url", ["udpout:127.0.0.1", "carrier-pigeon:1", "udpout:localhost:notaport"])
def test_bad_url_exits_2(tmp_path, url):
    p = harness("run", "--duration", "5", "--no-plots", "--quiet", "--out", str(tmp_path / "o"), "--mavlink", url)
    assert_one_line_error(p, "--mavlink", url, "udpout:HOST:PORT")
    assert not (tmp_path / "o").exists()


def test_bad_url_in_a_scenario_names_the_key(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("mavlink: {url: 'udp-out:1.2.3.4:5'}\n")
    assert_one_line_error(harness("validate", str(f)), f, "mavlink.url", "udpout:HOST:PORT")


def test_hil_messages_from_the_sensor_models(tmp_path):
    p = harness("run", "--duration", "10", "--no-plots", "--quiet", "--out", str(tmp_path / "o"),
                "--tlog", str(tmp_path / "x.tlog"), "--set", "mavlink.hil=true")
    assert p.returncode == 0, p.stderr
    par = mav.MAVLink(None)
    msgs = [par.decode(bytearray(b)) for _, b in hm.read_tlog(tmp_path / "x.tlog")]
    hs = [m for m in msgs if m.get_type() == "HIL_SENSOR"]
    hg = [m for m in msgs if m.get_type() == "HIL_GPS"]
    assert len(hs) == 1000 and len(hg) == 10                  # IMU rate and GNSS rate over 10 s
    imu = np.loadtxt(tmp_path / "o" / "imu.csv", delimiter=",", skiprows=1)
    # HIL_SENSOR carries the error-modelled IMU, as imu.csv has it
    np.testing.assert_allclose([hs[-1].xacc, hs[-1].zgyro], [imu[-1, 4], imu[-1, 3]], rtol=1e-6)
    assert (tmp_path / "x.tlog").read_bytes() == (tmp_path / "o" / "run.tlog").read_bytes()


def test_encoder_is_byte_identical_to_pymavlink():
    sink = type("S", (), {"write": lambda self, b: out.append(bytes(b))})()
    out = []
    enc = hm.Encoder(sink, 1, 1)
    ref = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    cases = [
        ("ATTITUDE", (1234, 0.1, -0.2, 3.0, 0.01, 0.0, -0.03)),
        ("GLOBAL_POSITION_INT", (5, 455000000, -736000000, 1000000, 0, 100, -5400, 0, 9000)),
        ("ATTITUDE_QUATERNION", (7, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, (0.0, 0.0, 0.0, 0.0))),
        ("DEBUG_VECT", (b"SIG_ATT", 99, 1.0, 2.0, 3.0)),
        ("GPS_RAW_INT", (1, 3, 2, 3, 4, 100, 150, 5000, 9000, 9, 4, 1500, 3000, 0, 0, 0)),
        ("PARAM_VALUE", (b"HRN_SEED", 1.0, 9, 6, 0)),
        ("HEARTBEAT", (1, 0, 129, 0, 4, 3)),
        ("AUTOPILOT_VERSION", (6, 1, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0, [0] * 18)),
    ]
    for name, args in cases:
        enc.send(name, args)
        msg = mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{name}")](*args)
        ref.seq = enc.seq - 1 & 0xFF
        assert out[-1] == msg.pack(ref), name
    assert hm.x25_crc(b"123456789") == 0x6F91                  # CRC-16/MCRF4XX check value
