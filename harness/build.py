"""From a validated scenario to the parts of a run: the scenario turned into SI option records
once (specs.py), then the feed, the navigator and the sinks, each given only its own records.

The only module that knows both the scenario schema and the components; errors a component
raises about a scenario key (errors.ScenarioError) get the scenario file's name here.
"""
from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from harness import config, flightlog
from harness.errors import ScenarioError, UserError
from harness.feeds import divides, epochs, imu_interval, truth_blocks
from harness.flightlog import FORMATS as LOG_FORMATS
from harness.specs import (AidLogSpec, AidingSpec, AirdataSpec, BaroSpec, BenchSpec, FilterSpec, MagSpec, FlightSpec, GnssLogSpec, GnssSpec, ImuLogSpec, InsSpec, Manoeuvre,
                           MavlinkSpec, PseudorangeSpec, TrajectorySpec)
from harness.units import DEG_TO_RAD, DPH_TO_RADPS, FT_TO_M, G0_MPS2, GAUSS_TO_UT, KTS_TO_MPS, NM_TO_M

# the run's random streams: default_rng([seed, n])
RNG_IMU, RNG_GNSS, RNG_FILTER, RNG_TURBULENCE, RNG_BARO, RNG_MAG, RNG_AIRDATA = 1, 2, 3, 4, 5, 6, 7
MAG_FIELD_MAX_UT = 66.0         # the Earth's strongest field (near the magnetic poles): soft iron acts on it
RATE = {"rad/s": 1.0, "deg/s": DEG_TO_RAD, "deg/h": DPH_TO_RADPS}             # imu.units: file -> SI
ACCEL = {"m/s^2": 1.0, "g": G0_MPS2, "mg": 1e-3 * G0_MPS2, "ft/s^2": FT_TO_M}
TIME = {"s": 1.0, "ms": 1e-3, "us": 1e-6}


# seconds of flight per chunk of the loop: long enough that the per-chunk Python around the
# compiled kernels costs little, short enough for MAVLink pacing to be smooth when streaming
CHUNK_S = 5.0
PACED_CHUNK_S = 0.1


@dataclass
class RunOptions:
    """How a run is carried out (the command line's options, the API's arguments)."""
    folder: Optional[Path] = None          # where the output files go (a temporary folder), or None
    plots: bool = True
    quiet: bool = True
    mavlink: Optional[str] = None          # URL; overrides mavlink.url
    tlog: Optional[Path] = None
    realtime: Optional[float] = None       # None: unpaced, or 1 when streaming
    keep: bool = True                      # keep every series in memory (the API's result)
    series_every_s: Optional[float] = None   # Monte Carlo: decimated series
    truth: object = None                   # a campaign's shared flight (truth/replay.RecordedTruth)
    navigator: Optional[type] = None       # a plug-in class given directly (the API)
    wall0: Optional[float] = None          # perf_counter at the command's start (summary.json's wall_s)
    ahead: bool = False                    # JSBSim may fly in a child process ahead of the loop (truth/ahead.py)


@dataclass
class Parts:
    scenario: object                       # the resolved Scenario (as run)
    feed: object
    navigator: object
    sinks: list
    header: dict
    outages: tuple
    collector: object = None
    series: object = None
    wall0: float = 0.0                     # perf_counter at the command's start
    smoothed: object = None                # the smoother's recorder (filter.smoother: rts; filter/smoother.py)
    lockstep: object = None                # autopilot.flies_on: estimate (lockstep.Lockstep), else None
    legs: tuple = ()                       # the desired path's legs (truth/path.py), graded where flown
    path: object = None                    # their sink (outputs/path.PathSink)


def kernels_cached():
    """Whether numba's on-disk cache holds the filter's chunk kernel (the largest to compile):
    False on an installation's first run, which compiles every kernel once (about a minute)."""
    from harness.filter import ekf
    try:
        return Path(ekf.run_chunk._cache._cache_file._index_path).is_file()
    except AttributeError:                # another numba's internals: say nothing
        return True


@contextmanager
def named(path, sc=None):
    """Give a component's ScenarioError the name of what wrote its key: the scenario file, or
    the --set (config.where, when the scenario ``sc`` is given)."""
    try:
        yield
    except ScenarioError as e:
        raise UserError(f"{config.where(sc, path, e.key) if sc is not None else path}: {e}") from None


def _file(path, key, name):
    p = Path(name)
    p = p if p.is_absolute() else Path(path).parent / p
    if not p.is_file():
        raise UserError(f"{path}: {key}: file not found: {name}")
    return p


def _v(x):
    return np.asarray(x, float)


def outages(gnss):
    """The GNSS outage windows, ((start, end), ...) s; none when GNSS is off."""
    return tuple((o.start_s, o.end_s) for o in gnss.outages) if gnss.enabled else ()


def mounting(rpys):
    """IMU -> body rotation from a list of (roll, pitch, yaw) rotations (deg) applied in turn."""
    from harness.ins.mechanization import dcm_from_euler
    C = np.eye(3)
    for r in rpys:
        C = dcm_from_euler(*np.radians([r[0], r[1], r[2]])) @ C
    return C


# ---------------------------------------------------------------- specs
def imu_specs(sc):
    """(the sensor's true terms, what the filter believes), as ImuSpecs."""
    from harness.sensors.grades import imu_spec
    gy = sc.imu.gyro.model_dump()
    ac = sc.imu.accel.model_dump()
    true = imu_spec(sc.imu.grade, gy, ac, sc.imu.calibration_residual_fraction)
    b = sc.filter.imu
    if not b.model_fields_set:
        return true, true
    over_g = {k: v for k, v in b.gyro.model_dump().items() if v is not None}
    over_a = {k: v for k, v in b.accel.model_dump().items() if v is not None}
    if b.grade is not None:           # the filter believes another part: that grade's terms, then its own
        gy, ac = over_g, over_a
    else:
        gy, ac = {**gy, **over_g}, {**ac, **over_a}
    # the belief's own noise figure wins over the sensor's figure in the other unit
    if "noise_dph_rthz" in over_g:
        gy.pop("arw_deg_rth", None)
    if "noise_ug_rthz" in over_a:
        ac.pop("vrw_mps_rth", None)
    resid = b.calibration_residual_fraction
    return true, imu_spec(b.grade or sc.imu.grade, gy, ac,
                          sc.imu.calibration_residual_fraction if resid is None else resid)


AIRFRAME_MARGIN_DEG = 5.0       # the airframe mask's margin where the source has no aircraft of its own


def gnss_spec(sc, geometry, source=None):
    g = sc.gnss
    p = g.pseudorange
    info = getattr(source, "info", None) if source is not None else None
    margin = info.gnss_mask_margin_deg if info is not None else AIRFRAME_MARGIN_DEG
    return GnssSpec(mode=g.mode, rate_hz=g.rate_hz, outages=outages(g),
                    pos_sigma=_v(g.pos_sigma_m), vel_sigma=_v(g.vel_sigma_mps), pos_gm_sigma=_v(g.pos_gm_sigma_m),
                    pos_gm_tau=g.pos_gm_tau_s, vel_gm_sigma=_v(g.vel_gm_sigma_mps), vel_gm_tau=g.vel_gm_tau_s,
                    latency=g.latency_s,
                    pseudorange=PseudorangeSpec(sigma=p.sigma_m, rate_sigma=p.rate_sigma_mps,
                                                elevation_mask=p.elevation_mask_deg * DEG_TO_RAD,
                                                clock_bias=p.clock_bias_m, clock_drift=p.clock_drift_mps,
                                                clock_bias_noise=p.clock_bias_noise_m_rths,
                                                clock_drift_noise=p.clock_drift_noise_mps_rths, gps_time=p.gps_time_s,
                                                iono=p.iono == "klobuchar", iono_residual=p.iono_residual_fraction,
                                                tropo=p.tropo == "saastamoinen", tropo_residual=p.tropo_residual_fraction,
                                                humidity=p.humidity, sat_clock=(p.sat_clock_sigma_m, p.sat_clock_tau_s),
                                                ephemeris=(p.ephemeris_sigma_m, p.ephemeris_tau_s),
                                                multipath=(p.multipath_sigma_m, p.multipath_tau_s),
                                                elevation_weighting=p.elevation_weighting,
                                                airframe_margin=margin * DEG_TO_RAD if p.airframe_mask else None,
                                                sky_masks=tuple((m.from_deg * DEG_TO_RAD, m.to_deg * DEG_TO_RAD,
                                                                 m.below_deg * DEG_TO_RAD, m.start_s, m.end_s)
                                                                for m in p.sky_mask)),
                    outlier_every=g.outliers.every_s, outlier_size=g.outliers.size_m, geometry=geometry,
                    faults=tuple(g.faults), integrity=integrity_spec(sc) if g.mode == "pseudorange" else None)


def imu_faults(sc, dt):
    """imu.faults on the simulated increments (their faults.csv indices after gnss.faults'), or None."""
    if not sc.imu.faults:
        return None
    from harness.sensors.faults import ImuFaults, Record
    return ImuFaults(sc.imu.faults, dt, Record(), first_index=len(sc.gnss.faults) if sc.gnss.enabled else 0)


def integrity_spec(sc):
    """The integrity requirement; a loose filter monitoring integrity refuses the fixes its
    receiver's RAIM could not clear."""
    from harness.integrity import IntegritySpec
    i = sc.integrity
    return IntegritySpec(p_fa=i.p_fa, p_md=i.p_md, alert_h=i.alert_limit_h_m, alert_v=i.alert_limit_v_m,
                         refuse_alarmed=sc.filter.integrity != "none" and sc.filter.coupling == "loose", fde=i.fde)


def aiding_specs(sc):
    """The enabled aiding sensors' true error processes (SI), by name."""
    out = {}
    b, m, a = sc.baro, sc.mag, sc.airdata
    if b.enabled:
        out["baro"] = BaroSpec(rate_hz=b.rate_hz, bias_pa=b.bias_pa, drift_sigma_pa=b.drift_sigma_pa,
                               drift_tau_s=b.drift_tau_s, noise_pa=b.noise_pa, quantization_pa=b.quantization_pa,
                               lag_s=b.lag_s)
    if m.enabled:
        out["mag"] = MagSpec(rate_hz=m.rate_hz, year=mag_year(sc), hard_iron=tuple(v / GAUSS_TO_UT for v in m.hard_iron_ut),
                             soft_iron=tuple(tuple(r) for r in m.soft_iron),
                             misalignment=tuple(v * DEG_TO_RAD for v in m.misalignment_deg), noise=m.noise_ut / GAUSS_TO_UT)
    if a.enabled:
        out["airdata"] = AirdataSpec(rate_hz=a.rate_hz, airspeed_noise=a.airspeed_noise_mps,
                                     airspeed_bias=a.airspeed_bias_mps, airspeed_scale=a.airspeed_scale,
                                     angle_noise=a.angle_noise_deg * DEG_TO_RAD, alpha_bias=a.alpha_bias_deg * DEG_TO_RAD,
                                     beta_bias=a.beta_bias_deg * DEG_TO_RAD, lag_s=a.lag_s, vanes=a.vanes)
    return out


def aiding_sensors(sc, dt):
    """The enabled aiding sensors (sensors/aiding.py), each with its own random stream."""
    from harness.sensors import aiding
    out = {}
    for name, spec in aiding_specs(sc).items():
        if name == "baro":
            out[name] = aiding.Barometer(spec, dt, np.random.default_rng([sc.seed, RNG_BARO]))
        elif name == "mag":
            from harness.sensors.magfield import EarthField
            out[name] = aiding.Magnetometer(spec, dt, np.random.default_rng([sc.seed, RNG_MAG]), EarthField(spec.year))
        else:
            out[name] = aiding.AirData(spec, dt, np.random.default_rng([sc.seed, RNG_AIRDATA]))
    return out


def mag_year(sc, path=None):
    """The magnetic model's date: mag.date_year, else a recorded log's own date where it tells
    it, else the run's epoch."""
    from harness.sensors.magfield import EPOCH_YEAR
    if sc.mag.date_year is not None:
        return sc.mag.date_year
    log = config.sensor_log(sc, "mag") if sc.truth.source == "recorded" and path is not None else None
    if log is not None:
        year = flightlog.read(_file(path, "mag.file", log[0]), log[1]).year
        if year is not None:
            return year
    return EPOCH_YEAR


def aiding_belief(sc, path=None):
    """What the filter believes of its aiding (specs.AidingSpec): each update's noise from the
    sensor's own terms (the navigator turns them into metres and radians where it starts)."""
    on = set(sc.filter.aiding)
    if not on:
        return AidingSpec(mag_year=mag_year(sc, path))       # the date also serves a magnetometer alignment
    b, m, a, bel = sc.baro, sc.mag, sc.airdata, sc.filter.aid
    drift_rw_pa = math.sqrt(2.0 * b.drift_sigma_pa ** 2 / b.drift_tau_s)
    iron_ut = math.hypot(math.hypot(*m.hard_iron_ut), float(np.linalg.norm(m.soft_iron)) * MAG_FIELD_MAX_UT)
    speed = sc.truth.initial.speed_kts * KTS_TO_MPS
    air_log = config.sensor_log(sc, "airdata") if sc.truth.source == "recorded" and a.enabled and path else None
    if air_log is not None:             # a recorded log's typical flying airspeed, for its scale factor's part
        from harness.layout import AirRow
        from harness.sensors.aiding import AIRSPEED_MIN_MPS
        ias = flightlog.read(_file(path, "airdata.file", air_log[0]), air_log[1]).stream(
            "air", sc.airdata.instance, "airdata.instance")[:, AirRow.IAS]
        flying = ias[ias > AIRSPEED_MIN_MPS]
        speed = float(np.median(flying)) if flying.size else speed
    tas = math.sqrt(a.airspeed_noise_mps ** 2 + a.airspeed_bias_mps ** 2 + (a.airspeed_scale * speed) ** 2)
    return AidingSpec(baro="baro" in on, mag="mag" in on, airspeed="airspeed" in on,
                      baro_noise_pa=math.sqrt(b.noise_pa ** 2 + b.quantization_pa ** 2 / 12.0),
                      mag_noise=math.hypot(m.noise_ut, iron_ut) / GAUSS_TO_UT,
                      mag_misalignment=math.hypot(*m.misalignment_deg) * DEG_TO_RAD,
                      heading_sigma=(bel.mag_heading_sigma_deg * DEG_TO_RAD if bel.mag_heading_sigma_deg is not None
                                     else None),
                      tas_sigma=max(tas, 0.01), vanes=a.vanes,
                      alpha_sigma=max(math.hypot(a.angle_noise_deg, a.alpha_bias_deg), 0.01) * DEG_TO_RAD,
                      beta_sigma=max(math.hypot(a.angle_noise_deg, a.beta_bias_deg), 0.01) * DEG_TO_RAD,
                      baro_bias_state=bel.baro_bias_state,
                      baro_bias_sigma=bel.baro_bias_sigma_m, baro_bias_rw=bel.baro_bias_rw_m_rths,
                      baro_drift_rw_pa=drift_rw_pa, wind_sigma=bel.wind_sigma_mps, wind_rw=bel.wind_rw_mps_rths,
                      mag_year=mag_year(sc, path))


def multipath_states(sc):
    """Whether the filter gives the receiver's multipath its states (filter.gnss_correlated)."""
    g = sc.gnss
    return (g.enabled and g.mode == "pseudorange" and g.pseudorange.multipath_sigma_m > 0
            and sc.filter.gnss_correlated == "states" and sc.truth.source != "recorded")


def filter_spec(sc, path):
    f = sc.filter
    s = f.initial_sigma
    return FilterSpec(model=f.model, init=f.init, align_speed=f.align_speed_mps, zupt=f.zupt,
                      initial_sigma_pos=None if s.pos_m is None else _v(s.pos_m),
                      initial_sigma_vel=None if s.vel_mps is None else _v(s.vel_mps),
                      initial_sigma_att=_v(s.att_deg) * DEG_TO_RAD,
                      initial_att_error=None if f.initial_att_error_deg is None else _v(f.initial_att_error_deg) * DEG_TO_RAD,
                      use_velocity=f.measurements == "pos_vel", gate_max_rejections=f.gate_max_rejections,
                      propagation_hz=f.propagation_hz, q_scale=f.q_scale, unmodelled_tau=f.unmodelled_tau_s,
                      bias_tau=None if f.bias_tau_s == "grade" else f.bias_tau_s, plugin=f.plugin, plugin_options=dict(f.plugin_options),
                      plugin_dir=Path(path).parent, smoother=f.smoother, aiding=aiding_belief(sc, path), coupling=f.coupling,
                      multipath_tau=(sc.gnss.pseudorange.multipath_tau_s if multipath_states(sc) else None),
                      clock_noise=(sc.gnss.pseudorange.clock_bias_noise_m_rths,
                                   sc.gnss.pseudorange.clock_drift_noise_mps_rths),
                      integrity=f.integrity, p_fa=sc.integrity.p_fa, p_md=sc.integrity.p_md)


def manoeuvres(items):
    out = []
    for m in items:
        d = {"kind": m.type}
        for src, dst, k in (("duration_s", "duration", 1.0), ("heading_deg", "heading", DEG_TO_RAD),
                            ("bank_deg", "bank", DEG_TO_RAD), ("alt_m", "alt", 1.0), ("rate_mps", "rate", 1.0),
                            ("half_period_s", "half_period", 1.0), ("climb_m", "climb", 1.0),
                            ("glide_deg", "glide", DEG_TO_RAD), ("touchdown_m", "touchdown", 1.0),
                            ("brake", "brake", 1.0), ("distance_m", "distance", 1.0), ("speed_mps", "speed", 1.0),
                            ("max_rate_mps", "max_rate", 1.0), ("rnp_nm", "rnp", NM_TO_M)):
            if getattr(m, src, None) is not None and not (m.type == "approach" and src == "heading_deg"):
                d[dst] = getattr(m, src) * k
        if m.type == "approach" and m.lat_deg is not None:
            d["runway"] = (m.lat_deg * DEG_TO_RAD, m.lon_deg * DEG_TO_RAD, m.height_m, m.heading_deg * DEG_TO_RAD)
        if m.type == "route":
            d["waypoints"] = tuple((w.lat_deg * DEG_TO_RAD, w.lon_deg * DEG_TO_RAD, w.alt_m) for w in m.waypoints)
        for name in ("direction", "count"):
            if hasattr(m, name):
                d[name] = getattr(m, name)
        out.append(Manoeuvre(**d))
    return tuple(out)


def truth_source(sc, path):
    """A simulated source's truth: JSBSim (flown or a script), a bench, or a trajectory file."""
    tr = sc.truth
    if tr.source in ("trajectory", "static"):
        from harness.ins import earth              # numba: not before a JSBSim flight forks (_flown_ahead)
        gravity = earth.GRAVITY_MODELS[sc.ins.gravity_model]
    if tr.source == "trajectory":
        from harness.truth import trajectory
        from harness.truth.replay import ReplayTruth
        return ReplayTruth(trajectory.load(TrajectorySpec(file=_file(path, "truth.file", tr.file), gravity_model=gravity)))
    ini = tr.initial
    if tr.source == "static":
        from harness.truth.static import StaticTruth
        return StaticTruth(BenchSpec(rate_hz=tr.rate_hz, lat=ini.lat_deg * DEG_TO_RAD, lon=ini.lon_deg * DEG_TO_RAD,
                                     alt=ini.alt_m, heading=ini.heading_deg * DEG_TO_RAD, gravity_model=gravity))
    from harness.truth.jsbsim import JsbsimTruth, resolve_script
    script = None
    if tr.script is not None:
        script = resolve_script(tr.script, Path(path).parent)
        if script is None:
            raise UserError(f"{path}: truth.script: file not found: {tr.script!r} (looked beside the scenario and in "
                            "jsbsim's scripts/)")
    return JsbsimTruth(FlightSpec(aircraft=tr.aircraft, script=script, rate_hz=tr.rate_hz, lat=ini.lat_deg * DEG_TO_RAD,
                                  lon=ini.lon_deg * DEG_TO_RAD, alt=ini.alt_m, heading=ini.heading_deg * DEG_TO_RAD,
                                  speed=ini.speed_kts * KTS_TO_MPS, manoeuvres=manoeuvres(tr.manoeuvres),
                                  speed_given=config.changed(ini, "speed_kts") is not None,
                                  alt_given=config.changed(ini, "alt_m") is not None, on_ground=ini.on_ground,
                                  runway_heading=(ini.runway_heading_deg if ini.runway_heading_deg is not None
                                                  else ini.heading_deg) * DEG_TO_RAD,
                                  autopilot_hz=tr.autopilot_hz, flies_on=sc.autopilot.flies_on, flown_by=sc.autopilot.type,
                                  search_dir=Path(path).parent,
                                  environment=environment(tr.environment, sc.seed),
                                  air=any(getattr(sc, n).enabled for n in ("baro", "mag", "airdata"))))


def environment(env, seed):
    """The scenario's truth.environment as an EnvironmentSpec; what is left at its default leaves
    JSBSim's (or a script's) own."""
    from harness.specs import EnvironmentSpec, GustSpec
    from harness.truth.environment import SEVERITY, wind_at_20ft_mps

    def toward(from_deg, speed, up=0.0):
        a = from_deg * DEG_TO_RAD
        return (-speed * math.cos(a), -speed * math.sin(a), -up)

    w, tu = env.wind, env.turbulence
    wind = config.changed(w, "from_deg", "speed_mps", "shear_mps_per_km", "ref_height_m")
    sev = SEVERITY[tu.severity] if isinstance(tu.severity, str) else tu.severity
    w20 = tu.wind_at_20ft_mps if tu.wind_at_20ft_mps is not None else wind_at_20ft_mps(sev)
    return EnvironmentSpec(
        wind_ned=toward(w.from_deg, w.speed_mps) if wind else None, wind_toward=toward(w.from_deg, 1.0)[:2],
        shear_per_m=w.shear_mps_per_km / 1000.0,
        ref_height=w.ref_height_m,
        gusts=tuple(GustSpec(start=g.start_s, duration=g.duration_s, ned=toward(g.from_deg, g.speed_mps, g.up_mps))
                    for g in env.gusts),
        turbulence=None if tu.model == "none" else tu.model, severity=sev, wind_at_20ft=w20,
        seed=int(np.random.default_rng([seed, RNG_TURBULENCE]).integers(1, 2**31 - 1)),
        delta_t=env.atmosphere.delta_t_k if config.changed(env.atmosphere, "delta_t_k") else None,
        p_sl=env.atmosphere.sea_level_pressure_pa if config.changed(env.atmosphere, "sea_level_pressure_pa") else None)


def recorded_feed(sc, path, chunk_s, ahead=False):
    """What makes the recorded feed: a function of no arguments building it. The sections are
    checked here; with ``ahead`` a child process starts reading the files now
    (feeds/readahead.py), and the feed takes them when it is made, after numba's compiler has
    loaded meanwhile."""
    from harness.feeds.readahead import Reads
    from harness.feeds.recorded import RecordedFeed, reads
    imu, g = sc.imu, sc.gnss
    u = imu.units
    log = ImuLogSpec(file=_file(path, "imu.file", imu.file), format=imu.format, sampling=imu.sampling,
                     columns=imu.columns, time_scale=TIME[u.time], rate_scale=RATE[u.rate], accel_scale=ACCEL[u.accel],
                     time_offset=imu.time_offset_s, rate_hz=imu.rate_hz if "rate_hz" in imu.model_fields_set else None,
                     time_system=imu.time_system, instance=imu.instance)
    glog = sigmas_given = None
    if g.enabled:
        from harness.logs import gnss_format
        glog_of = config.sensor_log(sc, "gnss")
        gfile = _file(path, "gnss.file", g.file if g.file is not None else glog_of[0])
        fmt = glog_of[1] if glog_of else gnss_format(gfile)
        k = config.changed(g, "pos_sigma_m", "vel_sigma_mps")
        if k and fmt not in ("csv", *LOG_FORMATS):
            how = "RTKLIB .pos: scale them with gnss.quality_scale" if fmt == "pos" else "KF-GINS"
            raise UserError(f"{path}: gnss.{k}: the file gives its own sigmas ({how}); only used with gnss.csv's format")
        if k and fmt in LOG_FORMATS:
            sigmas_given = (gfile, fmt, k)            # checked against the log once it is read (make)
        if config.changed(g, "quality_scale") and fmt != "pos":
            raise UserError(f"{path}: gnss.quality_scale: only used with an RTKLIB .pos file")
        glog = GnssLogSpec(file=gfile, quality_scale=dict(g.quality_scale), min_sigma=g.min_sigma_m,
                           min_vel_sigma=g.min_vel_sigma_mps, pos_sigma=_v(g.pos_sigma_m), vel_sigma=_v(g.vel_sigma_mps),
                           outages=outages(g), outlier_every=g.outliers.every_s,
                           outlier_size=g.outliers.size_m, time_system=g.time_system, velocity_lag=g.velocity_lag_s,
                           format=fmt if fmt in LOG_FORMATS else None, instance=g.instance)
    ref = _file(path, "truth.file", sc.truth.file) if sc.truth.file else None
    ref_format = flightlog.format_of(ref) if ref is not None else None
    aiding = {}
    for name in ("baro", "mag", "airdata"):
        sec = getattr(sc, name)
        if sec.enabled:
            f, fmt = config.sensor_log(sc, name)
            aiding[name] = AidLogSpec(file=_file(path, f"{name}.file", f), format=fmt, instance=sec.instance,
                                      rate_hz=sec.rate_hz if "rate_hz" in sec.model_fields_set else None)
    autopilot = (log.file, imu.format) if imu.format in LOG_FORMATS else None
    start = {"align": "moving_fix", "gnss": "first_fix", "truth": "reference"}[sc.filter.init]
    against = ("its own GNSS" if sc.truth.file == imu.file else Path(sc.truth.file).name) if sc.truth.file else None
    desc = f"recorded {Path(imu.file).name}" + (f" against {against}" if against else "")
    # the reference's point from the IMU (body axes), where it is not the IMU's
    ref_offset = None
    if sc.truth.lever_arm_m is not None:
        ref_offset = _v(sc.truth.lever_arm_m) - _v(sc.imu.lever_arm_m or (0.0, 0.0, 0.0))
    read = Reads(reads(log, glog, ref, ref_format, aiding, autopilot), ahead=ahead)

    def make():
        try:
            if read.ahead:
                load_numba()
            read.logs()
            if sigmas_given is not None and flightlog.read(*sigmas_given[:2]).gnss_sigmas:
                raise ScenarioError(f"gnss.{sigmas_given[2]}", "the log gives its receiver's own accuracies; only "
                                    "used with a log that has none (its fixes then take these)")
            return RecordedFeed(log, glog, ref, duration=sc.duration_s, start=start,
                                align_speed=sc.filter.align_speed_mps, chunk_s=chunk_s, description=desc,
                                ref_offset=ref_offset, ref_format=ref_format, aiding=aiding, autopilot=autopilot,
                                mounting_auto=imu.mounting_rpy_deg == "auto", read=read)
        finally:
            read.close()
    return make


def load_numba():
    """numba's first call in a process loads its compiler's registries (0.3-0.5 s, once): made
    early where a child is reading the recorded files meanwhile."""
    from harness.ins import earth
    earth.radii(0.0)


# ---------------------------------------------------------------- the parts
def parts(sc, path, opts: RunOptions):
    """The feed, the navigator and the sinks of one run."""
    with named(path, sc):
        return _parts(config.resolve(sc), path, opts)


def _flown_ahead(source, blocks):
    """The JSBSim flight in a child process ahead of the loop (truth/ahead.py), where that is
    possible (before any thread starts), else ``source`` as it is. It forks before the run's
    other parts and numba are loaded, so that those load while the flight goes."""
    from harness.truth import ahead
    if ahead.available():
        try:
            return ahead.AheadTruth(source, blocks)
        except OSError:           # no process to be had (a limit reached): the flight stays in this one
            pass
    return source


def _parts(sc, path, opts):
    wall0 = opts.wall0 if opts.wall0 is not None else time.perf_counter()
    url = opts.mavlink or sc.mavlink.url
    if sc.mavlink.peers == "first" and url is not None and not url.startswith("udpin:"):
        raise ScenarioError("mavlink.peers", f"'first' restricts a udpin: server's stream; --mavlink {url} sends "
                            "to one address")
    tlog = None
    if url or opts.tlog:
        tlog = (Path(opts.folder) / "run.tlog") if opts.folder is not None else opts.tlog
    realtime = opts.realtime if opts.realtime is not None else (1.0 if url else 0.0)
    paced = realtime > 0
    chunk_s = PACED_CHUNK_S if paced else CHUNK_S
    recorded = sc.truth.source == "recorded"
    if not recorded:
        from harness.truth.replay import ReplayTruth
        source = ReplayTruth(opts.truth) if opts.truth is not None else truth_source(sc, path)
        if source.script and config.gives_way(sc, "imu.rate_hz") and not divides(source.rate_hz, sc.imu.rate_hz):
            # the bundled default's 100 Hz gives way to the nearest rate below it that a script's step allows
            rate = max(d for d in range(1, int(sc.imu.rate_hz) + 1) if divides(source.rate_hz, d))
            sc = sc.model_copy(update={"imu": sc.imu.model_copy(update={"rate_hz": float(rate)})})
        n_per, dt = imu_interval(source, sc.imu.rate_hz)
        chunk_epochs = max(1, int(round(chunk_s / dt)))
        steered = getattr(source, "steered", False)
        if steered:                   # the autopilot's period in IMU epochs: the lockstep's short chunks
            if source.ap_every % n_per:
                raise ScenarioError("autopilot.flies_on", f"'estimate': the autopilot's period ({source.ap_every} truth "
                                    f"steps, truth.autopilot_hz) must be a whole number of IMU intervals ({n_per} "
                                    "steps): the estimate exists at IMU epochs; give truth.autopilot_hz "
                                    f"{sc.imu.rate_hz / max(1, round(sc.imu.rate_hz / sc.truth.autopilot_hz)):g}")
            batch_epochs, chunk_epochs = chunk_epochs, source.ap_every // n_per
        elif opts.ahead and sc.truth.source == "jsbsim" and opts.truth is None and sc.autopilot.type == "internal":
            source = _flown_ahead(source, truth_blocks(epochs(sc.duration_s, dt), chunk_epochs, n_per))
    else:
        make_feed = recorded_feed(sc, path, chunk_s, ahead=opts.ahead)
    # the rest of the run's parts (and numba, their kernels) while the flight may be flying ahead
    # or the recorded files be read
    from harness.filter.navigator import EkfNavigator, FreeInertial
    from harness.ins import earth
    from harness.ins.frontend import FrontEnd
    from harness.outputs import sinks as S
    imu_true, belief = imu_specs(sc)
    feed = make_feed() if recorded else None
    rpy = sc.imu.mounting_rpy_deg
    m_imu = mounting([feed.mounting_rpy] if rpy == "auto" else rpy)       # auto: the recorded feed's estimate
    ins = InsSpec(gravity_model=earth.GRAVITY_MODELS[sc.ins.gravity_model], compensation=sc.ins.compensation,
                  mounting=m_imu)
    fspec = filter_spec(sc, path)
    if recorded:
        lever_imu = _v(sc.imu.lever_arm_m or (0.0, 0.0, 0.0))
        lever_ant = _v(sc.gnss.lever_arm_m or (0.0, 0.0, 0.0))
    else:
        from harness.feeds.simulated import SimulatedFeed
        from harness.sensors.gnss import make_receiver
        from harness.sensors.imu import ImuErrorModel
        lever_imu = _v(sc.imu.lever_arm_m if sc.imu.lever_arm_m is not None else source.lever_arms[0])
        lever_ant = _v(sc.gnss.lever_arm_m if sc.gnss.lever_arm_m is not None else source.lever_arms[1])
        gspec = gnss_spec(sc, geometry=bool(url or tlog), source=source)
        receiver = make_receiver(gspec, np.random.default_rng([sc.seed, RNG_GNSS])) if sc.gnss.enabled else None
        errors = ImuErrorModel(imu_true, dt, np.random.default_rng([sc.seed, RNG_IMU]))
        day = sc.truth.environment.atmosphere
        kind, more = SimulatedFeed, {}
        if sc.autopilot.type == "ardupilot":          # ArduPilot's physics frames (harness/ardupilot)
            from harness.ardupilot.feed import ArduPilotFeed, components
            kind, more = ArduPilotFeed, components(sc, path, source)
        feed = kind(source, errors, receiver, gspec, n_per=n_per, duration=sc.duration_s, r_imu=lever_imu,
                    r_ant=lever_ant, mounting=m_imu, chunk_epochs=chunk_epochs,
                    want_fix0=sc.filter.init in ("gnss", "align") and sc.gnss.enabled,
                    aiding=aiding_sensors(sc, dt), day=(day.delta_t_k, day.sea_level_pressure_pa),
                    imu_faults=imu_faults(sc, dt), **more)
    dt = feed.dt
    frontend = FrontEnd(imu_true, sc.ins.compensation, m_imu, dt)
    rng = np.random.default_rng([sc.seed, RNG_FILTER])
    lever = lever_ant - lever_imu
    model = sc.filter.model
    if model == "none":
        nav = FreeInertial(fspec, ins, frontend, dt, lever, rng)
    elif model == "plugin" or opts.navigator is not None:
        from harness.filter.plugin import PluginNavigator, check_class, load_class
        cls = opts.navigator or load_class(fspec.plugin, fspec.plugin_dir)
        name = fspec.plugin or f"{cls.__module__}:{cls.__qualname__}"
        if opts.navigator is not None:
            check_class(cls, f"navigator={name}")
        nav = PluginNavigator(fspec, ins, frontend, dt, lever, rng, belief, cls, name)
    else:
        nav = EkfNavigator(fspec, ins, frontend, dt, lever, rng, belief, cg=-lever_imu)
    if fspec.smoother == "rts" and not isinstance(nav, EkfNavigator):
        raise ScenarioError("filter.smoother", "'rts' smooths the built-in EKF's error states; a plug-in navigator "
                            "has none")
    windows = outages(sc.gnss)
    sinks, collector, series = [], None, None
    if not opts.quiet:
        sinks.append(S.Progress(feed.n_epochs * dt, sc.name, compiling=not kernels_cached()))
    if opts.folder is not None:
        pulses = (not recorded) and imu_true.quantized
        raw = (not recorded) and sc.gnss.enabled and sc.gnss.mode == "pseudorange"
        sensors = [n for n in ("baro", "mag", "airdata") if getattr(sc, n).enabled]
        files_sink = S.RunFiles(opts.folder, config.dump_resolved(sc), wall0, pulses=pulses, raw=raw, sensors=sensors,
                                aiding=bool(sc.filter.aiding))
        if opts.plots:
            title = f"{sc.name}: {feed.description}, IMU {sc.imu.grade}, filter {configuration_label(configuration(sc))}"
            from harness.filter.navigator import chi2_gate
            sinks.append(S.Plots(Path(opts.folder) / "plots", title, windows, feed.n_epochs, gate=chi2_gate,
                                 per_satellite=sc.filter.coupling == "tight"))
    if url or tlog:
        from harness.outputs.mavlink import MavlinkSink
        # GPS_RAW_INT goes out with each fix (the nominal rate is what MESSAGE_INTERVAL reports)
        gnss_rate = (sc.gnss.rate_hz if not recorded else feed.gnss_rate_hz or 1.0) if sc.gnss.enabled else 0.0
        mspec = MavlinkSpec(url=url, tlog=tlog, realtime=realtime, truth=sc.mavlink.truth, hil=sc.mavlink.hil,
                            rates=dict(sc.mavlink.rates or {}), params=mavlink_params(sc),
                            where="mavlink.url" if url == sc.mavlink.url and not opts.mavlink else "--mavlink",
                            hil_profile=sc.mavlink.hil_profile, peers=sc.mavlink.peers,
                            sensors=tuple(n for n in ("baro", "mag", "airdata") if getattr(sc, n).enabled),
                            baro_rate_hz=sc.baro.rate_hz if sc.baro.enabled else 0.0)
        sinks.append(MavlinkSink(mspec, 1.0 / dt, gnss_rate, dt))
    elif paced:
        sinks.append(S.Pacing(realtime))
    legs = tuple(getattr(source, "legs", ((), ()))[0]) if not recorded else ()
    path_sink = None
    if legs:
        from harness.outputs.path import PathSink
        path_sink = PathSink(legs, Path(opts.folder) if opts.folder is not None else None,
                             keep=opts.plots and opts.folder is not None, outages=windows,
                             title=f"{sc.name}: the desired path, flown on the {sc.autopilot.flies_on}")
        sinks.append(path_sink)
    if getattr(feed, "autopilot", None) is not None:
        from harness.outputs.autopilot import AutopilotSink
        sinks.append(AutopilotSink(feed.autopilot, feed.autopilot_name,
                                   Path(opts.folder) if opts.folder is not None else None, feed.reference_at,
                                   plot=opts.plots, outages=windows,
                                   title=f"{sc.name}: {feed.autopilot_name} beside the harness's {sc.filter.model}"))
    monitored = not recorded and sc.gnss.enabled and sc.gnss.mode == "pseudorange"
    from harness.sensors.faults import injected
    if monitored or (not recorded and injected(sc)):
        from harness.outputs.integrity import IntegritySink
        from harness.sensors.faults import describe
        tight_monitor = sc.filter.coupling == "tight" and sc.filter.integrity != "none"
        gnss_faults = sc.gnss.faults if sc.gnss.enabled else []
        sinks.append(IntegritySink(integrity_spec(sc) if monitored else None, "filter" if tight_monitor else "receiver",
                                   sc.filter.integrity, gnss_faults, describe(gnss_faults, sc.imu.faults),
                                   Path(opts.folder) if opts.folder is not None else None, plot=opts.plots,
                                   title=f"{sc.name}: integrity ({'the filter' if tight_monitor else 'the receiver'}"
                                         f"'s monitor), seed {sc.seed}"))
    if opts.keep:
        collector = S.Collector()
        sinks.append(collector)
    if opts.series_every_s:
        series = S.Series(int(round(opts.series_every_s / dt)))
        sinks.append(series)
    smoothed = None
    if fspec.smoother == "rts":
        from harness.filter.smoother import node_dtype
        from harness.filter.smoother import Recorder
        smoothed = Recorder(opts.folder, node_dtype(nav.nx), keep=opts.keep)
    if opts.folder is not None:       # closed last: summary.json is the last byte, its wall_s the whole
        sinks.append(files_sink)
    # a recorded log's own rates (its IMU grid, the median interval of its fixes), not the scenario's defaults
    source_hz = getattr(getattr(feed, "source", None), "rate_hz", None)   # the truth's stepping (None: a recorded log)
    rates = {"imu_rate_hz": round(1.0 / dt, 6) if recorded else sc.imu.rate_hz,
             "truth_rate_hz": None if recorded or source_hz is None else round(float(source_hz), 6),
             "gnss_rate_hz": (round(feed.gnss_rate_hz, 6) if recorded else sc.gnss.rate_hz) if sc.gnss.enabled else 0}
    header = {"schema": SCHEMA, "scenario": sc.name, "seed": sc.seed, "duration_s": None, **rates,
              "filter_model": sc.filter.model, "wall_s": None, "loop_s": None, "speed_x_realtime": None,
              "truth": feed.description, "configuration": configuration(sc)}
    lock = None
    if not recorded and steered:
        from harness.lockstep import Lockstep
        lock = Lockstep(source, m_imu, dt, batch_epochs)
    return Parts(scenario=sc, feed=feed, navigator=nav, sinks=sinks, header=header, outages=windows,
                 collector=collector, series=series, wall0=wall0, smoothed=smoothed, lockstep=lock, legs=legs,
                 path=path_sink)


SCHEMA = 1


def configuration(sc):
    """What a run varied beyond its scenario's name, resolved (summary.json ``configuration``,
    every plot title, report row and comparison row): the filter, its coupling, smoother and
    aiding, what it is told of the IMU, the GNSS mode and the sky's masks."""
    fl = sc.filter
    belief = fl.imu.grade or ("the sensor's terms" if not config.changed(fl.imu, "gyro", "accel",
                                                                          "calibration_residual_fraction")
                              else "the sensor's, with terms changed")
    return {"filter_model": fl.model, "coupling": fl.coupling if sc.gnss.enabled else None, "smoother": fl.smoother,
            "aiding": list(fl.aiding), "init": config.resolve_init(sc), "imu_grade": sc.imu.grade,
            "filter_imu_belief": belief, "gnss_mode": sc.gnss.mode if sc.gnss.enabled else None,
            "sky_masks": len(sc.gnss.pseudorange.sky_mask) if sc.gnss.enabled and sc.gnss.mode == "pseudorange" else 0,
            "plugin": fl.plugin}


def configuration_label(c):
    """The configuration in a few words: 'psi15 tight, rts, aiding baro+mag, told tactical'."""
    parts = [c["filter_model"] + (f" {c['coupling']}" if c.get("coupling") else "")]
    if c.get("smoother") not in (None, "none"):
        parts.append(f"smoother {c['smoother']}")
    if c.get("aiding"):
        parts.append("aiding " + "+".join(c["aiding"]))
    if c.get("filter_imu_belief") and c["filter_imu_belief"] != "the sensor's terms":
        parts.append(f"told {c['filter_imu_belief']}")
    if c.get("sky_masks"):
        parts.append(f"{c['sky_masks']} sky mask(s)")
    return ", ".join(parts)


def mavlink_params(sc):
    """The read-only parameters a ground station reads (PARAM_VALUE)."""
    return (("HRN_SEED", float(sc.seed)), ("HRN_DURATION", float(sc.duration_s)),
            ("HRN_IMU_RATE", float(sc.imu.rate_hz)), ("HRN_GNSS_RATE", float(sc.gnss.rate_hz)),
            ("HRN_IMU_GRADE", float(config.GRADES.index(sc.imu.grade))),
            ("HRN_FILTER", float(config.FILTER_MODELS.index(sc.filter.model))))
