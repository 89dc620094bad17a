"""The formation service on the swarm clock: `quadswarm gcs --lockstep FILE`.

With `spawn --lockstep --lockstep-gcs --board FILE` the agents step in lockstep and wait, at sim 0,
for a service to join the barrier through the board's service slot (quadswarm/board.py). Each pass of
the service then

    1. waits until every live agent has reached the sim time the slot lets them run to, R,
       and stands there (its next wake-up would pass R);
    2. drains its sockets: everything the agents sent up to R is there, since an agent sends its
       telemetry before it writes its slot;
    3. runs the stages at sim time R exactly (`BoardClock`), and sends its setpoints;
    4. moves R on by one wake-up, so the agents receive those setpoints before they step.

Nothing the service decides depends on when, in wall time, a datagram arrived: the same scenario run
twice gives the same CSV (tests/test_repeatable.py). A service that dies or stops (SIGSTOP) is out of
the barrier after the agents' stall bound (1 wall s) and they fly on without it; a thread keeps the
slot's wall stamp fresh while the process lives, so a slow pass (a mission upload) holds the swarm
rather than letting it run off.
"""
from __future__ import annotations

import os
import threading
import time

import numpy as np

from quadswarm.board import RUNNING, STALL_S, START_GRACE_S, STOPPED, Board

TOUCH_S = 0.2            # wall s between the keep-alive thread's stamps
WAIT_S = 0.002           # wall s the service sleeps at the barrier at most before it looks again
OPEN_S = 30.0            # wall s the service waits for the board file, then for a first agent (spawn starting)


class BoardClock:
    """The SimClock interface (gcs.sim_clock) on a stepped clock: sim time is what `set` was last told,
    the time every agent of the barrier stands at."""

    stepped = True

    def __init__(self, speedup_hint: float = 1.0):
        self.t = 0.0
        self.rate = float(speedup_hint)     # SimClock's attribute; nothing on a stepped clock reads it

    def set(self, t: float) -> None:
        self.t = t

    def now(self, wall: float | None = None) -> float:
        return self.t

    def running(self, wall: float) -> float:
        return self.t

    def stalls(self, wall: float) -> bool:
        return False

    def update(self, source, t_boot_s: float, wall: float) -> None:
        """The vehicles' time_boot is the swarm's clock already (one epoch, one grid)."""

    def sample_time(self, t: float, wall: float, pos_wall, pos_boot):
        return np.asarray(pos_boot, dtype=float).copy()

    def wall_at(self, t_sim: float, wall_now: float) -> float:
        return wall_now


class ServiceBarrier:
    """The service's side of the barrier on the board at `path`, opened when the service joins: the
    board may appear after the service starts (spawn and service started together)."""

    def __init__(self, path: str, stall_s: float = STALL_S):
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise ValueError(f"--lockstep {path}: no such directory {folder}")
        self.path, self.stall_s = path, stall_s
        self.board = self.slot = None
        self.release = None             # sim s the agents may run to; None until joined
        self.changes: list = []         # (sim s, sysids that left, sysids that came back) of the barrier
        self._live = None
        self._alive = threading.Event()
        self._toucher = None

    def _open(self, stop: threading.Event, deadline: float) -> None:
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                self.board = Board.open(self.path)
                self.slot = self.board.service
                return
            except FileNotFoundError:
                time.sleep(0.01)
            except (OSError, ValueError) as e:
                raise ValueError(f"--lockstep {self.path}: {getattr(e, 'strerror', None) or e}") from None
        if not stop.is_set():
            raise ValueError(f"--lockstep {self.path}: no board appeared within {OPEN_S:g} s (start "
                             f"`quadswarm spawn --lockstep --lockstep-gcs --board {self.path}`)")

    def join(self, stop: threading.Event) -> float | None:
        """Take part from the time the agents stand at now, once every expected agent has started; that
        time (s), or None if `stop` was set or no agent was live for OPEN_S (ValueError: no board
        appeared within OPEN_S, or the file is none)."""
        self._open(stop, time.monotonic() + OPEN_S)
        since = time.monotonic()
        while not stop.is_set():
            live = self.board.live(self.stall_s)
            # an expected agent (pid 0) that is still starting stays live for its START_GRACE_S: wait for it
            if live.any() and (self.board.slots["pid"][live] != 0).all():
                break
            if live.any():
                since = time.monotonic()
            elif time.monotonic() - since > OPEN_S:       # spawn warms up before it forks: seconds, loaded
                return None
            time.sleep(0.01)
        else:
            return None
        self.release = float(self.board.slots["t"][self.board.live(self.stall_s)].max())
        s = self.slot
        s["t"], s["pid"], s["wall"], s["state"] = self.release, os.getpid(), time.monotonic(), RUNNING
        self._alive.set()
        self._toucher = threading.Thread(target=self._touch, name="lockstep-touch", daemon=True)
        self._toucher.start()
        return self.release

    def _touch(self) -> None:
        while self._alive.is_set():
            self.slot["wall"] = time.monotonic()
            time.sleep(TOUCH_S)

    def step(self) -> None:
        """Let the agents run one wake-up further (the shortest step among the live ones)."""
        b = self.board
        live = b.live(self.stall_s)
        steps = b.slots["step"][live]
        steps = steps[steps > 0]
        if steps.size:
            self.release += float(steps.min())
            self.slot["t"] = self.release
            b.next_round()                   # the agents asleep at the barrier may go on

    def wait(self, stop: threading.Event) -> float | None:
        """Until every live agent stands at the release (its next step would pass it); the least advanced
        one's time (s), or None if `stop` was set or no agent was live for START_GRACE_S. It sleeps on the
        board's round (the last agent to arrive moves it on), looking again every WAIT_S at most."""
        b = self.board
        gone_since = None
        while not stop.is_set():
            seen = b.round()
            live = b.live(self.stall_s)
            if not live.any():               # every agent silent: a stall of the machine, or the swarm ended
                now = time.monotonic()
                gone_since = gone_since or now
                if now - gone_since > START_GRACE_S:
                    return None
                time.sleep(0.001)
                continue
            t, step = b.slots["t"][live], b.slots["step"][live]
            if np.all(t + step > self.release + 1e-9):
                self._note(live, float(t.min()))
                return float(t.min())
            b.wait_round(seen, WAIT_S)
        return None

    def _note(self, live: np.ndarray, t: float) -> None:
        """Record who left or came back to the barrier since the last pass: a run in which that happened
        is not repeatable (the service went on without someone's telemetry)."""
        if self._live is not None and not np.array_equal(live, self._live):
            left = (np.flatnonzero(self._live & ~live) + self.board.first).tolist()
            back = (np.flatnonzero(live & ~self._live) + self.board.first).tolist()
            self.changes.append((t, left, back))
        self._live = live.copy()

    def leave(self) -> None:
        """Out of the barrier: the agents fly on at their own pace."""
        self._alive.clear()
        if self._toucher is not None:
            self._toucher.join()
        if self.slot is not None:
            self.slot["state"] = STOPPED
            self.board.close()
        self.board = self.slot = None
