"""Every field of every message type in a whole run's tlog, against nav.csv, truth.csv,
imu.csv, gnss.csv and the MAVLink common definitions' units and ranges: angles wrapped,
times rounded, heading = yaw, altitudes MSL beside alt_ellipsoid, home = the first state,
the magnetometer from the World Magnetic Model, HIL_GPS as PX4 reads it (or as the
definition has it)."""
import math
import os
import subprocess
import sys
from collections import defaultdict

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from harness.outputs import mavlink as hm  # noqa: E402
from harness.sensors.magfield import EarthField  # noqa: E402
from conftest import assert_one_line_error, harness  # noqa: E402

mav = mavutil.mavlink
IMU_HZ = 100
TURN = "truth.manoeuvres=[{type: turn, heading_deg: 270, bank_deg: 30, direction: right}, {type: hold, duration_s: 600}]"


def _decode(path):
    """{(sysid, type): [(t_us, msg)]} of a tlog."""
    par = mav.MAVLink(None)
    out = defaultdict(list)
    for t_us, raw in hm.read_tlog(path):
        m = par.decode(bytearray(raw))
        out[(m.get_srcSystem(), m.get_type())].append((t_us, m))
    return out


def _csv(path):
    return np.loadtxt(path, delimiter=",", skiprows=1)


def _wrapped_deg(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    # GIVEN a 60 s run that turns right through south (the heading crosses 180 deg), with the
    # truth as system 2 and the HIL messages, written to a tlog
    out = tmp_path_factory.mktemp("fields") / "run"
    p = harness("run", "--duration", "60", "--no-plots", "--quiet", "--out", str(out), "--tlog", str(out) + ".tlog",
                "--set", "mavlink.truth=true", "--set", "mavlink.hil=true", "--set", TURN)
    assert p.returncode == 0, p.stderr
    files = {n: _csv(out / f"{n}.csv") for n in ("nav", "truth", "imu", "gnss")}
    return _decode(out / "run.tlog"), files


def _rows(msgs, table):
    """The table's rows at the messages' epochs (one row per IMU epoch from t = 0)."""
    k = np.array([int(round(t * 1e-6 * IMU_HZ)) for t, _ in msgs])
    rows = table[k]
    assert np.allclose(rows[:, 0] * 1e6, [t for t, _ in msgs], atol=1.0)
    return rows


def test_every_message_time_is_the_step_time_rounded(run):
    msgs, _ = run
    n = 0
    for (_, typ), ms in msgs.items():
        for t_us, m in ms:
            if hasattr(m, "time_boot_ms"):
                assert m.time_boot_ms == (t_us + 500) // 1000, (typ, t_us, m.time_boot_ms)
                n += 1
            if hasattr(m, "time_usec") and typ not in ("HOME_POSITION",):
                assert m.time_usec == t_us, typ
    assert n > 5000


@pytest.mark.parametrize("sysid,table", [(1, "nav"), (2, "truth")])
def test_attitude_is_wrapped_and_equals_the_csv(run, sysid, table):
    msgs, f = run
    att = msgs[(sysid, "ATTITUDE")]
    assert len(att) == 60 * 50
    rows = _rows(att, f[table])
    roll = np.array([m.roll for _, m in att])
    pitch = np.array([m.pitch for _, m in att])
    yaw = np.array([m.yaw for _, m in att])
    assert (np.abs(roll) <= math.pi).all() and (np.abs(pitch) <= math.pi / 2).all() and (np.abs(yaw) <= math.pi).all()
    assert (yaw < -3.0).any() and (yaw > 3.0).any()                # the flight does cross south
    for got, col in ((roll, 7), (pitch, 8), (yaw, 9)):
        d = _wrapped_deg(np.degrees(got) - rows[:, col])
        assert np.abs(d).max() < 1e-4, (sysid, col, np.abs(d).max())
    imu_rows = _rows(att, f["imu"])
    np.testing.assert_allclose([m.yawspeed for _, m in att], imu_rows[:, 3], atol=1e-6)
    q = msgs[(sysid, "ATTITUDE_QUATERNION")]
    for t_us, m in q:
        assert m.q1 ** 2 + m.q2 ** 2 + m.q3 ** 2 + m.q4 ** 2 == pytest.approx(1.0, abs=1e-6)
    # the quaternion's yaw is the Euler yaw
    yq = [math.atan2(2 * (m.q1 * m.q4 + m.q2 * m.q3), 1 - 2 * (m.q3 ** 2 + m.q4 ** 2)) for _, m in q]
    d = _wrapped_deg(np.degrees(yq) - _rows(q, f[table])[:, 9])
    assert np.abs(d).max() < 1e-3


def _msl(r):
    """MSL height of a (t_s, lat_deg, lon_deg, alt_m, ...) row: the ellipsoidal height minus EGM96's N."""
    from harness import geoid
    return r[3] - geoid.height_m(math.radians(r[1]), math.radians(r[2]))


def test_msl_is_the_ellipsoidal_height_minus_the_egm96_geoid_height(run):
    """GPS_RAW_INT alt - alt_ellipsoid = -N; EGM96 gives N = -31.5 m at the default site (45.5 N,
    73.6 W; a sign error or the ellipsoid for sea level is 31.5 or 63 m off). The grid comes from Debian's proj-data, which make
    installs: without it this fails, saying so, rather than skipping."""
    from harness import geoid
    assert geoid.available(), geoid.INSTALL_HINT
    assert geoid.height_m(math.radians(45.5), math.radians(-73.6)) == pytest.approx(-31.5, abs=0.1)
    msgs, f = run
    for sysid in (1, 2):
        for _, m in msgs[(sysid, "GPS_RAW_INT")]:
            assert (m.alt - m.alt_ellipsoid) / 1000 == pytest.approx(31.5, abs=0.1)


def test_without_the_grid_msl_is_the_ellipsoid_with_a_warning_naming_the_package():
    code = ("import harness.geoid as g; g.SYSTEM_DIRS = (); print(g.missing()); print(g.msl_m(0.8, -1.2, 100.0))")
    env = {k: v for k, v in os.environ.items() if k not in ("PROJ_DATA", "PROJ_LIB")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    hint, h = out.splitlines()
    assert "apt-get install proj-data" in hint and float(h) == 100.0


@pytest.mark.parametrize("sysid,table", [(1, "nav"), (2, "truth")])
def test_position_heading_and_altitudes(run, sysid, table):
    msgs, f = run
    gpi = msgs[(sysid, "GLOBAL_POSITION_INT")]
    assert len(gpi) == 600
    rows = _rows(gpi, f[table])
    home = msgs[(sysid, "HOME_POSITION")][0][1]
    first = _rows(msgs[(sysid, "HOME_POSITION")][:1], f[table])[0]
    assert (home.latitude, home.longitude) == (round(first[1] * 1e7), round(first[2] * 1e7))
    assert home.altitude == round(_msl(first) * 1000) and (home.x, home.y, home.z) == (0, 0, 0)
    assert home.q[0] == 1.0
    for (t_us, m), r in zip(gpi, rows):
        assert abs(m.lat - r[1] * 1e7) <= 1 and abs(m.lon - r[2] * 1e7) <= 1
        # MSL: EGM96 (harness.geoid); relative to home
        assert abs(m.alt - _msl(r) * 1000) <= 1 and abs(m.relative_alt - (r[3] - first[3]) * 1000) <= 1
        assert abs(m.vx - r[4] * 100) <= 1 and abs(m.vy - r[5] * 100) <= 1 and abs(m.vz - r[6] * 100) <= 1
        # hdg is the vehicle's yaw, 0..359.99 deg, not the course over ground
        assert 0 <= m.hdg < 36000
        assert abs(_wrapped_deg(m.hdg / 100 - r[9])) <= 0.006
    hud = msgs[(sysid, "VFR_HUD")]
    for (t_us, m), r in zip(hud, _rows(hud, f[table])):
        assert 0 <= m.heading < 360 and abs(_wrapped_deg(m.heading - r[9])) <= 0.5
        assert m.alt == pytest.approx(_msl(r), abs=1e-3) and m.climb == pytest.approx(-r[6], abs=1e-4)
        assert m.groundspeed == pytest.approx(math.hypot(r[4], r[5]), abs=1e-4)
    lpn = msgs[(sysid, "LOCAL_POSITION_NED")]
    for (t_us, m), r in zip(lpn, _rows(lpn, f[table])):
        assert m.z == pytest.approx(first[3] - r[3], abs=1e-3) and m.vx == pytest.approx(r[4], abs=1e-4)
    last = lpn[-1][1]
    assert math.hypot(last.x, last.y) > 1000                    # a minute at 51 m/s, turning


def test_gps_raw_int_and_hil_gps(run):
    msgs, f = run
    g = f["gnss"]
    assert g[0, 0] == 0.0                 # gnss.csv holds the fix the filter started from; the stream starts after it
    g = g[1:]
    for sysid in (1, 2):
        raw = msgs[(sysid, "GPS_RAW_INT")]
        assert [t for t, _ in raw] == [round(t * 1e6) for t in g[:, 0]]
        for (t_us, m), r in zip(raw, g):
            assert m.fix_type == mav.GPS_FIX_TYPE_3D_FIX and abs(m.lat - r[2] * 1e7) <= 1
            assert abs(m.alt_ellipsoid - r[4] * 1000) <= 1 and abs(m.alt - _msl(r[1:]) * 1000) <= 1
            assert abs(m.cog / 100 - math.degrees(math.atan2(r[6], r[5])) % 360) <= 0.006
            assert 0 < m.eph < 1000 and m.h_acc == round(math.sqrt(2 * 1.5 ** 2) * 1000) and m.v_acc == 3000
            assert m.vel_acc == round(math.sqrt(2 * 0.05 ** 2) * 1000)
    hil = msgs[(1, "HIL_GPS")]
    assert (2, "HIL_GPS") not in msgs and len(hil) == len(g)
    for (t_us, m), r in zip(hil, g):
        # hil_profile px4 (default): eph/epv are the accuracies in cm, as PX4's bridge reads them
        assert (m.eph, m.epv) == (round(math.sqrt(2 * 1.5 ** 2) * 100), 300)
        assert abs(m.vn - r[5] * 100) <= 1 and abs(m.alt - _msl(r[1:]) * 1000) <= 1


def test_hil_gps_spec_profile_gives_the_dops(tmp_path):
    p = harness("run", "--duration", "5", "--no-plots", "--quiet", "--out", str(tmp_path / "o"), "--tlog",
                str(tmp_path / "x.tlog"), "--set", "mavlink.hil=true", "--set", "mavlink.hil_profile=spec")
    assert p.returncode == 0, p.stderr
    msgs = _decode(tmp_path / "x.tlog")
    hil, raw = msgs[(1, "HIL_GPS")], msgs[(1, "GPS_RAW_INT")]
    assert [(m.eph, m.epv) for _, m in hil] == [(m.eph, m.epv) for _, m in raw]      # HDOP, VDOP x 100
    assert all(50 <= m.eph <= 500 for _, m in hil)


def test_hil_sensor_magnetometer_is_the_world_magnetic_model(run):
    msgs, f = run
    hs = msgs[(1, "HIL_SENSOR")]
    assert len(hs) == 60 * IMU_HZ
    rows = _rows(hs, f["truth"])
    model = EarthField(hm.EPOCH_YEAR)
    imu_rows = _rows(hs, f["imu"])
    for (t_us, m), r, w in list(zip(hs, rows, imu_rows))[::250]:
        roll, pitch, yaw = np.radians(r[7:10])
        C = np.array(hm._dcm(roll, pitch, yaw))
        ned = C @ np.array([m.xmag, m.ymag, m.zmag])          # back to north, east, down
        ref = model.at(math.radians(r[1]), math.radians(r[2]), r[3])
        np.testing.assert_allclose(ned, ref, atol=2e-4)       # gauss; the field is held for a second
        assert m.abs_pressure == pytest.approx(1013.25 * (1 - 2.25577e-5 * r[3]) ** 5.25588, rel=1e-6)
        assert (m.xacc, m.zgyro) == pytest.approx((w[4], w[3]), abs=1e-6)
    # the declination at the default site (WMM2025 at 2026.0): about -13.6 deg, as the issue measured
    dec = math.degrees(math.atan2(ned[1], ned[0]))
    assert dec == pytest.approx(-13.6, abs=0.3)
    assert math.degrees(math.atan2(ref[1], ref[0])) == pytest.approx(dec, abs=0.05)


def test_heartbeat_status_version_and_system_time(run):
    msgs, _ = run
    for sysid in (1, 2):
        hb = msgs[(sysid, "HEARTBEAT")]
        assert len(hb) == 60 and all(m.type == mav.MAV_TYPE_FIXED_WING and m.mavlink_version == 3 for _, m in hb)
        st = msgs[(sysid, "SYSTEM_TIME")]
        assert all(m.time_unix_usec - hm.EPOCH_UNIX_US == t for t, m in st)
    assert hm.version_word("0.1.0") == (0 << 24 | 1 << 16 | 0 << 8 | mav.FIRMWARE_VERSION_TYPE_OFFICIAL)
    assert hm.version_word("1.2.3.dev4") & 0xFF == mav.FIRMWARE_VERSION_TYPE_DEV


@pytest.mark.parametrize("sets,key", [
    (["mavlink.hil_profile=spec"], "mavlink.hil_profile"),
    (["mavlink.rates={HIL_SENSOR: 10}"], "mavlink.rates.HIL_SENSOR"),
    (["mavlink.rates={ATTITUDE: 500}"], "mavlink.rates.ATTITUDE"),
    (["mavlink.peers=first", "mavlink.url=udpout:127.0.0.1:14550"], "mavlink.peers"),
])
def test_mavlink_keys_that_cannot_act_are_refused(tmp_path, sets, key):
    f = tmp_path / "s.yaml"
    f.write_text("name: s\n")
    args = [a for s in sets for a in ("--set", s)]
    p = harness("run", str(f), *args, "--out", str(tmp_path / "o"), "--quiet")
    assert_one_line_error(p, f"--set {sets[0].split('=')[0]}", key, "")      # the words name the user's --set
    assert not (tmp_path / "o").exists()


def test_first_peer_with_a_sending_url_on_the_command_line_is_refused(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("name: s\nmavlink: {url: 'udpin:127.0.0.1:14999', peers: first}\n")
    p = harness("run", str(f), "--mavlink", "udpout:127.0.0.1:14998", "--out", str(tmp_path / "o"), "--quiet")
    assert_one_line_error(p, f, "mavlink.peers", "udpout:127.0.0.1:14998")
    assert not (tmp_path / "o").exists()


def test_imu_estimator_and_status_messages(run):
    msgs, f = run
    for sysid in (1, 2):
        hi = msgs[(sysid, "HIGHRES_IMU")]
        assert len(hi) == 60 * 50
        for (t_us, m), w, r in list(zip(hi, _rows(hi, f["imu"]), _rows(hi, f["truth"])))[::50]:
            assert (m.xacc, m.yacc, m.zacc) == pytest.approx(tuple(w[4:7]), abs=1e-6)
            assert (m.xgyro, m.ygyro, m.zgyro) == pytest.approx(tuple(w[1:4]), abs=1e-7)
            assert m.abs_pressure == pytest.approx(1013.25 * (1 - 2.25577e-5 * r[3]) ** 5.25588, rel=1e-6)
            assert m.pressure_alt == pytest.approx(r[3], abs=1e-3)
            assert m.temperature == pytest.approx(15.0 - 0.0065 * r[3], abs=1e-4)
            # acc, gyro, pressure, altitude, temperature updated; no magnetometer in HIGHRES_IMU
            assert m.fields_updated == 0b1101000111111 and (m.xmag, m.ymag, m.zmag) == (0, 0, 0)
        ss = msgs[(sysid, "SYS_STATUS")]
        want = mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_GPS
        assert len(ss) == 60 and all(m.onboard_control_sensors_present == want for _, m in ss)
        assert all(m.battery_remaining == -1 and m.current_battery == -1 for _, m in ss)
    # the filter's sigmas: system 1 only
    assert (2, "ESTIMATOR_STATUS") not in msgs and (2, "DEBUG_VECT") not in msgs
    es = msgs[(1, "ESTIMATOR_STATUS")]
    for (t_us, m), r in zip(es, _rows(es, f["nav"])):
        assert m.pos_horiz_accuracy == pytest.approx(math.hypot(r[10], r[11]), rel=1e-3, abs=1e-4)
        assert m.pos_vert_accuracy == pytest.approx(r[12], rel=1e-3, abs=1e-4)
    dv = msgs[(1, "DEBUG_VECT")]
    vel = [(t, m) for t, m in dv if m.name == "SIG_VEL"]
    att = [(t, m) for t, m in dv if m.name == "SIG_ATT"]
    assert len(vel) == len(att) == 120
    for (t_us, m), r in zip(vel, _rows(vel, f["nav"])):
        assert (m.x, m.y, m.z) == pytest.approx(tuple(r[13:16]), rel=1e-3, abs=1e-5)
    for (t_us, m), r in zip(att, _rows(att, f["nav"])):
        assert (m.x, m.y, m.z) == pytest.approx(tuple(r[16:19]), rel=1e-3, abs=1e-5)     # deg


def test_local_position_is_north_east_down_from_home(run):
    msgs, f = run
    import pymap3d
    for sysid, table in ((1, "nav"), (2, "truth")):
        home = _rows(msgs[(sysid, "HOME_POSITION")][:1], f[table])[0]
        lpn = msgs[(sysid, "LOCAL_POSITION_NED")]
        rows = _rows(lpn, f[table])
        n, e, d = pymap3d.geodetic2ned(rows[:, 1], rows[:, 2], rows[:, 3], home[1], home[2], home[3])
        x = np.array([m.x for _, m in lpn])
        y = np.array([m.y for _, m in lpn])
        # a flat-earth NED over a few km: within 0.1 % of the distance (and a metre) of the exact one
        dist = np.hypot(n, e)
        assert (np.hypot(x - n, y - e) <= 1.0 + 1e-3 * dist).all()


def test_every_message_type_in_the_tlog_is_checked(run):
    msgs, _ = run
    checked = {"ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "VFR_HUD", "LOCAL_POSITION_NED",
               "HOME_POSITION", "GPS_RAW_INT", "HIL_GPS", "HIL_SENSOR", "HEARTBEAT", "SYSTEM_TIME", "HIGHRES_IMU",
               "SYS_STATUS", "ESTIMATOR_STATUS", "DEBUG_VECT"}
    assert {typ for _, typ in msgs} == checked
