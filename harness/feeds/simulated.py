"""A simulated feed: a truth source, then the sensor models, chunk by chunk.

Per chunk of IMU epochs: the truth source steps (JSBSim, a bench, replayed rows), the ideal IMU
turns its steps into increments at the IMU (sensors/imu.py), they are turned into the IMU's own
axes (``imu.mounting_rpy_deg``) and the sensor's true error process is applied; the receiver
measures the truth at the antenna at each fix's time minus its latency (truth/lever.py, linear
interpolation between IMU epochs). Only a short history of truth is kept (the latency's), so
memory does not grow with the flight.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from harness.errors import RunError
from harness.feeds import Chunk, Initial, aid_table, concat, epochs, place_fixes
from harness.ins.earth import wrap_pi
from harness.layout import ATT, Fix, Imu6, Nav9, TRUTH_NAV9, TRUTH_W, Truth
from harness.sensors.gnss import Outliers
from harness.sensors.imu import _NO_MOUNT, Draw, IdealImu, _ideal_measured, _measured, measured
from harness.truth import lever
from harness.truth.lever import _at_point
from harness.truth.multistep import _convert


_NO_FIXES = np.empty((0, Fix.N)), [], None, (None, None)      # (nothing in them is ever written)
NAV_COL, NAV9_N = int(Truth.LAT), int(Nav9.N)                 # a truth row's Nav9 part: its start, its width


class SimulatedFeed:
    """Chunks from a truth source through the IMU error model and a GNSS receiver.

    Parameters
    ----------
    source : a truth source (truth/); ``n_per`` of its steps make one IMU interval (imu_interval).
    errors : sensors.imu.ImuErrorModel, the sensor's true error process.
    receiver : a GNSS receiver (sensors/gnss.py) or None; ``gnss`` its GnssSpec.
    r_imu, r_ant : IMU and antenna from the CG, body axes, m.
    mounting : (3, 3) IMU axes -> body axes.
    duration : s; ``chunk_epochs`` IMU epochs per chunk.
    want_fix0 : measure a fix at t = 0 for the navigator to start from.
    aiding : the aiding sensors (sensors/aiding.py) by name: "baro", "mag", "airdata"; they
        measure at the CG. ``day`` (delta_t K, p_sl Pa) gives the air of a source without its own.
    imu_faults : sensors.faults.ImuFaults (imu.faults), applied to the measured increments.
    """

    def __init__(self, source, errors, receiver, gnss, *, n_per, duration, r_imu, r_ant, mounting, chunk_epochs,
                 want_fix0, aiding=None, day=(0.0, 101325.0), imu_faults=None):
        self.source = source
        self.errors = errors
        self.receiver = receiver
        self.gnss = gnss
        self.n_per = n_per
        self.dt = n_per / source.rate_hz
        self.n_epochs = epochs(duration, self.dt)
        self.r_imu = np.asarray(r_imu, float)
        self.r_ant = np.asarray(r_ant, float)
        self.to_imu = np.asarray(mounting, float)       # x_imu = mounting^T x_body: rows @ mounting
        self.mounted = not np.array_equal(self.to_imu, np.eye(3))
        self.chunk = max(1, int(chunk_epochs))
        self.want_fix0 = want_fix0
        self.description = source.description
        self.ideal = IdealImu(n_per, 1.0 / source.rate_hz, self.r_imu)
        self.gnss_every = int(round(1.0 / (self.dt * gnss.rate_hz))) if receiver is not None else 0
        # gnss.outliers: on a pv receiver's fix here; a pseudorange receiver puts them in its measurements
        self.outliers = (Outliers(gnss.outlier_every, gnss.outlier_size) if receiver is not None and gnss.mode == "pv"
                         else None)
        # truth at the CG of the last epochs, for the latency's interpolation
        self.hist_len = (int(math.ceil(gnss.latency / self.dt)) + 2) if receiver is not None else 1
        self._last = None
        self.aiding = dict(aiding or {})
        self._raw0 = None
        self.day = day
        self._marks_given = 0
        self.imu_faults = imu_faults        # sensors/faults.ImuFaults (imu.faults), or None
        self.has_faults = bool(imu_faults is not None or (receiver is not None and gnss.faults))

    def close(self):
        """Release the source (a child process flying ahead); safe to call more than once."""
        if hasattr(self.source, "close"):
            self.source.close()

    def _imu_axes(self, x):
        return x @ self.to_imu if self.mounted else x

    def initial(self):
        row = self.source.initial_row()[0]
        self._last = row
        self._hist = row[None, TRUTH_NAV9].copy(), row[None, TRUTH_W].copy(), 0
        truth = lever.at_point(row[None, TRUTH_NAV9], row[None, TRUTH_W], self.r_imu, wrap=True)[0]
        fix = None
        if self.want_fix0 and self.receiver is not None:
            fix = self.receiver.measure(0.0, lever.at_point(row[None, TRUTH_NAV9], row[None, TRUTH_W], self.r_ant)[0])
            self._raw0 = self.receiver.raw_rows()[0]       # t = 0's rows: written with the first chunk's
        w, f = self._imu_axes(row[TRUTH_W]), self._imu_axes(row[Truth.FX:Truth.FZ + 1])
        return Initial(truth=truth, w=np.array(w), f=np.array(f), fix=fix)

    def chunks(self):
        if self._last is None:
            self.initial()
        k, K, n_per = 0, self.n_epochs, self.n_per
        last = self._last
        while k < K:
            c = min(self.chunk, K - k)
            rows, ended = self.source.advance(c * n_per)
            allrows = np.concatenate((last[None, :], rows))
            c_eff = (allrows.shape[0] - 1) // n_per
            if c_eff == 0:
                break
            dth, dv, pulses, finite = measured(self.ideal, self.errors, allrows[:c_eff * n_per + 1],
                                               self.to_imu if self.mounted else None)
            # checked on the measured stream, so a NaN from the sensor model is caught too
            if not finite:
                self._non_finite(k, dth, dv)
            t = np.arange(k + 1, k + 1 + c_eff) * self.dt
            if self.imu_faults is not None:
                self.imu_faults.apply(t, dth, dv)
            ends = allrows[n_per:c_eff * n_per + 1:n_per]
            truth_cg, w_ib = ends[:, TRUTH_NAV9], ends[:, TRUTH_W]
            truth = lever.at_point(truth_cg, w_ib, self.r_imu, wrap=True)
            fixes, fix_epochs, raw, (first, count) = self._fixes(k, c_eff, t, truth_cg, w_ib)
            aid, aid_at, sensors = self._aid(k, t, ends) if self.aiding else (None, None, None)
            legs = getattr(self.source, "leg_rows", None)
            leg = legs[n_per - 1:c_eff * n_per:n_per].astype(np.int64) if legs is not None and legs.size else None
            yield Chunk(k0=k, t=t, dtheta=dth, dv=dv, truth=truth, fixes=fixes,
                        fix_at=place_fixes(fixes, fix_epochs, c_eff), pulses=pulses, raw=raw, aid=aid, aid_at=aid_at,
                        sensors=sensors, raw_first=first, raw_count=count, marks=self._marks(t[-1]), leg=leg,
                        integrity=self._integrity(), faults=self._fault_rows())
            last = allrows[c_eff * n_per]
            k += c_eff
            if ended:
                break

    def periods(self, batch):
        """The lockstep's chunks (lockstep.py), from a JSBSim source flown on the estimate
        (``fly_period``): one autopilot period of ``chunk`` epochs each, the numbers ``chunks``
        gives, made in one kernel per period (the rows to SI, the IMU and its errors, the truth at
        the IMU, the times and legs), their per-epoch arrays views into buffers of at least
        ``batch`` epochs; ``join_periods`` joins a batch's chunks without copying them."""
        from harness.truth.jsbsim import Raw
        if self._last is None:
            self.initial()
        src, n_per, c, dt, leg_col = self.source, self.n_per, self.chunk, self.dt, int(Raw.LEG)
        k, K, last = 0, self.n_epochs, self._last
        ideal, errors = self.ideal, self.errors
        imu_args = (ideal.r, ideal.dt, n_per, ideal.phi_prev, ideal.prev, self.to_imu if self.mounted else _NO_MOUNT,
                    self.mounted)
        err_args = (errors.ideal, errors.dt)
        err_state = errors.kernel_args()
        si, conv = src.convert_args()            # (the first row, converted by initial(), started them)
        scratch = np.empty((3, c, 3))
        no_draws = np.zeros((c, Draw.N))
        self._batch, self._at = max(int(batch), c) + c, None
        while k < K:
            if self._at is None or self._at + c > self._batch:
                self._buffers()
            j = self._at
            raw, ended = src.fly_period(min(c, K - k) * n_per)
            ce = raw.shape[0] // n_per
            if ce == 0:
                break
            rows = np.empty((raw.shape[0] + 1, last.shape[0]))
            tb, ob, trb, pb, lb, fb = self._buf
            z = no_draws if errors.ideal or not errors.random else errors.draws(ce)
            bad, finite = _period(raw, *si, rows, last, *conv, *imu_args, scratch, ce, *err_args, z, *err_state,
                                  self.r_imu, NAV_COL, k + 1, dt, leg_col, j, *self._buf)
            if bad >= 0:                     # the source says what is wrong (and raises)
                src.convert(raw)
                raise RunError(f"JSBSim truth left the envelope at t = {(k + 1) * dt:.2f} s")
            dth, dv, t, fix_at = ob[0, j:j + ce], ob[1, j:j + ce], tb[j:j + ce], fb[j:j + ce]
            if not finite:
                self._non_finite(k, dth, dv)
            if self.imu_faults is not None:
                self.imu_faults.apply(t, dth, dv)
            ends = rows[n_per:ce * n_per + 1:n_per]
            fixes, fix_epochs, gnss_raw, (first, count) = self._fixes(k, ce, t, ends[:, TRUTH_NAV9], ends[:, TRUTH_W])
            if len(fix_epochs):
                fix_at[fix_epochs] = np.arange(len(fix_epochs))
            aid, aid_at, sensors = self._aid(k, t, ends) if self.aiding else (None, None, None)
            self._at = j + ce
            yield Chunk(k0=k, t=t, dtheta=dth, dv=dv, truth=trb[j:j + ce], fixes=fixes, fix_at=fix_at,
                        pulses=pb[j:j + ce] if errors.quantized else None, raw=gnss_raw, aid=aid, aid_at=aid_at,
                        sensors=sensors, raw_first=first, raw_count=count, marks=self._marks(t[-1]), leg=lb[j:j + ce],
                        integrity=self._integrity(), faults=self._fault_rows())
            last = rows[ce * n_per]
            k += ce
            if ended:
                break

    def _buffers(self):
        """New buffers for a batch of periods: times, increments (gyros, accelerometers), truth
        at the IMU, pulse counts, legs."""
        b = self._batch
        self._buf = (np.empty(b), np.empty((2, b, 3)), np.empty((b, Nav9.N)), np.zeros((b, Imu6.N), np.int64),
                     np.empty(b, np.int64), np.empty(b, np.int64))
        self._at = 0

    def join_periods(self, subs):
        """One chunk of the chunks ``periods`` gave since the last join (``concat``, the per-epoch
        arrays the buffers' slice); the next period starts new buffers."""
        n = sum(sub.size for sub in subs)
        tb, ob, trb, pb, lb, _ = self._buf
        assert subs[0].t.base is tb and self._at >= n      # (a period after them may have been made)
        joined = {"t": tb[:n], "dtheta": ob[0, :n], "dv": ob[1, :n], "truth": trb[:n],
                  "pulses": pb[:n] if subs[0].pulses is not None else None, "leg": lb[:n]}
        self._at = None
        return concat(subs, joined) if len(subs) > 1 else subs[0]

    def _non_finite(self, k, dth, dv):
        """A non-finite measured increment after epoch k: the run stops naming the first."""
        bad = k + 1 + int(np.argmax(~(np.isfinite(dth).all(1) & np.isfinite(dv).all(1))))
        raise RunError(f"non-finite IMU sample at epoch {bad} (t = {bad * self.dt:.3f} s)")

    def _integrity(self):
        return self.receiver.integrity_rows() if self.receiver is not None else None

    def _fault_rows(self):
        """faults.csv's rows of the chunk (the receiver's, then the IMU's, in time order), or
        None without faults."""
        if not self.has_faults:
            return None
        parts = [r for r in (self.receiver.fault_rows() if self.receiver is not None else None,
                             self.imu_faults.record.take() if self.imu_faults is not None else None) if r is not None]
        if not parts:
            return np.empty((0, 3))
        rows = np.vstack(parts)
        return rows[np.lexsort((rows[:, 1], rows[:, 0]))]

    def _marks(self, t_end):
        """The manoeuvres that began by t_end and were not given yet (the truth source's marks)."""
        marks = getattr(self.source, "marks", None)
        if not marks or len(marks) == self._marks_given:
            return ()
        new = [m for m in marks[self._marks_given:] if m[0] <= t_end + 1e-9]
        self._marks_given += len(new)
        return tuple(new)

    def _fixes(self, k, c, t, truth_cg, w_ib):
        """The fixes due at epochs k+1 .. k+c: truth at the antenna at (t - latency), by linear
        interpolation between IMU epochs, through the receiver model; with its raw rows (pseudorange
        mode) and, per fix, the first of them and their count."""
        h_truth, h_w, h0 = self._hist
        # the epochs k+1+j that are multiples of gnss_every
        due = list(range((-(k + 1)) % self.gnss_every, c, self.gnss_every)) if self.receiver is not None else []
        n_new, n_all = truth_cg.shape[0], h_truth.shape[0] + truth_cg.shape[0]
        keep = max(0, n_all - self.hist_len)
        if not due and n_new >= self.hist_len:     # (no fix to interpolate: the history is the chunk's end)
            self._hist = truth_cg[n_new - self.hist_len:], w_ib[n_new - self.hist_len:], h0 + keep
        else:
            ext_truth = np.concatenate((h_truth, truth_cg))
            ext_w = np.concatenate((h_w, w_ib))
            self._hist = ext_truth[keep:], ext_w[keep:], h0 + keep
        if self.receiver is None or (not due and self.gnss.mode == "pv"):      # (a pv receiver has no raw rows)
            return _NO_FIXES
        rows, epochs = [], []
        # the antenna's truth at every epoch of the history and the chunk, in one pass (row by row
        # the same numbers as two rows at a time)
        ant_all = lever.at_point(ext_truth, ext_w, self.r_ant) if due else None
        for j in due:
            e = k + 1 + j
            x = max(e - self.gnss.latency / self.dt, 0.0)
            i0 = min(int(np.floor(x)), e)
            i1 = min(i0 + 1, e)
            a = x - i0
            ant = ant_all[[i0 - h0, i1 - h0]]
            d = ant[1] - ant[0]
            d[ATT] = wrap_pi(d[ATT])
            row = self.receiver.measure(t[j], ant[0] + a * d)
            rows.append(self.outliers.apply(row) if self.outliers is not None else row)
            epochs.append(j)
        fixes = np.array(rows) if rows else np.empty((0, Fix.N))
        raw, counts = self.receiver.raw_rows()
        if raw is None:
            return fixes, epochs, None, (None, None)
        # per fix, its first raw row and how many (every satellite above the horizon; none in an outage)
        n = np.asarray(counts, np.int64)
        first = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.int64)
        if self._raw0 is not None:                      # the rows of the fix at t = 0 go first
            first += len(self._raw0)
            raw, self._raw0 = np.vstack([self._raw0, raw]), None
        return fixes, epochs, raw, (first, n)

    def _aid(self, k, t, ends):
        """The aiding sensors' samples at the chunk's epochs (at the CG: ``ends`` are the truth
        rows there, with the air after them when the source has it), and the filter's table."""
        from harness.sensors.aiding import air_from_truth
        air = ends[:, Truth.N:] if ends.shape[1] > Truth.N else air_from_truth(ends, *self.day)
        sensors, epochs = {}, {}
        for name, sensor in self.aiding.items():
            sensors[name], epochs[name] = sensor.measure(k, t, ends, air)
        aid, at = aid_table(t, sensors, epochs)
        return aid, at, sensors

    def summary(self):
        s = {"truth_ahead": bool(getattr(self.source, "ahead", False))}
        if self.receiver is not None:
            s["gnss"] = self.receiver.summary()
        return s

    def warnings(self):
        return self.source.warnings() if hasattr(self.source, "warnings") else []


@njit(cache=True)
def _period(raw, t0, n_truth, ft_cols, f_cols, mass_col, f_scale, ft_to_m, air_from, air_scale, h_min, rows, last,
            f_col, w_col, att_col, vel_col, dt_truth, coef, hist_f, hist_w, hist_a, r, dt_step, n_per, phi_prev, prev,
            mount, mounted, scratch, ce, ideal, dt_imu, z, sd, phi_g, phi_a, st, Ag, Aa, b, Gg, sf, sfa, r_size,
            k_aniso, wq_g, wq_a, r_imu, nav_col, k1, dt, leg_col, j, t_buf, out_buf, truth_buf, pulses_buf, leg_buf,
            fix_at_buf):
    """One period of ``SimulatedFeed.periods``, its ce epochs written at row j of the buffers:
    raw JSBSim rows to SI after ``last`` (rows[0]; truth/multistep._convert), the ideal IMU
    (scratch: its increments) and its errors (sensors/imu._measured) into the increments
    (gyros, accelerometers) and pulses, the truth at the IMU at each epoch (truth/lever), the
    epochs' times from epoch k1 and their legs, no fix at any. Returns (the first bad raw row or
    -1, whether the increments are finite)."""
    dtheta, dv, dw = scratch[0, :ce], scratch[1, :ce], scratch[2, :ce]
    out, pulses, truth = out_buf[:, j:j + ce], pulses_buf[j:j + ce], truth_buf[j:j + ce]
    t, leg, fix_at = t_buf[j:j + ce], leg_buf[j:j + ce], fix_at_buf[j:j + ce]
    rows[0, :] = last
    bad = _convert(raw, t0, n_truth, ft_cols, f_cols, mass_col, f_scale, ft_to_m, air_from, air_scale, h_min,
                   rows[1:], f_col, w_col, att_col, vel_col, dt_truth, coef, hist_f, hist_w, hist_a)
    if bad >= 0:
        return bad, True
    W, F = rows[:, w_col:w_col + 3], rows[:rows.shape[0] - 1, f_col:f_col + 3]
    if ideal:
        finite = _ideal_measured(W, F, r, dt_step, n_per, phi_prev, prev, mount, mounted, dtheta, dv, dw)
        out[0, :, :] = dtheta
        out[1, :, :] = dv
    else:
        finite = _measured(W, F, r, dt_step, n_per, phi_prev, prev, mount, mounted, dtheta, dv, dw, dt_imu, z[:ce], sd,
                           phi_g, phi_a, st, Ag, Aa, b, Gg, sf, sfa, r_size, k_aniso, wq_g, wq_a, out, pulses)
    ends = rows[n_per::n_per]
    _at_point(ends[:, nav_col:nav_col + NAV9_N], ends[:, w_col:w_col + 3], r_imu, True, truth)
    for i in range(t.shape[0]):
        t[i] = (k1 + i) * dt
        leg[i] = np.int64(raw[(i + 1) * n_per - 1, leg_col])
        fix_at[i] = -1
    return -1, finite
