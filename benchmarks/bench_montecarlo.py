"""Campaign speed: 100 runs of the default 10-minute scenario (psi15, 100 Hz) on a local Dask
cluster of 2 workers (target < 30 s), and how 20 runs scale from 1 to 2 workers.
Run: .venv/bin/python benchmarks/bench_montecarlo.py
"""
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


def main():
    w100, res = campaign(100, 2)
    print(f"100 runs, 2 workers: {w100:.1f} s ({100 / w100:.2f} runs/s; target < 30 s), "
          f"NEES {res['nees_mean']:.2f} in [{res['nees_bounds_95'][0]:.2f}, {res['nees_bounds_95'][1]:.2f}]")
    w1, _ = campaign(20, 1)
    w2, _ = campaign(20, 2)
    print(f"20 runs: 1 worker {w1:.1f} s, 2 workers {w2:.1f} s (speed-up {w1 / w2:.2f}x)")


if __name__ == "__main__":
    main()
