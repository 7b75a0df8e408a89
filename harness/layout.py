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
    CLOCK_BIAS = 17  # the receiver's own clock estimate (pseudorange mode), m and m/s; NaN otherwise
    CLOCK_DRIFT = 18
    N = 19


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
    MASK = 8           # why a satellite above the horizon was not measured (Mask), 0: measured
    IONO = 9           # the true ionospheric and tropospheric delays in it, m
    TROPO = 10
    CORRECTION = 11    # what the receiver removes: its broadcast ionosphere and tropospheric model, m
    SAT_X = 12         # the satellite at transmission in the ECEF frame of reception (its broadcast
    SAT_Y = 13         # ephemeris: what a tightly coupled filter predicts the range from), m
    SAT_Z = 14
    SAT_VX = 15        # m/s
    SAT_VY = 16
    SAT_VZ = 17
    VAR_PR = 18        # the noise variance the receiver reports (elevation-weighted), m^2
    VAR_PRR = 19       # (m/s)^2
    VAR_MP = 20        # the part of VAR_PR that is multipath (correlated: a filter may give it states), m^2
    N = 21


RAW_SAT = slice(Raw.SAT_X, Raw.SAT_Z + 1)
RAW_SAT_V = slice(Raw.SAT_VX, Raw.SAT_VZ + 1)


class Mask(IntEnum):
    """Why a satellite above the horizon is not measured (gnss_raw.csv ``mask``)."""
    MEASURED = 0
    ELEVATION = 1      # below the elevation mask
    AIRFRAME = 2       # behind the airframe: below the wing plane tilted by the aircraft's margin
    SKY = 3            # in a sky mask (terrain, buildings: gnss.pseudorange.sky_mask)


class Innov(IntEnum):
    T = 0
    NIS = 1
    DOF = 2
    USED = 3         # 1 when the update was applied
    FORCED = 4       # a Recovery: applied after an inflation of the covariance (a run of rejections), or a reset
    N = 5


class Integ(IntEnum):
    """One epoch of integrity monitoring (integrity.csv; harness/integrity.py): the protection
    levels, the errors they are to bound, and the test."""
    T = 0
    HPL = 1            # m; NaN: unavailable (too few satellites to check)
    VPL = 2
    HPE = 3            # the position's horizontal and vertical error against the truth, m
    VPE = 4
    ALARM = 5          # 1: a fault detected and not excluded
    EXCLUDED = 6       # the PRNs left out, bit p-1 for PRN p (integrity.prn_mask)
    SATS = 7           # satellites used
    TEST = 8           # the test statistic and its threshold
    THRESHOLD = 9
    DETECTED = 10      # 1: the epoch's test found a fault (before any exclusion)
    N = 11


class Fill(IntEnum):
    """What the filter is told of an interval filled across a gap in an IMU log (``Chunk.fill``):
    the variances of its angle and velocity increments, body axes (rad^2, (m/s)^2)."""
    ANGLE = 0
    VEL = 3
    N = 6


class Recovery(IntEnum):
    """How the filter came back from a run of rejected GNSS updates (``Innov.FORCED``; 0: it
    did not need to)."""
    INFLATION = 1    # the navigation covariance inflated until the fix passed, the update taken
    RESET = 2        # rejected again after an inflation: position and velocity taken from the fix


# ---------------------------------------------------------------- file columns (the interface)
TRUTH_COLS = ("t_s", "lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps", "roll_deg", "pitch_deg",
              "yaw_deg")
SIG_COLS = ("sig_pn_m", "sig_pe_m", "sig_pd_m", "sig_vn_mps", "sig_ve_mps", "sig_vd_mps",
            "sig_roll_deg", "sig_pitch_deg", "sig_yaw_deg")
NAV_COLS = TRUTH_COLS + SIG_COLS
# autopilot_nav.csv: an autopilot log's own estimate (nav.csv's columns), then ours minus it at its epochs
AUTOPILOT_DIFF_COLS = ("d_n_m", "d_e_m", "d_d_m", "d_vn_mps", "d_ve_mps", "d_vd_mps", "d_roll_deg", "d_pitch_deg",
                       "d_yaw_deg")
AUTOPILOT_NAV_COLS = NAV_COLS + AUTOPILOT_DIFF_COLS
ERR_COLS = ("t_s", "err_n_m", "err_e_m", "err_d_m", "err_vn_mps", "err_ve_mps", "err_vd_mps",
            "err_roll_deg", "err_pitch_deg", "err_yaw_deg")
IMU_COLS = ("t_s", "wx_radps", "wy_radps", "wz_radps", "fx_mps2", "fy_mps2", "fz_mps2")
PULSE_COLS = ("t_s", "gx_pulses", "gy_pulses", "gz_pulses", "ax_pulses", "ay_pulses", "az_pulses")
GNSS_COLS = ("t_s", "valid", "lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps")
INTEGRITY_COLS = ("t_s", "hpl_m", "vpl_m", "hpe_m", "vpe_m", "alarm", "excluded", "sats", "test", "threshold",
                  "detected")
FAULT_COLS = ("t_s", "fault", "error")     # faults.csv: the fault's index in summary.json's faults, its error (SI)
GNSS_RAW_COLS = ("t_s", "prn", "pseudorange_m", "pseudorange_rate_mps", "elevation_deg", "azimuth_deg",
                 "range_m", "clock_bias_m", "mask", "iono_m", "tropo_m", "correction_m")


# ---------------------------------------------------------------- aiding sensors (baro, mag, airdata)
class Air(IntEnum):
    """The air around a truth step, after its ``Truth`` columns when an aiding sensor asks for
    it (a JSBSim flight reads it from JSBSim's atmosphere; other sources take the standard
    atmosphere of the day and still air: sensors/aiding.py): static pressure (Pa), static
    temperature (K), density (kg/m^3), true and calibrated airspeed (m/s), angle of attack and
    sideslip (rad), the wind at the vehicle (NED, m/s, where the air goes)."""
    P = 0
    T = 1
    RHO = 2
    TAS = 3
    CAS = 4
    ALPHA = 5
    BETA = 6
    WIND_N = 7
    WIND_E = 8
    WIND_D = 9
    N = 10


AIR_WIND = slice(Air.WIND_N, Air.WIND_D + 1)


class BaroRow(IntEnum):
    """One barometric altimeter sample (baro.csv): measured static pressure and the pressure
    altitude it gives (the standard atmosphere's height of that pressure), then the truth
    behind it: the static pressure and the height (above the ellipsoid) at the sensor, the
    static temperature."""
    T = 0
    PRESSURE = 1
    ALT = 2
    TRUE_PRESSURE = 3
    TRUE_HEIGHT = 4
    TEMPERATURE = 5
    N = 6


class MagRow(IntEnum):
    """One magnetometer sample (mag.csv): the measured field in body axes (gauss), the true
    field there (WMM rotated by the true attitude), and the model's declination and
    inclination at the sensor (rad; degrees in the file)."""
    T = 0
    MX = 1
    MY = 2
    MZ = 3
    TRUE_MX = 4
    TRUE_MY = 5
    TRUE_MZ = 6
    DECLINATION = 7
    INCLINATION = 8
    N = 9


MAG_B = slice(MagRow.MX, MagRow.MZ + 1)
MAG_TRUE_B = slice(MagRow.TRUE_MX, MagRow.TRUE_MZ + 1)


class AirRow(IntEnum):
    """One air-data sample (airdata.csv): measured indicated and true airspeed (m/s), angle of
    attack and sideslip (rad; degrees in the file), the same true, and the true wind (NED)."""
    T = 0
    IAS = 1
    TAS = 2
    ALPHA = 3
    BETA = 4
    TRUE_IAS = 5
    TRUE_TAS = 6
    TRUE_ALPHA = 7
    TRUE_BETA = 8
    WIND_N = 9
    WIND_E = 10
    WIND_D = 11
    N = 12


class Aid(IntEnum):
    """What the filter gets of the aiding sensors at one IMU epoch (``Chunk.aid``): the baro's
    pressure altitude (m), the magnetometer's field (body axes, gauss), the true airspeed
    (m/s), the angle of attack and sideslip (rad; NaN for a pitot without vanes); NaN where
    that sensor has no sample at this epoch."""
    T = 0
    BARO_ALT = 1
    MAG_X = 2
    MAG_Y = 3
    MAG_Z = 4
    TAS = 5
    ALPHA = 6
    BETA = 7
    N = 8


class AidOut(IntEnum):
    """The aiding states of a filter at one epoch (aiding.csv): baro bias (m: pressure
    altitude minus the height above the ellipsoid), wind north and east (m/s), their 1-sigma;
    NaN where the filter has no such state."""
    BARO_BIAS = 0
    WIND_N = 1
    WIND_E = 2
    SIG_BARO_BIAS = 3
    SIG_WIND_N = 4
    SIG_WIND_E = 5
    N = 6


BARO_COLS = ("t_s", "pressure_pa", "pressure_alt_m", "true_pressure_pa", "true_height_m", "temperature_k")
MAG_COLS = ("t_s", "mx_gauss", "my_gauss", "mz_gauss", "true_mx_gauss", "true_my_gauss", "true_mz_gauss",
            "declination_deg", "inclination_deg")
AIRDATA_COLS = ("t_s", "ias_mps", "tas_mps", "alpha_deg", "beta_deg", "true_ias_mps", "true_tas_mps",
                "true_alpha_deg", "true_beta_deg", "wind_n_mps", "wind_e_mps", "wind_d_mps")
PATH_COLS = ("t_s", "leg", "xtrack_tse_m", "xtrack_nse_m", "xtrack_fte_m", "vert_tse_m", "vert_nse_m", "vert_fte_m",
             "desired_lat_deg", "desired_lon_deg", "desired_h_m", "along_m")   # path.csv (truth/path.py)
AIDING_COLS = ("t_s", "baro_bias_m", "wind_n_mps", "wind_e_mps", "sig_baro_bias_m", "sig_wind_n_mps",
               "sig_wind_e_mps")
