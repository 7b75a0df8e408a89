"""``harness report RUN_DIR... [--out DIR]``: one results table and the paper's figures, from
run folders alone (nothing is re-run), as Markdown and as one self-contained HTML page.

Figures, after Li & Landry: the 3D trajectory of the truth and of every run's solution (the
free INS or the integrated one, as fig. 2, 6, 11, 16); per run the attitude, velocity and
position errors against time with +/-3 sigma (as fig. 7-9, 12-14, 17-19); and per filtered run
the estimation errors over their own sigma (as fig. 10, 15).
"""
from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np
import yaml

from harness import grading
from harness.errors import UserError
from harness.ins import earth

NEEDED = ("summary.json", "errors.csv", "nav.csv", "truth.csv", "scenario.resolved.yaml")


class Run:
    """One run folder, read back."""

    def __init__(self, folder):
        self.dir = Path(folder)
        if not self.dir.is_dir():
            raise UserError(f"{folder}: not a folder")
        missing = [n for n in NEEDED if not (self.dir / n).is_file()]
        if missing:
            raise UserError(f"{folder}: not a run folder (no {', '.join(missing)}); give folders written by harness run")
        try:
            self.summary = json.loads((self.dir / "summary.json").read_text())
            self.scenario = yaml.safe_load((self.dir / "scenario.resolved.yaml").read_text())
            self.err = _csv(self.dir / "errors.csv")
            self.nav = _csv(self.dir / "nav.csv")
            self.truth = _csv(self.dir / "truth.csv")
            smoothed = self.dir / "nav_smoothed.csv"          # filter.smoother: rts
            self.smoothed = _csv(smoothed) if smoothed.is_file() and self.summary.get("smoothed") else None
            own = self.dir / "autopilot_nav.csv"              # an autopilot log's own estimate
            self.autopilot = _csv(own) if own.is_file() and "ours_minus_theirs" in self.summary.get("autopilot", {}) \
                else None
        except (ValueError, json.JSONDecodeError, yaml.YAMLError) as e:
            raise UserError(f"{folder}: a run file does not parse ({e})") from None
        self.name = self.summary.get("scenario", self.dir.name)
        if self.dir.name != self.name and self.dir.name not in self.name:
            self.name = f"{self.name} ({self.dir.name})"
        self.model = self.summary.get("filter_model", "none")

    @property
    def label(self):
        return "INS" if self.model == "none" else f"INS/GNSS {self.model}"


def _csv(path):
    a = np.genfromtxt(path, delimiter=",", skip_header=1)
    return a[None, :] if a.ndim == 1 else a


def table(runs):
    """The results table as Markdown rows."""
    head = ["run", "IMU", "compensation", "filter", "pos RMS 3D m", "pos max 3D m", "vel RMS 3D m/s",
            "vel max 3D m/s", "att RMS r/p/y deg", "att max r/p/y deg", "outage drift m", "step µs",
            "propagate µs", "NEES (dof)", "configuration"]
    rows = []
    from harness.build import configuration_label
    for r in runs:
        s, sc = r.summary, r.scenario
        c = s.get("consistency", {})
        conf = configuration_label(s["configuration"]) if s.get("configuration") else r.model
        rows.append(_row(r.name, sc, r.model, s["errors"], s.get("outages", []), s.get("filter_step_cpu_us"),
                         s.get("filter_propagate_cpu_us"), c.get("nees_mean"), c.get("nees_dof"), conf))
        if s.get("smoothed"):                 # the smoother beside its forward filter
            b = s["smoothed"]
            rows.append(_row(f"{r.name}, smoothed", sc, f"{r.model} + RTS", b, b["outages"], None, None,
                             b["consistency"]["nees_mean"], b["consistency"].get("nees_dof"), conf))
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def autopilot_table(runs):
    """Markdown rows of the runs on an autopilot log: its own estimate against ours (and both
    against the reference where there is one); [] when no run has one."""
    head = ["run", "the log's estimator", "epochs", "ours - theirs: horiz RMS m", "vert RMS m", "vel RMS m/s",
            "roll/pitch/yaw RMS deg", "vs reference: theirs / ours horiz RMS m"]
    rows = []
    for r in runs:
        a = r.summary.get("autopilot", {})
        d = a.get("ours_minus_theirs")
        if d is None:
            continue
        ref = a.get("vs_reference")
        vs = f"{_num(ref['theirs'].get('horiz_rms_m'))} / {_num(ref['ours'].get('horiz_rms_m'))}" if ref else "-"
        att = "/".join(_num(d.get(f"{k}_rms_deg")) for k in ("roll", "pitch", "yaw"))
        rows.append([r.name, a["name"], str(a["epochs"]), _num(d.get("horiz_rms_m")), _num(d.get("vert_rms_m")),
                     _num(d.get("vel_rms_mps"), ".3f"), att, vs])
    if not rows:
        return []
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(x) + " |" for x in rows]


def _row(name, sc, model, e, outages, step_us, propagate_us, nees, dof=None, conf=""):
    att = "/".join(_num(v) for v in e["att_rms_deg"].values())
    attm = "/".join(_num(v) for v in e.get("att_max_deg", {}).values()) or "-"
    drift = ", ".join(_num(o["horiz_drift_max_m"], ".1f") for o in outages) or "-"
    return [name, sc["imu"]["grade"], sc["ins"]["compensation"], model, _num(e["pos_rms_m"]["3d"]),
            _num(e["pos_max_m"]["3d"]), _num(e["vel_rms_mps"]["3d"], ".3f"), _num(e.get("vel_max_mps", {}).get("3d"), ".3f"),
            att, attm, drift, _num(step_us), _num(propagate_us),
            _num(nees) + (f" ({dof})" if nees is not None and dof else ""), conf]


def _num(v, fmt=".2f"):
    return "-" if v is None else format(v, fmt)


def _ned(nav, ref):
    return earth.ned_error_m(np.radians(nav[:, 1]), np.radians(nav[:, 2]), nav[:, 3],
                             np.radians(ref[1]), np.radians(ref[2]), ref[3])


def figures(runs, fig_dir):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from harness.outputs.plots import save
    from harness.outputs import plots

    fig_dir.mkdir(parents=True, exist_ok=True)
    out = []
    ref = runs[0].truth[0]
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    tn = _ned(runs[0].truth, ref)
    ax.plot(tn[:, 1], tn[:, 0], -tn[:, 2], "k-", lw=2, label="truth")
    for i, r in enumerate(runs):
        n = _ned(r.nav, ref)
        # a diverging free INS would flatten everything: draw it until it strays by a quarter
        # of the flight's extent
        span = 0.25 * max(np.ptp(tn[:, 0]), np.ptp(tn[:, 1]), 100.0)
        m = min(len(n), len(tn))
        off = np.flatnonzero(np.linalg.norm(n[:m] - tn[:m], axis=1) > span)
        end = off[0] if off.size else m
        note = "" if end == m else f" (drawn to t = {r.nav[end, 0]:.0f} s)"
        ax.plot(n[:end, 1], n[:end, 0], -n[:end, 2], f"C{i}-", lw=1, label=f"{r.name}: {r.label}{note}")
    ax.set_xlabel("east of the start [m]"); ax.set_ylabel("north of the start [m]"); ax.set_zlabel("up from the start [m]")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("trajectories (as Li & Landry fig. 2, 6, 11, 16)")
    fig.tight_layout()
    p = fig_dir / "trajectory_3d.png"
    save(fig, p)
    out.append(("Trajectories of the truth and of each run's solution", p))

    for r in runs:
        if r.autopilot is not None:
            a = r.autopilot
            theirs = _nav9(a)
            diff = a[:, 19:28].copy()
            diff[:, 6:9] = np.radians(diff[:, 6:9])
            outs = [(o["start_s"], o["end_s"]) for o in r.scenario["gnss"]["outages"]] if r.scenario["gnss"]["enabled"] \
                else []
            name = r.summary["autopilot"]["name"]
            p = fig_dir / f"autopilot_{r.dir.name}.png"
            plots.autopilot_figure(p, a[:, 0], theirs, diff, name, outs, f"{r.name}: {name} beside the harness's {r.model}")
            out.append((f"{r.name}: the autopilot's own estimate ({name}) beside ours", p))
        t = r.err[:, 0]
        err = r.err[:, 1:10].copy()
        err[:, 6:9] = np.radians(err[:, 6:9])
        sig = _sigmas(r.nav)
        outs = [(o["start_s"], o["end_s"]) for o in r.scenario["gnss"]["outages"]] if r.scenario["gnss"]["enabled"] else []
        p = fig_dir / f"errors_{r.dir.name}.png"
        what = "errors with ±3σ" if np.isfinite(sig).any() else "errors"
        plots.errors(p, t, err, sig, outs, f"{r.name}: {r.label} {what} (as fig. 7-9, 12-14, 17-19)")
        out.append((f"{r.name}: attitude, velocity and position errors", p))
        if np.isfinite(sig).any():
            p = fig_dir / f"estimation_{r.dir.name}.png"
            _normalised(p, t, err, sig, outs, f"{r.name}: estimation error / σ (as fig. 10, 15)")
            out.append((f"{r.name}: the filter's estimation errors over its sigma", p))
        if r.smoothed is not None:
            p = fig_dir / f"smoothed_{r.dir.name}.png"
            plots.forward_smoothed(p, t, err, sig, *_si_errors(r.smoothed, r.truth), outs,
                                   f"{r.name}: forward filter and RTS smoother, |error| and 3σ")
            out.append((f"{r.name}: forward and smoothed errors side by side", p))
    return out


def _nav9(rows):
    """A Nav9 array (SI, radians) of truth.csv- or nav.csv-format rows."""
    a = rows[:, 1:10].copy()
    a[:, [0, 1, 6, 7, 8]] = np.radians(a[:, [0, 1, 6, 7, 8]])
    return a


def _sigmas(nav):
    """The 1-sigma columns of nav.csv-format rows, SI (attitude in radians)."""
    sig = nav[:, 10:19].copy()
    sig[:, 6:9] = np.radians(sig[:, 6:9])
    return sig


def _si_errors(nav, truth):
    """Errors (SI, Err9, as grading computes them) and sigmas of nav.csv-format rows against truth.csv's."""
    return grading.errors(_nav9(nav), _nav9(truth)), _sigmas(nav)


def _normalised(path, t, err, sig, outages, title):
    import matplotlib.pyplot as plt

    from harness.outputs.plots import save
    from harness.outputs.plots import _shade
    fig, axes = plt.subplots(3, 1, figsize=(12, 8), sharex=True)
    for ax, (sl, what) in zip(axes, ((slice(0, 3), "position"), (slice(3, 6), "velocity"), (slice(6, 9), "attitude"))):
        _shade(ax, outages)
        z = err[:, sl] / sig[:, sl]
        for i, c in enumerate("NED" if what != "attitude" else ("roll", "pitch", "yaw")):
            ax.plot(t, z[:, i], lw=0.7, label=c)
        ax.axhline(3, color="C3", ls=":"); ax.axhline(-3, color="C3", ls=":")
        inside = np.mean(np.abs(z[1:]) <= 3) * 100
        ax.set_ylabel(f"{what} / σ"); ax.grid(True)
        ax.set_title(f"{what}: {inside:.1f} % of samples inside ±3σ", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    save(fig, path)


def write(run_dirs, out_dir):
    runs = [Run(d) for d in run_dirs]
    if not runs:
        raise UserError("report: give at least one run folder")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = figures(runs, out / "figures")
    own = autopilot_table(runs)
    md = ["# Results", "", *table(runs), ""]
    if own:
        md += ["## The autopilot's own estimate beside ours", "", *own, ""]
    for caption, p in figs:
        md += [f"## {caption}", "", f"![{caption}](figures/{p.name})", ""]
    (out / "report.md").write_text("\n".join(md))
    body = ["<h1>Results</h1>", _html_table(table(runs))]
    if own:
        body += ["<h2>The autopilot's own estimate beside ours</h2>", _html_table(own)]
    for caption, p in figs:
        b64 = base64.b64encode(p.read_bytes()).decode()
        body += [f"<h2>{html.escape(caption)}</h2>", f'<img alt="{html.escape(caption)}" src="data:image/png;base64,{b64}">']
    (out / "report.html").write_text("<!doctype html><html><head><meta charset='utf-8'><title>harness report</title>"
                                     "<style>body{font-family:sans-serif;max-width:1400px;margin:auto}"
                                     "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;"
                                     "padding:3px 6px}img{max-width:100%}</style></head><body>"
                                     + "\n".join(body) + "</body></html>\n")
    return out / "report.md", out / "report.html", runs


def _html_table(md_lines):
    rows = [ln.strip("|").split("|") for ln in md_lines if not ln.startswith("|---")]
    h = "".join(f"<th>{html.escape(c.strip())}</th>" for c in rows[0])
    b = "".join("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in r) + "</tr>" for r in rows[1:])
    return f"<table><tr>{h}</tr>{b}</table>"


def main(a):
    md, page, runs = write(a.runs, a.out or "report")
    print("\n".join(table(runs) + ([""] + autopilot_table(runs) if autopilot_table(runs) else [])))
    print(f"report: {md} and {page}")
    return 0
