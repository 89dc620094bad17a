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
    param: int = 0            # the offending field, 1..7 (param1..4, x, y, z), 0: the item as a whole


# What each field of each command means here (MAV_CMD in MAVLink's common.xml). MAVLink lets a float
# field carry NaN, an integer field INT32_MAX, to mean "optional: use the default" (the MAV_CMD enum's
# rule; item_from_msg turns INT32_MAX in x/y into NaN). Field kinds:
#   NEED  a number is required (NaN refused)
#   OPT   NaN means the default noted in the command's row
#   YAW   param4's heading: NaN is the spec's "current system yaw heading mode"; this autopilot keeps its
#         heading in AUTO whatever the value (as ArduCopter does for these commands)
#   LAT, LON  NaN: the current position (so does 0 / 0, ArduPilot's convention)
#   ALT   NaN: the current altitude
#   NONE  empty, reserved, or not for multicopters: any value (NaN included) is ignored
# An infinite value is refused in any field.
NEED, OPT, YAW, LAT, LON, ALT, NONE = "need", "opt", "yaw", "lat", "lon", "alt", "none"
FIELD_NAMES = ("param1", "param2", "param3", "param4", "x", "y", "z")
COMMAND_FIELDS = {
    NAV_WAYPOINT: ((OPT, "hold, NaN 0 s"), (OPT, "acceptance radius, NaN WPNAV_RADIUS"), (NONE, "pass radius"),
                   (YAW, "yaw"), (LAT, "latitude"), (LON, "longitude"), (ALT, "altitude")),
    NAV_LOITER_UNLIM: ((NONE, ""), (NONE, ""), (NONE, "radius (not multicopters)"), (YAW, "yaw"),
                       (LAT, "latitude"), (LON, "longitude"), (ALT, "altitude")),
    NAV_LOITER_TIME: ((NEED, "loiter time"), (NONE, ""), (NONE, "radius (not multicopters)"), (YAW, "yaw"),
                      (LAT, "latitude"), (LON, "longitude"), (ALT, "altitude")),
    NAV_RTL: ((NONE, ""),) * 7,
    NAV_LAND: ((NONE, "abort altitude"), (NONE, "precision land mode"), (NONE, ""), (YAW, "yaw"),
               (LAT, "latitude"), (LON, "longitude"), (NONE, "landing altitude (the ground)")),
    NAV_TAKEOFF: ((NONE, "pitch (not multicopters)"), (NONE, ""), (NONE, "flags"), (YAW, "yaw"),
                  (NONE, "latitude (takes off where it is)"), (NONE, "longitude"), (NEED, "altitude")),
    DO_CHANGE_SPEED: ((NONE, "speed type"), (NEED, "speed, -1 no change, -2 default"), (NONE, "throttle"),
                      (NONE, "reserved"), (NONE, "reserved"), (NONE, "reserved"), (NONE, "reserved")),
}


def item_fields(it: MissionItem) -> tuple:
    return (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)


def check_mission_item(it: MissionItem) -> ItemRefusal | None:
    """None if the autopilot can fly this item, else what is wrong with it (and which field)."""
    if it.command not in SUPPORTED_MISSION_COMMANDS:
        return ItemRefusal(ItemProblem.UNSUPPORTED_COMMAND, f"unsupported command {it.command}")
    if it.frame not in MISSION_FRAMES:
        return ItemRefusal(ItemProblem.UNSUPPORTED_FRAME, f"unsupported frame {it.frame}")
    for i, (v, (kind, meaning)) in enumerate(zip(item_fields(it), COMMAND_FIELDS[it.command]), 1):
        label = meaning.split(",")[0] or FIELD_NAMES[i - 1]
        if math.isinf(v):
            return ItemRefusal(ItemProblem.INVALID, f"{FIELD_NAMES[i - 1]} infinite ({label})", i)
        if math.isnan(v) and kind == NEED:
            return ItemRefusal(ItemProblem.INVALID, f"{FIELD_NAMES[i - 1]} NaN ({label})", i)
    kinds = [k for k, _ in COMMAND_FIELDS[it.command]]
    if it.frame in GLOBAL_FRAMES:
        if kinds[4] == LAT and not (-90.0 <= it.x <= 90.0 or math.isnan(it.x)):
            return ItemRefusal(ItemProblem.INVALID, "x out of range (latitude)", 5)
        if kinds[5] == LON and not (-180.0 <= it.y <= 180.0 or math.isnan(it.y)):
            return ItemRefusal(ItemProblem.INVALID, "y out of range (longitude)", 6)
    elif it.frame == FRAME_LOCAL_NED:
        for i in (4, 5):
            if kinds[i] in (LAT, LON) and abs(item_fields(it)[i]) > POS_LIMIT_M:
                return ItemRefusal(ItemProblem.INVALID, f"{FIELD_NAMES[i]} out of range (position)", i + 1)
    if kinds[6] in (ALT, NEED) and abs(it.z) > ALT_LIMIT_M:
        return ItemRefusal(ItemProblem.INVALID, "z out of range (altitude)", 7)
    if it.command == DO_CHANGE_SPEED and not (it.param2 > 0.0 or it.param2 in (-1.0, -2.0, 0.0)):
        return ItemRefusal(ItemProblem.INVALID, "param2 negative (speed)", 2)
    return None


def hold_time(it: MissionItem) -> float:
    """NAV_WAYPOINT's hold / NAV_LOITER_TIME's time, s (NaN: none)."""
    return it.param1 if it.param1 > 0.0 else 0.0


def acceptance_radius(it: MissionItem, default: float) -> float:
    """NAV_WAYPOINT's acceptance radius, m (0 or NaN: the default, WPNAV_RADIUS)."""
    return it.param2 if it.command == NAV_WAYPOINT and it.param2 > 0.0 else default


def has_location(it: MissionItem) -> bool:
    """The item names a place (not "here": lat = lon = 0, or both NaN)."""
    if it.frame == FRAME_MISSION:
        return False
    x, y = it.x, it.y
    if it.frame in GLOBAL_FRAMES and x == 0.0 and y == 0.0:
        return False
    return not (math.isnan(x) and math.isnan(y))


def item_position_ned(it: MissionItem, here_ned, home_d: float, origin: Geodetic):
    """NED position (swarm frame, m) of an item's location, or None where the item has none (MISSION frame).

    here_ned: where "here" is (the reference): a global item with lat = lon = 0 means the current
    position, a NaN latitude, longitude or altitude the current one on that axis; home_d: home's down
    coordinate (altitudes above home are measured from it).
    """
    if it.frame == FRAME_MISSION:
        return None
    if it.frame == FRAME_LOCAL_NED:
        n, e, d = it.x, it.y, it.z
    else:
        if not has_location(it):
            n, e = here_ned[0], here_ned[1]
        else:
            lat = it.x if not math.isnan(it.x) else None
            lon = it.y if not math.isnan(it.y) else None
            here_geo = ARDUPILOT.to_geodetic((here_ned[0], here_ned[1], 0.0), origin)
            n, e, _ = ARDUPILOT.to_ned(Geodetic(here_geo.lat if lat is None else lat,
                                                here_geo.lon if lon is None else lon, 0.0), origin)
            if lat is None:
                n = here_ned[0]
            if lon is None:
                e = here_ned[1]
        d = home_d - it.z if it.frame in RELATIVE_ALT_FRAMES else origin.alt - it.z
    return [here_ned[0] if math.isnan(n) else n, here_ned[1] if math.isnan(e) else e,
            here_ned[2] if math.isnan(d) else d]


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
