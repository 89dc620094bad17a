"""`quadswarm spawn`: N agent processes of one host from one command: its command line.

The parent imports everything an agent needs once (numpy, the JIT kernel and the board query
compiled, pymavlink's dialect, the autopilot: `warmup`), freezes the garbage collector's view of
those objects and then forks each agent (`forking`). The children share the parent's pages
copy-on-write, so N agents cost one import and start in milliseconds each. The parent opens no
sockets before forking (children inherit nothing but stdio); each child binds its own UDP socket.

The agents meet at the host's board (`quadswarm.board`), which the parent maps before it forks:
each writes its slot and reads its neighbours there, every wake-up. Unless `--zenoh-connect none`,
the parent also forks the host's one Zenoh session (`host_session`), which carries the board to
other hosts and to observers, and, unless `--router none` or `--zenoh-connect` points elsewhere, a
Zenoh router for it (or joins one already listening there, and watches it). The parent never opens
a Zenoh session itself: Zenoh's threads must not exist when it forks. What happens when a child
dies is the supervisor's (`supervisor.Supervisor`).

The parent prints a table (sysid, port, start), then supervises. Ctrl-C / SIGTERM: every child
gets SIGTERM, has STOP_GRACE_S to stop, then SIGKILL. The exit code says whether any agent died (1)
or none (0). A second host of the same swarm runs a spawn of its own with `--first-sysid` (its
sysids, and so its ports, follow the first host's) and `--offset` (its layout beside the first's).
"""
from __future__ import annotations

import math
import os
import signal
import sys
from dataclasses import replace

from quadswarm.board import MAX_SYSID
from quadswarm.cli import Parser, add_config_flag, parse_args_with_config, parse_speedup, parse_triple, usage_error

from .agent import single_threaded_numerics
from .config import (AgentConfig, add_network_flags, add_origin_flag, add_signing_flags, add_time_flags,
                     add_zenoh_flags, check_time, parse_origin, parse_outs, parse_signing, parse_zenoh)
from .host_session import HostSettings
from .layouts import layout_positions
from .restart import RESTART_WINDOW_S, RestartPolicy
from .spawn_clock import SpawnClock, add_clock_flags
from .supervisor import PROG, Supervisor, say
from .warmup import warm_up
from .zenoh_session import DEFAULT_ENDPOINT, check_endpoint


def build_parser() -> Parser:
    p = Parser(prog=PROG, description="Run N simulated vehicles (one process each) with a status table.")
    add_config_flag(p)
    g = p.add_argument_group("swarm")
    g.add_argument("--count", type=int, required=True, help="number of agents, 1..250")
    g.add_argument("--first-sysid", type=int, default=1, metavar="K",
                   help="sysid of the first agent: sysids K..K+count-1, ports base-port+K-1.. (a second host "
                        "of one swarm takes the sysids after the first host's)")
    g.add_argument("--layout", default="line",
                   help="start positions: line (east), circle, grid, or a FILE of 'N,E[,D]' lines")
    g.add_argument("--spacing", type=float, default=2.0, help="distance between neighbours, m")
    g.add_argument("--offset", default="0,0,0", metavar="N,E,D",
                   help="shift every start position by this much, m (a second host's layout beside the first's)")
    add_network_flags(p.add_argument_group("network"))
    add_signing_flags(p.add_argument_group("security (MAVLink 2 signing, every agent)"))
    g = p.add_argument_group("vehicles")
    add_origin_flag(g)
    g.add_argument("--params-dir", metavar="DIR", help="each agent loads/saves DIR/agent<K>.parm")
    g = p.add_argument_group("time")
    add_time_flags(g)
    add_clock_flags(g)
    g = p.add_argument_group("neighbour plane (Zenoh)")
    add_zenoh_flags(g)
    g.add_argument("--router", metavar="ENDPOINT",
                   help=f"run a Zenoh router here for the host's session, or join one already listening (and "
                        f"watch it: if it goes, start one); 'none' for none (default: {DEFAULT_ENDPOINT}, "
                        "unless --zenoh-connect points elsewhere)")
    g = p.add_argument_group("supervision")
    g.add_argument("--restart", action="store_true",
                   help="start an agent that died again (same sysid and port, on the ground)")
    g.add_argument("--restart-at", default="start", metavar="start|LAYOUT",
                   help="where a restarted agent stands: its start point, or its place in a layout of the "
                        "start layout's kinds (line, circle, grid, FILE of N,E[,D] lines), spaced as that")
    g.add_argument("--max-restarts", type=int, default=5,
                   help=f"restarts of one agent per {RESTART_WINDOW_S:g} wall s before it is given up "
                        "(each waits twice as long as the one before, from 0.5 s)")
    g.add_argument("--exit-on-death", action="store_true", help="an agent that dies stops them all (exit 1)")
    p.add_argument_group("output").add_argument("--quiet", action="store_true", help="no table")
    return p


def _router_and_connect(a, connect: tuple) -> tuple[str | None, tuple]:
    """(the router spawn runs or joins, or None; the endpoints its host session connects to)."""
    given = a.router.strip() if a.router is not None else None
    if given is not None and given.lower() == "none":
        return None, connect
    if given is None:                          # the default: a router on loopback, unless pointed elsewhere
        return (None, connect) if a.zenoh_connect else (DEFAULT_ENDPOINT, (DEFAULT_ENDPOINT,))
    router = check_endpoint(given, "--router")
    if not connect:
        raise ValueError(f"--router {router} starts a router that nothing joins: --zenoh-connect none turns Zenoh off")
    return router, connect if a.zenoh_connect else (router,)


def configs_from_args(a) -> tuple[list[AgentConfig], str | None]:
    """Every agent's config and the router endpoint to run or join (None: none) from parsed flags, without
    starting anything (the docker test checks compose.yaml's command lines with it). Raises ValueError."""
    if not 1 <= a.count <= MAX_SYSID:
        raise ValueError(f"--count must be 1..{MAX_SYSID}, got {a.count}")
    first, last = a.first_sysid, a.first_sysid + a.count - 1
    if not 1 <= first or last > MAX_SYSID:
        raise ValueError(f"--first-sysid {first} with --count {a.count}: sysids {first}..{last} must lie in 1..{MAX_SYSID}")
    if not 1 <= a.base_port + first - 1 <= a.base_port + last - 1 <= 65535:
        raise ValueError(f"--base-port {a.base_port}: ports {a.base_port + first - 1}..{a.base_port + last - 1} "
                         "must be 1..65535")
    if not (math.isfinite(a.spacing) and 0.1 <= a.spacing <= 1000):
        raise ValueError(f"--spacing must be 0.1..1000 m, got {a.spacing}")
    speedup = parse_speedup(a.speedup)
    origin = parse_origin(a.origin)
    starts = layout_positions(a.layout, a.count, a.spacing, _offset(a))
    outs = parse_outs(a.out, resolve=False)
    check_time(a)
    swarm, connect, zenoh_config = parse_zenoh(a)
    router, connect = _router_and_connect(a, connect)
    if a.params_dir and not os.path.isdir(a.params_dir):
        raise ValueError(f"--params-dir {a.params_dir}: not a directory")
    key_file, passphrase = parse_signing(a)
    bind = "0.0.0.0" if a.listen_all else a.bind
    configs = [AgentConfig(sysid=k, base_port=a.base_port, bind=bind, outs=outs, start_ned=starts[k - first],
                           origin=origin, speedup=speedup,
                           params_file=os.path.join(a.params_dir, f"agent{k}.parm") if a.params_dir else None,
                           wake_ms=a.wake_ms, duration=a.duration, swarm=swarm, zenoh_connect=connect,
                           zenoh_config=zenoh_config, signing_key_file=key_file, signing_passphrase=passphrase)
               for k in range(first, last + 1)]
    if a.restart and a.exit_on_death:
        raise ValueError("--restart and --exit-on-death exclude each other")
    return configs, router


def _offset(a) -> tuple[float, float, float]:
    offset = parse_triple(a.offset, "--offset")
    if max(map(abs, offset)) > 10_000:
        raise ValueError("--offset must be within 10 km")
    return offset


def restart_configs(a, configs: list) -> dict:
    """{sysid: the config it is restarted with}: the same one, standing where --restart-at says.
    Raises ValueError."""
    RestartPolicy(a.max_restarts)             # validates --max-restarts
    if a.restart_at == "start":
        return {c.sysid: c for c in configs}
    try:
        pads = layout_positions(a.restart_at, a.count, a.spacing, _offset(a))
    except ValueError as e:
        raise ValueError(f"--restart-at: {e}".replace("--layout must", "must")) from None
    return {c.sysid: replace(c, start_ned=pad) for c, pad in zip(configs, pads)}


def main(argv: list[str] | None = None) -> int:
    single_threaded_numerics()
    parser = build_parser()
    a = parse_args_with_config(parser, argv)
    try:
        configs, router = configs_from_args(a)
        first = configs[0]
        if a.clock == "zenoh" and not first.zenoh_connect:
            raise ValueError("--clock zenoh serves the clock over Zenoh: it needs --router or --zenoh-connect")
        clock = SpawnClock(len(configs), first.speedup, a.lockstep, a.board, a.lockstep_gcs, first.sysid)
        restarts = restart_configs(a, configs)
    except ValueError as e:
        return usage_error(PROG, str(e))
    speedup, outs, swarm, connect, zenoh_config = (first.speedup, first.outs, first.swarm, first.zenoh_connect,
                                                   first.zenoh_config)
    host = HostSettings(swarm, connect, zenoh_config, speedup) if connect else None
    sup = Supervisor(configs, clock, restarts, RestartPolicy(a.max_restarts), a.restart, a.exit_on_death, router,
                     zenoh_config, host)

    warm_up()

    def on_signal(signum, frame):
        sup.stopping.append(signum)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    try:
        try:
            which = clock.start(join=(swarm, connect, zenoh_config) if a.clock == "zenoh" else None)
        except ValueError as e:
            return usage_error(PROG, str(e))
        if a.clock == "zenoh":
            say(f"on {which}")
        sup.start_helpers(clock_server=(lambda: clock.serve_over_zenoh(swarm, connect, zenoh_config, say))
                          if a.clock == "zenoh" else None)
        sup.start_agents()
        if not a.quiet:
            print(f"{'sysid':>5}  {'port':>5}  {'pid':>7}  start N,E,D (m)")
            for pid, cfg in sup.live.items():
                n, e, d = cfg.start_ned
                print(f"{cfg.sysid:>5}  {cfg.port:>5}  {pid:>7}  {n:.2f},{e:.2f},{d:.2f}")
            sp = "max" if math.isinf(speedup) else f"{speedup:g}"
            plane = (f"swarm '{swarm}' on {', '.join(connect)}" if connect
                     else "no Zenoh (the agents meet on this host's board only)")
            print(f"{PROG}: {len(sup.live)} agents, sysids {first.sysid}..{configs[-1].sysid}, speedup {sp}, streaming "
                  f"to {', '.join(outs) or 'no --out'}, {plane}; Ctrl-C to stop", flush=True)
        sup.run(a.duration)
    finally:
        sup.stop()
        clock.close()
    return 1 if sup.died else 0


if __name__ == "__main__":
    sys.exit(main())
