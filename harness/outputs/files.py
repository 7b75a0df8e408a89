"""CSV and JSON writers, and the atomic output folder.

A run writes into a temporary sibling folder and renames it into place at the end, so an
existing output folder is replaced whole or left as it was, never half-written.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

TRUTH_COLS = ["t_s", "lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps", "roll_deg", "pitch_deg", "yaw_deg"]
NAV_FMT = ["%.4f", "%.10f", "%.10f", "%.4f", "%.5f", "%.5f", "%.5f", "%.6f", "%.6f", "%.6f"]
IMU_COLS = ["t_s", "wx_radps", "wy_radps", "wz_radps", "fx_mps2", "fy_mps2", "fz_mps2"]
PULSE_COLS = ["t_s", "gx_pulses", "gy_pulses", "gz_pulses", "ax_pulses", "ay_pulses", "az_pulses"]
GNSS_RAW_COLS = ["t_s", "prn", "pseudorange_m", "pseudorange_rate_mps", "elevation_deg", "azimuth_deg",
                 "range_m", "clock_bias_m"]
GNSS_COLS = ["t_s", "valid", "lat_deg", "lon_deg", "alt_m", "vn_mps", "ve_mps", "vd_mps"]
SIG_COLS = ["sig_pn_m", "sig_pe_m", "sig_pd_m", "sig_vn_mps", "sig_ve_mps", "sig_vd_mps",
            "sig_roll_deg", "sig_pitch_deg", "sig_yaw_deg"]
ERR_COLS = ["t_s", "err_n_m", "err_e_m", "err_d_m", "err_vn_mps", "err_ve_mps", "err_vd_mps",
            "err_roll_deg", "err_pitch_deg", "err_yaw_deg"]


def write_csv(path, columns, data, fmt):
    """Write ``data`` (2-D array) with a header line; ``fmt`` is one printf format per column."""
    data = np.asarray(data, float)
    line = ",".join(fmt) + "\n"
    with open(path, "w", newline="") as fh:
        fh.write(",".join(columns) + "\n")
        # formatting a block at a time keeps memory small and is several times faster than savetxt
        for i in range(0, data.shape[0], 4096):
            block = data[i:i + 4096]
            fh.write((line * block.shape[0]) % tuple(block.ravel()))


def write_json(path, obj):
    Path(path).write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n")


@contextmanager
def atomic_dir(final):
    """Yield a temporary folder that replaces ``final`` only if the block finishes."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if final.exists():
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        if old.exists():
            shutil.rmtree(old)
        final.rename(old)
    tmp.rename(final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
