"""Feeds: where a run's data come from, as chunks (the records below).

A feed is simulated (a truth source, then the sensor models: feeds/simulated.py) or recorded
(log readers: feeds/recorded.py); both yield the same chunks, so everything downstream (the
navigator, the sinks) works the same for both. A feed has ``dt`` (the IMU interval),
``n_epochs`` (how many it expects after epoch 0), ``description``, ``initial()``, ``chunks()``
and ``summary()`` (its figures for summary.json).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from harness.errors import ScenarioError
from harness.layout import MAG_B, Aid, AirRow, BaroRow
from harness.specs import divisors


def divides(truth_rate_hz, imu_rate_hz):
    """Whether an IMU rate divides a truth rate (to 1e-3: scripts give dt = 0.008333 s)."""
    ratio = truth_rate_hz / imu_rate_hz
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-3 * ratio


def imu_interval(source, imu_rate_hz):
    """(truth steps per IMU interval, the interval in s): the IMU rate must divide the truth's."""
    ratio = source.rate_hz / imu_rate_hz
    n_per = int(round(ratio))
    if not divides(source.rate_hz, imu_rate_hz):
        raise ScenarioError("imu.rate_hz", f"{imu_rate_hz:g} Hz must divide the truth rate ({source.rate_hz:g} Hz from "
                            f"{'the script' if source.script else 'truth.rate_hz'}); allowed: {divisors(source.rate_hz)}")
    return n_per, n_per / source.rate_hz


def epochs(duration, dt):
    """The IMU epochs after epoch 0 in ``duration`` s at ``dt``."""
    return int(np.floor(duration / dt + 1e-9))


def truth_blocks(n_epochs, chunk, n_per):
    """The numbers of truth steps a simulated feed asks its source for, in order: ``chunk``
    epochs of ``n_per`` steps each, the last chunk what is left (truth/ahead.py flies them)."""
    return [min(chunk, n_epochs - k) * n_per for k in range(0, n_epochs, chunk)]


@dataclass
class Initial:
    """Epoch 0 of a run."""
    truth: np.ndarray                  # (Nav9,) truth at the IMU; NaN where there is no reference
    w: np.ndarray                      # (3,) the IMU's row 0, IMU axes: body rate, rad/s ...
    f: np.ndarray                      # (3,) ... and specific force, m/s^2
    fix: Optional[np.ndarray] = None   # (Fix.N,) a fix at t = 0, when the navigator starts from one
    preroll_w: Optional[np.ndarray] = None   # (n, 3) IMU samples before epoch 0 (recorded logs),
    preroll_f: Optional[np.ndarray] = None   # IMU axes, for levelling
    mag_b: Optional[np.ndarray] = None       # (3,) a recorded magnetometer's mean about epoch 0 (body axes): the
                                             # heading of an alignment at rest (filter.init align)


@dataclass
class Chunk:
    """IMU epochs k0+1 .. k0+c of a run, each at the end of its interval."""
    k0: int
    t: np.ndarray                      # (c,) s
    dtheta: np.ndarray                 # (c, 3) measured increments, IMU axes, rad ...
    dv: np.ndarray                     # (c, 3) ... and m/s, as the sensor outputs them
    truth: np.ndarray                  # (c, Nav9) truth at the IMU; NaN where there is no reference
    fixes: np.ndarray                  # (m, Fix.N) the GNSS fixes of the chunk, in time order
    fix_at: np.ndarray                 # (c,) int64: the row of ``fixes`` due at the end of interval j, or -1
    pulses: Optional[np.ndarray] = None    # (c, Imu6.N) integer pulse counts (a quantized IMU)
    raw: Optional[np.ndarray] = None       # (r, Raw.N) pseudoranges measured in the chunk
    raw_first: Optional[np.ndarray] = None   # (m,) int64: per fix, its first row of ``raw`` ...
    raw_count: Optional[np.ndarray] = None   # ... and how many (every satellite above the horizon)
    aid: Optional[np.ndarray] = None       # (a, layout.Aid) the aiding sensors' samples, as a filter takes them
    aid_at: Optional[np.ndarray] = None    # (c,) int64: the row of ``aid`` at the end of interval j, or -1
    sensors: Optional[dict] = None         # the aiding sensors' own rows: "baro" (layout.BaroRow), "mag"
                                           # (MagRow), "airdata" (AirRow), for their files and the stream
    marks: tuple = ()                      # (t s, manoeuvre index): the manoeuvres that began up to this chunk's end
    fill: Optional[np.ndarray] = None      # (c, layout.Fill): per interval filled across a gap in the IMU log, the
                                           # variances its angle and velocity increments may be wrong by
    leg: Optional[np.ndarray] = None       # (c,) int64: the leg of the desired path flown (truth/path.py), or -1
    truth_var: Optional[np.ndarray] = None  # (c, 6) the reference's own variances (position NED m^2, velocity),
                                            # where it is a measurement (a log's GNSS fixes); None: exact
    integrity: Optional[np.ndarray] = None  # (e, layout.Integ) the receiver's RAIM, one row per epoch it solved
    faults: Optional[np.ndarray] = None     # (f, 3) faults.csv's rows: t, the fault's index, its error (SI)

    @property
    def size(self):
        return self.t.size


def place_fixes(fixes, fix_epochs, c):
    """``fix_at`` for a chunk of c epochs from the fixes' epoch indices within it (-1 elsewhere)."""
    at = np.full(c, -1, np.int64)
    if len(fix_epochs):
        at[np.asarray(fix_epochs, np.int64)] = np.arange(len(fix_epochs))
    return at


AID_FROM = (("baro", (Aid.BARO_ALT,), (BaroRow.ALT,)), ("mag", (Aid.MAG_X, Aid.MAG_Y, Aid.MAG_Z), MAG_B),
            ("airdata", (Aid.TAS, Aid.ALPHA, Aid.BETA), (AirRow.TAS, AirRow.ALPHA, AirRow.BETA)))


def aid_table(t, sensors, epochs):
    """The filter's aid table of a chunk of epochs at ``t`` (layout.Aid, one row per epoch with
    a sample, NaN in a sensor's columns where it has none) and ``aid_at``, from each sensor's
    rows (``sensors``: name -> BaroRow / MagRow / AirRow rows) and their epochs in the chunk."""
    at = np.full(t.size, -1, np.int64)
    for e in epochs.values():
        at[e] = 0
    have = np.flatnonzero(at >= 0)
    at[have] = np.arange(have.size)
    aid = np.full((have.size, Aid.N), np.nan)
    aid[:, Aid.T] = t[have]
    for name, col, src in AID_FROM:
        if name in sensors and len(epochs[name]):
            aid[np.ix_(at[epochs[name]], list(col))] = sensors[name][:, src]
    return aid, at


PER_EPOCH = ("t", "dtheta", "dv", "truth", "pulses", "leg")      # a Chunk's rows by epoch (with fix_at, aid_at, fill)


def concat(chunks, joined=None):
    """One chunk of consecutive chunks (the lockstep's short ones, lockstep.py): every per-epoch
    field joined, and the row indices into fixes, raw and aid moved on. ``joined``: per-epoch
    fields (PER_EPOCH) already joined (the feed's buffers: SimulatedFeed.periods)."""
    if len(chunks) == 1:
        return chunks[0]
    first = chunks[0]
    joined = joined or {}

    def cat(name):
        if name in joined:
            return joined[name]
        parts = [getattr(c, name) for c in chunks]
        return None if parts[0] is None else np.concatenate(parts)

    sizes = [c.t.size for c in chunks]

    def moved(at_name, rows):
        """The chunks' row indices (-1: none) into their joined rows: each moved on by the rows before it."""
        at = np.concatenate([getattr(c, at_name) for c in chunks])
        n = np.fromiter((rows(c) for c in chunks), np.int64, len(chunks))
        if not n.any():
            return at
        return np.where(at >= 0, at + np.repeat(np.cumsum(n) - n, sizes), -1)

    fix_at = moved("fix_at", lambda c: c.fixes.shape[0])
    aid_at = moved("aid_at", lambda c: c.aid.shape[0] if c.aid is not None else 0) if first.aid_at is not None else None
    raw_first, n_raw = [], 0
    for c in chunks:
        if c.raw_first is not None:
            raw_first.append(c.raw_first + n_raw)
        n_raw += c.raw.shape[0] if c.raw is not None else 0
    sensors = None
    if first.sensors is not None:
        sensors = {k: np.concatenate([c.sensors[k] for c in chunks]) for k in first.sensors}
    def rows(name):
        parts = [getattr(c, name) for c in chunks if getattr(c, name) is not None]
        return np.concatenate(parts) if parts else None

    return Chunk(k0=first.k0, t=cat("t"), dtheta=cat("dtheta"), dv=cat("dv"), truth=cat("truth"), fixes=cat("fixes"),
                 fix_at=fix_at, pulses=cat("pulses"), raw=cat("raw"),
                 raw_first=np.concatenate(raw_first) if first.raw_first is not None else None,
                 raw_count=cat("raw_count"), aid=cat("aid"),
                 aid_at=aid_at, sensors=sensors,
                 marks=tuple(m for c in chunks for m in c.marks), fill=cat("fill"), leg=cat("leg"),
                 truth_var=cat("truth_var"), integrity=rows("integrity"), faults=rows("faults"))
