"""`quadswarm router`: a Zenoh router, so agents on several hosts share neighbour data.

The eclipse-zenoh wheel runs as a router itself (no zenohd needed). Loopback by default;
listening on another interface is an explicit --listen.
"""
from __future__ import annotations

import json
import signal
import threading

from quadswarm.cli import Parser

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def router_config(listen: list[str], connect: list[str]):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def main(argv: list[str]) -> int:
    parser = Parser(prog="quadswarm router", description=__doc__)
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help=f"zenoh endpoint to listen on, repeatable (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="another router to peer with, repeatable (multi-host)")
    args = parser.parse_args(argv)
    listen = args.listen or [DEFAULT_ENDPOINT]
    for endpoint in listen + args.connect:
        if "/" not in endpoint:
            parser.error(f"endpoint {endpoint!r} is not of the form PROTO/HOST:PORT (e.g. {DEFAULT_ENDPOINT})")
    import zenoh

    try:
        session = zenoh.open(router_config(listen, args.connect))
    except zenoh.ZError as exc:
        parser.exit(1, f"quadswarm router: cannot start: {exc}\n")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"zenoh router {session.zid()} listening on {', '.join(listen)}", flush=True)
    stop.wait()
    session.close()
    return 0
