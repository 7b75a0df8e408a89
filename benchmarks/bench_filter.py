"""Processing load per filter model (the paper's simplified-vs-full comparison).

Runs the default scenario with each filter model (and psi15 propagating at 50 Hz) and prints
filter_step_us (mean CPU time of the INS step plus the filter's share, per IMU step), the run's
speed and its accuracy. Run: .venv/bin/python benchmarks/bench_filter.py
"""
from harness import config, stepper

CASES = [("none", []), ("simplified9", []), ("psi9", []), ("psi15", []),
         ("psi15 at 50 Hz", [("filter.propagation_hz", 50)]), ("psi21", [])]


def main():
    stepper.run(*config.load(None, duration_s=5))          # compile outside the timing
    print(f"{'model':16s} {'step us':>8s} {'speed x':>8s} {'horiz RMS m':>12s} {'outage m':>9s} {'NEES':>8s}")
    for name, ov in CASES:
        model = name.split()[0]
        sc, p = config.load(None, [("filter.model", model), *ov])
        r = stepper.run(sc, p)
        s = r.extra
        import numpy as np
        h = float(np.sqrt(np.mean(r.err[:, 0] ** 2 + r.err[:, 1] ** 2)))
        o = sc.gnss.outages[0]
        m = (r.t >= o.start_s) & (r.t <= o.end_s)
        drift = float(np.hypot(r.err[m, 0], r.err[m, 1]).max())
        nees = s.get("consistency", {}).get("nees_mean", float("nan"))
        print(f"{name:16s} {s.get('filter_step_us', float('nan')):8.2f} {sc.duration_s / r.wall_s:8.0f} "
              f"{h:12.2f} {drift:9.2f} {nees:8.1f}")


if __name__ == "__main__":
    main()
