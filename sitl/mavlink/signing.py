"""MAVLink 2 signing on the agent: where its key comes from and is kept, and SETUP_SIGNING.

The checks themselves run in the transport's parser (udp.py, quadswarm.signing); this service
holds the key's life:

- at start the key is the flag's (--signing-key FILE, --signing-passphrase TEXT); with neither,
  the one the vehicle kept in `key_file_beside(--params)` (none there: signing off);
- SETUP_SIGNING sets a new key at once (all zero: signing off) and keeps it
  where a restarted agent will find it again: FILE for --signing-key, the file beside --params
  with no flag. A --signing-passphrase names the key for every start, so there it holds until
  the agent stops (the STATUSTEXT says so).

Replays across a restart: the spec lets a stream not seen before start up to one minute behind our
timestamp, so a restarted agent that had forgotten its streams would accept, once, a frame captured
less than a minute before it stopped. It keeps every stream's last accepted timestamp in
`streams_file` (written at most every STREAMS_SAVE_S wall s while it changes, and at exit) and
restores it at start: a known stream must go on rising. What a SIGKILL loses is the last
STREAMS_SAVE_S s, the only window left to a capture.

SETUP_SIGNING is honoured only from a trusted link: when signing is off, or when the message is
itself correctly signed; with signing on the parser has already refused any other (it is not in
quadswarm.signing.UNSIGNED_OK), so what reaches this handler is trusted.
"""
from __future__ import annotations

import os
import sys
import time

from quadswarm.signing import (SigningState, disables, key_from_flags, load_streams, read_key_file, save_streams,
                               write_key_file)

from ..autopilot import Severity
from .link_service import LinkService

KEY_SUFFIX = ".key"       # the key a vehicle keeps beside its parameter file: agent1.parm -> agent1.key
STREAMS_SUFFIX = ".streams"
STREAMS_SAVE_S = 0.5


def streams_file(key_file: str | None, params_file: str | None, sysid: int) -> str | None:
    """Where an agent keeps its signing streams: beside --params (agent1.parm -> agent1.streams), else
    beside --signing-key, per sysid (agents may share one key file); None: a passphrase alone, not kept."""
    if params_file is not None:
        return os.path.splitext(params_file)[0] + STREAMS_SUFFIX
    if key_file is not None:
        return f"{key_file}.{sysid}{STREAMS_SUFFIX}"
    return None


def key_file_beside(params_file: str) -> str:
    return os.path.splitext(params_file)[0] + KEY_SUFFIX


def startup_key(key_file: str | None, passphrase: str | None, params_file: str | None):
    """(key or None, the file SETUP_SIGNING saves to or None) for an agent's flags; ValueError."""
    key, store = key_from_flags(key_file, passphrase), key_file
    if key_file is None and passphrase is None and params_file is not None:
        store = key_file_beside(params_file)
        if os.path.exists(store):
            key = read_key_file(store, "kept signing key")
    return (None if key is None or disables(key) else key), store


class SigningService(LinkService):
    def __init__(self, host, signing: SigningState, store: str | None, streams: str | None = None):
        super().__init__(host)
        self.signing = signing
        self.store = store
        self.streams = streams
        self._saved = {}
        self._saved_wall = 0.0
        if streams is not None:
            try:
                load_streams(streams, signing)
            except ValueError as e:      # a damaged record costs the replay guard, never the vehicle
                print(f"agent: {e}; starting without it", file=sys.stderr)
            self._saved = dict(signing.stream_timestamps)

    def register(self, reg) -> None:
        reg.on_message("SETUP_SIGNING", self.on_setup)

    def on_setup(self, msg) -> None:
        key = bytes(msg.secret_key)
        off = disables(key)
        if off:
            self.signing.disable()
        else:
            self.signing.enable(key, msg.initial_timestamp)
        what = "signing off" if off else "signing key set"
        if self.store is None:
            self.host.statustext(Severity.NOTICE, f"{what} (not kept: restart restores it)")
            return
        try:
            write_key_file(self.store, key)
        except OSError as e:
            self.host.statustext(Severity.WARNING, f"{what}, save failed: {e.strerror}")
            return
        self.host.statustext(Severity.NOTICE, what)

    def tick(self) -> None:
        self.signing.tick()
        if self.streams is not None and self.signing.stream_timestamps != self._saved:
            wall = time.monotonic()
            if wall - self._saved_wall >= STREAMS_SAVE_S:
                self._saved_wall = wall
                self.save()

    def save(self) -> None:
        """Keep the streams' last timestamps now (at exit; tick does it while they change)."""
        if self.streams is None or self.signing.stream_timestamps == self._saved:
            return
        try:
            save_streams(self.streams, self.signing)
        except OSError as e:
            print(f"agent: signing streams {self.streams}: {e.strerror}", file=sys.stderr)
            self.streams = None
            return
        self._saved = dict(self.signing.stream_timestamps)
