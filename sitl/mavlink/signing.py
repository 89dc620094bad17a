"""MAVLink 2 signing on the agent: where its key comes from and is kept, and SETUP_SIGNING.

The checks themselves run in the transport's parser (udp.py, quadswarm.signing); this service
holds the key's life:

- at start the key is the flag's (--signing-key FILE, --signing-passphrase TEXT); with neither,
  the one the vehicle kept in `key_file_beside(--params)` (none there: signing off);
- SETUP_SIGNING sets a new key at once (all zero: signing off) and keeps it
  where a restarted agent will find it again: FILE for --signing-key, the file beside --params
  with no flag. A --signing-passphrase names the key for every start, so there it holds until
  the agent stops (the STATUSTEXT says so).

SETUP_SIGNING is honoured only from a trusted link: when signing is off, or when the message is
itself correctly signed; with signing on the parser has already refused any other (it is not in
quadswarm.signing.UNSIGNED_OK), so what reaches this handler is trusted.
"""
from __future__ import annotations

import os

from quadswarm.signing import SigningState, disables, key_from_flags, read_key_file, write_key_file

from ..autopilot import Severity
from .service import Service

KEY_SUFFIX = ".key"       # the key a vehicle keeps beside its parameter file: agent1.parm -> agent1.key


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


class SigningService(Service):
    def __init__(self, host, signing: SigningState, store: str | None):
        super().__init__(host)
        self.signing = signing
        self.store = store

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
