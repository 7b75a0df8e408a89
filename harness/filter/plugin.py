"""Bring your own navigator: ``filter.model: plugin`` with ``filter.plugin: "package.module:Class"``
(or ``"path/to/file.py:Class"``, relative to the scenario), or ``harness.run(..., navigator=Class)``.

The contract (examples/loosely_coupled.py is a whole one)::

    class MyNavigator:
        def __init__(self, context):      # a NavContext: dt, what the IMU is believed to be, lever arm, options
            ...
        def start(self, initial):         # an InitialState: the state to start from and its sigmas
            ...
        def step(self, chunk):            # a SensorChunk: IMU increments and GNSS fixes of some epochs
            return nav, cov               # or (nav, cov, nis)
        def summary(self):                # optional: extra figures for summary.json
            return {}

- ``nav``: (n, 9) the estimate after each of the chunk's n intervals: lat, lon (rad), h (m above
  the ellipsoid), vN, vE, vD (m/s), roll, pitch, yaw (rad, 3-2-1 of body w.r.t. NED);
- ``cov``: (n, 9, 9) its covariance over position error (NED, m), velocity error (NED, m/s)
  and the attitude error psi (rad) with C_b_n(est) = (I - [psi x]) C_b_n(true); or None;
- ``nis``: optional, (m,) the normalised innovation squared of each of the chunk's fixes
  (NaN where a fix was not used); the harness then reports NIS and update counts.

The harness starts the navigator as it starts its own (``filter.init``: truth, gnss or align),
feeds it the increments after its own front end (``ins.compensation``, the mounting rotation:
body axes), and grades it exactly as its own filter: errors, NEES, NIS, outages, plots,
``harness check`` and ``harness montecarlo``.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.errors import RunError, ScenarioError
from harness.filter.navigator import Navigator, chi2_gate
from harness.ins import earth
from harness.ins.mechanization import NAV_V, Nav, attitude
from harness.layout import Err9, Fix, Innov, Nav9
from harness.specs import ImuSpec


@dataclass(frozen=True)
class NavContext:
    """What a plug-in is told before the run."""
    dt: float                          # IMU interval, s
    imu: ImuSpec                       # what the IMU is believed to be (SI): noise densities, biases, ...
    compensation: str                  # what the front end already removed: none | bias | full
    lever_arm: np.ndarray              # GNSS antenna from the IMU, body axes, m
    gravity_model: int                 # for gravity_n
    use_velocity: bool                 # GNSS velocity updates asked for (filter.measurements)
    gate: float                        # the harness's own chi-square gate for 6 (or 3) dof at 99.99 %
    options: dict = field(default_factory=dict)    # filter.plugin_options

    def gravity_n(self, lat, h):
        """Gravity (gravitation plus centrifugal) in NED at (lat rad, h m), the harness's model."""
        return earth.gravity_n_py(lat, h, self.gravity_model)


@dataclass(frozen=True)
class InitialState:
    """The state to start from (at t, the end of the chunk's interval before the first step)."""
    t: float
    lat: float
    lon: float
    h: float
    v_n: np.ndarray                    # (3,) NED, m/s
    C_b_n: np.ndarray                  # (3, 3)
    sigma_pos: np.ndarray              # (3,) NED, m
    sigma_vel: np.ndarray              # (3,) m/s
    sigma_att: np.ndarray              # (3,) rad (psi)
    w_b: np.ndarray                    # (3,) the body rate there, rad/s
    f_b: np.ndarray                    # (3,) the specific force there, m/s^2


@dataclass(frozen=True)
class SensorChunk:
    """IMU increments and GNSS fixes of n intervals (no truth)."""
    t: np.ndarray                      # (n,) end of each interval, s
    dtheta: np.ndarray                 # (n, 3) body axes, rad
    dv: np.ndarray                     # (n, 3) body axes, m/s
    fixes: np.ndarray                  # (m, layout.Fix) fixes of the chunk (valid flag, position, velocity, variances)
    fix_at: np.ndarray                 # (n,) the row of ``fixes`` due at the end of interval j, or -1


def load_class(text, search_dir=None):
    """The class named by "package.module:Class" or "file.py:Class" (a file relative to
    ``search_dir``, else the working directory)."""
    if ":" not in text:
        raise ScenarioError("filter.plugin", f"{text!r} is not 'package.module:Class' or 'file.py:Class'")
    mod_name, cls_name = text.rsplit(":", 1)
    try:
        if mod_name.endswith(".py"):
            f = Path(mod_name)
            if not f.is_absolute() and search_dir is not None and (Path(search_dir) / f).is_file():
                f = Path(search_dir) / f
            if not f.is_file():
                raise ScenarioError("filter.plugin", f"file not found: {mod_name}")
            spec = importlib.util.spec_from_file_location(f"harness_plugin_{f.stem}", f)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        else:
            added = [d for d in (str(Path.cwd()), str(search_dir) if search_dir else None) if d and d not in sys.path]
            sys.path[:0] = added
            try:
                module = importlib.import_module(mod_name)
            finally:
                for d in added:
                    sys.path.remove(d)
    except ScenarioError:
        raise
    except Exception as e:  # the user's module: any import-time error
        raise ScenarioError("filter.plugin", f"cannot import {mod_name}: {type(e).__name__}: {e}") from None
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise ScenarioError("filter.plugin", f"{mod_name} has no {cls_name!r}")
    return cls


class PluginNavigator(Navigator):
    """Runs a user's navigator under the harness's start, front end and grading."""

    uses_draws = True
    has_covariance = True

    def __init__(self, spec, ins, frontend, dt, lever, rng, belief, cls, name):
        super().__init__(spec, ins, frontend, dt, lever, rng)
        self.name = name
        use_vel = spec.use_velocity
        self.context = NavContext(dt=dt, imu=belief, compensation=ins.compensation, lever_arm=self.lever.copy(),
                                  gravity_model=ins.gravity_model, use_velocity=use_vel,
                                  gate=chi2_gate(6 if use_vel else 3), options=dict(spec.plugin_options))
        self.dof = 6 if use_vel else 3
        self.user = self._call("__init__", cls, self.context)

    def _call(self, what, fn, *args):
        try:
            return fn(*args)
        except (RunError, ScenarioError):
            raise
        except Exception as e:  # the user's code: report it in one line, exit 1
            raise RunError(f"navigator plug-in {self.name}: {what} raised {type(e).__name__}: {e}") from None

    def on_start(self, sp, sv, sa):
        self.P0 = np.diag(np.concatenate([sp, sv, sa]) ** 2)
        n = self.nav
        init = InitialState(t=self.t_start, lat=float(n[Nav.LAT]), lon=float(n[Nav.LON]), h=float(n[Nav.H]),
                            v_n=n[NAV_V].copy(), C_b_n=attitude(n).copy(), sigma_pos=np.asarray(sp, float), sigma_vel=np.asarray(sv, float),
                            sigma_att=np.asarray(sa, float), w_b=self.w0.copy(), f_b=self.f0.copy())
        self._call("start", self.user.start, init)

    def _write_start(self, nav, P9, j):
        super()._write_start(nav, P9, j)
        P9[j] = self.P0

    def _navigate(self, chunk, dth, dv, lo, nav, P9, innov):
        n = dth.shape[0]
        sub = SensorChunk(t=chunk.t[lo:].copy(), dtheta=dth, dv=dv, fixes=chunk.fixes.copy(),
                          fix_at=chunk.fix_at[lo:].copy())
        out = self._call("step", self.user.step, sub)
        if not isinstance(out, tuple) or len(out) not in (2, 3):
            raise RunError(f"navigator plug-in {self.name}: step must return (nav, cov) or (nav, cov, nis)")
        est, cov = np.asarray(out[0], float), out[1]
        if est.shape != (n, Nav9.N):
            raise RunError(f"navigator plug-in {self.name}: step returned nav of shape {est.shape}, expected ({n}, 9)")
        nav[lo:] = est
        if cov is not None:
            cov = np.asarray(cov, float)
            if cov.shape != (n, Err9.SIZE, Err9.SIZE):
                raise RunError(f"navigator plug-in {self.name}: step returned cov of shape {cov.shape}, "
                               f"expected ({n}, 9, 9)")
            P9[lo:] = cov
        if len(out) == 3 and out[2] is not None and len(innov):
            nis = np.asarray(out[2], float).reshape(-1)
            if nis.shape != (len(innov),):
                raise RunError(f"navigator plug-in {self.name}: step returned {nis.size} NIS values for "
                               f"{len(innov)} fixes")
            valid = chunk.fixes[:, Fix.VALID] > 0.5
            innov[:, Innov.NIS] = np.where(valid, nis, np.nan)
            innov[:, Innov.DOF] = self.dof
            innov[:, Innov.USED] = np.isfinite(innov[:, Innov.NIS]).astype(float)

    def summary(self):
        own = getattr(self.user, "summary", None)
        extra = self._call("summary", own) if callable(own) else {}
        s = {"filter_init": self.init_desc, "zupt_updates": 0, "filter_step_us": self.step_us(),
             "filter_propagate_us": None, "estimated_bias": None, "plugin": self.name}
        if isinstance(extra, dict):
            s.update(extra)
        return s

