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

from harness.truth.record import T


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
