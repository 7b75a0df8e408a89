"""The one loop: the only place that knows the order of things.

    feed --chunks--> navigator --estimates--> grading --reports--> sinks

Per chunk of IMU epochs the feed gives the measured increments, the GNSS fixes due and the
truth where there is one (simulated or recorded alike); the navigator advances over them; the
estimate is graded against the truth (errors, sigmas, NEES) and every sink takes the report:
progress, pacing, the MAVLink stream, the CSV writers, statistics, plots. Nothing of the run is
kept beyond a chunk unless a sink keeps it (the API's collector), so memory does not grow with
the flight.
"""
from __future__ import annotations

import time

import numpy as np

from harness import grading
from harness.errors import FlightEnded, RunError
from harness.layout import ATT, IMU_F, IMU_W, Fix, Imu6
from harness.outputs.summary import Statistics, Windows, stamp_wall
from harness.sensors.faults import injected
from harness.watchdog import Watchdog


def run(parts):
    """Run the parts (build.parts) to the end; returns summary.json's figures. ``wall_s`` runs
    from the command's start (``parts.wall0``) to the figures (the run folder, closed last,
    stamps it again as it writes summary.json, the last byte); ``loop_s`` is the loop's own
    time, from the first step to the last report."""
    wall0 = parts.wall0
    loop0 = time.perf_counter()
    feed, navigator, sinks = parts.feed, parts.navigator, parts.sinks
    stats = Statistics(parts.outages)
    sc = parts.scenario
    watch = Watchdog(recorded=sc.truth.source == "recorded", faulted=injected(sc))
    windows = _windows(parts)
    summary = None
    try:
        init = feed.initial()
        # the fix the navigator starts from (t = 0) is one of the run's fixes: gnss.csv's first row
        fix0 = init.fix[None, :] if init.fix is not None else np.empty((0, Fix.N))
        rep = grading.report(-1, np.zeros(1), init.truth[None, :], np.concatenate([init.w, init.f])[None, :],
                             navigator.start(init), fix0, np.full(1, 0 if len(fix0) else -1, np.int64))
        rep.nees[:] = np.nan                           # the start is the initial error, not a navigated one
        started = _check(rep, False)
        stats.add(rep.t, rep.err, rep.nees, rep.innov, rep.has_cov, nees_dof=rep.nees_dof)
        smoother = parts.smoothed
        for s in sinks:
            s.open(rep)
        if smoother is not None:
            smoother.write(rep)
        t_end = 0.0
        lock, ended = parts.lockstep, None
        if lock is not None:                  # the autopilot flies on the estimate (lockstep.py)
            lock.start(rep.nav[0], init.w)
        pairs = lock.chunks(feed, navigator) if lock is not None else ((c, navigator.step(c)) for c in feed.chunks())
        try:
            for chunk, est in pairs:
                imu = np.empty((chunk.size, Imu6.N))
                imu[:, IMU_W], imu[:, IMU_F] = chunk.dtheta / feed.dt, chunk.dv / feed.dt
                rep = grading.report(chunk.k0, chunk.t, chunk.truth, imu, est, chunk.fixes,
                                     chunk.fix_at, chunk.pulses, chunk.raw, chunk.sensors, chunk.leg, parts.legs,
                                     lock is not None, chunk.truth_var, chunk.integrity, chunk.faults)
                started = _check(rep, started)
                stats.add(rep.t, rep.err, rep.nees, rep.innov, rep.has_cov, _with_reference(rep.sig, chunk.truth_var),
                          rep.nees_dof)
                watch.add(rep)
                windows.mark(chunk.marks)
                windows.add(rep.t, rep.err, rep.path)
                for s in sinks:
                    s.write(rep)
                if smoother is not None:
                    smoother.write(rep)
                t_end = float(chunk.t[-1])
        except FlightEnded as e:              # the flight up to here is kept; the run fails after (api)
            ended = e
        if not started:
            raise navigator.not_started()
        summary = _summary(parts, stats, watch, navigator, feed, sinks, t_end, time.perf_counter() - loop0)
        if lock is not None:
            summary["autopilot"] = {"flies_on": "estimate",
                                    "on_truth_until_s": round(float(feed.source.on_truth_until), 3)}
        if ended is not None:               # (the run fails with the reason once its folder is written: api)
            summary["ended"] = {"t_s": round(float(ended.t), 3), "reason": str(ended)}
        summary["windows"], summary["manoeuvres"] = windows.blocks(t_end)
        if smoother is not None:
            summary["smoothed"] = _smoothed(smoother, parts.outages, sinks)
        stamp_wall(summary, wall0)
    finally:
        if hasattr(feed, "close"):
            feed.close()
        if parts.smoothed is not None:
            parts.smoothed.close()
        for s in sinks:
            if summary is None:
                try:
                    s.close(None)
                except Exception:   # releasing after a failure must not hide the failure itself
                    pass
            else:
                s.close(summary)
    return summary


def _smoothed(smoother, outages, sinks):
    """summary.json's ``smoothed`` block: the backward pass (filter/smoother.py) block by block,
    each block graded as the forward estimate is (the NEES at the nodes, where the smoothed
    covariance is exact; the forward sigmas after the last node) and handed to the sinks
    (nav_smoothed.csv); ``smoother.series`` keeps it for the API."""
    blocks = smoother.blocks()
    if blocks is None:                     # (a run whose filter never starts fails before this)
        return None
    stats = Statistics(outages)
    kept = {"nav": [], "sig": [], "err": [], "nees": []}
    for t, nav, P, exact, sig_fwd, truth in blocks:
        nav[:, ATT] = grading.wrap(nav[:, ATT])
        err, sig, nees, dof = grading.grade(nav, truth, P)
        forward = ~np.isfinite(P[:, 0, 0])           # after the last node: the forward estimate's sigmas
        sig[forward] = sig_fwd[forward]
        nees[~exact] = np.nan
        stats.add(t, err, nees, None, True, nees_dof=dof)
        for s in sinks:
            s.write_smoothed(t, nav, sig, nees)
        if smoother.keep:
            for name, v in (("nav", nav), ("sig", sig), ("err", err), ("nees", nees)):
                kept[name].append(v)
    if smoother.keep:
        smoother.series = {k: np.concatenate(v) for k, v in kept.items()}
    nees_mean, nees_n = stats.nees()
    block = stats.errors()
    block["outages"] = stats.outage_block()
    block["consistency"] = {"nees_mean": nees_mean, "nees_dof": stats.nees_dof(), "nees_epochs": nees_n}
    return block


def _windows(parts):
    """The run's named windows (summary.json ``windows`` and ``manoeuvres``): grading.windows,
    one per GNSS outage and one per sky mask, and a span per manoeuvre as it is flown."""
    sc = parts.scenario
    fixed = [(w.name, w.start_s, w.end_s, "grading") for w in sc.grading.windows if w.manoeuvre is None]
    fixed += [(f"GNSS outage {a:g}-{b:g} s", a, b, "outage") for a, b in parts.outages]
    if sc.gnss.enabled and sc.gnss.mode == "pseudorange" and sc.truth.source != "recorded":
        fixed += [(f"sky mask {i}", m.start_s, min(m.end_s, sc.duration_s), "sky mask")
                  for i, m in enumerate(sc.gnss.pseudorange.sky_mask) if m.start_s < sc.duration_s]
    relative = [(w.name, w.manoeuvre, w.from_s or 0.0, w.to_s) for w in sc.grading.windows if w.manoeuvre is not None]
    return Windows(fixed, relative, [m.type for m in sc.truth.manoeuvres] if sc.truth.source == "jsbsim" else [])


def _check(rep, started):
    """Once a navigator has started, every estimate must be finite (a diverged filter stops the run)."""
    fin = np.isfinite(rep.nav).all(axis=1)
    if not started:
        if not fin.any():
            return False
        first = int(np.argmax(fin))
        bad = ~fin[first:]
        base = first
    else:
        bad, base = ~fin, 0
    if bad.any():
        raise RunError(f"navigation solution became non-finite at t = {rep.t[base + int(np.argmax(bad))]:.3f} s")
    return True


def _with_reference(sig, truth_var):
    """The sigmas the errors are judged by (within 3 sigma): the estimate's, with a reference's
    own position and velocity variances added where it has them (a log's GNSS fixes)."""
    if truth_var is None:
        return sig
    out = sig.copy()
    n = truth_var.shape[1]
    out[:, :n] = np.sqrt(sig[:, :n] ** 2 + np.nan_to_num(truth_var, nan=0.0))
    return out


def _summary(parts, stats, watch, navigator, feed, sinks, t_end, loop_s):
    s = dict(parts.header)
    s.update(duration_s=t_end, loop_s=round(loop_s, 4))
    s["errors"] = stats.errors()
    s["outages"] = stats.outage_block()
    if stats.graded:
        s["consistency"] = stats.consistency(6 if navigator.spec.use_velocity else 3)
        s["gnss_updates"] = stats.updates()
        s["recoveries"] = {"inflations": stats.forced, "resets": stats.resets,
                           "events": navigator.recovery_events() if hasattr(navigator, "recovery_events") else []}
    s.update(navigator.summary())
    s.update(feed.summary())
    watched, s["watchdog"] = watch.finish()
    s["warnings"] = ((feed.warnings() if hasattr(feed, "warnings") else []) + stats.warnings(t_end) + watched
                     + (navigator.warnings() if hasattr(navigator, "warnings") else []))
    for sink in sinks:
        extra = sink.finish()
        if extra:
            s["warnings"] += extra.pop("warnings", [])
            s.update(extra)
    return s
