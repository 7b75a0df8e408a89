"""Recorded data through the INS and filter: ``truth.source: recorded``.

The IMU log (``imu.file``) is used as measured: no error model is added. Its formats
(``imu.format``): ``imu_csv`` (imu.csv's columns: rows are interval means), ``csv`` (any CSV with
``imu.columns`` naming or numbering the t, wx..fz columns and ``imu.units``), ``rtklibexplorer``
(ax, ay, az in g, gx, gy, gz in deg/s, IMU milliseconds; GPS time from the ``.tag`` file beside
it) and ``kf_gins`` (KF-GINS/i2Nav increments: GPS seconds of week, dtheta rad, dv m/s, no
header). ``imu.sampling: instant`` turns instantaneous samples into interval means by the
trapezoid rule. ``imu.time_offset_s`` shifts the log; ``imu.mounting_rpy_deg`` rotates it into
body axes; gaps are filled by interpolation with a warning on stderr.

GNSS (``gnss.file``): gnss.csv's format, or an RTKLIB ``.pos`` solution (its sigmas scaled by
``gnss.quality_scale`` for Q = fixed, float, single, floored at ``gnss.min_sigma_m``). Truth
(``truth.file``, optional): truth.csv's format, Groves' profile format, or an RTKLIB ``.pos``
used as reference (its fixed epochs; no attitude). Errors are computed wherever truth exists.
Every time is placed on the IMU's time base; t_s = 0 is the run's first epoch.
"""
from __future__ import annotations

import re
import struct
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from harness.errors import UserError
from harness.ins import earth
from harness.units import DEG_TO_RAD, DPH_TO_RADPS, FT_TO_M, G0_MPS2

GPS_EPOCH = datetime(1980, 1, 6, tzinfo=timezone.utc)
UNIX_TO_GPS_S = 315964800.0
RATE = {"rad/s": 1.0, "deg/s": DEG_TO_RAD, "deg/h": DPH_TO_RADPS}
ACCEL = {"m/s^2": 1.0, "g": G0_MPS2, "mg": 1e-3 * G0_MPS2, "ft/s^2": FT_TO_M}
TIME = {"s": 1.0, "ms": 1e-3, "us": 1e-6}


def _resolve(name, scenario_path):
    p = Path(name)
    return p if p.is_absolute() else Path(scenario_path).parent / p


# ---------------------------------------------------------------- IMU logs
def read_imu(cfg, scenario_path):
    """(t (s), w (rad/s), f (m/s^2), sampling) in the log's axes, sorted and checked."""
    f = _resolve(cfg.file, scenario_path)
    if not f.is_file():
        raise UserError(f"{scenario_path}: imu.file: file not found: {cfg.file}")
    fmt = cfg.format
    if fmt == "rtklibexplorer":
        t, w, a = _read_rtklibexplorer(f)
        sampling = "instant"
    elif fmt == "kf_gins":
        d = _loadtxt(f, None, 7, "KF-GINS IMU (t, dtheta x3 rad, dv x3 m/s)")
        dt = np.diff(d[:, 0], prepend=d[0, 0] - np.median(np.diff(d[:, 0])))
        t, w, a, sampling = d[:, 0], d[:, 1:4] / dt[:, None], d[:, 4:7] / dt[:, None], "mean"
    else:
        header = f.open().readline().strip().split(",")
        if fmt == "imu_csv":
            need = ["t_s", "wx_radps", "wy_radps", "wz_radps", "fx_mps2", "fy_mps2", "fz_mps2"]
            miss = [c for c in need if c not in header]
            if miss:
                raise UserError(f"{f}: missing column(s) {', '.join(miss)} (imu.csv's format); or set imu.format")
            cols, units, sampling = [header.index(c) for c in need], None, "mean"
        else:
            m = cfg.columns
            miss = [k for k in ("t", "wx", "wy", "wz", "fx", "fy", "fz") if k not in m]
            if miss:
                raise UserError(f"{scenario_path}: imu.columns: missing {', '.join(miss)}")
            cols = []
            for k in ("t", "wx", "wy", "wz", "fx", "fy", "fz"):
                c = m[k]
                if isinstance(c, int):
                    cols.append(c)
                elif c in header:
                    cols.append(header.index(c))
                else:
                    raise UserError(f"{scenario_path}: imu.columns.{k}: no column {c!r} in {f.name}; "
                                    f"it has: {', '.join(header[:12])}")
            units, sampling = cfg.units, cfg.sampling
        skip = 0 if all(_isnum(h) for h in header) else 1
        d = _loadtxt(f, cols, 7, "IMU", skip)
        t = d[:, 0]
        w, a = d[:, 1:4], d[:, 4:7]
        if units is not None:
            t, w, a = t * TIME[units.time], w * RATE[units.rate], a * ACCEL[units.accel]
        if fmt == "imu_csv":
            t, w, a = t[1:], w[1:], a[1:]          # row 0 is the initial truth, not a sample
    t = t + cfg.time_offset_s
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise UserError(f"{f}: time stamps not increasing at sample {i} (t = {t[i]:.6f} s after {t[i - 1]:.6f} s)")
    return t, w, a, sampling


def _isnum(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


def _delimiter(f):
    with open(f) as fh:
        for ln in fh:
            if ln.strip() and not ln.startswith(("%", "#")):
                return "," if "," in ln else None
    return None


def _loadtxt(f, cols, n, what, skip=0):
    try:
        d = np.loadtxt(f, delimiter=_delimiter(f), skiprows=skip, usecols=cols, ndmin=2, comments=("#", "%"))
    except (ValueError, IndexError) as e:
        raise UserError(f"{f}: not a {what} file: {str(e).splitlines()[0]}") from None
    if d.shape[1] < n:
        raise UserError(f"{f}: {d.shape[1]} columns, {what} needs {n}")
    return d


def _read_rtklibexplorer(f):
    """ax, ay, az (g), gx, gy, gz (deg/s), IMU ms; GPS time from the RTKLIB time-tag file: each
    tag record gives the logger tick (ms) at which a file position arrived; the IMU clock is
    fitted to the earliest arrivals (offset and rate)."""
    tag = Path(str(f) + ".tag")
    if not tag.is_file():
        raise UserError(f"{f}: rtklibexplorer format needs its time-tag file {tag.name} beside it")
    raw = f.read_bytes()
    rows, ends = [], []
    pos = 0
    for line in raw.split(b"\n"):
        pos += len(line) + 1
        parts = line.strip().split(b",")
        if len(parts) == 7 and all(parts):
            try:
                rows.append([float(x) for x in parts])
                ends.append(pos)
            except ValueError:
                pass
    d = np.array(rows)
    ends = np.array(ends)
    tb = tag.read_bytes()
    tick0, sec = struct.unpack("<II", tb[60:68])
    frac, = struct.unpack("<d", tb[68:76])
    rec = np.frombuffer(tb[76:76 + (len(tb) - 76) // 8 * 8], dtype="<u4").reshape(-1, 2)
    t_tag = sec - UNIX_TO_GPS_S + frac + rec[:, 0] * 1e-3        # GPS seconds of each record
    i = np.searchsorted(rec[:, 1], ends)                          # first record holding each row's end
    ok = i < rec.shape[0]
    arrive = t_tag[np.minimum(i, rec.shape[0] - 1)]
    ms = d[:, 6]
    # arrival = offset + ms / 1000 + latency, latency >= 0: both clocks count milliseconds, so
    # the offset is the low edge of (arrival - ms / 1000). The tags index the logged stream,
    # whose bytes drift from the CSV's over the file (2 % by the end here), so only the first
    # 20 s are used, and the smallest latency seen there
    y = (arrive - ms * 1e-3)[ok & (ms - ms[0] < 20000)]
    t = y.min() + ms * 1e-3
    return t, d[:, 3:6] * DEG_TO_RAD, d[:, 0:3] * G0_MPS2


def to_uniform(t, w, a, sampling, rate_hint=None):
    """Interval means on a uniform grid at the log's rate (gaps filled, with a warning)."""
    dt = float(np.median(np.diff(t))) if rate_hint is None else 1.0 / rate_hint
    n = int(np.floor((t[-1] - t[0]) / dt + 1e-6))
    grid = t[0] + np.arange(n + 1) * dt
    gaps = np.diff(t) > 1.5 * dt
    if gaps.any():
        big = float(np.diff(t).max())
        print(f"harness: warning: IMU log has {int(gaps.sum())} gap(s) (largest {big:.3f} s); "
              "filled by interpolation", file=sys.stderr)
    if sampling == "instant":
        wi = np.stack([np.interp(grid, t, w[:, i]) for i in range(3)], 1)
        ai = np.stack([np.interp(grid, t, a[:, i]) for i in range(3)], 1)
        wm, am = 0.5 * (wi[1:] + wi[:-1]), 0.5 * (ai[1:] + ai[:-1])
    else:   # a row at t_k is the mean over (t_k - dt, t_k]
        wm = np.stack([np.interp(grid[1:], t, w[:, i]) for i in range(3)], 1)
        am = np.stack([np.interp(grid[1:], t, a[:, i]) for i in range(3)], 1)
    return grid, wm, am, dt


def mounting(rpys):
    """IMU -> body rotation from a list of (roll, pitch, yaw) rotations applied in turn."""
    C = np.eye(3)
    for r in rpys:
        C = Rotation.from_euler("ZYX", [r[2], r[1], r[0]], degrees=True).as_matrix() @ C
    return C


# ---------------------------------------------------------------- GNSS and reference files
def read_pos(f):
    """RTKLIB .pos: (t GPS s, lat, lon rad, h, Q, sdn, sde, sdu, vn, ve, vd, sdvn, sdve, sdvu)."""
    rows = []
    for ln in Path(f).read_text().splitlines():
        if ln.startswith("%") or not ln.strip():
            continue
        p = ln.split()
        try:
            ts = datetime.strptime(p[0] + " " + p[1], "%Y/%m/%d %H:%M:%S.%f").replace(tzinfo=timezone.utc)
            v = [float(x) for x in p[2:]]
        except (ValueError, IndexError):
            raise UserError(f"{f}: not an RTKLIB .pos line: {ln[:60]!r}") from None
        t = (ts - GPS_EPOCH).total_seconds()
        # after the position: Q, ns, sdn, sde, sdu, sdne, sdeu, sdun, age, ratio, vn, ve, vu, sdvn, sdve, sdvu
        vel = v[13:16] if len(v) >= 19 else [np.nan] * 3
        sv = v[16:19] if len(v) >= 19 else [np.nan] * 3
        rows.append([t, v[0] * DEG_TO_RAD, v[1] * DEG_TO_RAD, v[2], v[3], v[5], v[6], v[7],
                     vel[0], vel[1], -vel[2], sv[0], sv[1], sv[2]])
    if not rows:
        raise UserError(f"{f}: no solution lines")
    return np.array(rows)


def _is_pos(f):
    with open(f) as fh:
        return fh.readline().startswith("%") or bool(re.match(r"\d{4}/\d\d/\d\d ", fh.readline()))


def read_gnss(cfg, scenario_path):
    """Fixes: (t, valid, lat, lon, h, vn, ve, vd, R x6) on the log's time base."""
    f = _resolve(cfg.file, scenario_path)
    if not f.is_file():
        raise UserError(f"{scenario_path}: gnss.file: file not found: {cfg.file}")
    if _is_pos(f):
        d = read_pos(f)
        q = d[:, 4]
        scale = np.where(q == 1, cfg.quality_scale["fixed"], np.where(q == 2, cfg.quality_scale["float"],
                                                                         cfg.quality_scale["single"]))
        sp = np.maximum(d[:, 5:8] * scale[:, None], cfg.min_sigma_m)
        sv = np.maximum(np.nan_to_num(d[:, 11:14], nan=0.1) * scale[:, None], cfg.min_vel_sigma_mps)
        vel = np.nan_to_num(d[:, 8:11])
        return np.column_stack([d[:, 0], np.ones(len(d)), d[:, 1:4], vel, sp ** 2, sv ** 2])
    if _delimiter(f) is None:      # KF-GINS / i2Nav GNSS: t, lat, lon (deg), h, std N, E, U (m)
        d = _loadtxt(f, None, 7, "KF-GINS GNSS (t, lat, lon, h, std N, E, U)")
        sp = np.maximum(d[:, 4:7], cfg.min_sigma_m)
        return np.column_stack([d[:, 0], np.ones(len(d)), d[:, 1:3] * DEG_TO_RAD, d[:, 3], np.zeros((len(d), 3)),
                                sp ** 2, np.full((len(d), 3), 1e6)])
    header = f.open().readline().strip().split(",")
    need = ["t_s", "valid", "lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps"]
    miss = [c for c in need if c not in header]
    if miss:
        raise UserError(f"{f}: missing column(s) {', '.join(miss)}; a GNSS file is gnss.csv's format or RTKLIB .pos")
    d = np.genfromtxt(f, delimiter=",", skip_header=1, usecols=[header.index(c) for c in need])
    d = d[np.isfinite(d[:, 2])]
    R = np.tile(np.concatenate([np.square(cfg.pos_sigma_m), np.square(cfg.vel_sigma_mps)]), (len(d), 1))
    return np.column_stack([d[:, 0], d[:, 1], d[:, 2:4] * DEG_TO_RAD, d[:, 4:8], R])


def read_truth(sc, scenario_path):
    """Reference (t, lat, lon, h, vN, vE, vD, roll, pitch, yaw) or None; NaN where unknown."""
    if sc.truth.file is None:
        return None
    f = _resolve(sc.truth.file, scenario_path)
    if not f.is_file():
        raise UserError(f"{scenario_path}: truth.file: file not found: {sc.truth.file}")
    if _is_pos(f):
        d = read_pos(f)
        d = d[d[:, 4] == 1]                                   # fixed solutions only
        return np.column_stack([d[:, 0], d[:, 1:4], d[:, 8:11], np.full((len(d), 3), np.nan)])
    if _delimiter(f) is None:      # KF-GINS / i2Nav reference .nav: week, sow, lat, lon, h, vN, vE, vD, r, p, y
        d = _loadtxt(f, None, 11, "KF-GINS .nav (week, sow, lat, lon, h, vN, vE, vD, roll, pitch, yaw)")
        d = d[:, 1:11].copy()
        d[:, [1, 2, 7, 8, 9]] *= DEG_TO_RAD
        return d
    from harness.truth.trajectory import read
    return read(f, f"{scenario_path}: truth.file")


def interp_truth(tr, t):
    """Reference at times t (NaN outside it or across gaps longer than 1 s)."""
    out = np.full((t.size, 9), np.nan)
    if tr is None:
        return out
    for i in range(9):
        col = tr[:, 1 + i]
        if i >= 6:
            col = np.unwrap(col)
        out[:, i] = np.interp(t, tr[:, 0], col, left=np.nan, right=np.nan)
    j = np.clip(np.searchsorted(tr[:, 0], t), 1, len(tr) - 1)
    out[(tr[j, 0] - tr[j - 1, 0]) > 1.0] = np.nan
    out[:, 6:9] = (out[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
    return out


# ---------------------------------------------------------------- alignment and rest detection
def level(f_mean):
    """Roll and pitch from the mean specific force at rest (body axes)."""
    fx, fy, fz = f_mean
    return np.arctan2(-fy, -fz), np.arctan2(fx, np.hypot(fy, fz))


def at_rest(w, a, dt, window_s=1.0, w_max=0.02, a_tol=0.1):
    """Epochs where the IMU is at rest: over a sliding window the rate stays small and the
    specific force keeps its magnitude (1 g) and direction."""
    n = max(2, int(round(window_s / dt)))
    k = np.ones(n) / n
    wn = np.convolve(np.linalg.norm(w, axis=1), k, "same")
    am = np.stack([np.convolve(a[:, i], k, "same") for i in range(3)], 1)
    dev = np.convolve(np.linalg.norm(a - am, axis=1), k, "same")
    return (wn < w_max) & (dev < a_tol) & (np.abs(np.linalg.norm(am, axis=1) - G0_MPS2) < 0.3)


# ---------------------------------------------------------------- the run
def run(sc, path, quiet=True):
    """Run a recorded-data scenario; returns a stepper.RunResult."""
    import time
    from harness import stepper
    from harness.filter.navfilter import NavFilter
    from harness.ins import mechanization
    from harness.sensors import imu as imu_model
    from harness.truth.record import T

    wall0 = time.perf_counter()
    t_raw, w, a, sampling = read_imu(sc.imu, path)
    grid, wm, am, dt = to_uniform(t_raw, w, a, sampling)
    Cm = mounting(sc.imu.mounting_rpy_deg)
    wm, am = wm @ Cm.T, am @ Cm.T
    ref = read_truth(sc, path)
    fixes = read_gnss(sc.gnss, path) if (sc.gnss.enabled and sc.gnss.file) else None
    r_imu = np.asarray(sc.imu.lever_arm_m or (0.0, 0.0, 0.0), float)
    r_ant = np.asarray(sc.gnss.lever_arm_m or (0.0, 0.0, 0.0), float)
    lever = r_ant - r_imu

    # the first epoch: where truth (or a fix) exists, or where the vehicle moves (align)
    fc = sc.filter
    k0 = 0
    if fc.init == "align" or (fc.model != "none" and fc.init == "gnss") or ref is None:
        if fixes is None:
            raise UserError(f"{path}: gnss.file: without truth.file the start needs GNSS fixes")
        if fc.init == "align":
            speed = np.hypot(fixes[:, 5], fixes[:, 6])
            moving = np.flatnonzero(speed > fc.align_speed_mps)
            if moving.size == 0:
                raise UserError(f"{path}: filter.align_speed_mps: the GNSS speed never exceeds "
                                f"{fc.align_speed_mps:g} m/s; nothing to take the heading from")
            f0 = fixes[moving[0]]
        else:
            f0 = fixes[0]
        k0 = int(np.searchsorted(grid, f0[0] - 1e-9))
    else:
        k0 = int(np.searchsorted(grid, ref[0, 0] - 1e-9))
    K = min(len(grid) - 1 - k0, int(np.floor(sc.duration_s / dt + 1e-9)))
    if K < 10:
        raise UserError(f"{path}: imu.file: fewer than 10 IMU epochs after the start")
    t = np.arange(K + 1) * dt
    tg = grid[k0:k0 + K + 1]
    dth = wm[k0:k0 + K] * dt
    dvv = am[k0:k0 + K] * dt
    truth_nav = interp_truth(ref, tg)

    row0 = np.zeros(T.N)
    row0[T.W], row0[T.F] = wm[k0], am[k0]
    att_exact = False
    if fc.init == "truth" or (ref is not None and fc.model == "none" and fc.init != "align"):
        row0[T.NAV9] = truth_nav[0]
        if not np.isfinite(truth_nav[0]).all():
            raise UserError(f"{path}: truth.file: no full state (with attitude) at the first epoch to start from")
    else:
        rest = at_rest(wm[max(0, k0 - 3000):k0 + 1], am[max(0, k0 - 3000):k0 + 1], dt)
        use = am[max(0, k0 - 3000):k0 + 1][rest] if rest.any() else am[max(0, k0 - 100):k0 + 1]
        roll, pitch = level(use.mean(axis=0))
        row0[T.LAT:T.H + 1], row0[T.VEL] = f0[2:5], f0[5:8]
        row0[T.ROLL], row0[T.PITCH], row0[T.YAW] = roll, pitch, np.arctan2(f0[6], f0[5])
        att_exact = True
    errs = imu_model.ImuErrors(sc.imu, 1.0 / dt, np.random.default_rng([sc.seed, 1]))
    gnss_rows, gidx_all = _place_fixes(sc, fixes, tg, K, dt)
    nav_out = np.empty((K + 1, 9))
    if fc.model != "none":
        fix0 = None
        if fc.init != "truth":
            fix0 = np.concatenate([[1.0], row0[T.LAT:T.H + 1], row0[T.VEL],
                                   f0[8:14] if fixes is not None else np.ones(6)])
        nav_filter = NavFilter(sc, errs, row0, dt, K, np.random.default_rng([sc.seed, 3]), lever, fix0,
                               att_exact=att_exact)
        nav = nav_filter.nav
    else:
        nav_filter = None
        C = Rotation.from_euler("ZYX", [row0[T.YAW], row0[T.PITCH], row0[T.ROLL]]).as_matrix()
        nav = mechanization.new_nav(row0[T.LAT], row0[T.LON], row0[T.H], row0[T.VEL], C)
    mechanization.write_nav_row(nav, nav_out, 0)
    gravity = earth.GRAVITY_MODELS[sc.ins.gravity_model]
    zupt = np.zeros(K, np.bool_)
    if fc.zupt and nav_filter is not None:
        rest = at_rest(wm[k0:k0 + K], am[k0:k0 + K], dt)
        every = max(1, int(round(0.1 / dt)))              # 10 Hz while at rest
        zupt[::every] = rest[::every]
    chunk = max(1, int(round(1.0 / dt)))
    prog = stepper.Progress(K * dt, quiet, sc.name)
    try:
        for k in range(0, K, chunk):
            c = min(chunk, K - k)
            if nav_filter is None:
                mechanization.run_free(nav, dth[k:k + c], dvv[k:k + c], dt, gravity, nav_out, k)
            else:
                nav_filter.run(dth[k:k + c], dvv[k:k + c], gidx_all[k:k + c], gnss_rows, nav_out, k, zupt[k:k + c])
            prog.update(c * dt, (k + c) * dt)
    finally:
        prog.close()
    err, sig, extra, nis, nees = stepper.finish_navigation(K, t, nav_out, truth_nav, nav_filter, gnss_rows)
    if sig is None:
        sig = np.full((K + 1, 9), np.nan)
    imu_out = np.vstack([np.concatenate([wm[k0], am[k0]])[None, :], np.hstack([wm[k0:k0 + K], am[k0:k0 + K]])])
    gn = None
    if fixes is not None:
        gn = stepper.gnss_table(gnss_rows)
        extra["gnss"] = {"mode": "file", "fixes": int(len(gn))}
    extra["recorded"] = {"imu_rate_hz": round(1.0 / dt, 6), "start_gps_s": float(tg[0]),
                         "init": "align (levelled, GNSS heading)" if att_exact else fc.init}
    desc = f"recorded {Path(sc.imu.file).name}" + (f" against {Path(sc.truth.file).name}" if sc.truth.file else "")
    return stepper.RunResult(sc=sc, t=t, truth=truth_nav, imu=imu_out, nav=nav_out, sig=sig, err=err, gnss=gn,
                             wall_s=time.perf_counter() - wall0, truth_desc=desc, extra=extra, nis=nis, nees=nees)


def _place_fixes(sc, fixes, tg, K, dt):
    """Each fix on the first IMU epoch at or after it, moved forward by its own velocity."""
    gidx = np.full(K, -1, np.int64)
    if fixes is None:
        return np.full((0, 14), np.nan), gidx
    m = (fixes[:, 0] > tg[0]) & (fixes[:, 0] <= tg[-1])
    fx = fixes[m]
    rows = np.full((len(fx), 14), np.nan)
    used = set()
    for i, f in enumerate(fx):
        e = int(np.ceil((f[0] - tg[0]) / dt - 1e-9))
        if e < 1 or e > K or e in used:
            continue
        used.add(e)
        lead = tg[e] - f[0]
        r_n, r_e = earth.radii_vec(f[2])
        rows[i, 0] = tg[e] - tg[0]
        valid = f[1] > 0.5 and not any(o.start_s <= rows[i, 0] <= o.end_s for o in sc.gnss.outages)
        rows[i, 1] = 1.0 if valid else 0.0
        rows[i, 2] = f[2] + f[5] * lead / (r_n + f[4])
        rows[i, 3] = f[3] + f[6] * lead / ((r_e + f[4]) * np.cos(f[2]))
        rows[i, 4] = f[4] - f[7] * lead
        rows[i, 5:8] = f[5:8]
        rows[i, 8:14] = f[8:14]
        gidx[e - 1] = i
    return rows, gidx
