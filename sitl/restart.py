"""When `spawn --restart` starts a dead agent again: a back-off against crash loops.

Each agent's deaths are counted over the last RESTART_WINDOW_S wall seconds. The k-th death
in that window is restarted after FIRST_DELAY_S * 2^(k-1) wall seconds (0.5, 1, 2, 4, ... s):
an agent that is killed once in a while comes back at once, one that dies on start-up does
not spin the CPU. Past `max_per_window` deaths in the window the agent is given up (spawn
names it and flies the others on). Wall time, not sim time: a crash loop burns wall time.
"""
from __future__ import annotations

import collections

RESTART_WINDOW_S = 60.0
FIRST_DELAY_S = 0.5


class RestartPolicy:
    """Per sysid: `death(sysid, wall)` -> wall s to wait before the restart, or None (given up)."""

    def __init__(self, max_per_window: int):
        if max_per_window < 1:
            raise ValueError(f"--max-restarts must be >= 1, got {max_per_window}")
        self.max_per_window = max_per_window
        self._deaths: dict = collections.defaultdict(collections.deque)

    def death(self, sysid: int, wall: float) -> float | None:
        d = self._deaths[sysid]
        d.append(wall)
        while d and wall - d[0] > RESTART_WINDOW_S:
            d.popleft()
        if len(d) > self.max_per_window:
            return None
        return FIRST_DELAY_S * 2 ** (len(d) - 1)

    def recent(self, sysid: int) -> int:
        """Deaths of this agent in the present window."""
        return len(self._deaths[sysid])
