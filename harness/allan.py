"""``harness allan``: overlapping Allan deviation of one imu.csv column, fitted noise terms.

Overlapping Allan variance of rate samples y_k (interval tau0), cluster time tau = m tau0, from the
integrated signal theta (IEEE Std 952-1997, annex C):

    sigma^2(tau) = sum_k (theta_k+2m - 2 theta_k+m + theta_k)^2 / (2 tau^2 (N - 2m))

The model fitted to it (weighted non-negative least squares on sigma^2, each point weighted by
its relative uncertainty, about 1 / sqrt(N/m)):

    quantization   3 Q^2 / tau^2             Q = pulse weight / sqrt(12)
    white noise    N^2 / tau                 N: angle / velocity random walk
    Gauss-Markov   sigma_gm^2 (Tc/tau)^2 (2 tau/Tc - 3 + 4 exp(-tau/Tc) - exp(-2 tau/Tc))
    rate RW        K^2 tau / 3

Tc is found by a scan over a log grid. "Bias instability" is also given the datasheet way, as
the minimum of the curve divided by 0.664 (the flicker-floor convention).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import nnls

from harness.errors import UserError
from harness.units import ARCSEC_TO_RAD, DPH_TO_RADPS, UG_TO_MPS2

GYRO_COLS = ("wx_radps", "wy_radps", "wz_radps")
ACCEL_COLS = ("fx_mps2", "fy_mps2", "fz_mps2")


def adev(y, dt, points_per_decade=10, max_fraction=0.25):
    """Overlapping Allan deviation: (tau, sigma, clusters N/m) of rate samples ``y``."""
    y = np.asarray(y, float)
    n = y.size
    theta = np.concatenate([[0.0], np.cumsum(y - y.mean())]) * dt
    m_max = max(1, int(n * max_fraction))
    ms = np.unique(np.round(np.logspace(0, np.log10(m_max), int(points_per_decade * np.log10(max(m_max, 10))) + 1))
                   .astype(int))
    ms = ms[2 * ms < n]
    sig = np.empty(ms.size)
    for i, m in enumerate(ms):
        d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
        sig[i] = np.sqrt(np.mean(d * d) / (2.0 * (m * dt) ** 2))
    return ms * dt, sig, n / ms


def gm_avar(tau, sigma, tc):
    """Allan variance of a first-order Gauss-Markov process (variance sigma^2, time constant tc)."""
    x = tau / tc
    return sigma ** 2 / x ** 2 * (2 * x - 3 + 4 * np.exp(-x) - np.exp(-2 * x))


def fit(tau, sig, clusters):
    """Fitted terms in SI (Q, N, gm_sigma, gm_tau, K) and the model curve.

    Weights come from the model curve, not the data (iteratively re-weighted), so that points
    that happen to scatter low do not pull the fit down."""
    ref = sig ** 2
    for _ in range(3):
        w = np.sqrt(np.maximum(clusters - 1, 1)) / ref
        best = None
        for tc in np.logspace(np.log10(max(tau[0], 1.0)), np.log10(tau[-1] * 10), 60):
            A = np.column_stack([3 / tau ** 2, 1 / tau, gm_avar(tau, 1.0, tc), tau / 3])
            c, res = nnls(A * w[:, None], sig ** 2 * w)
            if best is None or res < best[0]:
                best = (res, tc, c, A)
        res, tc, c, A = best
        ref = np.maximum(A @ c, 1e-3 * sig ** 2)
    q, n, s, k = np.sqrt(c)
    return {"Q": q, "N": n, "gm_sigma": s, "gm_tau_s": tc if s > 0 else float("nan"), "K": k,
            "bias_instability": float(sig.min() / 0.664)}, np.sqrt(A @ c)


def datasheet(terms, kind):
    """The fitted terms in datasheet units (a list of (name, value, unit))."""
    if kind == "gyro":
        return [("angle random walk", terms["N"] / DPH_TO_RADPS, "deg/h/sqrt(Hz)"),
                ("angle random walk", terms["N"] / DPH_TO_RADPS / 60, "deg/sqrt(h)"),
                ("bias instability (curve minimum / 0.664)", terms["bias_instability"] / DPH_TO_RADPS, "deg/h"),
                ("Gauss-Markov sigma", terms["gm_sigma"] / DPH_TO_RADPS, "deg/h"),
                ("Gauss-Markov correlation time", terms["gm_tau_s"], "s"),
                ("rate random walk", terms["K"] / DPH_TO_RADPS * 60, "deg/h/sqrt(h)"),
                ("quantization (pulse weight)", terms["Q"] * np.sqrt(12) / ARCSEC_TO_RAD, "arcsec")]
    return [("velocity random walk", terms["N"] / UG_TO_MPS2, "ug/sqrt(Hz)"),
            ("velocity random walk", terms["N"] * 60, "m/s/sqrt(h)"),
            ("bias instability (curve minimum / 0.664)", terms["bias_instability"] / UG_TO_MPS2, "ug"),
            ("Gauss-Markov sigma", terms["gm_sigma"] / UG_TO_MPS2, "ug"),
            ("Gauss-Markov correlation time", terms["gm_tau_s"], "s"),
            ("rate random walk", terms["K"] / UG_TO_MPS2 * 60, "ug/sqrt(h)"),
            ("quantization (pulse weight)", terms["Q"] * np.sqrt(12), "m/s")]


def read_column(path, column):
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{path}: file not found")
    from harness import tables
    nums, lines = tables.lines_of(p, "imu.csv")
    header = tables.split(lines[0], ",") if lines else []
    cols = GYRO_COLS + ACCEL_COLS
    if column not in header or column not in cols:
        have = [c for c in header if c in cols]
        raise UserError(f"{path}: --column {column}: not an IMU column of this file; allowed: "
                        f"{', '.join(have) or 'none (imu.csv has t_s, wx_radps, ..., fz_mps2)'}")
    if "t_s" not in header:
        raise UserError(f"{path}: no t_s column (expected imu.csv's format)")
    data, nums = tables.parse(p, "an Allan deviation (imu.csv)", nums[1:], lines[1:],
                              [header.index("t_s"), header.index(column)], ("t_s", column), ",", min_rows=100)
    tables.increasing(p, data[:, 0], nums, "t_s")
    t, y = data[1:, 0], data[1:, 1]          # row 0 is the initial state, not a sample
    dt = float(np.median(np.diff(t)))
    return y, dt


def main(a):
    cols = [a.column] if a.column else list(GYRO_COLS + ACCEL_COLS)
    rows = []
    curves = []
    for c in cols:
        y, dt = read_column(a.file, c)
        tau, sig, nc = adev(y, dt)
        terms, model = fit(tau, sig, nc)
        kind = "gyro" if c in GYRO_COLS else "accel"
        rows.append((c, kind, terms))
        curves.append((c, kind, tau, sig, model))
        print(f"{c}  ({len(y)} samples at {1 / dt:g} Hz, {len(y) * dt / 3600:.2f} h)")
        for name, v, unit in datasheet(terms, kind):
            print(f"  {name:42s} {v:12.5g}  {unit}")
    if a.json:
        import json
        Path(a.json).write_text(json.dumps({c: {"kind": k, **{n: float(v) for n, v in t.items()}}
                                            for c, k, t in rows}, indent=2) + "\n")
    out = Path(a.plot) if a.plot else Path(a.file).with_name(Path(a.file).stem + "_allan.png")
    _plot(out, curves, Path(a.file).name)
    print(f"plot: {out}")
    return 0


def _plot(path, curves, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from harness.outputs.plots import save
    kinds = sorted({k for _, k, *_ in curves})
    fig, axes = plt.subplots(1, len(kinds), figsize=(6 * len(kinds), 4.5), squeeze=False)
    for ax, kind in zip(axes[0], kinds):
        scale, unit = (DPH_TO_RADPS, "deg/h") if kind == "gyro" else (UG_TO_MPS2, "ug")
        for c, k, tau, sig, model in curves:
            if k != kind:
                continue
            line, = ax.loglog(tau, sig / scale, ".", label=c)
            ax.loglog(tau, model / scale, "-", color=line.get_color(), lw=0.8)
        ax.set_xlabel("tau (s)")
        ax.set_ylabel(f"Allan deviation ({unit})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{title}: {kind} (dots: data, lines: fit)", fontsize=9)
    fig.tight_layout()
    save(fig, path, dpi=110)
