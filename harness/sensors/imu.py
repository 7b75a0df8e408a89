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

import math

import numpy as np
from numba import njit

from harness.sensors.grades import GRADES
from harness.truth.record import T
from harness.units import ARCSEC_TO_RAD, DEG_TO_RAD, DPH_TO_RADPS, DPRTH_TO_RADPS_RTHZ, G0_MPS2, \
    MPS_RTH_TO_MPS2_RTHZ, PPM, UG_TO_MPS2


class IdealImu:
    """Turns truth rows into ideal increments; keeps the previous interval's rotation."""

    def __init__(self, n_per_imu, dt_truth, lever_arm_m=(0.0, 0.0, 0.0)):
        self.n = n_per_imu
        self.dt = dt_truth
        self.phi_prev = np.zeros(3)
        self.r = np.asarray(lever_arm_m, float)

    def increments(self, rows):
        """Ideal IMU increments from truth rows.

        Parameters
        ----------
        rows : (K*N + 1, T.N) truth rows from the start of the first interval to the end of the last.

        Returns
        -------
        dtheta, dv : (K, 3) body-axis angle (rad) and velocity (m/s) increments at the IMU.
        dw : (K, 3) change of the body rate over each interval (rad/s), for the size effect.

        The IMU sits at ``lever_arm_m`` from the CG: its accelerometers sense, on top of the CG's
        specific force, omega_dot x r + omega x (omega x r); summed over each truth step that is
        (omega_k+1 - omega_k) x r + omega_k x (omega_k x r) dt.
        """
        n = self.n
        k = (rows.shape[0] - 1) // n
        W = rows[:k * n + 1, T.W]
        a = W[:k * n].reshape(k, n, 3) * self.dt
        f = rows[:k * n, T.F]
        if np.any(self.r):
            wr = np.cross(W, self.r)
            f = f + (wr[1:] - wr[:-1]) / self.dt + np.cross(W[:-1], wr[:-1])
        dv = f.reshape(k, n, 3).sum(axis=1) * self.dt
        dw = W[n::n] - W[:-1:n]
        phi = a[:, 0, :].copy() if n == 1 else _compose(a)
        prev = np.vstack([self.phi_prev[None, :], phi[:-1]])
        dtheta = phi - np.cross(prev, phi) / 12.0
        self.phi_prev = phi[-1].copy()
        return dtheta, dv, dw


@njit(cache=True)
def _compose(a):
    """Rotation vector of exp(a_1) exp(a_2) ... exp(a_n) for each row of a (K, n, 3), by quaternions."""
    k, n = a.shape[0], a.shape[1]
    out = np.empty((k, 3))
    for r in range(k):
        w, x, y, z = 1.0, 0.0, 0.0, 0.0
        for i in range(n):
            ax, ay, az = a[r, i, 0], a[r, i, 1], a[r, i, 2]
            th = math.sqrt(ax * ax + ay * ay + az * az)
            c = math.cos(0.5 * th)
            sc = 0.5 - th * th / 48.0 if th < 1e-4 else math.sin(0.5 * th) / th
            bw, bx, by, bz = c, ax * sc, ay * sc, az * sc
            w, x, y, z = (w * bw - x * bx - y * by - z * bz, w * bx + x * bw + y * bz - z * by,
                          w * by - x * bz + y * bw + z * bx, w * bz + x * by - y * bx + z * bw)
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        sn = math.sqrt(x * x + y * y + z * z)
        f = 2.0 * math.atan2(sn, w) / sn if sn > 1e-12 else 2.0 / w
        out[r, 0], out[r, 1], out[r, 2] = x * f, y * f, z * f
    return out


# ---------------------------------------------------------------- error model
"""Savage's sensor models (Li & Landry eq. 1 and 2), per IMU interval of length dt:

    gyro:   u_g = A_g w + b_g + G_g f + n_g,                  w, f: true rate, specific force
    accel:  u_a,i = A_a,i . (f + wdot x r_i + w x (w x r_i)) + b_a,i + k_i w_j w_k + n_a,i
    output: y = (I + F_scal + F_asym sign(u)) u,  quantized to pulses of weight W with the
            residual carried to the next interval (a rate-integrating sensor's counter).

A = I + M (M: small misalignment angles), b = fixed + turn-on + Gauss-Markov + rate random walk,
G_g: g-sensitivity, r_i: accelerometer i's position in the IMU (size effect), k_i: anisoinertia
coefficient on the product of the two rates about the other axes, n: white noise of density N
(rate samples of standard deviation N / sqrt(dt)).
"""

_TERMS_G = ("bias_dph", "bias_turnon_dph", "bias_instability_dph", "bias_corr_time_s", "rrw_dph_rth",
            "noise_dph_rthz", "scale_factor_ppm", "scale_factor_asym_ppm", "misalignment_mrad",
            "g_sensitivity_dph_per_g", "pulse_weight_arcsec")
_TERMS_A = ("bias_ug", "bias_turnon_ug", "bias_instability_ug", "bias_corr_time_s", "rrw_ug_rth",
            "noise_ug_rthz", "scale_factor_ppm", "scale_factor_asym_ppm", "misalignment_mrad",
            "size_effect_m", "aniso_ug_per_dps2", "pulse_weight_mps")


def resolve_terms(imu_cfg):
    """Every error term in datasheet units: the scenario's value where given, else the grade's."""
    g = GRADES[imu_cfg.grade]
    gy = {k: getattr(imu_cfg.gyro, k) if getattr(imu_cfg.gyro, k) is not None else g.gyro[k] for k in _TERMS_G}
    ac = {k: getattr(imu_cfg.accel, k) if getattr(imu_cfg.accel, k) is not None else g.accel[k] for k in _TERMS_A}
    if imu_cfg.gyro.arw_deg_rth is not None:       # 1 deg/sqrt(h) = 60 deg/h/sqrt(Hz)
        gy["noise_dph_rthz"] = np.asarray(imu_cfg.gyro.arw_deg_rth, float) * DPRTH_TO_RADPS_RTHZ / DPH_TO_RADPS
    if imu_cfg.accel.vrw_mps_rth is not None:      # 1 m/s/sqrt(h) = 1/60 m/s^2/sqrt(Hz)
        ac["noise_ug_rthz"] = np.asarray(imu_cfg.accel.vrw_mps_rth, float) * MPS_RTH_TO_MPS2_RTHZ / UG_TO_MPS2
    return gy, ac


def _v3(x):
    return np.broadcast_to(np.asarray(x, float), (3,)).copy()


class ImuErrors:
    """The error model with every term resolved to SI; ``apply`` turns ideal into measured."""

    def __init__(self, imu_cfg, rate_hz, rng):
        gy, ac = resolve_terms(imu_cfg)
        self.terms = {"gyro": gy, "accel": ac}
        self.dt = dt = 1.0 / rate_hz
        self.rng = rng
        # gyro, SI
        self.bg = _v3(gy["bias_dph"]) * DPH_TO_RADPS
        self.turnon_sigma_g = _v3(gy["bias_turnon_dph"]) * DPH_TO_RADPS
        self.gm_sigma_g = _v3(gy["bias_instability_dph"]) * DPH_TO_RADPS
        self.tau_g = float(gy["bias_corr_time_s"])
        self.rrw_g = _v3(gy["rrw_dph_rth"]) * DPH_TO_RADPS / 60.0            # rad/s/sqrt(s)
        self.ng = _v3(gy["noise_dph_rthz"]) * DPH_TO_RADPS                   # rad/s/sqrt(Hz)
        self.sg = _v3(gy["scale_factor_ppm"]) * PPM
        self.sg_asym = _v3(gy["scale_factor_asym_ppm"]) * PPM
        self.Mg = np.asarray(gy["misalignment_mrad"], float) * 1e-3
        self.Gg = np.asarray(gy["g_sensitivity_dph_per_g"], float) * DPH_TO_RADPS / G0_MPS2   # rad/s per m/s^2
        self.wq_g = float(gy["pulse_weight_arcsec"]) * ARCSEC_TO_RAD
        # accelerometers, SI
        self.ba = _v3(ac["bias_ug"]) * UG_TO_MPS2
        self.turnon_sigma_a = _v3(ac["bias_turnon_ug"]) * UG_TO_MPS2
        self.gm_sigma_a = _v3(ac["bias_instability_ug"]) * UG_TO_MPS2
        self.tau_a = float(ac["bias_corr_time_s"])
        self.rrw_a = _v3(ac["rrw_ug_rth"]) * UG_TO_MPS2 / 60.0               # m/s^2/sqrt(s)
        self.na = _v3(ac["noise_ug_rthz"]) * UG_TO_MPS2
        self.sa = _v3(ac["scale_factor_ppm"]) * PPM
        self.sa_asym = _v3(ac["scale_factor_asym_ppm"]) * PPM
        self.Ma = np.asarray(ac["misalignment_mrad"], float) * 1e-3
        self.r_size = np.asarray(ac["size_effect_m"], float)
        self.k_aniso = _v3(ac["aniso_ug_per_dps2"]) * UG_TO_MPS2 / DEG_TO_RAD ** 2   # m/s^2 per (rad/s)^2
        self.wq_a = float(ac["pulse_weight_mps"])
        self.quantized = self.wq_g > 0 or self.wq_a > 0
        # per-run random draws: turn-on biases, the Gauss-Markov states from their stationary law
        self.turnon_g = rng.standard_normal(3) * self.turnon_sigma_g
        self.turnon_a = rng.standard_normal(3) * self.turnon_sigma_a
        self.state = np.zeros(18)       # gm_g, gm_a, rrw_g, rrw_a, quantizer residual g, a
        self.state[0:3] = rng.standard_normal(3) * self.gm_sigma_g
        self.state[3:6] = rng.standard_normal(3) * self.gm_sigma_a
        phig, phia = np.exp(-dt / self.tau_g), np.exp(-dt / self.tau_a)
        # per-step standard deviations of the random inputs, in the order of the draws
        self.sd = np.concatenate([self.ng / np.sqrt(dt), self.na / np.sqrt(dt),
                                  self.gm_sigma_g * np.sqrt(1 - phig ** 2), self.gm_sigma_a * np.sqrt(1 - phia ** 2),
                                  self.rrw_g * np.sqrt(dt), self.rrw_a * np.sqrt(dt)])
        self.phi = np.array([phig, phia])
        self.Ag = np.eye(3) + self.Mg
        self.Aa = np.eye(3) + self.Ma
        self.b_const = np.concatenate([self.bg + self.turnon_g, self.ba + self.turnon_a])
        self.sf = np.concatenate([self.sg, self.sa])
        self.sf_asym = np.concatenate([self.sg_asym, self.sa_asym])
        self.ideal = not any(np.any(x) for x in (
            self.bg, self.ba, self.turnon_sigma_g, self.turnon_sigma_a, self.gm_sigma_g, self.gm_sigma_a,
            self.rrw_g, self.rrw_a, self.ng, self.na, self.sg, self.sa, self.sg_asym, self.sa_asym, self.Mg,
            self.Ma, self.Gg, self.r_size, self.k_aniso)) and not self.quantized
        self.random = bool(np.any(self.sd))
        self.set_calibration(float(imu_cfg.calibration_residual_fraction))

    def set_calibration(self, residual_fraction):
        """Calibration coefficients: the true deterministic terms, each short by the fraction."""
        self.cal_fraction = residual_fraction
        keep = 1.0 - residual_fraction
        self.cal_b = keep * np.concatenate([self.bg, self.ba])
        self.cal_sf = keep * self.sf
        self.cal_sf_asym = keep * self.sf_asym
        self.cal_Ainv = np.stack([np.linalg.inv(np.eye(3) + keep * self.Mg), np.linalg.inv(np.eye(3) + keep * self.Ma)])

    def apply(self, dtheta, dv, dw):
        """Measured increments (new arrays) and pulse counts (or None) from ideal increments."""
        if self.ideal:
            return dtheta, dv, None
        k = dtheta.shape[0]
        z = self.rng.standard_normal((k, 18)) if self.random else np.zeros((k, 18))
        out = np.empty((k, 6))
        pulses = np.zeros((k, 6), np.int64)
        _apply_kernel(dtheta, dv, dw, self.dt, z, self.sd, self.phi, self.state, self.Ag, self.Aa, self.b_const,
                      self.Gg, self.sf, self.sf_asym, self.r_size, self.k_aniso, self.wq_g, self.wq_a, out, pulses)
        return out[:, 0:3], out[:, 3:6], (pulses if self.quantized else None)

    def compensate(self, mode, dtheta, dv):
        """Remove the deterministic errors before the INS (ins.compensation), with the calibration
        coefficients: ``bias`` subtracts the biases as the output shows them, (1 + s) b; ``full``
        inverts the scale factors (with asymmetry) and the misalignments as well."""
        if mode == "none" or self.ideal:
            return dtheta, dv
        dt = self.dt
        y = np.concatenate([dtheta, dv], axis=1) / dt
        if mode == "bias":
            y = y - (1.0 + self.cal_sf) * self.cal_b
        else:
            u = y / (1.0 + self.cal_sf + self.cal_sf_asym * np.sign(y)) - self.cal_b
            y = np.concatenate([u[:, 0:3] @ self.cal_Ainv[0].T, u[:, 3:6] @ self.cal_Ainv[1].T], axis=1)
        return y[:, 0:3] * dt, y[:, 3:6] * dt

    def residual_sigmas(self, mode):
        """What is left for a filter to estimate after ``compensate``: 1-sigma bias (gyro, accel,
        SI) and scale factor (gyro, accel) per axis."""
        frac = 1.0 if mode == "none" else self.cal_fraction
        sbg = np.sqrt((frac * self.bg) ** 2 + self.turnon_sigma_g ** 2 + self.gm_sigma_g ** 2)
        sba = np.sqrt((frac * self.ba) ** 2 + self.turnon_sigma_a ** 2 + self.gm_sigma_a ** 2)
        fsf = 1.0 if mode != "full" else frac
        ssg = fsf * (np.abs(self.sg) + np.abs(self.sg_asym))
        ssa = fsf * (np.abs(self.sa) + np.abs(self.sa_asym))
        return sbg, sba, ssg, ssa

    def unmodelled(self, mode, sf_states):
        """Squared 1-sigma coefficients of the deterministic errors a filter has no state for:
        (3, 3, 3) = gyro per rate^2, gyro per specific force^2 (g-sensitivity), accel per
        specific force^2; scale factors left out when the filter estimates them."""
        frac = 1.0 if mode == "none" else self.cal_fraction
        fsf = 0.0 if sf_states else (1.0 if mode != "full" else frac)
        fm = 1.0 if mode != "full" else frac
        out = np.zeros((3, 3, 3))
        out[0] = (fm * self.Mg) ** 2 + np.diag((fsf * (np.abs(self.sg) + np.abs(self.sg_asym))) ** 2)
        out[1] = self.Gg ** 2
        out[2] = (fm * self.Ma) ** 2 + np.diag((fsf * (np.abs(self.sa) + np.abs(self.sa_asym))) ** 2)
        return out

    def white_psd(self):
        """White rate and specific-force noise PSD (SI^2/Hz), quantization noise included
        (a uniform error of W/sqrt(12) per increment)."""
        qg = self.ng ** 2 + (self.wq_g ** 2 / 12.0) / self.dt
        qa = self.na ** 2 + (self.wq_a ** 2 / 12.0) / self.dt
        return qg, qa


@njit(cache=True)
def _apply_kernel(dth, dv, dw, dt, z, sd, phi, st, Ag, Aa, b, Gg, sf, sfa, r_size, k_aniso, wq_g, wq_a,
                  out, pulses):
    w = np.empty(3)
    f = np.empty(3)
    wd = np.empty(3)
    u = np.empty(6)
    for k in range(dth.shape[0]):
        for i in range(3):
            w[i] = dth[k, i] / dt
            f[i] = dv[k, i] / dt
            wd[i] = dw[k, i] / dt
        # random bias states: Gauss-Markov, then rate random walk
        for i in range(3):
            st[i] = phi[0] * st[i] + sd[6 + i] * z[k, 6 + i]
            st[3 + i] = phi[1] * st[3 + i] + sd[9 + i] * z[k, 9 + i]
            st[6 + i] += sd[12 + i] * z[k, 12 + i]
            st[9 + i] += sd[15 + i] * z[k, 15 + i]
        for i in range(3):
            # gyro: alignment, bias, g-sensitivity, white noise
            s = b[i] + st[i] + st[6 + i] + sd[i] * z[k, i]
            for j in range(3):
                s += Ag[i, j] * w[j] + Gg[i, j] * f[j]
            u[i] = s
            # accelerometer i at r_i: f + wdot x r + w x (w x r), then its own sensing axis
            rx, ry, rz = r_size[i, 0], r_size[i, 1], r_size[i, 2]
            wrx = w[1] * rz - w[2] * ry
            wry = w[2] * rx - w[0] * rz
            wrz = w[0] * ry - w[1] * rx
            fx = f[0] + wd[1] * rz - wd[2] * ry + w[1] * wrz - w[2] * wry
            fy = f[1] + wd[2] * rx - wd[0] * rz + w[2] * wrx - w[0] * wrz
            fz = f[2] + wd[0] * ry - wd[1] * rx + w[0] * wry - w[1] * wrx
            a = Aa[i, 0] * fx + Aa[i, 1] * fy + Aa[i, 2] * fz
            a += b[3 + i] + st[3 + i] + st[9 + i] + sd[3 + i] * z[k, 3 + i]
            a += k_aniso[i] * w[(i + 1) % 3] * w[(i + 2) % 3]
            u[3 + i] = a
        for i in range(6):
            sgn = 1.0 if u[i] > 0 else (-1.0 if u[i] < 0 else 0.0)
            y = (1.0 + sf[i] + sfa[i] * sgn) * u[i] * dt
            wq = wq_g if i < 3 else wq_a
            if wq > 0:
                acc = st[12 + i] + y
                p = math.floor(acc / wq + 0.5)
                st[12 + i] = acc - p * wq
                pulses[k, i] = np.int64(p)
                y = p * wq
            out[k, i] = y
