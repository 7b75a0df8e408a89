"""The Python API: ``harness.run(scenario, overrides=...)`` returns a Result.

    import harness
    r = harness.run("scenarios/default.yaml", overrides={"imu.grade": "commercial_mems"}, duration_s=120)
    r.summary["errors"]["pos_rms_m"]["horiz"]      # summary.json's figures
    r.table("errors")["err_n_m"]                   # errors.csv's columns, by name and unit
    r.err[:, harness.Err9.N]                       # or the SI arrays, by named layouts

``scenario`` is a scenario file, a mapping with the file's keys, or None (the bundled default);
``overrides`` maps dotted keys to values as ``--set`` does. ``out`` writes the run folder as
``harness run`` does; ``navigator`` runs a plug-in class (filter/plugin.py) without naming it in
the scenario. Bad input raises ``harness.UserError`` (every wrong-typed argument too, with the
message the command prints), a failure while running ``harness.RunError``; neither lets a
plug-in's ``SystemExit`` through. ``out`` follows the command's ``--out`` contract: it never
replaces a file, the working folder or one above it, the scenario's folder, or a folder holding
anything but a previous run (``harness.outputs.files.check_out``), and it is checked before
anything flies.
"""
from __future__ import annotations

import math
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
    """A mapping or pairs of (dotted key, value) as a list of pairs; anything else is refused."""
    if overrides is None:
        return []
    if isinstance(overrides, dict):
        pairs = list(overrides.items())
    elif isinstance(overrides, (str, bytes)) or not hasattr(overrides, "__iter__"):
        raise UserError(f"overrides={overrides!r}: give a mapping of dotted keys to values, "
                        "e.g. {'imu.grade': 'tactical'}")
    else:
        pairs = []
        for x in overrides:
            if isinstance(x, (str, bytes)) or not hasattr(x, "__len__") or len(x) != 2:
                raise UserError(f"overrides: {x!r}: each override is a (dotted key, value) pair, "
                                "e.g. ('imu.grade', 'tactical')")
            pairs.append(tuple(x))
    for k, _ in pairs:
        if not isinstance(k, str) or not k:
            raise UserError(f"overrides: key {k!r}: a dotted key is a string, e.g. 'imu.grade'")
    return pairs


def _path_arg(name, value, allow_none=True):
    if value is None and allow_none:
        return None
    if isinstance(value, (str, Path)) and str(value):
        return Path(value)
    raise UserError(f"{name}={value!r}: give a file or folder name (str or pathlib.Path)")


def _check_args(seed, duration_s, flags, realtime, navigator, mavlink):
    """Every argument of ``run`` of the wrong type, as one UserError (the scenario's own keys are
    checked by the scenario's schema)."""
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise UserError(f"seed={seed!r}: give a whole number")
    if duration_s is not None and (isinstance(duration_s, bool) or not isinstance(duration_s, (int, float, np.floating))):
        raise UserError(f"duration_s={duration_s!r}: give a number of seconds")
    for name, v in flags.items():
        if not isinstance(v, bool):
            raise UserError(f"{name}={v!r}: give True or False")
    if realtime is not None and (isinstance(realtime, bool) or not isinstance(realtime, (int, float))
                                 or not math.isfinite(float(realtime)) or realtime < 0):
        raise UserError(f"realtime={realtime!r}: give a pace of 0 (unpaced) or more times real time")
    if mavlink is not None:
        if not isinstance(mavlink, str):
            raise UserError(f"mavlink={mavlink!r}: give a pymavlink connection string, e.g. 'udpout:127.0.0.1:14550'")
        from harness.urls import check_url
        check_url(mavlink)
    if navigator is not None and not isinstance(navigator, type):
        what = "an instance" if hasattr(navigator, "step") else f"{type(navigator).__name__}"
        raise UserError(f"navigator={navigator!r}: give the navigator's class, not {what} (the harness makes "
                        "the instance with its NavContext)")


def load(scenario=None, overrides=None, seed=None, duration_s=None):
    """(validated Scenario, its path) from a file, a mapping or None (the bundled default)."""
    if not (scenario is None or isinstance(scenario, (dict, str, Path))) or scenario == "":
        raise UserError(f"scenario={scenario!r}: give a scenario file (str or pathlib.Path), a mapping of its keys, "
                        "or None for the bundled default")
    if isinstance(scenario, dict):
        return config.load_mapping(scenario, _overrides(overrides), duration_s=duration_s, seed=seed)
    return config.load(scenario, _overrides(overrides), duration_s=duration_s, seed=seed)


def run(scenario=None, overrides=None, *, seed=None, duration_s=None, out=None, plots=True, quiet=True,
        mavlink=None, tlog=None, realtime=None, navigator=None, keep_series=True):
    """Run one scenario; see the module docstring. Returns a Result."""
    t0 = time.perf_counter()
    _check_args(seed, duration_s, dict(plots=plots, quiet=quiet, keep_series=keep_series), realtime, navigator, mavlink)
    out, tlog = _path_arg("out", out), _path_arg("tlog", tlog)
    sc, path = load(scenario, overrides, seed, duration_s)
    return run_scenario(sc, path, out=out, plots=plots, quiet=quiet, mavlink=mavlink, tlog=tlog, realtime=realtime,
                        navigator=navigator, keep_series=keep_series, wall0=t0)


def check(sc, path):
    """Every check a run makes before its first step, without running or writing anything: the
    files it reads (logs, trajectory, script, plug-in), the aircraft and its trim, the start.
    Nothing that ``run`` would refuse at its start passes (``harness validate``); and what the
    plan asks that the aircraft cannot do (a target above its ceiling, a climb too steep) is
    refused here, in seconds, rather than found after minutes of flight."""
    quiet = sc.model_copy(update={"mavlink": sc.mavlink.model_copy(update={"url": None})})
    parts = build.parts(quiet, path, build.RunOptions(plots=False, quiet=True, keep=False))
    with build.named(path, sc):
        parts.navigator.start(parts.feed.initial())        # what the start refuses (a start without attitude)
        source = getattr(parts.feed, "source", None)
        if hasattr(source, "check_plan"):                   # targets above the ceiling, climbs it cannot make
            source.check_plan()


def run_scenario(sc, path, *, out=None, plots=True, quiet=True, mavlink=None, tlog=None, realtime=None,
                 navigator=None, keep_series=True, truth=None, series_every_s=None, wall0=None, out_option="out="):
    """Run a validated scenario (``config.load``'s pair); the options as ``run``'s, plus
    ``truth`` (a campaign's shared flight), ``series_every_s`` (decimated series) and
    ``out_option`` (how messages name ``out``: the command's ``--out``)."""
    wall0 = time.perf_counter() if wall0 is None else wall0
    if out is not None:            # the command's --out contract, before anything flies
        files.check_out(out, [path] + ([Path(tlog)] if tlog else []), option=out_option)
    if tlog and Path(tlog).is_dir():
        raise UserError(f"{'--tlog' if out_option == '--out' else 'tlog='} {tlog}: is a folder; give a file name")
    opts = dict(plots=plots and out is not None, quiet=quiet, mavlink=mavlink, realtime=realtime, keep=keep_series,
                series_every_s=series_every_s, truth=truth, navigator=navigator, ahead=True)
    out = Path(out) if out is not None else None
    try:
        with (files.atomic_dir(out) if out is not None else nullcontext()) as folder:
            parts = build.parts(sc, path, build.RunOptions(folder=folder, tlog=Path(tlog) if tlog else None,
                                                           wall0=wall0, **opts))
            from harness import stepper      # numba's kernels: loaded once the flight may be flying ahead
            with build.named(path, sc):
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
    if res.series is not None:                 # a campaign's Stanford diagram takes every run's integrity rows
        from harness.outputs.integrity import IntegritySink
        for s in parts.sinks:
            if isinstance(s, IntegritySink) and s.spec is not None:
                res.series["integrity"] = s.rows()
    res.smoothed = parts.smoothed.series if parts.smoothed is not None else None
    if summary.get("ended"):                 # flown on the estimate, the flight ended early: kept, then failed
        kept = f"; the flight up to t = {summary['ended']['t_s']:g} s is in {out}" if out is not None else ""
        err = RunError(summary["ended"]["reason"] + kept)
        err.result = res
        raise err
    return res
