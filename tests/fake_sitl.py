"""A stand-in for ArduPlane's SITL that speaks its two interfaces (tests only, beside the real
binary's test: test_ardupilot.py): the JSON physics link (servo frames out, one JSON line back,
resends after a second without an answer) and enough MAVLink for the harness's ground station
(heartbeat, the mission protocol, arming, AUTO, EKF_STATUS_REPORT once GPS_INPUT arrives, and
the estimate: GLOBAL_POSITION_INT and ATTITUDE of the JSON state it was sent, at 10 Hz).

Its servos hold the aircraft at rest (throttle at idle, surfaces centred) until it is armed, then
give 70 % throttle: the aircraft rolls down the runway. FAKE_SITL sets how it
misbehaves: ``die:N`` exits 3 at frame N, ``hang:N`` stops answering at frame N, ``crash:N``
prints SITL's segmentation-fault line there and stops, ``restart:N``
starts its frame count again at N, ``resend:N`` sends frame N twice (and exits 4 if the second
is answered too: SITL would take that answer as the next frame's), ``clock:S`` runs its clock S
seconds ahead of the physics' timestamps.
"""
import json
import math
import os
import socket
import struct
import sys
import time

from pymavlink import mavutil


def arg(name, default=None):
    a = sys.argv
    return a[a.index(name) + 1] if name in a else default


def main():
    port = int(arg("--sim-port-out"))
    mav_port = int(arg("--serial0").rsplit(":", 1)[1])
    lat0, lon0, alt0, _ = (float(x) for x in arg("--home").split(","))
    mode, _, at = os.environ.get("FAKE_SITL", "").partition(":")
    for f in arg("--defaults", "").split(","):          # SITL crashes on a defaults file it cannot read
        if not os.path.isfile(f):
            print(f"fake SITL: no defaults file {f}\nERROR: segmentation fault - aborting", flush=True)
            time.sleep(3600)
    at = float(at) if at else -1
    clock = at if mode == "clock" else 0.0
    print("fake SITL: JSON on", port, "MAVLink to", mav_port, flush=True)
    if os.environ.get("FAKE_SITL_PIDS"):                # (the tests check that none is left running)
        with open(os.environ["FAKE_SITL_PIDS"], "a") as f:
            f.write(f"{os.getpid()}\n")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(1.0)
    mav = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mav_port}", source_system=1, source_component=1)
    count, armed, custom, gps, items, want = 0, False, 0, 0, None, 0
    last_hb = last_est = last_t = -1.0
    buf = b""
    while True:
        if mode == "die" and count == at:
            print("fake SITL: dying", flush=True)
            sys.exit(3)
        if mode == "hang" and count == at:
            print("fake SITL: hanging", flush=True)
            time.sleep(3600)
        if mode == "crash" and count == at:            # (as SITL does, then it runs its stack-dump scripts)
            print("ERROR: segmentation fault - aborting", flush=True)
            time.sleep(3600)
        if mode == "restart" and count == at:
            count, mode = 0, ""
        pkt = struct.pack("<HHI16H", 18458, 200, count, 1500, 1500, 1700 if armed else 1000, 1500, *([0] * 12))
        sock.sendto(pkt, ("127.0.0.1", port))
        if mode == "resend" and count == at:        # (as SITL does after a second without an answer)
            sock.sendto(pkt, ("127.0.0.1", port))
        try:
            data = sock.recv(4096)
        except socket.timeout:
            continue                            # (SITL resends the same frame)
        buf += data
        lines = [ln for ln in buf.split(b"\n") if ln.strip()]
        buf = b""
        state = json.loads(lines[-1])
        if state["timestamp"] <= last_t:            # a second answer to one frame, taken as the next one's
            print(f"fake SITL: a stale state for frame {count} (timestamp {state['timestamp']})", flush=True)
            sys.exit(4)
        last_t = state["timestamp"]
        count += 1
        t = state["timestamp"] + clock
        ms = int(round(t * 1000))
        while True:
            m = mav.recv_match(blocking=False)
            if m is None:
                break
            kind = m.get_type()
            if kind == "MISSION_COUNT":
                items, want = [None] * m.count, 0
                mav.mav.mission_request_int_send(255, 190, 0)
            elif kind == "MISSION_ITEM_INT" and items is not None and m.seq == want:
                items[want] = m
                want += 1
                if want < len(items):
                    mav.mav.mission_request_int_send(255, 190, want)
                else:
                    mav.mav.mission_ack_send(255, 190, 0)
            elif kind == "GPS_INPUT":
                gps += 1
            elif kind == "COMMAND_LONG" and m.command == 400:
                armed = m.param1 == 1
                mav.mav.command_ack_send(400, 0)
            elif kind == "COMMAND_LONG" and m.command == 176:
                custom = int(m.param2)
                mav.mav.command_ack_send(176, 0)
        if t - last_hb >= 1.0:
            last_hb = t
            mav.mav.heartbeat_send(1, 3, 128 if armed else 0, custom, 4)
            if gps >= 3:
                mav.mav.ekf_status_report_send(831, 0.1, 0.1, 0.1, 0.1, 0.0)
        if t - last_est >= 0.1:
            last_est = t
            n, e, d = state["position"]
            vn, ve, vd = state["velocity"]
            roll, pitch, yaw = state["attitude"]
            lat = lat0 + n / 111318.84502145034
            lon = lon0 + e / (111318.84502145034 * math.cos(math.radians(lat0)))
            mav.mav.attitude_send(ms, roll, pitch, yaw, 0, 0, 0)
            mav.mav.global_position_int_send(ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                             int(round((alt0 - d) * 1000)), int(round(-d * 1000)), int(round(vn * 100)),
                                             int(round(ve * 100)), int(round(vd * 100)),
                                             int(math.degrees(yaw) % 360 * 100))


if __name__ == "__main__":
    main()
