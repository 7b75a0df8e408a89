"""What lies between a GPS satellite and the antenna: the errors of each pseudorange and the
masks that hide a satellite.

- Ionosphere: the broadcast (Klobuchar) model of IS-GPS-200 (sec. 20.3.3.5.2.5), L1 group delay
  from the eight broadcast coefficients, the user's latitude and longitude, the satellite's
  elevation and azimuth and the GPS time of day. The true delay is the model times
  (1 + ``residual_fraction``); the receiver removes the model, so the residual is that fraction.
- Troposphere: Saastamoinen's zenith delays (hydrostatic and wet; the standard atmosphere at the
  antenna's height and a relative humidity) mapped with the RTCA DO-229 function
  1.001 / sqrt(0.002001 + sin^2 el); true delay and correction as for the ionosphere.
- Per satellite, first-order Gauss-Markov errors (exact discretisation, stationary at the
  start): the satellite clock and the ephemeris (projected on the line of sight), slowly varying;
  multipath, correlated over seconds and growing at low elevation as 1 / sin el, like the white
  noise when ``elevation_weighting`` is on.
- Masks: the elevation mask; the airframe (a satellite below the wing plane tilted up by the
  aircraft's margin is hidden: in a bank, the low satellites on the high wing's side); sky masks
  by azimuth and elevation over a time window (terrain, buildings).
"""
from __future__ import annotations

import math

import numpy as np

from harness.layout import Mask
from harness.sensors.constellation import C_LIGHT

SEMI = math.pi                       # radians per semicircle
# broadcast ionosphere coefficients (alpha s, s/sc, s/sc^2, s/sc^3; beta s, ...): RTKLIB's default set
KLOBUCHAR_ALPHA = (0.1118e-07, -0.7451e-08, -0.5961e-07, 0.1192e-06)
KLOBUCHAR_BETA = (0.1167e+06, -0.2294e+06, -0.1311e+06, 0.1049e+07)
SIN_EL_MIN = math.sin(math.radians(2.0))     # 1 / sin el is held below 2 deg of elevation


def klobuchar_m(t_gps, lat, lon, el, az, alpha=KLOBUCHAR_ALPHA, beta=KLOBUCHAR_BETA):
    """L1 ionospheric group delay (m) of the broadcast model; angles in rad, t_gps s of week.
    Vectorised over satellites (el, az)."""
    el = np.asarray(el, float)
    az = np.asarray(az, float)
    E = el / SEMI
    psi = 0.0137 / (E + 0.11) - 0.022                          # Earth-centred angle, semicircles
    phi_i = np.clip(lat / SEMI + psi * np.cos(az), -0.416, 0.416)
    lam_i = lon / SEMI + psi * np.sin(az) / np.cos(phi_i * SEMI)
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * SEMI)     # geomagnetic latitude, semicircles
    t = np.mod(4.32e4 * lam_i + t_gps, 86400.0)                 # local time, s
    F = 1.0 + 16.0 * (0.53 - E) ** 3
    amp = np.maximum(sum(a * phi_m ** n for n, a in enumerate(alpha)), 0.0)
    per = np.maximum(sum(b * phi_m ** n for n, b in enumerate(beta)), 72000.0)
    x = 2.0 * math.pi * (t - 50400.0) / per
    day = F * (5e-9 + amp * (1.0 - x * x / 2.0 + x ** 4 / 24.0))
    return C_LIGHT * np.where(np.abs(x) < 1.57, day, F * 5e-9)


def saastamoinen_zenith_m(lat, h, humidity=0.5):
    """(hydrostatic, wet) zenith delays, m, in the standard atmosphere at height h (m) and a
    relative humidity: P in hPa, T in K, the water vapour pressure from the Magnus formula."""
    hh = max(h, 0.0)
    P = 1013.25 * (1.0 - 2.2557e-5 * hh) ** 5.2568
    T = 15.0 - 6.5e-3 * hh + 273.16
    e = 6.108 * humidity * math.exp((17.15 * T - 4684.0) / (T - 38.45))
    dry = 0.0022768 * P / (1.0 - 0.00266 * math.cos(2.0 * lat) - 0.00028 * hh / 1e3)
    wet = 0.002277 * (1255.0 / T + 0.05) * e
    return dry, wet


def tropo_mapping(el):
    """RTCA DO-229's mapping function, 1.001 / sqrt(0.002001 + sin^2 el)."""
    s = np.sin(np.asarray(el, float))
    return 1.001 / np.sqrt(0.002001 + s * s)


def tropo_m(lat, h, el, humidity=0.5):
    dry, wet = saastamoinen_zenith_m(lat, h, humidity)
    return (dry + wet) * tropo_mapping(el)


def elevation_scale(el, on):
    """1 / sin el (held below 2 deg) where elevation weighting is on, else 1."""
    if not on:
        return np.ones_like(np.asarray(el, float))
    return 1.0 / np.maximum(np.sin(el), SIN_EL_MIN)


class SatelliteErrors:
    """Per satellite (by index), Gauss-Markov clock, ephemeris and multipath errors in range (m);
    a term with a zero sigma draws nothing."""

    def __init__(self, n, dt, terms, rng):
        """terms: ((sigma, tau) of clock, ephemeris, multipath)."""
        self.rng = rng
        self.terms = [(s, math.exp(-dt / tau), s * math.sqrt(1.0 - math.exp(-2.0 * dt / tau))) for s, tau in terms]
        self.state = [rng.standard_normal(n) * s if s > 0 else np.zeros(n) for s, _ in terms]
        self.started = False

    def step(self):
        """Advance every process by one receiver interval (not before the first epoch)."""
        if self.started:
            for i, (s, phi, w) in enumerate(self.terms):
                if s > 0:
                    self.state[i] = phi * self.state[i] + w * self.rng.standard_normal(self.state[i].size)
        self.started = True

    def clock_ephemeris(self):
        return self.state[0] + self.state[1]

    def multipath(self):
        return self.state[2]


def body_elevation(u_ned, C_b_n):
    """Elevation (rad) of lines of sight (k, 3; NED unit vectors) above the body's x-y plane (the
    wing plane): asin of minus their body-axis down component."""
    u_b = u_ned @ C_b_n                                          # rows: C_b_n^T u
    return np.arcsin(np.clip(-u_b[:, 2], -1.0, 1.0))


def mask_of(el, az, t, elevation_mask, C_b_n=None, airframe_margin=None, sky_masks=()):
    """Mask (layout.Mask) per satellite above the horizon: the elevation mask first, then the
    airframe (with the true attitude C_b_n), then the sky masks (az_from, az_to, below, start,
    end; rad and s; azimuths clockwise from north, the sector from az_from to az_to)."""
    m = np.full(el.shape, int(Mask.MEASURED))
    m[el < elevation_mask] = int(Mask.ELEVATION)
    if C_b_n is not None and airframe_margin is not None:
        u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
        hidden = body_elevation(u, C_b_n) < airframe_margin
        m[(m == Mask.MEASURED) & hidden] = int(Mask.AIRFRAME)
    for a0, a1, below, start, end in sky_masks:
        if not start <= t <= end:
            continue
        full = a1 - a0 >= 2 * math.pi - 1e-9
        inside = np.ones(az.shape, bool) if full else np.mod(az - a0, 2 * math.pi) <= np.mod(a1 - a0, 2 * math.pi)
        m[(m == Mask.MEASURED) & inside & (el < below)] = int(Mask.SKY)
    return m
