"""What the INS does to the measured increments before mechanising them.

1. ``ins.compensation`` removes the deterministic sensor errors with calibration coefficients
   (in the IMU's axes): ``bias`` subtracts the biases as the output shows them, (1 + s) b;
   ``full`` also inverts the scale factors (with asymmetry) and the misalignments. The
   coefficients are the calibrated IMU's terms, each short by
   ``imu.calibration_residual_fraction`` (a calibration is never perfect).
2. ``imu.mounting_rpy_deg`` rotates the IMU's axes into body axes.

The same front end serves every source: a simulated IMU (calibrated from its true terms) and a
recorded log (calibrated from the terms the scenario gives for it).
"""
from __future__ import annotations

import numpy as np

from harness.layout import IMU_F, IMU_W
from harness.specs import ImuSpec


class FrontEnd:
    """``apply(dtheta, dv)``: measured increments (IMU axes) -> compensated, body axes (new arrays)."""

    def __init__(self, calibrated: ImuSpec, compensation, mounting, dt):
        self.mode = compensation
        self.dt = dt
        keep = 1.0 - calibrated.calibration_residual
        self.b = keep * np.concatenate([calibrated.bias_g, calibrated.bias_a])
        self.sf = keep * np.concatenate([calibrated.sf_g, calibrated.sf_a])
        self.sf_asym = keep * np.concatenate([calibrated.sf_asym_g, calibrated.sf_asym_a])
        self.A_inv_g = np.linalg.inv(np.eye(3) + keep * calibrated.M_g)
        self.A_inv_a = np.linalg.inv(np.eye(3) + keep * calibrated.M_a)
        self.active = compensation != "none" and not calibrated.ideal
        self.mounting = np.asarray(mounting, float)
        self.rotate = not np.array_equal(self.mounting, np.eye(3))

    def apply(self, dtheta, dv):
        if self.active:
            y = np.concatenate([dtheta, dv], axis=1) / self.dt
            if self.mode == "bias":
                y = y - (1.0 + self.sf) * self.b
                dtheta, dv = y[:, IMU_W] * self.dt, y[:, IMU_F] * self.dt
            else:
                u = y / (1.0 + self.sf + self.sf_asym * np.sign(y)) - self.b
                dtheta = (u[:, IMU_W] @ self.A_inv_g.T) * self.dt
                dv = (u[:, IMU_F] @ self.A_inv_a.T) * self.dt
        if self.rotate:
            dtheta, dv = dtheta @ self.mounting.T, dv @ self.mounting.T
        return dtheta, dv

    def to_body(self, v):
        """A vector (or rows) in the IMU's axes, in body axes."""
        return np.asarray(v) @ self.mounting.T if self.rotate else np.asarray(v)
