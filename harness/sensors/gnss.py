"""GNSS receivers: a position/velocity solution model, and raw pseudoranges with a least-squares
solution. Both take the truth at the antenna at the time of measurement (the stepper applies the
lever arm and the latency) and return one fix:

    (valid, lat, lon, h, vN, vE, vD, R_pN, R_pE, R_pD, R_vN, R_vE, R_vD)   rad, m, m/s, m^2, (m/s)^2

where R is the variance the receiver reports for each axis (what a filter would be told).
"""
from __future__ import annotations

import numpy as np
import pymap3d

from harness.ins import earth
from harness.sensors.constellation import Constellation, geometry

FIX_N = 13


def in_outage(cfg, t):
    return any(o.start_s <= t <= o.end_s for o in cfg.outages)


def _offset_geodetic(truth9, d_ned):
    r_n, r_e = earth.radii_vec(truth9[0])
    return (truth9[0] + d_ned[0] / (r_n + truth9[2]),
            truth9[1] + d_ned[1] / ((r_e + truth9[2]) * np.cos(truth9[0])),
            truth9[2] - d_ned[2])


class GnssPv:
    """A receiver's PV solution: truth plus white and first-order Gauss-Markov errors per N, E, D."""

    def __init__(self, cfg, rng):
        self.cfg = cfg
        self.rng = rng
        self.dt = 1.0 / cfg.rate_hz
        self.sig_w = np.concatenate([cfg.pos_sigma_m, cfg.vel_sigma_mps]).astype(float)
        self.sig_gm = np.concatenate([cfg.pos_gm_sigma_m, cfg.vel_gm_sigma_mps]).astype(float)
        tau = np.repeat([cfg.pos_gm_tau_s, cfg.vel_gm_tau_s], 3)
        self.phi = np.exp(-self.dt / tau)
        self.gm = rng.standard_normal(6) * self.sig_gm          # stationary start
        self.R = np.maximum(self.sig_w ** 2 + self.sig_gm ** 2, 1e-6)
        self.summary = {"mode": "pv"}

    def measure(self, t, truth9):
        z = self.rng.standard_normal(12)
        self.gm = self.phi * self.gm + self.sig_gm * np.sqrt(1.0 - self.phi ** 2) * z[6:]
        e = self.sig_w * z[:6] + self.gm
        valid = not in_outage(self.cfg, t)
        return np.array([1.0 if valid else 0.0, *_offset_geodetic(truth9, e[:3]), *(truth9[3:6] + e[3:6]), *self.R])

    def raw_rows(self):
        return None

    def finish_summary(self):
        return self.summary


class GnssPseudorange:
    """Pseudorange and pseudorange-rate per visible satellite, then an iterative least-squares
    position, velocity, clock bias and drift solution; its error follows the geometry (DOP).

    Measurement model (the same one the solver inverts): rho = |R3(w_e tau) r_sat(t - tau) - r|
    + c dt_rx + noise, rho_dot = (v_sat - v) . u_los + c dt_rx_dot + noise. No satellite clock,
    ionosphere or troposphere errors: the receiver sees only its own clock and noise.
    """

    def __init__(self, cfg, rng):
        self.cfg = cfg
        self.p = cfg.pseudorange
        self.rng = rng
        self.dt = 1.0 / cfg.rate_hz
        self.const = Constellation()
        self.clock = np.array([self.p.clock_bias_m, self.p.clock_drift_mps], float)
        self.x_est = np.zeros(4)           # last solution: ECEF position and clock bias
        self.rows = []
        self.n_sats, self.pdop = [], []
        self.started = False
        self.summary = {"mode": "pseudorange"}

    def _advance_clock(self):
        if self.started:
            z = self.rng.standard_normal(2)
            self.clock[0] += self.clock[1] * self.dt + self.p.clock_bias_noise_m_rths * np.sqrt(self.dt) * z[0]
            self.clock[1] += self.p.clock_drift_noise_mps_rths * np.sqrt(self.dt) * z[1]
        self.started = True

    def measure(self, t, truth9):
        self._advance_clock()
        lat, lon, h = truth9[0:3]
        r = np.array(pymap3d.geodetic2ecef(lat, lon, h, deg=False))
        Cen = earth.c_e_n(lat, lon)
        v = Cen.T @ truth9[3:6]
        t_gps = self.p.gps_time_s + t
        ps, vs, rng_geo = self.const.at_reception(t_gps, r)
        az, el, _ = pymap3d.ecef2aer(ps[:, 0], ps[:, 1], ps[:, 2], lat, lon, h, deg=True)
        vis = el >= self.p.elevation_mask_deg
        nan_fix = np.array([0.0] + [np.nan] * (FIX_N - 1))
        if in_outage(self.cfg, t):
            return nan_fix
        ps, vs, rng_geo, az, el = ps[vis], vs[vis], rng_geo[vis], az[vis], el[vis]
        u = (ps - r) / rng_geo[:, None]
        k = ps.shape[0]
        z = self.rng.standard_normal((2, k))
        pr = rng_geo + self.clock[0] + self.p.sigma_m * z[0]
        prr = np.einsum("ij,ij->i", vs - v, u) + self.clock[1] + self.p.rate_sigma_mps * z[1]
        self.rows.append(np.column_stack([np.full(k, t), self.const.prn[vis], pr, prr, el, az, rng_geo,
                                          np.full(k, self.clock[0])]))
        if k < 4:
            return nan_fix
        sol = self.solve(t_gps, pr, prr, vis)
        if sol is None:
            return nan_fix
        r_est, b_est, v_est, Pp, Pv, pdop = sol
        self.n_sats.append(k)
        self.pdop.append(pdop)
        la, lo, hh = pymap3d.ecef2geodetic(*r_est, deg=False)
        Cn = earth.c_e_n(la, lo)
        Rp = np.diag(Cn @ Pp @ Cn.T)
        Rv = np.diag(Cn @ Pv @ Cn.T)
        return np.array([1.0, la, lo, hh, *(Cn @ v_est), *Rp, *Rv])

    def solve(self, t_gps, pr, prr, vis):
        """Gauss-Newton on position and clock bias, then linear least squares on velocity and
        drift. Returns (r, b, v, P_pos_ecef, P_vel_ecef, PDOP) or None if it does not converge."""
        x = self.x_est.copy()
        sel = np.flatnonzero(vis)
        for _ in range(12):
            ps, vs, rng = self.const.at_reception(t_gps, x[:3])
            ps, vs, rng = ps[sel], vs[sel], rng[sel]
            u = (ps - x[:3]) / rng[:, None]
            H = np.column_stack([-u, np.ones(len(sel))])
            dz = pr - (rng + x[3])
            dx, *_ = np.linalg.lstsq(H, dz, rcond=None)
            x += dx
            if np.linalg.norm(dx) < 1e-4:
                break
        else:
            return None
        ps, vs, rng = self.const.at_reception(t_gps, x[:3])
        ps, vs, rng = ps[sel], vs[sel], rng[sel]
        u = (ps - x[:3]) / rng[:, None]
        H = np.column_stack([-u, np.ones(len(sel))])
        G = np.linalg.inv(H.T @ H)
        y = prr - np.einsum("ij,ij->i", vs, u)
        xv = G @ H.T @ y
        self.x_est = x
        s2p = max(self.p.sigma_m, 1e-3) ** 2
        s2v = max(self.p.rate_sigma_mps, 1e-4) ** 2
        return x[:3], x[3], xv[:3], s2p * G[:3, :3], s2v * G[:3, :3], float(np.sqrt(np.trace(G[:3, :3])))

    def raw_rows(self):
        """gnss_raw.csv rows: t_s, prn, pseudorange_m, pseudorange_rate_mps, elevation_deg,
        azimuth_deg, then the truth behind them: range_m (geometric), clock_bias_m."""
        return np.vstack(self.rows) if self.rows else np.empty((0, 8))

    def finish_summary(self):
        if self.n_sats:
            self.summary.update(mean_sats=float(np.mean(self.n_sats)), mean_pdop=float(np.mean(self.pdop)))
        return self.summary


def fix_geometry(cfg, receiver, t, truth9):
    """(satellites, HDOP, VDOP) at a fix, from the nominal constellation (for MAVLink's GPS_RAW_INT)."""
    const = getattr(receiver, "const", None)
    if const is None:
        const = receiver.const = Constellation()
    r = np.array(pymap3d.geodetic2ecef(truth9[0], truth9[1], truth9[2], deg=False))
    return geometry(const, cfg.pseudorange.gps_time_s + t, r, truth9[0], truth9[1], cfg.pseudorange.elevation_mask_deg)


def make_receiver(cfg, rng):
    return GnssPseudorange(cfg, rng) if cfg.mode == "pseudorange" else GnssPv(cfg, rng)
