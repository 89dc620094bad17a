"""The UDP transport: one socket, every byte through pymavlink.

One datagram socket bound to (host, port). Everything the agent sends goes to every
``--out`` target and to every peer that has sent us a datagram (a ground station that
connects by sending first, as MAVProxy's ``udpout:`` and MAVSDK's ``udpout://`` do).
Messages produced during one wake-up are packed into as few datagrams as possible
(MAVLink is a byte stream; pymavlink, MAVSDK and QGroundControl all parse several
messages per datagram), so a wake-up costs one ``sendto`` per destination, not one per message.

Incoming datagrams are parsed one by one with a fresh parser state, so a truncated
frame from one peer never glues onto another's; datagrams carrying anything that does
not parse as a valid MAVLink 2/1 frame (bad CRC, garbage, truncation, or a message id outside the
dialect, whose CRC can not be checked: a corrupted id reads as one) count in ``bad_packets``.

Signing (quadswarm.signing): `signing` is shared by the encoder and the parser. Once it is on,
every frame sent is signed, and a frame that arrives unsigned, wrongly signed or replayed is
dropped by the parser and counted in ``sign_refused`` (replays also in ``signing.replays``), not
in ``bad_packets``: it was well formed. A sender becomes a peer (is streamed to) only by a
datagram that carried a frame we accepted, so with signing on a stranger gets no telemetry and
cannot make the agent stream to a forged source address.
"""
from __future__ import annotations

import math
import select
import socket
import time

from quadswarm.dialect import mavlink
from quadswarm.signing import REFUSED, MAVLink, SigningState, share

MAX_DATAGRAM = 1400        # stay under a 1500-byte Ethernet MTU
MAX_PEERS = 32
PEER_EXPIRY_S = 60.0       # wall seconds of silence after which a peer is no longer streamed to


def parse_endpoint(text: str) -> tuple[str, int]:
    """'udp:HOST:PORT', 'udpout:HOST:PORT' or 'HOST:PORT' -> (host, port). Raises ValueError."""
    t = text.strip()
    for prefix in ("udpout:", "udp:"):
        if t.startswith(prefix):
            t = t[len(prefix):]
            break
    host, sep, port = t.rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected udp:HOST:PORT, got {text!r}")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"bad port in {text!r}") from None
    if not 1 <= p <= 65535:
        raise ValueError(f"port out of range in {text!r}")
    return host, p


class UdpTransport:
    """A MAVLink 2 endpoint on one UDP socket. ``mav`` is the pymavlink encoder to send with."""

    def __init__(self, sysid: int, bind: tuple[str, int], outs=(), compid: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.setblocking(False)
        self.sock.bind(bind)
        self.outs = []
        for host, port in outs:
            self.outs.append((socket.gethostbyname(host), port))
        self.peers: dict[tuple[str, int], float] = {}
        self._dests = list(dict.fromkeys(self.outs))
        self.mav = MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self._rx = MAVLink(None)
        self._rx.robust_parsing = True
        self.signing = SigningState()
        share(self.signing, self.mav, self._rx)
        self.sign_refused = 0         # frames dropped for a missing or wrong signature, or a replay
        self._buf = bytearray()
        self._poller = select.poll()
        self._poller.register(self.sock, select.POLLIN)
        self.bad_packets = 0          # datagrams with anything that did not parse

    # -- the file-like interface pymavlink's encoder writes to
    def write(self, data: bytes) -> None:
        if len(self._buf) + len(data) > MAX_DATAGRAM:
            self.flush()
        self._buf += data

    def flush(self) -> None:
        if not self._buf:
            return
        data = bytes(self._buf)
        self._buf.clear()
        for dest in self._dests:
            try:
                self.sock.sendto(data, dest)
            except OSError:           # one destination gone (ICMP unreachable) must not silence the others
                pass

    # -- receiving
    def wait_readable(self, timeout_s: float) -> bool:
        """Block up to timeout_s for a datagram (0: just look). Doubles as the agent's sleep; below a
        millisecond (poll's resolution) it waits in select, which has microseconds."""
        if 0 < timeout_s < 0.001:
            return bool(select.select((self.sock,), (), (), timeout_s)[0])
        return bool(self._poller.poll(math.ceil(timeout_s * 1000.0)))

    def _reset_parser(self) -> None:
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False

    def poll(self) -> list:
        """Every message that arrived since the last call, in order; bad datagrams counted and dropped."""
        out = []
        sock = self.sock
        while True:
            try:
                data, addr = sock.recvfrom(65536)
            except BlockingIOError:
                break
            except OSError:           # e.g. ECONNREFUSED echoed from an ICMP error: not a datagram
                continue
            bad, n_before = False, len(out)
            try:
                msgs = self._rx.parse_buffer(data) or []
            except Exception:         # pymavlink raises on some malformed payloads even when robust
                msgs, bad = [], True
            if self._rx.buf_index < len(self._rx.buf):   # a truncated frame left over
                bad = True
            self._reset_parser()
            for m in msgs:
                if m.get_msgId() == mavlink.MAVLINK_MSG_ID_UNKNOWN:
                    bad = True
                elif m.get_type() != "BAD_DATA":
                    out.append(m)
                elif m.reason == REFUSED:
                    self.sign_refused += 1
                else:
                    bad = True
            if bad:
                self.bad_packets += 1
            if len(out) > n_before or not self.signing.on:
                self._seen(addr)
        return out

    def _seen(self, addr) -> None:
        if addr not in self.peers:
            self._add_peer(addr)
        self.peers[addr] = time.monotonic()

    def _add_peer(self, addr) -> None:
        now = time.monotonic()
        for a, seen in list(self.peers.items()):
            if now - seen > PEER_EXPIRY_S:
                del self.peers[a]
        if len(self.peers) >= MAX_PEERS:
            oldest = min(self.peers, key=self.peers.get)
            del self.peers[oldest]
        self.peers[addr] = now
        self._dests = list(dict.fromkeys(self.outs + list(self.peers)))

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self.sock.close()
