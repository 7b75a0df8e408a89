"""Truth at a point fixed on the airframe (the IMU, the GNSS antenna) from the truth at the CG.

For a point at r (body axes, m) from the CG: position p + C_b_n r; velocity v + C_b_n (w_nb x r)
with w_nb = w_ib - C_n_b w_in (Groves eq. 2.140-2.141, 14.114); attitude is the body's.

One numba pass over the rows: the lockstep (lockstep.py) asks for two rows at a time, where
numpy's per-call cost was most of the work.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from harness.ins import earth
from harness.layout import Nav9

_A, _E2, _W_IE = earth.A, earth.E2, earth.OMEGA_IE
_TWO_PI = 2.0 * math.pi


def at_point(truth9, w_ib, r_b, wrap=False):
    """Truth rows (K, Nav9) at ``r_b`` (a new array).

    ``w_ib`` (K, 3) is the body rate w.r.t. inertial space in body axes at the same epochs;
    with ``wrap`` the attitude comes wrapped to [-pi, pi) (earth.wrap_pi).
    """
    out = np.empty((truth9.shape[0], Nav9.N))
    _at_point(truth9, w_ib, np.asarray(r_b, float), wrap, out)
    return out


@njit(cache=True)
def _at_point(t9, w_ib, r, wrap, out):
    lever = r[0] != 0.0 or r[1] != 0.0 or r[2] != 0.0
    for k in range(t9.shape[0]):
        lat, lon, h = t9[k, Nav9.LAT], t9[k, Nav9.LON], t9[k, Nav9.H]
        vn, ve, vd = t9[k, Nav9.VN], t9[k, Nav9.VE], t9[k, Nav9.VD]
        roll, pitch, yaw = t9[k, Nav9.ROLL], t9[k, Nav9.PITCH], t9[k, Nav9.YAW]
        if lever:
            cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
            cy, sy = math.cos(yaw), math.sin(yaw)
            c00, c01, c02 = cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy
            c10, c11, c12 = cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy
            c20, c21, c22 = -sp, sr * cp, cr * cp
            dn = c00 * r[0] + c01 * r[1] + c02 * r[2]
            de = c10 * r[0] + c11 * r[1] + c12 * r[2]
            dd = c20 * r[0] + c21 * r[1] + c22 * r[2]
            s = math.sin(lat)
            d = 1.0 - _E2 * s * s
            r_n, r_e = _A * (1.0 - _E2) / (d * math.sqrt(d)), _A / math.sqrt(d)
            out[k, Nav9.LAT] = lat + dn / (r_n + h)
            out[k, Nav9.LON] = lon + de / ((r_e + h) * math.cos(lat))
            out[k, Nav9.H] = h - dd
            # w_nb = w_ib - C_n_b w_in, then C_b_n (w_nb x r)
            i0 = _W_IE * math.cos(lat) + ve / (r_e + h)
            i1 = -vn / (r_n + h)
            i2 = -_W_IE * s - ve * math.tan(lat) / (r_e + h)
            w0 = w_ib[k, 0] - (c00 * i0 + c10 * i1 + c20 * i2)
            w1 = w_ib[k, 1] - (c01 * i0 + c11 * i1 + c21 * i2)
            w2 = w_ib[k, 2] - (c02 * i0 + c12 * i1 + c22 * i2)
            x0, x1, x2 = w1 * r[2] - w2 * r[1], w2 * r[0] - w0 * r[2], w0 * r[1] - w1 * r[0]
            out[k, Nav9.VN] = vn + (c00 * x0 + c01 * x1 + c02 * x2)
            out[k, Nav9.VE] = ve + (c10 * x0 + c11 * x1 + c12 * x2)
            out[k, Nav9.VD] = vd + (c20 * x0 + c21 * x1 + c22 * x2)
        else:
            out[k, Nav9.LAT], out[k, Nav9.LON], out[k, Nav9.H] = lat, lon, h
            out[k, Nav9.VN], out[k, Nav9.VE], out[k, Nav9.VD] = vn, ve, vd
        if wrap:
            out[k, Nav9.ROLL] = (roll + math.pi) % _TWO_PI - math.pi
            out[k, Nav9.PITCH] = (pitch + math.pi) % _TWO_PI - math.pi
            out[k, Nav9.YAW] = (yaw + math.pi) % _TWO_PI - math.pi
        else:
            out[k, Nav9.ROLL], out[k, Nav9.PITCH], out[k, Nav9.YAW] = roll, pitch, yaw
