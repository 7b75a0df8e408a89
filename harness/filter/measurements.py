"""Measurement models as peers: each fills rows n .. n+m-1 of one stacked (z, H, R) and returns
n + m, so that a new aiding sensor is one more function (Groves ch. 14, 16): GNSS position and
velocity, zero velocity, baro height, magnetic heading, true airspeed.

z is the innovation, predicted minus measured, in the error-state convention of states.py (dr,
dv in NED, psi); H maps the error state to it; R holds the measurement variances.
"""
import math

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
def true_airspeed(nav, xb, tas, lv, var, i_wind, z, H, R, n):
    """True airspeed at the CG (``lv``: its velocity relative to the IMU, NED): predicted
    |v + lv - w|, w the wind estimate (north, east; none without wind states, ``i_wind`` < 0).
    With u the air-relative velocity, dz = u / |u| . (dv + dw_NE), dw the wind states."""
    _clear(H, R, n, 1)
    wn = xb[Est.WIND] if i_wind >= 0 else 0.0
    we = xb[Est.WIND + 1] if i_wind >= 0 else 0.0
    un = nav[Nav.VN] + lv[0] - wn
    ue = nav[Nav.VE] + lv[1] - we
    ud = nav[Nav.VD] + lv[2]
    s = math.sqrt(un * un + ue * ue + ud * ud)
    z[n] = s - tas
    H[n, Err.DV] = un / s
    H[n, Err.DV + 1] = ue / s
    H[n, Err.DV + 2] = ud / s
    if i_wind >= 0:
        H[n, i_wind] = un / s
        H[n, i_wind + 1] = ue / s
    R[n] = var
    return n + 1


E2 = 1.0 - (EARTH_B / EARTH_A) ** 2


@njit(cache=True)
def satellite_range(nav, xb, raw, lc, lv, var_floor, i_clk, z, H, R, n):
    """One satellite's pseudorange and rate (a layout.Raw row: its broadcast position and
    velocity in the ECEF frame of reception, the receiver's corrections) at the antenna
    (``lc``, ``lv``: its offsets from the IMU, NED): predicted |r_sat - r_ant| + b and
    (v_sat - v_ant) . u + d, b and d the clock estimate. With u the line of sight (NED) and the
    antenna's error dr + lc x psi, H is -u on dr, -(u x lc) on psi, -u on dv, -1 on the clock
    states (truth minus estimate)."""
    _clear(H, R, n, 2)
    lat, lon, h = nav[Nav.LAT], nav[Nav.LON], nav[Nav.H]
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    rn = EARTH_A / math.sqrt(1.0 - E2 * sl * sl)
    # C_e_n rows: north, east, down in ECEF
    nE = (-sl * co, -sl * so, cl)
    eE = (-so, co, 0.0)
    dE = (-cl * co, -cl * so, -sl)
    r0 = (rn + h) * cl * co + nE[0] * lc[0] + eE[0] * lc[1] + dE[0] * lc[2]
    r1 = (rn + h) * cl * so + nE[1] * lc[0] + eE[1] * lc[1] + dE[1] * lc[2]
    r2 = (rn * (1.0 - E2) + h) * sl + nE[2] * lc[0] + eE[2] * lc[1] + dE[2] * lc[2]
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
    z[n] = rho + xb[Est.CLOCK] - (raw[Raw.PSEUDORANGE] - raw[Raw.CORRECTION])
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
    R[n + 1] = max(raw[Raw.VAR_PRR], var_floor * 1e-2)
    return n + 2
