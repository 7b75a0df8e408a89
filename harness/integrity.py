"""Integrity: the receiver's snapshot RAIM/FDE, the thresholds it and the filter test against,
and the figures of a run (summary.json ``integrity``).

Snapshot RAIM (Brown 1992; Walter & Enge 1995, weighted): the weighted least-squares solution
of n pseudoranges, G (n x 4: minus the line of sight in NED, then 1 for the clock), W = diag(1 /
sigma_i^2), K = (G^T W G)^-1 G^T W. Its residuals r = (I - G K) y give the test statistic
WSSE = r^T W r, chi-square with n - 4 degrees of freedom without a fault; an alarm when it
exceeds T, P(chi2_{n-4} > T) = p_fa. A bias b on satellite i makes WSSE non-central with
lambda = b^2 M_ii, M = W (I - G K), and moves the position by K_{., i} b; the bias that is
missed with probability p_md has lambda_md, P(chi2_{n-4, lambda_md} < T) = p_md. So the
horizontal and vertical slopes of satellite i are sqrt(K_Ni^2 + K_Ei^2) / sqrt(M_ii) and
|K_Di| / sqrt(M_ii), and the protection levels the largest slope times sqrt(lambda_md):
HPL = max_i Hslope_i sqrt(lambda_md), VPL likewise. Fault detection and exclusion: on an alarm
with n >= 6, each satellite is left out in turn; the subset that passes
its own threshold (n - 5 dof) is taken, its solution and protection levels replacing the
full set's, when it is the only subset that passes (else the alarm stands: which satellite is
faulty is not known). Availability: a protection level within its alert limit (n >= 5).

No scipy (0.2 s at every run's start): the chi-square tail in closed form and its quantiles by
bisection (chi2_sf, chi2_gate: the filter's gates too), the non-central distribution from its
Poisson mixture of central ones (Johnson, Kotz & Balakrishnan 29.2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from harness.layout import Integ

GATE_PROB = 0.9999             # the filter's gates: a consistent filter's update refused once in 10,000
# the filter's fault-free multipliers on its sigmas (RTCA DO-229 J.2.2 K_H,PA and K_V,PA), when
# it gives protection levels from its covariance alone (filter.integrity: innovation)
K_H_FF, K_V_FF = 6.0, 5.33


@dataclass(frozen=True)
class IntegritySpec:
    p_fa: float
    p_md: float
    alert_h: float                 # m
    alert_v: float
    refuse_alarmed: bool = False   # the receiver marks a fix it could not clear as not valid (a loose filter's)
    fde: bool = True               # the receiver excludes a faulty satellite (else it only detects)


def chi2_sf(x, dof):
    """P(chi-square with an integer ``dof`` > x), in closed form (Abramowitz & Stegun 26.4.4-5):
    even dof, exp(-x/2) sum_{i<dof/2} (x/2)^i / i!; odd dof, erfc(sqrt(x/2)) plus
    exp(-x/2) sum_{i=1}^{(dof-1)/2} (x/2)^(i-1/2) / Gamma(i+1/2)."""
    h = 0.5 * x
    if dof % 2 == 0:
        term, total = 1.0, 1.0
        for i in range(1, dof // 2):
            term *= h / i
            total += term
        return math.exp(-h) * total
    total = 0.0
    term = math.sqrt(h) / math.gamma(1.5)
    for i in range(1, (dof - 1) // 2 + 1):
        total += term
        term *= h / (i + 0.5)
    return math.erfc(math.sqrt(h)) + math.exp(-h) * total


@lru_cache(maxsize=None)
def chi2_gate(dof, prob=GATE_PROB):
    """The chi-square quantile at ``prob`` for an integer ``dof``: chi2_sf solved by bisection
    to the last bit. The number scipy.special.chdtri gives (to 1e-13, test_filter), without
    importing scipy at every run's start (0.2 s of it)."""
    q = 1.0 - prob
    lo, hi = 0.0, 1.0
    while chi2_sf(hi, dof) > q:
        lo, hi = hi, 2.0 * hi
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            return hi
        if chi2_sf(mid, dof) > q:
            lo = mid
        else:
            hi = mid


def ncx2_cdf(x, dof, lam):
    """P(non-central chi-square (dof, lam) <= x): sum_j Poisson(j; lam / 2) P(chi2_{dof+2j} <= x)."""
    h = 0.5 * lam
    if h <= 0.0:
        return 1.0 - chi2_sf(x, dof)
    j_max = int(h + 12.0 * math.sqrt(h + 1.0) + 30)
    total, logw = 0.0, -h
    for j in range(j_max + 1):
        if j:
            logw += math.log(h) - math.log(j)
        total += math.exp(logw) * (1.0 - chi2_sf(x, dof + 2 * j))
    return total


@lru_cache(maxsize=None)
def thresholds(dof, p_fa, p_md):
    """(T, sqrt(lambda_md)) for ``dof`` degrees of freedom: the detection threshold at p_fa and
    the square root of the non-centrality missed with probability p_md."""
    T = chi2_gate(dof, 1.0 - p_fa)
    lo, hi = 0.0, max(4.0 * T, 10.0)
    while ncx2_cdf(T, dof, hi) > p_md:
        lo, hi = hi, 2.0 * hi
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if ncx2_cdf(T, dof, mid) > p_md:
            lo = mid
        else:
            hi = mid
    return T, math.sqrt(hi)


def snapshot(G, w, r, p_fa, p_md):
    """One epoch's test and protection levels: (WSSE, T, HPL, VPL), the levels NaN with fewer
    than 5 satellites. G (n, 4) NED geometry, w (n,) weights 1 / sigma^2, r (n,) the range
    residuals at the solution (measured minus predicted)."""
    n = G.shape[0]
    dof = n - 4
    A = np.linalg.inv((G * w[:, None]).T @ G)
    K = A @ (G * w[:, None]).T
    S = np.eye(n) - G @ K
    res = S @ r
    wsse = float(res @ (w * res))
    if dof < 1:
        return wsse, math.nan, math.nan, math.nan
    T, pbias = thresholds(dof, p_fa, p_md)
    M = w * np.diag(S)
    ok = M > 1e-12 * w                     # (a satellite the others cannot check has no slope: no protection)
    if not ok.all():
        return wsse, T, math.inf, math.inf
    h = np.sqrt(K[0] ** 2 + K[1] ** 2) / np.sqrt(M)
    v = np.abs(K[2]) / np.sqrt(M)
    return wsse, T, float(h.max() * pbias), float(v.max() * pbias)


def exclusion(G, w, r, p_fa, p_md):
    """Fault exclusion after an alarm: the satellite (its index) whose leaving out is the only
    subset to pass its own threshold, or None: fewer than 6 satellites, no subset passes, or
    more than one does (then which one is faulty is not known, and a wrong exclusion would
    keep the fault: with 6 satellites each subset has a single redundancy, and a bias on one
    can look like one on another)."""
    n = G.shape[0]
    if n < 6:
        return None
    passing = []
    keep = np.ones(n, bool)
    for i in range(n):
        keep[:] = True
        keep[i] = False
        wsse, T, _, _ = snapshot(G[keep], w[keep], r[keep], p_fa, p_md)
        if wsse <= T:
            passing.append(i)
    return passing[0] if len(passing) == 1 else None


def prn_mask(prns):
    """The excluded PRNs as one number (bit p-1 for PRN p): what a float column holds exactly."""
    m = 0
    for p in prns:
        m |= 1 << (int(p) - 1)
    return float(m)


def prns_of(mask):
    m, out, p = int(mask), [], 1
    while m:
        if m & 1:
            out.append(p)
        m >>= 1
        p += 1
    return out


def row(t, hpl, vpl, hpe, vpe, alarm, excluded, sats, test, threshold, detected=0.0):
    out = np.empty(Integ.N)
    out[Integ.DETECTED] = detected
    out[Integ.T], out[Integ.HPL], out[Integ.VPL] = t, hpl, vpl
    out[Integ.HPE], out[Integ.VPE], out[Integ.ALARM] = hpe, vpe, alarm
    out[Integ.EXCLUDED], out[Integ.SATS] = excluded, sats
    out[Integ.TEST], out[Integ.THRESHOLD] = test, threshold
    return out


def figures(rows, spec, faults=()):
    """summary.json's ``integrity`` figures from a run's integrity rows (layout.Integ):
    epochs, alarms, exclusions, availability (both levels within their alert limits, not in
    alarm), misleading information (an error beyond its protection level without an alarm),
    hazardously misleading (beyond the alert limit while the level said available), and, per
    injected GNSS fault, the time from its start to the first epoch that alarmed or excluded its
    satellite."""
    if rows is None or not len(rows):
        return {"epochs": 0}
    t = rows[:, Integ.T]
    hpl, vpl, hpe, vpe = (rows[:, c] for c in (Integ.HPL, Integ.VPL, Integ.HPE, Integ.VPE))
    alarm = rows[:, Integ.ALARM] > 0.5
    excl = rows[:, Integ.EXCLUDED] > 0.5
    have = np.isfinite(hpl) & np.isfinite(vpl)
    avail = have & (hpl <= spec.alert_h) & (vpl <= spec.alert_v) & ~alarm
    with np.errstate(invalid="ignore"):
        mi_h, mi_v = have & ~alarm & (hpe > hpl), have & ~alarm & (vpe > vpl)
        hmi = avail & ((hpe > spec.alert_h) | (vpe > spec.alert_v))
    tested = np.isfinite(rows[:, Integ.THRESHOLD])
    detections = int((rows[:, Integ.DETECTED] > 0.5).sum())
    out = {"epochs": int(t.size), "alarms": int(alarm.sum()), "exclusion_epochs": int(excl.sum()),
           "detections": detections, "tested_epochs": int(tested.sum()),
           "excluded_prns": sorted({p for m in rows[excl, Integ.EXCLUDED] for p in prns_of(m)}),
           "available_fraction": round(float(avail.mean()), 6),
           "misleading_epochs": int((mi_h | mi_v).sum()), "misleading_h_epochs": int(mi_h.sum()),
           "misleading_v_epochs": int(mi_v.sum()), "hazardous_epochs": int(hmi.sum()),
           "hpl_median_m": _round(np.median(hpl[have])) if have.any() else None,
           "vpl_median_m": _round(np.median(vpl[have])) if have.any() else None,
           "hpe_max_m": _round(np.nanmax(hpe)) if np.isfinite(hpe).any() else None,
           "vpe_max_m": _round(np.nanmax(vpe)) if np.isfinite(vpe).any() else None,
           "p_fa": spec.p_fa, "p_md": spec.p_md, "alert_limit_h_m": spec.alert_h, "alert_limit_v_m": spec.alert_v}
    detect = []
    for f in faults:
        if getattr(f, "prn", None) is None:
            continue
        at = (t >= f.start_s - 1e-9) & (t <= f.end_s + 1e-9)
        bit = 1 << (f.prn - 1)
        hit = at & (alarm | (rows[:, Integ.EXCLUDED].astype(np.int64) & bit > 0))
        first = float(t[np.argmax(hit)]) if hit.any() else None
        e = {"prn": f.prn, "kind": f.kind, "start_s": f.start_s,
             "time_to_detect_s": None if first is None else round(first - f.start_s, 3)}
        if first is not None:
            k = int(np.argmax(hit))
            e["hpe_at_detection_m"], e["hpl_at_detection_m"] = _round(hpe[k]), _round(hpl[k])
            e["error_exceeded_hpl_before"] = bool(((hpe > hpl) & at & (t < first - 1e-9)).any())
        detect.append(e)
    if detect:
        out["faults"] = detect
    return out


def campaign(blocks, faulted):
    """montecarlo.json's ``integrity``: the runs' figures pooled (sums of epochs, detections,
    alarms, exclusions, misleading and hazardous epochs; availability over all epochs), the
    runs with any misleading epoch, and without injected faults the detection rate with its
    Clopper-Pearson 95 % interval against p_fa (each epoch's test is a Bernoulli trial; epochs
    of one run are not independent where the errors are correlated, so the interval is a guide,
    not a proof); with faults, per fault the runs that detected it and the time to detect."""
    from scipy.special import betaincinv
    keys = ("epochs", "tested_epochs", "detections", "alarms", "exclusion_epochs", "misleading_epochs",
            "hazardous_epochs")
    out = {"runs": len(blocks), **{k: int(sum(b.get(k, 0) for b in blocks)) for k in keys}}
    out["available_fraction"] = round(sum(b["available_fraction"] * b["epochs"] for b in blocks)
                                      / max(out["epochs"], 1), 6)
    out["runs_misleading"] = sum(1 for b in blocks if b.get("misleading_epochs"))
    out["p_fa"], out["p_md"], out["source"] = blocks[0]["p_fa"], blocks[0]["p_md"], blocks[0].get("source")
    n, k = out["tested_epochs"], out["detections"]
    if not faulted and n:
        lo = float(betaincinv(k, n - k + 1, 0.025)) if k > 0 else 0.0
        hi = float(betaincinv(k + 1, n - k, 0.975)) if k < n else 1.0
        out.update(detection_rate=k / n, detection_interval_95=[lo, hi], p_fa_inside=bool(lo <= out["p_fa"] <= hi))
    per = {}
    for b in blocks:
        for i, f in enumerate(b.get("faults", [])):
            per.setdefault(i, []).append(f)
    if per:
        out["faults"] = []
        for i, fs in sorted(per.items()):
            ttd = [f["time_to_detect_s"] for f in fs if f["time_to_detect_s"] is not None]
            out["faults"].append({"prn": fs[0]["prn"], "kind": fs[0]["kind"], "runs": len(fs), "detected": len(ttd),
                                  "time_to_detect_mean_s": _round(np.mean(ttd)) if ttd else None,
                                  "time_to_detect_max_s": _round(max(ttd)) if ttd else None,
                                  "error_exceeded_hpl_before": sum(1 for f in fs if f.get("error_exceeded_hpl_before"))})
    return out


def campaign_warnings(block, faulted):
    """A campaign whose protection levels did not bound the error without faults, or whose
    detections are off p_fa, says so."""
    w = []
    if not faulted and block["misleading_epochs"]:
        w.append(f"integrity: {block['misleading_epochs']} epochs in {block['runs_misleading']} of {block['runs']} runs "
                 "with the error beyond its protection level and no alarm, without injected faults: the error model "
                 "the levels are built on is optimistic here")
    lo, hi = block.get("detection_interval_95", (0.0, 1.0))
    # more detections than p_fa: too many false alarms; fewer: the receiver's snapshot test is
    # off its chi-square (a filter's test at p_fa / N per sub-filter is fewer by design)
    if not faulted and "detection_rate" in block and (lo > block["p_fa"] or (hi < block["p_fa"] and
                                                                             block.get("source") == "receiver")):
        w.append(f"integrity: detections at {block['detection_rate']:.3g} of {block['tested_epochs']} tested epochs "
                 f"(95 % {lo:.3g}-{hi:.3g}) against p_fa {block['p_fa']:g}: the test's variances are not the errors' "
                 "(correlated errors, or what the receiver reports)")
    return w


def _round(x):
    x = float(x)
    return round(x, 3) if math.isfinite(x) else None
