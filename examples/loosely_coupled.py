"""A navigator plug-in: a small loosely coupled INS/GNSS EKF in plain numpy (no numba, no harness
kernels), written against the harness's plug-in contract (harness/filter/plugin.py).

    harness run --set filter.model=plugin --set filter.plugin=examples/loosely_coupled.py:LooselyCoupled
    harness montecarlo --runs 20 --set filter.model=plugin --set filter.plugin=examples/loosely_coupled.py:LooselyCoupled

or from Python: ``harness.run(navigator=LooselyCoupled)``. Flown in the control loop, the autopilot
flying on its estimate (docs/loop.md: the route's path errors, TSE = NSE + FTE, RNP containment):

    harness run route --set filter.model=plugin --set filter.plugin=examples/loosely_coupled.py:LooselyCoupled --set filter.zupt=false

The filter: 15 error states (position NED m, velocity NED m/s, attitude psi rad, gyro and
accelerometer biases) in the psi-angle model (Groves ch. 14; error = estimate minus truth,
C_b_n(est) = (I - [psi x]) C_b_n(true)), covariance propagated every IMU interval with
Phi = I + F dt, GNSS position and velocity at the antenna (lever arm), a chi-square gate, and
closed-loop feedback. Its tuning comes from what the harness tells it of the IMU
(``context.imu``): white noise, bias sizes and instability; errors it has no state for (scale
factor, misalignment, g-sensitivity) enter as noise sized by the current rate and specific
force. The mechanisation is a plain one (first-order coning and sculling, Earth and transport
rate, the harness's gravity), so this filter is a fair stand-in for a user's own.

Options (``filter.plugin_options``): ``q_scale`` (on the white noise, default 1),
``unmodelled_tau_s`` (10).
"""
from __future__ import annotations

import math

import numpy as np

from harness.layout import FIX_R_POS, FIX_R_VEL, FIX_VEL, Fix, Nav9

OMEGA_IE = 7.292115e-5          # Earth rate, rad/s
A_WGS84 = 6378137.0
E2 = 6.69437999014e-3
DR, DV, PSI, BG, BA, NX = 0, 3, 6, 9, 12, 15       # error-state blocks


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation(a):
    """exp([a x]) by Rodrigues."""
    th = math.sqrt(a @ a)
    K = skew(a)
    if th < 1e-9:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + math.sin(th) / th * K + (1.0 - math.cos(th)) / th ** 2 * K @ K


def radii(lat):
    s2 = math.sin(lat) ** 2
    d = 1.0 - E2 * s2
    return A_WGS84 * (1.0 - E2) / d ** 1.5, A_WGS84 / math.sqrt(d)


def euler(C):
    return math.atan2(C[2, 1], C[2, 2]), math.asin(max(-1.0, min(1.0, -C[2, 0]))), math.atan2(C[1, 0], C[0, 0])


class LooselyCoupled:
    def __init__(self, context):
        self.ctx = context
        self.dt = context.dt
        opts = context.options
        imu = context.imu
        q = float(opts.get("q_scale", 1.0))
        self.tau_u = float(opts.get("unmodelled_tau_s", 10.0))
        # white noise (quantization included) and the bias states' random walks
        self.q_g = q * (imu.noise_g ** 2 + imu.pulse_g ** 2 / 12.0 / self.dt)
        self.q_a = q * (imu.noise_a ** 2 + imu.pulse_a ** 2 / 12.0 / self.dt)
        self.q_bg = 2 * imu.gm_sigma_g ** 2 / imu.gm_tau_g + imu.rrw_g ** 2 + 1e-30
        self.q_ba = 2 * imu.gm_sigma_a ** 2 / imu.gm_tau_a + imu.rrw_a ** 2 + 1e-30
        full = context.compensation != "none"
        left = imu.calibration_residual if full else 1.0
        self.sig_bg = np.sqrt((left * imu.bias_g) ** 2 + imu.turnon_sigma_g ** 2 + imu.gm_sigma_g ** 2) + 1e-12
        self.sig_ba = np.sqrt((left * imu.bias_a) ** 2 + imu.turnon_sigma_a ** 2 + imu.gm_sigma_a ** 2) + 1e-12
        sf_left = imu.calibration_residual if context.compensation == "full" else 1.0
        # squared coefficients of the errors without a state, per rate^2 and per specific force^2
        self.un_gw = (sf_left * imu.M_g) ** 2 + np.diag((sf_left * (np.abs(imu.sf_g) + np.abs(imu.sf_asym_g))) ** 2)
        self.un_gf = imu.G_g ** 2
        self.un_af = (sf_left * imu.M_a) ** 2 + np.diag((sf_left * (np.abs(imu.sf_a) + np.abs(imu.sf_asym_a))) ** 2)
        self.lever = np.asarray(context.lever_arm, float)
        self.n_meas = 6 if context.use_velocity else 3
        self.gate = context.gate
        self.updates = {"used": 0, "rejected": 0}

    # ------------------------------------------------------------ the contract
    def start(self, s):
        self.lat, self.lon, self.h = s.lat, s.lon, s.h
        self.v = np.array(s.v_n, float)
        self.C = np.array(s.C_b_n, float)
        self.bg = np.zeros(3)
        self.ba = np.zeros(3)
        self.P = np.diag(np.concatenate([s.sigma_pos, s.sigma_vel, s.sigma_att, self.sig_bg, self.sig_ba]) ** 2)
        self.th_prev = np.zeros(3)
        self.dv_prev = np.zeros(3)
        self.f_lp = np.array(s.f_b, float)

    def step(self, chunk):
        n = chunk.t.size
        nav = np.empty((n, 9))
        cov = np.empty((n, 9, 9))
        nis = np.full(len(chunk.fixes), np.nan)
        for j in range(n):
            th = chunk.dtheta[j] - self.bg * self.dt
            dv = chunk.dv[j] - self.ba * self.dt
            self._mechanise(th, dv)
            self._propagate(th / self.dt, dv / self.dt)
            m = chunk.fix_at[j]
            if m >= 0 and chunk.fixes[m, Fix.VALID] > 0.5:
                nis[m] = self._update(chunk.fixes[m], th / self.dt)
            nav[j, Nav9.LAT:Nav9.H + 1] = self.lat, self.lon, self.h
            nav[j, Nav9.VN:Nav9.VD + 1] = self.v
            nav[j, Nav9.ROLL:Nav9.YAW + 1] = euler(self.C)
            cov[j] = self.P[:BG, :BG]
        return nav, cov, nis

    def summary(self):
        return {"estimated_bias": {"gyro_dph": (self.bg * 180 / math.pi * 3600).tolist(),
                                   "accel_ug": (self.ba / 9.80665e-6).tolist()},
                "plugin_updates": dict(self.updates)}

    # ------------------------------------------------------------ the filter
    def _rates(self):
        r_n, r_e = radii(self.lat)
        w_ie = np.array([OMEGA_IE * math.cos(self.lat), 0.0, -OMEGA_IE * math.sin(self.lat)])
        w_en = np.array([self.v[1] / (r_e + self.h), -self.v[0] / (r_n + self.h),
                         -self.v[1] * math.tan(self.lat) / (r_e + self.h)])
        return w_ie, w_en, r_n, r_e

    def _mechanise(self, th, dv):
        dt = self.dt
        alpha = th + np.cross(self.th_prev, th) / 12.0                       # coning
        dv_s = dv + 0.5 * np.cross(th, dv) + (np.cross(self.th_prev, dv) + np.cross(self.dv_prev, th)) / 12.0
        self.th_prev, self.dv_prev = th, dv
        w_ie, w_en, r_n, r_e = self._rates()
        w_in = w_ie + w_en
        g = self.ctx.gravity_n(self.lat, self.h)
        v0 = self.v
        v1 = v0 + (np.eye(3) - 0.5 * skew(w_in * dt)) @ self.C @ dv_s + (g - np.cross(2 * w_ie + w_en, v0)) * dt
        self.C = rotation(-w_in * dt) @ self.C @ rotation(alpha)
        vm = 0.5 * (v0 + v1)
        h1 = self.h - vm[2] * dt
        hm = 0.5 * (self.h + h1)
        lat1 = self.lat + vm[0] / (r_n + hm) * dt
        self.lon += vm[1] / ((r_e + hm) * math.cos(0.5 * (self.lat + lat1))) * dt
        self.lat, self.h, self.v = lat1, h1, v1

    def _propagate(self, w_b, f_b):
        dt = self.dt
        w_ie, w_en, r_n, r_e = self._rates()
        C = self.C
        f_n = C @ f_b
        F = np.zeros((NX, NX))
        F[DR:DR + 3, DV:DV + 3] = np.eye(3)
        F[DR:DR + 3, DR:DR + 3] = -skew(w_en)
        F[DV:DV + 3, PSI:PSI + 3] = skew(f_n)
        F[DV:DV + 3, DV:DV + 3] = -skew(2 * w_ie + w_en)
        g = np.linalg.norm(self.ctx.gravity_n(self.lat, self.h))
        rr = math.sqrt(r_n * r_e) + self.h
        F[DV:DV + 3, DR:DR + 3] += np.diag([-g / rr, -g / rr, 2 * g / rr])
        F[DV:DV + 3, BA:BA + 3] = C
        F[PSI:PSI + 3, PSI:PSI + 3] = -skew(w_ie + w_en)
        F[PSI:PSI + 3, BG:BG + 3] = -C
        # errors without a state, as noise of correlation time tau_u at this rate and force
        a = dt / (dt + 60.0)
        self.f_lp += a * (f_b - self.f_lp)
        fd = f_b - self.f_lp
        qg = self.q_g + 2 * self.tau_u * (self.un_gw @ w_b ** 2 + self.un_gf @ fd ** 2)
        qa = self.q_a + 2 * self.tau_u * (self.un_af @ fd ** 2)
        Qc = np.zeros((NX, NX))
        Qc[DV:DV + 3, DV:DV + 3] = C @ np.diag(qa) @ C.T
        Qc[PSI:PSI + 3, PSI:PSI + 3] = C @ np.diag(qg) @ C.T
        Qc[BG:BG + 3, BG:BG + 3] = np.diag(self.q_bg)
        Qc[BA:BA + 3, BA:BA + 3] = np.diag(self.q_ba)
        Phi = np.eye(NX) + F * dt
        self.P = Phi @ self.P @ Phi.T + 0.5 * (Phi @ Qc + Qc @ Phi.T) * dt

    def _update(self, fix, w_b):
        """GNSS position (and velocity) at the antenna; returns the NIS (NaN when gated out)."""
        w_ie, w_en, r_n, r_e = self._rates()
        C = self.C
        w_nb = w_b - C.T @ (w_ie + w_en)
        lc = C @ self.lever
        lv = C @ np.cross(w_nb, self.lever)
        m = self.n_meas
        z = np.empty(m)
        H = np.zeros((m, NX))
        z[0] = (self.lat - fix[Fix.LAT]) * (r_n + self.h) + lc[0]
        z[1] = ((self.lon - fix[Fix.LON] + math.pi) % (2 * math.pi) - math.pi) * (r_e + self.h) * math.cos(self.lat) + lc[1]
        z[2] = -(self.h - fix[Fix.H]) + lc[2]
        H[0:3, DR:DR + 3] = np.eye(3)
        H[0:3, PSI:PSI + 3] = skew(lc)
        R = list(fix[FIX_R_POS])
        if m == 6:
            z[3:6] = self.v + lv - fix[FIX_VEL]
            H[3:6, DV:DV + 3] = np.eye(3)
            H[3:6, PSI:PSI + 3] = skew(lv)
            R += list(fix[FIX_R_VEL])
        S = H @ self.P @ H.T + np.diag(R)
        nis = float(z @ np.linalg.solve(S, z))
        if nis > self.gate:
            self.updates["rejected"] += 1
            return np.nan
        self.updates["used"] += 1
        K = np.linalg.solve(S, H @ self.P).T
        x = K @ z
        IKH = np.eye(NX) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ np.diag(R) @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        r_n, r_e = radii(self.lat)
        self.lat -= x[0] / (r_n + self.h)
        self.lon -= x[1] / ((r_e + self.h) * math.cos(self.lat))
        self.h += x[2]
        self.v = self.v - x[DV:DV + 3]
        # psi is the attitude error in the computer frame; dtheta turns it into the true frame's
        dtheta = np.array([x[1] / (r_e + self.h), -x[0] / (r_n + self.h), -x[1] * math.tan(self.lat) / (r_e + self.h)])
        self.C = rotation(x[PSI:PSI + 3] + dtheta) @ self.C
        self.bg = self.bg + x[BG:BG + 3]
        self.ba = self.ba + x[BA:BA + 3]
        return nis
