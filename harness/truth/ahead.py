"""JSBSim ahead of the loop: the flight flown in a forked child process, its raw rows piped to
the run as they come, so that JSBSim and everything after it (sensors, INS, filter, grading,
files) use two cores instead of one. The rows are those the source gives in process, bit for
bit: the child steps the same source object (``fly``) in the feed's own blocks, and the run
turns the raw rows into truth (``to_truth``, with its checks) in flight order, as in process.

The pipe and the child's life are harness/forked.py's. The child queues what the pipe cannot
take yet (up to forked.QUEUE_BYTES), so that a run busy elsewhere, loading its kernels at the
start, does not hold the flight up; an error in the flight (the aircraft hit the ground, JSBSim
left the envelope) travels to the run and is raised at the block where the flight failed, as it
would be in process.

Used only where it is safe and helps (``available``): Linux, two CPUs or more, a process with
one thread (no fork beside other threads: a Dask worker, a caller's threads), and
HARNESS_TRUTH_AHEAD not set to 0.
"""
from __future__ import annotations

import os
import pickle
import signal
import struct
import weakref

import numpy as np

from harness import forked
from harness.errors import RunError, Terminated

HEADER = struct.Struct("<qqqq")           # kind, rows, ended, payload bytes
ROWS, WARNINGS, FAILED = 1, 2, 3


def available():
    return forked.available("HARNESS_TRUTH_AHEAD")


def _send(out, kind, payload=b"", rows=0, ended=False):
    size = payload.nbytes if isinstance(payload, np.ndarray) else len(payload)
    out.send(HEADER.pack(kind, rows, int(ended), size), payload)


def _child(source, blocks, out):
    """The child's work: fly and send (forked.spawn then exits)."""
    try:
        raw, _ = source.fly(1, first=True)
        _send(out, ROWS, raw, raw.shape[0])
        for n in blocks:
            raw, ended = source.fly(n)
            _send(out, ROWS, np.ascontiguousarray(raw), raw.shape[0], ended)
            if ended:
                break
        _send(out, WARNINGS, pickle.dumps(list(source.warnings()) if hasattr(source, "warnings") else []))
        out.write()
    except BaseException as e:            # the flight failed: the run raises it where it happened
        try:
            _send(out, FAILED, pickle.dumps(e))
            out.write()
        except BaseException:
            try:
                _send(out, FAILED, pickle.dumps(RunError(f"{type(e).__name__}: {e}")))
                out.write()
            except BaseException:
                pass


class AheadTruth:
    """A truth source whose rows come from ``source`` flown in a child process, in ``blocks``
    (the numbers of steps the feed will ask for, in order); everything else is the source's."""

    ahead = True                           # summary.json's truth_ahead

    def __init__(self, source, blocks):
        self.source = source
        self.blocks = list(blocks)
        pid, r = forked.spawn(lambda out: _child(source, self.blocks, out))
        self.pid, self.fd = pid, r
        self._next = 0
        self._warnings = None
        self._stop = weakref.finalize(self, forked.stop, pid, r)

    def __getattr__(self, name):           # rate_hz, lever_arms, description, aircraft, script ...
        if name == "source":               # not set yet: no recursion
            raise AttributeError(name)
        return getattr(self.source, name)

    def _read(self, n):
        buf = forked.read_exact(self.fd, n)
        if buf is None:
            self._ended_early()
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
