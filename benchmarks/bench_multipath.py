"""Multipath states against multipath believed white (issue #32): the default 10-minute flight with
raw GNSS at 1 Hz and 1 m of multipath at zenith (tau 30 s), psi15, loose and tight; wall time of
the whole command (medians of 3 back-to-back pairs) and the filter's CPU time per IMU step
(summary.json's filter_step_cpu_us). The 12 channel states add 12 to the 15 + 2 of the model.

Run: .venv/bin/python benchmarks/bench_multipath.py
"""
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETS = ["--set", "gnss.mode=pseudorange", "--set", "gnss.pseudorange.multipath_sigma_m=1.0", "--quiet", "--no-plots"]


def run(coupling, belief, out):
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "harness", "run", *SETS, "--set", f"filter.coupling={coupling}",
                    "--set", f"filter.gnss_correlated={belief}", "--out", str(out)], check=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    s = json.loads((Path(out) / "summary.json").read_text())
    return wall, s["filter_step_cpu_us"]


def main():
    with tempfile.TemporaryDirectory() as d:
        for coupling in ("loose", "tight"):
            run(coupling, "states", Path(d) / "warm")          # numba's cache, once
            rows = {b: [run(coupling, b, Path(d) / f"{b}{i}") for i in range(3)] for b in ("white", "states")}
            w = {b: statistics.median(r[0] for r in rows[b]) for b in rows}
            c = {b: statistics.median(r[1] for r in rows[b]) for b in rows}
            print(f"{coupling}: whole command white {w['white']:.2f} s, states {w['states']:.2f} s "
                  f"({w['states'] / w['white']:.2f}x); filter per IMU step {c['white']:.1f} -> {c['states']:.1f} us")


if __name__ == "__main__":
    main()
