"""Missions: the items as uploaded, what the autopilot can fly, and where an item points.

ArduPilot conventions: item 0 is home (flying starts at 1). Items keep MISSION_ITEM_INT's fields,
with x/y already scaled to degrees (global frames) or metres (local). AUTO (`modes/auto.py`)
flies them; this module only holds them and answers questions about them.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from quadswarm.geodesy import ARDUPILOT, Geodetic

from .control import ALT_LIMIT_M, POS_LIMIT_M

# mission commands (MAV_CMD_*)
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF = 16, 17, 19, 20, 21, 22
DO_CHANGE_SPEED = 178
NAV_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF)
SUPPORTED_MISSION_COMMANDS = NAV_COMMANDS + (DO_CHANGE_SPEED,)

# MAV_FRAME numbers
FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_MISSION, FRAME_GLOBAL_REL = 0, 1, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT = 5, 6
GLOBAL_FRAMES = (FRAME_GLOBAL, FRAME_GLOBAL_REL, FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT)
RELATIVE_ALT_FRAMES = (FRAME_GLOBAL_REL, FRAME_GLOBAL_REL_INT)        # altitude above home
AMSL_FRAMES = (FRAME_GLOBAL, FRAME_GLOBAL_INT)                        # altitude above mean sea level
MISSION_FRAMES = GLOBAL_FRAMES + (FRAME_LOCAL_NED, FRAME_MISSION)


@dataclass
class MissionItem:
    """One item as uploaded (MISSION_ITEM_INT fields; x/y already scaled to degrees or metres)."""
    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0        # lat deg (global frames) or north m (local)
    y: float = 0.0        # lon deg or east m
    z: float = 0.0        # alt m (frame-dependent) or down m
    autocontinue: int = 1


class ItemProblem(enum.Enum):
    """Why an item can not be flown; the mission protocol answers each with its own MAV_MISSION_RESULT."""
    UNSUPPORTED_COMMAND = enum.auto()
    UNSUPPORTED_FRAME = enum.auto()
    INVALID = enum.auto()


@dataclass(frozen=True)
class ItemRefusal:
    problem: ItemProblem
    reason: str


def check_mission_item(it: MissionItem) -> ItemRefusal | None:
    """None if the autopilot can fly this item, else what is wrong with it."""
    if it.command not in SUPPORTED_MISSION_COMMANDS:
        return ItemRefusal(ItemProblem.UNSUPPORTED_COMMAND, f"unsupported command {it.command}")
    if it.frame not in MISSION_FRAMES:
        return ItemRefusal(ItemProblem.UNSUPPORTED_FRAME, f"unsupported frame {it.frame}")
    for v in (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z):
        if not math.isfinite(v):
            return ItemRefusal(ItemProblem.INVALID, "non-finite value")
    if it.frame in GLOBAL_FRAMES:
        if not (-90.0 <= it.x <= 90.0 and -180.0 <= it.y <= 180.0):
            return ItemRefusal(ItemProblem.INVALID, "latitude/longitude out of range")
    elif it.frame == FRAME_LOCAL_NED and max(abs(it.x), abs(it.y)) > POS_LIMIT_M:
        return ItemRefusal(ItemProblem.INVALID, "position out of range")
    if abs(it.z) > ALT_LIMIT_M:
        return ItemRefusal(ItemProblem.INVALID, "altitude out of range")
    return None


def item_position_ned(it: MissionItem, here_ne, home_d: float, origin: Geodetic):
    """NED position (swarm frame, m) of an item's location, or None where the item has none (MISSION frame).

    here_ne: where "here" is (a global item with lat = lon = 0 means the current position);
    home_d: home's down coordinate (altitudes above home are measured from it).
    """
    if it.frame == FRAME_LOCAL_NED:
        return [it.x, it.y, it.z]
    if it.frame == FRAME_MISSION:
        return None
    if it.x == 0.0 and it.y == 0.0:
        n, e = here_ne[0], here_ne[1]
    else:
        n, e, _ = ARDUPILOT.to_ned(Geodetic(it.x, it.y, 0.0), origin)
    d = home_d - it.z if it.frame in RELATIVE_ALT_FRAMES else origin.alt - it.z
    return [n, e, d]


def takeoff_altitude(it: MissionItem, home_d: float, origin: Geodetic) -> float:
    """A NAV_TAKEOFF item's altitude above home, m (at least 0.5)."""
    if it.frame == FRAME_LOCAL_NED:
        alt = home_d - it.z
    elif it.frame in AMSL_FRAMES:
        alt = it.z - (origin.alt - home_d)
    else:
        alt = it.z
    return max(alt, 0.5)


class Progress(enum.Enum):
    """A mission event the ground station hears about."""
    REACHED = "reached"        # MISSION_ITEM_REACHED seq
    CURRENT = "current"        # MISSION_CURRENT: the item in progress changed


class Mission:
    """The uploaded items, the one in progress, and the progress events not yet told."""

    def __init__(self):
        self.items: list[MissionItem] = []
        self.current = 0          # seq of the item in progress (0 = home, flying starts at 1)
        self.done = False         # flown to the end (or ended by a landing)
        self.events: list[tuple[Progress, int]] = []

    def replace(self, items) -> None:
        self.items = list(items)
        self.done = False

    def has_nav_items(self) -> bool:
        return any(it.command in NAV_COMMANDS for it in self.items[1:])

    def reached(self, seq: int) -> None:
        self.events.append((Progress.REACHED, seq))

    def set_current(self, seq: int) -> None:
        self.current = seq
        self.events.append((Progress.CURRENT, seq))
