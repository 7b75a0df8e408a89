"""``harness convert LOG --out DIR``: what an autopilot log holds, as the harness's documented
CSVs, so that other tools (and the harness's own CSV readers) can use it.

Every file is on the log's own clock (seconds, not re-zeroed: the files line up with each
other) and in SI units, body axes and NED, as the readers of harness/flightlog give them:

- ``imu.csv`` (imu.csv's columns): the IMU the log's estimator uses, as interval means on a
  uniform grid at the log's rate (the readers' own resampling: what ``harness run`` runs on;
  gaps filled the same way), its first row repeated as row 0 (imu.csv's initial row); other IMU
  instances as ``imu_<k>.csv``.
- ``gnss.csv`` (gnss.csv's columns, then the log's own 1-sigma accuracies where it has them:
  ``sig_h_m``, ``sig_v_m``, ``sig_vel_mps``); other receivers as ``gnss_<k>.csv``.
- ``baro.csv``, ``mag.csv``, ``airdata.csv`` (the run files' columns, the truth columns empty),
  other instances as ``baro_<k>.csv`` ...
- ``autopilot_nav.csv`` (nav.csv's columns, the sigmas empty): the autopilot's own estimate.
- ``convert.json``: the source, its format, what each file came from, the log's notes.

A run on the CSVs: imu.format imu_csv, gnss.file gnss.csv (the log's accuracies are not read
back: gnss.pos_sigma_m and vel_sigma_mps stand in).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness import flightlog, logs
from harness.errors import UserError
from harness.layout import (AIRDATA_COLS, AUTOPILOT_DIFF_COLS, BARO_COLS, GNSS_COLS, IMU_COLS, MAG_COLS, Fix,
                            FIX_R_POS, FIX_R_VEL, Nav9)
from harness.outputs import files

SIGMA_COLS = ("sig_h_m", "sig_v_m", "sig_vel_mps")


def convert(path, out, fmt=None):
    """Write the CSVs of the log at ``path`` into the folder ``out`` (atomically); return what
    convert.json says."""
    path = Path(path)
    fmt = flightlog.format_of(path, fmt)
    if fmt not in flightlog.FORMATS:
        raise UserError(f"{path}: not a log harness convert reads (by its suffix: "
                        f"{', '.join(f'{k} {v}' for k, v in flightlog.SUFFIX.items())}); give --format "
                        f"({' | '.join(flightlog.FORMATS)})")
    log = flightlog.read(path, fmt)
    if not any((log.imu, log.gnss, log.baro, log.mag, log.air)) and log.nav is None:
        raise UserError(f"{path}: holds nothing harness convert writes (no IMU, GNSS, baro, mag, air data or "
                        "estimate)")
    files.check_out(out, keep=(path,), kind="conversion")
    made = {}
    with files.atomic_dir(out) as tmp:
        for k, s in sorted(log.imu.items()):
            name = "imu.csv" if k == min(log.imu) else f"imu_{k}.csv"
            grid, wm, am, _, _, _ = logs.to_uniform(s.t, s.w, s.f, s.sampling)
            rows = np.column_stack([grid[1:], wm, am])
            files.write_csv(tmp / name, IMU_COLS, np.vstack([np.r_[grid[0], wm[0], am[0]], rows]), files.IMU_FMT)
            made[name] = {"from": s.source, "source_sampling": s.sampling, "rows": int(len(rows)),
                          "rate_hz": round(1.0 / float(grid[1] - grid[0]), 6)}
        for k, g in sorted(log.gnss.items()):
            name = "gnss.csv" if k == min(log.gnss) else f"gnss_{k}.csv"
            sig = np.column_stack([np.sqrt(g[:, FIX_R_POS.start]), np.sqrt(g[:, FIX_R_POS.stop - 1]),
                                   np.sqrt(g[:, FIX_R_VEL.start])])
            rows = np.column_stack([files.gnss_rows(g), sig])
            files.write_csv(tmp / name, GNSS_COLS + SIGMA_COLS, rows, files.GNSS_FMT + ("%.4f",) * 3)
            made[name] = {"fixes": int(len(g)), "valid": int((g[:, Fix.VALID] > 0.5).sum())}
        for kind, stem, cols, fmt_, rows_of in (("baro", "baro", BARO_COLS, files.BARO_FMT, lambda r: r),
                                                ("mag", "mag", MAG_COLS, files.MAG_FMT, files.mag_rows),
                                                ("air", "airdata", AIRDATA_COLS, files.AIRDATA_FMT, files.airdata_rows)):
            have = getattr(log, kind)
            for k, r in sorted(have.items()):
                name = f"{stem}.csv" if k == min(have) else f"{stem}_{k}.csv"
                files.write_csv(tmp / name, cols, rows_of(r), fmt_)
                made[name] = {"rows": int(len(r))}
        if log.nav is not None:
            nav = log.nav
            rows = np.column_stack([files.nav_rows(nav[:, 0], nav[:, 1:], np.full((len(nav), Nav9.N), np.nan)),
                                    np.full((len(nav), len(AUTOPILOT_DIFF_COLS)), np.nan)])
            cols, fmt_ = files.FILES["autopilot_nav.csv"]
            files.write_csv(tmp / "autopilot_nav.csv", cols, rows, fmt_)
            made["autopilot_nav.csv"] = {"from": log.nav_name, "rows": int(len(nav))}
        info = {"source": str(path), "format": fmt, "clock": "the log's own (s)", "files": made,
                "year": None if log.year is None or not math.isfinite(log.year) else round(log.year, 4),
                "notes": log.notes + [n for v in log.stream_notes.values() for n in v]}
        files.write_json(tmp / files.CONVERT_MARKER, info)
    return info


def main(a):
    info = convert(a.log, a.out, a.format)
    print(f"converted {a.log} ({info['format']}) into {a.out}/: " + ", ".join(info["files"]))
    for n in info["notes"]:
        print(f"harness: note: {n}")
    return 0
