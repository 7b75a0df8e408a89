"""The cross-key checks pydantic cannot express field by field, which keys apply to which
source (a key set where it cannot act is refused, naming why: nothing is silently ignored), and
the defaults that depend on the source (``resolve``: ``filter.init``, ``imu.sampling``, ...),
written to scenario.resolved.yaml as run.
"""
from __future__ import annotations

import math

from harness.errors import ScenarioError
from harness.specs import divisors
from harness.urls import check_url
from harness.schema import (ALIGN_ATT_SIGMA_DEG, ATT_SIGMA_DEG, EKF_ONLY_KEYS, LOG_FORMATS, NO_BIAS_STATE_MODELS,
                            PV_RECEIVER_KEYS)


def whole_ratio(a, b):
    """Whether rate a is a whole multiple (1, 2, ...) of rate b; False where a / b is not finite
    (a rate of 1e-313 Hz: the fuzzer's, which made round() raise)."""
    r = a / b
    return math.isfinite(r) and r >= 1.0 - 1e-9 and abs(r - round(r)) <= 1e-9 * max(1.0, r)


def changed(model, *names):
    """The first of ``names`` whose value on ``model`` is not the schema's default, or None: a
    default does nothing where a key cannot act, anything else is a request that would be
    ignored there (and is refused)."""
    for n in names:
        if getattr(model, n) != type(model).model_fields[n].get_default(call_default_factory=True):
            return n
    return None


SOURCE_RATE_WHY = {"script": "the script's own time step applies",
                   "trajectory": "the trajectory file's own rate applies",
                   "recorded": "a recorded log has no truth rate (imu.rate_hz sets the log's nominal rate)"}


GROUND_KINDS = ("takeoff", "taxi")
CLEARANCE_M = 10.0      # an in-air start or a climb/descend target at least this far above JSBSim's ground


def _check_phases(tr, refuse):
    """The flight plan in order: ground manoeuvres on the ground, air ones in the air, a landing
    after an approach, an approach to a runway that is known; an in-air start and every altitude
    target above JSBSim's ground (its terrain: the runway's height for a start on the ground,
    else sea level, 0 m), so that a plan into the ground is refused here, in a second, not found
    after minutes of flight (and JSBSim's trim is never asked to trim under the ground, which can
    crash it)."""
    on_ground = tr.initial.on_ground
    ground = tr.initial.alt_m if on_ground else 0.0
    if not on_ground and tr.initial.alt_m < ground + CLEARANCE_M:
        refuse("truth.initial.alt_m", f"{tr.initial.alt_m:g} m: a start in the air needs at least {CLEARANCE_M:g} m "
               f"above JSBSim's ground ({ground:g} m, sea level, for a start in the air); to start on a runway at that "
               "height use truth.initial.on_ground: true")
    for i, m in enumerate(tr.manoeuvres):
        key = f"truth.manoeuvres.{i}"
        if m.type in ("climb", "descend") and m.alt_m < ground + CLEARANCE_M:
            refuse(f"{key}.alt_m", f"{m.type} to {m.alt_m:g} m flies into the ground: JSBSim's ground is at "
                   f"{ground:g} m here ({'the runway' if tr.initial.on_ground else 'sea level'}); give at least "
                   f"{ground + CLEARANCE_M:g} m")
        if m.type in GROUND_KINDS and not on_ground:
            refuse(key, f"{m.type}: the aircraft is in the air here (start with truth.initial.on_ground: true, or land "
                   "first)")
        if m.type not in GROUND_KINDS and on_ground:
            refuse(key, f"{m.type}: the aircraft is on the ground here (take off first)")
        if m.type == "approach":
            given = [m.lat_deg, m.lon_deg, m.height_m, m.heading_deg]
            if any(v is not None for v in given) and None in given:
                refuse(key, "approach: give all of lat_deg, lon_deg, height_m, heading_deg for its runway, or none")
            if None in given and not tr.initial.on_ground:
                refuse(key, "approach: which runway? start on it (truth.initial.on_ground: true) or give lat_deg, "
                       "lon_deg, height_m, heading_deg")
        if m.type == "land" and (i == 0 or tr.manoeuvres[i - 1].type != "approach"):
            refuse(key, "land: comes right after an approach (which brings the aircraft to the flare)")
        if m.type == "takeoff":
            on_ground = False
        if m.type == "land":
            on_ground = True


def _check_windows(sc, kind, refuse):
    """grading.windows: absolute (start_s < end_s) or relative to a manoeuvre the autopilot flies
    (a JSBSim flight without a script: its index in truth.manoeuvres); names unique."""
    seen = set()
    for i, w in enumerate(sc.grading.windows):
        key = f"grading.windows.{i}"
        if w.name in seen:
            refuse(f"{key}.name", f"{w.name!r} is used by an earlier window; give each its own name")
        seen.add(w.name)
        if w.manoeuvre is None:
            if w.start_s is None or w.end_s is None or w.from_s is not None or w.to_s is not None:
                refuse(key, "give start_s and end_s (run time), or manoeuvre with from_s and optionally to_s")
            if w.end_s <= w.start_s:
                refuse(f"{key}.end_s", f"{w.end_s:g} s is not after start_s ({w.start_s:g} s)")
            continue
        if w.start_s is not None or w.end_s is not None:
            refuse(key, "a window relative to a manoeuvre takes from_s and to_s (after its start), not start_s/end_s")
        if kind != "jsbsim":
            refuse(f"{key}.manoeuvre", "relative to a manoeuvre the autopilot flies (truth.source jsbsim without a "
                   "script); give start_s and end_s instead")
        if w.manoeuvre >= len(sc.truth.manoeuvres):
            refuse(f"{key}.manoeuvre", f"{w.manoeuvre}: truth.manoeuvres has {len(sc.truth.manoeuvres)} "
                   f"(0 to {len(sc.truth.manoeuvres) - 1})")
        if w.to_s is not None and w.to_s <= (w.from_s or 0.0):
            refuse(f"{key}.to_s", f"{w.to_s:g} s is not after from_s ({w.from_s or 0.0:g} s)")


AID_SENSOR = {"baro": "baro", "mag": "mag", "airspeed": "airdata"}


LOG_ONLY_KEYS = ("file", "format", "instance")
SIMULATED_ONLY = {"baro": ("bias_pa", "lag_s"), "mag": (), "airdata": ("lag_s",)}


def sensor_log(sc, name):
    """(file, format) of the log a recorded section reads (imu, gnss, baro, mag, airdata): its own
    file and format, else the IMU's log where imu.format is an autopilot log; None where the
    section has no log (a CSV or .pos of its own, or nothing)."""
    sec = getattr(sc, name)
    imu = sc.imu
    own = getattr(sec, "format", None)
    if name == "imu":
        return (imu.file, imu.format) if imu.format in LOG_FORMATS else None
    if sec.file is not None:
        from harness.flightlog import format_of
        fmt = own or (format_of(sec.file) if name != "gnss" else None)
        return (sec.file, fmt) if fmt else None
    if own is not None or imu.format in LOG_FORMATS:
        return (imu.file, own or imu.format)
    return None


def _check_aiding(sc, refuse):
    """The aiding sensors simulate from a truth, or are a recorded log's own; the filter's aiding
    needs its sensor and a filter."""
    fl, src = sc.filter, sc.truth.source
    for name in ("baro", "mag", "airdata"):
        sec = getattr(sc, name)
        if not sec.enabled:
            k = changed(sec, *[f for f in type(sec).model_fields if f != "enabled"])
            if k:
                refuse(f"{name}.{k}", f"only used with {name}.enabled: true")
            continue
        if src == "recorded":
            if sensor_log(sc, name) is None:
                refuse(f"{name}.enabled", f"a recorded run reads its {name} from an autopilot log: give {name}.file "
                       f"and {name}.format ({' | '.join(LOG_FORMATS)}), or an imu.format that is one (this is "
                       f"{sc.imu.format}); allowed: false")
            k = changed(sec, *SIMULATED_ONLY[name])
            if k:
                refuse(f"{name}.{k}", "an error term of the simulated sensor; a recorded log's has its own (the noise "
                       "terms are what the filter is told of it)")
            continue
        k = changed(sec, *LOG_ONLY_KEYS)
        if k:
            refuse(f"{name}.{k}", "only used with a recorded log (truth.source recorded)")
        if not whole_ratio(sc.imu.rate_hz, sec.rate_hz):
            refuse(f"{name}.rate_hz", f"{sec.rate_hz:g} Hz must divide imu.rate_hz ({sc.imu.rate_hz:g} Hz): samples "
                   "fall on IMU epochs")
    if src == "recorded" and changed(sc.truth.environment, "atmosphere"):
        refuse("truth.environment.atmosphere", "the day shapes the simulated air; a recorded log has none")
    for i, a in enumerate(fl.aiding):
        if a in fl.aiding[:i]:
            refuse(f"filter.aiding.{i}", f"'{a}' is listed twice")
        if not getattr(sc, AID_SENSOR[a]).enabled:
            refuse(f"filter.aiding.{i}", f"'{a}' needs its sensor: {AID_SENSOR[a]}.enabled: true")
    if fl.aiding and fl.model in ("none", "plugin"):
        refuse("filter.aiding", f"aiding measurements update the built-in EKF; filter.model {fl.model} takes none; "
               "allowed with simplified9, psi9, psi15, psi21")
    if not fl.aiding and changed(fl, "aid"):
        refuse(f"filter.aid.{changed(fl.aid, *type(fl.aid).model_fields)}", "only used with filter.aiding")
    if fl.aiding:
        b = fl.aid
        if "baro" not in fl.aiding and changed(b, "baro_bias_state", "baro_bias_sigma_m", "baro_bias_rw_m_rths"):
            refuse(f"filter.aid.{changed(b, 'baro_bias_state', 'baro_bias_sigma_m', 'baro_bias_rw_m_rths')}",
                   "only used with 'baro' in filter.aiding")
        if not b.baro_bias_state and changed(b, "baro_bias_sigma_m", "baro_bias_rw_m_rths"):
            refuse(f"filter.aid.{changed(b, 'baro_bias_sigma_m', 'baro_bias_rw_m_rths')}",
                   "only used with filter.aid.baro_bias_state: true")
        if "airspeed" not in fl.aiding and changed(b, "wind_sigma_mps", "wind_rw_mps_rths"):
            refuse(f"filter.aid.{changed(b, 'wind_sigma_mps', 'wind_rw_mps_rths')}",
                   "only used with 'airspeed' in filter.aiding")
        if "mag" not in fl.aiding and changed(b, "mag_heading_sigma_deg"):
            refuse("filter.aid.mag_heading_sigma_deg", "only used with 'mag' in filter.aiding")


def _check_integrity(sc, refuse):
    """Faults and integrity monitoring: they act on simulated pseudoranges and a built-in filter."""
    gnss, fl = sc.gnss, sc.filter
    sim = sc.truth.source != "recorded"
    pr = sim and gnss.enabled and gnss.mode == "pseudorange"
    if gnss.faults and not pr:
        refuse("gnss.faults", "faults are injected into simulated pseudoranges: they need gnss.mode pseudorange"
               + ("" if sim else " and a simulated truth (a recorded log's GNSS is as it was)")
               + ("" if gnss.enabled else " with gnss.enabled"))
    if sc.imu.faults and not sim:
        refuse("imu.faults", "faults are injected into the simulated IMU; a recorded log's is as it was")
    if fl.integrity != "none":
        if not pr:
            refuse("filter.integrity", f"'{fl.integrity}' monitors pseudoranges: it needs gnss.mode pseudorange with "
                   "a simulated truth")
        if fl.integrity == "solution_separation":
            for cannot, why in (
                    (fl.coupling != "tight", "a tight filter's sub-filters leave out one satellite each; give "
                     "filter.coupling tight"),
                    (fl.aiding, "its sub-filters take the GNSS epochs only; allowed with it: filter.aiding [] "
                     "(--set 'filter.aiding=[]')"),
                    (fl.zupt, "its sub-filters take the GNSS epochs only; allowed with it: filter.zupt false"),
                    (fl.smoother != "none", "its sub-filters do not smooth; allowed with it: filter.smoother none"),
                    (fl.gnss_correlated == "states" and sc.gnss.pseudorange.multipath_sigma_m > 0,
                     "its sub-filters hold no multipath states; allowed with it: filter.gnss_correlated white or "
                     "gnss.pseudorange.multipath_sigma_m 0")):
                if cannot:
                    refuse("filter.integrity", f"'solution_separation': {why}")
        if fl.model in ("none", "plugin") and fl.coupling == "tight":
            refuse("filter.integrity", f"'{fl.integrity}' tests the built-in EKF's innovations; filter.model "
                   f"{fl.model} has none")
    k = changed(sc.integrity, "p_fa", "p_md", "alert_limit_h_m", "alert_limit_v_m", "fde")
    if k and not pr:
        refuse(f"integrity.{k}", "the integrity requirement applies to a pseudorange receiver's RAIM and "
               "filter.integrity: it needs gnss.mode pseudorange with a simulated truth")


ARDUPILOT_MIN_HZ = 100.0        # an IMU epoch is one of ArduPilot's physics frames: faster than its 50 Hz loop


def _check_autopilot(sc, kind, refuse):
    """autopilot.type ardupilot: ArduPlane flies a JSBSim aircraft's mission from the runway on
    the harness's GNSS; the internal autopilot's own keys do not apply (harness/ardupilot)."""
    ap, tr = sc.autopilot, sc.truth
    if ap.type == "internal":
        k = changed(ap.ardupilot, "binary", "params", "speedup")
        if k:
            refuse(f"autopilot.ardupilot.{k}", "only used with autopilot.type ardupilot")
        return
    from harness.ardupilot.mission import FLOWN
    if kind != "jsbsim":
        refuse("autopilot.type", "'ardupilot' flies a JSBSim aircraft (truth.source jsbsim without a script)")
    if not tr.initial.on_ground:
        refuse("autopilot.type", "'ardupilot': ArduPlane's mission starts with a takeoff from the runway: give "
               "truth.initial.on_ground: true")
    kinds = [m.type for m in tr.manoeuvres]
    if not kinds or kinds[0] != "takeoff":
        refuse("truth.manoeuvres", "autopilot.type ardupilot: ArduPlane's mission starts with a takeoff; give "
               "{type: takeoff} first")
    for i, k in enumerate(kinds):
        if k not in FLOWN:
            refuse(f"truth.manoeuvres.{i}", f"{k}: ArduPlane's mission (autopilot.type ardupilot) flies "
                   f"{', '.join(FLOWN)}")
    if ap.flies_on == "estimate":
        refuse("autopilot.flies_on", "'estimate' is the internal autopilot's; ArduPilot flies on its own EKF3 "
               "(autopilot.type ardupilot)")
    if changed(tr, "autopilot_hz"):
        refuse("truth.autopilot_hz", "the internal autopilot's rate; ArduPilot runs at its own loop rate")
    if not sc.gnss.enabled:
        refuse("gnss.enabled", "autopilot.type ardupilot: ArduPlane's AUTO flies on GPS: the harness's receiver "
               "feeds it (GPS_INPUT); give gnss.enabled: true")
    if sc.imu.rate_hz < ARDUPILOT_MIN_HZ:
        refuse("imu.rate_hz", f"autopilot.type ardupilot: each IMU epoch is one of ArduPilot's physics frames, "
               f"which must come faster than ArduPlane's 50 Hz loop; allowed: {ARDUPILOT_MIN_HZ:g} Hz and up")


def check_consistency(sc, path):
    """Cross-key checks pydantic cannot express field by field, and which keys apply to which
    source: a key set where it cannot act is refused, naming why."""
    def refuse(key, why):
        raise ScenarioError(key, why)          # config names the file or the --set that wrote the key

    tr, imu, gnss, fl = sc.truth, sc.imu, sc.gnss, sc.filter
    src = tr.source
    kind = "script" if src == "jsbsim" and tr.script is not None else src
    sim = src != "recorded"
    # truth
    if tr.script is not None and src != "jsbsim":
        refuse("truth.script", "only used with truth.source jsbsim")
    if kind != "jsbsim":
        if changed(tr, "aircraft"):
            refuse("truth.aircraft", "a script flies its own aircraft" if kind == "script" else
                   "only used with truth.source jsbsim")
        if tr.manoeuvres:
            refuse("truth.manoeuvres", ("a script flies itself" if kind == "script" else
                   "only flown with truth.source jsbsim") + "; allowed: [] (--set 'truth.manoeuvres=[]')")
        if changed(tr, "autopilot_hz"):
            refuse("truth.autopilot_hz", "only used to fly truth.manoeuvres (truth.source jsbsim, no script)")
    if sc.autopilot.flies_on == "estimate" and (kind != "jsbsim" or not tr.manoeuvres):
        refuse("autopilot.flies_on", "'estimate': the internal autopilot flies truth.manoeuvres (truth.source jsbsim "
               "without a script)" + ("; give some" if kind == "jsbsim" else f"; {kind} truth is not flown by it"))
    ini = tr.initial
    if ini.runway_heading_deg is not None and not ini.on_ground:
        refuse("truth.initial.runway_heading_deg", "only used with truth.initial.on_ground: true")
    if ini.on_ground and kind == "static":
        refuse("truth.initial.on_ground", "a static bench stands where it is (alt_m is its height)")
    if ini.on_ground and changed(ini, "speed_kts"):
        refuse("truth.initial.speed_kts", "an aircraft on the ground starts at rest; allowed: the default (or remove it)")
    if kind == "jsbsim":
        _check_phases(tr, refuse)
    if src != "jsbsim" and changed(tr.environment, "wind", "gusts", "turbulence"):
        k = changed(tr.environment, "wind", "gusts", "turbulence")
        refuse(f"truth.environment.{k}", "wind, gusts and turbulence act on a JSBSim flight (truth.source jsbsim)")
    env = tr.environment
    if env.turbulence.model == "none" and changed(env.turbulence, "severity", "wind_at_20ft_mps"):
        refuse(f"truth.environment.turbulence.{changed(env.turbulence, 'severity', 'wind_at_20ft_mps')}",
               "only used with a turbulence model; allowed: model milspec or tustin")
    if env.wind.ref_height_m is not None and env.wind.shear_mps_per_km == 0:
        refuse("truth.environment.wind.ref_height_m", "the height where the wind is speed_mps: only used with "
               "shear_mps_per_km")
    if kind in SOURCE_RATE_WHY and changed(tr, "rate_hz"):
        refuse("truth.rate_hz", SOURCE_RATE_WHY[kind])
    if kind in ("script", "trajectory", "recorded") and changed(tr, "initial"):
        refuse("truth.initial", {"script": "the script's own initial conditions apply",
                                 "trajectory": "the trajectory file starts where it starts",
                                 "recorded": "a recorded log starts where it starts"}[kind])
    if kind == "static" and changed(tr.initial, "speed_kts"):
        refuse("truth.initial.speed_kts", "a static bench is at rest; allowed: the default (or remove it)")
    if tr.lever_arm_m is not None and not (src == "recorded" and tr.file is not None):
        refuse("truth.lever_arm_m", "the reference file's point: only used with truth.source recorded and truth.file")
    if tr.file is not None and src not in ("trajectory", "recorded"):
        refuse("truth.file", "only used with truth.source trajectory or recorded; allowed: null")
    for key, val in (("imu.file", imu.file), ("gnss.file", gnss.file)):
        if val is not None and sim:
            refuse(key, "only used with truth.source recorded; allowed: null")
    if src == "trajectory" and tr.file is None:
        refuse("truth.file", "truth.source trajectory needs a trajectory CSV (truth.csv's columns or Groves' "
               "profile format)")
    if src == "recorded" and imu.file is None:
        refuse("imu.file", "truth.source recorded needs an IMU log (imu.csv's columns, or a format given by imu.format)")
    # IMU
    if (kind == "jsbsim" or src == "static") and sim:
        if not whole_ratio(tr.rate_hz, imu.rate_hz):
            refuse("imu.rate_hz", f"{imu.rate_hz:g} Hz must divide truth.rate_hz ({tr.rate_hz:g} Hz); "
                   f"allowed: {divisors(tr.rate_hz)}")
    if sim:
        k = changed(imu, "format", "instance", "columns", "units", "time_offset_s", "time_system")
        if k:
            refuse(f"imu.{k}", "only used with a recorded log (truth.source recorded)"
                   + ("; to simulate a GNSS delay use gnss.latency_s" if k == "time_offset_s" else ""))
        if imu.mounting_rpy_deg == "auto":
            refuse("imu.mounting_rpy_deg", "auto is estimated from a recorded log's data; a simulated IMU's mounting is "
                   "given (a list of roll, pitch, yaw rotations)")
        if imu.sampling == "instant":
            refuse("imu.sampling", "the simulated IMU is rate-integrating: its rows are interval means; "
                   "allowed: mean")
    else:
        if imu.format == "kf_gins" and imu.sampling == "instant":
            refuse("imu.sampling", "KF-GINS files hold increments, which are interval means; allowed: mean")
        k = changed(imu, "columns", "units")
        if k and imu.format != "csv":
            refuse(f"imu.{k}", f"only used with imu.format csv (this is {imu.format})")
        if changed(imu, "instance") and imu.format not in LOG_FORMATS:
            refuse("imu.instance", f"which IMU of an autopilot log ({' | '.join(LOG_FORMATS)}); imu.format "
                   f"{imu.format} has one")
        if imu.format in LOG_FORMATS and imu.time_system is not None:
            refuse("imu.time_system", "an autopilot log's sensors share its own clock; allowed: null")
    if imu.format == "csv" and imu.file is not None and not imu.columns:
        refuse("imu.columns", "imu.format csv needs a column map (t, wx, wy, wz, fx, fy, fz: header names or 0-based "
               "indices)")
    # GNSS
    spans = sorted(((o.start_s, o.end_s, i) for i, o in enumerate(gnss.outages)))
    for (a0, a1, i), (b0, b1, j) in zip(spans, spans[1:]):
        if b0 < a1:
            refuse(f"gnss.outages.{j}", f"{b0:g}-{b1:g} s overlaps gnss.outages.{i} ({a0:g}-{a1:g} s); merge them "
                   "into one")
    every = gnss.outliers.every_s
    if gnss.enabled and sim and 0 < every < 1.0 / gnss.rate_hz:
        refuse("gnss.outliers.every_s", f"{every:g} s is shorter than the GNSS interval ({1.0 / gnss.rate_hz:g} s): "
               f"at most one outlier per fix; allowed: 0 (none) or at least {1.0 / gnss.rate_hz:g}")
    if gnss.enabled and sim and resolve_init(sc) in ("gnss", "align"):
        t = first_fix_outside(spans, gnss.rate_hz)
        if t > sc.duration_s:
            refuse("gnss.outages", f"cover every fix of the run (0-{sc.duration_s:g} s): filter.init "
                   f"'{resolve_init(sc)}' has none to start from; shorten them or use filter.init truth")
    if changed(sc.filter, "gnss_correlated") and not (sim and gnss.enabled and gnss.mode == "pseudorange"
                                                      and gnss.pseudorange.multipath_sigma_m > 0):
        refuse("filter.gnss_correlated", "how the filter believes the receiver's multipath: only acts on a simulated "
               "receiver with gnss.mode pseudorange and gnss.pseudorange.multipath_sigma_m > 0")
    if gnss.enabled:
        if sim and not whole_ratio(imu.rate_hz, gnss.rate_hz):
            refuse("gnss.rate_hz", f"{gnss.rate_hz:g} Hz must divide imu.rate_hz ({imu.rate_hz:g} Hz)")
        if not sim:
            if gnss.file is None and sensor_log(sc, "gnss") is None:
                refuse("gnss.file", "truth.source recorded with gnss.enabled needs a GNSS file (gnss.csv's format, "
                       "RTKLIB .pos, KF-GINS or an autopilot log); or set gnss.enabled: false")
            if changed(gnss, "instance") and sensor_log(sc, "gnss") is None:
                refuse("gnss.instance", "which receiver of an autopilot log; this GNSS file has one")
            k = changed(gnss, "mode", "rate_hz", "pos_gm_sigma_m", "pos_gm_tau_s", "vel_gm_sigma_mps", "vel_gm_tau_s",
                       "latency_s", "pseudorange")
            if k:
                refuse(f"gnss.{k}", "a simulated receiver's; a recorded GNSS file has its own")
        else:
            k = changed(gnss, "quality_scale", "min_sigma_m", "min_vel_sigma_mps", "velocity_lag_s", "time_system",
                        "format", "instance")
            if k:
                refuse(f"gnss.{k}", "only used with a recorded GNSS file (truth.source recorded)")
            if gnss.mode == "pv" and changed(gnss, "pseudorange"):
                refuse("gnss.pseudorange", "only used with gnss.mode pseudorange")
            k = changed(gnss, *PV_RECEIVER_KEYS)
            if gnss.mode == "pseudorange" and k:
                refuse(f"gnss.{k}", "an error term of a position/velocity receiver (gnss.mode pv); a pseudorange "
                       "receiver's errors are per satellite: gnss.pseudorange.sigma_m, multipath, sat_clock, "
                       "ephemeris")
    _check_aiding(sc, refuse)
    _check_integrity(sc, refuse)
    _check_autopilot(sc, kind, refuse)
    if fl.coupling == "tight":
        if not gnss.enabled or gnss.mode != "pseudorange" or not sim:
            refuse("filter.coupling", "'tight' updates with each satellite's pseudorange: it needs gnss.enabled and "
                   "gnss.mode pseudorange (simulated); allowed: loose")
        if fl.model in ("none", "plugin"):
            refuse("filter.coupling", f"'tight' couples the built-in EKF; filter.model {fl.model} has none; allowed: "
                   "loose")
        if fl.measurements == "pos":
            refuse("filter.measurements", "'pos' drops GNSS velocity from a loosely coupled fix; with filter.coupling "
                   "tight use pos_vel (the pseudorange rates)")
    for i, m in enumerate(gnss.pseudorange.sky_mask):
        if m.end_s <= m.start_s:
            refuse(f"gnss.pseudorange.sky_mask.{i}.end_s", f"{m.end_s:g} s is not after start_s ({m.start_s:g} s)")
    _check_windows(sc, kind, refuse)
    # filter
    if fl.model == "plugin" and not fl.plugin:
        refuse("filter.plugin", "filter.model plugin needs the navigator's class, 'package.module:Class'")
    if fl.model != "plugin" and (fl.plugin or fl.plugin_options):
        refuse("filter.plugin" if fl.plugin else "filter.plugin_options", "only used with filter.model plugin")
    k = changed(fl, *EKF_ONLY_KEYS)
    if fl.model == "plugin" and k:
        refuse(f"filter.{k}", "a setting of the built-in EKF; a plug-in navigator has its own model: hand it its "
               "settings in filter.plugin_options")
    if fl.model in NO_BIAS_STATE_MODELS and changed(fl, "bias_tau_s"):
        refuse("filter.bias_tau_s", f"filter.model {fl.model} has no bias states; used by psi15, psi21")
    if fl.model == "none" and fl.zupt:
        refuse("filter.zupt", "zero-velocity updates need a filter; filter.model is none")
    if fl.smoother != "none" and fl.model in ("none", "plugin"):
        refuse("filter.smoother", f"'{fl.smoother}' smooths the built-in EKF's error states; filter.model {fl.model} "
               "has none; allowed with simplified9, psi9, psi15, psi21")
    init = fl.init
    if init in ("gnss", "align") and not gnss.enabled:
        refuse("filter.init", f"'{init}' starts from a GNSS fix and gnss.enabled is false; allowed: truth")
    if init == "align" and src == "static":
        refuse("filter.init", "'align' takes the heading from the GNSS course and a static bench never moves; "
               "allowed: gnss, truth")
    if init == "truth" and src == "recorded" and tr.file is None:
        refuse("filter.init", "'truth' needs truth.file; allowed without one: gnss, align")
    if changed(fl, "align_speed_mps") and resolve_init(sc) != "align":
        refuse("filter.align_speed_mps", "only used with filter.init align")
    if src == "recorded" and tr.file is None and not gnss.enabled and fl.init is None:
        refuse("filter.init", "a recorded log without truth.file or GNSS has nothing to start from; give truth.file "
               "or gnss.file")
    if sc.mavlink.url is not None:
        check_url(sc.mavlink.url, f"{path}: mavlink.url")
    mv = sc.mavlink
    if changed(mv, "hil_profile") and not mv.hil:
        refuse("mavlink.hil_profile", "it shapes HIL_GPS, which is sent only with mavlink.hil: true")
    for name in ("HIL_SENSOR", "HIL_GPS"):
        if name in mv.rates and not mv.hil:
            refuse(f"mavlink.rates.{name}", "HIL messages are sent only with mavlink.hil: true")
    if mv.peers == "first" and not (mv.url or "").startswith("udpin:"):
        refuse("mavlink.peers", "'first' restricts the stream of a udpin: server, given with it as mavlink.url "
               f"(here {mv.url or 'none'})")
    if src != "recorded":
        for name, hz in mv.rates.items():
            if hz > sc.imu.rate_hz:
                refuse(f"mavlink.rates.{name}", f"{hz:g} Hz is above the IMU rate ({sc.imu.rate_hz:g} Hz); messages "
                       "go out at IMU epochs")
    if sc.mavlink.truth and src == "recorded" and tr.file is None:
        refuse("mavlink.truth", "a recorded run has no truth to stream without truth.file")


def first_fix_outside(spans, rate_hz):
    """The time of the first simulated fix (at multiples of 1/rate_hz) outside every outage
    (start_s <= t <= end_s is out); ``spans``: sorted (start, end, ...)."""
    t = 0.0
    for a, b, *_ in spans:
        if a <= t + 1e-9:
            t = max(t, math.floor(b * rate_hz + 1e-9) / rate_hz + 1.0 / rate_hz)
    return t


def resolve_init(sc):
    """filter.init as run: the given one, else gnss for a filter with GNSS, else truth (a
    recorded log without a reference: align)."""
    if sc.filter.init is not None:
        return sc.filter.init
    if sc.truth.source == "recorded" and sc.truth.file is None:
        return "align"
    return "gnss" if sc.filter.model != "none" and sc.gnss.enabled else "truth"


def resolve(sc):
    """The scenario with the defaults that depend on the source filled in (as run)."""
    # an autopilot log's IMU says itself (flightlog.ImuStream.sampling): left None here
    fmt_sampling = "instant" if sc.imu.format == "rtklibexplorer" else None if sc.imu.format in LOG_FORMATS else "mean"
    sampling = sc.imu.sampling or (fmt_sampling if sc.truth.source == "recorded" else "mean")
    init = resolve_init(sc)
    sig = sc.filter.initial_sigma
    att = sig.att_deg or (ALIGN_ATT_SIGMA_DEG if init == "align" else ATT_SIGMA_DEG)
    tau = sc.filter.bias_tau_s
    if tau == "grade" and sc.filter.model not in NO_BIAS_STATE_MODELS:
        from harness.sensors.grades import filter_bias_tau_s
        tau = filter_bias_tau_s(sc.filter.imu.grade or sc.imu.grade)
    filt = sc.filter.model_copy(update={"init": init, "bias_tau_s": tau,
                                        "initial_sigma": sig.model_copy(update={"att_deg": att})})
    return sc.model_copy(update={"filter": filt, "imu": sc.imu.model_copy(update={"sampling": sampling})})


