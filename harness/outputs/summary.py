"""The summary.json figures, computed from the error time series (SI; degrees where named)."""
from __future__ import annotations

import numpy as np

from harness.units import RAD_TO_DEG


def _rms(x):
    """RMS over the finite samples (recorded data may lack a reference); None if there are none."""
    x = np.asarray(x)[np.isfinite(x)]
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else None


def _max(x):
    x = np.asarray(x)[np.isfinite(x)]
    return float(x.max()) if len(x) else None


def _last(x):
    x = np.asarray(x)[np.isfinite(x)]
    return float(x[-1]) if len(x) else None


def error_block(err):
    """``err``: (K, 9) nav minus truth: N, E, D (m), vN, vE, vD (m/s), roll, pitch, yaw (rad)."""
    p = err[:, 0:3]
    horiz = np.hypot(p[:, 0], p[:, 1])
    p3 = np.linalg.norm(p, axis=1)
    v = err[:, 3:6]
    a = err[:, 6:9] * RAD_TO_DEG
    return {
        "pos_rms_m": {"n": _rms(p[:, 0]), "e": _rms(p[:, 1]), "d": _rms(p[:, 2]),
                      "horiz": _rms(horiz), "3d": _rms(p3)},
        "pos_max_m": {"horiz": _max(horiz), "3d": _max(p3)},
        "pos_final_m": {"horiz": _last(horiz), "3d": _last(p3)},
        "vel_rms_mps": {"n": _rms(v[:, 0]), "e": _rms(v[:, 1]), "d": _rms(v[:, 2]),
                        "3d": _rms(np.linalg.norm(v, axis=1))},
        "vel_max_mps": {"3d": _max(np.linalg.norm(v, axis=1))},
        "att_rms_deg": {"roll": _rms(a[:, 0]), "pitch": _rms(a[:, 1]), "yaw": _rms(a[:, 2])},
        "att_max_deg": {"roll": _max(np.abs(a[:, 0])), "pitch": _max(np.abs(a[:, 1])), "yaw": _max(np.abs(a[:, 2]))},
    }


def outage_block(t, err, outages):
    """Largest horizontal and 3D position error inside each outage window."""
    out = []
    horiz = np.hypot(err[:, 0], err[:, 1])
    p3 = np.linalg.norm(err[:, 0:3], axis=1)
    for o in outages:
        m = (t >= o.start_s) & (t <= o.end_s)
        out.append({"start_s": o.start_s, "end_s": o.end_s,
                    "horiz_drift_max_m": (_max(horiz[m]) or 0.0) if m.any() else 0.0,
                    "drift_3d_max_m": (_max(p3[m]) or 0.0) if m.any() else 0.0})
    return out
