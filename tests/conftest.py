import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"

# the only skips a run may have, each with its reason (anything else fails the session: a test that
# cannot run where its dependencies are installed is a failure, not a skip)
EXPECTED_SKIPS = ("only root can mount", "cannot mount a tmpfs here", "ArduPlane SITL binary not set")
_skipped = []


# each test's last measured duration (s), written by `make test-report`: the longest tests are
# handed out first, one at a time as a worker frees up (the Makefile's --maxschedchunk 1), so that
# the two workers end together
DURATIONS = ROOT / "tests" / "durations.json"
UNMEASURED_S = {True: 30.0, False: 2.0}          # a test not yet measured: slow, or fast
LONG_S = 5.0            # shorter tests keep their files' order (a module's fixtures are set up once per worker)
_durations = {}


def pytest_collection_modifyitems(config, items):
    import json
    known = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}

    def order(item):
        d = known.get(item.nodeid, UNMEASURED_S[item.get_closest_marker("slow") is not None])
        return (0, -d) if d >= LONG_S else (1, 0)
    items.sort(key=order)


def pytest_runtest_logreport(report):
    _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration
    if report.skipped:
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        _skipped.append((report.nodeid, reason))


def pytest_sessionfinish(session, exitstatus):
    unexpected = [(n, r) for n, r in _skipped if not any(e in r for e in EXPECTED_SKIPS)]
    if unexpected and exitstatus == 0:
        session.exitstatus = 1
    if os.environ.get("HARNESS_RECORD_DURATIONS") and _durations and not hasattr(session.config, "workerinput"):
        import json
        old = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
        old.update({k: round(v, 1) for k, v in _durations.items()})
        DURATIONS.write_text(json.dumps(dict(sorted(old.items())), indent=0) + "\n")


def pytest_terminal_summary(terminalreporter):
    unexpected = [(n, r) for n, r in _skipped if not any(e in r for e in EXPECTED_SKIPS)]
    for n, r in _skipped:
        terminalreporter.write_line(f"skipped ({'UNEXPECTED: fails the run' if (n, r) in unexpected else 'expected'}): "
                                    f"{n}: {r}")


def harness(*args, cwd=None, timeout=600, env=None):
    """Run the real CLI in a subprocess (``env``: variables to add); returns CompletedProcess with text output."""
    env = dict(os.environ, PYTHONWARNINGS="ignore", **(env or {}))
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=timeout, env=env)


def sigint_default():
    """preexec_fn for a child that a test sends SIGINT: a shell starting the tests in the
    background makes them (and so their children) ignore SIGINT, as POSIX says; the harness
    keeps an inherited ignoring, so the test gives its child the default back."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def run_cli():
    return harness


def real_arduplane():
    """HARNESS_ARDUPILOT's ArduPlane SITL binary where it is set and executable, else None."""
    exe = os.environ.get("HARNESS_ARDUPILOT")
    return exe if exe and os.path.isfile(exe) and os.access(exe, os.X_OK) else None


def use_fake_arduplane(tmp_path, monkeypatch):
    """HARNESS_ARDUPILOT set to the stand-in SITL (tests/fake_sitl.py); returns a function setting
    its misbehaviour (FAKE_SITL)."""
    exe = tmp_path / "fake-arduplane"
    exe.write_text(f"#!/bin/sh\nexec {sys.executable} {ROOT / 'tests' / 'fake_sitl.py'} \"$@\"\n")
    exe.chmod(0o755)
    monkeypatch.setenv("HARNESS_ARDUPILOT", str(exe))
    monkeypatch.setenv("FAKE_SITL_PIDS", str(tmp_path / "pids"))
    return lambda how="": monkeypatch.setenv("FAKE_SITL", how)


def free_udp_port():
    """A UDP port on 127.0.0.1 that nobody listens on (bound, then released)."""
    import socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def assert_one_line_error(p, path, key, allowed):
    """Bad input: exit 2 and one stderr line naming the file, the key and what is allowed."""
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert str(path) in lines[0] and key in lines[0] and allowed in lines[0], lines[0]


def assert_consistent(m, nis=True, min_epochs=50):
    """A campaign's montecarlo.json (or its ``smoothed`` block) is consistent: at each epoch the
    ensemble mean NEES over the runs lies in the chi-square(dof x runs)/runs 95 % band (and the
    NIS at each fix, with ``nis``) for at least the share a consistent filter gives, three
    binomial sigmas under 0.95 for the campaign's independent epochs (montecarlo.epoch_floor). The
    time-averaged figure is for display: it sits inside the one-epoch band with 4x the process noise."""
    for name in ("nees", "nis") if nis else ("nees",):
        frac, n, floor = m[f"{name}_epochs_in_band"], m[f"{name}_epochs"], m[f"{name}_epoch_floor"]
        assert n >= min_epochs and frac is not None, (name, n, frac)
        assert frac >= floor, (f"{name}: {frac:.3f} of {n} epochs in {m[f'{name}_epoch_band_95']}, under {floor:.3f} "
                               f"({m[f'{name}_epochs_effective']} independent); over {m[f'{name}_epochs_above_band']}, "
                               f"under {m[f'{name}_epochs_below_band']}; time average {m[f'{name}_mean']:.2f}")
    return m


def assert_flagged(m, over_confident, column=None):
    """A campaign whose filter is not consistent epoch by epoch says so: its NEES under the floor,
    mostly ``over_confident`` (or conservative), and its warning naming the error ``column``
    furthest from its sigma."""
    assert m["nees_epochs_in_band"] < m["nees_epoch_floor"], m
    above, below = m["nees_epochs_above_band"], m["nees_epochs_below_band"]
    assert (above > below) == over_confident, (above, below)
    w = [x for x in m["warnings"] if x.startswith("NEES inside its per-epoch")]
    assert len(w) == 1 and (column is None or f" {column} " in w[0]), m["warnings"]


TRUTH_HEADER = "t_s,lat_deg,lon_deg,alt_m,vn_mps,ve_mps,vd_mps,roll_deg,pitch_deg,yaw_deg"
IMU_HEADER = "t_s,wx_radps,wy_radps,wz_radps,fx_mps2,fy_mps2,fz_mps2"


def write_bench_truth(path, n, dt=0.01, t0=0.0):
    """truth.csv of a vehicle at rest at 45 N, 7 E, 100 m, level and heading north (times from t0)."""
    t = t0 + np.arange(n) * dt
    np.savetxt(path, np.column_stack([t, np.full(n, 45.0), np.full(n, 7.0), np.full(n, 100.0), np.zeros((n, 6))]),
               delimiter=",", header=TRUTH_HEADER, comments="", fmt="%.6f")
    return path


def write_bench_imu(path, n, accel_bias_mps2=(0.0, 0.0, 0.0), dt=0.01, t0=0.0):
    """imu.csv of an ideal IMU at rest there (Earth rate, minus gravity) plus an accelerometer bias
    (times from t0)."""
    from harness.ins import earth
    lat = np.radians(45.0)
    t = t0 + np.arange(n) * dt
    w = np.tile([earth.OMEGA_IE * np.cos(lat), 0.0, -earth.OMEGA_IE * np.sin(lat)], (n, 1))
    f = np.tile(-earth.gravity_n_py(lat, 100.0) + np.asarray(accel_bias_mps2), (n, 1))
    np.savetxt(path, np.column_stack([t, w, f]), delimiter=",", comments="", fmt="%.12g", header=IMU_HEADER)
    return path
