"""The filter's tuning from what it believes about the IMU (an ImuSpec: by default the true
sensor, or ``filter.imu`` to mis-tune it on purpose) and about the compensation applied.

- Process noise Q_c (states.Q): white rate and specific-force noise (quantization included, a
  uniform error of W/sqrt(12) per increment), the bias states' random walks driven by the
  in-run instability's short-term growth (2 sigma^2 / tau of the Gauss-Markov process) and the
  rate random walk, times ``filter.q_scale``. Bias states are random walks unless
  ``filter.bias_tau_s`` gives a time constant (by default per grade, sensors/grades.py: a
  decaying Gauss-Markov state forgets the unobserved part of the fixed and turn-on biases and
  becomes over-confident in heading, except for the navigation grade whose random walks were
  under-confident).
- Models without bias states (simplified9, psi9) are told what is left of the biases after
  compensation, and the accelerometers' scale-factor and misalignment errors under 1 g, as
  noise with a correlation time of BIAS_AS_NOISE_TAU_S (PSD 2 sigma^2 tau).
- Errors without a state (scale factors for psi15, misalignment, g-sensitivity) enter at every
  propagation as noise of correlation time ``filter.unmodelled_tau_s`` (states.Unmod).
- The initial sigmas of the sensor states: what is left of each error after compensation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.filter.states import Model, Q, Unmod
from harness.specs import ImuSpec
from harness.units import G0_MPS2

BIAS_AS_NOISE_TAU_S = 30.0
RANDOM_WALK_TAU_S = 1e12       # a "Gauss-Markov" state that never decays


def residual_sigmas(belief: ImuSpec, compensation):
    """What is left for a filter to estimate after compensation: 1-sigma bias (gyro, accel)
    and scale factor (gyro, accel) per axis, SI."""
    frac = 1.0 if compensation == "none" else belief.calibration_residual
    sbg = np.sqrt((frac * belief.bias_g) ** 2 + belief.turnon_sigma_g ** 2 + belief.gm_sigma_g ** 2)
    sba = np.sqrt((frac * belief.bias_a) ** 2 + belief.turnon_sigma_a ** 2 + belief.gm_sigma_a ** 2)
    fsf = 1.0 if compensation != "full" else frac
    ssg = fsf * (np.abs(belief.sf_g) + np.abs(belief.sf_asym_g))
    ssa = fsf * (np.abs(belief.sf_a) + np.abs(belief.sf_asym_a))
    return sbg, sba, ssg, ssa


def unmodelled(belief: ImuSpec, compensation, sf_states):
    """Squared 1-sigma coefficients (states.Unmod, (3, 3, 3)) of the deterministic errors a
    filter has no state for; scale factors left out when the filter estimates them."""
    frac = 1.0 if compensation == "none" else belief.calibration_residual
    fsf = 0.0 if sf_states else (1.0 if compensation != "full" else frac)
    fm = 1.0 if compensation != "full" else frac
    out = np.zeros((Unmod.N, 3, 3))
    out[Unmod.G_RATE] = (fm * belief.M_g) ** 2 + np.diag((fsf * (np.abs(belief.sf_g) + np.abs(belief.sf_asym_g))) ** 2)
    out[Unmod.G_FORCE] = belief.G_g ** 2
    out[Unmod.A_FORCE] = (fm * belief.M_a) ** 2 + np.diag((fsf * (np.abs(belief.sf_a) + np.abs(belief.sf_asym_a))) ** 2)
    return out


def white_psd(belief: ImuSpec, dt):
    """White rate and specific-force noise PSD (SI^2/Hz), quantization included."""
    qg = belief.noise_g ** 2 + (belief.pulse_g ** 2 / 12.0) / dt
    qa = belief.noise_a ** 2 + (belief.pulse_a ** 2 / 12.0) / dt
    return qg, qa


@dataclass(frozen=True, eq=False)
class Tuning:
    qc: np.ndarray                 # (Q.N,) noise densities
    un: np.ndarray                 # (Unmod.N, 3, 3)
    sensor_sigma: np.ndarray       # (12,) initial 1-sigma of bg, ba, sg, sa
    tau_g: float
    tau_a: float


def tuning(belief: ImuSpec, compensation, model, dt, q_scale, bias_tau):
    sbg, sba, ssg, ssa = residual_sigmas(belief, compensation)
    qg, qa = white_psd(belief, dt)
    qc = np.empty(Q.N)
    qc[Q.G:Q.G + 3], qc[Q.A:Q.A + 3] = qg, qa
    qc[Q.BG:Q.BG + 3] = 2 * belief.gm_sigma_g ** 2 / belief.gm_tau_g + belief.rrw_g ** 2 + 1e-30
    qc[Q.BA:Q.BA + 3] = 2 * belief.gm_sigma_a ** 2 / belief.gm_tau_a + belief.rrw_a ** 2 + 1e-30
    qc[Q.SG:Q.SA + 3] = 1e-18
    qc[Q.G:Q.A + 3] *= q_scale
    if model < Model.PSI15:
        g_err2 = unmodelled(belief, compensation, False)[Unmod.A_FORCE][:, 2] * G0_MPS2 ** 2   # f = (0, 0, -g)
        qc[Q.G:Q.G + 3] += 2.0 * sbg ** 2 * BIAS_AS_NOISE_TAU_S
        qc[Q.A:Q.A + 3] += 2.0 * (sba ** 2 + g_err2) * BIAS_AS_NOISE_TAU_S
    tau = bias_tau or RANDOM_WALK_TAU_S
    sensor = np.concatenate([sbg + 1e-12, sba + 1e-12, ssg + 1e-9, ssa + 1e-9])
    return Tuning(qc=qc, un=unmodelled(belief, compensation, model >= Model.PSI21), sensor_sigma=sensor,
                  tau_g=tau, tau_a=tau)
