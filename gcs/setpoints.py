"""Setpoint output: the targets go out as SET_POSITION_TARGET_LOCAL_NED, each in its vehicle's frame.

Each vehicle gets a setpoint as soon as a new position of it has arrived (so every setpoint
is computed from a fresh position) and at least every 1.5 setpoint periods (sim time); the
leader gets its plan when the service steers it (a path, not a mission). The message carries
position + velocity and acceleration feed-forward + yaw (type_mask 2048: only the yaw rate is
ignored), turned from the swarm frame into the vehicle's own LOCAL_NED by its link
(gcs.vehicle_link.VehicleLink.setpoint). ArduCopter flies the acceleration as feed-forward, so
it tracks a moving target instead of trailing it; an autopilot that ignores it loses nothing.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

# without a fresh position, a vehicle's setpoint is repeated after this many periods
STALE_PERIODS = 1.5


@dataclass(frozen=True)
class OutputConfig:
    """rate : setpoint rate, Hz of sim time (also the record's rate)."""

    rate: float = 20.0

    def __post_init__(self):
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"--rate must be > 0, got {self.rate:g}")
        if self.rate > 200:
            raise ValueError("--rate above 200 Hz is not supported")


class SetpointOutput:
    """Sends targets to the links of `hub`; remembers what went to whom (`sp_pos_ned`) and how old
    the position behind each follower's setpoint was (`ages`, wall s from its arrival to the setpoint leaving)."""

    def __init__(self, cfg: OutputConfig, hub):
        self.hub = hub
        self.period = 1.0 / cfg.rate
        self.stale = STALE_PERIODS * self.period
        self._sent: dict = {}        # sysid -> (pos_ned (3,) m, sim time s) of its last setpoint
        self.ages: list = []
        self._last_wall = 0.0

    def sp_pos_ned(self, sysid: int) -> np.ndarray:
        """The last setpoint sent to a vehicle, swarm NED m (3,); nan before the first."""
        sent = self._sent.get(sysid)
        return sent[0] if sent else np.full(3, np.nan)

    def _t_sent(self, sysid):
        sent = self._sent.get(sysid)
        return sent[1] if sent else -math.inf

    def due(self, fleet, followers, t: float, wall: float, gap: float) -> bool:
        """Is a pass of the law due: a fresh position (at most every `gap` wall s), or a stale setpoint?"""
        fresh = fleet.fresh[fleet.rows(followers)].any() or (fleet.leader in fleet and fleet.fresh[fleet.row(fleet.leader)])
        if fresh and wall - self._last_wall >= gap:
            return True
        return t - max((self._t_sent(s) for s in followers), default=t) > self.stale

    def _send(self, sysid, pos_ned, vel_ned, acc_ned, yaw, t, timed, wall):
        link = self.hub.vehicles[sysid]
        if timed:
            self.ages.append(wall - link.pos_wall)
        link.setpoint(pos_ned, vel_ned, acc_ned, yaw)
        self._sent[sysid] = (pos_ned, t)

    def send(self, t: float, fleet, plan, targets, leader_ready: bool, force: bool = False, leader_pos_ned=None):
        """Targets to the followers that are due (all with `force`), the plan to the leader if steered
        (at `leader_pos_ned`, the plan's position with the leader's trim, if given)."""
        wall = time.monotonic()      # ages are measured when the setpoints go out
        fresh = fleet.fresh[fleet.rows(targets.sysids)]
        t_sent = np.array([self._t_sent(s) for s in targets.sysids])
        due = fresh | force | (t - t_sent > self.stale)
        for i in np.flatnonzero(due):
            self._send(targets.sysids[i], targets.pos_ned[i], targets.vel_ned[i], targets.acc_ned[i],
                       float(targets.yaw[i]), t, bool(fresh[i]), wall)
        lead = fleet.leader
        if plan.steer_leader and leader_ready:
            lead_fresh = bool(fleet.fresh[fleet.row(lead)])
            if lead_fresh or force or t - self._t_sent(lead) > self.stale:
                # the leader's plan does not depend on its position: its age is no latency of the law
                pos = plan.pos_ned if leader_pos_ned is None else leader_pos_ned
                self._send(lead, pos, plan.vel_ned, plan.acc_ned, plan.yaw, t, False, wall)
        self._last_wall = wall
