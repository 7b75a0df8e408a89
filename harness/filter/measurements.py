"""Measurement models as peers: each fills rows n .. n+m-1 of one stacked (z, H, R) and returns
n + m, so that a new aiding sensor is one more function (Groves ch. 14, 16): GNSS position and
velocity, zero velocity, baro height, magnetic heading, true airspeed.

z is the innovation, predicted minus measured, in the error-state convention of states.py (dr,
dv in NED, psi); H maps the error state to it; R holds the measurement variances.
"""
import math

import numpy as np
from numba import njit

from harness.filter.states import Err, Est
from harness.ins.earth import A as EARTH_A, B as EARTH_B, OMEGA_IE, radii
from harness.ins.mechanization import Nav
from harness.layout import Fix, Raw


@njit(cache=True)
def skew_into(M, r, c, x, y, z, s):
    """Add s [v x] (v = x, y, z) into the 3x3 block of M at row r, column c."""
    M[r, c + 1] += -s * z
    M[r, c + 2] += s * y
    M[r + 1, c] += s * z
    M[r + 1, c + 2] += -s * x
    M[r + 2, c] += -s * y
    M[r + 2, c + 1] += s * x


@njit(cache=True)
def antenna_offsets(nav, w_ib, lever, lc, lv):
    """The antenna's offsets from the IMU in NED: lc = C l and lv = C (w_nb x l), with
    w_nb = w_ib - C^T w_in (``lever``: antenna from the IMU, body axes, m; ``w_ib``: the body
    rate, rad/s)."""
    lat, h = nav[Nav.LAT], nav[Nav.H]
    r_n, r_e = radii(lat)
    C = nav[Nav.C:Nav.C_END].reshape(3, 3)
    wn = OMEGA_IE * math.cos(lat) + nav[Nav.VE] / (r_e + h)
    we = -nav[Nav.VN] / (r_n + h)
    wd = -OMEGA_IE * math.sin(lat) - nav[Nav.VE] * math.tan(lat) / (r_e + h)
    w0 = w_ib[0] - (C[0, 0] * wn + C[1, 0] * we + C[2, 0] * wd)
    w1 = w_ib[1] - (C[0, 1] * wn + C[1, 1] * we + C[2, 1] * wd)
    w2 = w_ib[2] - (C[0, 2] * wn + C[1, 2] * we + C[2, 2] * wd)
    c0 = w1 * lever[2] - w2 * lever[1]
    c1 = w2 * lever[0] - w0 * lever[2]
    c2 = w0 * lever[1] - w1 * lever[0]
    for i in range(3):
        lc[i] = C[i, 0] * lever[0] + C[i, 1] * lever[1] + C[i, 2] * lever[2]
        lv[i] = C[i, 0] * c0 + C[i, 1] * c1 + C[i, 2] * c2


# a fix given with zero noise (an ideal receiver) is believed to a millimetre, never exactly:
# R = 0 with a small P makes the innovation covariance singular
R_MIN_POS_M2, R_MIN_VEL_M2PS2 = 1e-3 ** 2, 1e-4 ** 2


@njit(cache=True)
def _clear(H, R, n, m):
    for r in range(n, n + m):
        H[r, :] = 0.0
        R[r] = 0.0


@njit(cache=True)
def gnss_position(nav, fix, lc, z, H, R, n):
    """GNSS position at the antenna (layout.Fix row): predicted p + C l, error dr + (C l) x psi
    (Groves eq. 14.113-14.116, bias term dropped)."""
    lat, lon, h = nav[Nav.LAT], nav[Nav.LON], nav[Nav.H]
    r_n, r_e = radii(lat)
    _clear(H, R, n, 3)
    z[n] = (lat - fix[Fix.LAT]) * (r_n + h) + lc[0]
    z[n + 1] = ((lon - fix[Fix.LON] + math.pi) % (2 * math.pi) - math.pi) * (r_e + h) * math.cos(lat) + lc[1]
    z[n + 2] = -(h - fix[Fix.H]) + lc[2]
    for i in range(3):
        H[n + i, Err.DR + i] = 1.0
        R[n + i] = max(fix[Fix.R_PN + i], R_MIN_POS_M2)
    skew_into(H, n, Err.PSI, lc[0], lc[1], lc[2], 1.0)
    return n + 3


@njit(cache=True)
def gnss_velocity(nav, fix, lv, z, H, R, n):
    """GNSS velocity at the antenna: predicted v + C (w_nb x l), error dv + (C (w_nb x l)) x psi."""
    _clear(H, R, n, 3)
    for i in range(3):
        z[n + i] = nav[Nav.VN + i] + lv[i] - fix[Fix.VN + i]
        H[n + i, Err.DV + i] = 1.0
        R[n + i] = max(fix[Fix.R_VN + i], R_MIN_VEL_M2PS2)
    skew_into(H, n, Err.PSI, lv[0], lv[1], lv[2], 1.0)
    return n + 3


@njit(cache=True)
def zero_velocity(nav, var, z, H, R, n):
    """Zero-velocity update: at rest the IMU's velocity is zero, with variance ``var`` per axis."""
    _clear(H, R, n, 3)
    for i in range(3):
        z[n + i] = nav[Nav.VN + i]
        H[n + i, Err.DV + i] = 1.0
        R[n + i] = var
    return n + 3


@njit(cache=True)
def baro_height(nav, xb, h_baro, lc, var, i_baro, z, H, R, n):
    """Baro pressure altitude at the CG (``lc``: the CG from the IMU, NED): predicted
    h - lc_D (+ the bias estimate b with a bias state ``i_baro`` >= 0). The height error is
    -dr_D and b_est - b_true is minus the bias state, so H is -1 on both."""
    _clear(H, R, n, 1)
    b = xb[Est.BARO] if i_baro >= 0 else 0.0
    z[n] = nav[Nav.H] - lc[2] + b - h_baro
    H[n, Err.DR + 2] = -1.0
    if i_baro >= 0:
        H[n, i_baro] = -1.0
    R[n] = var
    return n + 1


@njit(cache=True)
def mag_heading(nav, mag_b, ref, var, z, H, R, n):
    """Magnetic heading: the measured field (body axes) resolved with the estimated attitude,
    its horizontal direction against the model's declination (``ref``: the model's field, NED).
    With C_est = (I - [psi x]) C_true the resolved field is m + m x psi, so the direction's
    error is (m_N m_D psi_N + m_E m_D psi_E) / m_H^2 - psi_D: a tilt error moves it by the dip."""
    _clear(H, R, n, 1)
    C = nav[Nav.C:Nav.C_END].reshape(3, 3)
    mn = C[0, 0] * mag_b[0] + C[0, 1] * mag_b[1] + C[0, 2] * mag_b[2]
    me = C[1, 0] * mag_b[0] + C[1, 1] * mag_b[1] + C[1, 2] * mag_b[2]
    d = ref[0] * ref[0] + ref[1] * ref[1]
    z[n] = (math.atan2(me, mn) - math.atan2(ref[1], ref[0]) + math.pi) % (2 * math.pi) - math.pi
    H[n, Err.PSI] = ref[0] * ref[2] / d
    H[n, Err.PSI + 1] = ref[1] * ref[2] / d
    H[n, Err.PSI + 2] = -1.0
    R[n] = var
    return n + 1


@njit(cache=True)
def _air_relative(nav, xb, lv, i_wind, u):
    """The estimate's air-relative velocity at the CG (NED, into u): v + lv - w, w the wind
    estimate (north, east; none without wind states, ``i_wind`` < 0); returns its norm."""
    wn = xb[Est.WIND] if i_wind >= 0 else 0.0
    we = xb[Est.WIND + 1] if i_wind >= 0 else 0.0
    u[0] = nav[Nav.VN] + lv[0] - wn
    u[1] = nav[Nav.VE] + lv[1] - we
    u[2] = nav[Nav.VD] + lv[2]
    return math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])


@njit(cache=True)
def true_airspeed(nav, xb, P, tas, lv, var, i_wind, u, z, H, R, n):
    """True airspeed alone (a pitot without vanes) at the CG (``lv``: its velocity relative to
    the IMU, NED): predicted |u|, u = v + lv - w the air-relative velocity. With d = dv + dw_NE
    (dw the wind states), |u + d| = |u| + e.d + |d_perp|^2 / (2 |u|) + ..., e = u / |u|: H is e
    on dv and on the wind. The quadratic term is what a magnitude cannot linearize away when the
    velocity across the air is poorly known (a GNSS outage: 4 m/s of it made 0.2 m/s, half the
    pitot's noise, always of one sign, which the filter took for information about the
    cross-track velocity and drifted 100 m on): its mean (tr P_perp / (2 |u|)) goes into the
    prediction, its variance (tr P_perp^2 / (2 |u|^2)) into R."""
    _clear(H, R, n, 1)
    s = _air_relative(nav, xb, lv, i_wind, u)
    e0, e1, e2 = u[0] / s, u[1] / s, u[2] / s
    H[n, Err.DV] = e0
    H[n, Err.DV + 1] = e1
    H[n, Err.DV + 2] = e2
    if i_wind >= 0:
        H[n, i_wind] = e0
        H[n, i_wind + 1] = e1
    # P_d: the covariance of d (NED), then its part across e
    Pd = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            ia, ib = Err.DV + a, Err.DV + b
            v = P[ia, ib]
            if i_wind >= 0:
                if a < 2:
                    v += P[i_wind + a, ib]
                if b < 2:
                    v += P[ia, i_wind + b]
                if a < 2 and b < 2:
                    v += P[i_wind + a, i_wind + b]
            Pd[a, b] = v
    Q = np.empty((3, 3))             # (I - e e^T) P_d (I - e e^T)
    e = (e0, e1, e2)
    Pe = np.empty(3)
    for a in range(3):
        Pe[a] = Pd[a, 0] * e0 + Pd[a, 1] * e1 + Pd[a, 2] * e2
    ePe = Pe[0] * e0 + Pe[1] * e1 + Pe[2] * e2
    for a in range(3):
        for b in range(3):
            Q[a, b] = Pd[a, b] - e[a] * Pe[b] - Pe[a] * e[b] + e[a] * e[b] * ePe
    tr = Q[0, 0] + Q[1, 1] + Q[2, 2]
    tr2 = 0.0
    for a in range(3):
        for b in range(3):
            tr2 += Q[a, b] * Q[b, a]
    z[n] = s + 0.5 * tr / s - tas
    R[n] = var + 0.5 * tr2 / (s * s)
    return n + 1


@njit(cache=True)
def air_velocity(nav, xb, tas, alpha, beta, lv, var_tas, var_alpha, var_beta, i_wind, u, z, H, R, n):
    """The air-relative velocity vector from true airspeed V, angle of attack and sideslip:
    V (cos a cos b, sin b, sin a cos b) in body axes, against C^T u, u = v + lv - w (NED) the
    estimate's. With C_est^T = C^T (I + [psi x]) and d = dv + dw_NE, C_est^T u_est - measured
    = C^T d - C^T [u x] psi + noise. The three rows are taken along the measurement's own
    orthogonal axes (the spherical unit vectors of V, a and b), where its noise is independent:
    variances var_tas, (V cos b)^2 var_alpha, V^2 var_beta. Unlike the magnitude, this observes
    the velocity across the air (through the heading), so an outage's cross-track drift is held
    by the wind's uncertainty, not by the attitude's."""
    _clear(H, R, n, 3)
    _air_relative(nav, xb, lv, i_wind, u)
    C = nav[Nav.C:Nav.C_END].reshape(3, 3)
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    # the measurement's axes (body): along the air velocity, the alpha and the beta directions
    ax = ((ca * cb, sb, sa * cb), (-sa, 0.0, ca), (-ca * sb, cb, -sa * sb))
    var = (var_tas, (tas * cb) ** 2 * var_alpha, tas * tas * var_beta)
    for r in range(3):
        a0, a1, a2 = ax[r]
        # m = C a: the axis in NED; the row is m . d - m . (u x psi), m . (u x psi) = (m x u) . psi
        m0 = C[0, 0] * a0 + C[0, 1] * a1 + C[0, 2] * a2
        m1 = C[1, 0] * a0 + C[1, 1] * a1 + C[1, 2] * a2
        m2 = C[2, 0] * a0 + C[2, 1] * a1 + C[2, 2] * a2
        # predicted along m minus measured along a: V (a . a_V) is V on the first axis, 0 on the others
        z[n + r] = m0 * u[0] + m1 * u[1] + m2 * u[2] - (tas if r == 0 else 0.0)
        H[n + r, Err.DV] = m0
        H[n + r, Err.DV + 1] = m1
        H[n + r, Err.DV + 2] = m2
        if i_wind >= 0:
            H[n + r, i_wind] = m0
            H[n + r, i_wind + 1] = m1
        H[n + r, Err.PSI] = -(m1 * u[2] - m2 * u[1])
        H[n + r, Err.PSI + 1] = -(m2 * u[0] - m0 * u[2])
        H[n + r, Err.PSI + 2] = -(m0 * u[1] - m1 * u[0])
        R[n + r] = var[r]
    return n + 3


E2 = 1.0 - (EARTH_B / EARTH_A) ** 2
LS_CLOCK, LS_N = 3, 4     # the receiver's least squares: position (3), then the clock


@njit(cache=True)
def ned_frame(nav, off_n, off_e, off_d):
    """The estimate's north, east and down axes in ECEF (C_e_n's rows) and, in ECEF, the point
    (off_n, off_e, off_d) metres from it in NED (the antenna, or the IMU itself with zeros)."""
    lat, lon, h = nav[Nav.LAT], nav[Nav.LON], nav[Nav.H]
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    rn = EARTH_A / math.sqrt(1.0 - E2 * sl * sl)
    nE = (-sl * co, -sl * so, cl)
    eE = (-so, co, 0.0)
    dE = (-cl * co, -cl * so, -sl)
    r0 = (rn + h) * cl * co + nE[0] * off_n + eE[0] * off_e + dE[0] * off_d
    r1 = (rn + h) * cl * so + nE[1] * off_n + eE[1] * off_e + dE[1] * off_d
    r2 = (rn * (1.0 - E2) + h) * sl + nE[2] * off_n + eE[2] * off_e + dE[2] * off_d
    return nE, eE, dE, r0, r1, r2


@njit(cache=True)
def satellite_range(nav, xb, raw, lc, lv, var_floor, i_clk, i_mp, mp, z, H, R, n):
    """One satellite's pseudorange and rate (a layout.Raw row: its broadcast position and
    velocity in the ECEF frame of reception, the receiver's corrections) at the antenna
    (``lc``, ``lv``: its offsets from the IMU, NED): predicted |r_sat - r_ant| + b and
    (v_sat - v_ant) . u + d, b and d the clock estimate. With u the line of sight (NED) and the
    antenna's error dr + lc x psi, H is -u on dr, -(u x lc) on psi, -u on dv, -1 on the clock
    states (truth minus estimate). With a multipath state (``i_mp`` >= 0, its estimate ``mp``),
    the prediction holds it too, H is -1 on it and R keeps only the white part of VAR_PR."""
    _clear(H, R, n, 2)
    nE, eE, dE, r0, r1, r2 = ned_frame(nav, lc[0], lc[1], lc[2])
    d0, d1, d2 = raw[Raw.SAT_X] - r0, raw[Raw.SAT_Y] - r1, raw[Raw.SAT_Z] - r2
    rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
    un = nE[0] * u0 + nE[1] * u1 + nE[2] * u2
    ue = eE[0] * u0 + eE[1] * u1 + eE[2] * u2
    ud = dE[0] * u0 + dE[1] * u1 + dE[2] * u2
    vn, ve, vd = nav[Nav.VN] + lv[0], nav[Nav.VE] + lv[1], nav[Nav.VD] + lv[2]
    v0 = nE[0] * vn + eE[0] * ve + dE[0] * vd
    v1 = nE[1] * vn + eE[1] * ve + dE[1] * vd
    v2 = nE[2] * vn + eE[2] * ve + dE[2] * vd
    rate = (raw[Raw.SAT_VX] - v0) * u0 + (raw[Raw.SAT_VY] - v1) * u1 + (raw[Raw.SAT_VZ] - v2) * u2
    z[n] = rho + xb[Est.CLOCK] + mp - (raw[Raw.PSEUDORANGE] - raw[Raw.CORRECTION])
    z[n + 1] = rate + xb[Est.CLOCK + 1] - raw[Raw.PSEUDORANGE_RATE]
    H[n, Err.DR] = -un
    H[n, Err.DR + 1] = -ue
    H[n, Err.DR + 2] = -ud
    # -(u x lc) . psi
    H[n, Err.PSI] = -(ue * lc[2] - ud * lc[1])
    H[n, Err.PSI + 1] = -(ud * lc[0] - un * lc[2])
    H[n, Err.PSI + 2] = -(un * lc[1] - ue * lc[0])
    H[n + 1, Err.DV] = -un
    H[n + 1, Err.DV + 1] = -ue
    H[n + 1, Err.DV + 2] = -ud
    H[n, i_clk] = -1.0
    H[n + 1, i_clk + 1] = -1.0
    R[n] = max(raw[Raw.VAR_PR], var_floor)
    if i_mp >= 0:
        H[n, i_mp] = -1.0
        R[n] = max(raw[Raw.VAR_PR] - raw[Raw.VAR_MP], var_floor)
    R[n + 1] = max(raw[Raw.VAR_PRR], var_floor * 1e-2)
    return n + 2


@njit(cache=True)
def fix_multipath(nav, xb, raw, first, count, ch, i_mp, z, H, R, n0):
    """The loose fix's position rows (n0 .. n0 + 2, gnss_position's) with the multipath of the
    satellites it was solved from: the receiver's weighted least squares maps each satellite's
    range error e into its position as L e, L = (G^T W G)^-1 G^T W (G: -u and 1 per satellite,
    W: 1 / VAR_PR, from the fix's raw rows); so the prediction adds L m_est, H is -L on the
    channels' states and R keeps only the white part, the diagonal of C L (W^-1 - diag VAR_MP)
    L^T C^T less than the fix's."""
    nE, eE, dE, r0, r1, r2 = ned_frame(nav, 0.0, 0.0, 0.0)
    m = 0
    G = np.zeros((count, LS_N))           # per satellite: -u (NED) and 1 for the clock
    w = np.zeros(count)
    rows = np.zeros(count, np.int64)
    for q in range(first, first + count):
        row = raw[q]
        if row[Raw.MASK] != 0.0 or math.isnan(row[Raw.PSEUDORANGE]):
            continue
        d0, d1, d2 = row[Raw.SAT_X] - r0, row[Raw.SAT_Y] - r1, row[Raw.SAT_Z] - r2
        rho = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        # the line of sight in NED, so that L maps straight into NED
        u0, u1, u2 = d0 / rho, d1 / rho, d2 / rho
        G[m, 0] = -(nE[0] * u0 + nE[1] * u1 + nE[2] * u2)
        G[m, 1] = -(eE[0] * u0 + eE[1] * u1 + eE[2] * u2)
        G[m, 2] = -(dE[0] * u0 + dE[1] * u1 + dE[2] * u2)
        G[m, LS_CLOCK] = 1.0
        w[m] = 1.0 / raw[q, Raw.VAR_PR]
        rows[m] = q
        m += 1
    if m < LS_N:
        return
    A = np.zeros((LS_N, LS_N))
    for i in range(LS_N):
        for j in range(LS_N):
            s = 0.0
            for k in range(m):
                s += G[k, i] * w[k] * G[k, j]
            A[i, j] = s
    Ai = np.linalg.inv(A)
    for k in range(m):
        q = rows[k]
        c = ch[q]
        var_mp = raw[q, Raw.VAR_MP]
        if c < 0:                  # no channel free: its multipath stays in R, as noise
            continue
        for i in range(3):
            L = 0.0                # L[i, k] = (A^-1 G^T W)[i, k]
            for j in range(LS_N):
                L += Ai[i, j] * G[k, j] * w[k]
            z[n0 + i] += L * xb[Est.MP + c]
            H[n0 + i, i_mp + c] = -L
            R[n0 + i] -= L * L * var_mp
    for i in range(3):
        R[n0 + i] = max(R[n0 + i], R_MIN_POS_M2)
