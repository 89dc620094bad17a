"""The swarm's sim time as the ground station sees it, from the vehicles' time_boot_ms.

Everything the formation service decides runs on sim time, so a swarm at --speedup 10 flies
exactly as at real time; but the service itself lives on the wall clock (sockets, sleeps).
`SimClock` bridges the two: it keeps the last few (wall, sim) samples of one reference
vehicle and reads sim time at any wall instant by extrapolating at the measured rate.
"""
from __future__ import annotations

import collections
import math
import time

# A clock that has heard nothing for a while must not run on: past this much sim time beyond
# its last sample it stands still (a paused or lost reference vehicle).
MAX_EXTRAPOLATION_S = 0.5


class SimClock:
    """Sim time, s, estimated from a reference vehicle's time_boot_ms against the wall clock.

    now() = last sim sample + (wall - its wall) * rate, with the rate (sim s per wall s)
    measured over the last few seconds of samples (`speedup_hint` until measured). The
    output is continuous when the reference vehicle changes, and never runs backwards.
    """

    stepped = False          # gcs.lockstep's BoardClock: sim time set by the swarm's barrier

    def __init__(self, speedup_hint: float = 1.0):
        self.rate = float(speedup_hint)
        self.source = None
        self._offset = 0.0          # added to the source's time_boot to give clock time
        self._samples = collections.deque(maxlen=64)
        self._last_out = -math.inf
        self.valid = False

    def update(self, source, t_boot_s: float, wall: float):
        """A sample: vehicle `source` reported time_boot `t_boot_s` (s), received at `wall` (s)."""
        if source != self.source:
            cont = self.now(wall) if self.valid else t_boot_s
            self.source = source
            self._offset = cont - t_boot_s
            self._samples.clear()
        self._samples.append((wall, t_boot_s + self._offset))
        w0, s0 = self._samples[0]
        if wall - w0 > 0.3:
            r = (self._samples[-1][1] - s0) / (wall - w0)
            if r > 0:
                self.rate = r
        self.valid = True

    def running(self, wall: float) -> float:
        """Sim time at `wall` as if the swarm had run on at the measured rate (no MAX_EXTRAPOLATION_S cap):
        how long a silence has lasted in sim seconds, even when every vehicle is silent."""
        if not self._samples:
            return self.now(wall)
        w, s = self._samples[-1]
        return max(s + max(wall - w, 0.0) * self.rate, self._last_out)

    def stalls(self, wall: float) -> bool:
        """Has the source been silent for most of MAX_EXTRAPOLATION_S (of sim time) at `wall`?"""
        return bool(self._samples) and (wall - self._samples[-1][0]) * self.rate > 0.5 * MAX_EXTRAPOLATION_S

    def now(self, wall: float | None = None) -> float:
        """Sim time, s, at wall time `wall` (monotonic s; default: now)."""
        if not self._samples:
            return self._last_out if self.valid else 0.0
        wall = time.monotonic() if wall is None else wall
        w, s = self._samples[-1]
        out = s + min(max(wall - w, 0.0) * self.rate, MAX_EXTRAPOLATION_S)
        if out < self._last_out:
            out = self._last_out
        self._last_out = out
        return out

    def sample_time(self, t: float, wall: float, pos_wall, pos_boot):
        """Sim time (s) at which samples received at wall times `pos_wall` were taken, for a snapshot at
        sim `t`, wall `wall`: their age on the wall clock at the clock's rate (the vehicles' own
        time_boot, `pos_boot`, is on clocks of their own)."""
        return t - (wall - pos_wall) * self.rate

    def wall_at(self, t_sim: float, wall_now: float) -> float:
        """Wall time, s, at which the clock will read t_sim (an estimate at the current rate)."""
        cur = self.now(wall_now)
        return wall_now + max(0.0, t_sim - cur) / max(self.rate, 1e-6)
