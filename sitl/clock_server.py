"""The swarm clock over Zenoh: `quadswarm clock` serves an epoch, `agent --clock zenoh` fetches it.

The clock is a queryable on `quadswarm/<swarm>/clock` answering `SwarmEpoch.to_json()`: a Zenoh get
returns it to an agent started at any time, on any host of the swarm's routers. A spawn with
`--clock zenoh` forks a child that serves its own epoch there, so standalone agents can join its
agents' clock.
"""
from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time

from quadswarm.cli import Parser, parse_args_with_config, parse_speedup, usage_error

from .neighbours import check_swarm_name
from .epoch import SwarmEpoch
from .zenoh_session import DEFAULT_ENDPOINT, check_endpoint, session_config

PROG = "quadswarm clock"
FETCH_TIMEOUT_S = 10.0


def clock_key(swarm: str) -> str:
    return f"quadswarm/{swarm}/clock"


def serve(epoch: SwarmEpoch, swarm: str, connect, zenoh_config: str | None, stop: threading.Event,
          announce=print) -> int:
    """Answer clock queries until `stop` is set; returns an exit code (1: no Zenoh session)."""
    import zenoh
    try:
        session = zenoh.open(session_config(connect, zenoh_config))
    except zenoh.ZError as exc:
        announce(f"error: the clock cannot open a Zenoh session: {str(exc).split(' at ')[0]}")
        return 1
    payload = json.dumps(epoch.to_json())
    queryable = session.declare_queryable(clock_key(swarm), lambda q: q.reply(q.key_expr, payload))
    announce(f"swarm clock of '{swarm}': epoch {epoch.unix_us} us (Unix), speedup "
             f"{'max' if math.isinf(epoch.speedup) else f'{epoch.speedup:g}'}, on {clock_key(swarm)}")
    stop.wait()
    queryable.undeclare()
    session.close()
    return 0


def fetch(swarm: str, connect, zenoh_config: str | None, timeout_s: float = FETCH_TIMEOUT_S) -> SwarmEpoch:
    """The swarm's epoch from its clock; raises ValueError when none answers within timeout_s (wall)."""
    import zenoh
    try:
        session = zenoh.open(session_config(connect, zenoh_config))
    except zenoh.ZError as exc:
        raise ValueError(f"--clock zenoh: cannot open a Zenoh session: {str(exc).split(' at ')[0]}") from None
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for reply in session.get(clock_key(swarm), timeout=1.0):
                if reply.ok is None:
                    continue
                try:
                    return SwarmEpoch.from_json(json.loads(reply.ok.payload.to_string()))
                except (ValueError, KeyError, TypeError):
                    raise ValueError(f"--clock zenoh: {clock_key(swarm)} answered something that is not a clock") \
                        from None
            time.sleep(0.2)
    finally:
        session.close()
    raise ValueError(f"--clock zenoh: no swarm clock answered on {clock_key(swarm)} within {timeout_s:g} s "
                     f"(start `quadswarm clock --swarm {swarm}` or `quadswarm spawn --clock zenoh`)")


def build_parser() -> Parser:
    p = Parser(prog=PROG, description="Serve a swarm clock (one epoch) that agents join with --clock zenoh.")
    p.add_argument("--swarm", default="local", metavar="NAME", help="the swarm's name (its keys quadswarm/NAME/...)")
    p.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT",
                   help=f"Zenoh router to connect to, repeatable (default: {DEFAULT_ENDPOINT})")
    p.add_argument("--zenoh-config", metavar="FILE", help="JSON5 file of Zenoh settings")
    p.add_argument("--speedup", default="1", metavar="S|max", help="the swarm's sim seconds per wall second")
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    a = parse_args_with_config(p, argv)
    try:
        swarm = check_swarm_name(a.swarm)
        connect = tuple(check_endpoint(e, "--zenoh-connect") for e in (a.zenoh_connect or [DEFAULT_ENDPOINT]))
        speedup = parse_speedup(a.speedup)
    except ValueError as e:
        return usage_error(PROG, str(e))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return serve(SwarmEpoch.now(speedup), swarm, connect, a.zenoh_config, stop,
                 announce=lambda s: print(f"{PROG}: {s}", file=sys.stderr, flush=True))


if __name__ == "__main__":
    sys.exit(main())
