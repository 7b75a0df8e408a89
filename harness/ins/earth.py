"""WGS-84 Earth: radii of curvature, rates and gravity, as numba kernels for the hot path.

The default gravity model is the one JSBSim uses (``simulation/gravity-model`` = 1): J2
gravitation plus the centrifugal term, with JSBSim's constants converted to SI. Somigliana
normal gravity (Groves, eq. 2.134-2.139) is the alternative.

Radii: Groves, "Principles of GNSS, Inertial, and Multisensor Integrated Navigation Systems",
2nd ed., eq. 2.105-2.106 (R_N meridian, R_E transverse). """
import math

import numpy as np
from numba import njit

from harness.units import FT_TO_M

# JSBSim FGInertial constants (ft, ft^3/s^2) converted once.
A = 20925646.32546 * FT_TO_M                 # semi-major axis, m (6378137.0)
B = 20855486.5951 * FT_TO_M                  # semi-minor axis, m
GM = 14.0764417572e15 * FT_TO_M ** 3         # m^3/s^2
J2 = 1.08262982e-3
OMEGA_IE = 7.292115e-5                       # Earth rotation rate, rad/s
E2 = 1.0 - (B / A) ** 2                      # first eccentricity squared

GRAVITY_J2 = 0        # JSBSim's model: J2 gravitation + centrifugal
GRAVITY_SOMIGLIANA = 1
GRAVITY_MODELS = {"jsbsim_j2": GRAVITY_J2, "somigliana": GRAVITY_SOMIGLIANA}


@njit(cache=True, fastmath=False)
def radii(lat):
    """Meridian and transverse radii of curvature (m) at geodetic latitude ``lat`` (rad)."""
    s = math.sin(lat)
    d = 1.0 - E2 * s * s
    r_e = A / math.sqrt(d)
    r_n = A * (1.0 - E2) / (d * math.sqrt(d))
    return r_n, r_e


@njit(cache=True)
def gravity_n(lat, h, model):
    """Gravity (gravitation plus centrifugal) in local NED, m/s^2, as (north, east, down)."""
    s = math.sin(lat)
    c = math.cos(lat)
    if model == GRAVITY_SOMIGLIANA:
        # Groves eq. 2.134 (Somigliana) with the free-air height correction eq. 2.139.
        g0 = 9.7803253359 * (1.0 + 0.001931853 * s * s) / math.sqrt(1.0 - E2 * s * s)
        f = 1.0 / 298.257223563
        m = OMEGA_IE ** 2 * A * A * B / GM
        return (-8.08e-9 * h * math.sin(2.0 * lat), 0.0,
                g0 * (1.0 - 2.0 / A * (1.0 + f + m - 2.0 * f * s * s) * h + 3.0 * h * h / (A * A)))
    r_n, r_e = radii(lat)
    x = (r_e + h) * c                      # ECEF at longitude 0 (gravity is axisymmetric)
    z = (r_e * (1.0 - E2) + h) * s
    r2 = x * x + z * z
    r = math.sqrt(r2)
    sin_gc = z / r
    pre = 1.5 * J2 * (A / r) ** 2
    gm_r2 = GM / r2
    gx = -gm_r2 * (1.0 + pre * (1.0 - 5.0 * sin_gc * sin_gc)) * x / r + OMEGA_IE * OMEGA_IE * x
    gz = -gm_r2 * (1.0 + pre * (3.0 - 5.0 * sin_gc * sin_gc)) * z / r
    return -s * gx + c * gz, 0.0, -c * gx - s * gz


@njit(cache=True)
def transport_rates(lat, h, vn, ve):
    """Earth rate omega_ie_n and transport rate omega_en_n (rad/s, NED) as two 3-tuples."""
    r_n, r_e = radii(lat)
    return ((OMEGA_IE * math.cos(lat), 0.0, -OMEGA_IE * math.sin(lat)),
            (ve / (r_e + h), -vn / (r_n + h), -ve * math.tan(lat) / (r_e + h)))


def gravity_n_py(lat, h, model=GRAVITY_J2):
    """Gravity in NED (m/s^2) as a new array: for tests and set-up, not the hot path."""
    return np.array(gravity_n(lat, h, model))


def ned_error_m(lat, lon, h, lat_ref, lon_ref, h_ref):
    """Position difference (lat, lon, h) minus reference, as north, east, down metres."""
    r_n, r_e = radii_vec(lat_ref)
    dn = (lat - lat_ref) * (r_n + h_ref)
    de = wrap_pi(lon - lon_ref) * (r_e + h_ref) * np.cos(lat_ref)
    dd = -(h - h_ref)
    return np.stack([dn, de, dd], axis=-1)


def offset_geodetic(lat, lon, h, d_ned):
    """(lat, lon, h) moved by d_ned (north, east, down metres; scalars or arrays): the tangent
    plane's first order about (lat, h), the inverse of ``ned_error_m``."""
    r_n, r_e = radii_vec(lat)
    return lat + d_ned[0] / (r_n + h), lon + d_ned[1] / ((r_e + h) * np.cos(lat)), h - d_ned[2]


def radii_vec(lat):
    """Meridian and transverse radii (m) for arrays of latitude (rad): the numpy twin of ``radii``."""
    s = np.sin(lat)
    d = 1.0 - E2 * s * s
    return A * (1.0 - E2) / (d * np.sqrt(d)), A / np.sqrt(d)


def wrap_pi(a):
    """Angles (rad, arrays or floats) wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def c_e_n(lat, lon):
    """Rotation ECEF -> NED at (lat, lon) in rad: rows are north, east, down in ECEF axes."""
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return np.array([[-sl * co, -sl * so, cl], [-so, co, 0.0], [-cl * co, -cl * so, -sl]])
