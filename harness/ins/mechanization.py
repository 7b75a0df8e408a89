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
import math

import numpy as np
from numba import njit

from harness.ins.earth import gravity_n, radii, OMEGA_IE


class Nav:
    """Index layout of the flat navigation state array."""
    LAT = 0; LON = 1; H = 2
    V = slice(3, 6)
    C = slice(6, 15)           # C_b_n, row-major
    DTHETA_PREV = slice(15, 18)
    DV_PREV = slice(18, 21)
    HAS_PREV = 21
    N = 22


W_N = 40  # work buffer length


def new_nav(lat, lon, h, v_n, C_b_n):
    """A navigation state array from geodetic position (rad, m), NED velocity and C_b_n."""
    nav = np.zeros(Nav.N)
    nav[Nav.LAT], nav[Nav.LON], nav[Nav.H] = lat, lon, h
    nav[Nav.V] = v_n
    nav[Nav.C] = np.asarray(C_b_n, float).reshape(9)
    return nav


@njit(cache=True)
def rodrigues(ax, ay, az, out, o):
    """exp([a]x) for rotation vector a, written row-major into out[o:o+9]."""
    th2 = ax * ax + ay * ay + az * az
    if th2 < 1e-12:
        s = 1.0 - th2 / 6.0
        c = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        s = math.sin(th) / th
        c = (1.0 - math.cos(th)) / th2
    out[o + 0] = 1.0 - c * (ay * ay + az * az)
    out[o + 1] = -s * az + c * ax * ay
    out[o + 2] = s * ay + c * ax * az
    out[o + 3] = s * az + c * ax * ay
    out[o + 4] = 1.0 - c * (ax * ax + az * az)
    out[o + 5] = -s * ax + c * ay * az
    out[o + 6] = -s * ay + c * ax * az
    out[o + 7] = s * ax + c * ay * az
    out[o + 8] = 1.0 - c * (ax * ax + ay * ay)


@njit(cache=True)
def _rates(lat, h, vn, ve, w, o):
    """omega_ie_n into w[o:o+3], omega_en_n into w[o+3:o+6]."""
    r_n, r_e = radii(lat)
    w[o + 0] = OMEGA_IE * math.cos(lat)
    w[o + 1] = 0.0
    w[o + 2] = -OMEGA_IE * math.sin(lat)
    w[o + 3] = ve / (r_e + h)
    w[o + 4] = -vn / (r_n + h)
    w[o + 5] = -ve * math.tan(lat) / (r_e + h)


@njit(cache=True)
def step(nav, dtheta, dv, dt, gravity_model, w):
    """Advance ``nav`` in place over one IMU interval.

    Parameters
    ----------
    nav : (Nav.N,) float64, the state, updated in place.
    dtheta : (3,) integrated body rate w.r.t. inertial space over the interval, body axes, rad.
    dv : (3,) integrated specific force over the interval, body axes, m/s.
    dt : interval, s.
    gravity_model : earth.GRAVITY_J2 or earth.GRAVITY_SOMIGLIANA.
    w : (W_N,) float64 work buffer.
    """
    tpx, tpy, tpz = nav[15], nav[16], nav[17]
    vpx, vpy, vpz = nav[18], nav[19], nav[20]
    if nav[21] == 0.0:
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
    nav[15], nav[16], nav[17] = tx, ty, tz
    nav[18], nav[19], nav[20] = ux, uy, uz
    nav[21] = 1.0

    lat, lon, h = nav[0], nav[1], nav[2]
    vn, ve, vd = nav[3], nav[4], nav[5]
    C = nav[6:15]
    # specific-force velocity increment in NED at the start attitude
    fn = C[0] * sx + C[1] * sy + C[2] * sz
    fe = C[3] * sx + C[4] * sy + C[5] * sz
    fd = C[6] * sx + C[7] * sy + C[8] * sz

    # predictor: midpoint from start values, then one corrector with the midpoint estimate
    lat_m, h_m, vn_m, ve_m, vd_m = lat, h, vn, ve, vd
    for it in range(2):
        _rates(lat_m, h_m, vn_m, ve_m, w, 0)
        wie_x, wie_y, wie_z = w[0], w[1], w[2]
        wen_x, wen_y, wen_z = w[3], w[4], w[5]
        win_x, win_y, win_z = (wie_x + wen_x) * dt, (wie_y + wen_y) * dt, (wie_z + wen_z) * dt
        # (I - [win/2]x) f
        gn_ = fn - 0.5 * (win_y * fd - win_z * fe)
        ge_ = fe - 0.5 * (win_z * fn - win_x * fd)
        gd_ = fd - 0.5 * (win_x * fe - win_y * fn)
        gravity_n(lat_m, h_m, gravity_model, w[6:9])
        cx, cy, cz = 2.0 * wie_x + wen_x, 2.0 * wie_y + wen_y, 2.0 * wie_z + wen_z
        vn1 = vn + gn_ + (w[6] - (cy * vd_m - cz * ve_m)) * dt
        ve1 = ve + ge_ + (w[7] - (cz * vn_m - cx * vd_m)) * dt
        vd1 = vd + gd_ + (w[8] - (cx * ve_m - cy * vn_m)) * dt
        h1 = h - 0.5 * dt * (vd + vd1)
        r_n, r_e = radii(lat)
        lat1 = lat + 0.5 * dt * (vn / (r_n + h) + vn1 / (r_n + h1))
        vn_m, ve_m, vd_m = 0.5 * (vn + vn1), 0.5 * (ve + ve1), 0.5 * (vd + vd1)
        lat_m, h_m = 0.5 * (lat + lat1), 0.5 * (h + h1)
    r_n1, r_e1 = radii(lat1)
    r_n0, r_e0 = radii(lat)
    lon1 = lon + 0.5 * dt * (ve / ((r_e0 + h) * math.cos(lat)) + ve1 / ((r_e1 + h1) * math.cos(lat1)))

    # attitude: C+ = exp(-[win dt]x) C exp([alpha]x), win at the midpoint (last corrector pass)
    rodrigues(ax, ay, az, w, 10)
    rodrigues(-win_x, -win_y, -win_z, w, 19)
    for i in range(3):
        for j in range(3):
            w[28 + 3 * i + j] = C[3 * i] * w[10 + j] + C[3 * i + 1] * w[13 + j] + C[3 * i + 2] * w[16 + j]
    for i in range(3):
        for j in range(3):
            C[3 * i + j] = w[19 + 3 * i] * w[28 + j] + w[19 + 3 * i + 1] * w[31 + j] + w[19 + 3 * i + 2] * w[34 + j]

    nav[0], nav[1], nav[2] = lat1, lon1, h1
    nav[3], nav[4], nav[5] = vn1, ve1, vd1


@njit(cache=True)
def euler_321(C, o):
    """Roll, pitch, yaw (rad) of C_b_n stored row-major at C[o:o+9]."""
    roll = math.atan2(C[o + 7], C[o + 8])
    s = -C[o + 6]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    pitch = math.asin(s)
    yaw = math.atan2(C[o + 3], C[o + 0])
    return roll, pitch, yaw


@njit(cache=True)
def write_nav_row(nav, out, k):
    """Copy lat, lon, h (rad, rad, m), v_n and roll, pitch, yaw (rad) into out[k, 0:9]."""
    out[k, 0] = nav[0]
    out[k, 1] = nav[1]
    out[k, 2] = nav[2]
    out[k, 3] = nav[3]
    out[k, 4] = nav[4]
    out[k, 5] = nav[5]
    r, p, y = euler_321(nav, 6)
    out[k, 6] = r
    out[k, 7] = p
    out[k, 8] = y


@njit(cache=True)
def run_free(nav, dtheta, dv, dt, gravity_model, out, k0):
    """Free-inertial run over K intervals: row k0+k+1 of ``out`` gets the state after interval k."""
    w = np.zeros(W_N)
    for k in range(dtheta.shape[0]):
        step(nav, dtheta[k], dv[k], dt, gravity_model, w)
        write_nav_row(nav, out, k0 + k + 1)
