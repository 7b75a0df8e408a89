"""The summary.json figures, accumulated chunk by chunk from the graded rows (SI; degrees where
named): RMS, largest and final errors, the largest error inside each GNSS outage, NEES and NIS.

Only finite samples count (a recorded reference may have gaps, a navigator may not have
started yet); a figure with no sample at all is None (null in JSON).
"""
from __future__ import annotations

import time

import numpy as np

from harness.layout import ATT, POS, VEL, Err9, Innov
from harness.units import RAD_TO_DEG


class _Rms:
    __slots__ = ("s", "n")

    def __init__(self):
        self.s, self.n = 0.0, 0

    def add(self, x):
        x = x[np.isfinite(x)]
        self.s += float(np.sum(np.square(x)))
        self.n += x.size

    def value(self):
        return float(np.sqrt(self.s / self.n)) if self.n else None


class _Max:
    __slots__ = ("v",)

    def __init__(self):
        self.v = None

    def add(self, x):
        x = x[np.isfinite(x)]
        if x.size:
            m = float(x.max())
            self.v = m if self.v is None else max(self.v, m)


class _Last:
    __slots__ = ("v",)

    def __init__(self):
        self.v = None

    def add(self, x):
        x = x[np.isfinite(x)]
        if x.size:
            self.v = float(x[-1])


ERR_NAMES = {"pos_rms_m": ("n", "e", "d", "horiz", "3d"), "vel_rms_mps": ("n", "e", "d", "3d"),
             "att_rms_deg": ("roll", "pitch", "yaw")}


class Statistics:
    """Accumulates what summary.json reports about errors, outages and consistency."""

    def __init__(self, outages):
        self.rms = {k: {n: _Rms() for n in v} for k, v in ERR_NAMES.items()}
        self.max = {"pos_max_m": {"horiz": _Max(), "3d": _Max()}, "vel_max_mps": {"3d": _Max()},
                    "att_max_deg": {n: _Max() for n in ERR_NAMES["att_rms_deg"]}}
        self.final = {"horiz": _Last(), "3d": _Last()}
        self.outages = [(start, end, _Max(), _Max()) for start, end in outages]
        self.nees_sum, self.nees_n = 0.0, 0
        self.nis_sum, self.nis_used, self.rejected, self.forced = 0.0, 0, 0, 0
        self.nis_dof = None
        self.graded = False                  # a covariance was reported

    def add(self, t, err, nees, innov, has_cov):
        p = err[:, POS]
        horiz = np.hypot(p[:, 0], p[:, 1])
        p3 = np.linalg.norm(p, axis=1)
        v = err[:, VEL]
        v3 = np.linalg.norm(v, axis=1)
        a = err[:, ATT] * RAD_TO_DEG
        r = self.rms
        for i, n in enumerate(("n", "e", "d")):
            r["pos_rms_m"][n].add(p[:, i])
            r["vel_rms_mps"][n].add(v[:, i])
        r["pos_rms_m"]["horiz"].add(horiz)
        r["pos_rms_m"]["3d"].add(p3)
        r["vel_rms_mps"]["3d"].add(v3)
        for i, n in enumerate(ERR_NAMES["att_rms_deg"]):
            r["att_rms_deg"][n].add(a[:, i])
            self.max["att_max_deg"][n].add(np.abs(a[:, i]))
        self.max["pos_max_m"]["horiz"].add(horiz)
        self.max["pos_max_m"]["3d"].add(p3)
        self.max["vel_max_mps"]["3d"].add(v3)
        self.final["horiz"].add(horiz)
        self.final["3d"].add(p3)
        for start, end, mh, m3 in self.outages:
            m = (t >= start) & (t <= end)
            if m.any():
                mh.add(horiz[m])
                m3.add(p3[m])
        if has_cov:
            self.graded = True
            ok = np.isfinite(nees)
            self.nees_sum += float(np.sum(nees[ok]))
            self.nees_n += int(ok.sum())
        if innov is not None and len(innov):
            used = innov[:, Innov.USED] > 0.5
            self.nis_sum += float(np.sum(innov[used, Innov.NIS]))
            self.nis_used += int(used.sum())
            self.rejected += int(np.sum(np.isfinite(innov[:, Innov.NIS]) & ~used))
            self.forced += int(np.sum(innov[:, Innov.FORCED] > 0.5))
            dof = innov[np.isfinite(innov[:, Innov.DOF]), Innov.DOF]
            if dof.size:
                self.nis_dof = int(dof[0])

    def errors(self):
        out = {k: {n: a.value() for n, a in v.items()} for k, v in self.rms.items()}
        out["pos_max_m"] = {n: a.v for n, a in self.max["pos_max_m"].items()}
        out["pos_final_m"] = {n: a.v for n, a in self.final.items()}
        out["vel_max_mps"] = {n: a.v for n, a in self.max["vel_max_mps"].items()}
        out["att_max_deg"] = {n: a.v for n, a in self.max["att_max_deg"].items()}
        order = ("pos_rms_m", "pos_max_m", "pos_final_m", "vel_rms_mps", "vel_max_mps", "att_rms_deg", "att_max_deg")
        return {k: out[k] for k in order}

    def outage_block(self):
        """The largest error inside each outage; null where there was nothing to measure (the
        outage lies beyond the run, or no reference inside it)."""
        return [{"start_s": start, "end_s": end, "horiz_drift_max_m": mh.v, "drift_3d_max_m": m3.v}
                for start, end, mh, m3 in self.outages]

    def warnings(self, t_end):
        return [f"GNSS outage {start:g}-{end:g} s " + ("lies beyond the end of the run" if start > t_end else
                                                       "has no reference to grade against") + f" ({t_end:g} s): "
                "its drift is null" for start, end, mh, _ in self.outages if mh.v is None]

    def consistency(self, nis_dof_default):
        dof = self.nis_dof or nis_dof_default
        return {"nees_mean": self.nees_sum / self.nees_n if self.nees_n else None, "nees_dof": int(Err9.SIZE),
                "nis_mean": self.nis_sum / self.nis_used if self.nis_used else 0.0, "nis_dof": dof}

    def updates(self):
        return {"used": self.nis_used, "rejected": self.rejected, "forced": self.forced}


def stamp_wall(summary, wall0):
    """``wall_s``, from the command's start (a perf_counter reading) to now, and the real-time
    factor it gives (../shared/interface.md: the whole command)."""
    wall = max(time.perf_counter() - wall0, 1e-9)
    summary["wall_s"] = round(wall, 4)
    summary["speed_x_realtime"] = round(summary["duration_s"] / wall, 2)
