"""Truth through a whole flight: ground contact, takeoff and landing, wind and turbulence, script
discontinuities and every bundled aircraft (issue 14)."""
import json
import math
import re

import numpy as np
import pytest

from harness import api, build, config
from harness.layout import Truth
from harness.truth import aircraft as aircraft_db
from harness.truth import jsbsim as truth_jsbsim
from harness.truth.ground import Runway
from conftest import ROOT, assert_one_line_error, harness

FREE_IDEAL = ["--set", "imu.grade=ideal", "--set", "filter.model=none", "--set", "filter.zupt=false",
              "--set", "gnss.enabled=false"]


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def _truth(out):
    return np.genfromtxt(out / "truth.csv", delimiter=",", names=True)


# ---------------------------------------------------------------- ground phases, a whole circuit
def test_the_circuit_from_brake_release_to_a_stop_closes_under_3_mm(tmp_path):
    # GIVEN the shipped circuit: taxi, takeoff, a traffic circuit, approach, landing, rollout, taxi
    out = tmp_path / "circuit"
    # WHEN the user runs it with an ideal IMU and a free INS
    p = harness("run", str(ROOT / "scenarios" / "circuit.yaml"), *FREE_IDEAL, "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s, tr = _summary(out), _truth(out)
    # THEN it was a whole flight: at rest on its wheels, up to the circuit height, down, stopped
    gs = np.hypot(tr["vn_mps"], tr["ve_mps"])
    height = tr["alt_m"] - tr["alt_m"][0]
    assert gs[0] < 0.01 and gs[-1] < 0.01 and np.abs(height[-1]) < 0.5
    assert height.max() > 280.0 and gs.max() > 35.0
    assert s["warnings"] == [], s["warnings"]
    # AND the INS stays on JSBSim's path through the gear's contact with the runway, both ends
    # (measured 1.45 mm, the README's 1.5 mm; the bound twice it)
    assert s["errors"]["pos_max_m"]["3d"] < 3e-3, s["errors"]


def test_the_circuit_rolls_on_the_centreline_rotates_at_vr_and_lands_at_the_aim_point():
    sc, p = config.load(ROOT / "scenarios" / "circuit.yaml")
    tr = build.truth_source(sc, p)
    rows = [tr.initial_row()]
    while True:
        r, ended = tr.advance(2000)
        rows.append(r)
        if ended or r[-1, Truth.T] >= sc.duration_s:
            break
    rows = np.vstack(rows)
    rw = Runway(sc.truth.initial.lat_deg * math.pi / 180, sc.truth.initial.lon_deg * math.pi / 180,
                sc.truth.initial.alt_m, sc.truth.initial.heading_deg * math.pi / 180)
    x, y = np.array([rw.frame(la, lo) for la, lo in zip(rows[:, Truth.LAT], rows[:, Truth.LON])]).T
    height = rows[:, Truth.H] - sc.truth.initial.alt_m
    on_wheels = height < 1.5
    leave = np.argmax(~on_wheels)                                  # the wheels leave the runway
    back = leave + np.argmax(on_wheels[leave:] & (x[leave:] > 0) & (np.arange(len(x) - leave) > 100 * 200))
    # the takeoff roll and the rollout stay within 10 m of the centreline
    assert np.abs(y[:leave]).max() < 10.0 and np.abs(y[back:back + 20 * 200]).max() < 10.0
    # lift-off a little above the c172x's rotation speed (55 kts), touchdown near the aim point (300 m)
    gs_leave = math.hypot(rows[leave, Truth.VN], rows[leave, Truth.VE])
    assert 55 * 0.5144 < gs_leave < 70 * 0.5144
    assert 100.0 < x[back] < 700.0, x[back]


def test_ground_manoeuvres_are_refused_where_the_aircraft_is_not(tmp_path):
    cases = [
        ("truth.manoeuvres=[{type: takeoff}]", "truth.manoeuvres.0", "in the air here"),
        ("truth.initial.runway_heading_deg=90", "truth.initial.runway_heading_deg", "on_ground"),
        ("truth.manoeuvres=[{type: hold, duration_s: 10}, {type: land}]", "truth.manoeuvres.1",
         "after an approach"),
        ("truth.manoeuvres=[{type: approach}]", "truth.manoeuvres.0", "which runway"),
    ]
    for setting, key, says in cases:
        p = harness("run", "--set", setting, "--quiet", "--out", str(tmp_path / "o"))
        assert_one_line_error(p, f"--set {setting.split('=')[0]}", key, says)     # the user's --set, not the default
    p = harness("run", str(ROOT / "scenarios" / "circuit.yaml"), "--set", "truth.initial.speed_kts=60",
                "--quiet", "--out", str(tmp_path / "o"))
    assert_one_line_error(p, "circuit.yaml", "truth.initial.speed_kts", "at rest")
    p = harness("run", str(ROOT / "scenarios" / "circuit.yaml"), "--set",
                "truth.manoeuvres=[{type: turn, heading_deg: 10}]", "--quiet", "--out", str(tmp_path / "o"))
    assert_one_line_error(p, "circuit.yaml", "truth.manoeuvres.0", "on the ground here")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("script", ["c3105.xml", "B737_Runway.xml", "ov10_runway.xml"])
def test_free_ins_closes_under_5_cm_on_bundled_scripts_that_start_on_the_ground(tmp_path, script):
    # GIVEN a bundled script that starts on the runway (c3105 drops onto it and takes off: 34 g and
    # 2 rad/s of pitch rate in the touchdown step; the 737 and the OV-10 roll and take off)
    out = tmp_path / "o"
    p = harness("run", "--set", f"truth.script={script}", "--set", "truth.manoeuvres=[]", "--set", "imu.rate_hz=120",
                *FREE_IDEAL, "--duration", "300", "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = _summary(out)
    assert s["errors"]["pos_max_m"]["3d"] < 0.05, s["errors"]


def test_a_script_holding_its_rocket_down_with_other_integrators_closes(tmp_path):
    # J2460 holds the vehicle down (its force totals then are not what moves it) and selects
    # trapezoidal and Adams-Bashforth integrators: 907 km of error before, now under 1 mm
    out = tmp_path / "o"
    p = harness("run", "--set", "truth.script=J2460.xml", "--set", "truth.manoeuvres=[]", "--set", "imu.rate_hz=120",
                *FREE_IDEAL, "--duration", "300", "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert _summary(out)["errors"]["pos_max_m"]["3d"] < 0.01


# ---------------------------------------------------------------- discontinuities
def test_a_script_that_retrims_in_flight_ends_the_truth_there_with_a_warning_naming_the_time(tmp_path):
    # GIVEN c172_elevator_doublet.xml, which re-trims at 20 s of script time (JSBSim then resets
    # the aircraft to its initial conditions: a jump of kilometres)
    out = tmp_path / "o"
    p = harness("run", "--set", "truth.script=c172_elevator_doublet.xml", "--set", "truth.manoeuvres=[]",
                "--set", "imu.rate_hz=120", "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = _summary(out)
    # THEN the truth ends at the jump, the warning names the time and the script's event, and the
    # jump is not navigation error
    (w,) = [w for w in s["warnings"] if w.startswith("truth ends")]
    assert "t = 19.00 s" in w and "script time 20.01 s" in w and "'Re-Trim at 20 seconds'" in w, w
    assert "harness: warning: truth ends at t = 19.00 s" in p.stderr
    assert _truth(out)["t_s"][-1] == pytest.approx(19.0, abs=0.01)
    assert s["errors"]["pos_max_m"]["3d"] < 20.0


def test_a_mass_change_that_moves_the_cg_is_named_as_the_cause(tmp_path):
    out = tmp_path / "o"
    p = harness("run", "--set", "truth.script=c172_runway_at_rest_cg_shift.xml", "--set", "truth.manoeuvres=[]",
                "--set", "imu.rate_hz=120", *FREE_IDEAL, "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    (w,) = _summary(out)["warnings"]
    assert re.search(r"truth ends at t = 1\.5\d s .*centre of gravity moved 0\.066\d* m", w), w


def test_a_jump_in_a_scripts_first_steps_is_its_setup_and_the_truth_starts_after_it(tmp_path):
    # x151 sets a velocity (6 mm/s off the equations of motion) in its first step
    out = tmp_path / "o"
    p = harness("run", "--set", "truth.script=x151.xml", "--set", "truth.manoeuvres=[]", "--set", "imu.rate_hz=120",
                *FREE_IDEAL, "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = _summary(out)
    assert s["warnings"] == [] and s["errors"]["pos_max_m"]["3d"] < 0.01


def test_the_continuity_check_sees_a_position_set_from_outside():
    from harness.truth.multistep import Continuity
    dt, n = 0.01, 50
    t = np.arange(n) * dt
    a = np.tile([0.0, 0.0, -32.0], (n, 1))                        # ft/s^2, constant
    v = np.column_stack([np.full(n, 100.0), np.zeros(n), -32.0 * t])
    r = np.column_stack([100.0 * t, np.zeros(n), -16.0 * t * t])
    # exact for JSBSim's rules with a constant acceleration: AB2 on v, AB3 on r (v linear)
    c = Continuity()
    assert c.check(r, v, a, dt, np.full(n, 4), np.full(n, 3)) is None
    r2 = r.copy()
    r2[30:, 0] += 1.0                                             # 0.3 m set from outside
    row, dr, dv = Continuity().check(r2, v, a, dt, np.full(n, 4), np.full(n, 3))
    assert row == 30 and dr == pytest.approx(0.3048, rel=1e-6) and dv < 1e-9


# ---------------------------------------------------------------- wind and turbulence
def test_steady_wind_separates_airspeed_from_ground_speed_and_the_imu_still_closes():
    sc, p = config.load(ROOT / "scenarios" / "default.yaml",
                        [("truth.environment.wind", {"from_deg": 270.0, "speed_mps": 12.0})])
    tr = build.truth_source(sc, p)
    tr.initial_row()
    tr.advance(60 * 200)
    f = tr.fdm
    from harness.ins.mechanization import dcm_from_euler
    C = np.array(dcm_from_euler(f["attitude/phi-rad"], f["attitude/theta-rad"], f["attitude/psi-rad"]))
    air = C @ (np.array([f["velocities/u-aero-fps"], f["velocities/v-aero-fps"], f["velocities/w-aero-fps"]]) * 0.3048)
    ground = np.array([f["velocities/v-north-fps"], f["velocities/v-east-fps"], f["velocities/v-down-fps"]]) * 0.3048
    # from the west: the air moves east at 12 m/s
    np.testing.assert_allclose(ground - air, [0.0, 12.0, 0.0], atol=1e-6)


@pytest.mark.slow
def test_ten_minutes_of_moderate_turbulence_with_wind_shear_and_a_gust_close_under_7_mm(tmp_path):
    scen = tmp_path / "rough.yaml"
    scen.write_text(f"extends: {ROOT / 'scenarios' / 'default.yaml'}\nname: rough\ntruth:\n  environment:\n"
                    "    wind: {from_deg: 250, speed_mps: 8, shear_mps_per_km: 5}\n"
                    "    gusts: [{start_s: 30, duration_s: 6, speed_mps: 5, from_deg: 0, up_mps: 2}]\n"
                    "    turbulence: {model: milspec, severity: moderate}\n")
    out = tmp_path / "o"
    p = harness("run", str(scen), *FREE_IDEAL, "--no-plots", "--quiet", "--out", str(out))
    assert p.returncode == 0, p.stderr
    s = _summary(out)
    assert s["errors"]["pos_max_m"]["3d"] < 7e-3, s["errors"]      # measured 3.47 mm (README: 3 mm); twice it
    tr = _truth(out)
    # turbulence shakes the aircraft: roll rates well beyond the calm flight's
    roll = np.radians(tr["roll_deg"])
    assert np.abs(np.diff(roll) / np.diff(tr["t_s"])).max() > 0.3
    # the same scenario and seed: the same turbulence (its first minute, byte for byte)
    p2 = harness("run", str(scen), *FREE_IDEAL, "--duration", "60", "--no-plots", "--quiet", "--out", str(tmp_path / "o2"))
    assert p2.returncode == 0, p2.stderr
    short = (tmp_path / "o2" / "truth.csv").read_bytes()
    assert (out / "truth.csv").read_bytes()[:len(short)] == short


def test_environment_keys_are_refused_where_no_air_flows(tmp_path):
    for setting in ("truth.source=static", "truth.source=trajectory"):
        p = harness("run", "--set", setting, "--set", "truth.manoeuvres=[]", "--set",
                    "truth.environment.wind={from_deg: 10, speed_mps: 5}", "--quiet", "--out", str(tmp_path / "o"))
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert "truth.environment.wind" in p.stderr and ("JSBSim flight" in p.stderr or "truth.file" in p.stderr)


# ---------------------------------------------------------------- aircraft
def _with_engines():
    root = truth_jsbsim.root_dir() / "aircraft"
    return [n for n in aircraft_db.bundled_aircraft(truth_jsbsim.root_dir())
            if "<engine " in (root / n / f"{n}.xml").read_text(errors="replace")]


def aircraft_table():
    """tests/aircraft.yaml: the aircraft that fly (with their closure, m) and those refused (by the
    words of the refusal); the README's aircraft list is generated from it."""
    import yaml
    d = yaml.safe_load((ROOT / "tests" / "aircraft.yaml").read_text())
    refused = {n: words for words, names in d["refused"].items() for n in names}
    return {str(k): v for k, v in d["flies"].items()}, refused


FLIES, REFUSED = aircraft_table()
CLOSURE_FACTOR = 3.0         # each aircraft's closure within 3x its own figure (the same JSBSim, the same steps)


def _ideal_flight(name):
    """The default flight's first 120 s on ``name`` with an ideal IMU and a free INS: (scenario, path)."""
    return config.load(ROOT / "scenarios" / "default.yaml", [("truth.aircraft", name), ("imu.grade", "ideal"),
                                                               ("filter.model", "none"), ("gnss.enabled", False)],
                       duration_s=120)


def test_the_aircraft_table_holds_every_bundled_aircraft_with_engines_once():
    names = set(_with_engines())
    assert names == set(FLIES) | set(REFUSED), (names ^ (set(FLIES) | set(REFUSED)))
    assert not set(FLIES) & set(REFUSED)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(FLIES))
def test_an_aircraft_that_flies_closes_within_3x_its_figure(name):
    # in process, as the command runs it; an aircraft that stops flying (a refusal here) fails
    r = api.run_scenario(*_ideal_flight(name))
    assert r.t[-1] == pytest.approx(120.0)
    closure = np.linalg.norm(r.err[:, 0:3], axis=1).max()
    assert closure < CLOSURE_FACTOR * FLIES[name], (name, closure, FLIES[name])


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(REFUSED))
def test_an_aircraft_that_cannot_fly_is_refused_in_one_line_for_its_reason(name):
    # a UserError is the command's exit 2 and its one line (the next test runs the command itself);
    # one that starts flying fails here: move it to the table's flies
    from harness.errors import UserError
    with pytest.raises(UserError) as e:
        api.run_scenario(*_ideal_flight(name))
    msg = str(e.value)
    assert len(msg.splitlines()) == 1 and REFUSED[name] in msg and name in msg, msg


@pytest.mark.slow
@pytest.mark.parametrize("name, code, says", [("c310", 0, ""), ("f104", 2, "FlightGear"), ("Concorde", 2, "hit the ground")])
def test_the_command_flies_an_aircraft_or_exits_2_in_one_line_naming_what_to_try(tmp_path, name, code, says):
    out = tmp_path / "o"
    p = harness("run", "--set", f"truth.aircraft={name}", *FREE_IDEAL, "--duration", "120", "--no-plots", "--quiet",
                "--out", str(out))
    assert p.returncode == code, p.stderr
    if code == 0:
        assert _summary(out)["errors"]["pos_max_m"]["3d"] < 0.5
    else:
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
        assert says in p.stderr and ("tune" in p.stderr or "fly another" in p.stderr) and not out.exists()


TRACK_PLAN = [{"type": "hold", "duration_s": 60}, {"type": "turn", "heading_deg": 180, "bank_deg": 30, "direction": "right"},
              {"type": "hold", "duration_s": 60}, {"type": "s_turns", "bank_deg": 20, "half_period_s": 20, "count": 2},
              {"type": "hold", "duration_s": 60}]


def tracking(aircraft):
    """Largest bank error (deg) in the steady parts of a 30 deg turn and 20 deg S-turns, and
    largest heading error (deg) in holds once settled (15 s)."""
    sc, p = config.load(ROOT / "scenarios" / "default.yaml", [("truth.aircraft", aircraft),
                                                               ("truth.manoeuvres", TRACK_PLAN)])
    tr = build.truth_source(sc, p)
    tr.initial_row()
    g = tr.guidance
    log = []
    while g.i < len(g.plan):
        r = tr.advance(tr.ap_every)[0][-1]
        log.append((r[Truth.T], g.i, abs(math.degrees(r[Truth.ROLL])), r[Truth.YAW], g.heading_hold, g.t_start))
    log = np.array(log)
    bank, heading = [], []
    for i, m in enumerate(TRACK_PLAN):
        seg = log[log[:, 1] == i]
        el = seg[:, 0] - seg[0, 0]
        if m["type"] == "hold":
            e = np.degrees(np.abs((seg[el > 15, 3] - seg[el > 15, 4] + np.pi) % (2 * np.pi) - np.pi))
            heading.append(e.max())
        elif m["type"] == "turn":
            to_go = np.degrees(np.abs((math.radians(m["heading_deg"]) - seg[:, 3] + np.pi) % (2 * np.pi) - np.pi))
            steady = (el > 8) & (to_go > m["bank_deg"] / 2 + 5)      # rolled in, not yet rolling out
            bank.append(np.abs(seg[steady, 2] - m["bank_deg"]).max())
        else:
            steady = el % m["half_period_s"] > 8
            bank.append(np.abs(seg[steady, 2] - m["bank_deg"]).max())
    return max(bank), max(heading)


@pytest.mark.slow
@pytest.mark.parametrize("aircraft", ["c172x", "c182", "737", "f16"])
def test_the_autopilot_holds_bank_within_2_deg_and_heading_within_1_deg(aircraft):
    bank, heading = tracking(aircraft)
    assert bank < 2.0 and heading < 1.0, (bank, heading)


def test_an_aircraft_named_like_a_number_works_with_set(tmp_path):
    out = tmp_path / "o"
    p = harness("run", "--set", "truth.aircraft=737", *FREE_IDEAL, "--duration", "20", "--no-plots", "--quiet",
                "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "737, trimmed at 250 kts" in _summary(out)["truth"]


def test_wind_shear_and_gusts_follow_their_profiles_in_jsbsims_atmosphere():
    from harness.truth.environment import gust_factor
    # GIVEN 5 m/s from the west at the start's height, growing by 10 m/s per km, and a climb of 200 m
    sc, p = config.load(ROOT / "scenarios" / "default.yaml",
                        [("truth.environment.wind", {"from_deg": 270.0, "speed_mps": 5.0, "shear_mps_per_km": 10.0}),
                         ("truth.environment.gusts", [{"start_s": 10.0, "duration_s": 4.0, "speed_mps": 3.0,
                                                       "from_deg": 0.0}]),
                         ("truth.manoeuvres", [{"type": "climb", "alt_m": 1200, "rate_mps": 5}])])
    tr = build.truth_source(sc, p)
    h0 = tr.initial_row()[0, Truth.H]
    rows, _ = tr.advance(12 * 200)                # to t = 12 s: the gust at its peak
    f = tr.fdm
    assert f["atmosphere/gust-north-fps"] * 0.3048 == pytest.approx(-3.0 * gust_factor(12.0, 10.0, 4.0), abs=0.05)
    rows, _ = tr.advance(48 * 200)                # t = 60 s, climbing
    h = rows[-1, Truth.H]
    assert h - h0 > 150.0
    # THEN JSBSim's wind at the aircraft is the profile's (written at the autopilot's 50 Hz)
    assert f["atmosphere/wind-east-fps"] * 0.3048 == pytest.approx(5.0 + 10.0 * (h - h0) / 1000.0, abs=0.01)
    assert f["atmosphere/gust-north-fps"] == 0.0
    assert gust_factor(9.9, 10.0, 4.0) == 0.0 and gust_factor(14.1, 10.0, 4.0) == 0.0


def test_environment_keys_that_cannot_act_are_refused(tmp_path):
    for setting, key in (("truth.environment.turbulence.severity=severe", "truth.environment.turbulence.severity"),
                         ("truth.environment.wind.ref_height_m=500", "truth.environment.wind.ref_height_m")):
        p = harness("run", "--set", setting, "--quiet", "--out", str(tmp_path / "o"))
        assert_one_line_error(p, f"--set {setting.split('=')[0]}", key, "only used with")
