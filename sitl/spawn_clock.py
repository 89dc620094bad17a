"""spawn's side of the swarm clock: one epoch and one board for every agent it forks.

`SpawnClock` takes the epoch just before the first fork, maps the board (`board.py`) every child
inherits, marks each slot expected before its agent starts (so a lockstep barrier waits for late
forks instead of racing ahead), frees a dead agent's slot, and with `--clock zenoh` forks a child
that serves the epoch to standalone agents (`clock_zenoh.py`).
"""
from __future__ import annotations

import dataclasses
import signal
import threading

from .board import Board
from .config import AgentConfig
from .swarm_clock import SwarmEpoch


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
    def __init__(self, count: int, speedup: float, lockstep: bool, board_path: str | None, lockstep_gcs=False):
        if lockstep_gcs and not (lockstep and board_path):
            raise ValueError("--lockstep-gcs needs --lockstep and --board FILE (the service opens the board)")
        try:
            self.board = Board(count, board_path)
        except OSError as e:
            raise ValueError(f"--board {board_path}: {e.strerror}") from None
        if lockstep_gcs:
            self.board.expect_service()
        self.lockstep = lockstep
        self.epoch = None
        self.speedup = speedup

    def start(self) -> None:
        """The epoch: now, just before the first fork."""
        self.epoch = SwarmEpoch.now(self.speedup)

    def prepare(self, cfg: AgentConfig) -> AgentConfig:
        """The config a child runs: on the spawn's epoch, in lockstep if asked; its slot expected."""
        self.board.expect(cfg.sysid)
        return dataclasses.replace(cfg, clock="local", epoch=self.epoch, lockstep=self.lockstep)

    def gone(self, sysid: int) -> None:
        self.board.clear(sysid)

    def serve_over_zenoh(self, swarm: str, connect, zenoh_config: str | None) -> int:
        """Fork the child that answers quadswarm/<swarm>/clock with this epoch; returns its pid."""
        from .spawn import _say, fork_helper

        def body():
            from .clock_zenoh import serve
            stop = threading.Event()
            signal.signal(signal.SIGTERM, lambda *_: stop.set())
            return serve(self.epoch, swarm, connect, zenoh_config, stop, _say)
        return fork_helper(body)

    def close(self) -> None:
        self.board.close()
