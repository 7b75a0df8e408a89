"""Li & Landry's experiments (scenarios/paper/, shortened to 200 s): their orderings, the model
comparison, and the report built from run folders alone."""
import json

import numpy as np
import pytest

from conftest import ROOT, assert_one_line_error, harness

PAPER = ROOT / "scenarios" / "paper"


def _run(name, out, *sets):
    args = ["run", str(PAPER / f"{name}.yaml"), "--duration", "200", "--no-plots", "--quiet", "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    p = harness(*args)
    assert p.returncode == 0, p.stderr
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_the_papers_orderings_hold(tmp_path):
    s = {n: _run(n, tmp_path / n) for n in ("standalone-mems", "gnss-mems-uncompensated", "gnss-mems-compensated",
                                            "outage-mems", "outage-tactical")}
    rms = {n: v["errors"]["pos_rms_m"]["3d"] for n, v in s.items()}
    # stand-alone MEMS INS >> INS/GNSS uncompensated > INS/GNSS compensated (fig. 5, 10, 15)
    assert rms["standalone-mems"] > 1000 * rms["gnss-mems-uncompensated"], rms
    assert rms["gnss-mems-uncompensated"] > rms["gnss-mems-compensated"], rms
    # the 60 s blockage: at least 10x less drift with the tactical IMU (fig. 19 vs 20)
    d_mems = s["outage-mems"]["outages"][0]["horiz_drift_max_m"]
    d_tac = s["outage-tactical"]["outages"][0]["horiz_drift_max_m"]
    assert s["outage-mems"]["outages"][0]["start_s"] == 100 and s["outage-mems"]["outages"][0]["end_s"] == 160
    assert d_mems >= 10 * d_tac, (d_mems, d_tac)
    # after re-acquisition the error is back inside its 3-sigma envelope
    for n in ("outage-mems", "outage-tactical"):
        err = np.loadtxt(tmp_path / n / "errors.csv", delimiter=",", skiprows=1)
        nav = np.loadtxt(tmp_path / n / "nav.csv", delimiter=",", skiprows=1)
        after = err[:, 0] >= 170.0
        assert np.all(np.abs(err[after, 1:4]) <= 3 * nav[after, 10:13]), n


@pytest.mark.slow
def test_model_comparison_is_reported_and_simplified_is_as_accurate(tmp_path):
    runs = []
    for m in ("simplified9", "psi9", "psi15"):
        out = tmp_path / f"models-{m}"
        _run("models-mems", out, f"filter.model={m}")
        runs.append(out)
    rep = tmp_path / "report"
    p = harness("report", *map(str, runs), "--out", str(rep))
    assert p.returncode == 0, p.stderr
    md = (rep / "report.md").read_text()
    rows = {ln.split("|")[4].strip(): ln for ln in md.splitlines() if ln.startswith("| paper-models-mems")}
    assert set(rows) == {"simplified9", "psi9", "psi15"}
    s = {m: json.loads((tmp_path / f"models-{m}" / "summary.json").read_text()) for m in rows}
    for m, ln in rows.items():
        cells = [c.strip() for c in ln.split("|")]
        # accuracy and CPU time of each model are in its row
        assert cells[5] == f"{s[m]['errors']['pos_rms_m']['3d']:.2f}"
        assert cells[13] == f"{s[m]['filter_propagate_cpu_us']:.2f}"
    # the processing load of each model is in its row (timed, so compared in benchmarks/bench_filter.py,
    # not here: a test must not depend on the machine's load); and simplified9 is, as measured and
    # reported in the README, as accurate as psi9 within 5 %
    r9, rs = (s[m]["errors"]["pos_rms_m"]["3d"] for m in ("psi9", "simplified9"))
    assert rs == pytest.approx(r9, rel=0.05)
    # the HTML page embeds its images
    page = (rep / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(list((rep / "figures").glob("*.png"))) >= 7


def test_report_refuses_a_folder_that_is_not_a_run(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "notes.txt").write_text("hello")
    p = harness("report", str(tmp_path / "x"), "--out", str(tmp_path / "r"))
    assert_one_line_error(p, tmp_path / "x", "not a run folder", "summary.json")


@pytest.mark.slow
def test_paper_scenarios_are_the_interface_names():
    names = {p.stem for p in PAPER.glob("*.yaml")}
    assert {"standalone-mems", "gnss-mems-uncompensated", "gnss-mems-compensated", "outage-mems",
            "outage-tactical", "models-mems"} <= names
    for n in names:
        assert harness("validate", str(PAPER / f"{n}.yaml")).returncode == 0, n
