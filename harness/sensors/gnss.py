"""GNSS position/velocity solution model: truth at the antenna plus white errors per NED axis."""
from __future__ import annotations

import numpy as np

from harness.ins import earth


class GnssPv:
    def __init__(self, cfg, rng):
        self.cfg = cfg
        self.rng = rng
        self.sig_pos = np.asarray(cfg.pos_sigma_m, float)
        self.sig_vel = np.asarray(cfg.vel_sigma_mps, float)

    def valid(self, t):
        return not any(o.start_s <= t <= o.end_s for o in self.cfg.outages)

    def measure(self, t, truth9):
        """One fix: (valid, lat, lon, h, vN, vE, vD) in rad, m, m/s."""
        dp = self.rng.standard_normal(3) * self.sig_pos
        dvel = self.rng.standard_normal(3) * self.sig_vel
        r_n, r_e = earth.radii_vec(truth9[0])
        lat = truth9[0] + dp[0] / (r_n + truth9[2])
        lon = truth9[1] + dp[1] / ((r_e + truth9[2]) * np.cos(truth9[0]))
        h = truth9[2] - dp[2]
        return (1.0 if self.valid(t) else 0.0, lat, lon, h, *(truth9[3:6] + dvel))
