"""Hostile input and faults: no value, file, signal, full disk or vanished peer gives a
traceback, a hang, an impossible figure or a stray file.

The fuzz tests (hypothesis, derandomized: the same mutants on every run) mutate one value of the
resolved default scenario, or one row, field or byte of a recorded log, and run what a user
types (``harness validate`` and a short ``harness run``, in-process so that a traceback is an
exception here). Each mutant must end with exit 0, 1 or 2 (never an exception or a hang),
``validate`` must refuse what ``run`` refuses, and a finished run's summary.json must hold no
NaN and no negative RMS, sigma or NEES.
"""
from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from conftest import ROOT, harness, sigint_default, write_bench_imu, write_bench_truth
from harness import cli, config

HANG_S = 120                      # a mutant still running after this is a hang


def fuzz(n):
    """Seeded and bounded: the same n mutants on every run, no example database."""
    return settings(max_examples=n, derandomize=True, deadline=None, database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def _cli(*args):
    """(exit code, stderr) of the CLI run in this process; an exception escapes as a failure."""
    err = io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(HANG_S)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = cli.main([str(a) for a in args])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    return rc, err.getvalue()


def _impossible(summary_text):
    """What no finished run may report: NaN or infinity, a negative RMS, sigma or NEES."""
    if "NaN" in summary_text or "Infinity" in summary_text:
        return "NaN or infinity in summary.json"
    s = json.loads(summary_text)

    def walk(x, key=""):
        if isinstance(x, dict):
            for k, v in x.items():
                yield from walk(v, f"{key}.{k}")
        elif isinstance(x, list):
            for i, v in enumerate(x):
                yield from walk(v, f"{key}.{i}")
        elif isinstance(x, (int, float)) and not isinstance(x, bool) and x < 0:
            if any(w in key for w in ("rms", "nees", "nis", "sig", "max", "drift")):
                yield f"{key} = {x}"
    bad = list(walk(s.get("errors", {}), "errors")) + list(walk(s.get("consistency", {}), "consistency")) + \
        list(walk(s.get("outages", []), "outages"))
    return bad[0] if bad else None


def _check_mutant(folder, scenario, run_s=None):
    """validate, then (when it passes) a short run (at most ``run_s`` seconds of it): exits
    0/1/2 only, validate refuses what run refuses, a finished run's figures are possible."""
    rc_v, err_v = _cli("validate", scenario)
    assert rc_v in (0, 2), err_v
    if rc_v == 2:
        assert len(err_v.strip().splitlines()) == 1, err_v
        return "refused"
    out = folder / "out"
    rc, err = _cli("run", scenario, "--quiet", "--no-plots", "--out", out, *(("--duration", run_s) if run_s else ()))
    assert rc in (0, 1), f"validate said ok, run exited {rc}: {err}"
    if rc == 1:
        assert "run failed" in err and "Traceback" not in err, err
        return "failed"
    bad = _impossible((out / "summary.json").read_text())
    assert bad is None, bad
    return "ran"


# ---------------------------------------------------------------- scenario mutants
def _base_scenario(**truth):
    sc, _ = config.load(None)
    d = config.resolve(sc).model_dump(mode="json")
    d["duration_s"] = 3.0
    d["gnss"]["outages"] = [{"start_s": 1.0, "end_s": 2.0}]
    if truth:
        d["truth"].update(truth)
    return d


BASES = {"flight": _base_scenario(), "bench": _base_scenario(source="static", manoeuvres=[])}


def _leaves(d, pre=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, (*pre, k))
    elif isinstance(d, list) and d and all(isinstance(x, dict) for x in d):
        for i, v in enumerate(d):
            yield from _leaves(v, (*pre, i))
    else:
        yield pre


LEAVES = sorted(set(_leaves(BASES["flight"])), key=str)
NASTY = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e12, -1e12, -1, 0, 1e-300, True, False, None, "", "x" * 300,
         "a\0b", "../..", [], {}, [1, 2], [math.nan, 0, 0], [1e12, 0, 0], [0, 0, 0], [[0, 0, 0]] * 3, "true", 737]
SCALES = [0.0, 1e-9, 1e-3, 0.5, 2.0, 10.0, 1e3, 1e6, -1.0]        # of the value there: in range and out
VALUES = st.one_of(st.sampled_from(NASTY), st.floats(allow_nan=True, allow_infinity=True),
                   st.integers(-10**15, 10**15), st.text(max_size=12),
                   st.sampled_from(SCALES).map(lambda f: ("scale", f)))
SCENARIO_TALLY = {}


def _scaled(v, f):
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, (int, float)):
        return type(v)(v * f) if isinstance(v, float) or f == int(f) else v * f
    return [_scaled(x, f) for x in v] if isinstance(v, list) else v


@pytest.mark.slow
def test_fuzzed_scenarios_never_crash_hang_or_report_the_impossible(tmp_path_factory):
    """600 one-value mutants; what they tried is asserted, not only printed (a fuzzer whose every
    mutant validate refuses would pass either way): at least 300 refused and 60 run."""
    @fuzz(600)
    @given(base=st.sampled_from(sorted(BASES)), leaf=st.sampled_from(LEAVES), value=VALUES)
    def one(base, leaf, value):
        d = copy.deepcopy(BASES[base])
        node = d
        try:
            for k in leaf[:-1]:
                node = node[k]
        except IndexError:
            return                                   # the bench has no manoeuvres to mutate
        if isinstance(value, tuple):
            value = _scaled(node.get(leaf[-1]) if isinstance(node, dict) else None, value[1])
        node[leaf[-1]] = value
        folder = tmp_path_factory.mktemp("mutant")
        f = folder / "s.yaml"
        f.write_text(yaml.safe_dump(d))
        dur = d.get("duration_s")
        long = isinstance(dur, (int, float)) and not isinstance(dur, bool) and dur > 3
        how = _check_mutant(folder, f, run_s=3 if long else None)       # validate sees the whole duration
        SCENARIO_TALLY[how] = SCENARIO_TALLY.get(how, 0) + 1
    one()
    print(f"\nscenario mutants: {SCENARIO_TALLY}")          # measured: 465 refused, 96 ran
    assert SCENARIO_TALLY.get("refused", 0) >= 300 and SCENARIO_TALLY.get("ran", 0) >= 60, SCENARIO_TALLY


# ---------------------------------------------------------------- recorded-file mutants
def _recorded(folder):
    n = 600
    write_bench_imu(folder / "imu.csv", n + 1)
    write_bench_truth(folder / "truth.csv", n + 1)
    t = np.arange(1, 6, 1.0)
    rows = np.column_stack([t, np.ones_like(t), np.full_like(t, 45.0), np.full_like(t, 7.0), np.full_like(t, 100.0),
                            np.zeros((t.size, 3))])
    np.savetxt(folder / "gnss.csv", rows, delimiter=",", comments="", fmt="%.10g",
               header="t_s,valid,lat_deg,lon_deg,alt_m,vn_mps,ve_mps,vd_mps")
    (folder / "rec.yaml").write_text("name: rec\nduration_s: 5\ntruth: {source: recorded, file: truth.csv}\n"
                                     "imu: {file: imu.csv}\ngnss: {file: gnss.csv}\n")
    return folder / "rec.yaml"


FIELD_VALUES = ["nan", "inf", "-inf", "", "abc", "1e300", "-1e300", "1e12", "0x10", "1,2", " ", "NULL", "1e-320"]
OPS = ["field", "truncate", "repeat_row", "swap_rows", "header_only", "bom", "nul", "binary", "drop_column",
       "two_rows", "empty", "crlf", "blank_lines"]
RECORDED_TALLY = {}


def _mutate(path, op, r, c, value, frac):
    text = path.read_text()
    lines = text.splitlines()
    head, rows = lines[0], lines[1:]
    i = 1 + r % len(rows)
    if op == "field":
        f = lines[i].split(",")
        f[c % len(f)] = value
        lines[i] = ",".join(f)
        path.write_text("\n".join(lines) + "\n")
    elif op == "truncate":
        path.write_text(text[:int(len(head) + 1 + frac * (len(text) - len(head) - 1))])
    elif op == "repeat_row":
        lines.insert(i, lines[i])
        path.write_text("\n".join(lines) + "\n")
    elif op == "swap_rows":
        j = 1 + (r + 1) % len(rows)
        lines[i], lines[j] = lines[j], lines[i]
        path.write_text("\n".join(lines) + "\n")
    elif op == "header_only":
        path.write_text(head + "\n")
    elif op == "bom":
        path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    elif op == "nul":
        b = bytearray(text.encode())
        b[int(frac * (len(b) - 1))] = 0
        path.write_bytes(bytes(b))
    elif op == "binary":
        path.write_bytes(np.random.default_rng(r).integers(0, 256, 2000, dtype=np.uint8).tobytes())
    elif op == "drop_column":
        cols = head.split(",")
        k = c % len(cols)
        path.write_text("\n".join(",".join(x for j, x in enumerate(ln.split(",")) if j != k) for ln in lines) + "\n")
    elif op == "two_rows":
        path.write_text("\n".join(lines[:3]) + "\n")
    elif op == "empty":
        path.write_text("")
    elif op == "crlf":
        path.write_text("\r\n".join(lines) + "\r\n")
    elif op == "blank_lines":
        lines.insert(i, "")
        path.write_text("\n".join(lines) + "\n")


@pytest.mark.slow
def test_fuzzed_recorded_files_never_crash_hang_or_report_the_impossible(tmp_path_factory):
    """300 mutants of a recorded log's files; the tally of outcomes asserted."""
    @fuzz(300)
    @given(which=st.sampled_from(["imu.csv", "gnss.csv", "truth.csv"]), op=st.sampled_from(OPS),
           r=st.integers(0, 10_000), c=st.integers(0, 20), value=st.sampled_from(FIELD_VALUES), frac=st.floats(0, 1))
    def one(which, op, r, c, value, frac):
        folder = tmp_path_factory.mktemp("rec")
        scenario = _recorded(folder)
        _mutate(folder / which, op, r, c, value, frac)
        how = _check_mutant(folder, scenario)
        RECORDED_TALLY[how] = RECORDED_TALLY.get(how, 0) + 1
    one()
    print(f"\nrecorded mutants: {RECORDED_TALLY}")          # measured: 227 refused, 73 ran
    assert RECORDED_TALLY.get("refused", 0) >= 150 and RECORDED_TALLY.get("ran", 0) >= 40, RECORDED_TALLY


@pytest.mark.parametrize("which, op, value, says", [
    ("gnss.csv", "field", "nan", "line 3, column lat_deg: nan is not a finite number"),
    ("gnss.csv", "field", "abc", "line 3, column lat_deg: 'abc' is not a number"),
    ("gnss.csv", "field", "", "line 3, column lat_deg: empty in a valid fix"),
    ("gnss.csv", "repeat_row", None, "line 4, column t_s: time stamps not increasing"),
    ("imu.csv", "field", "1e300", "line 3, column wy_radps: 1e+300 rad/s is outside the physical range"),
    ("imu.csv", "field", "inf", "line 3, column wy_radps: inf is not a finite number"),
    ("imu.csv", "header_only", None, "0 data row(s)"),
    ("imu.csv", "two_rows", None, "2 data row(s)"),
    ("imu.csv", "binary", None, "is a text file"),
    ("truth.csv", "truncate", None, "the last line is cut short"),
])
def test_malformed_recorded_files_are_one_line_naming_file_line_and_column(tmp_path, which, op, value, says):
    scenario = _recorded(tmp_path)
    c = {"gnss.csv": 2, "imu.csv": 2, "truth.csv": 0}[which]
    frac = 0.999 if op == "truncate" else 0.5
    if op == "truncate":        # cut inside the last line, after its first field
        text = (tmp_path / which).read_text()
        frac = (len(text) - 20 - len(text.splitlines()[0]) - 1) / (len(text) - len(text.splitlines()[0]) - 1)
    _mutate(tmp_path / which, op, 1, c, value, frac)
    p = harness("run", str(scenario), "--no-plots", "--quiet", "--out", str(tmp_path / "o"))
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and str(tmp_path / which) in lines[0] and says in lines[0], p.stderr


def test_a_byte_order_mark_is_read_as_utf8(tmp_path):
    scenario = _recorded(tmp_path)
    _mutate(tmp_path / "imu.csv", "bom", 0, 0, None, 0)
    p = harness("run", str(scenario), "--no-plots", "--quiet", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr


# ---------------------------------------------------------------- JSBSim's start: initial conditions x environment
AIRCRAFT = ["c172x", "c310", "737", "f16", "B17", "c182"]
START = st.fixed_dictionaries({
    "truth.aircraft": st.sampled_from(AIRCRAFT),
    "truth.initial.alt_m": st.sampled_from([-2000, -500, -100, -5, 0, 5, 10, 20, 500, 3000, 12000, 20000]),
    "truth.initial.on_ground": st.booleans(),
    "truth.initial.lat_deg": st.sampled_from([-89.9, -45.0, 0.0, 45.5, 89.9]),
    "truth.initial.heading_deg": st.sampled_from([0.0, 90.0, 359.9]),
}, optional={
    "truth.initial.speed_kts": st.sampled_from([1, 20, 60, 200, 900, 1500]),
    "truth.environment.wind.speed_mps": st.sampled_from([0.5, 8.0, 30.0, 80.0]),
    "truth.environment.wind.from_deg": st.sampled_from([0.0, 90.0, 359.0]),
    "truth.environment.wind.shear_mps_per_km": st.sampled_from([-20.0, 5.0, 50.0]),
    "truth.environment.turbulence.model": st.sampled_from(["milspec", "tustin"]),
    "truth.environment.atmosphere.delta_t_k": st.sampled_from([-60.0, -20.0, 30.0]),
    "truth.environment.atmosphere.sea_level_pressure_pa": st.sampled_from([80000.0, 108000.0]),
})


@pytest.mark.slow
def test_fuzzed_starts_and_environments_never_crash_jsbsim(tmp_path):
    """Initial conditions crossed with wind, shear, turbulence and the day, on six aircraft, through
    ``harness validate`` (it trims) and a short run, each in a process of its own, so that a crash
    inside JSBSim (a start 500 m under the ground with 8 m/s of wind segfaulted its trim, exit
    139) is a failure here and not the end of the test session. Each start is flown or refused in
    one line; the tally of both is asserted."""
    tally = {}

    @fuzz(40)
    @given(start=START)
    @example(start={"truth.aircraft": "c172x", "truth.initial.alt_m": -500, "truth.initial.on_ground": False,
                    "truth.environment.wind.speed_mps": 8.0})            # found by hand: segfaulted
    @example(start={"truth.aircraft": "c310", "truth.initial.alt_m": -100, "truth.initial.on_ground": False,
                    "truth.environment.wind.speed_mps": 80.0, "truth.environment.wind.from_deg": 359.0,
                    "truth.environment.turbulence.model": "tustin", "truth.initial.speed_kts": 1,
                    "truth.environment.atmosphere.delta_t_k": -20.0})    # found by this fuzz: segfaulted
    def one(start):
        if start.get("truth.initial.on_ground"):
            start = {k: v for k, v in start.items() if k != "truth.initial.speed_kts"}
            start["truth.manoeuvres"] = [{"type": "takeoff"}]
        sets = [a for k, v in start.items() for a in ("--set", f"{k}={json.dumps(v)}")]
        p = harness("run", *sets, "--duration", "4", "--quiet", "--no-plots", "--set", "gnss.outages=[]",
                    "--out", str(tmp_path / "o"), timeout=HANG_S)
        assert p.returncode in (0, 1, 2), f"exit {p.returncode} (a signal: JSBSim crashed) for {start}: {p.stderr[-500:]}"
        assert "Traceback" not in p.stderr and (p.returncode == 0 or len(p.stderr.strip().splitlines()) == 1), p.stderr
        kind = {0: "flew", 1: "failed", 2: "refused"}[p.returncode]
        tally[kind] = tally.get(kind, 0) + 1
    one()
    print(f"\nstarts: {tally}")
    assert tally.get("flew", 0) >= 4 and tally.get("refused", 0) >= 15, tally


# ---------------------------------------------------------------- the Python API's arguments
API_VALUES = [None, 0, -1, 1.5, math.nan, math.inf, True, "", "x", ".", "/", b"x", [], {}, ["a"], [("a", 1)],
              {"imu.grade": "tactical"}, {"nope.key": 1}, {3: 1}, object(), int, print, Path("."), 10**30]
API_ARGS = ["scenario", "overrides", "seed", "duration_s", "out", "plots", "quiet", "mavlink", "tlog", "realtime",
            "navigator", "keep_series"]


@pytest.mark.slow
def test_fuzzed_api_arguments_raise_user_errors_and_lose_nothing(tmp_path, monkeypatch):
    """One or two arguments of ``harness.run`` given a hostile value (13 cases raised ValueError,
    AttributeError or TypeError, and ``out`` replaced whatever folder it named): every call ends
    in a Result or a ``harness.UserError`` / ``RunError`` of one line, and the working folder's
    files are as they were."""
    import harness
    monkeypatch.chdir(tmp_path)
    (tmp_path / "precious.txt").write_text("mine")
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "keep.txt").write_text("mine too")
    before = {p: p.read_bytes() for p in tmp_path.rglob("*.txt")}
    tally = {}

    @fuzz(150)
    @given(args=st.dictionaries(st.sampled_from(API_ARGS), st.sampled_from(API_VALUES), min_size=1, max_size=2))
    def one(args):
        args.setdefault("duration_s", 0.5)
        args.setdefault("plots", False)
        try:
            harness.run(args.pop("scenario", None), **args)
            kind = "ran"
        except (harness.UserError, harness.RunError) as e:
            assert "\n" not in str(e), e
            kind = "refused" if isinstance(e, harness.UserError) else "failed"
        tally[kind] = tally.get(kind, 0) + 1
        assert {p: p.read_bytes() for p in tmp_path.rglob("*.txt")} == before
    one()
    print(f"\nAPI calls: {tally}")
    assert tally.get("refused", 0) >= 80 and tally.get("ran", 0) >= 3, tally


# ---------------------------------------------------------------- validate = what run checks first
@pytest.mark.parametrize("setting, says", [
    ("truth.aircraft=nosuchplane", "unknown aircraft"),
    ("truth.script=missing.xml", "truth.script: file not found"),
    ("truth.initial.speed_kts=5", "does not trim"),
    ("gnss.outages=[{start_s: 0, end_s: 700}]", "cover every fix"),
    ("name=a/b", "not a folder name"),
    ("duration_s=1e12", "less than or equal to 864000"),
    ("gnss.outliers.every_s=1e-9", "at most one outlier per fix"),
])
def test_validate_refuses_what_run_refuses(tmp_path, setting, says):
    d = copy.deepcopy(BASES["flight"])
    k, v = config.parse_overrides([setting])[0]
    node = d
    for part in k.split(".")[:-1]:
        node = node[part]
    node[k.split(".")[-1]] = v
    if k == "truth.script":
        d["truth"]["manoeuvres"] = []
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(d))
    for cmd in (("validate", str(f)), ("run", str(f), "--quiet", "--no-plots", "--out", str(tmp_path / "o"))):
        p = harness(*cmd)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and says in p.stderr, (cmd, p.stderr)


def test_validate_refuses_a_start_the_reference_cannot_give(tmp_path):
    """A recorded reference that ends before the first fix: the start has no attitude to take,
    and validate says so as run does (the navigator's start is part of what validate checks)."""
    scenario = _recorded(tmp_path)
    lines = (tmp_path / "truth.csv").read_text().splitlines()
    (tmp_path / "truth.csv").write_text("\n".join(lines[:60]) + "\n")
    for cmd in (("validate", str(scenario)), ("run", str(scenario), "--quiet", "--no-plots", "--out", str(tmp_path / "o"))):
        p = harness(*cmd)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, (cmd, p.stderr)
        assert "takes the attitude from truth, which has none here" in p.stderr, p.stderr


def test_validate_and_allan_on_a_binary_file_are_one_line(tmp_path):
    f = tmp_path / "junk.yaml"
    f.write_bytes(bytes(range(256)) * 4)
    for cmd in (("validate", str(f)), ("allan", str(f))):
        p = harness(*cmd)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr


# ---------------------------------------------------------------- faults while writing
def _wait_for(cond, what, timeout=120):
    """Poll a condition (never a fixed sleep standing in for one); fail after ``timeout``."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _temporaries(parent, name):
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


def _start_run(out, *extra, duration_s=600):
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.Popen([sys.executable, "-m", "harness", "run", "--duration", str(duration_s), "--quiet",
                             "--no-plots", "--out", str(out), *extra], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _writing(parent, name):
    """True once a run's temporary folder has its first CSV rows on disk."""
    for p in parent.glob(f".{name}.tmp-*"):
        f = p / "nav.csv"
        if f.exists() and f.stat().st_size > 0:
            return True
    return False


def _previous_run(out):
    assert harness("run", "--duration", "2", "--quiet", "--no-plots", "--out", str(out)).returncode == 0
    return (out / "summary.json").read_text()


def test_sigterm_while_writing_cleans_up_like_ctrl_c(tmp_path):
    out = tmp_path / "run"
    before = _previous_run(out)
    p = _start_run(out)
    _wait_for(lambda: _writing(tmp_path, "run"), "the run to start writing")
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=HANG_S)
    assert p.returncode == 143, err
    assert len(err.strip().splitlines()) == 1 and "terminated" in err and "Traceback" not in err, err
    assert _temporaries(tmp_path, "run") == []
    assert (out / "summary.json").read_text() == before


def test_a_killed_runs_temporary_folder_is_removed_by_the_next_run(tmp_path):
    out = tmp_path / "run"
    p = _start_run(out)
    _wait_for(lambda: _writing(tmp_path, "run"), "the run to start writing")
    p.kill()
    p.communicate(timeout=HANG_S)
    left = _temporaries(tmp_path, "run")
    assert left and all(f".run.tmp-{p.pid}-" in x for x in left), left
    q = harness("run", "--duration", "2", "--quiet", "--no-plots", "--out", str(out))
    assert q.returncode == 0, q.stderr
    assert "removed 1 temporary folder(s) of a killed run" in q.stderr, q.stderr
    assert _temporaries(tmp_path, "run") == []


def test_two_runs_into_one_folder_leave_one_whole_run(tmp_path):
    out = tmp_path / "run"
    _previous_run(out)
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    procs = [subprocess.Popen([sys.executable, "-m", "harness", "run", "--duration", str(d), "--quiet", "--no-plots",
                               "--out", str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for d in (20, 21)]
    results = [(p.wait(timeout=HANG_S), p.stderr.read()) for p in procs]
    for rc, err in results:
        assert rc == 0 or (rc != 0 and len(err.strip().splitlines()) == 1), err
    assert any(rc == 0 for rc, _ in results)
    s = json.loads((out / "summary.json").read_text())
    rows = len((out / "nav.csv").read_text().splitlines()) - 1
    assert s["duration_s"] in (20.0, 21.0) and rows == int(s["duration_s"] * 100) + 1    # one run's files, whole
    assert _temporaries(tmp_path, "run") == []


def _can_mount():
    if os.geteuid() != 0:
        return False
    probe = Path("/proc/self/mounts")
    return probe.exists()


@pytest.mark.skipif(not _can_mount(), reason="a full disk is a small tmpfs, which only root can mount")
def test_a_full_disk_fails_in_one_line_and_keeps_the_previous_output(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if m.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {m.stderr.strip()}")
    try:
        out = mnt / "run"
        before = _previous_run(out)
        tlog = mnt / "flight.tlog"
        p = harness("run", "--duration", "60", "--quiet", "--out", str(out), "--tlog", str(tlog))
        assert p.returncode == 1, p.stderr
        lines = p.stderr.strip().splitlines()
        assert lines[-1].startswith("harness: run failed: writing") and "No space left on device" in lines[-1], lines
        assert all("warning" in ln for ln in lines[:-1]) and "Traceback" not in p.stderr, p.stderr
        assert (out / "summary.json").read_text() == before
        assert sorted(x.name for x in mnt.iterdir()) == ["run"]        # no partial run, tlog or temporary
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


# ---------------------------------------------------------------- MAVLink: a vanished TCP listener
def test_a_vanished_tcp_listener_never_stalls_the_run(tmp_path):
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    p = _start_run(tmp_path / "run", "--mavlink", f"tcp:127.0.0.1:{port}", "--realtime", "0", duration_s=120)
    conn, _ = srv.accept()
    assert conn.recv(64)                                 # the stream has started
    conn.close()
    srv.close()                                          # the ground station goes away for good
    out, err = p.communicate(timeout=HANG_S)             # a hang fails here
    assert p.returncode == 0, err
    assert out == ""                                     # nothing of pymavlink's on stdout
    assert "the TCP listener at 127.0.0.1" in err and "went away" in err, err
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["duration_s"] == 120.0 and s["mavlink"]["dropped"] > 0


# ---------------------------------------------------------------- Monte Carlo
def _campaign(tmp_path, runs=2):
    scen = tmp_path / "mc.yaml"
    scen.write_text("name: mc\nduration_s: 5\ntruth: {source: static}\ngnss: {outages: []}\n")
    return ["montecarlo", str(scen), "--runs", str(runs), "--workers", "1", "--no-plots", "--quiet", "--out", str(tmp_path / "mc")]


@pytest.mark.slow
def test_a_corrupt_saved_run_is_run_again_with_a_warning(tmp_path):
    args = _campaign(tmp_path)
    assert harness(*args).returncode == 0
    f = tmp_path / "mc" / "runs" / "seed_2.npz"
    good = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    f.write_bytes(f.read_bytes()[:100])
    p = harness(*args)
    assert p.returncode == 0, p.stderr
    assert "seed_2.npz is unreadable" in p.stderr and "seed 2 is run again" in p.stderr, p.stderr
    again = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    assert again["seeds"] == [1, 2] and again["nees_mean"] == pytest.approx(good["nees_mean"], rel=1e-12)


def _children(pid):
    try:
        return [c for t in Path(f"/proc/{pid}/task").iterdir()
                for c in (t / "children").read_text().split()]
    except OSError:
        return []


MOMENTS = {   # when the signal comes: its first child (the start's sentinel), its first worker, its first finished run
    "as the workers start": lambda p, mc: len(_children(p.pid)) >= 1,
    "while the workers start": lambda p, mc: len(_children(p.pid)) >= 2,
    "while running": lambda p, mc: any((mc / "runs").glob("seed_*.npz")),
}
CAMPAIGN_TALLY = {}


@pytest.mark.slow
@pytest.mark.parametrize("moment", sorted(MOMENTS))
@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")])
def test_a_signal_to_a_campaigns_process_group_is_one_line_at_any_moment(tmp_path, moment, sig, code, word):
    """As a terminal's Ctrl-C (or a scheduler's SIGTERM): the signal to the whole process group,
    workers included. It printed a KeyboardInterrupt traceback and exited 0 (SIGINT while the
    workers started), or 67 lines ending in dask's AssertionError (SIGTERM), and left dask's
    scratch space in $TMPDIR. Now: one line, 130 or 143, nothing in $TMPDIR or beside the
    campaign, and it resumes."""
    args = _campaign(tmp_path, runs=40)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, PYTHONWARNINGS="ignore", TMPDIR=str(tmp))
    p = subprocess.Popen([sys.executable, "-m", "harness", *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=sigint_default)
    _wait_for(lambda: MOMENTS[moment](p, tmp_path / "mc") or p.poll() is not None, moment)
    os.killpg(p.pid, sig)
    out, err = p.communicate(timeout=HANG_S)
    assert p.returncode == code, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in err, err
    _wait_for(lambda: not _group_alive(p.pid), "the campaign's workers to end")
    assert not list(tmp.iterdir()), list(tmp.iterdir())
    assert sorted(x.name for x in tmp_path.iterdir()) == ["mc", "mc.yaml", "tmp"] or \
        sorted(x.name for x in tmp_path.iterdir()) == ["mc.yaml", "tmp"]
    again = harness(*args)                                   # and it resumes
    assert again.returncode == 0, again.stderr
    CAMPAIGN_TALLY[moment] = CAMPAIGN_TALLY.get(moment, 0) + 1


def _group_alive(pgid):
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.slow
def test_a_swept_campaign_resumes_and_runs_again_in_its_own_folder(tmp_path):
    """It could never be: exit 2, "holds files that are not a harness run", after an interrupt
    or a clean finish."""
    args = _campaign(tmp_path) + ["--sweep", "filter.smoother=none,rts"]
    first = harness(*args)
    assert first.returncode == 0, first.stderr
    mc = tmp_path / "mc"
    assert json.loads((mc / "sweep.json").read_text())["runs"] == 2
    again = harness(*args)
    assert again.returncode == 0 and "4 reused from an earlier start" in again.stdout, again.stderr
    (mc / "filter.smoother=rts" / "runs" / "seed_2.npz").unlink()      # as an interrupt leaves it
    third = harness(*args)
    assert third.returncode == 0 and "1 runs in" in third.stdout and "3 reused" in third.stdout, third.stdout
    other = harness(*args[:-2], "--sweep", "filter.smoother=rts")
    assert other.returncode == 2 and "holds a different sweep" in other.stderr, other.stderr
    plain = harness(*args[:-2])
    assert plain.returncode == 2 and "holds a swept campaign" in plain.stderr, plain.stderr
    (mc / "notes.txt").write_text("mine")
    mixed = harness(*args)
    assert mixed.returncode == 2 and "holds notes.txt" in mixed.stderr, mixed.stderr
    assert (mc / "notes.txt").read_text() == "mine"


def teardown_module(module):
    """The mutants' outcomes, for the record (pytest -s shows them)."""
    for name, tally in (("scenario", SCENARIO_TALLY), ("recorded", RECORDED_TALLY), ("campaign signal", CAMPAIGN_TALLY)):
        if tally:
            how = ", ".join(f"{v} {k}" for k, v in sorted(tally.items()))
            print(f"\n{name} mutants: {sum(tally.values())} ({how})")
