"""A realistic sky and tight coupling: each pseudorange error term against its model, the
receiver's corrected least squares, the airframe's mask in a bank, the tightly coupled filter
against the loosely coupled one (full sky, 20 seeds; two or three satellites for 60 s)."""
import json
import math

import numpy as np
import pytest

from conftest import ROOT, assert_consistent, assert_flagged, assert_one_line_error, harness
from harness import api, config
from harness.allan import adev
from harness.ins import earth
from harness.ins.mechanization import dcm_from_euler
from harness.layout import Fix, Mask, Raw
from harness.sensors import sky
from harness.sensors.constellation import C_LIGHT

SKY = ROOT / "scenarios" / "sky"


# ---------------------------------------------------------------- the error terms
def test_klobuchar_follows_the_broadcast_model():
    """IS-GPS-200's algorithm, step by step, at one geometry; and its night and afternoon values."""
    lat, lon, el, az = math.radians(40.0), math.radians(-100.0), math.radians(20.0), math.radians(210.0)
    t = 593100.0
    a, b = sky.KLOBUCHAR_ALPHA, sky.KLOBUCHAR_BETA
    E = el / math.pi
    psi = 0.0137 / (E + 0.11) - 0.022
    phi_i = min(max(lat / math.pi + psi * math.cos(az), -0.416), 0.416)
    lam_i = lon / math.pi + psi * math.sin(az) / math.cos(phi_i * math.pi)
    phi_m = phi_i + 0.064 * math.cos((lam_i - 1.617) * math.pi)
    tl = (4.32e4 * lam_i + t) % 86400.0
    F = 1.0 + 16.0 * (0.53 - E) ** 3
    amp = max(sum(c * phi_m ** n for n, c in enumerate(a)), 0.0)
    per = max(sum(c * phi_m ** n for n, c in enumerate(b)), 72000.0)
    x = 2 * math.pi * (tl - 50400.0) / per
    expect = C_LIGHT * F * (5e-9 + amp * (1 - x * x / 2 + x ** 4 / 24)) if abs(x) < 1.57 else C_LIGHT * F * 5e-9
    assert float(sky.klobuchar_m(t, lat, lon, el, az)) == pytest.approx(expect, rel=1e-12)
    # at night only the 5 ns floor, times the obliquity; at 14:00 local time the floor plus the amplitude
    zen = math.radians(90.0)
    F90 = 1.0 + 16.0 * (0.53 - 0.5) ** 3
    local_t = lambda h: h * 3600.0                                      # noqa: E731  at longitude 0
    assert float(sky.klobuchar_m(local_t(2.0), 0.0, 0.0, zen, 0.0)) == pytest.approx(C_LIGHT * F90 * 5e-9, rel=1e-12)
    psi0 = 0.0137 / (0.5 + 0.11) - 0.022                                   # at the zenith, towards north
    phi_m0 = psi0 + 0.064 * math.cos(-1.617 * math.pi)
    amp0 = max(sum(c * phi_m0 ** n for n, c in enumerate(a)), 0.0)
    assert float(sky.klobuchar_m(local_t(14.0), 0.0, 0.0, zen, 0.0)) == pytest.approx(
        C_LIGHT * F90 * (5e-9 + amp0), rel=1e-12)


def test_troposphere_follows_saastamoinen_and_its_mapping():
    dry, wet = sky.saastamoinen_zenith_m(math.radians(45.0), 0.0, 0.5)
    assert dry == pytest.approx(0.0022768 * 1013.25, rel=1e-12)             # cos(2 lat) = 0 at 45 deg
    T = 288.16
    e = 6.108 * 0.5 * math.exp((17.15 * T - 4684.0) / (T - 38.45))
    assert wet == pytest.approx(0.002277 * (1255.0 / T + 0.05) * e, rel=1e-12)
    assert 2.3 < dry + wet < 2.5                                            # the textbook 2.4 m at sea level
    assert float(sky.tropo_mapping(math.pi / 2)) == pytest.approx(1.0, abs=1e-6)
    el = math.radians(10.0)
    assert float(sky.tropo_mapping(el)) == pytest.approx(1.001 / math.sqrt(0.002001 + math.sin(el) ** 2))


def test_receiver_clock_random_walks_by_their_allan_variance():
    from harness.sensors.gnss import GnssPseudorange
    from harness.build import gnss_spec
    sc, _ = config.load(None, config.parse_overrides(["gnss.mode=pseudorange", "gnss.pseudorange.clock_bias_noise_m_rths=0.1",
                                                      "gnss.pseudorange.clock_drift_noise_mps_rths=0.01"]))
    rx = GnssPseudorange(gnss_spec(sc, geometry=False), np.random.default_rng(2))
    n = 200000
    b = np.empty(n)
    for k in range(n):
        rx._advance_clock()
        b[k] = rx.clock[0]
    tau, sig, _ = adev(np.diff(b), 1.0)                 # the clock's rate, m/s (1 s steps)
    # white FM from the bias's random walk (q_b^2 / tau), random-walk FM from the drift's (q_d^2 tau / 3)
    model = 0.1 ** 2 / tau + 0.01 ** 2 * tau / 3.0
    for t0 in (1.0, 10.0, 3000.0):
        i = np.argmin(abs(tau - t0))
        assert sig[i] ** 2 == pytest.approx(model[i], rel=0.3 if t0 > 100 else 0.05), t0


def _bench(extra, seconds=300, seed=4):
    ov = [("truth.source", "static"), ("truth.manoeuvres", []), ("truth.rate_hz", 10), ("imu.rate_hz", 10),
          ("imu.grade", "ideal"), ("filter.model", "none"), ("gnss.outages", []), ("gnss.mode", "pseudorange"),
          *extra]
    sc, p = config.load(None, ov, duration_s=seconds, seed=seed)
    return api.run_scenario(sc, p)


def test_least_squares_residuals_after_the_receivers_corrections():
    """The receiver removes its ionosphere and troposphere models: with no residual fraction what
    is left is the white noise, whose weighted residuals are chi-square with n - 4 dof; a
    residual fraction of the ionosphere is what then remains."""
    import pymap3d
    out, down = {}, {}
    for frac in (0.0, 1.0):
        r = _bench([("gnss.pseudorange.elevation_weighting", True), ("gnss.pseudorange.iono_residual_fraction", frac)],
                   seconds=400)
        raw, fixes = r.gnss_raw, r.gnss
        raw = raw[raw[:, Raw.MASK] == Mask.MEASURED]
        chi, dof = [], []
        for f in fixes[fixes[:, Fix.VALID] > 0.5]:
            rows = raw[raw[:, Raw.T] == f[Fix.T]]
            rx = np.array(pymap3d.geodetic2ecef(f[Fix.LAT], f[Fix.LON], f[Fix.H], deg=False))
            pred = np.linalg.norm(rows[:, Raw.SAT_X:Raw.SAT_Z + 1] - rx, axis=1) + f[Fix.CLOCK_BIAS]
            res = rows[:, Raw.PSEUDORANGE] - rows[:, Raw.CORRECTION] - pred
            chi.append(np.sum(res ** 2 / rows[:, Raw.VAR_PR]))
            dof.append(len(rows) - 4)
        out[frac] = np.sum(chi) / np.sum(dof)
        g = fixes[fixes[:, Fix.VALID] > 0.5]
        down[frac] = float(np.mean(earth.ned_error_m(g[:, Fix.LAT], g[:, Fix.LON], g[:, Fix.H], *r.truth[0, :3])[:, 2]))
        # the delays are in the pseudoranges; the correction is the model itself
        assert np.all(raw[:, Raw.IONO] > 0) and np.all(raw[:, Raw.TROPO] > 2.0)
        assert np.allclose(raw[:, Raw.IONO], (1.0 + frac) * (raw[:, Raw.CORRECTION] - raw[:, Raw.TROPO]))
    # 1200 dof: the ratio's 1-sigma is 0.041
    assert out[0.0] == pytest.approx(1.0, abs=0.14), out
    # the residual ionosphere shows in the fix (a delay growing at low elevation: the height reads low)
    assert abs(down[0.0]) < 0.2 and down[1.0] < -2.0, down


def test_satellite_errors_are_gauss_markov_per_satellite():
    e = sky.SatelliteErrors(24, 1.0, ((2.0, 100.0), (0.0, 1.0), (0.0, 1.0)), np.random.default_rng(1))
    x = np.empty((20000, 24))
    for k in range(x.shape[0]):
        e.step()
        x[k] = e.clock_ephemeris()
    assert x.std() == pytest.approx(2.0, rel=0.1)
    rho = np.mean([np.corrcoef(x[:-100, i], x[100:, i])[0, 1] for i in range(24)])
    assert rho == pytest.approx(math.exp(-1.0), abs=0.06)
    assert np.all(e.multipath() == 0.0)


# ---------------------------------------------------------------- the masks
def test_a_bank_hides_the_low_satellites_on_the_high_wing_and_rolling_out_brings_them_back():
    el = np.radians([15.0, 15.0, 60.0])
    az = np.radians([270.0, 90.0, 270.0])       # west low, east low, west high; heading north
    margin = math.radians(5.0)
    level = sky.mask_of(el, az, 0.0, math.radians(10.0), dcm_from_euler(0.0, 0.0, 0.0), margin)
    right = sky.mask_of(el, az, 0.0, math.radians(10.0), dcm_from_euler(math.radians(40.0), 0.0, 0.0), margin)
    left = sky.mask_of(el, az, 0.0, math.radians(10.0), dcm_from_euler(math.radians(-40.0), 0.0, 0.0), margin)
    assert list(level) == [Mask.MEASURED] * 3
    # a right bank raises the left (west) wing: the low western satellite drops behind it
    assert list(right) == [Mask.AIRFRAME, Mask.MEASURED, Mask.MEASURED]
    assert list(left) == [Mask.MEASURED, Mask.AIRFRAME, Mask.MEASURED]
    # a sky mask by azimuth over a window
    m = sky.mask_of(el, az, 5.0, math.radians(10.0), sky_masks=((math.radians(200), math.radians(300),
                                                                math.radians(30), 0.0, 10.0),))
    assert list(m) == [Mask.SKY, Mask.MEASURED, Mask.MEASURED]
    m = sky.mask_of(el, az, 11.0, math.radians(10.0), sky_masks=((math.radians(200), math.radians(300),
                                                                 math.radians(30), 0.0, 10.0),))
    assert list(m) == [Mask.MEASURED] * 3


@pytest.fixture(scope="module")
def banked(tmp_path_factory):
    out = tmp_path_factory.mktemp("sky") / "run"
    p = harness("run", str(SKY / "banked-s-turns.yaml"), "--out", str(out), "--quiet", "--set", "duration_s=150",
                "--set", "filter.coupling=tight")
    assert p.returncode == 0, p.stderr
    return out


def test_banked_flight_masks_by_the_true_attitude(banked):
    r = np.genfromtxt(banked / "gnss_raw.csv", delimiter=",", names=True)
    tr = np.genfromtxt(banked / "truth.csv", delimiter=",", names=True)
    roll = np.interp(r["t_s"], tr["t_s"], tr["roll_deg"])
    hidden = r["mask"] == Mask.AIRFRAME
    assert hidden.sum() > 50 and np.abs(roll[hidden]).min() > 10.0       # only in the banks
    assert np.isnan(r["pseudorange_m"][hidden]).all() and np.isfinite(r["pseudorange_m"][r["mask"] == 0]).all()
    # a satellite lost in a bank comes back after the roll-out
    for prn in np.unique(r["prn"][hidden]):
        mine = r["prn"] == prn
        last_hidden = r["t_s"][mine & hidden].max()
        assert (r["t_s"][mine & (r["mask"] == 0)] > last_hidden).any() or last_hidden > 140, prn
    assert (banked / "plots" / "sky.png").stat().st_size > 10000
    s = json.loads((banked / "summary.json").read_text())
    assert s["consistency"]["nis_dof"] == 2 and 1.0 < s["consistency"]["nis_mean"] < 3.0


@pytest.mark.parametrize("sets,key,allowed", [
    (["filter.coupling=tight"], "filter.coupling", "gnss.mode pseudorange"),
    (["filter.coupling=tight", "gnss.mode=pseudorange", "filter.model=none"], "filter.coupling", "loose"),
    (["gnss.mode=pseudorange", "gnss.pseudorange.sky_mask=[{start_s: 10, end_s: 5}]"],
     "gnss.pseudorange.sky_mask.0.end_s", "start_s"),
    (["filter.gnss_correlated=white"], "filter.gnss_correlated", "multipath_sigma_m > 0"),
])
def test_tight_keys_refused_where_they_cannot_act(sets, key, allowed):
    args = [a for s in sets for a in ("--set", s)]
    assert_one_line_error(harness("run", *args, "--quiet", "--no-plots"), "--set ", key, allowed)


# ---------------------------------------------------------------- tight against loose (slow)
def _campaign(tmp_path, name, scenario, *sets):
    out = tmp_path / name
    p = harness("montecarlo", str(scenario), "--runs", "20", "--workers", "1", "--no-plots", "--quiet", "--out", str(out),
                *[a for s in sets for a in ("--set", s)])
    assert p.returncode == 0, p.stderr
    return json.loads((out / "montecarlo.json").read_text())


@pytest.mark.slow
def test_tight_with_a_full_sky_is_as_accurate_and_consistent_over_20_seeds(tmp_path):
    sets = ("duration_s=120", "imu.grade=tactical", "imu.rate_hz=50")
    loose = _campaign(tmp_path, "loose", SKY / "banked-s-turns.yaml", *sets)
    tight = _campaign(tmp_path, "tight", SKY / "banked-s-turns.yaml", *sets, "filter.coupling=tight")
    assert tight["pos_rms_m"]["horiz"]["mean"] <= loose["pos_rms_m"]["horiz"]["mean"], (tight, loose)
    assert tight["nis_dof"] == 2
    assert_consistent(tight)


@pytest.mark.slow
def test_multipath_believed_as_correlated_is_far_less_over_confident_and_what_remains_is_flagged(tmp_path):
    """Multipath of 1 m at zenith (x 1 / sin el), 30 s correlation: believed as white noise the
    filter averages it down and is over-confident (NEES 32 loose, 40 tight over 6 seeds); with a
    Gauss-Markov state per satellite channel (filter.gnss_correlated: states, mapped through the
    receiver's least squares into a loose fix) the time-averaged NEES over 20 seeds, 10.68 loose and
    10.77 tight, is inside the one-epoch band, but epoch by epoch the position is still over-confident
    (in band at 0.525 loose, 0.467 tight; down error 2.15 loose, 2.05 tight in (error/sigma)^2),
    and the campaign says so. A known defect (docs/montecarlo.md); mended, this test fails."""
    mp = "gnss.pseudorange.multipath_sigma_m=1.0"
    short = ("duration_s=120", "imu.rate_hz=50")
    for coupling, column in (("loose", "d"), ("tight", "d")):
        r = _campaign(tmp_path, coupling, SKY / "banked-s-turns.yaml", mp, *short, f"filter.coupling={coupling}")
        assert r["nees_mean"] < r["nees_bounds_95"][1], r["nees_mean"]
        assert_flagged(r, over_confident=True, column=column)
    out = tmp_path / "white"
    p = harness("montecarlo", str(SKY / "banked-s-turns.yaml"), "--runs", "4", "--workers", "1", "--no-plots", "--quiet", "--out",
                str(out), "--set", mp, *[a for x in short for a in ("--set", x)], "--set", "filter.gnss_correlated=white")
    assert p.returncode == 0, p.stderr
    white = json.loads((out / "montecarlo.json").read_text())
    assert white["nees_mean"] > 2 * white["nees_bounds_95"][1], white["nees_mean"]
    assert white["nees_epochs_in_band"] < 0.5, white["nees_epochs_in_band"]


@pytest.mark.slow
@pytest.mark.parametrize("grade", ["tactical", "commercial_mems"])
def test_two_or_three_satellites_keep_the_tight_filter_where_the_loose_one_coasts(tmp_path, grade):
    end = {}
    for c in ("loose", "tight"):
        out = tmp_path / c
        p = harness("run", str(SKY / "partial-blockage.yaml"), "--out", str(out), "--quiet", "--no-plots",
                    "--set", f"imu.grade={grade}", "--set", f"filter.coupling={c}", "--set", "duration_s=362",
                    "--set", "imu.rate_hz=50")
        assert p.returncode == 0, p.stderr
        e = np.genfromtxt(out / "errors.csv", delimiter=",", names=True)
        i = np.argmin(abs(e["t_s"] - 360.0))
        end[c] = float(np.hypot(e["err_n_m"][i], e["err_e_m"][i]))
        r = np.genfromtxt(out / "gnss_raw.csv", delimiter=",", names=True)
        during = (r["t_s"] > 300.5) & (r["t_s"] < 359.5)
        seen = np.bincount(np.unique(r["t_s"][during], return_inverse=True)[1], weights=r["mask"][during] == 0)
        assert seen.min() >= 2 and seen.max() <= 3, seen
    assert end["tight"] <= end["loose"] / 3.0, end


def test_tight_updates_with_a_single_satellite():
    """Under a mask that leaves one satellite (no receiver fix), the tight filter still updates with it."""
    r = _bench([("filter.model", "psi15"), ("imu.grade", "tactical"), ("filter.coupling", "tight"),
                ("gnss.pseudorange.sky_mask", [{"below_deg": 80, "start_s": 20, "end_s": 50}])], seconds=60)
    raw = r.gnss_raw
    during = (raw[:, Raw.T] > 20.5) & (raw[:, Raw.T] < 49.5)
    seen = raw[during & (raw[:, Raw.MASK] == Mask.MEASURED)]
    assert len(np.unique(seen[:, Raw.T])) == 29 and len(seen) == 29            # one satellite each second
    assert np.all(r.gnss[(r.gnss[:, Fix.T] > 20.5) & (r.gnss[:, Fix.T] < 49.5), Fix.VALID] == 0)
    inn = r.innov[(r.innov[:, 0] > 20.5) & (r.innov[:, 0] < 49.5)]
    assert np.nansum(inn[:, 3]) == 29                                          # Innov.USED: every one taken
