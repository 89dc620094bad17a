"""Lockstep (`spawn --lockstep`): one agent's side of the barrier on its host's board.

Paced agents run at whatever rate the scheduler gives them: overloaded, they drift apart. In lockstep an
agent does not start a wake-up until every live agent of the board has reached its sim time: no agent
advances past the slowest, whatever the speedup (`max` included, then the swarm runs as fast as its
slowest member). It is the barrier of ArduPilot's shared-memory lockstep proposal, without a
coordinator: each agent reads every slot of the shared board (`quadswarm.board`). An agent that stops
writing (killed, frozen by SIGSTOP, stuck) is out of the barrier after `stall_s` wall seconds, so one
agent can never freeze the swarm; one that comes back is waited for again. While waiting the agent
keeps answering MAVLink.

Paced or in lockstep, an agent's neighbours come from the same board (`board_link`); in lockstep it
reads each other agent's state at the wake-up it just integrated, exact, so a run is the same every
time (the host's Zenoh session carries the states to other hosts and observers either way).

A formation service can take part (`quadswarm gcs --lockstep FILE`, gcs/lockstep.py): it writes to the
board's service slot the sim time up to which the agents may run, and moves it on one wake-up after it
has read their telemetry and sent its setpoints. Every datagram it sent is then on the agents' sockets
before they step, so each setpoint acts at the same sim instant in every run.
"""
from __future__ import annotations

import math
import os
import time

from quadswarm.board import COLUMN, RUNNING, STALL_S, START_GRACE_S, SlotWriter

from .jit import jit

WAIT_S = 0.02          # wall s a waiting agent sleeps at most before it looks at its socket again
SPIN_S = 0.0005        # wall s it polls first, while no more agents are behind it than there are cores
CPUS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
_WALL, _T, _STATE, _PID = COLUMN["wall"], COLUMN["t"], COLUMN["state"], COLUMN["pid"]


@jit
def _others_min(words, ints, n_local, me, now, stall_s):
    """`Board.live` and the least t over it, leaving out row me, compiled: it runs several times a wake-up."""
    return _others(words, ints, n_local, me, now, stall_s, math.inf)[0]


@jit
def _others(words, ints, n_local, me, now, stall_s, t):
    """(The least t of the other live agents, how many of them are behind t)."""
    least = math.inf
    behind = 0
    for row in range(n_local):
        if row == me or ints[row, _STATE] != RUNNING:
            continue
        age = now - words[row, _WALL]
        if age < stall_s or (ints[row, _PID] == 0 and age < START_GRACE_S):
            least = min(least, words[row, _T])
            if words[row, _T] < t - 1e-9:
                behind += 1
    return least, behind


class Lockstep:
    """One agent's side of the barrier: its slot's writer on the shared board."""

    def __init__(self, writer: SlotWriter, stall_s: float = STALL_S):
        self.board, self.writer, self.stall_s = writer.board, writer, stall_s
        self.me = writer.row
        self.waits = 0                  # wake-ups that had to wait for a slower agent

    def _others_min(self) -> float:
        """The least advanced other live agent's sim time (s); inf when there is none (`Board.live`'s rule)."""
        b = self.board
        return _others_min(b.words, b.ints, b.count, self.me, time.monotonic(), self.stall_s)

    def ready(self, t: float) -> bool:
        """Every other live agent has reached sim time t (s), and a formation service taking part lets
        this agent's next wake-up (to t + step) run."""
        b = self.board
        now = time.monotonic()
        return (_others_min(b.words, b.ints, b.count, self.me, now, self.stall_s) >= t - 1e-9
                and b.service_release(self.stall_s, now) >= t + self.writer.step - 1e-9)

    def slowest(self) -> float:
        """Where an agent (re)starting now joins: the least advanced other live agent's time, else 0."""
        t = self._others_min()
        return 0.0 if math.isinf(t) else t

    def wait(self, t: float, serve, running=lambda: True) -> None:
        """Block until `ready(t)` or until running() is false (the agent was told to stop); serve(timeout_s)
        handles datagrams while it waits (it may return early).

        It sleeps in the kernel on the board's round (`Board.wait_round`), which the last agent to reach a
        time moves on (`arrived`), so waiting agents take no CPU from those they wait for; every WAIT_S it
        looks at its socket and at who is still live (a stalled agent leaves the barrier after stall_s)."""
        if self.ready(t):
            return
        self.waits += 1
        b = self.board
        if _others(b.words, b.ints, b.count, self.me, time.monotonic(), self.stall_s, t)[1] < CPUS:
            # as few behind as there are cores: they run now, and finish within a wake-up; a sleep would
            # cost the wake-up of a halted core (tens of µs in a VM) once per wake-up of the whole swarm
            until = time.monotonic() + SPIN_S
            while time.monotonic() < until:
                if self.ready(t):
                    return
        while True:
            self.writer.touch()
            seen = b.round()
            if self.ready(t) or not running():
                return
            b.wait_round(seen, WAIT_S)
            serve(0.0)

    def arrived(self, t: float) -> None:
        """This agent has written its slot at t: if no other live agent is behind it, it was the last to
        reach t, and the agents waiting for t may go on."""
        if self._others_min() >= t - 1e-9:
            self.board.next_round()
