"""The parameter table a ground station reads and sets (PARAM protocol), and its files.

ArduCopter names and units where one exists (cm, cm/s, cdeg/s, ms); the SIM_, STAT_, AVD_ and
BATT_ groups follow ArduPilot's SITL / battery naming. Each definition carries its range (PARAM_SET
outside it is refused) and a one-line meaning. A table's order is the PARAM_VALUE index.

Files are ArduPilot/MAVProxy ".parm" text: "NAME VALUE" (or "NAME,VALUE") per line, '#' comments.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

from quadswarm.dialect import COPTER_MODES

from .results import ACCEPTED, Outcome


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    lo: float
    hi: float
    kind: str = "f"          # "f" REAL32, "i" INT32
    doc: str = ""
    readonly: bool = False
    choices: tuple = ()      # ((value, name), ...): an enumeration, only these values are allowed


PARAM_DEFS: tuple[ParamDef, ...] = (
    ParamDef("SYSID_THISMAV", 1, 1, 250, "i", "this vehicle's MAVLink system id (fixed by --sysid)", readonly=True),
    ParamDef("SYSID_MYGCS", 255, 1, 255, "i", "ground station sysid whose HEARTBEAT counts for the GCS failsafe"),
    ParamDef("INITIAL_MODE", COPTER_MODES["GUIDED"], 0, 255, "i", "flight mode at boot"),
    ParamDef("WPNAV_SPEED", 500, 20, 2000, "f", "horizontal speed limit, cm/s"),
    ParamDef("WPNAV_SPEED_UP", 250, 10, 1000, "f", "climb speed limit, cm/s"),
    ParamDef("WPNAV_SPEED_DN", 150, 10, 500, "f", "descent speed limit, cm/s"),
    ParamDef("WPNAV_ACCEL", 200, 50, 500, "f", "horizontal acceleration limit, cm/s^2 (200 tilts the reference "
             "11.5 deg, inside the 12 deg the thesis trusts its linear model to, and the vehicle peaks ~2.4 deg above "
             "that where the jerk switches; ArduCopter's 250 tilts 14 deg)"),
    ParamDef("WPNAV_ACCEL_Z", 100, 50, 500, "f", "vertical acceleration limit, cm/s^2"),
    ParamDef("WPNAV_RADIUS", 200, 5, 1000, "f", "waypoint acceptance radius, cm"),
    ParamDef("PSC_JERK_XY", 5.0, 0.5, 100, "f", "horizontal jerk limit of the shaped reference, m/s^3 (ArduCopter's "
             "name and default): the acceleration, and the tilt carrying it, ramps at most this fast"),
    ParamDef("PSC_JERK_Z", 5.0, 0.5, 100, "f", "vertical jerk limit of the shaped reference, m/s^3 (ArduCopter's name and default)"),
    ParamDef("PSC_VEL_FF", 1.0, 0, 1, "f", "share of the shaped reference's velocity, acceleration and jerk passed "
             "to the LQR as feed-forward. 1: the vehicle flies the S-curve itself and stays on it; below 1 it "
             "trails its reference (0.5: 3.7 m behind at 5 m/s) and the position loop closes the rest"),
    ParamDef("ATC_SLEW_YAW", 6000, 500, 18000, "f", "yaw slew rate limit, cdeg/s"),
    ParamDef("LAND_SPEED", 50, 30, 200, "f", "final descent speed, cm/s"),
    ParamDef("LAND_SPEED_HIGH", 0, 0, 500, "f", "descent speed above LAND_ALT_LOW, cm/s (0: WPNAV_SPEED_DN)"),
    ParamDef("LAND_ALT_LOW", 1000, 100, 10000, "f", "altitude below which LAND slows to LAND_SPEED, cm"),
    ParamDef("RTL_ALT", 1500, 0, 300000, "f", "RTL return altitude above home, cm (0: current altitude)"),
    ParamDef("RTL_SPEED", 0, 0, 2000, "f", "RTL horizontal speed, cm/s (0: WPNAV_SPEED)"),
    ParamDef("RTL_LOIT_TIME", 5000, 0, 60000, "f", "RTL hover above home before landing, ms"),
    ParamDef("GUID_TIMEOUT", 3, 0.1, 60, "f", "GUIDED: a velocity / feed-forward setpoint lapses after this many s "
             "without a new one (the vehicle brakes and holds)"),
    ParamDef("DISARM_DELAY", 10, 0, 127, "i", "auto-disarm after this many s armed on the ground (0: never)"),
    ParamDef("ARMING_CHECK", 1, 0, 1, "i", "1: run the pre-arm checks, 0: skip them"),
    ParamDef("FS_GCS_ENABLE", 0, 0, 7, "i", "GCS failsafe: 0 off, 1 RTL, 5 LAND, 7 BRAKE then LAND after FS_GCS_HOLD"),
    ParamDef("FS_GCS_TIMEOUT", 5, 2, 120, "f", "GCS failsafe: seconds without a GCS HEARTBEAT"),
    ParamDef("FS_GCS_HOLD", 10, 0, 600, "f", "GCS failsafe 7: seconds to hold (BRAKE) before landing; 0 holds for good (ArduCopter)"),
    ParamDef("FENCE_ENABLE", 0, 0, 1, "i", "geofence on (1) or off (0): the circle and the altitude limit below"),
    ParamDef("FENCE_RADIUS", 300, 5, 10000, "f", "geofence circle around home, m: a target beyond it is refused, "
             "flying out of it triggers FENCE_ACTION"),
    ParamDef("FENCE_ALT_MAX", 100, 1, 1000, "f", "geofence ceiling, m above home (also caps RTL_ALT, less "
             "FENCE_MARGIN)"),
    ParamDef("FENCE_ACTION", 1, 0, 5, "i", "on a fence breach: 1 RTL (LAND if RTL is refused), 2 LAND "
             "(ArduCopter's numbers; its 0, 3, 4, 5 are refused)", choices=((1, "RTL"), (2, "LAND"))),
    ParamDef("FENCE_MARGIN", 2, 0, 10, "f", "m inside the ceiling that RTL returns at, at most"),
    ParamDef("BATT_CAPACITY", 20000, 100, 1000000, "f", "battery capacity, mAh (3S pack; the thesis motors draw ~350 W)"),
    ParamDef("BATT_ARM_VOLT", 0, 0, 13, "f", "pre-arm: minimum battery voltage, V"),
    ParamDef("SIM_GPS_DISABLE", 0, 0, 1, "i", "1: simulate a lost GPS (no fix, unhealthy, arming refused)"),
    ParamDef("AVD_ENABLE", 1, 0, 1, "i", "on-board neighbour avoidance on/off (neighbours from the Zenoh plane)"),
    ParamDef("AVD_DIST", 1.0, 0.1, 50, "f", "d, m: repulsion (eqs 6.5-6.8) acts on neighbours closer than this, and "
             "braking keeps the gap from closing below it"),
    ParamDef("AVD_K_REP", 2.0, 0, 50, "f", "k_rep, 1/s: m/s of escape per m of intrusion inside AVD_DIST (eqs 6.5-6.8)"),
    ParamDef("AVD_BRAKE_ACC", 100, 10, 500, "f", "deceleration the braking term plans with, cm/s^2 (below "
             "WPNAV_ACCEL: the vehicle trails its reference)"),
    ParamDef("AVD_SIDESTEP", 1.0, 0, 3, "f", "share of the approach speed withheld by braking that is flown to the "
             "right instead (two vehicles head-on both step right and pass; 0: none)"),
    ParamDef("AVD_ALT_MIN", 1.0, 0, 100, "f", "m above the ground below which the avoidance never pushes a vehicle "
             "(its own target may still lie lower)"),
    ParamDef("ZN_RATE", 20, 1, 100, "f", "Zenoh state publish rate, Hz of sim time"),
    ParamDef("ZN_RANGE", 15, 1, 200, "f", "sensing range D, m: neighbours within it are kept; a closing speed v is "
             "braked in time if ZN_RANGE >= AVD_DIST + v^2 / (2 AVD_BRAKE_ACC)"),
    ParamDef("ZN_STALE", 0.5, 0.05, 10, "f", "a neighbour not heard for this many sim s is dropped"),
    ParamDef("STAT_BADPKT", 0, 0, 2**31 - 1, "i", "malformed MAVLink packets dropped since boot", readonly=True),
    ParamDef("STAT_SIGN_BAD", 0, 0, 2**31 - 1, "i", "MAVLink frames refused by signing since boot: unsigned, "
             "wrongly signed or replayed (STAT_SIGN_RPL of them replays)", readonly=True),
    ParamDef("STAT_SIGN_RPL", 0, 0, 2**31 - 1, "i", "correctly signed MAVLink frames refused as replays (an old or "
             "repeated timestamp) since boot", readonly=True),
    ParamDef("STAT_RUNTIME", 0, 0, 2**31 - 1, "i", "sim seconds since boot", readonly=True),
    ParamDef("STAT_ZN_NBRS", 0, 0, 250, "i", "neighbours in the table now", readonly=True),
    ParamDef("STAT_ZN_RX", 0, 0, 2**31 - 1, "i", "neighbour messages heard since boot", readonly=True),
    ParamDef("STAT_ZN_BAD", 0, 0, 2**31 - 1, "i", "neighbour messages dropped as malformed since boot", readonly=True),
)


class Params:
    """The parameter table: ordered names (PARAM_VALUE index = position), typed values, ranges."""

    def __init__(self, defs=PARAM_DEFS):
        self.defs = {d.name: d for d in defs}
        self.names = [d.name for d in defs]
        self.index = {n: i for i, n in enumerate(self.names)}
        self.values = {d.name: float(d.default) for d in defs}

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __contains__(self, name) -> bool:
        return name in self.values

    def __len__(self) -> int:
        return len(self.names)

    def force(self, name: str, value: float) -> None:
        """Set without checks: the program's own values (sysid, the STAT_ counters)."""
        self.values[name] = float(value)

    def set(self, name: str, value: float) -> Outcome:
        d = self.defs.get(name)
        if d is None:
            return Outcome.denied(f"unknown parameter {name}")
        try:
            value = float(value)
        except (TypeError, ValueError):
            return Outcome.denied(f"{name}: not a number")
        if not math.isfinite(value):
            return Outcome.denied(f"{name}: value not finite")
        if d.readonly:
            return Outcome.denied(f"{name} is read-only")
        if not d.lo <= value <= d.hi:
            return Outcome.denied(f"{name} out of range {d.lo:g}..{d.hi:g}")
        if d.choices and value not in dict(d.choices):
            return Outcome.denied(f"{name}: {'/'.join(f'{v} {n}' for v, n in d.choices)} only")
        if d.kind == "i":
            value = float(round(value))
        self.values[name] = value
        return ACCEPTED

    def load(self, path: str) -> list[str]:
        """Load a parameter file; returns the problems found (unknown names, bad values)."""
        problems = []
        with open(path, encoding="utf-8") as f:
            for lineno, line in enumerate(f, 1):
                line = line.split("#", 1)[0].strip()
                if not line:
                    continue
                parts = line.replace(",", " ").split()
                if len(parts) != 2:
                    problems.append(f"{path}:{lineno}: expected NAME VALUE")
                    continue
                name, text = parts
                if name in self.defs and self.defs[name].readonly:
                    continue                      # a saved read-only value is only informational
                done = self.set(name, text)
                if not done.ok:
                    problems.append(f"{path}:{lineno}: {done.reason}")
        return problems

    def save(self, path: str) -> None:
        """Write every writable parameter; atomic (a crash mid-write leaves the old file)."""
        tmp = f"{path}.tmp{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as f:
            for n in self.names:
                d = self.defs[n]
                if d.readonly:
                    continue
                v = self.values[n]
                f.write(f"{n} {int(v) if d.kind == 'i' else repr(v)}\n")
        os.replace(tmp, path)
