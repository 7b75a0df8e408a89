"""Wind, gusts and turbulence for a JSBSim flight, through JSBSim's own atmosphere (FGWinds).

- Steady wind: ``atmosphere/wind-{north,east,down}-fps``, with a linear shear in height written
  every update (the autopilot's rate, or 50 Hz for a script).
- Gusts: discrete 1-cosine gusts (MIL-F-8785C's shape), ``atmosphere/gust-*-fps``.
- Turbulence: JSBSim's Dryden models (``atmosphere/turb-type`` 3 milspec, 4 tustin) with their
  MIL-F-8785C severity index and low-altitude wind, seeded from the scenario's seed
  (``atmosphere/randomseed``) so that a run repeats bit for bit. Switched on after the trim
  (JSBSim's trim does not converge in turbulence).

The INS knows nothing of air: the accelerometers feel what the air does to the airframe, and the
truth conventions (truth/jsbsim.py) need nothing more.
"""
from __future__ import annotations

import math

from harness.specs import EnvironmentSpec
from harness.units import FT_TO_M, K_TO_R, KTS_TO_MPS, PSF_TO_PA

TURB_TYPE = {"milspec": 3, "tustin": 4}
SEVERITY = {"light": 3, "moderate": 4, "severe": 6}          # MIL-F-8785C POE 1e-2, 1e-3, 1e-5


def wind_at_20ft_mps(severity):
    """MIL-F-8785C's wind at 20 ft for JSBSim's severity index: light (up to 3) 15 kts, moderate
    (4) 30 kts, severe (5 and above) 45 kts."""
    return (15.0 if severity <= 3 else 30.0 if severity <= 4 else 45.0) * KTS_TO_MPS
UPDATE_HZ = 50.0


def gust_factor(t, start, duration):
    """The 1-cosine gust's fraction of its peak at time t."""
    x = (t - start) / duration
    return 0.5 * (1.0 - math.cos(2.0 * math.pi * x)) if 0.0 <= x <= 1.0 else 0.0


class Environment:
    """Writes a spec's wind, gusts and turbulence into a JSBSim instance."""

    def __init__(self, spec: EnvironmentSpec, h_start_m):
        self.spec = spec
        self.h_ref = spec.ref_height if spec.ref_height is not None else h_start_m
        self.varies = bool(spec.gusts) or (spec.wind_ned is not None and spec.shear_per_m != 0.0)

    def wind_ned(self, h_m):
        """The steady wind at height h (m/s, NED, where the air goes)."""
        n, e, d = self.spec.wind_ned
        if self.spec.shear_per_m == 0.0:
            return n, e, d
        speed = max(0.0, math.hypot(n, e) + self.spec.shear_per_m * (h_m - self.h_ref))
        tn, te = self.spec.wind_toward
        return tn * speed, te * speed, d

    def gust_ned(self, t):
        n = e = d = 0.0
        for g in self.spec.gusts:
            f = gust_factor(t, g.start, g.duration)
            if f:
                n, e, d = n + f * g.ned[0], e + f * g.ned[1], d + f * g.ned[2]
        return n, e, d

    def day(self, fdm):
        """The non-standard day (a temperature offset, a sea-level pressure) into JSBSim's
        standard atmosphere (sensors/atmosphere.py has the same model)."""
        if self.spec.delta_t is not None:
            fdm["atmosphere/delta-T"] = self.spec.delta_t * K_TO_R
        if self.spec.p_sl is not None:
            fdm["atmosphere/P-sl-psf"] = self.spec.p_sl / PSF_TO_PA

    def initial(self, fdm):
        """Before run_ic: the day, and the wind as an initial condition, so that ic/vc-kts is an
        airspeed in it and the trim (which re-initialises the winds from the initial conditions)
        keeps it."""
        self.day(fdm)
        if self.spec.wind_ned is not None:
            n, e, _ = self.wind_ned(self.h_ref)
            fdm["ic/vw-mag-fps"] = math.hypot(n, e) / FT_TO_M
            fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(e, n)) % 360.0     # measured: where the air goes

    def started(self, fdm):
        """A script already running: the day and the wind straight into the atmosphere."""
        self.day(fdm)
        if self.spec.wind_ned is not None:
            self._write(fdm, "wind", self.wind_ned(fdm["position/geod-alt-ft"] * FT_TO_M))

    def after_trim(self, fdm):
        s = self.spec
        if s.turbulence is not None:
            fdm["atmosphere/randomseed"] = float(s.seed)
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = s.wind_at_20ft / FT_TO_M
            fdm["atmosphere/turbulence/milspec/severity"] = float(s.severity)
            fdm["atmosphere/turb-type"] = float(TURB_TYPE[s.turbulence])

    def update(self, fdm, t, h_m):
        if self.spec.wind_ned is not None and self.spec.shear_per_m != 0.0:
            self._write(fdm, "wind", self.wind_ned(h_m))
        if self.spec.gusts:
            self._write(fdm, "gust", self.gust_ned(t))

    @staticmethod
    def _write(fdm, kind, ned):
        fdm[f"atmosphere/{kind}-north-fps"] = ned[0] / FT_TO_M
        fdm[f"atmosphere/{kind}-east-fps"] = ned[1] / FT_TO_M
        fdm[f"atmosphere/{kind}-down-fps"] = ned[2] / FT_TO_M
