"""MAVLink connections that never stall the run: ``open_connection`` turns a connection string
into a link with ``write(buf)``, ``recv_match(blocking=False)``, ``close()`` (and, for the two
links of our own, ``warnings()``). ``tcp:`` is a non-blocking client behind a bounded buffer;
``udpin:`` a UDP server that streams to every address it has heard from (pymavlink's own
behaviour) or, with ``mavlink.peers: first``, to the first one only; every other string goes
to pymavlink."""
from __future__ import annotations

import errno
import os
import select
import socket
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from harness.errors import UserError  # noqa: E402
from harness.urls import check_url  # noqa: E402

mav = mavutil.mavlink


def _parser():
    p = mav.MAVLink(None)
    p.robust_parsing = True
    return p


def open_connection(url, where="--mavlink", peers="all"):
    check_url(url, where)
    if url.startswith("tcp:"):
        _, host, port = url.split(":")
        return TcpLink(host, int(port), where)
    if url.startswith("udpin:"):
        _, host, port = url.split(":")
        return UdpServer(host, int(port), where, peers)
    try:
        return mavutil.mavlink_connection(url, source_system=1, source_component=1, autoreconnect=True)
    except Exception as e:  # pymavlink raises socket and serial errors of many kinds
        raise UserError(f"{where}: cannot open {url}: {e}") from None


class TcpLink:
    """A ``tcp:HOST:PORT`` connection that never stalls the run (pymavlink's blocks for seconds
    re-dialling a vanished listener, printing on stdout): a non-blocking socket behind a
    bounded buffer of whole packets (a packet that does not fit is dropped and counted); when
    the listener goes away it is re-dialled in the background, at most once a second, without
    waiting. Incoming bytes are parsed for ``recv_match``. Losses and drops end up as warnings."""

    RETRY_S = 1.0
    DIAL_TIMEOUT_S = 5.0
    BUFFER_BYTES = 1 << 18

    def __init__(self, host, port, where):
        self.addr, self.where = (host, port), where
        try:
            sock = socket.create_connection(self.addr, timeout=self.DIAL_TIMEOUT_S)
        except OSError as e:
            raise UserError(f"{where}: cannot connect to tcp:{host}:{port} ({e.strerror or e}); is the ground "
                            "station listening?") from None
        self.sock, self.dialling, self.dial_t = None, None, 0.0
        self.next_dial = 0.0
        self.out = bytearray()
        self.dropped = self.losses = self.reconnects = 0
        self.parser = _parser()
        self.inbox = []
        self._use(sock)

    def _use(self, sock):
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock
        self.parser = _parser()

    def _lost(self):
        if self.sock is not None:
            self.sock.close()
        self.sock = None
        self.out.clear()                  # the rest of a half-sent packet would garble the next stream
        self.losses += 1
        self.next_dial = time.monotonic() + self.RETRY_S

    def _redial(self):
        now = time.monotonic()
        if self.dialling is None:
            if now < self.next_dial:
                return
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setblocking(False)
            if s.connect_ex(self.addr) not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
                s.close()
                self.next_dial = now + self.RETRY_S
                return
            self.dialling, self.dial_t = s, now
        _, ready, _ = select.select([], [self.dialling], [], 0)
        if ready:
            s, self.dialling = self.dialling, None
            if s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == 0:
                self.reconnects += 1
                self._use(s)
            else:
                s.close()
                self.next_dial = now + self.RETRY_S
        elif now - self.dial_t > self.DIAL_TIMEOUT_S:
            self.dialling.close()
            self.dialling = None
            self.next_dial = now + self.RETRY_S

    def write(self, buf):
        if self.sock is None:
            self._redial()
            if self.sock is None:
                self.dropped += 1
                return
        if len(self.out) + len(buf) > self.BUFFER_BYTES:
            self.dropped += 1
        else:
            self.out += buf
        try:
            n = self.sock.send(self.out)
            del self.out[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:                   # reset, broken pipe, not connected: the listener went away
            self._lost()

    def recv_match(self, blocking=False):
        if self.inbox:
            return self.inbox.pop(0)
        if self.sock is None:
            return None
        try:
            data = self.sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:
            self._lost()
            return None
        if not data:
            self._lost()
            return None
        self.inbox = self.parser.parse_buffer(data) or []
        return self.inbox.pop(0) if self.inbox else None

    def warnings(self):
        w = []
        if self.losses:
            w.append(f"{self.where}: the TCP listener at {self.addr[0]}:{self.addr[1]} went away {self.losses} "
                     f"time(s) ({self.reconnects} reconnected); {self.dropped} packet(s) were not sent")
        elif self.dropped:
            w.append(f"{self.where}: {self.dropped} packet(s) dropped: the TCP listener at {self.addr[0]}:"
                     f"{self.addr[1]} did not keep up")
        return w

    def close(self):
        for s in (self.sock, self.dialling):
            if s is not None:
                s.close()
        self.sock = self.dialling = None


class UdpServer:
    """A ``udpin:HOST:PORT`` link: listens, and streams to the peers it has heard from: every
    address that has sent one datagram (``peers="all"``, as pymavlink's UDP server does: a
    ground station is served from its first packet until the run ends), or only the first
    (``peers="first"``: others' datagrams are read but not answered, so a second ground
    station or a stray sender does not get the stream). Nothing is sent before a peer is
    known."""

    def __init__(self, host, port, where, peers="all"):
        self.where, self.first_only = where, peers == "first"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise UserError(f"{where}: cannot listen on udpin:{host}:{port} ({e.strerror or e})") from None
        self.sock.setblocking(False)
        self.peers = []                   # in the order they were heard
        self.ignored = set()
        self.parser = _parser()
        self.inbox = []
        self.dropped = 0

    def write(self, buf):
        for addr in self.peers:
            try:
                self.sock.sendto(buf, addr)
            except (BlockingIOError, InterruptedError):
                self.dropped += 1
            except OSError:               # a peer's port closed (ICMP unreachable): it may come back
                pass

    def recv_match(self, blocking=False):
        while not self.inbox:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:               # the error of an earlier send to a vanished peer
                continue
            if addr not in self.peers:
                if self.first_only and self.peers:
                    self.ignored.add(addr)
                    continue
                self.peers.append(addr)
            self.inbox = self.parser.parse_buffer(data) or []
        return self.inbox.pop(0)

    def warnings(self):
        w = []
        if self.ignored:
            w.append(f"{self.where}: {len(self.ignored)} other address(es) sent to the udpin: port and were not "
                     f"served (mavlink.peers: first serves {self.peers[0][0]}:{self.peers[0][1]} only)")
        if self.dropped:
            w.append(f"{self.where}: {self.dropped} packet(s) dropped: the socket's send buffer was full")
        return w

    def close(self):
        self.sock.close()
