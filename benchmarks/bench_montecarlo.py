"""Campaign speed: the whole `harness montecarlo` command for 100 runs of the default 10-minute
scenario (psi15, 100 Hz) on 2 local workers (target < 30 s: imports, workers' start, the flight,
the runs, the figures and the workers' stop), the campaign alone with the workers already up, and
how 20 runs scale from 1 to 2 workers. Run: .venv/bin/python benchmarks/bench_montecarlo.py
"""
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import config, montecarlo


def campaign(runs, workers):
    sc, path = config.load(None)
    client, cluster = montecarlo.start_client(workers, None)
    try:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            res, _, _ = montecarlo.campaign(sc, path, runs, Path(d) / "mc", client, quiet=True)
            return time.perf_counter() - t0, res
    finally:
        client.close()
        cluster.close()


def command(runs, workers):
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "harness", "montecarlo", "--runs", str(runs), "--workers", str(workers),
                        "--quiet", "--out", f"{d}/mc"], check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - t0


def main():
    whole = command(100, 2)
    print(f"harness montecarlo --runs 100 --workers 2: {whole:.1f} s, the whole command (target < 30 s)")
    w100, res = campaign(100, 2)
    print(f"100 runs, 2 workers, the campaign alone: {w100:.1f} s ({100 / w100:.2f} runs/s), "
          f"NEES {res['nees_mean']:.2f} in [{res['nees_bounds_95'][0]:.2f}, {res['nees_bounds_95'][1]:.2f}]")
    w1, _ = campaign(20, 1)
    w2, _ = campaign(20, 2)
    print(f"20 runs: 1 worker {w1:.1f} s, 2 workers {w2:.1f} s (speed-up {w1 / w2:.2f}x)")


if __name__ == "__main__":
    main()
