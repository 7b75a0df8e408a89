"""Strapdown INS mechanisation in the local NED frame (WGS-84), as numba kernels.

The navigation state is one flat float64 array (layout ``Nav`` below) updated in place, so the
per-IMU-step hot path allocates nothing.

Algorithm (Groves 2nd ed. sec. 5.4-5.5; Savage, Strapdown Analytics, ch. 7):
- coning: alpha = dtheta + dtheta_prev x dtheta / 12; sculling:
  dv' = dv + dtheta x dv / 2 + (dtheta_prev x dv + dv_prev x dtheta) / 12;
- attitude: C_b_n+ = exp(-[omega_in_n dt]x) C_b_n exp([alpha]x), both rotations exact (Rodrigues);
- velocity: v+ = v + (I - [omega_in_n dt/2]x) C_b_n dv' + (g_n - (2 omega_ie_n + omega_en_n) x v) dt,
  gravity, Coriolis and transport rate evaluated at the interval midpoint by one corrector pass;
- position: trapezoidal in latitude, longitude and height.
"""
from enum import IntEnum

import math

import numpy as np
from numba import njit

from harness.ins.earth import gravity_n, radii, transport_rates
from harness.layout import Nav9


class Nav(IntEnum):
    """Index layout of the flat navigation state array."""
    LAT = 0
    LON = 1
    H = 2
    VN = 3
    VE = 4
    VD = 5
    C = 6              # C_b_n, row-major, C .. C_END - 1
    C_END = 15
    TH_PREV = 15       # the previous interval's dtheta (coning) ...
    DV_PREV = 18       # ... and dv (sculling)
    HAS_PREV = 21      # 1 once a previous interval exists
    N = 22


NAV_V = slice(Nav.VN, Nav.VD + 1)
NAV_C = slice(Nav.C, Nav.C_END)


class Work(IntEnum):
    """The (Work.N, 3, 3) work buffer of ``step``."""
    ROT_B = 0          # exp([alpha x]): the body's rotation over the interval
    ROT_N = 1          # exp(-[omega_in dt x]): the navigation frame's
    PROD = 2           # C exp([alpha x])
    N = 3


WORK_N = int(Work.N)          # numba allocates with plain ints


def new_work():
    return np.zeros((Work.N, 3, 3))


def new_nav(lat, lon, h, v_n, C_b_n):
    """A navigation state array from geodetic position (rad, m), NED velocity and C_b_n."""
    nav = np.zeros(Nav.N)
    nav[Nav.LAT], nav[Nav.LON], nav[Nav.H] = lat, lon, h
    nav[NAV_V] = v_n
    nav[NAV_C] = np.asarray(C_b_n, float).reshape(9)
    return nav


def dcm_from_euler(roll, pitch, yaw):
    """C_b_n of 3-2-1 Euler angles (rad), for scalars or arrays of any one shape: (..., 3, 3).
    The same matrix as scipy's ``Rotation.from_euler("ZYX", [yaw, pitch, roll])``, without
    importing scipy.spatial at every run's start (about 0.3 s)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy], -1),
                     np.stack([cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy], -1),
                     np.stack([-sp, sr * cp, cr * cp], -1)], -2)


@njit(cache=True)
def dcm_from_euler_into(roll, pitch, yaw, C):
    """C_b_n of 3-2-1 Euler angles into the (3, 3) array C (dcm_from_euler in a kernel)."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    C[0, 0], C[0, 1], C[0, 2] = cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy
    C[1, 0], C[1, 1], C[1, 2] = cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy
    C[2, 0], C[2, 1], C[2, 2] = -sp, sr * cp, cr * cp


def attitude(nav):
    """C_b_n of a navigation state, (3, 3) view."""
    return nav[NAV_C].reshape(3, 3)


@njit(cache=True)
def rodrigues(ax, ay, az, R):
    """exp([a]x) for rotation vector a, written into the (3, 3) array R."""
    th2 = ax * ax + ay * ay + az * az
    if th2 < 1e-12:
        s = 1.0 - th2 / 6.0
        c = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s = math.sin(th) / th
        c = (1.0 - math.cos(th)) / th2
    R[0, 0] = 1.0 - c * (ay * ay + az * az)
    R[0, 1] = -s * az + c * ax * ay
    R[0, 2] = s * ay + c * ax * az
    R[1, 0] = s * az + c * ax * ay
    R[1, 1] = 1.0 - c * (ax * ax + az * az)
    R[1, 2] = -s * ax + c * ay * az
    R[2, 0] = -s * ay + c * ax * az
    R[2, 1] = s * ax + c * ay * az
    R[2, 2] = 1.0 - c * (ax * ax + ay * ay)


@njit(cache=True)
def step(nav, dtheta, dv, dt, gravity_model, work):
    """Advance ``nav`` in place over one IMU interval.

    Parameters
    ----------
    nav : (Nav.N,) float64, the state, updated in place.
    dtheta : (3,) integrated body rate w.r.t. inertial space over the interval, body axes, rad.
    dv : (3,) integrated specific force over the interval, body axes, m/s.
    dt : interval, s.
    gravity_model : earth.GRAVITY_J2 or earth.GRAVITY_SOMIGLIANA.
    work : (Work.N, 3, 3) float64 work buffer (``new_work()``).
    """
    tpx, tpy, tpz = nav[Nav.TH_PREV], nav[Nav.TH_PREV + 1], nav[Nav.TH_PREV + 2]
    vpx, vpy, vpz = nav[Nav.DV_PREV], nav[Nav.DV_PREV + 1], nav[Nav.DV_PREV + 2]
    if nav[Nav.HAS_PREV] == 0.0:
        tpx = tpy = tpz = vpx = vpy = vpz = 0.0
    tx, ty, tz = dtheta[0], dtheta[1], dtheta[2]
    ux, uy, uz = dv[0], dv[1], dv[2]
    # coning and sculling (previous-interval forms)
    ax = tx + (tpy * tz - tpz * ty) / 12.0
    ay = ty + (tpz * tx - tpx * tz) / 12.0
    az = tz + (tpx * ty - tpy * tx) / 12.0
    sx = ux + 0.5 * (ty * uz - tz * uy) + ((tpy * uz - tpz * uy) + (vpy * tz - vpz * ty)) / 12.0
    sy = uy + 0.5 * (tz * ux - tx * uz) + ((tpz * ux - tpx * uz) + (vpz * tx - vpx * tz)) / 12.0
    sz = uz + 0.5 * (tx * uy - ty * ux) + ((tpx * uy - tpy * ux) + (vpx * ty - vpy * tx)) / 12.0
    nav[Nav.TH_PREV], nav[Nav.TH_PREV + 1], nav[Nav.TH_PREV + 2] = tx, ty, tz
    nav[Nav.DV_PREV], nav[Nav.DV_PREV + 1], nav[Nav.DV_PREV + 2] = ux, uy, uz
    nav[Nav.HAS_PREV] = 1.0

    lat, lon, h = nav[Nav.LAT], nav[Nav.LON], nav[Nav.H]
    vn, ve, vd = nav[Nav.VN], nav[Nav.VE], nav[Nav.VD]
    C = nav[Nav.C:Nav.C_END].reshape(3, 3)
    # specific-force velocity increment in NED at the start attitude
    fn = C[0, 0] * sx + C[0, 1] * sy + C[0, 2] * sz
    fe = C[1, 0] * sx + C[1, 1] * sy + C[1, 2] * sz
    fd = C[2, 0] * sx + C[2, 1] * sy + C[2, 2] * sz

    # predictor: midpoint from start values, then one corrector with the midpoint estimate
    lat_m, h_m, vn_m, ve_m, vd_m = lat, h, vn, ve, vd
    for it in range(2):
        (wie_x, wie_y, wie_z), (wen_x, wen_y, wen_z) = transport_rates(lat_m, h_m, vn_m, ve_m)
        win_x, win_y, win_z = (wie_x + wen_x) * dt, (wie_y + wen_y) * dt, (wie_z + wen_z) * dt
        # (I - [win/2]x) f
        gn_ = fn - 0.5 * (win_y * fd - win_z * fe)
        ge_ = fe - 0.5 * (win_z * fn - win_x * fd)
        gd_ = fd - 0.5 * (win_x * fe - win_y * fn)
        g_n, g_e, g_d = gravity_n(lat_m, h_m, gravity_model)
        cx, cy, cz = 2.0 * wie_x + wen_x, 2.0 * wie_y + wen_y, 2.0 * wie_z + wen_z
        vn1 = vn + gn_ + (g_n - (cy * vd_m - cz * ve_m)) * dt
        ve1 = ve + ge_ + (g_e - (cz * vn_m - cx * vd_m)) * dt
        vd1 = vd + gd_ + (g_d - (cx * ve_m - cy * vn_m)) * dt
        h1 = h - 0.5 * dt * (vd + vd1)
        r_n, r_e = radii(lat)
        lat1 = lat + 0.5 * dt * (vn / (r_n + h) + vn1 / (r_n + h1))
        vn_m, ve_m, vd_m = 0.5 * (vn + vn1), 0.5 * (ve + ve1), 0.5 * (vd + vd1)
        lat_m, h_m = 0.5 * (lat + lat1), 0.5 * (h + h1)
    r_n1, r_e1 = radii(lat1)
    r_n0, r_e0 = radii(lat)
    lon1 = lon + 0.5 * dt * (ve / ((r_e0 + h) * math.cos(lat)) + ve1 / ((r_e1 + h1) * math.cos(lat1)))

    # attitude: C+ = exp(-[win dt]x) C exp([alpha]x), win at the midpoint (last corrector pass)
    Rb, Rn, CR = work[Work.ROT_B], work[Work.ROT_N], work[Work.PROD]
    rodrigues(ax, ay, az, Rb)
    rodrigues(-win_x, -win_y, -win_z, Rn)
    for i in range(3):
        for j in range(3):
            CR[i, j] = C[i, 0] * Rb[0, j] + C[i, 1] * Rb[1, j] + C[i, 2] * Rb[2, j]
    for i in range(3):
        for j in range(3):
            C[i, j] = Rn[i, 0] * CR[0, j] + Rn[i, 1] * CR[1, j] + Rn[i, 2] * CR[2, j]

    nav[Nav.LAT], nav[Nav.LON], nav[Nav.H] = lat1, lon1, h1
    nav[Nav.VN], nav[Nav.VE], nav[Nav.VD] = vn1, ve1, vd1


@njit(cache=True)
def euler_321(C):
    """Roll, pitch, yaw (rad) of the (3, 3) C_b_n."""
    roll = math.atan2(C[2, 1], C[2, 2])
    s = -C[2, 0]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    pitch = math.asin(s)
    yaw = math.atan2(C[1, 0], C[0, 0])
    return roll, pitch, yaw


@njit(cache=True)
def write_nav_row(nav, out, k):
    """Position (rad, rad, m), NED velocity and roll, pitch, yaw (rad) into the Nav9 row out[k]."""
    out[k, Nav9.LAT] = nav[Nav.LAT]
    out[k, Nav9.LON] = nav[Nav.LON]
    out[k, Nav9.H] = nav[Nav.H]
    out[k, Nav9.VN] = nav[Nav.VN]
    out[k, Nav9.VE] = nav[Nav.VE]
    out[k, Nav9.VD] = nav[Nav.VD]
    r, p, y = euler_321(nav[Nav.C:Nav.C_END].reshape(3, 3))
    out[k, Nav9.ROLL] = r
    out[k, Nav9.PITCH] = p
    out[k, Nav9.YAW] = y


@njit(cache=True)
def run_free(nav, dtheta, dv, dt, gravity_model, out):
    """Free-inertial run over K intervals: row k of ``out`` gets the state after interval k."""
    work = np.zeros((WORK_N, 3, 3))
    for k in range(dtheta.shape[0]):
        step(nav, dtheta[k], dv[k], dt, gravity_model, work)
        write_nav_row(nav, out, k)
