"""`--tlog FILE`: a MAVLink telemetry log of everything the service sees and sends.

The format MAVProxy and QGroundControl write (and MAVExplorer, `mavlogdump.py` and
`pymavlink.mavutil.mavlink_connection(FILE)` read): each packet as it went over the wire,
prefixed by its UNIX time in microseconds as an 8-byte big-endian unsigned integer. One
record per MAVLink packet: a datagram that carries several packets gives several records
(a reader takes the 8 bytes after each packet as the next timestamp). Received packets are
logged as parsed (valid CRC, any sysid); sent ones as packed, a heartbeat sent to N vehicles
once.
"""
from __future__ import annotations

import struct
import time

_STAMP = struct.Struct(">Q")


class TelemetryLog:
    """An open .tlog; `write(packet)` appends one timestamped packet. Buffered; `close()` flushes."""

    def __init__(self, path: str):
        self.path = path
        self._f = open(path, "wb", buffering=1 << 16)
        self.packets = 0

    def write(self, packet, unix_time: float | None = None) -> None:
        t = time.time() if unix_time is None else unix_time
        self._f.write(_STAMP.pack(int(t * 1e6)))
        self._f.write(packet)
        self.packets += 1

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()
