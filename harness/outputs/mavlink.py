"""MAVLink 2 out of a run: live stream, tlog, replay, parameter/command answers, HIL sensors.

With outputs/links.py, the only modules importing pymavlink. The estimate is system 1
(component 1, a fixed-wing), the truth system 2 when ``mavlink.truth`` is on; each system has
its own message rates, home, parameters and answers, and replies only to requests addressed
to it (or to every system). Fields are as the MAVLink common definitions define them: angles
wrapped to -pi..pi, ``time_boot_ms`` rounded from the same step's ``time_usec``, headings
(``hdg``, VFR_HUD ``heading``) the vehicle's yaw, course over ground only where a message asks
for it. A periodic message is due at every IMU epoch where t * rate crosses a whole number,
so rates hold exactly in simulation time (up to the IMU rate); GPS_RAW_INT and HIL_GPS go out
with each fix unless a rate is set, then periodically with the latest fix. Sends are paced
against a monotonic clock at ``realtime`` x real time (0: unpaced); lateness is measured.

A tlog is, per message, an 8-byte big-endian timestamp (simulation time, microseconds) then
the packed message (pymavlink's mavlogfile, MAVExplorer and QGroundControl read it).
"""
from __future__ import annotations

import binascii
import math
import struct
from pathlib import Path

import numpy as np

from harness.errors import UserError
from harness.geoid import missing as geoid_missing, msl_m
from harness.layout import MAG_B, AirRow, BaroRow, Fix, Nav9
from harness.outputs.links import TcpLink, UdpServer, mav, open_connection
from harness.outputs.sinks import Sink
from harness.pacing import Pacer
from harness.sensors.atmosphere import impact_pressure_pa
from harness.sensors.magfield import EPOCH_YEAR     # EPOCH_UNIX_US's instant as a decimal year (the model's date)
from harness.specs import MavlinkSpec
from harness.units import RAD_TO_DEG

ESTIMATE, TRUTH = 1, 2                       # system ids
DEFAULT_RATES = {  # Hz; the interface page's minimum set first
    "HEARTBEAT": 1, "SYS_STATUS": 1, "ATTITUDE": 50, "GLOBAL_POSITION_INT": 10, "HIGHRES_IMU": 50,
    "VFR_HUD": 10, "ATTITUDE_QUATERNION": 10, "LOCAL_POSITION_NED": 10, "SYSTEM_TIME": 1,
    "ESTIMATOR_STATUS": 2, "DEBUG_VECT": 2, "HOME_POSITION": 0,
}
GPS_MESSAGES = ("GPS_RAW_INT", "HIL_GPS")    # with each fix, unless a rate is set
ESTIMATE_ONLY = ("HIL_SENSOR", "HIL_GPS", "DEBUG_VECT", "ESTIMATOR_STATUS", "SCALED_PRESSURE")
EPOCH_UNIX_US = 1767225600 * 1_000_000       # 2026-01-01T00:00:00Z: SYSTEM_TIME's clock at t = 0
UINT16_UNKNOWN = 65535
# HIL_SENSOR / HIGHRES_IMU fields_updated: bits 0-8 the IMU and the magnetometer, then these
FIELDS_ABS_PRESSURE, FIELDS_DIFF_PRESSURE, FIELDS_PRESSURE_ALT, FIELDS_TEMPERATURE = 1 << 9, 1 << 10, 1 << 11, 1 << 12
MSG_ID = {name: getattr(mav, f"MAVLINK_MSG_ID_{name}") for name in
          (*DEFAULT_RATES, *GPS_MESSAGES, "HIL_SENSOR", "AUTOPILOT_VERSION", "MESSAGE_INTERVAL", "SCALED_PRESSURE")}
MSG_NAME = {i: n for n, i in MSG_ID.items()}
TAU = 2.0 * math.pi
# MAVLink FTP opcodes and errors (the FTP protocol's definitions)
FTP_TERMINATE, FTP_RESET, FTP_ACK, FTP_NAK = 1, 2, 128, 129
FTP_OPENS = (3, 4, 6, 11)                    # list a directory, open to read, create, open to write
FTP_ERR_UNKNOWN, FTP_ERR_NOT_FOUND = 7, 10


def wrap_pi(a):
    """An angle in -pi..pi."""
    return math.remainder(a, TAU)


def cdeg(a):
    """An angle in centidegrees, 0..35999."""
    return int(round(math.degrees(a) % 360.0 * 100.0)) % 36000


def boot_ms(us):
    """``time_boot_ms`` of the step whose ``time_usec`` is us: rounded, never truncated."""
    return (us + 500) // 1000


def version_word(version):
    """AUTOPILOT_VERSION's ``flight_sw_version`` from a package version: major, minor, patch
    bytes, then the release type (official for a plain x.y.z, development otherwise)."""
    parts = version.split("+")[0].split(".")
    nums = [int(p) if p.isdigit() else 0 for p in (parts + ["0", "0", "0"])[:3]]
    plain = len(parts) == 3 and all(p.isdigit() for p in parts) and "+" not in version
    kind = mav.FIRMWARE_VERSION_TYPE_OFFICIAL if plain else mav.FIRMWARE_VERSION_TYPE_DEV
    return (min(nums[0], 255) << 24) | (min(nums[1], 255) << 16) | (min(nums[2], 255) << 8) | kind


def package_version():
    from harness import __version__      # the one place the version is written (pyproject reads it too)
    return __version__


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


def _isa_temperature_c(h_m):
    return 15.0 - 0.0065 * h_m


def _dcm(roll, pitch, yaw):
    """C_b_n (body to NED) from Euler angles, as rows."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    return ((cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy),
            (cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy), (-sp, sr * cp, cr * cp))


class _System:
    """One MAVLink system of the run: its encoder, the rates of its periodic messages (Hz, 0:
    off), the GPS messages it sends with each fix, its home (the first known state) and the
    last state sent (what REQUEST_MESSAGE answers with). ``default_*``: as the run started
    (SET_MESSAGE_INTERVAL with 0 goes back to them)."""

    def __init__(self, sysid, wire, rates, per_fix):
        self.sysid = sysid
        self.enc = Encoder(wire, sysid)
        self.rates, self.default_rates = rates, dict(rates)
        self.per_fix, self.default_per_fix = per_fix, frozenset(per_fix)
        self.home = None
        self.last = None

    def streams(self):
        return set(self.rates) | set(self.per_fix)


class MavlinkSink(Sink):
    """Streams a run as it goes (a sink of the loop): every message due at each epoch of a
    report, to the connection and the tlog. Epochs where the estimate is not known yet (a
    navigator still aligning) send nothing for system 1; epochs without truth nothing for
    system 2."""

    def __init__(self, spec: MavlinkSpec, imu_rate_hz, gnss_rate_hz, dt):
        self.spec = spec
        self.dt = dt
        self.imu_rate_hz = imu_rate_hz
        self.gnss_rate_hz = gnss_rate_hz
        self.warnings = [w for w in [geoid_missing()] if w]
        self.conn = open_connection(spec.url, spec.where, spec.peers) if spec.url else None
        self.tlog = open(spec.tlog, "wb") if spec.tlog else None
        self.wire = _Wire(self.conn, self.tlog)
        self.field = None
        self.latest = {}                    # the aiding sensors' latest rows (layout.BaroRow, MagRow, AirRow)
        if spec.hil:
            from harness.sensors.magfield import EarthField
            self.field = EarthField(EPOCH_YEAR)
        self.systems = {ESTIMATE: self._system(ESTIMATE)}
        if spec.truth:
            self.systems[TRUTH] = self._system(TRUTH)
        self.fix = None                     # the latest fix, in the MAVLink view (_fix)
        self.params = list(spec.params)
        self.answers = {"param_list": 0, "param_read": 0, "commands": 0}
        self.pacer = Pacer(spec.realtime)
        self.closed = False

    def _system(self, sysid):
        rates = dict(DEFAULT_RATES)
        per_fix = {"GPS_RAW_INT"} if self.gnss_rate_hz > 0 else set()
        if self.spec.baro_rate_hz > 0:
            rates["SCALED_PRESSURE"] = min(self.spec.baro_rate_hz, self.imu_rate_hz)
        if self.spec.hil:
            rates["HIL_SENSOR"] = self.imu_rate_hz
            if self.gnss_rate_hz > 0:
                per_fix.add("HIL_GPS")
        for name, hz in (self.spec.rates or {}).items():
            if name in GPS_MESSAGES and self.gnss_rate_hz <= 0:
                continue                   # no receiver, nothing to send
            if hz > self.imu_rate_hz * (1 + 1e-9):
                if sysid == ESTIMATE:       # once, not per system
                    self.warnings.append(f"mavlink.rates.{name}: {hz:g} Hz is above the IMU rate ({self.imu_rate_hz:g} "
                                         "Hz) of this log; messages go out at IMU epochs, so at most that")
                hz = self.imu_rate_hz
            per_fix.discard(name)
            rates[name] = hz
        if sysid == TRUTH:
            for name in ESTIMATE_ONLY:
                rates.pop(name, None)
                per_fix.discard(name)
        return _System(sysid, self.wire, rates, per_fix)

    # ------------------------------------------------------------ per report
    def write(self, rep):
        """Send everything due at the report's epochs (nav/truth: Nav9 rows, rad; sig: 9
        sigmas, SI or NaN; imu: measured rates and specific forces)."""
        if rep.k0 < 0:
            return                          # epoch 0: nothing is due yet
        nav, sig, imu, truth = rep.nav, rep.sig, rep.imu, rep.truth
        te = rep.t
        prev = te - self.dt
        has_fix = rep.fix_at >= 0
        due = {}
        union = has_fix.copy()
        for sid, s in self.systems.items():
            rows = []
            for name, r in s.rates.items():
                if r > 0:
                    m = np.floor(te * r + 1e-6) > np.floor(prev * r + 1e-6)
                    rows.append((name, m))
                    union |= m
            due[sid] = rows
        est_ok = np.isfinite(nav).all(axis=1)
        tru_ok = np.isfinite(truth).all(axis=1)
        est, tru = self.systems[ESTIMATE], self.systems.get(TRUTH)
        sensors = rep.sensors or {}
        for j in np.flatnonzero(union):
            tj = float(te[j])
            for name, rows in sensors.items():      # the latest sample at or before this epoch
                i = int(np.searchsorted(rows[:, 0], tj + 1e-9)) - 1
                if i >= 0:
                    self.latest[name] = rows[i]
            self.wire.set_time(int(round(tj * 1e6)))
            self.pacer.wait(tj)
            if has_fix[j]:
                self.fix = self._fix(rep.fixes[rep.fix_at[j]])
            w = imu[j].tolist()
            x = nav[j].tolist() if est_ok[j] else None
            tr = truth[j].tolist() if tru_ok[j] else None
            env = tr if tr is not None else x      # the sensors' surroundings: truth, else the estimate
            for s, state, sg in ((est, x, sig[j].tolist()), (tru, tr, None)):
                if s is None or state is None:
                    continue
                if s.home is None:
                    s.home = state
                    self._send(s, "HOME_POSITION", tj, state, sg, w, env)
                for name, m in due[s.sysid]:
                    if m[j]:
                        self._send(s, name, tj, state, sg, w, env)
                if has_fix[j]:
                    for name in GPS_MESSAGES:
                        if name in s.per_fix:
                            self._send(s, name, tj, state, sg, w, env)
                s.last = (tj, state, sg, w, env)
        self.poll()

    @staticmethod
    def _fix(row):
        """The MAVLink view of a fix: (valid, lat, lon, h, vn, ve, vd, sats, hdop, vdop, sig_h,
        sig_v, sig_speed), SI."""
        if row[Fix.VALID] < 0.5:
            return (0.0,) + (0.0,) * 12
        return (1.0, *row[Fix.LAT:Fix.VD + 1].tolist(), row[Fix.SATS], row[Fix.HDOP], row[Fix.VDOP],
                float(np.sqrt(row[Fix.R_PN] + row[Fix.R_PE])), float(np.sqrt(row[Fix.R_PD])),
                float(np.sqrt(row[Fix.R_VN] + row[Fix.R_VE])))

    def _send(self, s, name, t, x, sig, w, env):
        """One message of system s from its state x (a Nav9 row as a list), sigmas, the measured
        IMU w (an Imu6 row), the latest fix, and ``env`` (a Nav9 row): where a sensor senses its
        surroundings."""
        m = s.enc
        us = int(round(t * 1e6))
        ms = boot_ms(us)
        lat, lon, h, vn, ve, vd, roll, pitch, yaw = x                 # Nav9's order
        wx, wy, wz, fx, fy, fz = w                                      # Imu6's order
        h_env = env[Nav9.H]
        home_lat, home_lon, home_h = s.home[Nav9.LAT], s.home[Nav9.LON], s.home[Nav9.H]
        roll, yaw = wrap_pi(roll), wrap_pi(yaw)
        if name == "ATTITUDE":
            m.send(name, (ms, roll, pitch, yaw, wx, wy, wz))
        elif name == "HIGHRES_IMU":
            p_hpa, diff_hpa, alt, temp_c, air_bits = self._air(h_env)
            m.send(name, (us, fx, fy, fz, wx, wy, wz, 0.0, 0.0, 0.0, p_hpa, diff_hpa, alt, temp_c,
                          0b0000000111111 | air_bits, 0))
        elif name == "GLOBAL_POSITION_INT":
            m.send(name, (ms, int(round(lat * RAD_TO_DEG * 1e7)), int(round(lon * RAD_TO_DEG * 1e7)),
                          int(round(msl_m(lat, lon, h) * 1000)), int(round((h - home_h) * 1000)),
                          int(round(vn * 100)), int(round(ve * 100)), int(round(vd * 100)), cdeg(yaw)))
        elif name == "ATTITUDE_QUATERNION":
            cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2),
                                      math.sin(pitch / 2), math.cos(yaw / 2), math.sin(yaw / 2))
            m.send(name, (ms, cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                          cr * cp * sy - sr * sp * cy, wx, wy, wz, (0.0, 0.0, 0.0, 0.0)))
        elif name == "LOCAL_POSITION_NED":
            r_n, r_e = _radii(home_lat)
            m.send(name, (ms, (lat - home_lat) * (r_n + home_h), (lon - home_lon) * (r_e + home_h) * math.cos(home_lat),
                          home_h - h, vn, ve, vd))
        elif name == "HOME_POSITION":       # home is the origin of LOCAL_POSITION_NED: x, y, z = 0
            m.send(name, (int(round(home_lat * RAD_TO_DEG * 1e7)), int(round(home_lon * RAD_TO_DEG * 1e7)),
                          int(round(msl_m(home_lat, home_lon, home_h) * 1000)), 0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, us))
        elif name == "VFR_HUD":
            speed = math.hypot(vn, ve)
            air = self.latest.get("airdata")         # indicated airspeed: measured (system 1) or true (system 2)
            ias = speed if air is None else float(air[AirRow.IAS if s.sysid == ESTIMATE else AirRow.TRUE_IAS])
            m.send(name, (ias, speed, int(round(math.degrees(yaw) % 360.0)) % 360, 0, msl_m(lat, lon, h), -vd))
        elif name == "SCALED_PRESSURE":
            p_hpa, diff_hpa, _, temp_c, _ = self._air(h_env)
            m.send(name, (ms, p_hpa, diff_hpa, int(round(temp_c * 100)), 0))
        elif name == "HEARTBEAT":
            m.send(name, (mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_GENERIC,
                          mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED, 0,
                          mav.MAV_STATE_ACTIVE, 3))
        elif name == "SYS_STATUS":
            ss = mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_GPS
            m.send(name, (ss, ss, ss, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        elif name == "SYSTEM_TIME":
            m.send(name, (EPOCH_UNIX_US + us, ms))
        elif name == "ESTIMATOR_STATUS" and sig is not None:
            flags = (mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_HORIZ | mav.ESTIMATOR_VELOCITY_VERT |
                     mav.ESTIMATOR_POS_HORIZ_ABS | mav.ESTIMATOR_POS_VERT_ABS)
            sh = math.hypot(sig[0], sig[1]) if math.isfinite(sig[0]) else 0.0
            sv = sig[2] if math.isfinite(sig[2]) else 0.0
            m.send(name, (us, flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sh, sv))
        elif name == "DEBUG_VECT" and sig is not None:
            sg = [v if math.isfinite(v) else 0.0 for v in sig]
            m.send(name, (b"SIG_VEL", us, sg[3], sg[4], sg[5]))
            m.send(name, (b"SIG_ATT", us, sg[6] * RAD_TO_DEG, sg[7] * RAD_TO_DEG, sg[8] * RAD_TO_DEG))
        elif name == "GPS_RAW_INT" and self.fix is not None:
            m.send(name, (us, *self._gps_raw(self.fix)))
        elif name == "HIL_SENSOR":
            # the error-modelled IMU and aiding sensors (mag, baro, air data) where they are enabled; else
            # the Earth's field (WMM) in the true attitude and the standard atmosphere's static pressure
            mrow = self.latest.get("mag")
            if mrow is not None:
                mag = mrow[MAG_B].tolist()
            else:
                C = _dcm(env[Nav9.ROLL], env[Nav9.PITCH], env[Nav9.YAW])
                f = self.field.near(t, env[Nav9.LAT], env[Nav9.LON], h_env)
                mag = [C[0][i] * f[0] + C[1][i] * f[1] + C[2][i] * f[2] for i in range(3)]      # C^T f
            p_hpa, diff_hpa, alt, temp_c, air_bits = self._air(h_env)
            m.send(name, (us, fx, fy, fz, wx, wy, wz, mag[0], mag[1], mag[2], p_hpa, diff_hpa, alt, temp_c,
                          0b0000111111111 | air_bits, 0))
        elif name == "HIL_GPS" and self.fix is not None:
            m.send(name, (us, *self._hil_gps(self.fix)))

    def _air(self, h_env):
        """(static pressure hPa, differential pressure hPa, pressure altitude m, temperature degC,
        the fields_updated bits of HIL_SENSOR / HIGHRES_IMU set): the baro's and the air data's
        latest samples where they are enabled, else the standard atmosphere at h_env."""
        baro, air = self.latest.get("baro"), self.latest.get("airdata")
        if baro is not None:
            p_hpa, alt = baro[BaroRow.PRESSURE] / 100.0, float(baro[BaroRow.ALT])
            temp_c = float(baro[BaroRow.TEMPERATURE]) - 273.15
        else:
            p_hpa, alt, temp_c = _isa_pressure_hpa(h_env), h_env, _isa_temperature_c(h_env)    # pressure altitude
        bits = FIELDS_PRESSURE_ALT | FIELDS_ABS_PRESSURE | FIELDS_TEMPERATURE
        diff_hpa = 0.0
        if air is not None:
            diff_hpa = float(impact_pressure_pa(air[AirRow.IAS])) / 100.0
            bits |= FIELDS_DIFF_PRESSURE
        return float(p_hpa), diff_hpa, alt, temp_c, bits

    @staticmethod
    def _gps_raw(fix):
        """GPS_RAW_INT after time_usec, as the definition has it: alt MSL and alt_ellipsoid, eph/epv
        the DOPs x 100, accuracies in mm and mm/s; fix_type 0 without a fix (the interface's
        outage marker)."""
        valid, lat, lon, h, vn, ve, vd, sats, hdop, vdop, sh, sv, sspd = fix
        if valid < 0.5:
            return (0, 0, 0, 0, UINT16_UNKNOWN, UINT16_UNKNOWN, UINT16_UNKNOWN, UINT16_UNKNOWN,
                    0, 0, 0, 0, 0, 0, 0)
        return (mav.GPS_FIX_TYPE_3D_FIX, int(round(lat * RAD_TO_DEG * 1e7)), int(round(lon * RAD_TO_DEG * 1e7)),
                int(round(msl_m(lat, lon, h) * 1000)), _dop(hdop), _dop(vdop), int(round(math.hypot(vn, ve) * 100)),
                cdeg(math.atan2(ve, vn)), int(sats) if math.isfinite(sats) else 255, int(round(h * 1000)),
                int(round(sh * 1000)), int(round(sv * 1000)), int(round(sspd * 1000)), 0, 0)

    def _hil_gps(self, fix):
        """HIL_GPS after time_usec. eph/epv: ``hil_profile`` px4 gives the accuracies in cm (what
        PX4's simulator bridge reads them as), ``spec`` the DOPs x 100 (the definition)."""
        valid, lat, lon, h, vn, ve, vd, sats, hdop, vdop, sh, sv, _ = fix
        if valid < 0.5:
            return (0, 0, 0, 0, UINT16_UNKNOWN, UINT16_UNKNOWN, UINT16_UNKNOWN, 0, 0, 0,
                    UINT16_UNKNOWN, 0, 0, 0)
        if self.spec.hil_profile == "px4":
            eph, epv = _u16(sh * 100), _u16(sv * 100)
        else:
            eph, epv = _dop(hdop), _dop(vdop)
        return (mav.GPS_FIX_TYPE_3D_FIX, int(round(lat * RAD_TO_DEG * 1e7)), int(round(lon * RAD_TO_DEG * 1e7)),
                int(round(msl_m(lat, lon, h) * 1000)), eph, epv, int(round(math.hypot(vn, ve) * 100)), int(round(vn * 100)),
                int(round(ve * 100)), int(round(vd * 100)), cdeg(math.atan2(ve, vn)),
                int(sats) if math.isfinite(sats) else 255, 0, 0)

    # ------------------------------------------------------------ what a ground station asks
    def poll(self):
        """Answer what arrived: PARAM_REQUEST_LIST/READ, PARAM_SET (read-only), COMMAND_LONG and
        COMMAND_INT, each by the system it is addressed to (0: every system)."""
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
            if typ not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "COMMAND_LONG", "COMMAND_INT",
                           "FILE_TRANSFER_PROTOCOL"):
                continue
            if getattr(msg, "target_component", 0) not in (0, 1):
                continue                    # a component we do not have
            target = getattr(msg, "target_system", 0)
            for sid, s in self.systems.items():
                if target in (0, sid):
                    self._answer(s, typ, msg)

    def _answer(self, s, typ, msg):
        if typ == "FILE_TRANSFER_PROTOCOL":
            self._ftp(s, msg)
        elif typ == "PARAM_REQUEST_LIST":
            self.answers["param_list"] += 1
            for i in range(len(self.params)):
                self._param(s, i)
        elif typ in ("PARAM_REQUEST_READ", "PARAM_SET"):
            self.answers["param_read"] += 1
            pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            names = [p[0] for p in self.params]
            idx = getattr(msg, "param_index", -1)
            i = idx if typ == "PARAM_REQUEST_READ" and 0 <= idx < len(names) else \
                (names.index(pid) if pid in names else None)
            if i is not None:               # read-only: a PARAM_SET is answered with the value kept
                self._param(s, i)
        else:
            self.answers["commands"] += 1
            self._command(s, msg)

    def _ftp(self, s, msg):
        """MAVLink FTP, which the harness does not serve: a reset or terminate is acknowledged (no
        session is open), a request to open or list is refused with FileNotFound, anything else
        with UnknownCommand, so a client (MAVProxy fetching parameters) falls back at once
        instead of after its timeout."""
        req = bytes(msg.payload)
        seq, session, opcode = struct.unpack_from("<HBB", req)
        if opcode in (FTP_TERMINATE, FTP_RESET):
            reply, data = FTP_ACK, b""
        else:
            reply, data = FTP_NAK, bytes([FTP_ERR_NOT_FOUND if opcode in FTP_OPENS else FTP_ERR_UNKNOWN])
        head = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply, len(data), opcode, 0, 0, 0)
        payload = list((head + data).ljust(251, b"\0"))
        s.enc.send("FILE_TRANSFER_PROTOCOL", (0, msg.get_srcSystem(), msg.get_srcComponent(), payload))

    def _param(self, s, i):
        name, val = self.params[i]
        s.enc.send("PARAM_VALUE", (name.encode(), val, mav.MAV_PARAM_TYPE_REAL32, len(self.params), i))

    def _command(self, s, msg):
        """COMMAND_ACK first, then what the command asked for (the command protocol's order)."""
        cmd = msg.command
        then = None
        if cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            res, then = mav.MAV_RESULT_ACCEPTED, ("AUTOPILOT_VERSION", None)
        elif cmd == mav.MAV_CMD_GET_HOME_POSITION:
            res, then = self._can_send(s, "HOME_POSITION"), ("HOME_POSITION", None)
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            want = MSG_NAME.get(int(msg.param1)) if math.isfinite(msg.param1) else None
            if want == "AUTOPILOT_VERSION":
                res, then = mav.MAV_RESULT_ACCEPTED, (want, None)
            elif want == "MESSAGE_INTERVAL":
                res, then = mav.MAV_RESULT_ACCEPTED, (want, int(msg.param2) if math.isfinite(msg.param2) else -1)
            elif want in s.streams():
                res, then = self._can_send(s, want), (want, None)
            else:
                res = mav.MAV_RESULT_UNSUPPORTED
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = int(msg.param1) if math.isfinite(msg.param1) else -1
            res = self._set_interval(s, MSG_NAME.get(mid), msg.param2)
            then = ("MESSAGE_INTERVAL", mid)
        elif cmd == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(msg.param1) if math.isfinite(msg.param1) else -1
            res, then = mav.MAV_RESULT_ACCEPTED, ("MESSAGE_INTERVAL", mid)
        else:
            res = mav.MAV_RESULT_UNSUPPORTED
        s.enc.send("COMMAND_ACK", (cmd, res, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        if then is None:
            return
        name, arg = then
        if res != mav.MAV_RESULT_ACCEPTED and name != "MESSAGE_INTERVAL":
            return                          # an interval refused is still reported, as it stays
        if name == "AUTOPILOT_VERSION":
            s.enc.send(name, (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT |
                              mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, version_word(package_version()), 0, 0, 0,
                              [0] * 8, [0] * 8, [0] * 8, 0, 0, s.sysid, [0] * 18))
        elif name == "MESSAGE_INTERVAL":
            s.enc.send(name, (arg & 0xFFFF if arg >= 0 else 0, self._interval_us(s, MSG_NAME.get(arg))))
        else:
            t, x, sig, w, env = s.last
            self._send(s, name, t, x, sig, w, env)

    def _can_send(self, s, name):
        """Whether a one-off message of system s can go out now: its state (and for GPS, a fix)."""
        if s.last is None or (name in GPS_MESSAGES and self.fix is None):
            return mav.MAV_RESULT_TEMPORARILY_REJECTED
        return mav.MAV_RESULT_ACCEPTED

    def _set_interval(self, s, name, interval_us):
        """Apply SET_MESSAGE_INTERVAL to system s if it can be: a message it streams (UNSUPPORTED
        otherwise), -1 (off), 0 (the default) or an interval no shorter than the IMU's (DENIED
        otherwise: messages go out at IMU epochs)."""
        if name not in s.streams():
            return mav.MAV_RESULT_UNSUPPORTED
        if not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1):
            return mav.MAV_RESULT_DENIED
        if interval_us == -1:
            s.per_fix.discard(name)
            s.rates[name] = 0.0
        elif interval_us == 0:
            if name in s.default_per_fix:
                s.per_fix.add(name)
                s.rates.pop(name, None)
            else:
                s.rates[name] = s.default_rates[name]
        else:
            hz = 1e6 / interval_us
            if hz > self.imu_rate_hz * (1 + 1e-9):
                return mav.MAV_RESULT_DENIED
            s.per_fix.discard(name)
            s.rates[name] = hz
        return mav.MAV_RESULT_ACCEPTED

    def _interval_us(self, s, name):
        """MESSAGE_INTERVAL's figure: the effective interval in us, -1 when off, 0 when system s
        does not have the message."""
        if name in s.per_fix:
            return int(round(1e6 / self.gnss_rate_hz))
        if name not in s.rates:
            return 0
        hz = s.rates[name]
        return int(round(1e6 / hz)) if hz > 0 else -1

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
        link = self.conn if isinstance(self.conn, (TcpLink, UdpServer)) else None
        warn = self.warnings + (link.warnings() if link is not None else [])
        self._shut()
        p = self.pacer
        return {"mavlink": {"messages_sent": self.wire.count, "realtime_x": p.x,
                            "late_max_s": round(p.late_max, 4), "late_mean_s": round(p.late_sum / max(p.n, 1), 6),
                            "answers": self.answers, "dropped": link.dropped if link is not None else 0},
                "warnings": warn}

    def close(self, summary):
        self._shut()


def _dop(d):
    return int(min(round(d * 100), 65534)) if math.isfinite(d) else UINT16_UNKNOWN


def _u16(v):
    return int(min(round(v), 65534)) if math.isfinite(v) else UINT16_UNKNOWN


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
