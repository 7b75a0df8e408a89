"""A newcomer's first commands, as typed: the bundled default gives way to a --set that changes
the source or the script, an error names the user's own --set (never a file the user did not
name) with a "did you mean", the first run says it compiles, logs get no carriage returns,
--quiet is quiet, montecarlo takes --duration."""
import json
import subprocess
import sys

from conftest import ROOT, assert_one_line_error, harness

QUICK = ["--duration", "2", "--no-plots", "--quiet"]


def test_the_bundled_defaults_flight_plan_gives_way_to_a_static_or_scripted_truth(tmp_path):
    r = harness("run", "--set", "truth.source=static", *QUICK, "--out", str(tmp_path / "static"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = harness("run", "--set", "truth.script=scripts/c1723.xml", *QUICK, "--out", str(tmp_path / "script"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "script/summary.json").read_text())
    assert s["imu_rate_hz"] == 60.0 and s["truth_rate_hz"] == 120.0      # the default's 100 Hz gave way


def test_a_key_the_user_wrote_that_cannot_act_is_still_refused_naming_the_set(tmp_path):
    r = harness("run", "--set", "truth.source=static", "--set", "truth.manoeuvres=[{type: hold, duration_s: 5}]",
                *QUICK, cwd=tmp_path)
    assert_one_line_error(r, "--set truth.manoeuvres=[{type: hold, duration_s: 5}]", "truth.manoeuvres",
                          "only flown with truth.source jsbsim")
    # a shipped scenario the user named keeps its keys: its words name the file
    r = harness("run", str(ROOT / "scenarios/circuit.yaml"), "--set", "truth.source=static", *QUICK, cwd=tmp_path)
    assert_one_line_error(r, "circuit.yaml", "truth.", "")


def test_errors_in_a_set_name_the_set_and_suggest_the_near_miss(tmp_path):
    cases = [("imu.grde=tactical", "imu.grde: unknown key", "did you mean 'grade'?"),
             ("imu.grade=Tactical", "imu.grade:", "did you mean 'tactical'?"),
             ("imu.grade=tactcal", "imu.grade:", "did you mean 'tactical'?"),
             ("truth.manoeuvres=[{type: trun, heading_deg: 10}]", "manoeuvre type 'trun'", "did you mean 'turn'?"),
             ("filter.modle=psi15", "filter.modle: unknown key", "did you mean 'model'?")]
    for kv, words, hint in cases:
        r = harness("run", "--set", kv, *QUICK, cwd=tmp_path)
        assert_one_line_error(r, f"--set {kv.split('=')[0]}", words, hint)
        assert "default.yaml" not in r.stderr, r.stderr
    # nothing near: no suggestion
    r = harness("run", "--set", "imu.zzzz=1", *QUICK, cwd=tmp_path)
    assert_one_line_error(r, "--set imu.zzzz=1", "unknown key", "allowed:")
    assert "did you mean" not in r.stderr


def test_the_first_run_of_an_installation_says_it_compiles(tmp_path):
    code = "from harness.build import kernels_cached; print(kernels_cached())"
    cold = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={"NUMBA_CACHE_DIR": str(tmp_path / "empty"), "PATH": "/usr/bin:/bin"}).stdout.strip()
    assert cold == "False"
    code = "import harness.outputs.sinks as s; s.Progress(10.0, 'x', compiling=True)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "first run of this installation: compiling the kernels" in r.stderr and "\r" not in r.stderr


def test_a_log_gets_plain_progress_lines_and_no_carriage_returns(tmp_path):
    r = harness("run", "--duration", "40", "--no-plots", "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr and "\r" not in r.stdout
    assert "default: 25% (" in r.stderr and "x real time)" in r.stderr, r.stderr


def test_montecarlo_takes_a_duration_and_quiet_is_quiet(tmp_path):
    r = harness("montecarlo", "--runs", "2", "--workers", "1", "--duration", "4", "--quiet", "--set",
                "gnss.outages=[]", "--out", str(tmp_path / "mc"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stderr == "", r.stderr                   # no Dask chatter, no progress, no warnings
    m = json.loads((tmp_path / "mc/montecarlo.json").read_text())
    assert m["runs"] == 2 and m["duration_s"] == 4.0
