"""What the harness adds to a JSBSim aircraft: lever arms and autopilot tuning.

Looked up as ``aircraft/<name>/harness.yaml`` beside the scenario, in the working directory, or
in the shipped aircraft data (harness.shipped); an
aircraft folder there that also holds ``<name>.xml`` is a user's own JSBSim model and is flown
from there.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from pathlib import Path

import yaml

from harness.shipped import aircraft_dir
from harness.units import DEG_TO_RAD, KTS_TO_MPS

PROJECT_AIRCRAFT = aircraft_dir()


@dataclass(frozen=True)
class Gains:
    """Python-side autopilot gains (SI: rad, s, m/s). Signs are JSBSim's surface conventions."""
    roll_kp: float = 2.0          # aileron per rad of bank error
    roll_ki: float = 0.3
    roll_kd: float = 0.4          # aileron per rad/s of roll rate
    pitch_kp: float = 3.0         # elevator per rad of pitch error
    pitch_kd: float = 0.8
    pitch_ki: float = 0.5
    climb_kp: float = 0.03        # pitch (rad) per m/s of climb-rate error
    climb_ki: float = 0.01
    alt_kp: float = 0.15          # climb rate (m/s) per m of altitude error
    heading_kp: float = 1.2       # bank (rad) per rad of heading error
    speed_kp: float = 0.05        # throttle per m/s
    speed_ki: float = 0.01
    yaw_damper: float = 0.5       # rudder per rad/s of yaw rate (washed out)
    max_bank_deg: float = 30.0
    max_pitch_deg: float = 15.0
    steer_kp: float = 2.0         # nose wheel and rudder per rad of heading error, on the ground
    steer_kd: float = 1.0         # per rad/s of yaw rate
    taxi_kp: float = 0.1          # throttle per m/s of ground-speed error
    taxi_ki: float = 0.05
    diff_brake: float = 0.3       # brake on the inner side per unit of steering
    max_diff_brake: float = 0.3


@dataclass(frozen=True)
class GroundParams:
    """The speeds and heights of a whole flight's ends (SI; harness.yaml ``ground`` in kts, deg, m).
    None: derived from the stall speed (rotate 1.15, climb 1.5, approach 1.3 times it)."""
    rotate_kts: float | None = None
    climb_kts: float | None = None
    approach_kts: float | None = None
    rotate_pitch_deg: float = 8.0
    climb_rate_mps: float = 3.0
    flare_height_m: float = 6.0
    cg_height_m: float | None = None      # CG above the ground on the wheels; None: measured at a ground start
    circuit_kts: float | None = None      # the airspeed held after a takeoff; None: the climb speed
    taxi_decel_mps2: float = 1.0

    def resolved(self, stall_kts, cg_height_m):
        """SI values (m/s, rad, m), or None when a speed is neither given nor derivable."""
        def speed(v, k):
            if v is not None:
                return v * KTS_TO_MPS
            return None if stall_kts is None else k * stall_kts * KTS_TO_MPS
        out = SimpleNamespace(rotate_speed=speed(self.rotate_kts, 1.15), climb_speed=speed(self.climb_kts, 1.5),
                              approach_speed=speed(self.approach_kts, 1.3),
                              rotate_pitch=self.rotate_pitch_deg * DEG_TO_RAD,
                              climb_rate=self.climb_rate_mps, flare_height=self.flare_height_m,
                              cg_height=self.cg_height_m if self.cg_height_m is not None else cg_height_m,
                              taxi_decel=self.taxi_decel_mps2)
        return out


@dataclass(frozen=True)
class AircraftInfo:
    name: str
    model_dir: Path | None                  # folder holding <name>/<name>.xml, None for bundled
    imu_lever_arm_m: tuple = (0.0, 0.0, 0.0)        # IMU from CG, body axes (forward, right, down)
    gnss_lever_arm_m: tuple = (0.0, 0.0, 0.0)       # GNSS antenna from CG, body axes
    gnss_mask_margin_deg: float = 5.0                # the airframe hides what is below the wing plane tilted up this
    gains: Gains = field(default_factory=Gains)
    stall_speed_kts: float | None = None            # clean stall, calibrated; None: unknown
    ground: GroundParams = field(default_factory=GroundParams)
    trim_kts: float | None = None                   # level-flight trim point used when a scenario gives none
    trim_alt_m: float | None = None
    ardupilot: dict | None = None                   # ArduPilot's servo map and parameter files (harness/ardupilot)
    meta_dir: Path | None = None                    # the folder of the harness.yaml read


def search_dirs(scenario_dir=None):
    dirs = []
    if scenario_dir is not None:
        for p in [Path(scenario_dir), *Path(scenario_dir).resolve().parents]:
            if (p / "aircraft").is_dir():
                dirs.append(p / "aircraft")
                break
    dirs += [Path.cwd() / "aircraft", PROJECT_AIRCRAFT]
    seen, out = set(), []
    for d in dirs:
        r = d.resolve()
        if r not in seen and r.is_dir():
            seen.add(r)
            out.append(r)
    return out


def bundled_aircraft(jsbsim_root):
    root = Path(jsbsim_root) / "aircraft"
    return sorted(p.name for p in root.iterdir() if (p / f"{p.name}.xml").is_file())


def find(name, jsbsim_root, scenario_dir=None):
    """AircraftInfo for ``name``, or None if neither the project nor JSBSim has it."""
    meta, model_dir, meta_dir = {}, None, None
    for d in search_dirs(scenario_dir):
        folder = d / name
        if (folder / "harness.yaml").is_file() and not meta:
            meta = yaml.safe_load((folder / "harness.yaml").read_text()) or {}
            meta_dir = folder
        if (folder / f"{name}.xml").is_file() and model_dir is None:
            model_dir = d
    if model_dir is None and name not in bundled_aircraft(jsbsim_root):
        return None
    gains = Gains(**meta.get("autopilot", {}))
    return AircraftInfo(name=name, model_dir=model_dir,
                        imu_lever_arm_m=tuple(meta.get("imu_lever_arm_m", (0.0, 0.0, 0.0))),
                        gnss_lever_arm_m=tuple(meta.get("gnss_lever_arm_m", (0.0, 0.0, 0.0))),
                        gnss_mask_margin_deg=float(meta.get("gnss_mask_margin_deg", 5.0)),
                        gains=gains, stall_speed_kts=meta.get("stall_speed_kts"),
                        ground=GroundParams(**meta.get("ground", {})),
                        trim_kts=meta.get("trim", {}).get("speed_kts"), trim_alt_m=meta.get("trim", {}).get("alt_m"),
                        ardupilot=meta.get("ardupilot"), meta_dir=meta_dir)
