"""Injected faults (``gnss.faults``, ``imu.faults``): what the sensor models add to their
measurements, and the record of it (faults.csv: the time, the fault's index in summary.json's
``faults`` list and the error it added at that sample).

- Pseudoranges, per satellite: a step of ``size_m``, or a ramp growing at ``rate_mps`` from
  ``start_s``; a receiver clock jump of ``size_m`` on every pseudorange. The pseudorange rates
  are left as they are (a ramp in the code, not in the carrier: what a slowly drifting clock
  or a multipath build-up looks like to a receiver that smooths neither).
- IMU, per axis of the gyros or the accelerometers, on the increments: a bias step of ``size``
  (rad/s, m/s^2), the output stuck at its last value before ``start_s``, a spike of ``size``
  on one sample every ``period_s``, a scale change (the output times 1 + ``size``).
Each is active for start_s <= t <= end_s (t: the measurement's time; an increment's is the end
of its interval).
"""
from __future__ import annotations

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}


def injected(sc):
    """Whether a scenario injects any fault (gnss.faults with GNSS on, imu.faults)."""
    return bool(sc.imu.faults or (sc.gnss.enabled and sc.gnss.faults))


def describe(gnss_faults, imu_faults):
    """summary.json's ``faults`` list: each fault as configured, in faults.csv's index order
    (the GNSS ones first)."""
    out = []
    for f in gnss_faults:
        d = {"sensor": "gnss", "kind": f.kind, "start_s": f.start_s, "end_s": f.end_s}
        if f.prn is not None:
            d["prn"] = f.prn
        d.update({"rate_mps": f.rate_mps} if f.kind == "ramp" else {"size_m": f.size_m})
        out.append(d)
    for f in imu_faults:
        d = {"sensor": f.sensor, "axis": f.axis, "kind": f.kind, "start_s": f.start_s, "end_s": f.end_s}
        if f.kind != "stuck":
            d["size"] = f.size
        if f.kind == "spikes":
            d["period_s"] = f.period_s
        out.append(d)
    return out


class Record:
    """faults.csv's rows as they are made, taken by the feed once per chunk."""

    def __init__(self):
        self.rows = []

    def add(self, t, index, error):
        self.rows.append(np.column_stack([np.broadcast_to(t, np.shape(error)), np.full(np.shape(error), index),
                                          error]))

    def take(self):
        out = np.vstack(self.rows) if self.rows else None
        self.rows = []
        return out


class PseudorangeFaults:
    """The errors of ``gnss.faults`` on the pseudoranges of one epoch."""

    def __init__(self, faults, record):
        self.faults = list(faults)
        self.record = record

    def add(self, t, prn, pr):
        """Add the active faults at time t to the pseudoranges ``pr`` of the satellites ``prn``
        (in place; NaN, unmeasured, stay NaN); a fault on a satellite not measured adds nothing."""
        for i, f in enumerate(self.faults):
            if not f.start_s <= t <= f.end_s:
                continue
            e = f.rate_mps * (t - f.start_s) if f.kind == "ramp" else f.size_m
            hit = np.isfinite(pr) if f.kind == "clock_jump" else (prn == f.prn) & np.isfinite(pr)
            if hit.any():
                pr[hit] += e
                self.record.add(t, i, np.array([e]))


class ImuFaults:
    """The errors of ``imu.faults`` on a chunk's increments (rad, m/s per interval of ``dt``)."""

    def __init__(self, faults, dt, record, first_index=0):
        self.faults = list(faults)
        self.dt = dt
        self.record = record
        self.first = first_index
        self.held = [None] * len(self.faults)      # stuck: the last increment before its start
        self.prev = np.zeros((2, 3))                # the previous chunk's last increments

    def apply(self, t, dth, dv):
        """Add the active faults to the increments at times t (in place)."""
        if t.size == 0:
            return
        for i, f in enumerate(self.faults):
            a, c = AXES[f.axis], (dth if f.sensor == "gyro" else dv)
            on = (t >= f.start_s - 1e-9) & (t <= f.end_s + 1e-9)
            if not on.any():
                continue
            x = c[on, a]
            if f.kind == "step":
                y = x + f.size * self.dt
            elif f.kind == "scale":
                y = x * (1.0 + f.size)
            elif f.kind == "spikes":
                k = np.rint((t[on] - f.start_s) / f.period_s)
                y = x + np.where(np.abs(t[on] - f.start_s - k * f.period_s) < 0.5 * self.dt, f.size * self.dt, 0.0)
            else:                                    # stuck
                if self.held[i] is None:
                    j = int(np.argmax(on))
                    self.held[i] = c[j - 1, a] if j > 0 else self.prev[0 if f.sensor == "gyro" else 1, a]
                y = np.full(x.size, self.held[i])
            e = y - x
            c[on, a] = y
            self.record.add(t[on], self.first + i, e / self.dt)
        self.prev[0], self.prev[1] = dth[-1], dv[-1]
