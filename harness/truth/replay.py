"""Truth recorded once and replayed: a Monte Carlo campaign flies a deterministic flight once and
shares its truth rows with every run (the runs differ only in their sensor and filter seeds);
trajectory files become truth the same way (truth/trajectory.py)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RecordedTruth:
    """Every truth row of a flight (layout.Truth), with what a truth source says of itself."""
    rows: np.ndarray
    rate_hz: float
    lever_arms: tuple
    description: str
    aircraft: str
    script: object
    ended: bool          # the flight (a script) ended before the duration asked
    warnings: tuple = ()  # where the flight was not what was asked
    marks: tuple = ()     # (t s, manoeuvre index) where each manoeuvre began (a JSBSim flight's)
    leg_rows: object = None   # per row, the leg of the desired path flown (truth/path.py), or None
    legs: tuple = ((), ())    # the plan's legs (truth/path.legs)


def record(source, duration_s, block):
    """Fly a truth source once for ``duration_s``, in blocks of ``block`` steps (the feed's own
    block size, so that the rows are bit for bit those of a direct run)."""
    n_total = int(np.ceil(duration_s * source.rate_hz - 1e-6)) + 1
    blocks = [source.initial_row()]
    legs = []
    ended = False
    done = 0
    while done < n_total and not ended:
        rows, ended = source.advance(min(block, n_total - done))
        blocks.append(rows)
        if getattr(source, "leg_rows", None) is not None:
            legs.append(source.leg_rows.copy())
        done += rows.shape[0]
        if rows.shape[0] == 0:
            break
    notes = source.warnings() if hasattr(source, "warnings") else []
    return RecordedTruth(np.vstack(blocks), source.rate_hz, source.lever_arms, source.description,
                         source.aircraft, getattr(source, "script", None), ended, tuple(notes),
                         tuple(getattr(source, "marks", ())), np.concatenate(legs) if legs else None,
                         getattr(source, "legs", ((), ())))


class ReplayTruth:
    """A truth source over recorded rows: the same interface as the JSBSim and static sources."""

    def __init__(self, rec):
        self.rec = rec
        self.rate_hz = rec.rate_hz
        self.lever_arms = rec.lever_arms
        self.aircraft = rec.aircraft
        self.script = rec.script
        self.description = rec.description
        self.marks = list(rec.marks)
        self.legs = rec.legs
        self.leg_rows = None
        self._i = 1

    def warnings(self):
        return list(self.rec.warnings)

    def initial_row(self):
        return self.rec.rows[0:1].copy()

    def advance(self, n):
        rows = self.rec.rows[self._i:self._i + n]
        if self.rec.leg_rows is not None:           # (its rows from the second on: the first is the start's)
            self.leg_rows = self.rec.leg_rows[self._i - 1:self._i - 1 + rows.shape[0]]
        self._i += rows.shape[0]
        return rows.copy(), self._i >= self.rec.rows.shape[0]
