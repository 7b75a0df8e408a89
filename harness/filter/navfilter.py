"""Set-up and read-out around the EKF kernel: initial state and covariance, noise densities,
sigmas, NEES/NIS and CPU time per step."""
from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from harness.filter import ekf
from harness.filter.states import MODELS
from harness.ins import earth, mechanization
from harness.truth.record import T
from harness.units import DEG_TO_RAD, G0_MPS2

# initial 1-sigma position and velocity errors when the filter starts from truth plus an error
TRUTH_INIT_SIGMA = {"pos_m": (2.0, 2.0, 3.0), "vel_mps": (0.1, 0.1, 0.1)}
GATE_PROB = 0.9999
BIAS_AS_NOISE_TAU_S = 30.0
ZUPT_SIGMA_MPS = 0.02          # zero-velocity update: 1-sigma of "at rest"
_PROPAGATE_US = {}             # model code -> microseconds per propagation, measured once


class NavFilter:
    def __init__(self, sc, errs, row0, dt, K, rng, lever_m=(0.0, 0.0, 0.0), fix0=None, att_exact=False):
        """``row0``: truth at the IMU at t = 0; ``fix0``: the GNSS fix at t = 0 (init: gnss)."""
        fc = sc.filter
        self.model, self.nx = MODELS[fc.model]
        nx = self.nx
        self.dt = dt
        self.gravity = earth.GRAVITY_MODELS[sc.ins.gravity_model]
        self.lever = np.asarray(lever_m, float)          # GNSS antenna from the IMU, body axes
        prop_hz = fc.propagation_hz or 1.0 / dt
        self.prop_every = max(1, int(round(1.0 / (dt * prop_hz))))
        self.n_meas = 3 if fc.measurements == "pos" else 6
        # attitude: truth plus a set or drawn error; position and velocity: the first fix, or truth + error
        sa = np.array(fc.initial_sigma.att_deg) * DEG_TO_RAD
        e_att = (np.zeros(3) if att_exact else np.asarray(fc.initial_att_error_deg) * DEG_TO_RAD
                 if fc.initial_att_error_deg is not None else rng.standard_normal(3) * sa)
        C_true = Rotation.from_euler("ZYX", [row0[T.YAW], row0[T.PITCH], row0[T.ROLL]]).as_matrix()
        C_est = Rotation.from_rotvec(-e_att).as_matrix() @ C_true     # (I - [psi]) C_true
        lat0, h0 = row0[T.LAT], row0[T.H]
        r_n, r_e = earth.radii_vec(lat0)
        use_fix = fc.init in ("gnss", "align") and fix0 is not None and fix0[0] > 0.5
        if use_fix:
            sp = np.sqrt(fix0[7:10]); sv = np.sqrt(fix0[10:13])
            sp = np.asarray(fc.initial_sigma.pos_m, float) if fc.initial_sigma.pos_m is not None else sp
            sv = np.asarray(fc.initial_sigma.vel_mps, float) if fc.initial_sigma.vel_mps is not None else sv
            d = C_est @ self.lever               # the fix is at the antenna: move it to the IMU
            lat, lon, h = fix0[1] - d[0] / (r_n + h0), fix0[2] - d[1] / ((r_e + h0) * np.cos(lat0)), fix0[3] + d[2]
            vel = fix0[4:7] - C_est @ np.cross(row0[T.W], self.lever)
        else:
            sp = np.asarray(fc.initial_sigma.pos_m or TRUTH_INIT_SIGMA["pos_m"], float)
            sv = np.asarray(fc.initial_sigma.vel_mps or TRUTH_INIT_SIGMA["vel_mps"], float)
            e0 = rng.standard_normal(6) * np.concatenate([sp, sv])
            lat, lon, h = lat0 + e0[0] / (r_n + h0), row0[T.LON] + e0[1] / ((r_e + h0) * np.cos(lat0)), h0 - e0[2]
            vel = row0[T.VEL] + e0[3:6]
        self.nav = mechanization.new_nav(lat, lon, h, vel, C_est)
        self.init_desc = "first GNSS fix" if use_fix else "truth plus drawn error"
        # what is left of the sensor errors after ins.compensation: biases and scale factors
        sbg, sba, ssg, ssa = errs.residual_sigmas(sc.ins.compensation)
        sbg, sba, ssg, ssa = sbg + 1e-12, sba + 1e-12, ssg + 1e-9, ssa + 1e-9
        self.P = np.diag(np.concatenate([sp, sv, sa, sbg, sba, ssg, ssa])[:nx] ** 2)
        self.xb = np.zeros(12)
        # bias states: random walks driven by the in-run instability's short-term growth
        # (2 sigma^2 / tau of the Gauss-Markov process) and the rate random walk; a random
        # walk keeps the unobserved part of the fixed and turn-on biases, which a decaying
        # Gauss-Markov state would forget (overconfident heading); filter.bias_tau_s sets a finite one
        self.tau_g = self.tau_a = sc.filter.bias_tau_s or 1e12
        qg, qa = errs.white_psd()
        self.qc = np.concatenate([qg, qa, 2 * errs.gm_sigma_g ** 2 / errs.tau_g + errs.rrw_g ** 2 + 1e-30,
                                  2 * errs.gm_sigma_a ** 2 / errs.tau_a + errs.rrw_a ** 2 + 1e-30,
                                  np.full(6, 1e-18)])
        self.qc[:6] *= sc.filter.q_scale
        if self.model < 2:
            # no bias states (simplified9, psi9): what is left of the biases after compensation,
            # and the constant part of the accelerometers' scale-factor and misalignment errors
            # under 1 g (which bias states would absorb), enter as noise with a correlation time
            # of BIAS_AS_NOISE_TAU_S (PSD 2 sigma^2 tau): the filter knows it drifts instead of
            # rejecting every fix as an outlier
            un = errs.unmodelled(sc.ins.compensation, False)[2]          # accel, per (m/s^2)^2
            g_err2 = un[:, 2] * G0_MPS2 ** 2                              # f = (0, 0, -g) in level flight
            self.qc[0:3] += 2.0 * sbg ** 2 * BIAS_AS_NOISE_TAU_S
            self.qc[3:6] += 2.0 * (sba ** 2 + g_err2) * BIAS_AS_NOISE_TAU_S
        self.un, self.tau_u = errs.unmodelled(sc.ins.compensation, self.model >= 3), sc.filter.unmodelled_tau_s
        self.f_lp = row0[T.F].copy()
        self.gate = float(chi2.ppf(GATE_PROB, self.n_meas))
        self.P9 = np.empty((K + 1, 9, 9))
        self.P9[0] = self.P[:9, :9]
        # NIS sum, used, rejected, rejections in a row, the most allowed in a row, forced accepts
        self.stats = np.array([0.0, 0.0, 0.0, 0.0, float(fc.gate_max_rejections), 0.0])
        self.zstats = np.zeros(6)              # the same for zero-velocity updates (never gated)
        self.acc = np.zeros(8)
        self.nis = np.full(max(K, 1), np.nan)
        self.cpu = 0.0
        self.steps = 0

    def run(self, dth, dv, gidx, gnss_rows, out_nav, k0, zupt=None):
        """Navigate one chunk; ``zupt`` (bool per interval) marks zero-velocity updates."""
        c0 = time.process_time()
        if zupt is None:
            zupt = np.zeros(dth.shape[0], np.bool_)
        ekf.run_chunk(self.nav, self.xb, self.P, dth, dv, self.dt, self.gravity, self.model, self.nx,
                      self.prop_every, self.tau_g, self.tau_a, self.qc, self.un, self.tau_u, gidx, gnss_rows[:, 1:],
                      self.gate, self.n_meas, self.lever, out_nav, self.P9, k0, self.stats, self.nis, self.acc, self.f_lp,
                      zupt, ZUPT_SIGMA_MPS ** 2, self.zstats)
        self.cpu += time.process_time() - c0
        self.steps += dth.shape[0]

    def propagate_us(self, n=10000):
        """CPU time of one covariance propagation (F, Phi, Q, P) of this model, by a timed loop
        in the same kernels (best of five): the paper's processing-load figure. A property of
        the model and the machine, so measured once per process (a campaign's runs share it)."""
        if self.model in _PROPAGATE_US:
            return _PROPAGATE_US[self.model]
        ekf.bench_propagation(self.nav, self.model, self.nx, self.qc, self.un, 10)
        best = float("inf")
        for _ in range(5):
            c0 = time.perf_counter()
            ekf.bench_propagation(self.nav, self.model, self.nx, self.qc, self.un, n)
            best = min(best, time.perf_counter() - c0)
        _PROPAGATE_US[self.model] = round(1e6 * best / n, 3)
        return _PROPAGATE_US[self.model]

    def finish(self, K, t, truth, nav, err, gnss_rows):
        P9 = self.P9[:K + 1]
        sig = np.sqrt(np.maximum(np.einsum("kii->ki", P9), 0.0))
        have_att = np.isfinite(truth[:, 6:9]).all(axis=1)      # recorded references may lack attitude
        C_true = Rotation.from_euler("ZYX", np.where(have_att[:, None], truth[:, [8, 7, 6]], nav[:, [8, 7, 6]]))
        C_est = Rotation.from_euler("ZYX", nav[:, [8, 7, 6]])
        psi = (C_true * C_est.inv()).as_rotvec()       # C_est = (I - [psi]) C_true
        psi[~have_att] = np.nan
        e = np.concatenate([err[:, 0:6], psi], axis=1)
        # Euler-angle sigmas: J P_psi J^T with J = d(euler)/d(psi) by central differences
        eps = 1e-6
        J = np.empty((K + 1, 3, 3))
        for i in range(3):
            d = np.zeros(3); d[i] = eps
            ep = (Rotation.from_rotvec(-d) * C_est).as_euler("ZYX")[:, ::-1]
            em = (Rotation.from_rotvec(d) * C_est).as_euler("ZYX")[:, ::-1]
            J[:, :, i] = ((ep - em + np.pi) % (2 * np.pi) - np.pi) / (2 * eps)
        Patt = np.einsum("kij,kjl,kml->kim", J, P9[:, 6:9, 6:9], J)
        sig[:, 6:9] = np.sqrt(np.maximum(np.einsum("kii->ki", Patt), 0.0))
        e1 = np.nan_to_num(e[1:])
        nees = np.einsum("ki,ki->k", e1, np.linalg.solve(P9[1:], e1[:, :, None])[:, :, 0])
        nees[~np.isfinite(e[1:]).all(axis=1)] = np.nan
        self.nees_series = np.concatenate([[np.nan], nees])
        nees_mean = float(np.nanmean(nees)) if np.isfinite(nees).any() else None
        used = int(self.stats[1])
        m = gnss_rows.shape[0]
        self.nis_series = (gnss_rows[:, 0].copy(), self.nis[:m].copy(), self.n_meas, self.gate)
        extra = {
            "consistency": {"nees_mean": nees_mean, "nees_dof": 9,
                            "nis_mean": float(self.stats[0] / used) if used else 0.0, "nis_dof": self.n_meas},
            "gnss_updates": {"used": used, "rejected": int(self.stats[2]), "forced": int(self.stats[5])},
            "filter_init": self.init_desc,
            "zupt_updates": int(self.zstats[1]),
            "filter_step_us": round(1e6 * self.cpu / max(self.steps, 1), 3),
            "filter_propagate_us": self.propagate_us(),
            "estimated_bias": {"gyro_dph": (self.xb[0:3] / (DEG_TO_RAD / 3600)).tolist(),
                               "accel_ug": (self.xb[3:6] / 9.80665e-6).tolist()},
        }
        return sig, extra
