"""Measurement models as peers: each fills rows n .. n+m-1 of one stacked (z, H, R) and returns
n + m, so that a new aiding sensor is one more function (Groves ch. 14, 16): GNSS position and
velocity, zero velocity, baro height, magnetic heading, true airspeed.

z is the innovation, predicted minus measured, in the error-state convention of states.py (dr,
dv in NED, psi); H maps the error state to it; R holds the measurement variances.
"""
import math

from numba import njit

from harness.filter.states import Err, Est
from harness.ins.earth import OMEGA_IE, radii
from harness.ins.mechanization import Nav
from harness.layout import Fix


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
