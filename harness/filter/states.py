"""Error-state and kernel layouts by name, one place for every model.

Navigation errors are estimate minus truth: dr position (NED metres), dv velocity (NED), psi
attitude with C_b_n(est) = (I - [psi x]) C_b_n(true). Sensor states are what is left of each
sensor error after the current estimate is removed (truth minus estimate), so the feedback adds
them to the estimate: bg/ba gyro/accelerometer biases (body, SI), sg/sa scale-factor errors
(dimensionless). Each block is three states; ``Err`` gives its first index, ``Idx`` its slice.
"""
from enum import IntEnum


class Err(IntEnum):
    DR = 0
    DV = 3
    PSI = 6
    BG = 9
    BA = 12
    SG = 15
    SA = 18


class Idx:
    DR = slice(Err.DR, Err.DR + 3)
    DV = slice(Err.DV, Err.DV + 3)
    PSI = slice(Err.PSI, Err.PSI + 3)
    BG = slice(Err.BG, Err.BG + 3)
    BA = slice(Err.BA, Err.BA + 3)
    SG = slice(Err.SG, Err.SG + 3)
    SA = slice(Err.SA, Err.SA + 3)
    NAV = slice(Err.DR, Err.PSI + 3)      # the 9 navigation states graded by NEES


class Model(IntEnum):
    SIMPLIFIED9 = 0      # the paper's eq. 4-6
    PSI9 = 1             # eq. 3, the full psi-angle model
    PSI15 = 2            # + gyro and accelerometer biases
    PSI21 = 3            # + scale factors


MODELS = {"simplified9": (Model.SIMPLIFIED9, 9), "psi9": (Model.PSI9, 9), "psi15": (Model.PSI15, 15),
          "psi21": (Model.PSI21, 21)}


class Est(IntEnum):
    """The estimated sensor errors removed from the increments before the INS (``xb``)."""
    BG = 0
    BA = 3
    SG = 6
    SA = 9
    BARO = 12            # baro bias, m (pressure altitude minus height)
    WIND = 13            # wind north, east, m/s (where the air goes)
    CLOCK = 15           # receiver clock bias (m) and drift (m/s), as ranges (filter.coupling: tight)
    MP = 17              # the multipath of the satellites on the receiver's channels, m (MP_CHANNELS)
    N = 17 + 12


class AidState(IntEnum):
    """The aiding states a filter may add after its model's (``aid_idx`` holds where each
    starts in the error state, -1 when absent): the baro bias (1), the wind north and east (2).
    Their errors follow the sensor states' sign, truth minus estimate."""
    BARO = 0
    WIND = 1
    CLOCK = 2            # the receiver clock: bias then drift (2)
    MULTIPATH = 3        # the multipath on each channel's satellite (MP_CHANNELS), Gauss-Markov
    N = 4


MP_CHANNELS = int(Est.N) - int(Est.MP)   # channels the multipath states follow satellites on


class Aiding(IntEnum):
    """The aiding updates, each with its own gate and counters (``astats[Aiding.X]``)."""
    BARO = 0
    MAG = 1
    TAS = 2
    N = 3


class AidCfg(IntEnum):
    """The aiding measurements' settings (``aid_cfg``): variances (m^2, rad^2, (m/s)^2), the
    aiding states' random-walk densities, the gate, the reference field (NED, gauss: the
    magnetic model at the estimate's position) and the CG (where the aiding sensors are) from
    the IMU, body axes, m."""
    VAR_BARO = 0
    VAR_HEADING = 1
    VAR_TAS = 2
    Q_BARO = 3
    Q_WIND = 4
    GATE = 5
    MAG_N = 6
    MAG_E = 7
    MAG_D = 8
    CG_X = 9
    CG_Y = 10
    CG_Z = 11
    TAS_MIN = 12
    Q_CLOCK_BIAS = 13    # the receiver clock's random walks, m^2/s and (m/s)^2/s
    Q_CLOCK_DRIFT = 14
    GATE_SAT = 15        # the per-satellite gate (pseudorange and rate: 2 dof)
    VAR_ALPHA = 16       # the vanes' angle of attack and sideslip, rad^2
    VAR_BETA = 17
    GATE_AIR = 18        # the air-velocity vector's gate (3 dof)
    MP_TAU = 19          # the multipath's correlation time, s
    N = 20


class Q(IntEnum):
    """White-noise densities driving the model (``qc``): gyro and accelerometer noise, then the
    random walks of the bias and scale-factor states."""
    G = 0
    A = 3
    BG = 6
    BA = 9
    SG = 12
    SA = 15
    N = 18


class Unmod(IntEnum):
    """Squared 1-sigma coefficients of errors without a state (``un``, (3, 3, 3))."""
    G_RATE = 0           # gyro, per (rad/s)^2 of rate (misalignment, scale factor)
    G_FORCE = 1          # gyro, per (m/s^2)^2 of specific force (g-sensitivity)
    A_FORCE = 2          # accelerometer, per (m/s^2)^2 (misalignment, scale factor)
    N = 3


class Acc(IntEnum):
    """Sums over the intervals since the last propagation (``acc``)."""
    F = 0                # specific-force increments
    W = 3                # angle increments
    COUNT = 6
    N = 8


class Lp(IntEnum):
    """Low-passed specific forces (``f_lp``): body axes over 60 s (the unmodelled errors' slow
    mean), navigation axes over 1 s (the force a heading error keeps rotating, without the noise)."""
    F_BODY_SLOW = 0
    F_NAV_FAST = 3
    N = 6


class Stat(IntEnum):
    """Update counters (``stats``): NIS sum and counts of the accepted, rejected, forced updates,
    and the recoveries from a run of rejections (filter.gate_max_rejections): an inflation of
    the navigation covariance (the update then taken: ``FORCED``), a reset from a GNSS fix when
    the run went on after one (``RESETS``); ``EVENTS``: how many of them are in the events table."""
    NIS_SUM = 0
    USED = 1
    REJECTED = 2
    IN_A_ROW = 3         # rejections in a row
    MAX_IN_A_ROW = 4     # ... after which the filter, not the measurement, is the likelier culprit
    FORCED = 5           # updates taken after an inflation of the covariance
    INFLATED = 6         # 1 from an inflation until an update passes the gate unaided
    RESETS = 7
    EVENTS = 8
    N = 9


class Event(IntEnum):
    """One recovery (``events`` rows): when, which (layout.Recovery), the NIS that set it off and
    the factor the navigation covariance was inflated by."""
    T = 0
    KIND = 1
    NIS = 2
    FACTOR = 3
    N = 4


MAX_EVENTS = 1000        # recoveries recorded per run (all are counted)


MAX_ROWS = 6             # measurement rows stacked into one update
