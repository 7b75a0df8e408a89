"""The scenario schema (pydantic, ``extra="forbid"``): every section and key, its default and
its physical range, field by field.

Values carry datasheet units in their names (``bias_dph``, ``alt_m``, ``speed_kts``); build.py
converts them to SI once. Loading and ``--set`` are config.py's; the cross-key checks and the
resolved defaults checks.py's.
"""
from __future__ import annotations

import re
from typing import Annotated, Literal, Optional, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator

from harness.shipped import scenarios_dir
from harness.timescales import TIME_SYSTEMS

DEFAULT_SCENARIO = scenarios_dir() / "default.yaml"

NonNeg = Annotated[float, Field(ge=0)]

# Physical ranges (every number is also finite): a value outside is refused naming the key and
# the range. They are generous: the widest a real part, flight or log has, not a typical one.
DURATION_MAX_S = 864000.0          # ten days of flight or log
ALT_MIN_M, ALT_MAX_M = -500.0, 30000.0
LEVER_MAX_M = 100.0                # an antenna or IMU from the CG: a large airliner's length
TAU_MAX_S = 1.0e7                  # a correlation time: months


def Range(lo=None, hi=None, *, gt=None):
    """A finite float inside [lo, hi] (or above ``gt``)."""
    return Annotated[float, Field(ge=lo, le=hi, gt=gt)]


def Sym(lim):
    """A float inside [-lim, lim]."""
    return Range(-lim, lim)


def Vec(lo, hi):
    return tuple[Range(lo, hi), Range(lo, hi), Range(lo, hi)]


def SymVec(lim):
    return Vec(-lim, lim)


def Mat(lim):
    return tuple[SymVec(lim), SymVec(lim), SymVec(lim)]


def _path_text(v):
    if isinstance(v, str) and ("\0" in v or len(v) > 4096):
        raise ValueError("not a file name (a NUL byte, or over 4096 characters)")
    return v


PathStr = Annotated[str, AfterValidator(_path_text)]
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+\- ]{0,99}")
AIRCRAFT_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+\-]{0,63}")
Duration = Range(hi=DURATION_MAX_S, gt=0)
Heading = Sym(360.0)
Altitude_m = Range(ALT_MIN_M, ALT_MAX_M)
Lever = SymVec(LEVER_MAX_M)
Tau = Range(hi=TAU_MAX_S, gt=0)


def _has_bool(v):
    return isinstance(v, bool) or (isinstance(v, (list, tuple)) and any(_has_bool(x) for x in v))


def _takes_bool(ann):
    """A field that may hold a boolean: bool itself, Optional[bool], or a free mapping."""
    if ann is bool or ann is dict or getattr(ann, "__origin__", None) is dict:
        return True
    return any(_takes_bool(a) for a in getattr(ann, "__args__", ()) if a is not type(None))


def _no_boolean(cls, v, info):
    if _has_bool(v) and not _takes_bool(cls.model_fields[info.field_name].annotation):
        raise ValueError("a boolean is not a number (or a name) here")
    return v


class Strict(BaseModel):
    """Every section: unknown keys are errors, numbers are finite, and a boolean is never read as
    a number (YAML's `true` would otherwise be 1)."""
    model_config = ConfigDict(extra="forbid", validate_default=True, allow_inf_nan=False)

    _no_boolean_as_number = field_validator("*", mode="before")(classmethod(_no_boolean))


class StrictManoeuvre(BaseModel):
    """The same for a manoeuvre, whose ``type`` picks its class (pydantic allows no validator there)."""
    model_config = ConfigDict(extra="forbid", validate_default=True, allow_inf_nan=False)

    _no_boolean_as_number = field_validator("duration_s", "heading_deg", "bank_deg", "direction", "alt_m", "rate_mps",
                                            "half_period_s", "count", "climb_m", "glide_deg", "touchdown_m",
                                            "lat_deg", "lon_deg", "height_m", "brake", "distance_m", "speed_mps",
                                            "rnp_nm", "max_rate_mps", mode="before",
                                            check_fields=False)(classmethod(_no_boolean))


# ---------------------------------------------------------------- manoeuvres
class Hold(StrictManoeuvre):
    """Straight and level at the heading and altitude held when it starts."""
    type: Literal["hold"]
    duration_s: Duration


class Turn(StrictManoeuvre):
    """Turn to a heading at a bank angle, left or right, then roll out."""
    type: Literal["turn"]
    heading_deg: Heading
    bank_deg: Annotated[float, Field(gt=0, le=60)] = 30.0
    direction: Literal["left", "right", "shortest"] = "shortest"


class Altitude(StrictManoeuvre):
    """Climb or descend to an altitude at a rate, holding heading."""
    type: Literal["climb", "descend"]
    alt_m: Altitude_m
    rate_mps: Annotated[float, Field(gt=0, le=20)] = 3.0


class STurns(StrictManoeuvre):
    """S-turns: alternate banks of +/-bank_deg, each held for half_period_s, count full cycles."""
    type: Literal["s_turns"]
    bank_deg: Annotated[float, Field(gt=0, le=60)] = 20.0
    half_period_s: Range(hi=3600.0, gt=0) = 15.0
    count: Annotated[int, Field(ge=1, le=1000)] = 2


class RollDoublet(StrictManoeuvre):
    """Roll doublet: bank to +bank_deg, then -bank_deg, each for half of duration_s, then level."""
    type: Literal["roll_doublet"]
    bank_deg: Annotated[float, Field(gt=0, le=75)] = 30.0
    duration_s: Range(hi=3600.0, gt=0) = 6.0


class Takeoff(StrictManoeuvre):
    """From where the aircraft stands: full power, a roll along the runway heading, rotation at
    the aircraft's rotation speed, a climb-out at its climb speed to climb_m above the runway."""
    type: Literal["takeoff"]
    climb_m: Range(10.0, 3000.0) = 150.0


class Approach(StrictManoeuvre):
    """Onto the runway's centreline and down a glide path of glide_deg to a point touchdown_m past
    the runway's start, at the aircraft's approach speed, to its flare height. The runway: the one
    the flight started on, or the point given (lat_deg, lon_deg, height_m above the ellipsoid, heading_deg)."""
    type: Literal["approach"]
    glide_deg: Annotated[float, Field(ge=1.0, le=8.0)] = 3.0
    touchdown_m: Range(0.0, 5000.0) = 300.0
    lat_deg: Optional[Annotated[float, Field(ge=-89.9, le=89.9)]] = None
    lon_deg: Optional[Annotated[float, Field(ge=-180, le=360)]] = None
    height_m: Optional[Altitude_m] = None
    heading_deg: Optional[Heading] = None
    rnp_nm: Optional[Annotated[float, Field(gt=0, le=30.0)]] = None   # path.json containment on the final approach


class Waypoint(Strict):
    lat_deg: Annotated[float, Field(ge=-89.9, le=89.9)]
    lon_deg: Annotated[float, Field(ge=-180, le=360)]
    alt_m: Altitude_m                                 # above the ellipsoid


class Route(StrictManoeuvre):
    """Track-to-fix legs between consecutive waypoints (n waypoints, n - 1 legs), flown in turn:
    the aircraft steers onto the first leg from where it is, and turns onto the next leg a turn
    radius's anticipation before each fly-by waypoint, at up to bank_deg; the height follows the
    straight line between the waypoints' altitudes at up to max_rate_mps. rnp_nm: the navigation
    specification the legs are flown to (summary.json path: within 1x and 2x RNP)."""
    type: Literal["route"]
    waypoints: Annotated[list[Waypoint], Field(min_length=2, max_length=1000)]
    bank_deg: Annotated[float, Field(gt=0, le=45)] = 25.0
    max_rate_mps: Annotated[float, Field(gt=0, le=20)] = 4.0
    rnp_nm: Optional[Annotated[float, Field(gt=0, le=30.0)]] = None


class Land(StrictManoeuvre):
    """Flare, touch down, and roll out on the centreline braking to a stop."""
    type: Literal["land"]
    brake: Annotated[float, Field(gt=0, le=1.0)] = 0.6


class Taxi(StrictManoeuvre):
    """On the ground: turn to heading_deg and roll distance_m at speed_mps, then stop."""
    type: Literal["taxi"]
    heading_deg: Heading
    distance_m: Range(1.0, 20000.0) = 100.0
    speed_mps: Annotated[float, Field(gt=0, le=15.0)] = 5.0


Manoeuvre = Annotated[Union[Hold, Turn, Altitude, STurns, RollDoublet, Takeoff, Approach, Land, Taxi, Route],
                      Field(discriminator="type")]


# ---------------------------------------------------------------- truth
class Initial(Strict):
    lat_deg: Annotated[float, Field(ge=-89.9, le=89.9)] = 45.5
    lon_deg: Annotated[float, Field(ge=-180, le=360)] = -73.6
    alt_m: Altitude_m = 1000.0
    heading_deg: Heading = 90.0
    speed_kts: Range(0, 1500.0) = 100.0
    on_ground: bool = False                        # standing on a runway whose height is alt_m
    runway_heading_deg: Optional[Heading] = None   # on the ground: None is heading_deg


class Wind(Strict):
    """Steady wind (JSBSim's atmosphere), named by where it blows from, with an optional linear
    shear: speed_mps at ref_height_m, changing by shear_mps_per_km per km of height (never below 0)."""
    from_deg: Heading = 0.0
    speed_mps: Range(0, 100.0) = 0.0
    shear_mps_per_km: Range(-100.0, 100.0) = 0.0
    ref_height_m: Optional[Altitude_m] = None           # None: the flight's starting height


class Gust(Strict):
    """A discrete 1-cosine gust on top of the wind: from start_s over duration_s, peak speed_mps
    from from_deg (horizontal) and up_mps (vertical, positive upwards)."""
    start_s: Range(0, DURATION_MAX_S)
    duration_s: Range(hi=600.0, gt=0) = 5.0
    speed_mps: Range(0, 50.0) = 5.0
    from_deg: Heading = 0.0
    up_mps: Range(-30.0, 30.0) = 0.0


class Turbulence(Strict):
    """JSBSim's Dryden turbulence (MIL-F-8785C): ``milspec`` or ``tustin``. Severity by name
    (light, moderate, severe: probabilities of exceedance 1e-2, 1e-3, 1e-5) or JSBSim's index
    1-7; wind_at_20ft_mps sets the low-altitude intensity (default MIL-F-8785C's 15, 30, 45 kts)."""
    model: Literal["none", "milspec", "tustin"] = "none"
    severity: Union[Literal["light", "moderate", "severe"], Annotated[int, Field(ge=1, le=7)]] = "moderate"
    wind_at_20ft_mps: Optional[Range(0, 50.0)] = None


class Atmosphere(Strict):
    """The day: JSBSim's standard atmosphere (or, for a bench or a trajectory, the same model in
    sensors/atmosphere.py) with a temperature offset and a sea-level pressure; pressure altitude
    then differs from the height as it does on a real non-standard day."""
    delta_t_k: Range(-60.0, 60.0) = 0.0
    sea_level_pressure_pa: Range(85000.0, 110000.0) = 101325.0


class Environment(Strict):
    wind: Wind = Wind()
    gusts: list[Gust] = []
    turbulence: Turbulence = Turbulence()
    atmosphere: Atmosphere = Atmosphere()


class Truth(Strict):
    source: Literal["jsbsim", "static", "trajectory", "recorded"] = "jsbsim"
    aircraft: str = "c172x"
    script: Optional[PathStr] = None
    rate_hz: Annotated[float, Field(gt=0, le=2000)] = 200.0
    file: Optional[PathStr] = None
    # recorded: where the reference's positions are, from the CG (body axes); None: at the IMU
    # (an RTK solution of the GNSS antenna: the antenna's lever arm)
    lever_arm_m: Optional[Lever] = None
    initial: Initial = Initial()
    manoeuvres: list[Manoeuvre] = []
    autopilot_hz: Annotated[float, Field(gt=0, le=1000)] = 50.0
    environment: Environment = Environment()

    @field_validator("aircraft", mode="before")
    @classmethod
    def _name_that_looks_like_a_number(cls, v):
        """`aircraft: 737` (or --set truth.aircraft=737) is YAML's integer 737: the aircraft named so."""
        return str(v) if isinstance(v, int) and not isinstance(v, bool) else v

    @field_validator("aircraft")
    @classmethod
    def _aircraft_name(cls, v):
        if not AIRCRAFT_RE.fullmatch(v) or ".." in v:
            raise ValueError(f"{v[:40]!r} is not an aircraft name (letters, digits, '_', '-', '.', '+'; up to 64)")
        return v


# ---------------------------------------------------------------- IMU

def _mat3(v, what):
    """Accept a 3x3 nested list; anything else gets a message saying the shape."""
    if v is None:
        return v
    ok = isinstance(v, (list, tuple)) and len(v) == 3 and all(
        isinstance(r, (list, tuple)) and len(r) == 3 for r in v)
    if not ok:
        raise ValueError(f"must be a 3x3 matrix ({what}), e.g. [[0, 0.1, 0], [0, 0, 0], [0, 0, 0]]")
    return v


class _Terms(Strict):
    @field_validator("misalignment_mrad", "g_sensitivity_dph_per_g", "size_effect_m", mode="before",
                     check_fields=False)
    @classmethod
    def _shape(cls, v, info):
        what = {"misalignment_mrad": "row i: sensor axis i's small angles towards x, y, z in mrad, diagonal 0",
                "g_sensitivity_dph_per_g": "deg/h per g, row: gyro axis, column: specific-force axis",
                "size_effect_m": "row i: accelerometer i's position in the IMU, m"}[info.field_name]
        return _mat3(v, what)

    @field_validator("misalignment_mrad", check_fields=False)
    @classmethod
    def _diag_zero(cls, v):
        if v is not None and any(v[i][i] != 0 for i in range(3)):
            raise ValueError("diagonal must be 0 (the scale factor is scale_factor_ppm)")
        return v


class GyroTerms(_Terms):
    """Gyro triad error terms (eq. 1); None means "the grade's value"; vectors are x, y, z."""
    bias_dph: Optional[SymVec(1e5)] = None                   # 1e5 deg/h = 28 deg/s
    bias_turnon_dph: Optional[Vec(0, 1e5)] = None
    bias_instability_dph: Optional[Vec(0, 1e5)] = None
    bias_corr_time_s: Optional[Tau] = None
    rrw_dph_rth: Optional[Vec(0, 1e5)] = None
    noise_dph_rthz: Optional[Union[Range(0, 6e4), Vec(0, 6e4)]] = None
    arw_deg_rth: Optional[Union[Range(0, 1e3), Vec(0, 1e3)]] = None
    scale_factor_ppm: Optional[SymVec(1e5)] = None           # 10 %
    scale_factor_asym_ppm: Optional[SymVec(1e5)] = None
    misalignment_mrad: Optional[Mat(100.0)] = None
    g_sensitivity_dph_per_g: Optional[Mat(1e4)] = None
    pulse_weight_arcsec: Optional[Range(0, 3600.0)] = None

    @model_validator(mode="after")
    def _one_noise_unit(self):
        if self.noise_dph_rthz is not None and self.arw_deg_rth is not None:
            raise ValueError("give noise_dph_rthz or arw_deg_rth, not both (1 deg/sqrt(h) = 60 deg/h/sqrt(Hz))")
        return self


class AccelTerms(_Terms):
    """Accelerometer triad error terms (eq. 2); None means "the grade's value"."""
    bias_ug: Optional[SymVec(1e6)] = None                    # 1e6 ug = 1 g
    bias_turnon_ug: Optional[Vec(0, 1e6)] = None
    bias_instability_ug: Optional[Vec(0, 1e6)] = None
    bias_corr_time_s: Optional[Tau] = None
    rrw_ug_rth: Optional[Vec(0, 1e6)] = None
    noise_ug_rthz: Optional[Union[Range(0, 1e6), Vec(0, 1e6)]] = None
    vrw_mps_rth: Optional[Union[Range(0, 600.0), Vec(0, 600.0)]] = None
    scale_factor_ppm: Optional[SymVec(1e5)] = None
    scale_factor_asym_ppm: Optional[SymVec(1e5)] = None
    misalignment_mrad: Optional[Mat(100.0)] = None
    size_effect_m: Optional[Mat(1.0)] = None
    aniso_ug_per_dps2: Optional[SymVec(1e4)] = None
    pulse_weight_mps: Optional[Range(0, 1.0)] = None

    @model_validator(mode="after")
    def _one_noise_unit(self):
        if self.noise_ug_rthz is not None and self.vrw_mps_rth is not None:
            raise ValueError("give noise_ug_rthz or vrw_mps_rth, not both "
                             "(1 m/s/sqrt(h) = 1699.7 ug/sqrt(Hz))")
        return self


GRADES = ("ideal", "navigation_ii", "navigation_i", "tactical", "commercial_mems",
          "memsense_accelrate3d", "summit_65210a", "xsens_mti1")


LOG_FORMATS = ("ulog", "dataflash", "tlog", "umn_mat")       # autopilot logs (harness/flightlog)
IMU_FORMATS = ("imu_csv", "csv", "rtklibexplorer", "kf_gins", *LOG_FORMATS)
Instance = Annotated[int, Field(ge=0, le=15)]


class ImuUnits(Strict):
    time: Literal["s", "ms", "us"] = "s"
    rate: Literal["rad/s", "deg/s", "deg/h"] = "rad/s"
    accel: Literal["m/s^2", "g", "mg", "ft/s^2"] = "m/s^2"


class _Window(Strict):
    start_s: Range(0, DURATION_MAX_S)
    end_s: Range(0, DURATION_MAX_S) = DURATION_MAX_S       # (the end of the run)

    @model_validator(mode="after")
    def _ordered(self):
        if self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        return self


class ImuFault(_Window):
    """A fault on one axis of the simulated IMU from start_s to end_s (sensors/faults.py):
    step (a bias of ``size``: rad/s or m/s^2), stuck (the output held at its last value before
    start_s), spikes (``size`` added to one sample every ``period_s``), scale (the output times
    1 + ``size``)."""
    sensor: Literal["gyro", "accel"]
    axis: Literal["x", "y", "z"]
    kind: Literal["step", "stuck", "spikes", "scale"]
    size: Sym(1e4) = 0.0
    period_s: Range(hi=3600.0, gt=0) = 1.0

    @model_validator(mode="after")
    def _sized(self):
        if self.kind != "stuck" and self.size == 0.0:
            raise ValueError(f"a {self.kind} fault needs a size other than 0")
        if self.kind == "stuck" and self.size != 0.0:
            raise ValueError("a stuck output has no size (it holds its last value)")
        return self


class Imu(Strict):
    grade: Literal[GRADES] = "tactical"  # type: ignore[valid-type]
    rate_hz: Annotated[float, Field(gt=0, le=2000)] = 100.0
    file: Optional[PathStr] = None                  # truth.source recorded: the IMU log
    format: Literal[IMU_FORMATS] = "imu_csv"  # type: ignore[valid-type]
    instance: Annotated[int, Field(ge=0, le=15)] = 0   # an autopilot log's IMU (0: the one its estimator uses)
    columns: Optional[dict[Literal["t", "wx", "wy", "wz", "fx", "fy", "fz"], Union[str, int]]] = None  # csv
    units: ImuUnits = ImuUnits()
    # rows are interval means (imu.csv) or instantaneous samples; None: the format's own
    sampling: Optional[Literal["mean", "instant"]] = None
    # added to the log's time stamps; auto: estimated from the IMU and the GNSS (harness/calibration.py)
    time_offset_s: Union[Literal["auto"], Sym(1e10)] = 0.0
    time_system: Optional[Literal[TIME_SYSTEMS]] = None   # type: ignore[valid-type]  # None: the format's own
    # IMU -> body: rotations applied in turn (roll, pitch, yaw each); auto: from a recorded log's first
    # minute (levelled at rest, yawed onto the GNSS track: harness/calibration.py)
    mounting_rpy_deg: Union[Literal["auto"], list[SymVec(360.0)]] = []
    lever_arm_m: Optional[Lever] = None         # IMU from the CG, body axes; None: the aircraft's
    calibration_residual_fraction: Annotated[float, Field(ge=0, le=1)] = 0.0
    gyro: GyroTerms = GyroTerms()
    accel: AccelTerms = AccelTerms()
    faults: list[ImuFault] = []                 # injected into the simulated IMU (faults.csv says what)


# ---------------------------------------------------------------- GNSS
class Outage(_Window):
    end_s: Range(0, DURATION_MAX_S)                        # (no default: an outage says where it ends)


class SkyMask(Strict):
    """Satellites in the azimuth sector from_deg -> to_deg (clockwise) below below_deg of
    elevation are hidden from start_s to end_s: terrain, buildings. 0 -> 360: every azimuth."""
    from_deg: Range(0.0, 360.0) = 0.0
    to_deg: Range(0.0, 360.0) = 360.0
    below_deg: Range(0.0, 90.0) = 90.0
    start_s: Range(0, DURATION_MAX_S) = 0.0
    end_s: Range(0, DURATION_MAX_S) = DURATION_MAX_S


class Pseudorange(Strict):
    """Raw measurements (gnss.mode: pseudorange): nominal 24-slot GPS constellation, per-satellite
    errors (sensors/sky.py), the airframe's and the sky's masks."""
    sigma_m: Range(0, 1e4) = 0.5             # pseudorange white noise
    rate_sigma_mps: Range(0, 100.0) = 0.05   # pseudorange-rate white noise
    elevation_mask_deg: Annotated[float, Field(ge=0, lt=90)] = 10.0
    clock_bias_m: Sym(3e8) = 3000.0          # receiver clock bias at t = 0, as a range (c dt; 3e8 m: 1 s)
    clock_drift_mps: Sym(3e5) = 0.5          # receiver clock drift at t = 0, as a range rate (1 ms/s)
    clock_bias_noise_m_rths: Range(0, 1e3) = 0.1    # random walk of the bias, m/sqrt(s)
    clock_drift_noise_mps_rths: Range(0, 1e3) = 0.01   # random walk of the drift, m/s/sqrt(s)
    gps_time_s: Annotated[float, Field(ge=0, lt=604800)] = 0.0   # time of week at t = 0: sets the geometry
    iono: Literal["klobuchar", "none"] = "klobuchar"    # the delay; the receiver removes the broadcast model
    iono_residual_fraction: Range(-1.0, 5.0) = 0.0      # true delay = model x (1 + this)
    tropo: Literal["saastamoinen", "none"] = "saastamoinen"
    tropo_residual_fraction: Range(-1.0, 5.0) = 0.0
    humidity: Range(0.0, 1.0) = 0.5                     # relative, for the wet delay
    sat_clock_sigma_m: Range(0, 100.0) = 0.0            # per satellite, Gauss-Markov
    sat_clock_tau_s: Tau = 3600.0
    ephemeris_sigma_m: Range(0, 100.0) = 0.0            # on the line of sight, Gauss-Markov
    ephemeris_tau_s: Tau = 1800.0
    multipath_sigma_m: Range(0, 100.0) = 0.0            # at zenith, Gauss-Markov, x 1/sin(el)
    multipath_tau_s: Tau = 30.0
    elevation_weighting: bool = False                   # white noise (and what is reported) x 1/sin(el)
    airframe_mask: bool = True                          # hide satellites below the tilted wing plane
    sky_mask: list[SkyMask] = []


class Outliers(Strict):
    """Faults for testing the filter's gate: every every_s seconds a fix jumps size_m north."""
    every_s: Range(0, DURATION_MAX_S) = 0.0      # 0: none; else at least one GNSS interval
    size_m: Sym(1e7) = 500.0


class GnssFault(_Window):
    """A fault in the simulated pseudoranges from start_s to end_s (sensors/faults.py): on one
    satellite (``prn``) a step of ``size_m`` or a ramp of ``rate_mps`` from start_s; or a jump
    of ``size_m`` in the receiver's clock (every pseudorange, no prn)."""
    prn: Optional[Annotated[int, Field(ge=1, le=32)]] = None
    kind: Literal["step", "ramp", "clock_jump"]
    size_m: Sym(1e7) = 0.0
    rate_mps: Sym(1e4) = 0.0

    @model_validator(mode="after")
    def _sized(self):
        if self.kind == "clock_jump":
            if self.prn is not None:
                raise ValueError("a clock_jump is the receiver's: every satellite, no prn")
        elif self.prn is None:
            raise ValueError(f"a {self.kind} fault needs the prn of its satellite")
        if self.kind == "ramp":
            if self.rate_mps == 0.0 or self.size_m != 0.0:
                raise ValueError("a ramp needs rate_mps other than 0 and no size_m")
        elif self.size_m == 0.0 or self.rate_mps != 0.0:
            raise ValueError(f"a {self.kind} needs size_m other than 0 and no rate_mps")
        return self


class Gnss(Strict):
    enabled: bool = True
    mode: Literal["pv", "pseudorange"] = "pv"
    rate_hz: Annotated[float, Field(gt=0, le=100)] = 1.0
    outages: list[Outage] = []
    pos_sigma_m: Vec(0, 1e4) = (1.5, 1.5, 3.0)         # white, N E D (0: an ideal receiver)
    vel_sigma_mps: Vec(0, 100.0) = (0.05, 0.05, 0.1)
    pos_gm_sigma_m: Vec(0, 1e4) = (0.0, 0.0, 0.0)      # first-order Gauss-Markov part
    pos_gm_tau_s: Tau = 300.0
    vel_gm_sigma_mps: Vec(0, 100.0) = (0.0, 0.0, 0.0)
    vel_gm_tau_s: Tau = 60.0
    lever_arm_m: Optional[Lever] = None                # antenna from the CG, body axes; None: the aircraft's
    latency_s: Annotated[float, Field(ge=0, le=1)] = 0.0
    pseudorange: Pseudorange = Pseudorange()
    outliers: Outliers = Outliers()
    faults: list[GnssFault] = []                   # pseudorange mode: injected per satellite (faults.csv)
    file: Optional[PathStr] = None                 # truth.source recorded: gnss.csv's format or an RTKLIB .pos
    # an autopilot log's receiver (None: the file's content; the IMU's log where gnss.file is not given)
    format: Optional[Literal[LOG_FORMATS]] = None  # type: ignore[valid-type]
    instance: Instance = 0
    quality_scale: dict[Literal["fixed", "float", "single"], Range(hi=1e3, gt=0)] = \
        {"fixed": 1.0, "float": 3.0, "single": 10.0}   # RTKLIB Q: sigma multipliers
    min_sigma_m: Range(0, 1e3) = 0.02          # floors on the file's sigmas
    min_vel_sigma_mps: Range(0, 100.0) = 0.02
    # how far the file's velocities lag its positions (RTKLIB's .pos: the mean over the interval
    # before, half of it); auto: measured against its own position differences for a .pos, 0 else
    velocity_lag_s: Union[Literal["auto"], Sym(1.0)] = "auto"
    time_system: Optional[Literal[TIME_SYSTEMS]] = None   # type: ignore[valid-type]  # None: the format's own


# ---------------------------------------------------------------- INS and filter
class Ins(Strict):
    compensation: Literal["none", "bias", "full"] = "none"
    gravity_model: Literal["jsbsim_j2", "somigliana"] = "jsbsim_j2"


ATT_SIGMA_DEG = (0.05, 0.05, 0.2)          # truth + a drawn error, or gnss (attitude from truth)
ALIGN_ATT_SIGMA_DEG = (2.0, 2.0, 5.0)      # levelled in motion (trim sideslip force), heading from the course


class InitialSigma(Strict):
    """The filter's initial 1-sigma; position and velocity default to the first fix's own sigmas
    (init: gnss, align) or to 2, 2, 3 m and 0.1 m/s (init: truth); attitude to ATT_SIGMA_DEG,
    or ALIGN_ATT_SIGMA_DEG for init: align."""
    pos_m: Optional[Vec(1e-3, 1e5)] = None
    vel_mps: Optional[Vec(1e-4, 1e3)] = None
    att_deg: Optional[Vec(1e-4, 180.0)] = None


class ImuBelief(Strict):
    """What the filter is told of the IMU (its tuning) where it differs from the sensor: a
    grade's terms instead of the sensor's (``grade``), and any term on top; None: the sensor's."""
    grade: Optional[Literal[GRADES]] = None  # type: ignore[valid-type]
    calibration_residual_fraction: Optional[Annotated[float, Field(ge=0, le=1)]] = None
    gyro: GyroTerms = GyroTerms()
    accel: AccelTerms = AccelTerms()


class Baro(Strict):
    """Barometric altimeter (sensors/aiding.py): static pressure at the CG with a bias, a
    Gauss-Markov drift (the weather), white noise, quantization and a first-order lag. Defaults:
    a MEMS barometer of the MS5611 class, a weather drift of 0.5 hPa over hours."""
    enabled: bool = False
    # truth.source recorded: the log's own sensor (None: the IMU's log when imu.format is one)
    file: Optional[PathStr] = None
    format: Optional[Literal[LOG_FORMATS]] = None  # type: ignore[valid-type]
    instance: Instance = 0
    rate_hz: Range(hi=1000.0, gt=0) = 25.0
    bias_pa: Sym(5000.0) = 0.0
    drift_sigma_pa: Range(0, 5000.0) = 50.0
    drift_tau_s: Tau = 3600.0
    noise_pa: Range(0, 1000.0) = 2.0
    quantization_pa: Range(0, 1000.0) = 1.0
    lag_s: Range(0, 60.0) = 0.05


class Mag(Strict):
    """Magnetometer (sensors/aiding.py): the World Magnetic Model's field at the position and
    date, in the true attitude, with soft iron (I + soft_iron), misalignment, hard iron and
    white noise; body axes. Defaults: a calibrated MEMS part (what calibration leaves is zero)."""
    enabled: bool = False
    # truth.source recorded: the log's own sensor (None: the IMU's log when imu.format is one)
    file: Optional[PathStr] = None
    format: Optional[Literal[LOG_FORMATS]] = None  # type: ignore[valid-type]
    instance: Instance = 0
    rate_hz: Range(hi=1000.0, gt=0) = 10.0
    date_year: Optional[Range(2010.0, 2030.0)] = None     # decimal year; None: the run's epoch (2026.0), or a log's date
    hard_iron_ut: SymVec(1000.0) = (0.0, 0.0, 0.0)
    soft_iron: Mat(0.5) = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    misalignment_deg: SymVec(10.0) = (0.0, 0.0, 0.0)
    noise_ut: Range(0, 100.0) = 0.1


class Airdata(Strict):
    """Air data (sensors/aiding.py): indicated (= calibrated) airspeed, angle of attack and
    sideslip from JSBSim, through a lag, with bias, an airspeed scale factor and white noise;
    the true airspeed an air-data computer makes of the measured one. ``vanes: false``: a pitot
    alone (most small UAVs), no angles (the filter then has the airspeed's magnitude only)."""
    enabled: bool = False
    # truth.source recorded: the log's own sensor (None: the IMU's log when imu.format is one)
    file: Optional[PathStr] = None
    format: Optional[Literal[LOG_FORMATS]] = None  # type: ignore[valid-type]
    instance: Instance = 0
    vanes: bool = True
    rate_hz: Range(hi=1000.0, gt=0) = 10.0
    airspeed_noise_mps: Range(0, 20.0) = 0.3
    airspeed_bias_mps: Sym(20.0) = 0.0
    airspeed_scale: Sym(0.5) = 0.0
    angle_noise_deg: Range(0, 10.0) = 0.2
    alpha_bias_deg: Sym(10.0) = 0.0
    beta_bias_deg: Sym(10.0) = 0.0
    lag_s: Range(0, 60.0) = 0.05


AIDS = ("baro", "mag", "airspeed")


class AidBelief(Strict):
    """What the filter believes of its aiding: the baro-bias state (pressure altitude minus
    height: the day's and the weather's offset) and the wind states; the measurement noise
    comes from the sensors' own sections."""
    baro_bias_state: bool = True
    baro_bias_sigma_m: Range(hi=5000.0, gt=0) = 100.0     # initial 1-sigma
    baro_bias_rw_m_rths: Optional[Range(0, 100.0)] = None   # its random walk, m/sqrt(s); None: baro.drift's
                                                         # (sqrt(2 sigma^2 / tau), at least 1 mm/sqrt(s))
    wind_sigma_mps: Range(hi=100.0, gt=0) = 10.0          # initial 1-sigma per axis
    wind_rw_mps_rths: Range(0, 10.0) = 0.02              # random walk, (m/s)/sqrt(s)
    mag_heading_sigma_deg: Optional[Range(hi=90.0, gt=0)] = None   # None: from mag.noise_ut and the field


FILTER_MODELS = ("none", "simplified9", "psi9", "psi15", "psi21", "plugin")


class Filter(Strict):
    model: Literal[FILTER_MODELS] = "psi15"  # type: ignore[valid-type]
    plugin: Optional[PathStr] = None                     # model plugin: "package.module:Class" or "file.py:Class"
    plugin_options: dict = {}                        # handed to the plug-in as context.options
    imu: ImuBelief = ImuBelief()                     # what the filter believes of the IMU (default: the truth)
    # first fix / truth + error / level + GNSS heading; None: gnss for a filter with GNSS, else truth
    init: Optional[Literal["gnss", "truth", "align"]] = None
    align_speed_mps: Range(hi=100.0, gt=0) = 3.0   # init align: start once GNSS speed exceeds this
    zupt: bool = False                               # zero-velocity updates when the IMU is at rest
    initial_sigma: InitialSigma = InitialSigma()
    initial_att_error_deg: Optional[SymVec(180.0)] = None  # a set error (roll, pitch, yaw-ish psi); None: drawn
    measurements: Literal["pos_vel", "pos"] = "pos_vel"
    gate_max_rejections: Annotated[int, Field(ge=1, le=1000000)] = 5   # in a row; then a fix is taken regardless
    propagation_hz: Optional[Range(hi=2000.0, gt=0)] = None
    q_scale: Range(1e-6, 1e6) = 1.0                    # tuning factor on the white-noise PSDs
    unmodelled_tau_s: Range(0, TAU_MAX_S) = 10.0       # correlation time given to unmodelled errors (0: none)
    # bias states: "grade" (the belief grade's choice, sensors/grades.py), None (random walks) or a
    # Gauss-Markov time constant in s
    bias_tau_s: Union[Range(0.1, TAU_MAX_S), Literal["grade"], None] = "grade"
    smoother: Literal["none", "rts"] = "none"          # rts: a backward pass after the run (nav_smoothed.csv)
    aiding: list[Literal[AIDS]] = []                   # type: ignore[valid-type]  # measurements besides GNSS
    coupling: Literal["loose", "tight"] = "loose"      # tight: pseudorange and rate per satellite
    # the receiver's multipath (gnss.pseudorange.multipath_sigma_m): Gauss-Markov states per
    # satellite channel, loose or tight ("states"), or believed as white noise ("white")
    gnss_correlated: Literal["states", "white"] = "states"
    aid: AidBelief = AidBelief()
    # integrity monitoring in the filter (harness/integrity.py): innovation tests per satellite
    # (tight) or the receiver's RAIM refusing a fix (loose); solution separation (tight)
    integrity: Literal["none", "innovation", "solution_separation"] = "none"


NO_BIAS_STATE_MODELS = ("none", "simplified9", "psi9")   # filter.bias_tau_s cannot act on them
EKF_ONLY_KEYS = ("bias_tau_s", "q_scale", "unmodelled_tau_s", "propagation_hz", "gate_max_rejections", "zupt",
                 "gnss_correlated")
PV_RECEIVER_KEYS = ("pos_sigma_m", "vel_sigma_mps", "pos_gm_sigma_m", "pos_gm_tau_s", "vel_gm_sigma_mps",
                    "vel_gm_tau_s")    # a pv receiver's error terms: a pseudorange receiver's are per satellite


MAVLINK_MESSAGES = ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT", "HIGHRES_IMU", "VFR_HUD",
                    "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SYSTEM_TIME", "ESTIMATOR_STATUS", "DEBUG_VECT",
                    "GPS_RAW_INT", "HIL_SENSOR", "HIL_GPS", "HOME_POSITION", "SCALED_PRESSURE")


class Mavlink(Strict):
    url: Optional[str] = None          # e.g. udpout:127.0.0.1:14550
    truth: bool = False                # also stream the truth as system 2
    hil: bool = False                  # also send HIL_SENSOR and HIL_GPS from the sensor models
    rates: dict[Literal[MAVLINK_MESSAGES], Range(0, 1000.0)] = {}   # type: ignore[valid-type]  # Hz per message
    hil_profile: Literal["px4", "spec"] = "px4"   # HIL_GPS eph/epv: accuracy in cm as PX4 reads them, or DOP x 100
    peers: Literal["all", "first"] = "all"   # udpin: stream to every address heard from, or to the first only


class ArduPilot(Strict):
    """ArduPilot in the loop (harness/ardupilot): the ArduPlane SITL binary (else the
    HARNESS_ARDUPILOT environment variable), a parameter file applied before the harness's own
    (a path beside the scenario), and SITL's SIM_SPEEDUP (its limit against the wall clock)."""
    binary: Optional[str] = None
    params: Optional[str] = None
    speedup: Annotated[float, Field(gt=0, le=10000)] = 1000.0


class Autopilot(Strict):
    """Who flies truth.manoeuvres: the harness's own autopilot (``internal``) on the truth or
    on the navigator's estimate (``flies_on``), or ArduPilot's ArduPlane through its JSON
    simulator interface (``ardupilot``) on the harness's sensors."""
    type: Literal["internal", "ardupilot"] = "internal"
    flies_on: Literal["truth", "estimate"] = "truth"
    ardupilot: ArduPilot = ArduPilot()


class Window(Strict):
    """A named evaluation window (grading.windows): absolute (start_s, end_s, run time) or
    relative to a manoeuvre's start as flown (manoeuvre: its index in truth.manoeuvres; from_s
    after its start, to_s after its start or, unset, to the next manoeuvre's start)."""
    name: Annotated[str, Field(min_length=1, max_length=80)]
    start_s: Optional[Range(0, DURATION_MAX_S)] = None
    end_s: Optional[Range(0, DURATION_MAX_S)] = None
    manoeuvre: Optional[Annotated[int, Field(ge=0, le=10000)]] = None
    from_s: Optional[Range(0, DURATION_MAX_S)] = None
    to_s: Optional[Range(0, DURATION_MAX_S)] = None


class Grading(Strict):
    windows: list[Window] = []


class Integrity(Strict):
    """The integrity requirement (harness/integrity.py): the false-alarm and missed-detection
    probabilities per epoch, and the alert limits (the defaults: APV-I's 40 m and 50 m)."""
    p_fa: Range(1e-12, 0.5) = 1e-5
    p_md: Range(1e-12, 0.5) = 1e-3
    alert_limit_h_m: Range(hi=1e5, gt=0) = 40.0
    alert_limit_v_m: Range(hi=1e5, gt=0) = 50.0
    fde: bool = True                  # the receiver excludes the satellite it finds faulty (false: detection only)


class Scenario(Strict):
    name: str = "default"
    description: Annotated[str, Field(max_length=200)] = ""     # one line, for `harness scenarios`
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 1
    duration_s: Duration = 600.0
    truth: Truth = Truth()
    imu: Imu = Imu()
    gnss: Gnss = Gnss()
    ins: Ins = Ins()
    filter: Filter = Filter()
    baro: Baro = Baro()
    mag: Mag = Mag()
    airdata: Airdata = Airdata()
    mavlink: Mavlink = Mavlink()
    grading: Grading = Grading()
    autopilot: Autopilot = Autopilot()
    integrity: Integrity = Integrity()
    _origin: object = PrivateAttr(default=None)     # where its keys came from (config.Origin), for messages

    @field_validator("name")
    @classmethod
    def _name_is_a_folder_name(cls, v):
        if not NAME_RE.fullmatch(v) or v.endswith((" ", ".")):
            raise ValueError(f"{v[:40]!r} is not a folder name: letters, digits, spaces, '_', '-', '.', '+', starting "
                             "with a letter or digit, up to 100 characters")
        return v


