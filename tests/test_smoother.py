"""The RTS smoother (filter.smoother: rts): its backward pass against the textbook smoother, the
command's outputs, and what it buys inside a GNSS outage over 20 seeds."""
import csv
import json

import numpy as np
import pytest

from harness import cli
from harness.filter import smoother
from conftest import assert_consistent, assert_one_line_error, harness


def _linear_case(seed, every):
    """A constant-velocity track (position, velocity), its position measured every ``every``-th
    of 60 steps: an open-loop Kalman filter and RTS smoother as the textbook writes them, and
    the same filter run closed-loop (each correction fed back, as the EKF does) recorded as the
    smoother's nodes, one per step."""
    rng = np.random.default_rng(seed)
    T, n, q, r = 0.5, 60, 0.04, 4.0
    Phi = np.array([[1.0, T], [0.0, 1.0]])
    Q = q * np.array([[T ** 3 / 3, T ** 2 / 2], [T ** 2 / 2, T]])
    H = np.array([[1.0, 0.0]])
    x_true = np.array([0.0, 1.0])
    x, P = np.array([3.0, 0.0]), np.diag([9.0, 1.0])
    xs_f, Ps_f, xs_p, Ps_p = [x.copy()], [P.copy()], [None], [None]
    nodes = np.zeros(n + 1, smoother.node_dtype(2))
    nodes[0]["k"], nodes[0]["p_prior"], nodes[0]["p_post"], nodes[0]["phi"] = 0, P, P, np.eye(2)
    for k in range(1, n + 1):
        x_true = Phi @ x_true + rng.multivariate_normal([0, 0], Q)
        x, Pm = Phi @ x, Phi @ P @ Phi.T + Q
        xs_p.append(x.copy())
        Ps_p.append(Pm.copy())
        dx = np.zeros(2)
        P = Pm
        if k % every == 0:
            z = H @ x_true + rng.normal(0.0, np.sqrt(r))
            K = Pm @ H.T / (H @ Pm @ H.T + r)
            dx = -(K @ (z - H @ x))               # the error estimate (estimate minus truth) fed back
            x = x - dx
            P = (np.eye(2) - K @ H) @ Pm
        xs_f.append(x.copy())
        Ps_f.append(P.copy())
        nodes[k]["k"], nodes[k]["dx"], nodes[k]["p_prior"], nodes[k]["p_post"], nodes[k]["phi"] = k, dx, Pm, P, Phi
    xs, Ps = [None] * (n + 1), [None] * (n + 1)
    xs[n], Ps[n] = xs_f[n], Ps_f[n]
    for k in range(n - 1, -1, -1):
        A = Ps_f[k] @ Phi.T @ np.linalg.inv(Ps_p[k + 1])
        xs[k] = xs_f[k] + A @ (xs[k + 1] - xs_p[k + 1])
        Ps[k] = Ps_f[k] + A @ (Ps[k + 1] - Ps_p[k + 1]) @ A.T
    return np.array(xs_f), nodes, np.array(xs), np.array(Ps)


@pytest.mark.parametrize("every", [1, 4])
def test_the_backward_pass_over_a_closed_loop_filter_is_the_textbook_rts_smoother(every):
    # GIVEN a linear filter run closed-loop and recorded as nodes, and the open-loop textbook smoother
    x_fwd, nodes, x_rts, P_rts = _linear_case(3, every)
    # WHEN the harness's backward pass runs over the nodes
    d_post, d_prior, P = smoother.backward(nodes)
    # THEN the forward estimate minus the smoothed error is the textbook's smoothed state, and the covariances agree
    np.testing.assert_allclose(x_fwd - d_post, x_rts, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P, P_rts, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(d_prior - d_post, nodes["dx"], atol=0)
    # and the smoothed covariance is never larger than the filtered one
    assert np.all(np.diagonal(P, axis1=1, axis2=2) <= np.diagonal(nodes["p_post"], axis1=1, axis2=2) + 1e-12)


def test_nodes_without_a_measurement_between_two_updates_change_nothing_at_the_updates():
    # GIVEN the same filter recorded at every step, and with the steps between updates merged into one
    # transition (what the EKF records between two nodes)
    x_fwd, nodes, _, _ = _linear_case(5, 4)
    d_all, _, P_all = smoother.backward(nodes)
    keep = np.flatnonzero(nodes["k"] % 4 == 0)
    merged = nodes[keep].copy()
    for j in range(1, keep.size):
        phi = np.eye(2)
        for k in range(keep[j - 1] + 1, keep[j] + 1):
            phi = nodes[k]["phi"] @ phi
        merged[j]["phi"] = phi
    d_m, _, P_m = smoother.backward(merged)
    # THEN the smoothed errors and covariances at the updates are the same
    np.testing.assert_allclose(d_m, d_all[keep], atol=1e-9)
    np.testing.assert_allclose(P_m, P_all[keep], rtol=1e-9, atol=1e-12)
    # and between them the interpolation meets the nodes exactly
    d, P, exact = smoother.at_epochs(nodes["k"], merged["k"], *smoother.backward(merged))
    assert exact.sum() == keep.size and np.allclose(d[keep], d_m)


def test_a_state_without_variance_gets_no_gain():
    P = np.diag([4.0, 0.0])
    A = smoother._gain(P, np.eye(2), P)
    assert np.array_equal(A, np.diag([1.0, 0.0]))


def _run(tmp_path, name, *sets, duration="150"):
    out = tmp_path / name
    p = harness("run", "--duration", duration, "--no-plots", "--quiet", "--out", str(out),
                "--set", "gnss.outages=[{start_s: 60, end_s: 100}]", *sets)
    assert p.returncode == 0, p.stderr
    return out, json.loads((out / "summary.json").read_text())


def test_the_command_writes_nav_smoothed_and_its_block_and_leaves_the_forward_run_alone(tmp_path, capsys):
    # GIVEN a MEMS flight with a 40 s outage, run without and with the smoother
    plain, s0 = _run(tmp_path, "plain", "--set", "imu.grade=commercial_mems")
    rts, s1 = _run(tmp_path, "rts", "--set", "imu.grade=commercial_mems", "--set", "filter.smoother=rts")
    # THEN the forward run's files are byte for byte what they are without it
    for f in ("nav.csv", "errors.csv", "truth.csv", "gnss.csv"):
        assert (plain / f).read_bytes() == (rts / f).read_bytes(), f
    assert s1["errors"] == s0["errors"] and "smoothed" not in s0
    # nav_smoothed.csv has nav.csv's columns and rows; no scratch file is left behind
    nav = (rts / "nav.csv").read_text().splitlines()
    sm = (rts / "nav_smoothed.csv").read_text().splitlines()
    assert sm[0] == nav[0] and len(sm) == len(nav)
    assert sorted(p.name for p in rts.iterdir() if p.name.startswith(".")) == []
    # the smoothed block has the errors block's figures, the outage and the NEES at the nodes
    b = s1["smoothed"]
    assert set(s1["errors"]) <= set(b) and b["consistency"]["nees_dof"] == 9
    assert b["consistency"]["nees_epochs"] == 151          # a node each second, the fixes' epochs
    fwd, smo = s1["outages"][0]["horiz_drift_max_m"], b["outages"][0]["horiz_drift_max_m"]
    assert smo < fwd / 3, (smo, fwd)
    assert b["pos_rms_m"]["horiz"] < s1["errors"]["pos_rms_m"]["horiz"]
    # the file's rows are the block's: the smoothed horizontal error inside the outage, from the CSVs
    tru = np.loadtxt(rts / "truth.csv", delimiter=",", skiprows=1)
    rows = np.genfromtxt(rts / "nav_smoothed.csv", delimiter=",", skip_header=1)
    inside = (rows[:, 0] >= 60) & (rows[:, 0] <= 100)
    dn = np.radians(rows[inside, 1] - tru[inside, 1]) * 6.37e6
    de = np.radians(rows[inside, 2] - tru[inside, 2]) * 6.37e6 * np.cos(np.radians(tru[inside, 1]))
    assert abs(np.hypot(dn, de).max() - smo) < 0.01 * smo + 0.01
    # its sigmas are smaller than the forward ones inside the outage
    fsig = np.genfromtxt(rts / "nav.csv", delimiter=",", skip_header=1)[inside, 10]
    assert np.all(rows[inside, 10] < fsig)
    # the command's printed summary has a smoothed line
    cli._print_summary(s1, rts)
    assert "smoothed      position RMS" in capsys.readouterr().out
    # and harness report shows the forward filter and the smoother side by side
    p = harness("report", str(rts), "--out", str(tmp_path / "rep"))
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("| default")]
    assert len(lines) == 2 and "psi15 + RTS" in lines[1]
    assert (tmp_path / "rep" / "figures" / "smoothed_rts.png").is_file()


def test_the_smoother_on_a_recorded_log(tmp_path):
    # GIVEN a simulated flight's files read back as a recorded log with its truth as reference
    sim, _ = _run(tmp_path, "sim", "--set", "imu.grade=tactical", "--set", "gnss.outages=[]", duration="120")
    f = tmp_path / "log.yaml"
    f.write_text(f"truth: {{source: recorded, file: {sim / 'truth.csv'}}}\n"
                 f"imu: {{file: {sim / 'imu.csv'}, grade: tactical}}\n"
                 f"gnss: {{file: {sim / 'gnss.csv'}, outages: [{{start_s: 50, end_s: 80}}]}}\n"
                 "filter: {model: psi15, smoother: rts}\n")
    out = tmp_path / "o"
    p = harness("run", str(f), "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    # THEN it smooths the log as it smooths a simulation
    assert s["smoothed"]["outages"][0]["horiz_drift_max_m"] < s["outages"][0]["horiz_drift_max_m"] / 3
    assert (out / "nav_smoothed.csv").is_file()


def test_checking_a_smoothed_scenario_leaves_no_scratch_files(tmp_path, monkeypatch):
    # GIVEN the system's temporary folder pointed at an empty one
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    f = tmp_path / "s.yaml"
    f.write_text("filter: {smoother: rts}\n")
    from harness import api, config
    # WHEN a scenario with the smoother is checked (built, never run) and run without a folder
    api.check(*config.load(f))
    api.run(f, duration_s=3, plots=False, keep_series=False)
    # THEN no scratch folder of the smoother is left
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".smoother")]


@pytest.mark.parametrize("model", ["none", "plugin"])
def test_the_smoother_needs_the_builtin_filter(tmp_path, model):
    f = tmp_path / "s.yaml"
    extra = ", plugin: 'examples/my_filter.py:MyFilter'" if model == "plugin" else ""
    f.write_text(f"filter: {{model: {model}, smoother: rts{extra}}}\n")
    p = harness("run", str(f), "--quiet", "--out", str(tmp_path / "o"))
    assert_one_line_error(p, f, "filter.smoother", "allowed with")
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_smoothed_outage_error_is_a_third_of_the_forward_one_and_consistent_over_20_seeds(tmp_path):
    # GIVEN the default flight with its 60 s outage, tactical and MEMS, 20 seeds each, smoothed
    out = tmp_path / "mc"
    p = harness("montecarlo", "--runs", "20", "--workers", "1", "--no-plots", "--quiet", "--out", str(out), "--set", "filter.smoother=rts",
                "--sweep", "imu.grade=tactical,commercial_mems")
    assert p.returncode == 0, p.stderr
    for grade in ("tactical", "commercial_mems"):
        d = out / f"imu.grade={grade}"
        m = json.loads((d / "montecarlo.json").read_text())
        runs = list(csv.DictReader(open(d / "runs.csv")))
        fwd = np.array([float(r["outages.0.horiz_drift_max_m"]) for r in runs])
        smo = np.array([float(r["smoothed.outages.0.horiz_drift_max_m"]) for r in runs])
        print(f"\n{grade}: outage drift forward {fwd.mean():.2f} m, smoothed {smo.mean():.2f} m; smoothed NEES "
              f"epochs in band {m['smoothed']['nees_epochs_in_band']:.3f}")
        # THEN inside the outage the smoothed horizontal error is at most a third of the forward one, in every run
        assert len(runs) == 20 and np.all(smo <= fwd / 3), (smo / fwd).max()
        # and the smoothed estimate is consistent epoch by epoch over the 20 runs (at its nodes, where
        # the smoothed covariance is exact)
        assert m["smoothed"]["runs"] == 20
        assert_consistent(m["smoothed"], nis=False)
        assert_consistent(m)                  # and the forward estimate (Q x 2 fails the MEMS one: 0.743 < 0.797)
        assert m["smoothed"]["outages"][0]["horiz_drift_max_m"]["mean"] < m["outages"][0]["horiz_drift_max_m"]["mean"] / 3
