"""Sinks: what takes the graded reports of a run, chunk by chunk. None of them computes navigation.

A sink has ``open(first)`` (the report of epoch 0), ``write(report)`` per chunk, ``finish()``
(returns its own figures for summary.json, or None; called on success) and ``close(summary)``
(after summary.json's figures are known; ``summary`` is None when the run failed, so that a
sink can release what it holds). The MAVLink stream is one too (outputs/mavlink.py).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from harness.layout import ATT, Err9, Fix, Imu6, Innov, Nav9, Raw
from harness.outputs import files
from harness.outputs.summary import stamp_wall


class Sink:
    def open(self, first):
        pass

    def write(self, rep):
        pass

    def write_smoothed(self, t, nav, sig, nees):
        """A block of the smoothed estimate (filter.smoother: rts), after the run, in time order;
        ``nees`` is NaN off the nodes (where the smoothed covariance is not exact)."""
        pass

    def finish(self):
        return None

    def close(self, summary):
        pass


SENSOR_ROWS = {"baro": lambda r: r, "mag": files.mag_rows, "airdata": files.airdata_rows}


class RunFiles(Sink):
    """The run folder's CSV files, written as the run goes, then summary.json and the resolved
    scenario (../shared/interface.md)."""

    def __init__(self, folder, resolved_yaml, wall0, pulses=False, raw=False, sensors=(), aiding=False):
        self.folder = Path(folder)
        self.wall0 = wall0             # the command's start: summary.json's wall_s ends as it is written
        self.resolved_yaml = resolved_yaml
        names = ["truth.csv", "imu.csv", "nav.csv", "errors.csv", "gnss.csv"]
        names += ["imu_pulses.csv"] * pulses + ["gnss_raw.csv"] * raw + [f"{n}.csv" for n in sensors]
        names += ["aiding.csv"] * aiding
        self.w = {n: files.CsvWriter(self.folder / n, *files.FILES[n]) for n in names}

    def write_smoothed(self, t, nav, sig, nees):
        if "nav_smoothed.csv" not in self.w:
            self.w["nav_smoothed.csv"] = files.CsvWriter(self.folder / "nav_smoothed.csv",
                                                         *files.FILES["nav_smoothed.csv"])
        self.w["nav_smoothed.csv"].write(files.nav_rows(t, nav, sig))

    def write(self, rep):
        w = self.w
        w["truth.csv"].write(files.deg_nav(rep.t, rep.truth))
        w["imu.csv"].write(np.column_stack([rep.t, rep.imu]))
        w["nav.csv"].write(files.nav_rows(rep.t, rep.nav, rep.sig))
        w["errors.csv"].write(files.err_rows(rep.t, rep.err))
        if len(rep.fixes):
            w["gnss.csv"].write(files.gnss_rows(rep.fixes))
        if "imu_pulses.csv" in w:
            w["imu_pulses.csv"].write(np.column_stack([rep.t, rep.pulses if rep.pulses is not None
                                                       else np.zeros((rep.size, Imu6.N))]))
        if "gnss_raw.csv" in w and rep.raw is not None and len(rep.raw):
            w["gnss_raw.csv"].write(files.raw_rows(rep.raw))
        for name, rows in (rep.sensors or {}).items():
            w[f"{name}.csv"].write(SENSOR_ROWS[name](rows))
        if "aiding.csv" in w and rep.aid is not None:
            w["aiding.csv"].write(files.aiding_rows(rep.t, rep.aid, rep.sensors))

    open = write

    def close(self, summary):
        for f in self.w.values():
            f.close()
        if summary is not None:
            (self.folder / "scenario.resolved.yaml").write_text(self.resolved_yaml)
            stamp_wall(summary, self.wall0)
            files.write_json(self.folder / "summary.json", summary)


class Collector(Sink):
    """Keeps every report (the Python API's result): memory grows with the run."""

    def __init__(self):
        self.reports = []

    def write(self, rep):
        self.reports.append(rep)

    open = write

    def arrays(self):
        r = self.reports
        cat = lambda name: np.concatenate([getattr(x, name) for x in r])          # noqa: E731
        out = {n: cat(n) for n in ("t", "truth", "imu", "nav", "sig", "err", "nees")}
        out["fixes"] = np.concatenate([x.fixes for x in r]) if r else np.empty((0, Fix.N))
        inn = [x.innov for x in r if x.innov is not None]
        out["innov"] = np.concatenate(inn) if inn else None
        pul = [x.pulses for x in r if x.pulses is not None]
        out["pulses"] = np.concatenate(pul) if pul else None
        raw = [x.raw for x in r if x.raw is not None]
        out["raw"] = np.concatenate(raw) if raw else None
        return out


class _EveryNth(Sink):
    """A sink that keeps every ``every``-th epoch of the run (epoch 0 included)."""

    def __init__(self, every):
        self.every = max(1, int(every))
        self.n = 0

    def _kept(self, rep):
        idx = (self.n + np.arange(rep.size)) % self.every == 0
        self.n += rep.size
        return idx


class Series(_EveryNth):
    """Decimated series for a Monte Carlo campaign's envelopes: |error|, sigma and NEES every
    ``every`` epochs, every fix's NIS and, with the smoother, its NEES at every node."""

    def __init__(self, every):
        super().__init__(every)
        self.parts = {"t": [], "abs_err": [], "sig": [], "nees": [], "nis_t": [], "nis": [],
                      "smoothed_t": [], "smoothed_nees": []}

    def write_smoothed(self, t, nav, sig, nees):
        at = np.isfinite(nees)
        self.parts["smoothed_t"].append(t[at])
        self.parts["smoothed_nees"].append(nees[at].astype(np.float32))

    def write(self, rep):
        idx = self._kept(rep)
        p = self.parts
        p["t"].append(rep.t[idx])
        p["abs_err"].append(np.abs(rep.err[idx]).astype(np.float32))
        p["sig"].append(rep.sig[idx].astype(np.float32))
        p["nees"].append(rep.nees[idx].astype(np.float32))
        if rep.innov is not None and len(rep.innov):
            p["nis_t"].append(rep.innov[:, Innov.T].astype(np.float32))
            p["nis"].append(rep.innov[:, Innov.NIS].astype(np.float32))

    open = write

    def arrays(self):
        out = {k: np.concatenate(v) for k, v in self.parts.items() if v}
        return out


MAX_PLOT_POINTS = 100_000


class Plots(_EveryNth):
    """The run's figures (plots/), from series kept at no more than MAX_PLOT_POINTS epochs."""

    def __init__(self, folder, title, outages, n_epochs, gate, per_satellite=False):
        super().__init__(np.ceil((n_epochs + 1) / MAX_PLOT_POINTS))
        self.folder = Path(folder)
        self.gate = gate                   # the navigator's chi-square gate for a dof (its innovations' line)
        self.per_satellite = per_satellite  # tight coupling: one update per gnss_raw row, plotted by PRN
        self.title, self.outages = title, outages
        self.parts = {"t": [], "truth": [], "nav": [], "err": [], "sig": []}
        self.nis = []
        self.prn = []                      # with per_satellite, each update's PRN
        self.sensors = {}                  # the aiding sensors' rows, every ``every``-th
        self.aid = []
        self.sky = []                      # per receiver epoch: t, satellites measured and masked by cause
        self.bank = []

    def write(self, rep):
        idx = self._kept(rep)
        p = self.parts
        for name, rows in (rep.sensors or {}).items():
            self.sensors.setdefault(name, []).append(rows[::self.every])
        if rep.raw is not None and len(rep.raw):
            self.sky.append(files.sky_counts(rep.raw))
            self.bank.append(np.column_stack([rep.t[idx], rep.truth[idx, Nav9.ROLL]]))
        if rep.aid is not None:
            self.aid.append(np.column_stack([rep.t[idx], rep.aid[idx]]))
        p["t"].append(rep.t[idx])
        p["truth"].append(rep.truth[idx, Nav9.LAT:Nav9.H + 1])
        p["nav"].append(rep.nav[idx, Nav9.LAT:Nav9.H + 1])
        p["err"].append(rep.err[idx].astype(np.float32))
        p["sig"].append(rep.sig[idx].astype(np.float32))
        if rep.innov is not None and len(rep.innov):
            self.nis.append(rep.innov)
            if self.per_satellite:
                self.prn.append(rep.raw[:, Raw.PRN])

    open = write

    def close(self, summary):
        if summary is None:
            return
        from harness.ins import earth
        from harness.outputs import plots as pl
        a = {k: np.concatenate(v) for k, v in self.parts.items()}
        self.folder.mkdir(exist_ok=True)
        tr, nv = a["truth"], a["nav"]
        ok = np.flatnonzero(np.isfinite(tr[:, 0]))              # recorded references can have gaps
        okn = np.flatnonzero(np.isfinite(nv[:, 0]))
        origin = tr[ok[0]] if ok.size else (nv[okn[0]] if okn.size else np.zeros(3))
        tn = earth.ned_error_m(tr[:, 0], tr[:, 1], tr[:, 2], *origin)
        nn = earth.ned_error_m(nv[:, 0], nv[:, 1], nv[:, 2], *origin)
        pl.trajectory(self.folder / "trajectory.png", tn, nn, self.title)
        phases = [(m["type"], m["start_s"], m["end_s"]) for m in summary.get("manoeuvres") or []
                  if m.get("start_s") is not None and m.get("end_s") is not None]
        pl.errors(self.folder / "errors.png", a["t"], a["err"].astype(float), a["sig"].astype(float), self.outages,
                  self.title, phases)
        if self.nis:
            inn = np.concatenate(self.nis)
            if np.isfinite(inn[:, Innov.NIS]).any():
                dof = int(inn[np.isfinite(inn[:, Innov.DOF]), Innov.DOF][0])
                prn = np.concatenate(self.prn) if self.per_satellite else None
                pl.innovations(self.folder / "innovations.png", inn[:, Innov.T], inn[:, Innov.NIS], dof,
                               self.gate(dof), self.outages, self.title, prn)
        if self.sky:
            pl.sky(self.folder / "sky.png", np.concatenate(self.sky), np.concatenate(self.bank), self.outages,
                   self.title)
        if self.sensors:
            sensors = {k: np.concatenate(v) for k, v in self.sensors.items()}
            aid = np.concatenate(self.aid) if self.aid else None
            pl.aiding(self.folder / "aiding.png", sensors, aid, self.outages, self.title)


class Progress(Sink):
    """Progress in simulation seconds with the speed as a multiple of real time (stderr): a tqdm
    bar on a terminal, else a plain line at each quarter (no carriage returns in a log). The
    speed and the time left are counted from the first chunk on, so that a first run's
    compilation does not show as "0x real time"."""

    def __init__(self, total_s, label, compiling=False):
        self.total, self.label, self.t_last, self.t_wall0, self.quarter = total_s, label, 0.0, None, 0
        if compiling:
            print("harness: first run of this installation: compiling the kernels (about a minute on 2 cores; "
                  "cached for the next runs)", file=sys.stderr, flush=True)
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=round(total_s, 3), unit="sim-s", desc=label, file=sys.stderr,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim-s "
                                       "[{elapsed}<{remaining}, {postfix}]", leave=False)

    def write(self, rep):
        t = float(rep.t[-1])
        now = time.perf_counter()
        if self.t_wall0 is None:              # the first chunk: compilation and warm-up end here
            self.t_wall0, self.t0 = now, t
            if self.bar is not None:
                self.bar.reset(total=round(self.total, 3))
                self.bar.update(t)
            self.t_last = t
            return
        speed = (t - self.t0) / max(now - self.t_wall0, 1e-9)
        if self.bar is not None:
            self.bar.set_postfix_str(f"{speed:.0f}x real time", refresh=False)
            self.bar.update(t - self.t_last)
        elif self.total > 0 and t >= (self.quarter + 1) * self.total / 4 and self.quarter < 3:
            self.quarter = int(4 * t / self.total)
            print(f"{self.label}: {min(self.quarter, 3) * 25}% ({t:.0f}/{self.total:.0f} sim-s, {speed:.0f}x real time)",
                  file=sys.stderr, flush=True)
        self.t_last = t

    def close(self, summary):
        if self.bar is not None:
            self.bar.close()


class Pacing(Sink):
    """--realtime without MAVLink: each chunk waits for its simulation time."""

    def __init__(self, realtime):
        from harness.pacing import Pacer
        self.pacer = Pacer(realtime)

    def write(self, rep):
        self.pacer.wait(float(rep.t[-1]))

