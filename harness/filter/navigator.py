"""Navigators: what turns a feed's chunks into an estimate. The free INS and the INS/GNSS EKF
here; a user's own through filter/plugin.py. A navigator never opens a file and never reads a
scenario key: it gets its spec records and the chunks.

Every navigator starts the same way (``filter.init``):
- ``truth``: from the truth at epoch 0 plus errors drawn from ``initial_sigma`` (a filter; the
  free INS starts from the truth itself), or the set ``initial_att_error_deg``;
- ``gnss``: position and velocity from the first valid fix (moved from the antenna to the
  IMU), attitude from the truth plus a drawn or set error;
- ``align``: no truth at all: roll and pitch levelled from the accelerometers (at rest if the
  vehicle stands, else over the last second), heading from the GNSS course of the first fix
  faster than ``align_speed_mps``, position and velocity from that fix.
Until it has started (no valid fix yet, not moving yet) a navigator reports NaN.
"""
from __future__ import annotations

import math
import time
from collections import namedtuple
from dataclasses import dataclass
from typing import Optional

import numpy as np

from harness.errors import ScenarioError
from harness.filter import ekf, smoother
from harness.filter.align import Aligner, RestDetector
from harness.filter.states import (MAX_EVENTS, MODELS, MP_CHANNELS, Acc, AidCfg, AidState, Aiding, Est, Event, Idx, Lp,
                                   Stat)
from harness.filter.tuning import tuning
from harness.integrity import chi2_gate  # (plugin.py and build.py take the gate from here too)
from harness.ins import earth, mechanization
from harness.layout import (ATT, FIX_R_POS, FIX_R_VEL, FIX_VEL, POS, VEL, Aid, AidOut, Err9, Fill, Fix, Innov, Integ,
                            Nav9, Raw, Recovery)
from harness.units import DPH_TO_RADPS, UG_TO_MPS2

# initial 1-sigma position and velocity errors when the filter starts from truth plus an error
TRUTH_INIT_SIGMA_POS = np.array([2.0, 2.0, 3.0])
TRUTH_INIT_SIGMA_VEL = np.array([0.1, 0.1, 0.1])
ZUPT_SIGMA_MPS = 0.02          # zero-velocity update: 1-sigma of "at rest"
ZUPT_HZ = 10.0
CLOCK_SIGMA_M, CLOCK_DRIFT_SIGMA_MPS = 30.0, 1.0     # the clock states' initial 1-sigma around the receiver's
BARO_SIGMA_MIN_M, BARO_RW_MIN, HEADING_SIGMA_MIN_RAD = 0.01, 1e-3, 1e-4   # floors of what the aiding believes
EVENTS_LISTED = 20             # recoveries listed in summary.json (all are counted)
NEVER = 1e30                   # a run of rejections that never forces an update (aids, zero velocity)
_PROPAGATE_US = {}             # model -> microseconds per propagation, measured once per process
EXCLUDED_MASK = 9.0            # a satellite solution separation left out: not measured, to the kernel's copy of raw


Scratch = namedtuple("Scratch", "no_rows aid_out innov zupt")      # EkfNavigator._scratch
TIME_SHORT = 16                  # of chunks shorter than this (epochs), one in so many is timed (step_us)


@dataclass
class Estimate:
    """A navigator's report for the epochs of a chunk."""
    nav: np.ndarray                    # (c, Nav9) SI; NaN rows before the start
    P9: Optional[np.ndarray] = None    # (c, 9, 9) covariance of dr (NED m), dv (NED m/s), psi (rad)
    innov: Optional[np.ndarray] = None   # (m, layout.Innov) one row per fix of the chunk
    nodes: Optional[np.ndarray] = None   # smoother.node_dtype records of the chunk (filter.smoother: rts)
    aid: Optional[np.ndarray] = None     # (c, layout.AidOut) the aiding states, with filter.aiding
    integrity: Optional[np.ndarray] = None   # (e, layout.Integ) the filter's integrity monitor, per fix epoch


class Navigator:
    """The parts every built-in navigator shares: the INS front end, the start, ZUPT detection
    and CPU timing of the navigation itself (after the first chunk, which warms it up)."""

    uses_draws = False

    def __init__(self, spec, ins, frontend, dt, lever, rng):
        self.spec, self.ins, self.frontend, self.dt = spec, ins, frontend, dt
        self.lever = np.asarray(lever, float)      # antenna from the IMU, body axes, m
        self.rng = rng
        self.gravity = ins.gravity_model
        self.started = False
        self.t_start = 0.0
        self.aligner = None
        self.init_desc = None
        self.cpu = 0.0
        self.steps = 0
        self.chunks_seen = 0

    # ------------------------------------------------------------ the start
    def start(self, init):
        self.w0 = self.frontend.to_body(init.w)
        self.f0 = self.frontend.to_body(init.f)
        mode = self.spec.init
        if mode == "align":
            pw = pf = None
            if init.preroll_f is not None and len(init.preroll_f):
                pw, pf = self.frontend.apply(init.preroll_w * self.dt, init.preroll_f * self.dt)
                pw, pf = pw / self.dt, pf / self.dt
            field = None
            if init.mag_b is not None:
                from harness.sensors.magfield import EarthField
                field = EarthField(self.spec.aiding.mag_year)
            self.aligner = Aligner(self.dt, self.spec.align_speed, preroll_w=pw, preroll_f=pf, mag_b=init.mag_b,
                                   field=field)
        if mode == "truth":
            if not np.isfinite(init.truth).all():
                raise ScenarioError("filter.init", "'truth' needs a full reference state (with attitude) at the "
                                    "first epoch; allowed here: align")
            self._begin(None, init.truth, self.w0)
        elif init.fix is not None and self._ready(init.fix):
            self._begin(init.fix, init.truth, self.w0)
        return self._report_start()

    def _ready(self, fix):
        return self.aligner.ready(fix) if self.aligner is not None else fix[Fix.VALID] > 0.5

    def _begin(self, fix, truth9, w_b):
        """Set the initial state from a fix and/or the truth at this epoch."""
        fs = self.spec
        sa = fs.initial_sigma_att
        if self.aligner is not None:
            C_est = mechanization.dcm_from_euler(*self.aligner.attitude(fix))
            self.init_desc = "align: levelled, heading from the " + (
                "GNSS course" if self.aligner.mag_b is None else "magnetometer")
        else:
            if not np.isfinite(truth9[ATT]).all():
                raise ScenarioError("filter.init", f"'{fs.init}' takes the attitude from truth, which has none here; "
                                    "allowed: align")
            if fs.initial_att_error is not None:
                e_att = fs.initial_att_error
            elif self.uses_draws:
                e_att = self.rng.standard_normal(3) * sa
            else:
                e_att = np.zeros(3)
            R = np.empty((3, 3))
            mechanization.rodrigues(-e_att[0], -e_att[1], -e_att[2], R)
            C_est = R @ mechanization.dcm_from_euler(*truth9[ATT])   # (I - [psi]) C_true
        if fix is not None:
            sp = fs.initial_sigma_pos if fs.initial_sigma_pos is not None else np.sqrt(fix[FIX_R_POS])
            sv = fs.initial_sigma_vel if fs.initial_sigma_vel is not None else np.sqrt(fix[FIX_R_VEL])
            lat0, h0 = fix[Fix.LAT], fix[Fix.H]
            r_n, r_e = earth.radii_vec(lat0)
            dn, de, dd = C_est @ self.lever      # the fix is at the antenna: move it to the IMU
            lat, lon, h = lat0 - dn / (r_n + h0), fix[Fix.LON] - de / ((r_e + h0) * np.cos(lat0)), h0 + dd
            vel = fix[FIX_VEL] - C_est @ np.cross(w_b, self.lever)
            self.init_desc = self.init_desc or "first GNSS fix"
        else:
            sp = fs.initial_sigma_pos if fs.initial_sigma_pos is not None else TRUTH_INIT_SIGMA_POS
            sv = fs.initial_sigma_vel if fs.initial_sigma_vel is not None else TRUTH_INIT_SIGMA_VEL
            lat0, h0 = truth9[Nav9.LAT], truth9[Nav9.H]
            r_n, r_e = earth.radii_vec(lat0)
            e0 = self.rng.standard_normal(6) * np.concatenate([sp, sv]) if self.uses_draws else np.zeros(6)
            dn, de, dd = e0[POS]                 # drawn position (NED) then velocity errors
            lat, lon, h = lat0 + dn / (r_n + h0), truth9[Nav9.LON] + de / ((r_e + h0) * np.cos(lat0)), h0 - dd
            vel = truth9[Nav9.VN:Nav9.VD + 1] + e0[VEL]
            self.init_desc = "truth plus drawn error" if self.uses_draws else "truth"
        self.nav = mechanization.new_nav(lat, lon, h, vel, C_est)
        self.started = True
        self.on_start(sp, sv, sa)

    def on_start(self, sp, sv, sa):
        """Hook: a filter sets its covariance here."""

    def _report_start(self):
        nav = np.full((1, Nav9.N), np.nan)
        P9 = np.full((1, Err9.SIZE, Err9.SIZE), np.nan) if self.has_covariance else None
        if self.started:
            self._write_start(nav, P9, 0)
        return Estimate(nav=nav, P9=P9)

    has_covariance = False

    def _write_start(self, nav, P9, j):
        mechanization.write_nav_row(self.nav, nav, j)

    # ------------------------------------------------------------ per chunk
    def step(self, chunk, out=None):
        """The estimate at the chunk's epochs (written into ``out``, arrays for its nav and P9,
        where given: the lockstep's buffers)."""
        dth, dv = self.frontend.apply(chunk.dtheta, chunk.dv)
        self._see(chunk, dth, dv)
        c = chunk.size
        if out is not None:
            nav, P9 = out
            if not (self.started and self.writes_every_row):
                nav.fill(np.nan)
                if P9 is not None:
                    P9.fill(np.nan)
        elif self.started and self.writes_every_row:
            nav = np.empty((c, Nav9.N))
            P9 = np.empty((c, Err9.SIZE, Err9.SIZE)) if self.has_covariance else None
        else:
            nav = np.full((c, Nav9.N), np.nan)
            P9 = np.full((c, Err9.SIZE, Err9.SIZE), np.nan) if self.has_covariance else None
        innov = self._innov_rows(chunk)
        lo = 0
        if not self.started:
            j = self._start_in(chunk, dth, dv)
            if j is None:
                return Estimate(nav=nav, P9=P9, innov=innov)
            self._write_start(nav, P9, j)
            lo = j + 1
        if lo < c:
            # the CPU a step takes: of every chunk but the first (it warms the kernels up), of one
            # in TIME_SHORT of the lockstep's short ones (the clock costs a system call)
            timed = self.chunks_seen and (c >= TIME_SHORT or self.chunks_seen % TIME_SHORT == 0)
            if timed:
                t0 = time.thread_time()
            if lo:
                dth, dv = dth[lo:], dv[lo:]
            self._navigate(chunk, np.ascontiguousarray(dth), np.ascontiguousarray(dv), lo, nav, P9, innov)
            if timed:
                self.cpu += time.thread_time() - t0
                self.steps += c - lo
            self.chunks_seen += 1
        return Estimate(nav=nav, P9=P9, innov=innov)

    writes_every_row = False      # whether _navigate writes every row of nav and P9 (then not filled first)

    def _see(self, chunk, dth, dv):
        """Hook: every chunk's compensated body-axis increments, before the start too."""

    def _start_in(self, chunk, dth, dv):
        """Start at the first fix of the chunk the navigator can start from; returns its epoch
        (index in the chunk) or None. The aligner sees every sample up to there."""
        done = 0
        for j in np.flatnonzero(chunk.fix_at >= 0):
            if self.aligner is not None:
                self.aligner.add(dth[done:j + 1] / self.dt, dv[done:j + 1] / self.dt)
                done = j + 1
            fix = chunk.fixes[chunk.fix_at[j]]
            if self._ready(fix):
                self.t_start = float(chunk.t[j])
                self._begin(fix, chunk.truth[j], dth[j] / self.dt)
                return int(j)
        if self.aligner is not None:
            self.aligner.add(dth[done:] / self.dt, dv[done:] / self.dt)
        return None

    _no_innov = np.empty((0, Innov.N))

    @staticmethod
    def _innov_rows(chunk):
        if not len(chunk.fixes):
            return Navigator._no_innov
        innov = np.full((len(chunk.fixes), Innov.N), np.nan)
        innov[:, Innov.T] = chunk.fixes[:, Fix.T]
        innov[:, Innov.USED] = innov[:, Innov.FORCED] = 0.0
        return innov

    def summary(self):
        return {}

    def not_started(self):
        """The error when a whole run gave nothing to start from."""
        if self.spec.init == "align":
            return ScenarioError("filter.init", f"'align': the GNSS speed never exceeded {self.spec.align_speed:g} m/s "
                                 "(filter.align_speed_mps); nothing to take the heading from; allowed: gnss, truth")
        return ScenarioError("filter.init", f"'{self.spec.init}': no valid GNSS fix in the whole run to start from; "
                             "allowed: truth")

    def step_us(self):
        return round(1e6 * self.cpu / self.steps, 3) if self.steps else None


class Channels:
    """The receiver's satellites on the filter's multipath channels (its MP_CHANNELS states):
    a satellite keeps its channel while it has rows (above the horizon, masked or not); one that
    set frees it; a new one takes the lowest free channel and starts its state afresh. With no
    channel free a satellite's multipath is believed as noise."""

    def __init__(self, n):
        self.of = {}                      # PRN -> channel
        self.free = list(range(n))

    def assign(self, raw, first, count):
        """(channel per raw row, -1 none; whether the satellite is new on it) of a chunk's fixes."""
        ch = np.full(len(raw), -1, np.int64)
        fresh = np.zeros(len(raw), np.bool_)
        for f, c in zip(first, count):
            rows = range(int(f), int(f + c))
            prns = {int(raw[q, Raw.PRN]) for q in rows}
            for prn in [p for p in self.of if p not in prns]:
                self.free.append(self.of.pop(prn))
            self.free.sort()
            for q in rows:
                prn = int(raw[q, Raw.PRN])
                if prn not in self.of and self.free:
                    self.of[prn] = self.free.pop(0)
                    fresh[q] = True
                ch[q] = self.of.get(prn, -1)
        return ch, fresh


class FreeInertial(Navigator):
    """The strapdown INS alone."""

    def _navigate(self, chunk, dth, dv, lo, nav, P9, innov):
        mechanization.run_free(self.nav, dth, dv, self.dt, self.gravity, nav[lo:])


class EkfNavigator(Navigator):
    """The closed-loop INS/GNSS error-state EKF (filter/ekf.py), loosely coupled."""

    uses_draws = True
    has_covariance = True

    def __init__(self, spec, ins, frontend, dt, lever, rng, belief, cg=(0.0, 0.0, 0.0)):
        super().__init__(spec, ins, frontend, dt, lever, rng)
        model, self.nx = MODELS[spec.model]
        self.model = int(model)            # a plain int: numba types an IntEnum argument slowly (130 us a call)
        self._aiding(spec.aiding, np.asarray(cg, float))
        self.tight = spec.coupling == "tight"
        if self.tight:                             # the receiver clock: bias, drift (AidState.CLOCK)
            self.aid_idx[AidState.CLOCK] = self.nx
            self.aid_sigma += [CLOCK_SIGMA_M, CLOCK_DRIFT_SIGMA_MPS]
            self.nx += 2
            self.aid_cfg[AidCfg.Q_CLOCK_BIAS] = max(spec.clock_noise[0], 1e-3) ** 2
            self.aid_cfg[AidCfg.Q_CLOCK_DRIFT] = max(spec.clock_noise[1], 1e-4) ** 2
            self.aid_cfg[AidCfg.GATE_SAT] = chi2_gate(2)
        # filter.integrity innovation: each satellite's pseudorange and rate tested at the requirement's p_fa
        self.monitor = self.tight and spec.integrity == "innovation"
        if self.monitor:
            self.aid_cfg[AidCfg.GATE_SAT] = chi2_gate(2, 1.0 - spec.p_fa)
        self.mp_var = np.zeros(MP_CHANNELS)        # each multipath channel's variance (AidState.MULTIPATH)
        self.channels = None
        if spec.multipath_tau is not None:         # the receiver's multipath as Gauss-Markov states per channel
            self.aid_idx[AidState.MULTIPATH] = self.nx
            self.aid_sigma += [0.0] * MP_CHANNELS   # each starts when a satellite takes its channel
            self.nx += MP_CHANNELS
            self.aid_cfg[AidCfg.MP_TAU] = spec.multipath_tau
            self.channels = Channels(MP_CHANNELS)
        self.ss, self._ss_rows = None, []   # filter.integrity solution_separation: the sub-filters (filter/separation.py)
        if self.tight and spec.integrity == "solution_separation":
            from harness.filter.separation import SolutionSeparation
            self.ss = SolutionSeparation(self.nx, spec.p_fa, spec.p_md)
        self.tune = tuning(belief, ins.compensation, self.model, dt, spec.q_scale, spec.bias_tau)
        prop_hz = spec.propagation_hz or 1.0 / dt
        self.prop_every = max(1, int(round(1.0 / (dt * prop_hz))))
        self.use_vel = spec.use_velocity
        self.gate = chi2_gate(6 if self.use_vel else 3)
        self.stats = np.zeros(Stat.N)
        self.stats[Stat.MAX_IN_A_ROW] = float(spec.gate_max_rejections)
        self.events = np.zeros((MAX_EVENTS, Event.N))   # the recoveries from runs of rejections (states.Event)
        self.zstats = np.zeros(Stat.N)             # the same for zero-velocity updates (gated, never forced)
        self.zstats[Stat.MAX_IN_A_ROW] = NEVER
        self.zupt_gate = chi2_gate(3)
        self.acc = np.zeros(Acc.N)
        self.xb = np.zeros(Est.N)
        self.rest = RestDetector(dt) if spec.zupt else None
        self.zupt_every = max(1, int(round(1.0 / (ZUPT_HZ * dt))))
        self.smooth = spec.smoother == "rts"
        self.node_every = max(1, int(round(smoother.NODE_EVERY_S / dt)))
        self.phi_acc = np.eye(self.nx)
        self.nodes = None                          # the start's node, until a chunk reports it
        self._no_nodes = np.full(1, -1, np.int64), np.zeros((1, 1)), np.zeros((1, 1, 1))
        self._scratches = {}

    def _aiding(self, a, cg):
        """The aiding states after the model's (states.AidState), the updates' settings
        (states.AidCfg) and counters (states.Aiding); ``cg``: the CG (the aiding sensors) from
        the IMU, body axes, m."""
        self.aid = a
        self.nx_model = self.nx
        self.aid_idx = np.full(AidState.N, -1, np.int64)
        self.aid_sigma = []
        if a.baro and a.baro_bias_state:
            self.aid_idx[AidState.BARO] = self.nx
            self.aid_sigma.append(a.baro_bias_sigma)
            self.nx += 1
        if a.airspeed:
            self.aid_idx[AidState.WIND] = self.nx
            self.aid_sigma += [a.wind_sigma, a.wind_sigma]
            self.nx += 2
        cfg = np.zeros(AidCfg.N)
        cfg[AidCfg.VAR_TAS] = a.tas_sigma ** 2
        cfg[AidCfg.Q_WIND] = a.wind_rw ** 2
        cfg[AidCfg.VAR_ALPHA], cfg[AidCfg.VAR_BETA] = a.alpha_sigma ** 2, a.beta_sigma ** 2
        cfg[AidCfg.GATE] = chi2_gate(1)
        cfg[AidCfg.GATE_AIR] = chi2_gate(3)
        cfg[AidCfg.CG_X:AidCfg.CG_Z + 1] = cg
        from harness.sensors.aiding import AIRSPEED_MIN_MPS
        cfg[AidCfg.TAS_MIN] = AIRSPEED_MIN_MPS
        self.aid_cfg = cfg
        self.astats = np.zeros((Aiding.N, Stat.N))
        # an aid is gated and never forced: one that disagrees is refused however long it does so (a
        # filter lost in an outage is found again by GNSS, not pulled by an aid it no longer believes)
        self.astats[:, Stat.MAX_IN_A_ROW] = NEVER
        self.field = None
        if a.mag:
            from harness.sensors.magfield import EarthField
            self.field = EarthField(a.mag_year)
        # which columns of a chunk's aid table this filter takes (the others are NaN to it)
        self.aid_cols = [c for c, on in ((Aid.BARO_ALT, a.baro), (Aid.MAG_X, a.mag), (Aid.MAG_Y, a.mag),
                                         (Aid.MAG_Z, a.mag), (Aid.TAS, a.airspeed),
                                         (Aid.ALPHA, a.airspeed and a.vanes), (Aid.BETA, a.airspeed and a.vanes)) if on]

    def _aid_noise_here(self):
        """The aiding updates' variances where the filter starts: the baro's pressure noise in
        metres through the standard air's density at this height (dh = dp / (rho g)), the
        magnetometer's in heading through the field's horizontal part here (plus its
        misalignment); the baro bias's random walk from the baro's drift likewise."""
        from harness.sensors import atmosphere
        a, cfg, N = self.aid, self.aid_cfg, mechanization.Nav
        T, p = atmosphere.temperature_pressure(self.nav[N.H])
        m_per_pa = 1.0 / (float(atmosphere.density(T, p)) * atmosphere.G0)
        cfg[AidCfg.VAR_BARO] = max(a.baro_noise_pa * m_per_pa, BARO_SIGMA_MIN_M) ** 2
        rw = a.baro_bias_rw if a.baro_bias_rw is not None else max(a.baro_drift_rw_pa * m_per_pa, BARO_RW_MIN)
        cfg[AidCfg.Q_BARO] = rw ** 2
        if self.field is not None:
            n, e, _ = self.field.at(self.nav[N.LAT], self.nav[N.LON], self.nav[N.H])
            s = a.heading_sigma if a.heading_sigma is not None else a.mag_noise / math.hypot(n, e) + a.mag_misalignment
            cfg[AidCfg.VAR_HEADING] = max(s, HEADING_SIGMA_MIN_RAD) ** 2

    def on_start(self, sp, sv, sa):
        if self.aid.any:
            self._aid_noise_here()
        if self.tight and self._fix0 is not None and np.isfinite(self._fix0[Fix.CLOCK_BIAS]):
            self.xb[Est.CLOCK], self.xb[Est.CLOCK + 1] = self._fix0[Fix.CLOCK_BIAS], self._fix0[Fix.CLOCK_DRIFT]
        sig = np.concatenate([sp, sv, sa, self.tune.sensor_sigma])[:self.nx_model]
        self.P = np.diag(np.concatenate([sig, self.aid_sigma]) ** 2)
        self.f_lp = np.zeros(Lp.N)
        self.f_lp[Lp.F_BODY_SLOW:Lp.F_BODY_SLOW + 3] = self.f0
        self.f_lp[Lp.F_NAV_FAST:Lp.F_NAV_FAST + 3] = mechanization.attitude(self.nav) @ self.f0
        if self.ss is not None:
            self.ss.start(self.P)

    def _write_start(self, nav, P9, j):
        mechanization.write_nav_row(self.nav, nav, j)
        P9[j] = self.P[Idx.NAV, Idx.NAV]
        if self.smooth:                            # the first node: the initial covariance, nothing fed back
            self.nodes = np.zeros(1, smoother.node_dtype(self.nx))
            self.nodes["k"] = self.k_first + j
            self.nodes["p_prior"] = self.nodes["p_post"] = self.P
            self.nodes["phi"] = np.eye(self.nx)

    def start(self, init):
        self.k_first = 0
        return self._with_nodes(super().start(init))

    def step(self, chunk, out=None):
        self.k_first = chunk.k0 + 1
        est = self._with_nodes(super().step(chunk, out))
        est.aid = self._aid_out
        if self.monitor:
            est.integrity = self._integrity_rows(chunk, est)
        elif self.ss is not None:
            est.integrity = np.array(self._ss_rows) if self._ss_rows else np.empty((0, Integ.N))
            self._ss_rows = []
        return est

    def _integrity_rows(self, chunk, est):
        """The innovation monitor's rows (layout.Integ) at the chunk's fix epochs: the
        satellites whose pseudorange and rate failed the test at p_fa were left out (excluded);
        an alarm where the epoch's updates had to be forced, or fewer than 4 satellites passed
        while some failed. The protection levels are the covariance's fault-free ones (K_H_FF
        times the horizontal error ellipse's semi-major axis, K_V_FF times the vertical sigma);
        the errors are the grading's (the sink fills them)."""
        from harness import integrity
        rows = []
        if chunk.raw_first is None:
            return np.empty((0, Integ.N))
        gate = float(self.aid_cfg[AidCfg.GATE_SAT])
        for j in np.flatnonzero(chunk.fix_at >= 0):
            P = est.P9[j]
            if not np.isfinite(P[0, 0]):
                continue
            m = chunk.fix_at[j]
            q0, n = int(chunk.raw_first[m]), int(chunk.raw_count[m])
            inn = est.innov[q0:q0 + n]
            tested = np.isfinite(inn[:, Innov.NIS])
            if not tested.any():
                continue
            used = inn[:, Innov.USED] > 0.5
            failed = tested & ~used
            forced = bool((inn[:, Innov.FORCED] > 0.5).any())
            alarm = forced or (failed.any() and used.sum() < 4)
            major = math.sqrt(max(np.linalg.eigvalsh(P[:2, :2])[-1], 0.0))
            rows.append(integrity.row(chunk.t[j], integrity.K_H_FF * major,
                                      integrity.K_V_FF * math.sqrt(max(P[2, 2], 0.0)), math.nan, math.nan,
                                      float(alarm), integrity.prn_mask(chunk.raw[q0:q0 + n][failed, Raw.PRN]),
                                      int(used.sum()), float(np.nanmax(inn[:, Innov.NIS])), gate,
                                      float(failed.any())))
        return np.array(rows) if rows else np.empty((0, Integ.N))

    def _with_nodes(self, est):
        """The chunk's node records into its Estimate (filter.smoother: rts)."""
        if self.smooth and self.nodes is not None:
            est.nodes, self.nodes = self.nodes, None
        return est

    def _aid_table(self, chunk, lo, no_rows, hi=None):
        """The chunk's aid rows from ``lo`` (to ``hi``) with only this filter's columns, where it
        has rows, and the reference field at the estimate's position (magfield.py, held per
        second); ``no_rows``: -1 at every epoch."""
        at = chunk.aid_at[lo:hi] if chunk.aid_at is not None and self.aid.any else None
        if at is None or not (at >= 0).any():
            return no_rows, self._no_aid
        table = np.full(chunk.aid.shape, np.nan)
        table[:, self.aid_cols] = chunk.aid[:, self.aid_cols]
        if self.field is not None:
            n, N = self.nav, mechanization.Nav
            self.aid_cfg[AidCfg.MAG_N:AidCfg.MAG_D + 1] = self.field.near(float(chunk.t[lo]), n[N.LAT], n[N.LON], n[N.H])
        return np.ascontiguousarray(at), table

    _no_aid = np.full((1, Aid.N), np.nan)
    _no_raw = np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros((1, Raw.N))
    _no_channels = np.full(1, -1, np.int64), np.zeros(1, np.bool_)
    _no_fix = np.zeros((1, Fix.N))
    _fix0 = None

    def _scratch(self, c):
        """Per chunk size, arrays the kernel only reads or whose output is not kept: c epochs of
        -1 (no aid row, no fill), an aid output nobody reads, one innovation row for a chunk
        without fixes, the rest detector's flags (the lockstep's chunks are all of one size)."""
        got = self._scratches.get(c)
        if got is None:
            got = self._scratches[c] = Scratch(np.full(c, -1, np.int64), np.zeros((c, AidOut.N)),
                                               np.zeros((1, Innov.N)), np.zeros(c, np.bool_))
        return got

    def _begin(self, fix, truth9, w_b):
        self._fix0 = fix                           # the tight filter's clock starts from the receiver's
        super()._begin(fix, truth9, w_b)

    def _innov_rows(self, chunk):
        """Tightly coupled: one row per satellite row of the chunk (its pseudorange and rate)."""
        if not self.tight:
            return Navigator._innov_rows(chunk)
        raw = chunk.raw if chunk.raw is not None else np.empty((0, Raw.N))
        innov = np.full((len(raw), Innov.N), np.nan)
        if len(raw):
            innov[:, Innov.T] = raw[:, Raw.T]
            innov[:, Innov.USED] = innov[:, Innov.FORCED] = 0.0
        return innov

    writes_every_row = True           # run_chunk writes each epoch's row

    def _see(self, chunk, dth, dv):
        """Zero-velocity updates where the IMU stands still (the detector sees every sample)."""
        self._aid_out = np.full((chunk.size, AidOut.N), np.nan) if self.aid.any else None
        if self.rest is not None:              # (it writes every flag: the chunk size's array again)
            self._zupt = self._scratch(chunk.size).zupt
            self.rest.flags_of_increments(dth, dv, self.dt, chunk.k0, self.zupt_every, self._zupt)
        else:
            self._zupt = np.zeros(chunk.size, np.bool_)

    def _settings(self):
        """run_chunk's arguments that stay the same from chunk to chunk (arrays it changes in
        place, settings), gathered once the filter has started: (before dth, between dv and
        fix_at, between zupt and out_nav, between phi and aid_at, between aid and out_aid,
        after raw_fresh)."""
        s = self._settings_of
        if s is None or s[0][0] is not self.nav or s[0][2] is not self.P:
            t = self.tune
            s = self._settings_of = (
                (self.nav, self.xb, self.P),
                (self.dt, self.gravity, self.model, self.nx, self.prop_every, t.tau_g, t.tau_a, t.qc, t.un,
                 self.spec.unmodelled_tau),
                (self.use_vel, self.lever, self.gate, self.stats),
                (ZUPT_SIGMA_MPS ** 2, self.zupt_gate, self.zstats, self.acc, self.f_lp),
                (self.aid_idx, self.aid_cfg, self.astats),
                (self.events,),
                (self.mp_var,))
        return s

    _settings_of = None

    def _navigate(self, chunk, dth, dv, lo, nav, P9, innov):
        if self.ss is None:
            return self._span(chunk, dth, dv, lo, chunk.size, nav, P9, innov)
        # solution separation: the kernel stops after each GNSS epoch, where the sub-filters are
        # updated and tested, and an exclusion acts before the next epoch's updates
        raw = chunk.raw.copy() if chunk.raw is not None and len(chunk.raw) else None
        prior = np.full((len(raw) if raw is not None else 1, 2, self.nx + 2), np.nan)
        ends = [int(j) for j in np.flatnonzero(chunk.fix_at >= 0) if j >= lo]
        if not ends or ends[-1] != chunk.size - 1:
            ends.append(chunk.size - 1)
        a = lo
        for j in ends:
            m = int(chunk.fix_at[j])
            at_fix = m >= 0 and raw is not None and chunk.raw_first is not None
            if at_fix:
                q0, n = int(chunk.raw_first[m]), int(chunk.raw_count[m])
                out = self.ss.excluded(float(chunk.t[j]))
                if out:
                    banned = np.isin(raw[q0:q0 + n, Raw.PRN], list(out))
                    raw[q0:q0 + n][banned, Raw.MASK] = EXCLUDED_MASK
            self._span(chunk, dth[a - lo:j + 1 - lo], dv[a - lo:j + 1 - lo], a, j + 1, nav, P9, innov, raw=raw,
                       prior=prior if at_fix else None)
            if at_fix:
                rec = self._ss_node
                row, prn, sub = self.ss.epoch(float(chunk.t[j]), rec["phi"], rec["p_prior"], rec["p_post"], rec["dx"],
                                              prior[q0:q0 + n], raw[q0:q0 + n, Raw.PRN])
                if prn is not None:             # the main filter takes the sub-filter without that satellite
                    d, P = sub
                    ekf.feedback_all(self.nav, self.xb, d, self.model, self.aid_idx)
                    self.P[:, :] = P
                    mechanization.write_nav_row(self.nav, nav, j)
                    P9[j] = self.P[Idx.NAV, Idx.NAV]
                self._ss_rows.append(row)
            a = j + 1

    def _span(self, chunk, dth, dv, lo, hi, nav, P9, innov, raw=None, prior=None):
        """The kernel over epochs lo .. hi - 1 of the chunk (``raw``: its satellites' rows, where
        some are left out; ``prior``: the epoch's prior rows wanted, solution separation's, the
        last epoch then a node of its own: ``_ss_node``)."""
        c = hi - lo
        no_rows, scratch_aid, no_innov, _ = self._scratch(c)
        zupt, fix_at = self._zupt[lo:hi], chunk.fix_at[lo:hi]
        nav, P9 = nav[lo:hi], P9[lo:hi]
        if prior is not None:
            n = 1
            node_at = np.full(c, -1, np.int64)
            node_at[-1] = 0
            dx = np.zeros((1, self.nx))
            p_prior, p_post, phi = (np.zeros((1, self.nx, self.nx)) for _ in range(3))
        elif self.smooth:
            node_at = smoother.node_epochs(chunk.k0 + 1 + np.arange(lo, hi), fix_at, zupt, self.node_every)
            n = int(node_at.max()) + 1 if node_at.size else 0
            rec = np.zeros(n, smoother.node_dtype(self.nx))
            dx = np.zeros((max(n, 1), self.nx))
            p_prior, p_post, phi = (np.zeros((max(n, 1), self.nx, self.nx)) for _ in range(3))
        else:
            n, node_at, dx, p_prior = 0, *self._no_nodes
            p_post = phi = p_prior
            if self.ss is not None:           # (the kernel then reads node_at at every epoch: none is a node)
                node_at = no_rows
        aid_at, aid = self._aid_table(chunk, lo, no_rows, hi)
        aid_out = self._aid_out[lo:hi] if self._aid_out is not None else scratch_aid
        tight = self.tight and chunk.raw_first is not None
        raw_in = raw
        raw_first, raw_count, raw = self._no_raw
        raw_ch, raw_fresh = self._no_channels
        if (tight or self.channels is not None) and chunk.raw_first is not None:
            # every fix has its rows (none in an outage: a count of 0)
            raw_first, raw_count = chunk.raw_first, chunk.raw_count
            raw = chunk.raw if raw_in is None and len(chunk.raw) else (raw_in if raw_in is not None else raw)
            if self.channels is not None:
                raw_ch, raw_fresh = self.channels.assign(raw, raw_first, raw_count)
        fill_at, fill = self._fill(chunk, lo, no_rows, hi)
        state, model, meas, zupt_set, aid_set, events, mp = self._settings()
        ekf.run_chunk(*state, dth, dv, *model, fix_at, chunk.fixes if len(chunk.fixes) else self._no_fix,
                      *meas, zupt, *zupt_set, nav, P9, innov if len(innov) else no_innov, self.smooth or self.ss is not None,
                      node_at, self.phi_acc, dx, p_prior, p_post, phi, aid_at, aid, *aid_set, aid_out, tight, raw_first,
                      raw_count, raw, fill_at, fill, *events, raw_ch, raw_fresh, *mp,
                      prior if prior is not None else self._no_prior, prior is not None)
        if prior is not None:
            self._ss_node = {"phi": phi[0], "p_prior": p_prior[0], "p_post": p_post[0], "dx": dx[0]}
            return
        if n:
            rec["k"] = chunk.k0 + 1 + lo + np.flatnonzero(node_at >= 0)
            rec["dx"], rec["p_prior"], rec["p_post"], rec["phi"] = dx[:n], p_prior[:n], p_post[:n], phi[:n]
            self.nodes = rec if self.nodes is None else np.concatenate([self.nodes, rec])

    _no_fill = np.zeros((1, Fill.N))
    _no_prior = np.zeros((1, 2, 1))

    @staticmethod
    def _fill(chunk, lo, no_rows, hi=None):
        """(fill_at, fill) for the kernel: the chunk's intervals filled across a gap in the IMU
        log from ``lo`` to ``hi`` (Chunk.fill), and their variances (``no_rows``: -1 at every epoch)."""
        if chunk.fill is None:
            return no_rows, EkfNavigator._no_fill
        hi = chunk.size if hi is None else hi
        var = chunk.fill[lo:hi]
        rows = np.flatnonzero(var.any(axis=1))
        if not rows.size:
            return no_rows, EkfNavigator._no_fill
        at = np.full(hi - lo, -1, np.int64)
        at[rows] = np.arange(rows.size)
        return at, np.ascontiguousarray(var[rows])

    def recovery_events(self):
        """summary.json's ``recoveries.events``: the first EVENTS_LISTED recoveries from runs of
        rejected GNSS updates (more than filter.gate_max_rejections in a row), by an inflation of
        the covariance or a reset from a fix (the stepper counts them all from the innovations)."""
        n = int(self.stats[Stat.EVENTS])
        kinds = {int(Recovery.INFLATION): "inflation", int(Recovery.RESET): "reset"}
        return [{"t_s": round(float(e[Event.T]), 3), "kind": kinds[int(e[Event.KIND])],
                 "nis": None if not np.isfinite(e[Event.NIS]) else round(float(e[Event.NIS]), 2),
                 "factor": round(float(e[Event.FACTOR]), 2)} for e in self.events[:min(n, EVENTS_LISTED)]]

    def warnings(self):
        """One warning for the recoveries of a run (none without): the estimate was lost there."""
        inflations, resets = int(self.stats[Stat.FORCED]), int(self.stats[Stat.RESETS])
        if not (inflations or resets):
            return []
        events = self.recovery_events()
        at = lambda kind: ", ".join(f"{e['t_s']:g}" for e in events if e["kind"] == kind)   # noqa: E731
        parts = []
        if inflations:
            parts.append(f"{inflations} by inflating its covariance (at {at('inflation')} s)")
        if resets:
            parts.append(f"{resets} by a reset of position and velocity from the fix (at {at('reset')} s)")
        k = self.spec.gate_max_rejections
        return [f"filter: GNSS updates rejected more than {k} in a row (filter.gate_max_rejections), recovered "
                f"{' and '.join(parts)}; the estimate was lost there: a gap or a fault in the IMU input, a GNSS "
                "fault, or the noise the filter is told (imu.gyro/accel, gnss sigmas)"]

    def propagate_us(self, n=500):
        """CPU time (this thread's, as ``filter_step_cpu_us``) of one covariance propagation (F,
        Phi, Q, P) of this model, by a timed loop in the same kernels (best of three of ``n``: 13 ms
        for psi21, where five of 2000 took 87 ms of every run): the paper's processing-load figure.
        A property of the model and the machine, so measured once per process (a campaign's runs
        share it)."""
        if self.model in _PROPAGATE_US:
            return _PROPAGATE_US[self.model]
        nav = self.nav if self.started else mechanization.new_nav(0.8, 0.0, 1000.0, np.zeros(3), np.eye(3))
        ekf.bench_propagation(nav, self.model, self.nx, self.tune.qc, 10)
        best = float("inf")
        for _ in range(3):
            c0 = time.thread_time()
            ekf.bench_propagation(nav, self.model, self.nx, self.tune.qc, n)
            best = min(best, time.thread_time() - c0)
        _PROPAGATE_US[self.model] = round(1e6 * best / n, 3)
        return _PROPAGATE_US[self.model]

    def summary(self):
        return {"filter_init": self.init_desc, "zupt_updates": int(self.zstats[Stat.USED]),
                "filter_step_cpu_us": self.step_us(), "filter_propagate_cpu_us": self.propagate_us(),
                "estimated_bias": {"gyro_dph": (self.xb[Est.BG:Est.BG + 3] / DPH_TO_RADPS).tolist(),
                                   "accel_ug": (self.xb[Est.BA:Est.BA + 3] / UG_TO_MPS2).tolist()},
                **({"aiding": self.aiding_summary()} if self.aid.any else {})}

    def aiding_summary(self):
        """summary.json's ``aiding`` block: each update's counts and mean NIS, the aiding states
        at the end of the run with their 1-sigma."""
        out = {}
        for name, kind, on in (("baro", Aiding.BARO, self.aid.baro), ("mag", Aiding.MAG, self.aid.mag),
                               ("airspeed", Aiding.TAS, self.aid.airspeed)):
            if on:
                st = self.astats[kind]
                used = int(st[Stat.USED])
                out[name] = {"updates": used, "rejected": int(st[Stat.REJECTED]),
                             "nis_mean": round(st[Stat.NIS_SUM] / used, 4) if used else None,
                             "nis_dof": 3 if kind == Aiding.TAS and self.aid.vanes else 1}
        started = self.started
        i = self.aid_idx[AidState.BARO]
        if i >= 0:
            out["baro_bias_m"] = round(float(self.xb[Est.BARO]), 4) if started else None
            out["baro_bias_sigma_m"] = round(float(np.sqrt(self.P[i, i])), 4) if started else None
        i = self.aid_idx[AidState.WIND]
        if i >= 0:
            out["wind_ne_mps"] = [round(float(v), 4) for v in self.xb[Est.WIND:Est.WIND + 2]] if started else None
            out["wind_sigma_mps"] = ([round(float(np.sqrt(self.P[i + j, i + j])), 4) for j in range(2)]
                                     if started else None)
        return out

