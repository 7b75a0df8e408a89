"""The command as a newcomer meets it: --out never loses a file, bad --set indices and bad YAML are
one line, warnings say when a flight is not what was asked, Monte Carlo's figures agree with its
JSON, harness check finds its goldens from anywhere."""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, assert_one_line_error, harness

QUICK = ["--duration", "3", "--quiet", "--no-plots"]


def test_out_never_replaces_a_file_the_working_folder_or_the_scenario(tmp_path):
    base = tmp_path / "base.yaml"
    shutil.copy(ROOT / "scenarios/default.yaml", base)
    before = base.read_text()
    # the scenario file itself, the working folder, a parent of it, the scenario's folder
    for out, words in (("base.yaml", "is a file"), (".", "working folder"), ("..", "working folder"),
                       (str(tmp_path), "working folder")):
        p = harness("run", "base.yaml", "--out", out, *QUICK, cwd=tmp_path)
        assert_one_line_error(p, "--out", out, words)
    sub = tmp_path / "sub"
    sub.mkdir()
    shutil.copy(base, sub / "s.yaml")
    assert_one_line_error(harness("run", str(sub / "s.yaml"), "--out", str(sub), *QUICK), "--out", str(sub), "holds")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "n.txt").write_text("mine")
    assert_one_line_error(harness("run", "base.yaml", "--out", "notes", *QUICK, cwd=tmp_path), "--out", "notes",
                          "not a harness run")
    # nothing was replaced, and no hidden temporary folder is left behind
    assert base.read_text() == before and (tmp_path / "notes" / "n.txt").read_text() == "mine"
    assert not [x for x in tmp_path.rglob(".*tmp-*")]
    # a run folder is replaced as before
    assert harness("run", "base.yaml", "--out", "runs/a", *QUICK, cwd=tmp_path).returncode == 0
    assert harness("run", "base.yaml", "--out", "runs/a", *QUICK, cwd=tmp_path).returncode == 0


def test_an_out_that_cannot_be_written_fails_before_the_run(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = harness("run", "--out", str(blocker / "run"), "--duration", "600", "--quiet", "--no-plots")
    assert_one_line_error(p, "--out", str(blocker / "run"), "cannot be written")


@pytest.mark.parametrize("kv,words", [("truth.manoeuvres.15.bank_deg=10", "no item 15"),
                                      ("truth.manoeuvres.first.x=1", "not an index"),
                                      ("seed.x=1", "not a section")])
def test_bad_set_paths_are_one_line(tmp_path, kv, words):
    p = harness("run", "--set", kv, *QUICK, "--out", str(tmp_path / "o"))
    assert_one_line_error(p, "--set", kv.split("=")[0], words)


def test_empty_scenarios_and_yaml_syntax_errors_are_one_line(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert_one_line_error(harness("validate", str(empty)), empty, "empty", "mapping")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ntruth: {source: static\nimu: {}\n")
    assert_one_line_error(harness("validate", str(bad)), bad, "line 3", "column")


@pytest.mark.slow
def test_a_flight_that_is_not_what_was_asked_warns(tmp_path):
    # GIVEN a climb the c172x cannot make (8000 m at 10 m/s), and an outage beyond the run
    p = harness("run", "--out", str(tmp_path / "o"), "--quiet", "--no-plots", "--duration", "400",
                "--set", "truth.manoeuvres=[{type: climb, alt_m: 8000, rate_mps: 10}]",
                "--set", "gnss.outages=[{start_s: 500, end_s: 560}]")
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    w = s["warnings"]
    # THEN the run says so on stderr and in summary.json, and the outage has no figure
    assert any("climb to 8000 m at 10 m/s: not reached" in x for x in w), w
    assert any("airspeed fell to" in x and "stall" in x for x in w), w
    assert any("500-560 s lies beyond the end of the run" in x for x in w), w
    assert s["outages"][0]["horiz_drift_max_m"] is None and s["outages"][0]["drift_3d_max_m"] is None
    assert all(f"harness: warning: {x}" in p.stderr for x in w)
    # AND the default flight, which does what it asks, warns of nothing
    q = harness("run", "--out", str(tmp_path / "d"), "--quiet", "--no-plots")
    assert json.loads((tmp_path / "d" / "summary.json").read_text())["warnings"] == [] and "warning" not in q.stderr


def test_the_jet_holds_level_with_its_own_gains_and_a_porpoise_is_flagged(tmp_path):
    # GIVEN the 737 at 9000 m and 250 kt climbing 150 m, then holding level, with its gains and the c172x's
    f = tmp_path / "jet.yaml"
    f.write_text("name: jet\nduration_s: 200\ntruth: {aircraft: 737, initial: {alt_m: 9000, speed_kts: 250}, "
                 "manoeuvres: [{type: climb, alt_m: 9150, rate_mps: 5}, {type: hold, duration_s: 200}]}\n"
                 "imu: {grade: ideal}\ngnss: {enabled: false}\nfilter: {model: none}\n")
    own = harness("run", str(f), "--out", str(tmp_path / "own"), "--quiet", "--no-plots")
    assert own.returncode == 0, own.stderr
    (tmp_path / "aircraft" / "737").mkdir(parents=True)
    (tmp_path / "aircraft" / "737" / "harness.yaml").write_text("autopilot: {}\n")    # the default gains
    dflt = harness("run", str(f), "--out", str(tmp_path / "dflt"), "--quiet", "--no-plots")
    assert dflt.returncode == 0, dflt.stderr
    truth = {k: np.loadtxt(tmp_path / k / "truth.csv", delimiter=",", skiprows=1) for k in ("own", "dflt")}
    # THEN with its own gains the hold is steady, with the others it porpoises and the run says so
    swing = {k: np.ptp(v[v[:, 0] > 120, 8]) for k, v in truth.items()}     # pitch over the last 80 s
    assert swing["own"] < 1.0 and swing["dflt"] > 5.0, swing
    warns = {k: json.loads((tmp_path / k / "summary.json").read_text())["warnings"] for k in ("own", "dflt")}
    assert warns["own"] == [] and any("pitch oscillates" in x for x in warns["dflt"]), warns


@pytest.mark.slow
def test_montecarlo_prints_its_json_figures_and_does_not_count_reused_runs(tmp_path):
    args = ["montecarlo", "--runs", "2", "--workers", "1", "--quiet", "--no-plots", "--out", str(tmp_path / "mc"),
            "--set", "duration_s=20", "--set", "gnss.outages=[{start_s: 30, end_s: 40}]"]
    p = harness(*args)
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    assert f"2 runs in {m['wall_s']:.1f} s" in p.stdout, p.stdout
    # the line gives the per-epoch test beside the time-averaged NEES; --no-plots draws nothing
    assert f"in its per-epoch band at {m['nees_epochs_in_band']:.3f} of {m['nees_epochs']} epochs" in p.stdout
    assert not list((tmp_path / "mc").glob("*.png"))
    assert m["outages"][0]["horiz_drift_max_m"]["mean"] is None           # beyond the 20 s runs: nothing to measure
    # AND started again with every run stored, it reuses them and starts no workers
    again = harness(*args)
    assert again.returncode == 0 and "0 runs in" in again.stdout and "2 reused" in again.stdout, again.stdout
    assert "no workers started" in again.stdout, again.stdout


def test_check_finds_its_goldens_from_another_folder(tmp_path):
    p = harness("check", str(ROOT / "scenarios/scripts"), "--jobs", "2", cwd=tmp_path)
    assert p.returncode == 0 and "all 3 scenarios hold" in p.stdout, p.stdout + p.stderr


def test_unknown_values_are_empty_fields(tmp_path):
    assert harness("run", "--out", str(tmp_path / "o"), "--duration", "20", "--quiet", "--no-plots",
                   "--set", "gnss.outages=[{start_s: 5, end_s: 8}]", "--set", "filter.model=none").returncode == 0
    gnss = (tmp_path / "o" / "gnss.csv").read_text()
    nav = (tmp_path / "o" / "nav.csv").read_text().splitlines()
    assert "nan" not in gnss and "6.0000,0,,,,,," in gnss
    assert nav[1].endswith(",,,,,,,,,")                   # a free INS has no sigmas


@pytest.mark.parametrize("text,key,words", [
    ("duration_s: .inf\n", "duration_s", "finite"), ("duration_s: .nan\n", "duration_s", "finite"),
    ("duration_s: true\n", "duration_s", "boolean"), ("seed: false\n", "seed", "boolean"),
    ("imu: {lever_arm_m: [.nan, 0, 0]}\n", "imu.lever_arm_m", "finite"),
    ("gnss: {outliers: {every_s: .inf}}\n", "gnss.outliers.every_s", "finite"),
    ("imu: {gyro: {noise_dph_rthz: [1, true, 1]}}\n", "imu.gyro.noise_dph_rthz", "boolean"),
    ("truth: {manoeuvres: [{type: climb, alt_m: .nan}]}\n", "truth.manoeuvres.0", "finite"),
])
def test_numbers_are_finite_and_never_booleans(tmp_path, text, key, words):
    f = tmp_path / "s.yaml"
    f.write_text(text)
    assert_one_line_error(harness("validate", str(f)), f, key, words)


def test_an_infinite_duration_on_the_command_line_is_one_line(tmp_path):
    p = harness("run", "--duration", "inf", "--quiet", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "duration_s" in p.stderr and "finite" in p.stderr and "Traceback" not in p.stderr


def test_wall_s_is_the_whole_command_and_summary_json_the_last_file(tmp_path):
    """summary.json's wall_s runs from the process's start (imports included) to summary.json,
    written last (after every CSV and the plots); loop_s is the loop alone, a part of it. No
    clock is compared with another process's (timings are benchmarks' business)."""
    out = tmp_path / "run"
    p = harness("run", "--duration", "5", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert 0 < s["loop_s"] < s["wall_s"]
    assert s["speed_x_realtime"] == pytest.approx(s["duration_s"] / s["wall_s"], abs=0.006)     # rounded to 0.01
    others = [f.stat().st_mtime_ns for f in out.rglob("*") if f.is_file() and f.name != "summary.json"]
    assert any(f.suffix == ".png" for f in out.rglob("*"))
    assert (out / "summary.json").stat().st_mtime_ns >= max(others)


def test_a_run_leaves_nothing_in_the_temporary_folder(tmp_path):
    # GIVEN an empty temporary folder for the command (JSBSim's output directives create files as models load)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp), PYTHONWARNINGS="ignore")
    p = subprocess.run([sys.executable, "-m", "harness", "run", "--duration", "3", "--quiet", "--no-plots",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    # THEN nothing of it is left there
    assert sorted(x.name for x in tmp.iterdir()) == []
