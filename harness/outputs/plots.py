"""Figures of a run: trajectory (plan view and 3D), navigation errors against time, the aiding
sensors."""
from __future__ import annotations

import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from harness.outputs.files import write_atomic  # noqa: E402
from harness.units import RAD_TO_DEG  # noqa: E402


def save(fig, path, dpi=90):
    """Save and close a figure; the file appears whole or not at all (files.write_atomic)."""
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    write_atomic(path, buf.getvalue())


def _shade(ax, outages):
    """Grey spans over the GNSS outages, given as (start, end) pairs in seconds."""
    for start, end in outages:
        ax.axvspan(start, end, color="0.85", zorder=0, label=None)


NAMES9 = ("north [m]", "east [m]", "down [m]", "v north [m/s]", "v east [m/s]", "v down [m/s]",
          "roll [deg]", "pitch [deg]", "yaw [deg]")


def _nine(axes, outages):
    """The 3 x 3 error panels: (axis, column, scale to display units), labelled and shaded."""
    for j in range(9):
        ax = axes[j // 3, j % 3]
        _shade(ax, outages)
        ax.set_ylabel(NAMES9[j]); ax.grid(True)
        if j >= 6:
            ax.set_xlabel("t [s]")
        yield ax, j, (RAD_TO_DEG if j >= 6 else 1.0)


def trajectory(path, truth_ned, nav_ned, title):
    fig = plt.figure(figsize=(12, 5.5))
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(truth_ned[:, 1], truth_ned[:, 0], "k-", lw=1.5, label="truth")
    ax.plot(nav_ned[:, 1], nav_ned[:, 0], "C1--", lw=1.2, label="estimate")
    ax.plot(truth_ned[0, 1], truth_ned[0, 0], "go", label="start")
    ax.set_xlabel("east of the start [m]"); ax.set_ylabel("north of the start [m]"); ax.axis("equal"); ax.grid(True)
    ax.legend()
    ax.set_title("plan view")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    ax3.plot(truth_ned[:, 1], truth_ned[:, 0], -truth_ned[:, 2], "k-", lw=1.2, label="truth")
    ax3.plot(nav_ned[:, 1], nav_ned[:, 0], -nav_ned[:, 2], "C1--", lw=1.0, label="estimate")
    ax3.set_xlabel("east of the start [m]"); ax3.set_ylabel("north of the start [m]")
    ax3.set_zlabel("up from the start [m]")
    ax3.set_title("3D")
    fig.suptitle(title)
    fig.tight_layout()
    save(fig, path)


ATT_SIGMA_CAP_DEG = 180.0      # an attitude sigma beyond this says only "unknown"


def _phases(ax, spans):
    """Alternating light bands over the manoeuvres (summary.json ``manoeuvres``): which part of
    the flight an error belongs to (``_phase_names`` names them above the top row)."""
    for i, (_, start, end) in enumerate(spans):
        if i % 2:
            ax.axvspan(start, end, color="C0", alpha=0.05, lw=0, zorder=0)


def _phase_names(ax, spans):
    ymax = ax.get_ylim()[1]
    for name, start, end in spans:
        ax.text(0.5 * (start + end), ymax, name, fontsize=6, ha="center", va="bottom", clip_on=False, color="0.35")


def errors(path, t, err, sig, outages, title, phases=()):
    """Position, velocity and attitude errors against time, with the filter's +/-3 sigma as a
    band behind them. Each panel's axis is the error's (1.3 times its largest): a band wider than
    that is clipped, and the panel says how far it reaches. A quantity the run cannot grade (no
    attitude reference in a recorded log) gets a panel saying so, not an empty one. Manoeuvres
    are alternating bands, named above the top row."""
    fig, axes = plt.subplots(3, 3, figsize=(14, 9), sharex=True)
    have_sig = sig is not None and np.isfinite(sig).any()
    for ax, j, scale in _nine(axes, outages):
        _phases(ax, phases)
        e = err[:, j] * scale
        ax.set_xlim(t[0], t[-1])
        if not np.isfinite(e).any():
            ax.text(0.5, 0.5, "no reference to grade against", transform=ax.transAxes, ha="center", va="center",
                    color="0.4")
            ax.set_yticks([])
            continue
        ax.plot(t, e, "C0-", lw=0.8, label="error", zorder=3)
        lim = 1.3 * max(float(np.nanmax(np.abs(e))), 1e-9)
        if have_sig and np.isfinite(sig[:, j]).any():
            band = 3 * sig[:, j] * scale
            if j >= 6:
                band = np.minimum(band, ATT_SIGMA_CAP_DEG)
            ax.fill_between(t, -band, band, color="C3", alpha=0.18, lw=0, label="±3σ", zorder=1)
            top = float(np.nanmax(band))
            if top > lim:
                ax.text(0.99, 0.97, f"3σ clipped: reaches {top:.3g}", transform=ax.transAxes, ha="right", va="top",
                        fontsize=7, color="C3")
        ax.set_ylim(-lim, lim)
    for ax in axes[0]:
        _phase_names(ax, phases)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title + ("" if have_sig else " (free INS: no filter sigma)"))
    fig.tight_layout(rect=(0, 0.03, 1, 0.97))
    save(fig, path)


MARKERS = "o^sDv<>ph*"


def innovations(path, t_fix, nis, dof, gate, outages, title, prn=None):
    """NIS of every GNSS update against time with the two-sided 95 % chi-square bounds of one
    update and the gate (inside the axis, with room above it). Tightly coupled, one series per
    satellite (colour and marker by PRN); the legend sits outside the data, to the right."""
    from scipy.stats import chi2
    fig, ax = plt.subplots(figsize=(13, 4.8))
    _shade(ax, outages)
    ok = np.isfinite(nis)
    acc = ok & (nis <= gate)
    if prn is not None:
        cmap = plt.get_cmap("tab20")
        for i, p in enumerate(np.unique(prn[ok])):
            s = acc & (prn == p)
            ax.semilogy(t_fix[s], nis[s], linestyle="none", marker=MARKERS[i % len(MARKERS)], ms=3,
                        color=cmap(i % 20), label=f"PRN {int(p)}")
    else:
        ax.semilogy(t_fix[acc], nis[acc], "C0.", ms=3, label="NIS (used)")
    if (ok & ~acc).any():
        ax.semilogy(t_fix[ok & ~acc], nis[ok & ~acc], "rx", ms=6, label="rejected by the gate")
    lo, hi = chi2.ppf([0.025, 0.975], dof)
    ax.axhline(lo, color="C2", ls=":", label=f"95 % bounds, chi-square {dof} dof")
    ax.axhline(hi, color="C2", ls=":")
    ax.axhline(dof, color="C2", ls="-", lw=0.8, label=f"expected {dof}")
    ax.axhline(gate, color="C3", ls="--", lw=0.8, label="gate")
    vals = nis[ok & (nis > 0)]
    top = max(gate, float(vals.max()) if vals.size else gate) * 3.0
    bottom = min(lo, float(vals.min()) if vals.size else lo) / 3.0
    ax.set_ylim(bottom, top)
    mean = float(np.mean(nis[acc])) if acc.any() else float("nan")
    ax.set_xlabel("t [s]"); ax.set_ylabel("NIS"); ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), ncol=1 if prn is None else 2, frameon=False)
    ax.set_title(f"{title}\nmean NIS of used updates {mean:.2f} (dof {dof})", fontsize=9)
    fig.tight_layout()
    save(fig, path)


def envelopes(path, series, outages, title, n):
    """Across runs at each time: mean, 1-sigma and 95th percentile of |error|, and the filter's
    average 3-sigma."""
    m = min(len(s["t"]) for s in series)
    t = series[0]["t"][:m]
    ae = np.stack([s["abs_err"][:m] for s in series])          # runs, time, 9
    sg = np.stack([s["sig"][:m] for s in series])
    fig, axes = plt.subplots(3, 3, figsize=(14, 9), sharex=True)
    for ax, j, k in _nine(axes, outages):
        mean = ae[:, :, j].mean(0) * k
        sd = ae[:, :, j].std(0) * k
        ax.fill_between(t, np.maximum(mean - sd, 0), mean + sd, color="C0", alpha=0.25, label="mean ± 1σ of |error|")
        ax.plot(t, mean, "C0-", lw=0.9, label="mean |error|")
        ax.plot(t, np.percentile(ae[:, :, j], 95, axis=0) * k, "C1-", lw=0.9, label="95th percentile")
        ok = np.isfinite(sg[:, :, j])
        if ok.any():        # the runs' mean sigma where any has one (none while a navigator aligns)
            cnt = ok.sum(0)
            mean_sig = np.where(cnt > 0, np.where(ok, sg[:, :, j], 0.0).sum(0) / np.maximum(cnt, 1), np.nan)
            ax.plot(t, 3 * mean_sig * k, "C3:", lw=1.0, label="filter's mean 3σ")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{title}: error envelopes over {n} runs")
    fig.tight_layout()
    save(fig, path)


def consistency(path, series, n, nis_dof, res, title):
    """Average NEES over runs against time, and the campaign's mean NIS, with chi-square bounds."""
    from scipy.stats import chi2
    fig, axes = plt.subplots(2, 1, figsize=(12, 7))
    have = [s for s in series if "nees" in s]
    if have:
        m = min(len(s["nees"]) for s in have)
        t = have[0]["t"][:m]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)      # t = 0 has no NEES
            avg = np.nanmean(np.stack([s["nees"][:m] for s in have]), axis=0)
        lo, hi = chi2.ppf([0.025, 0.975], len(have) * 9) / len(have)
        axes[0].plot(t, avg, "C0-", lw=0.8, label=f"NEES averaged over {len(have)} runs")
        axes[0].axhline(9, color="C2", lw=0.8, label="9 dof")
        axes[0].axhspan(lo, hi, color="C2", alpha=0.15, label="95 % bounds of the average")
        axes[0].set_ylabel("NEES"); axes[0].legend(fontsize=8); axes[0].grid(True)
        axes[0].set_title(f"mean NEES {res['nees_mean']:.2f}, bounds {res['nees_bounds_95'][0]:.2f}-"
                          f"{res['nees_bounds_95'][1]:.2f}", fontsize=9)
    nis_runs = [s for s in series if "nis" in s]
    if nis_runs:
        m = min(len(s["nis"]) for s in nis_runs)
        t = nis_runs[0]["nis_t"][:m]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)      # fixes inside outages have no NIS
            avg = np.nanmean(np.stack([s["nis"][:m] for s in nis_runs]), axis=0)
        lo, hi = chi2.ppf([0.025, 0.975], len(nis_runs) * nis_dof) / len(nis_runs)
        axes[1].plot(t, avg, "C0.", ms=2, label=f"NIS averaged over {len(nis_runs)} runs")
        axes[1].axhline(nis_dof, color="C2", lw=0.8, label=f"{nis_dof} dof")
        axes[1].axhspan(lo, hi, color="C2", alpha=0.15, label="95 % bounds of the average")
        axes[1].set_ylabel("NIS"); axes[1].set_xlabel("t [s]"); axes[1].legend(fontsize=8); axes[1].grid(True)
    fig.suptitle(f"{title}: filter consistency over {n} runs")
    fig.tight_layout()
    save(fig, path)


def drift_histogram(path, drifts, outage, title):
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.hist(drifts, bins=max(5, min(40, len(drifts) // 3)), color="C0", alpha=0.8)
    st = outage["horiz_drift_max_m"]
    for v, lab, c in ((st["mean"], "mean", "C2"), (st["p95"], "95th percentile", "C1")):
        ax.axvline(v, color=c, ls="--", label=f"{lab} {v:.2f} m")
    ax.set_xlabel("largest horizontal error in the outage [m]"); ax.set_ylabel("runs"); ax.legend(); ax.grid(True)
    ax.set_title(f"{title}: outage {outage['start_s']:g}-{outage['end_s']:g} s over {len(drifts)} runs", fontsize=9)
    fig.tight_layout()
    save(fig, path)


def forward_smoothed(path, t, err_f, sig_f, err_s, sig_s, outages, title):
    """The forward filter's and the smoother's errors side by side, each with its 3 sigma
    (dashed): horizontal and vertical position, 3-D velocity, yaw (SI in, metres and degrees out)."""
    fig, axes = plt.subplots(4, 1, figsize=(12, 10), sharex=True)
    panels = (("horizontal position [m]", lambda e: np.hypot(e[:, 0], e[:, 1]), 1.0),
              ("vertical position [m]", lambda e: np.abs(e[:, 2]), 1.0),
              ("velocity 3D [m/s]", lambda e: np.linalg.norm(e[:, 3:6], axis=1), 1.0),
              ("yaw [deg]", lambda e: np.abs(e[:, 8]), RAD_TO_DEG))
    for ax, (name, size, scale) in zip(axes, panels):
        _shade(ax, outages)
        for err, sig, c, what in ((err_f, sig_f, "C0", "forward"), (err_s, sig_s, "C2", "smoothed")):
            ax.plot(t, size(err) * scale, f"{c}-", lw=0.8, label=f"{what} |error|")
            ax.plot(t, 3 * size(sig) * scale, f"{c}--", lw=0.8, label=f"{what} 3σ")
        ax.set_ylabel(name); ax.grid(True); ax.set_yscale("log")
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    save(fig, path)


def aiding(path, sensors, aid, outages, title):
    """The aiding sensors against their truth, one row each: the baro's pressure altitude and the
    height (with the filter's baro bias against the true offset), the magnetometer's field
    strength and declination, the airspeeds and the wind (with the filter's estimate)."""
    from harness.layout import AidOut, AirRow, BaroRow, MagRow
    rows = [n for n in ("baro", "mag", "airdata") if n in sensors]
    fig, axes = plt.subplots(len(rows), 2, figsize=(14, 3.2 * len(rows)), sharex=True, squeeze=False)
    have = aid is not None and len(aid)
    for r, name in enumerate(rows):
        x = sensors[name]
        a0, a1 = axes[r]
        for ax in (a0, a1):
            _shade(ax, outages)
            ax.grid(True)
        if name == "baro":           # one quantity per axis: the pressure altitude; its offset from the height
            a0.plot(x[:, 0], x[:, BaroRow.ALT], "C0-", lw=0.8, label="pressure altitude")
            a0.set_ylabel("pressure altitude [m]")
            a1.plot(x[:, 0], x[:, BaroRow.ALT] - x[:, BaroRow.TRUE_HEIGHT], "C0-", lw=0.6, label="true offset")
            if have and np.isfinite(aid[:, 1 + AidOut.BARO_BIAS]).any():
                a1.plot(aid[:, 0], aid[:, 1 + AidOut.BARO_BIAS], "C3-", lw=1.0, label="filter's baro bias")
            a1.set_ylabel("pressure alt - height [m]")
        elif name == "mag":
            b = np.linalg.norm(x[:, MagRow.MX:MagRow.MZ + 1], axis=1)
            a0.plot(x[:, 0], b, "C0-", lw=0.6, label="|measured field|")
            a0.plot(x[:, 0], np.linalg.norm(x[:, MagRow.TRUE_MX:MagRow.TRUE_MZ + 1], axis=1), "k-", lw=0.8,
                    label="|true field|")
            a0.set_ylabel("field strength [gauss]")
            a1.plot(x[:, 0], x[:, MagRow.DECLINATION] * RAD_TO_DEG, "k-", lw=0.8, label="declination")
            a1.set_ylabel("declination [deg]")
        else:
            a0.plot(x[:, 0], x[:, AirRow.TAS], "C0-", lw=0.6, label="measured TAS")
            a0.plot(x[:, 0], x[:, AirRow.TRUE_TAS], "k-", lw=0.8, label="true TAS")
            a0.set_ylabel("true airspeed [m/s]")
            a1.plot(x[:, 0], x[:, AirRow.WIND_N], "k-", lw=0.8, label="true wind north")
            a1.plot(x[:, 0], x[:, AirRow.WIND_E], "k--", lw=0.8, label="true wind east")
            if have and np.isfinite(aid[:, 1 + AidOut.WIND_N]).any():
                a1.plot(aid[:, 0], aid[:, 1 + AidOut.WIND_N], "C3-", lw=1.0, label="filter's wind north")
                a1.plot(aid[:, 0], aid[:, 1 + AidOut.WIND_E], "C3--", lw=1.0, label="filter's wind east")
            a1.set_ylabel("wind [m/s]")
        a0.legend(loc="upper left", bbox_to_anchor=(0.0, 1.0), fontsize=7, framealpha=0.6)
        a1.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    t0 = min(float(sensors[n][0, 0]) for n in rows)
    t1 = max(float(sensors[n][-1, 0]) for n in rows)
    for ax in axes.flat:              # the run's span, not an outage's beyond its end
        ax.set_xlim(t0, max(t1, t0 + 1e-6))
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title + ": aiding sensors")
    fig.tight_layout()
    save(fig, path)


def sky(path, counts, bank, outages, title):
    """The satellites the receiver measured against time, stacked with those each mask hid,
    and the true bank angle: in a bank the airframe hides the low ones on the high wing's side."""
    from harness.layout import Mask
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    t = counts[:, 0]
    names = {Mask.MEASURED: "measured", Mask.ELEVATION: "below the elevation mask", Mask.AIRFRAME: "behind the airframe",
             Mask.SKY: "in a sky mask"}
    a0.stackplot(t, *[counts[:, 1 + m] for m in Mask], labels=[names[m] for m in Mask],
                 colors=["C2", "0.75", "C3", "C1"], step="post")
    a0.set_ylabel("satellites above the horizon")
    a0.legend(loc="upper left", fontsize=8)
    a1.plot(bank[:, 0], bank[:, 1] * RAD_TO_DEG, "k-", lw=0.8)
    a1.set_ylabel("true bank [deg]")
    a1.set_xlabel("t [s]")
    for ax in (a0, a1):
        _shade(ax, outages)
        ax.grid(True)
    fig.suptitle(title + ": the sky")
    fig.tight_layout()
    save(fig, path)


def path_figure(path, legs, t, leg, rows, truth, nav, outages, title):
    """plots/path.png: the plan view of the desired path (each leg), the true and the estimated
    track, with 1x and 2x RNP about RNP legs; under it the cross-track and vertical TSE, NSE and
    FTE against time (truth/path.py)."""
    from harness.ins.earth import ned_error_m
    o = (legs[0].lat, legs[0].lon, legs[0].h0)

    def en(lat, lon):                        # east and north of the first leg's start, m
        d = ned_error_m(np.asarray(lat, float), np.asarray(lon, float), np.full(np.shape(lat), o[2]), *o)
        return d[..., 1], d[..., 0]

    fig = plt.figure(figsize=(12, 9))
    ax = fig.add_subplot(2, 1, 1)
    for g in legs:
        lo = -3000.0 if g.kind == "final" else 0.0
        xs = np.array([lo, g.length])
        for off, style in ((0.0, "C0-"),) + (((g.rnp, "C0:"), (-g.rnp, "C0:"), (2 * g.rnp, "C3:"), (-2 * g.rnp, "C3:"))
                                             if g.rnp else ()):
            ax.plot(*en(*g.point(xs, off)), style, lw=1.5 if off == 0 else 0.8)
    ax.plot(*en(truth[:, 0], truth[:, 1]), "k-", lw=1.0, label="true track")
    ax.plot(*en(nav[:, 0], nav[:, 1]), "C1--", lw=1.0, label="estimated track")
    ax.plot([], [], "C0-", label="desired path")
    if any(g.rnp for g in legs):
        ax.plot([], [], "C0:", label="1 x RNP"); ax.plot([], [], "C3:", label="2 x RNP")
    ax.set_xlabel("east of the first leg's start [m]"); ax.set_ylabel("north [m]"); ax.axis("equal"); ax.grid(True)
    ax.legend(fontsize=8); ax.set_title(title, fontsize=9)
    for k, (name, cols) in enumerate((("cross-track", (0, 1, 2)), ("vertical", (3, 4, 5)))):
        a = fig.add_subplot(2, 2, 3 + k)
        _shade(a, outages)
        for c, lab, style in zip(cols, ("TSE", "NSE", "FTE"), ("k.", "C1.", "C2.")):
            a.plot(t, rows[:, c], style, ms=1.0, label=lab)
        a.set_xlabel("t [s]"); a.set_ylabel(f"{name} error [m]"); a.grid(True); a.legend(fontsize=8, markerscale=8)
    fig.tight_layout()
    save(fig, path)



def autopilot_figure(path, t, theirs, diff, name, outages, title):
    """plots/autopilot.png: the autopilot's own track and ours (plan view, metres from its first
    position), then ours minus theirs against time: horizontal and vertical position, and roll,
    pitch, yaw."""
    from harness.ins.earth import ned_error_m
    ok = np.isfinite(theirs[:, 0])
    fig = plt.figure(figsize=(12, 9))
    ax = fig.add_subplot(2, 1, 1)
    if ok.any():
        o = theirs[ok][0]
        d = ned_error_m(theirs[ok, 0], theirs[ok, 1], np.full(ok.sum(), o[2]), o[0], o[1], o[2])
        ax.plot(d[:, 1], d[:, 0], "k-", lw=1.0, label=f"{name} (the log's own)")
        ax.plot(d[:, 1] + diff[ok, 1], d[:, 0] + diff[ok, 0], "C1--", lw=1.0, label="ours")
        ax.axis("equal")
    else:
        ax.text(0.5, 0.5, f"{name} logged no position", ha="center", transform=ax.transAxes)
    ax.set_xlabel("east [m]"); ax.set_ylabel("north [m]"); ax.grid(True); ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    a = fig.add_subplot(2, 2, 3)
    _shade(a, outages)
    a.plot(t, np.hypot(diff[:, 0], diff[:, 1]), "C0.", ms=1.0, label="horizontal")
    a.plot(t, -diff[:, 2], "C2.", ms=1.0, label="up")
    a.set_xlabel("t [s]"); a.set_ylabel("ours minus theirs [m]"); a.grid(True); a.legend(fontsize=8, markerscale=8)
    b = fig.add_subplot(2, 2, 4)
    _shade(b, outages)
    for i, lab in enumerate(("roll", "pitch", "yaw")):
        b.plot(t, diff[:, 6 + i] * RAD_TO_DEG, f"C{i}.", ms=1.0, label=lab)
    b.set_xlabel("t [s]"); b.set_ylabel("ours minus theirs [deg]"); b.grid(True); b.legend(fontsize=8, markerscale=8)
    fig.tight_layout()
    save(fig, path)


def stanford(path, rows, alert_limit, title, vertical=False):
    """The Stanford diagram: per epoch the position error against the protection level (2-D
    histogram, counts on a log scale), the diagonal (above it the level bounds the error), the
    alert limit; the regions' epoch counts in the corners (normal, misleading, hazardously
    misleading, unavailable). ``rows``: layout.Integ rows (one run, or a campaign's)."""
    from matplotlib.colors import LogNorm
    from harness.layout import Integ
    e = rows[:, Integ.VPE if vertical else Integ.HPE]
    pl = rows[:, Integ.VPL if vertical else Integ.HPL]
    alarm = rows[:, Integ.ALARM] > 0.5
    ok = np.isfinite(e) & np.isfinite(pl) & ~alarm
    e, pl = e[ok], pl[ok]
    top = max(alert_limit * 1.5, float(np.percentile(np.concatenate([e, pl]), 99.5)) * 1.1 if e.size else 1.0)
    fig, ax = plt.subplots(figsize=(7, 6))
    if e.size:
        h = ax.hist2d(np.minimum(e, top), np.minimum(pl, top), bins=120, range=[[0, top], [0, top]], norm=LogNorm(),
                      cmap="viridis")
        fig.colorbar(h[3], ax=ax, label="epochs")
    ax.plot([0, top], [0, top], "k-", lw=1)
    ax.axvline(alert_limit, color="C3", lw=1)
    ax.axhline(alert_limit, color="C3", lw=1)
    normal = int(((e <= pl) & (pl <= alert_limit)).sum())
    mi = int(((e > pl) & (e <= alert_limit)).sum())
    hmi = int(((e > pl) & (e > alert_limit) & (pl <= alert_limit)).sum())
    unavailable = int((pl > alert_limit).sum())
    box = dict(boxstyle="round", fc="white", alpha=0.8)
    ax.text(0.03 * top, 0.93 * top, f"normal: {normal}", bbox=box)
    ax.text(0.55 * top, 0.05 * top, f"misleading: {mi}\nhazardously misleading: {hmi}", bbox=box)
    ax.text(0.03 * top, min(alert_limit * 1.05, 0.85 * top), f"unavailable: {unavailable}", bbox=box)
    ax.text(0.7 * top, 0.93 * top, f"alarms: {int(alarm.sum())}", bbox=box)
    name = "vertical" if vertical else "horizontal"
    ax.set_xlabel(f"{name} position error [m]")
    ax.set_ylabel(f"{name} protection level [m]")
    ax.set_xlim(0, top); ax.set_ylim(0, top)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    save(fig, path)
