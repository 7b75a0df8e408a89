"""The Python API: ``harness.run(scenario, overrides=...)`` returns a Result.

    import harness
    r = harness.run("scenarios/default.yaml", overrides={"imu.grade": "commercial_mems"}, duration_s=120)
    r.summary["errors"]["pos_rms_m"]["horiz"]      # summary.json's figures
    r.table("errors")["err_n_m"]                   # errors.csv's columns, by name and unit
    r.err[:, harness.Err9.N]                       # or the SI arrays, by named layouts

``scenario`` is a scenario file, a mapping with the file's keys, or None (the bundled default);
``overrides`` maps dotted keys to values as ``--set`` does. ``out`` writes the run folder as
``harness run`` does; ``navigator`` runs a plug-in class (filter/plugin.py) without naming it in
the scenario. Bad input raises ``harness.UserError``, a failure while running ``harness.RunError``.
"""
from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from harness import build, config
from harness.errors import RunError, UserError
from harness.outputs import files

TABLES = {"truth": "truth.csv", "imu": "imu.csv", "nav": "nav.csv", "errors": "errors.csv", "gnss": "gnss.csv"}


@dataclass
class Result:
    """One run: summary.json's figures and, unless ``keep_series=False``, every series (SI).

    ``t`` (K+1,) s; ``truth``, ``nav`` (K+1, Nav9): position (rad, m), NED velocity, Euler
    angles (rad); ``err``, ``sig`` (K+1, Err9): estimate minus truth and its 1-sigma (NED m,
    m/s, rad; NaN without a covariance); ``imu`` (K+1, Imu6): the measured rates and specific
    forces; ``nees`` (K+1,); ``gnss`` (n, Fix): the fixes; ``innov`` (n, Innov): the updates;
    ``pulses``, ``gnss_raw``: as the files of those names.
    """
    summary: dict
    scenario: object
    out_dir: Optional[Path] = None
    t: Optional[np.ndarray] = None
    truth: Optional[np.ndarray] = None
    nav: Optional[np.ndarray] = None
    sig: Optional[np.ndarray] = None
    err: Optional[np.ndarray] = None
    imu: Optional[np.ndarray] = None
    nees: Optional[np.ndarray] = None
    gnss: Optional[np.ndarray] = None
    innov: Optional[np.ndarray] = None
    pulses: Optional[np.ndarray] = None
    gnss_raw: Optional[np.ndarray] = None
    series: Optional[dict] = None          # decimated series (series_every_s), for campaigns
    smoothed: Optional[dict] = None        # filter.smoother rts: nav, sig, err (as above), nees (NaN off the nodes)

    def table(self, name):
        """The named columns of one of the run's CSV files (truth, imu, nav, errors, gnss), in
        the file's units, as a numpy structured array."""
        if self.t is None:
            raise UserError("Result.table: the series were not kept (keep_series=False); read the run folder")
        if name not in TABLES:
            raise UserError(f"Result.table: {name!r}: allowed: {', '.join(TABLES)}")
        cols = files.FILES[TABLES[name]][0]
        data = {"truth": lambda: files.deg_nav(self.t, self.truth), "imu": lambda: np.column_stack([self.t, self.imu]),
                "nav": lambda: files.nav_rows(self.t, self.nav, self.sig),
                "errors": lambda: files.err_rows(self.t, self.err), "gnss": lambda: files.gnss_rows(self.gnss)}[name]()
        return np.rec.fromarrays(data.T, names=list(cols))


def _overrides(overrides):
    if overrides is None:
        return []
    if isinstance(overrides, dict):
        return list(overrides.items())
    return [tuple(x) for x in overrides]


def load(scenario=None, overrides=None, seed=None, duration_s=None):
    """(validated Scenario, its path) from a file, a mapping or None (the bundled default)."""
    if isinstance(scenario, dict):
        return config.load_mapping(scenario, _overrides(overrides), duration_s=duration_s, seed=seed)
    return config.load(scenario, _overrides(overrides), duration_s=duration_s, seed=seed)


def run(scenario=None, overrides=None, *, seed=None, duration_s=None, out=None, plots=True, quiet=True,
        mavlink=None, tlog=None, realtime=None, navigator=None, keep_series=True):
    """Run one scenario; see the module docstring. Returns a Result."""
    t0 = time.perf_counter()
    sc, path = load(scenario, overrides, seed, duration_s)
    return run_scenario(sc, path, out=out, plots=plots, quiet=quiet, mavlink=mavlink, tlog=tlog, realtime=realtime,
                        navigator=navigator, keep_series=keep_series, wall0=t0)


def check(sc, path):
    """Every check a run makes before its first step, without running or writing anything: the
    files it reads (logs, trajectory, script, plug-in), the aircraft and its trim, the start.
    Nothing that ``run`` would refuse at its start passes (``harness validate``)."""
    quiet = sc.model_copy(update={"mavlink": sc.mavlink.model_copy(update={"url": None})})
    parts = build.parts(quiet, path, build.RunOptions(plots=False, quiet=True, keep=False))
    with build.named(path):
        parts.navigator.start(parts.feed.initial())        # what the start refuses (a start without attitude)


def run_scenario(sc, path, *, out=None, plots=True, quiet=True, mavlink=None, tlog=None, realtime=None,
                 navigator=None, keep_series=True, truth=None, series_every_s=None, wall0=None):
    """Run a validated scenario (``config.load``'s pair); the options as ``run``'s, plus
    ``truth`` (a campaign's shared flight) and ``series_every_s`` (decimated series)."""
    wall0 = time.perf_counter() if wall0 is None else wall0
    opts = dict(plots=plots and out is not None, quiet=quiet, mavlink=mavlink, realtime=realtime, keep=keep_series,
                series_every_s=series_every_s, truth=truth, navigator=navigator, ahead=True)
    out = Path(out) if out is not None else None
    try:
        with (files.atomic_dir(out) if out is not None else nullcontext()) as folder:
            parts = build.parts(sc, path, build.RunOptions(folder=folder, tlog=Path(tlog) if tlog else None,
                                                           wall0=wall0, **opts))
            from harness import stepper      # numba's kernels: loaded once the flight may be flying ahead
            with build.named(path):
                summary = stepper.run(parts)
        if out is not None and tlog:
            files.copy_atomic(out / "run.tlog", tlog)
    except OSError as e:         # a full disk, a folder gone read-only, an I/O error: nothing half-written stays
        where = out if out is not None else (e.filename or "output")
        raise RunError(f"writing {where}: {e.strerror or e}; nothing of this run was kept, earlier output is as "
                       "it was") from None
    res = Result(summary=summary, scenario=parts.scenario, out_dir=out)
    if parts.collector is not None:
        a = parts.collector.arrays()
        res.t, res.truth, res.nav, res.sig, res.err, res.imu, res.nees = (a[k] for k in ("t", "truth", "nav", "sig",
                                                                                           "err", "imu", "nees"))
        res.gnss, res.innov, res.pulses, res.gnss_raw = a["fixes"], a["innov"], a["pulses"], a["raw"]
    res.series = parts.series.arrays() if parts.series is not None else None
    res.smoothed = parts.smoothed.series if parts.smoothed is not None else None
    return res
