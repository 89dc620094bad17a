"""The geofence, as ArduCopter's circle and ceiling: FENCE_ENABLE, FENCE_RADIUS, FENCE_ALT_MAX, FENCE_ACTION.

With FENCE_ENABLE 1 the vehicle must stay within FENCE_RADIUS m (horizontally) of home, the launch
point, and at most FENCE_ALT_MAX m above it. Frames: swarm NED, m; altitude above home = home_d - d.

- Refusals, before anything moves: a GUIDED position target, DO_REPOSITION, a takeoff altitude or
  a mission waypoint beyond the fence (`refuse_target`, `refuse_mission`). (Home is where the vehicle
  arms, so unlike ArduCopter it can not arm outside its own fence: there is no pre-arm check.)
- A breach (the vehicle itself outside, e.g. pushed out by a velocity setpoint or a neighbour's
  repulsion) is checked after every physics step (`check`, a sibling of failsafe.GcsFailsafe) and
  triggers FENCE_ACTION: 1 RTL, or LAND if RTL is refused; 2 LAND; a landing under way goes on.
  Each says why in a STATUSTEXT ("Fence breach: circle, RTL"). RTL's return altitude is capped at
  FENCE_ALT_MAX - FENCE_MARGIN (`cap_return_alt`), so an RTL out of a ceiling breach comes down.
- While still outside after the action, the vehicle may be flown back by hand (another mode); the
  action fires again only if it gets RECOVERY_M farther out than the action had carried it
  (ArduCopter's "manual recovery"). Back inside, the breach clears ("Fence breach cleared").
"""
from __future__ import annotations

import math

from quadswarm.dialect import COPTER_MODES

from .results import Severity

RTL, LAND = COPTER_MODES["RTL"], COPTER_MODES["LAND"]
ACTION_RTL = 1             # FENCE_ACTION; 2 (the only other allowed) lands
RECOVERY_M = 2.0


class Fence:
    def __init__(self, ap):
        self.ap = ap
        self.active = False          # breached, action taken, not back inside yet
        self._acted_at = 0.0         # the farthest outside (m) the vehicle got under the last action

    @property
    def enabled(self) -> bool:
        return self.ap.params["FENCE_ENABLE"] >= 1

    def excess(self, pos_ned) -> tuple[float, str]:
        """How far beyond the fence pos_ned lies (m, <= 0 inside) and which part it crosses first."""
        p, home = self.ap.params, self.ap.home_ned
        out_h = math.hypot(pos_ned[0] - home[0], pos_ned[1] - home[1]) - p["FENCE_RADIUS"]
        out_v = (home[2] - pos_ned[2]) - p["FENCE_ALT_MAX"]
        return (out_h, "circle") if out_h >= out_v else (out_v, "altitude")

    def refuse_target(self, pos_ned, what: str = "Target") -> str:
        """"" if the point may be flown to, else why not (a STATUSTEXT, <= 50 characters)."""
        if not self.enabled:
            return ""
        out, part = self.excess(pos_ned)
        return f"{what} beyond fence ({part}, {out:.1f} m)" if out > 0 else ""

    def refuse_mission(self, positions) -> str:
        """positions: [(seq, pos_ned or None)] of the mission's items; "" or why the mission is refused."""
        if self.enabled:
            for seq, pos in positions:
                if pos is not None and (out := self.excess(pos))[0] > 0:
                    return f"Mission refused: item {seq} beyond fence ({out[1]})"
        return ""

    def cap_return_alt(self, alt: float) -> float:
        """RTL's return altitude above home (m), kept FENCE_MARGIN inside the ceiling."""
        if not self.enabled:
            return alt
        p = self.ap.params
        return min(alt, max(p["FENCE_ALT_MAX"] - p["FENCE_MARGIN"], 0.0))

    def check(self) -> None:
        ap = self.ap
        if not self.enabled or not ap.armed or not ap.flying:
            self.active = False
            return
        out, part = self.excess(ap.vehicle.pos_ned)
        if out <= 0:
            if self.active:
                self.active = False
                ap.say("Fence breach cleared", Severity.NOTICE)
            return
        if self.active:
            if ap.mode.number in (RTL, LAND):       # the action's own braking carries it farther out
                self._acted_at = max(self._acted_at, out)
                return
            if out < self._acted_at + RECOVERY_M:
                return
        self.active = True
        self._acted_at = out
        if ap.mode.number == LAND:
            ap.say(f"Fence breach: {part}, continuing LAND", Severity.CRITICAL)
            return
        rtl = int(ap.params["FENCE_ACTION"]) == ACTION_RTL
        ap.say(f"Fence breach: {part}, {'RTL' if rtl else 'LAND'}", Severity.CRITICAL)
        if not (rtl and ap.set_mode(RTL).ok):
            ap.set_mode(LAND)
