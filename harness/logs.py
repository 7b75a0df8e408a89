"""Readers of recorded logs: IMU logs, GNSS solution files and references, on their own time base.

IMU logs (``ImuLogSpec.format``): ``imu_csv`` (imu.csv's columns: rows are interval means),
``csv`` (any CSV with ``imu.columns`` naming or numbering the t, wx..fz columns and
``imu.units``), ``rtklibexplorer`` (ax, ay, az in g, gx, gy, gz in deg/s, IMU milliseconds; GPS
time from the ``.tag`` file beside it) and ``kf_gins`` (KF-GINS/i2Nav increments: GPS seconds of
week, dtheta rad, dv m/s, no header). Samples are interval means (``sampling: mean``) or
instantaneous (``instant``, turned into interval means by the trapezoid rule); gaps are filled
by interpolation with a warning on stderr. The IMU's axes are kept (the INS front end rotates
them into body axes, ins/frontend.py).

GNSS files: gnss.csv's format, an RTKLIB ``.pos`` solution (its sigmas scaled by the quality
scale for Q = fixed, float, single, floored), or KF-GINS GNSS (t, lat, lon, h, std N, E, U).
References: truth.csv's format, Groves' profile format, an RTKLIB ``.pos`` (its fixed epochs; no
attitude) or a KF-GINS ``.nav``.
"""
from __future__ import annotations

import re
import struct
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from harness import flightlog, tables
from harness.errors import UserError
from harness.flightlog import FORMATS as LOG_FORMATS
from harness.ins import earth
from harness.ins.earth import wrap_pi
from harness.layout import FIX_R_POS, FIX_R_VEL, Fill, Fix, Nav9
from harness.specs import GnssLogSpec, ImuLogSpec
from harness.timescales import UNIX_TO_GPS_S
from harness.units import DEG_TO_RAD, G0_MPS2

GPS_EPOCH = datetime(1980, 1, 6, tzinfo=timezone.utc)
IMU_KEYS = ("t", "wx", "wy", "wz", "fx", "fy", "fz")
IMU_CSV_COLS = ("t_s", "wx_radps", "wy_radps", "wz_radps", "fx_mps2", "fy_mps2", "fz_mps2")
GNSS_CSV_COLS = ("t_s", "valid", "lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps")
# a log array's columns: t, then body rate, then specific force
LOG_T, LOG_W, LOG_F = 0, slice(1, 4), slice(4, 7)
# a reference array's columns: t, then the Nav9 row
REF_T, REF_NAV = 0, slice(1, 10)


def default_sampling(fmt, spec=None):
    """What a format's rows are when the scenario does not say: the device's own output (an
    autopilot log's stream says itself)."""
    if fmt in LOG_FORMATS and spec is not None:
        return flightlog.read(spec.file, fmt).stream("imu", spec.instance, "imu.instance").sampling
    return "instant" if fmt == "rtklibexplorer" else "mean"


# ---------------------------------------------------------------- IMU logs
W_MAX_RADPS, F_MAX_MPS2 = 1000.0, 1.0e4     # physical limits of a log's rates and specific forces
T_MAX_S = 1.0e10                             # time stamps: GPS or Unix seconds at most
MIN_IMU_ROWS = 3


def read_imu(spec: ImuLogSpec):
    """(t (s), w (rad/s), f (m/s^2)) in the log's axes, with the time offset, checked."""
    f = spec.file
    fmt = spec.format
    if fmt in LOG_FORMATS:                  # an autopilot log (harness/flightlog): its rows are decoded already
        s = flightlog.read(f, fmt).stream("imu", spec.instance, "imu.instance")
        t, w, a = s.t, s.w, s.f
        bad = ~(np.isfinite(w).all(1) & np.isfinite(a).all(1))
        if bad.any():
            t, w, a = t[~bad], w[~bad], a[~bad]
        if t.size < MIN_IMU_ROWS:
            raise UserError(f"{f}: {t.size} IMU samples in {s.source}; at least {MIN_IMU_ROWS} are needed")
        nums = np.arange(1, t.size + 1)
        names = (f"{s.source} time", f"{s.source} rate", f"{s.source} specific force")
    elif fmt == "rtklibexplorer":
        t, w, a = _read_rtklibexplorer(f)
        nums = np.arange(1, len(t) + 1)
        names = ("ms", "gx", "gy", "gz", "ax", "ay", "az")
    elif fmt == "kf_gins":
        nums, lines = tables.lines_of(f, "a KF-GINS IMU file")
        d, nums = tables.parse(f, "a KF-GINS IMU file (t, dtheta x3 rad, dv x3 m/s)", nums, lines, list(range(7)),
                               KF_GINS_IMU_NAMES, tables.delimiter_of(lines), min_rows=MIN_IMU_ROWS)
        tables.increasing(f, d[:, 0], nums, "t")
        names = KF_GINS_IMU_NAMES
        dt = np.diff(d[:, 0], prepend=d[0, 0] - np.median(np.diff(d[:, 0])))
        t, w, a = d[:, 0], d[:, 1:4] / dt[:, None], d[:, 4:7] / dt[:, None]
    else:
        what = "an IMU log (imu.csv's columns)" if fmt == "imu_csv" else "an IMU log (imu.columns)"
        nums, lines = tables.lines_of(f, what)
        if not lines:
            raise UserError(f"{f}: empty; {what} has a header line and data rows")
        header = tables.split(lines[0], ",")
        if fmt == "imu_csv":
            miss = [c for c in IMU_CSV_COLS if c not in header]
            if miss:
                raise UserError(f"{f}: missing column(s) {', '.join(miss)} (imu.csv's format); or set imu.format")
            cols = [header.index(c) for c in IMU_CSV_COLS]
        else:
            m = spec.columns
            miss = [k for k in IMU_KEYS if k not in m]
            if miss:
                raise UserError(f"imu.columns: missing {', '.join(miss)}")
            cols = []
            for k in IMU_KEYS:
                c = m[k]
                if isinstance(c, int):
                    cols.append(c)
                elif c in header:
                    cols.append(header.index(c))
                else:
                    raise UserError(f"imu.columns.{k}: no column {c!r} in {f.name}; it has: {', '.join(header[:12])}")
        skip = 0 if all(_isnum(h) for h in header) else 1
        names = [header[c] if skip and c < len(header) else str(c) for c in cols]
        d, nums = tables.parse(f, what, nums[skip:], lines[skip:], cols, names, ",",
                               min_rows=MIN_IMU_ROWS + (fmt == "imu_csv"))
        t, w, a = d[:, LOG_T] * spec.time_scale, d[:, LOG_W] * spec.rate_scale, d[:, LOG_F] * spec.accel_scale
        if fmt == "imu_csv":
            t, w, a, nums = t[1:], w[1:], a[1:], nums[1:]      # row 0 is the initial truth, not a sample
    t = t + (spec.time_offset if spec.time_offset != "auto" else 0.0)     # auto: the feed estimates it
    tables.within(f, t, nums, names[LOG_T], -T_MAX_S, T_MAX_S, "s")
    tables.increasing(f, t, nums, names[LOG_T])
    tables.within(f, w, nums, names[LOG_W], -W_MAX_RADPS, W_MAX_RADPS, "rad/s")
    tables.within(f, a, nums, names[LOG_F], -F_MAX_MPS2, F_MAX_MPS2, "m/s^2")
    return t, w, a


KF_GINS_IMU_NAMES = ("t", "dtheta_x", "dtheta_y", "dtheta_z", "dv_x", "dv_y", "dv_z")


def _isnum(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


def _read_rtklibexplorer(f):
    """ax, ay, az (g), gx, gy, gz (deg/s), IMU ms; GPS time from the RTKLIB time-tag file: each
    tag record gives the logger tick (ms) at which a file position arrived; the IMU clock is
    fitted to the earliest arrivals (offset and rate)."""
    tag = Path(str(f) + ".tag")
    if not tag.is_file():
        raise UserError(f"{f}: rtklibexplorer format needs its time-tag file {tag.name} beside it")
    tables.text_lines(f, "an rtklibexplorer IMU log")           # binary or not UTF-8: one line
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
    if len(rows) < MIN_IMU_ROWS:
        raise UserError(f"{f}: {len(rows)} IMU row(s) of 7 numbers (ax, ay, az, gx, gy, gz, ms); at least "
                        f"{MIN_IMU_ROWS} needed")
    d = np.array(rows)
    ends = np.array(ends)
    tb = tag.read_bytes()
    if len(tb) < 84:
        raise UserError(f"{tag}: {len(tb)} bytes; an RTKLIB time-tag file has a 76-byte header and 8-byte records")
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
    """Interval means on a uniform grid at the log's rate (gaps filled): (grid (n + 1,), w (n, 3),
    f (n, 3), dt, a warning or None, fill); row i is the mean over (grid[i], grid[i + 1]]. Without
    a rate, the step is the span over its whole number of median steps (gaps counted), so that the
    grid meets the last stamp instead of drifting from the stamps by the median's rounding
    error (which put fixes one epoch late). ``fill`` (n, 6) or None: per interval filled across a
    gap, the variance of its angle and velocity increments (``fill_variance``)."""
    if rate_hint is None:
        med = float(np.median(np.diff(t)))
        dt = float((t[-1] - t[0]) / max(1, round((t[-1] - t[0]) / med)))
    else:
        dt = 1.0 / rate_hint
    n = int(np.floor((t[-1] - t[0]) / dt + 1e-6))
    grid = t[0] + np.arange(n + 1) * dt
    gaps = np.diff(t) > 1.5 * dt
    note = fill = None
    if sampling == "instant":
        wi = np.stack([np.interp(grid, t, w[:, i]) for i in range(3)], 1)
        ai = np.stack([np.interp(grid, t, a[:, i]) for i in range(3)], 1)
        wm, am = 0.5 * (wi[1:] + wi[:-1]), 0.5 * (ai[1:] + ai[:-1])
    else:   # a row at t_k is the mean over (t_k - dt, t_k]
        wm = np.stack([np.interp(grid[1:], t, w[:, i]) for i in range(3)], 1)
        am = np.stack([np.interp(grid[1:], t, a[:, i]) for i in range(3)], 1)
    if gaps.any():
        fill, sig = fill_variance(t, w, a, gaps, grid, dt)
        note = (f"IMU log has {int(gaps.sum())} gap(s) (largest {float(np.diff(t).max()):.3f} s); filled by "
                f"interpolation, the filter told the fill may be wrong by up to {np.degrees(sig[0]):.2g} deg and "
                f"{sig[1]:.2g} m/s (the most that filling a span so long errs elsewhere in this log)")
    return grid, wm, am, dt, note, fill


def fill_variance(t, w, a, gaps, grid, dt):
    """What the filter is told of a span filled across a gap: per gap of length L, the largest
    error that a linear fill of a span of L makes anywhere else in the same log (the rows' own
    integral over every window of L against the trapezoid of its ends, per axis: a 0.5 s gap at
    a pull-up misses 3.4 deg of pitch that its ends do not show), as a variance spread over the
    gap's filled intervals. Returns ((n, 6) variances, (the largest angle sigma, rad, and
    velocity sigma, m/s))."""
    fill = np.zeros((grid.size - 1, Fill.N))
    worst = np.zeros(2)
    step = np.diff(t)
    cw = np.vstack([np.zeros(3), np.cumsum(w[1:] * step[:, None], 0)])   # the rows' integral (a row: its interval)
    ca = np.vstack([np.zeros(3), np.cumsum(a[1:] * step[:, None], 0)])
    inside = np.searchsorted(t, grid[1:], "left")          # the first stamp at or after each interval's end
    for g in np.flatnonzero(gaps):
        L = t[g + 1] - t[g]
        m = max(1, int(round(L / dt)))                      # rows in a window of L (the log's own spacing)
        m = min(m, t.size - 1)
        sig = np.empty(Fill.N)
        for c0, (cum, x) in zip((Fill.ANGLE, Fill.VEL), ((cw, w), (ca, a))):
            true = cum[m:] - cum[:-m]
            trap = 0.5 * (x[m:] + x[:-m]) * (t[m:] - t[:-m])[:, None]
            span_gap = np.convolve(gaps.astype(float), np.ones(m), "valid")[:true.shape[0]] > 0
            err = np.abs(true - trap)[~span_gap] if (~span_gap).any() else np.abs(true - trap)
            sig[c0:c0 + 3] = err.max(axis=0) if err.size else 0.0
        worst = np.maximum(worst, [sig[Fill.ANGLE:Fill.ANGLE + 3].max(), sig[Fill.VEL:Fill.VEL + 3].max()])
        filled = np.flatnonzero(inside == g + 1)            # intervals ending in (t[g], t[g + 1]]
        if filled.size:
            fill[filled] = sig ** 2 / filled.size
    return fill, worst


# ---------------------------------------------------------------- GNSS and reference files
def read_pos(f):
    """RTKLIB .pos: (t GPS s, lat, lon rad, h, Q, ns, sdn, sde, sdu, vn, ve, vd, sdvn, sdve, sdvu),
    checked line by line; time stamps increasing."""
    rows, nums = [], []
    for n, ln in enumerate(tables.text_lines(f, "an RTKLIB .pos file"), 1):
        if ln.startswith("%") or not ln.strip():
            continue
        p = ln.split()
        if len(p) < 10:
            raise UserError(f"{f}: line {n}: {len(p)} field(s); an RTKLIB .pos line has date, time, lat, lon, "
                            "height, Q, ns, sdn, sde, sdu at least")
        try:
            ts = datetime.strptime(p[0] + " " + p[1], "%Y/%m/%d %H:%M:%S.%f").replace(tzinfo=timezone.utc)
        except ValueError:
            raise UserError(f"{f}: line {n}: {p[0] + ' ' + p[1]!r} is not an RTKLIB time (YYYY/MM/DD "
                            "HH:MM:SS.SSS)") from None
        v = []
        for k, x in enumerate(p[2:]):
            try:
                v.append(float(x))
            except ValueError:
                raise UserError(f"{f}: line {n}, field {k + 3}: {x[:40]!r} is not a number") from None
        if not all(np.isfinite(v)):
            raise UserError(f"{f}: line {n}: a value is not a finite number")
        t = (ts - GPS_EPOCH).total_seconds()
        # after the position: Q, ns, sdn, sde, sdu, sdne, sdeu, sdun, age, ratio, vn, ve, vu, sdvn, sdve, sdvu
        vel = v[13:16] if len(v) >= 19 else [np.nan] * 3
        sv = v[16:19] if len(v) >= 19 else [np.nan] * 3
        rows.append([t, v[0] * DEG_TO_RAD, v[1] * DEG_TO_RAD, v[2], v[3], v[4], v[5], v[6], v[7],
                     vel[0], vel[1], -vel[2], sv[0], sv[1], sv[2]])
        nums.append(n)
    if not rows:
        raise UserError(f"{f}: no solution lines")
    d, nums = np.array(rows), np.array(nums)
    tables.increasing(f, d[:, 0], nums, "time")
    _fix_ranges(f, nums, d[:, 1] * RAD_TO_DEG_, d[:, 2] * RAD_TO_DEG_, d[:, 3], d[:, 9:12], d[:, 6:9])
    return d


def _fix_ranges(f, nums, lat_deg, lon_deg, h, vel=None, sig=None):
    tables.within(f, lat_deg, nums, "latitude", -90, 90, "deg")
    tables.within(f, lon_deg, nums, "longitude", -180, 360, "deg")
    tables.within(f, h, nums, "height", H_MIN_M, H_MAX_M, "m")
    if vel is not None:
        tables.within(f, np.abs(vel), nums, "velocity", 0, V_MAX_MPS, "m/s")
    if sig is not None:
        tables.within(f, sig, nums, "sigma", 0, SIGMA_MAX_M, "m")


H_MIN_M, H_MAX_M, V_MAX_MPS, SIGMA_MAX_M = -1000.0, 1.0e5, 1.0e4, 1.0e5     # a fix's physical limits
RAD_TO_DEG_ = 1.0 / DEG_TO_RAD


POS_T, POS_LAT, POS_LON, POS_H, POS_Q, POS_NS, POS_SD, POS_V, POS_SDV = 0, 1, 2, 3, 4, 5, slice(6, 9), slice(9, 12), \
    slice(12, 15)
POS_FIXED = 1


def gnss_format(f):
    """'pos' (RTKLIB), 'kf_gins' (whitespace, no header) or 'csv' (gnss.csv's format), from
    the file's first lines."""
    head = tables.head_lines(f, "a GNSS file")
    data = tables.data_lines(head)[1]
    if not data:
        raise UserError(f"{f}: empty; a GNSS file is gnss.csv's format, an RTKLIB .pos or KF-GINS GNSS")
    if _is_pos(head):
        return "pos"
    return "kf_gins" if tables.delimiter_of(data) is None else "csv"


def is_pos_file(f):
    """Whether a file is an RTKLIB .pos (from its first lines)."""
    return _is_pos(tables.head_lines(f, "a reference file"))


def _is_pos(head):
    return bool(head) and (head[0].startswith("%") or any(re.match(r"\d{4}/\d\d/\d\d ", ln) for ln in head[:2]))


KF_GINS_GNSS_NAMES = ("t", "lat", "lon", "h", "std_n", "std_e", "std_u")


def read_gnss(spec: GnssLogSpec):
    """Fixes (n, Fix.N) on the log's time base, checked: finite values inside physical ranges,
    time stamps increasing."""
    f = spec.file
    if spec.format in LOG_FORMATS:
        return _log_fixes(spec)
    fmt = gnss_format(f)
    if fmt == "pos":
        d = read_pos(f)
        q = d[:, POS_Q]
        qs = spec.quality_scale
        scale = np.where(q == 1, qs["fixed"], np.where(q == 2, qs["float"], qs["single"]))
        sp = np.maximum(d[:, POS_SD] * scale[:, None], spec.min_sigma)
        sv = np.maximum(np.nan_to_num(d[:, POS_SDV], nan=0.1) * scale[:, None], spec.min_vel_sigma)
        out = _fixes(d[:, POS_T], np.ones(len(d)), d[:, POS_LAT:POS_H + 1], np.nan_to_num(d[:, POS_V]), sp, sv)
        out[:, Fix.SATS] = d[:, POS_NS]
        return out
    nums, lines = tables.lines_of(f, "a GNSS file")
    if fmt == "kf_gins":      # KF-GINS / i2Nav GNSS: t, lat, lon (deg), h, std N, E, U (m)
        d, nums = tables.parse(f, "KF-GINS GNSS (t, lat, lon, h, std N, E, U)", nums, lines, list(range(7)),
                               KF_GINS_GNSS_NAMES, None)
        tables.increasing(f, d[:, 0], nums)
        _fix_ranges(f, nums, d[:, 1], d[:, 2], d[:, 3], sig=d[:, 4:7])
        pos = np.column_stack([d[:, 1:3] * DEG_TO_RAD, d[:, 3]])
        return _fixes(d[:, 0], np.ones(len(d)), pos, np.zeros((len(d), 3)), np.maximum(d[:, 4:7], spec.min_sigma),
                      np.full((len(d), 3), 1e3))
    header = tables.split(lines[0], ",")
    miss = [c for c in GNSS_CSV_COLS if c not in header]
    if miss:
        raise UserError(f"{f}: missing column(s) {', '.join(miss)}; a GNSS file is gnss.csv's format or RTKLIB .pos")
    cols = [header.index(c) for c in GNSS_CSV_COLS]
    d, nums = tables.parse(f, "gnss.csv's format", nums[1:], lines[1:], cols, GNSS_CSV_COLS, ",",
                           empty_ok=cols[2:])
    tables.increasing(f, d[:, 0], nums, "t_s")
    bad = (d[:, 1] != 0) & (d[:, 1] != 1)
    if bad.any():
        i = int(np.argmax(bad))
        raise UserError(f"{f}: line {nums[i]}, column valid: {d[i, 1]:g}; allowed: 1 (a fix) or 0 (none)")
    ok = d[:, 1] == 1
    empty = ok[:, None] & np.isnan(d[:, 2:])
    if empty.any():
        i, k = np.argwhere(empty)[0]
        raise UserError(f"{f}: line {nums[i]}, column {GNSS_CSV_COLS[k + 2]}: empty in a valid fix (valid 1); give "
                        "the value or set valid 0")
    d, nums = d[ok], nums[ok]
    _fix_ranges(f, nums, d[:, 2], d[:, 3], d[:, 4], d[:, 5:8])
    pos = np.column_stack([d[:, 2:4] * DEG_TO_RAD, d[:, 4]])
    n = len(d)
    return _fixes(d[:, 0], d[:, 1], pos, d[:, 5:8], np.tile(spec.pos_sigma, (n, 1)), np.tile(spec.vel_sigma, (n, 1)))


def _log_fixes(spec):
    """An autopilot log's fixes: its own accuracies (floored), or the scenario's sigmas where
    the log has none; an invalid fix's position where it is not finite is the last valid one's
    (it is not used)."""
    g = flightlog.read(spec.file, spec.format).stream("gnss", spec.instance, "gnss.instance").copy()
    r_pos = g[:, FIX_R_POS]
    r_vel = g[:, FIX_R_VEL]
    r_pos[:] = np.where(np.isfinite(r_pos), np.maximum(r_pos, spec.min_sigma ** 2), spec.pos_sigma ** 2)
    r_vel[:] = np.where(np.isfinite(r_vel), np.maximum(r_vel, spec.min_vel_sigma ** 2), spec.vel_sigma ** 2)
    finite = np.isfinite(g[:, Fix.LAT:Fix.VD + 1]).all(1)
    g[~finite, Fix.VALID] = 0.0
    g = g[finite | (g[:, Fix.VALID] > 0.5)] if finite.any() else g[:0]
    ok = g[:, Fix.VALID] > 0.5
    if ok.any():
        _fix_ranges(spec.file, np.flatnonzero(ok) + 1, np.degrees(g[ok, Fix.LAT]), np.degrees(g[ok, Fix.LON]),
                    g[ok, Fix.H], g[ok, Fix.VN:Fix.VD + 1])
    return g


LAG_SEARCH_S, LAG_STEP_S = 0.5, 0.005     # the velocity lag searched over +-0.5 s
LAG_GAIN = 0.7                            # ... and taken when it fits this much better than none


def velocity_lag(fixes):
    """How far a .pos file's velocities lag its positions (s; 0 when the file shows none): the
    lag that best matches the velocities with the positions' own differences (rms over the
    fixes, every 5 ms over +-0.5 s), taken where it fits better than no lag by LAG_GAIN.
    RTKLIB's .pos velocity at t is the mean over the interval before it (the drive's: 0.125 s at
    4 Hz); a filter that takes it as the velocity at t is told a 0.3 m/s error as a 0.02 m/s
    one in the drive's braking and turns, and its fixes disagree with their own velocities."""
    ok = fixes[:, Fix.VALID] > 0.5
    f = fixes[ok]
    if len(f) < 20 or not np.isfinite(f[:, Fix.VN:Fix.VD + 1]).all():
        return 0.0
    t = f[:, Fix.T]
    r_n, r_e = earth.radii_vec(f[0, Fix.LAT])
    pn = (f[:, Fix.LAT] - f[0, Fix.LAT]) * (r_n + f[0, Fix.H])
    pe = (f[:, Fix.LON] - f[0, Fix.LON]) * (r_e + f[0, Fix.H]) * np.cos(f[0, Fix.LAT])
    step = np.diff(t)
    tm = 0.5 * (t[1:] + t[:-1])
    vd = np.column_stack([np.diff(pn) / step, np.diff(pe) / step])      # at the intervals' middles
    v = f[:, Fix.VN:Fix.VE + 1]
    margin = LAG_SEARCH_S + 2.0 * float(np.median(step))
    inner = (t > t[0] + margin) & (t < t[-1] - margin)
    # and away from the file's gaps (a difference across one is no velocity)
    for g in np.flatnonzero(step > 3.0 * np.median(step)):
        inner &= (t < t[g] - margin) | (t > t[g + 1] + margin)
    if inner.sum() < 10 or np.hypot(*v[inner].T).max() < 1.0:
        return 0.0
    lags = np.arange(-LAG_SEARCH_S, LAG_SEARCH_S + LAG_STEP_S / 2, LAG_STEP_S)
    rms = np.array([np.sqrt(np.mean((v[inner] - np.column_stack([np.interp(t[inner] - lag, tm, vd[:, i])
                                                                  for i in range(2)])) ** 2)) for lag in lags])
    best = int(np.argmin(rms))
    zero = int(np.argmin(np.abs(lags)))
    return round(float(lags[best]), 3) if rms[best] < LAG_GAIN * rms[zero] else 0.0


def retime_velocity(fixes, lag):
    """The fixes' velocities at their own times: a velocity lagging its position by ``lag`` is
    the velocity at t - lag, so the one at t is the file's at t + lag (interpolated)."""
    out = fixes.copy()
    ok = out[:, Fix.VALID] > 0.5
    t = out[ok, Fix.T]
    for c in (Fix.VN, Fix.VE, Fix.VD):
        out[ok, c] = np.interp(t + lag, t, fixes[ok, c])
    return out


def as_fixes(ref):
    """A reference's rows (read_reference) as valid fixes, for velocity_lag."""
    out = np.full((len(ref), Fix.N), np.nan)
    out[:, Fix.T] = ref[:, REF_T]
    out[:, Fix.VALID] = 1.0
    out[:, Fix.LAT:Fix.H + 1] = ref[:, REF_T + 1 + Nav9.LAT:REF_T + 1 + Nav9.H + 1]
    out[:, Fix.VN:Fix.VD + 1] = ref[:, REF_T + 1 + Nav9.VN:REF_T + 1 + Nav9.VD + 1]
    return out


def retime_reference(ref, lag):
    """A reference's velocities at their own times (as retime_velocity)."""
    out = ref.copy()
    t = ref[:, REF_T]
    for c in range(Nav9.VN, Nav9.VD + 1):
        out[:, REF_T + 1 + c] = np.interp(t + lag, t, ref[:, REF_T + 1 + c])
    return out


COURSE_MIN_MPS = 1.0       # below it a reference without attitude keeps its last course


def move_reference(ref, offset):
    """The reference moved by ``offset`` (body axes, m: from its point to the IMU): p + C offset
    and v + C (w x offset), C from its own attitude, or where it has none (an RTK solution) from
    its course (level, heading = the velocity's direction, held below COURSE_MIN_MPS), w its yaw
    rate (the roll and pitch rates left out: a 5 cm lever at a car's 0.1 rad/s of roll is 5
    mm/s)."""
    from harness.ins.mechanization import dcm_from_euler
    out = ref.copy()
    c0 = REF_T + 1
    t = ref[:, REF_T]
    att = ref[:, c0 + Nav9.ROLL:c0 + Nav9.YAW + 1].copy()
    if not np.isfinite(att).all():
        vn, ve = ref[:, c0 + Nav9.VN], ref[:, c0 + Nav9.VE]
        course = np.arctan2(ve, vn)
        slow = ~(np.hypot(vn, ve) >= COURSE_MIN_MPS)
        if slow.all():
            course[:] = 0.0
        else:                                  # held from the last moving epoch (the first one before it)
            idx = np.where(~slow, np.arange(len(t)), 0)
            np.maximum.accumulate(idx, out=idx)
            idx[:np.argmax(~slow)] = np.argmax(~slow)
            course = course[idx]
        att = np.column_stack([np.zeros(len(t)), np.zeros(len(t)), course])
    C = dcm_from_euler(att[:, 0], att[:, 1], att[:, 2])
    d = np.einsum("kij,j->ki", C, offset)                       # the offset in NED
    yaw_rate = np.gradient(np.unwrap(att[:, 2]), t) if len(t) > 1 else np.zeros(len(t))
    wxd = np.column_stack([-yaw_rate * offset[1], yaw_rate * offset[0], np.zeros(len(t))])   # w x offset, body
    dv = np.einsum("kij,kj->ki", C, wxd)
    lat, h = ref[:, c0 + Nav9.LAT], ref[:, c0 + Nav9.H]
    r_n, r_e = earth.radii_vec(lat)
    out[:, c0 + Nav9.LAT] = lat + d[:, 0] / (r_n + h)
    out[:, c0 + Nav9.LON] = ref[:, c0 + Nav9.LON] + d[:, 1] / ((r_e + h) * np.cos(lat))
    out[:, c0 + Nav9.H] = h - d[:, 2]
    out[:, c0 + Nav9.VN:c0 + Nav9.VD + 1] = ref[:, c0 + Nav9.VN:c0 + Nav9.VD + 1] + dv
    return out


def _fixes(t, valid, pos, vel, sig_pos, sig_vel):
    out = np.full((len(t), Fix.N), np.nan)
    out[:, Fix.T], out[:, Fix.VALID] = t, valid
    out[:, Fix.LAT:Fix.H + 1], out[:, Fix.VN:Fix.VD + 1] = pos, vel
    out[:, FIX_R_POS], out[:, FIX_R_VEL] = np.square(sig_pos), np.square(sig_vel)
    return out


NATIVE_IMU_TIME = {"kf_gins": "gps_sow", "rtklibexplorer": "gps_1980"}
NATIVE_GNSS_TIME = {"kf_gins": "gps_sow", "pos": "gps_1980"}


def reference_time_system(f, fmt=None):
    """The time system a reference file's format has: RTKLIB .pos GPST, KF-GINS .nav seconds of
    week, else None (truth.csv's columns and an autopilot log: the IMU log's)."""
    if fmt in LOG_FORMATS:
        return None
    head = tables.head_lines(f, "a reference file")
    if _is_pos(head):
        return "gps_1980"
    data = tables.data_lines(head)[1]
    return "gps_sow" if data and tables.delimiter_of(data) is None else None


def read_reference(f, fmt=None):
    """Reference (n, 10): t, then the Nav9 row; NaN where the file has no value (attitude);
    times as the file has them. An autopilot log (``fmt``): its valid GNSS fixes."""
    if fmt in LOG_FORMATS:
        g = reference_fixes(f, fmt)
        return np.column_stack([g[:, Fix.T], g[:, Fix.LAT:Fix.VD + 1], np.full((len(g), 3), np.nan)])
    head = tables.head_lines(f, "a reference file")
    if _is_pos(head):
        d = read_pos(f)
        d = d[d[:, POS_Q] == POS_FIXED]                           # fixed solutions only
        return np.column_stack([d[:, POS_T], d[:, POS_LAT:POS_H + 1], d[:, POS_V], np.full((len(d), 3), np.nan)])
    data = tables.data_lines(head)[1]
    if data and tables.delimiter_of(data) is None:   # KF-GINS / i2Nav .nav: week, sow, lat, lon, h, vN, vE, vD, r, p, y
        nums, lines = tables.lines_of(f, "a reference file")
        d, nums = tables.parse(f, "KF-GINS .nav (week, sow, lat, lon, h, vN, vE, vD, roll, pitch, yaw)", nums, lines,
                               list(range(11)), KF_GINS_NAV_NAMES, None, min_rows=2)
        tables.increasing(f, d[:, 1], nums, "sow")
        _fix_ranges(f, nums, d[:, 2], d[:, 3], d[:, 4], d[:, 5:8])
        d = d[:, 1:11].copy()
        d[:, [REF_T + 1 + Nav9.LAT, REF_T + 1 + Nav9.LON, REF_T + 1 + Nav9.ROLL, REF_T + 1 + Nav9.PITCH,
              REF_T + 1 + Nav9.YAW]] *= DEG_TO_RAD
        return d
    from harness.truth.trajectory import read
    return read(f, "truth.file", rezero=False)


def reference_fixes(f, fmt):
    """An autopilot log's valid fixes, as a reference."""
    g = flightlog.read(f, fmt).stream("gnss", 0, "truth.file")
    g = g[g[:, Fix.VALID] > 0.5]
    if len(g) < 2:
        raise UserError(f"{f}: fewer than 2 valid GNSS fixes to grade against")
    return g


KF_GINS_NAV_NAMES = ("week", "sow", "lat", "lon", "h", "vn", "ve", "vd", "roll", "pitch", "yaw")


class Reference:
    """A reference trajectory (``read_reference``'s rows), interpolated at any times: NaN
    outside it and across its gaps longer than ``max_gap`` seconds; angles unwrapped once.
    ``snap``: only within that many seconds of one of its rows (NaN elsewhere): a reference of
    GNSS fixes at 1 Hz is exact at its fixes, and its straight line between them is not the
    path a manoeuvring aircraft flew."""

    def __init__(self, ref, max_gap=1.0, snap=None, var=None):
        self.t = ref[:, REF_T]
        self.var = var                  # (n, 6) the rows' own variances (position NED, velocity), or None
        cols = ref[:, REF_NAV].copy()
        cols[:, Nav9.ROLL:] = np.unwrap(cols[:, Nav9.ROLL:], axis=0)
        self.cols = np.ascontiguousarray(cols.T)      # a column per row: interp takes it without a copy
        self.max_gap = max_gap
        self.snap = snap

    def at(self, t):
        t = np.asarray(t, float)
        out = np.empty((t.size, Nav9.N))
        if not t.size:
            return out
        # the rows about t alone (a chunk's second of a long reference: interp's cost is the rows it is given)
        lo = max(0, int(np.searchsorted(self.t, t.min(), "right")) - 1)
        hi = min(self.t.size, int(np.searchsorted(self.t, t.max(), "left")) + 1)
        ts = self.t[lo:hi]
        for i in range(Nav9.N):
            out[:, i] = np.interp(t, ts, self.cols[i, lo:hi], left=np.nan, right=np.nan)
        j = np.clip(np.searchsorted(self.t, t), 1, len(self.t) - 1)
        out[(self.t[j] - self.t[j - 1]) > self.max_gap] = np.nan
        if self.snap is not None:
            out[np.minimum(np.abs(t - self.t[j]), np.abs(t - self.t[j - 1])) > self.snap] = np.nan
        out[:, Nav9.ROLL:] = wrap_pi(out[:, Nav9.ROLL:])
        return out

    def var_at(self, t):
        """The nearest row's variances at times t (with ``snap``: the row graded against), or None."""
        if self.var is None:
            return None
        j = np.clip(np.searchsorted(self.t, t), 1, len(self.t) - 1)
        near = np.where(np.abs(t - self.t[j - 1]) <= np.abs(t - self.t[j]), j - 1, j)
        return self.var[near]
