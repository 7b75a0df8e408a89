"""Cost of MAVLink on an unpaced run: the default scenario with and without ``--tlog``
(every message encoded and written, no network, ``--realtime 0``). Target: at most 25 % slower.
Best of three runs each, in one process. Run: .venv/bin/python benchmarks/bench_mavlink.py
"""
import tempfile
import time
from pathlib import Path

from harness import api, config


def best(sc, p, tlog, n=3):
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        r = api.run_scenario(sc, p, tlog=tlog, realtime=0.0, keep_series=False)
        out.append(time.perf_counter() - t0)
    return min(out), r


def main():
    sc, p = config.load(None)
    api.run_scenario(sc, p, keep_series=False)                       # compile
    plain, _ = best(sc, p, None)
    with tempfile.TemporaryDirectory() as d:
        tl = Path(d) / "run.tlog"
        streamed, r = best(sc, p, tl)
        size = tl.stat().st_size
    n = r.summary["mavlink"]["messages_sent"]
    print(f"default scenario, {sc.duration_s:.0f} s: plain {plain:.2f} s, with tlog {streamed:.2f} s "
          f"(+{100 * (streamed / plain - 1):.0f} %; target <= 25 %), {n} messages, "
          f"{1e6 * (streamed - plain) / n:.1f} us per message, tlog {size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
