"""The spine: JSBSim truth -> ideal IMU -> strapdown INS closes on truth; inputs and outputs."""
import json
import math
import os
import signal
import subprocess
import select
import sys
import time

import numpy as np
import pytest

from harness import api, build, config
from harness.ins import earth
from harness.layout import TRUTH_F, Truth
from conftest import ROOT, assert_one_line_error, harness

FREE_IDEAL = [("imu.grade", "ideal"), ("filter.model", "none"), ("gnss.enabled", False)]


def _closure(overrides, duration=None):
    sc, p = config.load(ROOT / "scenarios" / "default.yaml", FREE_IDEAL + overrides, duration_s=duration)
    r = api.run_scenario(sc, p)
    return (float(np.linalg.norm(r.err[:, 0:3], axis=1).max()),
            float(np.degrees(np.abs(r.err[:, 6:9]).max())), r)


def test_free_ins_on_ideal_imu_closes_on_default_flight():
    # GIVEN the default 10-minute flight, an ideal IMU, no GNSS, no filter
    # WHEN the INS navigates it from the true initial state
    pos_max, att_max, r = _closure([])
    # THEN it stays on JSBSim's path
    assert r.t[-1] == pytest.approx(600.0)
    assert pos_max < 0.5, pos_max
    assert att_max < 0.01, att_max


@pytest.mark.parametrize("script,rate", [("c1723.xml", 120), ("737_cruise.xml", 120), ("ball.xml", 100)])
def test_free_ins_closes_on_bundled_scripts(script, rate):
    # GIVEN a bundled JSBSim script replayed as it is (three aircraft: c172x, 737, ball)
    pos_max, att_max, r = _closure([("truth.script", script), ("truth.manoeuvres", []), ("imu.rate_hz", rate)],
                                   duration=300)
    assert r.t[-1] > 60
    assert pos_max < 0.5, pos_max
    assert att_max < 0.01, att_max


def _fly(manoeuvres, seconds):
    sc, p = config.load(ROOT / "scenarios" / "default.yaml", [("truth.manoeuvres", manoeuvres)])
    tr = build.truth_source(sc, p)
    tr.initial_row()
    rows, _ = tr.advance(int(seconds * tr.rate_hz))
    return rows


def test_specific_force_equals_gravity_in_level_flight():
    rows = _fly([{"type": "hold", "duration_s": 100}], 20)
    f = np.linalg.norm(rows[:, TRUTH_F], axis=1)
    g = np.array([np.linalg.norm(earth.gravity_n_py(la, h)) for la, h in zip(rows[:, Truth.LAT], rows[:, Truth.H])])
    # straight and level: the accelerometers carry the aircraft's weight, plus what accelerates it
    # vertically (the autopilot's gentle phugoid: a few cm/s^2)
    a_down = np.gradient(rows[:, Truth.VD], rows[:, Truth.T])
    assert np.mean(f / (g - a_down)) == pytest.approx(1.0, rel=1e-3)
    assert np.mean(f / g) == pytest.approx(1.0, rel=5e-3)


def test_specific_force_in_level_turn_is_g_over_cos_bank():
    rows = _fly([{"type": "turn", "heading_deg": 89, "bank_deg": 30, "direction": "right"}], 40)
    steady = rows[int(20 * 200):]                   # well after roll-in
    bank = np.abs(steady[:, Truth.ROLL])
    assert np.all(np.abs(np.degrees(bank) - 30.0) < 3.0)
    f = np.linalg.norm(steady[:, TRUTH_F], axis=1)
    g = np.array([np.linalg.norm(earth.gravity_n_py(la, h)) for la, h in zip(steady[:, Truth.LAT], steady[:, Truth.H])])
    assert np.mean(f / (g / np.cos(bank))) == pytest.approx(1.0, rel=5e-3)


def test_static_bench_reads_earth_rate_and_minus_gravity():
    sc, p = config.load(ROOT / "scenarios" / "default.yaml",
                        FREE_IDEAL + [("truth.source", "static"), ("truth.manoeuvres", []),
                                      ("truth.initial.heading_deg", 30.0)], duration_s=60)
    r = api.run_scenario(sc, p)
    w = np.linalg.norm(r.imu[:, 0:3], axis=1)
    f = np.linalg.norm(r.imu[:, 3:6], axis=1)
    g = np.linalg.norm(earth.gravity_n_py(math.radians(45.5), 1000.0))
    np.testing.assert_allclose(w, earth.OMEGA_IE, rtol=1e-9)
    np.testing.assert_allclose(f, g, rtol=1e-9)
    # resolved in NED the gyro reads omega_ie_n and the accelerometer -g_n
    lat = math.radians(45.5)
    C_b_n = np.array([[math.cos(math.radians(30)), -math.sin(math.radians(30)), 0],
                      [math.sin(math.radians(30)), math.cos(math.radians(30)), 0], [0, 0, 1]])
    np.testing.assert_allclose(C_b_n @ r.imu[-1, 0:3],
                               [earth.OMEGA_IE * math.cos(lat), 0, -earth.OMEGA_IE * math.sin(lat)], atol=1e-15)
    np.testing.assert_allclose(C_b_n @ r.imu[-1, 3:6], -earth.gravity_n_py(lat, 1000.0), rtol=1e-9, atol=1e-12)
    # and the INS sitting on it stays put
    assert np.abs(r.err[:, 0:3]).max() < 1e-6


def test_same_scenario_and_seed_give_byte_identical_files(tmp_path):
    for d in ("a", "b"):
        p = harness("run", "--duration", "30", "--no-plots", "--quiet", "--out", str(tmp_path / d))
        assert p.returncode == 0, p.stderr
    for name in ("truth.csv", "imu.csv", "nav.csv", "errors.csv", "gnss.csv", "scenario.resolved.yaml"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["duration_s"] == pytest.approx(30.0)


BAD = [
    ("unknown: 1\n", "unknown", "unknown key"),
    ("seed: soon\n", "seed", "integer"),
    ("truth: {aircraft: nosuchplane}\n", "truth.aircraft", "allowed: "),
    ("truth: {script: missing_script.xml}\n", "truth.script", "not found"),
    ("imu: {rate_hz: 70}\n", "imu.rate_hz", "allowed: "),
    ("imu: {grade: superb}\n", "imu.grade", "ideal"),
    ("gnss: {outages: [{start_s: 100, end_s: 50}]}\n", "gnss.outages.0", "after"),
    ("truth: {manoeuvres: [{type: loop}]}\n", "truth.manoeuvres.0", "hold"),
]


@pytest.mark.parametrize("text,key,allowed", BAD)
def test_bad_input_exits_2_with_one_line(tmp_path, text, key, allowed):
    f = tmp_path / "bad.yaml"
    f.write_text("name: bad\n" + text)
    p = harness("run", str(f), "--duration", "5", "--no-plots", "--quiet", "--out", str(tmp_path / "out"))
    assert_one_line_error(p, f, key, allowed)
    assert not (tmp_path / "out").exists()


def test_validate_accepts_shipped_and_rejects_bad(tmp_path):
    assert harness("validate", "scenarios/default.yaml").returncode == 0
    f = tmp_path / "bad.yaml"
    f.write_text("imu: {rate_hz: -1}\n")
    p = harness("validate", str(f))
    assert p.returncode == 2 and "imu.rate_hz" in p.stderr


def test_failed_run_leaves_existing_output_folder_untouched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{\"old\": true}")
    # a downdraft that puts the aircraft into the ground is refused while running (exit 2; a plan
    # below the terrain is refused before it flies)
    f = tmp_path / "crash.yaml"
    f.write_text("name: crash\ntruth:\n  initial: {alt_m: 100}\n  environment:\n    gusts: [{start_s: 5, "
                 "duration_s: 40, speed_mps: 0, up_mps: -30}]\nfilter: {model: none}\n")
    p = harness("run", str(f), "--duration", "100", "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 2 and "hit the ground" in p.stderr, p.stderr
    assert (out / "summary.json").read_text() == "{\"old\": true}"
    assert [x.name for x in tmp_path.iterdir() if x.name.startswith(".out")] == []


def test_set_overrides_by_dotted_path(tmp_path):
    sc, _ = config.load(None, config.parse_overrides(["imu.grade=ideal", "gnss.outages=[]", "truth.initial.alt_m=500"]))
    assert sc.imu.grade == "ideal" and sc.gnss.outages == [] and sc.truth.initial.alt_m == 500


def test_extends_merges_a_base_scenario_and_rejects_cycles(tmp_path):
    (tmp_path / "base.yaml").write_text("name: base\nduration_s: 50\nimu: {grade: tactical, rate_hz: 50}\n")
    (tmp_path / "child.yaml").write_text("extends: base.yaml\nname: child\nimu: {grade: ideal}\n")
    sc, _ = config.load(tmp_path / "child.yaml")
    assert (sc.name, sc.duration_s, sc.imu.grade, sc.imu.rate_hz) == ("child", 50, "ideal", 50)
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n")
    p = harness("validate", str(tmp_path / "a.yaml"))
    assert p.returncode == 2 and "cycle" in p.stderr
    (tmp_path / "c.yaml").write_text("extends: nowhere.yaml\n")
    assert_one_line_error(harness("validate", str(tmp_path / "c.yaml")), tmp_path / "c.yaml", "extends", "not found")


def test_flight_monitor_window_is_the_brute_force_swing():
    """The monitor's O(1) sliding window (pitch swing in a hold) gives exactly the swing and
    span of the samples within the last window, at every sample."""
    from harness.truth.monitor import _Window
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.005, 0.05, 3000))
    x = np.cumsum(rng.normal(0, 1, 3000))
    w = _Window(2.0)
    for k in range(t.size):
        w.add(t[k], x[k])
        inside = (t[:k + 1] >= t[k] - 2.0)
        assert w.swing() == x[:k + 1][inside].max() - x[:k + 1][inside].min()
        assert w.span() == t[k] - t[:k + 1][inside][0]


def _python_text(fmt, rows):
    line = ",".join(fmt) + "\n"
    return "".join((line % tuple(r)).replace(",nan", ",") for r in rows).encode()


def _compiled_text(tmp_path, fmt, rows):
    from harness.outputs.files import CsvWriter
    w = CsvWriter(tmp_path / "x.csv", [f"c{i}" for i in range(len(fmt))], fmt)
    w.write(rows)
    w.close()
    return (tmp_path / "x.csv").read_bytes().split(b"\n", 1)[1]


def _hard_values(rng, n):
    """Doubles where printf's rounding is hardest: halfway and one ulp either side of halfway at
    each decimal place the run's formats use, powers of ten and their neighbours, signed zeros,
    tiny and huge magnitudes, integers, and plain random ones over 40 decades."""
    places = rng.integers(0, 12, n)
    mant = rng.integers(0, 10 ** 6, n).astype(float)
    half = (mant + 0.5) / 10.0 ** places
    p10 = 10.0 ** rng.integers(-12, 16, n)
    vals = [half, np.nextafter(half, np.inf), np.nextafter(half, -np.inf), p10, np.nextafter(p10, 0),
            np.nextafter(p10, np.inf), rng.normal(0, 1, n) * 10.0 ** rng.integers(-20, 20, n), mant,
            np.full(n, 0.0), np.full(n, -0.0), np.full(n, 5e-324), np.full(n, 1.7e308), np.full(n, np.inf)]
    v = np.concatenate(vals)
    return v * rng.choice([-1.0, 1.0], v.size)


def test_compiled_csv_writer_gives_the_bytes_of_python_formatting(tmp_path):
    """Every conversion of every run file (files.FILES), on values chosen where rounding is
    hardest, gives byte for byte what Python's % gives (NaN as an empty field); a field whose
    rounding the kernel cannot be sure of goes to Python, so the bytes are the same either way."""
    from harness.outputs import files
    rng = np.random.default_rng(12)
    fmts = sorted({f for _, fmt in files.FILES.values() for f in fmt} | {"%.0f", "%.3e", "%.12g", "%.1g"})
    for f in fmts:
        v = _hard_values(rng, 400)
        if f == "%d":
            v = v[np.abs(v) < 9e18]
        else:
            v[rng.random(v.size) < 0.02] = np.nan
        rows = np.column_stack([np.abs(rng.normal(0, 100, v.size)), v])      # time first, as in the files
        fmt = ("%.4f", f)
        assert _compiled_text(tmp_path, fmt, rows) == _python_text(fmt, rows), f


# ---------------------------------------------------------------- JSBSim flown ahead (truth/ahead.py)
AHEAD_OFF = {**os.environ, "HARNESS_TRUTH_AHEAD": "0"}
TWO_CPUS = len(os.sched_getaffinity(0)) >= 2


def _run_files(out):
    return {f.name: f.read_bytes() for f in out.iterdir() if f.suffix == ".csv" or f.suffix == ".yaml"}


def _both_ways(tmp_path, args, off):
    """{"ahead": summary, "in_process": summary} of ``harness`` ``args`` run as typed and with the
    environment ``off``, once both are shown to have written the same files byte for byte."""
    files, summaries = {}, {}
    for name, env in (("ahead", None), ("in_process", off)):
        out = tmp_path / name
        p = subprocess.run([sys.executable, "-m", "harness", *args, "--out", str(out)], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        files[name], summaries[name] = _run_files(out), json.loads((out / "summary.json").read_text())
    assert files["ahead"] == files["in_process"]
    return summaries


def _same_figures(summaries, *how):
    """The two summaries alike but for their timings and the keys ``how`` (which way each went)."""
    a, b = (dict(s) for s in summaries.values())
    for k in ("wall_s", "loop_s", "speed_x_realtime", "filter_step_cpu_us", "filter_propagate_cpu_us", *how):
        a.pop(k, None), b.pop(k, None)
    assert a == b


def _refused_both_ways(tmp_path, args, off):
    """The one line of ``harness`` ``args`` refused (exit 2) as typed and with the environment
    ``off``, each with nothing written and no process of it left: {"ahead": ..., "in_process": ...}."""
    lines = {}
    for name, env in (("ahead", None), ("in_process", off)):
        p = subprocess.Popen([sys.executable, "-m", "harness", *args, "--out", str(tmp_path / name)], cwd=ROOT,
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
        _, err = p.communicate(timeout=600)
        assert p.returncode == 2, err
        assert len(err.strip().splitlines()) == 1, err
        assert _group_gone(p.pid)
        assert not (tmp_path / name).exists()
        lines[name] = err.strip()
    return lines


def _spied_run(tmp_path, spies, args, unset):
    """The output of a run (``args``, then --out) in a fresh interpreter that first runs ``spies``
    (patches printing what they see), with ``unset`` left out of its environment."""
    code = ("import sys\n" + spies + "from harness import cli\n"
            f"sys.exit(cli.main({list(args)!r} + ['--out', sys.argv[1]]))\n")
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT,
                       env={k: v for k, v in os.environ.items() if k != unset}, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout


@pytest.mark.skipif(not TWO_CPUS, reason="JSBSim flies ahead only with two CPUs or more")
@pytest.mark.parametrize("extra", [[], ["--set", "truth.script=737_cruise.xml", "--set", "truth.manoeuvres=[]",
                                        "--set", "imu.rate_hz=120", "--duration", "3000"]])
def test_jsbsim_flown_ahead_gives_the_bytes_of_a_run_in_process(tmp_path, extra):
    """A run whose JSBSim flies in a child process (the default on two CPUs) writes every file
    byte for byte as the run in one process, for our own manoeuvres and for a script that ends
    before the duration asked (a last, short block)."""
    runs = _both_ways(tmp_path, ["run", "--no-plots", "--quiet", *(extra or ["--duration", "40"])], AHEAD_OFF)
    assert runs["ahead"]["truth_ahead"] is True and runs["in_process"]["truth_ahead"] is False
    _same_figures(runs, "truth_ahead")


def _group_gone(pgid, timeout=20.0):
    """Poll until no process of the group is left (the harness and its JSBSim child)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(not TWO_CPUS, reason="JSBSim flies ahead only with two CPUs or more")
def test_a_flight_that_fails_ahead_fails_the_run_as_in_process_and_leaves_no_process(tmp_path):
    """The aircraft flown into the ground in the child (a downdraft it cannot fly through, bad
    input): the run exits 2 with the line it gives in process, keeps nothing, and no process of
    it is left."""
    (tmp_path / "down.yaml").write_text("extends: " + str(ROOT / "scenarios" / "default.yaml") + "\nname: down\n"
                                        "truth:\n  initial: {alt_m: 100}\n  environment:\n    gusts: [{start_s: 5, "
                                        "duration_s: 40, speed_mps: 0, up_mps: -30}]\n")
    lines = _refused_both_ways(tmp_path, ["run", str(tmp_path / "down.yaml"), "--quiet", "--no-plots", "--duration",
                                          "120"], AHEAD_OFF)
    assert lines["ahead"] == lines["in_process"] and "hit the ground" in lines["ahead"], lines


class _FastSource:
    """A truth source that flies ``blocks`` of raw rows (each row its step number) at once and
    tells a side pipe after each block, so that a test sees how far the child got."""
    width = 4
    jump_warnings = ()

    def __init__(self, side):
        self.side, self.step = side, 0

    def fly(self, n, first=False):
        rows = np.repeat(np.arange(self.step, self.step + max(n, 1), dtype=float)[:, None], self.width, axis=1)
        if not first:
            self.step += n
            os.write(self.side, b"b")
        return rows[:1] if first else rows, False

    def to_truth(self, raw, ended):
        return raw.copy(), ended


@pytest.mark.skipif(not TWO_CPUS, reason="JSBSim flies ahead only with two CPUs or more")
def test_the_child_flies_on_while_the_run_is_busy_and_its_rows_arrive_whole_and_in_order():
    """The pipe holds 1 MiB; a run busy elsewhere (loading its kernels at the start) must not
    hold the flight up: the child queues what the pipe cannot take. 16 MiB of rows are flown
    while the run reads nothing, then every row arrives, in order."""
    from harness.truth import ahead
    side_r, side_w = os.pipe()
    blocks = [8192] * 64                                   # 64 blocks of 256 KiB
    src = ahead.AheadTruth(_FastSource(side_w), blocks)
    os.close(side_w)
    try:
        got = b""
        while len(got) < len(blocks):                       # the child's word after each block, none read yet
            ready, _, _ = select.select([side_r], [], [], 120.0)
            assert ready, f"the child stopped after {len(got)} of {len(blocks)} blocks: it waits for the run"
            chunk = os.read(side_r, 64)
            assert chunk, f"the child ended after {len(got)} blocks"
            got += chunk
        first = src.initial_row()
        assert first.shape == (1, 4) and first[0, 0] == 0.0
        step = 0
        for n in blocks:
            rows, ended = src.advance(n)
            assert not ended and rows.shape == (n, 4)
            assert np.array_equal(rows[:, 0], np.arange(step, step + n, dtype=float))
            step += n
        assert src.warnings() == []
    finally:
        src.close()
        os.close(side_r)


def test_a_run_forks_its_flight_before_numba_is_imported(tmp_path):
    """Start-up: JSBSim starts flying before the run imports numba and its kernels (about 0.2 s
    here), which then load while the flight goes."""
    out = _spied_run(tmp_path, "import sys\n"
                     "import harness.truth.ahead as A\n"
                     "init = A.AheadTruth.__init__\n"
                     "def spy(self, *a):\n"
                     "    print('numba at the fork:', 'numba' in sys.modules, flush=True)\n"
                     "    init(self, *a)\n"
                     "A.AheadTruth.__init__ = spy\n",
                     ["run", "--quiet", "--no-plots", "--duration", "2"], "HARNESS_TRUTH_AHEAD")
    if TWO_CPUS:
        assert "numba at the fork: False" in out, out


@pytest.mark.skipif(not TWO_CPUS, reason="JSBSim flies ahead only with two CPUs or more")
def test_sigterm_to_the_group_ends_a_run_flying_ahead_as_terminated(tmp_path):
    """SIGTERM to the whole process group (a CI job cancelled) while JSBSim flies ahead: exit
    143, no output folder, no process left, whichever of the two sees it first."""
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "harness", "run", "--no-plots", "--out", str(out)], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while not any(tmp_path.glob(".run.tmp-*/truth.csv")) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.02)                       # until the run is writing, so JSBSim is flying ahead
    os.killpg(p.pid, signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 143, err
    assert _group_gone(p.pid)
    assert not out.exists() and not list(tmp_path.glob(".run.*"))


# ---------------------------------------------------------------- recorded files read ahead (feeds/readahead.py)
READ_IN_PROCESS = {**os.environ, "HARNESS_READ_AHEAD": "0"}


@pytest.mark.skipif(not TWO_CPUS, reason="the files are read ahead only with two CPUs or more")
@pytest.mark.parametrize("scenario", ["scenarios/data/ardupilot-copter.yaml", "scenarios/data/drive-0708.yaml"])
def test_files_read_ahead_give_the_bytes_of_a_run_reading_them_in_process(tmp_path, scenario):
    """A DataFlash log (IMU, GNSS, baro and the autopilot's estimate from one file, read once)
    and text files (an IMU log, an RTKLIB .pos): every file byte for byte as read in process,
    and summary.json's recorded.read_ahead says which way each went."""
    runs = _both_ways(tmp_path, ["run", scenario, "--quiet", "--no-plots"], READ_IN_PROCESS)
    assert runs["ahead"]["recorded"]["read_ahead"] is True
    assert runs["in_process"]["recorded"]["read_ahead"] is False
    _same_figures(runs, "recorded")


@pytest.mark.skipif(not TWO_CPUS, reason="the files are read ahead only with two CPUs or more")
def test_a_log_read_ahead_is_read_once_in_the_child_and_before_numba_loads(tmp_path):
    """The DataFlash log, named by the IMU, GNSS, baro and autopilot sections and checked for the
    GNSS sigmas: read once, in the child, which starts before the run loads numba's compiler."""
    out = _spied_run(tmp_path, "import os, sys\n"
                     "import harness.flightlog.dataflash as D, harness.build as B, harness.forked as F\n"
                     "main, read, load, spawn = os.getpid(), D.read, B.load_numba, F.spawn\n"
                     "def spy(*a):\n"
                     "    print('read in', 'the run' if os.getpid() == main else 'the child', flush=True)\n"
                     "    return read(*a)\n"
                     "def loading():\n"
                     "    print('numba loads', flush=True)\n"
                     "    load()\n"
                     "def forking(work):\n"
                     "    print('fork', flush=True)\n"
                     "    return spawn(work)\n"
                     "D.read, B.load_numba, F.spawn = spy, loading, forking\n",
                     ["run", "scenarios/data/ardupilot-copter.yaml", "--quiet", "--no-plots"], "HARNESS_READ_AHEAD")
    said = out.splitlines()
    assert said.count("fork") == 1 and said.count("read in the child") == 1 and "read in the run" not in said, said
    parent = [ln for ln in said if not ln.startswith("read in")]
    assert parent[:2] == ["fork", "numba loads"], said


@pytest.fixture(scope="module")
def recorded_files(tmp_path_factory):
    """A 30 s simulated flight's imu.csv, gnss.csv and truth.csv, and a scenario reading them."""
    d = tmp_path_factory.mktemp("recorded")
    assert subprocess.run([sys.executable, "-m", "harness", "run", "--duration", "30", "--no-plots", "--quiet",
                           "--out", str(d / "sim")], cwd=ROOT, timeout=600).returncode == 0
    (d / "rec.yaml").write_text(f"name: rec\ntruth: {{source: recorded, file: {d / 'sim' / 'truth.csv'}}}\n"
                                f"imu: {{file: {d / 'sim' / 'imu.csv'}, format: imu_csv}}\n"
                                f"gnss: {{file: {d / 'sim' / 'gnss.csv'}}}\nfilter: {{init: truth}}\n")
    return d


@pytest.mark.skipif(not TWO_CPUS, reason="the files are read ahead only with two CPUs or more")
@pytest.mark.parametrize("file, line", [("imu.csv", 1500), ("truth.csv", 2000), ("gnss.csv", 9)])
def test_a_bad_file_read_ahead_is_refused_with_the_line_of_a_run_in_process(recorded_files, tmp_path, file, line):
    """A field that is not a number in the IMU log, the reference or the GNSS file: the same one
    line and exit 2 as in process, nothing written, no process left."""
    d = tmp_path / "files"
    d.mkdir()
    for f in ("imu.csv", "gnss.csv", "truth.csv"):
        lines = (recorded_files / "sim" / f).read_text().splitlines()
        if f == file:
            fields = lines[line - 1].split(",")
            fields[2] = "x1.5"
            lines[line - 1] = ",".join(fields)
        (d / f).write_text("\n".join(lines) + "\n")
    scenario = tmp_path / "rec.yaml"
    scenario.write_text((recorded_files / "rec.yaml").read_text().replace(str(recorded_files / "sim"), str(d)))
    errs = _refused_both_ways(tmp_path, ["run", str(scenario), "--quiet", "--no-plots"], READ_IN_PROCESS)
    assert f"{file}: line {line}" in errs["ahead"], errs
    assert errs["ahead"] == errs["in_process"]


def test_reads_ahead_raise_where_asked_and_read_in_process_what_a_dead_child_did_not_send(monkeypatch):
    """The child's results in the order asked; a reader's error raised where its result is
    asked for; what cannot travel (an error pickle cannot rebuild, a result it cannot pickle)
    and what a child that died mid-way did not send: read in process."""
    from harness import forked
    from harness.errors import UserError
    from harness.feeds.readahead import Reads
    monkeypatch.setattr(forked, "available", lambda env_var: True)      # (pytest's workers have threads)
    main = os.getpid()

    class Odd(Exception):                      # an error pickle cannot rebuild (a local class)
        pass

    def bad():
        raise UserError("imu.txt: line 7, column wx: 'x' is not a number")

    def odd():
        raise Odd("no way back")

    def where():
        return lambda: "read here" if os.getpid() == main else "read in the child"   # (a lambda: no pickle)

    def dies():
        if os.getpid() != main:
            os.kill(os.getpid(), signal.SIGKILL)
        return "read here"

    r = Reads({"a": (np.arange, (5,)), "bad": (bad, ()), "odd": (odd, ()), "where": (where, ()),
               "dies": (dies, ()), "after": (str.upper, ("after",))}, ahead=True)
    assert r.ahead
    assert np.array_equal(r("a"), np.arange(5))
    with pytest.raises(UserError, match="line 7, column wx"):
        r("bad")
    with pytest.raises(Odd, match="no way back"):
        r("odd")
    assert r("where")() == "read here"
    assert r("dies") == "read here" and r("after") == "AFTER"
    assert r("a") is r("a")                    # each job once
