"""Monte Carlo campaigns: consistency over 20 runs, determinism across workers and a real Dask
cluster, resuming after SIGINT."""
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, assert_consistent, harness, sigint_default

SHORT = ["--set", "duration_s=120", "--set", "gnss.outages=[{start_s: 60, end_s: 90}]"]


def _mc(out, *args, timeout=600):
    p = harness("montecarlo", "--out", str(out), "--quiet", *args, timeout=timeout)
    assert p.returncode == 0, p.stdout + p.stderr
    return json.loads((out / "montecarlo.json").read_text())


def _same(a, b):
    a, b = dict(a), dict(b)
    a.pop("wall_s"), b.pop("wall_s")
    return a == b


def _figures(runs_csv):
    """Each run's figures from runs.csv, without the timings (which differ from run to run)."""
    rows = list(csv.DictReader(open(runs_csv)))
    keep = ("seed", "errors.", "outages.", "consistency.", "estimated_bias.", "gnss_updates.")
    return [{k: v for k, v in r.items() if k.startswith(keep)} for r in rows]


@pytest.mark.slow
def test_the_per_epoch_band_refuses_a_mistuned_filter_the_time_average_passes(tmp_path):
    """20 runs of the default flight with four times the process noise: the time-averaged NEES, 7.49, sits
    inside [7.24, 10.95], the band of one epoch; epoch by epoch it is in band at 0.650, under the 0.766 a
    consistent filter gives for its 13 independent epochs (the filter as tuned: 0.858 over 0.749, test_filter's
    psi15 test), conservative, and the campaign says so. Over the first 120 s alone the test cannot tell them
    apart (Q x 4: 0.783 against a floor of 0.678 for 6 independent epochs): a short flight has too few."""
    bad = _mc(tmp_path / "q4", "--runs", "20", "--workers", "1", "--no-plots", "--set", "filter.q_scale=4")
    lo, hi = bad["nees_bounds_95"]
    assert lo <= bad["nees_mean"] <= hi                     # the old test passed it
    assert bad["nees_epochs"] == 600 and bad["nees_epochs_in_band"] < bad["nees_epoch_floor"], bad
    assert bad["nees_epochs_below_band"] > 0.3 and bad["nees_epochs_above_band"] == 0     # too much Q: conservative
    share = f"conservative at {round(100 * bad['nees_epochs_below_band'])}%"      # the warning says how often
    assert any(w.startswith("NEES inside its per-epoch 95 % band") and share in w
               for w in bad["warnings"]), bad["warnings"]


@pytest.mark.slow
def test_20_runs_are_consistent_and_independent_of_the_worker_count(tmp_path):
    # GIVEN 20 runs of the default scenario, psi15, tactical, over its first 120 s with an outage
    # (the whole 10-minute flight's 20 seeds are test_filter's psi15 consistency test)
    two = _mc(tmp_path / "w2", "--runs", "20", "--workers", "2", *SHORT)
    # THEN it is consistent epoch by epoch
    assert two["runs"] == 20 and two["seeds"] == list(range(1, 21)) and not two["failed"]
    assert_consistent(two)
    # AND one worker gives the same numbers for the same seeds (each run depends on its seed only)
    _mc(tmp_path / "w1", "--runs", "8", "--workers", "1", *SHORT)
    assert _figures(tmp_path / "w1" / "runs.csv") == _figures(tmp_path / "w2" / "runs.csv")[:8]
    # runs.csv: one row per run with the seed and every summary figure; the plots exist
    rows = (tmp_path / "w2" / "runs.csv").read_text().splitlines()
    assert len(rows) == 21 and rows[0].startswith("seed,") and "consistency.nees_mean" in rows[0]
    for f in ("envelopes.png", "consistency.png", "outage_1_drift.png"):
        assert (tmp_path / "w2" / f).stat().st_size > 10000


def _free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.slow
def test_a_real_dask_cluster_gives_the_same_campaign(tmp_path):
    port = _free_port()
    dask = str(Path(sys.executable).parent / "dask")          # the `dask` command of this environment
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    sched = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=tmp_path)
    workers = [subprocess.Popen([dask, "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--no-dashboard"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=tmp_path)
               for _ in range(2)]
    try:
        from dask.distributed import Client
        with Client(f"tcp://127.0.0.1:{port}", timeout="120s") as c:    # waits for the scheduler to listen
            c.wait_for_workers(2, timeout=120)
        on_cluster = _mc(tmp_path / "cluster", "--runs", "6", "--scheduler", f"tcp://127.0.0.1:{port}", *SHORT)
    finally:
        for p in workers + [sched]:
            p.terminate()
        for p in workers + [sched]:
            p.wait(20)
    local = _mc(tmp_path / "local", "--runs", "6", "--workers", "2", *SHORT)
    assert _same(on_cluster, local)


@pytest.mark.slow
def test_an_interrupted_campaign_resumes_without_redoing_runs(tmp_path):
    out = tmp_path / "mc"
    cmd = [sys.executable, "-m", "harness", "montecarlo", "--runs", "12", "--workers", "2", "--quiet",
           "--out", str(out), *SHORT]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=sigint_default)
    runs = out / "runs"
    deadline = time.time() + 300
    while time.time() < deadline and len(list(runs.glob("seed_*.npz"))) < 3:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    done = {f.name: f.stat().st_mtime_ns for f in runs.glob("seed_*.npz")}
    assert 3 <= len(done) < 12, len(done)
    assert not (out / "montecarlo.json").exists()
    # WHEN started again with the same arguments
    resumed = _mc(out, "--runs", "12", "--workers", "2", *SHORT)
    # THEN the finished runs were reused, not redone, and the result is an uninterrupted campaign's
    after = {f.name: f.stat().st_mtime_ns for f in runs.glob("seed_*.npz")}
    assert all(after[k] == v for k, v in done.items()) and len(after) == 12
    straight = _mc(tmp_path / "straight", "--runs", "12", "--workers", "2", *SHORT)
    assert _same(resumed, straight)


@pytest.mark.slow
def test_sweep_writes_one_campaign_per_point_and_a_comparison(tmp_path):
    p = harness("montecarlo", "--runs", "3", "--workers", "2", "--quiet", "--out", str(tmp_path / "sw"), *SHORT,
                "--sweep", "imu.grade=tactical,commercial_mems")
    assert p.returncode == 0, p.stderr
    table = (tmp_path / "sw" / "comparison.md").read_text()
    assert "imu.grade=tactical" in table and "imu.grade=commercial_mems" in table
    t = json.loads((tmp_path / "sw" / "imu.grade=tactical" / "montecarlo.json").read_text())
    m = json.loads((tmp_path / "sw" / "imu.grade=commercial_mems" / "montecarlo.json").read_text())
    # the MEMS IMU drifts more in the outage than the tactical one
    assert m["outages"][0]["horiz_drift_max_m"]["mean"] > 3 * t["outages"][0]["horiz_drift_max_m"]["mean"]


@pytest.mark.slow
def test_bad_arguments_exit_2(tmp_path):
    p = harness("montecarlo", "--runs", "0", "--out", str(tmp_path / "x"))
    assert p.returncode == 2 and "--runs" in p.stderr
    p = harness("montecarlo", "--runs", "2", "--out", str(tmp_path / "x"), "--sweep", "imu.grade")
    assert p.returncode == 2 and "KEY=V1,V2" in p.stderr
    _mc(tmp_path / "y", "--runs", "2", "--workers", "1", *SHORT)
    p = harness("montecarlo", "--runs", "3", "--out", str(tmp_path / "y"), *SHORT)
    assert p.returncode == 2 and "different campaign" in p.stderr


def test_the_flight_flown_while_the_workers_start_is_the_campaigns_flight():
    """The first campaign's flight, flown in a thread while the workers start, holds the rows
    flying it in the campaign gives, bit for bit; a flight that cannot be flown raises its
    one-line error where the campaign would have flown it."""
    from harness import config, montecarlo
    from harness.errors import UserError
    sc, path = config.load(None, duration_s=20)
    ahead = montecarlo.Flight(sc, path).result()
    assert np.array_equal(ahead.rows, montecarlo.fly(sc, path).rows)
    bad, path = config.load(None, [("truth.initial.speed_kts", 400.0)], duration_s=20)
    with pytest.raises(UserError, match="does not trim"):
        montecarlo.Flight(bad, path).result()


def test_envelopes_of_runs_that_start_without_sigmas_warn_of_nothing(tmp_path):
    # GIVEN two runs whose first epochs have no filter sigma yet (a navigator still aligning)
    import warnings

    from harness.outputs import plots
    t = np.arange(50) * 0.1
    sig = np.full((50, 9), 0.5)
    sig[:10] = np.nan
    series = [{"t": t, "abs_err": np.abs(np.random.default_rng(s).normal(size=(50, 9))), "sig": sig} for s in (1, 2)]
    # THEN the envelope plot is drawn without a RuntimeWarning (an all-NaN mean) on stderr
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plots.envelopes(tmp_path / "env.png", series, [], "t", 2)
    assert (tmp_path / "env.png").stat().st_size > 0
