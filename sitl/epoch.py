"""The swarm's epoch: the instant sim time 0 of every agent of a swarm.

Without it each agent counts sim time from its own boot, and a spawn's forks start over about a second
of wall time: at --speedup 20 their clocks sat ~18 s of sim time apart. With it, sim time is swarm
time: an agent started at any moment begins at the sim time the epoch says (rounded up to the wake
grid, so every agent wakes at the same sim instants), and its time_boot_ms, SYSTEM_TIME and Zenoh `t`
agree with every other agent's. `spawn` takes the epoch just before it forks (`spawn_clock`); a
standalone agent gets one with `--clock zenoh` from the swarm's clock (`clock_server`: `quadswarm
clock`, or a spawn with `--clock zenoh`). CLOCK_MONOTONIC is per host, so the epoch travels as Unix
time (microseconds) and each host turns it into its own monotonic time.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class SwarmEpoch:
    """The instant sim time 0 of the swarm: unix_us (Unix time, microseconds) and speedup."""

    unix_us: int
    speedup: float

    @classmethod
    def now(cls, speedup: float) -> "SwarmEpoch":
        return cls(int(time.time() * 1e6), speedup)

    def monotonic(self) -> float:
        """The epoch on this host's time.monotonic() scale."""
        return self.unix_us / 1e6 - (time.time() - time.monotonic())

    def sim_now(self) -> float:
        """Swarm sim time now, s (paced: (now - epoch) x speedup; flat out there is no wall relation: 0)."""
        if not math.isfinite(self.speedup):
            return 0.0
        return max(0.0, (time.monotonic() - self.monotonic()) * self.speedup)

    def first_step(self, wake_s: float, step_s: float) -> int:
        """The physics step an agent starting now begins at: the next point of the wake grid."""
        return int(math.ceil(self.sim_now() / wake_s - 1e-9)) * round(wake_s / step_s)

    def to_json(self) -> dict:
        return {"epoch_unix_us": self.unix_us, "speedup": "max" if math.isinf(self.speedup) else self.speedup}

    @classmethod
    def from_json(cls, d: dict) -> "SwarmEpoch":
        us, sp = d["epoch_unix_us"], d["speedup"]
        speedup = math.inf if sp == "max" else float(sp)
        if not (isinstance(us, int) and us > 0 and speedup > 0):
            raise ValueError("bad swarm clock")
        return cls(us, speedup)
