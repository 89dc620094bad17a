"""The vehicles' geofences as the formation service sees them, and the check that keeps the plan inside them.

At bring-up (`Fences.request`, the hub's new-vehicle hook) every vehicle is asked for FENCE_ENABLE,
FENCE_RADIUS and FENCE_ALT_MAX with PARAM_REQUEST_READ (ArduCopter's names: a real ArduCopter answers
too), resent every second until answered (gcs.link.param_client). Before the formation starts
(`Fences.refuse`), the leader's planned path is sampled every SAMPLE_S of plan time, and at every
sample each vehicle's own target must lie inside its own fence:
the path point for the leader, its slot around the path point for a follower (the slots just
assigned, turned with the plan's heading as the formation law will). A fence is a circle of
FENCE_RADIUS m around the vehicle's home (HOME_POSITION, put in the swarm frame) and a ceiling
FENCE_ALT_MAX m above it. One target outside refuses the whole plan, by name; a vehicle that has
not answered (no such parameters, or not yet) is reported and not checked. A mission flown by the
leader is the leader's own to check (its autopilot refuses waypoints beyond its fence).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

NAMES = ("FENCE_ENABLE", "FENCE_RADIUS", "FENCE_ALT_MAX")
SAMPLE_S = 0.1          # plan seconds between checked samples (at 0.5 m/s, 5 cm of path)
# m under FENCE_ALT_MAX that a transient target (a lift) stays: a breach lands or returns the vehicle
CEILING_MARGIN_M = 0.5


class FencePart(enum.Enum):
    """The part of a fence a point crosses."""
    CIRCLE = enum.auto()        # FENCE_RADIUS around home
    CEILING = enum.auto()       # FENCE_ALT_MAX above home


@dataclass(frozen=True)
class VehicleFence:
    """One vehicle's fence in the swarm frame: home_ned (m), radius (m), alt_max (m above home)."""

    sysid: int
    home_ned: tuple
    radius: float
    alt_max: float

    def excess(self, pos_ned) -> tuple[float, FencePart]:
        """How far beyond the fence pos_ned lies (m, <= 0 inside), and which part it crosses first."""
        out_h = math.hypot(pos_ned[0] - self.home_ned[0], pos_ned[1] - self.home_ned[1]) - self.radius
        out_v = (self.home_ned[2] - pos_ned[2]) - self.alt_max
        return (out_h, FencePart.CIRCLE) if out_h >= out_v else (out_v, FencePart.CEILING)


class Fences:
    def __init__(self, log=print):
        self.log = log
        self.links: dict[int, object] = {}
        self._known: set = set()                          # sysids whose fence is known (on or off)
        self._ceilings: dict[int, float] = {}             # ceilings(): sysid -> z, for the known fences that are on

    def request(self, link) -> None:
        """The hub's new-vehicle hook: ask for the fence parameters (answered into link.params.values)."""
        self.links[link.sysid] = link
        self._known.discard(link.sysid)                   # a restarted vehicle asks again
        self._ceilings.pop(link.sysid, None)
        link.params.request(NAMES)

    def of(self, sysid: int) -> VehicleFence | None:
        """The vehicle's fence if it has one enabled and its home is known; None if it has none."""
        known, fence = self._fence(sysid)
        if not known:
            self.log(f"vehicle {sysid}: fence not known (no FENCE_* parameters or home yet), not checked")
        return fence

    def ceilings(self) -> dict:
        """{sysid: z}: the highest point a target of the vehicle may take (swarm NED z, m), CEILING_MARGIN_M
        under its FENCE_ALT_MAX, for every vehicle with its fence on and known (the lift over the leader,
        gcs.law_approach, stays under it)."""
        if len(self._known) < len(self.links):          # called every pass: work only while one is unknown
            for s in self.links.keys() - self._known:
                known, f = self._fence(s)
                if known:
                    self._known.add(s)
                    if f is not None:
                        self._ceilings[s] = f.home_ned[2] - (f.alt_max - CEILING_MARGIN_M)
        return self._ceilings

    def _fence(self, sysid: int) -> tuple[bool, VehicleFence | None]:
        """(whether its fence is known, the fence if it is on)."""
        link = self.links.get(sysid)
        if link is None:
            return True, None
        p = link.params.values
        if not all(n in p for n in NAMES) or link.home_local is None or link.frame is None:
            return False, None
        if p["FENCE_ENABLE"] < 1:
            return True, None
        return True, VehicleFence(sysid, tuple(link.frame.to_swarm(link.home_local)), p["FENCE_RADIUS"],
                                  p["FENCE_ALT_MAX"])

    def refuse(self, plan, formation, leader: int) -> str:
        """"" if every vehicle's target stays inside its fence along the plan, else why not."""
        path = getattr(plan, "path", None)
        fences = {s: f for s in (leader, *formation.followers) if (f := self.of(s)) is not None}
        if path is None or not fences:
            return ""
        for t in np.append(np.arange(0.0, path.duration, SAMPLE_S), path.duration):
            s = path.sample(float(t))
            targets = {leader: s.pos_ned}
            if formation.followers:
                slots = formation.shape.targets(s.pos_ned, s.yaw)
                targets.update({f: slots[formation.slot_of[f]] for f in formation.followers})
            for sysid, fence in fences.items():
                out, part = fence.excess(targets[sysid])
                if out > 0:
                    p = np.round(targets[sysid], 2).tolist()
                    limit = f"FENCE_RADIUS {fence.radius:g} m" if part is FencePart.CIRCLE else \
                        f"FENCE_ALT_MAX {fence.alt_max:g} m"
                    return (f"vehicle {sysid} would fly to {p} at plan t={t:.1f} s, {out:.2f} m beyond its "
                            f"fence ({limit} from home {np.round(fence.home_ned, 2).tolist()})")
        return ""

