"""The autopilot's own estimate beside ours: ``autopilot_nav.csv`` and summary.json ``autopilot``.

An autopilot log (harness/flightlog) holds the estimate its own filter made in flight (PX4's
EKF2, ArduPilot's EKF, the UMN flight computer's). Its rows, on the run's clock, are written
with nav.csv's columns (no sigmas: the logs do not hold them), then ours minus theirs at their
epochs (ours interpolated between its IMU epochs; NED metres, m/s, degrees). Where the run has a
reference, both are graded against it at the same epochs, so the two figures compare like with
like.
"""
from __future__ import annotations

import numpy as np

from harness.ins.earth import ned_error_m, wrap_pi
from harness.flightlog import interp_angle
from harness.layout import ATT, POS, VEL, Nav9
from harness.outputs import files
from harness.outputs.sinks import Sink
from harness.units import RAD_TO_DEG


def errors(a, b):
    """a - b of Nav9 rows as grading.errors gives nav - truth (outputs do not import the grading):
    NED metres at b, m/s, radians wrapped."""
    d = np.empty((a.shape[0], Nav9.N))
    d[:, POS] = ned_error_m(a[:, Nav9.LAT], a[:, Nav9.LON], a[:, Nav9.H], b[:, Nav9.LAT], b[:, Nav9.LON], b[:, Nav9.H])
    d[:, VEL] = a[:, VEL] - b[:, VEL]
    d[:, ATT] = wrap_pi(a[:, ATT] - b[:, ATT])
    return d


def at_times(t, ts, rows):
    """Nav9 rows at times ``ts`` interpolated onto t (angles across the wrap; NaN outside)."""
    out = np.empty((t.size, Nav9.N))
    for i in range(Nav9.N):
        out[:, i] = interp_angle(t, ts, rows[:, i]) if i >= Nav9.ROLL else \
            np.interp(t, ts, rows[:, i], left=np.nan, right=np.nan)
    return out


class _Figures:
    """Running sums of one estimate's differences (RMS per axis, the horizontal's 95 %)."""

    def __init__(self):
        self.chunks = []

    def add(self, d):
        self.chunks.append(d)

    def block(self):
        d = np.concatenate(self.chunks) if self.chunks else np.empty((0, Nav9.N))
        out = {"epochs": 0}
        pos = np.isfinite(d[:, POS]).all(1)
        if pos.any():
            hz = np.hypot(d[pos, 0], d[pos, 1])
            out.update(epochs=int(pos.sum()), horiz_rms_m=_r(np.sqrt(np.mean(hz ** 2))),
                       horiz_95_m=_r(np.percentile(hz, 95)), horiz_max_m=_r(hz.max()),
                       vert_rms_m=_r(np.sqrt(np.mean(d[pos, 2] ** 2))))
        vel = np.isfinite(d[:, VEL]).all(1)
        if vel.any():
            out["vel_rms_mps"] = _r(np.sqrt(np.mean(np.sum(d[vel, VEL] ** 2, 1))))
        att = np.isfinite(d[:, ATT]).all(1)
        if att.any():
            a = np.degrees(d[att, ATT])
            out["att_epochs"] = int(att.sum())
            for i, name in enumerate(("roll", "pitch", "yaw")):
                out[f"{name}_rms_deg"] = _r(np.sqrt(np.mean(a[:, i] ** 2)))
            out["att_max_deg"] = _r(np.abs(a).max())
        return out


def _r(x):
    return round(float(x), 4)


class AutopilotSink(Sink):
    """``rows``: (n, 1 + Nav9.N) the autopilot's estimate on the run's clock (t, then Nav9), or
    a callable giving its rows from a row on as they come (``rows(start)``: an autopilot in the
    loop, harness/ardupilot); each chunk takes the rows up to its last epoch."""

    def __init__(self, rows, name, folder=None, reference=None, plot=False, title="", outages=()):
        self._rows, self.name = (rows if callable(rows) else (lambda start: rows[start:])), name
        self.folder, self.plot, self.title, self.outages = folder, plot and folder is not None, title, outages
        self.reference = reference     # run time -> Nav9 rows of the reference (NaN where none), or None
        self.csv = files.CsvWriter(folder / "autopilot_nav.csv", *files.FILES["autopilot_nav.csv"]) if folder is not None else None
        self.i = 0
        self.prev = None               # (t, nav, truth) of the last epoch reported
        self.diff, self.theirs, self.ours = _Figures(), _Figures(), _Figures()
        self.graded_t = []             # the times of the rows graded against the reference
        self.kept = []                 # (t, theirs, ours minus theirs): the plot's, and the figures' (the log's size)

    def write(self, rep):
        t, nav, truth = rep.t, rep.nav, rep.truth
        if self.prev is not None:
            t = np.concatenate([[self.prev[0]], t])
            nav, truth = np.vstack([self.prev[1], nav]), np.vstack([self.prev[2], truth])
        self.prev = (rep.t[-1], rep.nav[-1], rep.truth[-1])
        new = self._rows(self.i)
        rows = new[:int(np.searchsorted(new[:, 0], rep.t[-1], "right"))]
        self.i += len(rows)
        if not len(rows):
            return
        ta, theirs = rows[:, 0], rows[:, 1:]
        ours = at_times(ta, t, nav)
        d = errors(ours, theirs)
        if self.csv is not None:
            sig = np.full((ta.size, Nav9.N), np.nan)
            out = np.column_stack([files.nav_rows(ta, theirs, sig), d[:, POS.start:VEL.stop], d[:, ATT] * RAD_TO_DEG])
            self.csv.write(out)
        self.diff.add(d)
        ref = self.reference(ta) if self.reference is not None else at_times(ta, t, truth)
        graded = np.isfinite(ref[:, Nav9.LAT]) & np.isfinite(ours[:, Nav9.LAT]) & np.isfinite(theirs[:, Nav9.LAT])
        if graded.any():
            self.theirs.add(errors(theirs[graded], ref[graded]))
            self.ours.add(errors(ours[graded], ref[graded]))
            self.graded_t.append(ta[graded])
        self.kept.append((ta, theirs, d))

    def finish(self):
        block = {"name": self.name, "epochs": int(self.i), "ours_minus_theirs": self.diff.block()}
        if self.theirs.chunks:
            block["vs_reference"] = {"theirs": self.theirs.block(), "ours": self.ours.block()}
            if self.outages:
                block["vs_reference"]["outages"] = self._outages()
        return {"autopilot": block}

    def _outages(self):
        """Per GNSS outage, both estimates' horizontal error against the reference: its largest
        in the outage and at its end (the last row graded in it), m."""
        t = np.concatenate(self.graded_t)
        out = []
        for a, b in self.outages:
            inside = (t >= a) & (t <= b)
            row = {"start_s": a, "end_s": b, "rows": int(inside.sum())}
            if inside.any():
                for who, figs in (("theirs", self.theirs), ("ours", self.ours)):
                    d = np.concatenate(figs.chunks)[inside]
                    hz = np.hypot(d[:, 0], d[:, 1])
                    row[f"{who}_horiz_max_m"], row[f"{who}_horiz_end_m"] = _r(np.nanmax(hz)), _r(hz[-1])
            out.append(row)
        return out

    def close(self, summary):
        if self.csv is not None:
            self.csv.close()
        if summary is not None and self.plot and self.kept:
            from harness.outputs import plots
            (self.folder / "plots").mkdir(exist_ok=True)
            plots.autopilot_figure(self.folder / "plots" / "autopilot.png", *self.arrays(), self.name, self.outages,
                                   self.title)

    def arrays(self):
        """(t, their Nav9 rows, ours minus theirs) of the epochs compared so far."""
        if not self.kept:
            return np.empty(0), np.empty((0, Nav9.N)), np.empty((0, Nav9.N))
        return tuple(np.concatenate([k[i] for k in self.kept]) for i in range(3))
