"""spawn's side of the swarm clock: one epoch and one board for every agent it forks.

`SpawnClock` takes the epoch just before the first fork, maps the board (`quadswarm.board`) every child
inherits, marks each slot expected before its agent starts (so a lockstep barrier waits for late
forks instead of racing ahead), and frees a dead agent's slot. With `--clock zenoh` it first asks
the swarm's clock (`clock_server.py`) for the epoch, so a second host's spawn runs on the first's,
and takes its own only if none answers within JOIN_TIMEOUT_S; then it forks a child that serves the
epoch in force to standalone agents and later hosts.
"""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import threading

from quadswarm.board import Board

from .config import AgentConfig
from .forking import fork_child
from .epoch import SwarmEpoch

JOIN_TIMEOUT_S = 3.0     # wall s a spawn asks the swarm clock before it takes an epoch of its own


def add_clock_flags(g) -> None:
    g.add_argument("--lockstep", action="store_true",
                   help="no agent advances past the slowest live one (a shared-memory barrier; a stalled agent "
                        "is dropped after 1 s of wall time); with --speedup max the swarm runs as fast as its slowest")
    g.add_argument("--board", metavar="FILE",
                   help="keep the agents' shared board in this file (e.g. /dev/shm/swarm.board) for tools to read: "
                        "each agent's sim time, position and liveness (without it: anonymous memory)")
    g.add_argument("--lockstep-gcs", action="store_true",
                   help="with --lockstep and --board FILE: the agents wait at sim 0 (up to 60 wall s) for "
                        "`quadswarm gcs --lockstep FILE`, which then steps with them: the same run gives the same CSV")


class SpawnClock:
    def __init__(self, count: int, speedup: float, lockstep: bool, board_path: str | None, lockstep_gcs=False,
                 first: int = 1):
        if lockstep_gcs and not (lockstep and board_path):
            raise ValueError("--lockstep-gcs needs --lockstep and --board FILE (the service opens the board)")
        try:
            self.board = Board(count, board_path, first)
        except OSError as e:
            raise ValueError(f"--board {board_path}: {e.strerror}") from None
        if lockstep_gcs:
            self.board.expect_service()
        self.lockstep = lockstep
        self.epoch = None
        self.speedup = speedup

    def start(self, join=None) -> str:
        """The epoch, just before the first fork: the swarm clock's, if join = (swarm, connect, zenoh config)
        and it answers, else now. Says which (for the log); ValueError if the clock runs at another speedup."""
        found = _fetch_in_child(*join) if join else None
        if found is None:
            self.epoch = SwarmEpoch.now(self.speedup)
            return "its own epoch"
        if found.speedup != self.speedup:
            raise ValueError(f"the swarm clock runs at speedup {found.speedup:g}, this spawn at {self.speedup:g}: "
                             f"give --speedup {found.speedup:g}")
        self.epoch = found
        return f"the swarm clock's epoch ({found.unix_us} us, Unix)"

    def prepare(self, cfg: AgentConfig) -> AgentConfig:
        """The config a child runs: on the spawn's epoch, in lockstep if asked; its slot expected."""
        self.board.expect(cfg.sysid)
        return dataclasses.replace(cfg, clock="local", epoch=self.epoch, lockstep=self.lockstep)

    def gone(self, sysid: int) -> None:
        self.board.clear(sysid)

    def serve_over_zenoh(self, swarm: str, connect, zenoh_config: str | None, announce) -> int:
        """Fork the child that answers quadswarm/<swarm>/clock with this epoch; returns its pid."""
        def body():
            from .clock_server import serve
            stop = threading.Event()
            signal.signal(signal.SIGTERM, lambda *_: stop.set())
            return serve(self.epoch, swarm, connect, zenoh_config, stop, announce)
        return fork_child(body)

    def close(self) -> None:
        self.board.close()


def _fetch_in_child(swarm: str, connect, zenoh_config) -> SwarmEpoch | None:
    """The swarm clock's epoch, asked by a child (the spawn parent must not start Zenoh's threads before it
    forks); None if none answers within JOIN_TIMEOUT_S."""
    r, w = os.pipe()

    def body():
        from .clock_server import fetch
        os.close(r)
        try:
            doc = json.dumps(fetch(swarm, connect, zenoh_config, JOIN_TIMEOUT_S).to_json())
        except ValueError:
            doc = ""
        os.write(w, doc.encode())
        return 0
    pid = fork_child(body)
    os.close(w)
    with os.fdopen(r, "rb") as f:
        text = f.read().decode()
    os.waitpid(pid, 0)
    return SwarmEpoch.from_json(json.loads(text)) if text else None
