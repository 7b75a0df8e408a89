"""The INS/GNSS filter: free-INS error physics, Jacobians, consistency over seeds, accuracy,
outages, outliers and bad samples."""
import json
import math

import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.spatial.transform import Rotation

from harness import api, cli, config
from harness.errors import RunError
from harness.filter import ekf
from harness.filter.states import MODELS, Idx
from harness.ins import earth, mechanization
from harness.sensors import imu as imu_model
from harness.units import DPH_TO_RADPS, UG_TO_MPS2
from conftest import assert_consistent, assert_flagged, assert_one_line_error, harness

BENCH_FREE = [("imu.grade", "ideal"), ("truth.source", "static"), ("truth.manoeuvres", []), ("truth.rate_hz", 100),
              ("truth.initial.heading_deg", 0.0), ("filter.model", "none"), ("gnss.enabled", False)]


def _run(ov, duration_s=None, seed=None):
    sc, p = config.load(None, ov, duration_s=duration_s, seed=seed)
    return api.run_scenario(sc, p)


# ---------------------------------------------------------------- free INS physics
def test_accelerometer_bias_gives_half_b_t_squared():
    # GIVEN an INS at rest heading north with only an x-accelerometer bias b
    b_ug = 1000.0
    r = _run(BENCH_FREE + [("imu.accel.bias_ug", [b_ug, 0, 0])], duration_s=60)
    # THEN the north error is 0.5 b t^2 at 60 s
    expect = 0.5 * b_ug * UG_TO_MPS2 * 60.0 ** 2
    assert r.err[-1, 0] == pytest.approx(expect, rel=0.05)
    assert abs(r.err[-1, 1]) < 0.01 * expect


def test_horizontal_gyro_bias_gives_g_e_t_cubed_over_6():
    # GIVEN a y (east-pointing) gyro bias e at rest heading north
    e_dph = 10.0
    r = _run(BENCH_FREE + [("imu.gyro.bias_dph", [0, e_dph, 0])], duration_s=120)
    g = np.linalg.norm(earth.gravity_n_py(math.radians(45.5), 1000.0))
    expect = g * e_dph * DPH_TO_RADPS * 120.0 ** 3 / 6.0
    horiz = math.hypot(r.err[-1, 0], r.err[-1, 1])
    assert horiz == pytest.approx(expect, rel=0.10)
    # the tilt about east makes gravity leak into the north channel
    assert abs(r.err[-1, 0]) > 0.9 * horiz


def test_one_hour_run_shows_the_schuler_oscillation():
    r = _run(BENCH_FREE + [("imu.accel.bias_ug", [200.0, 0, 0])], duration_s=3600)
    lat, h = math.radians(45.5), 1000.0
    r_n, r_e = earth.radii_vec(lat)
    g = np.linalg.norm(earth.gravity_n_py(lat, h))
    period_theory = 2 * math.pi * math.sqrt((math.sqrt(r_n * r_e) + h) / g)
    assert period_theory / 60 == pytest.approx(84.4, abs=0.3)
    # the north velocity error of a bias b is (b / w_s) sin(w_s t): fit its period
    t, vn = r.t, r.err[:, 3]
    (amp, w, ph), _ = curve_fit(lambda t, a, w, p: a * np.sin(w * t + p), t, vn, p0=[vn.max(), 2 * math.pi / 5000, 0])
    assert 2 * math.pi / w == pytest.approx(period_theory, rel=0.02)
    assert abs(amp) == pytest.approx(200.0 * UG_TO_MPS2 / (2 * math.pi / period_theory), rel=0.05)


# ---------------------------------------------------------------- Jacobians
def _skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _dtheta(lat, h, dr):
    """Rotation of the computer frame (at the estimated position) from the true NED frame."""
    r_n, r_e = earth.radii_vec(lat)
    return np.array([dr[1] / (r_e + h), -dr[0] / (r_n + h), -dr[1] * np.tan(lat) / (r_e + h)])


def _perturb(nav, x):
    """The navigation state with the psi-model error x = (dr, dv, psi) added: dv and psi are in
    the computer frame, so v = v_true + dv - dtheta x v and phi = psi + dtheta."""
    out = nav.copy()
    lat, h = nav[0], nav[2]
    r_n, r_e = earth.radii_vec(lat)
    dr, dv, psi = x[0:3], x[3:6], x[6:9]
    out[0] = lat + dr[0] / (r_n + h)
    out[1] = nav[1] + dr[1] / ((r_e + h) * np.cos(lat))
    out[2] = h - dr[2]
    dth = _dtheta(lat, h, dr)
    out[3:6] = nav[3:6] + dv - np.cross(dth, nav[3:6])
    out[6:15] = ((np.eye(3) - _skew(psi + dth)) @ nav[6:15].reshape(3, 3)).reshape(9)
    return out


def _error(nav_e, nav_t):
    dr = earth.ned_error_m(nav_e[0], nav_e[1], nav_e[2], nav_t[0], nav_t[1], nav_t[2])
    dth = _dtheta(nav_t[0], nav_t[2], dr)
    dv = nav_e[3:6] - nav_t[3:6] + np.cross(dth, nav_t[3:6])
    phi = Rotation.from_matrix(nav_t[6:15].reshape(3, 3) @ nav_e[6:15].reshape(3, 3).T).as_rotvec()
    return np.concatenate([dr, dv, phi - dth])


SCALES = np.array([1, 1, 1, 0.01, 0.01, 0.01, 1e-5, 1e-5, 1e-5, 1e-6, 1e-6, 1e-6,
                   1e-4, 1e-4, 1e-4, 1e-5, 1e-5, 1e-5, 1e-5, 1e-5, 1e-5])


def _phi_fd(nav, dth, dv, dt, nx):
    """Transition matrix of one mechanisation step by central differences."""
    w = mechanization.new_work()
    base = nav.copy()
    mechanization.step(base, dth, dv, dt, 0, w)
    Phi = np.zeros((nx, nx))
    for j in range(nx):
        cols = []
        for sgn in (1.0, -1.0):
            x = np.zeros(21)
            x[j] = sgn * SCALES[j]
            n = _perturb(nav, x[:9])
            # sensor states: what is left of the sensor error, added to the true increments
            mechanization.step(n, dth * (1 + x[Idx.SG]) + x[Idx.BG] * dt, dv * (1 + x[Idx.SA]) + x[Idx.BA] * dt, dt, 0, w)
            e = np.concatenate([_error(n, base), x[9:nx]])
            cols.append(e)
        Phi[:, j] = (cols[0] - cols[1]) / (2 * SCALES[j])
    return Phi


def _phi_model(model, nav, f_b, w_b, dt, nx):
    F = np.zeros((nx, nx))
    ekf.build_F(F, MODELS[model][0], nav, f_b, w_b, 1e12, 1e12, 0)
    Ft = F * dt
    return np.eye(nx) + Ft + Ft @ Ft / 2


def _states(n):
    rng = np.random.default_rng(11)
    for i in range(n):
        lat, h = math.radians(rng.uniform(-70, 70)), rng.uniform(0, 8000)
        v = rng.uniform(-200, 200, 3) * np.array([1, 1, 0.1])
        C = Rotation.random(random_state=100 + i).as_matrix()
        f_b = C.T @ -earth.gravity_n_py(lat, h) + rng.normal(0, 3, 3)
        yield mechanization.new_nav(lat, rng.uniform(-3, 3), h, v, C), f_b, rng.normal(0, 0.3, 3)


# differences allowed, in units of the perturbation sizes (SCALES): 2 % of the largest entry of
# the same block (the model resolves f_b with C at the end of the step, the mechanisation turns
# through it: |w| dt / 2 of |f|) plus 2e-8, a hundred times below the smallest physical term
# kept (g/R in the velocity error, 1.5e-6)
RTOL, ATOL = 0.02, 2e-8
BLOCKS = [slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15), slice(15, 18), slice(18, 21)]


def _tol(fd):
    d = np.abs(fd - np.eye(fd.shape[0]))
    tol = np.empty_like(d)
    nb = fd.shape[0] // 3
    for bi in BLOCKS[:nb]:
        for bj in BLOCKS[:nb]:
            tol[bi, bj] = RTOL * d[bi, bj].max() + ATOL
    return tol


@pytest.mark.parametrize("model", ["psi9", "psi15", "psi21"])
def test_F_matches_finite_differences_of_the_mechanisation(model):
    nx = MODELS[model][1]
    dt = 0.01
    S = np.diag(SCALES[:nx])
    Si = np.linalg.inv(S)
    for nav, f_b, w_b in _states(5):
        fd = Si @ _phi_fd(nav, w_b * dt, f_b * dt, dt, nx) @ S
        mo = Si @ _phi_model(model, nav, f_b, w_b, dt, nx) @ S
        bad = np.abs(mo - fd) > _tol(fd)
        assert not bad.any(), f"{model}: entries {np.argwhere(bad)[:5].tolist()} differ"


def test_simplified9_drops_only_the_terms_of_eq_4_to_6():
    dt, nx = 0.01, 9
    S = np.diag(SCALES[:nx])
    Si = np.linalg.inv(S)
    dropped = np.zeros((9, 9), bool)
    dropped[0:3, 0:3] = dropped[3:6, 0:6] = dropped[6:9, 6:9] = True   # -w_en x dr, gravity, Coriolis, -w_in x psi
    for nav, f_b, w_b in _states(3):
        fd = Si @ _phi_fd(nav, w_b * dt, f_b * dt, dt, nx) @ S
        mo = Si @ _phi_model("simplified9", nav, f_b, w_b, dt, nx) @ S
        bad = (np.abs(mo - fd) > _tol(fd)) & ~dropped
        assert not bad.any(), np.argwhere(bad).tolist()
        # what it drops is real: the vertical gravity gradient 2 g / R among them
        assert np.abs(mo - fd)[dropped].max() > 1e-6


# ---------------------------------------------------------------- consistency over seeds
@pytest.mark.slow
def test_psi15_is_consistent_over_20_seeds_and_simplified9_is_documented(tmp_path, record_property):
    # GIVEN 20 seeded runs of the default scenario (tactical, psi15, GNSS white errors), and the same with
    # simplified9, through harness montecarlo (one shared flight)
    p = harness("montecarlo", "--runs", "20", "--workers", "1", "--no-plots", "--quiet", "--out", str(tmp_path / "mc"),
                "--sweep", "filter.model=psi15,simplified9")
    assert p.returncode == 0, p.stderr
    res, simp = (json.loads((tmp_path / "mc" / f"filter.model={m}" / "montecarlo.json").read_text())
                 for m in ("psi15", "simplified9"))
    # THEN at each epoch the ensemble NEES (9 dof) and at each fix the NIS (6 dof) lie inside their
    # two-sided 95 % bands for the share of epochs a consistent filter gives
    assert_consistent(res)
    # simplified9 on an uncompensated tactical IMU has no bias states and no Earth-rate,
    # Coriolis or gravity terms; the biases enter it as noise (filter/tuning.py, BIAS_AS_NOISE_TAU_S).
    # Documented, not asserted: NEES about 6 (conservative), NIS about 5, horizontal RMS about 11 m
    # against psi15's 1 m
    record_property("simplified9_nees_mean", simp["nees_mean"])
    record_property("simplified9_nis_mean", simp["nis_mean"])
    h, hs = res["pos_rms_m"]["horiz"]["mean"], simp["pos_rms_m"]["horiz"]["mean"]
    print(f"\npsi15 NEES epochs in band {res['nees_epochs_in_band']:.3f}, NIS {res['nis_epochs_in_band']:.3f}; "
          f"simplified9 NEES {simp['nees_mean']:.1f}, NIS {simp['nis_mean']:.2f}, horiz RMS {hs:.1f} m vs {h:.2f} m")
    assert h < 0.5 * hs     # what the bias states buy on this IMU


# ---------------------------------------------------------------- accuracy and outages
def test_psi15_accuracy_with_white_gnss():
    r = _run([])
    sig_gnss = config.load(None)[0].gnss.pos_sigma_m
    horiz = np.hypot(r.err[:, 0], r.err[:, 1])
    assert np.sqrt(np.mean(horiz ** 2)) < sig_gnss[0]
    after = r.t > 60.0
    att = np.degrees(np.sqrt(np.mean(r.err[after, 6:9] ** 2, axis=0)))
    assert att[0] < 0.1 and att[1] < 0.1, att


def test_outage_drift_tactical_vs_mems_and_reacquisition():
    out = {}
    for grade in ("tactical", "commercial_mems"):
        r = _run([("imu.grade", grade), ("ins.compensation", "bias")])
        o = r.scenario.gnss.outages[0]
        m = (r.t >= o.start_s) & (r.t <= o.end_s)
        out[grade] = np.hypot(r.err[m, 0], r.err[m, 1]).max()
        # after re-acquisition the position error is back inside 3 sigma within 10 s
        back = (r.t >= o.end_s + 10.0) & (r.t <= o.end_s + 60.0)
        assert np.all(np.abs(r.err[back, 0:3]) <= 3 * r.sig[back, 0:3]), grade
        # and the sigma itself grew during the outage and shrank after it
        i0, i1, i2 = (np.searchsorted(r.t, x) for x in (o.start_s, o.end_s, o.end_s + 10))
        assert r.sig[i1, 0] > 2 * r.sig[i0, 0] and r.sig[i2, 0] < 0.5 * r.sig[i1, 0]
    assert out["commercial_mems"] >= 5 * out["tactical"], out


def test_position_only_updates_are_consistent():
    r = _run([("filter.measurements", "pos")])
    c = r.summary["consistency"]
    assert c["nis_dof"] == 3
    assert 2.0 < c["nis_mean"] < 4.0 and c["nees_mean"] < 13.0, c


def test_gnss_lever_arm_is_compensated():
    # an antenna 1 m forward and 1.5 m above the IMU: with the lever arm in the update model
    # the filter stays as accurate and as consistent as without one
    r = _run([("gnss.lever_arm_m", [1.0, 0.0, -1.5])])
    r0 = _run([])
    h, h0 = (np.sqrt(np.mean(np.hypot(x.err[:, 0], x.err[:, 1]) ** 2)) for x in (r, r0))
    assert h < 1.2 * h0
    assert r.summary["consistency"]["nees_mean"] < 13.0


def test_initialised_from_the_first_fix_and_converges_from_a_heading_error():
    # GIVEN a 5 deg heading error at start, position and velocity from the t = 0 fix
    r = _run([("filter.initial_att_error_deg", [0.0, 0.0, 5.0]), ("filter.initial_sigma.att_deg", [0.1, 0.1, 5.0])],
             duration_s=300)
    assert r.summary["filter_init"] == "first GNSS fix"
    assert abs(np.degrees(r.err[0, 8])) == pytest.approx(5.0, abs=0.05)
    assert 0.5 < np.linalg.norm(r.err[0, 0:3]) < 15.0        # the fix's error, not the truth's
    # THEN heading converges (the turns make it observable) and stays inside 3 sigma
    late = r.t > 200
    assert np.abs(np.degrees(r.err[late, 8])).max() < 0.5
    assert np.all(np.abs(r.err[1:, 8]) <= 3 * r.sig[1:, 8] + 1e-9)


# ---------------------------------------------------------------- robustness
def test_outliers_are_rejected_and_counted():
    r = _run([("gnss.outliers.every_s", 50.0), ("gnss.outliers.size_m", 500.0)])
    o = r.scenario.gnss.outages[0]
    injected = [t for t in np.arange(50.0, 601.0, 50.0) if not (o.start_s <= t <= o.end_s)]
    assert r.summary["gnss_updates"]["rejected"] == len(injected)
    assert np.sqrt(np.mean(np.hypot(r.err[:, 0], r.err[:, 1]) ** 2)) < 1.5


def test_nan_in_the_imu_stream_stops_the_run_naming_the_epoch(monkeypatch, tmp_path, capsys):
    # a NaN in the error model's draws for epoch 250 makes its increments NaN inside the kernel
    real = imu_model.ImuErrorModel.draws
    state = {"k": 0}

    def poisoned(self, k):
        z = real(self, k)
        k0 = state["k"]
        state["k"] += k
        if k0 <= 249 < k0 + k:
            z = z.copy()
            z[250 - k0 - 1, 1] = np.nan          # epoch 250 is row 249 of the run's increments
        return z

    monkeypatch.setattr(imu_model.ImuErrorModel, "draws", poisoned)
    with pytest.raises(RunError, match=r"epoch 250 \(t = 2.500 s\)"):
        _run([], duration_s=10)
    state["k"] = 0
    rc = cli.main(["run", "--duration", "10", "--quiet", "--no-plots", "--out", str(tmp_path / "o")])
    assert rc == 1
    assert "epoch 250" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_the_filter_can_be_told_another_imu_than_the_one_flown():
    # GIVEN the same flight three ways: the filter told the truth about the IMU, told the tactical
    # IMU is a commercial MEMS part (pessimistic), and a compensated MEMS IMU flown with the
    # filter told it is tactical (optimistic)
    ov = [("gnss.outages", [{"start_s": 100, "end_s": 160}])]
    matched = _run(ov, duration_s=240).summary["consistency"]["nees_mean"]
    pess = _run(ov + [("filter.imu.grade", "commercial_mems")], duration_s=240).summary
    opt = _run(ov + [("imu.grade", "commercial_mems"), ("ins.compensation", "bias"), ("filter.imu.grade", "tactical")],
               duration_s=240).summary
    # THEN the sensor flown is the same, the filter's belief is not: told too much noise it is
    # conservative, told too little it is over-confident
    assert pess["consistency"]["nees_mean"] < 0.5 * matched < opt["consistency"]["nees_mean"] / 4, \
        (pess["consistency"], matched, opt["consistency"])
    own = _run(ov + [("filter.imu.grade", "commercial_mems")], duration_s=240)
    assert own.scenario.imu.grade == "tactical" and own.scenario.filter.imu.grade == "commercial_mems"


def test_steady_flight_is_not_taken_for_rest_by_the_zero_velocity_updates():
    """Straight, level, unaccelerated flight looks like rest to an IMU (no rate, 1 g): the
    detector flags it, and the gate on the estimate's own speed (54 m/s against a sigma of
    cm/s) refuses every update; ungated, NEES reached 2e7 within 4 s."""
    ov = {"gnss.outages": [], "filter.zupt": True}
    on = api.run(None, overrides=ov, duration_s=40, keep_series=False).summary
    off = api.run(None, overrides={**ov, "filter.zupt": False}, duration_s=40, keep_series=False).summary
    assert on["zupt_updates"] == 0
    assert on["consistency"]["nees_mean"] == off["consistency"]["nees_mean"] < 30
    assert on["errors"]["pos_rms_m"] == off["errors"]["pos_rms_m"]


def test_the_euler_sigmas_are_the_attitude_covariance_through_the_angles_own_jacobian():
    # GIVEN random attitudes and covariances, and the Euler angles' Jacobian to a small rotation of the
    # estimate in the navigation frame found by central differences (C' = exp([d x]) C)
    from harness.grading import grade
    rng = np.random.default_rng(7)
    n = 20
    nav = np.zeros((n, 9))
    nav[:, 6] = rng.uniform(-3, 3, n)
    nav[:, 7] = rng.uniform(-1.4, 1.4, n)
    nav[:, 8] = rng.uniform(-3, 3, n)
    A = rng.normal(size=(n, 9, 9)) * 1e-2
    P9 = A @ A.transpose(0, 2, 1) + np.eye(9) * 1e-6
    _, sig, _, _ = grade(nav, np.full((n, 9), np.nan), P9)
    for k in range(n):
        C = mechanization.dcm_from_euler(*nav[k, 6:9])
        J = np.empty((3, 3))
        for i in range(3):
            ang = []
            for d in (-1e-6, 1e-6):
                a = np.zeros(3)
                a[i] = d
                R = np.empty((3, 3))
                mechanization.rodrigues(a[0], a[1], a[2], R)
                ang.append(np.array(mechanization.euler_321(R @ C)))
            J[:, i] = ((ang[0] - ang[1] + math.pi) % (2 * math.pi) - math.pi) / 2e-6
        want = np.sqrt(np.diag(J @ P9[k, 6:9, 6:9] @ J.T))
        # THEN the sigmas written are those of J P J^T (to the differences' own error)
        np.testing.assert_allclose(sig[k, 6:9], want, rtol=1e-6)
        np.testing.assert_allclose(sig[k, :6], np.sqrt(np.diag(P9[k])[:6]), rtol=1e-12)


def test_nees_of_a_covariance_that_is_not_positive_definite_is_undefined_not_an_error():
    from harness.grading import _quad_inv
    e = np.arange(1.0, 10.0)
    P = np.diag(np.arange(1.0, 10.0) ** 2)
    L = np.empty((9, 9))
    assert _quad_inv(P, e.copy(), L) == pytest.approx(float(e @ np.linalg.solve(P, e)), rel=1e-12)
    A = np.random.default_rng(3).normal(size=(9, 9))
    P = A @ A.T + np.eye(9)
    assert _quad_inv(P, e.copy(), L) == pytest.approx(float(e @ np.linalg.solve(P, e)), rel=1e-10)
    P[4, 4] = 0.0                                      # a state without uncertainty
    P[4, :] = P[:, 4] = 0.0
    assert math.isnan(_quad_inv(P, e.copy(), L))


def test_dcm_from_euler_is_scipys_321_rotation():
    """The run's own Euler -> C_b_n (no scipy.spatial at start-up) is scipy's "ZYX" rotation,
    for scalars and arrays, across the pitch range and the yaw wrap."""
    rng = np.random.default_rng(3)
    e = np.column_stack([rng.uniform(-np.pi, np.pi, 500), rng.uniform(-np.pi / 2, np.pi / 2, 500),
                         rng.uniform(-np.pi, np.pi, 500)])
    ref = Rotation.from_euler("ZYX", e[:, ::-1]).as_matrix()
    assert np.allclose(mechanization.dcm_from_euler(e[:, 0], e[:, 1], e[:, 2]), ref, atol=1e-15, rtol=0)
    assert np.allclose(mechanization.dcm_from_euler(*e[7]), ref[7], atol=1e-15, rtol=0)
    assert mechanization.dcm_from_euler(*e[7]).shape == (3, 3)


def test_chi2_gate_is_scipys_quantile():
    """The gates' chi-square quantile (closed form, no scipy at start-up) is scipy's, for every
    dof a measurement may have and a spread of probabilities."""
    from scipy.special import chdtri
    from harness.filter.navigator import chi2_gate
    for dof in range(1, 13):
        for prob in (0.5, 0.9, 0.95, 0.99, 0.9999, 0.999999):
            assert chi2_gate(dof, prob) == pytest.approx(float(chdtri(dof, 1.0 - prob)), rel=1e-13, abs=0)


# ---------------------------------------------------------------- attitude feedback
def test_attitude_correction_is_the_exact_rotation_and_stays_orthonormal():
    # GIVEN an orthonormal attitude and a large correction (a MEMS filter's first updates)
    C0 = mechanization.dcm_from_euler(0.3, -0.2, 2.0)
    phi = np.array([0.04, -0.03, 0.08])
    C = C0.copy()
    ekf.correct_attitude(C, *phi)
    # THEN the result is exp([phi x]) C0 and orthonormal to the last bits
    np.testing.assert_allclose(C, Rotation.from_rotvec(phi).as_matrix() @ C0, atol=1e-12)
    assert np.abs(C @ C.T - np.eye(3)).max() < 1e-14
    # AND a matrix that has drifted (1e-6) is pulled back quadratically: 1e-12 in one step
    D = C0 + 1e-6 * np.array([[1, -2, 0.5], [0.3, 1, -1], [2, 0, -1]])
    ekf.correct_attitude(D, 0.0, 0.0, 0.0)
    assert np.abs(D @ D.T - np.eye(3)).max() < 1e-11


def test_attitude_stays_orthonormal_over_the_mems_default_flight():
    # GIVEN the default flight with a commercial MEMS IMU (large corrections after each fix)
    from harness import build, stepper
    from harness.ins.mechanization import Nav
    from harness.outputs.sinks import Sink
    sc, path = config.load(None, [("imu.grade", "commercial_mems")])
    parts = build.parts(sc, path, build.RunOptions(keep=False))
    worst = []

    class Orthonormality(Sink):
        def write(self, rep):
            C = parts.navigator.nav[Nav.C:Nav.C_END].reshape(3, 3)
            worst.append(np.abs(C @ C.T - np.eye(3)).max())
    parts.sinks.append(Orthonormality())
    stepper.run(parts)
    # THEN max|C C^T - I| stays below 1e-9 at every chunk's end (the first-order update left 6e-4)
    assert len(worst) >= 100 and max(worst) < 1e-9, max(worst)


# ---------------------------------------------------------------- bias states per grade
def test_bias_states_are_chosen_per_grade_and_can_be_overridden(tmp_path):
    tau = {g: config.resolve(config.load(None, [("imu.grade", g)])[0]).filter.bias_tau_s for g in config.GRADES}
    assert tau["navigation_ii"] == 300.0                     # Gauss-Markov where random walks were under-confident
    assert all(tau[g] is None for g in ("navigation_i", "tactical", "commercial_mems", "summit_65210a"))
    # the belief's grade decides, and an explicit value wins
    sc = config.load(None, [("imu.grade", "tactical"), ("filter.imu.grade", "navigation_ii")])[0]
    assert config.resolve(sc).filter.bias_tau_s == 300.0
    sc = config.load(None, [("imu.grade", "navigation_ii"), ("filter.bias_tau_s", None)])[0]
    assert config.resolve(sc).filter.bias_tau_s is None
    # a model without bias states refuses the key
    f = tmp_path / "s.yaml"
    f.write_text("name: s\nfilter: {model: psi9, bias_tau_s: 300}\n")
    assert_one_line_error(harness("validate", str(f)), f, "filter.bias_tau_s", "psi15")


@pytest.mark.slow
def test_navigation_grade_over_20_seeds_is_flagged_over_confident_in_vertical_velocity(tmp_path):
    # GIVEN 20 seeds of the default flight with a navigation-grade IMU (one shared flight)
    p = harness("montecarlo", "--runs", "20", "--workers", "1", "--no-plots", "--quiet", "--set", "imu.grade=navigation_ii",
                "--out", str(tmp_path / "mc"))
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    # THEN its time average sits inside the one-epoch band (random walks gave 6.55, under it), but epoch
    # by epoch it is not consistent, and the campaign says so: over-confident in the vertical velocity
    # ((error/sigma)^2 2.04), conservative in attitude (pitch 0.33); in band at 0.430 of 600 epochs
    # (4 independent: the floor is 0.629). A known defect (docs/montecarlo.md); mended, this test fails.
    lo, hi = m["nees_bounds_95"]
    assert lo <= m["nees_mean"] <= hi
    assert_flagged(m, over_confident=False, column="vd")


def test_the_heading_terms_are_the_covariances_of_what_the_first_order_model_leaves_out():
    rng = np.random.default_rng(4)
    n = 400_000
    s, f = 0.5, np.array([2.0, -1.0, -9.8])                 # a 29 deg heading sigma, a horizontal force
    C = mechanization.dcm_from_euler(0.1, -0.05, 2.0)
    # GIVEN a heading error and (psi15) accelerometer and gyro bias errors, jointly Gaussian
    sd = np.r_[np.ones(6), 1e-3, 1e-3, s, np.full(3, 2e-3), 0.3, 0.25, 0.2]    # dr, dv, psi, bg (rad/s), ba (m/s^2)
    P = np.diag(sd ** 2)
    P[8, 13] = P[13, 8] = 0.3 * s * sd[13]               # the heading and the y accelerometer bias correlated
    q_dv, q_psi = np.zeros((3, 3)), np.zeros((3, 3))
    ekf.heading_second_order(P, f, np.ascontiguousarray(C), MODELS["psi9"][0], 1.0, q_dv, q_psi)
    x = rng.multivariate_normal(np.zeros(15), P, n)
    psi = x[:, 8]
    # WHEN the estimate's force is rotated by the exact heading error and the model's first order removed
    c, sn = np.cos(psi), np.sin(psi)
    true = np.column_stack([c * f[0] - sn * f[1], sn * f[0] + c * f[1]])          # R_z(psi) f_est
    first = np.column_stack([f[0] - psi * f[1], f[1] + psi * f[0]])
    # THEN the rotation term is the covariance of the rest, exactly (the Gaussian moments, not a series)
    np.testing.assert_allclose(q_dv[:2, :2], np.cov((true - first).T), rtol=0.02)
    assert np.all(q_psi == 0) and np.all(q_dv[2] == 0)
    # AND with bias states, the biases seen through the heading error, psi_D u_D x (C db), are added
    q_dv15, q_psi15 = np.zeros((3, 3)), np.zeros((3, 3))
    ekf.heading_second_order(P, np.zeros(3), np.ascontiguousarray(C), MODELS["psi15"][0], 1.0, q_dv15, q_psi15)
    for blk, q in ((Idx.BA, q_dv15), (Idx.BG, q_psi15)):
        b = x[:, blk] @ C.T
        e = psi[:, None] * np.column_stack([-b[:, 1], b[:, 0]])
        np.testing.assert_allclose(q[:2, :2], np.cov(e.T), rtol=0.03, atol=0.01 * np.abs(q).max())
    # and a well-known heading (0.2 deg) adds nothing that matters
    P[8, 8], P[8, 13], P[13, 8] = math.radians(0.2) ** 2, 0.0, 0.0
    q_dv[:] = 0.0
    ekf.heading_second_order(P, f, np.ascontiguousarray(C), MODELS["psi9"][0], 1.0, q_dv, q_psi)
    assert np.abs(q_dv).max() < 1e-9 * f @ f


@pytest.mark.slow
def test_a_60_deg_heading_sigma_does_not_collapse_and_its_yaw_over_confidence_is_flagged(tmp_path):
    # GIVEN 20 seeds of the first 200 s of the default flight (the straight hold, the climb, the first
    # turn), commercial MEMS, started with a 60 deg heading sigma (errors drawn from it)
    p = harness("montecarlo", "--runs", "20", "--workers", "1", "--no-plots", "--quiet", "--set", "imu.grade=commercial_mems",
                "--set", "filter.initial_sigma.att_deg=[2, 2, 60]", "--set", "duration_s=200",
                "--set", "gnss.outages=[]", "--out", str(tmp_path / "mc"))
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    # THEN the yaw sigma does not collapse (without the heading terms the time-averaged NEES was 49.5: the
    # sigma fell to 10-20 deg within 20 s while the error stayed at 30-90 deg); it is 9.25 now, but epoch
    # by epoch the yaw is still over-confident at a third of the epochs ((error/sigma)^2 2.30), and the
    # campaign says so. A known defect (docs/montecarlo.md); mended, this test fails.
    assert m["nees_mean"] < m["nees_bounds_95"][1]
    assert_flagged(m, over_confident=True, column="yaw")
    assert m["nees_epochs_above_band"] < 0.4, m["nees_epochs_above_band"]     # measured 0.33
