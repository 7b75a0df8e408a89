"""Writes a run folder as ../shared/interface.md fixes it (atomically)."""
from __future__ import annotations


import shutil

import numpy as np

from harness import config
from harness.ins import earth
from harness.outputs import files, summary
from harness.units import RAD_TO_DEG

SCHEMA = 1


def _deg_nav(t, nav):
    out = np.empty((nav.shape[0], 10))
    out[:, 0] = t
    out[:, 1:3] = nav[:, 0:2] * RAD_TO_DEG
    out[:, 3:7] = nav[:, 2:6]
    out[:, 7:10] = nav[:, 6:9] * RAD_TO_DEG
    return out


def summary_dict(res):
    sc = res.sc
    dur = float(res.t[-1])
    s = {
        "schema": SCHEMA, "scenario": sc.name, "seed": sc.seed, "duration_s": dur,
        "imu_rate_hz": sc.imu.rate_hz, "gnss_rate_hz": sc.gnss.rate_hz if sc.gnss.enabled else 0,
        "filter_model": sc.filter.model,
        "wall_s": round(res.wall_s, 4), "speed_x_realtime": round(dur / max(res.wall_s, 1e-9), 2),
        "truth": res.truth_desc,
        "errors": summary.error_block(res.err),
        "outages": summary.outage_block(res.t, res.err, sc.gnss.outages if sc.gnss.enabled else []),
    }
    s.update(res.extra)
    return s


def write(res, out_dir, plots=True, extra_files=None):
    """Write every output file of the run into ``out_dir`` (replaced whole, atomically);
    ``extra_files`` {name: path} are moved in as well (the MAVLink tlog)."""
    sc = res.sc
    summ = summary_dict(res)
    with files.atomic_dir(out_dir) as tmp:
        files.write_csv(tmp / "truth.csv", files.TRUTH_COLS, _deg_nav(res.t, res.truth), files.NAV_FMT)
        imu = np.column_stack([res.t, res.imu])
        files.write_csv(tmp / "imu.csv", files.IMU_COLS, imu, ["%.4f"] + ["%.10e"] * 6)
        sig = res.sig.copy()
        sig[:, 6:9] *= RAD_TO_DEG
        files.write_csv(tmp / "nav.csv", files.TRUTH_COLS + files.SIG_COLS,
                        np.column_stack([_deg_nav(res.t, res.nav), sig]), files.NAV_FMT + ["%.5g"] * 9)
        err = res.err.copy()
        err[:, 6:9] *= RAD_TO_DEG
        files.write_csv(tmp / "errors.csv", files.ERR_COLS, np.column_stack([res.t, err]),
                        ["%.4f"] + ["%.6f"] * 6 + ["%.7f"] * 3)
        g = res.gnss if res.gnss is not None else np.empty((0, 8))
        files.write_csv(tmp / "gnss.csv", files.GNSS_COLS, g,
                        ["%.4f", "%d", "%.10f", "%.10f", "%.4f", "%.5f", "%.5f", "%.5f"])
        if res.pulses is not None:
            files.write_csv(tmp / "imu_pulses.csv", files.PULSE_COLS, np.column_stack([res.t, res.pulses]),
                            ["%.4f"] + ["%d"] * 6)
        if res.gnss_raw is not None:
            files.write_csv(tmp / "gnss_raw.csv", files.GNSS_RAW_COLS, res.gnss_raw,
                            ["%.4f", "%d", "%.4f", "%.5f", "%.4f", "%.4f", "%.4f", "%.4f"])
        files.write_json(tmp / "summary.json", summ)
        for name, src in (extra_files or {}).items():
            shutil.move(str(src), tmp / name)
        (tmp / "scenario.resolved.yaml").write_text(config.dump_resolved(sc))
        if plots:
            from harness.outputs import plots as pl
            (tmp / "plots").mkdir()
            ok = np.flatnonzero(np.isfinite(res.truth[:, 0]))      # recorded references can have gaps
            lat0, lon0, h0 = (res.truth[ok[0], 0:3] if ok.size else res.nav[0, 0:3])
            tn = earth.ned_error_m(res.truth[:, 0], res.truth[:, 1], res.truth[:, 2], lat0, lon0, h0)
            nn = earth.ned_error_m(res.nav[:, 0], res.nav[:, 1], res.nav[:, 2], lat0, lon0, h0)
            title = f"{sc.name}: {res.truth_desc}, IMU {sc.imu.grade}, filter {sc.filter.model}"
            outs = sc.gnss.outages if sc.gnss.enabled else []
            pl.trajectory(tmp / "plots" / "trajectory.png", tn, nn, title)
            pl.errors(tmp / "plots" / "errors.png", res.t, res.err, res.sig, outs, title)
            if res.nis is not None and np.isfinite(res.nis[1]).any():
                pl.innovations(tmp / "plots" / "innovations.png", *res.nis, outs, title)
    return summ
