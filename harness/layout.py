"""Named layouts: every row, record and file column of a run, named once and used everywhere.

Conventions (as ../shared/interface.md fixes them): SI inside, radians; the navigation frame is
local geodetic NED; body axes forward, right, down; heights above the WGS-84 ellipsoid; ``t`` is
seconds from the start of the run.

The index layouts are ``IntEnum`` classes, so numba kernels fold them to integer constants
(``F[Err.DV + i, Err.PSI + j]``); block slices beside them serve the numpy side.

- ``Truth``: one truth step (truth sources, truth/): time, position, NED velocity, 3-2-1 Euler
  angles of body w.r.t. NED, then the body rate w.r.t. inertial space ``W*`` and the specific
  force ``F*`` applied over the step (body axes).
- ``Nav9``: a navigation row (truth at the IMU, an estimate): lat, lon (rad), h (m), vN, vE, vD
  (m/s), roll, pitch, yaw (rad).
- ``Err9``: an error row, estimate minus truth: north, east, down (m), vN, vE, vD (m/s), roll,
  pitch, yaw (rad, Euler differences wrapped to +/-pi). The same order as ``Nav9``, so the
  sigma rows (``sig_*``) share it.
- ``Fix``: one GNSS fix as a receiver reports it: time, valid flag, lat, lon, h, NED velocity,
  the variances it reports per axis (what a filter is told), and the satellite geometry
  (count, HDOP, VDOP; NaN where unknown).
- ``Raw``: one pseudorange row (gnss_raw.csv).
- ``Innov``: one processed GNSS update of a navigator (time, NIS, its degrees of freedom,
  whether it was used, whether it was used although above the gate).
"""
from __future__ import annotations

from enum import IntEnum


class Truth(IntEnum):
    T = 0
    LAT = 1
    LON = 2
    H = 3
    VN = 4
    VE = 5
    VD = 6
    ROLL = 7
    PITCH = 8
    YAW = 9
    WX = 10
    WY = 11
    WZ = 12
    FX = 13
    FY = 14
    FZ = 15
    N = 16


TRUTH_NAV9 = slice(Truth.LAT, Truth.YAW + 1)
TRUTH_W = slice(Truth.WX, Truth.WZ + 1)
TRUTH_F = slice(Truth.FX, Truth.FZ + 1)


class Nav9(IntEnum):
    LAT = 0
    LON = 1
    H = 2
    VN = 3
    VE = 4
    VD = 5
    ROLL = 6
    PITCH = 7
    YAW = 8
    N = 9


class Err9(IntEnum):
    N = 0          # north position error (m)
    E = 1
    D = 2
    VN = 3
    VE = 4
    VD = 5
    ROLL = 6
    PITCH = 7
    YAW = 8
    SIZE = 9


POS = slice(0, 3)        # position block of a Nav9 / Err9 / sigma row
VEL = slice(3, 6)
ATT = slice(6, 9)


class Imu6(IntEnum):
    """A measured IMU row: body rate (rad/s) then specific force (m/s^2), the sensor's axes."""
    WX = 0
    WY = 1
    WZ = 2
    FX = 3
    FY = 4
    FZ = 5
    N = 6


IMU_W = slice(Imu6.WX, Imu6.WZ + 1)
IMU_F = slice(Imu6.FX, Imu6.FZ + 1)


class Fix(IntEnum):
    T = 0
    VALID = 1
    LAT = 2
    LON = 3
    H = 4
    VN = 5
    VE = 6
    VD = 7
    R_PN = 8         # reported variances, m^2 and (m/s)^2
    R_PE = 9
    R_PD = 10
    R_VN = 11
    R_VE = 12
    R_VD = 13
    SATS = 14
    HDOP = 15
    VDOP = 16
    N = 17


FIX_POS = slice(Fix.LAT, Fix.H + 1)
FIX_VEL = slice(Fix.VN, Fix.VD + 1)
FIX_R_POS = slice(Fix.R_PN, Fix.R_PD + 1)
FIX_R_VEL = slice(Fix.R_VN, Fix.R_VD + 1)
FIX_R = slice(Fix.R_PN, Fix.R_VD + 1)


class Raw(IntEnum):
    T = 0
    PRN = 1
    PSEUDORANGE = 2
    PSEUDORANGE_RATE = 3
    ELEVATION = 4      # deg, as written
    AZIMUTH = 5        # deg
    RANGE = 6          # the truth behind the measurement: geometric range, m
    CLOCK_BIAS = 7     # and the receiver clock bias as a range, m
    N = 8


class Innov(IntEnum):
    T = 0
    NIS = 1
    DOF = 2
    USED = 3         # 1 when the update was applied
    FORCED = 4       # 1 when applied although above the gate (after too many rejections)
    N = 5


# ---------------------------------------------------------------- file columns (the interface)
TRUTH_COLS = ("t_s", "lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps", "roll_deg", "pitch_deg",
              "yaw_deg")
SIG_COLS = ("sig_pn_m", "sig_pe_m", "sig_pd_m", "sig_vn_mps", "sig_ve_mps", "sig_vd_mps",
            "sig_roll_deg", "sig_pitch_deg", "sig_yaw_deg")
NAV_COLS = TRUTH_COLS + SIG_COLS
ERR_COLS = ("t_s", "err_n_m", "err_e_m", "err_d_m", "err_vn_mps", "err_ve_mps", "err_vd_mps",
            "err_roll_deg", "err_pitch_deg", "err_yaw_deg")
IMU_COLS = ("t_s", "wx_radps", "wy_radps", "wz_radps", "fx_mps2", "fy_mps2", "fz_mps2")
PULSE_COLS = ("t_s", "gx_pulses", "gy_pulses", "gz_pulses", "ax_pulses", "ay_pulses", "az_pulses")
GNSS_COLS = ("t_s", "valid", "lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps")
GNSS_RAW_COLS = ("t_s", "prn", "pseudorange_m", "pseudorange_rate_mps", "elevation_deg", "azimuth_deg",
                 "range_m", "clock_bias_m")
