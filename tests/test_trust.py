"""Figures a user can trust: a run that is wrong says so (input plausibility before the first
step, the consistency watchdog while graded, ``--strict``), and every figure is what its name
says (the clocks named, a partial outage marked, gnss.csv holding the fix the filter started
from, the configuration in the summary and in comparison.md)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import ROOT, assert_one_line_error, harness

COLUMNS = "{t: t_s, wx: wx_radps, wy: wy_radps, wz: wz_radps, fx: fx_mps2, fy: fy_mps2, fz: fz_mps2}"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The default flight's first 120 s, written by a run and read back as a recorded log (its
    imu.csv as a CSV log, its truth.csv as the reference, its gnss.csv as the GNSS file), plus
    a copy of its IMU log with the rates in deg/s."""
    d = tmp_path_factory.mktemp("recorded")
    p = harness("run", "--duration", "120", "--no-plots", "--quiet", "--set", "gnss.outages=[]", "--out",
                str(d / "flight"))
    assert p.returncode == 0, p.stderr
    imu = np.genfromtxt(d / "flight" / "imu.csv", delimiter=",", names=True)
    a = np.column_stack([imu[c] for c in imu.dtype.names])
    a[:, 1:4] = np.degrees(a[:, 1:4])
    np.savetxt(d / "imu_degps.csv", a, delimiter=",", header=",".join(imu.dtype.names), comments="", fmt="%.10g")
    (d / "rec.yaml").write_text(f"name: rec\nduration_s: 120\ntruth: {{source: recorded, file: flight/truth.csv}}\n"
                                f"imu: {{file: flight/imu.csv, format: csv, columns: {COLUMNS}}}\n"
                                "gnss: {file: flight/gnss.csv}\n")
    return d


def _run(folder, *sets, out="o", strict=False):
    args = [a for s in sets for a in ("--set", s)]
    p = harness("run", str(folder / "rec.yaml"), *args, "--no-plots", "--quiet", "--out", str(folder / out),
                *(["--strict"] if strict else []))
    return p, [ln for ln in p.stderr.splitlines() if ln.startswith("harness: warning:")]


def test_a_correct_recorded_log_gives_no_warning_and_strict_exits_0(recorded):
    p, warned = _run(recorded, strict=True)
    assert p.returncode == 0 and not warned, p.stderr


@pytest.mark.parametrize("sets, key, says", [
    (["imu.file=imu_degps.csv"], "imu.units.rate", "likely deg/s declared as rad/s"),
    (["imu.units.accel=g"], "imu.units.accel", "likely m/s^2 declared as g"),
    (["imu.time_offset_s=0.2"], "imu.time_offset_s", "add about -0.20 s"),
])
def test_unit_and_time_mistakes_are_warned_naming_the_key(recorded, sets, key, says):
    """They finished with exit 0 and no warning: NEES 4.4e6 (deg/s as rad/s), 2.1e5 (m/s^2 as g)."""
    p, warned = _run(recorded, *sets)
    assert p.returncode == 0, p.stderr
    first = [w for w in warned if f"warning: {key}:" in w]
    assert first and says in first[0], warned
    assert all(len(w) < 600 for w in warned)
    s = json.loads((recorded / "o" / "summary.json").read_text())
    assert any(w.startswith(f"{key}:") for w in s["warnings"])


@pytest.mark.slow
@pytest.mark.parametrize("mounting", ["[[5, 0, 0]]", "[[0, 5, 0]]", "[[0, 0, 5]]"])
def test_a_5_deg_mounting_error_is_warned_naming_the_mounting(recorded, mounting):
    p, warned = _run(recorded, f"imu.mounting_rpy_deg={mounting}")
    assert p.returncode == 0
    assert any("consistency:" in w and "imu.mounting_rpy_deg" in w for w in warned), warned
    s = json.loads((recorded / "o" / "summary.json").read_text())
    assert s["watchdog"]["episodes"] and all(e["worst"] > e["bound"] for e in s["watchdog"]["episodes"])
    # --strict: the same run exits 3, its outputs written
    p, _ = _run(recorded, f"imu.mounting_rpy_deg={mounting}", out="strict", strict=True)
    assert p.returncode == 3 and "--strict" in p.stderr.splitlines()[-1]
    assert (recorded / "strict" / "summary.json").is_file()


@pytest.mark.slow
def test_the_drive_is_consistent_on_its_real_data_and_a_wrong_time_offset_is_found(tmp_path):
    """Its reference has no attitude: a 6-dof NEES. It was over-confident (within_3sigma 0.59
    north, NEES 62.9): its RTK reference is the antenna's, graded against the IMU (5 cm apart:
    truth.lever_arm_m), its RTK velocities lag their positions by 0.135 s (gnss.velocity_lag_s:
    auto, found), and the IMU's time offset had been fitted to that lagged course. Now north and
    east are inside 3 sigma at 0.95 of the epochs at least, the NEES inside the 95 % band of one
    epoch's chi-square(6), nothing warned; and a time offset of 0 is found as about +0.2 s."""
    p = harness("run", str(ROOT / "scenarios/data/drive-0708.yaml"), "--no-plots", "--quiet", "--out",
                str(tmp_path / "d"), "--strict")
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    c = s["consistency"]
    assert c["nees_dof"] == 6 and 1.24 < c["nees_mean"] < 14.45, c
    assert min(c["within_3sigma"]["err_n_m"], c["within_3sigma"]["err_e_m"]) >= 0.95, c["within_3sigma"]
    assert s["gnss"]["velocity_lag_s"] == pytest.approx(0.135, abs=0.01) and not s["warnings"], s["warnings"]
    # the lag and the lever arm are each a cause: without either, north falls out of 3 sigma again
    for sets in (["--set", "gnss.velocity_lag_s=0"], ["--set", "truth.lever_arm_m=[0, 0, -0.65]"]):
        q = harness("run", str(ROOT / "scenarios/data/drive-0708.yaml"), "--no-plots", "--quiet", "--out",
                    str(tmp_path / "x"), *sets)
        w = json.loads((tmp_path / "x" / "summary.json").read_text())["consistency"]["within_3sigma"]
        assert q.returncode == 0 and min(w["err_n_m"], w["err_e_m"]) < 0.9, (sets, w)
    p = harness("run", str(ROOT / "scenarios/data/drive-0708.yaml"), "--no-plots", "--quiet", "--duration", "200",
                "--set", "imu.time_offset_s=0", "--out", str(tmp_path / "d0"))
    t = [ln for ln in p.stderr.splitlines() if "imu.time_offset_s" in ln]
    assert t and "early" in t[0] and "add about +0.2" in t[0], p.stderr


def test_gnss_csv_holds_the_fix_the_filter_starts_from(tmp_path):
    p = harness("run", "--duration", "5", "--no-plots", "--quiet", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    g = np.genfromtxt(tmp_path / "o" / "gnss.csv", delimiter=",", names=True)
    nav = np.genfromtxt(tmp_path / "o" / "nav.csv", delimiter=",", names=True)
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["filter_init"].startswith("first GNSS fix")
    assert g["t_s"][0] == 0.0 and g["t_s"][1] == 1.0
    assert g["lat_deg"][0] == nav["lat_deg"][0] and g["alt_m"][0] == nav["alt_m"][0]


@pytest.mark.slow
def test_an_outage_cut_by_the_end_of_the_run_is_partial_and_warned(tmp_path):
    """--duration 300 with the default 300-360 s outage reported a drift of 0.39 m and no warning."""
    p = harness("run", "--duration", "320", "--no-plots", "--set", "filter.model=none", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    o = s["outages"][0]
    assert o["partial"] is True and o["covered_s"] == [300.0, 320.0] and o["horiz_drift_max_m"] is not None
    assert any("cut by the end of the run at 320 s" in w for w in s["warnings"])
    assert "(partial: to 320 s)" in p.stdout
    full = harness("run", "--duration", "370", "--no-plots", "--quiet", "--set", "filter.model=none", "--out",
                   str(tmp_path / "f"))
    assert full.returncode == 0
    f = json.loads((tmp_path / "f" / "summary.json").read_text())["outages"][0]
    assert f["partial"] is False and f["covered_s"] == [300.0, 360.0]


def test_the_summary_names_every_clock_and_the_configuration(tmp_path):
    p = harness("run", "scenarios/sky/partial-blockage.yaml", "--duration", "30", "--no-plots", "--quiet",
                "--set", "filter.coupling=tight", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    timing = [k for k in s if k.endswith("_us")]
    assert timing and all(k.endswith(("_cpu_us", "_wall_us")) for k in timing), timing
    c = s["configuration"]
    assert c["coupling"] == "tight" and c["gnss_mode"] == "pseudorange" and c["sky_masks"] >= 1
    rep = harness("report", str(tmp_path / "o"), "--out", str(tmp_path / "rep"))
    assert rep.returncode == 0, rep.stderr
    assert "tight" in (tmp_path / "rep" / "report.md").read_text()


@pytest.mark.slow
def test_a_sweep_over_the_smoother_gives_different_rows(tmp_path):
    scen = tmp_path / "mc.yaml"
    scen.write_text("name: mc\nduration_s: 60\ngnss: {outages: [{start_s: 30, end_s: 45}]}\n")
    p = harness("montecarlo", str(scen), "--runs", "2", "--workers", "1", "--quiet", "--out", str(tmp_path / "mc"),
                "--sweep", "filter.smoother=none,rts")
    assert p.returncode == 0, p.stderr
    rows = [ln for ln in (tmp_path / "mc" / "comparison.md").read_text().splitlines() if ln.startswith("| filter")]
    assert len(rows) == 2
    cells = [[c.strip() for c in r.split("|")] for r in rows]
    assert cells[0][9:12] == ["-", "-", "-"] and all(c != "-" for c in cells[1][9:12]), rows
    m = json.loads((tmp_path / "mc" / "filter.smoother=rts" / "montecarlo.json").read_text())
    assert m["configuration"]["smoother"] == "rts"


@pytest.mark.slow
def test_windows_outages_sky_masks_and_manoeuvres_have_their_own_figures(tmp_path):
    """The sky mask's loss of fix was no outage: its drift (5.6 m loose, docs/scenarios.md)
    appeared in no output. Every outage, sky mask and grading.windows entry now has a window,
    and each manoeuvre flown its own figures."""
    p = harness("run", "scenarios/sky/partial-blockage.yaml", "--no-plots", "--quiet", "--out", str(tmp_path / "sky"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "sky" / "summary.json").read_text())
    sky = [w for w in s["windows"] if w["kind"] == "sky mask"]
    assert sky and 4.5 < max(w["horiz_drift_max_m"] for w in sky) < 7.0, sky         # docs: 5.6 m loose
    sets = ["--set", "grading.windows=[{name: early, start_s: 10, end_s: 50}, {name: the climb, manoeuvre: 1}, "
            "{name: turn settled, manoeuvre: 2, from_s: 5, to_s: 15}]"]
    p = harness("run", "--duration", "200", "--no-plots", "--quiet", *sets, "--out", str(tmp_path / "w"))
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "w" / "summary.json").read_text())
    w = {x["name"]: x for x in s["windows"]}
    m = s["manoeuvres"]
    assert [x["type"] for x in m[:4]] == ["hold", "climb", "turn", "hold"]
    assert w["early"]["start_s"] == 10.0 and w["early"]["end_s"] == 50.0 and w["early"]["epochs"] == 4001
    assert (w["the climb"]["start_s"], w["the climb"]["end_s"]) == (m[1]["start_s"], m[1]["end_s"])
    assert w["turn settled"]["start_s"] == pytest.approx(m[2]["start_s"] + 5, abs=1e-3)
    assert w["turn settled"]["end_s"] == pytest.approx(m[2]["start_s"] + 15, abs=1e-3)
    for a, b in zip(m, m[1:]):                     # the manoeuvres tile the flight
        assert a["end_s"] == b["start_s"] and a["pos_rms_m"]["horiz"] is not None
    assert m[-1]["end_s"] == pytest.approx(200.0)
    # the same figure two ways: the window of an outage equals the outages block
    p = harness("run", "--duration", "370", "--no-plots", "--quiet", "--out", str(tmp_path / "o"))
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    out = [x for x in s["windows"] if x["kind"] == "outage"][0]
    assert out["horiz_drift_max_m"] == pytest.approx(s["outages"][0]["horiz_drift_max_m"], rel=1e-12)


@pytest.mark.parametrize("windows, key, says", [
    ("[{name: a, start_s: 10, end_s: 5}]", "grading.windows.0.end_s", "not after start_s"),
    ("[{name: a, manoeuvre: 99}]", "grading.windows.0.manoeuvre", "truth.manoeuvres has"),
    ("[{name: a, start_s: 1, end_s: 2}, {name: a, start_s: 3, end_s: 4}]", "grading.windows.1.name", "earlier"),
    ("[{name: a, manoeuvre: 0, start_s: 1}]", "grading.windows.0", "from_s and to_s"),
    ("[{name: a}]", "grading.windows.0", "give start_s and end_s"),
])
def test_bad_windows_are_refused(tmp_path, windows, key, says):
    f = tmp_path / "s.yaml"
    f.write_text(f"grading:\n  windows: {windows}\n")
    p = harness("validate", str(f))
    assert_one_line_error(p, f, key, says)


@pytest.mark.parametrize("plan, key, says", [
    ("[{type: climb, alt_m: 12000}]", "truth.manoeuvres.0.alt_m", "above its ceiling"),
    ("[{type: hold, duration_s: 5}, {type: climb, alt_m: 1500, rate_mps: 15}]", "truth.manoeuvres.1.rate_mps",
     "cannot climb that steeply"),
])
def test_validate_refuses_in_seconds_what_the_aircraft_cannot_fly(tmp_path, plan, key, says):
    f = tmp_path / "s.yaml"
    f.write_text(f"truth:\n  manoeuvres: {plan}\n")
    p = harness("validate", str(f))
    assert_one_line_error(p, f, key, says)


@pytest.mark.slow
def test_compare_overlays_runs_and_tabulates_what_they_varied(tmp_path):
    for c in ("loose", "tight"):
        p = harness("run", "scenarios/sky/partial-blockage.yaml", "--duration", "120", "--no-plots", "--quiet",
                    "--set", f"filter.coupling={c}", "--set", "filter.smoother=rts", "--out", str(tmp_path / c))
        assert p.returncode == 0, p.stderr
    p = harness("compare", str(tmp_path / "loose"), str(tmp_path / "tight"), "--out", str(tmp_path / "cmp"))
    assert p.returncode == 0, p.stderr
    md = (tmp_path / "cmp" / "compare.md").read_text()
    rows = [ln for ln in md.splitlines() if ln.startswith("| sky-partial-blockage")]
    assert len(rows) == 4 and sum("smoothed" in r for r in rows) == 2
    assert any("psi15 loose, smoother rts" in r for r in rows) and any("psi15 tight, smoother rts" in r for r in rows)
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 20000
    one = harness("compare", str(tmp_path / "loose"))
    assert one.returncode == 2 and "at least two" in one.stderr
