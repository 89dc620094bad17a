"""The leader plan stage: where the leader goes, sampled once per tick into a `PlanSample`.

Two plans: a `PathPlan` (the service flies the leader along --path, gcs.path) and a
`MissionPlan` (gcs.mission_plan: the leader flies its own uploaded mission in AUTO, and the plan
is what it is measured doing). Either gives, at sim time t, the leader's planned motion and
the anchor the followers' shape is placed around.

Anchor (--anchor plan, default): the shape is placed around the leader's PLANNED position, and
leader and followers get the same trajectory shifted by their offsets, so the shape holds
while the leader moves. If the measured leader strays more than --anchor-slack m from its
plan, plus what the plan covers in --anchor-lag s at its present speed, the anchor follows it by
the excess. The speed term is a leader trailing its plan, as every position loop does (ArduCopter's
P of 1/s trails by about its speed x 1 s without acceleration feed-forward; quadswarm's agents 0.65 m
at 1 m/s): that leader is flying its plan, and moving the followers' slots after it would bend the
shape (measured on agents at 1 m/s: R_i 1.35-1.64 m with the slack alone, 1.47-1.52 m with it). A
leader stopped or pushed off its path strays beyond it. --anchor measured places the shape around the
measured leader, as the thesis's eq 5.5 reads. With a mission the plan is unknown, so the
anchor is the measured leader.

A path plan can be paused (`pause(t)`, while the leader is lost, gcs.membership) and resumed
(`resume(t)`): the path's own time stands still in between, so the plan goes on where it stood.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from .choice import choice
from .observer import Observer
from .path import Heading, Path

# a leader this far from the first waypoint flies to it first, as an extra leg
FIRST_LEG_M = 0.3


class Anchor(enum.StrEnum):
    """--anchor: what the followers' shape is placed around (the module docstring)."""
    PLAN = "plan"              # the leader's planned position
    MEASURED = "measured"      # its measured position


@dataclass(frozen=True)
class PlanConfig:
    """The leader's path (or mission) and how the shape is anchored to it.

    waypoints : (k, 3) swarm NED m, or None (hold where the leader is)
    dwell : s at each waypoint; one value for all or one per waypoint
    max_speed, max_accel, max_jerk : m/s, m/s^2, m/s^3 limits of each leg (max_jerk None: trapezoid)
    path_yaw : heading along the path, rad, or Heading.FOLLOW (along each leg)
    max_yaw_rate : rad/s
    mission : a mission file to upload to the leader and fly in AUTO (replaces the path)
    anchor : an Anchor;  anchor_slack : m;  anchor_lag : s (see the module docstring)
    """

    waypoints: np.ndarray | None = None
    dwell: tuple = (5.0,)
    max_speed: float = 0.5
    max_accel: float = 0.5
    max_jerk: float | None = 1.0
    path_yaw: object = 0.0
    max_yaw_rate: float = math.radians(30)
    mission: str | None = None
    anchor: Anchor = Anchor.PLAN
    anchor_slack: float = 0.5
    anchor_lag: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "dwell", tuple(float(d) for d in self.dwell))
        for name in ("max_speed", "max_accel", "max_yaw_rate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {v:g}")
        if self.max_jerk is not None and not (math.isfinite(self.max_jerk) and self.max_jerk > 0):
            raise ValueError("--max-jerk must be >= 0 (0: trapezoidal profile)")
        if not self.dwell or not all(math.isfinite(d) and d >= 0 for d in self.dwell):
            raise ValueError("--dwell must be finite and >= 0")
        if self.waypoints is not None:
            wps = np.asarray(self.waypoints, dtype=float)
            if wps.ndim != 2 or wps.shape[1] != 3 or not np.all(np.isfinite(wps)) or len(wps) < 1:
                raise ValueError("the path needs one or more finite N,E,D waypoints")
            if len(self.dwell) not in (1, len(wps)):
                raise ValueError(f"{len(self.dwell)} dwell times for {len(wps)} waypoints")
            object.__setattr__(self, "waypoints", wps)
        if self.mission is not None and self.waypoints is not None:
            raise ValueError("--mission replaces --path: give one")
        if isinstance(self.path_yaw, str) and self.path_yaw == Heading.FOLLOW:
            object.__setattr__(self, "path_yaw", Heading.FOLLOW)
        elif not (isinstance(self.path_yaw, (int, float)) and math.isfinite(self.path_yaw)):
            raise ValueError(f"--path-yaw must be degrees or 'follow', got {self.path_yaw!r}")
        object.__setattr__(self, "anchor", choice(Anchor, self.anchor, "--anchor"))
        if not (math.isfinite(self.anchor_slack) and self.anchor_slack >= 0):
            raise ValueError("--anchor-slack must be >= 0")
        if not (math.isfinite(self.anchor_lag) and self.anchor_lag >= 0):
            raise ValueError("--anchor-lag must be >= 0")


@dataclass(frozen=True, eq=False)
class PlanSample:
    """The leader plan at one instant, swarm NED frame.

    pos_ned, vel_ned, acc_ned : (3,) m, m/s, m/s^2 — the leader's planned motion (with a
        mission: its measured position and velocity, acceleration 0)
    anchor_ned : (3,) m — where the followers' shape is placed (see the module docstring)
    yaw, yaw_rate : rad, rad/s — the leader's heading and its rate (yaw_acc, rad/s^2: the rate's rate)
    waypoint : the waypoint dwelt at (mission: the current item), -1 on a leg
    leg : the leg flown, -1 while dwelling
    at_rest : the reference is still (dwelling and not turning; mission: leader below 5 cm/s)
    steer_leader : the service sends the leader this plan as its setpoint (path plans)
    """

    pos_ned: np.ndarray
    vel_ned: np.ndarray
    acc_ned: np.ndarray
    anchor_ned: np.ndarray
    yaw: float
    yaw_rate: float
    waypoint: int
    leg: int
    at_rest: bool
    steer_leader: bool
    yaw_acc: float = 0.0


@dataclass(frozen=True)
class TableWaypoints:
    """Where tables 6.1/6.2 are read: each row's point (swarm NED m), the sim time (s after the
    start) the leader left it, the record's `wp` value there, and the row's label."""

    points: list
    depart: list
    wp_ids: list
    labels: list


class PathPlan(Observer):
    """The leader flown along a `Path` that starts at sim time t0 (s) (an observer that needs no ticks)."""

    steer_leader = True
    name = "path"

    def __init__(self, cfg: PlanConfig, t0: float, leader_pos_ned, leader_yaw: float, log=print):
        self.cfg, self.t0 = cfg, t0
        wps = cfg.waypoints if cfg.waypoints is not None else np.asarray(leader_pos_ned, float).reshape(1, 3).copy()
        dw = list(cfg.dwell) * (len(wps) if len(cfg.dwell) == 1 else 1)
        self.first_waypoint = 0                 # index of the first given waypoint in the path
        if np.linalg.norm(wps[0] - leader_pos_ned) > FIRST_LEG_M:
            self.first_waypoint = 1
            wps = np.vstack([leader_pos_ned, wps])
            dw = [0.0] + dw
            log(f"path: leader at {np.round(leader_pos_ned, 2).tolist()}, flying to the first waypoint")
        self.path = Path(wps, dw, cfg.max_speed, cfg.max_accel, cfg.max_jerk, cfg.path_yaw, yaw0=leader_yaw,
                         max_yaw_rate=cfg.max_yaw_rate, max_yaw_accel=2 * cfg.max_yaw_rate)
        self.paused_at = None                   # sim s the plan was paused at (None: running)
        self.paused_s = 0.0                     # sim s spent paused before, in all

    def pause(self, t: float):
        """Stand the path still from sim time t (s) on."""
        if self.paused_at is None:
            self.paused_at = t

    def resume(self, t: float):
        """Go on along the path from where it stood (sim time t, s)."""
        if self.paused_at is not None:
            self.paused_s += t - self.paused_at
            self.paused_at = None

    def path_time(self, t: float) -> float:
        """Sim time t (s) as time along the path (s from its start), pauses left out."""
        return (t if self.paused_at is None else self.paused_at) - self.t0 - self.paused_s

    def describe(self) -> str:
        return f"path {self.path.duration:.1f} s"

    def sample(self, t: float, fleet) -> PlanSample:
        """The plan at sim time t (s), anchored as --anchor says against the leader in `fleet`."""
        s = self.path.sample(self.path_time(t))
        anchor = s.pos_ned.copy()
        lead = fleet.leader_pos_ned
        if lead is not None and fleet.alive[fleet.row(fleet.leader)]:
            if self.cfg.anchor is Anchor.MEASURED:
                anchor = lead.copy()
            else:
                dev = lead - anchor
                dn = float(np.linalg.norm(dev))
                slack = self.cfg.anchor_slack + self.cfg.anchor_lag * float(np.linalg.norm(s.vel_ned))
                if dn > slack:
                    anchor = anchor + dev * (1 - slack / dn)
        return PlanSample(s.pos_ned, s.vel_ned, s.acc_ned, anchor, s.yaw, s.yaw_rate, s.waypoint, s.leg,
                          s.leg < 0 and s.yaw_rate == 0.0 and s.yaw_acc == 0.0, True, s.yaw_acc)

    def end_time(self) -> float:
        """Sim time the path ends, s (never while paused)."""
        return math.inf if self.paused_at is not None else self.t0 + self.paused_s + self.path.duration

    def table_waypoints(self, record) -> TableWaypoints:
        k0, n = self.first_waypoint, len(self.path.waypoints)
        return TableWaypoints(list(self.path.waypoints[k0:]), self.path.depart[k0:], list(range(k0, n)),
                              list(range(n - k0)))

    def first_dwell_end(self, record) -> float:
        """End of the dwell at the first given waypoint, s after the start (settle times are read up to it)."""
        return self.path.depart[self.first_waypoint]

    def later_dwells(self) -> list:
        """(arrival, departure) at each later waypoint, s after the start (the legs' settle times)."""
        return [(self.path.arrive[k], self.path.depart[k]) for k in range(self.first_waypoint + 1,
                                                                           len(self.path.depart))]

