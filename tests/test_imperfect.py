"""A filter that holds on imperfect input: a gap in the IMU log heals (the filled span inflates
the process noise), a run of rejected fixes ends (the covariance inflated, then a reset from
GNSS), each such event counted in summary.json and warned."""
from __future__ import annotations

import numpy as np
import pytest

from harness import api
from harness.filter.navigator import chi2_gate

COLUMNS = {"t": "t_s", "wx": "wx_radps", "wy": "wy_radps", "wz": "wz_radps", "fx": "fx_mps2", "fy": "fy_mps2",
           "fz": "fz_mps2"}
GAP = (30.0, 30.5)          # the default climb's pull-up: 14 deg/s of pitch rate and 1.8 g the ends do not show


def _table(path):
    d = np.genfromtxt(path, delimiter=",", names=True)
    return np.column_stack([d[c] for c in d.dtype.names]), ",".join(d.dtype.names)


def _save(path, a, header):
    np.savetxt(path, a, delimiter=",", header=header, comments="", fmt="%.12g")


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """The default flight's first 120 s as a recorded log (its imu.csv, truth.csv, gnss.csv)."""
    d = tmp_path_factory.mktemp("imperfect")
    api.run(None, {"gnss.outages": []}, duration_s=120, out=d / "flight", plots=False, keep_series=False)
    return d


def _scenario(d, imu="flight/imu.csv", gnss="flight/gnss.csv"):
    return {"name": "rec", "duration_s": 120, "truth": {"source": "recorded", "file": str(d / "flight/truth.csv")},
            "imu": {"file": str(d / imu), "format": "csv", "columns": COLUMNS}, "gnss": {"file": str(d / gnss)}}


def _after(r, t0, t1):
    """(fraction of the fixes in (t0, t1] the filter used, mean NEES over those epochs)."""
    inn = r.innov
    m = (inn[:, 0] > t0) & (inn[:, 0] <= t1)
    e = (r.t > t0) & (r.t <= t1)
    return float(inn[m, 3].mean()), float(np.nanmean(r.nees[e]))


def test_a_half_second_gap_in_the_imu_log_heals_within_60_s(flight):
    """50 rows removed at the pull-up (before: 3.4 deg of pitch error, 74 of 120 fixes rejected
    after it and NEES 4527 at 120 s). The span filled across the gap inflates the process noise
    by what filling so long a span errs elsewhere in the log: within 60 s of the gap at least
    90 % of the fixes are used and the mean NEES is inside the 95 % band of chi-square(9)."""
    a, header = _table(flight / "flight" / "imu.csv")
    _save(flight / "imu_gap.csv", a[~((a[:, 0] > GAP[0] - 1e-9) & (a[:, 0] < GAP[1] - 1e-9))], header)
    r = api.run(_scenario(flight, imu="imu_gap.csv"))
    used, nees = _after(r, GAP[1], GAP[1] + 60.0)
    lo, hi = chi2_gate(9, 0.025), chi2_gate(9, 0.975)
    assert used >= 0.9 and lo < nees < hi, (used, nees, lo, hi)
    assert any("gap" in w and "filled by interpolation" in w and "deg" in w for w in r.summary["warnings"])
    assert r.summary["recoveries"]["resets"] == 0


def test_a_run_of_rejected_fixes_ends_by_an_inflation_and_is_warned(flight):
    """The GNSS solution jumps 150 m north at 60 s (a datum or a fix-type change): five fixes are
    rejected, then the navigation covariance is inflated until the sixth passes; the filter
    follows the new solution and uses its fixes from there on (before: the sixth forced through
    a covariance that then rejected most of the rest)."""
    g, header = _table(flight / "flight" / "gnss.csv")
    late = g[:, 0] >= 60.0
    g[late, header.split(",").index("lat_deg")] += 150.0 / 111_132.0          # 150 m north at 45 deg
    _save(flight / "gnss_step.csv", g, header)
    r = api.run(_scenario(flight, gnss="gnss_step.csv"))
    rec = r.summary["recoveries"]
    assert rec["inflations"] >= 1 and rec["resets"] == 0, rec
    assert rec["events"][0]["kind"] == "inflation" and 60.0 <= rec["events"][0]["t_s"] <= 70.0, rec
    used, _ = _after(r, 70.0, 120.0)
    assert used >= 0.9, used
    assert any(w.startswith("filter: GNSS updates rejected more than 5 in a row") for w in r.summary["warnings"])


def test_an_ins_that_stays_lost_is_reset_from_gnss(flight):
    """Rates in deg/s read as rad/s: the INS is lost again after every inflation, and the filter
    resets position and velocity from a fix (counted, warned, summary.json's gnss_updates
    ``resets``) instead of locking itself out."""
    a, header = _table(flight / "flight" / "imu.csv")
    a[:, 1:4] = np.degrees(a[:, 1:4])
    _save(flight / "imu_degps.csv", a, header)
    r = api.run(_scenario(flight, imu="imu_degps.csv"))
    rec = r.summary["recoveries"]
    assert rec["resets"] >= 1 and r.summary["gnss_updates"]["resets"] == rec["resets"], rec
    assert np.isfinite(r.summary["consistency"]["nis_mean"])
    assert any("reset of position and velocity" in w for w in r.summary["warnings"])


def _track(n=400, dt=0.25):
    """Fixes of a vehicle weaving at 10 m/s (north 10 sin(0.3 t) m/s, east 10 m/s), true velocities."""
    from harness.layout import Fix
    t = np.arange(n) * dt
    f = np.full((n, Fix.N), np.nan)
    f[:, Fix.T], f[:, Fix.VALID] = t, 1.0
    f[:, Fix.LAT] = 0.7 + (-10.0 / 0.3 * np.cos(0.3 * t)) / 6.37e6
    f[:, Fix.LON] = 0.1 + 10.0 * t / (6.39e6 * np.cos(0.7))
    f[:, Fix.H] = 100.0
    f[:, Fix.VN], f[:, Fix.VE], f[:, Fix.VD] = 10.0 * np.sin(0.3 * t), 10.0, 0.0
    return f


def test_a_velocity_that_lags_its_position_is_found_and_retimed():
    """RTKLIB's .pos velocity at t is the mean over the interval before it: the lag is found as
    half the interval and the velocities re-timed to their own epochs; true velocities show none."""
    from harness import logs
    from harness.layout import Fix
    f = _track()
    assert logs.velocity_lag(f) == 0.0
    lagged = f.copy()
    lagged[:, Fix.VN] = 10.0 * np.sin(0.3 * (f[:, Fix.T] - 0.125))
    lag = logs.velocity_lag(lagged)
    assert lag == pytest.approx(0.125, abs=0.006)
    back = logs.retime_velocity(lagged, lag)
    assert np.abs(back[5:-5, Fix.VN] - f[5:-5, Fix.VN]).max() < 0.01
    # a 10 s gap in the file: the differences across it are left out, the lag is the same
    gap = np.r_[0:150, 190:400]
    assert logs.velocity_lag(lagged[gap]) == pytest.approx(0.125, abs=0.006)


def test_a_reference_at_the_antenna_is_moved_to_the_imu_along_its_course():
    """A reference without attitude (an RTK solution) at an antenna 5 cm left of the IMU, driving
    east: moved 5 cm south (the IMU is right of the antenna), its velocity by the turn rate."""
    from harness import logs
    from harness.layout import Nav9
    n = 50
    ref = np.zeros((n, 10))
    ref[:, 0] = np.arange(n) * 0.25
    ref[:, 1 + Nav9.LAT], ref[:, 1 + Nav9.LON], ref[:, 1 + Nav9.H] = 0.7, 0.1, 100.0
    ref[:, 1 + Nav9.VE] = 10.0
    ref[:, 1 + Nav9.ROLL:] = np.nan
    moved = logs.move_reference(ref, np.array([0.0, 0.05, 0.0]))
    dn = (moved[:, 1 + Nav9.LAT] - ref[:, 1 + Nav9.LAT]) * 6.36e6
    assert dn == pytest.approx(np.full(n, -0.05), abs=2e-4)
    assert np.abs(moved[:, 1 + Nav9.LON] - ref[:, 1 + Nav9.LON]).max() < 1e-12
