"""A forked child process working ahead of the run, and the pipe between them: what JSBSim
flown ahead (truth/ahead.py) and a recorded run's files read ahead (feeds/readahead.py) share.

The pipe is the only link. The child writes what the pipe takes and queues the rest
(``Outbox``, up to QUEUE_BYTES), so that a run busy elsewhere (importing, loading its kernels)
does not hold the child up. The child ignores Ctrl-C (the terminal sends it to both; the run
answers it), dies with the run (its next write fails when the run stops reading) and never
returns: it ends in ``os._exit``, without the run's atexit handlers or buffers.

Used only where it is safe and helps (``available``): Linux, two CPUs or more, a process with
one thread (no fork beside other threads: a Dask worker, a caller's threads), and the feature's
environment variable not set to 0.
"""
from __future__ import annotations

import collections
import fcntl
import os
import select
import signal
import sys
import threading

import numpy as np

PIPE_BYTES = 1 << 20                      # Linux's largest pipe without privileges
QUEUE_BYTES = 64 << 20                    # the child's own queue beyond the pipe's
F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)


def available(env_var):
    """Whether a child may be forked here: Linux, two CPUs or more, one thread, ``env_var`` not 0."""
    if os.environ.get(env_var, "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return cpus >= 2 and threading.active_count() == 1


class Outbox:
    """The child's messages on their way to the run. The pipe takes some; while the run is busy
    elsewhere the child keeps working and queues what the pipe cannot take yet, up to
    QUEUE_BYTES, past which it waits for the run."""

    def __init__(self, fd):
        self.fd = fd
        self.queue = collections.deque()
        self.queued = 0
        os.set_blocking(fd, False)

    def send(self, header, payload=b""):
        """Queue one message, ``header`` (bytes) then the payload (bytes, or a C-contiguous
        array's bytes: the array is kept, not copied), and write what the pipe takes now."""
        if isinstance(payload, np.ndarray):
            payload = payload.reshape(-1).view(np.uint8)
        view = memoryview(payload)
        self.queue.append(memoryview(header))
        self.queue.append(view)
        self.queued += len(header) + view.nbytes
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


def spawn(work):
    """Fork a child that runs ``work(outbox)`` and exits; (its pid, the read end of its pipe).
    OSError where no process can be had (a limit reached): the caller works in process."""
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
    if pid == 0:                           # pragma: no cover (the child ends in os._exit)
        try:
            os.close(r)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.signal(signal.SIGPIPE, signal.SIG_DFL)     # the run gone: die at the next write
            work(Outbox(w))
        finally:
            os._exit(0)
    os.close(w)
    return pid, r


def read_exact(fd, n):
    """``n`` bytes from ``fd`` (a bytearray), or None when the child's end closed first."""
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        k = os.readv(fd, [view[got:]])
        if k == 0:
            return None
        got += k
    return buf


def stop(pid, fd):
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
