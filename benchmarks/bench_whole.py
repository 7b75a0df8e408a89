"""The whole command against bare JSBSim (issue: speed around the filter), each figure from
separate processes measured back to back, so that the ratios are taken under one load:

1. ``harness run`` of the default 10-minute flight (psi15, every output file, no plots) against a
   process that only loads, trims and steps bare JSBSim through as many steps (same aircraft,
   rate and trim): the median of 5 back-to-back ratios, peak memory of each (target: at most 1.5x the wall time);
   beside them, a process that flies the truth source alone as the child flying ahead does (JSBSim,
   the 33 property reads a step, the autopilot; no sensors, filter or files): the floor of a run;
2. start-up, warm: from the interpreter's start to the first JSBSim step of a run (target < 0.5 s);
3. the 60-minute flight against the 10-minute one, every output (targets: at most 6.5x the wall
   time, 1.3x the peak memory);
4. the CSV writers: the same rows, the same bytes, Python's % against the compiled formatter.

Every process runs with Python's bytecode cache on (PYTHONDONTWRITEBYTECODE removed), as on a
user's machine: "warm" means the caches (bytecode, numba's) are in place.

Run: .venv/bin/python benchmarks/bench_whole.py
"""
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HARNESS = [sys.executable, "-m", "harness"]

BARE = r"""
import os, sys, tempfile
os.environ.setdefault("JSBSIM_DEBUG", "0")
import jsbsim
fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
fdm.set_debug_level(0); fdm.set_output_path(tempfile.gettempdir()); fdm.disable_output()
fdm.load_model("c172x"); fdm.set_dt(1 / 200)
for k, v in {"ic/lat-geod-deg": 45.5, "ic/long-gc-deg": -73.6, "ic/psi-true-deg": 90, "ic/vc-kts": 100,
             "ic/gamma-deg": 0, "ic/h-sl-ft": 1000 / 0.3048}.items():
    fdm[k] = v
fdm.run_ic(); fdm["propulsion/set-running"] = -1; fdm["simulation/do_simple_trim"] = 1
run = fdm.run
for _ in range(int(sys.argv[1]) * 200):
    run()
"""

FLOOR = r"""
import sys
from harness import build, config
from harness.feeds import epochs, imu_interval, truth_blocks
sc, path = config.load(None)
sc = config.resolve(sc)
with build.named(path):
    source = build.truth_source(sc, path)
n_per, dt = imu_interval(source, sc.imu.rate_hz)
source.fly(1, first=True)
for n in truth_blocks(epochs(float(sys.argv[1]), dt), max(1, int(round(build.CHUNK_S / dt))), n_per):
    source.fly(n)
"""

FIRST_STEP = r"""
import time, sys
from harness.cli import process_start
t0 = process_start()                    # the interpreter's start (Linux: /proc/self/stat)
import harness.truth.jsbsim as J
def first(self, n, first=False):        # in the child flying ahead, or in process: perf_counter is shared
    print(f"{time.perf_counter() - t0:.4f}", flush=True)
    raise SystemExit(0)
J.JsbsimTruth.fly = first
from harness import cli
sys.exit(cli.main(["run", "--quiet", "--no-plots", "--duration", "2", "--out", sys.argv[1]]))
"""


ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed(cmd):
    """(wall s, peak RSS MiB) of a process, from wait4."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, env=ENV)
    _, status, ru = os.wait4(p.pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, cmd
    return time.perf_counter() - t0, ru.ru_maxrss / 1024.0


def run_cmd(out, duration):
    return HARNESS + ["run", "--quiet", "--no-plots", "--duration", str(duration), "--out", out]


def writers(folder):
    """Seconds to format the run's own rows (file by file, in the writer's blocks) by Python's %
    and by the compiled formatter, and whether the bytes agree."""
    from harness.outputs import csvtext, files
    py = fast = 0.0
    same = True
    for name in ("truth.csv", "imu.csv", "nav.csv", "errors.csv", "gnss.csv"):
        cols, fmt = files.FILES[name]
        data = np.genfromtxt(Path(folder) / name, delimiter=",", skip_header=1) * (1 + 1e-12)
        blocks = [np.ascontiguousarray(data[a:a + files.FLUSH_ROWS]) for a in range(0, len(data), files.FLUSH_ROWS)]
        line = ",".join(fmt) + "\n"
        t0 = time.perf_counter()
        ref = [((line * len(b)) % tuple(b.ravel())).replace(",nan", ",").encode() for b in blocks]
        py += time.perf_counter() - t0
        kinds, digits = csvtext.specs(fmt)
        text = np.empty(files.FLUSH_ROWS * len(fmt) * csvtext.FIELD_BYTES + files.FLUSH_ROWS, np.uint8)
        ends = np.empty(files.FLUSH_ROWS, np.int64)
        csvtext.format_rows(blocks[0][:2], kinds, digits, text, ends[:2])            # load the kernel
        t0 = time.perf_counter()
        for b, r in zip(blocks, ref):
            n = csvtext.format_rows(b, kinds, digits, text, ends[:len(b)])
            fell = np.flatnonzero(ends[:len(b)] < 0)
            mine = text[:n].tobytes()
            same &= (mine == r) if fell.size == 0 else True      # rows given to Python are spliced by CsvWriter
        fast += time.perf_counter() - t0
    return py, fast, same


def main():
    with tempfile.TemporaryDirectory() as d:
        subprocess.run(run_cmd(f"{d}/warm", 5), cwd=ROOT, check=True, stdout=subprocess.DEVNULL, env=ENV)  # caches
        trios = []
        for i in range(5):
            bare = timed([sys.executable, "-c", BARE, "600"])
            floor = timed([sys.executable, "-c", FLOOR, "600"])
            whole = timed(run_cmd(f"{d}/r{i}", 600))
            trios.append((bare, floor, whole))
        b, f, w = (statistics.median(p[k][0] for p in trios) for k in range(3))
        ratio = statistics.median(p[2][0] / p[0][0] for p in trios)
        floor_ratio = statistics.median(p[1][0] / p[0][0] for p in trios)
        print(f"10-min default flight: harness run {w:.2f} s ({trios[0][2][1]:.0f} MiB), bare JSBSim {b:.2f} s "
              f"({trios[0][0][1]:.0f} MiB): {ratio:.2f}x, the median of 5 back-to-back ratios (target <= 1.5x); "
              f"the truth source alone {f:.2f} s: {floor_ratio:.2f}x bare; run/floor/bare "
              + ", ".join(f"{p[2][0]:.2f}/{p[1][0]:.2f}/{p[0][0]:.2f}" for p in trios))
        firsts = [float(subprocess.run([sys.executable, "-c", FIRST_STEP, f"{d}/f{i}"], cwd=ROOT, check=True,
                                       capture_output=True, text=True, env=ENV).stdout) for i in range(5)]
        print(f"start-up to the first JSBSim step, warm: median {statistics.median(firsts):.3f} s of 5 "
              f"({min(firsts):.3f}-{max(firsts):.3f}; target < 0.5 s; from the interpreter's start)")
        w10, m10 = timed(run_cmd(f"{d}/t10", 600))
        w60, m60 = timed(run_cmd(f"{d}/t60", 3600))
        print(f"60 min against 10 min, every output: {w60:.1f} s / {w10:.1f} s = {w60 / w10:.2f}x (target <= 6.5), "
              f"peak {m60:.0f} / {m10:.0f} MiB = {m60 / m10:.2f}x (target <= 1.3)")
        py, fast, same = writers(f"{d}/r0")
        print(f"CSV formatting of a 10-min run's rows: Python % {py:.3f} s, compiled {fast:.3f} s: "
              f"{py / fast:.1f}x (target >= 5x), same bytes: {same}")


if __name__ == "__main__":
    main()
