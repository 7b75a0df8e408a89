"""The ``harness`` command: parses, validates, runs (api.py), prints.

Exit codes (README "Exit codes"): 0 success; 2 what the scenario asks cannot be done (bad input,
one line on stderr naming the file or --set, the key and what is allowed; a plan that flies
into the ground included); 1 a failure of the run itself; 3 a run that warned, with --strict;
130 interrupted, 143 terminated.
"""
from __future__ import annotations

import argparse
import atexit
import os
import signal
import sys
import threading
import time
from pathlib import Path

from harness import __version__
from harness.errors import RunError, Terminated, UserError


def _num(v, fmt):
    """A figure for the summary lines: '-' where there is none (null in summary.json)."""
    return "-" if v is None else format(v, fmt)


def _print_summary(s, out_dir):
    e = s["errors"]
    p, a = e["pos_rms_m"], e["att_rms_deg"]
    lines = [
        f"scenario {s['scenario']}  seed {s['seed']}  {s['duration_s']:.0f} s  IMU {s['imu_rate_hz']:g} Hz  "
        f"filter {s['filter_model']}  ({s['wall_s']:.2f} s wall, {s['speed_x_realtime']:.0f}x real time)",
        f"  position RMS  horiz {_num(p['horiz'], '.3f')} m   3D {_num(p['3d'], '.3f')} m   "
        f"max 3D {_num(e['pos_max_m']['3d'], '.3f')} m   final 3D {_num(e['pos_final_m']['3d'], '.3f')} m",
        f"  velocity RMS  3D {_num(e['vel_rms_mps']['3d'], '.4f')} m/s",
        f"  attitude RMS  roll {_num(a['roll'], '.4f')}  pitch {_num(a['pitch'], '.4f')}  yaw {_num(a['yaw'], '.4f')} deg",
    ]
    for o in s.get("outages", []):
        cut = f" (partial: to {o['covered_s'][1]:g} s)" if o.get("partial") else ""
        lines.append(f"  outage {o['start_s']:g}-{o['end_s']:g} s{cut}: max horiz drift "
                     f"{_num(o['horiz_drift_max_m'], '.2f')} m")
    if "consistency" in s:
        c = s["consistency"]
        lines.append(f"  consistency   NEES {_num(c['nees_mean'], '.2f')} (dof {c['nees_dof']})   "
                     f"NIS {_num(c['nis_mean'], '.2f')} (dof {c['nis_dof']})")
    if s.get("smoothed"):
        b = s["smoothed"]
        lines.append(f"  smoothed      position RMS horiz {_num(b['pos_rms_m']['horiz'], '.3f')} m   3D "
                     f"{_num(b['pos_rms_m']['3d'], '.3f')} m   NEES {_num(b['consistency']['nees_mean'], '.2f')}" +
                     "".join(f"   outage {o['start_s']:g}-{o['end_s']:g} s drift {_num(o['horiz_drift_max_m'], '.2f')} m"
                             for o in b["outages"]))
    lines.append(f"  outputs in {out_dir}/")
    print("\n".join(lines))


def cmd_run(a):
    from harness import api, config
    from harness.urls import check_url
    ov = config.parse_overrides(a.set)
    sc, path = config.load(a.scenario, ov, duration_s=a.duration, seed=a.seed)
    out = Path(a.out) if a.out else Path("runs") / sc.name
    if a.mavlink:
        check_url(a.mavlink)
    res = api.run_scenario(sc, path, out=out, plots=not a.no_plots, quiet=a.quiet, mavlink=a.mavlink, tlog=a.tlog,
                           realtime=a.realtime, keep_series=False, wall0=a.start, out_option="--out")
    for w in res.summary["warnings"]:
        print(f"harness: warning: {w}", file=sys.stderr)
    if not a.quiet:
        _print_summary(res.summary, out)
        if not a.no_plots:
            print(f"  plots in {out / 'plots'}/")
    if a.strict and res.summary["warnings"]:
        n = len(res.summary["warnings"])
        print(f"harness: --strict: {n} warning{'s' * (n != 1)} (above; summary.json warnings); outputs in {out}/",
              file=sys.stderr)
        return 3
    return 0


def cmd_validate(a):
    from harness import api, config
    for p in a.scenarios:
        api.check(*config.load(p))
        print(f"{p}: ok")
    return 0


def cmd_scenarios(a):
    from harness.shipped import table
    print(table())
    return 0


def cmd_grades(a):
    from harness.sensors.grades import table
    print(table())
    return 0


def cmd_allan(a):
    from harness import allan
    return allan.main(a)


def cmd_replay(a):
    from harness.outputs import mavlink
    n, late = mavlink.replay(a.tlog, a.mavlink, a.realtime if a.realtime is not None else 1.0)
    print(f"replayed {n} messages from {a.tlog} to {a.mavlink} (latest send {late * 1000:.1f} ms late)")
    return 0


def cmd_report(a):
    from harness import report
    return report.main(a)


def cmd_compare(a):
    from harness import compare
    return compare.main(a)


def cmd_montecarlo(a):
    from harness import montecarlo
    return montecarlo.main(a)


def cmd_convert(a):
    from harness import convert
    return convert.main(a)


def cmd_check(a):
    from harness import check
    return check.main(a)


def build_parser():
    p = argparse.ArgumentParser(prog="harness", description="Flight co-simulation harness for inertial navigation.")
    p.add_argument("--version", action="version", version=f"harness {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="run one scenario", description="Run one scenario and write its output folder.")
    r.add_argument("scenario", nargs="?", default=None,
                   help="scenario YAML, or a shipped scenario's name (harness scenarios; default: the bundled default)")
    r.add_argument("--out", help="output folder (default runs/<scenario name>)")
    r.add_argument("--seed", type=int, help="override the scenario's seed")
    r.add_argument("--duration", type=float, help="override duration_s (seconds)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key by dotted path (YAML value)")
    r.add_argument("--mavlink", metavar="URL", help="stream MAVLink to this pymavlink URL")
    r.add_argument("--realtime", type=float, metavar="X",
                   help="pace at X times real time (default: unpaced, or 1 when streaming MAVLink; 0: unpaced)")
    r.add_argument("--tlog", metavar="FILE", help="record the MAVLink stream to a tlog")
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    r.add_argument("--strict", action="store_true",
                   help="exit 3 when the run warns (implausible input, an inconsistent filter, ...): for CI")
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("validate", help="check scenario files without running them")
    v.add_argument("scenarios", nargs="+")
    v.set_defaults(func=cmd_validate)

    c = sub.add_parser("check", help="CI replay: run every scenario and compare with golden summaries")
    c.add_argument("folder", nargs="?", default="scenarios")
    c.add_argument("--golden", default=None, help="golden folder (default: the nearest tests/golden beside FOLDER or "
                                                   "beside a folder above it)")
    c.add_argument("--update", action="store_true", help="rewrite the golden files (with --reason)")
    c.add_argument("--reason", default=None, help="with --update: why the figures moved (the golden folder's CHANGELOG.md)")
    c.add_argument("--duration", type=float, help="shorten every scenario to this many seconds")
    c.add_argument("--jobs", type=int, default=1, help="parallel processes")
    c.set_defaults(func=cmd_check)

    cv = sub.add_parser("convert", help="an autopilot log's contents as the harness's CSVs",
                        description="Write what a PX4 ULog, ArduPilot DataFlash log, MAVLink tlog or UMN .mat "
                                    "holds (IMU, GNSS, baro, mag, air data, the autopilot's estimate) as the "
                                    "harness's documented CSVs, on the log's own clock.")
    cv.add_argument("log", help="the log (.ulg, .bin, .tlog, .mat)")
    cv.add_argument("--out", required=True, help="the folder to write")
    cv.add_argument("--format", choices=("ulog", "dataflash", "tlog", "umn_mat"),
                    help="the log's format (default: by its suffix)")
    cv.set_defaults(func=cmd_convert)

    rp = sub.add_parser("replay", help="stream a recorded tlog to a ground station")
    rp.add_argument("tlog")
    rp.add_argument("--mavlink", required=True, metavar="URL", help="pymavlink connection string")
    rp.add_argument("--realtime", type=float, metavar="X", help="pace at X times real time (default 1; 0: unpaced)")
    rp.set_defaults(func=cmd_replay)

    rep = sub.add_parser("report", help="results table and figures from run folders (Markdown and HTML)",
                         description="Build a report (report.md, report.html with the images embedded, figures/) "
                                     "from run folders written by harness run; nothing is re-run.")
    rep.add_argument("runs", nargs="+", metavar="RUN_DIR")
    rep.add_argument("--out", help="report folder (default ./report)")
    rep.set_defaults(func=cmd_report)

    cmp = sub.add_parser("compare", help="several run folders on shared axes, and their figures side by side",
                         description="Overlay the errors of several run folders (forward and smoothed, 3-sigma "
                                     "bands) on shared axes and tabulate their figures (compare.md, compare.png); "
                                     "nothing is re-run.")
    cmp.add_argument("runs", nargs="+", metavar="RUN_DIR")
    cmp.add_argument("--out", help="folder for compare.md and compare.png (default ./compare)")
    cmp.set_defaults(func=cmd_compare)

    mc = sub.add_parser("montecarlo", help="a seeded campaign on dask.distributed (local or a cluster)",
                        description="N seeded runs of a scenario (seeds seed..seed+N-1) sharing one truth flight; "
                                    "writes montecarlo.json, runs.csv and envelope/consistency/drift plots; resumes "
                                    "an interrupted campaign in the same folder.")
    mc.add_argument("scenario", nargs="?", default=None,
                    help="scenario YAML or a shipped scenario's name (default: the bundled default)")
    mc.add_argument("--runs", type=int, required=True, metavar="N")
    mc.add_argument("--duration", type=float, help="override duration_s (seconds) for every run")
    mc.add_argument("--out", help="campaign folder (default runs/<scenario name>-montecarlo)")
    mc.add_argument("--workers", type=int, metavar="K", help="local worker processes (default: the core count)")
    mc.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    mc.add_argument("--sweep", action="append", metavar="KEY=V1,V2", help="cross configurations (one folder each)")
    mc.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key (YAML value)")
    mc.add_argument("--quiet", action="store_true", help="no progress bar")
    mc.add_argument("--no-plots", action="store_true", help="no envelope, consistency or drift figures (and no "
                    "matplotlib): montecarlo.json and runs.csv alone")
    mc.set_defaults(func=cmd_montecarlo)

    sc = sub.add_parser("scenarios", help="the shipped scenarios, one line each; run one by its name",
                        description="List the scenarios that ship with the harness (harness run NAME runs one, "
                                    "e.g. harness run circuit).")
    sc.set_defaults(func=cmd_scenarios)

    g = sub.add_parser("grades", help="the IMU grade presets, every term with its unit and source")
    g.set_defaults(func=cmd_grades)

    al = sub.add_parser("allan", help="Allan deviation of imu.csv columns, with fitted noise terms",
                        description="Overlapping Allan deviation of an imu.csv column, a log-log plot, and the "
                                    "fitted random walk, bias instability, Gauss-Markov and rate random walk "
                                    "terms in datasheet units.")
    al.add_argument("file", help="an imu.csv (t_s, wx_radps, ..., fz_mps2)")
    al.add_argument("--column", help="one column (default: all six)")
    al.add_argument("--plot", help="plot file (default: <file>_allan.png beside the file)")
    al.add_argument("--json", help="also write the fitted terms (SI) to this JSON file")
    al.set_defaults(func=cmd_allan)
    return p


def _terminate(signum, frame):
    raise Terminated()


def process_start():
    """The perf_counter reading of this process's start (Linux: /proc/self/stat's start time on
    the boot clock, 10 ms resolution), so that a run's wall_s counts the interpreter's start and
    the imports; now, where that cannot be read."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])     # field 22, starttime
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf("SC_CLK_TCK")
        if 0.0 <= age < 60.0:
            return time.perf_counter() - age
    except (OSError, ValueError, IndexError, AttributeError):
        pass
    return time.perf_counter()


def entry():
    """The `harness` command: ``main``, then the end of the process without the interpreter's
    teardown, which frees numba's and LLVM's objects one by one for 0.3-0.4 s after the last byte
    is written. Every file is closed by then; the exit handlers still run (JSBSim's scratch folder
    is removed), the standard streams are flushed, then ``os._exit``."""
    rc = main()
    atexit._run_exitfuncs()
    code = rc if isinstance(rc, int) else (0 if rc is None else 1)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):        # a closed pipe (harness run | head)
            code = code or 1
    os._exit(code)


def main(argv=None):
    # the whole command: from the process's start when run as `harness`, else from this call
    start = process_start() if argv is None else time.perf_counter()
    a = build_parser().parse_args(argv)
    a.start = start
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    try:
        return a.func(a)
    except UserError as e:
        print(f"harness: {e}", file=sys.stderr)
        return 2
    except RunError as e:
        print(f"harness: run failed: {e}", file=sys.stderr)
        return 1
    except Terminated:
        print("harness: terminated; nothing of this run was kept, earlier output is as it was", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("harness: interrupted", file=sys.stderr)
        return 130
    except OSError as e:          # a full disk, a folder made read-only meanwhile, an I/O error
        where = f"{e.filename}: " if e.filename else ""
        print(f"harness: run failed: {where}{e.strerror or e}; earlier output is as it was", file=sys.stderr)
        return 1
