"""MAVLink connection strings: checked before anything opens them (config and the CLI)."""
from __future__ import annotations

import re
from pathlib import Path

from harness.errors import UserError

MAVLINK_URL_RE = re.compile(r"^(udpout|udpin|udp|udpbcast|tcp|tcpin):[^:\s]+:\d{1,5}$")


def check_url(url, where="--mavlink"):
    """A pymavlink connection string we accept, else UserError naming the forms."""
    serial = url.startswith("/dev/") or url.upper().startswith("COM")
    if not (MAVLINK_URL_RE.match(url) or serial):
        raise UserError(f"{where}: {url!r} is not a MAVLink connection string; allowed: udpout:HOST:PORT, "
                        "udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, or a serial device (/dev/ttyUSB0,57600)")
    if serial and not Path(url.split(",")[0]).exists():
        raise UserError(f"{where}: serial device {url.split(',')[0]} not found")
