"""MAVLink 2 message signing as the spec, ArduPilot and MAVProxy do it; shared by the agent and the service.

A signed frame carries link id, a 48-bit timestamp (10 µs units since 2015-01-01 UTC) and the first
6 bytes of SHA-256(key + frame). pymavlink signs and checks; this module fills what it lacks:

- `MAVLink.check_signature` checks the signature *before* the timestamp rules, as the spec's C
  library does. pymavlink's own records a stream's timestamp first, so one forged frame with a
  wrong signature and a far-future timestamp makes every later genuine frame of that
  (link id, sysid, compid) stream look like a replay (a denial of service by anyone on the link).
  The rules themselves: within one stream timestamps must increase; a stream not seen before may
  start at most one minute behind our own timestamp. Replays refused are counted (`replays`).
- `SigningState.tick` keeps our own timestamp at least the wall clock: pymavlink advances it only
  by 1 per frame sent, so on a quiet link it falls behind real time and the one-minute window for
  new streams (what refuses a replay of an old capture) would widen without bound.
- One `SigningState` is shared by every encoder and parser of one link end (`share`), so frames
  sent from several pymavlink objects with one (sysid, compid, link id) keep one increasing timestamp.

Keys: 32 raw bytes in a file, or SHA-256 of a passphrase (MAVProxy's `signing setup/key`).
"""
from __future__ import annotations

import hashlib
import hmac
import json
import os
import time

from quadswarm.dialect import mavlink

KEY_BYTES = 32
EPOCH_UNIX_S = 1420070400                 # 2015-01-01T00:00:00Z, the signing epoch
TICKS_PER_S = 100_000                     # timestamp units: 10 µs
NEW_STREAM_WINDOW = 60 * TICKS_PER_S      # a new stream may start at most one minute behind us
# What may arrive unsigned on a signed link: what ArduPilot and MAVProxy accept (radio link status,
# injected by a telemetry radio that holds no key). Nothing here commands or moves a vehicle.
UNSIGNED_OK = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
REFUSED = "Invalid signature"             # pymavlink's BAD_DATA reason for a frame signing refused


def clock_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of a wall-clock instant (now if None), 10 µs units since 2015."""
    now = time.time() if unix_s is None else unix_s
    return int((max(now, EPOCH_UNIX_S) - EPOCH_UNIX_S) * TICKS_PER_S)


def key_from_passphrase(text: str) -> bytes:
    """SHA-256 of the passphrase (UTF-8; MAVProxy's passphrase_to_key for ASCII ones)."""
    return hashlib.sha256(text.encode("utf-8")).digest()


def read_key_file(path: str, flag: str = "--signing-key") -> bytes:
    """32 raw bytes from a file; ValueError naming the flag otherwise."""
    try:
        with open(path, "rb") as f:
            key = f.read(KEY_BYTES + 1)
    except OSError as e:
        raise ValueError(f"{flag} {path}: {e.strerror}") from None
    if len(key) != KEY_BYTES:
        raise ValueError(f"{flag} {path}: a key file must hold exactly {KEY_BYTES} raw bytes "
                         f"(it has {'more' if len(key) > KEY_BYTES else len(key)})")
    return key


def write_key_file(path: str, key: bytes) -> None:
    """Write a key atomically (a crash mid-write leaves the old one), readable by the owner only."""
    tmp = f"{path}.tmp{os.getpid()}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    os.replace(tmp, path)


def save_streams(path: str, state: "SigningState") -> None:
    """Keep each stream's last accepted timestamp (atomically, owner-only), so that a restart does not
    reopen the one-minute window to frames captured before it."""
    rows = [[*stream, stamp] for stream, stamp in sorted(state.stream_timestamps.items())]
    write_key_file(path, json.dumps({"streams": rows}).encode())


def load_streams(path: str, state: "SigningState") -> int:
    """Restore what `save_streams` kept (a stream's timestamp only ever rises); the number of streams
    restored. ValueError for a file that is not such a record; a missing file restores nothing."""
    try:
        with open(path, "rb") as f:
            rows = json.loads(f.read(1 << 20))["streams"]
    except FileNotFoundError:
        return 0
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"signing streams {path}: unreadable ({e})") from None
    ok = [r for r in rows if isinstance(r, list) and len(r) == 4
          and all(type(v) is int and 0 <= v < 2**48 for v in r)]
    if len(ok) != len(rows):
        raise ValueError(f"signing streams {path}: {len(rows) - len(ok)} malformed row(s)")
    for link, sysid, compid, stamp in ok:
        key = (link, sysid, compid)
        state.stream_timestamps[key] = max(stamp, state.stream_timestamps.get(key, 0))
    return len(ok)


def key_from_flags(key_file: str | None, passphrase: str | None) -> bytes | None:
    """The key that --signing-key FILE or --signing-passphrase TEXT name (None: neither); ValueError."""
    if key_file is not None and passphrase is not None:
        raise ValueError("give --signing-key or --signing-passphrase, not both")
    if key_file is not None:
        return read_key_file(key_file)
    if passphrase is not None:
        if not passphrase:
            raise ValueError("--signing-passphrase must not be empty")
        return key_from_passphrase(passphrase)
    return None


def disables(key: bytes) -> bool:
    """An all-zero key means signing off: SETUP_SIGNING's "off" (zero key, timestamp 0), and with any
    timestamp, since a key everyone knows authenticates nothing (and a kept zero key loads as off)."""
    return not any(key)


class SigningState(mavlink.MAVLinkSigning):
    """pymavlink's signing state plus the count of replays refused; shared by one link end's encoders
    and parsers (`share`)."""

    def __init__(self):
        super().__init__()                # link id 0: one link per process end
        self.replays = 0

    @property
    def on(self) -> bool:
        return self.secret_key is not None

    def enable(self, key: bytes, initial_timestamp: int = 0) -> None:
        """Sign everything sent; refuse what arrives unsigned (but UNSIGNED_OK) or wrongly signed."""
        self.secret_key = bytes(key)
        self.sign_outgoing = True
        self.allow_unsigned_callback = _unsigned_ok
        self.timestamp = max(self.timestamp, initial_timestamp, clock_timestamp())

    def disable(self) -> None:
        self.secret_key = None
        self.sign_outgoing = False
        self.allow_unsigned_callback = None

    def tick(self) -> None:
        """Keep our timestamp at least the wall clock (call it every second or more often)."""
        if self.secret_key is not None:
            now = clock_timestamp()
            if now > self.timestamp:
                self.timestamp = now


def _unsigned_ok(mav, msg_id: int) -> bool:
    return msg_id in UNSIGNED_OK


class MAVLink(mavlink.MAVLink):
    """pymavlink's encoder/parser with the spec's order of signature checks (see the module docstring)."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        s = self.signing
        want = hashlib.sha256(s.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(want, bytes(msgbuf[-6:])):
            return False
        low, high = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        stamp = low + (high << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = s.stream_timestamps.get(stream)
        if (stamp <= last) if last is not None else (stamp + NEW_STREAM_WINDOW < s.timestamp):
            s.replays += 1
            return False
        s.stream_timestamps[stream] = stamp
        if stamp > s.timestamp:           # we send on at least the newest genuine timestamp seen
            s.timestamp = stamp
        return True


def share(state: SigningState, *mavs: mavlink.MAVLink) -> None:
    """Let encoders / parsers of one link end use one signing state (one timestamp, one set of streams)."""
    for m in mavs:
        m.signing = state
