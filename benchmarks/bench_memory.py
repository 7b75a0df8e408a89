"""Peak memory (RSS) of ``harness run`` against the flight's length: the default flight (psi15,
every output file, no plots) for 10 and for 60 minutes, each in its own process (its peak from
wait4). Memory should not grow with the flight: target 60 min <= 1.3x 10 min.
Run: .venv/bin/python benchmarks/bench_memory.py
"""
import os
import subprocess
import sys
import tempfile
import time


def peak(duration, out, *extra):
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "harness", "run", "--duration", str(duration), "--quiet", "--out", out,
                          *extra])
    _, status, ru = os.wait4(p.pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    return ru.ru_maxrss / 1024.0, time.perf_counter() - t0       # MiB (Linux: ru_maxrss in kB)


def main():
    with tempfile.TemporaryDirectory() as d:
        peak(5, f"{d}/warm")                                      # numba's cache, outside the figures
        for extra, label in (((), "psi15"), (("--set", "filter.model=none", "--set", "gnss.enabled=false"),
                                             "free INS")):
            m10, w10 = peak(600, f"{d}/a", "--no-plots", *extra)
            m60, w60 = peak(3600, f"{d}/b", "--no-plots", *extra)
            print(f"{label:9s} 10 min: {m10:6.1f} MiB, {w10:5.1f} s   60 min: {m60:6.1f} MiB, {w60:5.1f} s   "
                  f"ratio {m60 / m10:.2f} (target <= 1.3), time {w60 / w10:.2f}x")
        p10, p60 = peak(600, f"{d}/p")[0], peak(3600, f"{d}/q")[0]
        print(f"plots on  10 min: {p10:6.1f} MiB   60 min: {p60:6.1f} MiB   ratio {p60 / p10:.2f}")


if __name__ == "__main__":
    main()
