"""A recorded feed: an IMU log used as measured (no error model added), GNSS fixes from a file
and, optionally, a reference to grade against, all on the IMU log's time base.

The run starts at the IMU epoch where the navigator can start (``start``): at the first GNSS
fix (``first_fix``), at the first fix faster than the alignment speed (``moving_fix``), or where
the reference begins (``reference``); t = 0 there. The log before the start is handed to the
navigator for levelling (``Initial.preroll_*``). The GNSS file and the reference are put on
the IMU log's time scale (``timescales.convert``: GPS seconds of week, GPS seconds since 1980,
Unix, relative); a GNSS file or a reference none of whose times fall inside the IMU log's span
is refused, naming the spans. Each fix lands on the first IMU epoch at or after it (to a
microsecond), moved forward by its own velocity; outages (run time) and injected outliers apply
as for a simulated receiver.
"""
from __future__ import annotations

import numpy as np

from harness import flightlog, logs, timescales
from harness.errors import ScenarioError, UserError
from harness.feeds import Chunk, Initial, place_fixes
from harness.ins import earth
from harness.layout import Fix, MagRow, Nav9
from harness.sensors.gnss import Outliers, in_outage

PREROLL_EPOCHS = 3000            # IMU samples before the start kept for levelling
TIME_TOL_S = 1e-6                # time stamps this close are the same instant
START_DESCRIPTION = {"moving_fix": "align (levelled, GNSS heading)", "mag_fix": "align (levelled, magnetic heading)",
                     "first_fix": "gnss", "reference": "truth"}
MAG_MEAN_S = 1.0                 # the magnetometer's mean for a heading at rest: over this long before the start


def reads(imu_log, gnss_log, reference_file, ref_format=None, aiding=None, autopilot=None):
    """The feed's reads of its files, in the order it takes them (feeds/readahead.py's jobs):
    the autopilot logs first (each once, for every section naming it), then the IMU, the
    reference and the GNSS."""
    from harness.feeds.readahead import read_log
    named = [(imu_log.file, imu_log.format), (gnss_log.file, gnss_log.format) if gnss_log is not None else None,
             (reference_file, ref_format), *((a.file, a.format) for a in (aiding or {}).values()), autopilot]
    jobs = {}
    for f, fmt in filter(None, named):
        if fmt in flightlog.FORMATS:
            jobs.setdefault(f"log {f} {fmt}", (read_log, (f, fmt)))
    jobs["imu"] = (logs.read_imu, (imu_log,))
    if reference_file is not None:
        jobs["reference"] = (logs.read_reference, (reference_file, ref_format))
    if gnss_log is not None:
        jobs["gnss"] = (logs.read_gnss, (gnss_log,))
    return jobs


class RecordedFeed:
    def __init__(self, imu_log, gnss_log, reference_file, *, duration, start, align_speed, chunk_s, description,
                 ref_offset=None, ref_format=None, aiding=None, autopilot=None, mounting_auto=False, read=None):
        if read is None:                 # read in process, as asked for (build passes those read ahead)
            from harness.feeds.readahead import Reads
            read = Reads(reads(imu_log, gnss_log, reference_file, ref_format, aiding, autopilot))
        self.read_ahead = read.ahead
        read.logs()
        t_raw, w, a = read("imu")
        self.notes = _log_notes(imu_log, gnss_log, aiding, reference_file, ref_format)
        self.velocity_lag = self.ref_velocity_lag = None
        self.calibration = {}
        imu_sys = imu_log.time_system or logs.NATIVE_IMU_TIME.get(imu_log.format)
        span = (float(t_raw[0]), float(t_raw[-1]))
        ref = fixes = None
        if reference_file is not None:
            ref = read("reference")
            ref_sys = logs.reference_time_system(reference_file, ref_format)
            ref[:, logs.REF_T] = timescales.convert(ref[:, logs.REF_T], ref_sys, imu_sys, span[0])
            _overlap("truth.file", reference_file, ref[:, logs.REF_T], ref_sys, span, imu_log, imu_sys)
            # an RTKLIB .pos reference's velocities lag its positions as its fixes' do
            self.ref_velocity_lag = logs.velocity_lag(logs.as_fixes(ref)) \
                if ref_format is None and logs.is_pos_file(reference_file) else 0.0
            if self.ref_velocity_lag:
                ref = logs.retime_reference(ref, self.ref_velocity_lag)
            if ref_offset is not None:
                ref = logs.move_reference(ref, -np.asarray(ref_offset, float))
        if gnss_log is not None:
            fixes = read("gnss")
            g_fmt = gnss_log.format or logs.gnss_format(gnss_log.file)
            g_sys = gnss_log.time_system or logs.NATIVE_GNSS_TIME.get(g_fmt)
            fixes[:, Fix.T] = timescales.convert(fixes[:, Fix.T], g_sys, imu_sys, span[0])
            _overlap("gnss.time_system", gnss_log.file, fixes[:, Fix.T], g_sys, span, imu_log, imu_sys)
            lag = gnss_log.velocity_lag
            if lag == "auto":                     # RTKLIB's convention; other files' velocities are taken at their times
                lag = logs.velocity_lag(fixes) if g_fmt == "pos" else 0.0
            self.velocity_lag = float(lag)
            if self.velocity_lag:
                fixes = logs.retime_velocity(fixes, self.velocity_lag)
        from harness import calibration
        if imu_log.time_offset == "auto":
            if fixes is None:
                raise ScenarioError("imu.time_offset_s", "auto is estimated against the GNSS, and this run has none; "
                                    "give it in seconds")
            offset, self.calibration["time_offset"] = calibration.time_offset(t_raw, w, a, fixes)
            t_raw = t_raw + offset
        # an autopilot log's other sensors and its estimate are stamped on the IMU's clock: they move with it
        shift = (offset if imu_log.time_offset == "auto" else imu_log.time_offset) \
            if imu_log.format in flightlog.FORMATS else 0.0
        if mounting_auto:
            if fixes is None:
                raise ScenarioError("imu.mounting_rpy_deg", "auto turns the IMU onto the GNSS track, and this run has "
                                    "none; give the mounting")
            self.mounting_rpy, self.calibration["mounting"] = calibration.mounting(t_raw, w, a, fixes)
        sampling = imu_log.sampling or logs.default_sampling(imu_log.format, imu_log)
        grid, self.wm, self.am, dt, gap, self.fill = logs.to_uniform(t_raw, w, a, sampling, imu_log.rate_hz)
        self.notes += [gap] if gap else []
        self.dt = dt
        self.start_kind = start
        self.mag_b = None
        if start == "reference":
            if ref is None:
                raise ScenarioError("truth.file", "starting from truth needs a reference file")
            t_start = ref[0, logs.REF_T]
            self.f0 = None
        else:
            if fixes is None or not len(fixes):
                raise ScenarioError("gnss.file", "the start needs GNSS fixes (filter.init gnss or align)")
            if start == "moving_fix":
                speed = np.hypot(fixes[:, Fix.VN], fixes[:, Fix.VE])
                valid = fixes[:, Fix.VALID] > 0.5
                moving = np.flatnonzero((speed > align_speed) & valid)
                if moving.size:
                    self.f0 = fixes[moving[0]].copy()
                elif "mag" in (aiding or {}) and valid.any():
                    # standing (a drone on the ground, a short hop): the heading from the log's magnetometer
                    self.f0 = fixes[np.flatnonzero(valid)[0]].copy()
                    self.mag_b = _mean_field(aiding["mag"], self.f0[Fix.T])
                    self.start_kind = "mag_fix"
                else:
                    raise ScenarioError("filter.align_speed_mps", f"the GNSS speed never exceeds {align_speed:g} "
                                        "m/s; nothing to take the heading from (with mag.enabled a recorded log's "
                                        "magnetometer gives it)")
            else:
                self.f0 = fixes[0].copy()
            t_start = self.f0[Fix.T]
        k0 = int(np.searchsorted(grid, t_start - 1e-9))
        K = min(len(grid) - 1 - k0, int(np.floor(duration / dt + 1e-9)))
        if K < 10:
            raise UserError(f"{imu_log.file}: fewer than 10 IMU epochs after the start of the run")
        self.k0, self.n_epochs = k0, K
        self.tg = grid[k0:k0 + K + 1]
        # an autopilot log's fixes as the reference: graded at the fixes only (within half an IMU interval)
        snap = 0.5 * dt + TIME_TOL_S if ref_format in flightlog.FORMATS else None
        var = _reference_variances(ref, fixes) if snap is not None and fixes is not None else None
        self.reference = logs.Reference(ref, max_gap=2.0 if snap else 1.0, snap=snap, var=var) if ref is not None \
            else None
        self.fixes, self.fix_epochs = self._place(fixes, gnss_log) if fixes is not None else (np.empty((0, Fix.N)),
                                                                                          np.empty(0, np.int64))
        self.chunk = max(1, int(round(chunk_s / dt)))
        self.has_gnss = gnss_log is not None
        inside = fixes[(fixes[:, Fix.T] >= self.tg[0]) & (fixes[:, Fix.T] <= self.tg[-1]), Fix.T] \
            if fixes is not None else np.empty(0)
        # the log's own GNSS rate (summary.json's gnss_rate_hz): the median interval of its fixes in the run
        self.gnss_rate_hz = float(1.0 / np.median(np.diff(inside))) if inside.size > 1 else 0.0
        self.description = description
        self.aid = _Aiding(aiding or {}, self.tg, K, shift, imu_log.file)
        self.autopilot, self.autopilot_name = None, None
        if autopilot is not None:
            log = flightlog.read(*autopilot)
            if log.nav is not None:
                nav = log.nav.copy()
                nav[:, logs.REF_T] += shift
                nav = nav[(nav[:, logs.REF_T] >= self.tg[0]) & (nav[:, logs.REF_T] <= self.tg[-1])]
                nav[:, logs.REF_T] -= self.tg[0]
                self.autopilot, self.autopilot_name = nav, log.nav_name
        from harness.feeds import plausible
        self.notes += plausible.check(t_raw, grid, self.wm, self.am, imu_log.rate_hz, fixes, self.reference)

    def _truth(self, tg):
        return self.reference.at(tg) if self.reference is not None else np.full((tg.size, Nav9.N), np.nan)

    def _truth_var(self, tg):
        return self.reference.var_at(tg) if self.reference is not None else None

    def reference_at(self, t):
        """The reference at run times t (NaN where it has none)."""
        return self._truth(self.tg[0] + np.asarray(t, float))

    def _place(self, fixes, spec):
        """Each fix on the first IMU epoch at or after it (to a microsecond: time stamps on the
        grid's own times, not on multiples of its median step), moved forward by its own velocity."""
        tg, K = self.tg, self.n_epochs
        m = (fixes[:, Fix.T] > tg[0] + TIME_TOL_S) & (fixes[:, Fix.T] <= tg[-1] + TIME_TOL_S)
        rows, epochs, used = [], [], set()
        outliers = Outliers(spec.outlier_every, spec.outlier_size)
        for f in fixes[m]:
            e = int(np.searchsorted(tg, f[Fix.T] - TIME_TOL_S))
            if e < 1 or e > K or e in used:
                continue
            used.add(e)
            lead = tg[e] - f[Fix.T]
            r_n, r_e = earth.radii_vec(f[Fix.LAT])
            row = f.copy()
            row[Fix.T] = tg[e] - tg[0]
            row[Fix.VALID] = 1.0 if f[Fix.VALID] > 0.5 and not in_outage(spec.outages, row[Fix.T]) else 0.0
            row[Fix.LAT] = f[Fix.LAT] + f[Fix.VN] * lead / (r_n + f[Fix.H])
            row[Fix.LON] = f[Fix.LON] + f[Fix.VE] * lead / ((r_e + f[Fix.H]) * np.cos(f[Fix.LAT]))
            row[Fix.H] = f[Fix.H] - f[Fix.VD] * lead
            rows.append(outliers.apply(row))
            epochs.append(e)
        return (np.array(rows) if rows else np.empty((0, Fix.N))), np.array(epochs, np.int64)

    def initial(self):
        k0 = self.k0
        fix = None
        if self.f0 is not None:
            fix = self.f0.copy()
            fix[Fix.T] = 0.0
        lo = max(0, k0 - PREROLL_EPOCHS)
        return Initial(truth=self._truth(self.tg[:1])[0], w=self.wm[k0].copy(), f=self.am[k0].copy(), fix=fix,
                       preroll_w=self.wm[lo:k0 + 1], preroll_f=self.am[lo:k0 + 1], mag_b=self.mag_b)

    def chunks(self):
        k0, dt = self.k0, self.dt
        for k in range(0, self.n_epochs, self.chunk):
            c = min(self.chunk, self.n_epochs - k)
            sel = (self.fix_epochs >= k + 1) & (self.fix_epochs <= k + c)
            fixes = self.fixes[sel]
            t = (k + 1 + np.arange(c)) * dt
            aid, aid_at, sensors = self.aid.chunk(k, c, t)
            yield Chunk(k0=k, t=t, dtheta=self.wm[k0 + k:k0 + k + c] * dt,
                        dv=self.am[k0 + k:k0 + k + c] * dt, truth=self._truth(self.tg[k + 1:k + 1 + c]),
                        fixes=fixes, fix_at=place_fixes(fixes, self.fix_epochs[sel] - (k + 1), c),
                        fill=self.fill[k0 + k:k0 + k + c] if self.fill is not None else None,
                        aid=aid, aid_at=aid_at, sensors=sensors, truth_var=self._truth_var(self.tg[k + 1:k + 1 + c]))

    def warnings(self):
        return list(self.notes)

    def summary(self):
        s = {"recorded": {"imu_rate_hz": round(1.0 / self.dt, 6), "start_gps_s": float(self.tg[0]),
                          "init": START_DESCRIPTION[self.start_kind], "read_ahead": self.read_ahead,
                          **({"reference_velocity_lag_s": self.ref_velocity_lag} if self.reference is not None else {})}}
        if self.has_gnss:
            s["gnss"] = {"mode": "file", "fixes": int(len(self.fixes)), "velocity_lag_s": self.velocity_lag}
        if self.aid.names:
            s["recorded"]["aiding_samples"] = self.aid.counts()
        if self.calibration:
            s["recorded"]["estimated"] = self.calibration
        return s


def _log_notes(imu_log, gnss_log, aiding, reference_file, ref_format):
    """What the autopilot-log readers had to do with the logs and streams this run reads."""
    used = {}
    streams = [(imu_log.file, imu_log.format, ("imu", imu_log.instance))]
    if gnss_log is not None:
        streams.append((gnss_log.file, gnss_log.format, ("gnss", gnss_log.instance)))
    streams.append((reference_file, ref_format, ("gnss", 0)))
    streams += [(a.file, a.format, (_Aiding.KIND[n], a.instance)) for n, a in (aiding or {}).items()]
    for f, fmt, s in streams:
        if fmt in flightlog.FORMATS:
            used.setdefault((f, fmt), []).append(s)
    return [n for (f, fmt), s in used.items() for n in flightlog.read(f, fmt).notes_for(s)]


class _Aiding:
    """A log's own baro, magnetometer and air data on the IMU's epochs (those of the IMU's own log
    moved by its time offset: one clock stamps them all), each sample on the first epoch at or
    after it (the newest where several fall in one interval), thinned to the
    section's rate where the scenario gives one; then, per chunk, the filter's aid table as a
    simulated feed makes it (feeds.aid_table)."""

    KIND = {"baro": "baro", "mag": "mag", "airdata": "air"}

    def __init__(self, specs, tg, K, shift=0.0, imu_file=None):
        self.names = list(specs)
        self.rows, self.epochs = {}, {}
        for name, spec in specs.items():
            rows = flightlog.read(spec.file, spec.format).stream(self.KIND[name], spec.instance,
                                                                 f"{name}.instance").copy()
            if spec.file == imu_file:                # on the IMU's clock: moved by its offset
                rows[:, 0] += shift
            rows = rows[np.isfinite(rows[:, 1:]).any(1) & (rows[:, 0] > tg[0] + TIME_TOL_S) &
                        (rows[:, 0] <= tg[-1] + TIME_TOL_S)]
            e = np.searchsorted(tg, rows[:, 0] - TIME_TOL_S)
            last = np.r_[e[1:] != e[:-1], True] if e.size else np.zeros(0, bool)     # the newest per epoch
            rows, e = rows[last], e[last]
            if spec.rate_hz is not None and e.size:
                rows, e = _thin(rows, e, tg, spec.rate_hz)
            rows[:, 0] = tg[e] - tg[0]
            self.rows[name], self.epochs[name] = rows, e.astype(np.int64)

    def chunk(self, k, c, t):
        """(aid, aid_at, sensors) of epochs k+1 .. k+c, or Nones without aiding."""
        if not self.names:
            return None, None, None
        from harness.feeds import aid_table
        sensors, epochs = {}, {}
        for name in self.names:
            e = self.epochs[name]
            lo, hi = np.searchsorted(e, [k + 1, k + c + 1])
            sensors[name], epochs[name] = self.rows[name][lo:hi], e[lo:hi] - (k + 1)
        aid, at = aid_table(t, sensors, epochs)
        return aid, at, sensors

    def counts(self):
        return {name: int(len(self.rows[name])) for name in self.names}


def _reference_variances(ref, fixes):
    """A reference of GNSS fixes: each row's own variances (position NED, velocity), those the
    run's fixes carry at the same instant (the log's accuracies, or the scenario's sigmas where it
    has none); NaN where no fix of the run is that row."""
    from harness.layout import FIX_R
    var = np.full((len(ref), FIX_R.stop - FIX_R.start), np.nan)
    g = fixes[fixes[:, Fix.VALID] > 0.5]
    if not len(g):
        return var
    j = np.clip(np.searchsorted(g[:, Fix.T], ref[:, logs.REF_T]), 1, len(g) - 1) if len(g) > 1 else \
        np.zeros(len(ref), np.int64)
    if len(g) > 1:
        j = np.where(np.abs(ref[:, logs.REF_T] - g[j - 1, Fix.T]) <= np.abs(ref[:, logs.REF_T] - g[j, Fix.T]), j - 1, j)
    same = np.abs(g[j, Fix.T] - ref[:, logs.REF_T]) <= TIME_TOL_S
    var[same] = g[j[same], FIX_R]
    return var


def _mean_field(spec, t):
    """A log's mean magnetometer reading (body axes) over the MAG_MEAN_S before log time t (the
    nearest sample where none falls there)."""
    rows = flightlog.read(spec.file, spec.format).stream("mag", spec.instance, "mag.instance")
    b = rows[:, MagRow.MX:MagRow.MZ + 1]
    ok = np.isfinite(b).all(1)
    rows, b = rows[ok], b[ok]
    if not len(rows):
        raise ScenarioError("mag.enabled", "the log's magnetometer has no finite sample to align on")
    near = (rows[:, MagRow.T] <= t) & (rows[:, MagRow.T] > t - MAG_MEAN_S)
    if not near.any():
        near = np.abs(rows[:, MagRow.T] - t) == np.abs(rows[:, MagRow.T] - t).min()
    return b[near].mean(axis=0)


def _thin(rows, e, tg, rate_hz):
    """At most one sample per 1 / rate_hz: each kept one the first at least that long (less half
    an IMU interval) after the last kept."""
    step = 1.0 / rate_hz - 0.5 * (tg[1] - tg[0])
    keep = np.zeros(e.size, bool)
    last = -np.inf
    for i, ti in enumerate(tg[e]):
        if ti - last >= step:
            keep[i], last = True, ti
    return rows[keep], e[keep]


def _overlap(key, f, t, system, span, imu_log, imu_sys):
    """Refuse a file none of whose times (on the IMU log's scale) falls inside the log's span (a
    GNSS file without a valid fix has no time to compare: it runs as before, without fixes)."""
    if not t.size or ((t >= span[0]) & (t <= span[1])).any():
        return
    name = lambda s: s or "unknown: as it is"                                    # noqa: E731
    raise ScenarioError(key, f"no time of {f.name} ({t[0]:.3f} to {t[-1]:.3f} s, {name(system)}) falls inside "
                        f"the IMU log {imu_log.file.name} ({span[0]:.3f} to {span[1]:.3f} s, {name(imu_sys)}); set "
                        "imu.time_system and gnss.time_system (gps_sow | gps_1980 | unix | relative) or "
                        "imu.time_offset_s")
