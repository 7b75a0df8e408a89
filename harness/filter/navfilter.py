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
from harness.units import DEG_TO_RAD

# initial 1-sigma errors of the filter (and of the INS start state drawn from them)
INIT_SIGMA = {"pos_m": (2.0, 2.0, 3.0), "vel_mps": (0.1, 0.1, 0.1), "att_deg": (0.05, 0.05, 0.2)}
GATE_PROB = 0.9999


class NavFilter:
    def __init__(self, sc, errs, row0, dt, K, rng, lever_m=(0.0, 0.0, 0.0)):
        self.model, self.nx = MODELS[sc.filter.model]
        nx = self.nx
        self.dt = dt
        self.gravity = earth.GRAVITY_MODELS[sc.ins.gravity_model]
        self.lever = np.asarray(lever_m, float)          # GNSS antenna from the IMU, body axes
        prop_hz = sc.filter.propagation_hz or 1.0 / dt
        self.prop_every = max(1, int(round(1.0 / (dt * prop_hz))))
        sp = np.array(INIT_SIGMA["pos_m"]); sv = np.array(INIT_SIGMA["vel_mps"])
        sa = np.array(INIT_SIGMA["att_deg"]) * DEG_TO_RAD
        # what is left of the sensor errors after ins.compensation: biases and scale factors
        sbg, sba, ssg, ssa = errs.residual_sigmas(sc.ins.compensation)
        sbg, sba, ssg, ssa = sbg + 1e-12, sba + 1e-12, ssg + 1e-9, ssa + 1e-9
        diag = np.concatenate([sp, sv, sa, sbg, sba, ssg, ssa])[:nx] ** 2
        self.P = np.diag(diag)
        # the INS starts from truth plus an error drawn from the same P0 (position, velocity, attitude)
        e0 = rng.standard_normal(9) * np.sqrt(diag[:9])
        r_n, r_e = earth.radii_vec(row0[T.LAT])
        C_true = Rotation.from_euler("ZYX", [row0[T.YAW], row0[T.PITCH], row0[T.ROLL]]).as_matrix()
        C_est = Rotation.from_rotvec(-e0[6:9]).as_matrix() @ C_true     # (I - [psi]) C_true
        self.nav = mechanization.new_nav(row0[T.LAT] + e0[0] / (r_n + row0[T.H]),
                                         row0[T.LON] + e0[1] / ((r_e + row0[T.H]) * np.cos(row0[T.LAT])),
                                         row0[T.H] - e0[2], row0[T.VEL] + e0[3:6], C_est)
        self.xb = np.zeros(12)
        self.tau_g, self.tau_a = errs.tau_g, errs.tau_a
        qg, qa = errs.white_psd()
        # bias states: Gauss-Markov driving noise plus the rate random walk
        self.qc = np.concatenate([qg, qa, 2 * errs.gm_sigma_g ** 2 / self.tau_g + errs.rrw_g ** 2 + 1e-30,
                                  2 * errs.gm_sigma_a ** 2 / self.tau_a + errs.rrw_a ** 2 + 1e-30,
                                  np.full(6, 1e-18)])
        self.gate = float(chi2.ppf(GATE_PROB, 6))
        self.P9 = np.empty((K + 1, 9, 9))
        self.P9[0] = self.P[:9, :9]
        self.stats = np.zeros(3)
        self.acc = np.zeros(8)
        self.nis = np.full(max(K, 1), np.nan)
        self.cpu = 0.0
        self.steps = 0

    def run(self, dth, dv, gidx, gnss_rows, out_nav, k0):
        c0 = time.process_time()
        ekf.run_chunk(self.nav, self.xb, self.P, dth, dv, self.dt, self.gravity, self.model, self.nx,
                      self.prop_every, self.tau_g, self.tau_a, self.qc, gidx, gnss_rows[:, 1:], self.gate,
                      self.lever, out_nav, self.P9, k0, self.stats, self.nis, self.acc)
        self.cpu += time.process_time() - c0
        self.steps += dth.shape[0]

    def finish(self, K, t, truth, nav, err, gnss_rows):
        P9 = self.P9[:K + 1]
        sig = np.sqrt(np.maximum(np.einsum("kii->ki", P9), 0.0))
        C_true = Rotation.from_euler("ZYX", truth[:, [8, 7, 6]])
        C_est = Rotation.from_euler("ZYX", nav[:, [8, 7, 6]])
        psi = (C_true * C_est.inv()).as_rotvec()       # C_est = (I - [psi]) C_true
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
        nees = np.einsum("ki,ki->k", e[1:], np.linalg.solve(P9[1:], e[1:, :, None])[:, :, 0])
        used = int(self.stats[1])
        extra = {
            "consistency": {"nees_mean": float(np.mean(nees)), "nees_dof": 9,
                            "nis_mean": float(self.stats[0] / used) if used else 0.0, "nis_dof": 6},
            "gnss_updates": {"used": used, "rejected": int(self.stats[2])},
            "filter_step_us": round(1e6 * self.cpu / max(self.steps, 1), 3),
            "estimated_bias": {"gyro_dph": (self.xb[0:3] / (DEG_TO_RAD / 3600)).tolist(),
                               "accel_ug": (self.xb[3:6] / 9.80665e-6).tolist()},
        }
        return sig, extra
