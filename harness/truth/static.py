"""Truth for a vehicle at rest on the Earth (a lab bench): exact, no simulation.

Body axes are levelled and turned to ``truth.initial.heading_deg``. The body rate w.r.t.
inertial space is Earth rate, omega_ib_b = C_n_b omega_ie_n; the specific force is minus the
gravity (gravitation plus centrifugal) of the model the INS uses, f_ib_b = -C_n_b g_n.
"""
from __future__ import annotations

import numpy as np

from harness.ins import earth
from harness.ins.mechanization import dcm_from_euler
from harness.layout import TRUTH_F, TRUTH_W, Truth
from harness.specs import BenchSpec


class StaticTruth:
    def __init__(self, spec: BenchSpec):
        self.rate_hz = spec.rate_hz
        self.dt = 1.0 / self.rate_hz
        lat, lon, h = spec.lat, spec.lon, spec.alt
        yaw = spec.heading
        C_b_n = dcm_from_euler(0.0, 0.0, yaw)
        w_ie_n = np.array([earth.OMEGA_IE * np.cos(lat), 0.0, -earth.OMEGA_IE * np.sin(lat)])
        g_n = earth.gravity_n_py(lat, h, spec.gravity_model)
        row = np.zeros(Truth.N)
        row[Truth.LAT], row[Truth.LON], row[Truth.H] = lat, lon, h
        row[Truth.YAW] = earth.wrap_pi(yaw)
        row[TRUTH_W] = C_b_n.T @ w_ie_n
        row[TRUTH_F] = -(C_b_n.T @ g_n)
        self.row = row
        self._step = 0
        self.aircraft = "bench"
        self.lever_arms = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.script = None
        self.description = "static, at rest on the Earth"

    def initial_row(self):
        return self.row[None, :].copy()

    def advance(self, n):
        rows = np.repeat(self.row[None, :], n, axis=0)
        rows[:, Truth.T] = (self._step + 1 + np.arange(n)) * self.dt
        self._step += n
        return rows, False
