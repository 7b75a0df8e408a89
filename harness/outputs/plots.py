"""Figures of a run: trajectory (plan view and 3D) and navigation errors against time."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from harness.units import RAD_TO_DEG  # noqa: E402


def _shade(ax, outages):
    for o in outages:
        ax.axvspan(o.start_s, o.end_s, color="0.85", zorder=0, label=None)


def trajectory(path, truth_ned, nav_ned, title):
    fig = plt.figure(figsize=(12, 5.5))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(truth_ned[:, 1], truth_ned[:, 0], "k-", lw=1.5, label="truth")
    ax.plot(nav_ned[:, 1], nav_ned[:, 0], "C1--", lw=1.2, label="estimate")
    ax.plot(truth_ned[0, 1], truth_ned[0, 0], "go", label="start")
    ax.set_xlabel("east [m]"); ax.set_ylabel("north [m]"); ax.axis("equal"); ax.grid(True); ax.legend()
    ax.set_title("plan view")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    ax3.plot(truth_ned[:, 1], truth_ned[:, 0], -truth_ned[:, 2], "k-", lw=1.2, label="truth")
    ax3.plot(nav_ned[:, 1], nav_ned[:, 0], -nav_ned[:, 2], "C1--", lw=1.0, label="estimate")
    ax3.set_xlabel("east [m]"); ax3.set_ylabel("north [m]"); ax3.set_zlabel("up [m]")
    ax3.set_title("3D")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def errors(path, t, err, sig, outages, title):
    """Position, velocity and attitude errors with +/-3 sigma where the filter gives one."""
    fig, axes = plt.subplots(3, 3, figsize=(14, 9), sharex=True)
    names = [("north [m]", "east [m]", "down [m]"), ("v north [m/s]", "v east [m/s]", "v down [m/s]"),
             ("roll [deg]", "pitch [deg]", "yaw [deg]")]
    for r in range(3):
        for c in range(3):
            ax = axes[r, c]
            j = 3 * r + c
            scale = RAD_TO_DEG if r == 2 else 1.0
            _shade(ax, outages)
            ax.plot(t, err[:, j] * scale, "C0-", lw=0.8, label="error")
            if sig is not None and np.isfinite(sig[:, j]).any():
                ax.plot(t, 3 * sig[:, j] * scale, "C3:", lw=0.8, label="±3σ")
                ax.plot(t, -3 * sig[:, j] * scale, "C3:", lw=0.8)
            ax.set_ylabel(names[r][c]); ax.grid(True)
            if r == 2:
                ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="upper left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def innovations(path, t_fix, nis, dof, gate, outages, title):
    """NIS of every GNSS fix with the two-sided 95 % chi-square bounds of one fix and the gate."""
    from scipy.stats import chi2
    fig, ax = plt.subplots(figsize=(12, 4.5))
    _shade(ax, outages)
    ok = np.isfinite(nis)
    acc = ok & (nis <= gate)
    ax.semilogy(t_fix[acc], nis[acc], "C0.", ms=3, label="NIS (used)")
    if (ok & ~acc).any():
        ax.semilogy(t_fix[ok & ~acc], nis[ok & ~acc], "rx", ms=6, label="rejected by the gate")
    lo, hi = chi2.ppf([0.025, 0.975], dof)
    ax.axhline(lo, color="C2", ls=":", label=f"95 % bounds, chi-square {dof} dof")
    ax.axhline(hi, color="C2", ls=":")
    ax.axhline(dof, color="C2", ls="-", lw=0.8, label=f"expected {dof}")
    ax.axhline(gate, color="C3", ls="--", lw=0.8, label="gate")
    mean = float(np.mean(nis[acc])) if acc.any() else float("nan")
    ax.set_xlabel("t [s]"); ax.set_ylabel("NIS"); ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"{title}\nmean NIS of used fixes {mean:.2f} (dof {dof})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
