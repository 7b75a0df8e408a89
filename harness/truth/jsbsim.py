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

import os
import re
import tempfile
from pathlib import Path

import numpy as np

from harness.errors import RunError, ScenarioError
from harness.layout import TRUTH_F, TRUTH_W, Truth
from harness.specs import FlightSpec
from harness.truth import aircraft as aircraft_db
from harness.truth.autopilot import Autopilot, Guidance
from harness.truth.monitor import FlightMonitor
from harness.units import FT_TO_M, KTS_TO_MPS, LBF_TO_N, RAD_TO_DEG, SLUG_TO_KG

os.environ.setdefault("JSBSIM_DEBUG", "0")
import jsbsim  # noqa: E402

# read after every step, in the truth record's order (layout.Truth), then the mass: the raw row
READ = ["simulation/sim-time-sec", "position/lat-geod-rad", "position/long-gc-rad", "position/geod-alt-ft",
        "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
        "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
        "velocities/pi-rad_sec", "velocities/qi-rad_sec", "velocities/ri-rad_sec",
        "forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs",
        "inertia/mass-slugs"]
RAW_MASS = Truth.N                 # the mass column after the record's own
FT_COLUMNS = [Truth.H, Truth.VN, Truth.VE, Truth.VD]
LBS_PER_SLUG_TO_MPS2 = LBF_TO_N / SLUG_TO_KG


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
        _OUTPUT_DIR.append(tempfile.TemporaryDirectory(prefix="harness-jsbsim-"))
    return _OUTPUT_DIR[0].name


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


def resolve_script(script, scenario_dir):
    """A script path relative to the scenario file, else one bundled with jsbsim."""
    cands = [Path(script)] if Path(script).is_absolute() else \
        [Path(scenario_dir) / script, root_dir() / script, root_dir() / "scripts" / script]
    for c in cands:
        if c.is_file():
            return c.resolve()
    return None


def _script_trims(path):
    text = Path(path).read_text(errors="replace")
    return re.search(r"do_simple_trim|simulation/do_trim", text) is not None


class JsbsimTruth:
    """Flies a FlightSpec in JSBSim; ``initial_row()`` then ``advance(n)`` give truth rows."""

    def __init__(self, spec: FlightSpec):
        self.spec = spec
        self.guidance = self.autopilot = self.monitor = None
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
            self.aircraft = self.fdm.get_aircraft().get_aircraft_name() if hasattr(self.fdm, "get_aircraft") else "?"
            if _script_trims(spath):
                for _ in range(int(60.0 / dt)):
                    if self.fdm["simulation/trim-completed"] >= 1:
                        break
                    if not self.fdm.run():
                        break
                else:
                    raise RunError(f"{spath.name}: trim did not complete within 60 s of script time")
            self.t0 = self.fdm["simulation/sim-time-sec"]
            self.script = spath
            self.info = aircraft_db.find(self.aircraft, root_dir(), spec.search_dir)
            self.description = f"JSBSim script {spath.name}"
        else:
            info = aircraft_db.find(spec.aircraft, root_dir(), spec.search_dir)
            if info is None:
                names = aircraft_db.bundled_aircraft(root_dir())
                raise ScenarioError("truth.aircraft", f"unknown aircraft {spec.aircraft!r}; allowed: "
                                    f"{', '.join(names)} (or a JSBSim folder in aircraft/)")
            self.info = info
            self.fdm = new_fdm(info.model_dir)
            if not self.fdm.load_model(spec.aircraft):
                raise ScenarioError("truth.aircraft", f"JSBSim could not load {spec.aircraft!r}")
            self.rate_hz = spec.rate_hz
            self.fdm.set_dt(1.0 / spec.rate_hz)
            f = self.fdm
            # JSBSim's initial conditions take degrees, feet and knots
            f["ic/lat-geod-deg"] = spec.lat * RAD_TO_DEG
            f["ic/long-gc-deg"] = spec.lon * RAD_TO_DEG
            f["ic/psi-true-deg"] = spec.heading * RAD_TO_DEG
            f["ic/vc-kts"] = spec.speed / KTS_TO_MPS
            f["ic/gamma-deg"] = 0.0
            # ic/geod-alt-ft does not take; h-sl-ft does, so correct it to the ellipsoidal height
            h_sl_ft = spec.alt / FT_TO_M
            for _ in range(2):
                f["ic/h-sl-ft"] = h_sl_ft
                f.run_ic()
                h_sl_ft += spec.alt / FT_TO_M - f["position/geod-alt-ft"]
            f["propulsion/set-running"] = -1
            try:
                f["simulation/do_simple_trim"] = 1
            except Exception as e:  # jsbsim.TrimFailureError
                raise ScenarioError("truth.initial", f"{spec.aircraft} does not trim at {spec.alt:g} m, "
                                    f"{spec.speed / KTS_TO_MPS:g} kts ({type(e).__name__})") from None
            self.t0 = f["simulation/sim-time-sec"]
            self.aircraft = spec.aircraft
            self.script = None
            g = info.gains
            self.ap_every = max(1, int(round(spec.rate_hz / spec.autopilot_hz)))
            self.guidance = Guidance(spec.manoeuvres, g, f["attitude/psi-rad"], f["position/geod-alt-ft"] * FT_TO_M)
            self.autopilot = Autopilot(g, self.ap_every / spec.rate_hz, f["attitude/theta-rad"],
                                       f["fcs/elevator-cmd-norm"], f["fcs/throttle-cmd-norm"],
                                       f["velocities/vc-kts"] * KTS_TO_MPS)
            self.description = f"JSBSim {spec.aircraft}, {len(spec.manoeuvres)} manoeuvres"
            self.monitor = FlightMonitor(spec.aircraft, info.stall_speed_kts, f["velocities/vc-kts"] * KTS_TO_MPS)
        # IMU and GNSS antenna positions from the CG (body axes, m): the aircraft's harness.yaml
        self.lever_arms = ((self.info.imu_lever_arm_m, self.info.gnss_lever_arm_m) if self.info is not None
                           else ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        pm = self.fdm.get_property_manager()
        self._nodes = [pm.get_node(n, False) for n in READ]
        self._get = [n.get_double_value for n in self._nodes]
        ap = ["fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm", "fcs/throttle-cmd-norm",
              "velocities/vc-kts", "position/h-agl-ft"]
        self._ap_nodes = [pm.get_node(n, False) for n in ap]
        self._step = 0
        self._prev = None           # previous raw row (omega, f) for the AB2 effective force
        self.dt = 1.0 / self.rate_hz

    def fly(self, n, first=False):
        """n JSBSim steps (none with ``first``: the state as it is); raw rows in READ's order
        (JSBSim's units, t0 not yet removed), and whether a script ended."""
        raw = np.empty((n, len(READ)))
        run = self.fdm.run
        get = self._get
        ap_every = self.ap_every if self.guidance is not None else 0
        step = self._step
        for i in range(n):
            if not first:
                if ap_every and step % ap_every == 0:
                    self._step = step
                    self._fly()
                if not run():
                    self._step = step
                    return raw[:i], True
                step += 1
            raw[i] = [f() for f in get]
        self._step = step
        return raw, False

    def _fly(self):
        g = self._get
        phi, theta, psi = g[Truth.ROLL](), g[Truth.PITCH](), g[Truth.YAW]()
        alt = g[Truth.H]() * FT_TO_M
        t = g[Truth.T]() - self.t0
        if self._ap_nodes[5].get_double_value() < 5.0:     # CG within 5 ft of the terrain
            raise RunError(f"the aircraft hit the ground at t = {t:.2f} s (flight plan below terrain?)")
        bank_cmd, climb_cmd, _ = self.guidance.update(t, psi, alt, phi)
        n = self._ap_nodes
        climb, speed = -g[Truth.VD]() * FT_TO_M, n[4].get_double_value() * KTS_TO_MPS
        self.monitor.step(t, self.guidance, phi, theta, psi, alt, climb, speed)
        self.last = (t, alt, psi)
        ail, elev, rud, thr = self.autopilot.update(bank_cmd, climb_cmd, phi, theta, g[Truth.WX](), g[Truth.WY](),
                                                    g[Truth.WZ](), climb, speed)
        n[0].set_double_value(ail)
        n[1].set_double_value(elev)
        n[2].set_double_value(rud)
        n[3].set_double_value(thr)

    def convert(self, raw):
        """Truth rows (layout.Truth, SI) of raw rows (``fly``), in flight order."""
        if raw.shape[0] == 0:
            return np.empty((0, Truth.N))
        out = raw[:, :Truth.N].copy()
        out[:, Truth.T] -= self.t0
        out[:, FT_COLUMNS] *= FT_TO_M
        out[:, TRUTH_F] = raw[:, TRUTH_F] / raw[:, RAW_MASS:RAW_MASS + 1] * LBS_PER_SLUG_TO_MPS2
        if not np.all(np.isfinite(out)) or np.any(out[:, Truth.H] < -500.0):
            bad = np.argmax(~np.all(np.isfinite(out), axis=1) | (out[:, Truth.H] < -500.0))
            raise RunError(f"JSBSim truth left the envelope at t = {out[bad, Truth.T]:.2f} s "
                           f"(height {out[bad, Truth.H]:.0f} m)")
        # effective specific force over [t_k, t_k+1]: AB2 on the inertial acceleration
        f = out[:, TRUTH_F].copy()
        w = out[:, TRUTH_W]
        prev_f = np.empty_like(f)
        prev_w = np.empty_like(w)
        if self._prev is None:
            prev_f[0], prev_w[0] = f[0], 0.0
        else:
            prev_w[0], prev_f[0] = self._prev
        prev_f[1:], prev_w[1:] = f[:-1], w[:-1]
        rot = np.cross(prev_w * self.dt, prev_f)         # f_{k-1} resolved in b_k: f - (w dt) x f
        f_eff = 1.5 * f - 0.5 * (prev_f - rot)          # resolved in b_k
        # a rate-integrating sensor sees it in the body axes of mid-interval, b_k+1/2
        out[:, TRUTH_F] = f_eff - np.cross(0.5 * w * self.dt, f_eff)
        # rectangular Euler on the quaternion, then normalisation, turns the body by
        # 2 atan(|w| dt / 2) about w in one step: give the rate that turns it by exactly that
        wn = np.linalg.norm(w, axis=1)
        x = wn * self.dt
        scale = np.ones_like(wn)
        big = x > 1e-9
        scale[big] = 2.0 * np.arctan(0.5 * x[big]) / x[big]
        out[:, TRUTH_W] = w * scale[:, None]
        self._prev = (w[-1].copy(), f[-1].copy())
        return out

    def warnings(self):
        """Where the flight was not what was asked (truth/monitor.py); call once, at the end."""
        if self.monitor is None or self.last is None:
            return []
        return self.monitor.finish(*self.last)

    def initial_row(self):
        raw, _ = self.fly(1, first=True)
        return self.convert(raw)

    def advance(self, n):
        """The next ``n`` truth rows (fewer, with ``ended`` True, when a script ends)."""
        raw, ended = self.fly(n)
        return self.convert(raw), ended
