"""What the harness adds to a JSBSim aircraft: lever arms and autopilot tuning.

Looked up as ``aircraft/<name>/harness.yaml`` in the project (or beside the scenario); an
aircraft folder there that also holds ``<name>.xml`` is a user's own JSBSim model and is flown
from there.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

PROJECT_AIRCRAFT = Path(__file__).resolve().parents[2] / "aircraft"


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


@dataclass(frozen=True)
class AircraftInfo:
    name: str
    model_dir: Path | None                  # folder holding <name>/<name>.xml, None for bundled
    imu_lever_arm_m: tuple = (0.0, 0.0, 0.0)        # IMU from CG, body axes (forward, right, down)
    gnss_lever_arm_m: tuple = (0.0, 0.0, 0.0)       # GNSS antenna from CG, body axes
    gains: Gains = field(default_factory=Gains)
    stall_speed_kts: float | None = None            # clean stall, calibrated; None: unknown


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
    meta, model_dir = {}, None
    for d in search_dirs(scenario_dir):
        folder = d / name
        if (folder / "harness.yaml").is_file() and not meta:
            meta = yaml.safe_load((folder / "harness.yaml").read_text()) or {}
        if (folder / f"{name}.xml").is_file() and model_dir is None:
            model_dir = d
    if model_dir is None and name not in bundled_aircraft(jsbsim_root):
        return None
    gains = Gains(**meta.get("autopilot", {}))
    return AircraftInfo(name=name, model_dir=model_dir,
                        imu_lever_arm_m=tuple(meta.get("imu_lever_arm_m", (0.0, 0.0, 0.0))),
                        gnss_lever_arm_m=tuple(meta.get("gnss_lever_arm_m", (0.0, 0.0, 0.0))),
                        gains=gains, stall_speed_kts=meta.get("stall_speed_kts"))
