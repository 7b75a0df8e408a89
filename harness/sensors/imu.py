"""The IMU: increments from truth, then the error model.

Ideal increments over one IMU interval of N truth steps:
- dv = sum f_i dt: the specific force of each truth step as a rate-integrating accelerometer
  sees it (truth/jsbsim.py gives it in the mid-step body axes), summed;
- dtheta: JSBSim turns the body by a constant rotation vector a_i = omega_i dt in each step, so
  the interval's exact rotation is phi = log(exp(a_1) ... exp(a_N)). A strapdown INS's coning
  algorithm (ins/mechanization.py) assumes a smoothly varying rate and adds
  dtheta_prev x dtheta / 12; the ideal IMU gives dtheta = phi - phi_prev x phi / 12 so that
  the INS's coning-corrected rotation equals JSBSim's exactly (to second order). The
  difference from sum omega dt is below 1e-7 rad per interval even in a roll doublet.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from harness.sensors.grades import GRADES
from harness.truth.record import T
from harness.units import DPH_TO_RADPS, PPM, UG_TO_MPS2


class IdealImu:
    """Turns truth rows into ideal increments; keeps the previous interval's rotation."""

    def __init__(self, n_per_imu, dt_truth):
        self.n = n_per_imu
        self.dt = dt_truth
        self.phi_prev = np.zeros(3)

    def increments(self, rows):
        """Ideal IMU increments from truth rows.

        Parameters
        ----------
        rows : (K*N + 1, T.N) truth rows from the start of the first interval to the end of the last.

        Returns
        -------
        dtheta, dv : (K, 3) body-axis angle (rad) and velocity (m/s) increments.
        """
        n = self.n
        k = (rows.shape[0] - 1) // n
        a = rows[:k * n, T.W].reshape(k, n, 3) * self.dt
        dv = rows[:k * n, T.F].reshape(k, n, 3).sum(axis=1) * self.dt
        if n == 1:
            phi = a[:, 0, :].copy()
        else:
            r = Rotation.from_rotvec(a[:, 0, :])
            for i in range(1, n):
                r = r * Rotation.from_rotvec(a[:, i, :])
            phi = r.as_rotvec()
        prev = np.vstack([self.phi_prev[None, :], phi[:-1]])
        dtheta = phi - np.cross(prev, phi) / 12.0
        self.phi_prev = phi[-1].copy()
        return dtheta, dv


# ---------------------------------------------------------------- error model

BIAS_SIGNS = np.array([1.0, -1.0, 1.0])   # fixed biases: the grade's value with this sign pattern


class ImuErrors:
    """Deterministic and random IMU errors (SI) resolved from the grade and the scenario terms."""

    def __init__(self, imu_cfg, rate_hz, rng):
        g = GRADES[imu_cfg.grade]
        gy, ac = imu_cfg.gyro, imu_cfg.accel
        self.bg = np.asarray(gy.bias_dph if gy.bias_dph is not None else g.gyro_bias_dph * BIAS_SIGNS) * DPH_TO_RADPS
        self.ba = np.asarray(ac.bias_ug if ac.bias_ug is not None else g.accel_bias_ug * BIAS_SIGNS) * UG_TO_MPS2
        self.sg = np.asarray(gy.scale_factor_ppm if gy.scale_factor_ppm is not None else (g.gyro_sf_ppm,) * 3) * PPM
        self.sa = np.asarray(ac.scale_factor_ppm if ac.scale_factor_ppm is not None else (g.accel_sf_ppm,) * 3) * PPM
        self.ng = np.asarray((gy.noise_dph_rthz,) * 3 if gy.noise_dph_rthz is not None else g.gyro_noise_dph_rthz,
                             float) * DPH_TO_RADPS
        self.na = np.asarray((ac.noise_ug_rthz,) * 3 if ac.noise_ug_rthz is not None else g.accel_noise_ug_rthz,
                             float) * UG_TO_MPS2
        self.gm_sigma_g = g.gm_fraction * np.abs(self.bg)
        self.gm_sigma_a = g.gm_fraction * np.abs(self.ba)
        self.gm_tau = g.gm_tau_s
        self.dt = 1.0 / rate_hz
        self.rng = rng
        self.gm_g = rng.standard_normal(3) * self.gm_sigma_g
        self.gm_a = rng.standard_normal(3) * self.gm_sigma_a
        self.ideal = imu_cfg.grade == "ideal" and not any(
            np.any(x) for x in (self.bg, self.ba, self.sg, self.sa, self.ng, self.na))

    def _gm(self, state, sigma, k):
        phi = np.exp(-self.dt / self.gm_tau)
        q = sigma * np.sqrt(1.0 - phi * phi)
        w = self.rng.standard_normal((k, 3)) * q
        out = np.empty((k, 3))
        x = state.copy()
        for i in range(k):          # k is one chunk (~100 epochs): a short loop over vectors
            x = phi * x + w[i]
            out[i] = x
        return out, x

    def apply(self, dtheta, dv):
        """Measured increments from ideal ones (new arrays): scale factor, bias, GM, white noise."""
        if self.ideal:
            return dtheta, dv
        k = dtheta.shape[0]
        dt = self.dt
        gg, self.gm_g = self._gm(self.gm_g, self.gm_sigma_g, k)
        ga, self.gm_a = self._gm(self.gm_a, self.gm_sigma_a, k)
        dth = dtheta * (1.0 + self.sg) + (self.bg + gg) * dt + self.rng.standard_normal((k, 3)) * self.ng * np.sqrt(dt)
        dvm = dv * (1.0 + self.sa) + (self.ba + ga) * dt + self.rng.standard_normal((k, 3)) * self.na * np.sqrt(dt)
        return dth, dvm

    def compensate(self, mode, dtheta, dv):
        """Remove the deterministic errors before the INS (ins.compensation)."""
        if mode == "none" or self.ideal:
            return dtheta, dv
        dth = dtheta - self.bg * self.dt
        dvm = dv - self.ba * self.dt
        if mode == "full":
            dth = dth / (1.0 + self.sg)
            dvm = dvm / (1.0 + self.sa)
        return dth, dvm
