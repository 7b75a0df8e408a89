"""CSV and JSON writers, the file layouts of a run folder, and the atomic output folder.

Each CSV of the interface (../shared/interface.md) is written block by block as the run goes
(``CsvWriter``), from SI rows converted by its layout below: the column names are layout.py's,
the formats here. A value that is not known (NaN) is written as an empty field.

A run writes into a temporary sibling folder and renames it into place at the end, so an
existing output folder is replaced whole or left as it was, never half-written.
"""
from __future__ import annotations

import errno
import json
import os
import queue
import re
import shutil
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from harness.errors import UserError
from harness.procs import remove_leftovers
from harness.layout import (AIDING_COLS, AIRDATA_COLS, AUTOPILOT_NAV_COLS, ATT, BARO_COLS, GNSS_COLS, GNSS_RAW_COLS, IMU_COLS, MAG_COLS,
                            NAV_COLS, PATH_COLS, PULSE_COLS, TRUTH_COLS, ERR_COLS, FIX_VEL, AirRow, Fix, MagRow, Mask, Nav9, Raw)
from harness.units import RAD_TO_DEG

NAV_FMT = ("%.4f", "%.10f", "%.10f", "%.4f", "%.5f", "%.5f", "%.5f", "%.6f", "%.6f", "%.6f")
SIG_FMT = ("%.5g",) * 9
IMU_FMT = ("%.4f",) + ("%.10e",) * 6
ERR_FMT = ("%.4f",) + ("%.6f",) * 6 + ("%.7f",) * 3
GNSS_FMT = ("%.4f", "%d", "%.10f", "%.10f", "%.4f", "%.5f", "%.5f", "%.5f")
PULSE_FMT = ("%.4f",) + ("%d",) * 6
RAW_FMT = ("%.4f", "%d", "%.4f", "%.5f", "%.4f", "%.4f", "%.4f", "%.4f", "%d", "%.4f", "%.4f", "%.4f")
BARO_FMT = ("%.4f", "%.3f", "%.4f", "%.3f", "%.4f", "%.4f")
MAG_FMT = ("%.4f",) + ("%.7f",) * 6 + ("%.5f", "%.5f")
AIRDATA_FMT = ("%.4f", "%.4f", "%.4f", "%.5f", "%.5f", "%.4f", "%.4f", "%.5f", "%.5f", "%.4f", "%.4f", "%.4f")
AIDING_FMT = ("%.4f",) + ("%.5f",) * 6
PATH_FMT = ("%.4f", "%d") + ("%.4f",) * 6 + ("%.10f", "%.10f", "%.4f", "%.3f")
FLUSH_ROWS = 4096
PENDING_BLOCKS = 16             # blocks of FLUSH_ROWS rows waiting for the CSV thread at most


# ---------------------------------------------------------------- SI rows -> file rows
def deg_nav(t, nav):
    """truth.csv / the first columns of nav.csv: t, then a Nav9 row in degrees."""
    out = np.empty((nav.shape[0], len(TRUTH_COLS)))
    out[:, 0] = t
    out[:, 1:3] = nav[:, Nav9.LAT:Nav9.LON + 1] * RAD_TO_DEG
    out[:, 3:7] = nav[:, Nav9.H:Nav9.VD + 1]
    out[:, 7:10] = nav[:, ATT] * RAD_TO_DEG
    return out


def nav_rows(t, nav, sig):
    s = sig.copy()
    s[:, ATT] *= RAD_TO_DEG
    return np.column_stack([deg_nav(t, nav), s])


def err_rows(t, err):
    e = err.copy()
    e[:, ATT] *= RAD_TO_DEG
    return np.column_stack([t, e])


def gnss_rows(fixes):
    """gnss.csv: t, valid, lat, lon (deg), h, NED velocity; the values empty where not valid."""
    g = np.empty((fixes.shape[0], len(GNSS_COLS)))
    g[:, 0], g[:, 1] = fixes[:, Fix.T], fixes[:, Fix.VALID]
    g[:, 2:4] = fixes[:, Fix.LAT:Fix.LON + 1] * RAD_TO_DEG
    g[:, 4] = fixes[:, Fix.H]
    g[:, 5:8] = fixes[:, FIX_VEL]
    g[g[:, 1] < 0.5, 2:] = np.nan
    return g


def raw_rows(raw):
    r = raw[:, :Raw.CORRECTION + 1].copy()
    r[:, Raw.ELEVATION] *= RAD_TO_DEG
    r[:, Raw.AZIMUTH] *= RAD_TO_DEG
    return r


def sky_counts(raw):
    """Per receiver epoch of raw rows (layout.Raw): t, then how many satellites above the horizon
    were measured and how many each mask hid (layout.Mask's order)."""
    t, first = np.unique(raw[:, Raw.T], return_index=True)
    out = np.zeros((t.size, 1 + len(Mask)))
    out[:, 0] = t
    k = np.searchsorted(t, raw[:, Raw.T])
    np.add.at(out, (k, 1 + raw[:, Raw.MASK].astype(np.int64)), 1.0)
    return out


def mag_rows(rows):
    r = rows.copy()
    r[:, MagRow.DECLINATION:MagRow.INCLINATION + 1] *= RAD_TO_DEG
    return r


def airdata_rows(rows):
    r = rows.copy()
    for c in (AirRow.ALPHA, AirRow.BETA, AirRow.TRUE_ALPHA, AirRow.TRUE_BETA):
        r[:, c] *= RAD_TO_DEG
    return r


def path_rows(t, leg, p):
    """path.csv's rows: truth/path.errors rows (the desired point in rad) with their time and leg."""
    out = np.empty((len(t), len(PATH_COLS)))
    out[:, 0], out[:, 1], out[:, 2:] = t, leg, p[:, :len(PATH_COLS) - 2]
    out[:, 8:10] = np.degrees(p[:, 6:8])
    return out


def aiding_rows(t, aid, sensors):
    """aiding.csv: the filter's aiding states at the epochs where an aiding sensor sampled."""
    times = np.unique(np.concatenate([r[:, 0] for r in (sensors or {}).values()] or [np.empty(0)]))
    keep = np.isin(t, times)
    return np.column_stack([t[keep], aid[keep]])


FILES = {  # name: (columns, formats)
    "truth.csv": (TRUTH_COLS, NAV_FMT), "imu.csv": (IMU_COLS, IMU_FMT), "nav.csv": (NAV_COLS, NAV_FMT + SIG_FMT),
    "errors.csv": (ERR_COLS, ERR_FMT), "gnss.csv": (GNSS_COLS, GNSS_FMT), "imu_pulses.csv": (PULSE_COLS, PULSE_FMT),
    "gnss_raw.csv": (GNSS_RAW_COLS, RAW_FMT),
    "nav_smoothed.csv": (NAV_COLS, NAV_FMT + SIG_FMT),
    "baro.csv": (BARO_COLS, BARO_FMT), "mag.csv": (MAG_COLS, MAG_FMT), "airdata.csv": (AIRDATA_COLS, AIRDATA_FMT),
    "aiding.csv": (AIDING_COLS, AIDING_FMT), "path.csv": (PATH_COLS, PATH_FMT),
    "autopilot_nav.csv": (AUTOPILOT_NAV_COLS, NAV_FMT + SIG_FMT + ("%.4f",) * 6 + ("%.5f",) * 3),
}


class _Background:
    """One thread that formats and writes the blocks of every CsvWriter, in the order they came
    (csvtext's formatter releases the GIL, and so do the writes: the loop goes on meanwhile). At
    most PENDING_BLOCKS wait: a loop faster than its files waits for them, and memory stays
    flat in flight length."""

    def __init__(self):
        self.q = queue.Queue(maxsize=PENDING_BLOCKS)
        self.thread = None
        self.lock = threading.Lock()

    def submit(self, job):
        with self.lock:
            if self.thread is None or not self.thread.is_alive():
                self.thread = threading.Thread(target=self._run, name="harness-csv", daemon=True)
                self.thread.start()
        self.q.put(job)

    def _run(self):
        while True:
            self.q.get()()


_BACKGROUND = _Background()


class CsvWriter:
    """A CSV file written in blocks: ``write(rows)`` buffers, every FLUSH_ROWS rows are
    formatted at once by the compiled formatter (csvtext.py: the bytes of ``fmt % row``, about
    ten times faster), in the background thread (``close`` waits for it and raises what it met);
    NaN becomes an empty field."""

    def __init__(self, path, columns, fmt):
        self.fh = open(path, "wb")
        self.fh.write((",".join(columns) + "\n").encode())
        self.line = ",".join(fmt) + "\n"
        from harness.outputs import csvtext           # numba: imported by the first writer, not by every command
        self.csv = csvtext
        self.kinds, self.digits = csvtext.specs(fmt)
        self.text = np.empty(0, np.uint8)
        self.buf, self.n = [], 0
        self.error = None

    def write(self, rows):
        if len(rows):
            self.buf.append(np.asarray(rows, float))
            self.n += len(rows)
            if self.n >= FLUSH_ROWS:
                self.flush()

    def flush(self):
        if self.error is not None:
            raise self.error
        if not self.buf:
            return
        # a block of its own (the rows given may be a caller's buffer, used again before the thread formats them)
        data = np.vstack(self.buf) if len(self.buf) > 1 else np.array(self.buf[0], float)
        self.buf, self.n = [], 0
        _BACKGROUND.submit(lambda: self._guarded(data))

    def _guarded(self, data):
        if self.error is None:
            try:
                self._format(data)
            except BaseException as e:          # kept for the main thread: flush and close raise it there
                self.error = e

    def _format(self, data):
        csvtext = self.csv
        need = data.size * csvtext.FIELD_BYTES + data.shape[0]
        if self.text.size < need:
            self.text = np.empty(need, np.uint8)
        ends = np.empty(data.shape[0], np.int64)
        size = csvtext.format_rows(data, self.kinds, self.digits, self.text, ends)
        text = memoryview(self.text)
        pos = 0
        for i in np.flatnonzero(ends < 0):          # rows whose rounding Python decides
            start = -int(ends[i]) - 1
            self.fh.write(text[pos:start])
            line = self.line % tuple(data[i])
            self.fh.write((line.replace(",nan", ",") if "nan" in line else line).encode())
            pos = start
        self.fh.write(text[pos:size])

    def close(self):
        try:
            self.flush()
        finally:
            done = threading.Event()
            _BACKGROUND.submit(done.set)             # the thread has written every block submitted before
            done.wait()
            self.fh.close()
        if self.error is not None:
            raise self.error


def write_csv(path, columns, data, fmt):
    """A whole CSV at once (``data``: 2-D array)."""
    w = CsvWriter(path, columns, fmt)
    w.write(data)
    w.close()


def write_json(path, obj):
    write_atomic(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


# what a run folder holds (a previous run, which a run may replace) and what a campaign folder
# holds (a previous campaign, which a campaign resumes in place): names, and folders by name
RUN_MARKERS = ("summary.json", "scenario.resolved.yaml")
RUN_CONTENTS = frozenset(FILES) | {"summary.json", "scenario.resolved.yaml", "run.tlog", "plots", "integrity.csv",
                                   "faults.csv"}
CAMPAIGN_MARKERS = ("campaign.json", "sweep.json")
CAMPAIGN_FILES = {"campaign.json", "sweep.json", "montecarlo.json", "runs.csv", "comparison.md", "runs"}
CONVERT_MARKER = "convert.json"      # harness convert's folder: its marker, and CSVs of the run files' names
KINDS = {"run": "a harness run", "campaign": "a harness montecarlo campaign", "conversion": "a harness convert folder"}


def _kind_of(folder):
    """'run', 'campaign' or None: what an existing folder holds, judged by its markers."""
    if any((folder / m).is_file() for m in RUN_MARKERS):
        return "run"
    if (folder / CONVERT_MARKER).is_file():
        return "conversion"
    if any((folder / m).is_file() for m in CAMPAIGN_MARKERS):
        return "campaign"
    if (folder / "comparison.md").is_file() and any((d / "campaign.json").is_file() for d in folder.iterdir()):
        return "campaign"            # a sweep written before sweep.json marked it
    return None


def _foreign(folder, kind):
    """The first entry of ``folder`` that a previous output of ``kind`` does not hold, or None."""
    for e in sorted(folder.iterdir()):
        if kind == "run":
            if e.name not in RUN_CONTENTS:
                return e.name
        elif kind == "conversion":
            if not (e.is_file() and (e.name == CONVERT_MARKER or re.fullmatch(r"[a-z_]+(_\d+)?\.csv", e.name))):
                return e.name
        elif e.is_dir() and e.name != "runs":        # a sweep's point: a campaign of its own
            if _kind_of(e) != "campaign" or _foreign(e, "campaign"):
                return e.name
        elif e.name not in CAMPAIGN_FILES and not (e.suffix == ".png" and e.is_file()):
            return e.name
    return None


def check_out(out, keep=(), option="--out", kind="run"):
    """Refuse, before anything runs, an output folder that would lose something: an existing
    file, the working folder or a folder above it, a folder holding ``keep`` (the scenario),
    a folder holding anything but a previous output of the same ``kind`` ('run', which the run
    replaces whole; 'campaign', which the campaign resumes), or one that cannot be written.
    The one contract of every entry point: the command, the Python API and campaigns."""
    try:
        out = Path(out)
        res = out.resolve()
    except (TypeError, ValueError, OSError, RuntimeError) as e:
        raise UserError(f"{option}{out!r}: not a folder name ({e})") from None
    who = f"{option}{out}" if option.endswith("=") else f"{option} {out}"
    cwd = Path.cwd().resolve()
    if out.exists() and not out.is_dir():
        raise UserError(f"{who}: is a file, not a folder; give a folder for the {kind}")
    if res == cwd or res in cwd.parents:
        raise UserError(f"{who}: is the working folder or a folder above it, which the {kind} would "
                        "replace; give a folder of its own (e.g. runs/NAME)")
    for k in keep:
        k = Path(k).resolve()
        if res == k or res in k.parents:
            raise UserError(f"{who}: holds {k.name}, which the {kind} would replace; give a folder of its own")
    if out.is_dir():
        try:
            empty = not any(out.iterdir())
        except OSError as e:
            raise UserError(f"{who}: cannot be read ({e.strerror or e})") from None
        if not empty:
            have = _kind_of(out)
            if have is None:
                raise UserError(f"{who}: holds files that are not {KINDS[kind]}; give an empty or a new "
                                "folder")
            if have != kind:
                raise UserError(f"{who}: holds {KINDS[have]}, not {KINDS[kind]}; give another folder")
            alien = _foreign(out, kind)
            if alien is not None:
                raise UserError(f"{who}: holds {alien}, which is not part of {KINDS[kind]} and would be "
                                f"{'lost' if kind == 'run' else 'mixed into it'}; move it or give another folder")
    try:                       # the folder the output is renamed into: made now, and written to once
        res.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=f".{res.name}.probe-", dir=res.parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UserError(f"{who}: cannot be written ({e.strerror or e})") from None


def remove_stale(final):
    """Remove the temporary siblings (``.NAME.tmp-PID-*``, ``.NAME.old-PID-*``) that runs killed
    outright (SIGKILL, power loss) left beside ``final``; those of live runs stay. Returns the
    names removed."""
    final = Path(final)
    return remove_leftovers(final.parent, STALE_RE, lambda m: m.group("name") == final.name)


STALE_RE = re.compile(r"\.(?P<name>.+)\.(?:tmp|old|part)-(?P<pid>\d+)-.*", re.S)
_RENAME_EXCHANGE, _RENAME_NOREPLACE = 2, 1


def _renameat2(src, dst, flags):
    """Linux renameat2(2): True when done, False where the call does not exist (other systems,
    old kernels, file systems without it); OSError otherwise (e.g. ENOENT, EEXIST)."""
    global _renameat2_fn
    if _renameat2_fn is None:
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            fn = libc.renameat2
            fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
            _renameat2_fn = fn
        except (OSError, AttributeError):
            _renameat2_fn = False
    if _renameat2_fn is False:
        return False
    import ctypes
    at_fdcwd = -100
    if _renameat2_fn(at_fdcwd, os.fsencode(src), at_fdcwd, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL):
        return False
    raise OSError(err, os.strerror(err), str(dst))


_renameat2_fn = None


def replace_dir(tmp, final):
    """Put the folder ``tmp`` at ``final`` in one step: swapped with an existing ``final``
    (which is then removed) or renamed onto a free name; a concurrent run doing the same never
    makes this fail, and ``final`` always holds one whole run."""
    for _ in range(100):
        try:
            if _renameat2(tmp, final, _RENAME_EXCHANGE):
                shutil.rmtree(tmp, ignore_errors=True)        # tmp now holds the previous run
                return
        except FileNotFoundError:                             # no final yet: take the free name
            try:
                if _renameat2(tmp, final, _RENAME_NOREPLACE):
                    return
            except FileExistsError:                           # another run took it first: swap again
                continue
        else:
            break
    # without renameat2: move the old folder aside, then rename (a short window remains)
    old = final.parent / f".{final.name}.old-{os.getpid()}-{tmp.name[-8:]}"
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def atomic_dir(final):
    """Yield a temporary folder that replaces ``final`` only if the block finishes; temporary
    folders of killed runs beside it are removed first (named on stderr)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    gone = remove_stale(final)
    if gone:
        print(f"harness: warning: removed {len(gone)} temporary folder(s) of a killed run beside {final}: "
              f"{', '.join(gone[:3])}", file=sys.stderr)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-{os.getpid()}-", dir=final.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        replace_dir(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _atomically(path, write):
    """``write(tmp)`` into a temporary sibling of ``path``, then rename it into place: a full
    disk or a kill leaves the previous file whole and no partial one."""
    path = Path(path)
    tmp = path.parent / f".{path.name}.part-{os.getpid()}-{os.urandom(4).hex()}"
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path, data):
    """Write ``data`` (bytes or str) to ``path`` atomically."""
    _atomically(path, lambda tmp: tmp.write_bytes(data.encode() if isinstance(data, str) else data))


def copy_atomic(src, dst):
    """Copy a file to ``dst`` atomically."""
    _atomically(dst, lambda tmp: shutil.copyfile(src, tmp))
