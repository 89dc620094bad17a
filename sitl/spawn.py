"""`quadswarm spawn`: N agent processes from one command.

The parent imports everything an agent needs once (numpy, the JIT kernel with its compiled
code warmed up, pymavlink's dialect, the autopilot), freezes the garbage collector's view of
those objects (``gc.freeze()``) and then ``os.fork()``s each agent. The children share the
parent's pages copy-on-write, so N agents cost one import and start in milliseconds each.
The parent opens no sockets before forking (children inherit nothing but stdio); each child
binds its own UDP socket.

Before the agents it forks a Zenoh router (`--router`, default tcp/127.0.0.1:7447) for their
neighbour plane, unless one already listens there (then they join it) or `--zenoh-connect`
points them elsewhere; a router that dies is started again. The parent never opens a Zenoh
session itself: Zenoh's threads must not exist when it forks.

The parent prints a table (sysid, port, start), then supervises. Ctrl-C / SIGTERM: every agent
gets SIGTERM, has 5 s to stop, then SIGKILL. An agent that dies on its own is named on stderr
(sysid, pid, port, exit code or signal) and the others fly on; with `--restart` it is forked
again with the same sysid and port, on the ground at its start point (or where `--restart-at`
puts it), after the back-off of sitl.restart (crash loops are given up); `--exit-on-death` stops
every agent instead, and so does an agent that cannot start (its port taken). The exit code
says whether any agent died (1) or none (0). Children
ignore SIGINT (a terminal's Ctrl-C goes to the whole process group; the parent decides) and
ask the kernel for SIGTERM if the parent dies (PR_SET_PDEATHSIG), so none outlives it.
"""
from __future__ import annotations

import contextlib
import errno
import gc
import math
import os
import signal
import socket
import stat
import sys
import time
from dataclasses import replace

from quadswarm.cli import Parser, add_config_flag, parse_args_with_config, parse_speedup, parse_triple, usage_error

from .agent import single_threaded_numerics
from .config import (AgentConfig, add_network_flags, add_origin_flag, add_time_flags, add_zenoh_flags, check_time,
                     parse_origin, parse_outs, parse_zenoh)
from .config import add_signing_flags, parse_signing
from .restart import RESTART_WINDOW_S, RestartPolicy
from .spawn_clock import SpawnClock, add_clock_flags
from .zenoh_session import DEFAULT_ENDPOINT, check_endpoint

PROG = "quadswarm spawn"
STOP_GRACE_S = 5.0
# an agent's exit codes for a setting it refused (2) or a port it cannot listen on (3): it never flew
START_ERRORS = (2, 3)


def build_parser() -> Parser:
    p = Parser(prog=PROG, description="Run N simulated vehicles (one process each) with a status table.")
    add_config_flag(p)
    g = p.add_argument_group("swarm")
    g.add_argument("--count", type=int, required=True, help="number of agents, 1..250 (sysids 1..N)")
    g.add_argument("--layout", default="line",
                   help="start positions: line (east), circle, grid, or a FILE of 'N,E[,D]' lines")
    g.add_argument("--spacing", type=float, default=2.0, help="distance between neighbours, m")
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
    g.add_argument("--router", default=DEFAULT_ENDPOINT, metavar="ENDPOINT",
                   help="start a Zenoh router here for the agents (or join one already listening); "
                        "'none' for none; not started when the agents are pointed at another router")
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


def _listening(endpoint: str) -> bool:
    """Something already listens on this tcp/HOST:PORT endpoint (taken for a Zenoh router to join)."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if proto != "tcp":
        return False
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host.strip("[]"), int(port)))
        except OSError as e:
            return e.errno == errno.EADDRINUSE
    return False


def fork_helper(body, own_session: bool = False) -> int:
    """Fork one of the swarm's helper processes (the Zenoh router, the clock server); returns its pid.
    The child ignores Ctrl-C (the parent stops it), closes every inherited socket, dies with the parent,
    and exits with body()'s code (1 if it raises)."""
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if own_session:
            os.setsid()
        _close_inherited_sockets()
        _set_pdeathsig()
        if os.getppid() != parent:                # the parent died between fork and prctl
            os._exit(1)
        code = body()
    finally:
        os._exit(code)


def _fork_router(endpoint: str, zenoh_config: str | None) -> int:
    def body():
        from .router import serve
        return serve([endpoint], [], zenoh_config, _say)
    # a session of its own is a scheduler group of its own (autogroup): a few hundred agents
    # busy on their wake-ups cannot starve the router every one of them depends on
    return fork_helper(body, own_session=True)


def layout_positions(layout: str, count: int, spacing: float) -> list[tuple[float, float, float]]:
    """Start positions (N, E, D) for sysids 1..count. Raises ValueError."""
    if layout == "line":
        return [(0.0, k * spacing, 0.0) for k in range(count)]
    if layout == "circle":
        if count == 1:
            return [(0.0, 0.0, 0.0)]
        r = spacing / (2.0 * math.sin(math.pi / count))
        return [(r * math.cos(2 * math.pi * k / count), r * math.sin(2 * math.pi * k / count), 0.0)
                for k in range(count)]
    if layout == "grid":
        cols = math.ceil(math.sqrt(count))
        return [((k // cols) * spacing, (k % cols) * spacing, 0.0) for k in range(count)]
    try:
        with open(layout, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise ValueError(f"--layout must be line, circle, grid or a readable file: {layout}: "
                         f"{e.strerror}") from None
    pos = []
    for i, line in enumerate(lines, 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) == 2:
            parts.append("0")
        if len(parts) != 3:
            raise ValueError(f"{layout}:{i}: expected N,E[,D]")
        pos.append(parse_triple(",".join(parts), f"{layout}:{i}"))
    if len(pos) < count:
        raise ValueError(f"{layout}: {len(pos)} positions for --count {count}")
    return pos[:count]


def warm_up() -> None:
    """Import and JIT everything an agent touches, so forked children inherit it compiled."""
    from . import agent  # noqa: F401 - imports every MAVLink service and the autopilot's rooms
    from .autopilot import Autopilot
    from .vehicle import Vehicle
    v = Vehicle(pos_ned=(0.0, 0.0, 0.0))
    ap = Autopilot(v)
    ap.arm()
    ap.takeoff(1.0)
    for _ in range(60):
        ap.update(0.02)
        v.advance(0.02)
        ap.post()
        v.vel_ned, v.power_w, v.volts, v.euler, v.rates_body  # noqa: B018 - compile the read-outs too


def _set_pdeathsig(sig: int = signal.SIGTERM) -> None:
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, sig, 0, 0, 0)     # PR_SET_PDEATHSIG
    except Exception:
        pass


def _close_inherited_sockets() -> None:
    """Close every socket fd the child inherited. The parent holds no Python socket objects when it
    forks, so these are fds it was handed from outside or that a native library owns (e.g. a zenoh
    session the parent opens): an agent must not keep them open or use them."""
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return
    for name in fds:
        fd = int(name)
        if fd <= 2:
            continue
        try:
            if stat.S_ISSOCK(os.fstat(fd).st_mode):
                os.close(fd)
        except OSError:
            pass


def _child(cfg: AgentConfig, parent_pid: int, board) -> None:
    """Runs in the forked child; never returns."""
    code = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _close_inherited_sockets()
        _set_pdeathsig()
        if os.getppid() != parent_pid:            # the parent died between fork and prctl
            os._exit(1)
        from .agent import Agent
        agent = Agent(cfg, board=board)

        def stop(signum, frame):
            agent.running = False
        signal.signal(signal.SIGTERM, stop)
        try:
            agent.run()
        finally:
            agent.close()
        code = 0
    except OSError as e:
        print(f"{PROG}: error: agent sysid {cfg.sysid}: cannot listen on {cfg.bind}:{cfg.port}: "
              f"{e.strerror or e}", file=sys.stderr)
        code = 3
    except ValueError as e:
        print(f"{PROG}: error: agent sysid {cfg.sysid}: {e}", file=sys.stderr)
        code = 2
    except BaseException as e:  # noqa: BLE001 - report, never unwind into the parent's code
        print(f"{PROG}: error: agent sysid {cfg.sysid}: {type(e).__name__}: {e}", file=sys.stderr)
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _describe(status: int) -> str:
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = str(sig)
        return f"killed by {name}"
    return f"exit code {os.waitstatus_to_exitcode(status)}"


def configs_from_args(a) -> tuple[list[AgentConfig], str | None]:
    """Every agent's config and the router endpoint to start (None: none) from parsed flags, without
    starting anything (the docker test checks compose.yaml's command lines with it). Raises ValueError."""
    if not 1 <= a.count <= 250:
        raise ValueError(f"--count must be 1..250, got {a.count}")
    if not 1 <= a.base_port <= 65535 - a.count + 1:
        raise ValueError(f"--base-port {a.base_port}: ports base..base+{a.count - 1} must be 1..65535")
    if not (math.isfinite(a.spacing) and 0.1 <= a.spacing <= 1000):
        raise ValueError(f"--spacing must be 0.1..1000 m, got {a.spacing}")
    speedup = parse_speedup(a.speedup)
    origin = parse_origin(a.origin)
    starts = layout_positions(a.layout, a.count, a.spacing)
    outs = parse_outs(a.out, resolve=False)
    check_time(a)
    swarm, connect, zenoh_config = parse_zenoh(a)
    router = None if a.zenoh_connect or a.router.strip().lower() == "none" else check_endpoint(a.router, "--router")
    if router is not None:
        connect = (router,)
    if a.params_dir and not os.path.isdir(a.params_dir):
        raise ValueError(f"--params-dir {a.params_dir}: not a directory")
    key_file, passphrase = parse_signing(a)
    bind = "0.0.0.0" if a.listen_all else a.bind
    configs = [AgentConfig(sysid=k, base_port=a.base_port, bind=bind, outs=outs, start_ned=starts[k - 1],
                           origin=origin, speedup=speedup,
                           params_file=os.path.join(a.params_dir, f"agent{k}.parm") if a.params_dir else None,
                           wake_ms=a.wake_ms, duration=a.duration, swarm=swarm, zenoh_connect=connect,
                           zenoh_config=zenoh_config, signing_key_file=key_file, signing_passphrase=passphrase)
               for k in range(1, a.count + 1)]
    if a.restart and a.exit_on_death:
        raise ValueError("--restart and --exit-on-death exclude each other")
    return configs, router


def restart_configs(a, configs: list) -> dict:
    """{sysid: the config it is restarted with}: the same one, standing where --restart-at says.
    Raises ValueError."""
    RestartPolicy(a.max_restarts)             # validates --max-restarts
    if a.restart_at == "start":
        return {c.sysid: c for c in configs}
    try:
        pads = layout_positions(a.restart_at, a.count, a.spacing)
    except ValueError as e:
        raise ValueError(f"--restart-at: {e}".replace("--layout must", "must")) from None
    return {c.sysid: replace(c, start_ned=pad) for c, pad in zip(configs, pads)}


def main(argv: list[str] | None = None) -> int:
    single_threaded_numerics()
    parser = build_parser()
    a = parse_args_with_config(parser, argv)
    try:
        configs, router = configs_from_args(a)
        if a.clock == "zenoh" and not configs[0].zenoh_connect:
            raise ValueError("--clock zenoh serves the clock over Zenoh: it needs --router or --zenoh-connect")
        clock = SpawnClock(len(configs), configs[0].speedup, a.lockstep, a.board, a.lockstep_gcs)
        restarts = restart_configs(a, configs)
    except ValueError as e:
        return usage_error(PROG, str(e))
    first = configs[0]
    speedup, outs, swarm, connect, zenoh_config = (first.speedup, first.outs, first.swarm, first.zenoh_connect,
                                                   first.zenoh_config)

    warm_up()
    stop_requested = []

    def on_signal(signum, frame):
        stop_requested.append(signum)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    router_pid = None
    if router is not None:
        if _listening(router):
            print(f"{PROG}: joining the Zenoh router already listening on {router}", file=sys.stderr, flush=True)
            router = None
        else:
            router_pid = _fork_router(router, zenoh_config)
    live: dict[int, AgentConfig] = {}
    me = os.getpid()
    clock.start()
    clock_pid = clock.serve_over_zenoh(swarm, connect, zenoh_config) if a.clock == "zenoh" and connect else None
    with _frozen():
        for cfg in configs:
            if stop_requested:
                break
            live[_fork_agent(clock.prepare(cfg), me, clock.board)] = cfg

    if not a.quiet:
        print(f"{'sysid':>5}  {'port':>5}  {'pid':>7}  start N,E,D (m)")
        for pid, cfg in live.items():
            n, e, d = cfg.start_ned
            print(f"{cfg.sysid:>5}  {cfg.port:>5}  {pid:>7}  {n:.2f},{e:.2f},{d:.2f}")
        sp = "max" if math.isinf(speedup) else f"{speedup:g}"
        plane = f"swarm '{swarm}' on {', '.join(connect)}" if connect else "no neighbour plane"
        print(f"{PROG}: {len(live)} agents, speedup {sp}, streaming to {', '.join(outs) or 'no --out'}, "
              f"{plane}; Ctrl-C to stop", flush=True)

    policy = RestartPolicy(a.max_restarts)
    due: dict[int, float] = {}            # sysid -> wall time its restart is due
    died = False
    try:
        while (live or due) and not stop_requested:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                pid, status = 0, 0
            if pid == 0:
                now = time.monotonic()
                for sysid in [k for k, t in due.items() if t <= now]:
                    del due[sysid]
                    cfg = restarts[sysid]
                    with _frozen():
                        pid = _fork_agent(clock.prepare(cfg), me, clock.board)
                    live[pid] = cfg
                    n, e, d = cfg.start_ned
                    _say(f"agent sysid {sysid} restarted: pid {pid}, port {cfg.port}, on the ground at "
                         f"{n:.2f},{e:.2f},{d:.2f}")
                time.sleep(0.1)
                continue
            if pid == router_pid:
                _say(f"error: the Zenoh router (pid {pid}) died: {_describe(status)}; starting it again")
                time.sleep(0.5)
                router_pid = _fork_router(router, zenoh_config)
                continue
            cfg = live.pop(pid, None)
            if cfg is None:
                continue
            clock.gone(cfg.sysid)
            if a.duration > 0 and os.WIFEXITED(status) and os.waitstatus_to_exitcode(status) == 0:
                continue                    # finished its --duration
            died = True
            what = f"error: agent sysid {cfg.sysid} (pid {pid}, port {cfg.port}) died: {_describe(status)}"
            if a.exit_on_death:
                _say(what + "; stopping every agent (--exit-on-death)")
                break
            if os.WIFEXITED(status) and os.waitstatus_to_exitcode(status) in START_ERRORS:
                _say(what + " (it could not start: a restart would fail alike); stopping every agent")
                break
            if not a.restart:
                _say(what + f"; {len(live)} fly on")
                continue
            delay = policy.death(cfg.sysid, time.monotonic())
            if delay is None:
                _say(what + f"; {policy.recent(cfg.sysid)} deaths in {RESTART_WINDOW_S:g} s: given up "
                            f"(--max-restarts {a.max_restarts}); {len(live)} fly on")
                continue
            _say(what + f"; restarting it in {delay:g} s")
            due[cfg.sysid] = time.monotonic() + delay
    finally:
        for pid in (router_pid, clock_pid):
            if pid is not None:
                live[pid] = None
        _stop_all(live)
        clock.close()
    return 1 if died else 0


def _say(text: str) -> None:
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)


@contextlib.contextmanager
def _frozen():
    """Fork agents in here: the warmed-up objects are frozen, so the children's garbage collectors
    leave their pages shared."""
    sys.stdout.flush()
    sys.stderr.flush()
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _fork_agent(cfg: AgentConfig, parent_pid: int, board) -> int:
    """Fork one agent on the swarm's board (the child never returns); its pid."""
    pid = os.fork()
    if pid == 0:
        _child(cfg, parent_pid, board)
    return pid


def _stop_all(live: dict) -> None:
    for pid in live:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + STOP_GRACE_S
    while live and time.monotonic() < deadline:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            live.clear()
            break
        if pid == 0:
            time.sleep(0.05)
        else:
            live.pop(pid, None)
    for pid in list(live):
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
        live.pop(pid, None)


if __name__ == "__main__":
    sys.exit(main())
