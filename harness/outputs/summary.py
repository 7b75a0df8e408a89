"""The summary.json figures, accumulated chunk by chunk from the graded rows (SI; degrees where
named): RMS, largest and final errors, the largest error inside each GNSS outage, NEES and NIS.

Only finite samples count (a recorded reference may have gaps, a navigator may not have
started yet); a figure with no sample at all is None (null in JSON).
"""
from __future__ import annotations

import math
import time
from enum import IntEnum

import numpy as np
from numba import njit

from harness.layout import ERR_COLS, Err9, Innov, Recovery
from harness.units import NM_TO_M, RAD_TO_DEG


ERR_NAMES = {"pos_rms_m": ("n", "e", "d", "horiz", "3d"), "vel_rms_mps": ("n", "e", "d", "3d"),
             "att_rms_deg": ("roll", "pitch", "yaw")}


class Ch(IntEnum):
    """The error channels accumulated, in the accumulator's rows (Acc): position north, east,
    down, horizontal and 3-D (m), velocity north, east, down and 3-D (m/s), roll, pitch and
    yaw (deg)."""
    PN = 0
    PE = 1
    PD = 2
    PH = 3
    P3 = 4
    VN = 5
    VE = 6
    VD = 7
    V3 = 8
    ROLL = 9
    PITCH = 10
    YAW = 11
    N = 12


class Acc(IntEnum):
    """Per channel: the sum of squares, the count of finite samples, the largest magnitude and
    the last finite value."""
    SQ = 0
    N_OK = 1
    MAX = 2
    LAST = 3
    N = 4


CH_OF = {("pos_rms_m", "n"): Ch.PN, ("pos_rms_m", "e"): Ch.PE, ("pos_rms_m", "d"): Ch.PD,
         ("pos_rms_m", "horiz"): Ch.PH, ("pos_rms_m", "3d"): Ch.P3, ("vel_rms_mps", "n"): Ch.VN,
         ("vel_rms_mps", "e"): Ch.VE, ("vel_rms_mps", "d"): Ch.VD, ("vel_rms_mps", "3d"): Ch.V3,
         ("att_rms_deg", "roll"): Ch.ROLL, ("att_rms_deg", "pitch"): Ch.PITCH, ("att_rms_deg", "yaw"): Ch.YAW}
N_CH = int(Ch.N)                 # numba allocates with plain ints


@njit(cache=True)
def _accumulate(t, err, acc, windows, wmax):
    """One chunk's graded errors (SI, Err9) into ``acc`` (Ch, Acc) and the largest horizontal
    and 3-D errors inside each outage window into ``wmax`` (windows: (n, 2) start, end s; -inf
    where none yet); a loop over the rows, so that the statistics cost a few per cent of a run
    (the NEES goes by its degrees of freedom: ``Statistics.add``)."""
    x = np.empty(N_CH)
    for k in range(t.size):
        e = err[k]
        x[Ch.PN], x[Ch.PE], x[Ch.PD] = e[Err9.N], e[Err9.E], e[Err9.D]
        x[Ch.PH] = math.hypot(e[Err9.N], e[Err9.E])
        x[Ch.P3] = math.sqrt(e[Err9.N] ** 2 + e[Err9.E] ** 2 + e[Err9.D] ** 2)
        x[Ch.VN], x[Ch.VE], x[Ch.VD] = e[Err9.VN], e[Err9.VE], e[Err9.VD]
        x[Ch.V3] = math.sqrt(e[Err9.VN] ** 2 + e[Err9.VE] ** 2 + e[Err9.VD] ** 2)
        x[Ch.ROLL], x[Ch.PITCH], x[Ch.YAW] = (e[Err9.ROLL] * RAD_TO_DEG, e[Err9.PITCH] * RAD_TO_DEG,
                                              e[Err9.YAW] * RAD_TO_DEG)
        for c in range(N_CH):
            v = x[c]
            if math.isfinite(v):
                acc[c, Acc.SQ] += v * v
                acc[c, Acc.N_OK] += 1.0
                if abs(v) > acc[c, Acc.MAX]:
                    acc[c, Acc.MAX] = abs(v)
                acc[c, Acc.LAST] = v
        for w in range(windows.shape[0]):
            if windows[w, 0] <= t[k] <= windows[w, 1]:
                if math.isfinite(x[Ch.PH]) and x[Ch.PH] > wmax[w, 0]:
                    wmax[w, 0] = x[Ch.PH]
                if math.isfinite(x[Ch.P3]) and x[Ch.P3] > wmax[w, 1]:
                    wmax[w, 1] = x[Ch.P3]


def _figure(v):
    """A float for JSON; None where nothing was measured (-inf: no sample)."""
    return None if v == -np.inf else float(v)


class Statistics:
    """Accumulates what summary.json reports about errors, outages and consistency."""

    def __init__(self, outages):
        self.acc = np.zeros((Ch.N, Acc.N))
        self.acc[:, Acc.MAX] = -np.inf
        self.acc[:, Acc.LAST] = np.nan
        self.windows = np.array([(start, end) for start, end in outages], float).reshape(-1, 2)
        self.wmax = np.full((self.windows.shape[0], 2), -np.inf)
        self.outages = list(outages)
        self.nis_sum, self.nis_used, self.rejected, self.forced, self.resets = 0.0, 0, 0, 0, 0
        self.nis_dof = None
        self.graded = False                  # a covariance was reported
        self.in3_count = np.zeros(Err9.SIZE, np.int64)
        self.in3_n = np.zeros(Err9.SIZE, np.int64)
        self.t_end = -np.inf                 # the last epoch graded: where the run ended
        self.nees_by_dof = np.zeros((2, Err9.SIZE + 1))   # per dof (9, 6, 3): sum and count of finite NEES

    def add(self, t, err, nees, innov, has_cov, sig=None, nees_dof=None):
        if t.size:
            self.t_end = max(self.t_end, float(t[-1]))
        if has_cov:
            dof = np.full(t.size, Err9.SIZE, np.int64) if nees_dof is None else nees_dof.astype(np.int64)
            ok = np.isfinite(nees) & (dof > 0)
            self.nees_by_dof[0] += np.bincount(dof[ok], weights=nees[ok], minlength=Err9.SIZE + 1)
            self.nees_by_dof[1] += np.bincount(dof[ok], minlength=Err9.SIZE + 1)
        if has_cov and sig is not None:           # epochs with |error| <= 3 sigma, per axis
            ok = np.isfinite(err) & np.isfinite(sig)
            self.in3_count += np.sum(ok & (np.abs(err) <= 3.0 * sig), axis=0)
            self.in3_n += np.sum(ok, axis=0)
        _accumulate(np.ascontiguousarray(t, float), np.ascontiguousarray(err, float), self.acc, self.windows,
                    self.wmax)
        self.graded |= bool(has_cov)
        if innov is not None and len(innov):
            used = innov[:, Innov.USED] > 0.5
            graded = used & np.isfinite(innov[:, Innov.NIS])      # a reset from a fix has no NIS
            self.nis_sum += float(np.sum(innov[graded, Innov.NIS]))
            self.nis_used += int(graded.sum())
            self.rejected += int(np.sum(np.isfinite(innov[:, Innov.NIS]) & ~used))
            self.forced += int(np.sum(innov[:, Innov.FORCED] == Recovery.INFLATION))
            self.resets += int(np.sum(innov[:, Innov.FORCED] == Recovery.RESET))
            dof = innov[np.isfinite(innov[:, Innov.DOF]), Innov.DOF]
            if dof.size:
                self.nis_dof = int(dof[0])

    def _rms(self, c):
        n = self.acc[c, Acc.N_OK]
        return float(np.sqrt(self.acc[c, Acc.SQ] / n)) if n else None

    def _max(self, c):
        return _figure(self.acc[c, Acc.MAX])

    def _last(self, c):
        v = self.acc[c, Acc.LAST]
        return None if np.isnan(v) else float(abs(v))

    def errors(self):
        out = {k: {n: self._rms(CH_OF[k, n]) for n in v} for k, v in ERR_NAMES.items()}
        return {"pos_rms_m": out["pos_rms_m"],
                "pos_max_m": {"horiz": self._max(Ch.PH), "3d": self._max(Ch.P3)},
                "pos_final_m": {"horiz": self._last(Ch.PH), "3d": self._last(Ch.P3)},
                "vel_rms_mps": out["vel_rms_mps"],
                "vel_max_mps": {"3d": self._max(Ch.V3)},
                "att_rms_deg": out["att_rms_deg"],
                "att_max_deg": {n: self._max(CH_OF["att_rms_deg", n]) for n in ERR_NAMES["att_rms_deg"]}}

    def _partial(self, start, end):
        return start <= self.t_end < end

    def outage_block(self):
        """The largest error inside each outage; null where there was nothing to measure (the
        outage lies beyond the run, or no reference inside it). An outage the run's end cuts is
        ``partial``, its figures over ``covered_s`` only (a drift still growing when the run
        stopped is not the outage's)."""
        out = []
        for w, (start, end) in enumerate(self.outages):
            part = self._partial(start, end)
            out.append({"start_s": start, "end_s": end, "horiz_drift_max_m": _figure(self.wmax[w, 0]),
                        "drift_3d_max_m": _figure(self.wmax[w, 1]), "partial": part,
                        "covered_s": [start, min(end, self.t_end)] if start <= self.t_end else None})
        return out

    def warnings(self, t_end):
        out = []
        for w, (start, end) in enumerate(self.outages):
            if self.wmax[w, 0] == -np.inf:
                out.append(f"GNSS outage {start:g}-{end:g} s " + ("lies beyond the end of the run" if start > t_end
                                                                  else "has no reference to grade against")
                           + f" ({t_end:g} s): its drift is null")
            elif self._partial(start, end):
                out.append(f"GNSS outage {start:g}-{end:g} s is cut by the end of the run at {t_end:g} s: its drift "
                           f"covers {start:g}-{t_end:g} s only (partial: true); run to {end:g} s or beyond for the "
                           "whole outage")
        return out

    def nees(self):
        """The mean NEES over the finite samples (None without one) and their count, of the
        degrees of freedom most of the run's truth gives (9, or 6 and 3 where the reference has
        no attitude, or no velocity either: ``nees_dof``)."""
        d = self.nees_dof()
        n = self.nees_by_dof[1, d]
        return (float(self.nees_by_dof[0, d] / n) if n else None), int(n)

    def nees_dof(self):
        counts = self.nees_by_dof[1]
        return int(np.argmax(counts)) if counts.any() else int(Err9.SIZE)

    def consistency(self, nis_dof_default):
        dof = self.nis_dof or nis_dof_default
        within = {name: round(float(c / m), 5) if m else None for name, c, m in
                  zip(ERR_COLS[1:], self.in3_count, self.in3_n)}
        return {"nees_mean": self.nees()[0], "nees_dof": self.nees_dof(),
                "nis_mean": self.nis_sum / self.nis_used if self.nis_used else 0.0, "nis_dof": dof,
                "within_3sigma": within}

    def updates(self):
        return {"used": self.nis_used, "rejected": self.rejected, "forced": self.forced, "resets": self.resets}


def stamp_wall(summary, wall0):
    """``wall_s``, from the command's start (a perf_counter reading) to now, and the real-time
    factor it gives (../shared/interface.md: the whole command)."""
    wall = max(time.perf_counter() - wall0, 1e-9)
    summary["wall_s"] = round(wall, 4)
    summary["speed_x_realtime"] = round(summary["duration_s"] / wall, 2)


class Window:
    """The figures of one named span of a run (grading.windows, an outage, a sky mask, a
    manoeuvre): RMS and largest errors, from the graded rows inside [start, end]; ``end`` may be
    open (inf) until it is known (a manoeuvre's end is the next one's start)."""

    def __init__(self, name, start, end, **extra):
        self.name, self.start, self.end, self.extra = name, float(start), float(end), extra
        self.sq = np.zeros(7)               # horiz, 3d, vel 3d, roll, pitch, yaw (deg), and the count
        self.max = np.full(2, -np.inf)      # horiz, 3d
        self.path = None                    # outputs/path.Figures, once a leg of the desired path is flown in it

    def add(self, t, err, path=None):
        m = (t >= self.start - 1e-9) & (t <= self.end + 1e-9)
        if not m.any():
            return
        if path is not None and np.isfinite(path[m, X_TSE]).any():
            if self.path is None:
                self.path = Figures()
            self.path.add(path[m])
        e = err[m]
        h = np.hypot(e[:, Err9.N], e[:, Err9.E])
        d3 = np.sqrt(h ** 2 + e[:, Err9.D] ** 2)
        v3 = np.linalg.norm(e[:, Err9.VN:Err9.VD + 1], axis=1)
        att = e[:, Err9.ROLL:Err9.YAW + 1] * RAD_TO_DEG
        ok = np.isfinite(d3)
        if ok.any():
            self.sq[0] += np.sum(h[ok] ** 2)
            self.sq[1] += np.sum(d3[ok] ** 2)
            self.sq[2] += np.sum(v3[ok] ** 2)
            self.sq[3:6] += np.nansum(att[ok] ** 2, axis=0)
            self.sq[6] += ok.sum()
            self.max = np.maximum(self.max, [h[ok].max(), d3[ok].max()])

    def block(self, t_end):
        n = self.sq[6]
        rms = (lambda i: float(np.sqrt(self.sq[i] / n)) if n else None)
        end = self.end if np.isfinite(self.end) else t_end
        partial = self.start <= t_end < end - 1e-9
        r = lambda x: round(float(x), 4)      # noqa: E731  (JSBSim's clock adds steps: 30.02499999999831)
        return {"name": self.name, **self.extra, "start_s": r(self.start), "end_s": r(end),
                "partial": bool(partial), "covered_s": [r(self.start), r(min(end, t_end))] if self.start <= t_end
                else None,
                "horiz_drift_max_m": _figure(self.max[0]), "drift_3d_max_m": _figure(self.max[1]),
                "pos_rms_m": {"horiz": rms(0), "3d": rms(1)}, "vel_rms_mps": {"3d": rms(2)},
                "att_rms_deg": {"roll": rms(3), "pitch": rms(4), "yaw": rms(5)}, "epochs": int(n),
                **({"path": self.path.block()} if self.path is not None else {})}


class Windows:
    """The run's named windows: those known before it (absolute grading.windows, each GNSS
    outage, each sky mask), and those a manoeuvre opens as it begins (``mark``): its own span
    (summary.json ``manoeuvres``) and the grading.windows relative to it."""

    def __init__(self, fixed, relative, manoeuvre_kinds):
        self.windows = [Window(n, a, b, kind=k) for n, a, b, k in fixed]
        self.relative = relative                    # (name, manoeuvre index, from_s, to_s or None)
        self.kinds = manoeuvre_kinds
        self.manoeuvres = []                        # Window per manoeuvre begun, in flight order
        self.open = []                              # relative windows waiting for the next manoeuvre's start

    def mark(self, marks):
        for t, i in marks:
            for w in self.open:                     # the previous manoeuvre ends here
                w.end = t
            self.open = []
            if self.manoeuvres and not np.isfinite(self.manoeuvres[-1].end):
                self.manoeuvres[-1].end = t
            if i >= len(self.kinds):                # the plan is done
                continue
            self.manoeuvres.append(Window(f"manoeuvre {i}: {self.kinds[i]}", t, np.inf, index=i, type=self.kinds[i]))
            for name, j, a, b in self.relative:
                if j == i:
                    w = Window(name, t + a, t + b if b is not None else np.inf, kind="grading", manoeuvre=i)
                    self.windows.append(w)
                    if b is None:
                        self.open.append(w)

    def add(self, t, err, path=None):
        for w in self.windows:
            w.add(t, err, path)
        for w in self.manoeuvres[-3:]:              # only the latest can still take rows
            w.add(t, err, path)

    def blocks(self, t_end):
        return [w.block(t_end) for w in self.windows], [w.block(t_end) for w in self.manoeuvres]


# ---------------------------------------------------------------- path errors (outputs/path.py)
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
        """``p``: rows of truth/path.errors; those off every leg (not finite) are left out."""
        p = p[np.isfinite(p[:, X_TSE]) & np.isfinite(p[:, X_FTE])]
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
            out["rnp_nm"] = sorted(round(r / NM_TO_M, 4) for r in self.rnp)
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
