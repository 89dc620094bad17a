"""AUTO (3): fly the uploaded mission, item by item (`autopilot/mission_items.py` holds the items).

Items: NAV_TAKEOFF, NAV_WAYPOINT (param1 hold s, param2 acceptance radius m), NAV_LOITER_TIME
(param1 s), NAV_LOITER_UNLIM, NAV_LAND (at a location: fly over it first), NAV_RETURN_TO_LAUNCH
(the RTL sequence), and DO_CHANGE_SPEED (param2 m/s; -1 no change, -2 back to the default) between
them. Fields left at NaN (MISSION_ITEM_INT: x/y INT32_MAX) take their defaults (mission_items.py:
COMMAND_FIELDS): no hold, WPNAV_RADIUS, the current position or altitude; the heading is kept. Each flown item is reported
reached (MISSION_ITEM_REACHED); after the last one the vehicle holds where it stops. A landing
item ends the mission with the touchdown's disarm. Starting AUTO on the ground takes off first.
A mission replaced while AUTO flies keeps flying the item in progress; the next item comes from
the new list.
"""
from __future__ import annotations

import enum

from quadswarm.dialect import COPTER_MODES

from ..mission_items import (DO_CHANGE_SPEED, NAV_COMMANDS, NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_RTL,
                       NAV_TAKEOFF, NAV_WAYPOINT, acceptance_radius, has_location, hold_time, item_position_ned,
                       takeoff_altitude)
from ..results import Severity
from ...state import LandedState
from .base import Mode
from .rtl import ReturnHome


class ItemPhase(enum.Enum):
    IDLE = enum.auto()       # no item started yet (waiting to be armed)
    FLY = enum.auto()        # on the way to the item
    HOLD = enum.auto()       # arrived, holding (param1 seconds, or for ever: LOITER_UNLIM)
    DONE = enum.auto()       # the mission is over


class LandPhase(enum.Enum):
    APPROACH = enum.auto()   # over the item's location at the present altitude
    DESCEND = enum.auto()    # the landing descent


class LandItem:
    """NAV_LAND: over the item's location first (if it has one), then the landing descent."""

    def __init__(self, approach: bool):
        self.phase = LandPhase.APPROACH if approach else LandPhase.DESCEND

    @property
    def landing(self) -> bool:
        return self.phase is LandPhase.DESCEND


class Auto(Mode):
    number = COPTER_MODES["AUTO"]
    name = "AUTO"
    armable = True

    def __init__(self, ap):
        super().__init__(ap)
        self.phase = ItemPhase.IDLE
        self.item = None            # the item being flown
        self.leg = None             # its own sequence: ReturnHome (NAV_RTL) or LandItem (NAV_LAND)
        self.hold_until = 0.0

    @property
    def landing(self) -> bool:
        return self.phase is ItemPhase.FLY and self.leg is not None and self.leg.landing

    def refuse_entry(self) -> str:
        return "" if self.ap.mission.has_nav_items() else "Mode AUTO refused: no mission"

    def refuse_arming(self) -> str:
        return "" if self.ap.mission.has_nav_items() else "Arm: AUTO needs a mission"

    def enter(self) -> None:
        if self.ap.armed:
            self.start()

    def on_arm(self) -> None:
        self.start()

    # -- the mission's course
    def start(self) -> None:
        """From the current item (if one is set) or the first."""
        m = self.ap.mission
        first = m.current if 1 <= m.current < len(m.items) else 1
        m.done = False
        self.start_item(first)

    def mission_replaced(self) -> None:
        m = self.ap.mission
        if not m.has_nav_items():
            self.end()
        elif m.current >= len(m.items):
            self.start_item(1)

    def start_item(self, seq: int) -> None:
        ap = self.ap
        m, core = ap.mission, ap.core
        while seq < len(m.items) and m.items[seq].command not in NAV_COMMANDS:
            it = m.items[seq]
            if it.command == DO_CHANGE_SPEED and it.param2 > 0:
                ap.change_speed(it.param2)
            elif it.command == DO_CHANGE_SPEED and it.param2 == -2.0:
                ap.change_speed(None)
            m.reached(seq)
            seq += 1
        if seq >= len(m.items):
            self.end()
            return
        m.set_current(seq)
        it = self.item = m.items[seq]
        self.phase = ItemPhase.FLY
        self.leg = None
        ap.forget_touchdown()
        if it.command == NAV_TAKEOFF:
            alt = takeoff_altitude(it, ap.home_ned[2], ap.origin)
            if not ap.flying:
                ap.begin_takeoff(alt)
            else:
                p = core.ref_pos_ned
                core.hold_at([p[0], p[1], min(p[2], ap.home_ned[2] - alt)])
        elif it.command in (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME):
            pos = self._position(it)
            if pos is None:
                pos = list(core.ref_pos_ned)
            if not ap.flying:
                ap.begin_takeoff(max(ap.home_ned[2] - pos[2], 1.0))
            core.hold_at([pos[0], pos[1], min(pos[2], ap.vehicle.ground_z)])
        elif it.command == NAV_LAND:
            pos = self._position(it)
            approach = pos is not None and has_location(it)
            self.leg = LandItem(approach)
            core.hold_at([pos[0], pos[1], core.ref_pos_ned[2]] if approach else core.stopping_point())
        elif it.command == NAV_RTL:
            self.leg = ReturnHome(ap)

    def end(self) -> None:
        """The mission is over: hold where the vehicle stops."""
        ap = self.ap
        self.phase = ItemPhase.DONE
        self.leg = None
        if not ap.mission.done:
            ap.mission.done = True
            ap.say("Mission complete", Severity.INFO)
        if ap.flying:
            ap.core.hold_at(ap.core.stopping_point())

    def _position(self, it):
        ap = self.ap
        return item_position_ned(it, ap.core.ref_pos_ned, ap.home_ned[2], ap.origin)

    # -- per wake-up
    def update(self, dt: float) -> None:
        if self.phase is ItemPhase.FLY and isinstance(self.leg, ReturnHome):
            self.leg.update()

    def post(self) -> None:
        if self.phase is not ItemPhase.FLY and self.phase is not ItemPhase.HOLD:
            return
        ap = self.ap
        it, seq = self.item, ap.mission.current
        pos = ap.vehicle.pos_ned
        reached = ap.core.reached
        radius = ap.params["WPNAV_RADIUS"] / 100.0
        if it.command == NAV_TAKEOFF:
            if reached(max(radius, 0.3), pos):
                ap.landed_state = LandedState.IN_AIR
                ap.mission.reached(seq)
                self.start_item(seq + 1)
        elif it.command in (NAV_WAYPOINT, NAV_LOITER_TIME):
            r = acceptance_radius(it, radius)
            if self.phase is ItemPhase.FLY and reached(r, pos):
                self.phase = ItemPhase.HOLD
                ap.mission.reached(seq)
                self.hold_until = ap.t + hold_time(it)
            if self.phase is ItemPhase.HOLD and ap.t >= self.hold_until:
                self.start_item(seq + 1)
        elif it.command == NAV_LOITER_UNLIM:
            if self.phase is ItemPhase.FLY and reached(radius, pos):
                self.phase = ItemPhase.HOLD
                ap.mission.reached(seq)
        elif it.command == NAV_LAND:
            if self.leg.phase is LandPhase.APPROACH and reached(radius, pos):
                self.leg.phase = LandPhase.DESCEND
        # NAV_RTL: ReturnHome moves on in update(); its landing ends in on_touchdown

    def on_touchdown(self) -> None:
        if self.phase is ItemPhase.FLY:
            self.ap.mission.reached(self.ap.mission.current)
            self.phase = ItemPhase.DONE
            self.ap.mission.done = True
            self.ap.say("Mission complete", Severity.INFO)
