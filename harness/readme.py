"""The manual's result tables, generated from real runs so that they cannot drift from the code:
``python -m harness.readme`` (``make readme``) runs the shipped scenarios and rewrites every
section between ``<!-- generated: NAME -->`` and ``<!-- end: NAME -->`` in README.md and the
pages of docs/; ``--check`` only says (exit 1) whether a page differs from what the code
produces now.

Sections: ``shipped`` (every shipped scenario's headline figures), ``check-sample`` (what
``harness check scenarios`` prints for them), ``paper`` (Li & Landry's experiments), ``ranges``
(every bounded number of the schema, from schema.py), ``aircraft`` (tests/aircraft.yaml: which
aircraft fly, with their closure, and which are refused and why). Only
deterministic figures are shown (same scenario and seed, same numbers); timings live in the
benchmarks.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import re
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def pages():
    """README.md and the manual's pages (docs/*.md): where the generated sections live."""
    return [README, *sorted((ROOT / "docs").glob("*.md"))]
MARK = re.compile(r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- end: (?P=name) -->)", re.S)
PAPER = [("standalone-mems", "fig. 3-5", None), ("gnss-mems-uncompensated", "fig. 6-10", None),
         ("gnss-mems-compensated", "fig. 11-15", None), ("outage-mems", "fig. 16-19", None),
         ("outage-tactical", "fig. 20", None), ("models-mems", "simplified9", "simplified9"),
         ("models-mems", "psi9", "psi9"), ("models-mems", "psi15", "psi15")]
GRADE_NAMES = {"summit_65210a": "Summit 65210A (Table 3)", "tactical": "tactical (Table 1)"}
SAMPLE = [("default", "errors.pos_rms_m.horiz"), ("default", "consistency.nees_mean"),
          ("script-c1723", "errors.pos_max_m.3d")]


def _run(args):
    """(label, scenario as run, summary) of one scenario file (with a filter model or not)."""
    from harness import api, config
    path, model = args
    sc, p = config.load(path, [("filter.model", model)] if model else [])
    res = api.run_scenario(sc, p, keep_series=False)
    return str(path), model, res.scenario.model_dump(mode="json"), res.summary


def runs(jobs=2):
    from harness import config
    # (a scenario ArduPilot flies is left out: its figures are the user's ArduPilot build's; docs/ardupilot.md)
    shipped = sorted(p for p in (ROOT / "scenarios").rglob("*.yaml") if not p.name.startswith(".")
                     and config.load(p)[0].autopilot.type == "internal")
    todo = [(p, None) for p in shipped] + [(ROOT / "scenarios/paper" / f"{n}.yaml", m) for n, _, m in PAPER if m]
    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
        out = list(ex.map(_run, todo))
    return {(Path(path).relative_to(ROOT).as_posix(), model): (sc, s) for path, model, sc, s in out}


def _g(v, digits=3):
    """A figure to ``digits`` significant digits ('-' where there is none)."""
    if v is None:
        return "-"
    a = abs(v)
    if a >= 10 ** digits:
        return f"{v:,.0f}".replace(",", " ")
    return f"{v:.{max(0, digits - 1 - (int(f'{a:e}'.split('e')[1]) if a else 0))}f}"


def shipped_table(results):
    lines = ["| scenario | truth | IMU | filter | duration | pos RMS horiz | pos max 3D | outage drift | NEES | "
             "warnings |", "|" + " --- |" * 10]
    for (path, model), (sc, s) in sorted(results.items(), key=lambda kv: (kv[0][0], kv[0][1] or "")):
        if model:
            continue
        e = s["errors"]
        drift = ", ".join(_g(o["horiz_drift_max_m"]) for o in s["outages"])
        nees = _g((s.get("consistency") or {}).get("nees_mean"))
        lines.append(f"| `{path}` | {s['truth']} | {sc['imu']['grade']} | {s['filter_model']} | "
                     f"{s['duration_s']:.0f} s | {_g(e['pos_rms_m']['horiz'])} m | {_g(e['pos_max_m']['3d'])} m | "
                     f"{drift + ' m' if drift else '-'} | {nees} | {len(s['warnings'])} |")
    return "\n".join(lines)


def check_sample(results):
    from harness.check import compare, format_table, load_golden
    by_name = {s["scenario"]: s for (_, model), (_, s) in results.items() if not model}
    rows = []
    for name, fig in SAMPLE:
        golden = load_golden(ROOT / "tests/golden" / f"{name}.json")
        rows += [(name, *r) for r in compare(golden, by_name[name])[0] if r[0] == fig]
    n = sum(1 for _, m in results if not m)
    return "\n".join(["```", "$ harness check scenarios --jobs 2", *format_table(rows), "...",
                      f"check: all {n} scenarios hold", "```"])


def paper_table(results):
    lines = ["| scenario | IMU | compensation | filter | pos RMS 3D | pos max 3D | att RMS roll/pitch/yaw | "
             "60 s outage drift |", "|" + " --- |" * 8]
    for name, what, model in PAPER:
        sc, s = results[(f"scenarios/paper/{name}.yaml", model)]
        e = s["errors"]
        att = "/".join(_g(e["att_rms_deg"][k], 2) for k in ("roll", "pitch", "yaw"))
        drift = _g(s["outages"][0]["horiz_drift_max_m"]) + " m" if s["outages"] else "-"
        label = f"{name} ({what})" if model is None else f"{name}, {what}"
        lines.append(f"| {label} | {GRADE_NAMES.get(sc['imu']['grade'], sc['imu']['grade'])} | "
                     f"{sc['ins']['compensation']} | {s['filter_model']} | {_g(e['pos_rms_m']['3d'])} m | "
                     f"{_g(e['pos_max_m']['3d'])} m | {att} deg | {drift} |")
    return "\n".join(lines)


def _bounds(meta):
    lo = hi = None
    open_lo = open_hi = False
    meta = [x for m in meta for x in (getattr(m, "metadata", None) or [m])]     # a Field() inside Annotated
    for m in meta:
        for name, attr in (("ge", "ge"), ("gt", "gt"), ("le", "le"), ("lt", "lt")):
            v = getattr(m, attr, None)
            if v is None:
                continue
            if name in ("ge", "gt"):
                lo, open_lo = v, name == "gt"
            else:
                hi, open_hi = v, name == "lt"
    return lo, hi, open_lo, open_hi


def _range_text(ann):
    """'0 to 1e+05' for a bounded float, int or tuple of them (the first bounded member)."""
    from typing import get_args
    meta = getattr(ann, "__metadata__", ())
    lo, hi, ol, oh = _bounds(meta)
    if lo is None and hi is None:
        for a in get_args(ann):
            if a is type(None):
                continue
            t = _range_text(a)
            if t:
                return t
        return None
    a = f"{'above ' if ol else ''}{lo:g}" if lo is not None else ""
    b = f"{'below ' if oh else ''}{hi:g}" if hi is not None else ""
    return f"{a} to {b}" if a and b else (f"at least {a}" if a and not ol else a or f"up to {b}")


def ranges_table(results=None):
    """Every bounded number of the schema: its dotted key and range (schema.py's Field bounds)."""
    from pydantic import BaseModel

    from harness import config
    rows = []

    def walk(model, pre):
        for name, f in model.model_fields.items():
            key = f"{pre}{name}"
            ann = f.annotation
            sub = [a for a in config._candidates(ann) if isinstance(a, type) and issubclass(a, BaseModel)]
            if sub and key != "truth.manoeuvres":
                walk(sub[0], key + ".")
                continue
            if key == "truth.manoeuvres":
                for cls in (config.Hold, config.Turn, config.Altitude, config.STurns, config.RollDoublet):
                    kind = "/".join(cls.model_fields["type"].annotation.__args__)
                    walk(cls, f"truth.manoeuvres[{kind}].")
                continue
            text = _range_text(f.rebuild_annotation() if f.metadata else ann)
            if text and not key.startswith("filter.imu."):           # the belief's terms: as imu's
                rows.append((key, text))
    walk(config.Scenario, "")
    lines = ["| key | allowed (finite numbers only) |", "|---|---|"]
    lines += [f"| `{k}` | {t} |" for k, t in rows]
    return "\n".join(lines)


def aircraft_table(results=None):
    """The aircraft list from tests/aircraft.yaml, the table test_whole_flight holds them to."""
    import yaml
    d = yaml.safe_load((ROOT / "tests" / "aircraft.yaml").read_text())
    flies = sorted(((str(k), v) for k, v in d["flies"].items()), key=lambda x: x[0].lower())
    lines = ["| outcome | aircraft |", "| --- | --- |",
             "| flies: closure over 120 s, mm (the test holds each under 3x it) | "
             + ", ".join(f"{n} {1e3 * c:.3f}" for n, c in flies) + " |"]
    lines += [f"| exit 2: \"{words}\" | {', '.join(names)} |" for words, names in d["refused"].items()]
    return "\n".join(lines)


SECTIONS = {"shipped": shipped_table, "check-sample": check_sample, "paper": paper_table, "ranges": ranges_table,
            "aircraft": aircraft_table}


def render(text, results):
    """The README text with every generated section rewritten."""
    def sub(m):
        return m.group(1) + SECTIONS[m.group("name")](results) + "\n" + m.group(4)
    return MARK.sub(sub, text)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m harness.readme", description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only say whether the README is up to date (exit 1 if not)")
    ap.add_argument("--readme", action="append", help="a page (default: README.md and docs/*.md, which together "
                    "hold each section once); more than one are checked or rewritten from one set of runs")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    texts, seen = {}, []
    for path in map(Path, a.readme or pages()):
        texts[path] = text = path.read_text()
        names = [m.group("name") for m in MARK.finditer(text)]
        unknown = sorted(set(names) - set(SECTIONS))
        if unknown:
            print(f"{path}: unknown generated sections {unknown}; known: {sorted(SECTIONS)}", file=sys.stderr)
            return 2
        seen += names
    if not a.readme and sorted(seen) != sorted(SECTIONS):
        print(f"README.md and docs/: generated sections {sorted(seen)}, expected each of {sorted(SECTIONS)} once",
              file=sys.stderr)
        return 2
    results = runs(a.jobs)
    rc = 0
    for path, text in texts.items():
        new = render(text, results)
        if a.check:
            if new != text:
                print(f"{path}: the generated sections differ from what the code produces; run `make readme`")
                rc = 1
            else:
                print(f"{path}: up to date")
        elif new != text:
            path.write_text(new)
            print(f"{path}: rewritten")
        else:
            print(f"{path}: unchanged")
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
