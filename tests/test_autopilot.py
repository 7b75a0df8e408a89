"""The internal autopilot as a pilot would fly a C172: holds without a porpoise, climbs entered
at a gentle load factor, and a warning when an aircraft's gains do neither."""
import json

import numpy as np
import pytest

from conftest import ROOT, harness as cli

HOLD = ("duration_s: 200\nimu: {grade: ideal}\ngnss: {enabled: false}\nfilter: {model: none}\n"
        "truth:\n  manoeuvres: [{type: hold, duration_s: 30}, {type: climb, alt_m: 1100, rate_mps: 3}, "
        "{type: hold, duration_s: 600}]\n")


def _fly(tmp_path, name, climb_kp=None):
    if climb_kp is not None:                  # the c172x's own harness.yaml with one gain changed
        d = tmp_path / "aircraft" / "c172x"
        d.mkdir(parents=True)
        text = (ROOT / "aircraft" / "c172x" / "harness.yaml").read_text()
        d.joinpath("harness.yaml").write_text(text.replace("  climb_kp: 0.08", f"  climb_kp: {climb_kp}"))
    f = tmp_path / "s.yaml"
    f.write_text(HOLD)
    out = tmp_path / name
    p = cli("run", str(f), "--out", str(out), "--quiet", "--no-plots")
    assert p.returncode == 0, p.stderr
    imu = np.genfromtxt(out / "imu.csv", delimiter=",", names=True)
    truth = np.genfromtxt(out / "truth.csv", delimiter=",", names=True)
    return json.loads((out / "summary.json").read_text()), imu, truth


def test_holds_do_not_porpoise_and_a_climb_is_entered_gently(tmp_path):
    s, imu, truth = _fly(tmp_path, "as_shipped")
    nz = -imu["fz_mps2"] / 9.80665
    assert 0.75 < nz.min() and nz.max() < 1.35                 # was 1.75 g at the climb entry (a step in pitch)
    t, h = truth["t_s"], truth["alt_m"]
    late = t > 100.0                                           # the hold after the climb, settled
    assert np.ptp(h[late]) < 0.5                               # was +/-0.7 m at a 10 s period
    assert h[late].mean() > 1090.0 and not s["warnings"]


@pytest.mark.slow
def test_gains_that_porpoise_or_jerk_are_warned(tmp_path):
    s, _, _ = _fly(tmp_path / "a", "soft", climb_kp=0.03)
    assert any("porpoise" in w for w in s["warnings"]), s["warnings"]
    s, imu, _ = _fly(tmp_path / "b", "stiff", climb_kp=0.3)
    assert any("load factor" in w for w in s["warnings"]), s["warnings"]
