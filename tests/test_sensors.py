"""Sensor models: each term of eq. 1-2 alone, noise statistics, Allan recovery, GNSS statistics."""
import json
import math

import numpy as np
import pytest

from harness import api, build, config
from harness.ins import earth
from harness.ins.frontend import FrontEnd
from harness.layout import FIX_VEL, IMU_COLS, IMU_W, Fix, Raw, Truth
from harness.outputs import files
from harness.sensors.constellation import Constellation
from harness.sensors.imu import IdealImu, ImuErrorModel
from harness.truth import lever
from harness.units import ARCSEC_TO_RAD, DEG_TO_RAD, DPH_TO_RADPS, G0_MPS2, PPM, UG_TO_MPS2
from conftest import assert_one_line_error, harness

DT = 0.01
W_IN = np.array([0.1, -0.2, 0.3])           # rad/s, a constant-rate table
F_IN = np.array([1.0, 2.0, -9.8])           # m/s^2


class _Imu:
    """A sensor's true error process and, for compensation, the INS front end calibrated on it."""

    def __init__(self, spec, seed):
        self.spec = spec
        self.model = ImuErrorModel(spec, DT, np.random.default_rng(seed))
        self.ideal, self.turnon_g = self.model.ideal, self.model.turnon_g

    def apply(self, dth, dv, dw):
        return self.model.apply(dth, dv, dw)

    def compensate(self, mode, g, a):
        return FrontEnd(self.spec, mode, np.eye(3), DT).apply(g, a)


def _errs(seed=1, **terms):
    """An IMU with every term zero except those given (dotted: gyro.bias_dph=...)."""
    ov = [("imu.grade", "ideal")] + [("imu." + k.replace("__", "."), v) for k, v in terms.items()]
    sc, _ = config.load(None, ov)
    return _Imu(build.imu_specs(sc)[0], seed)


def _const(n=10, w=W_IN, f=F_IN, dw=(0.0, 0.0, 0.0)):
    return (np.tile(w * DT, (n, 1)), np.tile(f * DT, (n, 1)), np.tile(np.asarray(dw, float), (n, 1)))


def _measure(e, n=10, **kw):
    dth, dv, dw = _const(n, **kw)
    g, a, _ = e.apply(dth, dv, dw)
    return g / DT, a / DT


# ---------------------------------------------------------------- each term alone
def test_fixed_bias_adds_its_value():
    w, f = _measure(_errs(gyro__bias_dph=[10, -20, 30], accel__bias_ug=[100, -200, 300]))
    np.testing.assert_allclose(w - W_IN, np.tile(np.array([10, -20, 30]) * DPH_TO_RADPS, (10, 1)), rtol=1e-9)
    np.testing.assert_allclose(f - F_IN, np.tile(np.array([100, -200, 300]) * UG_TO_MPS2, (10, 1)), rtol=1e-7)


def test_scale_factor_multiplies_and_asymmetry_depends_on_sign():
    e = _errs(gyro__scale_factor_ppm=[100, 200, 300], accel__scale_factor_ppm=[1000, 0, 0],
              gyro__scale_factor_asym_ppm=[50, 50, 50])
    w, f = _measure(e)
    sgn = np.sign(W_IN)
    np.testing.assert_allclose(w[0], W_IN * (1 + (np.array([100, 200, 300]) + 50 * sgn) * PPM), rtol=1e-12)
    np.testing.assert_allclose(f[0], F_IN * (1 + np.array([1000, 0, 0]) * PPM), rtol=1e-12)


def test_misalignment_couples_axes_by_the_set_angles():
    M = [[0, 1.0, -2.0], [0.5, 0, 0], [0, 3.0, 0]]            # mrad
    w, f = _measure(_errs(gyro__misalignment_mrad=M, accel__misalignment_mrad=M))
    A = np.eye(3) + np.array(M) * 1e-3
    np.testing.assert_allclose(w[0], A @ W_IN, rtol=1e-12)
    np.testing.assert_allclose(f[0], A @ F_IN, rtol=1e-12)
    # a pure x rate shows on y by exactly the y-axis angle towards x
    w, _ = _measure(_errs(gyro__misalignment_mrad=M), w=np.array([1.0, 0, 0]))
    assert w[0, 1] == pytest.approx(0.5e-3, rel=1e-12) and w[0, 2] == 0.0


def test_g_sensitivity_adds_g_times_coefficient():
    G = [[2.0, 0, 0], [0, 0, 0], [0, 0, -4.0]]                 # deg/h/g
    w, _ = _measure(_errs(gyro__g_sensitivity_dph_per_g=G))
    expect = W_IN + np.array(G) @ F_IN * DPH_TO_RADPS / G0_MPS2
    np.testing.assert_allclose(w[0], expect, rtol=1e-12)


def test_size_effect_equals_centripetal_and_tangential_terms():
    # accelerometers 10 cm out along their own axes, turning at 2 rad/s about z
    r = [[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]]
    om = 2.0
    _, f = _measure(_errs(accel__size_effect_m=r), w=np.array([0, 0, om]), f=np.zeros(3))
    np.testing.assert_allclose(f[0], [-om ** 2 * 0.1, -om ** 2 * 0.1, 0.0], atol=1e-15)
    # angular acceleration about z: the x accelerometer 10 cm along y feels -wdot * 0.1 (wdot x r)
    r2 = [[0, 0.1, 0], [0, 0, 0], [0, 0, 0]]
    _, f = _measure(_errs(accel__size_effect_m=r2), w=np.zeros(3), f=np.zeros(3), dw=(0, 0, 0.5 * DT))
    assert f[0, 0] == pytest.approx(-0.5 * 0.1, rel=1e-12)


def test_anisoinertia_is_the_product_of_the_other_rates():
    k = [5.0, -3.0, 1.0]          # ug/(deg/s)^2
    _, f = _measure(_errs(accel__aniso_ug_per_dps2=k))
    kk = np.array(k) * UG_TO_MPS2 / DEG_TO_RAD ** 2
    expect = F_IN + kk * np.array([W_IN[1] * W_IN[2], W_IN[2] * W_IN[0], W_IN[0] * W_IN[1]])
    np.testing.assert_allclose(f[0], expect, rtol=1e-12)


def test_quantized_pulses_sum_to_the_true_integral_within_one_pulse():
    e = _errs(gyro__pulse_weight_arcsec=2.0, accel__pulse_weight_mps=1e-3)
    rng = np.random.default_rng(5)
    n = 20000
    w = 0.01 * np.sin(np.arange(n) * 0.003)[:, None] * np.array([1, -2, 0.5]) + rng.normal(0, 1e-4, (n, 3))
    f = F_IN + 0.3 * np.cos(np.arange(n) * 0.001)[:, None]
    g, a, pulses = e.apply(w * DT, f * DT, np.zeros((n, 3)))
    wq_g, wq_a = 2.0 * ARCSEC_TO_RAD, 1e-3
    assert pulses.dtype == np.int64
    np.testing.assert_array_equal(g, pulses[:, 0:3] * wq_g)
    err_g = np.cumsum(pulses[:, 0:3], axis=0) * wq_g - np.cumsum(w * DT, axis=0)
    err_a = np.cumsum(pulses[:, 3:6], axis=0) * wq_a - np.cumsum(f * DT, axis=0)
    assert np.abs(err_g).max() <= 0.5 * wq_g * (1 + 1e-9)      # residual carried: never a pulse off
    assert np.abs(err_a).max() <= 0.5 * wq_a * (1 + 1e-9)
    # and each interval's error is a single pulse at most (no bias creeps in)
    assert np.abs(g - w * DT).max() <= wq_g * (1 + 1e-9)
    assert abs(np.mean(g - w * DT)) < 1e-3 * wq_g


def test_noise_units_convert_deg_rth_and_mps_rth():
    a = _errs(gyro__arw_deg_rth=0.5, accel__vrw_mps_rth=0.06)
    b = _errs(gyro__noise_dph_rthz=30.0, accel__noise_ug_rthz=0.06 / 60 / UG_TO_MPS2)
    np.testing.assert_allclose(a.spec.noise_g, b.spec.noise_g, rtol=1e-12)
    np.testing.assert_allclose(a.spec.noise_a, b.spec.noise_a, rtol=1e-12)
    assert a.spec.noise_g[0] == pytest.approx(0.5 * DEG_TO_RAD / 60.0)          # rad/sqrt(s)


# ---------------------------------------------------------------- random terms: statistics
def test_white_noise_has_the_density_over_sqrt_dt():
    e = _errs(gyro__noise_dph_rthz=[10, 20, 30], accel__noise_ug_rthz=100)
    w, f = _measure(e, n=200000)
    np.testing.assert_allclose((w - W_IN).std(0), np.array([10, 20, 30]) * DPH_TO_RADPS / math.sqrt(DT), rtol=0.01)
    np.testing.assert_allclose((f - F_IN).std(0), 100 * UG_TO_MPS2 / math.sqrt(DT), rtol=0.01)


def test_gauss_markov_bias_has_its_sigma_and_correlation_time():
    e = _errs(gyro__bias_instability_dph=[5, 5, 5], gyro__bias_corr_time_s=2.0)
    w, _ = _measure(e, n=400000)            # 4000 s = 2000 correlation times
    x = w - W_IN
    np.testing.assert_allclose(x.std(0) / DPH_TO_RADPS, 5.0, rtol=0.05)
    lag = 100                               # 1 s: correlation exp(-0.5)
    rho = np.mean(x[lag:] * x[:-lag], axis=0) / x.var(0)
    np.testing.assert_allclose(rho, math.exp(-0.5), atol=0.04)


def test_rate_random_walk_variance_grows_linearly():
    finals = []
    for seed in range(300):
        e = _errs(seed=seed, accel__rrw_ug_rth=[60, 60, 60])     # 1 ug/sqrt(s)
        _, f = _measure(e, n=1000)                                # 10 s
        finals.append(f[-1] - F_IN)
    sd = np.std(finals, axis=0) / UG_TO_MPS2
    np.testing.assert_allclose(sd, math.sqrt(10.0), rtol=0.12)


def test_turn_on_bias_is_random_per_run_with_its_sigma():
    draws = np.array([_errs(seed=s, gyro__bias_turnon_dph=[3, 3, 3]).turnon_g for s in range(400)])
    np.testing.assert_allclose(draws.std(0) / DPH_TO_RADPS, 3.0, rtol=0.12)
    w1, _ = _measure(_errs(seed=7, gyro__bias_turnon_dph=[3, 3, 3]))
    assert np.ptp(w1 - W_IN, axis=0).max() == 0.0           # constant within a run


# ---------------------------------------------------------------- compensation
def test_full_compensation_with_exact_calibration_restores_the_ideal_increments():
    terms = dict(gyro__bias_dph=[10, -20, 30], gyro__scale_factor_ppm=[500, -300, 800],
                 gyro__scale_factor_asym_ppm=[100, 0, -50], gyro__misalignment_mrad=[[0, 1, 0], [-1, 0, 2], [0, 0.5, 0]],
                 accel__bias_ug=[500, -500, 800], accel__scale_factor_ppm=[700, 700, -700],
                 accel__misalignment_mrad=[[0, 0.3, 0], [0, 0, -0.2], [0.1, 0, 0]])
    e = _errs(**terms)
    dth, dv, dw = _const()
    g, a, _ = e.apply(dth, dv, dw)
    gc, ac = e.compensate("full", g, a)
    np.testing.assert_allclose(gc, dth, rtol=1e-12)
    np.testing.assert_allclose(ac, dv, rtol=1e-12)
    # bias-only compensation removes the biases, leaves the scale factor
    e2 = _errs(gyro__bias_dph=[10, -20, 30], gyro__scale_factor_ppm=[500, 500, 500])
    g, a, _ = e2.apply(dth, dv, dw)
    gc, _ = e2.compensate("bias", g, a)
    np.testing.assert_allclose(gc, dth * (1 + 500 * PPM), rtol=1e-12)


def test_calibration_residual_leaves_that_fraction_of_each_term():
    e = _errs(gyro__bias_dph=[100, 100, 100], calibration_residual_fraction=0.1)
    dth, dv, dw = _const()
    g, a, _ = e.apply(dth, dv, dw)
    gc, _ = e.compensate("bias", g, a)
    np.testing.assert_allclose((gc - dth) / DT / DPH_TO_RADPS, 10.0, rtol=1e-9)


# ---------------------------------------------------------------- lever arms
LEVER_FREE = [("imu.grade", "ideal"), ("filter.model", "none"), ("gnss.enabled", False)]


def test_ins_closes_on_truth_at_an_imu_away_from_the_cg():
    # GIVEN the default flight (turns, climbs) with the IMU 2 m forward, 0.5 m right, 0.3 m up
    ov = LEVER_FREE + [("imu.lever_arm_m", [2.0, 0.5, -0.3])]
    sc, p = config.load(None, ov, duration_s=300)
    r = api.run_scenario(sc, p)
    sc0, p0 = config.load(None, LEVER_FREE, duration_s=300)
    r0 = api.run_scenario(sc0, p0)
    # THEN the INS on the lever-arm IMU closes on the truth at the IMU ...
    assert np.linalg.norm(r.err[:, 0:3], axis=1).max() < 0.3
    # ... which is not the CG's: the truth points differ by the lever arm
    d = earth.ned_error_m(r.truth[:, 0], r.truth[:, 1], r.truth[:, 2], r0.truth[:, 0], r0.truth[:, 1], r0.truth[:, 2])
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), np.linalg.norm([2.0, 0.5, -0.3]), rtol=1e-6)
    # and the accelerometers felt the lever arm in the turns (omega x (omega x r) + omega_dot x r)
    assert np.abs(r.imu[1:, 3:6] - r0.imu[1:, 3:6]).max() > 1e-3


def test_gnss_antenna_lever_arm_and_latency():
    ov = [("imu.grade", "ideal"), ("filter.model", "none"), ("gnss.pos_sigma_m", [0, 0, 0]),
          ("gnss.vel_sigma_mps", [0, 0, 0]), ("gnss.lever_arm_m", [1.0, 0.0, -1.5]), ("gnss.outages", [])]
    sc, p = config.load(None, ov, duration_s=120)
    r = api.run_scenario(sc, p)
    g = r.gnss
    idx = np.searchsorted(r.t, g[:, Fix.T])
    # the IMU is at the CG here, so the antenna truth is the IMU truth moved by the lever arm; the
    # rate at a fix is the mean of the IMU intervals either side (each holds its interval's mean)
    w_at = 0.5 * (r.imu[idx, IMU_W] + r.imu[np.minimum(idx + 1, len(r.t) - 1), IMU_W])
    ant = lever.at_point(r.truth[idx], w_at, [1.0, 0.0, -1.5])
    d = earth.ned_error_m(g[:, Fix.LAT], g[:, Fix.LON], g[:, Fix.H], ant[:, 0], ant[:, 1], ant[:, 2])
    assert np.abs(d).max() < 1e-6
    # velocity incl. omega x r (rates up to 0.5 rad/s, roll accelerations up to 4 rad/s^2 in the roll-outs)
    assert np.abs(g[:, FIX_VEL] - ant[:, 3:6]).max() < 0.02
    # latency: the fix at t shows the antenna at t - 0.2 s
    sc, p = config.load(None, ov + [("gnss.latency_s", 0.2)], duration_s=120)
    rl = api.run_scenario(sc, p)
    gl = rl.gnss
    idx2 = np.searchsorted(rl.t, gl[:, Fix.T] - 0.2)
    ant2 = lever.at_point(rl.truth[idx2], rl.imu[idx2, IMU_W], [1.0, 0.0, -1.5])
    d2 = earth.ned_error_m(gl[:, Fix.LAT], gl[:, Fix.LON], gl[:, Fix.H], ant2[:, 0], ant2[:, 1], ant2[:, 2])
    assert np.abs(d2).max() < 1e-6


# ---------------------------------------------------------------- Allan variance over seeds
def _static(grade, hours, seed, extra=()):
    ov = [("imu.grade", grade), ("truth.source", "static"), ("truth.manoeuvres", []), ("truth.rate_hz", 100),
          ("filter.model", "none"), ("gnss.enabled", False), ("gnss.outages", []), *extra]
    sc, p = config.load(None, ov, duration_s=hours * 3600, seed=seed)
    return api.run_scenario(sc, p)


@pytest.mark.slow
def test_allan_recovers_noise_density_and_gauss_markov_sigma(tmp_path):
    # GIVEN static 2-hour runs of the AccelRate3D preset (Table 2) on three seeds
    gm_a, gm_g = [], []
    for seed in (1, 2, 3):
        r = _static("memsense_accelrate3d", 2.0, seed)
        f = tmp_path / f"imu{seed}.csv"
        files.write_csv(f, IMU_COLS, np.column_stack([r.t, r.imu]), files.IMU_FMT)
        # WHEN harness allan fits each column
        p = harness("allan", str(f), "--json", str(tmp_path / "a.json"))
        assert p.returncode == 0, p.stderr
        assert "angle random walk" in p.stdout and (tmp_path / "imu1_allan.png").exists()
        d = json.loads((tmp_path / "a.json").read_text())
        # THEN the white-noise density is the datasheet's within 10 % on every axis and seed
        for c, n in zip(("wx_radps", "wy_radps", "wz_radps"), (180, 180, 180)):
            assert d[c]["N"] / DPH_TO_RADPS == pytest.approx(n, rel=0.10), (seed, c)
        for c, n in zip(("fx_mps2", "fy_mps2", "fz_mps2"), (35, 35, 65)):
            assert d[c]["N"] / UG_TO_MPS2 == pytest.approx(n, rel=0.10), (seed, c)
        gm_g += [d[c]["gm_sigma"] / DPH_TO_RADPS for c in ("wx_radps", "wy_radps", "wz_radps")]
        gm_a += [d[c]["gm_sigma"] / UG_TO_MPS2 for c in ("fx_mps2", "fy_mps2", "fz_mps2")]
    # AND the Gauss-Markov sigma (10 % of the bias) within 25 % over the seeds
    assert np.mean(gm_a) == pytest.approx(1000.0, rel=0.25), gm_a
    assert np.mean(gm_g) == pytest.approx(20.0, rel=0.25), gm_g


# ---------------------------------------------------------------- GNSS
def test_gnss_gauss_markov_errors_have_their_sigma_and_correlation_time():
    r = _static("ideal", 4.0, 1, [("truth.rate_hz", 10), ("imu.rate_hz", 10), ("gnss.enabled", True),
                                  ("gnss.pos_sigma_m", [0, 0, 0]), ("gnss.pos_gm_sigma_m", [2.0, 2.0, 4.0]),
                                  ("gnss.pos_gm_tau_s", 30.0)])
    g = r.gnss
    t0 = r.truth[0]
    e = earth.ned_error_m(g[:, Fix.LAT], g[:, Fix.LON], g[:, Fix.H], t0[0], t0[1], t0[2])
    np.testing.assert_allclose(e.std(0), [2.0, 2.0, 4.0], rtol=0.10)
    rho1 = np.array([np.corrcoef(e[1:, i], e[:-1, i])[0, 1] for i in range(3)])
    tau = -1.0 / np.log(rho1)
    np.testing.assert_allclose(tau, 30.0, rtol=0.25)


def test_pseudoranges_and_least_squares_at_rest():
    sig = 0.8
    r = _static("ideal", 1.0, 3, [("truth.rate_hz", 10), ("imu.rate_hz", 10), ("gnss.enabled", True),
                                  ("gnss.mode", "pseudorange"), ("gnss.pseudorange.sigma_m", sig)])
    raw = r.gnss_raw
    assert np.all(np.isnan(raw[raw[:, Raw.MASK] != 0, Raw.PSEUDORANGE]))   # rows of masked satellites: no measurement
    raw = raw[raw[:, Raw.MASK] == 0]
    # pseudorange minus geometric range, clock bias and the atmosphere's delays is the configured noise
    resid = raw[:, Raw.PSEUDORANGE] - raw[:, Raw.RANGE] - raw[:, Raw.CLOCK_BIAS] - raw[:, Raw.IONO] - raw[:, Raw.TROPO]
    assert abs(resid.mean()) < 0.05
    assert resid.std() == pytest.approx(sig, rel=0.05)
    assert np.degrees(raw[:, Raw.ELEVATION]).min() >= 10.0 - 1e-9     # elevation mask
    # the geometric range is the constellation's, with transit time and Earth rotation
    import pymap3d
    c = Constellation()
    t0 = r.truth[0]
    rx = np.array(pymap3d.geodetic2ecef(t0[0], t0[1], t0[2], deg=False))
    first = raw[raw[:, Raw.T] == raw[0, Raw.T]]
    ps, _, rng = c.at_reception(raw[0, Raw.T], rx)
    np.testing.assert_allclose(first[:, Raw.RANGE], rng[first[:, Raw.PRN].astype(int) - 1], rtol=1e-12)
    # the least-squares fix at rest is unbiased, its scatter follows the geometry (PDOP)
    g = r.gnss[r.gnss[:, Fix.VALID] > 0.5]
    e = earth.ned_error_m(g[:, Fix.LAT], g[:, Fix.LON], g[:, Fix.H], t0[0], t0[1], t0[2])
    assert np.abs(e.mean(0)).max() < 0.1, e.mean(0)
    pdop = r.summary["gnss"]["mean_pdop"]
    assert 1.0 < pdop < 10.0 and r.summary["gnss"]["mean_sats"] >= 5
    assert np.sqrt(np.mean(np.sum(e ** 2, 1))) == pytest.approx(sig * pdop, rel=0.25)
    # receiver velocity at rest is zero to the rate noise
    assert np.abs(g[:, FIX_VEL]).mean() < 0.2


def test_constellation_orbits_are_keplerian():
    c = Constellation()
    p0, v0 = c.state_ecef(0.0)
    assert len(c) >= 24
    r = np.linalg.norm(p0, axis=1)
    assert np.all(np.abs(r - 26559.7e3) < 0.006 * 26559.7e3)
    # the period is half a sidereal day (43082 s), and after one period the inertial position repeats
    T = 2 * math.pi / c.n
    assert T == pytest.approx(43082.0, abs=10.0)
    pT, _ = c.state_ecef(T)
    th = 7.2921151467e-5 * T
    Rz = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1]])
    np.testing.assert_allclose(pT @ Rz.T, p0, atol=1e-3)
    # velocities are the derivative of the positions
    p1, _ = c.state_ecef(0.5)
    pm, _ = c.state_ecef(-0.5)
    np.testing.assert_allclose(p1 - pm, v0, atol=1e-2)


# ---------------------------------------------------------------- commands and bad input
def test_grades_lists_every_preset_with_units_and_source():
    p = harness("grades")
    assert p.returncode == 0
    for name in ("ideal", "navigation_ii", "navigation_i", "tactical", "commercial_mems",
                 "memsense_accelrate3d", "summit_65210a", "xsens_mti1", "deg/h/sqrt(Hz)", "ug/sqrt(Hz)", "Table 3",
                 "Xsens MTi-1 datasheet"):
        assert name in p.stdout, name
    # the paper's commercial MEMS gyro noise is kept as printed, and said to be doubtful
    doubt = [ln for ln in p.stdout.splitlines() if "commercial_mems gyro.noise_dph_rthz" in ln]
    assert doubt and "very likely deg/sqrt(h)" in doubt[0]


def test_the_real_mems_part_is_noisier_than_the_papers_commercial_mems_row():
    """The paper's Table 1 commercial MEMS gyro noise (0.75 deg/h/sqrt(Hz)) is quieter than any
    MEMS gyro; the datasheet part's (0.007 deg/s/sqrt(Hz)) is what such a part has."""
    from harness.sensors.grades import GRADES
    real = GRADES["xsens_mti1"].gyro["noise_dph_rthz"][0]
    assert real == pytest.approx(25.2) and real / GRADES["commercial_mems"].gyro["noise_dph_rthz"][0] > 30
    assert GRADES["xsens_mti1"].accel["noise_ug_rthz"][0] == 120.0


BAD_SENSORS = [
    ("imu: {gyro: {noise_dph_rthz: -1}}\n", "imu.gyro.noise_dph_rthz", "greater than or equal to 0"),
    ("gnss: {pos_sigma_m: [1, -1, 1]}\n", "gnss.pos_sigma_m", "greater than or equal to 0"),
    ("imu: {accel: {misalignment_mrad: [[0, 1], [0, 0]]}}\n", "imu.accel.misalignment_mrad", "3x3"),
    ("imu: {gyro: {misalignment_mrad: [[1, 0, 0], [0, 0, 0], [0, 0, 0]]}}\n", "imu.gyro.misalignment_mrad",
     "diagonal"),
    ("imu: {grade: mems_superb}\n", "imu.grade", "tactical"),
    ("gnss: {outages: [{start_s: 100, end_s: 60}]}\n", "gnss.outages.0", "after"),
    ("gnss: {mode: carrier}\n", "gnss.mode", "pseudorange"),
    ("imu: {gyro: {noise_dph_rthz: 1, arw_deg_rth: 1}}\n", "imu.gyro", "not both"),
]


@pytest.mark.parametrize("text,key,allowed", BAD_SENSORS)
def test_bad_sensor_input_exits_2_with_one_line(tmp_path, text, key, allowed):
    f = tmp_path / "bad.yaml"
    f.write_text("name: bad\n" + text)
    assert_one_line_error(harness("validate", str(f)), f, key, allowed)


def test_allan_bad_column_exits_2(tmp_path):
    f = tmp_path / "imu.csv"
    f.write_text("t_s,wx_radps\n0,0\n")
    p = harness("allan", str(f), "--column", "wq")
    assert p.returncode == 2 and "wx_radps" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_ideal_imu_unchanged_by_the_error_model():
    dth, dv, dw = _const()
    e = _errs()
    assert e.ideal
    g, a, p = e.apply(dth, dv, dw)
    assert g is dth and a is dv and p is None


def test_the_runs_one_kernel_gives_the_error_models_numbers_bit_for_bit():
    # GIVEN JSBSim-like rows and a quantized IMU mounted turned in the airframe, two models drawn alike
    from harness.sensors.imu import measured
    from harness.ins.mechanization import dcm_from_euler
    rng = np.random.default_rng(5)
    n, dt, k = 2, 0.005, 30
    rows = np.zeros((k * n + 1, Truth.N))
    rows[:, Truth.WX:Truth.WZ + 1] = rng.normal(0.0, 0.3, (k * n + 1, 3))
    rows[:, Truth.FX:Truth.FZ + 1] = rng.normal(0.0, 3.0, (k * n + 1, 3)) + [0.0, 0.0, -9.8]
    sc, _ = config.load(None, [("imu.grade", "commercial_mems")])
    spec = build.imu_specs(sc)[0]
    assert spec.quantized and not spec.ideal
    mount = dcm_from_euler(0.1, -0.2, 0.3)
    for to_imu in (None, mount):
        a, b = (ImuErrorModel(spec, n * dt, np.random.default_rng(7)) for _ in range(2))
        ia, ib = IdealImu(n, dt, (0.3, -0.1, 0.2)), IdealImu(n, dt, (0.3, -0.1, 0.2))
        got, want = [], []
        # WHEN one goes through the run's kernel two intervals at a time (the lockstep's) and the
        # other through increments, the mounting and apply in one block
        for j in range(0, k, 2):
            g, f, p, finite = measured(ia, a, rows[j * n:(j + 2) * n + 1], to_imu)
            assert finite
            got.append((g.copy(), f.copy(), p.copy()))
        dth, dv, dw = ib.increments(rows)
        if to_imu is not None:
            dth, dv, dw = dth @ to_imu, dv @ to_imu, dw @ to_imu
        wg, wf, wp = b.apply(dth, dv, dw)
        # THEN the same numbers: to the bit unmounted; mounted, the kernel's 3x3 product may round
        # as numpy's matmul (BLAS) does not, by an ulp
        same = np.testing.assert_array_equal if to_imu is None else \
            (lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-20))
        same(np.concatenate([x[0] for x in got]), wg)
        same(np.concatenate([x[1] for x in got]), wf)
        np.testing.assert_array_equal(np.concatenate([x[2] for x in got]), wp)


def test_a_nan_in_a_quantized_imus_error_model_stays_a_nan():
    # numba's floor of a NaN is an integer: a NaN went through the quantizer as a finite pulse count
    e = _errs(gyro__pulse_weight_arcsec=0.5)
    assert e.model.quantized
    dth, dv, dw = _const()
    dth[4, 1] = np.nan
    g, a, _ = e.apply(dth, dv, dw)
    assert np.isnan(g[4]).all()                   # (the misalignment's zeros times NaN: each axis of the epoch)
    assert np.isfinite(np.delete(g, 4, axis=0)).all()    # and the quantizer's residual is left as it was


def _ins_velocity_increment(dtheta, dv):
    """What the INS makes of the increments (ins/mechanization.py): dv + dtheta x dv / 2 +
    (dtheta_prev x dv + dv_prev x dtheta) / 12, in each interval's start axes."""
    out = np.empty_like(dv)
    tp, vp = np.zeros(3), np.zeros(3)
    for k in range(dv.shape[0]):
        out[k] = dv[k] + 0.5 * np.cross(dtheta[k], dv[k]) + (np.cross(tp, dv[k]) + np.cross(vp, dtheta[k])) / 12.0
        tp, vp = dtheta[k], dv[k]
    return out


def test_increments_from_truth_include_imu_lever_arm():
    # a body spinning at a constant 1 rad/s about z with the IMU 0.5 m forward of the CG
    n, dt = 4, 0.005
    rows = np.zeros((4 * n + 1, Truth.N))
    rows[:, Truth.WZ] = 1.0
    ideal = IdealImu(n, dt, (0.5, 0.0, 0.0))
    dtheta, dv, dw = ideal.increments(rows)
    # the centripetal -w^2 r, constant in body axes, turning with the body: in each interval's start
    # axes, JSBSim's steps give sum_i -w^2 r (cos, sin)(w (i + 1/2) dt) dt
    got = _ins_velocity_increment(dtheta, dv)
    th = (np.arange(n) + 0.5) * dt
    np.testing.assert_allclose(got[:, 0], -0.5 * np.cos(th).sum() * dt, rtol=1e-12)
    np.testing.assert_allclose(got[:, 1], -0.5 * np.sin(th).sum() * dt, rtol=1e-9)
    np.testing.assert_allclose(dw, 0.0)


def test_ideal_increments_give_the_ins_jsbsims_exact_velocity_step_through_a_touchdown():
    # GIVEN JSBSim-like steps whose force and rate jump (a touchdown: 30 g and 2 rad/s in a step)
    rng = np.random.default_rng(3)
    n, dt, k = 2, 1.0 / 120, 40
    rows = np.zeros((k * n + 1, Truth.N))
    rows[:, Truth.WX:Truth.WZ + 1] = rng.normal(0.0, 0.3, (k * n + 1, 3))
    rows[:, Truth.FX:Truth.FZ + 1] = rng.normal(0.0, 3.0, (k * n + 1, 3)) + [0.0, 0.0, -9.8]
    rows[37, Truth.WY], rows[37, Truth.FZ] = 2.1, -330.0
    dtheta, dv, _ = IdealImu(n, dt).increments(rows)
    # WHEN the INS turns them into start-axis increments
    got = _ins_velocity_increment(dtheta, dv)
    # THEN they are sum R_i f_i dt: each step's force (held over the step in its mid-step axes)
    # turned into the interval's start axes by the exact rotation of the steps before it
    from scipy.spatial.transform import Rotation
    want = np.zeros_like(got)
    for j in range(k):
        R = Rotation.identity()
        for i in range(n):
            a = rows[j * n + i, Truth.WX:Truth.WZ + 1] * dt
            mid = R * Rotation.from_rotvec(0.5 * a)
            want[j] += mid.apply(rows[j * n + i, Truth.FX:Truth.FZ + 1]) * dt
            R = R * Rotation.from_rotvec(a)
    np.testing.assert_allclose(got, want, atol=1e-6)        # second order in the sculling terms: 1e-6 of 3 m/s
