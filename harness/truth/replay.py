"""Truth recorded once and replayed: a Monte Carlo campaign flies a deterministic flight once and
shares its truth rows with every run (the runs differ only in their sensor and filter seeds)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RecordedTruth:
    """Every truth row of a flight (T columns), with what the stepper asks a truth source."""
    rows: np.ndarray
    rate_hz: float
    lever_arms: tuple
    description: str
    aircraft: str
    script: object
    ended: bool          # the flight (a script) ended before duration_s


def record(sc, path):
    """Fly the scenario's truth once for its whole duration."""
    from harness.stepper import make_truth
    truth = make_truth(sc, path)
    n_total = int(np.ceil(sc.duration_s * truth.rate_hz - 1e-6)) + 1
    # the stepper's own block size, so that the rows are bit for bit those of a direct run
    block = max(1, int(round(truth.rate_hz / sc.imu.rate_hz))) * max(1, int(round(sc.imu.rate_hz)))
    blocks = [truth.initial_row()]
    ended = False
    done = 0
    while done < n_total and not ended:
        rows, ended = truth.advance(min(block, n_total - done))
        blocks.append(rows)
        done += rows.shape[0]
        if rows.shape[0] == 0:
            break
    return RecordedTruth(np.vstack(blocks), truth.rate_hz, truth.lever_arms,
                         truth.info_record(sc.duration_s).description, truth.aircraft,
                         getattr(truth, "script", None), ended)


class ReplayTruth:
    """A truth source over recorded rows: the same interface as the JSBSim and static sources."""

    def __init__(self, rec):
        self.rec = rec
        self.rate_hz = rec.rate_hz
        self.lever_arms = rec.lever_arms
        self.aircraft = rec.aircraft
        self.script = rec.script
        self._i = 1

    def info_record(self, duration_s):
        from harness.truth.record import TruthInfo
        return TruthInfo(self.rate_hz, duration_s, self.aircraft, self.rec.description)

    def initial_row(self):
        return self.rec.rows[0:1].copy()

    def advance(self, n):
        rows = self.rec.rows[self._i:self._i + n]
        self._i += rows.shape[0]
        return rows.copy(), self._i >= self.rec.rows.shape[0]
