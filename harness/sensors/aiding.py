"""The aiding sensors of an aircraft: barometric altimeter, magnetometer, air data. Each turns the
truth at the CG (where JSBSim gives the air) into what the sensor outputs, sampled at its rate
on the IMU's epochs (every ``every``-th), with its own seeded error process.

- Barometric altimeter: static pressure, through a first-order lag (the port and tubing) at the
  IMU rate, plus a bias, a Gauss-Markov drift (the weather's change, exact discretisation),
  white noise, then quantization; the pressure altitude is the standard day's height of the
  measured pressure (atmosphere.py), so a non-standard day shows as it does in reality.
- Magnetometer: the World Magnetic Model's field at the position and date (magfield.py),
  rotated into body axes by the true attitude, then soft iron (I + S), the sensor's
  misalignment, hard iron and white noise (gauss, body axes).
- Air data: calibrated airspeed (taken as indicated: no position error), angle of attack and
  sideslip through a lag, with bias, a scale factor on the airspeed and white noise; the true
  airspeed is what an air-data computer makes of the measured one with the static pressure
  and temperature.

``air_from_truth`` gives the air of a source that has none of its own (a bench, a trajectory
file): the standard atmosphere of the day and still air.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from harness.ins.mechanization import dcm_from_euler
from harness.layout import AIR_WIND, Air, AirRow, BaroRow, MagRow, Truth
from harness.sensors import atmosphere

AIRSPEED_MIN_MPS = 10.0          # below it a pitot reads nothing a filter can use (at rest, taxiing)


@njit(cache=True)
def lag_into(x, a, state):
    """First-order lag over the rows of x (c, n) in place: y_k = y_k-1 + a (x_k - y_k-1), with
    a = 1 - exp(-dt / tau); ``state`` (n,) holds y across chunks (NaN: start at x)."""
    for k in range(x.shape[0]):
        for i in range(x.shape[1]):
            if math.isnan(state[i]):
                state[i] = x[k, i]
            state[i] += a * (x[k, i] - state[i])
            x[k, i] = state[i]


def _lag_factor(lag_s, dt):
    return 1.0 if lag_s <= 0 else 1.0 - math.exp(-dt / lag_s)


def _euler_dcm(att):
    """(c, 3, 3) body-to-NED rotations of rows of roll, pitch, yaw."""
    return dcm_from_euler(att[:, 0], att[:, 1], att[:, 2])


def air_from_truth(rows, delta_t=0.0, p_sl=atmosphere.P_SL_PA):
    """The air (layout.Air) of truth rows (layout.Truth) in the standard atmosphere of the day,
    in still air: the airspeed is the ground velocity, seen in body axes."""
    c = rows.shape[0]
    air = np.zeros((c, Air.N))
    T, p = atmosphere.temperature_pressure(rows[:, Truth.H], delta_t, p_sl)
    air[:, Air.T], air[:, Air.P], air[:, Air.RHO] = T, p, atmosphere.density(T, p)
    C = _euler_dcm(rows[:, Truth.ROLL:Truth.YAW + 1])
    vb = np.einsum("kji,kj->ki", C, rows[:, Truth.VN:Truth.VD + 1])
    tas = np.linalg.norm(vb, axis=1)
    air[:, Air.TAS] = tas
    air[:, Air.CAS] = atmosphere.calibrated_airspeed(tas, T, p)
    moving = tas > 1e-9
    air[:, Air.ALPHA] = np.where(moving, np.arctan2(vb[:, 2], vb[:, 0]), 0.0)
    air[:, Air.BETA] = np.where(moving, np.arcsin(np.clip(vb[:, 1] / np.where(moving, tas, 1.0), -1, 1)), 0.0)
    return air


class _Sampled:
    """A sensor sampled on every ``every``-th IMU epoch."""

    def __init__(self, rate_hz, dt, rng):
        self.every = max(1, int(round(1.0 / (rate_hz * dt))))
        self.dt = dt
        self.rng = rng

    def due(self, k, c):
        """Indices j of a chunk's epochs k+1 .. k+c that are sample epochs."""
        first = (-(k + 1)) % self.every
        return np.arange(first, c, self.every)


class Barometer(_Sampled):
    """``spec``: specs.BaroSpec."""

    def __init__(self, spec, dt, rng):
        super().__init__(spec.rate_hz, dt, rng)
        self.spec = spec
        self.a = _lag_factor(spec.lag_s, dt)
        self.state = np.full(1, np.nan)
        self.phi = math.exp(-self.every * dt / spec.drift_tau_s)
        self.drift = rng.standard_normal() * spec.drift_sigma_pa

    def measure(self, k, t, truth, air):
        """(rows (m, BaroRow), their epoch indices) of a chunk: ``truth`` (c, Truth) and ``air``
        (c, Air) at the sensor."""
        s = self.spec
        p = air[:, Air.P:Air.P + 1].copy()
        lag_into(p, self.a, self.state)
        j = self.due(k, t.size)
        m = j.size
        rows = np.empty((m, BaroRow.N))
        q = self.rng.standard_normal((m, 2))
        drift = np.empty(m)
        w = s.drift_sigma_pa * math.sqrt(1.0 - self.phi * self.phi)
        for i in range(m):
            self.drift = self.phi * self.drift + w * q[i, 0]
            drift[i] = self.drift
        meas = p[j, 0] + s.bias_pa + drift + s.noise_pa * q[:, 1]
        if s.quantization_pa > 0:
            meas = np.round(meas / s.quantization_pa) * s.quantization_pa
        rows[:, BaroRow.T] = t[j]
        rows[:, BaroRow.PRESSURE] = meas
        rows[:, BaroRow.ALT] = atmosphere.pressure_altitude(meas)
        rows[:, BaroRow.TRUE_PRESSURE] = air[j, Air.P]
        rows[:, BaroRow.TRUE_HEIGHT] = truth[j, Truth.H]
        rows[:, BaroRow.TEMPERATURE] = air[j, Air.T]
        return rows, j


class Magnetometer(_Sampled):
    """``spec``: specs.MagSpec; ``field``: magfield.EarthField at the scenario's date."""

    def __init__(self, spec, dt, rng, field):
        super().__init__(spec.rate_hz, dt, rng)
        self.spec = spec
        self.field = field
        mis = dcm_from_euler(*spec.misalignment)            # sensor axes -> body axes
        self.M = (np.eye(3) + np.asarray(spec.soft_iron)) @ mis.T
        self.hard = np.asarray(spec.hard_iron, float)

    def measure(self, k, t, truth, air):
        j = self.due(k, t.size)
        m = j.size
        rows = np.empty((m, MagRow.N))
        rows[:, MagRow.T] = t[j]
        C = _euler_dcm(truth[j, Truth.ROLL:Truth.YAW + 1])
        for i, jj in enumerate(j):
            n, e, d = self.field.near(t[jj], truth[jj, Truth.LAT], truth[jj, Truth.LON], truth[jj, Truth.H])
            rows[i, MagRow.TRUE_MX:MagRow.TRUE_MZ + 1] = C[i].T @ (n, e, d)
            rows[i, MagRow.DECLINATION] = math.atan2(e, n)
            rows[i, MagRow.INCLINATION] = math.atan2(d, math.hypot(n, e))
        true_b = rows[:, MagRow.TRUE_MX:MagRow.TRUE_MZ + 1]
        rows[:, MagRow.MX:MagRow.MZ + 1] = (true_b @ self.M.T + self.hard
                                            + self.spec.noise * self.rng.standard_normal((m, 3)))
        return rows, j


class AirData(_Sampled):
    """``spec``: specs.AirdataSpec."""

    def __init__(self, spec, dt, rng):
        super().__init__(spec.rate_hz, dt, rng)
        self.spec = spec
        self.a = _lag_factor(spec.lag_s, dt)
        self.state = np.full(3, np.nan)

    def measure(self, k, t, truth, air):
        s = self.spec
        x = air[:, [Air.CAS, Air.ALPHA, Air.BETA]].copy()
        lag_into(x, self.a, self.state)
        j = self.due(k, t.size)
        m = j.size
        q = self.rng.standard_normal((m, 3))
        rows = np.empty((m, AirRow.N))
        rows[:, AirRow.T] = t[j]
        ias = np.maximum(x[j, 0] * (1.0 + s.airspeed_scale) + s.airspeed_bias + s.airspeed_noise * q[:, 0], 0.0)
        rows[:, AirRow.IAS] = ias
        rows[:, AirRow.TAS] = atmosphere.true_airspeed(ias, air[j, Air.T], air[j, Air.P])
        rows[:, AirRow.ALPHA] = x[j, 1] + s.alpha_bias + s.angle_noise * q[:, 1]
        rows[:, AirRow.BETA] = x[j, 2] + s.beta_bias + s.angle_noise * q[:, 2]
        if not s.vanes:                          # a pitot alone (the draws are made all the same: same bytes)
            rows[:, AirRow.ALPHA] = rows[:, AirRow.BETA] = np.nan
        rows[:, AirRow.TRUE_IAS] = air[j, Air.CAS]
        rows[:, AirRow.TRUE_TAS] = air[j, Air.TAS]
        rows[:, AirRow.TRUE_ALPHA] = air[j, Air.ALPHA]
        rows[:, AirRow.TRUE_BETA] = air[j, Air.BETA]
        rows[:, AirRow.WIND_N:AirRow.WIND_D + 1] = air[j][:, AIR_WIND]
        return rows, j
