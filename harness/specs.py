"""Option records in SI: the scenario turned into what each component needs, once (build.py).

A component receives its own record, never the Scenario or the scenario file's path. Vectors
are numpy arrays (x, y, z or N, E, D); angles in radians, rates in rad/s, noise densities per
sqrt(Hz), random walks per sqrt(s). Records are frozen; arrays inside them are not written to.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np


# ---------------------------------------------------------------- sensors
@dataclass(frozen=True, eq=False)
class ImuSpec:
    """One IMU's error terms (Li & Landry eq. 1-2, Savage), SI.

    Used twice, as two objects: the sensor's true error process (simulation) and what the
    filter believes about it (its tuning, ``filter.imu``); a user can make them differ.
    """
    grade: str
    # gyros: rad/s unless said
    bias_g: np.ndarray                 # fixed bias
    turnon_sigma_g: np.ndarray         # 1-sigma, drawn once per run
    gm_sigma_g: np.ndarray             # in-run first-order Gauss-Markov sigma
    gm_tau_g: float                    # its correlation time, s
    rrw_g: np.ndarray                  # rate random walk, rad/s/sqrt(s)
    noise_g: np.ndarray                # white rate noise density, rad/s/sqrt(Hz)
    sf_g: np.ndarray                   # scale-factor error (dimensionless)
    sf_asym_g: np.ndarray              # + for positive inputs, - for negative
    M_g: np.ndarray                    # (3, 3) misalignment small angles, diagonal 0
    G_g: np.ndarray                    # (3, 3) g-sensitivity, rad/s per m/s^2
    pulse_g: float                     # pulse weight, rad (0: not quantized)
    # accelerometers: m/s^2 unless said
    bias_a: np.ndarray
    turnon_sigma_a: np.ndarray
    gm_sigma_a: np.ndarray
    gm_tau_a: float
    rrw_a: np.ndarray                  # m/s^2/sqrt(s)
    noise_a: np.ndarray                # m/s^2/sqrt(Hz)
    sf_a: np.ndarray
    sf_asym_a: np.ndarray
    M_a: np.ndarray
    r_size: np.ndarray                 # (3, 3) row i: accelerometer i's position in the IMU, m
    k_aniso: np.ndarray                # m/s^2 per (rad/s)^2, times the other two axes' rates
    pulse_a: float                     # m/s
    calibration_residual: float = 0.0  # what ins.compensation's coefficients miss, fraction

    @property
    def quantized(self):
        return self.pulse_g > 0 or self.pulse_a > 0

    @property
    def ideal(self):
        terms = (self.bias_g, self.bias_a, self.turnon_sigma_g, self.turnon_sigma_a, self.gm_sigma_g,
                 self.gm_sigma_a, self.rrw_g, self.rrw_a, self.noise_g, self.noise_a, self.sf_g, self.sf_a,
                 self.sf_asym_g, self.sf_asym_a, self.M_g, self.M_a, self.G_g, self.r_size, self.k_aniso)
        return not any(np.any(x) for x in terms) and not self.quantized


@dataclass(frozen=True, eq=False)
class PseudorangeSpec:
    sigma: float                       # pseudorange white noise, m
    rate_sigma: float                  # pseudorange-rate white noise, m/s
    elevation_mask: float              # rad
    clock_bias: float                  # receiver clock bias at t = 0, as a range, m
    clock_drift: float                 # m/s
    clock_bias_noise: float            # random walk, m/sqrt(s)
    clock_drift_noise: float           # m/s/sqrt(s)
    gps_time: float                    # GPS time of week at t = 0, s
    iono: bool = False                 # Klobuchar delay (the receiver removes the model)
    iono_residual: float = 0.0         # true = model x (1 + this)
    tropo: bool = False
    tropo_residual: float = 0.0
    humidity: float = 0.5
    sat_clock: tuple = (0.0, 3600.0)   # (sigma m, tau s) per satellite
    ephemeris: tuple = (0.0, 1800.0)
    multipath: tuple = (0.0, 30.0)
    elevation_weighting: bool = False
    airframe_margin: Optional[float] = None   # rad; None: no airframe mask
    sky_masks: tuple = ()              # (az_from, az_to, below, start, end), rad and s


@dataclass(frozen=True, eq=False)
class GnssSpec:
    """A simulated receiver: its errors, installation and faults."""
    mode: str                          # pv | pseudorange
    rate_hz: float
    outages: tuple                     # ((start, end), ...) s
    pos_sigma: np.ndarray              # white, N E D, m
    vel_sigma: np.ndarray              # m/s
    pos_gm_sigma: np.ndarray           # first-order Gauss-Markov part
    pos_gm_tau: float
    vel_gm_sigma: np.ndarray
    vel_gm_tau: float
    latency: float                     # a fix at t carries the antenna's state at t - latency, s
    pseudorange: PseudorangeSpec
    outlier_every: float = 0.0         # s; 0: no injected faults
    outlier_size: float = 0.0          # m north
    geometry: bool = False             # report satellite count and DOPs with each fix (MAVLink)
    faults: tuple = ()                 # gnss.faults (schema.GnssFault), pseudorange mode
    integrity: Optional[object] = None   # integrity.IntegritySpec: snapshot RAIM/FDE (pseudorange mode)


# ---------------------------------------------------------------- truth sources
@dataclass(frozen=True)
class Manoeuvre:
    """One flight-plan item, SI (see schema.py for the vocabulary)."""
    kind: str                          # hold | turn | climb | descend | s_turns | roll_doublet
    duration: float = 0.0              # s (hold, roll_doublet)
    heading: float = 0.0               # rad (turn)
    bank: float = 0.0                  # rad
    direction: str = "shortest"        # turn: left | right | shortest
    alt: float = 0.0                   # m (climb, descend)
    rate: float = 0.0                  # m/s
    half_period: float = 0.0           # s (s_turns)
    count: int = 0
    climb: float = 0.0                 # m above the runway (takeoff)
    glide: float = 0.0                 # rad (approach)
    touchdown: float = 0.0             # m past the runway's start (approach)
    runway: Optional[tuple] = None     # (lat rad, lon rad, height m, heading rad) (approach; None: the start's)
    brake: float = 0.0                 # 0-1 (land)
    distance: float = 0.0              # m (taxi)
    speed: float = 0.0                 # m/s (taxi)
    waypoints: tuple = ()              # ((lat rad, lon rad, alt m), ...) (route)
    max_rate: float = 0.0              # m/s (route)
    rnp: Optional[float] = None        # m (route, approach): the navigation specification's RNP value


@dataclass(frozen=True)
class GustSpec:
    start: float                       # s
    duration: float                    # s
    ned: tuple                         # peak gust velocity, NED, m/s (where the air goes)


@dataclass(frozen=True)
class EnvironmentSpec:
    """Wind, gusts and turbulence for a JSBSim flight (SI, rad). ``None`` fields: leave JSBSim's
    (or a script's) own."""
    wind_ned: Optional[tuple] = None   # steady wind at ref_height, NED, m/s (where the air goes)
    wind_toward: tuple = (1.0, 0.0)    # its horizontal direction (unit north, east), also for a zero speed
    shear_per_m: float = 0.0           # change of the wind speed per m of height, 1/s
    ref_height: Optional[float] = None # m above the ellipsoid; None: the flight's start
    gusts: tuple = ()
    turbulence: Optional[str] = None   # milspec | tustin
    severity: int = 0                  # JSBSim's index, 1-7
    wind_at_20ft: float = 0.0          # m/s
    seed: int = 0                      # JSBSim's atmosphere/randomseed
    delta_t: Optional[float] = None    # the day: temperature offset from the standard atmosphere, K
    p_sl: Optional[float] = None       # and its sea-level pressure, Pa


@dataclass(frozen=True)
class FlightSpec:
    """JSBSim: a bundled or project aircraft flown by the autopilot, or a script replayed."""
    aircraft: str
    script: Optional[Path]             # resolved path, or None
    rate_hz: float
    lat: float                         # rad
    lon: float
    alt: float                         # m above the ellipsoid
    heading: float                     # rad
    speed: float                       # calibrated airspeed, m/s
    manoeuvres: tuple = ()
    speed_given: bool = True           # False: the scenario left speed (and alt_given: height) at the default,
    alt_given: bool = True             # so the aircraft's own trim point (harness.yaml) or a trimmable speed applies
    on_ground: bool = False            # at rest on a runway at height alt, heading runway_heading
    runway_heading: Optional[float] = None
    autopilot_hz: float = 50.0
    flies_on: str = "truth"            # truth | estimate: what the autopilot reads (autopilot.flies_on)
    flown_by: str = "internal"         # internal | ardupilot (autopilot.type): ArduPilot's servos fly it
    search_dir: Optional[Path] = None  # where aircraft/ folders are looked for first
    environment: EnvironmentSpec = EnvironmentSpec()
    air: bool = False                  # also read the air (layout.Air) for the aiding sensors


@dataclass(frozen=True)
class BenchSpec:
    """At rest on the Earth (a lab bench)."""
    rate_hz: float
    lat: float
    lon: float
    alt: float
    heading: float
    gravity_model: int


@dataclass(frozen=True)
class TrajectorySpec:
    file: Path
    gravity_model: int


# ---------------------------------------------------------------- recorded logs
@dataclass(frozen=True)
class ImuLogSpec:
    file: Path
    format: str                        # imu_csv | csv | rtklibexplorer | kf_gins
    sampling: str                      # mean | instant (resolved from the format when not given)
    columns: Optional[dict]            # csv: t, wx .. fz -> header name or 0-based index
    time_scale: float = 1.0            # csv: file units -> s, rad/s, m/s^2
    rate_scale: float = 1.0
    accel_scale: float = 1.0
    time_offset: object = 0.0          # s added to the time stamps, or "auto" (harness/calibration.py)
    rate_hz: Optional[float] = None    # the log's nominal rate (None: the median step)
    where: str = "imu.file"            # how errors name it
    time_system: Optional[str] = None  # timescales.TIME_SYSTEMS, or None: the format's own (or unknown)
    instance: int = 0                  # an autopilot log's IMU


@dataclass(frozen=True)
class GnssLogSpec:
    file: Path
    quality_scale: dict                # RTKLIB Q -> sigma multiplier
    min_sigma: float                   # m
    min_vel_sigma: float               # m/s
    pos_sigma: np.ndarray              # what gnss.csv-format fixes are told, N E D
    vel_sigma: np.ndarray
    outages: tuple
    outlier_every: float = 0.0
    outlier_size: float = 0.0
    time_system: Optional[str] = None  # timescales.TIME_SYSTEMS, or None: the format's own (or unknown)
    velocity_lag: object = "auto"      # s, or "auto": measured (logs.velocity_lag)
    format: Optional[str] = None       # an autopilot log's (flightlog.FORMATS); None: the file's content
    instance: int = 0                  # ... and its receiver


@dataclass(frozen=True)
class AidLogSpec:
    """A recorded aiding sensor: an autopilot log's baro, magnetometer or air data."""
    file: Path
    format: str                        # flightlog.FORMATS
    instance: int = 0
    rate_hz: Optional[float] = None    # thinned to this rate; None: every sample the log has


# ---------------------------------------------------------------- navigation
@dataclass(frozen=True, eq=False)
class InsSpec:
    gravity_model: int                 # earth.GRAVITY_J2 | earth.GRAVITY_SOMIGLIANA
    compensation: str                  # none | bias | full
    mounting: np.ndarray               # (3, 3) IMU axes -> body axes


@dataclass(frozen=True)
class BaroSpec:
    """Barometric altimeter (SI): Pa, s."""
    rate_hz: float
    bias_pa: float = 0.0
    drift_sigma_pa: float = 0.0
    drift_tau_s: float = 3600.0
    noise_pa: float = 0.0
    quantization_pa: float = 0.0
    lag_s: float = 0.0


@dataclass(frozen=True)
class MagSpec:
    """Magnetometer (gauss, rad): soft_iron (3, 3) is S in (I + S); misalignment roll, pitch, yaw."""
    rate_hz: float
    year: float = 2026.0
    hard_iron: tuple = (0.0, 0.0, 0.0)
    soft_iron: tuple = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    misalignment: tuple = (0.0, 0.0, 0.0)
    noise: float = 0.0


@dataclass(frozen=True)
class AirdataSpec:
    """Air data (m/s, rad, s); airspeed_scale dimensionless."""
    rate_hz: float
    airspeed_noise: float = 0.0
    airspeed_bias: float = 0.0
    airspeed_scale: float = 0.0
    angle_noise: float = 0.0
    alpha_bias: float = 0.0
    beta_bias: float = 0.0
    lag_s: float = 0.0
    vanes: bool = True                     # angle of attack and sideslip measured (else NaN)


@dataclass(frozen=True)
class AidingSpec:
    """What the filter uses and believes of the aiding sensors (SI): which updates, the sensors'
    noise (turned into each update's 1-sigma where the navigator starts: Pa into m by the air's
    density, gauss into rad by the field's horizontal part), the baro-bias and wind states
    (initial 1-sigma, random-walk densities; baro_bias_rw None: the baro's drift, in m)."""
    baro: bool = False
    mag: bool = False
    airspeed: bool = False
    baro_noise_pa: float = 1.0
    mag_noise: float = 0.001               # gauss: noise and the iron's effect, as noise
    mag_misalignment: float = 0.0          # rad
    heading_sigma: Optional[float] = None  # rad: set, instead of the noise's
    tas_sigma: float = 0.5                 # m/s
    vanes: bool = True                     # the air data gives angle of attack and sideslip: the vector update
    alpha_sigma: float = 0.0035            # rad
    beta_sigma: float = 0.0035             # rad
    baro_bias_state: bool = True
    baro_bias_sigma: float = 100.0         # m
    baro_bias_rw: Optional[float] = None   # m/sqrt(s)
    baro_drift_rw_pa: float = 0.0          # Pa/sqrt(s)
    wind_sigma: float = 10.0               # m/s
    wind_rw: float = 0.02                  # (m/s)/sqrt(s)
    mag_year: float = 2026.0

    @property
    def any(self):
        return self.baro or self.mag or self.airspeed


@dataclass(frozen=True, eq=False)
class FilterSpec:
    model: str                         # none | simplified9 | psi9 | psi15 | psi21 | plugin
    init: str                          # gnss | truth | align (resolved)
    align_speed: float = 3.0           # m/s
    zupt: bool = False
    initial_sigma_pos: Optional[np.ndarray] = None      # m (None: the fix's, or the truth default)
    initial_sigma_vel: Optional[np.ndarray] = None      # m/s
    initial_sigma_att: np.ndarray = field(default_factory=lambda: np.zeros(3))   # rad
    initial_att_error: Optional[np.ndarray] = None      # rad, a set error instead of a drawn one
    use_velocity: bool = True          # GNSS velocity updates beside position
    gate_max_rejections: int = 5
    propagation_hz: Optional[float] = None
    q_scale: float = 1.0
    unmodelled_tau: float = 10.0       # s
    bias_tau: Optional[float] = None   # s; None: random walks
    smoother: str = "none"             # none | rts
    plugin: Optional[str] = None       # "package.module:Class" or "file.py:Class"
    plugin_options: dict = field(default_factory=dict)
    plugin_dir: Optional[Path] = None  # where a plug-in module is looked for first
    aiding: AidingSpec = AidingSpec()
    coupling: str = "loose"            # loose | tight
    clock_noise: tuple = (0.1, 0.01)   # the receiver clock's random walks the filter believes: m/sqrt(s), m/s/sqrt(s)
    multipath_tau: Optional[float] = None   # s: multipath states per channel (gnss_correlated: states); None: none
    integrity: str = "none"            # none | innovation | solution_separation (harness/integrity.py)
    p_fa: float = 1e-5                 # the integrity requirement's false-alarm probability per epoch ...
    p_md: float = 1e-3                 # ... and missed detection


@dataclass(frozen=True)
class MavlinkSpec:
    url: Optional[str]
    tlog: Optional[Path]
    realtime: float
    truth: bool = False
    hil: bool = False
    rates: dict = field(default_factory=dict)          # Hz per message name
    params: tuple = ()                                  # (name, value) read-only parameters
    where: str = "--mavlink"
    hil_profile: str = "px4"                            # HIL_GPS eph/epv: "px4" (accuracy, cm) or "spec" (DOP x 100)
    peers: str = "all"                                  # udpin: every peer heard from, or the "first"
    sensors: tuple = ()                                 # the aiding sensors enabled: baro, mag, airdata
    baro_rate_hz: float = 0.0                           # SCALED_PRESSURE's default rate (the baro's)


def divisors(rate_hz):
    """The whole divisors of a rate (10 Hz and up): the IMU rates a truth rate allows."""
    r = int(round(rate_hz))
    return ", ".join(str(d) for d in range(1, r + 1) if r % d == 0 and d >= 10) or "1"
