"""GNSS receivers: a position/velocity solution model, and raw pseudoranges with a least-squares
solution. Both take the truth at the antenna at the time of measurement (the feed applies the
lever arm and the latency) and return one fix, a ``layout.Fix`` row:

    t, valid, lat, lon, h, vN, vE, vD, R_pN, R_pE, R_pD, R_vN, R_vE, R_vD, sats, HDOP, VDOP

(rad, m, m/s, m^2, (m/s)^2), where R is the variance the receiver reports for each axis (what a
filter is told), and the satellite geometry is filled when ``GnssSpec.geometry`` asks for it.
"""
from __future__ import annotations

import math

import numpy as np
import pymap3d

from harness.ins import earth
from harness.ins.mechanization import dcm_from_euler
from harness.layout import FIX_POS, FIX_R, FIX_R_POS, FIX_R_VEL, FIX_VEL, RAW_SAT, RAW_SAT_V, Fix, Integ, Mask, Nav9, Raw
from harness import integrity
from harness.sensors import sky
from harness.sensors.constellation import Constellation, geometry
from harness.sensors.faults import PseudorangeFaults, Record
from harness.specs import GnssSpec


# the PV receiver's error vector: position N, E, D then velocity; its draws: white then Gauss-Markov
PV_POS, PV_VEL = slice(0, 3), slice(3, 6)
PV_WHITE, PV_GM = slice(0, 6), slice(6, 12)
# the least-squares state: ECEF position then the clock bias as a range
LS_POS, LS_CLOCK = slice(0, 3), 3
SOL_GEO = 7                               # solve's result: the position's (lat, lon, h)
VAR_PR_MIN, VAR_PRR_MIN = 1e-6, 1e-8      # an ideal receiver is believed to a millimetre, not exactly


def in_outage(outages, t):
    return any(start <= t <= end for start, end in outages)


def invalid_fix(t):
    row = np.full(Fix.N, np.nan)
    row[Fix.T], row[Fix.VALID] = t, 0.0
    return row


class _Receiver:
    def __init__(self, spec: GnssSpec, rng):
        self.spec = spec
        self.rng = rng
        self.dt = 1.0 / spec.rate_hz
        self.const = Constellation() if (spec.geometry or spec.mode == "pseudorange") else None

    def _geometry(self, row, t, truth9):
        if self.spec.geometry and row[Fix.VALID] > 0.5:
            r = np.array(pymap3d.geodetic2ecef(truth9[Nav9.LAT], truth9[Nav9.LON], truth9[Nav9.H], deg=False))
            row[Fix.SATS], row[Fix.HDOP], row[Fix.VDOP] = geometry(
                self.const, self.spec.pseudorange.gps_time + t, r, truth9[Nav9.LAT], truth9[Nav9.LON],
                self.spec.pseudorange.elevation_mask)
        return row

    def raw_rows(self):
        return None, []

    def integrity_rows(self):
        return None

    def fault_rows(self):
        return None

    def summary(self):
        return {"mode": self.spec.mode}


class GnssPv(_Receiver):
    """A receiver's PV solution: truth plus white and first-order Gauss-Markov errors per N, E, D."""

    def __init__(self, spec, rng):
        super().__init__(spec, rng)
        self.sig_w = np.concatenate([spec.pos_sigma, spec.vel_sigma]).astype(float)
        self.sig_gm = np.concatenate([spec.pos_gm_sigma, spec.vel_gm_sigma]).astype(float)
        tau = np.repeat([spec.pos_gm_tau, spec.vel_gm_tau], 3)
        self.phi = np.exp(-self.dt / tau)
        self.gm = rng.standard_normal(6) * self.sig_gm          # stationary start
        self.R = np.maximum(self.sig_w ** 2 + self.sig_gm ** 2, 1e-6)

    def measure(self, t, truth9):
        z = self.rng.standard_normal(12)
        self.gm = self.phi * self.gm + self.sig_gm * np.sqrt(1.0 - self.phi ** 2) * z[PV_GM]
        e = self.sig_w * z[PV_WHITE] + self.gm
        row = np.full(Fix.N, np.nan)
        row[Fix.T] = t
        row[Fix.VALID] = 0.0 if in_outage(self.spec.outages, t) else 1.0
        row[FIX_POS] = earth.offset_geodetic(truth9[Nav9.LAT], truth9[Nav9.LON], truth9[Nav9.H], e[PV_POS])
        row[FIX_VEL] = truth9[Nav9.VN:Nav9.VD + 1] + e[PV_VEL]
        row[FIX_R] = self.R
        return self._geometry(row, t, truth9)


class GnssPseudorange(_Receiver):
    """Pseudorange and pseudorange-rate per visible satellite, then an iterative least-squares
    position, velocity, clock bias and drift solution; its error follows the geometry (DOP).

    Measurement model: rho = |R3(w_e tau) r_sat(t - tau) - r| + c dt_rx + I + T + e_sat + m + n,
    rho_dot = (v_sat - v) . u_los + c dt_rx_dot + n' (sensors/sky.py: the ionosphere I, the
    troposphere T, the satellite's clock and ephemeris e_sat, multipath m, white noise n, all
    per satellite); the receiver removes its broadcast ionosphere and tropospheric model and
    solves the rest by weighted least squares, so what is left is their residual.
    """

    def __init__(self, spec, rng):
        super().__init__(spec, rng)
        self.p = spec.pseudorange
        self.clock = np.array([self.p.clock_bias, self.p.clock_drift], float)
        self.x_est = np.zeros(4)           # last solution: ECEF position and clock bias
        self.rows, self.counts = [], []
        self.n_fixes, self.sum_sats, self.sum_pdop = 0, 0.0, 0.0
        self.sat_errors = sky.SatelliteErrors(len(self.const), self.dt, (self.p.sat_clock, self.p.ephemeris,
                                                                          self.p.multipath), rng)
        self.started = False
        self.outliers = Outliers(spec.outlier_every, spec.outlier_size)    # in the pseudoranges (the feed's pv)
        self.fault_record = Record()
        self.faults = PseudorangeFaults(spec.faults, self.fault_record) if spec.faults else None
        self.integ = spec.integrity            # snapshot RAIM/FDE (harness/integrity.py), or None
        self.integ_rows = []

    def _advance_clock(self):
        if self.started:
            z = self.rng.standard_normal(2)
            self.clock[0] += self.clock[1] * self.dt + self.p.clock_bias_noise * np.sqrt(self.dt) * z[0]
            self.clock[1] += self.p.clock_drift_noise * np.sqrt(self.dt) * z[1]
        self.started = True

    def measure(self, t, truth9):
        """One epoch: every satellite above the horizon gets a row (layout.Raw; the masked ones
        without a measurement), then the least-squares fix from the measured ones."""
        self._advance_clock()
        self.sat_errors.step()
        p = self.p
        lat, lon, h = truth9[Nav9.LAT], truth9[Nav9.LON], truth9[Nav9.H]
        r = np.array(pymap3d.geodetic2ecef(lat, lon, h, deg=False))
        Cen = earth.c_e_n(lat, lon)
        v = Cen.T @ truth9[Nav9.VN:Nav9.VD + 1]
        t_gps = p.gps_time + t
        ps, vs, rng_geo = self.const.at_reception(t_gps, r)
        az, el, _ = pymap3d.ecef2aer(ps[:, 0], ps[:, 1], ps[:, 2], lat, lon, h, deg=False)
        outlier = self.outliers.due(t)
        if in_outage(self.spec.outages, t):
            self.counts.append(0)
            return invalid_fix(t)
        up = np.flatnonzero(el > 0.0)
        ps, vs, rng_geo, az, el = ps[up], vs[up], rng_geo[up], az[up], el[up]
        C_b_n = dcm_from_euler(*truth9[Nav9.ROLL:Nav9.YAW + 1]) if p.airframe_margin is not None else None
        mask = sky.mask_of(el, az, t, p.elevation_mask, C_b_n, p.airframe_margin, p.sky_masks)
        meas = mask == Mask.MEASURED
        k = int(meas.sum())
        u = (ps - r) / rng_geo[:, None]
        iono = sky.klobuchar_m(t_gps, lat, lon, el, az) if p.iono else np.zeros(el.size)
        tropo = sky.tropo_m(lat, h, el, p.humidity) if p.tropo else np.zeros(el.size)
        scale = sky.elevation_scale(el, p.elevation_weighting)
        sat = up                                                    # the satellites' indices
        other = self.sat_errors.clock_ephemeris()[sat] + self.sat_errors.multipath()[sat] * scale
        z = self.rng.standard_normal((2, k))
        pr = np.full(el.size, np.nan)
        prr = np.full(el.size, np.nan)
        pr[meas] = (rng_geo[meas] + self.clock[0] + iono[meas] * (1.0 + p.iono_residual)
                    + tropo[meas] * (1.0 + p.tropo_residual) + other[meas] + p.sigma * scale[meas] * z[0])
        prr[meas] = (np.einsum("ij,ij->i", vs[meas] - v, u[meas]) + self.clock[1]
                     + p.rate_sigma * scale[meas] * z[1])
        if outlier and k >= 4:                 # gnss.outliers: the fix of a position size_m further north
            pr[meas] += self.outliers.ranges(u[meas], lat, lon)
        if self.faults is not None:            # gnss.faults: per satellite, or the receiver's clock
            self.faults.add(t, self.const.prn[sat], pr)
        raw = np.empty((el.size, Raw.N))
        raw[:, Raw.T], raw[:, Raw.PRN] = t, self.const.prn[sat]
        raw[:, Raw.PSEUDORANGE], raw[:, Raw.PSEUDORANGE_RATE] = pr, prr
        raw[:, Raw.ELEVATION], raw[:, Raw.AZIMUTH] = el, az
        raw[:, Raw.RANGE], raw[:, Raw.CLOCK_BIAS] = rng_geo, self.clock[0]
        raw[:, Raw.MASK] = mask
        raw[:, Raw.IONO], raw[:, Raw.TROPO] = iono * (1.0 + p.iono_residual), tropo * (1.0 + p.tropo_residual)
        raw[:, Raw.CORRECTION] = iono + tropo
        raw[:, RAW_SAT], raw[:, RAW_SAT_V] = ps, vs
        # what the receiver reports: its noise and, as noise, its budget of what it does not remove
        budget = (p.sat_clock[0] ** 2 + p.ephemeris[0] ** 2 + (p.multipath[0] * scale) ** 2
                  + (p.iono_residual * iono) ** 2 + (p.tropo_residual * tropo) ** 2)
        raw[:, Raw.VAR_PR] = np.maximum((p.sigma * scale) ** 2 + budget, VAR_PR_MIN)
        raw[:, Raw.VAR_PRR] = np.maximum((p.rate_sigma * scale) ** 2, VAR_PRR_MIN)
        raw[:, Raw.VAR_MP] = (p.multipath[0] * scale) ** 2
        self.rows.append(raw)
        self.counts.append(el.size)
        m = raw[meas]
        sol = self.solve(t_gps, m[:, Raw.PSEUDORANGE] - m[:, Raw.CORRECTION], m[:, Raw.PSEUDORANGE_RATE],
                         sat[meas], m[:, Raw.VAR_PR], m[:, Raw.VAR_PRR]) if k >= 4 else None
        alarm = False
        if self.integ is not None:
            sol, alarm = self._raim(t, t_gps, m, sat[meas], sol, truth9)
        if sol is None:
            return invalid_fix(t)
        r_est, b_est, v_est, d_est, Pp, Pv, pdop, (la, lo, hh) = sol
        self.n_fixes += 1
        self.sum_sats += k
        self.sum_pdop += pdop
        Cn = earth.c_e_n(la, lo)
        row = np.full(Fix.N, np.nan)
        row[Fix.T], row[Fix.VALID] = t, 1.0
        row[FIX_POS] = la, lo, hh
        row[FIX_VEL] = Cn @ v_est
        row[FIX_R_POS] = np.diag(Cn @ Pp @ Cn.T)
        row[FIX_R_VEL] = np.diag(Cn @ Pv @ Cn.T)
        row[Fix.CLOCK_BIAS], row[Fix.CLOCK_DRIFT] = b_est, d_est
        if alarm and self.integ.refuse_alarmed:      # a fault it detected and could not exclude: not to be used
            row[Fix.VALID] = 0.0
        return self._geometry(row, t, truth9)

    def _raim(self, t, t_gps, m, sel, sol, truth9):
        """Snapshot RAIM/FDE on the epoch's solution (harness/integrity.py): the test, an
        exclusion on an alarm (the solution then the subset's), the protection levels and the
        solution's error against the truth at the antenna; one integrity row. Returns (the
        solution, whether it is in alarm)."""
        spec = self.integ
        if sol is None:
            self.integ_rows.append(integrity.row(t, math.nan, math.nan, math.nan, math.nan, 0.0, 0.0, len(sel),
                                                 math.nan, math.nan))
            return None, False
        pr = m[:, Raw.PSEUDORANGE] - m[:, Raw.CORRECTION]
        G, w, r = self._linearized(pr, earth.c_e_n(*sol[SOL_GEO][:2]), m[:, Raw.VAR_PR])
        wsse, T, hpl, vpl = integrity.snapshot(G, w, r, spec.p_fa, spec.p_md)
        alarm, excluded, n = bool(wsse > T), 0.0, len(sel)
        detected = float(alarm)
        if alarm and spec.fde:
            i = integrity.exclusion(G, w, r, spec.p_fa, spec.p_md)
            if i is not None:
                keep = np.arange(n) != i
                sub = self.solve(t_gps, pr[keep], m[keep, Raw.PSEUDORANGE_RATE], sel[keep], m[keep, Raw.VAR_PR],
                                 m[keep, Raw.VAR_PRR])
                if sub is not None:
                    excluded = integrity.prn_mask([self.const.prn[sel[i]]])
                    sol, alarm, n = sub, False, n - 1
                    G, w, r = self._linearized(pr[keep], earth.c_e_n(*sol[SOL_GEO][:2]), m[keep, Raw.VAR_PR])
                    wsse, T, hpl, vpl = integrity.snapshot(G, w, r, spec.p_fa, spec.p_md)
        e = earth.ned_error_m(*sol[SOL_GEO], truth9[Nav9.LAT], truth9[Nav9.LON], truth9[Nav9.H])
        self.integ_rows.append(integrity.row(t, hpl, vpl, math.hypot(e[0], e[1]), abs(e[2]), float(alarm), excluded,
                                             n, wsse, T, detected))
        return sol, alarm

    def _linearized(self, pr, Cen, var_pr):
        """The last solution's geometry in NED (-u, 1; Cen: ECEF to NED there), weights and
        range residuals (measured minus predicted), from the lines of sight of its last
        iteration (``solve`` keeps them)."""
        u, rng, x = self._lin
        G = np.column_stack([-(u @ Cen.T), np.ones(len(pr))])
        return G, 1.0 / var_pr, pr - (rng + x[LS_CLOCK])

    def integrity_rows(self):
        """The integrity rows (layout.Integ) since the last call, then forgotten; None without RAIM."""
        if self.integ is None:
            return None
        out = np.vstack(self.integ_rows) if self.integ_rows else np.empty((0, Integ.N))
        self.integ_rows = []
        return out

    def solve(self, t_gps, pr, prr, sel, var_pr, var_prr):
        """Weighted Gauss-Newton on position and clock bias, then weighted linear least squares on
        velocity and drift (weights: the reported variances). Returns (r, b, v, d, P_pos_ecef,
        P_vel_ecef, PDOP, (lat, lon, h) of r) or None if it does not converge."""
        x = self.x_est.copy()
        wp, wv = 1.0 / np.sqrt(var_pr), 1.0 / np.sqrt(var_prr)
        for _ in range(12):
            ps, vs, rng = self.const.at_reception(t_gps, x[LS_POS])
            ps, vs, rng = ps[sel], vs[sel], rng[sel]
            u = (ps - x[LS_POS]) / rng[:, None]
            H = np.column_stack([-u, np.ones(len(sel))])
            dz = pr - (rng + x[LS_CLOCK])
            dx, *_ = np.linalg.lstsq(H * wp[:, None], dz * wp, rcond=None)
            x += dx
            if np.linalg.norm(dx) < 1e-4:
                break
        else:
            return None
        ps, vs, rng = self.const.at_reception(t_gps, x[LS_POS])
        ps, vs, rng = ps[sel], vs[sel], rng[sel]
        u = (ps - x[LS_POS]) / rng[:, None]
        self._lin = u, rng, x.copy()          # the solution's geometry (RAIM's: _linearized)
        H = np.column_stack([-u, np.ones(len(sel))])
        Pp = np.linalg.inv((H * (wp * wp)[:, None]).T @ H)
        Pv = np.linalg.inv((H * (wv * wv)[:, None]).T @ H)
        y = prr - np.einsum("ij,ij->i", vs, u)
        xv = Pv @ (H * (wv * wv)[:, None]).T @ y
        self.x_est = x
        G = np.linalg.inv(H.T @ H)
        return (x[LS_POS], x[LS_CLOCK], xv[LS_POS], xv[LS_CLOCK], Pp[LS_POS, LS_POS], Pv[LS_POS, LS_POS],
                float(np.sqrt(np.trace(G[LS_POS, LS_POS]))), pymap3d.ecef2geodetic(*x[LS_POS], deg=False))

    def raw_rows(self):
        """The gnss_raw.csv rows measured since the last call (layout.Raw) and how many rows each
        epoch gave (an outage gives none), then forgotten."""
        out = np.vstack(self.rows) if self.rows else np.empty((0, Raw.N))
        counts = self.counts
        self.rows, self.counts = [], []
        return out, counts

    def fault_rows(self):
        return self.fault_record.take()

    def summary(self):
        s = {"mode": "pseudorange"}
        if self.n_fixes:
            s.update(mean_sats=self.sum_sats / self.n_fixes, mean_pdop=self.sum_pdop / self.n_fixes)
        return s


def make_receiver(spec, rng):
    return GnssPseudorange(spec, rng) if spec.mode == "pseudorange" else GnssPv(spec, rng)


class Outliers:
    """Fault injection: the first fix at or after each multiple of ``every`` seconds jumps
    ``size`` metres north, when it is valid (a multiple that falls on an invalid fix passes).
    In pseudorange mode the jump is in the measurements: every measured pseudorange of that
    epoch is what it would be ``size`` metres further north (``ranges``), so the receiver's fix
    and a tightly coupled filter see the same fault."""

    def __init__(self, every, size):
        self.every, self.size = every, size
        self.next = every

    def due(self, t):
        """Whether an outlier falls at the epoch of time t (then the next is scheduled)."""
        if self.every <= 0 or t < self.next - 1e-9:
            return False
        self.next = (math.floor((t + 1e-9) / self.every) + 1) * self.every
        return True

    def apply(self, row):
        if self.due(row[Fix.T]) and row[Fix.VALID] > 0.5:
            r_n, _ = earth.radii_vec(row[Fix.LAT])
            row[Fix.LAT] += self.size / (r_n + row[Fix.H])
        return row

    def ranges(self, u_ecef, lat, lon):
        """What a ``size`` m move north adds to the ranges along the unit lines of sight
        ``u_ecef`` (receiver to satellite, ECEF): minus their projection on the move."""
        d = earth.c_e_n(lat, lon).T @ np.array([self.size, 0.0, 0.0])
        return -(u_ecef @ d)
