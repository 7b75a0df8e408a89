"""Closed-loop error-state EKF over the strapdown INS, as one numba kernel per chunk.

Dynamic models (Li & Landry; Savage, Strapdown Analytics II; Groves ch. 14):
- ``psi9``, eq. 3: psi' = -omega_in x psi - C_b_n dw;  dv' = C_b_n df + f_n x psi + dg
  - (2 omega_ie + omega_en) x dv;  dr' = dv - omega_en x dr  (f_n x psi: our psi sign, see
  states.py; the paper writes -f x psi with the opposite sign of psi);
- ``simplified9``, eq. 4-6: psi' = -C_b_n dw; dv' = C_b_n df + f_n x psi; dr' = dv;
- ``psi15``: psi9 plus gyro and accelerometer biases as first-order Gauss-Markov states
  (dw = bg, df = ba); ``psi21``: plus scale factors (dw += diag(omega_b) sg, df += diag(f_b) sa).
Phi = I + F T + (F T)^2 / 2 over the propagation interval T; Qd = (Phi G Qc G^T + G Qc G^T Phi^T) T / 2.
Updates: GNSS position and velocity, Joseph form, chi-square gate on the NIS.
"""
import math

import numpy as np
from numba import njit

from harness.ins.earth import gravity_n, radii, OMEGA_IE
from harness.ins.mechanization import step, write_nav_row, W_N


@njit(cache=True)
def _skew_into(F, r, c, x, y, z, s):
    F[r, c + 1] += -s * z; F[r, c + 2] += s * y
    F[r + 1, c] += s * z; F[r + 1, c + 2] += -s * x
    F[r + 2, c] += -s * y; F[r + 2, c + 1] += s * x


@njit(cache=True)
def build_F(F, model, nav, f_b, w_b, tau_g, tau_a, gravity_model, w):
    """Continuous-time error dynamics F (nx, nx) at the current navigation state."""
    F[:, :] = 0.0
    lat, h, vn, ve = nav[0], nav[2], nav[3], nav[4]
    C = nav[6:15]
    fn = C[0] * f_b[0] + C[1] * f_b[1] + C[2] * f_b[2]
    fe = C[3] * f_b[0] + C[4] * f_b[1] + C[5] * f_b[2]
    fd = C[6] * f_b[0] + C[7] * f_b[1] + C[8] * f_b[2]
    r_n, r_e = radii(lat)
    wie0, wie2 = OMEGA_IE * math.cos(lat), -OMEGA_IE * math.sin(lat)
    wen0, wen1, wen2 = ve / (r_e + h), -vn / (r_n + h), -ve * math.tan(lat) / (r_e + h)
    for i in range(3):
        F[i, 3 + i] = 1.0                       # dr' = dv
    _skew_into(F, 3, 6, fn, fe, fd, 1.0)        # dv' += f_n x psi
    if model != 0:
        _skew_into(F, 0, 0, wen0, wen1, wen2, -1.0)              # - omega_en x dr
        _skew_into(F, 3, 3, 2 * wie0 + wen0, wen1, 2 * wie2 + wen2, -1.0)
        _skew_into(F, 6, 6, wie0 + wen0, wen1, wie2 + wen2, -1.0)
        gravity_n(lat, h, gravity_model, w[0:3])
        g = w[2]
        rr = math.sqrt(r_n * r_e) + h
        F[3, 0] += -g / rr
        F[4, 1] += -g / rr
        F[5, 2] += 2.0 * g / rr
    if model >= 2:
        for i in range(3):
            for j in range(3):
                F[6 + i, 9 + j] = -C[3 * i + j]
                F[3 + i, 12 + j] = C[3 * i + j]
            F[9 + i, 9 + i] = -1.0 / tau_g
            F[12 + i, 12 + i] = -1.0 / tau_a
    if model >= 3:
        for i in range(3):
            for j in range(3):
                F[6 + i, 15 + j] = -C[3 * i + j] * w_b[j]
                F[3 + i, 18 + j] = C[3 * i + j] * f_b[j]


@njit(cache=True)
def _propagate(P, F, Phi, GQG, nav, nx, model, T, qc, tmp):
    """P <- Phi P Phi^T + Qd with G Qc G^T built from the noise densities ``qc``."""
    C = nav[6:15]
    for i in range(nx):
        for j in range(nx):
            Phi[i, j] = F[i, j] * T
    # Phi = I + FT + (FT)^2/2
    tmp[:, :] = Phi @ Phi
    for i in range(nx):
        for j in range(nx):
            Phi[i, j] += 0.5 * tmp[i, j]
        Phi[i, i] += 1.0
    GQG[:, :] = 0.0
    # gyro white noise drives psi through -C, accel white noise drives dv through C:
    # C diag(q) C^T for each block
    for blk, q0 in ((6, 0), (3, 3)):
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += C[3 * i + k] * qc[q0 + k] * C[3 * j + k]
                GQG[blk + i, blk + j] = s
    if model >= 2:
        for i in range(3):
            GQG[9 + i, 9 + i] = qc[6 + i]
            GQG[12 + i, 12 + i] = qc[9 + i]
    if model >= 3:
        for i in range(6):
            GQG[15 + i, 15 + i] = qc[12 + i]
    PhiT = np.ascontiguousarray(Phi.T)
    tmp[:, :] = Phi @ P @ PhiT
    Q = Phi @ GQG
    for i in range(nx):
        for j in range(nx):
            P[i, j] = tmp[i, j] + 0.5 * (Q[i, j] + Q[j, i]) * T
    for i in range(nx):
        for j in range(i + 1, nx):
            m = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = m
            P[j, i] = m


@njit(cache=True)
def _update(P, nav, xb, nx, model, meas, gate, nm, stats, nis_out, m_idx, lever, w_ib):
    """GNSS position+velocity (nm = 6) or position-only (nm = 3) update with feedback; returns
    True when accepted.

    ``meas``: valid, lat, lon, h, vN, vE, vD, then the six variances R. ``lever``: antenna from
    the IMU (body, m); ``w_ib``: the current body rate. The antenna's predicted position is
    p + C l and velocity v + C (w_nb x l); with C_est = (I - [phi x]) C their errors are
    dr + (C l) x phi and dv + (C (w_nb x l)) x phi (Groves eq. 14.113-14.116, bias term dropped).
    """
    lat, lon, h = nav[0], nav[1], nav[2]
    r_n, r_e = radii(lat)
    C = nav[6:15]
    wn = OMEGA_IE * math.cos(lat) + nav[4] / (r_e + h)
    we = -nav[3] / (r_n + h)
    wd = -OMEGA_IE * math.sin(lat) - nav[4] * math.tan(lat) / (r_e + h)
    wnb = np.empty(3)
    for i in range(3):      # w_nb = w_ib - C^T w_in
        wnb[i] = w_ib[i] - (C[i] * wn + C[3 + i] * we + C[6 + i] * wd)
    c0 = wnb[1] * lever[2] - wnb[2] * lever[1]
    c1 = wnb[2] * lever[0] - wnb[0] * lever[2]
    c2 = wnb[0] * lever[1] - wnb[1] * lever[0]
    lc = np.empty(3)
    lv = np.empty(3)
    for i in range(3):
        lc[i] = C[3 * i] * lever[0] + C[3 * i + 1] * lever[1] + C[3 * i + 2] * lever[2]
        lv[i] = C[3 * i] * c0 + C[3 * i + 1] * c1 + C[3 * i + 2] * c2
    z = np.empty(6)
    z[0] = (lat - meas[1]) * (r_n + h) + lc[0]
    z[1] = ((lon - meas[2] + math.pi) % (2 * math.pi) - math.pi) * (r_e + h) * math.cos(lat) + lc[1]
    z[2] = -(h - meas[3]) + lc[2]
    z[3] = nav[3] + lv[0] - meas[4]
    z[4] = nav[4] + lv[1] - meas[5]
    z[5] = nav[5] + lv[2] - meas[6]
    H = np.zeros((nm, nx))
    for i in range(nm):
        H[i, i] = 1.0
    _skew_into(H, 0, 6, lc[0], lc[1], lc[2], 1.0)
    if nm == 6:
        _skew_into(H, 3, 6, lv[0], lv[1], lv[2], 1.0)
    R = meas[7:7 + nm]
    zz = z[:nm]
    PHt = P @ np.ascontiguousarray(H.T)
    S = H @ PHt
    for i in range(nm):
        S[i, i] += R[i]
    Sinv = np.linalg.inv(S)
    nis = 0.0
    for i in range(nm):
        for j in range(nm):
            nis += zz[i] * Sinv[i, j] * zz[j]
    nis_out[m_idx] = nis
    # the gate rejects outliers; after stats[4] rejections in a row the filter, not the
    # measurement, is the likelier culprit (its error outgrew P), so the next fix is taken
    if nis > gate and stats[3] < stats[4]:
        stats[2] += 1.0
        stats[3] += 1.0
        return False
    if nis > gate:
        stats[5] += 1.0
    stats[3] = 0.0
    stats[0] += nis
    stats[1] += 1.0
    K = PHt @ Sinv
    x = K @ zz
    # Joseph form: P = (I - K H) P (I - K H)^T + K R K^T
    IKH = np.eye(nx) - K @ H
    Pn = IKH @ P @ np.ascontiguousarray(IKH.T)
    for i in range(nx):
        for j in range(nx):
            s = 0.0
            for k in range(nm):
                s += K[i, k] * R[k] * K[j, k]
            Pn[i, j] += s
    for i in range(nx):
        for j in range(nx):
            P[i, j] = 0.5 * (Pn[i, j] + Pn[j, i])
    # feedback: position, velocity, attitude (phi = psi + dtheta), sensor errors
    nav[0] = lat - x[0] / (r_n + h)
    nav[1] = lon - x[1] / ((r_e + h) * math.cos(lat))
    nav[2] = h + x[2]
    nav[3] -= x[3]; nav[4] -= x[4]; nav[5] -= x[5]
    px = x[6] + x[1] / (r_e + h)
    py = x[7] - x[0] / (r_n + h)
    pz = x[8] - x[1] * math.tan(lat) / (r_e + h)
    C = nav[6:15].copy()
    # C_true = (I + [phi x]) C_est, then re-orthonormalise by one Gram-Schmidt-like step
    for j in range(3):
        c0, c1, c2 = C[j], C[3 + j], C[6 + j]
        nav[6 + j] = c0 - pz * c1 + py * c2
        nav[9 + j] = c1 + pz * c0 - px * c2
        nav[12 + j] = c2 - py * c0 + px * c1
    for i in range(3):
        nrm = math.sqrt(nav[6 + 3 * i] ** 2 + nav[7 + 3 * i] ** 2 + nav[8 + 3 * i] ** 2)
        for j in range(3):
            nav[6 + 3 * i + j] /= nrm
    if model >= 2:
        for i in range(6):
            xb[i] += x[9 + i]
    if model >= 3:
        for i in range(6):
            xb[6 + i] += x[15 + i]
    return True


@njit(cache=True)
def run_chunk(nav, xb, P, dth, dv, dt, gravity_model, model, nx, prop_every, tau_g, tau_a, qc, un, tau_u,
              gnss_idx, gnss, gate, n_meas, lever, out_nav, out_P9, k0, stats, nis_out, acc, f_lp,
              zupt, zupt_var, zstats):
    """Navigate K IMU intervals with the filter; rows k0+1.. of out_nav/out_P9 get the results.

    xb: (12,) estimated gyro bias, accel bias, gyro and accel scale factor, removed from the
    increments before the INS. gnss_idx[k] >= 0 marks a GNSS fix (row of ``gnss``) at the end
    of interval k. acc: (8,) running sums of f_b, w_b and the step count for F.
    """
    w = np.zeros(W_N)
    F = np.zeros((nx, nx))
    Phi = np.zeros((nx, nx))
    GQG = np.zeros((nx, nx))
    tmp = np.zeros((nx, nx))
    th = np.empty(3)
    u = np.empty(3)
    fb = np.empty(3)
    wb = np.empty(3)
    fd = np.empty(3)
    qeff = np.empty(18)
    zm = np.empty(13)
    znis = np.empty(1)
    zlever = np.zeros(3)
    for k in range(dth.shape[0]):
        for i in range(3):
            th[i] = (dth[k, i] - xb[i] * dt) / (1.0 + xb[6 + i])
            u[i] = (dv[k, i] - xb[3 + i] * dt) / (1.0 + xb[9 + i])
            acc[i] += u[i]
            acc[3 + i] += th[i]
        acc[6] += 1.0
        step(nav, th, u, dt, gravity_model, w)
        if acc[6] >= prop_every:
            T = acc[6] * dt
            for i in range(3):
                fb[i] = acc[i] / T
                wb[i] = acc[3 + i] / T
            build_F(F, model, nav, fb, wb, tau_g, tau_a, gravity_model, w)
            # errors the model has no state for (scale factor, misalignment, g-sensitivity)
            # enter as noise of correlation time tau_u: PSD 2 e^2 tau_u, with e their 1-sigma
            # size at the current rate and at the specific force's departure from its slow mean
            a = T / (T + 60.0)
            for i in range(3):
                f_lp[i] += a * (fb[i] - f_lp[i])
                fd[i] = fb[i] - f_lp[i]
            for i in range(18):
                qeff[i] = qc[i]
            for i in range(3):
                sg = 0.0
                sa = 0.0
                for j in range(3):
                    sg += un[0, i, j] * wb[j] * wb[j] + un[1, i, j] * fd[j] * fd[j]
                    sa += un[2, i, j] * fd[j] * fd[j]
                qeff[i] += 2.0 * tau_u * sg
                qeff[3 + i] += 2.0 * tau_u * sa
            _propagate(P, F, Phi, GQG, nav, nx, model, T, qeff, tmp)
            acc[:] = 0.0
        m = gnss_idx[k]
        if m >= 0 and gnss[m, 0] > 0.5:
            for i in range(3):
                wb[i] = th[i] / dt
            _update(P, nav, xb, nx, model, gnss[m], gate, n_meas, stats, nis_out, m, lever, wb)
        if zupt[k]:
            # zero-velocity update: the vehicle is at rest, so the IMU's velocity is zero
            zm[0] = 1.0
            for i in range(3):
                zm[1 + i] = nav[i]
                zm[4 + i] = 0.0
                zm[7 + i] = 1e6
                zm[10 + i] = zupt_var
            _update(P, nav, xb, nx, model, zm, 1e30, 6, zstats, znis, 0, zlever, wb)
        write_nav_row(nav, out_nav, k0 + k + 1)
        for i in range(9):
            for j in range(9):
                out_P9[k0 + k + 1, i, j] = P[i, j]


@njit(cache=True)
def bench_propagation(nav, model, nx, qc, un, n):
    """n covariance propagations (F and P) at one state: the processing load of a model."""
    F = np.zeros((nx, nx))
    Phi = np.zeros((nx, nx))
    GQG = np.zeros((nx, nx))
    tmp = np.zeros((nx, nx))
    P = np.eye(nx) * 1e-4
    w = np.zeros(W_N)
    fb = np.array([0.1, 0.2, -9.8])
    wb = np.array([0.01, -0.02, 0.03])
    qeff = qc.copy()
    for _ in range(n):
        build_F(F, model, nav, fb, wb, 1e12, 1e12, 0, w)
        _propagate(P, F, Phi, GQG, nav, nx, model, 0.01, qeff, tmp)
    return P[0, 0]
