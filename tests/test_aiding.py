"""Aiding sensors (baro, magnetometer, air data) and the filter's aiding updates: each model
against its physics, each measurement function against its Jacobian, the command on a flight
(files, the wind, MAVLink), and the filter's gains (outage height, heading, wind)."""
import json
import math

import numpy as np
import pytest

from conftest import ROOT, assert_consistent, assert_one_line_error, harness
from harness.filter import measurements as M
from harness.filter.ekf import feedback_all
from harness.filter.states import AidState, Err, Est, Model
from harness.ins import mechanization
from harness.layout import Air, BaroRow, MagRow, Truth
from harness.sensors import aiding, atmosphere
from harness.sensors.magfield import EarthField
from harness.specs import BaroSpec, MagSpec

SCENARIO = ROOT / "scenarios" / "aiding.yaml"


# ---------------------------------------------------------------- the models' physics
def test_standard_atmosphere_against_its_table_and_jsbsim_on_a_non_standard_day():
    # U.S. Standard Atmosphere 1976 at geopotential 0, 11 and 20 km: 101325, 22632.06, 5474.89 Pa
    T, p = atmosphere.temperature_pressure(atmosphere.geometric([0.0, 11000.0, 20000.0]))
    assert np.allclose(p, [101325.0, 22632.06, 5474.89], rtol=5e-6) and np.allclose(T, [288.15, 216.65, 216.65])
    # a standard day: pressure altitude is the height; its inverse is exact
    h = np.array([0.0, 500.0, 3000.0, 15000.0, 25000.0])
    assert np.allclose(atmosphere.pressure_altitude(atmosphere.temperature_pressure(h)[1]), h, atol=1e-6)
    from harness.truth.jsbsim import new_fdm
    from harness.units import FT_TO_M, K_TO_R, PSF_TO_PA
    f = new_fdm()
    f.load_model("c172x")
    for dT, psl in ((0.0, 101325.0), (15.0, 101325.0), (-10.0, 99000.0)):
        f["atmosphere/delta-T"] = dT * K_TO_R
        f["atmosphere/P-sl-psf"] = psl / PSF_TO_PA
        for hm in (0.0, 1000.0, 5000.0, 12000.0):
            f["ic/lat-geod-deg"], f["ic/h-sl-ft"], f["ic/vc-kts"] = 45.0, hm / FT_TO_M, 100.0
            f.run_ic()
            T, p = atmosphere.temperature_pressure(hm, dT, psl)
            assert p == pytest.approx(f["atmosphere/P-psf"] * PSF_TO_PA, rel=1e-5)
            assert T == pytest.approx(f["atmosphere/T-R"] / K_TO_R, abs=1e-6)
            assert float(atmosphere.pressure_altitude(p)) == pytest.approx(
                f["atmosphere/pressure-altitude"] * FT_TO_M, abs=0.1)
            cas = atmosphere.calibrated_airspeed(f["velocities/vtrue-fps"] * FT_TO_M, T, p)
            assert float(cas) == pytest.approx(f["velocities/vc-fps"] * FT_TO_M, abs=1e-3)
            assert float(atmosphere.true_airspeed(cas, T, p)) == pytest.approx(f["velocities/vtrue-fps"] * FT_TO_M)
    # a warm day puts the pressure of a height higher up: pressure altitude reads low by ~dT/T
    _, p = atmosphere.temperature_pressure(2000.0, 15.0)
    assert float(atmosphere.pressure_altitude(p)) == pytest.approx(2000.0 * 288.15 / 303.15, rel=0.01)


def test_world_magnetic_model_at_two_published_test_points():
    """WMM2025's test values (NOAA's WMM2025_TestValues): 2025.0 at 43 N 93 E, 65 km and at
    80 S 240 E, sea level; X, Y, Z in nT."""
    f = EarthField(2025.0)
    for lat, lon, h_km, xyz in ((43.0, 93.0, 65.0, (24299.852822, 210.517066, 50037.923998)),
                                (-80.0, 240.0, 0.0, (6117.548, 15751.91, -52022.52))):
        got = np.array(f.at(math.radians(lat), math.radians(lon), h_km * 1000.0)) * 1e5
        assert np.allclose(got, xyz, atol=0.5), (got, xyz)


def _rows(n, h=1000.0, yaw=0.3):
    rows = np.zeros((n, Truth.N))
    rows[:, Truth.LAT], rows[:, Truth.LON], rows[:, Truth.H], rows[:, Truth.YAW] = 0.79, -1.28, h, yaw
    return rows


def test_barometer_error_terms_have_their_statistics():
    dt, n = 0.01, 200000
    rng = np.random.default_rng(5)
    rows = _rows(n)
    t = (1 + np.arange(n)) * dt
    air = aiding.air_from_truth(rows)
    # noise and bias alone: mean and standard deviation
    b = aiding.Barometer(BaroSpec(rate_hz=25.0, bias_pa=30.0, noise_pa=2.0, drift_sigma_pa=0.0), dt, rng)
    r, j = b.measure(0, t, rows, air)
    assert j.size == n // 4 and r[0, BaroRow.T] == pytest.approx(0.04)
    e = r[:, BaroRow.PRESSURE] - r[:, BaroRow.TRUE_PRESSURE]
    assert e.mean() == pytest.approx(30.0, abs=0.05) and e.std() == pytest.approx(2.0, rel=0.02)
    assert np.allclose(r[:, BaroRow.ALT], atmosphere.pressure_altitude(r[:, BaroRow.PRESSURE]))
    # quantization: every output on the grid
    q = aiding.Barometer(BaroSpec(rate_hz=25.0, noise_pa=2.0, quantization_pa=5.0), dt, rng).measure(0, t, rows, air)[0]
    assert np.allclose(q[:, BaroRow.PRESSURE] / 5.0, np.round(q[:, BaroRow.PRESSURE] / 5.0))
    # the weather's drift: Gauss-Markov, its variance and its correlation at one tau
    g = aiding.Barometer(BaroSpec(rate_hz=10.0, drift_sigma_pa=50.0, drift_tau_s=20.0), dt, rng)
    d = np.concatenate([g.measure(k, t + k * dt, rows, air)[0][:, BaroRow.PRESSURE] - air[0, Air.P]
                        for k in range(0, 10 * n, n)])
    assert d.std() == pytest.approx(50.0, rel=0.08)
    lag = 200                                              # 20 s at 10 Hz
    rho = np.corrcoef(d[:-lag], d[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=0.06)
    # the lag: a pressure step is followed with the time constant
    air2 = air[:2000].copy()
    air2[1000:, Air.P] += 100.0
    s = aiding.Barometer(BaroSpec(rate_hz=100.0, lag_s=0.5), dt, rng).measure(0, t[:2000], rows[:2000], air2)[0]
    k50 = 1000 + 50                                       # 0.5 s after the step: 1 - 1/e of it
    assert s[k50, BaroRow.PRESSURE] - air[0, Air.P] == pytest.approx(100 * (1 - math.exp(-1.0)), abs=1.0)


def test_magnetometer_iron_and_misalignment_act_as_modelled():
    dt, n = 0.01, 1000
    rows = _rows(n)
    rows[:, Truth.ROLL], rows[:, Truth.PITCH] = 0.2, -0.1
    t = (1 + np.arange(n)) * dt
    field = EarthField(2026.0)
    S = ((0.02, 0.01, 0.0), (0.01, -0.03, 0.0), (0.0, 0.0, 0.01))
    spec = MagSpec(rate_hz=100.0, year=2026.0, hard_iron=(0.01, -0.02, 0.005), soft_iron=S, misalignment=(0, 0, 0.01))
    r, _ = aiding.Magnetometer(spec, dt, np.random.default_rng(1), field).measure(0, t, rows, None)
    C = mechanization.dcm_from_euler(0.2, -0.1, 0.3)
    m_n = np.array(field.at(0.79, -1.28, 1000.0))
    true_b = C.T @ m_n
    assert np.allclose(r[:, MagRow.TRUE_MX:MagRow.TRUE_MZ + 1], true_b, atol=1e-12)
    expect = (np.eye(3) + np.array(S)) @ mechanization.dcm_from_euler(0, 0, 0.01).T @ true_b + spec.hard_iron
    assert np.allclose(r[:, MagRow.MX:MagRow.MZ + 1], expect, atol=1e-12)
    assert r[0, MagRow.DECLINATION] == pytest.approx(math.atan2(m_n[1], m_n[0]))


# ---------------------------------------------------------------- the measurement functions
def _nav(roll=0.1, pitch=0.05, yaw=0.7, v=(30.0, 40.0, -2.0)):
    return mechanization.new_nav(0.79, -1.28, 1000.0, np.array(v), mechanization.dcm_from_euler(roll, pitch, yaw))


def test_aiding_measurements_match_their_jacobians():
    """z(estimate) - z(truth) = H dx for a small error dx, each function (baro, heading, airspeed)."""
    nx = 18
    rng = np.random.default_rng(3)
    nav, xb = _nav(), np.zeros(Est.N)
    xb[Est.BARO], xb[Est.WIND], xb[Est.WIND + 1] = 20.0, 3.0, -4.0
    lc, lv = np.array([0.3, -0.2, 0.1]), np.array([0.05, 0.02, -0.01])
    ref = np.array(EarthField(2026.0).at(0.79, -1.28, 1000.0))
    idx_b, idx_w = 15, 16
    aid_idx = np.full(AidState.N, -1, np.int64)                  # where the aiding states sit (the kernel's layout)
    aid_idx[AidState.BARO], aid_idx[AidState.WIND] = idx_b, idx_w
    for _ in range(5):
        dx = np.zeros(nx)
        dx[Err.DR:Err.DR + 3] = rng.standard_normal(3) * 0.5
        dx[Err.DV:Err.DV + 3] = rng.standard_normal(3) * 0.05
        dx[Err.PSI:Err.PSI + 3] = rng.standard_normal(3) * 1e-4
        dx[idx_b], dx[idx_w:idx_w + 2] = rng.standard_normal() * 0.3, rng.standard_normal(2) * 0.05
        truth, tb = nav.copy(), xb.copy()        # the truth of an estimate with the error dx
        feedback_all(truth, tb, dx, Model.PSI15, aid_idx)
        C_true = truth[mechanization.Nav.C:mechanization.Nav.C_END].reshape(3, 3)
        z, H, R = np.zeros(3), np.zeros((3, nx)), np.zeros(3)
        # a measurement made at the truth: its innovation at the estimate is H dx
        h_meas = truth[mechanization.Nav.H] - lc[2] + tb[Est.BARO]
        M.baro_height(nav, xb, h_meas, lc, 1.0, idx_b, z, H, R, 0)
        assert z[0] == pytest.approx(H[0] @ dx, abs=1e-6)
        M.mag_heading(nav, C_true.T @ ref, ref, 1.0, z, H, R, 0)
        # H has no position term: a metre of position turns the local north by 1.6e-7 rad here
        assert z[0] == pytest.approx(H[0] @ dx, abs=1e-6)
        u = truth[mechanization.Nav.VN:mechanization.Nav.VD + 1] + lv - np.array([tb[Est.WIND], tb[Est.WIND + 1], 0])
        scratch = np.empty(3)
        M.true_airspeed(nav, xb, np.zeros((nx, nx)), float(np.linalg.norm(u)), lv, 1.0, idx_w, scratch, z, H, R, 0)
        assert z[0] == pytest.approx(H[0] @ dx, abs=1e-4)
        # the air-velocity vector: what vanes and a pitot measure of the true air-relative velocity
        vb = C_true.T @ u
        tas, alpha, beta = np.linalg.norm(vb), math.atan2(vb[2], vb[0]), math.asin(vb[1] / np.linalg.norm(vb))
        M.air_velocity(nav, xb, tas, alpha, beta, lv, 1.0, 1.0, 1.0, idx_w, scratch, z, H, R, 0)
        assert z == pytest.approx(H @ dx, abs=1e-4)
        assert np.abs(H @ dx).max() > 3e-3                      # the error shows (the test can fail)


def test_airspeed_magnitude_carries_its_second_order_term():
    """|u + d| for d ~ N(0, P_d) has the mean |u| + tr P_perp / (2 |u|) (P_perp: d's part across
    u) and the variance e'P_d e + tr P_perp^2 / (2 |u|^2): the update predicts and believes both
    (200000 draws)."""
    nx = 18
    nav, xb = _nav(v=(5.0, 45.0, 0.0)), np.zeros(Est.N)
    xb[Est.WIND], xb[Est.WIND + 1] = 1.0, -2.0
    P = np.zeros((nx, nx))
    P[Err.DV:Err.DV + 3, Err.DV:Err.DV + 3] = np.diag([16.0, 0.25, 0.04])   # 4 m/s across the air (an outage)
    P[16:18, 16:18] = np.diag([0.3, 0.2])
    z, H, R, u = np.zeros(1), np.zeros((1, nx)), np.zeros(1), np.empty(3)
    M.true_airspeed(nav, xb, P, 0.0, np.zeros(3), 0.09, 16, u, z, H, R, 0)
    rng = np.random.default_rng(4)
    d = rng.multivariate_normal(np.zeros(3), P[3:6, 3:6], 200000)
    d[:, :2] += rng.multivariate_normal(np.zeros(2), P[16:18, 16:18], 200000)
    s = np.linalg.norm(u + d, axis=1)
    lin = float(H[0] @ P @ H[0])
    assert z[0] - np.linalg.norm(u) == pytest.approx(s.mean() - np.linalg.norm(u), rel=0.03)
    assert R[0] - 0.09 + lin == pytest.approx(s.var(), rel=0.03)
    assert z[0] - np.linalg.norm(u) > 0.1                      # the term is not negligible here


# ---------------------------------------------------------------- the command
def _csv(path):
    return np.genfromtxt(path, delimiter=",", names=True)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """The aiding scenario's first 60 s (a turn in an 8 m/s wind), MAVLink HIL into a tlog."""
    out = tmp_path_factory.mktemp("aid") / "run"
    p = harness("run", str(SCENARIO), "--out", str(out), "--no-plots", "--quiet", "--set", "duration_s=60",
                "--set", "mavlink.hil=true", "--set", "mag.hard_iron_ut=[0.8,-0.5,0.3]", "--tlog", str(out) + ".tlog")
    assert p.returncode == 0, p.stderr
    return out


def test_airspeed_minus_ground_velocity_is_the_wind(flight):
    a, tr = _csv(flight / "airdata.csv"), _csv(flight / "truth.csv")
    i = np.searchsorted(tr["t_s"], a["t_s"] - 1e-9)
    C = np.array([mechanization.dcm_from_euler(*np.radians([tr["roll_deg"][k], tr["pitch_deg"][k], tr["yaw_deg"][k]]))
                  for k in i])
    al, be = np.radians(a["alpha_deg"]), np.radians(a["beta_deg"])
    v_air = np.einsum("kij,kj->ki", C, a["tas_mps"][:, None] * np.column_stack(
        [np.cos(al) * np.cos(be), np.sin(be), np.sin(al) * np.cos(be)]))
    v_gnd = np.column_stack([tr["vn_mps"][i], tr["ve_mps"][i], tr["vd_mps"][i]])
    wind = v_gnd - v_air
    set_wind = 8.0 * np.array([math.cos(math.radians(120)), math.sin(math.radians(120)), 0.0])
    # the sensor's noise (0.3 m/s, 0.2 deg) and lag: the mean is the wind, each sample within noise
    assert np.allclose(wind.mean(axis=0), set_wind, atol=0.15), wind.mean(axis=0)
    assert np.percentile(np.linalg.norm(wind - set_wind, axis=1), 95) < 1.5
    assert np.allclose(np.column_stack([a["wind_n_mps"], a["wind_e_mps"]]), set_wind[:2], atol=1e-3)
    # the true air data: exactly the wind
    v_true = np.einsum("kij,kj->ki", C, a["true_tas_mps"][:, None] * np.column_stack(
        [np.cos(np.radians(a["true_alpha_deg"])) * np.cos(np.radians(a["true_beta_deg"])),
         np.sin(np.radians(a["true_beta_deg"])),
         np.sin(np.radians(a["true_alpha_deg"])) * np.cos(np.radians(a["true_beta_deg"]))]))
    assert np.abs(v_gnd - v_true - set_wind).max() < 0.01


def test_baro_file_reads_the_day_and_mavlink_carries_the_modelled_sensors(flight):
    b = _csv(flight / "baro.csv")
    # the scenario's day: 10 K warm, 1018 hPa at sea level, as the standard atmosphere has it
    T, p = atmosphere.temperature_pressure(b["true_height_m"], 10.0, 101800.0)
    assert np.allclose(b["true_pressure_pa"], p, rtol=2e-5) and np.allclose(b["temperature_k"], T, atol=1e-3)
    assert np.all(np.abs(b["pressure_alt_m"] - b["true_height_m"]) > 5.0)     # pressure altitude is not height
    m = _csv(flight / "mag.csv")
    assert np.allclose(m["declination_deg"], -13.63, atol=0.02)
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(flight / "run.tlog"))
    hil, press, hud = [], [], []
    while (msg := log.recv_match()) is not None:
        if msg.get_srcSystem() != 1:
            continue
        if msg.get_type() == "HIL_SENSOR":
            hil.append((msg.time_usec * 1e-6, msg.xmag, msg.ymag, msg.zmag, msg.abs_pressure, msg.diff_pressure))
        elif msg.get_type() == "SCALED_PRESSURE":
            press.append((msg.time_boot_ms * 1e-3, msg.press_abs))
        elif msg.get_type() == "VFR_HUD":
            hud.append(msg.airspeed)
    hil = np.array(hil)
    # HIL_SENSOR's magnetometer is mag.csv's error-modelled sample (hard iron and noise), float32
    k = np.searchsorted(m["t_s"], hil[:, 0] + 1e-9) - 1
    ok = k >= 0
    meas = np.column_stack([m["mx_gauss"], m["my_gauss"], m["mz_gauss"]])[k[ok]]
    assert np.allclose(hil[ok, 1:4], meas, atol=2e-7)
    true = np.column_stack([m["true_mx_gauss"], m["true_my_gauss"], m["true_mz_gauss"]])[k[ok]]
    assert np.abs(hil[ok, 1:4] - true).max() > 0.005       # the hard iron (0.8, -0.5, 0.3 uT) is in it
    # its field, resolved with the true attitude, has the real declination (within the iron's effect)
    tr = _csv(flight / "truth.csv")
    i = np.searchsorted(tr["t_s"], m["t_s"] - 1e-9)
    C = [mechanization.dcm_from_euler(*np.radians([tr["roll_deg"][j], tr["pitch_deg"][j], tr["yaw_deg"][j]])) for j in i]
    true_m = np.column_stack([m["true_mx_gauss"], m["true_my_gauss"], m["true_mz_gauss"]])
    n_true = np.array([c @ v for c, v in zip(C, true_m)])
    assert np.allclose(np.degrees(np.arctan2(n_true[:, 1], n_true[:, 0])), -13.63, atol=0.02)
    n_meas = np.array([c @ v for c, v in zip(C, np.column_stack([m["mx_gauss"], m["my_gauss"], m["mz_gauss"]]))])
    assert np.abs(np.degrees(np.arctan2(n_meas[:, 1], n_meas[:, 0])) + 13.63).max() < 5.0     # 1 uT of 19 horizontal
    # the baro's pressure in HIL_SENSOR and SCALED_PRESSURE; the indicated airspeed in VFR_HUD
    press = np.array(press)
    kb = np.searchsorted(b["t_s"], press[:, 0] + 1e-9) - 1
    assert np.allclose(press[kb >= 0, 1], b["pressure_pa"][kb[kb >= 0]] / 100.0, atol=1e-3)
    a = _csv(flight / "airdata.csv")
    assert np.isin(np.round(np.array(hud), 3), np.round(a["ias_mps"], 3)).mean() > 0.95
    assert np.all(hil[ok, 5] > 5.0)                          # hPa of impact pressure at ~100 kt


def test_aiding_summary_and_files(flight):
    s = json.loads((flight / "summary.json").read_text())
    a = s["aiding"]
    assert (a["baro"]["nis_dof"], a["mag"]["nis_dof"], a["airspeed"]["nis_dof"]) == (1, 1, 3)   # the vanes: a vector
    for name in ("baro", "mag", "airspeed"):
        # the magnetometer's NIS is low: its belief holds the hard iron set here as heading noise
        per_dof = a[name]["nis_mean"] / a[name]["nis_dof"]
        assert a[name]["updates"] > 0 and (0.05 if name == "mag" else 0.5) < per_dof < 2.0, (name, a[name])
    assert len(a["wind_ne_mps"]) == 2 and a["baro_bias_m"] is not None
    for name, cols in (("baro", "pressure_alt_m"), ("mag", "declination_deg"), ("airdata", "alpha_deg"),
                       ("aiding", "wind_e_mps")):
        assert cols in (flight / f"{name}.csv").read_text().splitlines()[0]
    w = s["consistency"]["within_3sigma"]
    assert set(w) == {"err_n_m", "err_e_m", "err_d_m", "err_vn_mps", "err_ve_mps", "err_vd_mps", "err_roll_deg",
                      "err_pitch_deg", "err_yaw_deg"}


def test_a_bench_has_the_air_of_its_day(tmp_path):
    """A static bench: still air (no airspeed, so no airspeed update), the day's pressure."""
    sc = tmp_path / "bench.yaml"
    sc.write_text("name: bench\nduration_s: 20\ntruth: {source: static, rate_hz: 100, environment: {atmosphere: "
                  "{delta_t_k: 15, sea_level_pressure_pa: 100000}}}\nimu: {grade: tactical, rate_hz: 100}\n"
                  "baro: {enabled: true}\nmag: {enabled: true}\nairdata: {enabled: true}\n"
                  "filter: {aiding: [baro, mag, airspeed], zupt: true}\n")
    p = harness("run", str(sc), "--out", str(tmp_path / "o"), "--quiet")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "o" / "plots" / "aiding.png").stat().st_size > 10000
    s = json.loads((tmp_path / "o" / "summary.json").read_text())["aiding"]
    assert s["airspeed"]["updates"] == 0 and s["baro"]["updates"] > 0
    b = _csv(tmp_path / "o" / "baro.csv")
    T, p = atmosphere.temperature_pressure(100.0 * 0 + b["true_height_m"], 15.0, 100000.0)
    assert np.allclose(b["true_pressure_pa"], p)
    # the bias state takes up what the day does to pressure altitude (~58 m here)
    assert s["baro_bias_m"] == pytest.approx(float(np.mean(b["pressure_alt_m"] - b["true_height_m"])), abs=3.0)


@pytest.mark.parametrize("sets,key,allowed", [
    (["filter.aiding=[baro]"], "filter.aiding.0", "baro.enabled: true"),
    (["baro.noise_pa=3"], "baro.noise_pa", "baro.enabled: true"),
    (["baro.enabled=true", "filter.aid.wind_sigma_mps=3", "filter.aiding=[baro]"], "filter.aid.wind_sigma_mps",
     "'airspeed' in filter.aiding"),
    (["filter.aid.baro_bias_state=false"], "filter.aid.baro_bias_state", "filter.aiding"),
    (["mag.enabled=true", "mag.rate_hz=7"], "mag.rate_hz", "divide imu.rate_hz"),
    (["baro.enabled=true", "filter.aiding=[baro]", "filter.model=none"], "filter.aiding", "psi15"),
    (["mag.enabled=true", "filter.aiding=[mag, mag]"], "filter.aiding.1", "twice"),
    (["truth.source=recorded", "imu.file=x.csv", "truth.manoeuvres=[]", "truth.initial={}", "gnss.enabled=false",
      "baro.enabled=true"],
     "baro.enabled", "false"),
])
def test_aiding_keys_refused_where_they_cannot_act(sets, key, allowed):
    args = [a for s in sets for a in ("--set", s)]
    p = harness("run", *args, "--quiet", "--no-plots")
    assert_one_line_error(p, "--set ", key, allowed)          # the bundled default: the words name the --set


# ---------------------------------------------------------------- the filter's gains (slow)
def _outage_dz(tmp_path, grade, aids):
    out = tmp_path / f"{grade}-{len(aids)}"
    p = harness("run", str(SCENARIO), "--out", str(out), "--quiet", "--no-plots", "--set", f"imu.grade={grade}",
                "--set", f"filter.aiding=[{','.join(aids)}]", "--set", "duration_s=362", "--set", "imu.rate_hz=50")
    assert p.returncode == 0, p.stderr
    e = _csv(out / "errors.csv")
    m = (e["t_s"] >= 300) & (e["t_s"] <= 360)
    return float(np.abs(e["err_d_m"][m]).max())


@pytest.mark.slow
@pytest.mark.parametrize("grade", ["tactical", "commercial_mems"])
def test_baro_holds_the_height_through_a_gnss_outage(tmp_path, grade):
    # (without air data: its angle of attack holds the vertical velocity, and so the height, too)
    with_baro = _outage_dz(tmp_path, grade, ["baro", "mag"])
    without = _outage_dz(tmp_path, grade, ["mag"])
    assert with_baro < 3.0, (with_baro, without)
    # a MEMS INS drifts in 60 s without it; a tactical one barely does (about as much as the baro's
    # own weather drift), so there the baro only holds it within 3 m as well
    if grade == "commercial_mems":
        assert without > 5.0 and without > 2.0 * with_baro, (with_baro, without)


@pytest.mark.slow
def test_magnetometer_keeps_mems_heading_consistent_on_straight_legs(tmp_path):
    straight = ["--set", "truth.manoeuvres=[{type: hold, duration_s: 600}]", "--set", "duration_s=240",
                "--set", "imu.rate_hz=50"]
    p = harness("montecarlo", str(SCENARIO), "--runs", "20", "--workers", "1", "--no-plots", "--quiet", "--out", str(tmp_path / "mc"),
                *straight, "--set", "filter.aiding=[mag]")
    assert p.returncode == 0, p.stderr
    r = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    assert_consistent(r)
    assert r["within_3sigma_min"]["err_yaw_deg"] > 0.97, r["within_3sigma_min"]
    runs = np.genfromtxt(tmp_path / "mc" / "runs.csv", delimiter=",", names=True)
    assert runs["errorsatt_rms_degyaw"].mean() < 1.0
    # without it, the heading of a MEMS part on a straight leg is weakly observable
    q = harness("run", str(SCENARIO), "--out", str(tmp_path / "nomag"), "--quiet", "--no-plots", *straight,
                "--set", "filter.aiding=[]")
    assert q.returncode == 0, q.stderr
    s = json.loads((tmp_path / "nomag" / "summary.json").read_text())
    assert s["errors"]["att_rms_deg"]["yaw"] > 3.0 * runs["errorsatt_rms_degyaw"].mean()


@pytest.mark.slow
def test_wind_states_find_the_wind_after_two_turns(tmp_path):
    out = tmp_path / "w"
    p = harness("run", str(SCENARIO), "--out", str(out), "--quiet", "--no-plots", "--set", "duration_s=215",
                "--set", "filter.aiding=[airspeed]", "--set", "imu.grade=tactical")
    assert p.returncode == 0, p.stderr
    tr = _csv(out / "truth.csv")
    rolled_out = tr["t_s"][np.abs(tr["roll_deg"]) > 10][-1]      # the end of the two turns
    a = _csv(out / "aiding.csv")
    after = a["t_s"] >= rolled_out
    est = np.column_stack([a["wind_n_mps"], a["wind_e_mps"]])[after]
    set_wind = 8.0 * np.array([math.cos(math.radians(120)), math.sin(math.radians(120))])
    assert np.abs(est - set_wind).max() < 1.0, np.abs(est - set_wind).max()


def test_a_campaign_shares_a_flight_only_with_the_same_air():
    """A sweep's campaigns share one flight; the air is in it only when an aiding sensor is on."""
    from harness import config
    from harness.montecarlo import _truth_key
    plain, _ = config.load(SCENARIO, config.parse_overrides(["baro.enabled=false", "mag.enabled=false",
                                                              "airdata.enabled=false", "filter.aiding=[]"]))
    aided, _ = config.load(SCENARIO)
    assert _truth_key(plain) != _truth_key(aided)


@pytest.mark.slow
def test_air_data_holds_the_outage_on_every_seed_and_never_steps_the_position():
    """aiding.yaml over 10 seeds (one shared flight): the 60 s outage's largest horizontal drift
    with the air-velocity update (airspeed, angle of attack, sideslip, wind states) is below the
    drift with baro and mag alone on every seed, and under half of it on average (before: worse
    on every seed of the first three, 104.7 m against 47.0 m on seed 1, from the magnitude alone);
    no air-data epoch moves the horizontal position by more than 3 sigma of its prior."""
    from harness import api, config
    from harness.montecarlo import fly
    sc0, path = config.load(SCENARIO, duration_s=362)     # the outage ends at 360 s
    rec = fly(sc0, path)
    drift = {}
    for aids in (("baro", "mag"), ("baro", "mag", "airspeed")):
        for seed in range(1, 11):
            sc, _ = config.load(SCENARIO, [("filter.aiding", list(aids))], seed=seed, duration_s=362)
            r = api.run_scenario(sc, path, truth=rec)
            drift[aids[-1], seed] = r.summary["outages"][0]["horiz_drift_max_m"]
            if aids[-1] != "airspeed":
                continue
            air = np.isclose(r.t * 10, np.round(r.t * 10)) & ~np.isclose(r.t, np.round(r.t))   # not a GNSS epoch
            step = np.hypot(np.diff(r.err[:, 0]), np.diff(r.err[:, 1]))
            sigma = np.hypot(r.sig[:-1, 0], r.sig[:-1, 1])
            ratio = (step / sigma)[air[1:] & np.isfinite(sigma)]
            assert ratio.max() < 3.0, (seed, ratio.max())
    with_air = np.array([drift["airspeed", s] for s in range(1, 11)])
    without = np.array([drift["mag", s] for s in range(1, 11)])
    assert (with_air < without).all(), (with_air, without)
    assert with_air.mean() < 0.5 * without.mean(), (with_air.mean(), without.mean())
