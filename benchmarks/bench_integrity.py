"""Integrity's cost: ``scenarios/sky/ramp-fault.yaml`` flown tightly coupled with
``filter.integrity: solution_separation`` (a sub-filter per satellite, tested at every GNSS
epoch) against the same run with ``none`` (the receiver's RAIM alone), and with
``innovation``, in alternating triples of separate processes (the machine's speed drifts
within minutes). ZUPTs are off in all three (solution separation refuses them).

Target (issue: integrity): a tight run with solution separation at most 3x one without.

Run: .venv/bin/python benchmarks/bench_integrity.py [rounds]
"""
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODES = ("none", "innovation", "solution_separation")


def run(mode, out):
    subprocess.run([sys.executable, "-m", "harness", "run", str(ROOT / "scenarios/sky/ramp-fault.yaml"), "--out",
                    str(out), "--quiet", "--no-plots", "--set", "filter.zupt=false", "--set",
                    f"filter.integrity={mode}"], check=True, stderr=subprocess.DEVNULL)
    s = json.loads((out / "summary.json").read_text())
    return s["wall_s"], s["loop_s"]


def main():
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        run("solution_separation", d / "warm")          # numba's caches in place
        got = {m: [] for m in MODES}
        for i in range(rounds):
            for m in MODES:
                got[m].append(run(m, d / f"{m}{i}"))
            print(f"round {i + 1}: " + ", ".join(f"{m} {got[m][-1][0]:.2f} s (loop {got[m][-1][1]:.2f} s)"
                                                  for m in MODES))
        for m in MODES[1:]:
            ratio = [a[0] / b[0] for a, b in zip(got[m], got["none"])]
            print(f"{m} / none, wall: median {statistics.median(ratio):.2f}x ({min(ratio):.2f}-{max(ratio):.2f})")


if __name__ == "__main__":
    main()
