"""IMU grade presets (datasheet units), each citing its source.

Li & Landry Table 1 (after Gavidia 2005) gives ranges; a preset takes the middle of each range.
Terms a table does not give get documented defaults: in-run bias instability is a first-order
Gauss-Markov process with sigma = 10 % of the fixed bias and a 300 s correlation time.
"""
from dataclasses import dataclass


@dataclass(frozen=True)
class Grade:
    gyro_bias_dph: float
    gyro_sf_ppm: float
    gyro_noise_dph_rthz: tuple
    accel_bias_ug: float
    accel_sf_ppm: float
    accel_noise_ug_rthz: tuple
    source: str
    gm_fraction: float = 0.1          # in-run bias instability sigma / fixed bias (default)
    gm_tau_s: float = 300.0


def _mid(lo, hi):
    return 0.5 * (lo + hi)


GRADES = {
    "ideal": Grade(0, 0, (0, 0, 0), 0, 0, (0, 0, 0), "error-free"),
    "navigation_ii": Grade(_mid(0.002, 0.01), _mid(5, 50), (_mid(0.002, 0.005),) * 3,
                           _mid(0.1, 10), _mid(2, 20), (_mid(1, 10),) * 3, "Li & Landry Table 1, Navigation II"),
    "navigation_i": Grade(_mid(0.002, 0.1), _mid(100, 300), (_mid(0.002, 0.05),) * 3,
                          _mid(10, 300), _mid(100, 300), (50.0,) * 3, "Li & Landry Table 1, Navigation I"),
    "tactical": Grade(_mid(1, 50), _mid(100, 1000), (_mid(0.2, 0.5),) * 3,
                      _mid(200, 1000), _mid(400, 1000), (_mid(200, 600),) * 3, "Li & Landry Table 1, Tactic"),
    "commercial_mems": Grade(_mid(50, 3600), _mid(100, 5000), (_mid(0.5, 1),) * 3,
                             _mid(1000, 10000), _mid(800, 5000), (_mid(800, 10000),) * 3,
                             "Li & Landry Table 1, Commercial (MEMS)"),
    # Table 2: accelerometer bias N.A. in the datasheet: 10 mg taken (typical for the class);
    # scale factors are given as sensitivities (mV/g, mV/deg/s), not errors: 1000 ppm taken.
    "memsense_accelrate3d": Grade(200.0, 1000.0, (180.0,) * 3, 10000.0, 1000.0, (35.0, 35.0, 65.0),
                                  "Li & Landry Table 2, MEMSense AccelRate3D"),
    # Table 3: gyro noise 1.2 deg/sqrt(h) = 72 deg/h/sqrt(Hz); scale factor not given: 1000 ppm.
    "summit_65210a": Grade(1e4, 1000.0, (1.2 * 60.0,) * 3, 3e5, 1000.0, (1e3,) * 3,
                           "Li & Landry Table 3, Summit Instruments 65210A"),
}
