"""Navigation in the control loop (autopilot.flies_on: estimate) and the path errors of a route:
TSE = NSE + FTE per epoch, RNP containment, what an outage on the final does with each IMU, and
a navigator that fails while the aircraft flies on it."""
import csv
import json
import math

import numpy as np
import pytest

from harness.truth import path as P
from harness.specs import Manoeuvre
from conftest import ROOT, assert_one_line_error, harness as cli

RNP_03_M = 0.3 * 1852.0
OUTAGE_ON_FINAL = "gnss.outages=[{start_s: 425, end_s: 545}]"     # from the base leg to the rollout


def _path_csv(folder):
    with open(folder / "path.csv") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], np.array([[float(x) if x else np.nan for x in r] for r in rows[1:]])
    return {h: body[:, i] for i, h in enumerate(head)}


def _run(tmp_path, name, *sets, duration=None, plots=False):
    out = tmp_path / name
    args = ["run", "route", "--out", str(out), "--quiet", *sum((["--set", s] for s in sets), [])]
    args += ["--duration", str(duration)] if duration else []
    p = cli(*args + ([] if plots else ["--no-plots"]))
    assert p.returncode == 0, p.stderr
    return out, json.loads((out / "summary.json").read_text()), p


# ---------------------------------------------------------------- the path's geometry
def _legs():
    wp = ((0.0, 0.0, 300.0), (0.0, 0.001, 300.0), (0.001, 0.001, 400.0))   # east, then north (a left turn)
    m = Manoeuvre(kind="route", waypoints=wp, bank=math.radians(25), max_rate=4.0, rnp=RNP_03_M)
    return P.legs((m,), None, lambda _: 500.0)[0]


def test_a_fly_by_turn_is_an_arc_tangent_to_both_legs():
    first, second = _legs()
    assert second.arc is not None and first.arc is None
    xq, d, radius, sign, _, _ = second.arc
    assert radius == 500.0 and sign == -1.0 and d == pytest.approx(500.0, rel=1e-9)   # 90 deg: R tan 45
    # the left turn's centre is at (d, -R) in the second leg's frame; the arc runs from the first
    # leg's tangent point (0, -d) to the second's (d, 0): angles 180 to 90 deg about the centre
    phi = np.radians(np.linspace(95.0, 175.0, 9))
    cx, cy = xq + d, -radius
    x, y = cx + radius * np.cos(phi), cy + radius * np.sin(phi)
    assert second.on_arc(x, y).all()
    assert np.abs(second.arc_xtrack(x, y)[0]).max() < 1e-9
    # 10 m outside the arc, away from the centre of a left turn, is right of the path
    xo, yo = cx + (radius + 10.0) * np.cos(phi), cy + (radius + 10.0) * np.sin(phi)
    assert np.allclose(second.arc_xtrack(xo, yo)[0], 10.0)
    # the tangent course at the arc's end is the leg's own
    assert second.arc_xtrack(np.array([d]), np.array([0.0]))[1][0] == pytest.approx(second.course, abs=1e-9)
    # past the turn, the straight line again
    assert not second.on_arc(np.array([d + 1.0]), np.array([0.0]))[0]


def test_tse_is_nse_plus_fte_to_rounding_on_lines_and_arcs():
    legs = _legs()
    rng = np.random.default_rng(1)
    n = 2000
    lat_t = rng.uniform(-2e-4, 1.2e-3, n)
    lon_t = rng.uniform(-2e-4, 1.2e-3, n)
    h_t = rng.uniform(250, 450, n)
    lat_e, lon_e, h_e = lat_t + rng.normal(0, 2e-6, n), lon_t + rng.normal(0, 2e-6, n), h_t + rng.normal(0, 5, n)
    leg = rng.integers(0, 2, n)
    e = P.errors(leg, legs, lat_t, lon_t, h_t, lat_e, lon_e, h_e)
    assert np.abs(e[:, 0] - e[:, 1] - e[:, 2]).max() < 1e-9
    assert np.abs(e[:, 3] - e[:, 4] - e[:, 5]).max() < 1e-9
    assert np.all(e[:, 10] == RNP_03_M)
    same = P.errors(leg, legs, lat_t, lon_t, h_t, lat_t, lon_t, h_t)
    assert np.all(same[:, 1] == 0.0) and np.all(same[:, 4] == 0.0) and np.array_equal(same[:, 0], same[:, 2])


# ---------------------------------------------------------------- flown, on the truth and on the estimate
def test_flown_on_the_truth_the_path_error_is_flight_technical_alone(tmp_path):
    out, s, _ = _run(tmp_path, "truth", "autopilot.flies_on=truth", duration=250)
    p = _path_csv(out)
    assert p["leg"].size > 15000 and set(np.unique(p["leg"])) == {0, 1, 2}
    for axis in ("xtrack", "vert"):
        assert np.all(p[f"{axis}_nse_m"] == 0.0)
        assert np.array_equal(p[f"{axis}_tse_m"], p[f"{axis}_fte_m"])
    assert s["path"]["nse_xtrack_95_m"] == 0.0 and s["path"]["tse_xtrack_95_m"] == s["path"]["fte_xtrack_95_m"]
    assert "autopilot" not in s


@pytest.mark.slow
def test_flown_on_the_estimate_tse_is_nse_plus_fte_and_inside_rnp_03(tmp_path):
    """The shipped route (tactical IMU, 1 Hz GNSS) flown on the estimate: per epoch TSE = NSE +
    FTE to the CSV's rounding; its 95 % cross-track TSE is 3.9 m here (README), inside RNP 0.3."""
    out, s, _ = _run(tmp_path, "est", plots=True)
    p = _path_csv(out)
    for axis in ("xtrack", "vert"):
        assert np.abs(p[f"{axis}_tse_m"] - p[f"{axis}_nse_m"] - p[f"{axis}_fte_m"]).max() < 2e-4
        assert np.abs(p[f"{axis}_nse_m"]).max() > 0.1              # the estimate, not the truth, is flown
    assert set(np.unique(p["leg"])) == {0, 1, 2, 3, 4}
    path = s["path"]
    assert path["tse_xtrack_95_m"] < 8.0 < RNP_03_M                 # README: 3.9 m
    assert path["nse_xtrack_95_m"] < 1.0 and path["within_1x_rnp"] == 1.0 and path["within_2x_rnp"] == 1.0
    assert s["autopilot"] == {"flies_on": "estimate", "on_truth_until_s": 0.0}
    assert (out / "plots" / "path.png").stat().st_size > 20000
    assert s["manoeuvres"][-1]["type"] == "land" and not s["warnings"]


@pytest.mark.slow
@pytest.mark.parametrize("grade, leaves", [("commercial_mems", True), ("tactical", False)])
def test_an_outage_on_the_final_takes_mems_out_of_containment_and_not_tactical(tmp_path, grade, leaves):
    """120 s without GNSS from the base leg to the rollout: a commercial MEMS IMU's estimate
    drifts over 2 x RNP 0.3 and the aircraft follows it (README: 1.3 km); a tactical one's stays
    within metres (8.5 m)."""
    out, s, p = _run(tmp_path, grade, f"imu.grade={grade}", OUTAGE_ON_FINAL)
    path = s["path"]
    final = path["legs"][-1]
    if leaves:
        assert final["max"]["tse_xtrack_m"] > 2 * RNP_03_M and path["within_2x_rnp"] < 0.99
        assert final["max"]["nse_xtrack_m"] > 2 * RNP_03_M                  # the navigation took it there
        assert any("left 2 x RNP" in w for w in s["warnings"]) and "left 2 x RNP" in p.stderr
    else:
        assert final["max"]["tse_xtrack_m"] < 25.0 and path["within_2x_rnp"] == 1.0
        assert not any("RNP" in w for w in s["warnings"])


# ---------------------------------------------------------------- a navigator that fails in the loop
NAV = '''import sys
import numpy as np
sys.path.insert(0, {examples!r})
from loosely_coupled import LooselyCoupled

class Lost(LooselyCoupled):
    def step(self, chunk):
        nav, cov, nis = super().step(chunk)
        if chunk.t[-1] > 20.0:
            nav[:] = np.nan
        return nav, cov, nis

class Boom(LooselyCoupled):
    def step(self, chunk):
        if chunk.t[-1] > 20.0:
            raise ValueError("out of memory, say")
        return super().step(chunk)

class Drift(LooselyCoupled):
    def step(self, chunk):
        nav, cov, nis = super().step(chunk)
        nav[:, 1] += np.maximum(chunk.t - 20.0, 0.0) * 1e-3
        return nav, cov, nis
'''


@pytest.mark.parametrize("scenario, sets", [("route", ()), ("aiding", (("filter.coupling", "tight"),
                                                                         ("gnss.mode", "pseudorange")))])
def test_the_lockstep_fast_path_gives_the_bytes_of_the_plain_one(tmp_path, monkeypatch, scenario, sets):
    # GIVEN a flight on the estimate three ways: the feed's periods (one kernel a period, written
    # into buffers) with the estimates in buffers; the feed's plain chunks joined by copying; and
    # the navigator making its own arrays too
    from harness import api
    from harness.feeds.simulated import SimulatedFeed
    from harness.filter.navigator import EkfNavigator
    ov = {"autopilot.flies_on": "estimate", **dict(sets)}
    api.run(scenario, ov, duration_s=40, out=tmp_path / "fast", plots=False)
    monkeypatch.delattr(SimulatedFeed, "periods")
    api.run(scenario, ov, duration_s=40, out=tmp_path / "plain", plots=False)
    step = EkfNavigator.step
    monkeypatch.setattr(EkfNavigator, "step", lambda self, chunk, out=None: step(self, chunk))
    api.run(scenario, ov, duration_s=40, out=tmp_path / "own", plots=False)
    # THEN every file the same, byte for byte
    files = sorted(p.name for p in (tmp_path / "fast").glob("*.csv"))
    assert "nav.csv" in files and "truth.csv" in files and "imu.csv" in files
    for name in files:
        for other in ("plain", "own"):
            assert (tmp_path / "fast" / name).read_bytes() == (tmp_path / other / name).read_bytes(), (name, other)


@pytest.mark.parametrize("cls, words", [("Lost", "not finite"), ("Boom", "raised ValueError: out of memory"),
                                        ("Drift", "diverged at t = 31")])
def test_a_navigator_that_fails_while_flown_on_ends_the_run_and_keeps_the_flight(tmp_path, cls, words):
    (tmp_path / "nav.py").write_text(NAV.format(examples=str(ROOT / "examples")))
    f = tmp_path / "s.yaml"
    f.write_text("duration_s: 60\ntruth:\n  manoeuvres: [{type: hold, duration_s: 20}, {type: turn, heading_deg: 0}, "
                 "{type: hold, duration_s: 100}]\nautopilot: {flies_on: estimate}\n"
                 f"filter: {{model: plugin, plugin: 'nav.py:{cls}'}}\nimu: {{rate_hz: 50}}\n")
    out = tmp_path / "o"
    p = cli("run", str(f), "--out", str(out), "--quiet", "--no-plots")
    assert p.returncode == 1 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert words in p.stderr and "flying on the estimate" in p.stderr and str(out) in p.stderr
    s = json.loads((out / "summary.json").read_text())
    t_end = s["ended"]["t_s"]
    assert 20.0 <= t_end < 32.0 and words in s["ended"]["reason"]
    last = (out / "nav.csv").read_text().strip().splitlines()[-1]
    assert float(last.split(",")[0]) <= t_end and s["duration_s"] <= t_end


def test_flying_on_the_estimate_is_refused_where_the_autopilot_does_not_fly(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("truth: {source: static}\nautopilot: {flies_on: estimate}\n")
    assert_one_line_error(cli("validate", str(f)), f, "autopilot.flies_on", "static truth is not flown")
    f.write_text("autopilot: {flies_on: estimate}\n")
    assert_one_line_error(cli("validate", str(f)), f, "autopilot.flies_on", "give some")
    f.write_text("truth:\n  manoeuvres: [{type: hold, duration_s: 10}]\n  autopilot_hz: 40\nautopilot: {flies_on: estimate}\n")
    assert_one_line_error(cli("run", str(f), "--out", str(tmp_path / "o"), "--quiet"), f, "autopilot.flies_on",
                          "whole number of IMU intervals")


DOWNWIND = """name: route-downwind
duration_s: 340
truth:
  rate_hz: 100
  initial: {lat_deg: 45.526992, lon_deg: -73.548777, alt_m: 300, heading_deg: 270, speed_kts: 85}
  manoeuvres:
    - type: route
      rnp_nm: 0.3
      waypoints:
        - {lat_deg: 45.526992, lon_deg: -73.548777, alt_m: 300}
        - {lat_deg: 45.526992, lon_deg: -73.651223, alt_m: 300}
        - {lat_deg: 45.500000, lon_deg: -73.651223, alt_m: 230}
    - {type: approach, glide_deg: 3, touchdown_m: 300, rnp_nm: 0.3, lat_deg: 45.5, lon_deg: -73.6, height_m: 0,
       heading_deg: 90}
    - {type: land, brake: 0.6}
autopilot: {flies_on: estimate}
imu: {grade: commercial_mems, rate_hz: 50}
gnss: {outages: [{start_s: 200, end_s: 340}]}
"""


@pytest.mark.slow
def test_a_campaign_of_50_seeds_reports_tse_and_containment_with_its_interval(tmp_path):
    """50 seeds of the route's downwind, base and final (flown from the downwind, at 50 Hz, for
    the suite's time), commercial MEMS without GNSS from the base leg to the end (its fixes back on
    the final would make the flight technical error, not the navigation, take the aircraft off):
    each seed flies its own flight (no shared truth); montecarlo.json's path block gives the 95 %
    TSE over runs and the fraction of runs contained within 2 x RNP with its Clopper-Pearson
    interval. (The whole route, 50 seeds: 45 contained, 0.78-0.97; README.)"""
    f = tmp_path / "downwind.yaml"
    f.write_text(DOWNWIND)
    out = tmp_path / "mc"
    p = cli("montecarlo", str(f), "--runs", "50", "--out", str(out), "--no-plots", "--quiet", timeout=1800)
    assert p.returncode == 0, p.stderr
    r = json.loads((out / "montecarlo.json").read_text())
    path = r["path"]
    assert path["runs"] == 50 == path["runs_with_rnp"] and not r["failed"]
    lo, hi = path["contained_interval_95"]
    k = path["runs_contained"]
    assert lo <= k / 50 <= hi and 0 < hi - lo < 0.35
    assert path["tse_xtrack_95_m"]["p95"] > path["tse_xtrack_95_m"]["mean"] > 50.0
    # the navigation, not the flying, takes it out (on average: two seeds of 50 never land and
    # wander on the final, their FTE near 1 km, docs/limits.md)
    assert path["fte_xtrack_95_m"]["mean"] < 0.1 * path["tse_xtrack_95_m"]["mean"]
    flights = {json.loads(np.load(g)["summary"].item())["path"]["max"]["tse_xtrack_m"] for g in (out / "runs").glob("*.npz")}
    assert len(flights) == 50                                       # each seed flew its own flight
