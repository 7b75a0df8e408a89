"""Pacing a run against the wall clock: ``--realtime X``."""
from __future__ import annotations

import time


class Pacer:
    """Holds sends to ``realtime`` x real time against time.monotonic; measures lateness."""

    def __init__(self, realtime):
        self.x = realtime or 0.0
        self.t0 = time.monotonic()
        self.late_max = 0.0
        self.late_sum = 0.0
        self.n = 0

    def wait(self, t_sim):
        if self.x <= 0:
            return
        target = self.t0 + t_sim / self.x
        now = time.monotonic()
        if now < target:
            time.sleep(target - now)
        else:
            late = now - target
            self.late_max = max(self.late_max, late)
            self.late_sum += late
        self.n += 1
