"""Parity: every truth source against every option. Each works (exit 0, and the option visibly
acted) or the combination exits 2 with one line naming the key and why."""
import json

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as mavlink2

from harness.outputs.mavlink import read_tlog
from conftest import (IMU_HEADER, ROOT, SHARED, assert_one_line_error, free_udp_port, harness, write_bench_imu,
                      write_bench_truth)

SOURCES = ("jsbsim", "script", "static", "trajectory", "recorded")
PLUGIN = str(ROOT / "examples/loosely_coupled.py") + ":LooselyCoupled"


def _recorded_files(tmp_path):
    """A recorded log: a short simulated flight written out, read back as truth.csv, imu.csv, gnss.csv."""
    sim = tmp_path / "sim"
    p = harness("run", "--duration", "25", "--no-plots", "--quiet", "--out", str(sim))
    assert p.returncode == 0, p.stderr
    return sim


def _scenario(tmp_path, source):
    body = {
        "jsbsim": "",
        "script": "truth: {script: scripts/c1723.xml}\nimu: {rate_hz: 120}\n",
        "static": "truth: {source: static}\n",
        "trajectory": f"truth: {{source: trajectory, file: {SHARED / 'data/groves/Profile_3.csv'}}}\n",
        "recorded": None,
    }[source]
    if body is None:
        sim = _recorded_files(tmp_path)
        body = (f"truth: {{source: recorded, file: {sim / 'truth.csv'}}}\nimu: {{file: {sim / 'imu.csv'}}}\n"
                f"gnss: {{file: {sim / 'gnss.csv'}}}\n")
    f = tmp_path / f"{source}.yaml"
    f.write_text(f"name: p-{source}\nduration_s: 20\n" + body)
    return f


@pytest.mark.slow
@pytest.mark.parametrize("source", SOURCES)
def test_every_command_line_option_works_on_every_source(tmp_path, source):
    f = _scenario(tmp_path, source)
    out = tmp_path / "run"
    # GIVEN a run with progress (no --quiet), plots, MAVLink to a port nobody listens on, a tlog, the
    # truth as system 2, HIL messages, zero-velocity updates, compensation, injected outliers and the smoother
    p = harness("run", str(f), "--out", str(out), "--mavlink", f"udpout:127.0.0.1:{free_udp_port()}", "--realtime",
                "0", "--tlog", str(tmp_path / "x.tlog"), "--set", "mavlink.truth=true", "--set", "mavlink.hil=true",
                "--set", "filter.zupt=true", "--set", "ins.compensation=bias", "--set", "gnss.outliers.every_s=5",
                "--set", "filter.smoother=rts")
    # THEN it works: the summary printed, the progress bar shown, plots drawn, the stream recorded
    assert p.returncode == 0, p.stderr[-3000:]
    assert "position RMS" in p.stdout and "sim-s" in p.stderr
    assert {x.name for x in (out / "plots").iterdir()} >= {"trajectory.png", "errors.png"}
    s = json.loads((out / "summary.json").read_text())
    assert s["mavlink"]["messages_sent"] > 100 and s["gnss_updates"]["rejected"] >= 1
    assert s["smoothed"]["consistency"]["nees_epochs"] > 0 and (out / "nav_smoothed.csv").is_file()
    tl = read_tlog(tmp_path / "x.tlog")
    par = mavlink2.MAVLink(None)
    msgs = [par.decode(bytearray(b)) for _, b in tl]
    systems = {(m.get_srcSystem(), m.get_type()) for m in msgs}
    assert {(1, "ATTITUDE"), (2, "ATTITUDE"), (1, "GPS_RAW_INT"), (1, "HIL_SENSOR")} <= systems
    assert (tmp_path / "x.tlog").read_bytes() == (out / "run.tlog").read_bytes()
    # AND pacing alone (--realtime without MAVLink) works
    p = harness("run", str(f), "--out", str(tmp_path / "paced"), "--realtime", "400", "--quiet", "--no-plots")
    assert p.returncode == 0, p.stderr
    # AND harness report, check and montecarlo take it
    assert harness("report", str(out), "--out", str(tmp_path / "rep")).returncode == 0
    scen = tmp_path / "scen"
    scen.mkdir()
    (scen / f.name).write_text(f.read_text())
    assert harness("check", str(scen), "--golden", str(tmp_path / "g"), "--update", "--reason", "first").returncode == 0
    c = harness("check", str(scen), "--golden", str(tmp_path / "g"))
    assert c.returncode == 0 and "all 1 scenarios hold" in c.stdout, c.stdout
    mc = harness("montecarlo", str(f), "--runs", "2", "--workers", "1", "--quiet", "--out", str(tmp_path / "mc"))
    assert mc.returncode == 0, mc.stderr[-3000:]
    m = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    assert m["runs"] == 2 and m["nees_mean"] is not None


# the scenario keys of item 5: per source, what it does (None: works, else the key and the words of the refusal)
KEYS = [
    ("filter.init=align", {"static": ("filter.init", "never moves")}),
    ("filter.init=truth", {}),
    ("filter.model=plugin", {}),
    ("imu.sampling=instant", {s: ("imu.sampling", "rate-integrating") for s in ("jsbsim", "script", "static",
                                                                                 "trajectory")}),
    ("imu.mounting_rpy_deg=[[0, 0, 90]]", {}),
    ("imu.time_offset_s=0.1", {s: ("imu.time_offset_s", "recorded log") for s in ("jsbsim", "script", "static",
                                                                                   "trajectory")}),
    ("gnss.latency_s=0.2", {"recorded": ("gnss.latency_s", "recorded GNSS file has its own")}),
    ("gnss.mode=pseudorange", {"recorded": ("gnss.mode", "recorded GNSS file has its own")}),
    ("gnss.quality_scale={fixed: 2, float: 3, single: 10}",
     {s: ("gnss.quality_scale", "recorded GNSS file") for s in ("jsbsim", "script", "static", "trajectory")}
     | {"recorded": ("gnss.quality_scale", "RTKLIB .pos")}),
    ("truth.aircraft=c172p", {"script": ("truth.aircraft", "own aircraft"), "static": ("truth.aircraft", "jsbsim"),
                             "trajectory": ("truth.aircraft", "jsbsim"), "recorded": ("truth.aircraft", "jsbsim")}),
    ("truth.rate_hz=100", {"script": ("truth.rate_hz", "script's own"), "trajectory": ("truth.rate_hz", "file's own"),
                           "recorded": ("truth.rate_hz", "no truth rate")}),
    ("truth.initial.alt_m=1500", {"script": ("truth.initial", "script's own"),
                                  "trajectory": ("truth.initial", "starts where"),
                                  "recorded": ("truth.initial", "starts where")}),
    ("truth.manoeuvres=[{type: turn, heading_deg: 180, bank_deg: 20, direction: right}]", {s: ("truth.manoeuvres", "[]") for s in
                                                        ("script", "static", "trajectory", "recorded")}),
    ("filter.align_speed_mps=5", {s: ("filter.align_speed_mps", "filter.init align") for s in SOURCES}),
    ("filter.smoother=rts", {}),
    ("autopilot.type=ardupilot", {s: ("autopilot.type", "JSBSim aircraft") for s in ("script", "static", "trajectory",
                                                                                      "recorded")}
     | {"jsbsim": ("autopilot.type", "on_ground: true")}),      # (it works from a runway: test_ardupilot.py)
]


def _differs(*names):
    """The option acted: one of these output files differs from the run without it."""
    def check(s, out, base, base_s):
        return any((out / n).read_bytes() != (base / n).read_bytes() for n in names if (base / n).exists())
    check.__doc__ = f"{' or '.join(names)} differ from the run without it"
    return check


def _same(*names):
    """What the physics says of a key on a bench at rest: it changes nothing here."""
    def check(s, out, base, base_s):
        return all((out / n).read_bytes() == (base / n).read_bytes() for n in names)
    check.__doc__ = f"{' and '.join(names)} the same as without it (a bench at rest)"
    return check


def _says(doc, test):
    test.__doc__ = doc
    return test


# what each key must change where it works (s, out: the run's summary and folder; base, base_s: the
# same run's without the key)
EFFECTS = {
    "filter.init=align": _says("filter_init: align", lambda s, out, base, base_s: s["filter_init"].startswith("align")),
    "filter.init=truth": _says("filter_init: truth", lambda s, out, base, base_s: s["filter_init"].startswith("truth")),
    "filter.model=plugin": _says("filter_model: plugin", lambda s, out, base, base_s: s["filter_model"] == "plugin"
                                 and bool(s["plugin"]["name"])),
    "imu.sampling=instant": _differs("nav.csv"),
    "imu.mounting_rpy_deg=[[0, 0, 90]]": _differs("imu.csv", "nav.csv"),
    "imu.time_offset_s=0.1": _differs("nav.csv"),
    "gnss.latency_s=0.2": _differs("gnss.csv"),
    "gnss.mode=pseudorange": _says("gnss.mode pseudorange, gnss_raw.csv", lambda s, out, base, base_s:
                                   s["gnss"]["mode"] == "pseudorange" and (out / "gnss_raw.csv").is_file()),
    "truth.aircraft=c172p": _says("the truth names c172p and differs", lambda s, out, base, base_s:
                                  "c172p" in s["truth"] and _differs("truth.csv")(s, out, base, base_s)),
    "truth.rate_hz=100": _says("truth_rate_hz 100", lambda s, out, base, base_s:
                               s["truth_rate_hz"] == 100 and base_s["truth_rate_hz"] != 100),
    "truth.initial.alt_m=1500": _differs("truth.csv"),
    "truth.manoeuvres=[{type: turn, heading_deg: 180, bank_deg: 20, direction: right}]": _differs("truth.csv"),
    "filter.smoother=rts": _says("a smoothed estimate", lambda s, out, base, base_s: s["smoothed"]["pos_rms_m"]["horiz"]
                                 is not None and (out / "nav_smoothed.csv").is_file()),
}


def _in_process(*args):
    """The command in this process (as `harness ...` gives it: exit code and stderr), without a
    process start per case: 13 cases of each of five sources."""
    import contextlib
    import io
    import signal
    from types import SimpleNamespace
    from harness import cli as command
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = command.main([str(a) for a in args])
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    return SimpleNamespace(returncode=rc, stderr=err.getvalue())


# on the static bench: a GNSS latency delays a fix of a point that does not move
AT_REST = {"gnss.latency_s=0.2": _same("gnss.csv")}


@pytest.mark.parametrize("source", SOURCES)
def test_every_scenario_key_works_or_is_refused_in_one_line(tmp_path, source):
    """Each key either acts (EFFECTS: what it must change, against the same run without it) or
    exits 2 in one line naming it; exit 0 with nothing changed fails."""
    f = _scenario(tmp_path, source)
    base = tmp_path / "base"
    p = _in_process("run", str(f), "--out", str(base), "--quiet", "--no-plots", "--duration", "8")
    assert p.returncode == 0, p.stderr[-2000:]
    base_s = json.loads((base / "summary.json").read_text())
    for i, (kv, refused) in enumerate(KEYS):
        args = ["--set", kv]
        if kv.startswith("filter.model=plugin"):
            args += ["--set", f"filter.plugin={PLUGIN}"]
        out = tmp_path / f"o{i}"
        p = _in_process("run", str(f), "--out", str(out), "--quiet", "--no-plots", "--duration", "8", *args)
        if source in refused:
            key, words = refused[source]
            assert_one_line_error(p, f, key, words)
            assert not out.exists()
        else:
            assert p.returncode == 0, (kv, p.stderr[-2000:])
            s = json.loads((out / "summary.json").read_text())
            assert s["duration_s"] > 7.9
            effect = AT_REST.get(kv, EFFECTS[kv]) if source == "static" else EFFECTS[kv]
            assert effect(s, out, base, base_s), (source, kv, "exit 0 but not what it should change:", effect.__doc__)


def test_zero_velocity_updates_hold_a_simulated_bench_still(tmp_path):
    # GIVEN a simulated bench with a 1 mg accelerometer bias the filter is not told of, no GNSS
    base = ["--set", "truth.source=static", "--set", "truth.manoeuvres=[]", "--set", "gnss.enabled=false",
            "--set", "imu.grade=ideal", "--set", "imu.accel.bias_ug=[1000, 0, 0]", "--set", "filter.init=truth",
            "--set", "filter.imu.grade=tactical", "--set", "filter.initial_att_error_deg=[0, 0, 0]",
            "--set", "filter.initial_sigma={pos_m: [0.01, 0.01, 0.01], vel_mps: [0.001, 0.001, 0.001]}"]
    drift = {}
    for z in (False, True):
        out = tmp_path / f"z{z}"
        p = harness("run", "--duration", "60", "--quiet", "--no-plots", "--out", str(out), *base,
                    "--set", f"filter.zupt={str(z).lower()}")
        assert p.returncode == 0, p.stderr
        s = json.loads((out / "summary.json").read_text())
        drift[z] = s["errors"]["pos_final_m"]["horiz"]
        if z:
            assert s["zupt_updates"] >= 500          # 10 Hz once the 1 s window is full
    # THEN without them the bias walks the position away (0.5 b t^2 = 17.7 m in 60 s); with them it stays
    assert drift[False] == pytest.approx(0.5 * 1e-3 * 9.80665 * 60 ** 2, rel=0.1)
    assert drift[True] < 0.05 * drift[False]


def test_align_on_a_simulated_flight_starts_without_truth_and_stays_consistent():
    import harness as h
    r = h.run(overrides={"filter.init": "align"}, duration_s=300)
    started = np.flatnonzero(np.isfinite(r.nav[:, 0]))
    # it starts at the first fix with a second of accelerometer data behind it, from no truth at all
    assert r.t[started[0]] == pytest.approx(1.0) and np.isnan(r.nav[:started[0]]).all()
    assert r.summary["filter_init"].startswith("align")
    # levelled in flight (trim sideslip) to about 2 deg, heading from the course to well under 5 deg
    e0 = np.degrees(np.abs(r.err[started[0], 6:9]))
    assert e0[0] < 4 and e0[1] < 4 and e0[2] < 5, e0
    assert 5.5 < r.summary["consistency"]["nees_mean"] < 12.5


def test_compensation_applies_to_a_recorded_log(tmp_path):
    # GIVEN a recorded bench log with a 1 mg x-accelerometer bias that the scenario knows of
    n = 3001
    write_bench_imu(tmp_path / "imu.csv", n, (1e-3 * 9.80665, 0, 0))
    write_bench_truth(tmp_path / "truth.csv", n)
    drift = {}
    for comp in ("none", "bias"):
        s = tmp_path / f"{comp}.yaml"
        s.write_text("truth: {source: recorded, file: truth.csv}\nimu: {file: imu.csv, grade: ideal, "
                     "accel: {bias_ug: [1000, 0, 0]}}\ngnss: {enabled: false}\n"
                     f"ins: {{compensation: {comp}}}\nfilter: {{model: none}}\n")
        p = harness("run", str(s), "--quiet", "--no-plots", "--out", str(tmp_path / comp))
        assert p.returncode == 0, p.stderr
        drift[comp] = json.loads((tmp_path / comp / "summary.json").read_text())["errors"]["pos_final_m"]["horiz"]
    # THEN compensation removes the known bias before the INS, as on a simulated IMU
    assert drift["none"] == pytest.approx(0.5 * 1e-3 * 9.80665 * 30 ** 2, rel=0.1)
    assert drift["bias"] < 1e-3 * drift["none"]


def test_instant_sampling_is_honoured_with_the_imu_csv_format(tmp_path):
    # GIVEN an imu.csv whose rows are instantaneous samples of a ramp in z rate
    n = 201
    t = np.arange(n) * 0.01
    rows = np.column_stack([t, np.zeros(n), np.zeros(n), 0.1 * t, np.zeros((n, 2)), np.full(n, -9.8)])
    np.savetxt(tmp_path / "imu.csv", rows, delimiter=",", comments="", fmt="%.12g", header=IMU_HEADER)
    write_bench_truth(tmp_path / "truth.csv", n)
    got = {}
    for sampling in ("mean", "instant"):
        s = tmp_path / f"{sampling}.yaml"
        s.write_text(f"truth: {{source: recorded, file: truth.csv}}\nimu: {{file: imu.csv, grade: ideal, sampling: "
                     f"{sampling}}}\ngnss: {{enabled: false}}\nfilter: {{model: none}}\n")
        assert harness("run", str(s), "--quiet", "--no-plots", "--out", str(tmp_path / sampling)).returncode == 0
        got[sampling] = np.loadtxt(tmp_path / sampling / "imu.csv", delimiter=",", skiprows=1)
    # THEN as interval means the rows are taken as they are, as samples by the trapezoid rule:
    # half an interval's ramp apart
    d = got["mean"][5:50, 3] - got["instant"][5:50, 3]
    np.testing.assert_allclose(d, 0.5 * 0.1 * 0.01, rtol=1e-6)


def test_a_mounted_imu_on_a_simulated_source_still_closes(tmp_path):
    ov = ["--set", "imu.grade=ideal", "--set", "filter.model=none", "--set", "gnss.enabled=false",
          "--set", "truth.source=static", "--set", "truth.manoeuvres=[]", "--set", "truth.initial.heading_deg=0"]
    for name, extra in (("plain", []), ("mounted", ["--set", "imu.mounting_rpy_deg=[[0, 0, 90]]"])):
        assert harness("run", "--duration", "20", "--quiet", "--no-plots", "--out", str(tmp_path / name), *ov,
                       *extra).returncode == 0
    a = np.loadtxt(tmp_path / "plain" / "imu.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(tmp_path / "mounted" / "imu.csv", delimiter=",", skiprows=1)
    # the sensor's own axes are the body's turned by 90 deg in yaw: x_imu = y_body, y_imu = -x_body
    np.testing.assert_allclose(b[:, 1], a[:, 2], atol=1e-12)
    np.testing.assert_allclose(b[:, 2], -a[:, 1], atol=1e-12)
    e = np.loadtxt(tmp_path / "mounted" / "errors.csv", delimiter=",", skiprows=1)
    assert np.abs(e[:, 1:4]).max() < 1e-6
