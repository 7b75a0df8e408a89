"""Measurement models as peers: each fills rows n .. n+m-1 of one stacked (z, H, R) and returns
n + m, so that a new aiding sensor is one more function (Groves ch. 14).

z is the innovation, predicted minus measured, in the error-state convention of states.py (dr,
dv in NED, psi); H maps the error state to it; R holds the measurement variances.
"""
import math

from numba import njit

from harness.filter.states import Err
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
