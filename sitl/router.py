"""`quadswarm router`: a Zenoh router, so agents share neighbour data within a host and across hosts.

The eclipse-zenoh wheel runs as a router itself (no zenohd needed). Agents are Zenoh clients of
their host's router; routers of several hosts are linked by `--connect` (one router per host, each
listening on an address the others reach). Loopback by default: listening on any other
interface is an explicit `--listen`. `--zenoh-config FILE` (JSON5) passes any Zenoh setting through,
TLS and mTLS included; the flags fill in what the file leaves at Zenoh's defaults.
"""
from __future__ import annotations

import json
import signal
import threading

import zenoh

from quadswarm.cli import Parser, add_config_flag, parse_args_with_config

from .zenoh_session import DEFAULT_ENDPOINT, check_endpoint, layered_config


def router_config(listen: list[str], connect: list[str], config_file: str | None = None) -> zenoh.Config:
    """The router's settings: the file first, then the flags where the file left Zenoh's default."""
    ours = {"mode": '"router"', "listen/endpoints": json.dumps(listen), "scouting/multicast/enabled": "false"}
    if connect:
        ours["connect/endpoints"] = json.dumps(connect)
    return layered_config(config_file, ours)


def endpoints_in_force(conf: zenoh.Config, key: str) -> list[str]:
    """The endpoints a router config holds at `key` (listen/endpoints, connect/endpoints): a list, or
    Zenoh's per-mode form {"router": [...], ...}."""
    value = json.loads(conf.get_json(key))
    return list(value.get("router", [])) if isinstance(value, dict) else list(value or [])


def serve(listen: list[str], connect: list[str], config_file: str | None, announce=print) -> int:
    """Run a router until SIGINT / SIGTERM; returns an exit code (1: it could not start)."""
    conf = router_config(listen, connect, config_file)
    # what it says is what is in force: a --zenoh-config file's endpoints win over the flags' defaults
    listen, connect = endpoints_in_force(conf, "listen/endpoints"), endpoints_in_force(conf, "connect/endpoints")
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        announce(f"quadswarm router: cannot start: {str(exc).split(' at ')[0]}")
        return 1
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    announce(f"zenoh router {session.zid()} listening on {', '.join(listen)}"
             + (f", linked to {', '.join(connect)}" if connect else ""))
    stop.wait()
    session.close()
    return 0


def build_parser() -> Parser:
    p = Parser(prog="quadswarm router", description="A Zenoh router for the swarm's neighbour plane.")
    add_config_flag(p)
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"endpoint to listen on, repeatable (default: {DEFAULT_ENDPOINT})")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another host's router to link with, repeatable")
    p.add_argument("--zenoh-config", metavar="FILE", help="JSON5 file of Zenoh settings (TLS, mTLS, ...)")
    return p


def check_args(a) -> list[str]:
    """The endpoints to listen on, from parsed flags, without starting anything (the docker test checks
    compose.yaml's command lines with it). Raises ValueError naming the flag."""
    listen = a.listen or [DEFAULT_ENDPOINT]
    for endpoint in listen:
        check_endpoint(endpoint, "--listen")
    for endpoint in a.connect:
        check_endpoint(endpoint, "--connect")
    if a.zenoh_config:
        try:
            open(a.zenoh_config, encoding="utf-8").close()
        except OSError as e:
            raise ValueError(f"--zenoh-config {a.zenoh_config}: {e.strerror}") from None
    return listen


def main(argv: list[str]) -> int:
    parser = build_parser()
    args = parse_args_with_config(parser, argv)
    try:
        listen = check_args(args)
    except ValueError as e:
        parser.error(str(e))
    return serve(listen, args.connect, args.zenoh_config, lambda text: print(text, flush=True))
