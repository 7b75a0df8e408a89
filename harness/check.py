"""``harness check``: CI replay of every scenario against committed golden summaries.

A golden file (``<golden>/<scenario name>.json``) holds, per figure of summary.json (dotted
path, e.g. ``errors.pos_rms_m.horiz``), the value and its tolerances::

    {"scenario": "default", "duration_s": 120.0,
     "figures": {"errors.pos_rms_m.horiz": {"value": 1.23, "abs_tol": 0.01, "rel_tol": 0.05}, ...}}

A figure holds when |now - golden| <= abs_tol + rel_tol * |golden|. Wall time, speed and
whether JSBSim flew or the files were read ahead (truth_ahead, read_ahead) are never compared. Exit 0 when all hold, 1 on any regression, new scenario without a golden file
(unless --update) or failed run, 2 on bad input. A scenario flown by ArduPilot (autopilot.type
ardupilot) is skipped, named with the reason, where no ArduPilot binary is set; with one, it is
checked as any other (its golden file holds the flight of the build it was made with).
"""
from __future__ import annotations

import json
import math
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from harness.errors import UserError

NOT_COMPARED = {"wall_s", "loop_s", "truth_ahead", "read_ahead", "speed_x_realtime", "filter_step_cpu_us", "filter_propagate_cpu_us", "mavlink",
                "statustext"}        # (ArduPilot's messages: its words, not figures)
DEFAULT_ABS_TOL = 1e-3
DEFAULT_REL_TOL = 0.05
SKIPPED = "skipped: "      # a scenario this machine cannot fly (its error text starts so)


def flatten(d, prefix=""):
    """Numeric and string leaves of a summary as {dotted path: value}, timing figures left out."""
    out = {}
    items = d.items() if isinstance(d, dict) else enumerate(d)
    for k, v in items:
        key = f"{prefix}{k}"
        if str(k) in NOT_COMPARED:
            continue
        if isinstance(v, (dict, list)):
            out.update(flatten(v, key + "."))
        elif isinstance(v, (int, float, str, bool)):
            out[key] = v
    return out


def _run_one(path, duration):
    """Run one scenario; returns (name, summary or None, error text or None)."""
    from harness import api, config
    try:
        sc, p = config.load(path, duration_s=duration)
    except UserError as e:
        return Path(path).stem, None, str(e)
    if sc.autopilot.type == "ardupilot":
        from harness.ardupilot.sitl import BINARY_ENV, binary
        if binary(sc.autopilot.ardupilot.binary) is None:
            return sc.name, None, f"{SKIPPED}ArduPilot in the loop needs its SITL binary ({BINARY_ENV})"
    try:
        return sc.name, api.run_scenario(sc, p, keep_series=False).summary, None
    except Exception as e:  # reported by name, the other scenarios still run
        return sc.name, None, f"{type(e).__name__}: {e}"


def default_golden(folder):
    """The golden folder of FOLDER: the nearest ``tests/golden`` beside it or beside one of the
    folders above it (``scenarios/`` and ``scenarios/scripts/`` both find the project's), else
    ``tests/golden`` beside FOLDER (made by --update)."""
    folder = Path(folder).resolve()
    for d in [folder, *folder.parents]:
        if (d.parent / "tests" / "golden").is_dir():
            return d.parent / "tests" / "golden"
    return folder.parent / "tests" / "golden"


def load_golden(path):
    try:
        g = json.loads(Path(path).read_text())
        figs = g["figures"]
        for k, f in figs.items():
            if not isinstance(f, dict) or "value" not in f:
                raise ValueError(f"figure {k!r} has no 'value'")
            float(f.get("abs_tol", 0.0)), float(f.get("rel_tol", 0.0))
        return g
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"malformed golden file {path}: {e}") from None


def compare(golden, summary):
    """Rows (figure, golden, now, tolerance text, verdict) and whether all hold."""
    now = flatten(summary)
    rows, ok = [], True
    for key, f in golden["figures"].items():
        gv = f["value"]
        nv = now.get(key)
        if isinstance(gv, str) or isinstance(nv, str):
            good = gv == nv
            tol = "equal"
        elif nv is None:
            good, tol = False, "-"
        else:
            at, rt = float(f.get("abs_tol", DEFAULT_ABS_TOL)), float(f.get("rel_tol", DEFAULT_REL_TOL))
            lim = at + rt * abs(gv)
            good = math.isfinite(nv) and abs(nv - gv) <= lim
            tol = f"±{lim:.3g}"
        ok &= good
        rows.append((key, gv, nv, tol, "ok" if good else "REGRESSION"))
    for key in sorted(set(now) - set(golden["figures"])):
        rows.append((key, None, now[key], "-", "new figure"))
    return rows, ok


def make_golden(summary, old=None):
    figs = {}
    oldf = (old or {}).get("figures", {})
    for key, v in flatten(summary).items():
        f = {"value": v}
        if not isinstance(v, str):
            f["abs_tol"] = oldf.get(key, {}).get("abs_tol", DEFAULT_ABS_TOL)
            f["rel_tol"] = oldf.get(key, {}).get("rel_tol", DEFAULT_REL_TOL)
        figs[key] = f
    return {"scenario": summary["scenario"], "duration_s": summary["duration_s"], "figures": figs}


HEAD = ("scenario", "figure", "golden", "now", "tolerance", "verdict")


def format_table(table):
    """check's table as text lines: rows (scenario, figure, golden, now, tolerance, verdict)."""
    cells = [HEAD] + [(r[0], r[1], _fmt(r[2]), _fmt(r[3]), r[4], r[5]) for r in table]
    w = [max(len(str(x)) for x in col) for col in zip(*cells)]
    return ["  ".join(str(c).ljust(w[i]) for i, c in enumerate(row)).rstrip() for row in cells]


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


CHANGELOG = "CHANGELOG.md"
MOVED_REL = 1e-9            # a figure moved by less (rounding, a recompiled kernel) is counted, not listed
LISTED = 12                 # figures listed per scenario in an entry


def golden_hash(path):
    """A golden file's identity in the changelog: the first 12 hex digits of its SHA-256."""
    import hashlib
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]


def _moves(old, new):
    """(listed lines, how many moved by less than MOVED_REL, new figures, gone figures)."""
    of, nf = (old or {}).get("figures", {}), new["figures"]
    lines, small = [], 0
    for k in nf:
        if k not in of:
            continue
        a, b = of[k]["value"], nf[k]["value"]
        if a == b:
            continue
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool) \
                and abs(b - a) <= MOVED_REL * max(abs(a), abs(b)):
            small += 1
            continue
        lines.append(f"{k} {_fmt(a)} -> {_fmt(b)}")
    return lines, small, sorted(set(nf) - set(of)), sorted(set(of) - set(nf))


def write_changelog(golden_dir, reason, entries):
    """Append one entry to the golden folder's CHANGELOG.md: the date, the reason, and per
    scenario rewritten its new file's hash (tests/test_check.py: every golden file's hash is in
    the changelog, so a golden moved without a reason fails) and what moved."""
    import datetime
    out = [f"## {datetime.date.today().isoformat()}: {reason}", ""]
    for name, path, old, new in entries:
        lines, small, added, gone = _moves(old, new)
        head = f"- `{name}` ({golden_hash(path)})" + (": new" if old is None else "")
        extra = [f"{len(lines)} moved"] + ([f"{small} by under {MOVED_REL:g}"] if small else []) + \
            ([f"{len(added)} new"] if added else []) + ([f"{len(gone)} gone: {', '.join(gone[:LISTED])}"] if gone else [])
        out.append(head + (f" ({', '.join(extra)})" if old is not None else ""))
        out += [f"  - {ln}" for ln in lines[:LISTED]] + ([f"  - ... {len(lines) - LISTED} more"] if len(lines) > LISTED else [])
    f = Path(golden_dir) / CHANGELOG
    text = f.read_text() if f.exists() else "# Golden summaries: why each moved\n\nWritten by `harness check --update --reason TEXT`.\n"
    f.write_text(text.rstrip("\n") + "\n\n" + "\n".join(out) + "\n")


def main(a):
    folder = Path(a.folder)
    if not folder.is_dir():
        raise UserError(f"{folder}: FOLDER: not a folder of scenario files")
    if a.update and not (a.reason or "").strip():
        raise UserError("--update: give --reason TEXT, why the figures moved (written to the golden folder's "
                        f"{CHANGELOG}, which the tests read)")
    golden_dir = Path(a.golden) if a.golden else default_golden(folder)
    if not a.update and not golden_dir.is_dir():
        raise UserError(f"{golden_dir}: --golden: not a folder (use --update to create it)")
    files = sorted(p for p in folder.rglob("*.yaml") if not p.name.startswith("."))
    if not files:
        raise UserError(f"{folder}: FOLDER: no *.yaml scenario files in it")
    jobs = max(1, int(a.jobs or 1))
    args = [(str(f), a.duration) for f in files]
    if jobs == 1:
        results = [_run_one(*x) for x in args]
    else:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
            results = list(ex.map(_run_one, *zip(*args)))
    table, failed, changed, entries, skipped = [], [], [], [], []
    for f, (name, summ, err) in zip(files, results):
        gpath = golden_dir / f"{name}.json"
        if err is not None and err.startswith(SKIPPED):
            table.append((name, "(run)", None, None, "-", err))
            skipped.append(name)
            continue
        if err is not None:
            table.append((name, "(run)", None, None, "-", f"FAILED: {err}"))
            failed.append(name)
            continue
        old = None
        if gpath.exists():
            try:
                old = load_golden(gpath)
            except ValueError as e:
                if not a.update:
                    table.append((name, "(golden)", None, None, "-", f"FAILED: {e}"))
                    failed.append(name)
                    continue
        if a.update:
            new = make_golden(summ, old)
            if old is None or old.get("figures") != new["figures"] or old.get("duration_s") != new["duration_s"]:
                golden_dir.mkdir(parents=True, exist_ok=True)
                gpath.write_text(json.dumps(new, indent=1) + "\n")
                changed.append(name)
                entries.append((name, gpath, old, new))
            table.append((name, "(golden)", None, None, "-", "updated" if name in changed else "unchanged"))
            continue
        if old is None:
            table.append((name, "(golden)", None, None, "-", f"NEW: no golden file {gpath}"))
            failed.append(name)
            continue
        if old.get("duration_s") is not None and abs(float(old["duration_s"]) - summ["duration_s"]) > 1e-6:
            table.append((name, "duration_s", old["duration_s"], summ["duration_s"], "equal",
                          "REGRESSION (golden made with another --duration)"))
            failed.append(name)
            continue
        rows, ok = compare(old, summ)
        table += [(name, *r) for r in rows]
        if not ok:
            failed.append(name)
    print("\n".join(format_table(table)))
    if a.update:
        if entries:
            write_changelog(golden_dir, a.reason.strip(), entries)
        print(f"golden files updated: {', '.join(changed) if changed else 'none'}"
              + (f" (why: {golden_dir / CHANGELOG})" if entries else ""))
    n = len(files) - len(skipped)
    skip = f" ({len(skipped)} skipped: {', '.join(skipped)})" if skipped else ""
    if failed:
        print(f"check: {len(failed)} of {n} scenarios failed: {', '.join(dict.fromkeys(failed))}{skip}")
        return 1
    print(f"check: all {n} scenarios hold{skip}")
    return 0
