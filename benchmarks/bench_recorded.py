"""Recorded data: ``harness run`` on KF-GINS's file formats (600 s of 200 Hz IMU increments,
1 Hz GNSS, a .nav reference; psi21 with position updates, KF-GINS's own setting) against
KF-GINS itself on the same files, in alternating triples of separate processes: the harness
reading its files ahead in a child process (the default on two CPUs, feeds/readahead.py), the
harness reading them in process (HARNESS_READ_AHEAD=0), KF-GINS.

The files are written from a simulated flight (tactical IMU): KF-GINS's own dataset is not in
its public snapshot here. KF-GINS is not built by this script; give its binary:

    .venv/bin/python benchmarks/bench_recorded.py [KF-GINS binary] [repeats]

Target (issue: autopilot logs in): the harness at most 0.7x KF-GINS's wall time.
"""
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HARNESS = [sys.executable, "-m", "harness"]
KF_CONFIG = """imupath: "{d}/imu.txt"
gnsspath: "{d}/gnss.txt"
outputpath: "{d}/kfout"
imudatalen: 7
imudatarate: 200
starttime: {t0}
endtime: -1
initpos: [{lat}, {lon}, {h}]
initvel: [{vn}, {ve}, {vd}]
initatt: [{r}, {p}, {y}]
initgyrbias: [0, 0, 0]
initaccbias: [0, 0, 0]
initgyrscale: [0, 0, 0]
initaccscale: [0, 0, 0]
initposstd: [2.0, 2.0, 3.0]
initvelstd: [0.1, 0.1, 0.1]
initattstd: [0.05, 0.05, 0.2]
imunoise:
  arw: [0.35, 0.35, 0.35]
  vrw: [0.5, 0.5, 0.5]
  gbstd: [25.0, 25.0, 25.0]
  abstd: [6000.0, 6000.0, 6000.0]
  gsstd: [500.0, 500.0, 500.0]
  asstd: [500.0, 500.0, 500.0]
  corrtime: 1.0
antlever: [0.0, 0.0, 0.0]
"""


def files(d):
    """The flight and its KF-GINS files in ``d``; the scenario reading them."""
    sim = d / "sim"
    subprocess.run(HARNESS + ["run", "--duration", "600", "--set", "imu.rate_hz=200", "--set", "imu.grade=tactical",
                              "--set", "gnss.outages=[]", "--out", str(sim), "--no-plots", "--quiet"], check=True,
                   cwd=ROOT)
    sys.path.insert(0, str(ROOT / "tests"))
    from test_data import KF_GINS_SOW, _kf_gins_files           # the suite's writer of KF-GINS's formats
    scenario = _kf_gins_files(sim, d, "name: kf-bench\nduration_s: 600\ntruth: {source: recorded, file: truth.nav}\n"
                              "imu: {file: imu.txt, format: kf_gins, grade: tactical}\n"
                              "gnss: {file: gnss.txt, outages: []}\n"
                              "filter: {model: psi21, init: truth, measurements: pos}\n")
    tr = np.loadtxt(sim / "truth.csv", delimiter=",", skiprows=1)
    dt = tr[1, 0] - tr[0, 0]
    (d / "kfout").mkdir()
    t0 = tr[0]
    (d / "kfgins.yaml").write_text(KF_CONFIG.format(d=d, t0=KF_GINS_SOW + dt, lat=t0[1], lon=t0[2], h=t0[3], vn=t0[4],
                                                    ve=t0[5], vd=t0[6], r=t0[7], p=t0[8], y=t0[9]))
    return scenario, d / "kfgins.yaml"


def timed(cmd, cwd=None, env=None):
    t = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=cwd, stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - t


def main():
    kf = Path(sys.argv[1]) if len(sys.argv) > 1 else None
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        scenario, config = files(d)
        run = HARNESS + ["run", str(scenario), "--out", str(d / "run"), "--quiet", "--no-plots"]
        timed(run)                                          # numba's caches in place
        rows = []
        in_process = {**os.environ, "HARNESS_READ_AHEAD": "0"}
        for i in range(n):
            h = timed(run)
            s = json.loads((d / "run" / "summary.json").read_text())
            p = timed(run, env=in_process)
            k = timed([str(kf), str(config)], cwd=kf.parent.parent) if kf else None
            rows.append((h, p, k))
            print(f"{i + 1}: harness {h:.2f} s (wall_s {s['wall_s']:.2f}, loop_s {s['loop_s']:.2f}), reading in "
                  f"process {p:.2f} s" + (f", KF-GINS {k:.2f} s, ratios {h / k:.2f} and {p / k:.2f}" if k else ""))
        if kf:
            print(f"median ratio {np.median([r[0] / r[2] for r in rows]):.2f}, reading in process "
                  f"{np.median([r[1] / r[2] for r in rows]):.2f} (target: at most 0.7)")

if __name__ == "__main__":
    main()
