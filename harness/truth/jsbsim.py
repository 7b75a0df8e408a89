"""Truth from JSBSim: the only module that imports jsbsim.

Which properties are truth (measured, see ../shared/notes/jsbsim-truth.md): body rate w.r.t.
inertial space ``velocities/pi|qi|ri-rad_sec``; specific force at the CG
``forces/fb[xyz]-total-lbs / inertia/mass-slugs``; geodetic latitude, longitude and height
above the ellipsoid; NED velocity; 3-2-1 Euler angles.

JSBSim runs Propagate first in each frame: after ``run()`` the state at t_k and the rates and
forces computed at that state sit side by side. The next ``run()`` integrates attitude with
rectangular Euler on omega_k and velocity with Adams-Bashforth 2 on the inertial
acceleration, so the specific force effectively applied over [t_k, t_k+1] is
1.5 f_k - 0.5 f_{k-1}, with f_{k-1} rotated into b_k. ``advance`` returns that effective force
resolved in the mid-step body axes (rotated by omega_k dt / 2), as a rate-integrating
accelerometer would see it, in the F columns; the ideal IMU sums it (sensors/imu.py).
"""
from __future__ import annotations

import math
import operator
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from enum import IntEnum
from pathlib import Path

import numpy as np

from harness.errors import FlightEnded, RunError, ScenarioError
from harness.layout import TRUTH_F, TRUTH_W, Air, Truth
from harness.specs import FlightSpec
from harness.truth import aircraft as aircraft_db, path
from harness.truth.autopilot import TURN_BANK_FRACTION, Autopilot, Guidance, State
from harness.truth.environment import UPDATE_HZ, Environment
from harness.truth.ground import Phases, Runway
from harness.truth.monitor import FlightMonitor
from harness.units import (DEG_TO_RAD, FT_TO_M, G0_MPS2, IN_TO_M, K_TO_R, KTS_TO_MPS, LBF_TO_N, PSF_TO_PA, RAD_TO_DEG,
                           SLUG_FT3_TO_KG_M3, SLUG_TO_KG)

os.environ.setdefault("JSBSIM_DEBUG", "0")
import jsbsim  # noqa: E402

class Raw(IntEnum):
    """A raw row as ``fly`` reads it: the truth record's columns (layout.Truth, JSBSim's units)
    then what the conventions and the continuity check need."""
    MASS = Truth.N
    ECI_R = Truth.N + 1           # ECI position, ft (3)
    ECI_V = Truth.N + 4           # ECI velocity, ft/s (3)
    ACC_I = Truth.N + 7           # ECI-axis inertial acceleration uidot, ft/s^2 (3)
    CG = Truth.N + 10             # centre of gravity in the structural frame, in (3)
    RULE_VEL = Truth.N + 13       # simulation/integrator/rate/translational
    RULE_POS = Truth.N + 14       # simulation/integrator/position/translational
    RULE_ATT = Truth.N + 15       # simulation/integrator/position/rotational
    HOLD = Truth.N + 16           # forces/hold-down
    PLAN = Truth.N + 17           # the manoeuvre the autopilot flies (its index in the plan; -1: none yet)
    LEG = Truth.N + 18            # the leg of the desired path it flies (truth/path.py; -1: none)
    N = Truth.N + 19


READ = ["simulation/sim-time-sec", "position/lat-geod-rad", "position/long-gc-rad", "position/geod-alt-ft",
        "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
        "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
        "velocities/pi-rad_sec", "velocities/qi-rad_sec", "velocities/ri-rad_sec",
        "forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs",
        "inertia/mass-slugs",
        "position/eci-x-ft", "position/eci-y-ft", "position/eci-z-ft",
        "velocities/eci-x-fps", "velocities/eci-y-fps", "velocities/eci-z-fps",
        "accelerations/uidot-ft_sec2", "accelerations/vidot-ft_sec2", "accelerations/widot-ft_sec2",
        "inertia/cg-x-in", "inertia/cg-y-in", "inertia/cg-z-in",
        "simulation/integrator/rate/translational", "simulation/integrator/position/translational",
        "simulation/integrator/position/rotational", "forces/hold-down", "harness/manoeuvre", "harness/leg"]
assert len(READ) == Raw.N
PLAN_NODE = "harness/manoeuvre"     # the harness's own properties: written by the autopilot, read with the rest
LEG_NODE = "harness/leg"
# the air (layout.Air), after the raw row when an aiding sensor asks for it, and its units to SI
AIR_READ = {Air.P: ("atmosphere/P-psf", PSF_TO_PA), Air.T: ("atmosphere/T-R", 1.0 / K_TO_R),
            Air.RHO: ("atmosphere/rho-slugs_ft3", SLUG_FT3_TO_KG_M3), Air.TAS: ("velocities/vtrue-fps", FT_TO_M),
            Air.CAS: ("velocities/vc-fps", FT_TO_M), Air.ALPHA: ("aero/alpha-rad", 1.0),
            Air.BETA: ("aero/beta-rad", 1.0), Air.WIND_N: ("atmosphere/total-wind-north-fps", FT_TO_M),
            Air.WIND_E: ("atmosphere/total-wind-east-fps", FT_TO_M),
            Air.WIND_D: ("atmosphere/total-wind-down-fps", FT_TO_M)}
assert list(AIR_READ) == list(Air)[:Air.N]
AIR_SCALE = np.array([AIR_READ[a][1] for a in AIR_READ])
ECI_R, ECI_V, ACC_I = (slice(c, c + 3) for c in (Raw.ECI_R, Raw.ECI_V, Raw.ACC_I))
CG = slice(Raw.CG, Raw.CG + 3)
T, LAT, LON, H, VN, VE, VD, ROLL, PITCH, YAW, WX, WY, WZ = (int(c) for c in (  # a raw row's columns the autopilot
    Truth.T, Truth.LAT, Truth.LON, Truth.H, Truth.VN, Truth.VE, Truth.VD,    # reads, as plain ints
    Truth.ROLL, Truth.PITCH, Truth.YAW, Truth.WX, Truth.WY, Truth.WZ))
FT_COLUMNS = [Truth.H, Truth.VN, Truth.VE, Truth.VD]
FZ, MASS = int(Truth.FZ), int(Raw.MASS)
FT_COLS = np.array(FT_COLUMNS, np.int64)                               # (for multistep.to_si)
F_COLS = np.arange(Truth.FX, Truth.FZ + 1, dtype=np.int64)
NO_AIR = np.zeros(0)
H_MIN_M = -500.0                # truth below this height is no flight
CHECK_ROWS = 1000               # flown on the estimate, the equations of motion are checked over this many rows
CG_MOVE_M = 1e-3                # a centre of gravity moving more than this in a step names the cause
SPEED_LADDER_KTS = (100, 80, 120, 150, 200, 250, 300)     # every bundled aircraft that trims, trims at one
SETTLE_S = 1.0                  # a script's state jumps this early are its setup: the truth starts after them
LBS_PER_SLUG_TO_MPS2 = LBF_TO_N / SLUG_TO_KG


# what the autopilot writes (its update's order), then reads
AP_NODES = ["fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm", "fcs/throttle-cmd-norm",
            "fcs/steer-cmd-norm", "fcs/left-brake-cmd-norm", "fcs/right-brake-cmd-norm",
            "velocities/vc-kts", "position/h-agl-ft", "forces/fbz-gear-lbs"]
AP_OUT, AP_VC, AP_AGL, AP_GEAR = 7, 7, 8, 9
GROUND_DROP_FT = 10.0           # a ground start is placed this high, then JSBSim's ground trim sets it on its gear


class _Quiet(jsbsim.FGLogger):
    """A logger that drops every JSBSim message."""

    def set_level(self, *a): pass
    def file_location(self, *a): pass
    def message(self, *a): pass
    def format(self, *a): pass
    def flush(self, *a): pass


_QUIET = _Quiet()


def root_dir():
    return Path(jsbsim.get_default_root_dir())


_OUTPUT_DIR = []     # this process's folder for what JSBSim's output directives create, removed at exit


def _output_dir():
    """A private temporary folder for the files an aircraft's or a script's output directive
    creates as it loads (c172x: a header-only JSBout172B.csv), so that runs neither leave them in
    the system's temporary folder nor share one file between processes."""
    if not _OUTPUT_DIR:
        _remove_stale_output_dirs()
        _OUTPUT_DIR.append(tempfile.TemporaryDirectory(prefix=f"harness-jsbsim-{os.getpid()}-"))
    return _OUTPUT_DIR[0].name


OUTPUT_DIR_RE = re.compile(r"harness-jsbsim-(?P<pid>\d+)-.*")


def _remove_stale_output_dirs():
    """The folders of processes that died without their exit handlers (killed, or crashed
    inside JSBSim): removed by the next run."""
    from harness.procs import remove_leftovers
    remove_leftovers(tempfile.gettempdir(), OUTPUT_DIR_RE)


def new_fdm(model_dir=None):
    """A silent FGFDMExec writing nothing into the working directory."""
    jsbsim.set_logger(_QUIET)
    fdm = jsbsim.FGFDMExec(str(root_dir()))
    fdm.set_debug_level(0)
    fdm.set_output_path(_output_dir())
    fdm.disable_output()
    if model_dir is not None:
        fdm.set_aircraft_path(str(model_dir))
    return fdm


def _first_line(e):
    """An exception's message in one line (JSBSim's carry a trailing newline), else its type."""
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _run_ic(fdm, name):
    """run_ic, with a model that needs FlightGear's properties (JSBSim raises when its functions
    first read them) refused in one line."""
    try:
        fdm.run_ic()
    except Exception as e:
        raise ScenarioError("truth.aircraft", f"JSBSim cannot fly {name!r} on its own: {_first_line(e)} (a model "
                            "written for "
                            "FlightGear, which provides that property; fly another aircraft)") from None


def resolve_script(script, scenario_dir):
    """A script path relative to the scenario file, else one bundled with jsbsim."""
    cands = [Path(script)] if Path(script).is_absolute() else \
        [Path(scenario_dir) / script, root_dir() / script, root_dir() / "scripts" / script]
    for c in cands:
        if c.is_file():
            return c.resolve()
    return None


STATE_SETTERS = re.compile(r"simulation/(do_simple_trim|do_trim|reset)|^ic/|^position/|^velocities/|^attitude/"
                           r"|propulsion/tank|inertia/pointmass")


def _state_events(path):
    """The script's events that set the state or the mass ("'name' (property)"), for messages."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return []
    out = []
    for ev in root.iter("event"):
        props = sorted({st.get("name", "") for st in ev.iter("set") if STATE_SETTERS.search(st.get("name", ""))})
        if props:
            out.append(f"'{ev.get('name', '?')}' ({', '.join(props)})")
    return out


def _script_trims(path):
    text = Path(path).read_text(errors="replace")
    return re.search(r"do_simple_trim|simulation/do_trim", text) is not None


class JsbsimTruth:
    """Flies a FlightSpec in JSBSim; ``initial_row()`` then ``advance(n)`` give truth rows."""

    def __init__(self, spec: FlightSpec):
        self.spec = spec
        self.guidance = self.autopilot = self.monitor = None
        self.legs = ((), ())
        self._tried = False         # a trim was attempted on self.fdm
        self.last = None            # the autopilot's last view: t, altitude, heading
        self.ap_every = 1
        if spec.script is not None:
            spath = spec.script
            self.fdm = new_fdm()
            try:
                ok = self.fdm.load_script(str(spath))
            except Exception as e:  # JSBSim raises BaseException subclasses on bad XML
                raise ScenarioError("truth.script", f"{spath.name} does not load: {e}") from None
            if not ok:
                raise ScenarioError("truth.script", f"{spath.name} does not load as a JSBSim script")
            self.fdm.run_ic()
            dt = self.fdm.get_delta_t()
            self.rate_hz = 1.0 / dt
            self.ap_every = max(1, int(round(self.rate_hz / UPDATE_HZ)))
            self.aircraft = self.fdm.get_aircraft().get_aircraft_name() if hasattr(self.fdm, "get_aircraft") else "?"
            if _script_trims(spath):
                for _ in range(int(60.0 / dt)):
                    if self.fdm["simulation/trim-completed"] >= 1:
                        break
                    if not self.fdm.run():
                        break
                else:
                    raise RunError(f"{spath.name}: trim did not complete within 60 s of script time")
            self.env = Environment(spec.environment, self.fdm["position/geod-alt-ft"] * FT_TO_M)
            self.env.started(self.fdm)
            self.env.after_trim(self.fdm)
            self.t0 = self.fdm["simulation/sim-time-sec"]
            self.script = spath
            self.state_events = _state_events(spath)
            self.info = aircraft_db.find(self.aircraft, root_dir(), spec.search_dir)
            self.description = f"JSBSim script {spath.name}"
        else:
            info = aircraft_db.find(spec.aircraft, root_dir(), spec.search_dir)
            if info is None:
                names = aircraft_db.bundled_aircraft(root_dir())
                raise ScenarioError("truth.aircraft", f"unknown aircraft {spec.aircraft!r}; allowed: "
                                    f"{', '.join(names)} (or a JSBSim folder in aircraft/)")
            self.info = info
            self.rate_hz = spec.rate_hz
            self._load(spec, info)
            f = self.fdm
            self.aircraft = spec.aircraft
            self.script = None
            self.state_events = []
            self.env = Environment(spec.environment, spec.alt)
            cg_height = self._start_on_ground(spec) if spec.on_ground else self._trimmed_in_air(spec, info)
            f = self.fdm                    # the instance that trimmed
            self.env.after_trim(f)
            self.t0 = f["simulation/sim-time-sec"]
            g = info.gains
            params = info.ground.resolved(info.stall_speed_kts, cg_height)
            self.cg_height = params.cg_height if params.cg_height is not None else 2.0
            kinds = sorted({m.kind for m in spec.manoeuvres if m.kind in Phases.KINDS})
            if spec.flown_by == "ardupilot":       # ArduPilot flies it (harness/ardupilot): no internal autopilot
                self.description = f"JSBSim {spec.aircraft}, on the ground, flown by ArduPilot"
            elif kinds and None in (params.rotate_speed, params.climb_speed, params.approach_speed):
                raise ScenarioError("truth.manoeuvres", f"{kinds[0]}: the {spec.aircraft}'s rotation, climb and "
                                    "approach "
                                    f"speeds are unknown: give ground: rotate_kts, climb_kts, approach_kts (or "
                                    f"stall_speed_kts) in aircraft/{spec.aircraft}/harness.yaml")
            else:
                self._internal_autopilot(spec, info, f, g, params)
        # IMU and GNSS antenna positions from the CG (body axes, m): the aircraft's harness.yaml
        self.lever_arms = ((self.info.imu_lever_arm_m, self.info.gnss_lever_arm_m) if self.info is not None
                           else ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        pm = self.fdm.get_property_manager()
        self._plan_node = pm.get_node(PLAN_NODE, True)
        self._plan_node.set_double_value(-1.0)
        self._leg_node = pm.get_node(LEG_NODE, True)
        self._leg_node.set_double_value(-1.0)
        self.steered = spec.flies_on == "estimate" and self.guidance is not None
        # the rows come in the autopilot's short steps (on the estimate: its period; ArduPilot: an IMU epoch)
        self.short_steps = self.steered or spec.flown_by == "ardupilot"
        self.estimate = None        # flown on the estimate: (Nav9 row, body rate rad/s), the loop's (``steer``)
        self.on_truth_until = 0.0   # ... and the time until which it flew on the truth (no estimate yet)
        self.leg_rows = np.empty(0)  # the legs of the rows last turned into truth (``to_truth``)
        self._unchecked, self._n_unchecked = [], 0      # rows flown on the estimate, not yet checked
        self.marks = []             # (t s, manoeuvre index) where each manoeuvre began, run side, in flight
                                    # order; the index len(manoeuvres): where the plan was done
        self._plan_seen = -1
        self.air = spec.air
        self.width = Raw.N + (Air.N if spec.air else 0)      # a raw row, with the air after it when asked
        self._nodes = [pm.get_node(n, False) for n in READ + ([r[0] for r in AIR_READ.values()] if spec.air else [])]
        self._get = [n.get_double_value for n in self._nodes]
        self._ap_nodes = [pm.get_node(n, True) for n in AP_NODES]
        self._step = 0
        self._last_raw = None
        self._rows_out = 0
        self.jump_warnings = []     # where the truth ended early (``to_truth``, run side)
        self._start = self._pending = None
        self._row = None            # the raw row last read (fly): JSBSim's state between steps
        self.dt = 1.0 / self.rate_hz
        self._conventions = None   # multistep's Effective and Continuity, made on the run side (numba)
        if self.script is not None:
            self._settle()

    def _internal_autopilot(self, spec, info, f, g, params):
        """The harness's own guidance and autopilot for truth.manoeuvres (``f``: the trimmed
        instance; ``g``: the gains; ``params``: the ground phases' resolved speeds)."""
        self.ap_every = max(1, int(round(spec.rate_hz / spec.autopilot_hz)))
        dt_ap = self.ap_every / spec.rate_hz
        runway = (Runway(spec.lat, spec.lon, spec.alt, spec.runway_heading) if spec.on_ground else None)
        self.guidance = Guidance(spec.manoeuvres, g, f["attitude/psi-rad"], f["position/geod-alt-ft"] * FT_TO_M,
                                 Phases(params, runway), dt_ap, on_ground=spec.on_ground)
        # the airspeed held where a manoeuvre names none: the trim's, or after a takeoff the circuit's
        if not spec.on_ground:
            cruise = f["velocities/vc-kts"] * KTS_TO_MPS
        elif info.ground.circuit_kts is not None:
            cruise = info.ground.circuit_kts * KTS_TO_MPS
        else:
            cruise = params.climb_speed
        self.autopilot = Autopilot(g, dt_ap, f["attitude/theta-rad"], f["fcs/elevator-cmd-norm"],
                                   f["fcs/throttle-cmd-norm"], cruise)
        # a route's fly-by turns: at the cruise speed and a fraction of the bank, for wind
        self.legs = path.legs(spec.manoeuvres, (spec.lat, spec.lon, spec.alt, spec.runway_heading)
                              if spec.on_ground else None,
                              lambda m: cruise ** 2 / (G0_MPS2 * math.tan(TURN_BANK_FRACTION * min(m.bank,
                                                                            g.max_bank_deg * DEG_TO_RAD))))
        self.guidance.legs, self.guidance.first_leg = self.legs
        start = ("on the ground" if spec.on_ground else
                 f"trimmed at {self.trim_speed / KTS_TO_MPS:.0f} kts, {self.trim_alt:.0f} m")
        self.description = f"JSBSim {spec.aircraft}, {start}, {len(spec.manoeuvres)} manoeuvres"
        self.monitor = FlightMonitor(spec.aircraft, info.stall_speed_kts, cruise)

    def _load(self, spec, info):
        """A new JSBSim instance with the aircraft loaded, at the truth rate."""
        self.fdm = new_fdm(info.model_dir)
        try:
            ok = self.fdm.load_model(spec.aircraft)
        except Exception as e:  # a bad file
            raise ScenarioError("truth.aircraft",
                                f"JSBSim could not load {spec.aircraft!r}: {_first_line(e)}") from None
        if not ok:
            raise ScenarioError("truth.aircraft", f"JSBSim could not load {spec.aircraft!r}")
        self.fdm.set_dt(1.0 / spec.rate_hz)

    def _trimmed_in_air(self, spec, info):
        """Level flight, trimmed: at the scenario's speed and height, or where it gives none, at the
        aircraft's own trim point (harness.yaml ``trim``), else at the first speed of SPEED_LADDER_KTS
        that trims. A speed that does not trim is refused naming one that does."""
        alt = spec.alt if spec.alt_given or info.trim_alt_m is None else info.trim_alt_m
        own = [info.trim_kts * KTS_TO_MPS] if info.trim_kts is not None else []
        tries = [spec.speed] if spec.speed_given else own + [spec.speed] + [v * KTS_TO_MPS for v in SPEED_LADDER_KTS]
        for v in dict.fromkeys(tries):
            if self._start_in_air(spec, v, alt, info):
                self.trim_speed, self.trim_alt = v, alt
                return None
        what = f"{spec.aircraft} does not trim in level flight at {alt:g} m"
        if spec.speed_given:
            for v in own + [x * KTS_TO_MPS for x in SPEED_LADDER_KTS]:
                if self._start_in_air(spec, v, alt, info):
                    raise ScenarioError("truth.initial.speed_kts", f"{what}, {spec.speed / KTS_TO_MPS:g} kts (JSBSim's "
                                        f"trim fails); it trims at {v / KTS_TO_MPS:g} kts: try --set "
                                        f"truth.initial.speed_kts={v / KTS_TO_MPS:g}")
        raise ScenarioError("truth.aircraft", f"{what} at any speed from {min(SPEED_LADDER_KTS)} to "
                            f"{max(SPEED_LADDER_KTS)} kts (JSBSim's trim fails at each: no thrust to match, or a "
                            "model that is no airplane); try another truth.initial.alt_m, a script of its own "
                            f"(truth.script), or its trim point in aircraft/{spec.aircraft}/harness.yaml")

    def check_plan(self):
        """What ``harness validate`` can tell of the plan before flying it (``api.check``): every
        climb or descent target where the aircraft holds level flight (above its ceiling JSBSim's
        trim fails at every speed), and every climb at a rate it can make (trimmed in that climb
        at the held speed, from the start's height). Each attempt on an instance of its own; the
        flight's own instance is left as it was."""
        if self.script is not None or self.spec.on_ground:
            return
        spec, info, own, tried = self.spec, self.info, self.fdm, self._tried
        speeds = [self.trim_speed] + [v * KTS_TO_MPS for v in SPEED_LADDER_KTS]
        try:
            for i, m in enumerate(spec.manoeuvres):
                if m.kind not in ("climb", "descend"):
                    continue
                if not any(self._start_in_air(spec, v, m.alt, info) for v in dict.fromkeys(speeds)):
                    raise ScenarioError(f"truth.manoeuvres.{i}.alt_m", f"{m.kind} to {m.alt:g} m: the {spec.aircraft} "
                                        "cannot hold level flight there (JSBSim's trim fails at every speed from "
                                        f"{min(SPEED_LADDER_KTS)} to {max(SPEED_LADDER_KTS)} kts): above its ceiling")
                if m.kind == "climb":
                    gamma = math.degrees(math.asin(min(1.0, m.rate / max(self.trim_speed, 1.0))))
                    if not self._start_in_air(spec, self.trim_speed, self.trim_alt, info, gamma_deg=gamma):
                        raise ScenarioError(f"truth.manoeuvres.{i}.rate_mps", f"climb at {m.rate:g} m/s: the "
                                            f"{spec.aircraft} cannot climb that steeply at "
                                            f"{self.trim_speed / KTS_TO_MPS:.0f} kts ({gamma:.1f} deg; JSBSim's trim "
                                            "in that climb fails): give a lower rate_mps")
        finally:
            self.fdm, self._tried = own, tried

    def _start_in_air(self, spec, speed, alt, info, gamma_deg=0.0):
        """Level flight at the spec's position and heading, at height alt (m) and calibrated
        airspeed speed (m/s), engines running and gear up; whether JSBSim's trim converged. A
        failed trim leaves the instance where its last iteration put it (the B17 trims at 120 kts
        first, but not after failing at 100 and 80): each attempt after one gets a new instance."""
        if self._tried:
            self._load(spec, info)
        self._tried = True
        f = self.fdm
        # JSBSim's initial conditions take degrees, feet and knots
        f["ic/lat-geod-deg"] = spec.lat * RAD_TO_DEG
        f["ic/long-gc-deg"] = spec.lon * RAD_TO_DEG
        f["ic/psi-true-deg"] = spec.heading * RAD_TO_DEG
        f["ic/vc-kts"] = speed / KTS_TO_MPS
        f["ic/gamma-deg"] = gamma_deg
        self.env.initial(f)
        # ic/geod-alt-ft does not take; h-sl-ft does, so correct it to the ellipsoidal height
        h_sl_ft = alt / FT_TO_M
        for _ in range(2):
            f["ic/h-sl-ft"] = h_sl_ft
            _run_ic(f, spec.aircraft)
            h_sl_ft += alt / FT_TO_M - f["position/geod-alt-ft"]
        self._engines_on(airborne=True)
        try:
            f["simulation/do_simple_trim"] = 1
        except Exception:  # jsbsim.TrimFailureError
            return False
        return True

    def _engines_on(self, airborne):
        """Every engine running and, in the air, the gear up. Measured: the c310 and the B17 trim
        only with their gear up (with it down, drag beats power and the trim fails on udot); a
        rich mixture changed no model's trim, a propeller's advance at 1 keeps the c182 and the
        Boeing314 from trimming: both are left as the model has them."""
        f = self.fdm
        if airborne and f.get_property_manager().hasNode("gear/gear-cmd-norm"):
            f["gear/gear-cmd-norm"] = 0.0
            f["gear/gear-pos-norm"] = 0.0
        f["propulsion/set-running"] = -1

    def _start_on_ground(self, spec):
        """At rest on its wheels on a runway of height spec.alt (above the ellipsoid), heading along
        it, engine running at idle, brakes set; returns the CG's height above the ground."""
        f = self.fdm
        f["ic/lat-geod-deg"] = spec.lat * RAD_TO_DEG
        f["ic/long-gc-deg"] = spec.lon * RAD_TO_DEG
        f["ic/psi-true-deg"] = spec.runway_heading * RAD_TO_DEG
        f["ic/terrain-elevation-ft"] = spec.alt / FT_TO_M
        f["ic/h-agl-ft"] = GROUND_DROP_FT
        f["ic/vc-kts"] = 0.0
        self.env.initial(f)
        _run_ic(f, spec.aircraft)
        self._engines_on(airborne=False)
        try:
            f["simulation/do_simple_trim"] = 2          # JSBSim's ground trim: at rest on the gear
        except Exception as e:  # jsbsim.TrimFailureError
            raise ScenarioError("truth.initial.on_ground", f"{spec.aircraft} does not settle on its gear "
                                f"({type(e).__name__})") from None
        for name, value in (("fcs/throttle-cmd-norm", 0.0), ("fcs/left-brake-cmd-norm", 1.0),
                            ("fcs/right-brake-cmd-norm", 1.0)):
            f[name] = value
        return f["position/h-agl-ft"] * FT_TO_M

    def fly(self, n, first=False):
        """n JSBSim steps (none with ``first``: the state as it is); raw rows (``Raw``, JSBSim's
        units, t0 not yet removed), and whether a script ended."""
        raw = np.empty((n, self.width))
        if first and self._start is not None:
            raw[0] = self._start
            return raw[:1], False
        i0 = 0
        if self._pending is not None and n > 0 and not first:
            raw[0], self._pending, i0 = self._pending, None, 1
        run = self.fdm.run
        get = self._get
        ap_every = self.ap_every if (self.guidance is not None or self.env.varies) else 0
        step = self._step
        hold = int(Raw.HOLD)
        if first:                           # the state as it is, unstepped
            raw[:] = self._row = row = [f() for f in get]
            if row[hold]:
                raw[:, TRUTH_F] = self._held_force(raw[0])
            return raw, False
        # the rows' values in one flat list, made an array once (a row's own assignment costs more)
        w, call = self.width, operator.call
        vals = []
        more = vals.extend
        held = []
        ended = False
        last = self._row                    # the state now: the last row read
        for i in range(i0, n):
            if ap_every and step % ap_every == 0:
                self._step = step
                self._update(vals[-w:] if vals else last)
            if not run():
                ended = True
                break
            step += 1
            more(map(call, get))
            if vals[hold - w]:
                held.append((i, self._held_force(np.array(vals[-w:]))))
        self._step = step
        self._row = vals[-w:] if vals else last
        m = len(vals) // w
        if i0 == 0 and m == n:                # (the rows as they were read: no copy)
            raw = np.fromiter(vals, float, m * w).reshape(m, w)
        else:
            raw[i0:i0 + m] = np.fromiter(vals, float, m * w).reshape(m, w)
        for i, force in held:
            raw[i, TRUTH_F] = force
        return (raw[:i0 + m], True) if ended else (raw, False)

    def _settle(self):
        """A script's setup may set the state in its first steps (x151 a velocity, an airship's
        mooring its mass): while the steps from the start are such jumps (for up to SETTLE_S of
        script time), the truth starts after them, not at the jump. Leaves the start row and the
        row after it for ``fly``."""
        from harness.truth import multistep       # numba: a script's setup is checked before it forks
        start, ended = self.fly(1, first=True)
        for _ in range(int(round(SETTLE_S / self.dt))):
            nxt, ended = self.fly(1)
            if ended:
                break
            check = multistep.Continuity()
            both = np.vstack([start, nxt])
            if check.check(both[:, ECI_R], both[:, ECI_V], both[:, ACC_I], self.dt, both[:, Raw.RULE_POS],
                           both[:, Raw.RULE_VEL]) is None:
                self._pending = nxt[0]
                break
            start = nxt
        self._start = start[0]
        self.t0 = self._start[Truth.T]

    def _held_force(self, row):
        """Force (lbs, body axes) whose quotient by the mass is the specific force while JSBSim
        holds the vehicle down: its force totals then are not what accelerates it, so take the
        specific force from the motion, C_i2b a_i minus gravitation (the weight over the mass)."""
        f = self.fdm
        epa = f["position/epa-rad"]
        c, s = np.cos(epa), np.sin(epa)
        tec2b = np.array(f.get_propagate().get_Tec2b())
        a_ec = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ row[ACC_I]
        weight = np.array([f["forces/fbx-weight-lbs"], f["forces/fby-weight-lbs"], f["forces/fbz-weight-lbs"]])
        return row[Raw.MASS] * (tec2b @ a_ec) - weight

    def _update(self, row):
        """Every ap_every steps: the environment's varying wind, then the autopilot, at the state
        of ``row`` (the raw row last read: JSBSim's state now)."""
        if self.env.varies:
            self.env.update(self.fdm, row[T] - self.t0, row[H] * FT_TO_M)
        if self.guidance is not None:
            self._fly(row)

    def steer(self, nav, w_body):
        """Flying on the estimate: the navigator's estimate at JSBSim's time now (layout.Nav9, SI;
        a list of floats) and the body rate the gyros measure (rad/s, body axes), for the
        autopilot's next update."""
        self.estimate = (nav, w_body)

    def _fly(self, row):
        n = self._ap_nodes
        vn, ve = row[VN] * FT_TO_M, row[VE] * FT_TO_M
        agl = n[AP_AGL].get_double_value() * FT_TO_M
        st = State(t=row[T] - self.t0, lat=row[LAT], lon=row[LON], h=row[H] * FT_TO_M,
                   agl=agl, agl_wheels=agl - self.cg_height, phi=row[ROLL], theta=row[PITCH],
                   psi=row[YAW], p=row[WX], q=row[WY], r=row[WZ], climb=-row[VD] * FT_TO_M,
                   speed=n[AP_VC].get_double_value() * KTS_TO_MPS, gs=math.hypot(vn, ve), track=math.atan2(ve, vn),
                   on_ground=n[AP_GEAR].get_double_value() != 0.0)
        gd = self.guidance
        kind = gd.plan[gd.i].kind if 0 <= gd.i < len(gd.plan) else None
        flown = self._on_estimate(st) if self.steered else st
        if agl < 5.0 * FT_TO_M and not gd.on_ground and kind not in Phases.KINDS:
            where = f"the {self.aircraft} hit the ground at t = {st.t:.2f} s, flying {kind or 'the hold after the plan'}"
            if flown is not st:
                raise FlightEnded(st.t, f"{where} on the estimate: its height was {flown.h - st.h:+.0f} m off, its "
                                  f"position {self._off_m(flown, st):.0f} m")
            raise ScenarioError("truth.manoeuvres", f"{where}: air it cannot fly through "
                                "(truth.environment), or autopilot gains "
                                f"that do not hold this aircraft (tune them in aircraft/{self.aircraft}/harness.yaml)")
        cmd, _ = gd.update(flown)
        self._plan_node.set_double_value(float(min(gd.i, len(gd.plan))))
        self._leg_node.set_double_value(float(gd.leg))
        self.monitor.step(st.t, gd, st.phi, st.theta, st.psi, st.h, st.climb, st.speed,
                          -row[FZ] / row[MASS] * LBS_PER_SLUG_TO_MPS2 / G0_MPS2)
        self.last = (st.t, st.h, st.psi)
        for node, value in zip(n[:AP_OUT], self.autopilot.update(cmd, flown)):
            node.set_double_value(value)

    def _on_estimate(self, st):
        """What the autopilot sees flying on the estimate: position, height, velocity and attitude
        from the navigator, body rates from the gyros; airspeed (the pitot), weight on wheels and
        the terrain's height under the aircraft stay the aircraft's own. The truth ``st`` until
        the navigator has a finite estimate."""
        if self.estimate is None or not all(map(math.isfinite, self.estimate[0])):
            self.on_truth_until = st.t
            return st
        (lat, lon, h, vn, ve, vd, phi, theta, psi), (p, q, r) = self.estimate
        agl = st.agl + (h - st.h)
        return State(t=st.t, lat=lat, lon=lon, h=h, agl=agl, agl_wheels=agl - self.cg_height, phi=phi, theta=theta,
                     psi=psi, p=p, q=q, r=r, climb=-vd, speed=st.speed, gs=math.hypot(vn, ve),
                     track=math.atan2(ve, vn), on_ground=st.on_ground)

    @staticmethod
    def _off_m(a, b):
        from harness.truth.ground import Runway
        x, y = Runway(b.lat, b.lon, b.h, 0.0).frame(a.lat, a.lon)
        return math.hypot(x, y)

    def convert(self, raw):
        """Truth rows (layout.Truth, SI) of raw rows (``fly``), in flight order."""
        if raw.shape[0] == 0:
            return np.empty((0, Truth.N + (Air.N if self.air else 0)))
        out = np.empty((raw.shape[0], Truth.N + (Air.N if self.air else 0)))
        # what JSBSim applies over [t_k, t_k+1]: the attitude rule (rectangular Euler by default) on
        # the rates, the velocity rule (Adams-Bashforth 2 by default) on the inertial acceleration,
        # the force seen in the body axes of mid-interval, b_k+1/2, as a rate-integrating sensor would
        effective, _, convert = self._kernels()
        if self._si is None or self._si[0] != self.t0:
            self._si = (self.t0, int(Truth.N), FT_COLS, F_COLS, int(Raw.MASS), LBS_PER_SLUG_TO_MPS2, FT_TO_M,
                        int(Raw.N), AIR_SCALE if self.air else NO_AIR, H_MIN_M)
        bad = convert(np.ascontiguousarray(raw), self._si, effective, int(Truth.FX), int(Truth.WX), int(Raw.RULE_ATT),
                      int(Raw.RULE_VEL), out)
        if bad >= 0:
            where = f"at t = {out[bad, Truth.T]:.2f} s (height {out[bad, Truth.H]:.0f} m)"
            if self.steered and self.on_truth_until < out[bad, Truth.T]:
                raise FlightEnded(float(out[bad, Truth.T]), f"the {self.aircraft}'s flight on the estimate diverged "
                                  f"{where}")
            if self.guidance is not None:       # flown by the autopilot: the plan or the gains
                raise ScenarioError("truth.manoeuvres", f"the {self.aircraft}'s flight diverged {where}: autopilot "
                                    f"gains that do not hold this aircraft (tune them in aircraft/{self.aircraft}/"
                                    "harness.yaml), or a flight plan outside its envelope")
            raise RunError(f"JSBSim truth left the envelope {where}")
        return out

    _si = None

    def _kernels(self):
        """(Effective, Continuity) of this flight, made at the first rows turned into truth: they
        live on the run's side, so that a flight flying ahead never imports numba."""
        if self._conventions is None:
            from harness.truth import multistep
            self._conventions = (multistep.Effective(self.dt), multistep.Continuity(), multistep.convert)
        return self._conventions

    def to_truth(self, raw, ended):
        """Truth rows (``convert``) of raw rows (``fly``) up to the first step JSBSim's equations of
        motion do not explain, and whether the truth ended (the script, or such a step)."""
        raw, ended = self._checked_rows(raw, ended)
        return self.convert(raw), ended

    def fly_period(self, n):
        """Flown on the estimate, for the feed's period kernel (feeds/simulated.py ``periods``):
        ``advance`` without the conversion. n steps' raw rows, checked as ``to_truth`` checks
        them, and whether the truth ended; ``convert_args`` converts them in the kernel."""
        return self._checked_rows(*self.fly(n))

    def _checked_rows(self, raw, ended):
        """``to_truth``'s raw rows, checked (their manoeuvres marked, their legs kept), and
        whether the truth ended."""
        if self.short_steps:
            jumped = self._checked_later(raw, ended)
        else:
            raw, jumped = self._checked(raw)
        self._mark(raw)
        self.leg_rows = raw[:, Raw.LEG]
        return raw, ended or jumped

    def convert_args(self):
        """``convert``'s kernel arguments (multistep._convert: those between raw and out, those
        after out), once the first rows were converted (their arrays change in place);
        ``convert`` itself says what is wrong with rows the kernel finds bad."""
        effective = self._kernels()[0]
        assert effective.hist is not None and self._si is not None
        from harness.truth.multistep import COEF
        return self._si, (int(Truth.FX), int(Truth.WX), int(Raw.RULE_ATT), int(Raw.RULE_VEL), effective.dt, COEF,
                          *effective.hist)

    def _checked_later(self, raw, ended):
        """In short steps (``short_steps``: flown on the estimate, an autopilot period at a time;
        by ArduPilot, an IMU epoch at a time) the equations of
        motion are checked over CHECK_ROWS of them at once (and at the end). A flight the
        autopilot flies has no script to reset it, so a step they do not explain means the
        truth is broken: the flight ends there (errors.FlightEnded), the rows before it kept."""
        self._unchecked.append(raw)
        self._n_unchecked += raw.shape[0]
        if self._n_unchecked >= CHECK_ROWS or ended:
            rows = np.concatenate(self._unchecked)
            self._unchecked, self._n_unchecked = [], 0
            kept, jumped = self._checked(rows)
            if jumped:
                raise FlightEnded(float(rows[kept.shape[0], Truth.T] - self.t0), self.jump_warnings[-1])
        return False

    def _mark(self, raw):
        """Where a manoeuvre begins (the rows' plan column steps): ``marks``, on the run side."""
        if not raw.shape[0] or self.guidance is None:
            return
        plan = raw[:, Raw.PLAN]
        if plan[0] == self._plan_seen == plan[-1]:       # the plan only moves on: nothing began in between
            return
        for j in np.flatnonzero(np.diff(np.concatenate([[self._plan_seen], plan])) != 0):
            i = int(plan[j])
            if 0 <= i <= len(self.spec.manoeuvres):        # the plan's length: it is done
                self.marks.append((float(raw[j, Truth.T] - self.t0), i))
        self._plan_seen = plan[-1]

    def _checked(self, raw):
        """raw up to the first step that JSBSim's equations of motion do not explain (and whether
        one was found); refuses integrators the conventions do not reproduce."""
        from harness.truth import multistep
        for col, what in ((Raw.RULE_VEL, "rate/translational"), (Raw.RULE_ATT, "position/rotational")):
            rules = raw[:, col]
            if rules.size and int(rules[0]) in multistep.RULES and (rules == rules[0]).all():
                continue                            # (the common case, without np.unique's cost)
            for kind in np.unique(rules):
                if int(kind) not in multistep.RULES:
                    raise ScenarioError("truth.script", f"the script selects {multistep.rule_name(kind)} for "
                                        f"simulation/integrator/{what}; the truth conventions reproduce "
                                        f"{', '.join(str(i) for i in multistep.RULES)} only")
        jump = self._kernels()[1].check(raw[:, ECI_R], raw[:, ECI_V], raw[:, ACC_I], self.dt,
                                     raw[:, Raw.RULE_POS], raw[:, Raw.RULE_VEL])
        if jump is None:
            self._rows_out += raw.shape[0]
            self._last_raw = raw[-1].copy() if raw.shape[0] else self._last_raw
            return raw, False
        i, dr, dv = jump
        before = raw[i - 1] if i > 0 else self._last_raw
        t = before[Truth.T] - self.t0 + self.dt          # a reset also resets JSBSim's clock
        moved = np.linalg.norm(raw[i, CG] - before[CG]) * IN_TO_M
        if moved > CG_MOVE_M and abs(moved - dr) < 0.1 * dr and dv < multistep.JUMP_VELOCITY_MPS:
            cause = f"its centre of gravity moved {moved:.3g} m in that step (a mass change)"
        elif self.state_events:
            cause = "the script's events that can do this: " + ", ".join(self.state_events)
        else:
            cause = "a re-trim, a reset or a script setting the state"
        msg = (f"truth ends at t = {t:.2f} s (script time {t + self.t0:.2f} s): the state stepped outside "
               "JSBSim's equations of motion "
               f"({dr:.3g} m in position, {dv:.3g} m/s in velocity beyond the integrator's step); {cause}")
        if self._rows_out + i < 2:
            raise ScenarioError("truth.script", msg.replace("truth ends at", "no truth: at", 1))
        self.jump_warnings.append(msg)
        return raw[:i], True

    def warnings(self):
        """Where the flight was not what was asked (truth/monitor.py) and where the truth ended
        early; call once, at the end."""
        if self._n_unchecked:
            try:
                self._checked_later(np.empty((0, self.width)), True)
            except FlightEnded:              # the last rows: the warning says where the truth broke
                pass
        if self.monitor is None or self.last is None:
            return list(self.jump_warnings)
        return list(self.jump_warnings) + self.monitor.finish(*self.last)

    def initial_row(self):
        raw, _ = self.fly(1, first=True)
        return self.to_truth(raw, False)[0]

    def advance(self, n):
        """The next ``n`` truth rows (fewer, with ``ended`` True, when a script ends or the truth
        steps outside the equations of motion)."""
        return self.to_truth(*self.fly(n))
