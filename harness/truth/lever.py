"""Truth at a point fixed on the airframe (the IMU, the GNSS antenna) from the truth at the CG.

For a point at r (body axes, m) from the CG: position p + C_b_n r; velocity v + C_b_n (w_nb x r)
with w_nb = w_ib - C_n_b w_in (Groves eq. 2.140-2.141, 14.114); attitude is the body's.
"""
from __future__ import annotations

import numpy as np

from harness.ins import earth
from harness.ins.mechanization import dcm_from_euler
from harness.layout import VEL, Nav9


def at_point(truth9, w_ib, r_b):
    """Truth rows (K, Nav9) at ``r_b`` (new array; the same array when r_b is zero).

    ``w_ib`` (K, 3) is the body rate w.r.t. inertial space in body axes at the same epochs.
    """
    r_b = np.asarray(r_b, float)
    if not np.any(r_b):
        return truth9
    out = truth9.copy()
    lat, h = truth9[:, Nav9.LAT], truth9[:, Nav9.H]
    C = dcm_from_euler(truth9[:, Nav9.ROLL], truth9[:, Nav9.PITCH], truth9[:, Nav9.YAW])      # C_b_n
    d = C @ r_b
    r_n, r_e = earth.radii_vec(lat)
    out[:, Nav9.LAT] = lat + d[:, 0] / (r_n + h)
    out[:, Nav9.LON] = truth9[:, Nav9.LON] + d[:, 1] / ((r_e + h) * np.cos(lat))
    out[:, Nav9.H] = h - d[:, 2]
    vn, ve = truth9[:, Nav9.VN], truth9[:, Nav9.VE]
    w_in = np.stack([earth.OMEGA_IE * np.cos(lat) + ve / (r_e + h), -vn / (r_n + h),
                     -earth.OMEGA_IE * np.sin(lat) - ve * np.tan(lat) / (r_e + h)], axis=1)
    w_nb = w_ib - np.einsum("kji,kj->ki", C, w_in)
    out[:, VEL] = truth9[:, VEL] + np.einsum("kij,kj->ki", C, np.cross(w_nb, r_b))
    return out
