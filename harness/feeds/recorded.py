"""A recorded feed: an IMU log used as measured (no error model added), GNSS fixes from a file
and, optionally, a reference to grade against, all on the IMU log's time base.

The run starts at the IMU epoch where the navigator can start (``start``): at the first GNSS
fix (``first_fix``), at the first fix faster than the alignment speed (``moving_fix``), or where
the reference begins (``reference``); t = 0 there. The log before the start is handed to the
navigator for levelling (``Initial.preroll_*``). Each fix lands on the first IMU epoch at or
after it, moved forward by its own velocity; outages (run time) and injected outliers apply as
for a simulated receiver.
"""
from __future__ import annotations

import numpy as np

from harness import logs
from harness.errors import ScenarioError, UserError
from harness.feeds import Chunk, Initial, place_fixes
from harness.ins import earth
from harness.layout import Fix, Nav9
from harness.sensors.gnss import Outliers, in_outage

PREROLL_EPOCHS = 3000            # IMU samples before the start kept for levelling
START_DESCRIPTION = {"moving_fix": "align (levelled, GNSS heading)", "first_fix": "gnss", "reference": "truth"}


class RecordedFeed:
    def __init__(self, imu_log, gnss_log, reference_file, *, duration, start, align_speed, chunk_s, description):
        t_raw, w, a = logs.read_imu(imu_log)
        grid, self.wm, self.am, dt, gap = logs.to_uniform(t_raw, w, a, imu_log.sampling, imu_log.rate_hz)
        self.notes = [gap] if gap else []
        self.dt = dt
        ref = logs.read_reference(reference_file) if reference_file is not None else None
        fixes = logs.read_gnss(gnss_log) if gnss_log is not None else None
        self.start_kind = start
        if start == "reference":
            if ref is None:
                raise ScenarioError("truth.file", "starting from truth needs a reference file")
            t_start = ref[0, logs.REF_T]
            self.f0 = None
        else:
            if fixes is None or not len(fixes):
                raise ScenarioError("gnss.file", "the start needs GNSS fixes (filter.init gnss or align)")
            if start == "moving_fix":
                speed = np.hypot(fixes[:, Fix.VN], fixes[:, Fix.VE])
                moving = np.flatnonzero((speed > align_speed) & (fixes[:, Fix.VALID] > 0.5))
                if moving.size == 0:
                    raise ScenarioError("filter.align_speed_mps", f"the GNSS speed never exceeds {align_speed:g} "
                                        "m/s; nothing to take the heading from")
                self.f0 = fixes[moving[0]].copy()
            else:
                self.f0 = fixes[0].copy()
            t_start = self.f0[Fix.T]
        k0 = int(np.searchsorted(grid, t_start - 1e-9))
        K = min(len(grid) - 1 - k0, int(np.floor(duration / dt + 1e-9)))
        if K < 10:
            raise UserError(f"{imu_log.file}: fewer than 10 IMU epochs after the start of the run")
        self.k0, self.n_epochs = k0, K
        self.tg = grid[k0:k0 + K + 1]
        self.reference = logs.Reference(ref) if ref is not None else None
        self.fixes, self.fix_epochs = self._place(fixes, gnss_log) if fixes is not None else (np.empty((0, Fix.N)),
                                                                                          np.empty(0, np.int64))
        self.chunk = max(1, int(round(chunk_s / dt)))
        self.has_gnss = gnss_log is not None
        self.description = description

    def _truth(self, tg):
        return self.reference.at(tg) if self.reference is not None else np.full((tg.size, Nav9.N), np.nan)

    def _place(self, fixes, spec):
        """Each fix on the first IMU epoch at or after it, moved forward by its own velocity."""
        tg, dt, K = self.tg, self.dt, self.n_epochs
        m = (fixes[:, Fix.T] > tg[0]) & (fixes[:, Fix.T] <= tg[-1])
        rows, epochs, used = [], [], set()
        outliers = Outliers(spec.outlier_every, spec.outlier_size)
        for f in fixes[m]:
            e = int(np.ceil((f[Fix.T] - tg[0]) / dt - 1e-9))
            if e < 1 or e > K or e in used:
                continue
            used.add(e)
            lead = tg[e] - f[Fix.T]
            r_n, r_e = earth.radii_vec(f[Fix.LAT])
            row = f.copy()
            row[Fix.T] = tg[e] - tg[0]
            row[Fix.VALID] = 1.0 if f[Fix.VALID] > 0.5 and not in_outage(spec.outages, row[Fix.T]) else 0.0
            row[Fix.LAT] = f[Fix.LAT] + f[Fix.VN] * lead / (r_n + f[Fix.H])
            row[Fix.LON] = f[Fix.LON] + f[Fix.VE] * lead / ((r_e + f[Fix.H]) * np.cos(f[Fix.LAT]))
            row[Fix.H] = f[Fix.H] - f[Fix.VD] * lead
            rows.append(outliers.apply(row))
            epochs.append(e)
        return (np.array(rows) if rows else np.empty((0, Fix.N))), np.array(epochs, np.int64)

    def initial(self):
        k0 = self.k0
        fix = None
        if self.f0 is not None:
            fix = self.f0.copy()
            fix[Fix.T] = 0.0
        lo = max(0, k0 - PREROLL_EPOCHS)
        return Initial(truth=self._truth(self.tg[:1])[0], w=self.wm[k0].copy(), f=self.am[k0].copy(), fix=fix,
                       preroll_w=self.wm[lo:k0 + 1], preroll_f=self.am[lo:k0 + 1])

    def chunks(self):
        k0, dt = self.k0, self.dt
        for k in range(0, self.n_epochs, self.chunk):
            c = min(self.chunk, self.n_epochs - k)
            sel = (self.fix_epochs >= k + 1) & (self.fix_epochs <= k + c)
            fixes = self.fixes[sel]
            yield Chunk(k0=k, t=(k + 1 + np.arange(c)) * dt, dtheta=self.wm[k0 + k:k0 + k + c] * dt,
                        dv=self.am[k0 + k:k0 + k + c] * dt, truth=self._truth(self.tg[k + 1:k + 1 + c]),
                        fixes=fixes, fix_at=place_fixes(fixes, self.fix_epochs[sel] - (k + 1), c))

    def warnings(self):
        return list(self.notes)

    def summary(self):
        s = {"recorded": {"imu_rate_hz": round(1.0 / self.dt, 6), "start_gps_s": float(self.tg[0]),
                          "init": START_DESCRIPTION[self.start_kind]}}
        if self.has_gnss:
            s["gnss"] = {"mode": "file", "fixes": int(len(self.fixes))}
        return s
