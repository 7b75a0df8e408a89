"""JSBSim ahead of the loop: the flight flown in a forked child process, its raw rows piped to
the run as they come, so that JSBSim and everything after it (sensors, INS, filter, grading,
files) use two cores instead of one. The rows are those the source gives in process, bit for
bit: the child steps the same source object (``fly``) in the feed's own blocks, and the run
turns the raw rows into truth (``to_truth``, with its checks) in flight order, as in process.

The pipe is the only link. The child writes what it takes and queues the rest (up to
QUEUE_BYTES), so that a run busy elsewhere, loading its kernels at the start, does not hold the
flight up.
The child ignores Ctrl-C (the terminal sends it to both; the run answers it) and dies with the
run: when the run stops reading, for any reason, its next write fails and it exits; an error in
the flight (the aircraft hit the ground, JSBSim left the envelope) travels to the run and is
raised at the block where the flight failed, as it would be in process.

Used only where it is safe and helps (``available``): Linux, two CPUs or more, a process with
one thread (no fork beside other threads: a Dask worker, a caller's threads), and
HARNESS_TRUTH_AHEAD not set to 0.
"""
from __future__ import annotations

import collections
import fcntl
import os
import pickle
import select
import signal
import struct
import sys
import threading
import weakref

import numpy as np

from harness.errors import RunError, Terminated

HEADER = struct.Struct("<qqqq")           # kind, rows, ended, payload bytes
ROWS, WARNINGS, FAILED = 1, 2, 3
PIPE_BYTES = 1 << 20                      # Linux's largest pipe without privileges
QUEUE_BYTES = 64 << 20                    # the child's own queue beyond the pipe's (20 min of the default flight)
F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)


def available():
    if os.environ.get("HARNESS_TRUTH_AHEAD", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return cpus >= 2 and threading.active_count() == 1


class _Outbox:
    """The child's messages on their way to the run. The pipe takes a few blocks; while the run
    is busy elsewhere (loading its kernels at the start, writing a plot) the child keeps flying
    and queues what the pipe cannot take yet, up to QUEUE_BYTES, past which it waits for the run."""

    def __init__(self, fd):
        self.fd = fd
        self.queue = collections.deque()
        self.queued = 0
        os.set_blocking(fd, False)

    def send(self, kind, payload=b"", rows=0, ended=False):
        """Queue one message, the header then the payload (bytes, or a C-contiguous array's
        bytes: the array is kept, not copied), and write what the pipe takes now."""
        if isinstance(payload, np.ndarray):
            payload = payload.reshape(-1).view(np.uint8)
        view = memoryview(payload)
        self.queue.append(memoryview(HEADER.pack(kind, rows, int(ended), view.nbytes)))
        self.queue.append(view)
        self.queued += HEADER.size + view.nbytes
        self.write(QUEUE_BYTES)

    def write(self, keep=0):
        """Write the queue into the pipe: what it takes now, and wait for the run while more than
        ``keep`` bytes are left (0: all of it)."""
        while self.queue:
            view = self.queue[0]
            try:
                n = os.write(self.fd, view)
            except BlockingIOError:
                if self.queued <= keep:
                    return
                select.select([], [self.fd], [])
                continue
            self.queued -= n
            if n == view.nbytes:
                self.queue.popleft()
            else:
                self.queue[0] = view[n:]


def _child(source, blocks, fd):
    """The child's whole life: fly, send, exit (never returns; no atexit, no buffers of the run)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)     # the run gone: die at the next write
    out = _Outbox(fd)
    try:
        raw, _ = source.fly(1, first=True)
        out.send(ROWS, raw, raw.shape[0])
        for n in blocks:
            raw, ended = source.fly(n)
            out.send(ROWS, np.ascontiguousarray(raw), raw.shape[0], ended)
            if ended:
                break
        out.send(WARNINGS, pickle.dumps(list(source.warnings()) if hasattr(source, "warnings") else []))
        out.write()
    except BaseException as e:            # the flight failed: the run raises it where it happened
        try:
            out.send(FAILED, pickle.dumps(e))
            out.write()
        except BaseException:
            try:
                out.send(FAILED, pickle.dumps(RunError(f"{type(e).__name__}: {e}")))
                out.write()
            except BaseException:
                pass
    finally:
        os._exit(0)


def _stop(pid, fd):
    """Kill and reap the child, close the pipe (safe to call twice)."""
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    try:
        os.waitpid(pid, 0)
    except ChildProcessError:
        pass
    try:
        os.close(fd)
    except OSError:
        pass


class AheadTruth:
    """A truth source whose rows come from ``source`` flown in a child process, in ``blocks``
    (the numbers of steps the feed will ask for, in order); everything else is the source's."""

    ahead = True                           # summary.json's truth_ahead

    def __init__(self, source, blocks):
        self.source = source
        self.blocks = list(blocks)
        r, w = os.pipe()
        try:
            fcntl.fcntl(w, F_SETPIPE_SZ, PIPE_BYTES)
        except OSError:
            pass
        sys.stdout.flush()
        sys.stderr.flush()
        try:
            pid = os.fork()
        except OSError:
            os.close(r)
            os.close(w)
            raise
        if pid == 0:                       # pragma: no cover (the child ends in os._exit)
            os.close(r)
            _child(source, self.blocks, w)
        os.close(w)
        self.pid, self.fd = pid, r
        self._next = 0
        self._warnings = None
        self._stop = weakref.finalize(self, _stop, pid, r)

    def __getattr__(self, name):           # rate_hz, lever_arms, description, aircraft, script ...
        if name == "source":               # not set yet: no recursion
            raise AttributeError(name)
        return getattr(self.source, name)

    def _read(self, n):
        buf = bytearray(n)
        view = memoryview(buf)
        got = 0
        while got < n:
            k = os.readv(self.fd, [view[got:]])
            if k == 0:
                self._ended_early()
            got += k
        return buf

    def _ended_early(self):
        """The child is gone mid-flight: a SIGTERM to the whole process group ends the run as
        one to the run would (errors.Terminated); anything else is a failure of the run."""
        try:
            _, status = os.waitpid(self.pid, 0)
        except ChildProcessError:
            status = 0
        self._stop.detach()
        os.close(self.fd)
        if os.WIFSIGNALED(status) and os.WTERMSIG(status) in (signal.SIGTERM, signal.SIGHUP):
            raise Terminated()
        how = f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else "no word"
        raise RunError(f"the JSBSim process flying ahead of the run ended before its flight did ({how})")

    def _message(self):
        kind, rows, ended, size = HEADER.unpack(self._read(HEADER.size))
        payload = self._read(size)
        if kind == FAILED:
            self.close()
            raise pickle.loads(payload)
        if kind == ROWS:                   # raw rows: turned into truth here, in flight order, as in process
            truth, stop = self.source.to_truth(np.frombuffer(payload, float).reshape(rows, self.source.width), bool(ended))
            if stop and not ended:         # the truth ended at a jump: the rest of the flight is not wanted
                self._warnings = []
                self.close()
            return truth, stop
        self._warnings = pickle.loads(payload)
        self.close()
        return None, True

    def initial_row(self):
        rows, _ = self._message()
        return rows

    def advance(self, n):
        if self._next >= len(self.blocks) or n != self.blocks[self._next]:
            raise AssertionError(f"the feed asked for {n} steps, not the planned block {self._next}")
        self._next += 1
        return self._message()

    def warnings(self):
        """The flight's warnings (after its last block); the child has ended by then."""
        while self._warnings is None and self._stop.alive:
            self._message()
        return list(self.source.jump_warnings) + list(self._warnings or [])

    def close(self):
        self._stop()
