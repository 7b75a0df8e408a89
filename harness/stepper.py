"""The lockstep loop: the only place that knows the order of things.

Per chunk of IMU epochs (one second of simulation time): truth steps, then the IMU turns them
into increments, then the navigator (free INS or INS/GNSS filter) advances, then outputs. All
arrays of the run are preallocated; the per-IMU-step work happens inside numba kernels.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from harness import config
from harness.errors import RunError, UserError
from harness.ins import earth, mechanization
from harness.sensors import imu as imu_model
from harness.sensors.gnss import FIX_N, make_receiver
from harness.filter.navfilter import NavFilter
from harness.truth import lever
from harness.truth.record import T
from harness.units import RAD_TO_DEG


@dataclass
class RunResult:
    """Everything a run produced, in SI (radians), one row per IMU epoch."""
    sc: config.Scenario
    t: np.ndarray          # (K+1,)
    truth: np.ndarray      # (K+1, 9) lat, lon, h, vN, vE, vD, roll, pitch, yaw
    imu: np.ndarray        # (K+1, 6) measured rate (rad/s) and specific force (m/s^2)
    nav: np.ndarray        # (K+1, 9)
    sig: np.ndarray        # (K+1, 9) 1-sigma of N, E, D, vN, vE, vD, roll, pitch, yaw (NaN: none)
    err: np.ndarray        # (K+1, 9) nav minus truth: N, E, D m, velocity, attitude rad
    gnss: np.ndarray | None
    wall_s: float
    truth_desc: str
    extra: dict             # filter figures for summary.json (consistency, updates, timing)
    pulses: np.ndarray | None = None     # (K+1, 6) integer pulse counts per interval (quantized IMU)
    gnss_raw: np.ndarray | None = None   # pseudorange mode: one row per satellite per epoch
    nis: tuple | None = None             # (t of each fix, NIS or NaN, dof, gate) with a filter
    nees: np.ndarray | None = None       # (K+1,) NEES of position, velocity, attitude per epoch


def make_truth(sc, path):
    if sc.truth.source == "trajectory":
        from harness.truth import trajectory
        from harness.truth.replay import ReplayTruth
        return ReplayTruth(trajectory.load(sc, path))
    if sc.truth.source == "static":
        from harness.truth.static import StaticTruth
        return StaticTruth(sc, path)
    from harness.truth.jsbsim import JsbsimTruth
    return JsbsimTruth(sc, path)


def nav_errors(nav, truth):
    """nav minus truth: NED metres, NED velocity, Euler-angle differences wrapped to +/-pi."""
    err = np.empty_like(nav)
    err[:, 0:3] = earth.ned_error_m(nav[:, 0], nav[:, 1], nav[:, 2], truth[:, 0], truth[:, 1], truth[:, 2])
    err[:, 3:6] = nav[:, 3:6] - truth[:, 3:6]
    err[:, 6:9] = (nav[:, 6:9] - truth[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
    return err


def _nav_from_row(row):
    C_b_n = Rotation.from_euler("ZYX", [row[T.YAW], row[T.PITCH], row[T.ROLL]]).as_matrix()
    return mechanization.new_nav(row[T.LAT], row[T.LON], row[T.H], row[T.VEL], C_b_n)


class Progress:
    """A tqdm bar in simulation seconds with the speed as a multiple of real time."""

    def __init__(self, total_s, quiet, label):
        self.bar = None
        if not quiet:
            from tqdm import tqdm
            self.bar = tqdm(total=round(total_s, 3), unit="sim-s", desc=label, file=sys.stderr,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} sim-s "
                                       "[{elapsed}<{remaining}, {postfix}]", leave=False)
        self.t_wall0 = time.perf_counter()

    def update(self, ds, t_sim):
        if self.bar is not None:
            el = max(time.perf_counter() - self.t_wall0, 1e-9)
            self.bar.set_postfix_str(f"{t_sim / el:.0f}x real time", refresh=False)
            self.bar.update(ds)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def run(sc, path, quiet=True, stream=None, truth=None):
    """Run a validated scenario; returns a RunResult (no files written).

    ``stream``: None, or {"url": URL or None, "tlog": path or None, "realtime": X} to stream
    MAVLink as the run goes (outputs/mavlink.py). ``truth``: a truth source to use instead of
    the scenario's (a campaign's shared recording, truth/replay.py)."""
    if sc.truth.source == "recorded":
        from harness import recorded
        return recorded.run(sc, path, quiet)
    wall0 = time.perf_counter()
    truth = make_truth(sc, path) if truth is None else truth
    ratio = truth.rate_hz / sc.imu.rate_hz
    n_per = int(round(ratio))
    if abs(ratio - n_per) > 1e-3 * ratio or n_per < 1:   # scripts give dt = 0.008333 s
        raise UserError(f"{path}: imu.rate_hz: {sc.imu.rate_hz:g} Hz must divide the truth rate "
                        f"({truth.rate_hz:g} Hz from {'the script' if truth.script else 'truth.rate_hz'}); "
                        f"allowed: {config._divisors(truth.rate_hz)}")
    dt_truth = 1.0 / truth.rate_hz
    dt_imu = n_per * dt_truth
    K = int(np.floor(sc.duration_s / dt_imu + 1e-9))
    t = np.arange(K + 1) * dt_imu
    r_imu = np.asarray(sc.imu.lever_arm_m if sc.imu.lever_arm_m is not None else truth.lever_arms[0], float)
    r_ant = np.asarray(sc.gnss.lever_arm_m if sc.gnss.lever_arm_m is not None else truth.lever_arms[1], float)
    truth_cg = np.empty((K + 1, 9))      # at the CG, as the truth source gives it
    w_ib = np.empty((K + 1, 3))
    imu_out = np.empty((K + 1, 6))
    nav_out = np.empty((K + 1, 9))
    sig_out = np.full((K + 1, 9), np.nan)
    gravity = earth.GRAVITY_MODELS[sc.ins.gravity_model]

    last = truth.initial_row()[0]
    truth_cg[0], w_ib[0] = last[T.NAV9], last[T.W]
    errs = imu_model.ImuErrors(sc.imu, 1.0 / dt_imu, np.random.default_rng([sc.seed, 1]))
    pulses = np.zeros((K + 1, 6), np.int64) if errs.quantized else None
    gnss_every = int(round(1.0 / (dt_imu * sc.gnss.rate_hz))) if sc.gnss.enabled else 0   # IMU epochs per fix
    receiver = make_receiver(sc.gnss, np.random.default_rng([sc.seed, 2])) if sc.gnss.enabled else None
    gnss_rows = np.full((K // gnss_every if gnss_every else 0, 1 + FIX_N), np.nan)
    nav_filter = None
    row0 = last.copy()
    row0[T.NAV9] = lever.at_point(last[None, T.NAV9], last[None, T.W], r_imu)[0]
    if sc.filter.model != "none":
        fix0 = None
        if receiver is not None and sc.filter.init == "gnss":
            fix0 = receiver.measure(0.0, lever.at_point(last[None, T.NAV9], last[None, T.W], r_ant)[0])
        nav_filter = NavFilter(sc, errs, row0, dt_imu, K, np.random.default_rng([sc.seed, 3]), r_ant - r_imu, fix0)
        nav = nav_filter.nav
    else:
        nav = _nav_from_row(row0)
    mechanization.write_nav_row(nav, nav_out, 0)
    imu_out[0, 0:3], imu_out[0, 3:6] = last[T.W], last[T.F]

    chunk = max(1, int(round(sc.imu.rate_hz)))
    ideal = imu_model.IdealImu(n_per, dt_truth, r_imu)
    mav = pacer = None
    if stream is not None and stream.get("url") is None and stream.get("tlog") is None:
        from harness.pacing import Pacer
        pacer = Pacer(stream.get("realtime"))         # --realtime without MAVLink: pace the chunks
        chunk = max(1, int(round(sc.imu.rate_hz / 10)))
    elif stream is not None:
        from harness.outputs.mavlink import MavlinkStream
        mav = MavlinkStream(sc, stream.get("url"), stream.get("tlog"), stream.get("realtime"),
                            {"grades": list(config.GRADES), "models": list(config.Filter.model_fields["model"]
                                                                             .annotation.__args__)})
        if stream.get("realtime"):
            chunk = max(1, int(round(sc.imu.rate_hz / 10)))    # a tenth of a second: smooth pacing
    prog = Progress(K * dt_imu, quiet, sc.name)
    k = 0
    try:
        while k < K:
            c = min(chunk, K - k)
            rows, ended = truth.advance(c * n_per)
            allrows = np.vstack([last[None, :], rows])
            c_eff = (allrows.shape[0] - 1) // n_per
            if c_eff == 0:
                break
            dth, dv, dw = ideal.increments(allrows[:c_eff * n_per + 1])
            dth, dv, pc = errs.apply(dth, dv, dw)
            # checked on the measured stream, so a NaN from the sensor model is caught too
            if not (np.isfinite(dth).all() and np.isfinite(dv).all()):
                bad = k + 1 + int(np.argmax(~(np.isfinite(dth).all(1) & np.isfinite(dv).all(1))))
                raise RunError(f"non-finite IMU sample at epoch {bad} (t = {bad * dt_imu:.3f} s)")
            sl = slice(k + 1, k + 1 + c_eff)
            imu_out[sl, 0:3] = dth / dt_imu
            imu_out[sl, 3:6] = dv / dt_imu
            if pc is not None:
                pulses[sl] = pc
            dth, dv = errs.compensate(sc.ins.compensation, dth, dv)
            truth_cg[sl] = allrows[n_per:c_eff * n_per + 1:n_per, T.NAV9]
            w_ib[sl] = allrows[n_per:c_eff * n_per + 1:n_per, T.W]
            gidx = np.full(c_eff, -1, np.int64)
            if receiver is not None:
                _gnss_epochs(sc.gnss, receiver, k, c_eff, gnss_every, t, truth_cg, w_ib, r_ant, gnss_rows, gidx)
            if nav_filter is None:
                mechanization.run_free(nav, dth, dv, dt_imu, gravity, nav_out, k)
            else:
                nav_filter.run(dth, dv, gidx, gnss_rows, nav_out, k)
            if mav is not None:
                _stream_chunk(mav, sc, receiver, nav_filter, t, k, c_eff, nav_out, imu_out, truth_cg, w_ib,
                              r_imu, gidx, gnss_rows)
            if pacer is not None:
                pacer.wait(t[k + c_eff])
            last = allrows[c_eff * n_per]
            k += c_eff
            prog.update(c_eff * dt_imu, k * dt_imu)
            if ended:
                break
    finally:
        prog.close()
        mav_summary = mav.close() if mav is not None else None
    if k < K:
        K = k
        t, truth_cg, w_ib, imu_out, nav_out, sig_out = t[:K + 1], truth_cg[:K + 1], w_ib[:K + 1], \
            imu_out[:K + 1], nav_out[:K + 1], sig_out[:K + 1]
        pulses = pulses[:K + 1] if pulses is not None else None
        gnss_rows = gnss_rows[:K // gnss_every] if gnss_every else gnss_rows
    truth_nav = lever.at_point(truth_cg, w_ib, r_imu)
    truth_nav[:, 6:9] = (truth_nav[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
    err, sig, extra, nis, nees = finish_navigation(K, t, nav_out, truth_nav, nav_filter, gnss_rows)
    sig_out = sig if nav_filter is not None else sig_out
    gn = raw = None
    if receiver is not None:
        gn = gnss_table(gnss_rows)
        raw = receiver.raw_rows()
        extra["gnss"] = receiver.finish_summary()
    if mav_summary is not None:
        extra["mavlink"] = mav_summary
    return RunResult(sc=sc, t=t, truth=truth_nav, imu=imu_out, nav=nav_out, sig=sig_out, err=err, gnss=gn,
                     wall_s=time.perf_counter() - wall0, truth_desc=truth.info_record(sc.duration_s).description,
                     extra=extra, pulses=pulses, gnss_raw=raw, nis=nis, nees=nees)


def finish_navigation(K, t, nav_out, truth_nav, nav_filter, gnss_rows):
    """After the loop: wrap the estimate's angles, refuse a non-finite solution, errors, and the
    filter's sigmas and figures. Returns (err, sig or None, extra, nis, nees)."""
    nav_out[:, 6:9] = (nav_out[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
    if not np.isfinite(nav_out).all():
        bad = int(np.argmax(~np.isfinite(nav_out).all(1)))
        raise RunError(f"navigation solution became non-finite at t = {t[bad]:.3f} s")
    err = nav_errors(nav_out, truth_nav)
    if nav_filter is None:
        return err, None, {}, None, None
    sig, extra = nav_filter.finish(K, t, truth_nav, nav_out, err, gnss_rows)
    return err, sig, extra, nav_filter.nis_series, nav_filter.nees_series


def gnss_table(gnss_rows):
    """gnss.csv's rows from the fix rows: times kept, values empty where not valid, degrees."""
    gn = gnss_rows[~np.isnan(gnss_rows[:, 0])][:, :8].copy()
    gn[gn[:, 1] < 0.5, 2:] = np.nan
    gn[:, 2:4] *= RAD_TO_DEG
    return gn


def _gnss_epochs(cfg, receiver, k, c_eff, every, t, truth_cg, w_ib, r_ant, gnss_rows, gidx):
    """Fixes due in this chunk: truth at the antenna at (t - latency), by linear interpolation
    between IMU epochs, through the receiver model."""
    dt = t[1] - t[0]
    for j in range(c_eff):
        e = k + 1 + j
        if e % every or e // every - 1 >= gnss_rows.shape[0]:
            continue
        m = e // every - 1
        x = max(e - cfg.latency_s / dt, 0.0)
        i0 = min(int(np.floor(x)), e)
        i1 = min(i0 + 1, e)
        a = x - i0
        ant = lever.at_point(truth_cg[[i0, i1]], w_ib[[i0, i1]], r_ant)
        d = ant[1] - ant[0]
        d[6:9] = (d[6:9] + np.pi) % (2 * np.pi) - np.pi
        gnss_rows[m, 0] = t[e]
        gnss_rows[m, 1:] = receiver.measure(t[e], ant[0] + a * d)
        ol = cfg.outliers
        if ol.every_s > 0 and gnss_rows[m, 1] > 0.5 and abs(t[e] / ol.every_s - round(t[e] / ol.every_s)) < 1e-9:
            r_n, _ = earth.radii_vec(gnss_rows[m, 2])
            gnss_rows[m, 2] += ol.size_m / (r_n + gnss_rows[m, 4])
        gidx[j] = m


def _stream_chunk(mav, sc, receiver, nav_filter, t, k, c, nav_out, imu_out, truth_cg, w_ib, r_imu, gidx, gnss_rows):
    """Hand one chunk to the MAVLink stream: estimate, its sigmas, measured IMU, truth at the IMU
    and the GNSS fixes (with the constellation's satellite count and DOPs)."""
    from harness.sensors.gnss import fix_geometry
    sl = slice(k + 1, k + 1 + c)
    tru = lever.at_point(truth_cg[sl], w_ib[sl], r_imu)
    sig = (np.sqrt(np.maximum(np.einsum("kii->ki", nav_filter.P9[sl]), 0.0)) if nav_filter is not None
           else np.full((c, 9), np.nan))
    fixes = {}
    for j in np.flatnonzero(gidx >= 0):
        e = k + 1 + j
        row = gnss_rows[gidx[j], 1:]
        if row[0] > 0.5:
            n, hdop, vdop = fix_geometry(sc.gnss, receiver, t[e], tru[j])
            fixes[e] = (1.0, *row[1:7].tolist(), n, hdop, vdop, float(np.sqrt(row[7] + row[8])), float(np.sqrt(row[9])))
        else:
            fixes[e] = (0.0,) + (0.0,) * 11
    mav.chunk(t, k, k + c, nav_out[sl], sig, imu_out[sl], tru, fixes)
