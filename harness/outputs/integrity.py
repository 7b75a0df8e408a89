"""Integrity of a run: ``integrity.csv``, ``faults.csv``, summary.json ``integrity`` and
``faults``, and ``plots/stanford.png``.

The rows (layout.Integ) are the receiver's snapshot RAIM/FDE (gnss.mode pseudorange) or, with
``filter.integrity: innovation`` on a tight filter, the filter's own monitor; the errors against
the protection levels are then the estimate's (the grading's at the fix epochs: NED at the IMU),
and the receiver's figures are kept beside them (``integrity.receiver``).
"""
from __future__ import annotations

import numpy as np

from harness import integrity
from harness.layout import FAULT_COLS, INTEGRITY_COLS, Integ
from harness.outputs import files
from harness.outputs.sinks import Sink

FAULT_FMT = ("%.4f", "%d", "%.6g")


class IntegritySink(Sink):
    def __init__(self, spec, source, mode, gnss_faults=(), fault_list=(), folder=None, plot=False, title=""):
        self.spec, self.source, self.mode = spec, source, mode     # source: "receiver" | "filter"
        self.gnss_faults, self.fault_list = tuple(gnss_faults), list(fault_list)
        self.folder, self.plot, self.title = folder, plot and folder is not None, title
        self.kept, self.receiver = [], []
        self.faults = (files.CsvWriter(folder / "faults.csv", FAULT_COLS, FAULT_FMT)
                       if folder is not None and self.fault_list else None)
        self.applied = np.zeros(len(self.fault_list), np.int64)     # faults.csv's rows per fault

    t_end = 0.0

    def write(self, rep):
        if rep.size:
            self.t_end = float(rep.t[-1])
        if rep.integrity is not None and len(rep.integrity):
            self.receiver.append(rep.integrity)
        if self.source == "filter" and rep.nav_integrity is not None and len(rep.nav_integrity):
            rows = rep.nav_integrity.copy()
            k = np.searchsorted(rep.t, rows[:, Integ.T] - 1e-9)
            rows[:, Integ.HPE] = np.hypot(rep.err[k, 0], rep.err[k, 1])
            rows[:, Integ.VPE] = np.abs(rep.err[k, 2])
            self.kept.append(rows)
        if rep.faults is not None and len(rep.faults):
            self.applied += np.bincount(rep.faults[:, 1].astype(np.int64), minlength=self.applied.size)
            if self.faults is not None:
                self.faults.write(rep.faults)

    open = write

    def rows(self):
        parts = self.kept if self.source == "filter" else self.receiver
        return np.concatenate(parts) if parts else np.empty((0, Integ.N))

    def finish(self):
        out = {"warnings": []}
        if self.fault_list:
            out["faults"] = [dict(f, applied_samples=int(n)) for f, n in zip(self.fault_list, self.applied)]
            n_gnss = sum(f["sensor"] == "gnss" for f in self.fault_list)
            for i, f in enumerate(self.fault_list):
                if self.applied[i]:
                    continue
                key = f"gnss.faults[{i}]" if i < n_gnss else f"imu.faults[{i - n_gnss}]"
                if f["start_s"] >= self.t_end:
                    why = f"starts at {f['start_s']:g} s, after the run's end ({self.t_end:g} s)"
                elif i < n_gnss:
                    why = (f"PRN {f['prn']} was not measured" if "prn" in f else "no satellite was measured") + \
                        f" from {f['start_s']:g} to {f['end_s']:g} s (gnss_raw.csv lists the satellites measured)"
                else:
                    why = f"no sample from {f['start_s']:g} to {f['end_s']:g} s"
                out["warnings"].append(f"{key}: {why}: nothing was injected")
        if self.spec is None:                      # (faults without a monitor: a pv receiver's run)
            return out
        rows = self.rows()
        block = {"source": self.source, "mode": self.mode, **integrity.figures(rows, self.spec, self.gnss_faults)}
        if self.source == "filter":
            rec = np.concatenate(self.receiver) if self.receiver else None
            block["receiver"] = integrity.figures(rec, self.spec, self.gnss_faults)
        out["integrity"] = block
        out["warnings"] += self._warnings(block)
        return out

    def _warnings(self, block):
        """Misleading information without an injected fault: the protection levels are built on
        error models the run's errors do not follow (a believed sigma below the true one)."""
        if self.fault_list or not block.get("misleading_epochs"):
            return []
        who = "the receiver's pseudorange variances" if self.source == "receiver" else "the filter's covariance"
        return [f"integrity: {block['misleading_epochs']} of {block['epochs']} epochs with the error beyond its "
                f"protection level and no alarm, without any injected fault: {who} is optimistic for this run's "
                "errors (gnss.pseudorange terms the receiver does not report, or the filter's tuning)"]

    def close(self, summary):
        if self.faults is not None:
            self.faults.close()
        if summary is None or self.folder is None or self.spec is None:
            return
        rows = self.rows()
        files.write_atomic(self.folder / "integrity.csv", csv_text(rows))
        if self.plot and len(rows):
            from harness.outputs import plots
            (self.folder / "plots").mkdir(exist_ok=True)
            plots.stanford(self.folder / "plots" / "stanford.png", rows, self.spec.alert_h, self.title)


def csv_text(rows):
    """integrity.csv: its columns (layout.INTEGRITY_COLS), the excluded PRNs joined by ';'."""
    lines = [",".join(INTEGRITY_COLS)]
    for r in rows:
        excl = ";".join(str(p) for p in integrity.prns_of(r[Integ.EXCLUDED]))
        f = [_num(r[Integ.T], 4), _num(r[Integ.HPL], 3), _num(r[Integ.VPL], 3), _num(r[Integ.HPE], 3),
             _num(r[Integ.VPE], 3), "%d" % r[Integ.ALARM], excl, "%d" % r[Integ.SATS], _num(r[Integ.TEST], 4),
             _num(r[Integ.THRESHOLD], 4), "%d" % r[Integ.DETECTED]]
        lines.append(",".join(f))
    return "\n".join(lines) + "\n"


def _num(x, digits):
    if not np.isfinite(x):
        return "" if np.isnan(x) else "inf"
    return f"{x:.{digits}f}"
