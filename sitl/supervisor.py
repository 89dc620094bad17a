"""spawn's supervisor: the agents it forked, the helpers beside them, and what it does when one dies.

`Supervisor` owns, for one host's spawn:
- the agents, forked from the warmed-up parent (`forking`), on the board and epoch of `SpawnClock`;
  one that dies is named on stderr (sysid, pid, port, exit code or signal) and the others fly on;
  with `--restart` it is forked again after the back-off of `restart.RestartPolicy`; with
  `--exit-on-death`, or when it could not start at all (its port taken, a setting refused: a
  restart would fail alike), every agent is stopped;
- the Zenoh router the plane needs, if `--router` asks for one: forked and started again at once
  if it dies; or, if one already listens there, joined and watched: if that router goes away the
  supervisor starts its own in its place (never a plane that silently depends on a process
  nobody watches);
- the host's Zenoh session (`host_session`), which carries the board to other hosts and observers:
  forked, and started again if it dies (the agents keep clear of each other on the board meanwhile);
- the swarm clock's server (`--clock zenoh`).

`run()` loops until Ctrl-C / SIGTERM (or every agent has finished its --duration); `stop()` ends every
child: SIGTERM, STOP_GRACE_S, then SIGKILL.
"""
from __future__ import annotations

import os
import socket
import sys
import time

from . import forking
from .agent import EXIT_PORT, EXIT_SETTING
from .config import AgentConfig
from .restart import RESTART_WINDOW_S, RestartPolicy

PROG = "quadswarm spawn"
POLL_S = 0.1
WATCH_S = 1.0             # how often a joined router is checked


def say(text: str) -> None:
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)


def listening(endpoint: str) -> bool:
    """Something accepts connections on this tcp/HOST:PORT endpoint (taken for a Zenoh router to join). A
    connection, not a bind: a port a router just left may not be bindable yet (TIME_WAIT) yet listens to none."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if proto != "tcp":
        return False
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        return s.connect_ex((host.strip("[]"), int(port))) == 0


def _agent_body(cfg: AgentConfig, board):
    def body():
        from .agent import run_config
        return run_config(cfg, install_signals=False, board=board, prog=PROG, port_exit=EXIT_PORT)
    return body


class Supervisor:
    """One host's processes. clock: the `SpawnClock` (board and epoch); restarts: {sysid: the config a
    restart uses}; router: the endpoint to run or join (None: none); host: the `HostSettings` of the
    host's Zenoh session (None: no Zenoh)."""

    def __init__(self, configs, clock, restarts, policy: RestartPolicy, restart: bool, exit_on_death: bool,
                 router=None, zenoh_config=None, host=None):
        self.configs, self.clock, self.restarts, self.policy = configs, clock, restarts, policy
        self.restart, self.exit_on_death = restart, exit_on_death
        self.router, self.zenoh_config, self.host = router, zenoh_config, host
        self.live: dict[int, AgentConfig] = {}            # pid -> the agent it runs
        self.due: dict[int, float] = {}                   # sysid -> wall time its restart is due
        self.helpers: dict[int, str] = {}                 # pid -> 'router' | 'host' | 'clock'
        self.joined = False                               # the router was there already: watched, not ours
        self.died = False
        self.stopping: list[int] = []                     # signals asking us to stop
        self._next_watch = 0.0
        self.me = os.getpid()

    # ---- starting ----------------------------------------------------------------------
    def _fork_router(self) -> None:
        endpoint, config = self.router, self.zenoh_config

        def body():
            from .router import serve
            return serve([endpoint], [], config, say)
        # a session of its own is a scheduler group of its own (autogroup): a few hundred agents
        # busy on their wake-ups cannot starve the router every one of them depends on
        self.helpers[forking.fork_child(body, own_session=True)] = "router"

    def _fork_host(self) -> None:
        board, settings = self.clock.board, self.host

        def body():
            from .host_session import serve
            return serve(board, settings, say)
        self.helpers[forking.fork_child(body, own_session=True)] = "host"

    def start_helpers(self, clock_server=None) -> None:
        """The router (or the one already there, joined), the host session, the clock's server."""
        if self.router is not None:
            if listening(self.router):
                say(f"joining the Zenoh router already listening on {self.router} (watched: if it goes, "
                    "this spawn starts its own)")
                self.joined = True
            else:
                self._fork_router()
        if self.host is not None:
            self._fork_host()
        if clock_server is not None:
            self.helpers[clock_server()] = "clock"

    def _fork_agent(self, cfg: AgentConfig) -> int:
        pid = forking.fork_child(_agent_body(self.clock.prepare(cfg), self.clock.board))
        self.live[pid] = cfg
        return pid

    def start_agents(self) -> None:
        """Every slot expected first (a lockstep barrier, a service joining it, waits for them all), then
        the forks, in one frozen block (a collection per fork would spread them over seconds)."""
        for cfg in self.configs:
            self.clock.board.expect(cfg.sysid)
        with forking.frozen():
            for cfg in self.configs:
                if self.stopping:
                    break
                self._fork_agent(cfg)

    # ---- supervising -------------------------------------------------------------------
    def _watch_router(self) -> None:
        now = time.monotonic()
        if not self.joined or now < self._next_watch:
            return
        self._next_watch = now + WATCH_S
        if not listening(self.router):
            say(f"error: the Zenoh router it joined on {self.router} is gone; starting one there")
            self.joined = False
            self._fork_router()

    def _restart_due(self) -> None:
        now = time.monotonic()
        for sysid in [k for k, t in self.due.items() if t <= now]:
            del self.due[sysid]
            cfg = self.restarts[sysid]
            with forking.frozen():
                pid = self._fork_agent(cfg)
            n, e, d = cfg.start_ned
            say(f"agent sysid {sysid} restarted: pid {pid}, port {cfg.port}, on the ground at {n:.2f},{e:.2f},{d:.2f}")

    def _helper_died(self, pid: int, status: int) -> None:
        what = self.helpers.pop(pid)
        if what == "router":
            say(f"error: the Zenoh router (pid {pid}) died: {forking.describe(status)}; starting it again")
            time.sleep(0.5)
            self._fork_router()
        elif what == "host":
            say(f"error: the host's Zenoh session (pid {pid}) died: {forking.describe(status)}; starting it again")
            time.sleep(0.5)
            self._fork_host()
        else:
            say(f"error: the swarm clock's server (pid {pid}) died: {forking.describe(status)}")

    def _agent_died(self, cfg: AgentConfig, pid: int, status: int, duration: float) -> bool:
        """False: stop every agent."""
        self.clock.gone(cfg.sysid)
        if duration > 0 and os.WIFEXITED(status) and os.waitstatus_to_exitcode(status) == 0:
            return True                    # finished its --duration
        self.died = True
        what = f"error: agent sysid {cfg.sysid} (pid {pid}, port {cfg.port}) died: {forking.describe(status)}"
        if self.exit_on_death:
            say(what + "; stopping every agent (--exit-on-death)")
            return False
        if os.WIFEXITED(status) and os.waitstatus_to_exitcode(status) in (EXIT_SETTING, EXIT_PORT):
            say(what + " (it could not start: a restart would fail alike); stopping every agent")
            return False
        if not self.restart:
            say(what + f"; {len(self.live)} fly on")
            return True
        delay = self.policy.death(cfg.sysid, time.monotonic())
        if delay is None:
            say(what + f"; {self.policy.recent(cfg.sysid)} deaths in {RESTART_WINDOW_S:g} s: given up "
                       f"(--max-restarts {self.policy.max_per_window}); {len(self.live)} fly on")
            return True
        say(what + f"; restarting it in {delay:g} s")
        self.due[cfg.sysid] = time.monotonic() + delay
        return True

    def run(self, duration: float) -> None:
        """Until asked to stop, or no agent is left to run or to restart."""
        while (self.live or self.due) and not self.stopping:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                pid, status = 0, 0
            if pid == 0:
                self._restart_due()
                self._watch_router()
                time.sleep(POLL_S)
            elif pid in self.helpers:
                self._helper_died(pid, status)
            elif pid in self.live and not self._agent_died(self.live.pop(pid), pid, status, duration):
                return

    def stop(self) -> None:
        forking.stop_all([*self.live, *self.helpers])
        self.live.clear()
        self.helpers.clear()
