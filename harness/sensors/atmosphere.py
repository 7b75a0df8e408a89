"""The U.S. Standard Atmosphere 1976 (the ISA up to 47 km) and its non-standard days, as JSBSim's
FGStandardAtmosphere has them: the temperature is the standard profile of geopotential
altitude plus a uniform offset ``delta_t``, the pressure at sea level ``p_sl`` is set, and the
pressure at each layer's base follows from the hydrostatic equation with the offset
temperatures (dp/dH = -p g0 / (R T)). A warm day thus puts a pressure higher up than the
standard one: pressure altitude then reads low by about delta_t / T of the height above the
sea-level pressure's own height.

Heights: geometric height h above sea level (the harness's sea level is the ellipsoid, as in
JSBSim at the default sites: notes/jsbsim-truth.md), geopotential altitude H = r0 h / (r0 + h).
``pressure_altitude`` is geometric, as JSBSim's ``atmosphere/pressure-altitude``: the height at
which the standard day has that pressure.
"""
from __future__ import annotations

import numpy as np

G0 = 9.80665                 # m/s^2
R_AIR = 287.05287            # J/(kg K), dry air (U.S. Standard Atmosphere 1976)
R0_M = 6356766.0             # the geopotential's Earth radius, m
T_SL_K, P_SL_PA = 288.15, 101325.0
# layer bases: geopotential altitude (m) and temperature lapse rate (K/m)
BASE_M = np.array([0.0, 11000.0, 20000.0, 32000.0, 47000.0])
LAPSE = np.array([-0.0065, 0.0, 0.001, 0.0028, 0.0])


def geopotential(h_m):
    return R0_M * np.asarray(h_m, float) / (R0_M + np.asarray(h_m, float))


def geometric(H_m):
    return R0_M * np.asarray(H_m, float) / (R0_M - np.asarray(H_m, float))


def _bases(delta_t, p_sl):
    """Temperature and pressure at each layer's base on the day."""
    T = np.empty(BASE_M.size)
    P = np.empty(BASE_M.size)
    T[0], P[0] = T_SL_K + delta_t, p_sl
    for i in range(1, BASE_M.size):
        dH = BASE_M[i] - BASE_M[i - 1]
        T[i] = T[i - 1] + LAPSE[i - 1] * dH
        if LAPSE[i - 1] == 0.0:
            P[i] = P[i - 1] * np.exp(-G0 * dH / (R_AIR * T[i - 1]))
        else:
            P[i] = P[i - 1] * (T[i] / T[i - 1]) ** (-G0 / (R_AIR * LAPSE[i - 1]))
    return T, P


_STD = _bases(0.0, P_SL_PA)


def _layer(H):
    return np.clip(np.searchsorted(BASE_M, H, side="right") - 1, 0, BASE_M.size - 1)


def temperature_pressure(h_m, delta_t=0.0, p_sl=P_SL_PA):
    """(static temperature K, static pressure Pa) at geometric height h_m on the day."""
    H = geopotential(h_m)
    Tb, Pb = _bases(delta_t, p_sl) if (delta_t, p_sl) != (0.0, P_SL_PA) else _STD
    i = _layer(H)
    L, dH = LAPSE[i], H - BASE_M[i]
    T = Tb[i] + L * dH
    iso = L == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(iso, Pb[i] * np.exp(-G0 * dH / (R_AIR * Tb[i])),
                     Pb[i] * (T / Tb[i]) ** (-G0 / np.where(iso, 1.0, R_AIR * L)))
    return T, p


def density(T_k, p_pa):
    return p_pa / (R_AIR * T_k)


def pressure_altitude(p_pa):
    """The geometric height (m) at which the standard day has static pressure p_pa."""
    p = np.asarray(p_pa, float)
    Tb, Pb = _STD
    i = np.clip(np.searchsorted(-Pb, -p, side="right") - 1, 0, BASE_M.size - 1)
    L = LAPSE[i]
    iso = L == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        H = np.where(iso, BASE_M[i] - R_AIR * Tb[i] / G0 * np.log(p / Pb[i]),
                     BASE_M[i] + Tb[i] / np.where(iso, 1.0, L) * ((p / Pb[i]) ** (-R_AIR * L / G0) - 1.0))
    return geometric(H)


GAMMA = 1.4
A_SL_MPS = float(np.sqrt(GAMMA * R_AIR * T_SL_K))


def calibrated_airspeed(tas_mps, T_k, p_pa):
    """Calibrated airspeed from the true airspeed (subsonic, isentropic): the impact pressure
    qc = p ((1 + 0.2 M^2)^3.5 - 1), then the speed that gives qc at sea level on a standard day."""
    a = np.sqrt(GAMMA * R_AIR * np.asarray(T_k, float))
    m = np.asarray(tas_mps, float) / a
    qc = p_pa * ((1.0 + 0.2 * m * m) ** 3.5 - 1.0)
    return A_SL_MPS * np.sqrt(5.0 * ((qc / P_SL_PA + 1.0) ** (2.0 / 7.0) - 1.0))


def impact_pressure_pa(cas_mps):
    """The pitot's impact pressure qc (Pa) of a calibrated airspeed (its definition)."""
    c = np.asarray(cas_mps, float) / A_SL_MPS
    return P_SL_PA * ((1.0 + 0.2 * c * c) ** 3.5 - 1.0)


def true_airspeed(cas_mps, T_k, p_pa):
    """The inverse of ``calibrated_airspeed`` (what an air-data computer does with its pitot and
    static pressures and its temperature probe)."""
    qc = impact_pressure_pa(cas_mps)
    m = np.sqrt(5.0 * ((qc / p_pa + 1.0) ** (2.0 / 7.0) - 1.0))
    return m * np.sqrt(GAMMA * R_AIR * np.asarray(T_k, float))
