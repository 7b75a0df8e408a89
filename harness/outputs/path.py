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

# the columns of truth/path.errors
X_TSE, X_NSE, X_FTE, V_TSE, V_NSE, V_FTE, D_LAT, D_LON, D_H, ALONG, RNP = range(11)
ERRS = (("tse_xtrack", X_TSE), ("nse_xtrack", X_NSE), ("fte_xtrack", X_FTE),
        ("tse_vert", V_TSE), ("nse_vert", V_NSE), ("fte_vert", V_FTE))
HIST_LO_M, HIST_DECADES, HIST_PER_DECADE = 1e-4, 10, 1000
HIST_BINS = HIST_DECADES * HIST_PER_DECADE


class Figures:
    """95 % and largest magnitudes of the six path errors, and RNP containment, over the epochs
    added."""

    def __init__(self):
        self.hist = None
        self.max = np.full(len(ERRS), -np.inf)
        self.n = 0
        self.rnp_n = 0
        self.within = np.zeros(2, np.int64)        # epochs within 1x and 2x RNP
        self.rnp = set()

    def add(self, p):
        """``p``: rows of truth/path.errors whose errors are finite."""
        if not len(p):
            return
        rnp = p[:, RNP]
        if self.hist is None:
            self.hist = np.zeros((len(ERRS), HIST_BINS + 1), np.int64)
        for k, (_, col) in enumerate(ERRS):
            a = np.abs(p[:, col])
            self.max[k] = max(self.max[k], float(a.max()))
            self.hist[k] += np.bincount(_bins(a), minlength=HIST_BINS + 1)
        self.n += len(p)
        has = np.isfinite(rnp)
        if has.any():
            x = np.abs(p[has, X_TSE])
            self.rnp_n += int(has.sum())
            self.within += [int(np.sum(x <= rnp[has])), int(np.sum(x <= 2.0 * rnp[has]))]
            self.rnp.update(np.unique(rnp[has]).tolist())

    def block(self):
        if not self.n:
            return None
        out = {f"{name}_95_m": _quantile(self.hist[k], self.n, 0.95) for k, (name, _) in enumerate(ERRS)}
        out["max"] = {f"{name}_m": round(float(self.max[k]), 4) for k, (name, _) in enumerate(ERRS)}
        out["epochs"] = int(self.n)
        if self.rnp_n:
            out["rnp_nm"] = sorted(round(r / 1852.0, 4) for r in self.rnp)
            out["within_1x_rnp"] = round(float(self.within[0] / self.rnp_n), 6)
            out["within_2x_rnp"] = round(float(self.within[1] / self.rnp_n), 6)
            out["rnp_epochs"] = int(self.rnp_n)
        return out


def _bins(a):
    with np.errstate(divide="ignore"):
        i = np.floor(np.log10(np.maximum(a, 1e-300) / HIST_LO_M) * HIST_PER_DECADE)
    return np.clip(i, 0, HIST_BINS).astype(np.int64)


def _quantile(hist, n, q):
    """The q-quantile of the magnitudes counted, at its bin's geometric centre (m)."""
    k = int(np.searchsorted(np.cumsum(hist), q * n))
    if k == 0:
        return 0.0 if hist[0] else HIST_LO_M
    return round(float(HIST_LO_M * 10 ** ((min(k, HIST_BINS - 1) + 0.5) / HIST_PER_DECADE)), 4)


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
        ok = np.isfinite(rows[:, X_TSE]) & np.isfinite(rows[:, X_FTE])
        if self.csv is not None:
            self.csv.write(files.path_rows(rep.t[on], legs, rows))
        rows, legs = rows[ok], legs[ok]
        self.all.add(rows)
        for j in np.unique(legs):
            self.per_leg[int(j)].add(rows[legs == j])
        if self.keep:
            self.kept.append((rep.t[on][ok], legs, rows, rep.truth[on][ok, :3], rep.nav[on][ok, :3]))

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
