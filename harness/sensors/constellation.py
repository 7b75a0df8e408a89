"""A GPS constellation from nominal orbital elements: satellite positions and velocities in ECEF.

24 slots of the baseline constellation as a Walker 24/6/1 pattern (6 planes 60 deg apart in
right ascension, 4 satellites per plane, 15 deg phasing between adjacent planes), inclination
55 deg, semi-major axis 26 559.7 km (half a sidereal day), small eccentricity. Orbits are
Keplerian (two-body, Kepler's equation solved by Newton iteration), computed in an Earth-centred
inertial frame aligned with ECEF at GPS time 0 and rotated into ECEF by the Earth's rotation.
Constants: IS-GPS-200 (mu, Earth rate, speed of light).
"""
from __future__ import annotations

import numpy as np

from harness.ins.earth import c_e_n

MU = 3.986005e14            # m^3/s^2, IS-GPS-200
OMEGA_E = 7.2921151467e-5   # rad/s, IS-GPS-200
C_LIGHT = 299792458.0       # m/s
A_GPS = 26559.7e3
INC = np.radians(55.0)
ECC = 0.005


class Constellation:
    def __init__(self):
        planes, per_plane = 6, 4
        raan, u0 = [], []
        for p in range(planes):
            for s in range(per_plane):
                raan.append(np.radians(60.0 * p))
                u0.append(np.radians(90.0 * s + 15.0 * p))
        self.raan = np.array(raan)
        self.m0 = np.array(u0)               # mean anomaly at t = 0 (perigee on the node line)
        self.omega = np.radians(np.arange(24) * 37.0 % 360.0)   # arguments of perigee, spread
        self.m0 = self.m0 - self.omega        # so the argument of latitude starts at u0
        self.prn = np.arange(1, 25)
        self.n = np.sqrt(MU / A_GPS ** 3)

    def __len__(self):
        return self.prn.size

    def state_ecef(self, t_gps):
        """Positions and velocities (24, 3) in ECEF at GPS time ``t_gps`` (s; a scalar or (24,))."""
        t = np.broadcast_to(np.asarray(t_gps, float), self.prn.shape)
        M = self.m0 + self.n * t
        E = M.copy()
        for _ in range(6):
            E -= (E - ECC * np.sin(E) - M) / (1.0 - ECC * np.cos(E))
        cE, sE = np.cos(E), np.sin(E)
        r = A_GPS * (1.0 - ECC * cE)
        nu = np.arctan2(np.sqrt(1 - ECC ** 2) * sE, cE - ECC)
        u = nu + self.omega
        Edot = self.n / (1.0 - ECC * cE)
        rdot = A_GPS * ECC * sE * Edot
        udot = np.sqrt(MU * A_GPS * (1 - ECC ** 2)) / r ** 2
        # in the orbital plane, then to inertial
        xp, yp = r * np.cos(u), r * np.sin(u)
        vxp = rdot * np.cos(u) - r * udot * np.sin(u)
        vyp = rdot * np.sin(u) + r * udot * np.cos(u)
        cO, sO, ci, si = np.cos(self.raan), np.sin(self.raan), np.cos(INC), np.sin(INC)
        pos_i = np.stack([xp * cO - yp * ci * sO, xp * sO + yp * ci * cO, yp * si], axis=1)
        vel_i = np.stack([vxp * cO - vyp * ci * sO, vxp * sO + vyp * ci * cO, vyp * si], axis=1)
        # inertial -> ECEF: rotate by -omega_e t about z; v_e = R v_i - omega x r_e
        th = OMEGA_E * t
        c, s = np.cos(th), np.sin(th)
        pos = np.stack([c * pos_i[:, 0] + s * pos_i[:, 1], -s * pos_i[:, 0] + c * pos_i[:, 1], pos_i[:, 2]], axis=1)
        vr = np.stack([c * vel_i[:, 0] + s * vel_i[:, 1], -s * vel_i[:, 0] + c * vel_i[:, 1], vel_i[:, 2]], axis=1)
        vel = vr + OMEGA_E * np.stack([pos[:, 1], -pos[:, 0], np.zeros_like(t)], axis=1)
        return pos, vel

    def at_reception(self, t_rx, r_rx):
        """Satellite states at transmission, for a receiver at ``r_rx`` (ECEF) at time ``t_rx``,
        expressed in the ECEF frame of reception: the transit time is iterated and the
        satellite rotated by the Earth's rotation during it (Sagnac). Returns pos, vel, range."""
        tau = np.full(self.prn.shape, 0.075)
        for _ in range(3):
            pos, vel = self.state_ecef(t_rx - tau)
            th = OMEGA_E * tau
            c, s = np.cos(th), np.sin(th)
            pr = np.stack([c * pos[:, 0] + s * pos[:, 1], -s * pos[:, 0] + c * pos[:, 1], pos[:, 2]], axis=1)
            rng = np.linalg.norm(pr - r_rx, axis=1)
            tau = rng / C_LIGHT
        vr = np.stack([c * vel[:, 0] + s * vel[:, 1], -s * vel[:, 0] + c * vel[:, 1], vel[:, 2]], axis=1)
        return pr, vr, rng


def geometry(const, t_gps, r_rx_ecef, lat, lon, mask):
    """Satellites above the elevation mask (rad) and their HDOP, VDOP for a receiver (ECEF
    position, geodetic lat/lon in rad): what a receiver reports with its fix."""
    pos, _ = const.state_ecef(t_gps)
    d = pos - r_rx_ecef
    u = d / np.linalg.norm(d, axis=1)[:, None]
    u_ned = u @ c_e_n(lat, lon).T
    el = np.arcsin(-u_ned[:, 2])
    vis = u_ned[el >= mask]
    if vis.shape[0] < 4:
        return int(vis.shape[0]), 99.99, 99.99
    G = np.linalg.inv(np.column_stack([-vis, np.ones(vis.shape[0])]).T @ np.column_stack([-vis, np.ones(vis.shape[0])]))
    return int(vis.shape[0]), float(np.sqrt(G[0, 0] + G[1, 1])), float(np.sqrt(G[2, 2]))
