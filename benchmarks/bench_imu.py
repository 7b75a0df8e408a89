"""IMU generation speed: one hour at 100 Hz with every error term of eq. 1-2 switched on.

Times the path a run takes per chunk: ideal increments from truth rows (static bench truth at
100 Hz, so the IMU's own cost is what is measured), then the error model. Target: < 2 s.
Run: .venv/bin/python benchmarks/bench_imu.py
"""
import time

import numpy as np

from harness import build, config
from harness.sensors.imu import IdealImu, ImuErrorModel

ALL_TERMS = [
    ("imu.grade", "tactical"),
    ("imu.gyro.rrw_dph_rth", [0.1, 0.1, 0.1]),
    ("imu.gyro.scale_factor_asym_ppm", [50, 50, 50]),
    ("imu.accel.rrw_ug_rth", [10, 10, 10]),
    ("imu.accel.scale_factor_asym_ppm", [50, 50, 50]),
    ("imu.accel.size_effect_m", [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]]),
    ("imu.accel.aniso_ug_per_dps2", [1, 1, 1]),
    ("truth.source", "static"), ("truth.manoeuvres", []), ("truth.rate_hz", 100),
]


def main(hours=1.0):
    sc, p = config.load(None, ALL_TERMS)
    truth = build.truth_source(sc, p)
    ideal = IdealImu(1, 0.01)
    errs = ImuErrorModel(build.imu_specs(sc)[0], 0.01, np.random.default_rng(1))
    errs.apply(*ideal.increments(np.vstack([truth.initial_row(), truth.advance(100)[0]])))   # compile
    n = int(hours * 3600)
    last = truth.initial_row()
    t0 = time.perf_counter()
    for _ in range(n):
        rows, _ = truth.advance(100)
        allrows = np.vstack([last, rows])
        errs.apply(*ideal.increments(allrows))
        last = rows[-1:]
    wall = time.perf_counter() - t0
    print(f"IMU, every term on: {hours:g} h at 100 Hz in {wall:.2f} s "
          f"({wall / (n * 100) * 1e6:.2f} us per sample; target < 2 s)")
    return wall


if __name__ == "__main__":
    main()
