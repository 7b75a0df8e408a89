"""The one loop as a user meets it: the command on every shipped scenario, the Python API with
named columns, and a user's own navigator (the plug-in example) graded as the harness's own."""
import json

import numpy as np
import pytest

import harness
from harness import config
from harness.layout import ERR_COLS, Err9, Innov
from conftest import ROOT, assert_consistent, assert_one_line_error, harness as cli, real_arduplane, use_fake_arduplane

SHIPPED = sorted(p.relative_to(ROOT) for p in (ROOT / "scenarios").rglob("*.yaml") if not p.name.startswith("."))
PLUGIN = "examples/loosely_coupled.py:LooselyCoupled"


def _flat(d, prefix=""):
    out = {}
    for k, v in (d.items() if isinstance(d, dict) else enumerate(d)):
        if isinstance(v, (dict, list)):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _kind(path):
    sc = config.load(ROOT / path)[0]
    return sc.truth.source, sc.truth.script is not None, sc.filter.model == "none", sc.filter.smoother
REPORTED = set({_kind(s): s for s in reversed(SHIPPED)}.values())     # the first shipped scenario of each kind


@pytest.mark.parametrize("scenario", SHIPPED, ids=[str(s) for s in SHIPPED])
def test_the_command_runs_every_shipped_scenario_and_reports_it(tmp_path, scenario, monkeypatch):
    # GIVEN a shipped scenario, WHEN a user runs it as typed (summary printed, no --quiet), over its
    # first minute (test_check's `harness check scenarios` flies every one of them whole); one
    # flown by ArduPilot with the stand-in SITL where its binary is not set (test_ardupilot.py)
    if config.load(ROOT / scenario)[0].autopilot.type == "ardupilot" and real_arduplane() is None:
        use_fake_arduplane(tmp_path, monkeypatch)
    out = tmp_path / "run"
    duration = min(60.0, config.load(ROOT / scenario)[0].duration_s)
    p = cli("run", str(scenario), "--out", str(out), "--no-plots", "--duration", f"{duration:g}")
    # THEN it exits 0 with the summary on stdout and every file of the interface written
    assert p.returncode == 0, p.stderr[-2000:]
    assert "position RMS" in p.stdout and "outputs in" in p.stdout, p.stdout
    for f in ("summary.json", "truth.csv", "imu.csv", "nav.csv", "errors.csv", "gnss.csv", "scenario.resolved.yaml"):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())
    assert s["schema"] == 1 and s["duration_s"] == pytest.approx(duration, abs=0.05)
    # AND harness report builds its report from the folder (for one scenario of each kind of
    # source and filter: its matplotlib figures are what it costs)
    if scenario not in REPORTED:
        return
    r = cli("report", str(out), "--out", str(tmp_path / "report"))
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "report" / "report.html").stat().st_size > 10000


def test_the_api_returns_named_columns_and_the_summary(tmp_path):
    # GIVEN the Python API with overrides as --set takes them
    r = harness.run(ROOT / "scenarios/default.yaml", overrides={"imu.grade": "commercial_mems"}, duration_s=30,
                    out=tmp_path / "o", plots=False)
    # THEN the summary is summary.json's, and the series carry the file's columns by name
    assert r.summary == json.loads((tmp_path / "o" / "summary.json").read_text())
    assert r.scenario.imu.grade == "commercial_mems" and r.t[-1] == pytest.approx(30.0)
    e = r.table("errors")
    assert list(e.dtype.names) == list(ERR_COLS)
    np.testing.assert_allclose(e["err_n_m"], r.err[:, Err9.N])
    np.testing.assert_allclose(e["err_yaw_deg"], np.degrees(r.err[:, Err9.YAW]))
    on_disk = np.genfromtxt(tmp_path / "o" / "errors.csv", delimiter=",", names=True)
    np.testing.assert_allclose(on_disk["err_e_m"], e["err_e_m"], atol=1e-6)
    # a mapping is a scenario too; bad input is one UserError naming the key
    m = harness.run({"name": "m", "duration_s": 5, "truth": {"source": "static"}}, keep_series=False)
    assert m.summary["scenario"] == "m" and m.t is None
    with pytest.raises(harness.UserError, match="imu.grade"):
        harness.run(overrides={"imu.grade": "superb"})


def _run_plugin(tmp_path, *sets, duration=None):
    args = ["run", "--out", str(tmp_path / "plug"), "--no-plots", "--quiet",
            "--set", "filter.model=plugin", "--set", f"filter.plugin={PLUGIN}", *sets]
    if duration:
        args += ["--duration", str(duration)]
    return cli(*args)


@pytest.mark.slow
def test_the_plugin_example_is_graded_as_the_harness_own_filter(tmp_path):
    # GIVEN the default scenario flown by the harness's psi15 and by the example plug-in (IMU at
    # 50 Hz: the plug-in's plain numpy costs 0.2 ms a step)
    own = cli("run", "--out", str(tmp_path / "own"), "--no-plots", "--quiet", "--set", "imu.rate_hz=50")
    p = _run_plugin(tmp_path, "--set", "imu.rate_hz=50")
    assert own.returncode == 0 and p.returncode == 0, p.stderr
    s_own = json.loads((tmp_path / "own" / "summary.json").read_text())
    s = json.loads((tmp_path / "plug" / "summary.json").read_text())
    # THEN the plug-in gets every figure the harness's own filter gets
    missing = set(_flat(s_own)) - set(_flat(s))
    assert not missing, missing
    assert s["filter_model"] == "plugin" and s["plugin"]["name"] == PLUGIN
    # AND being the same psi-angle model in plain numpy it is as accurate and as consistent
    assert s["errors"]["pos_rms_m"]["horiz"] == pytest.approx(s_own["errors"]["pos_rms_m"]["horiz"], rel=0.1)
    assert s["outages"][0]["horiz_drift_max_m"] == pytest.approx(s_own["outages"][0]["horiz_drift_max_m"], rel=0.2)
    assert 6.0 < s["consistency"]["nees_mean"] < 13.0 and 4.5 < s["consistency"]["nis_mean"] < 7.5
    assert s["gnss_updates"]["used"] > 500 and s["filter_step_cpu_us"] > 0


@pytest.mark.slow
def test_the_plugin_example_is_consistent_over_10_seeds_by_montecarlo(tmp_path):
    # GIVEN a campaign of 10 seeds of a shortened default flight flown by the plug-in (IMU at 50 Hz; a
    # Python navigator: 10 seeds, with their wider per-epoch band, where the built-in filter's tests take 20)
    p = cli("montecarlo", "--runs", "10", "--workers", "1", "--no-plots", "--quiet", "--out", str(tmp_path / "mc"),
            "--set", "duration_s=100", "--set", "gnss.outages=[{start_s: 50, end_s: 70}]",
            "--set", "filter.model=plugin", "--set", f"filter.plugin={PLUGIN}", "--set", "imu.rate_hz=50",
            timeout=1200)
    assert p.returncode == 0, p.stderr[-3000:]
    m = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    # THEN it is consistent epoch by epoch, NEES and NIS
    print(f"\nplug-in over {m['runs']} seeds: NEES epochs in band {m['nees_epochs_in_band']:.3f}, "
          f"NIS {m['nis_epochs_in_band']:.3f}")
    assert m["runs"] == 10 and not m["failed"]
    assert_consistent(m)


def test_a_plugin_that_cannot_load_or_misbehaves_is_one_line(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("filter: {model: plugin, plugin: 'nowhere.py:X'}\n")
    assert_one_line_error(cli("run", str(f), "--out", str(tmp_path / "o"), "--quiet"), f, "filter.plugin", "not found")
    f.write_text("filter: {model: plugin}\n")
    assert_one_line_error(cli("validate", str(f)), f, "filter.plugin", "package.module:Class")
    (tmp_path / "nav.py").write_text(
        "import numpy as np\n"
        "class Boom:\n    def __init__(self, c): pass\n    def start(self, s): pass\n"
        "    def step(self, c): raise ValueError('no way')\n"
        "class Shape:\n    def __init__(self, c): pass\n    def start(self, s): pass\n"
        "    def step(self, c): return np.zeros((1, 9)), None\n")
    for cls, words in (("Boom", "raised ValueError: no way"), ("Shape", "expected")):
        f.write_text(f"duration_s: 5\nfilter: {{model: plugin, plugin: 'nav.py:{cls}'}}\n")
        p = cli("run", str(f), "--out", str(tmp_path / "o"), "--quiet", "--no-plots")
        assert p.returncode == 1 and len(p.stderr.strip().splitlines()) == 1 and words in p.stderr, p.stderr
        assert not (tmp_path / "o").exists()


def test_innovations_of_every_fix_reach_the_summary():
    r = harness.run(duration_s=40, overrides={"gnss.outages": [{"start_s": 10, "end_s": 20}]})
    inn = r.innov
    assert len(inn) == 40 and r.summary["gnss_updates"]["used"] == int(inn[:, Innov.USED].sum()) == 29
    assert np.isnan(inn[(inn[:, Innov.T] >= 10) & (inn[:, Innov.T] <= 20), Innov.NIS]).all()
