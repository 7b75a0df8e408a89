"""Bring your own data: trajectory truth (Groves), recorded IMU logs (NASA NESC check cases, a
real car drive with RTK), the file formats, and bad logs."""
import json

import numpy as np
import pytest

from harness import api, config, montecarlo
from harness.layout import IMU_F
from conftest import ROOT, SHARED, assert_consistent, assert_flagged, assert_one_line_error, harness, write_bench_imu, write_bench_truth

FT = 0.3048
FREE = [("imu.grade", "ideal"), ("filter.model", "none"), ("gnss.enabled", False)]


def test_groves_profile_as_trajectory_truth_closes_with_an_ideal_imu():
    ov = [("truth.source", "trajectory"), ("truth.file", str(SHARED / "data/groves/Profile_3.csv")),
          ("truth.manoeuvres", [])] + FREE
    sc, p = config.load(None, ov, duration_s=1000)
    r = api.run_scenario(sc, p)
    assert r.t[-1] == pytest.approx(418.0, abs=0.02)
    # the aircraft at 10 km and 200 m/s, flown by the free INS on the synthesised IMU: under 1 m
    assert np.linalg.norm(r.err[:, 0:3], axis=1).max() < 1.0
    assert np.degrees(np.abs(r.err[:, 6:9]).max()) < 1e-4
    # and the synthesised IMU is physical: level flight at 10 km reads about g
    assert np.linalg.norm(r.imu[1:100, IMU_F], axis=1).mean() == pytest.approx(9.78, abs=0.05)


def test_a_trajectory_jump_is_named_and_an_impossible_one_refused(tmp_path):
    # GIVEN Groves' Profile_4 (a boat), whose first rows hold a 3.9 m/s velocity jump in 10 ms
    prof = SHARED / "data/groves/Profile_4.csv"
    p = harness("run", "scenarios/data/groves-profile3.yaml", "--set", f"truth.file={prof}", "--duration", "5",
                "--no-plots", "--quiet", "--out", str(tmp_path / "p4"))
    # THEN the run goes on and says where the implied IMU is not physical (38 g at t = 0)
    assert p.returncode == 0, p.stderr
    warn = [w for w in json.loads((tmp_path / "p4" / "summary.json").read_text())["warnings"] if "truth.file" in w]
    assert len(warn) == 1 and "38.6 g at t = 0 s" in warn[0] and "Profile_4.csv" in warn[0], warn
    # AND a trajectory whose velocity jumps by 30 m/s in one 10 ms step (300 g) is refused
    write_bench_truth(tmp_path / "jump.csv", 500)
    rows = np.loadtxt(tmp_path / "jump.csv", delimiter=",", skiprows=1)
    rows[250:, 4] += 30.0
    np.savetxt(tmp_path / "jump.csv", rows, delimiter=",", comments="", fmt="%.8f",
               header="t_s,lat_deg,lon_deg,alt_m,vn_mps,ve_mps,vd_mps,roll_deg,pitch_deg,yaw_deg")
    f = tmp_path / "j.yaml"
    f.write_text("name: j\ntruth: {source: trajectory, file: jump.csv}\ngnss: {outages: []}\n")
    assert_one_line_error(harness("validate", str(f)), "jump.csv", "truth.file", "t = 2.49 s")


@pytest.mark.slow
def test_groves_profile_4_with_a_commercial_mems_imu_over_10_seeds_is_flagged_over_confident_in_yaw(tmp_path):
    # GIVEN Groves' Profile_4 (300 s at 10 m/s, straight: heading weakly observable) with a
    # commercial MEMS IMU and psi15, 10 seeds on one shared trajectory
    f = tmp_path / "p4.yaml"
    prof = SHARED / "data/groves/Profile_4.csv"
    f.write_text(f"name: p4\nduration_s: 300\ntruth: {{source: trajectory, file: {prof}}}\n"
                 "imu: {grade: commercial_mems, rate_hz: 100}\ngnss: {outages: []}\nfilter: {model: psi15}\n")
    p = harness("montecarlo", str(f), "--runs", "10", "--workers", "1", "--no-plots", "--quiet", "--out", str(tmp_path / "mc"))
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    # THEN the time-averaged NEES, 7.4, sits in the one-epoch band 6.6-11.8, but epoch by epoch the heading
    # (weakly observable on a straight line) is over-confident ((error/sigma)^2 3.12) while the rest is
    # conservative: 0.330 of 300 epochs in band; the campaign says so. A known defect (docs/montecarlo.md).
    lo, hi = m["nees_bounds_95"]
    assert lo <= m["nees_mean"] <= hi
    assert_flagged(m, over_confident=False, column="yaw")


def _nesc(tmp_path, case):
    f = sorted((SHARED / "data/nesc").glob(f"{case}*/{case}_sim_05.csv"))[0]
    hdr = f.open().readline().strip().split(",")
    d = np.genfromtxt(f, delimiter=",", skip_header=1)
    col = lambda n: d[:, hdr.index(n)]   # noqa: E731
    truth = np.column_stack([col("time"), col("latitude_deg"), col("longitude_deg"), col("altitudeMsl_ft") * FT,
                             col("feVelocity_ft_s_X") * FT, col("feVelocity_ft_s_Y") * FT, col("feVelocity_ft_s_Z") * FT,
                             col("eulerAngle_deg_Roll"), col("eulerAngle_deg_Pitch"), col("eulerAngle_deg_Yaw")])
    tf = tmp_path / f"{case}_truth.csv"
    np.savetxt(tf, truth, delimiter=",", comments="", fmt="%.12g",
               header="t_s,lat_deg,lon_deg,alt_m,vn_mps,ve_mps,vd_mps,roll_deg,pitch_deg,yaw_deg")
    # the IMU: inertial body rates and aerodynamic force / mass (1 slug: lbf per slug is ft/s^2),
    # read straight from the case's CSV through a column map and unit spec
    ov = [("truth.source", "recorded"), ("truth.manoeuvres", []), ("truth.file", str(tf)), ("imu.file", str(f)),
          ("imu.format", "csv"),
          ("imu.columns", {"t": "time", "wx": "bodyAngularRateWrtEi_deg_s_Roll",
                           "wy": "bodyAngularRateWrtEi_deg_s_Pitch", "wz": "bodyAngularRateWrtEi_deg_s_Yaw",
                           "fx": "aero_bodyForce_lbf_X", "fy": "aero_bodyForce_lbf_Y", "fz": "aero_bodyForce_lbf_Z"}),
          ("imu.units", {"time": "s", "rate": "deg/s", "accel": "ft/s^2"}), ("imu.sampling", "instant")] + FREE
    sc, p = config.load(None, ov, duration_s=30)
    return api.run_scenario(sc, p)


@pytest.mark.parametrize("case", ["Atmos_06", "Atmos_09", "Atmos_10"])
def test_nesc_check_cases_free_inertial_within_0_6_mm(tmp_path, case):
    # measured 0.30 mm on each (the README's figure); the bound is twice it. The INS's gravity
    # model swapped for Somigliana's (a physics slip) makes 20 mm, which the old 5 cm passed
    r = _nesc(tmp_path, case)
    assert r.t[-1] > 29.9
    assert np.linalg.norm(r.err[:, 0:3], axis=1).max() < 6e-4


def test_nesc_tumbling_brick_attitude_within_7e_4_deg(tmp_path):
    # measured 3.5e-4 deg (README: 4e-4); the bound is twice it
    r = _nesc(tmp_path, "Atmos_02")
    assert np.degrees(np.abs(r.err[:, 6:9]).max()) < 7e-4


def test_real_car_drive_outage_errors_inside_3_sigma(tmp_path):
    # GIVEN the recorded drive, RTK as reference, GNSS withheld 15 s every 60 s
    sc, p = config.load(ROOT / "scenarios/data/drive-0708.yaml")
    r = api.run_scenario(sc, p)
    assert r.summary["recorded"]["init"].startswith("align")
    assert r.t[-1] > 480
    ends = []
    for o in sc.gnss.outages:
        j = np.searchsorted(r.t, o.end_s, side="right") - 1
        while j > 0 and not np.isfinite(r.err[j, 0]):          # the last RTK-fixed epoch inside it
            j -= 1
        if o.start_s < r.t[j] <= o.end_s:
            ends.append((np.hypot(*r.err[j, 0:2]), np.hypot(*r.sig[j, 0:2])))
    ends = np.array(ends)
    print("\nhorizontal error at the end of each 15 s outage (m):", np.round(ends[:, 0], 2),
          "3 sigma:", np.round(3 * ends[:, 1], 1))
    assert len(ends) >= 7
    assert np.mean(ends[:, 0] <= 3 * ends[:, 1]) >= 0.9
    # with GNSS the solution follows RTK to decimetres
    aided = np.isfinite(r.err[:, 0]) & ~np.any([(r.t >= o.start_s) & (r.t <= o.end_s + 10) for o in sc.gnss.outages], 0)
    assert np.sqrt(np.mean(np.hypot(r.err[aided, 0], r.err[aided, 1]) ** 2)) < 0.5


KF_GINS_SOW = 345600.0            # the files' GPS time of week at the flight's t = 0


def _kf_gins_files(sim, dest, scenario):
    """A run folder's imu.csv, gnss.csv and truth.csv written in KF-GINS's formats (IMU
    increments, GNSS with sigmas N, E, U, a .nav reference) into ``dest``, with a scenario reading them."""
    dest.mkdir(exist_ok=True)
    imu = np.loadtxt(sim / "imu.csv", delimiter=",", skiprows=1)
    tr = np.loadtxt(sim / "truth.csv", delimiter=",", skiprows=1)
    gn = np.genfromtxt(sim / "gnss.csv", delimiter=",", skip_header=1)
    gn = gn[gn[:, 1] > 0.5]
    dt = imu[1, 0] - imu[0, 0]
    np.savetxt(dest / "imu.txt", np.column_stack([KF_GINS_SOW + imu[1:, 0], imu[1:, 1:] * dt]), fmt="%.12f")
    np.savetxt(dest / "truth.nav", np.column_stack([np.full(len(tr), 2400), KF_GINS_SOW + tr[:, 0], tr[:, 1:]]),
               fmt="%.10f")
    np.savetxt(dest / "gnss.txt", np.column_stack([KF_GINS_SOW + gn[:, 0], gn[:, 2:5],
                                                   np.tile([1.5, 1.5, 3.0], (len(gn), 1))]), fmt="%.10f")
    f = dest / "kf.yaml"
    f.write_text(scenario)
    return f


def test_kf_gins_formats_round_trip(tmp_path):
    # GIVEN a simulated flight written out in KF-GINS's formats (IMU increments, GNSS, .nav)
    out = tmp_path / "sim"
    assert harness("run", "--duration", "120", "--no-plots", "--quiet", "--out", str(out),
                   "--set", "imu.grade=ideal", "--set", "gnss.outages=[]").returncode == 0
    f = _kf_gins_files(out, tmp_path / "kf", "truth: {source: recorded, file: truth.nav}\n"
                       "imu: {file: imu.txt, format: kf_gins, grade: ideal}\n"
                       "gnss: {file: gnss.txt, outages: []}\nfilter: {model: psi15, init: truth, measurements: pos}\n")
    p = harness("run", str(f), "--no-plots", "--quiet", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    err = np.loadtxt(tmp_path / "o" / "errors.csv", delimiter=",", skiprows=1)
    # THEN the filter on them is as good as on the simulation itself: metre-level
    assert np.sqrt(np.mean(err[:, 1] ** 2 + err[:, 2] ** 2)) < 2.0


# The filter of commit 20b932a (before issue 16) on the same KF-GINS files, psi21, 5 seeds: means of
# the horizontal RMS, roll, pitch and yaw RMS and the 60 s outage's drift. Measured again when the
# flight changed (issue 14: the yaw damper's sign, the exact sculling): 20b932a's code run on the
# files the current code writes.
KF_GINS_BEFORE = {"tactical": {"horiz": 4.8896, "roll": 0.0592, "pitch": 0.0454, "yaw": 0.3046, "outage": 20.5785},
                  "commercial_mems": {"horiz": 28.89, "roll": 0.525, "pitch": 0.5129, "yaw": 7.8324,
                                      "outage": 141.5107}}


@pytest.mark.slow
@pytest.mark.parametrize("grade", ["tactical", "commercial_mems"])
def test_on_kf_gins_files_the_filter_is_at_least_as_accurate_as_before(tmp_path, grade):
    # GIVEN five seeded 300 s flights written in KF-GINS's formats, psi21 with position updates
    # (KF-GINS's own setting) and a 60 s outage
    got = {k: [] for k in KF_GINS_BEFORE[grade]}
    nees, series = [], []
    for seed in range(1, 6):
        sim = tmp_path / f"sim{seed}"
        api.run(None, overrides={"imu.grade": grade}, seed=seed, duration_s=300, out=sim, plots=False,
                keep_series=False)
        f = _kf_gins_files(sim, tmp_path / f"kf{seed}", "truth: {source: recorded, file: truth.nav}\n"
                           f"imu: {{file: imu.txt, format: kf_gins, grade: {grade}}}\n"
                           "gnss: {file: gnss.txt, outages: [{start_s: 150, end_s: 210}]}\n"
                           "filter: {model: psi21, init: truth, measurements: pos}\n")
        r = api.run(f, seed=seed, plots=False)
        s = r.summary
        every = int(round(1.0 / (r.t[1] - r.t[0])))                # the NEES at 1 Hz, as a campaign keeps it
        series.append({"t": r.t[::every], "nees": r.nees[::every]})
        got["horiz"].append(s["errors"]["pos_rms_m"]["horiz"])
        for axis in ("roll", "pitch", "yaw"):
            got[axis].append(s["errors"]["att_rms_deg"][axis])
        got["outage"].append(s["outages"][0]["horiz_drift_max_m"])
        nees.append(s["consistency"]["nees_mean"])
    mean = {k: float(np.mean(v)) for k, v in got.items()}
    print(f"\n{grade}: now {mean}, before {KF_GINS_BEFORE[grade]}, NEES {np.mean(nees):.2f}")
    # THEN position, outage drift, roll and pitch are at least as accurate as before (within 0.5 %, the
    # last digits of the seeds' means). Heading, which no update observes on the first straight legs,
    # within 8 %: on MEMS it moved by -11 % to +14 % per seed (+5.7 % on average over the flight of
    # then, +6.6 % over today's) as the filter became consistent there (NEES 12.8 -> 8.5; before, up
    # to 4.7 % of a run's epochs had yaw beyond 3 sigma)
    for k, before in KF_GINS_BEFORE[grade].items():
        assert mean[k] <= before * (1.08 if k == "yaw" else 1.005), (k, mean[k], before)
    # and the filter is consistent on them epoch by epoch: the ensemble NEES of the 5 runs inside the
    # chi-square(45)/5 band for the share a consistent filter gives (the campaigns' own test)
    m = montecarlo.epochs_in_band(series, (("nees", "t", "nees", 9),))
    print(f"{grade}: NEES per epoch in band at {m['nees_epochs_in_band']:.3f} (floor {m['nees_epoch_floor']:.3f})")
    assert_consistent(dict(m, nees_mean=float(np.mean(nees))), nis=False)


def _imu_csv(tmp_path, t):
    rows = np.column_stack([t, np.zeros((len(t), 5)), np.full(len(t), -9.8)])
    f = tmp_path / "imu.csv"
    np.savetxt(f, rows, delimiter=",", header="t_s,wx_radps,wy_radps,wz_radps,fx_mps2,fy_mps2,fz_mps2",
               comments="", fmt="%.6f")
    return f


def _truth_csv(tmp_path, n):
    return write_bench_truth(tmp_path / "truth.csv", n)


def _scenario(tmp_path, extra=""):
    f = tmp_path / "s.yaml"
    f.write_text("truth: {source: recorded, file: truth.csv}\nimu: {file: imu.csv, grade: ideal" + extra + "}\n"
                 "gnss: {enabled: false}\nfilter: {model: none}\n")
    return f


def test_unsorted_imu_log_is_refused(tmp_path):
    t = np.arange(300) * 0.01
    t[150], t[151] = t[151], t[150]
    _imu_csv(tmp_path, t)
    _truth_csv(tmp_path, 300)
    p = harness("run", str(_scenario(tmp_path)), "--no-plots", "--quiet", "--out", str(tmp_path / "o"))
    assert_one_line_error(p, tmp_path / "imu.csv", "not increasing", "line 153")


def test_a_gap_in_the_imu_log_is_filled_with_a_warning(tmp_path):
    t = np.arange(500) * 0.01
    t = np.delete(t, np.arange(200, 230))                   # 0.3 s missing
    _imu_csv(tmp_path, t)
    _truth_csv(tmp_path, 500)
    p = harness("run", str(_scenario(tmp_path)), "--no-plots", "--quiet", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    assert "warning: IMU log has 1 gap(s) (largest 0.310 s)" in p.stderr
    assert len((tmp_path / "o" / "imu.csv").read_text().splitlines()) == 500


def test_missing_column_and_bad_unit_spec_exit_2(tmp_path):
    f = tmp_path / "imu.csv"
    f.write_text("t_s,wx_radps,wy_radps\n0,0,0\n")
    _truth_csv(tmp_path, 10)
    p = harness("run", str(_scenario(tmp_path)), "--no-plots", "--quiet", "--out", str(tmp_path / "o"))
    assert_one_line_error(p, f, "missing column", "fx_mps2")
    s = _scenario(tmp_path, ", format: csv, columns: {t: 0, wx: 1, wy: 2, wz: 3, fx: 4, fy: 5, fz: 6}, "
                            "units: {rate: furlongs/s}")
    assert_one_line_error(harness("validate", str(s)), s, "imu.units.rate", "deg/s")


def test_zero_velocity_updates_hold_a_vehicle_at_rest(tmp_path):
    # GIVEN a recorded IMU at rest (Earth rate, minus gravity) with a 1 mg x-accelerometer bias
    n = 6001
    write_bench_imu(tmp_path / "imu.csv", n, (1e-3 * 9.80665, 0, 0))
    _truth_csv(tmp_path, n)
    drift = {}
    for z in (False, True):
        s = tmp_path / f"z{z}.yaml"
        s.write_text("truth: {source: recorded, file: truth.csv}\nimu: {file: imu.csv, grade: tactical}\n"
                     f"gnss: {{enabled: false}}\nfilter: {{model: psi15, init: truth, zupt: {str(z).lower()},"
                     " initial_att_error_deg: [0, 0, 0], initial_sigma: {pos_m: [0.01, 0.01, 0.01], vel_mps: [0.001, 0.001, 0.001]}}\n")
        sc, p = config.load(s)
        r = api.run_scenario(sc, p)
        drift[z] = np.hypot(r.err[-1, 0], r.err[-1, 1])
    # WITHOUT them the bias walks the position away (0.5 b t^2 = 17.7 m in 60 s); WITH them it stays
    assert drift[False] == pytest.approx(0.5 * 1e-3 * 9.80665 * 60 ** 2, rel=0.1)
    assert drift[True] < 0.05 * drift[False]
