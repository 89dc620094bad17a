"""Zenoh settings shared by the host sessions, standalone agents, the clock and the routers: endpoints
and layered configs."""
from __future__ import annotations

import json

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def check_endpoint(endpoint: str, flag: str) -> str:
    """PROTO/HOST:PORT (tcp/127.0.0.1:7447, tls/host:7447, ...); raises ValueError naming the flag."""
    proto, sep, addr = endpoint.partition("/")
    if not sep or not proto or ":" not in addr:
        raise ValueError(f"{flag} {endpoint!r} is not of the form PROTO/HOST:PORT (e.g. {DEFAULT_ENDPOINT})")
    return endpoint


def layered_config(config_file: str | None, ours: dict[str, str]) -> zenoh.Config:
    """A zenoh.Config from a JSON5 file (any setting: TLS, mTLS, ...), then `ours` (key -> JSON5 value)
    wherever the file left Zenoh's default: what a user wrote wins, what they did not is ours."""
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    plain = zenoh.Config()
    for key, value in ours.items():
        if not config_file or conf.get_json(key) == plain.get_json(key):
            conf.insert_json5(key, value)
    return conf


def session_config(connect, config_file: str | None, lease_ms: int = 1000) -> zenoh.Config:
    """A client's settings: the file first, then ours (client mode, the endpoints, multicast scouting
    off, the lease) wherever the file left Zenoh's default."""
    ours = {"mode": '"client"', "scouting/multicast/enabled": "false", "transport/link/tx/lease": str(int(lease_ms))}
    if connect:
        ours["connect/endpoints"] = json.dumps(list(connect))
    return layered_config(config_file, ours)
