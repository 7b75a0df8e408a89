"""MAVLink 2 out of a run: live stream, tlog, replay, parameter/command answers, HIL sensors.

The only module importing pymavlink. The estimate is system 1 (component 1, a fixed-wing), the
truth system 2 when ``mavlink.truth`` is on. Each message type has a rate (``mavlink.rates``
overrides, by message name); a message is due at every IMU epoch where t * rate crosses a whole
number, so rates hold exactly in simulation time. Sends are paced one by one against a
monotonic clock at ``realtime`` x real time (0: unpaced); lateness is measured and reported.

A tlog is, per message, an 8-byte big-endian timestamp (simulation time, microseconds) then
the packed message (pymavlink's mavlogfile, MAVExplorer and QGroundControl read it).
"""
from __future__ import annotations

import binascii
import errno
import math
import os
import select
import socket
import struct
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from harness.errors import UserError  # noqa: E402
from harness.layout import Fix  # noqa: E402
from harness.outputs.sinks import Sink  # noqa: E402
from harness.pacing import Pacer  # noqa: E402
from harness.specs import MavlinkSpec  # noqa: E402
from harness.urls import check_url  # noqa: E402
from harness.units import RAD_TO_DEG  # noqa: E402

mav = mavutil.mavlink
DEFAULT_RATES = {  # Hz; the interface page's minimum set first
    "HEARTBEAT": 1, "SYS_STATUS": 1, "ATTITUDE": 50, "GLOBAL_POSITION_INT": 10, "HIGHRES_IMU": 50,
    "VFR_HUD": 10, "ATTITUDE_QUATERNION": 10, "LOCAL_POSITION_NED": 10, "SYSTEM_TIME": 1,
    "ESTIMATOR_STATUS": 2, "DEBUG_VECT": 2,
}
EPOCH_UNIX_US = 1767225600 * 1_000_000       # 2026-01-01T00:00:00Z: SYSTEM_TIME's clock at t = 0
def open_connection(url, where="--mavlink"):
    check_url(url, where)
    if url.startswith("tcp:"):
        _, host, port = url.split(":")
        return TcpLink(host, int(port), where)
    try:
        return mavutil.mavlink_connection(url, source_system=1, source_component=1, autoreconnect=True)
    except Exception as e:  # pymavlink raises socket and serial errors of many kinds
        raise UserError(f"{where}: cannot open {url}: {e}") from None


class TcpLink:
    """A ``tcp:HOST:PORT`` connection that never stalls the run (pymavlink's blocks for seconds
    re-dialling a vanished listener, printing on stdout): a non-blocking socket behind a
    bounded buffer of whole packets (a packet that does not fit is dropped and counted); when
    the listener goes away it is re-dialled in the background, at most once a second, without
    waiting. Incoming bytes are parsed for ``recv_match``. Losses and drops end up as warnings."""

    RETRY_S = 1.0
    DIAL_TIMEOUT_S = 5.0
    BUFFER_BYTES = 1 << 18

    def __init__(self, host, port, where):
        self.addr, self.where = (host, port), where
        try:
            sock = socket.create_connection(self.addr, timeout=self.DIAL_TIMEOUT_S)
        except OSError as e:
            raise UserError(f"{where}: cannot connect to tcp:{host}:{port} ({e.strerror or e}); is the ground "
                            "station listening?") from None
        self.sock, self.dialling, self.dial_t = None, None, 0.0
        self.next_dial = 0.0
        self.out = bytearray()
        self.dropped = self.losses = self.reconnects = 0
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True
        self.inbox = []
        self._use(sock)

    def _use(self, sock):
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True

    def _lost(self):
        if self.sock is not None:
            self.sock.close()
        self.sock = None
        self.out.clear()                  # the rest of a half-sent packet would garble the next stream
        self.losses += 1
        self.next_dial = time.monotonic() + self.RETRY_S

    def _redial(self):
        now = time.monotonic()
        if self.dialling is None:
            if now < self.next_dial:
                return
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setblocking(False)
            if s.connect_ex(self.addr) not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
                s.close()
                self.next_dial = now + self.RETRY_S
                return
            self.dialling, self.dial_t = s, now
        _, ready, _ = select.select([], [self.dialling], [], 0)
        if ready:
            s, self.dialling = self.dialling, None
            if s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == 0:
                self.reconnects += 1
                self._use(s)
            else:
                s.close()
                self.next_dial = now + self.RETRY_S
        elif now - self.dial_t > self.DIAL_TIMEOUT_S:
            self.dialling.close()
            self.dialling = None
            self.next_dial = now + self.RETRY_S

    def write(self, buf):
        if self.sock is None:
            self._redial()
            if self.sock is None:
                self.dropped += 1
                return
        if len(self.out) + len(buf) > self.BUFFER_BYTES:
            self.dropped += 1
        else:
            self.out += buf
        try:
            n = self.sock.send(self.out)
            del self.out[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:                   # reset, broken pipe, not connected: the listener went away
            self._lost()

    def recv_match(self, blocking=False):
        if self.inbox:
            return self.inbox.pop(0)
        if self.sock is None:
            return None
        try:
            data = self.sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:
            self._lost()
            return None
        if not data:
            self._lost()
            return None
        self.inbox = self.parser.parse_buffer(data) or []
        return self.inbox.pop(0) if self.inbox else None

    def warnings(self):
        w = []
        if self.losses:
            w.append(f"{self.where}: the TCP listener at {self.addr[0]}:{self.addr[1]} went away {self.losses} "
                     f"time(s) ({self.reconnects} reconnected); {self.dropped} packet(s) were not sent")
        elif self.dropped:
            w.append(f"{self.where}: {self.dropped} packet(s) dropped: the TCP listener at {self.addr[0]}:"
                     f"{self.addr[1]} did not keep up")
        return w

    def close(self):
        for s in (self.sock, self.dialling):
            if s is not None:
                s.close()
        self.sock = self.dialling = None


_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def x25_crc(data):
    """MAVLink's CRC-16/MCRF4XX (X.25, reflected 0x1021, init 0xFFFF) through binascii's
    unreflected CRC-CCITT: reflect each byte in, reflect the result out."""
    c = binascii.crc_hqx(data.translate(_REV8), 0xFFFF)
    return _REV8[c & 0xFF] << 8 | _REV8[c >> 8]


class Encoder:
    """MAVLink 2 framing for one system/component, with pymavlink's message definitions
    (field order, struct format, CRC extra); byte-identical to pymavlink's own pack (tested),
    several times cheaper. Each packet goes to the connection (errors ignored: nobody
    listening, listener gone) and, stamped with simulation time, to the tlog."""

    _layout = {}

    def __init__(self, sink, sysid, compid=1):
        self.sink, self.sysid, self.compid, self.seq = sink, sysid, compid, 0

    @classmethod
    def layout(cls, name):
        lay = cls._layout.get(name)
        if lay is None:
            c = mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{name}")]
            items = []
            for i, f in enumerate(c.ordered_fieldnames):
                j = c.fieldnames.index(f)
                items.append((j, c.array_lengths[i] if c.fieldtypes[j] != "char" else 0))
            lay = cls._layout[name] = (c.unpacker, items, c.id, bytes([c.crc_extra]))
        return lay

    def send(self, name, args):
        unpacker, items, mid, extra = self.layout(name)
        flat = []
        for j, n in items:
            if n:
                flat.extend(args[j])
            else:
                flat.append(args[j])
        payload = unpacker.pack(*flat).rstrip(b"\0") or b"\0"
        head = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, self.seq, self.sysid, self.compid,
                           mid & 0xFFFF, mid >> 16)
        body = head + payload
        buf = body + struct.pack("<H", x25_crc(body[1:] + extra))
        self.seq = (self.seq + 1) & 0xFF
        self.sink.write(buf)


class _Wire:
    """Where packets go: the connection and the tlog."""

    def __init__(self, conn, tlog):
        self.conn, self.tlog, self.t_us = conn, tlog, 0
        self.count = 0
        self.stamp = struct.pack(">Q", 0)

    def set_time(self, t_us):
        self.t_us = t_us
        self.stamp = struct.pack(">Q", t_us)

    def write(self, buf):
        self.count += 1
        if self.tlog is not None:
            self.tlog.write(self.stamp + buf)
        if self.conn is not None:
            try:
                self.conn.write(buf)
            except OSError:
                pass


def _isa_pressure_hpa(h_m):
    return 1013.25 * (1.0 - 2.25577e-5 * h_m) ** 5.25588


class MavlinkSink(Sink):
    """Streams a run as it goes (a sink of the loop): every message due at each epoch of a
    report, to the connection and the tlog. Epochs where the estimate is not known yet (a
    navigator still aligning) send nothing for system 1; epochs without truth nothing for
    system 2."""

    def __init__(self, spec: MavlinkSpec, imu_rate_hz, gnss_rate_hz, dt):
        self.spec = spec
        self.dt = dt
        self.conn = open_connection(spec.url, spec.where) if spec.url else None
        self.tlog = open(spec.tlog, "wb") if spec.tlog else None
        self.sink = _Wire(self.conn, self.tlog)
        self.est = Encoder(self.sink, 1)
        self.tru = Encoder(self.sink, 2) if spec.truth else None
        self.rates = dict(DEFAULT_RATES)
        self.rates["GPS_RAW_INT"] = gnss_rate_hz
        if spec.hil:
            self.rates["HIL_SENSOR"] = imu_rate_hz
            self.rates["HIL_GPS"] = self.rates["GPS_RAW_INT"]
        self.rates.update(spec.rates or {})
        self.pacer = Pacer(spec.realtime)
        self.origin = None
        self.params = list(spec.params)
        self.last = None
        self.answers = {"param_list": 0, "param_read": 0, "commands": 0}
        self.closed = False

    # ------------------------------------------------------------ per report
    def write(self, rep):
        """Send everything due at the report's epochs (nav/truth: Nav9 rows, rad; sig: 9
        sigmas, SI or NaN; imu: measured rates and specific forces)."""
        if rep.k0 < 0:
            return                          # epoch 0: nothing is due yet
        nav, sig, imu, truth = rep.nav, rep.sig, rep.imu, rep.truth
        te = rep.t
        dt = self.dt
        if self.origin is None:
            ok = np.flatnonzero(np.isfinite(nav).all(axis=1))
            if ok.size:
                self.origin = nav[ok[0]].tolist()
        periodic = [(n, r) for n, r in self.rates.items() if r > 0 and n not in ("GPS_RAW_INT", "HIL_GPS")]
        due = np.zeros((len(periodic), te.size), bool)
        for i, (_, r) in enumerate(periodic):
            due[i] = np.floor(te * r + 1e-6) > np.floor((te - dt) * r + 1e-6)
        gps = [n for n in ("GPS_RAW_INT", "HIL_GPS") if self.rates.get(n, 0) > 0]
        est_ok = np.isfinite(nav).all(axis=1)
        tru_ok = np.isfinite(truth).all(axis=1)
        for j in np.flatnonzero(due.any(axis=0) | (rep.fix_at >= 0)):
            tj = float(te[j])
            self.sink.set_time(int(round(tj * 1e6)))
            fix = self._fix(rep.fixes[rep.fix_at[j]]) if rep.fix_at[j] >= 0 else None
            names = [periodic[i][0] for i in np.flatnonzero(due[:, j])] + (gps if fix is not None else [])
            w = imu[j].tolist()
            x = nav[j].tolist() if est_ok[j] else None
            tr = truth[j].tolist() if tru_ok[j] else None
            sg = sig[j].tolist()
            # the sensors' surroundings (static pressure, the field's direction): truth, else the estimate
            env = tr if tr is not None else x
            for n in names:
                self.pacer.wait(tj)
                if x is not None:
                    self._send(self.est, n, tj, x, sg, w, fix, env)
                if self.tru is not None and tr is not None and n not in ("HIL_SENSOR", "HIL_GPS", "DEBUG_VECT",
                                                                        "ESTIMATOR_STATUS"):
                    self._send(self.tru, n, tj, tr, None, w, fix, tr)
            if x is not None:
                self.last = (tj, x, sg, w, env)
        self.poll()

    @staticmethod
    def _fix(row):
        """The MAVLink view of a fix: (valid, lat, lon, h, vn, ve, vd, sats, hdop, vdop, sig_h, sig_v)."""
        if row[Fix.VALID] < 0.5:
            return (0.0,) + (0.0,) * 11
        return (1.0, *row[Fix.LAT:Fix.VD + 1].tolist(), row[Fix.SATS], row[Fix.HDOP], row[Fix.VDOP],
                float(np.sqrt(row[Fix.R_PN] + row[Fix.R_PE])), float(np.sqrt(row[Fix.R_PD])))

    def _send(self, m, name, t, x, sig, w, fix, truth):
        """One message from the state x (Nav9 list), sigmas, measured IMU w, the fix, and
        ``truth`` (Nav9 list) for what a sensor senses of its surroundings."""
        ms, us = int(t * 1000), int(round(t * 1e6))
        lat, lon, h, vn, ve, vd, roll, pitch, yaw = x
        if name == "ATTITUDE":
            m.send(name, (ms, roll, pitch, yaw, w[0], w[1], w[2]))
        elif name == "HIGHRES_IMU":
            m.send(name, (us, w[3], w[4], w[5], w[0], w[1], w[2], 0.0, 0.0, 0.0, _isa_pressure_hpa(truth[2]), 0.0,
                          truth[2], 15.0, 0b1101000111111, 0))
        elif name == "GLOBAL_POSITION_INT":
            hdg = int(round((math.degrees(math.atan2(ve, vn)) % 360) * 100)) % 36000
            m.send(name, (ms, int(round(lat * RAD_TO_DEG * 1e7)), int(round(lon * RAD_TO_DEG * 1e7)),
                          int(round(h * 1000)), int(round((h - self.origin[2]) * 1000)),
                          int(round(vn * 100)), int(round(ve * 100)), int(round(vd * 100)), hdg))
        elif name == "ATTITUDE_QUATERNION":
            cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2),
                                      math.sin(pitch / 2), math.cos(yaw / 2), math.sin(yaw / 2))
            m.send(name, (ms, cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                          cr * cp * sy - sr * sp * cy, w[0], w[1], w[2], (0.0, 0.0, 0.0, 0.0)))
        elif name == "LOCAL_POSITION_NED":
            o = self.origin
            r_n, r_e = _radii(o[0])
            m.send(name, (ms, (lat - o[0]) * (r_n + o[2]), (lon - o[1]) * (r_e + o[2]) * math.cos(o[0]), o[2] - h,
                          vn, ve, vd))
        elif name == "VFR_HUD":
            m.send(name, (math.hypot(vn, ve), math.hypot(vn, ve), int(round(math.degrees(yaw) % 360)) % 360, 0, h, -vd))
        elif name == "HEARTBEAT":
            m.send(name, (mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_GENERIC,
                          mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED, 0,
                          mav.MAV_STATE_ACTIVE, 3))
        elif name == "SYS_STATUS":
            s = mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_GPS
            m.send(name, (s, s, s, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        elif name == "SYSTEM_TIME":
            m.send(name, (EPOCH_UNIX_US + us, ms))
        elif name == "ESTIMATOR_STATUS" and sig is not None:
            flags = (mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_HORIZ | mav.ESTIMATOR_VELOCITY_VERT |
                     mav.ESTIMATOR_POS_HORIZ_ABS | mav.ESTIMATOR_POS_VERT_ABS)
            sh = math.hypot(sig[0], sig[1]) if math.isfinite(sig[0]) else 0.0
            sv = sig[2] if math.isfinite(sig[2]) else 0.0
            m.send(name, (us, flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sh, sv))
        elif name == "DEBUG_VECT" and sig is not None:
            s = [v if math.isfinite(v) else 0.0 for v in sig]
            m.send(name, (b"SIG_VEL", us, s[3], s[4], s[5]))
            m.send(name, (b"SIG_ATT", us, s[6] * RAD_TO_DEG, s[7] * RAD_TO_DEG, s[8] * RAD_TO_DEG))
        elif name == "GPS_RAW_INT" and fix is not None:
            m.send(name, (us, *self._gps_fields(fix)))
        elif name == "HIL_SENSOR":
            # the error-modelled IMU; magnetometer: a fixed NED field (0.2, 0, 0.45) gauss in truth attitude
            cr, sr, cp, sp, cy, sy = (math.cos(truth[6]), math.sin(truth[6]), math.cos(truth[7]), math.sin(truth[7]),
                                      math.cos(truth[8]), math.sin(truth[8]))
            C = ((cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy),
                 (cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy), (-sp, sr * cp, cr * cp))
            mag = [0.2 * C[0][i] + 0.45 * C[2][i] for i in range(3)]      # C^T (0.2, 0, 0.45)
            m.send(name, (us, w[3], w[4], w[5], w[0], w[1], w[2], mag[0], mag[1], mag[2], _isa_pressure_hpa(truth[2]),
                          0.0, truth[2], 15.0, 0b1101111111111, 0))
        elif name == "HIL_GPS" and fix is not None:
            f = self._gps_fields(fix)
            v = (0, 0, 0) if fix[0] < 0.5 else tuple(int(round(c * 100)) for c in fix[4:7])
            m.send(name, (us, f[0], f[1], f[2], f[3], f[4], f[5], f[6], v[0], v[1], v[2], f[7], f[8], 0, 0))

    @staticmethod
    def _gps_fields(fix):
        valid, lat, lon, h, vn, ve, vd, sats, hdop, vdop, sh, sv = fix
        if valid < 0.5:
            return (0, 0, 0, 0, 65535, 65535, 65535, 65535, 0, 0, 0, 0, 0, 0, 0)
        cog = int(round((math.degrees(math.atan2(ve, vn)) % 360) * 100)) % 36000
        dop = lambda d: int(min(d * 100, 65534)) if math.isfinite(d) else 65535       # noqa: E731 (65535: unknown)
        return (mav.GPS_FIX_TYPE_3D_FIX, int(round(lat * RAD_TO_DEG * 1e7)), int(round(lon * RAD_TO_DEG * 1e7)),
                int(round(h * 1000)), dop(hdop), dop(vdop),
                int(round(math.hypot(vn, ve) * 100)), cog, int(sats) if math.isfinite(sats) else 255,
                int(round(h * 1000)), int(sh * 1000), int(sv * 1000), 0, 0, 0)

    # ------------------------------------------------------------ what a ground station asks
    def poll(self):
        """Answer PARAM_REQUEST_LIST/READ, PARAM_SET (read-only) and COMMAND_LONG requests."""
        if self.conn is None:
            return
        for _ in range(50):
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ValueError):
                return
            if msg is None:
                return
            typ = msg.get_type()
            if typ == "PARAM_REQUEST_LIST":
                self.answers["param_list"] += 1
                for i in range(len(self.params)):
                    self._param(i)
            elif typ in ("PARAM_REQUEST_READ", "PARAM_SET"):
                self.answers["param_read"] += 1
                pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                idx = getattr(msg, "param_index", -1)
                names = [p[0] for p in self.params]
                i = idx if 0 <= idx < len(names) and typ == "PARAM_REQUEST_READ" else \
                    (names.index(pid) if pid in names else None)
                if i is not None:
                    self._param(i)
            elif typ == "COMMAND_LONG":
                self.answers["commands"] += 1
                self._command(msg)

    def _param(self, i):
        name, val = self.params[i]
        self.est.send("PARAM_VALUE", (name.encode(), val, mav.MAV_PARAM_TYPE_REAL32, len(self.params), i))

    def _command(self, msg):
        res = mav.MAV_RESULT_UNSUPPORTED
        want = None
        if msg.command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            want = mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        elif msg.command == mav.MAV_CMD_REQUEST_MESSAGE:
            want = int(msg.param1)
        elif msg.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = mav.mavlink_map[int(msg.param1)].msgname if int(msg.param1) in mav.mavlink_map else None
            if name in self.rates:
                us = msg.param2
                self.rates[name] = 0.0 if us < 0 else (DEFAULT_RATES.get(name, 1.0) if us == 0 else 1e6 / us)
                res = mav.MAV_RESULT_ACCEPTED
        if want is not None:
            if want == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self.est.send("AUTOPILOT_VERSION", (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 |
                                                    mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, 1, 0, 0, 0,
                                                    [0] * 8, [0] * 8, [0] * 8, 0, 0, 0, [0] * 18))
                res = mav.MAV_RESULT_ACCEPTED
            elif want in mav.mavlink_map and mav.mavlink_map[want].msgname in DEFAULT_RATES and self.last:
                te, x, sig, w, truth = self.last
                self._send(self.est, mav.mavlink_map[want].msgname, te, x, sig, w, None, truth)
                res = mav.MAV_RESULT_ACCEPTED
        self.est.send("COMMAND_ACK", (msg.command, res, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _shut(self):
        if self.closed:
            return
        self.closed = True
        if self.tlog is not None:
            self.tlog.close()
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass

    def finish(self):
        """Stop; returns the figures for summary.json (and the link's warnings)."""
        warn = self.conn.warnings() if isinstance(self.conn, TcpLink) else []
        self._shut()
        p = self.pacer
        return {"mavlink": {"messages_sent": self.sink.count, "realtime_x": p.x,
                            "late_max_s": round(p.late_max, 4), "late_mean_s": round(p.late_sum / max(p.n, 1), 6),
                            "answers": self.answers,
                            "dropped": self.conn.dropped if isinstance(self.conn, TcpLink) else 0},
                "warnings": warn}

    def close(self, summary):
        self._shut()


def _radii(lat):
    from harness.ins.earth import radii_vec
    r_n, r_e = radii_vec(lat)
    return float(r_n), float(r_e)


# ---------------------------------------------------------------- tlog reading and replay
def read_tlog(path):
    """(t_us, raw bytes) of every message in a tlog, by walking the MAVLink framing."""
    data = Path(path).read_bytes()
    out = []
    i = 0
    while i + 8 < len(data):
        (t_us,) = struct.unpack(">Q", data[i:i + 8])
        j = i + 8
        magic = data[j]
        if magic == 0xFD:
            n = 12 + data[j + 1] + (13 if data[j + 2] & 1 else 0)
        elif magic == 0xFE:
            n = 8 + data[j + 1]
        else:
            raise UserError(f"{path}: not a tlog (no MAVLink start byte at offset {j})")
        out.append((t_us, data[j:j + n]))
        i = j + n
    return out


def replay(path, url, realtime=1.0):
    """Stream a tlog again, byte for byte, paced by its own timestamps."""
    if not Path(path).is_file():
        raise UserError(f"{path}: tlog not found")
    msgs = read_tlog(path)
    conn = open_connection(url)
    pacer = Pacer(realtime)
    t0 = msgs[0][0] if msgs else 0
    for t_us, buf in msgs:
        pacer.wait((t_us - t0) * 1e-6)
        try:
            conn.write(buf)
        except OSError:
            pass
    conn.close()
    return len(msgs), pacer.late_max
