"""Solution separation (``filter.integrity: solution_separation``) beside the tight filter.

One sub-filter per satellite in view leaves that satellite out (Brenner 1996; Blanch, Walter &
Enge's ARAIM uses the same test on snapshot subsets). The sub-filters share the main filter's
linearization: each is kept as its offset from the main estimate, delta_j (error-state, the
sense of the main filter's corrections), and its covariance P_j. Between two GNSS epochs the
main filter's own recursion gives the transition Phi (the product of its propagations) and the
process noise Q_d = P^-_k - Phi P^+_{k-1} Phi^T, so each sub-filter propagates exactly as the
main one would have without the satellite it leaves out:

    delta_j <- Phi delta_j,   P_j <- Phi P_j Phi^T + Q_d.

At the epoch each updates with the main filter's prior rows (H, z, R of every satellite but its
own: ekf.run_chunk's ``prior``), z - H delta_j its innovation, then moves by the main filter's
own correction dx: delta_j <- delta_j + K_j (z - H delta_j) - dx.

The test: without a fault delta_j is zero-mean with covariance P_j - P_0 (the main filter is
optimal given more data), so q_j = delta_h^T (P_j,h - P_0,h)^-1 delta_h (horizontal) is
chi-square with 2 dof, likewise vertically with 1; a fault on satellite j shows in delta_j. A
detection where any settled sub-filter's q_j exceeds its threshold at p_fa / N (N
sub-filters). Which satellite is faulty is not the one with the largest q_j (a sub-filter
leaving out a satellite of little weight has a small P_j - P_0, and a fault elsewhere moves it
far in those units): it is the one whose sub-filter its other satellites agree with, the
lowest NIS of the sub-filters' own innovations, if that passes its test at p_fa. That
satellite is excluded (with at least 5 others left): the main filter takes its sub-filter's
state and covariance, the satellite is left out of every update for EXCLUDE_S, and the other
sub-filters start again from the new main filter (tested again after SETTLE epochs). Else an
alarm. Protection levels:

    HPL = max(K_ff sigma_0,major, max_j (sqrt(T_h lambda_max(P_j,h - P_0,h)) + K_md sigma_j,major)),

K_md at p_md (2-D), K_ff the fault-free multiplier (integrity.K_H_FF); VPL likewise. A
satellite that rises starts its sub-filter as a copy of the main filter (its separation covariance
then grows from zero as the main filter uses it). The filter's aiding, zero-velocity updates,
multipath states and smoother are refused with it: their updates between GNSS epochs would
have to go to every sub-filter (checks.py).
"""
from __future__ import annotations

import math

import numpy as np

from harness import integrity
from harness.filter.states import Err

EXCLUDE_S = 60.0             # how long an excluded satellite stays out, then it is tested again
SETTLE = 10                  # epochs a new (or restarted) sub-filter is updated before it is tested
H2 = slice(Err.DR, Err.DR + 2)
DOWN = Err.DR + 2


class SolutionSeparation:
    def __init__(self, nx, p_fa, p_md):
        self.nx, self.p_fa, self.p_md = nx, p_fa, p_md
        self.subs = {}                 # PRN -> [delta (nx,), P (nx, nx), epochs updated]
        self.p_post = None             # the main filter's covariance after the last epoch's updates
        self.banned = {}               # PRN -> the time it may come back
        self.k_md_h = math.sqrt(integrity.chi2_gate(2, 1.0 - p_md))
        self.k_md_v = math.sqrt(integrity.chi2_gate(1, 1.0 - p_md))

    def start(self, P):
        self.p_post = P.copy()

    def excluded(self, t):
        """The PRNs left out of the updates at time t."""
        for prn in [p for p, until in self.banned.items() if t >= until]:
            del self.banned[prn]
        return set(self.banned)

    def epoch(self, t, phi, p_prior, p_post, dx, rows, prns):
        """One GNSS epoch: propagate and update every sub-filter, test them. ``rows``: (n, 2,
        nx + 2) the prior rows of the n satellites measured (prns), NaN where not. Returns (an
        integrity row with the errors left NaN, the PRN to exclude or None, its sub-filter's
        (delta, P))."""
        nx = self.nx
        Qd = p_prior - phi @ self.p_post @ phi.T
        for sub in self.subs.values():
            sub[0] = phi @ sub[0]
            sub[1] = phi @ sub[1] @ phi.T + Qd
        have = np.isfinite(rows[:, 0, nx])
        prns, rows = [int(p) for p in np.asarray(prns)[have]], rows[have]
        if prns:                   # (an outage keeps them: they coast with the main filter)
            for gone in [p for p in self.subs if p not in prns]:       # set, masked or excluded: no sub-filter
                del self.subs[gone]
        for p in prns:
            if p not in self.subs:
                self.subs[p] = [np.zeros(nx), p_prior.copy(), 0]
        self.p_post = p_post
        n = len(prns)
        ff_h = integrity.K_H_FF * math.sqrt(max(np.linalg.eigvalsh(p_post[H2, H2])[-1], 0.0))
        ff_v = integrity.K_V_FF * math.sqrt(max(p_post[DOWN, DOWN], 0.0))
        if n < 2:
            return (integrity.row(t, ff_h, ff_v, math.nan, math.nan, 0.0, integrity.prn_mask(self.banned), n, math.nan,
                                  math.nan), None, None)
        T_h = integrity.chi2_gate(2, 1.0 - self.p_fa / n)
        T_v = integrity.chi2_gate(1, 1.0 - self.p_fa / n)
        H_all = rows[:, :, :nx].reshape(2 * n, nx)
        z_all = rows[:, :, nx].reshape(2 * n)
        R_all = rows[:, :, nx + 1].reshape(2 * n)
        hpl, vpl, test, best, best_prn = ff_h, ff_v, 0.0, math.inf, None
        for i, p in enumerate(prns):
            keep = np.ones(2 * n, bool)
            keep[2 * i:2 * i + 2] = False
            d, P, age = self.subs[p]
            H, z, R = H_all[keep], z_all[keep], R_all[keep]
            PHt = P @ H.T
            S = H @ PHt + np.diag(R)
            nu = z - H @ d
            K = np.linalg.solve(S, PHt.T).T
            # the sub-filter's own consistency: its innovations without satellite p (which one is
            # faulty: the sub-filter that left it out is the one its other satellites agree with)
            nis = float(nu @ np.linalg.solve(S, nu)) / integrity.chi2_gate(len(nu), 1.0 - self.p_fa)
            if nis < best:
                best, best_prn = nis, p
            d = d + K @ nu - dx
            IKH = np.eye(nx) - K @ H
            P = IKH @ P @ IKH.T + (K * R) @ K.T
            P = 0.5 * (P + P.T)
            self.subs[p] = [d, P, age + 1]
            Pss = P - p_post
            lam = max(np.linalg.eigvalsh(Pss[H2, H2])[-1], 0.0)
            var_v = max(Pss[DOWN, DOWN], 0.0)
            q_h = float(d[H2] @ np.linalg.lstsq(Pss[H2, H2], d[H2], rcond=None)[0]) if lam > 1e-12 else 0.0
            q_v = d[DOWN] ** 2 / var_v if var_v > 1e-12 else 0.0
            hpl = max(hpl, math.sqrt(T_h * lam) + self.k_md_h * math.sqrt(max(np.linalg.eigvalsh(P[H2, H2])[-1], 0.0)))
            vpl = max(vpl, math.sqrt(T_v * var_v) + self.k_md_v * math.sqrt(max(P[DOWN, DOWN], 0.0)))
            if age >= SETTLE:
                test = max(test, q_h / T_h, q_v / T_v)
        out = integrity.prn_mask(self.banned)     # the satellites left out now (excluded before, not back yet)
        if test <= 1.0:
            return integrity.row(t, hpl, vpl, math.nan, math.nan, 0.0, out, n, test, 1.0), None, None
        if best > 1.0 or n - 1 < 5:               # no sub-filter agrees with its satellites, or too few left
            return integrity.row(t, hpl, vpl, math.nan, math.nan, 1.0, out, n, test, 1.0, 1.0), None, None
        d, P, _ = self.subs.pop(best_prn)
        self.banned[best_prn] = t + EXCLUDE_S
        for sub in self.subs.values():            # the others start again from the new main filter
            sub[0], sub[1], sub[2] = np.zeros(nx), P.copy(), 0
        self.p_post = P.copy()
        return (integrity.row(t, hpl, vpl, math.nan, math.nan, 0.0, integrity.prn_mask(self.banned), n - 1, test, 1.0,
                              1.0), best_prn, (d, P))
