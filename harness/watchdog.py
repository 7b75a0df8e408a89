"""The consistency watchdog: a run that is wrong says so while it is graded.

Three statistics are watched over sliding windows against their chi-square bounds:

- **NIS**: the last ``NIS_UPDATES`` GNSS updates (used or rejected by the gate): their NIS sum
  against the 99.9 % quantile of chi-square with the sum of their degrees of freedom (updates
  are independent when the filter is consistent);
- **gate rejections**: more than ``REJECT_FRACTION`` of those updates rejected (a 99.99 % gate
  rejects one in ten thousand of a consistent filter's);
- **NEES** (where there is a reference): its mean over the last ``WINDOW_S`` seconds, in bins
  of ``BIN_S``, against the 99.9 % quantile of a *single* chi-square epoch of its degrees of
  freedom: consecutive epochs are correlated over the filter's time constants, so the window
  is given no more credit than one epoch (a mean above it means every epoch of the window was
  in the tail).

Each excursion is one episode, from the first window above its bound to the first back under
it, and one warning naming the window, the figure, its bound and the keys most likely wrong;
summary.json ``watchdog`` lists the episodes. Over-confidence is what is watched: a filter
whose sigmas are too large is safe, if wasteful (its NEES is in summary.json).
"""
from __future__ import annotations

from collections import deque

import numpy as np

from harness.layout import Innov

NIS_UPDATES = 30
REJECT_FRACTION = 0.2
WINDOW_S = 60.0
BIN_S = 10.0
P_BOUND = 0.999
MAX_LISTED = 3             # episodes warned per statistic; the rest counted in the last warning


def _chi2_upper(dof):
    from scipy.special import chdtri
    return float(chdtri(dof, 1.0 - P_BOUND))


class _Episodes:
    """Start and end of the excursions of one statistic."""

    def __init__(self, kind):
        self.kind = kind
        self.open = None           # [start_s, end_s, worst value, its bound]
        self.done = []

    def see(self, t0, t1, value, bound):
        if value > bound:
            if self.open is None:
                self.open = [t0, t1, value, bound]
            else:
                self.open[1] = t1
                if value / bound > self.open[2] / self.open[3]:
                    self.open[2], self.open[3] = value, bound
        elif self.open is not None:
            self.done.append(self.open)
            self.open = None

    def close(self):
        if self.open is not None:
            self.done.append(self.open)
            self.open = None
        return self.done


class Watchdog:
    """Fed every report of a run (``add``); ``finish`` gives its warnings and summary block.
    ``recorded``: the run reads a log (the likely causes named differ from a simulation's)."""

    def __init__(self, recorded, faulted=False):
        self.recorded = recorded
        self.faulted = faulted          # faults were injected (gnss.faults, imu.faults): they come first
        self.nis = deque(maxlen=NIS_UPDATES)       # (t, nis, dof, rejected)
        self.ep = {k: _Episodes(k) for k in ("nis", "rejections", "nees")}
        self.bins = deque()                         # (bin index, NEES sum, count, dof)
        self.cur = None                             # the bin being filled: [index, sum, count, dof]
        self.bounds = {}

    def _bound(self, dof):
        if dof not in self.bounds:
            self.bounds[dof] = _chi2_upper(dof)
        return self.bounds[dof]

    def add(self, rep):
        if rep.innov is not None and len(rep.innov):
            for row in rep.innov:
                if np.isfinite(row[Innov.NIS]) and np.isfinite(row[Innov.DOF]) and row[Innov.DOF] > 0:
                    self.nis.append((row[Innov.T], row[Innov.NIS], int(row[Innov.DOF]), row[Innov.USED] < 0.5))
                    if len(self.nis) == NIS_UPDATES:
                        self._see_nis()
        if rep.has_cov:
            ok = np.isfinite(rep.nees) & (rep.nees_dof > 0)
            if ok.any():                            # a chunk spans one bin or two: sums per bin at once
                idx = np.floor(rep.t[ok] / BIN_S).astype(np.int64)
                bins, first = np.unique(idx, return_index=True)
                sums = np.add.reduceat(rep.nees[ok], first)
                counts = np.diff(np.append(first, idx.size))
                dofs = rep.nees_dof[ok][first]
                for b, v, n, d in zip(bins, sums, counts, dofs):
                    if self.cur is None or b != self.cur[0]:
                        self._close_bin()
                        self.cur = [int(b), 0.0, 0, int(d)]
                    self.cur[1] += float(v)
                    self.cur[2] += int(n)

    def _see_nis(self):
        t0, t1 = self.nis[0][0], self.nis[-1][0]
        s = sum(x[1] for x in self.nis)
        dof = sum(x[2] for x in self.nis)
        self.ep["nis"].see(t0, t1, s / len(self.nis), self._bound(dof) / len(self.nis))
        rej = sum(1 for x in self.nis if x[3])
        self.ep["rejections"].see(t0, t1, rej / len(self.nis), REJECT_FRACTION)

    def _close_bin(self):
        if self.cur is None:
            return
        self.bins.append(tuple(self.cur))
        self.cur = None
        n_bins = int(round(WINDOW_S / BIN_S))
        while len(self.bins) > n_bins or (self.bins and self.bins[-1][0] - self.bins[0][0] >= n_bins):
            self.bins.popleft()
        if len(self.bins) == n_bins:
            dof = self.bins[-1][3]
            same = [b for b in self.bins if b[3] == dof]
            mean = sum(b[1] for b in same) / max(sum(b[2] for b in same), 1)
            self.ep["nees"].see(self.bins[0][0] * BIN_S, (self.bins[-1][0] + 1) * BIN_S, mean, self._bound(dof))

    def finish(self):
        """(warnings, summary.json's ``watchdog`` block)."""
        self._close_bin()
        causes = ("likely wrong: imu.units (rate or accel), imu.mounting_rpy_deg, imu.time_offset_s or the time "
                  "systems, the lever arms, or the noise the filter is told (imu.gyro/accel, gnss sigmas)"
                  if self.recorded else
                  "likely: the filter's belief (filter.imu, filter.q_scale) or errors it does not model "
                  "(correlated GNSS errors: multipath, satellite clock and ephemeris, gnss.*_gm_*)")
        if self.faulted:
            causes = "likely: the faults injected (gnss.faults, imu.faults; faults.csv), else " + causes[len("likely: "):]
        what = {"nis": lambda v, b: f"GNSS updates over-confident (mean NIS per update {v:.3g} over {NIS_UPDATES} "
                                    f"updates, {100 * P_BOUND:g} % bound {b:.3g})",
                "rejections": lambda v, b: f"GNSS updates rejected by the gate ({v * NIS_UPDATES:.0f} of "
                                           f"{NIS_UPDATES} in a row, more than {100 * b:g} %)",
                "nees": lambda v, b: f"estimate over-confident, its errors beyond its sigmas (mean NEES {v:.3g} "
                                     f"over {WINDOW_S:g} s, {100 * P_BOUND:g} % bound of one epoch {b:.3g})"}
        warnings, block = [], {"nis_updates": NIS_UPDATES, "nees_window_s": WINDOW_S, "p_bound": P_BOUND,
                               "episodes": []}
        for kind, ep in self.ep.items():
            done = ep.close()
            for i, (t0, t1, v, b) in enumerate(done):
                block["episodes"].append({"kind": kind, "start_s": round(float(t0), 3), "end_s": round(float(t1), 3),
                                          "worst": round(float(v), 4), "bound": round(float(b), 4)})
                if i < MAX_LISTED:
                    more = (f" ({len(done) - MAX_LISTED} more such episodes)" if i == MAX_LISTED - 1
                            and len(done) > MAX_LISTED else "")
                    warnings.append(f"consistency: at {t0:.1f}-{t1:.1f} s {what[kind](v, b)}; {causes}{more}")
        return warnings, block
