"""Autopilot logs in: PX4 ULog, ArduPilot DataFlash, MAVLink tlogs and the UMN flight-data file
as sources (harness/flightlog), field by field against the libraries' own decoding; recorded
aiding; the autopilot's own estimate beside ours; the time offset and mounting estimated from
the data (harness/calibration.py); harness convert."""
import json
import math

import numpy as np
import pytest

from harness import calibration, flightlog, logs
from harness.layout import AUTOPILOT_NAV_COLS, AirRow, BaroRow, Fix, MagRow, Nav9
from conftest import ROOT, SHARED, assert_one_line_error, harness

DATA = SHARED / "data"
ULOG_SITL = DATA / "px4_ulog/sample_px4_events.ulg"
ULOG_REAL = DATA / "px4_ulog/sample_log_small.ulg"
DATAFLASH = DATA / "ardupilot_dataflash/log171.bin"
THOR = DATA / "umn_thor/thor_flight75_WaypointTracker_150squareWaypointNew_2012_10_10.mat"
DRIVE = ROOT / "scenarios/data/drive-0708.yaml"
SHIPPED_LOGS = ("umn-thor", "px4-sitl", "px4-cubeorange", "ardupilot-copter")


def _pyulog(path):
    from pyulog import ULog
    u = ULog(str(path))
    return {(d.name, d.multi_id): d.data for d in u.data_list}


# ---------------------------------------------------------------- the readers, field by field
@pytest.mark.parametrize("path", [ULOG_SITL, ULOG_REAL], ids=["sitl", "cubeorange"])
def test_the_ulog_reader_gives_pyulogs_fields_in_si_and_the_px4_conventions(path):
    log = flightlog.read(path, "ulog")
    d = _pyulog(path)
    # IMU instance 0: sensor_combined as it is (body axes, rad/s and m/s^2), microseconds to seconds
    sc = d[("sensor_combined", 0)]
    imu = log.imu[0]
    assert imu.sampling == "mean" and imu.source == "sensor_combined"
    np.testing.assert_array_equal(imu.t, sc["timestamp"] * 1e-6)
    for i in range(3):
        np.testing.assert_array_equal(imu.w[:, i], sc[f"gyro_rad[{i}]"].astype(float))
        np.testing.assert_array_equal(imu.f[:, i], sc[f"accelerometer_m_s2[{i}]"].astype(float))
    # at rest the accelerometers read minus gravity along the body's down axis
    assert np.median(imu.f[:200, 2]) == pytest.approx(-9.8, abs=0.2)
    # GNSS: fix_type >= 3 valid; degrees (old logs: 1e-7 deg integers) to radians; eph, epv, s_variance
    g = d[("vehicle_gps_position", 0)]
    fx = log.gnss[0]
    lat = g["latitude_deg"] if "latitude_deg" in g else g["lat"] * 1e-7
    valid = g["fix_type"] >= 3
    np.testing.assert_allclose(np.degrees(fx[:, Fix.LAT]), lat, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fx[:, Fix.VALID] > 0.5, valid & (g["vel_ned_valid"] > 0))
    np.testing.assert_allclose(fx[:, Fix.VD], g["vel_d_m_s"], rtol=1e-6)
    np.testing.assert_allclose(fx[:, Fix.R_PN], g["eph"].astype(float) ** 2, rtol=1e-6)
    np.testing.assert_allclose(fx[:, Fix.R_VE], g["s_variance_m_s"].astype(float) ** 2, rtol=1e-6)
    ell = g["altitude_ellipsoid_m"] if "altitude_ellipsoid_m" in g else g["alt_ellipsoid"] * 1e-3
    np.testing.assert_allclose(fx[valid, Fix.H], ell[valid], atol=1e-3)
    # the selected barometer (Pa) and the calibrated body-axis magnetometer (gauss)
    ad = d[("vehicle_air_data", 0)]
    np.testing.assert_allclose(log.baro[0][:, BaroRow.PRESSURE], ad["baro_pressure_pa"], rtol=1e-6)
    vm = d[("vehicle_magnetometer", 0)]
    np.testing.assert_allclose(log.mag[0][:, MagRow.MX], vm["magnetometer_ga[0]"], rtol=1e-6)
    assert 0.2 < np.median(np.linalg.norm(log.mag[0][:, MagRow.MX:MagRow.MZ + 1], axis=1)) < 0.7
    # EKF2's attitude: the quaternion (w, x, y, z, body to NED) as roll, pitch, yaw
    from scipy.spatial.transform import Rotation
    va = d[("vehicle_attitude", 0)]
    q = np.stack([va[f"q[{i}]"] for i in range(4)], 1)
    ypr = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX")
    t_att = va["timestamp"] * 1e-6 if "timestamp_sample" not in va else np.where(
        va["timestamp_sample"] > 0, va["timestamp_sample"], va["timestamp"]) * 1e-6
    j = np.searchsorted(t_att, log.nav[:, 0])
    exact = (j < len(t_att)) & (np.abs(t_att[np.minimum(j, len(t_att) - 1)] - log.nav[:, 0]) < 1e-9)
    if exact.any():
        jj = j[exact]
        np.testing.assert_allclose(log.nav[exact, 1 + Nav9.ROLL], ypr[jj, 2], atol=1e-6)
        np.testing.assert_allclose(log.nav[exact, 1 + Nav9.YAW], ypr[jj, 0], atol=1e-6)


def test_old_px4_logs_give_sensor_baro_in_hpa_and_the_reader_says_so():
    log = flightlog.read(ULOG_REAL, "ulog")
    d = _pyulog(ULOG_REAL)
    raw = d[("sensor_baro", 0)]["pressure"].astype(float)
    assert np.median(raw) < 2000                                  # hPa as logged
    np.testing.assert_allclose(log.baro[1][:, BaroRow.PRESSURE], raw * 100.0, rtol=1e-6)
    assert any("hPa" in n for n in log.notes_for([("baro", 1)]))
    assert not any("hPa" in n for n in log.notes_for([("baro", 0)]))   # the selected one is in Pa
    # its EKF2 never had a global position: attitude alone, positions NaN
    assert np.isnan(log.nav[:, 1 + Nav9.LAT]).all() and np.isfinite(log.nav[:, 1 + Nav9.YAW]).all()


def _dataflash(path, name):
    from pymavlink import DFReader
    r = DFReader.DFReader_binary(str(path), zero_time_base=False)
    out = []
    while True:
        m = r.recv_match(type=name)
        if m is None:
            return out
        out.append(m.to_dict())


def test_the_dataflash_reader_gives_dfreaders_fields_with_ardupilots_units_and_signs():
    log = flightlog.read(DATAFLASH, "dataflash")
    imu = _dataflash(DATAFLASH, "IMU2")
    s = log.imu[1]                                          # IMU2 is instance 1
    assert s.sampling == "instant"
    np.testing.assert_allclose(s.t, [m["TimeMS"] * 1e-3 for m in imu])
    np.testing.assert_allclose(s.w[:, 1], [m["GyrY"] for m in imu], rtol=1e-12)
    np.testing.assert_allclose(s.f[:, 2], [m["AccZ"] for m in imu], rtol=1e-12)
    gps = _dataflash(DATAFLASH, "GPS")
    g = log.gnss[0]
    np.testing.assert_allclose(g[:, Fix.T], [m["T"] * 1e-3 for m in gps])        # boot ms (TimeMS: GPS ms)
    np.testing.assert_allclose(np.degrees(g[:, Fix.LAT]), [m["Lat"] for m in gps], atol=1e-9)
    np.testing.assert_array_equal(g[:, Fix.VALID] > 0.5, [m["Status"] >= 3 for m in gps])
    speed = np.array([m["Spd"] for m in gps])
    np.testing.assert_allclose(np.hypot(g[:, Fix.VN], g[:, Fix.VE]), speed, rtol=1e-9, atol=1e-9)
    # VZ is down positive: the heights fall where it is positive (the climb integrates to the height change)
    v = g[g[:, Fix.VALID] > 0.5]
    dh = np.diff(v[:, Fix.H])
    vd_mean = 0.5 * (v[1:, Fix.VD] + v[:-1, Fix.VD]) * np.diff(v[:, Fix.T])
    assert np.corrcoef(dh, -vd_mean)[0, 1] > 0.8
    baro = _dataflash(DATAFLASH, "BARO")
    np.testing.assert_allclose(log.baro[0][:, BaroRow.PRESSURE], [m["Press"] for m in baro], rtol=1e-9)
    mag = _dataflash(DATAFLASH, "MAG")
    np.testing.assert_allclose(log.mag[0][:, MagRow.MX], np.array([m["MagX"] for m in mag]) * 1e-3)  # mG to G
    ekf = _dataflash(DATAFLASH, "EKF1")
    np.testing.assert_allclose(np.degrees(log.nav[:, 1 + Nav9.PITCH]), [m["Pitch"] for m in ekf], atol=1e-9)
    assert log.nav_name == "ArduPilot EKF" and any("ORGN" in n for n in log.notes)
    # the EKF's positions sit on the GPS track (its origin taken from it): within a few metres
    from harness.outputs.autopilot import at_times, errors
    gv = g[(g[:, Fix.VALID] > 0.5) & (g[:, Fix.T] > log.nav[0, 0]) & (g[:, Fix.T] < 230.0)]
    theirs = at_times(gv[:, Fix.T], log.nav[:, 0], log.nav[:, 1:])
    d = errors(theirs, np.column_stack([gv[:, Fix.LAT:Fix.VD + 1], np.zeros((len(gv), 3))]))
    ok = np.isfinite(d[:, 0])
    assert np.percentile(np.hypot(d[ok, 0], d[ok, 1]), 95) < 5.0


def test_the_umn_reader_takes_fixes_where_the_time_of_week_changes_and_pressures_in_kpa():
    import scipy.io
    fd = scipy.io.loadmat(str(THOR), squeeze_me=True, struct_as_record=False)["flight_data"]
    log = flightlog.read(THOR, "umn_mat")
    tow = np.asarray(fd.GPS_TOW, float)
    new = np.flatnonzero((np.diff(tow, prepend=tow[0] - 1) != 0) & (tow > 0))
    g = log.gnss[0]
    assert len(g) == len(new) == 674
    np.testing.assert_allclose(g[:, Fix.T], np.asarray(fd.time)[new])
    np.testing.assert_allclose(np.degrees(g[:, Fix.LON]), np.asarray(fd.lon)[new])
    assert log.baro[0][:, BaroRow.PRESSURE].mean() == pytest.approx(97.9e3, rel=0.01)       # kPa to Pa
    assert log.air[0][:, AirRow.TAS].max() > log.air[0][:, AirRow.IAS].max()     # thinner air: TAS > IAS
    assert log.year == pytest.approx(2012.77, abs=0.01)
    # the onboard filter's valid rows: a latitude near 45.3 N
    assert np.degrees(np.median(log.nav[:, 1 + Nav9.LAT])) == pytest.approx(45.33, abs=0.01)


def test_a_tlog_round_trip_gives_the_runs_sensors_back_and_the_same_navigation(tmp_path):
    # GIVEN a simulated run streamed into a tlog (commercial MEMS, baro), then read back as a recorded log
    a = harness("run", "scenarios/aiding.yaml", "--duration", "120", "--out", str(tmp_path / "sim"), "--tlog",
                str(tmp_path / "sim.tlog"), "--no-plots", "--quiet")
    assert a.returncode == 0, a.stderr
    log = flightlog.read(tmp_path / "sim.tlog", "tlog")
    imu = np.loadtxt(tmp_path / "sim/imu.csv", delimiter=",", skiprows=1)
    j = np.searchsorted(imu[:, 0], log.imu[0].t - 1e-9)
    np.testing.assert_allclose(log.imu[0].w, imu[j, 1:4], atol=1e-6)          # HIGHRES_IMU's float32
    np.testing.assert_allclose(log.imu[0].f, imu[j, 4:7], atol=1e-5)
    fx = np.genfromtxt(tmp_path / "sim/gnss.csv", delimiter=",", skip_header=1)
    g = log.gnss[0]
    k = np.searchsorted(fx[:, 0], g[:, Fix.T] - 1e-6)
    np.testing.assert_allclose(np.degrees(g[:, Fix.LAT]), fx[k, 2], atol=2e-7)    # 1e-7 deg integers
    np.testing.assert_allclose(g[:, Fix.H], fx[k, 4], atol=2e-3)                # alt_ellipsoid mm
    sc = tmp_path / "tlog.yaml"
    sc.write_text(f"name: tlog\nduration_s: 200\ntruth: {{source: recorded, file: {tmp_path / 'sim/truth.csv'}}}\n"
                  f"imu: {{file: {tmp_path / 'sim.tlog'}, format: tlog, grade: commercial_mems}}\n"
                  "baro: {enabled: true}\nfilter: {model: psi15, init: truth, aiding: [baro]}\n")
    b = harness("run", str(sc), "--out", str(tmp_path / "rec"), "--no-plots", "--quiet")
    assert b.returncode == 0, b.stderr
    sim = json.loads((tmp_path / "sim/summary.json").read_text())
    rec = json.loads((tmp_path / "rec/summary.json").read_text())
    # THEN the filter on the tlog's 50 Hz telemetry navigates as the run did on its 100 Hz IMU
    assert rec["errors"]["pos_rms_m"]["horiz"] == pytest.approx(sim["errors"]["pos_rms_m"]["horiz"], rel=0.3)
    assert 0.3 < rec["aiding"]["baro"]["nis_mean"] < 3.0 and rec["aiding"]["baro"]["updates"] > 2000
    assert 2.0 < rec["consistency"]["nees_mean"] < 20.0
    # AND the tlog's own estimate (system 1's GLOBAL_POSITION_INT: the run's) is ours to within a metre
    ap = rec["autopilot"]["ours_minus_theirs"]
    assert ap["epochs"] > 1000 and ap["horiz_rms_m"] < 1.0


# ---------------------------------------------------------------- what the data tell
def _drive_streams():
    from harness import timescales
    from harness.specs import GnssLogSpec
    t, w, a = logs._read_rtklibexplorer(DATA / "rtklibexplorer/drive_0708/imu_1934.csv")
    gl = GnssLogSpec(file=DATA / "rtklibexplorer/drive_0708/gnss_1934_sf.pos",
                     quality_scale={"fixed": 1.0, "float": 3.0, "single": 10.0}, min_sigma=0.02,
                     min_vel_sigma=0.02, pos_sigma=np.ones(3), vel_sigma=np.ones(3), outages=())
    fx = logs.read_gnss(gl)
    fx[:, Fix.T] = timescales.convert(fx[:, Fix.T], "gps_1980", "gps_1980", t[0])
    return t, w, a, logs.retime_velocity(fx, logs.velocity_lag(fx))


def test_the_car_drives_time_offset_is_found_and_a_shifted_log_within_5_ms():
    t, w, a, fx = _drive_streams()
    off, info = calibration.time_offset(t, w, a, fx)
    # the offset the scenario holds (0.195 s: found by hand, then held by the filter's consistency)
    assert off == pytest.approx(0.195, abs=0.005) and info["signal"] == "turn"
    assert info["fit_residual"] < 0.5 * info["residual_at_zero"]
    shifted, _ = calibration.time_offset(t + 0.3, w, a, fx)
    assert shifted == pytest.approx(off - 0.3, abs=0.005)


def test_a_known_offset_is_found_from_the_load_factor_and_from_the_turns():
    # GIVEN a synthetic vehicle whose IMU stamps are 0.123 s late, turning and changing speed
    dt = 0.01
    t = np.arange(0, 120, dt)
    v = np.where(t < 10, 0.0, np.minimum((t - 10) * 1.5, 15.0))
    rate = np.where(t > 25, 0.2 * np.sin(0.15 * t), 0.0)
    chi = np.where(t > 25, -(0.2 / 0.15) * (np.cos(0.15 * t) - math.cos(0.15 * 25)), 0.0)
    f = np.column_stack([np.gradient(v, dt), v * rate, np.full(t.size, -9.80665)])
    w = np.column_stack([0 * t, 0 * t, rate])
    ts = t[::25]
    fx = np.zeros((ts.size, Fix.N))
    fx[:, Fix.T], fx[:, Fix.VALID] = ts, 1.0
    fx[:, Fix.VN], fx[:, Fix.VE] = v[::25] * np.cos(chi[::25]), v[::25] * np.sin(chi[::25])
    off, info = calibration.time_offset(t + 0.123, w, f, fx)
    assert off == pytest.approx(-0.123, abs=0.005)
    # AND from the specific force's magnitude alone (a climb and pull-ups: the load factor varies)
    f2 = f.copy()
    f2[:, 2] = -9.80665 * (1 + 0.3 * np.sin(0.5 * t) * (t > 20))
    fx2 = fx.copy()
    fx2[:, Fix.VD] = -np.interp(ts, t, np.concatenate([[0.0], np.cumsum(9.80665 * 0.3 * np.sin(0.5 * t[1:]) *
                                                                          (t[1:] > 20)) * dt]))
    o2 = calibration.offset_curve(t + 0.2, 0 * w, f2, fx2, "force")
    assert o2 is not None and o2[0][np.argmin(o2[1])] == pytest.approx(-0.2, abs=0.01)


def test_the_mounting_is_found_from_rest_and_the_track():
    from harness.build import mounting
    from harness.ins.mechanization import dcm_from_euler
    dt = 0.01
    t = np.arange(0, 120, dt)
    v = np.where(t < 10, 0.0, np.minimum((t - 10) * 1.5, 15.0) + 2 * np.sin(0.3 * t) * (t > 20))
    rate = np.where(t > 25, 0.2 * np.sin(0.15 * t), 0.0)
    chi = np.cumsum(rate) * dt
    fb = np.column_stack([np.gradient(v, dt), v * rate, np.full(t.size, -9.81)])
    wb = np.column_stack([0 * t, 0 * t, rate])
    M = dcm_from_euler(*np.radians([3.0, -5.0, 30.0]))          # IMU -> body
    fx = np.zeros((t[::25].size, Fix.N))
    fx[:, Fix.T], fx[:, Fix.VALID] = t[::25], 1.0
    fx[:, Fix.VN], fx[:, Fix.VE] = v[::25] * np.cos(chi[::25]), v[::25] * np.sin(chi[::25])
    rpy, _ = calibration.mounting(t, wb @ M, fb @ M, fx)
    np.testing.assert_allclose(mounting([rpy]), M, atol=1e-4)
    # the car drive (its clock offset applied): the published yaw to 0.5 deg, roll and pitch to 2 deg (it
    # stands on a cross slope of about 1.7 deg, which levelling at rest takes as the IMU's roll)
    tt, w, a, gfx = _drive_streams()
    rpy, _ = calibration.mounting(tt + 0.195, w, a, gfx)
    pub = mounting([[180, 0, 180], [0, -6.79, 5.35]])
    from harness.ins.mechanization import euler_321
    d = np.degrees(euler_321(mounting([rpy]) @ pub.T))
    assert abs(d[0]) < 2.0 and abs(d[1]) < 2.0 and abs(d[2]) < 0.5, d


@pytest.mark.slow
def test_the_drive_with_auto_offset_and_mounting_navigates_as_with_the_published_ones(tmp_path):
    a = harness("run", str(DRIVE), "--out", str(tmp_path / "pub"), "--no-plots", "--quiet")
    b = harness("run", str(DRIVE), "--out", str(tmp_path / "auto"), "--no-plots", "--quiet",
                "--set", "imu.time_offset_s=auto", "--set", "imu.mounting_rpy_deg=auto")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    pub = json.loads((tmp_path / "pub/summary.json").read_text())
    auto = json.loads((tmp_path / "auto/summary.json").read_text())
    est = auto["recorded"]["estimated"]
    assert est["time_offset"]["offset_s"] == pytest.approx(0.195, abs=0.005)
    assert auto["errors"]["pos_rms_m"]["horiz"] == pytest.approx(pub["errors"]["pos_rms_m"]["horiz"], rel=0.05)


# ---------------------------------------------------------------- runs on the shipped logs
@pytest.mark.parametrize("name", SHIPPED_LOGS)
def test_each_shipped_log_runs_with_the_autopilots_estimate_beside_ours(name, tmp_path):
    out = tmp_path / name
    p = harness("run", f"scenarios/data/{name}.yaml", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    ap = s["autopilot"]
    header = (out / "autopilot_nav.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == AUTOPILOT_NAV_COLS
    assert ap["epochs"] > 100 and ap["ours_minus_theirs"]["att_epochs"] > 100
    assert (out / "plots" / "autopilot.png").is_file()
    diff = ap["ours_minus_theirs"]
    if name == "px4-sitl":
        # standing, heading from the magnetometer: EKF2 and ours agree to a fraction of a degree
        assert diff["yaw_rms_deg"] < 1.0 and diff["roll_rms_deg"] < 0.3 and s["recorded"]["init"].endswith(
            "magnetic heading)")
    if name == "umn-thor":
        # graded at the GPS fixes, both filters; ours within 2 m of the GPS outside the outage (RMS over
        # the run, the outage's drift included, is what the README gives)
        assert ap["vs_reference"]["ours"]["epochs"] > 400
        assert diff["roll_rms_deg"] < 4.0 and diff["pitch_rms_deg"] < 2.0
        assert s["recorded"]["estimated"]["time_offset"]["offset_s"] == pytest.approx(0.089, abs=0.01)
        assert set(s["aiding"]) >= {"baro", "airspeed"} and s["aiding"]["baro"]["updates"] > 1000


@pytest.mark.slow
def test_harness_convert_writes_the_documented_csvs_that_the_csv_readers_read_back(tmp_path):
    out = tmp_path / "conv"
    p = harness("convert", str(DATAFLASH), "--out", str(out))
    assert p.returncode == 0, p.stderr
    info = json.loads((out / "convert.json").read_text())
    assert {"imu.csv", "imu_1.csv", "gnss.csv", "baro.csv", "mag.csv", "autopilot_nav.csv"} <= set(info["files"])
    log = flightlog.read(DATAFLASH, "dataflash")
    from harness.specs import GnssLogSpec, ImuLogSpec
    t, w, a = logs.read_imu(ImuLogSpec(file=out / "imu.csv", format="imu_csv", sampling="mean", columns=None))
    grid, wm, am, *_ = logs.to_uniform(log.imu[0].t, log.imu[0].w, log.imu[0].f, "instant")
    np.testing.assert_allclose(t, grid[1:], atol=1e-4)
    np.testing.assert_allclose(w, wm, atol=1e-9)
    g = logs.read_gnss(GnssLogSpec(file=out / "gnss.csv", quality_scale={}, min_sigma=0.02, min_vel_sigma=0.02,
                                   pos_sigma=np.ones(3), vel_sigma=np.ones(3), outages=()))
    v = log.gnss[0][log.gnss[0][:, Fix.VALID] > 0.5]
    np.testing.assert_allclose(g[:, Fix.LAT], v[:, Fix.LAT], atol=1e-10)
    # a second convert into the same folder replaces it; a folder of other things is refused
    assert harness("convert", str(DATAFLASH), "--out", str(out)).returncode == 0
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    q = harness("convert", str(DATAFLASH), "--out", str(tmp_path / "mine"))
    assert q.returncode == 2 and (tmp_path / "mine" / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("sets, key, allowed", [
    (["truth.source=recorded", f"imu.file={DATA / 'rtklibexplorer/drive_0708/imu_1934.csv'}",
      "imu.format=rtklibexplorer", "gnss.enabled=false", "filter.init=truth", "baro.enabled=true"],
     "baro.enabled", "allowed: false"),
    (["imu.instance=1"], "imu.instance", "instance"),
    (["imu.mounting_rpy_deg=auto"], "imu.mounting_rpy_deg", "recorded"),
    ([f"imu.file={ULOG_SITL}", "imu.instance=7"], "imu.instance", "it has 0, 1"),
])
def test_log_keys_refused_where_they_cannot_act(sets, key, allowed):
    base = [] if any(s.startswith("imu.file=") and "ulg" in s for s in sets) is False else [
        "truth.source=recorded", "imu.format=ulog", "filter.init=align", "mag.enabled=true"]
    args = ["run", "--out", "/tmp/never"]
    for s in base + sets:
        args += ["--set", s]
    p = harness(*args)
    assert_one_line_error(p, "--set", key, allowed)


def test_sigmas_for_a_log_whose_fixes_carry_their_own_are_refused(tmp_path):
    """Checked once the log is read (in the child reading ahead, or in process): named by the --set."""
    for env in ({}, {"HARNESS_READ_AHEAD": "0"}):
        p = harness("run", "scenarios/data/px4-sitl.yaml", "--set", "gnss.pos_sigma_m=[1, 1, 2]", "--out",
                    str(tmp_path / "x"), env=env)
        assert_one_line_error(p, "--set", "gnss.pos_sigma_m", "own accuracies")
        assert not (tmp_path / "x").exists()


def test_recorded_simulated_only_terms_are_refused(tmp_path):
    p = harness("run", "scenarios/data/px4-sitl.yaml", "--set", "baro.lag_s=0.2", "--out", str(tmp_path / "x"))
    assert_one_line_error(p, "px4-sitl.yaml", "baro.lag_s", "recorded")


def test_a_reference_with_its_own_variance_counts_it_in_the_nees():
    from harness.grading import grade
    nav = np.zeros((1, Nav9.N))
    truth = np.zeros((1, Nav9.N))
    truth[0, Nav9.ROLL:] = np.nan
    from harness.ins.earth import radii_vec
    nav[0, Nav9.LAT] = 2.0 / radii_vec(np.zeros(1))[0][0]   # 2 m north
    P9 = np.eye(9)[None] * 1.0
    _, _, nees, dof = grade(nav, truth, P9)
    tv = np.full((1, 6), 3.0)
    _, _, nees_ref, _ = grade(nav, truth, P9, tv)
    assert dof[0] == 6 and nees[0] == pytest.approx(4.0, rel=1e-3) and nees_ref[0] == pytest.approx(1.0, rel=1e-3)


def test_harness_report_shows_the_autopilots_estimate_beside_ours(tmp_path):
    out = tmp_path / "sitl"
    assert harness("run", "scenarios/data/px4-sitl.yaml", "--out", str(out), "--quiet", "--no-plots").returncode == 0
    p = harness("report", str(out), "--out", str(tmp_path / "rep"))
    assert p.returncode == 0, p.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## The autopilot's own estimate beside ours" in md and "| EKF2 |" in md
    assert (tmp_path / "rep" / "figures" / "autopilot_sitl.png").is_file()


@pytest.mark.parametrize("suffix, fmt", [(".ulg", "ulog"), (".bin", "dataflash"), (".mat", "umn_mat"), (".tlog", "tlog")])
def test_a_log_of_junk_is_one_line_and_a_cut_one_still_reads(tmp_path, suffix, fmt):
    # GIVEN random bytes under a log's name
    junk = tmp_path / f"junk{suffix}"
    junk.write_bytes(np.random.default_rng(5).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    for args in (["run", "--set", "truth.source=recorded", "--set", f"imu.file={junk}", "--set", f"imu.format={fmt}",
                  "--set", "filter.init=align", "--out", str(tmp_path / "out"), "--quiet", "--no-plots"],
                 ["convert", str(junk), "--out", str(tmp_path / "conv")]):
        p = harness(*args)
        # THEN one line naming the file, exit 2 (DFReader's own per-byte complaints are not let through)
        lines = p.stderr.strip().splitlines() + p.stdout.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and junk.name in lines[0] and "Traceback" not in p.stderr, lines[:3]
    # AND a log cut short reads what it holds
    src = {"ulog": ULOG_SITL, "dataflash": DATAFLASH, "umn_mat": None, "tlog": None}[fmt]
    if src is not None:
        cut = tmp_path / f"cut{suffix}"
        cut.write_bytes(src.read_bytes()[:300000])
        log = flightlog.read(cut, fmt)
        assert log.imu[0].t.size > 100


def test_a_logs_other_instances_are_flown_by_their_keys(tmp_path):
    # GIVEN the ArduCopter log's third IMU and second barometer chosen by their instance keys
    out = tmp_path / "i2"
    p = harness("run", "scenarios/data/ardupilot-copter.yaml", "--out", str(out), "--quiet", "--no-plots",
                "--duration", "60", "--set", "imu.instance=2", "--set", "baro.instance=1")
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    baro = np.genfromtxt(out / "baro.csv", delimiter=",", skip_header=1)
    log = flightlog.read(DATAFLASH, "dataflash")
    # THEN the barometer read is BAR2's (its pressures, not BARO's), and the run navigates on IMU3
    b2 = log.baro[1][:, BaroRow.PRESSURE]
    assert np.isin(np.round(baro[:, 1], 3), np.round(b2, 3)).mean() > 0.99
    assert not np.allclose(log.baro[0][:, BaroRow.PRESSURE], b2)
    assert s["autopilot"]["ours_minus_theirs"]["horiz_rms_m"] < 5.0
