"""A recorded run's files read in a forked child process (harness/forked.py) while the run
imports its other parts and loads its kernels (numba's first call, 0.3-0.5 s): the two
take the two cores instead of one after the other.

The child calls the same readers with the same arguments as the run would, in the order the
run asks for them; each result (or the error its reader raised) travels back pickled, and the
run takes it where it would have read the file, so a bad file is refused at the same point
with the same line, and the arrays are bit for bit those read in process. A log the child read
for several sections is kept in the run's own ``flightlog`` cache. What does not travel intact
(a result or an error pickle cannot rebuild), and all the child had not sent if it is gone
(killed, no memory), is read in process.

Used where ``forked.available`` allows (Linux, two CPUs, one thread) and HARNESS_READ_AHEAD is
not 0; summary.json's ``recorded.read_ahead`` says which way a run went.
"""
from __future__ import annotations

import pickle
import struct
import weakref

from harness import flightlog, forked

HEADER = struct.Struct("<qq")             # job index, payload bytes
OK, FAILED, HERE = 0, 1, 2                # a result, a reader's error, what the run reads itself


def read_log(path, fmt):
    """(the log's cache key, the log): a job that reads an autopilot log once for every section."""
    return flightlog.key(path, fmt), flightlog.read(path, fmt)


def _pickled(status, value):
    """The message of one job: its result or error as pickle rebuilds it, else HERE (a result or
    an error that does not travel intact is the run's to read again, in process)."""
    try:
        payload = pickle.dumps((status, value), protocol=pickle.HIGHEST_PROTOCOL)
        if status == FAILED:
            pickle.loads(payload)         # an error's class may not rebuild from its arguments
        return payload
    except BaseException:
        return pickle.dumps((HERE, None))


def _child(jobs, out):
    for i, (fn, args) in enumerate(jobs.values()):
        try:
            payload = _pickled(OK, fn(*args))
        except BaseException as e:        # raised in the run where it asks for this job
            payload = _pickled(FAILED, e)
        out.send(HEADER.pack(i, len(payload)), payload)
    out.write()


class Reads:
    """A run's reads by name (``jobs``: name -> (reader, args), in the order the run asks for
    them): each result from the child reading ahead where there is one (``ahead``), else read
    here when first asked for."""

    def __init__(self, jobs, ahead=False):
        self.jobs = dict(jobs)
        self.names = list(self.jobs)
        self.done = {}                    # name -> (status, result)
        self.ahead = False
        if ahead and self.jobs and forked.available("HARNESS_READ_AHEAD"):
            try:
                self.pid, self.fd = forked.spawn(lambda out: _child(self.jobs, out))
                self.ahead = True
                self._stop = weakref.finalize(self, forked.stop, self.pid, self.fd)
            except OSError:               # no process to be had (a limit reached): read here
                pass

    def __call__(self, name):
        """The result of job ``name`` (its reader's error raised here)."""
        if name not in self.done:
            if self.ahead and self._stop.alive:
                self._receive(name)
            if self.done.get(name, (HERE,))[0] == HERE:
                fn, args = self.jobs[name]
                try:
                    self.done[name] = (OK, fn(*args))
                except BaseException as e:
                    self.done[name] = (FAILED, e)
        status, result = self.done[name]
        if status == FAILED:
            raise result
        return result

    def _receive(self, name):
        """Take the child's results up to ``name``'s; stop it at the last, or where it is gone."""
        while name not in self.done:
            head = forked.read_exact(self.fd, HEADER.size)
            i, size = HEADER.unpack(head) if head is not None else (None, 0)
            payload = forked.read_exact(self.fd, size) if head is not None else None
            if payload is None:           # gone early: the rest is read here
                self.close()
                return
            self.done[self.names[i]] = pickle.loads(payload)
        if len(self.done) == len(self.names):
            self.close()

    def logs(self):
        """Keep the autopilot logs the child read in this process's flightlog cache (the
        sections' readers then find them there); in process they are read as asked for."""
        if self.ahead:
            for name, (fn, _) in self.jobs.items():
                if fn is read_log:
                    flightlog.keep(*self(name))

    def close(self):
        if self.ahead:
            self._stop()
