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
- sculling likewise: the INS turns dv into the interval's start axes by
  dv + dtheta x dv / 2 + (dtheta_prev x dv + dv_prev x dtheta) / 12, which assumes rate and force
  vary linearly. JSBSim holds both constant over a step (each f_i in its mid-step axes), so the
  exact start-axis increment is sum R_i f_i dt, R_i the rotation from the interval's start to
  step i's middle. The ideal IMU gives the dv for which the INS's formula returns exactly that. It matters where force and rate jump, as at touchdown: c3105's main wheels
  (34 g, pitch rate 2.1 rad/s in one step) cost 7 mm/s of velocity with the raw sum.
"""
from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numba import njit

from harness.layout import Imu6, TRUTH_F, TRUTH_W
from harness.specs import ImuSpec


class IdealImu:
    """Turns truth rows into ideal increments; keeps the previous interval's rotation."""

    def __init__(self, n_per_imu, dt_truth, lever_arm_m=(0.0, 0.0, 0.0)):
        self.n = n_per_imu
        self.dt = dt_truth
        self.phi_prev = np.zeros(3)
        self.prev = np.zeros((2, 3))          # the previous interval's dtheta and dv as given to the INS
        self.r = np.asarray(lever_arm_m, float)

    def increments(self, rows):
        """Ideal IMU increments from truth rows.

        Parameters
        ----------
        rows : (K*N + 1, Truth.N) truth rows from the start of the first interval to the end of the last.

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
        dtheta, dv, dw = np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3))
        _increments(np.ascontiguousarray(rows[:k * n + 1, TRUTH_W]), np.ascontiguousarray(rows[:k * n, TRUTH_F]),
                    self.r, self.dt, n, self.phi_prev, self.prev, dtheta, dv, dw)
        return dtheta, dv, dw


@njit(cache=True)
def _increments(W, F, r, dt, n, phi_prev, prev, dtheta, dv, dw):
    """``IdealImu.increments`` in one pass (the same operations in the same order, so the same
    bits): the IMU's specific force at the lever arm r per truth step, the interval's rotation
    vector (composed steps) less the coning term, the sculling-free dv; phi_prev and prev updated."""
    k = dtheta.shape[0]
    f = np.empty((k, n, 3))
    a = np.empty((k, n, 3))
    lever = r[0] != 0.0 or r[1] != 0.0 or r[2] != 0.0
    for j in range(k * n):
        for i in range(3):
            a[j // n, j % n, i] = W[j, i] * dt
        w0, w1, w2 = W[j, 0], W[j, 1], W[j, 2]
        if lever:
            # (omega_k+1 x r - omega_k x r) / dt + omega_k x (omega_k x r)
            q0, q1, q2 = W[j + 1, 0], W[j + 1, 1], W[j + 1, 2]
            c0, c1, c2 = w1 * r[2] - w2 * r[1], w2 * r[0] - w0 * r[2], w0 * r[1] - w1 * r[0]
            d0, d1, d2 = q1 * r[2] - q2 * r[1], q2 * r[0] - q0 * r[2], q0 * r[1] - q1 * r[0]
            e0, e1, e2 = w1 * c2 - w2 * c1, w2 * c0 - w0 * c2, w0 * c1 - w1 * c0
            f[j // n, j % n, 0] = (F[j, 0] + (d0 - c0) / dt) + e0
            f[j // n, j % n, 1] = (F[j, 1] + (d1 - c1) / dt) + e1
            f[j // n, j % n, 2] = (F[j, 2] + (d2 - c2) / dt) + e2
        else:
            for i in range(3):
                f[j // n, j % n, i] = F[j, i]
    for m in range(k):
        for i in range(3):
            dw[m, i] = W[(m + 1) * n, i] - W[m * n, i]
    phi = np.empty((k, 3))
    if n == 1:
        for m in range(k):
            for i in range(3):
                phi[m, i] = a[m, 0, i]
    else:
        phi[:, :] = _compose(a)
    p0, p1, p2 = phi_prev[0], phi_prev[1], phi_prev[2]
    for m in range(k):
        x0, x1, x2 = phi[m, 0], phi[m, 1], phi[m, 2]
        dtheta[m, 0] = x0 - (p1 * x2 - p2 * x1) / 12.0
        dtheta[m, 1] = x1 - (p2 * x0 - p0 * x2) / 12.0
        dtheta[m, 2] = x2 - (p0 * x1 - p1 * x0) / 12.0
        p0, p1, p2 = x0, x1, x2
    if k:
        phi_prev[0], phi_prev[1], phi_prev[2] = p0, p1, p2
    _sculling_free(f, a, dtheta, dt, prev, dv)


@njit(cache=True)
def _sculling_free(f, a, dtheta, dt, prev, dv):
    """dv (K, 3) for which the INS's velocity increment dv + dtheta x dv / 2 + (dtheta_prev x dv
    + dv_prev x dtheta) / 12 (ins/mechanization.py) equals the exact start-axis increment
    sum R_i f_i dt of JSBSim's steps, R_i the rotation from the interval's start to step i's
    middle, where f_i is resolved (truth/jsbsim.py). f (K, n, 3) specific force per step, a
    (K, n, 3) rotation vector per step, dtheta (K, 3) the angle increments given. ``prev`` (2, 3):
    the dtheta and dv given for the interval before, updated."""
    tp0, tp1, tp2 = prev[0, 0], prev[0, 1], prev[0, 2]
    vp0, vp1, vp2 = prev[1, 0], prev[1, 1], prev[1, 2]
    for r in range(f.shape[0]):
        sx = sy = sz = 0.0
        qw, qx, qy, qz = 1.0, 0.0, 0.0, 0.0            # body at the current step's start, from the interval's
        for i in range(f.shape[1]):
            hw, hx, hy, hz = _mul(qw, qx, qy, qz, *_exp(0.5 * a[r, i, 0], 0.5 * a[r, i, 1], 0.5 * a[r, i, 2]))
            ux, uy, uz = _rotate(hw, hx, hy, hz, f[r, i, 0], f[r, i, 1], f[r, i, 2])
            sx, sy, sz = sx + ux * dt, sy + uy * dt, sz + uz * dt
            qw, qx, qy, qz = _mul(qw, qx, qy, qz, *_exp(a[r, i, 0], a[r, i, 1], a[r, i, 2]))
        dx, dy, dz = dtheta[r, 0], dtheta[r, 1], dtheta[r, 2]
        bx = sx - (vp1 * dz - vp2 * dy) / 12.0
        by = sy - (vp2 * dx - vp0 * dz) / 12.0
        bz = sz - (vp0 * dy - vp1 * dx) / 12.0
        # (I + [c x]) dv = b with c = dtheta / 2 + dtheta_prev / 12: dv = (b - c x b + (c.b) c) / (1 + c.c)
        cx, cy, cz = 0.5 * dx + tp0 / 12.0, 0.5 * dy + tp1 / 12.0, 0.5 * dz + tp2 / 12.0
        cb = cx * bx + cy * by + cz * bz
        k = 1.0 / (1.0 + cx * cx + cy * cy + cz * cz)
        dv[r, 0] = (bx - (cy * bz - cz * by) + cb * cx) * k
        dv[r, 1] = (by - (cz * bx - cx * bz) + cb * cy) * k
        dv[r, 2] = (bz - (cx * by - cy * bx) + cb * cz) * k
        tp0, tp1, tp2 = dx, dy, dz
        vp0, vp1, vp2 = dv[r, 0], dv[r, 1], dv[r, 2]
    prev[0, 0], prev[0, 1], prev[0, 2] = tp0, tp1, tp2
    prev[1, 0], prev[1, 1], prev[1, 2] = vp0, vp1, vp2


@njit(cache=True)
def _exp(ax, ay, az):
    """The unit quaternion (w, x, y, z) of rotation vector a."""
    th = math.sqrt(ax * ax + ay * ay + az * az)
    sc = 0.5 - th * th / 48.0 if th < 1e-4 else math.sin(0.5 * th) / th
    return math.cos(0.5 * th), ax * sc, ay * sc, az * sc


@njit(cache=True)
def _mul(w, x, y, z, bw, bx, by, bz):
    return (w * bw - x * bx - y * by - z * bz, w * bx + x * bw + y * bz - z * by,
            w * by - x * bz + y * bw + z * bx, w * bz + x * by - y * bx + z * bw)


@njit(cache=True)
def _rotate(w, x, y, z, vx, vy, vz):
    """q v q*: a vector resolved in the turned axes, resolved in the first ones."""
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx))


@njit(cache=True)
def _compose(a):
    """Rotation vector of exp(a_1) exp(a_2) ... exp(a_n) for each row of a (K, n, 3), by quaternions."""
    k, n = a.shape[0], a.shape[1]
    out = np.empty((k, 3))
    for r in range(k):
        w, x, y, z = 1.0, 0.0, 0.0, 0.0
        for i in range(n):
            w, x, y, z = _mul(w, x, y, z, *_exp(a[r, i, 0], a[r, i, 1], a[r, i, 2]))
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


class State(IntEnum):
    """The error process's state: Gauss-Markov and rate-random-walk biases, quantizer residuals."""
    GM_G = 0
    GM_A = 3
    RRW_G = 6
    RRW_A = 9
    RESID = 12       # carried quantization residual per output, in Imu6 order (12 .. 17)
    N = 18


class Draw(IntEnum):
    """Standard-normal draws per interval, and the matching per-step standard deviations."""
    NOISE_G = 0
    NOISE_A = 3
    GM_G = 6
    GM_A = 9
    RRW_G = 12
    RRW_A = 15
    N = 18


IMU6_N = int(Imu6.N)            # numba allocates with plain ints
DRAW_BLOCK = 256                # intervals of draws made at once


class ImuErrorModel:
    """A sensor's true error process (simulation): ``apply`` turns ideal increments into the
    measured ones. Random terms are drawn from ``rng``: the turn-on biases once, the
    Gauss-Markov states from their stationary law, then per interval."""

    def __init__(self, spec: ImuSpec, dt, rng):
        self.spec = spec
        self.dt = dt
        self.rng = rng
        # per-run random draws: turn-on biases, the Gauss-Markov states from their stationary law
        self.turnon_g = turnon_g = rng.standard_normal(3) * spec.turnon_sigma_g
        self.turnon_a = turnon_a = rng.standard_normal(3) * spec.turnon_sigma_a
        self.state = np.zeros(State.N)
        self.state[State.GM_G:State.GM_G + 3] = rng.standard_normal(3) * spec.gm_sigma_g
        self.state[State.GM_A:State.GM_A + 3] = rng.standard_normal(3) * spec.gm_sigma_a
        self.phi_g, self.phi_a = np.exp(-dt / spec.gm_tau_g), np.exp(-dt / spec.gm_tau_a)
        self.sd = np.empty(Draw.N)      # per-step standard deviations, in Draw's order
        self.sd[Draw.NOISE_G:Draw.NOISE_G + 3] = spec.noise_g / np.sqrt(dt)
        self.sd[Draw.NOISE_A:Draw.NOISE_A + 3] = spec.noise_a / np.sqrt(dt)
        self.sd[Draw.GM_G:Draw.GM_G + 3] = spec.gm_sigma_g * np.sqrt(1 - self.phi_g ** 2)
        self.sd[Draw.GM_A:Draw.GM_A + 3] = spec.gm_sigma_a * np.sqrt(1 - self.phi_a ** 2)
        self.sd[Draw.RRW_G:Draw.RRW_G + 3] = spec.rrw_g * np.sqrt(dt)
        self.sd[Draw.RRW_A:Draw.RRW_A + 3] = spec.rrw_a * np.sqrt(dt)
        self.A_g = np.eye(3) + spec.M_g
        self.A_a = np.eye(3) + spec.M_a
        self.b_const = np.concatenate([spec.bias_g + turnon_g, spec.bias_a + turnon_a])   # Imu6 order
        self.sf = np.concatenate([spec.sf_g, spec.sf_a])
        self.sf_asym = np.concatenate([spec.sf_asym_g, spec.sf_asym_a])
        self.ideal = spec.ideal
        self.quantized = spec.quantized
        self.random = bool(np.any(self.sd))

    def apply(self, dtheta, dv, dw):
        """Measured increments (new arrays) and pulse counts (or None) from ideal increments."""
        if self.ideal:
            return dtheta, dv, None
        k = dtheta.shape[0]
        z, (out, pulses) = self.draws(k), self.outputs(k)
        _apply_kernel(dtheta, dv, dw, self.dt, z, *self.kernel_args(), out, pulses)
        return out[0], out[1], (pulses if self.quantized else None)

    def draws(self, k):
        """The next k intervals' standard-normal draws. Drawn DRAW_BLOCK intervals at a time: the
        generator fills an array in sequence, so the numbers are those drawn k at a time (the
        lockstep asks for two at a time)."""
        if not self.random:
            z = np.zeros((k, Draw.N))
        else:
            left = self._z.shape[0] - self._z_at
            if k > left:                 # what is left of the block, then a new block (or k's rest)
                fresh = self.rng.standard_normal((max(k - left, DRAW_BLOCK), Draw.N))
                self._z, self._z_at = np.concatenate([self._z[self._z_at:], fresh]), 0
            z = self._z[self._z_at:self._z_at + k]
            self._z_at += k
        return z

    @staticmethod
    def outputs(k):
        """The kernel's output arrays for k intervals: the increments (out[0] the gyros', out[1]
        the accelerometers', each contiguous as the navigator takes them) and the pulse counts."""
        return np.empty((2, k, 3)), np.zeros((k, Imu6.N), np.int64)

    _z = np.empty((0, int(Draw.N)))
    _z_at = 0

    def kernel_args(self):
        """The kernel's arguments after the draws: the model's constants and its state (arrays
        changed in place), gathered once."""
        if self._kernel_args is None:
            s = self.spec
            self._kernel_args = (self.sd, self.phi_g, self.phi_a, self.state, self.A_g, self.A_a, self.b_const, s.G_g,
                                 self.sf, self.sf_asym, s.r_size, s.k_aniso, s.pulse_g, s.pulse_a)
        return self._kernel_args

    _kernel_args = None


def measured(ideal, errors, rows, to_imu=None):
    """``IdealImu.increments`` of truth rows, turned into the IMU's axes (``to_imu``: x_imu =
    x_body @ to_imu, or None) and through ``errors.apply``, in one kernel: the same numbers
    (the lockstep's two epochs at a time cost little more than the kernel's own work).

    Returns dtheta, dv (K, 3) as measured, the pulse counts (K, Imu6.N) or None, and whether
    every increment is finite."""
    n = ideal.n
    k = (rows.shape[0] - 1) // n
    dtheta, dv, dw = np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3))
    mount = _NO_MOUNT if to_imu is None else to_imu
    W, F = rows[:k * n + 1, TRUTH_W], rows[:k * n, TRUTH_F]
    if errors.ideal:
        finite = _ideal_measured(W, F, ideal.r, ideal.dt, n, ideal.phi_prev, ideal.prev, mount, to_imu is not None,
                                 dtheta, dv, dw)
        return dtheta, dv, None, finite
    z, (out, pulses) = errors.draws(k), errors.outputs(k)
    finite = _measured(W, F, ideal.r, ideal.dt, n, ideal.phi_prev, ideal.prev, mount, to_imu is not None, dtheta, dv,
                       dw, errors.dt, z, *errors.kernel_args(), out, pulses)
    return out[0], out[1], (pulses if errors.quantized else None), finite


_NO_MOUNT = np.eye(3)


@njit(cache=True)
def all_finite(a):
    """Whether every element of an array is finite (one pass, no temporary arrays): the measured
    stream's check here, the estimate's in the lockstep."""
    for x in a.flat:
        if not math.isfinite(x):
            return False
    return True


@njit(cache=True)
def _ideal_measured(W, F, r, dt, n, phi_prev, prev, mount, mounted, dtheta, dv, dw):
    _increments(np.ascontiguousarray(W), np.ascontiguousarray(F), r, dt, n, phi_prev, prev, dtheta, dv, dw)
    if mounted:                          # x_imu = x_body @ mount, row by row
        for x in (dtheta, dv, dw):
            for m in range(x.shape[0]):
                a0, a1, a2 = x[m, 0], x[m, 1], x[m, 2]
                for i in range(3):
                    x[m, i] = a0 * mount[0, i] + a1 * mount[1, i] + a2 * mount[2, i]
    return all_finite(dtheta) and all_finite(dv)


@njit(cache=True)
def _measured(W, F, r, dt, n, phi_prev, prev, mount, mounted, dtheta, dv, dw, dt_imu, z, sd, phi_g, phi_a, st, Ag, Aa,
              b, Gg, sf, sfa, r_size, k_aniso, wq_g, wq_a, out, pulses):
    _ideal_measured(W, F, r, dt, n, phi_prev, prev, mount, mounted, dtheta, dv, dw)
    _apply_kernel(dtheta, dv, dw, dt_imu, z, sd, phi_g, phi_a, st, Ag, Aa, b, Gg, sf, sfa, r_size, k_aniso, wq_g, wq_a,
                  out, pulses)
    return all_finite(out[0]) and all_finite(out[1])


@njit(cache=True)
def _apply_kernel(dth, dv, dw, dt, z, sd, phi_g, phi_a, st, Ag, Aa, b, Gg, sf, sfa, r_size, k_aniso, wq_g, wq_a,
                  out, pulses):
    w = np.empty(3)
    f = np.empty(3)
    wd = np.empty(3)
    u = np.empty(IMU6_N)
    for k in range(dth.shape[0]):
        for i in range(3):
            w[i] = dth[k, i] / dt
            f[i] = dv[k, i] / dt
            wd[i] = dw[k, i] / dt
        # random bias states: Gauss-Markov, then rate random walk
        for i in range(3):
            st[State.GM_G + i] = phi_g * st[State.GM_G + i] + sd[Draw.GM_G + i] * z[k, Draw.GM_G + i]
            st[State.GM_A + i] = phi_a * st[State.GM_A + i] + sd[Draw.GM_A + i] * z[k, Draw.GM_A + i]
            st[State.RRW_G + i] += sd[Draw.RRW_G + i] * z[k, Draw.RRW_G + i]
            st[State.RRW_A + i] += sd[Draw.RRW_A + i] * z[k, Draw.RRW_A + i]
        for i in range(3):
            # gyro: alignment, bias, g-sensitivity, white noise
            s = b[Imu6.WX + i] + st[State.GM_G + i] + st[State.RRW_G + i] + sd[Draw.NOISE_G + i] * z[k, Draw.NOISE_G + i]
            for j in range(3):
                s += Ag[i, j] * w[j] + Gg[i, j] * f[j]
            u[Imu6.WX + i] = s
            # accelerometer i at r_i: f + wdot x r + w x (w x r), then its own sensing axis
            rx, ry, rz = r_size[i, 0], r_size[i, 1], r_size[i, 2]
            wrx = w[1] * rz - w[2] * ry
            wry = w[2] * rx - w[0] * rz
            wrz = w[0] * ry - w[1] * rx
            fx = f[0] + wd[1] * rz - wd[2] * ry + w[1] * wrz - w[2] * wry
            fy = f[1] + wd[2] * rx - wd[0] * rz + w[2] * wrx - w[0] * wrz
            fz = f[2] + wd[0] * ry - wd[1] * rx + w[0] * wry - w[1] * wrx
            a = Aa[i, 0] * fx + Aa[i, 1] * fy + Aa[i, 2] * fz
            a += b[Imu6.FX + i] + st[State.GM_A + i] + st[State.RRW_A + i] + sd[Draw.NOISE_A + i] * z[k, Draw.NOISE_A + i]
            a += k_aniso[i] * w[(i + 1) % 3] * w[(i + 2) % 3]
            u[Imu6.FX + i] = a
        for i in range(IMU6_N):
            sgn = 1.0 if u[i] > 0 else (-1.0 if u[i] < 0 else 0.0)
            y = (1.0 + sf[i] + sfa[i] * sgn) * u[i] * dt
            wq = wq_g if i < Imu6.FX else wq_a
            if wq > 0 and math.isfinite(y):    # (numba's floor of a NaN is an integer: a non-finite y stays so)
                acc = st[State.RESID + i] + y
                p = math.floor(acc / wq + 0.5)
                st[State.RESID + i] = acc - p * wq
                pulses[k, i] = np.int64(p)
                y = p * wq
            if i < Imu6.FX:                     # (Imu6 order: the gyros, then the accelerometers)
                out[0, k, i] = y
            else:
                out[1, k, i - Imu6.FX] = y
