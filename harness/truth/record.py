"""The truth record: one row per truth step, columns by name (SI, radians).

Rows are states at times t_k; ``W*`` is the body rate w.r.t. inertial space and ``F*`` the
specific force at the CG, both in body axes, sampled at t_k and applied over [t_k, t_k+1]
(JSBSim's rectangular rotational integrator; ``F*`` is already the effective specific force of
the interval, see truth/jsbsim.py).
"""
from dataclasses import dataclass



class T:
    """Column indices of a truth chunk."""
    T = 0; LAT = 1; LON = 2; H = 3
    VN = 4; VE = 5; VD = 6
    ROLL = 7; PITCH = 8; YAW = 9
    WX = 10; WY = 11; WZ = 12
    FX = 13; FY = 14; FZ = 15
    N = 16
    POS = slice(1, 4); VEL = slice(4, 7); ATT = slice(7, 10)
    W = slice(10, 13); F = slice(13, 16)
    NAV9 = slice(1, 10)


@dataclass(frozen=True)
class TruthInfo:
    """What a truth source says about itself before it runs."""
    rate_hz: float           # truth step rate
    duration_s: float        # how long it will run (may be shorter than asked for a script)
    aircraft: str
    description: str
