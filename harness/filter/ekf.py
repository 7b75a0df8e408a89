"""Closed-loop error-state EKF over the strapdown INS: one small numba function per Kalman step
and a chunk kernel that runs them in order.

Dynamic models (Li & Landry; Savage, Strapdown Analytics II; Groves ch. 14):
- ``psi9``, eq. 3: psi' = -omega_in x psi - C_b_n dw;  dv' = C_b_n df + f_n x psi + dg
  - (2 omega_ie + omega_en) x dv;  dr' = dv - omega_en x dr  (f_n x psi: our psi sign, see
  states.py; the paper writes -f x psi with the opposite sign of psi);
- ``simplified9``, eq. 4-6: psi' = -C_b_n dw; dv' = C_b_n df + f_n x psi; dr' = dv;
- ``psi15``: psi9 plus gyro and accelerometer biases as first-order Gauss-Markov states
  (dw = bg, df = ba); ``psi21``: plus scale factors (dw += diag(omega_b) sg, df += diag(f_b) sa).
Phi = I + F T + (F T)^2 / 2 over the propagation interval T; Qd = (Phi G Qc G^T + G Qc G^T Phi^T) T / 2.
G Qc G^T also holds what the linear model leaves out while the heading is poorly known
(``heading_second_order``). With filter.smoother rts the kernel records the smoother's nodes
(smoother.py).

Measurements are peers (``measurements.py``): each fills rows of one stacked (z, H, R); ``update``
applies them (chi-square gate on the NIS, Joseph form) and ``feedback`` moves the correction into
the navigation state and the sensor-error estimate.
"""
import math

import numpy as np
from numba import njit

from harness.filter.measurements import (air_velocity, antenna_offsets, baro_height, fix_multipath,
                                        gnss_position, gnss_velocity, mag_heading, satellite_range, skew_into,
                                        true_airspeed, zero_velocity)
from harness.filter.states import (MAX_ROWS, MP_CHANNELS, Acc, AidCfg, AidState, Aiding, Err, Est, Event, Lp, Model, Q,
                                   Stat, Unmod)
from harness.ins.earth import gravity_n, radii, OMEGA_IE
from harness.ins.mechanization import Nav, Work, rodrigues, step, write_nav_row
from harness.layout import Aid, AidOut, Fill, Fix, Innov, Mask, Raw, Recovery

NAV_BLOCK = slice(Err.DR, Err.PSI + 3)      # the navigation states, reported per epoch
NAV_N = int(Err.PSI) + 3
RESET_ATT_INFLATION = 100.0                 # a reset's attitude variance factor (sigma x 10) ...
RESET_ATT_SIGMA_RAD = math.radians(2.0)     # ... and floor
# how long what a poorly known heading leaves out lasts (heading_second_order): measured over 5, 20, 60 and
# 300 s in the README's table; 60 s keeps a 60 deg initial heading sigma and Groves' slow, straight
# Profile_4 consistent, 300 s makes the filter under-confident
HEADING_TERM_TAU_S = 60.0
HEADING_FORCE_MEAN_S = 1.0                  # the specific force's mean for it: the motion, not the sensor noise
WORK_N, Q_N = int(Work.N), int(Q.N)        # numba allocates with plain ints
MASK_MEASURED = float(Mask.MEASURED)
INFLATION, RESET = float(Recovery.INFLATION), float(Recovery.RESET)
VAR_PR_FLOOR = 1e-6                         # a pseudorange is believed to a millimetre at most


@njit(cache=True)
def build_F(F, model, nav, f_b, w_b, tau_g, tau_a, gravity_model):
    """Continuous-time error dynamics F (nx, nx) at the current navigation state."""
    F[:, :] = 0.0
    lat, h, vn, ve = nav[Nav.LAT], nav[Nav.H], nav[Nav.VN], nav[Nav.VE]
    C = nav[Nav.C:Nav.C_END].reshape(3, 3)
    fn = C[0, 0] * f_b[0] + C[0, 1] * f_b[1] + C[0, 2] * f_b[2]
    fe = C[1, 0] * f_b[0] + C[1, 1] * f_b[1] + C[1, 2] * f_b[2]
    fd = C[2, 0] * f_b[0] + C[2, 1] * f_b[1] + C[2, 2] * f_b[2]
    r_n, r_e = radii(lat)
    wie0, wie2 = OMEGA_IE * math.cos(lat), -OMEGA_IE * math.sin(lat)
    wen0, wen1, wen2 = ve / (r_e + h), -vn / (r_n + h), -ve * math.tan(lat) / (r_e + h)
    for i in range(3):
        F[Err.DR + i, Err.DV + i] = 1.0                      # dr' = dv
    skew_into(F, Err.DV, Err.PSI, fn, fe, fd, 1.0)           # dv' += f_n x psi
    if model != Model.SIMPLIFIED9:
        skew_into(F, Err.DR, Err.DR, wen0, wen1, wen2, -1.0)                  # - omega_en x dr
        skew_into(F, Err.DV, Err.DV, 2 * wie0 + wen0, wen1, 2 * wie2 + wen2, -1.0)
        skew_into(F, Err.PSI, Err.PSI, wie0 + wen0, wen1, wie2 + wen2, -1.0)
        g = gravity_n(lat, h, gravity_model)[2]
        rr = math.sqrt(r_n * r_e) + h
        F[Err.DV, Err.DR] += -g / rr                          # north, east: -g/R; down: +2g/R
        F[Err.DV + 1, Err.DR + 1] += -g / rr
        F[Err.DV + 2, Err.DR + 2] += 2.0 * g / rr
    if model >= Model.PSI15:
        for i in range(3):
            for j in range(3):
                F[Err.PSI + i, Err.BG + j] = -C[i, j]
                F[Err.DV + i, Err.BA + j] = C[i, j]
            F[Err.BG + i, Err.BG + i] = -1.0 / tau_g
            F[Err.BA + i, Err.BA + i] = -1.0 / tau_a
    if model >= Model.PSI21:
        for i in range(3):
            for j in range(3):
                F[Err.PSI + i, Err.SG + j] = -C[i, j] * w_b[j]
                F[Err.DV + i, Err.SA + j] = C[i, j] * f_b[j]


@njit(cache=True)
def _rotated_density(GQG, C, qc, blk, q0):
    """C diag(qc[q0:q0+3]) C^T into the (blk, blk) block: a white noise in body axes driving a
    navigation-frame state."""
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += C[i, k] * qc[q0 + k] * C[j, k]
            GQG[blk + i, blk + j] = s


@njit(cache=True)
def _heading_product(P, C, s2, blk, tau, Q):
    """Adds to the horizontal (2, 2) of Q tau times the covariance of psi_D u_D x (C x), x the
    three states from ``blk`` (body axes): e = psi_D (-x_E, x_N), and by Isserlis
    Cov(psi x_a, psi x_b) = s^2 S_ab + c_a c_b with S = C P_x C^T and c = E[psi_D C x]."""
    s00 = s01 = s11 = c0 = c1 = 0.0         # S's north-north, north-east, east-east; c (scalars: no allocation a step)
    for j in range(3):
        c0 += C[0, j] * P[Err.PSI + 2, blk + j]
        for k in range(3):
            s00 += C[0, j] * P[blk + j, blk + k] * C[0, k]
            s01 += C[0, j] * P[blk + j, blk + k] * C[1, k]
    for j in range(3):
        c1 += C[1, j] * P[Err.PSI + 2, blk + j]
        for k in range(3):
            s11 += C[1, j] * P[blk + j, blk + k] * C[1, k]
    Q[0, 0] += (s2 * s11 + c1 * c1) * tau
    Q[1, 1] += (s2 * s00 + c0 * c0) * tau
    Q[0, 1] -= (s2 * s01 + c0 * c1) * tau
    Q[1, 0] = Q[0, 1]


@njit(cache=True)
def heading_second_order(P, f_n, C, model, tau, Q_dv, Q_psi):
    """The velocity and attitude densities (NED, (3, 3), into Q_dv and Q_psi) of what the
    first-order model leaves out when the heading is poorly known: the small-angle model fails
    with a large heading error (Groves 2nd ed. sec. 14.2.5), and a 60 deg heading sigma let
    the filter take a heading from it within seconds while the error stayed at 30-90 deg.
    For psi_D ~ N(0, s^2), by the Gaussian moments and Isserlis' theorem:
    - the rotation of the horizontal specific force f_h (its 1 s mean ``f_n``: the motion, not
      the sensor noise) beyond the first order the model holds: along f_h cos psi_D - 1
      (variance (1 + e^(-2 s^2)) / 2 - e^(-s^2), s^4 / 2 for a small s), across it
      sin psi_D - psi_D (variance (1 - e^(-2 s^2)) / 2 - 2 s^2 e^(-s^2/2) + s^2, 5 s^6 / 12);
    - with bias states, the bias errors mapped into the navigation frame through the wrong
      heading, psi_D u_D x (C db): the accelerometer's into dv (its f x psi also takes the not
      yet estimated bias for motion), the gyro's into psi (_heading_product).
    They last as long as the heading error and the bias errors do, so they enter as errors
    acting over ``tau`` (HEADING_TERM_TAU_S: a constant acting over tau adds Cov tau^2 to a
    variance, white noise of density Cov tau as much). Nothing for a known heading (0.2 deg:
    1e-10 of f_h^2). Roll and pitch errors are left out: gravity keeps them well observed, and
    where it does not (an uncompensated MEMS part) the terms only slow a filter lost anyway."""
    Q_dv[:, :] = 0.0
    Q_psi[:, :] = 0.0
    s2 = P[Err.PSI + 2, Err.PSI + 2]
    if model >= Model.PSI15:
        # the sensor-bias errors seen through the wrong heading: the model maps them into the
        # navigation frame with the estimate's heading (the accelerometer's into dv, whose f x psi
        # also takes the not yet estimated bias for motion; the gyro's into psi)
        _heading_product(P, C, s2, Err.BA, tau, Q_dv)
        _heading_product(P, C, s2, Err.BG, tau, Q_psi)
    e1, e2 = math.exp(-0.5 * s2), math.exp(-2.0 * s2)
    var_along = 0.5 * (1.0 + e2) - e1 * e1
    var_across = 0.5 * (1.0 - e2) - 2.0 * s2 * e1 + s2
    if s2 < 1e-4:                          # the series, where the closed forms cancel to rounding
        var_along = 0.5 * s2 * s2
        var_across = 5.0 / 12.0 * s2 * s2 * s2
    fx, fy = f_n[0], f_n[1]
    Q_dv[0, 0] += (var_along * fx * fx + var_across * fy * fy) * tau
    Q_dv[1, 1] += (var_along * fy * fy + var_across * fx * fx) * tau
    Q_dv[0, 1] += (var_along - var_across) * fx * fy * tau
    Q_dv[1, 0] = Q_dv[0, 1]


@njit(cache=True)
def propagate(P, F, Phi, GQG, nav, nx, model, T, qc, tmp, q_dv, q_psi, q_aid):
    """P <- Phi P Phi^T + Qd with G Qc G^T built from the noise densities ``qc`` (states.Q), the
    navigation-frame velocity and attitude densities ``q_dv``, ``q_psi`` (3, 3) and the aiding
    states' random walks ``q_aid`` (nx,: zero elsewhere). ``tmp`` (3, nx, nx) is scratch: the
    products go into it (np.dot's out), so that a step allocates nothing."""
    a, b, c = tmp[0], tmp[1], tmp[2]
    C = nav[Nav.C:Nav.C_END].reshape(3, 3)
    for i in range(nx):
        for j in range(nx):
            Phi[i, j] = F[i, j] * T
    # Phi = I + FT + (FT)^2/2
    np.dot(Phi, Phi, a)
    for i in range(nx):
        for j in range(nx):
            Phi[i, j] += 0.5 * a[i, j]
        Phi[i, i] += 1.0
    GQG[:, :] = 0.0
    # gyro white noise drives psi through -C, accelerometer white noise drives dv through C
    _rotated_density(GQG, C, qc, Err.PSI, Q.G)
    _rotated_density(GQG, C, qc, Err.DV, Q.A)
    for i in range(3):
        for j in range(3):
            GQG[Err.DV + i, Err.DV + j] += q_dv[i, j]
            GQG[Err.PSI + i, Err.PSI + j] += q_psi[i, j]
    if model >= Model.PSI15:
        for i in range(3):
            GQG[Err.BG + i, Err.BG + i] = qc[Q.BG + i]
            GQG[Err.BA + i, Err.BA + i] = qc[Q.BA + i]
    if model >= Model.PSI21:
        for i in range(3):
            GQG[Err.SG + i, Err.SG + i] = qc[Q.SG + i]
            GQG[Err.SA + i, Err.SA + i] = qc[Q.SA + i]
    for i in range(nx):
        GQG[i, i] += q_aid[i]
    for i in range(nx):
        for j in range(nx):
            b[i, j] = Phi[j, i]
    np.dot(Phi, P, a)
    np.dot(a, b, c)                          # Phi P Phi^T
    np.dot(Phi, GQG, a)                      # Qd
    for i in range(nx):
        for j in range(nx):
            P[i, j] = c[i, j] + 0.5 * (a[i, j] + a[j, i]) * T
    for i in range(nx):
        for j in range(i + 1, nx):
            m = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = m
            P[j, i] = m


@njit(cache=True)
def _nis(P, Hn, zn, R, n):
    """(NIS, P H^T, S^-1) of the first n stacked rows."""
    PHt = P @ np.ascontiguousarray(Hn.T)
    S = Hn @ PHt
    for i in range(n):
        S[i, i] += R[i]
    Sinv = np.linalg.inv(S)
    nis = 0.0
    for i in range(n):
        for j in range(n):
            nis += zn[i] * Sinv[i, j] * zn[j]
    return nis, PHt, Sinv


@njit(cache=True)
def inflate_navigation(P, a):
    """D P D, D = sqrt(a) on the navigation states (dr, dv, psi), 1 elsewhere: their variances
    times a, their correlations with the sensor and aiding states kept (positive definite)."""
    r = math.sqrt(a)
    nx = P.shape[0]
    for i in range(nx):
        fi = r if i < NAV_N else 1.0
        for j in range(nx):
            fj = r if j < NAV_N else 1.0
            P[i, j] *= fi * fj


@njit(cache=True)
def update(P, z, H, R, n, nx, gate, stats, x):
    """One Kalman update with the first n stacked rows of (z, H, R); the correction goes into x.

    The gate rejects an innovation whose NIS exceeds ``gate``. After stats[MAX_IN_A_ROW]
    rejections in a row the filter, not the measurement, is the likelier culprit (its error
    outgrew P: a gap in the IMU log, a fault): the navigation covariance is inflated until the
    innovation passes (by NIS / dof, repeated; ``inflate_navigation``) and the update taken
    (``FORCED``, ``INFLATED`` set until an update passes unaided). Returns (NIS, used, forced,
    the inflation factor)."""
    Hn = H[:n]
    zn = z[:n]
    nis, PHt, Sinv = _nis(P, Hn, zn, R, n)
    nis0, factor = nis, 1.0
    if nis > gate:
        if stats[Stat.IN_A_ROW] < stats[Stat.MAX_IN_A_ROW]:
            stats[Stat.REJECTED] += 1.0
            stats[Stat.IN_A_ROW] += 1.0
            return nis, False, False, 1.0
        for _ in range(12):
            a = max(nis / n, 2.0)
            inflate_navigation(P, a)
            factor *= a
            nis, PHt, Sinv = _nis(P, Hn, zn, R, n)
            if nis <= gate:
                break
    forced = factor > 1.0
    if forced:
        stats[Stat.FORCED] += 1.0
        stats[Stat.INFLATED] = 1.0
    else:
        stats[Stat.INFLATED] = 0.0
    stats[Stat.IN_A_ROW] = 0.0
    stats[Stat.NIS_SUM] += nis0
    stats[Stat.USED] += 1.0
    K = PHt @ Sinv
    x[:nx] = K @ zn
    # Joseph form: P = (I - K H) P (I - K H)^T + K R K^T
    IKH = np.eye(nx) - K @ Hn
    Pn = IKH @ P @ np.ascontiguousarray(IKH.T)
    for i in range(nx):
        for j in range(nx):
            s = 0.0
            for k in range(n):
                s += K[i, k] * R[k] * K[j, k]
            Pn[i, j] += s
    for i in range(nx):
        for j in range(nx):
            P[i, j] = 0.5 * (Pn[i, j] + Pn[j, i])
    return nis0, True, forced, factor


@njit(cache=True)
def reset_from_fix(P, z, R, n, x):
    """A run of rejections that an inflation did not end: the position (and with n = 6 rows the
    velocity) taken from the fix: the correction x is the innovation itself (fed back, the IMU
    lands where the fix puts it, through the lever arm), their variances the fix's (R) and their
    correlations dropped; the attitude's variance times RESET_ATT_INFLATION (at least
    RESET_ATT_SIGMA_RAD) and the velocity's likewise when the fix has none: what the INS had
    is no longer believed."""
    x[:] = 0.0
    for i in range(n):
        x[Err.DR + i] = z[i]
    nx = P.shape[0]
    for i in range(Err.DR, Err.PSI + 3):
        keep = P[i, i]
        for j in range(nx):
            P[i, j] = 0.0
            P[j, i] = 0.0
        if i < n:
            P[i, i] = R[i]
        elif i < Err.PSI:
            P[i, i] = keep * RESET_ATT_INFLATION
        else:
            P[i, i] = max(keep * RESET_ATT_INFLATION, RESET_ATT_SIGMA_RAD ** 2)


@njit(cache=True)
def _event(events, stats, t, kind, nis, factor):
    """A recovery into the events table (all are counted; the first MAX_EVENTS kept)."""
    e = int(stats[Stat.EVENTS])
    if e < events.shape[0]:
        events[e, Event.T] = t
        events[e, Event.KIND] = kind
        events[e, Event.NIS] = nis
        events[e, Event.FACTOR] = factor
    stats[Stat.EVENTS] += 1.0


@njit(cache=True)
def add_fill_noise(P, C, var):
    """The variance an interval filled across a gap in the IMU log may be wrong by (``var``:
    angle then velocity increments, body axes, rad^2 and (m/s)^2) into the attitude and velocity
    blocks of P (rotated to NED)."""
    for i in range(3):
        for j in range(3):
            a = 0.0
            v = 0.0
            for k in range(3):
                a += C[i, k] * var[Fill.ANGLE + k] * C[j, k]
                v += C[i, k] * var[Fill.VEL + k] * C[j, k]
            P[Err.PSI + i, Err.PSI + j] += a
            P[Err.DV + i, Err.DV + j] += v


@njit(cache=True)
def correct_attitude(C, px, py, pz):
    """C_true = exp([phi x]) C_est, the rotation itself rather than its first order I + [phi x]
    (which leaves C non-orthogonal by |phi|^2 / 2, up to 1e-3 after a MEMS filter's large first
    corrections), then one Bjorck-Bowie step C (3 I - C^T C) / 2 that takes out what the
    strapdown products have accumulated (quadratic convergence: 1e-8 -> 1e-16)."""
    R = np.empty((3, 3))
    rodrigues(px, py, pz, R)
    A = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            A[i, j] = R[i, 0] * C[0, j] + R[i, 1] * C[1, j] + R[i, 2] * C[2, j]
    M = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            M[i, j] = -0.5 * (A[0, i] * A[0, j] + A[1, i] * A[1, j] + A[2, i] * A[2, j])
        M[i, i] += 1.5
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * M[0, j] + A[i, 1] * M[1, j] + A[i, 2] * M[2, j]


@njit(cache=True)
def feedback(nav, xb, x, model):
    """Move the correction x into the navigation state (position, velocity, attitude with
    phi = psi + dtheta) and into the sensor-error estimate xb."""
    lat, h = nav[Nav.LAT], nav[Nav.H]
    r_n, r_e = radii(lat)
    nav[Nav.LAT] = lat - x[Err.DR] / (r_n + h)
    nav[Nav.LON] = nav[Nav.LON] - x[Err.DR + 1] / ((r_e + h) * math.cos(lat))
    nav[Nav.H] = h + x[Err.DR + 2]
    nav[Nav.VN] -= x[Err.DV]
    nav[Nav.VE] -= x[Err.DV + 1]
    nav[Nav.VD] -= x[Err.DV + 2]
    px = x[Err.PSI] + x[Err.DR + 1] / (r_e + h)
    py = x[Err.PSI + 1] - x[Err.DR] / (r_n + h)
    pz = x[Err.PSI + 2] - x[Err.DR + 1] * math.tan(lat) / (r_e + h)
    correct_attitude(nav[Nav.C:Nav.C_END].reshape(3, 3), px, py, pz)
    if model >= Model.PSI15:
        for i in range(3):
            xb[Est.BG + i] += x[Err.BG + i]
            xb[Est.BA + i] += x[Err.BA + i]
    if model >= Model.PSI21:
        for i in range(3):
            xb[Est.SG + i] += x[Err.SG + i]
            xb[Est.SA + i] += x[Err.SA + i]


@njit(cache=True)
def feedback_all(nav, xb, x, model, aid_idx):
    """``feedback``, and the aiding states' part of x into their estimates (states.Est)."""
    feedback(nav, xb, x, model)
    i = aid_idx[AidState.BARO]
    if i >= 0:
        xb[Est.BARO] += x[i]
    i = aid_idx[AidState.WIND]
    if i >= 0:
        xb[Est.WIND] += x[i]
        xb[Est.WIND + 1] += x[i + 1]
    i = aid_idx[AidState.CLOCK]
    if i >= 0:
        xb[Est.CLOCK] += x[i]
        xb[Est.CLOCK + 1] += x[i + 1]
    i = aid_idx[AidState.MULTIPATH]
    if i >= 0:
        for c in range(MP_CHANNELS):
            xb[Est.MP + c] += x[i + c]


@njit(cache=True)
def aid_dynamics(F, aid_idx, aid_cfg):
    """The aiding states' part of F: the clock bias integrates the drift; the multipath decays
    over its correlation time (Gauss-Markov); the others are random walks (nothing)."""
    i = aid_idx[AidState.CLOCK]
    if i >= 0:
        F[i, i + 1] = 1.0
    i = aid_idx[AidState.MULTIPATH]
    if i >= 0:
        for c in range(MP_CHANNELS):
            F[i + c, i + c] = -1.0 / aid_cfg[AidCfg.MP_TAU]


@njit(cache=True)
def channels_at(P, xb, raw, first, count, raw_ch, raw_fresh, mp_var, i_mp, q_aid, tau):
    """A fix's satellites on the multipath channels (navigator.Channels): a satellite new on its
    channel starts its state afresh (estimate 0, its variance the receiver's VAR_MP, no
    correlation); every channel's variance (mp_var) and so its driving noise (2 var / tau) follows
    its satellite's elevation."""
    nx = P.shape[0]
    for q in range(first, first + count):
        c = raw_ch[q]
        if c < 0:
            continue
        i = i_mp + c
        if raw_fresh[q]:
            xb[Est.MP + c] = 0.0
            for j in range(nx):
                P[i, j] = 0.0
                P[j, i] = 0.0
            P[i, i] = raw[q, Raw.VAR_MP]
        mp_var[c] = raw[q, Raw.VAR_MP]
        q_aid[i] = 2.0 * mp_var[c] / tau


@njit(cache=True)
def aid_noise(q_aid, aid_idx, aid_cfg, mp_var):
    """The aiding states' driving densities on the diagonal (q_aid, nx): random walks, and the
    multipath's 2 var / tau (``mp_var``: each channel's variance)."""
    q_aid[:] = 0.0
    i = aid_idx[AidState.BARO]
    if i >= 0:
        q_aid[i] = aid_cfg[AidCfg.Q_BARO]
    i = aid_idx[AidState.WIND]
    if i >= 0:
        q_aid[i] = aid_cfg[AidCfg.Q_WIND]
        q_aid[i + 1] = aid_cfg[AidCfg.Q_WIND]
    i = aid_idx[AidState.CLOCK]
    if i >= 0:
        q_aid[i] = aid_cfg[AidCfg.Q_CLOCK_BIAS]
        q_aid[i + 1] = aid_cfg[AidCfg.Q_CLOCK_DRIFT]
    i = aid_idx[AidState.MULTIPATH]
    if i >= 0:
        for c in range(MP_CHANNELS):
            q_aid[i + c] = 2.0 * mp_var[c] / aid_cfg[AidCfg.MP_TAU]


@njit(cache=True)
def write_aid_row(xb, P, aid_idx, out, k):
    """The aiding states and their 1-sigma (layout.AidOut) into row k of out; NaN where absent."""
    for c in range(AidOut.N):
        out[k, c] = np.nan
    i = aid_idx[AidState.BARO]
    if i >= 0:
        out[k, AidOut.BARO_BIAS] = xb[Est.BARO]
        out[k, AidOut.SIG_BARO_BIAS] = math.sqrt(P[i, i])
    i = aid_idx[AidState.WIND]
    if i >= 0:
        out[k, AidOut.WIND_N] = xb[Est.WIND]
        out[k, AidOut.WIND_E] = xb[Est.WIND + 1]
        out[k, AidOut.SIG_WIND_N] = math.sqrt(P[i, i])
        out[k, AidOut.SIG_WIND_E] = math.sqrt(P[i + 1, i + 1])


@njit(cache=True)
def run_chunk(nav, xb, P, dth, dv, dt, gravity_model, model, nx, prop_every, tau_g, tau_a, qc, un, tau_u,
              fix_at, fixes, use_vel, lever, gate, stats, zupt, zupt_var, zupt_gate, zstats, acc, f_lp, out_nav, out_P9,
              innov, smooth, node_at, phi_acc, node_dx, node_p_prior, node_p_post, node_phi, aid_at, aid, aid_idx,
              aid_cfg, astats, out_aid, tight, raw_first, raw_count, raw, fill_at, fill, events, raw_ch, raw_fresh,
              mp_var, prior, want_prior):
    """Navigate the intervals of one chunk with the filter; row k of out_nav / out_P9 gets the
    state after interval k, row m of ``innov`` (layout.Innov) the m-th fix's update.

    xb (states.Est): the estimated sensor errors, removed from the increments before the INS.
    fix_at[k] >= 0 marks a GNSS fix (a row of ``fixes``, layout.Fix) at the end of interval k;
    zupt[k] a zero-velocity update there, refused when its NIS exceeds zupt_gate (steady
    unaccelerated flight looks like rest to the IMU; the estimate's own velocity tells).
    acc (states.Acc): running sums for F between propagations; f_lp (states.Lp): the specific
    force's slow mean in body axes (for the unmodelled errors) and its 1 s mean in navigation
    axes (for a poorly known heading).

    With ``smooth``, node_at[k] >= 0 makes the end of interval k a smoother node (smoother.py):
    node_phi[n] gets the product of the transition matrices since the previous node (phi_acc,
    kept across chunks), node_p_prior[n] and node_p_post[n] the covariance before and after the
    epoch's updates, node_dx[n] the sum of the corrections fed back there.

    aid_at[k] >= 0 marks a row of ``aid`` (layout.Aid) at the end of interval k: baro height,
    magnetic heading and true airspeed updates where its values are not NaN, each gated alone
    (states.Aiding, counters in astats); aid_idx (states.AidState) says where the aiding states
    sit in the error state, aid_cfg (states.AidCfg) holds their settings; out_aid[k] gets the
    aiding states (layout.AidOut).

    With ``tight`` a fix's epoch updates with each of its satellites instead (rows raw_first[m]
    .. + raw_count[m] of ``raw``, layout.Raw; the masked ones skipped), pseudorange and rate
    gated together, ``innov`` then one row per row of ``raw``; the clock states (AidState.CLOCK)
    carry the receiver clock.

    fill_at[k] >= 0 marks an interval filled across a gap in the IMU log: row fill_at[k] of
    ``fill`` (angle and velocity variances, body axes) enters P after it (add_fill_noise).
    ``events`` (states.Event) gets the recoveries from runs of rejected GNSS updates.

    With multipath states (AidState.MULTIPATH) raw_ch[q] is the channel of raw row q's
    satellite (-1: none), raw_fresh[q] whether it is new there, mp_var each channel's variance
    (kept across chunks): the tight update gives each satellite its channel's state, the loose
    one maps them into the fix (measurements.fix_multipath).

    With ``want_prior`` each measured satellite's rows as the epoch's prior gives them, before
    any of its updates, go to prior[q] (q its raw row; two rows, pseudorange then rate: H in
    columns 0 .. nx-1, the innovation z in nx, R in nx+1; NaN where not measured): what the
    solution separation's sub-filters update with (filter/separation.py).
    """
    work = np.zeros((WORK_N, 3, 3))
    F = np.zeros((nx, nx))
    Phi = np.zeros((nx, nx))
    GQG = np.zeros((nx, nx))
    tmp = np.zeros((3, nx, nx))
    z = np.zeros(MAX_ROWS)
    H = np.zeros((MAX_ROWS, nx))
    R = np.zeros(MAX_ROWS)
    x = np.zeros(nx)
    th = np.empty(3)
    u = np.empty(3)
    fb = np.empty(3)
    wb = np.empty(3)
    fd = np.empty(3)
    lc = np.empty(3)
    lv = np.empty(3)
    fn = np.empty(3)
    ua = np.empty(3)
    q_dv = np.zeros((3, 3))
    q_psi = np.zeros((3, 3))
    qeff = np.empty(Q_N)
    q_aid = np.zeros(nx)
    aid_noise(q_aid, aid_idx, aid_cfg, mp_var)
    cg = aid_cfg[AidCfg.CG_X:AidCfg.CG_Z + 1].copy()
    ref = aid_cfg[AidCfg.MAG_N:AidCfg.MAG_D + 1].copy()
    mag_b = np.empty(3)
    i_baro, i_wind, i_clk = aid_idx[AidState.BARO], aid_idx[AidState.WIND], aid_idx[AidState.CLOCK]
    i_mp = aid_idx[AidState.MULTIPATH]
    C = nav[Nav.C:Nav.C_END].reshape(3, 3)
    for k in range(dth.shape[0]):
        for i in range(3):
            th[i] = (dth[k, i] - xb[Est.BG + i] * dt) / (1.0 + xb[Est.SG + i])
            u[i] = (dv[k, i] - xb[Est.BA + i] * dt) / (1.0 + xb[Est.SA + i])
            acc[Acc.F + i] += u[i]
            acc[Acc.W + i] += th[i]
        acc[Acc.COUNT] += 1.0
        step(nav, th, u, dt, gravity_model, work)
        if fill_at[k] >= 0:                     # an interval filled across a gap in the IMU log
            add_fill_noise(P, C, fill[fill_at[k]])
        if i_clk >= 0:                          # the clock estimate runs on its drift
            xb[Est.CLOCK] += xb[Est.CLOCK + 1] * dt
        if acc[Acc.COUNT] >= prop_every:
            T = acc[Acc.COUNT] * dt
            for i in range(3):
                fb[i] = acc[Acc.F + i] / T
                wb[i] = acc[Acc.W + i] / T
            build_F(F, model, nav, fb, wb, tau_g, tau_a, gravity_model)
            aid_dynamics(F, aid_idx, aid_cfg)
            # errors the model has no state for (scale factor, misalignment, g-sensitivity)
            # enter as noise of correlation time tau_u: PSD 2 e^2 tau_u, with e their 1-sigma
            # size at the current rate and at the specific force's departure from its slow mean
            a = T / (T + 60.0)
            for i in range(3):
                f_lp[Lp.F_BODY_SLOW + i] += a * (fb[i] - f_lp[Lp.F_BODY_SLOW + i])
                fd[i] = fb[i] - f_lp[Lp.F_BODY_SLOW + i]
            for i in range(Q_N):
                qeff[i] = qc[i]
            for i in range(3):
                sg = 0.0
                sa = 0.0
                for j in range(3):
                    sg += un[Unmod.G_RATE, i, j] * wb[j] * wb[j] + un[Unmod.G_FORCE, i, j] * fd[j] * fd[j]
                    sa += un[Unmod.A_FORCE, i, j] * fd[j] * fd[j]
                qeff[Q.G + i] += 2.0 * tau_u * sg
                qeff[Q.A + i] += 2.0 * tau_u * sa
            # a poorly known heading: what the linear model leaves out, sized by the persistent
            # force (its 1 s mean, not the sensor noise)
            a = T / (T + HEADING_FORCE_MEAN_S)
            for i in range(3):
                fn[i] = C[i, 0] * fb[0] + C[i, 1] * fb[1] + C[i, 2] * fb[2]
                f_lp[Lp.F_NAV_FAST + i] += a * (fn[i] - f_lp[Lp.F_NAV_FAST + i])
            heading_second_order(P, f_lp[Lp.F_NAV_FAST:Lp.F_NAV_FAST + 3], C, model, HEADING_TERM_TAU_S, q_dv, q_psi)
            propagate(P, F, Phi, GQG, nav, nx, model, T, qeff, tmp, q_dv, q_psi, q_aid)
            acc[:] = 0.0
            if smooth:
                np.dot(Phi, phi_acc, tmp[0])
                phi_acc[:, :] = tmp[0]
        node = node_at[k] if smooth else -1
        if node >= 0:
            node_p_prior[node, :, :] = P
            node_dx[node, :] = 0.0
        m = fix_at[k]
        if m >= 0 and tight:
            for i in range(3):
                wb[i] = th[i] / dt
            antenna_offsets(nav, wb, lever, lc, lv)
            if i_mp >= 0:
                channels_at(P, xb, raw, raw_first[m], raw_count[m], raw_ch, raw_fresh, mp_var, i_mp, q_aid,
                            aid_cfg[AidCfg.MP_TAU])
            if want_prior:
                for q in range(raw_first[m], raw_first[m] + raw_count[m]):
                    row = raw[q]
                    prior[q, :, :] = np.nan
                    if row[Raw.MASK] != MASK_MEASURED or math.isnan(row[Raw.PSEUDORANGE]):
                        continue
                    c = raw_ch[q] if i_mp >= 0 else -1
                    satellite_range(nav, xb, row, lc, lv, VAR_PR_FLOOR, i_clk, i_mp + c if c >= 0 else -1,
                                    xb[Est.MP + c] if c >= 0 else 0.0, z, H, R, 0)
                    for r in range(2):
                        prior[q, r, :nx] = H[r, :nx]
                        prior[q, r, nx] = z[r]
                        prior[q, r, nx + 1] = R[r]
            for q in range(raw_first[m], raw_first[m] + raw_count[m]):
                row = raw[q]
                innov[q, Innov.T] = row[Raw.T]
                innov[q, Innov.NIS] = np.nan
                innov[q, Innov.DOF] = 2.0
                innov[q, Innov.USED] = 0.0
                innov[q, Innov.FORCED] = 0.0
                if row[Raw.MASK] != MASK_MEASURED or math.isnan(row[Raw.PSEUDORANGE]):
                    continue
                c = raw_ch[q] if i_mp >= 0 else -1
                n = satellite_range(nav, xb, row, lc, lv, VAR_PR_FLOOR, i_clk, i_mp + c if c >= 0 else -1,
                                    xb[Est.MP + c] if c >= 0 else 0.0, z, H, R, 0)
                nis, used, forced, factor = update(P, z, H, R, n, nx, aid_cfg[AidCfg.GATE_SAT], stats, x)
                innov[q, Innov.NIS] = nis
                if forced:
                    _event(events, stats, row[Raw.T], INFLATION, nis, factor)
                if used:
                    innov[q, Innov.USED] = 1.0
                    innov[q, Innov.FORCED] = 1.0 if forced else 0.0
                    feedback_all(nav, xb, x, model, aid_idx)
                    antenna_offsets(nav, wb, lever, lc, lv)
                    if node >= 0:
                        node_dx[node, :] += x
        elif m >= 0:
            fix = fixes[m]
            innov[m, Innov.T] = fix[Fix.T]
            innov[m, Innov.NIS] = np.nan
            innov[m, Innov.DOF] = 6.0 if use_vel else 3.0
            innov[m, Innov.USED] = 0.0
            innov[m, Innov.FORCED] = 0.0
            if fix[Fix.VALID] > 0.5:
                for i in range(3):
                    wb[i] = th[i] / dt
                antenna_offsets(nav, wb, lever, lc, lv)
                n = gnss_position(nav, fix, lc, z, H, R, 0)
                if i_mp >= 0:           # the fix's multipath, through the receiver's solution
                    channels_at(P, xb, raw, raw_first[m], raw_count[m], raw_ch, raw_fresh, mp_var, i_mp, q_aid,
                                aid_cfg[AidCfg.MP_TAU])
                    fix_multipath(nav, xb, raw, raw_first[m], raw_count[m], raw_ch, i_mp, z, H, R, 0)
                if use_vel:
                    n = gnss_velocity(nav, fix, lv, z, H, R, n)
                if stats[Stat.INFLATED] > 0.0 and stats[Stat.IN_A_ROW] >= stats[Stat.MAX_IN_A_ROW]:
                    # rejected again after an inflation: the INS is lost; start again from this fix
                    reset_from_fix(P, z, R, n, x)
                    stats[Stat.RESETS] += 1.0
                    stats[Stat.INFLATED] = 0.0
                    stats[Stat.IN_A_ROW] = 0.0
                    _event(events, stats, fix[Fix.T], RESET, np.nan, 1.0)
                    nis, used, mark = np.nan, True, RESET
                else:
                    nis, used, forced, factor = update(P, z, H, R, n, nx, gate, stats, x)
                    mark = INFLATION if forced else 0.0
                    if forced:
                        _event(events, stats, fix[Fix.T], INFLATION, nis, factor)
                innov[m, Innov.NIS] = nis
                if used:
                    innov[m, Innov.USED] = 1.0
                    innov[m, Innov.FORCED] = mark
                    feedback_all(nav, xb, x, model, aid_idx)
                    if node >= 0:
                        node_dx[node, :] += x
        if zupt[k]:
            # zero-velocity update: the vehicle is at rest, so the IMU's velocity is zero; gated, never forced
            n = zero_velocity(nav, zupt_var, z, H, R, 0)
            nis, used, forced, factor = update(P, z, H, R, n, nx, zupt_gate, zstats, x)
            if used:
                feedback_all(nav, xb, x, model, aid_idx)
                if node >= 0:
                    node_dx[node, :] += x
        a = aid_at[k]
        if a >= 0:
            for i in range(3):
                wb[i] = th[i] / dt
            antenna_offsets(nav, wb, cg, lc, lv)
            gate_a = aid_cfg[AidCfg.GATE]
            for kind in range(Aiding.N):
                if kind == Aiding.BARO and not math.isnan(aid[a, Aid.BARO_ALT]):
                    n = baro_height(nav, xb, aid[a, Aid.BARO_ALT], lc, aid_cfg[AidCfg.VAR_BARO], i_baro, z, H, R, 0)
                elif kind == Aiding.MAG and not math.isnan(aid[a, Aid.MAG_X]):
                    for i in range(3):
                        mag_b[i] = aid[a, Aid.MAG_X + i]
                    n = mag_heading(nav, mag_b, ref, aid_cfg[AidCfg.VAR_HEADING], z, H, R, 0)
                elif kind == Aiding.TAS and aid[a, Aid.TAS] > aid_cfg[AidCfg.TAS_MIN]:
                    if math.isnan(aid[a, Aid.ALPHA]) or math.isnan(aid[a, Aid.BETA]):
                        n = true_airspeed(nav, xb, P, aid[a, Aid.TAS], lv, aid_cfg[AidCfg.VAR_TAS], i_wind, ua, z, H, R, 0)
                    else:
                        n = air_velocity(nav, xb, aid[a, Aid.TAS], aid[a, Aid.ALPHA], aid[a, Aid.BETA], lv,
                                         aid_cfg[AidCfg.VAR_TAS], aid_cfg[AidCfg.VAR_ALPHA], aid_cfg[AidCfg.VAR_BETA],
                                         i_wind, ua, z, H, R, 0)
                else:
                    continue
                nis, used, forced, factor = update(P, z, H, R, n, nx, aid_cfg[AidCfg.GATE_AIR] if n == 3 else gate_a,
                                                   astats[kind], x)
                if used:
                    feedback_all(nav, xb, x, model, aid_idx)
                    if node >= 0:
                        node_dx[node, :] += x
        if node >= 0:
            node_p_post[node, :, :] = P
            node_phi[node, :, :] = phi_acc
            phi_acc[:, :] = 0.0
            for i in range(nx):
                phi_acc[i, i] = 1.0
        write_nav_row(nav, out_nav, k)
        out_P9[k, :, :] = P[NAV_BLOCK, NAV_BLOCK]
        write_aid_row(xb, P, aid_idx, out_aid, k)


@njit(cache=True)
def bench_propagation(nav, model, nx, qc, n):
    """n covariance propagations (F and P) at one state: the processing load of a model."""
    F = np.zeros((nx, nx))
    Phi = np.zeros((nx, nx))
    GQG = np.zeros((nx, nx))
    tmp = np.zeros((3, nx, nx))
    P = np.eye(nx) * 1e-4
    fb = np.array([0.1, 0.2, -9.8])
    wb = np.array([0.01, -0.02, 0.03])
    qeff = qc.copy()
    q_dv = np.zeros((3, 3))
    q_psi = np.zeros((3, 3))
    q_aid = np.zeros(nx)
    for _ in range(n):
        build_F(F, model, nav, fb, wb, 1e12, 1e12, 0)
        heading_second_order(P, fb, nav[Nav.C:Nav.C_END].reshape(3, 3), model, HEADING_TERM_TAU_S, q_dv, q_psi)
        propagate(P, F, Phi, GQG, nav, nx, model, 0.01, qeff, tmp, q_dv, q_psi, q_aid)
    return P[0, 0]
