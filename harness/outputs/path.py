"""Path errors' figures and files: path.csv, summary.json ``path``, the per-window ``path`` figures.

The errors themselves are graded in the loop (truth/path.py ``errors``: TSE, NSE and FTE, cross-
track and vertical, per epoch on a leg of the desired path). Here they are counted: 95th
percentiles of their magnitudes, from a histogram on logarithmic bins (HIST_PER_DECADE per
decade from HIST_LO_M, so that the figure is within half a bin, 0.23 %, of the exact one and
memory stays flat in flight length), the largest, and with an RNP value the fractions of epochs
whose cross-track TSE lies within 1x and 2x RNP (the accuracy bound, 95 %, and the containment
limit of performance-based navigation: ICAO Doc 9613; RTCA DO-236C).
"""
from __future__ import annotations

import numpy as np

from harness.outputs import files
from harness.outputs.sinks import Sink
from harness.outputs.summary import X_FTE, X_TSE, Figures


class PathSink(Sink):
    """path.csv (with a run folder), summary.json's ``path`` block: the whole run, per leg, and
    where RNP applies its containment; keeps the rows for plots/path.png when ``keep``."""

    def __init__(self, legs, folder=None, keep=False, title="", outages=()):
        self.legs = legs
        self.folder, self.title, self.outages = folder, title, outages
        self.csv = files.CsvWriter(folder / "path.csv", *files.FILES["path.csv"]) if folder is not None else None
        self.all = Figures()
        self.per_leg = [Figures() for _ in legs]
        self.keep = keep
        self.kept = []

    def write(self, rep):
        p = rep.path
        if p is None:
            return
        on = np.flatnonzero(rep.leg >= 0)
        if not on.size:
            return
        rows, legs = p[on], rep.leg[on]
        if self.csv is not None:
            self.csv.write(files.path_rows(rep.t[on], legs, rows))
        self.all.add(rows)
        for j in np.unique(legs):
            self.per_leg[int(j)].add(rows[legs == j])
        if self.keep:
            ok = np.isfinite(rows[:, X_TSE]) & np.isfinite(rows[:, X_FTE])
            self.kept.append((rep.t[on][ok], legs[ok], rows[ok], rep.truth[on][ok, :3], rep.nav[on][ok, :3]))

    def finish(self):
        block = self.all.block() or {"epochs": 0}
        block["legs"] = []
        for g, f in zip(self.legs, self.per_leg):
            b = f.block() or {"epochs": 0}
            block["legs"].append({"leg": g.index, "manoeuvre": g.manoeuvre, "kind": g.kind,
                                  "length_m": round(g.length, 2) if g.kind == "tf" else None, **b})
        warnings = []
        if block.get("rnp_epochs") and block["within_2x_rnp"] < 1.0:
            worst = max(self.legs, key=lambda g: self.per_leg[g.index].max[0] if self.per_leg[g.index].n else -1)
            warnings.append(f"path: the cross-track total system error left 2 x RNP at "
                            f"{1.0 - block['within_2x_rnp']:.2%} of the epochs flown to an RNP (containment "
                            f"{block['within_2x_rnp']:.5f}; largest {block['max']['tse_xtrack_m']:.0f} m, on leg "
                            f"{worst.index}, {worst.kind}); its navigation system error "
                            f"{block['max']['nse_xtrack_m']:.0f} m at most")
        return {"path": block, "warnings": warnings}

    def close(self, summary):
        if self.csv is not None:
            self.csv.close()
        if summary is not None and self.keep and self.kept:
            from harness.outputs import plots
            t, leg, rows, truth, nav = self.arrays()
            (self.folder / "plots").mkdir(exist_ok=True)
            plots.path_figure(self.folder / "plots" / "path.png", self.legs, t, leg, rows, truth, nav, self.outages,
                              self.title)

    def arrays(self):
        """The kept rows (t, leg, truth/path.errors rows, truth lat/lon/h, estimate lat/lon/h)."""
        if not self.kept:
            return None
        return [np.concatenate(x) for x in zip(*self.kept)]
