"""Navigation in the loop: ``harness run route`` flown on the estimate (lockstep: JSBSim cannot fly
ahead of the navigator) against the same run flown on the truth, in alternating pairs of separate
processes (the machine's speed drifts within minutes), and the lockstep's own time per autopilot
period (the run's loop less the same run's loop in process on the truth).

Target (issue: navigation in the loop): at most 2x the run flown on the truth.

Run: .venv/bin/python benchmarks/bench_loop.py [pairs]
"""
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HARNESS = [sys.executable, "-m", "harness"]


def run(mode, out, env=None):
    subprocess.run(HARNESS + ["run", "route", "--out", str(out), "--quiet", "--no-plots", "--set",
                              f"autopilot.flies_on={mode}"], check=True, env=env)
    s = json.loads((out / "summary.json").read_text())
    return s["wall_s"], s["loop_s"]


def main():
    pairs = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        run("estimate", d / "warm", env)               # numba's caches in place
        rows = []
        for i in range(pairs):
            truth = run("truth", d / f"t{i}", env)
            in_process = run("truth", d / f"p{i}", {**env, "HARNESS_TRUTH_AHEAD": "0"})
            est = run("estimate", d / f"e{i}", env)
            rows.append((truth, in_process, est))
            print(f"pair {i + 1}: on the truth {truth[0]:.2f} s (in process {in_process[0]:.2f} s), on the estimate "
                  f"{est[0]:.2f} s: {est[0] / truth[0]:.2f}x; lockstep's own {1e6 * (est[1] - in_process[1]) / 28000:.0f} "
                  "us per autopilot period")
        ratios = sorted(e[0] / t[0] for t, _, e in rows)
        print(f"flown on the estimate: {ratios[len(ratios) // 2]:.2f}x the run flown on the truth "
              f"(median of {pairs}; {ratios[0]:.2f}-{ratios[-1]:.2f}x); target 2x")


if __name__ == "__main__":
    main()
