"""Sim time against wall time: when the next wake-up is due, and how busy the agent is.

Sim time is the vehicle's own (`Vehicle.t`: counted from boot, or from the swarm's epoch, see
`epoch.py`); the agent integrates it in wake-ups and `Pacer` says how long to wait before
the next one so that sim time runs at `speedup` x wall time from (wall0, sim0) (inf: never wait).
Falling more than a second behind drops the debt rather than bursting to catch up: an overloaded
agent then lags the swarm's epoch for good, which is what lockstep prevents.
"""
from __future__ import annotations

import math
import time

MAX_DEBT_S = 1.0           # wall seconds behind after which the debt is dropped
LOAD_WINDOW_S = 2.0        # paced: the busy share is measured over this much wall time
LOAD_WINDOW_WAKES = 500    # flat out: ... over this many wake-ups


class Pacer:
    def __init__(self, speedup: float, sim_t0: float, wall0: float | None = None):
        """wall0: the time.monotonic() at which sim time was sim_t0 (default: now)."""
        self.speedup = speedup
        self.paced = math.isfinite(speedup)
        self.wall0 = time.monotonic() if wall0 is None else wall0
        self.sim0 = sim_t0
        self.load_permille = 0       # share of wall time spent awake, per mille, over the last window
        self._busy = 0.0
        self._win0 = self.wall0
        self._wakes = 0

    def delay(self, sim_t: float) -> float:
        """Wall seconds until sim_t is due (<= 0: due now)."""
        return self.wall0 + (sim_t - self.sim0) / self.speedup - time.monotonic()

    def woke(self, busy_s: float, sim_t: float) -> float:
        """Account one wake-up that took busy_s wall seconds; returns the delay until sim_t is due."""
        self._busy += busy_s
        self._wakes += 1
        if not self.paced:
            if self._wakes % LOAD_WINDOW_WAKES == 0:
                self._close_window(time.monotonic())
            return 0.0
        now = time.monotonic()
        delay = self.wall0 + (sim_t - self.sim0) / self.speedup - now
        if delay < -MAX_DEBT_S:
            self.wall0 -= delay
        if now - self._win0 >= LOAD_WINDOW_S:
            self._close_window(now)
        return delay

    def _close_window(self, now: float) -> None:
        self.load_permille = int(1000 * self._busy / max(now - self._win0, 1e-9))
        self._busy, self._win0 = 0.0, now
