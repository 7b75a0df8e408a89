"""Truth for a vehicle at rest on the Earth (a lab bench): exact, no simulation.

Body axes are levelled and turned to ``truth.initial.heading_deg``. The body rate w.r.t.
inertial space is Earth rate, omega_ib_b = C_n_b omega_ie_n; the specific force is minus the
gravity (gravitation plus centrifugal) of the model the INS uses, f_ib_b = -C_n_b g_n.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from harness.ins import earth
from harness.truth.record import T, TruthInfo
from harness.units import DEG_TO_RAD


class StaticTruth:
    def __init__(self, sc, scenario_path):
        ini = sc.truth.initial
        self.rate_hz = sc.truth.rate_hz
        self.dt = 1.0 / self.rate_hz
        lat, lon, h = ini.lat_deg * DEG_TO_RAD, ini.lon_deg * DEG_TO_RAD, ini.alt_m
        yaw = ini.heading_deg * DEG_TO_RAD
        C_b_n = Rotation.from_euler("ZYX", [yaw, 0.0, 0.0]).as_matrix()
        w_ie_n = np.array([earth.OMEGA_IE * np.cos(lat), 0.0, -earth.OMEGA_IE * np.sin(lat)])
        g_n = earth.gravity_n_py(lat, h, earth.GRAVITY_MODELS[sc.ins.gravity_model])
        row = np.zeros(T.N)
        row[T.LAT], row[T.LON], row[T.H] = lat, lon, h
        row[T.YAW] = (yaw + np.pi) % (2 * np.pi) - np.pi
        row[T.W] = C_b_n.T @ w_ie_n
        row[T.F] = -(C_b_n.T @ g_n)
        self.row = row
        self._step = 0
        self.aircraft = "bench"
        self.lever_arms = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.script = None

    def info_record(self, duration_s):
        return TruthInfo(self.rate_hz, duration_s, "bench", "static, at rest on the Earth")

    def initial_row(self):
        return self.row[None, :].copy()

    def advance(self, n):
        rows = np.repeat(self.row[None, :], n, axis=0)
        rows[:, T.T] = (self._step + 1 + np.arange(n)) * self.dt
        self._step += n
        return rows, False
