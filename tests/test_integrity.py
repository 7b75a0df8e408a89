"""Integrity: the injected faults as specified, the receiver's snapshot RAIM/FDE (its statistics
against their closed forms, its protection level as the error of the bias it misses, its
false-alarm rate and bounding over 100 seeds of the default flight), the tight filter's
innovation monitor, the files a run writes, and the keys refused where they cannot act."""
import json
import math

import numpy as np
import pytest

from conftest import ROOT, assert_one_line_error, harness
from harness import api, build, integrity
from harness.layout import Integ
from harness.sensors.faults import ImuFaults, Record
from harness.sensors.gnss import GnssPseudorange

RAMP = ROOT / "scenarios" / "sky" / "ramp-fault.yaml"
PR = ("gnss.mode=pseudorange",)


def _run(tmp_path, name, *sets, plots=False):
    out = tmp_path / name
    args = [a for s in sets for a in ("--set", s)]
    p = harness("run", "--out", str(out), "--quiet", *([] if plots else ["--no-plots"]), *args)
    assert p.returncode == 0, p.stderr
    return out, json.loads((out / "summary.json").read_text())


def _rows(out):
    """integrity.csv's columns: numbers, and ``excluded`` as its text (PRNs joined by ';')."""
    import csv
    with open(out / "integrity.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: (np.array([r[k] for r in rows]) if k == "excluded" else
                np.array([float(r[k]) if r[k] else np.nan for r in rows])) for k in rows[0]}


# ---------------------------------------------------------------- the statistics
def test_the_chi_square_tails_and_thresholds_are_scipys():
    from scipy import stats
    for dof in (1, 2, 3, 4, 7, 12):
        for lam in (0.0, 3.0, 40.0, 150.0):
            for x in (0.5, 5.0, 30.0):
                assert integrity.ncx2_cdf(x, dof, lam) == pytest.approx(
                    stats.ncx2.cdf(x, dof, lam) if lam else stats.chi2.cdf(x, dof), rel=1e-9, abs=1e-13)
        T, pbias = integrity.thresholds(dof, 1e-5, 1e-3)
        assert T == pytest.approx(stats.chi2.isf(1e-5, dof), rel=1e-10)
        assert stats.ncx2.cdf(T, dof, pbias ** 2) == pytest.approx(1e-3, rel=1e-6)


def _geometry(rng, n):
    el = rng.uniform(np.radians(10), np.radians(85), n)
    az = rng.uniform(0, 2 * np.pi, n)
    u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])   # NED, to the satellite
    return np.column_stack([-u, np.ones(n)]), 1.0 / (0.5 + 1.0 / np.sin(el)) ** 2


def test_the_protection_level_is_the_error_of_the_bias_missed_with_p_md():
    """Slope-based HPL: the bias on the steepest satellite that makes WSSE non-central by
    lambda_md moves the position by exactly HPL; seeded noise plus that bias is detected with
    probability 1 - p_md (20,000 draws, p_md 0.2 so that it can be counted)."""
    rng = np.random.default_rng(7)
    p_fa, p_md = 1e-3, 0.2
    for n in (6, 8, 10):
        G, w = _geometry(rng, n)
        _, T, hpl, vpl = integrity.snapshot(G, w, np.zeros(n), p_fa, p_md)
        A = np.linalg.inv((G * w[:, None]).T @ G)
        K = A @ (G * w[:, None]).T
        M = w * np.diag(np.eye(n) - G @ K)
        slopes = np.hypot(K[0], K[1]) / np.sqrt(M)
        i = int(np.argmax(slopes))
        _, pbias = integrity.thresholds(n - 4, p_fa, p_md)
        b = pbias / math.sqrt(M[i])
        assert math.hypot(K[0, i] * b, K[1, i] * b) == pytest.approx(hpl, rel=1e-12)
        assert vpl == pytest.approx(max(abs(K[2]) / np.sqrt(M)) * pbias, rel=1e-12)
        bias = np.zeros(n)
        bias[i] = b
        noise = rng.standard_normal((20000, n)) / np.sqrt(w)
        found = [integrity.snapshot(G, w, e + bias, p_fa, p_md)[0] > T for e in noise[:4000]]
        assert abs(np.mean(found) - (1 - p_md)) < 4 * math.sqrt(p_md * (1 - p_md) / 4000)


def test_an_exclusion_finds_the_faulty_satellite_and_fewer_than_six_cannot():
    rng = np.random.default_rng(3)
    G, w = _geometry(rng, 8)
    r = rng.standard_normal(8) / np.sqrt(w)
    r[5] += 60.0
    wsse, T, _, _ = integrity.snapshot(G, w, r, 1e-5, 1e-3)
    assert wsse > T
    assert integrity.exclusion(G, w, r, 1e-5, 1e-3) == 5
    assert integrity.exclusion(G[:5], w[:5], r[:5], 1e-5, 1e-3) is None
    assert integrity.prns_of(integrity.prn_mask([3, 17, 32])) == [3, 17, 32]


@pytest.fixture(scope="module")
def default_flight():
    """The default flight (its truth at the IMU, every epoch) and its resolved scenario, its GPS
    time of week 9000 s: 8 satellites above the mask, 7 where a bank hides one."""
    res = api.run(overrides={"gnss.mode": "pseudorange", "integrity.p_fa": 0.002,
                             "gnss.pseudorange.gps_time_s": 9000.0}, plots=False)
    return res.scenario, res.t, res.truth


@pytest.mark.slow
def test_raim_over_100_seeds_of_the_default_flight_bounds_every_error_and_alarms_at_p_fa(default_flight):
    """Fault-free, 100 receiver seeds along the default flight (7-8 satellites, the airframe's
    masks in its turns; every third epoch): no epoch with the error beyond a protection level, and the detections
    (alarms and exclusions) at the configured p_fa within its 99.9 % Poisson interval."""
    from scipy import stats
    sc, t, truth = default_flight
    spec = build.gnss_spec(sc, geometry=False)
    epochs = np.arange(0.0, sc.duration_s + 1e-9, 3.0 / sc.gnss.rate_hz)      # every third epoch: 18,000 in all
    epochs = [e for e in epochs if not any(a <= e <= b for a, b in spec.outages)]
    at = np.searchsorted(t, np.array(epochs) - 1e-9)
    rows = []
    for seed in range(100):
        rx = GnssPseudorange(spec, np.random.default_rng([seed, 2]))
        for tj, k in zip(epochs, at):
            rx.measure(tj, truth[k])
        rows.append(rx.integrity_rows())
    rows = np.vstack(rows)
    have = np.isfinite(rows[:, Integ.HPL])
    assert have.mean() > 0.95 and 7 <= np.median(rows[:, Integ.SATS]) <= 8
    detected = (rows[:, Integ.ALARM] > 0.5) | (rows[:, Integ.EXCLUDED] > 0.5)
    n, hits = int(have.sum()), int(detected[have].sum())
    lo, hi = stats.poisson.ppf([0.0005, 0.9995], n * sc.integrity.p_fa)
    assert lo <= hits <= hi, (hits, n * sc.integrity.p_fa)
    clear = have & ~detected
    assert not (rows[clear, Integ.HPE] > rows[clear, Integ.HPL]).any()
    assert not (rows[clear, Integ.VPE] > rows[clear, Integ.VPL]).any()


# ---------------------------------------------------------------- faults, detected and excluded
STEP = "gnss.faults=[{prn: 10, kind: step, start_s: 100, end_s: 150, size_m: 50}]"
RAMP14 = "gnss.faults=[{prn: 14, kind: ramp, start_s: 100, end_s: 180, rate_mps: 0.5}]"
MONITORS = {"receiver": ("filter.coupling=loose",), "filter": ("filter.coupling=tight", "filter.integrity=innovation"),
            "separation": ("filter.coupling=tight", "filter.integrity=solution_separation")}


@pytest.mark.parametrize("monitor", MONITORS)
def test_a_50_m_step_is_excluded_within_two_epochs(tmp_path, monitor):
    """Detected at its first epoch and PRN 10 excluded; where a turn's airframe mask leaves 6
    satellites (105-117 s) the receiver cannot tell which of them is faulty (each subset of 5
    has one redundancy) and the alarm stands instead: never a wrong exclusion."""
    out, s = _run(tmp_path, monitor, *PR, STEP, "duration_s=170", *MONITORS[monitor])
    block = s["integrity"]
    assert block["source"] == ("filter" if monitor == "separation" else monitor)
    f = block["faults"][0]
    assert f["time_to_detect_s"] is not None and f["time_to_detect_s"] <= 1.0, f
    assert block["excluded_prns"] == [10]
    r = _rows(out)
    during = (r["t_s"] >= 100) & (r["t_s"] <= 150)
    excluded, alarm = r["excluded"] == "10", r["alarm"] == 1
    assert (excluded | alarm)[during].all() and excluded[during].mean() > 0.6
    assert not (excluded | alarm)[r["t_s"] < 100].any()
    if monitor != "separation":          # (its exclusion holds EXCLUDE_S, past the fault's end)
        assert not (excluded | alarm)[r["t_s"] > 150].any()
    if monitor == "receiver":
        assert (r["sats"][alarm] == 6).all()
    assert r["hpe_m"][during & excluded].max() < 3.0      # excluded: the 50 m never reaches the position
    assert block["misleading_epochs"] == 0


def test_without_exclusion_the_step_alarms_and_a_monitoring_loose_filter_refuses_those_fixes(tmp_path):
    out, s = _run(tmp_path, "nofde", *PR, STEP, "duration_s=170", "integrity.fde=false", "filter.integrity=innovation")
    assert s["integrity"]["alarms"] == 51 and s["integrity"]["exclusion_epochs"] == 0
    g = np.genfromtxt(out / "gnss.csv", delimiter=",", names=True)
    faulty = (g["t_s"] >= 100) & (g["t_s"] <= 150)
    assert (g["valid"][faulty] == 0).all() and (g["valid"][~faulty] == 1).all()


@pytest.mark.parametrize("monitor", MONITORS)
def test_a_ramp_is_detected_before_its_error_exceeds_the_protection_level(tmp_path, monitor):
    out, s = _run(tmp_path, monitor, *PR, RAMP14, "duration_s=190", *MONITORS[monitor])
    f = s["integrity"]["faults"][0]
    assert s["integrity"]["excluded_prns"] == [14], s["integrity"]
    assert f["time_to_detect_s"] is not None and f["time_to_detect_s"] < 20.0, f     # README: 8-13 s
    assert f["error_exceeded_hpl_before"] is False
    assert s["integrity"]["misleading_epochs"] == 0


@pytest.mark.slow
def test_solution_separation_without_faults_bounds_the_error_and_its_exclusion_moves_to_the_sub_filter(tmp_path):
    """Fault-free over the default flight (its 60 s outage: the levels grow, the sub-filters
    coast with the main one): no misleading epoch and no detection; with the ramp, the
    estimate after the exclusion is the sub-filter's, nearer the truth than before it."""
    out, s = _run(tmp_path, "clean", *PR, *MONITORS["separation"])
    b = s["integrity"]
    assert b["misleading_epochs"] == 0 and b["alarms"] == 0 and b["exclusion_epochs"] == 0, b
    r = _rows(out)
    assert (r["hpl_m"] > r["hpe_m"]).all() and np.nanmax(r["test"]) < 1.0
    out, s = _run(tmp_path, "ramp", *PR, RAMP14, "duration_s=190", *MONITORS["separation"])
    r = _rows(out)
    k = int(np.argmax(r["excluded"] == "14"))
    assert r["hpe_m"][k] < r["hpe_m"][k - 1], (r["hpe_m"][k - 3:k + 3], r["t_s"][k])


@pytest.mark.slow
def test_the_shipped_ramp_fault_scenario_detects_on_the_approach(tmp_path):
    out = tmp_path / "ramp"
    p = harness("run", str(RAMP), "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    for block in (s["integrity"], s["integrity"]["receiver"]):
        f = block["faults"][0]
        assert f["time_to_detect_s"] is not None and not f["error_exceeded_hpl_before"], block
        assert block["misleading_epochs"] == 0 and block["hazardous_epochs"] == 0
    assert (out / "plots" / "stanford.png").stat().st_size > 10000
    assert s["faults"][0]["applied_samples"] > 60


# ---------------------------------------------------------------- what is injected
def test_faults_csv_and_the_pseudoranges_hold_what_was_injected(tmp_path):
    out, s = _run(tmp_path, "f", *PR, STEP, "duration_s=160",
                  "imu.faults=[{sensor: accel, axis: y, kind: step, start_s: 120, end_s: 121, size: 0.3}]")
    f = np.genfromtxt(out / "faults.csv", delimiter=",", names=True)
    g = f[f["fault"] == 0]
    assert np.array_equal(g["t_s"], np.arange(100.0, 151.0)) and (g["error"] == 50.0).all()
    a = f[f["fault"] == 1]
    assert a.size == 101 and np.allclose(a["error"], 0.3)
    raw = np.genfromtxt(out / "gnss_raw.csv", delimiter=",", names=True)
    sat = (raw["prn"] == 10) & (raw["mask"] == 0)
    resid = (raw["pseudorange_m"] - raw["range_m"] - raw["clock_bias_m"] - raw["iono_m"] - raw["tropo_m"])[sat]
    on = (raw["t_s"][sat] >= 100) & (raw["t_s"][sat] <= 150)
    assert abs(resid[on].mean() - 50.0) < 0.3 and abs(resid[~on].mean()) < 0.3
    assert [x["applied_samples"] for x in s["faults"]] == [51, 101]


def test_a_fault_on_a_satellite_never_measured_is_warned(tmp_path):
    out = tmp_path / "w"
    p = harness("run", "--out", str(out), "--quiet", "--no-plots", "--set", PR[0], "--set", "duration_s=30", "--set",
                "gnss.faults=[{prn: 5, kind: step, start_s: 10, size_m: 50}]")
    assert p.returncode == 0 and "gnss.faults[0]: PRN 5 was not measured" in p.stderr, p.stderr
    p = harness("run", str(RAMP), "--out", str(tmp_path / "short"), "--quiet", "--no-plots", "--duration", "20")
    assert p.returncode == 0 and "gnss.faults[0]: starts at 440 s, after the run's end (20 s)" in p.stderr, p.stderr


def test_imu_fault_kinds_change_the_increments_as_specified():
    dt = 0.01
    t = np.arange(1, 401) * dt
    base = np.column_stack([np.sin(t), np.cos(t), t]) * dt
    kinds = [dict(kind="step", size=0.2), dict(kind="scale", size=0.5), dict(kind="spikes", size=3.0, period_s=0.5),
             dict(kind="stuck", size=0.0)]

    class F:
        def __init__(self, **k):
            self.sensor, self.axis, self.start_s, self.end_s, self.period_s = "gyro", "y", 1.0, 3.0, 1.0
            self.__dict__.update(k)

    for k in kinds:
        dth, dv = base.copy(), base.copy()
        rec = Record()
        faults = ImuFaults([F(**k)], dt, rec)
        for lo in range(0, 400, 64):                  # chunk by chunk, as the feed gives them
            faults.apply(t[lo:lo + 64], dth[lo:lo + 64], dv[lo:lo + 64])
        on = (t >= 1.0 - 1e-9) & (t <= 3.0 + 1e-9)
        assert np.array_equal(dth[~on], base[~on]) and np.array_equal(dth[:, [0, 2]], base[:, [0, 2]])
        assert np.array_equal(dv, base)
        y, y0 = dth[on, 1], base[on, 1]
        if k["kind"] == "step":
            assert np.allclose(y - y0, 0.2 * dt)
        elif k["kind"] == "scale":
            assert np.allclose(y, 1.5 * y0)
        elif k["kind"] == "spikes":
            hit = np.flatnonzero(~np.isclose(y, y0))
            assert np.allclose(t[on][hit], [1.0, 1.5, 2.0, 2.5, 3.0]) and np.allclose((y - y0)[hit], 3.0 * dt)
        else:
            assert np.all(y == base[np.argmax(on) - 1, 1])
        assert rec.take().shape[0] == on.sum()


@pytest.mark.slow
@pytest.mark.parametrize("fault", [
    "{sensor: gyro, axis: z, kind: step, start_s: 100, end_s: 130, size: 0.01}",
    "{sensor: accel, axis: x, kind: spikes, start_s: 100, end_s: 130, size: 200, period_s: 5}",
    "{sensor: gyro, axis: z, kind: stuck, start_s: 100, end_s: 130}",
    "{sensor: gyro, axis: z, kind: scale, start_s: 100, end_s: 130, size: 0.5}",
])
def test_each_imu_fault_moves_the_estimate_and_the_innovation_monitor_flags_it(tmp_path, fault):
    """The default flight is in its first turn from 100 s (gyro z near 0.06 rad/s): each fault
    makes the tight filter's innovations fail where none did before."""
    base, _ = _run(tmp_path, "clean", *PR, "filter.coupling=tight", "filter.integrity=innovation", "duration_s=140")
    out, s = _run(tmp_path, "fault", *PR, "filter.coupling=tight", "filter.integrity=innovation", "duration_s=140",
                  f"imu.faults=[{fault}]")
    r = _rows(out)
    flagged = (r["excluded"] != "") | (r["alarm"] == 1)
    assert not flagged[r["t_s"] < 100].any()
    assert flagged[(r["t_s"] >= 100) & (r["t_s"] <= 131)].any()
    e0 = np.genfromtxt(base / "errors.csv", delimiter=",", names=True)
    e1 = np.genfromtxt(out / "errors.csv", delimiter=",", names=True)
    w = (e0["t_s"] >= 100) & (e0["t_s"] <= 131)
    assert np.abs(e1["err_yaw_deg"][w] - e0["err_yaw_deg"][w]).max() + \
        np.hypot(e1["err_vn_mps"][w] - e0["err_vn_mps"][w], e1["err_ve_mps"][w] - e0["err_ve_mps"][w]).max() > 0.05


# ---------------------------------------------------------------- refused where they cannot act
@pytest.mark.parametrize("sets, key, allowed", [
    (["gnss.faults=[{prn: 3, kind: step, start_s: 1, size_m: 5}]"], "gnss.faults", "gnss.mode pseudorange"),
    (["filter.integrity=innovation"], "filter.integrity", "gnss.mode pseudorange"),
    ([*PR, "filter.integrity=solution_separation"], "filter.integrity", "give filter.coupling tight"),
    ([*PR, "filter.coupling=tight", "filter.integrity=solution_separation", "filter.zupt=true"], "filter.integrity",
     "allowed with it: filter.zupt false"),
    ([*PR, "filter.coupling=tight", "filter.integrity=solution_separation", "filter.smoother=rts"], "filter.integrity",
     "filter.smoother none"),
    ([*PR, "filter.coupling=tight", "filter.integrity=solution_separation", "gnss.pseudorange.multipath_sigma_m=1"],
     "filter.integrity", "filter.gnss_correlated white"),
    (["integrity.p_fa=0.01"], "integrity.p_fa", "gnss.mode pseudorange"),
    ([*PR, "gnss.faults=[{prn: 3, kind: ramp, start_s: 1, size_m: 5}]"], "gnss.faults", "rate_mps"),
    ([*PR, "gnss.faults=[{kind: step, start_s: 1, size_m: 5}]"], "gnss.faults", "prn"),
    ([*PR, "gnss.faults=[{prn: 3, kind: clock_jump, start_s: 1, size_m: 5}]"], "gnss.faults", "no prn"),
    (["imu.faults=[{sensor: gyro, axis: x, kind: stuck, start_s: 1, size: 2}]"], "imu.faults", "no size"),
    (["imu.faults=[{sensor: gyro, axis: x, kind: step, start_s: 5, end_s: 2, size: 2}]"], "imu.faults", "after"),
])
def test_fault_and_integrity_keys_are_refused_where_they_cannot_act(sets, key, allowed):
    args = [a for s in sets for a in ("--set", s)]
    assert_one_line_error(harness("run", *args, "--quiet", "--no-plots"), "--set ", key, allowed)


def test_imu_faults_are_refused_for_a_recorded_log():
    p = harness("run", str(ROOT / "scenarios" / "data" / "px4-sitl.yaml"), "--quiet", "--no-plots", "--set",
                "imu.faults=[{sensor: gyro, axis: x, kind: step, start_s: 1, size: 0.1}]")
    assert_one_line_error(p, "--set ", "imu.faults", "recorded log")


def test_a_clock_jump_moves_every_pseudorange_and_no_snapshot_test_can_see_it(tmp_path):
    out, s = _run(tmp_path, "clk", *PR, "duration_s=80",
                  "gnss.faults=[{kind: clock_jump, start_s: 40, size_m: 300}]")
    raw = np.genfromtxt(out / "gnss_raw.csv", delimiter=",", names=True)
    m = raw["mask"] == 0
    d = (raw["pseudorange_m"] - raw["range_m"] - raw["clock_bias_m"] - raw["iono_m"] - raw["tropo_m"])[m]
    on = raw["t_s"][m] >= 40
    assert abs(d[on].mean() - 300.0) < 0.2 and abs(d[~on].mean()) < 0.2
    assert s["integrity"]["alarms"] == 0 and s["integrity"]["exclusion_epochs"] == 0     # a common bias is the clock's
    assert s["integrity"]["hpe_max_m"] < 3.0


@pytest.mark.slow
def test_a_campaign_of_100_seeds_pools_the_integrity_and_solution_separation_never_misleads(tmp_path):
    """100 seeds of the default flight's first 120 s, tightly coupled with solution
    separation, no fault: no epoch of the 100 runs with the error beyond its protection level,
    detections no more frequent than p_fa (the test at p_fa / N per sub-filter is conservative,
    and a filter's epochs are not independent: only the upper side is a test), the campaign's
    Stanford diagram."""
    out = tmp_path / "mc"
    p = harness("montecarlo", "--runs", "100", "--workers", "2", "--out", str(out), "--quiet", "--set", PR[0],
                "--set", "filter.coupling=tight", "--set", "filter.integrity=solution_separation", "--set",
                "duration_s=120", "--set", "integrity.p_fa=0.01")
    assert p.returncode == 0, p.stderr[-2000:]
    m = json.loads((out / "montecarlo.json").read_text())
    i = m["integrity"]
    assert i["runs"] == 100 and i["epochs"] >= 100 * 115, i
    assert i["misleading_epochs"] == 0 and i["runs_misleading"] == 0, i
    assert i["detection_interval_95"][0] <= i["p_fa"], i
    assert (out / "stanford.png").stat().st_size > 10000
    assert "integrity: " in p.stdout and "integrity: detections" not in p.stderr, p.stderr


def test_a_campaigns_integrity_warns_of_misleading_epochs_and_of_detections_off_p_fa():
    def block(source, detections, mi=0):
        return {"source": source, "epochs": 1000, "tested_epochs": 1000, "detections": detections, "alarms": 0,
                "exclusion_epochs": 0, "misleading_epochs": mi, "hazardous_epochs": 0, "available_fraction": 1.0,
                "p_fa": 0.01, "p_md": 0.001}
    quiet = integrity.campaign([block("receiver", 10)] * 10, faulted=False)
    assert quiet["p_fa_inside"] and integrity.campaign_warnings(quiet, False) == []
    few = integrity.campaign([block("receiver", 2)] * 10, faulted=False)
    assert "against p_fa 0.01" in integrity.campaign_warnings(few, False)[0]
    assert integrity.campaign_warnings(integrity.campaign([block("filter", 2)] * 10, faulted=False), False) == []
    many = integrity.campaign([block("filter", 30)] * 10, faulted=False)
    assert "against p_fa 0.01" in integrity.campaign_warnings(many, False)[0]
    bad = integrity.campaign([block("filter", 10, mi=3)] + [block("filter", 10)] * 9, faulted=False)
    assert bad["runs_misleading"] == 1 and "3 epochs in 1 of 10 runs" in integrity.campaign_warnings(bad, False)[0]
