"""The autopilot: ArduCopter-like modes, arming, reference shaping, failsafe and missions.

Pure logic on sim time: no sockets, no wall clock. The agent calls, once per wake-up,

    ap.update(dt)        # shape the reference for the next dt seconds and hand it to the vehicle
    vehicle.advance(dt)  # physics
    ap.post()            # touchdown, waypoint reached, failsafe: things decided from the new state

and, between wake-ups, the command methods (``arm``, ``set_mode``, ``takeoff``,
``set_guided_target``, ...). Every refusal returns ``(False, reason)`` and queues a
STATUSTEXT-worthy message in ``ap.messages``; events the ground station wants to hear
about (MISSION_ITEM_REACHED, mission current changes) go to ``ap.events``.

The LQR under it is a position controller: a big step in its reference tips the vehicle
over. So the autopilot never steps the reference: it moves a reference point toward the
target at limited horizontal / climb / descent speeds and accelerations (WPNAV_* / LAND_*
parameters, ArduCopter names and units: cm, cm/s, cm/s^2) and passes that reference
velocity to the vehicle as feed-forward.

Anything the vehicle needs is read through a narrow interface (pos_ned, vel_ned, euler,
landed, ground_z, t, arm/disarm/armed, set_reference), so tests can drive it with a stub.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

from quadswarm.dialect import COPTER_MODE_NAMES, COPTER_MODES
from quadswarm.geodesy import ARDUPILOT, DEFAULT_ORIGIN, Geodetic

# ---------------------------------------------------------------- modes (ArduCopter numbers)
AUTO, GUIDED, LOITER, RTL, LAND, BRAKE = (COPTER_MODES[n] for n in ("AUTO", "GUIDED", "LOITER", "RTL", "LAND", "BRAKE"))
MODE_NAMES = COPTER_MODE_NAMES
ARMABLE_MODES = (GUIDED, LOITER, BRAKE, AUTO)

FORCE_DISARM_MAGIC = 21196   # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air
FORCE_ARM_MAGIC = 2989       # ... param2: arm, skipping the pre-arm checks (ArduPilot's value)

# mission commands (MAV_CMD_*)
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF = 16, 17, 19, 20, 21, 22
DO_CHANGE_SPEED = 178
SUPPORTED_MISSION_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND,
                              NAV_TAKEOFF, DO_CHANGE_SPEED)
NAV_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF)

# landed states (MAV_LANDED_STATE)
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4

# STATUSTEXT severities
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6

POS_LIMIT_M = 100_000.0       # a target farther than this from the origin is refused
ALT_LIMIT_M = 10_000.0


# ---------------------------------------------------------------- parameters
@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    lo: float
    hi: float
    kind: str = "f"          # "f" REAL32, "i" INT32
    doc: str = ""
    readonly: bool = False


# ArduCopter names and units where one exists (cm, cm/s, cdeg/s, ms); the SIM_, STAT_, AVD_ and
# BATT_ groups follow ArduPilot's SITL / battery naming. Ranges guard PARAM_SET.
PARAM_DEFS: tuple[ParamDef, ...] = (
    ParamDef("SYSID_THISMAV", 1, 1, 250, "i", "this vehicle's MAVLink system id (fixed by --sysid)", readonly=True),
    ParamDef("SYSID_MYGCS", 255, 1, 255, "i", "ground station sysid whose HEARTBEAT counts for the GCS failsafe"),
    ParamDef("INITIAL_MODE", GUIDED, 0, 255, "i", "flight mode at boot"),
    ParamDef("WPNAV_SPEED", 500, 20, 2000, "f", "horizontal speed limit, cm/s"),
    ParamDef("WPNAV_SPEED_UP", 250, 10, 1000, "f", "climb speed limit, cm/s"),
    ParamDef("WPNAV_SPEED_DN", 150, 10, 500, "f", "descent speed limit, cm/s"),
    ParamDef("WPNAV_ACCEL", 200, 50, 500, "f", "horizontal acceleration limit, cm/s^2 (200 keeps the tilt under "
             "the 12 deg the thesis trusts its linear model to; ArduCopter's 250 reaches 14 deg)"),
    ParamDef("WPNAV_ACCEL_Z", 100, 50, 500, "f", "vertical acceleration limit, cm/s^2"),
    ParamDef("WPNAV_RADIUS", 200, 5, 1000, "f", "waypoint acceptance radius, cm"),
    ParamDef("PSC_VEL_FF", 0.5, 0, 1, "f", "share of the shaped reference's velocity and acceleration passed "
             "to the LQR as feed-forward. 0.5: gentle (20 m move: 10.6 deg peak tilt, no speed overshoot) but "
             "trails its reference by up to 3.7 m at 5 m/s; 1: trails by 0.16 m, with a 6 % speed overshoot "
             "and a 19 deg tilt transient where the shaped acceleration steps"),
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
    ParamDef("FS_GCS_HOLD", 10, 0, 600, "f", "GCS failsafe 7: seconds to hold (BRAKE) before landing"),
    ParamDef("BATT_CAPACITY", 20000, 100, 1000000, "f", "battery capacity, mAh (3S pack; the thesis motors draw ~350 W)"),
    ParamDef("BATT_ARM_VOLT", 0, 0, 13, "f", "pre-arm: minimum battery voltage, V"),
    ParamDef("SIM_GPS_DISABLE", 0, 0, 1, "i", "1: simulate a lost GPS (no fix, unhealthy, arming refused)"),
    ParamDef("AVD_ENABLE", 1, 0, 1, "i", "neighbour repulsion on/off (zenoh neighbour data)"),
    ParamDef("AVD_DIST", 1.0, 0.1, 50, "f", "repulsion sensing range D, m"),
    ParamDef("AVD_K_REP", 1.0, 0, 100, "f", "repulsion gain k_rep"),
    ParamDef("STAT_BADPKT", 0, 0, 2**31 - 1, "i", "malformed MAVLink packets dropped since boot", readonly=True),
    ParamDef("STAT_RUNTIME", 0, 0, 2**31 - 1, "i", "sim seconds since boot", readonly=True),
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
        """Set without checks (the program's own values: sysid, counters)."""
        self.values[name] = float(value)

    def set(self, name: str, value: float) -> tuple[bool, str]:
        d = self.defs.get(name)
        if d is None:
            return False, f"unknown parameter {name}"
        try:
            value = float(value)
        except (TypeError, ValueError):
            return False, f"{name}: not a number"
        if not math.isfinite(value):
            return False, f"{name}: value not finite"
        if d.readonly:
            return False, f"{name} is read-only"
        if not d.lo <= value <= d.hi:
            return False, f"{name} out of range {d.lo:g}..{d.hi:g}"
        if d.kind == "i":
            value = float(round(value))
        self.values[name] = value
        return True, ""

    # -- files: ArduPilot/MAVProxy ".parm" text, "NAME VALUE" (or "NAME,VALUE") per line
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
                    continue                      # saved read-only values are informational
                ok, why = self.set(name, text)
                if not ok:
                    problems.append(f"{path}:{lineno}: {why}")
        return problems

    def save(self, path: str) -> None:
        tmp = f"{path}.tmp{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as f:
            for n in self.names:
                d = self.defs[n]
                if d.readonly:
                    continue
                v = self.values[n]
                f.write(f"{n} {int(v) if d.kind == 'i' else repr(v)}\n")
        os.replace(tmp, path)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ---------------------------------------------------------------- mission items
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


FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_MISSION, FRAME_GLOBAL_REL = 0, 1, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT = 5, 6
FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 7, 8, 9
MISSION_FRAMES = (FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_MISSION, FRAME_GLOBAL_REL, FRAME_GLOBAL_INT,
                  FRAME_GLOBAL_REL_INT)


def check_mission_item(it: MissionItem) -> str:
    """'' if the autopilot can fly this item, else why not."""
    if it.command not in SUPPORTED_MISSION_COMMANDS:
        return f"unsupported command {it.command}"
    if it.frame not in MISSION_FRAMES:
        return f"unsupported frame {it.frame}"
    for v in (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z):
        if not math.isfinite(v):
            return "non-finite value"
    if it.frame in (FRAME_GLOBAL, FRAME_GLOBAL_REL, FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT):
        if not (-90.0 <= it.x <= 90.0 and -180.0 <= it.y <= 180.0):
            return "latitude/longitude out of range"
    elif it.frame == FRAME_LOCAL_NED and max(abs(it.x), abs(it.y)) > POS_LIMIT_M:
        return "position out of range"
    if abs(it.z) > ALT_LIMIT_M:
        return "altitude out of range"
    return ""


# ---------------------------------------------------------------- the autopilot
@dataclass
class _Target:
    """What the reference is steered to: a point that may itself move at vel (feed-forward)."""
    pos: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw: float = 0.0
    yaw_rate: float = 0.0


class Autopilot:
    def __init__(self, vehicle, params: Params | None = None, origin: Geodetic = DEFAULT_ORIGIN):
        self.v = vehicle
        self.p = params or Params()
        self.origin = origin                        # the swarm's LOCAL_NED origin
        pos = vehicle.pos_ned
        self.home = [pos[0], pos[1], vehicle.ground_z]   # launch point, NED (RTL returns above it)
        yaw = vehicle.euler[2]
        self.ref_pos = list(pos)
        self.ref_vel = [0.0, 0.0, 0.0]
        self.ref_yaw = yaw
        self.tgt = _Target(list(pos), [0.0, 0.0, 0.0], yaw, 0.0)
        mode = int(self.p["INITIAL_MODE"])
        self.mode = mode if mode in MODE_NAMES else GUIDED
        self.flying = False               # the autopilot is flying (took off, not yet touched down)
        self.landed_state = LANDED_ON_GROUND
        self.messages: list[tuple[int, str]] = []   # (severity, text) -> STATUSTEXT
        self.events: list[tuple[str, int]] = []     # ("reached", seq) / ("current", seq)
        self.speed_h_override = 0.0       # m/s from DO_CHANGE_SPEED (0: parameter)
        # An outside horizontal velocity (NED m/s) that pushes the target (and feeds the reference) while
        # flying, within the speed limits: the hook for neighbour repulsion (zenoh neighbour data, the next
        # step). Zero by default.
        self.external_vel = [0.0, 0.0, 0.0]
        self._sp_t = 0.0                  # sim time of the last GUIDED setpoint with a velocity
        self._vel_only = False            # GUIDED velocity control: no position to catch up
        # phases
        self._sub = ""                    # RTL / AUTO sub-phase
        self._phase_t = 0.0
        self._touch_t = None              # sim time the vehicle first sat on the ground while landing
        self._armed_ground_t = None       # for DISARM_DELAY
        # GCS failsafe
        self.gcs_seen = False
        self.gcs_last = 0.0
        self.failsafe = False
        self._fs_hold_until = None
        # mission
        self.mission: list[MissionItem] = []
        self.mission_current = 0          # seq of the item in progress (0 = home, start at 1)
        self._item_state = ""             # "", "fly", "hold", "done"
        self._hold_until = 0.0
        self._mission_done = False
        self.gps_ok = True
        self._sync_target_to_vehicle()

    # ------------------------------------------------------------ helpers
    def say(self, text: str, severity: int = SEV_INFO) -> None:
        self.messages.append((severity, text[:50]))

    @property
    def t(self) -> float:
        return self.v.t

    @property
    def armed(self) -> bool:
        return bool(self.v.armed)

    def _sync_target_to_vehicle(self):
        pos = self.v.pos_ned
        self.ref_pos = list(pos)
        self.ref_vel = [0.0, 0.0, 0.0]
        self.ref_yaw = self.v.euler[2]
        self._hold_at(list(pos), self.ref_yaw)

    def _hold_at(self, pos, yaw=None):
        self.tgt.pos = [float(pos[0]), float(pos[1]), float(pos[2])]
        self.tgt.vel = [0.0, 0.0, 0.0]
        self._vel_only = False
        self.tgt.yaw_rate = 0.0
        if yaw is not None:
            self.tgt.yaw = yaw

    def stopping_point(self):
        """Where the reference comes to rest if it brakes now at the acceleration limits."""
        a = self.p["WPNAV_ACCEL"] / 100.0
        az = self.p["WPNAV_ACCEL_Z"] / 100.0
        vx, vy, vz = self.ref_vel
        return [self.ref_pos[0] + vx * abs(vx) / (2 * a), self.ref_pos[1] + vy * abs(vy) / (2 * a),
                self.ref_pos[2] + vz * abs(vz) / (2 * az)]

    def _clamp_ground(self, z: float) -> float:
        return min(z, self.v.ground_z)

    def altitude(self) -> float:
        """Height above home, m."""
        return self.home[2] - self.v.pos_ned[2]

    def _speed_h(self) -> float:
        if self.speed_h_override > 0:
            return self.speed_h_override
        if self.mode == RTL and self.p["RTL_SPEED"] > 0:
            return self.p["RTL_SPEED"] / 100.0
        return self.p["WPNAV_SPEED"] / 100.0

    # ------------------------------------------------------------ health and arming
    def prearm_problem(self) -> str:
        if not self.gps_ok or self.p["SIM_GPS_DISABLE"] >= 1:
            return "PreArm: GPS: no 3D fix"
        if self.battery_volts < self.p["BATT_ARM_VOLT"]:
            return "PreArm: Battery below minimum arming voltage"
        return ""

    battery_volts = 12.6      # the agent's battery model overwrites this each wake

    def healthy(self) -> bool:
        return self.p["ARMING_CHECK"] < 1 or not self.prearm_problem()

    def arm(self, force: bool = False) -> tuple[bool, str]:
        if self.armed:
            return True, ""
        if self.mode not in ARMABLE_MODES:
            return self._refuse(f"Arm: Mode {MODE_NAMES[self.mode]} not armable")
        if self.mode == AUTO and not self._has_nav_items():
            return self._refuse("Arm: AUTO needs a mission")
        if not self.v.landed:
            return self._refuse("Arm: not on the ground")
        if not force and self.p["ARMING_CHECK"] >= 1:
            why = self.prearm_problem()
            if why:
                return self._refuse(why)
        self._sync_target_to_vehicle()
        self.v.arm()
        self.flying = False
        self._armed_ground_t = self.t
        self.home = [self.v.pos_ned[0], self.v.pos_ned[1], self.v.ground_z]
        self.say("Arming motors")
        if self.mode == AUTO:
            self._start_mission()
        return True, ""

    def disarm(self, force: bool = False, reason: str = "") -> tuple[bool, str]:
        if not self.armed:
            return True, ""
        if self.flying and not self.v.landed and not force:
            return self._refuse("Disarm: flying (force with 21196)")
        self.v.disarm()
        self.flying = False
        self.landed_state = LANDED_ON_GROUND
        self._touch_t = None
        self._sync_target_to_vehicle()
        self.say(f"Disarming motors{': ' + reason if reason else ''}")
        return True, ""

    def _refuse(self, why: str) -> tuple[bool, str]:
        self.say(why, SEV_WARNING)
        return False, why

    # ------------------------------------------------------------ modes
    def set_mode(self, mode: int) -> tuple[bool, str]:
        if mode not in MODE_NAMES:
            return self._refuse(f"Mode {mode} refused: not supported")
        if mode == AUTO and not self._has_nav_items():
            return self._refuse("Mode AUTO refused: no mission")
        if mode == self.mode:
            return True, ""
        self.mode = mode
        self._sub = ""
        self._phase_t = self.t
        self._touch_t = None
        self.speed_h_override = 0.0
        if mode in (LOITER, BRAKE, LAND) and self.flying:
            # brake from where the vehicle is and how it moves (not from where the reference was)
            self.ref_pos = list(self.v.pos_ned)
            self.ref_vel = list(self.v.vel_ned)
        if mode in (LOITER, BRAKE, GUIDED):
            self._hold_at(self.stopping_point() if self.flying else self.ref_pos, self.ref_yaw)
            if not self.flying:
                self._hold_ground()
        elif mode == LAND:
            self._hold_at(self.stopping_point(), self.ref_yaw)
        elif mode == RTL:
            self._sub = "climb"
        elif mode == AUTO:
            if self.armed:
                self._start_mission()
        self.say(f"Mode {MODE_NAMES[mode]}", SEV_NOTICE)
        return True, ""

    def _hold_ground(self):
        p = self.v.pos_ned
        self.ref_pos = [p[0], p[1], self.v.ground_z]
        self.ref_vel = [0.0, 0.0, 0.0]
        self._hold_at(self.ref_pos, self.ref_yaw)

    def takeoff(self, alt: float) -> tuple[bool, str]:
        if not math.isfinite(alt) or not 0.1 <= alt <= ALT_LIMIT_M:
            return self._refuse("Takeoff: bad altitude")
        if self.mode != GUIDED:
            return self._refuse(f"Takeoff: not in GUIDED ({MODE_NAMES[self.mode]})")
        if not self.armed:
            return self._refuse("Takeoff: not armed")
        if self.flying:
            return self._refuse("Takeoff: already flying")
        self._begin_takeoff(alt)
        self.say(f"Takeoff to {alt:.1f} m")
        return True, ""

    def _begin_takeoff(self, alt: float):
        p = self.v.pos_ned
        self._hold_ground()
        self.flying = True
        self.landed_state = LANDED_TAKEOFF
        self._touch_t = None
        self.tgt.pos = [p[0], p[1], self.v.ground_z - alt]

    # ------------------------------------------------------------ GUIDED setpoints
    def set_guided_target(self, pos=None, vel=None, yaw=None, yaw_rate=None) -> tuple[bool, str]:
        """pos / vel: NED tuples (None: not given); yaw rad, yaw_rate rad/s. Already in LOCAL_NED."""
        if self.mode != GUIDED:
            return False, "setpoint ignored: not in GUIDED"
        if not self.flying:
            return False, "setpoint ignored: not flying (take off first)"
        for vec in (pos, vel):
            if vec is not None:
                if not all(math.isfinite(c) for c in vec):
                    return self._refuse("Setpoint refused: not finite")
        if pos is not None and (max(abs(pos[0]), abs(pos[1])) > POS_LIMIT_M or abs(pos[2]) > ALT_LIMIT_M):
            return self._refuse("Setpoint refused: out of range")
        if vel is not None and max(abs(c) for c in vel) > 100.0:
            return self._refuse("Setpoint refused: velocity out of range")
        for x in (yaw, yaw_rate):
            if x is not None and (not math.isfinite(x) or abs(x) > 100.0):
                return self._refuse("Setpoint refused: bad yaw")
        if pos is not None:
            self.tgt.pos = [pos[0], pos[1], self._clamp_ground(pos[2])]
        elif vel is not None:
            # velocity control: the target starts where the reference is and moves at vel
            self.tgt.pos = list(self.ref_pos)
        self.tgt.vel = list(vel) if vel is not None else [0.0, 0.0, 0.0]
        self._vel_only = pos is None and vel is not None
        self._sp_t = self.t
        if yaw is not None:
            self.tgt.yaw = wrap_pi(yaw)
        self.tgt.yaw_rate = yaw_rate if yaw_rate is not None else 0.0
        return True, ""

    # ------------------------------------------------------------ GCS failsafe
    def gcs_heartbeat(self) -> None:
        self.gcs_seen = True
        self.gcs_last = self.t
        if self.failsafe:
            self.failsafe = False
            self._fs_hold_until = None
            self.say("GCS Failsafe Cleared", SEV_NOTICE)

    def _check_gcs_failsafe(self):
        action = int(self.p["FS_GCS_ENABLE"])
        if self.failsafe:
            if self._fs_hold_until is not None and self.t >= self._fs_hold_until:
                self._fs_hold_until = None
                if self.mode == BRAKE:
                    self.set_mode(LAND)
            return
        if action == 0 or not self.gcs_seen or not self.armed:
            return
        if self.t - self.gcs_last < self.p["FS_GCS_TIMEOUT"]:
            return
        self.failsafe = True
        if not self.flying:
            self.say("GCS Failsafe: disarming", SEV_CRITICAL)
            self.disarm(reason="GCS failsafe")
            return
        if self.mode == LAND:
            self.say("GCS Failsafe: continuing LAND", SEV_CRITICAL)
            return
        if action == 1:
            self.say("GCS Failsafe: RTL", SEV_CRITICAL)
            self.set_mode(RTL)
        elif action == 7:
            self.say(f"GCS Failsafe: BRAKE, LAND in {self.p['FS_GCS_HOLD']:.0f} s", SEV_CRITICAL)
            self.set_mode(BRAKE)
            self._fs_hold_until = self.t + self.p["FS_GCS_HOLD"]
        else:
            self.say("GCS Failsafe: LAND", SEV_CRITICAL)
            self.set_mode(LAND)

    # ------------------------------------------------------------ missions
    @property
    def mission_done(self) -> bool:
        return self._mission_done

    def _has_nav_items(self) -> bool:
        return any(it.command in NAV_COMMANDS for it in self.mission[1:])

    def set_mission(self, items: list[MissionItem]) -> None:
        self.mission = list(items)
        self._mission_done = False
        if self.mode == AUTO:
            if not self._has_nav_items():
                self._end_mission_hold()
            elif self.mission_current >= len(self.mission):
                self._start_item(1)
        else:
            self.mission_current = 0

    def set_mission_current(self, seq: int) -> tuple[bool, str]:
        if not 0 <= seq < max(len(self.mission), 1) or not self.mission:
            return self._refuse("Mission: no such item")
        seq = max(seq, 1)
        if self.mode == AUTO and self.armed:
            self._start_item(seq)
        else:
            self.mission_current = seq
            self.events.append(("current", seq))
        return True, ""

    def _start_mission(self):
        first = self.mission_current if 1 <= self.mission_current < len(self.mission) else 1
        self._mission_done = False
        self._start_item(first)

    def _item_target(self, it: MissionItem):
        """NED position of an item's location, or None for 'here' (lat/lon 0 or no location)."""
        if it.frame == FRAME_LOCAL_NED:
            return [it.x, it.y, it.z]
        if it.frame == FRAME_MISSION:
            return None
        here = it.x == 0.0 and it.y == 0.0
        if here:
            n, e = self.ref_pos[0], self.ref_pos[1]
        else:
            n, e, _ = ARDUPILOT.to_ned(Geodetic(it.x, it.y, 0.0), self.origin)
        if it.frame in (FRAME_GLOBAL_REL, FRAME_GLOBAL_REL_INT):
            d = self.home[2] - it.z
        else:
            d = self.origin.alt - it.z
        return [n, e, d]

    def _start_item(self, seq: int):
        while seq < len(self.mission) and self.mission[seq].command not in NAV_COMMANDS:
            it = self.mission[seq]
            if it.command == DO_CHANGE_SPEED and it.param2 > 0:
                self.speed_h_override = min(it.param2, 20.0)
            self.events.append(("reached", seq))
            seq += 1
        if seq >= len(self.mission):
            self._end_mission_hold()
            return
        self.mission_current = seq
        self.events.append(("current", seq))
        it = self.mission[seq]
        self._item_state = "fly"
        self._sub = ""
        self._touch_t = None
        if it.command == NAV_TAKEOFF:
            if it.frame == FRAME_LOCAL_NED:
                alt = self.home[2] - it.z
            elif it.frame in (FRAME_GLOBAL, FRAME_GLOBAL_INT):
                alt = it.z - (self.origin.alt - self.home[2])
            else:
                alt = it.z
            alt = max(alt, 0.5)
            if not self.flying:
                self._begin_takeoff(alt)
            else:
                p = self.ref_pos
                self._hold_at([p[0], p[1], min(p[2], self.home[2] - alt)])
        elif it.command in (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME):
            pos = self._item_target(it)
            if pos is None:
                pos = list(self.ref_pos)
            if not self.flying:
                self._begin_takeoff(max(self.home[2] - pos[2], 1.0))
            self._hold_at([pos[0], pos[1], self._clamp_ground(pos[2])])
        elif it.command == NAV_LAND:
            pos = self._item_target(it)
            if pos is not None and (it.x != 0.0 or it.y != 0.0):
                self._sub = "approach"
                self._hold_at([pos[0], pos[1], self.ref_pos[2]])
            else:
                self._sub = "land"
                self._hold_at(self.stopping_point())
        elif it.command == NAV_RTL:
            self._sub = "climb"

    def _end_mission_hold(self):
        self._item_state = "done"
        self._sub = ""
        if not self._mission_done:
            self._mission_done = True
            self.say("Mission complete", SEV_INFO)
        if self.flying:
            self._hold_at(self.stopping_point())

    def _reached(self, radius: float) -> bool:
        """The reference has arrived at the target and the vehicle is within radius of it."""
        tp, rp, vp = self.tgt.pos, self.ref_pos, self.v.pos_ned
        if abs(tp[0] - rp[0]) + abs(tp[1] - rp[1]) + abs(tp[2] - rp[2]) > 1e-3:
            return False
        dx, dy, dz = vp[0] - tp[0], vp[1] - tp[1], vp[2] - tp[2]
        return dx * dx + dy * dy + dz * dz <= radius * radius

    def _auto_post(self):
        if self._item_state != "fly" and self._item_state != "hold":
            return
        it = self.mission[self.mission_current]
        seq = self.mission_current
        radius = self.p["WPNAV_RADIUS"] / 100.0
        if it.command == NAV_TAKEOFF:
            if self._reached(max(radius, 0.3)):
                self.landed_state = LANDED_IN_AIR
                self._complete(seq)
        elif it.command in (NAV_WAYPOINT, NAV_LOITER_TIME):
            r = radius if it.command == NAV_LOITER_TIME or it.param2 <= 0 else it.param2
            if self._item_state == "fly" and self._reached(r):
                self._item_state = "hold"
                self.events.append(("reached", seq))
                hold = max(it.param1, 0.0)
                self._hold_until = self.t + hold
            if self._item_state == "hold" and self.t >= self._hold_until:
                self._start_item(seq + 1)
        elif it.command == NAV_LOITER_UNLIM:
            if self._item_state == "fly" and self._reached(radius):
                self._item_state = "hold"
                self.events.append(("reached", seq))
        elif it.command == NAV_LAND:
            if self._sub == "approach" and self._reached(radius):
                self._sub = "land"
            # touchdown handled in post(); disarm there ends the item
        elif it.command == NAV_RTL:
            pass

    def _complete(self, seq: int):
        self.events.append(("reached", seq))
        self._start_item(seq + 1)

    # ------------------------------------------------------------ the per-wake work
    def _landing_target(self, dt: float):
        """LAND descent: the target sinks at the altitude-dependent landing speed."""
        alt = self.v.pos_ned[2]
        low = self.v.ground_z - self.p["LAND_ALT_LOW"] / 100.0
        if alt < low:
            sp = self.p["LAND_SPEED_HIGH"] or self.p["WPNAV_SPEED_DN"]
        else:
            sp = self.p["LAND_SPEED"]
        sp /= 100.0
        self.tgt.vel = [0.0, 0.0, sp]
        # the target point rides just ahead of the reference and never far below the ground
        self.tgt.pos[2] = min(max(self.tgt.pos[2], self.ref_pos[2]), self.v.ground_z + 0.3)
        self.landed_state = LANDED_LANDING

    def _rtl_update(self):
        home = self.home
        rtl_alt = self.p["RTL_ALT"] / 100.0
        if self._sub == "climb":
            if not self.flying:
                self._sub = "land"
                return
            stop = self.stopping_point()
            z = min(stop[2], home[2] - rtl_alt) if rtl_alt > 0 else stop[2]
            self._hold_at([stop[0], stop[1], z])
            self._sub = "climbing"
        elif self._sub == "climbing" and self._reached(1.0):
            self._hold_at([home[0], home[1], self.tgt.pos[2]])
            self._sub = "return"
        elif self._sub == "return" and self._reached(min(1.0, self.p["WPNAV_RADIUS"] / 100.0)):
            self._sub = "loiter"
            self._phase_t = self.t
        elif self._sub == "loiter" and self.t - self._phase_t >= self.p["RTL_LOIT_TIME"] / 1000.0:
            self._sub = "land"
            self._hold_at(self.stopping_point())

    def update(self, dt: float) -> None:
        """Move the reference toward the target for the next dt seconds and set it on the vehicle."""
        v = self.v
        if not v.armed:
            self._sync_target_to_vehicle()
            v.set_reference(tuple(self.ref_pos), (0.0, 0.0, 0.0), self.ref_yaw)
            return
        mode = self.mode
        landing = mode == LAND or (mode == RTL and self._sub == "land") or \
            (mode == AUTO and self._item_state == "fly" and self._sub == "land")
        if (mode == RTL or (mode == AUTO and self._item_state == "fly" and
                            self.mission[self.mission_current].command == NAV_RTL)) and self._sub != "land":
            self._rtl_update()
        if landing and self.flying:
            self._landing_target(dt)
        elif not self.flying:
            self._hold_ground()
        tgt = self.tgt
        if mode == GUIDED and (tgt.vel[0] or tgt.vel[1] or tgt.vel[2] or tgt.yaw_rate) and \
                self.t - self._sp_t > self.p["GUID_TIMEOUT"]:
            tgt.vel = [0.0, 0.0, 0.0]     # the setpoint stream stopped: brake and hold
            tgt.yaw_rate = 0.0
            tgt.pos = self.stopping_point()
            tgt.pos[2] = self._clamp_ground(tgt.pos[2])
        vel_only = self._vel_only and mode == GUIDED
        if vel_only:
            # velocity control shapes the velocity alone: the target rides with the reference, so
            # the lag its own acceleration builds is not chased back at a higher speed
            tgt.pos = list(self.ref_pos)
        vel_before = tuple(self.ref_vel)
        self._shape(dt, landing)
        # the target itself moves along its feed-forward velocity (target and reference both at t + dt next)
        ext = self.external_vel
        if (ext[0] or ext[1]) and self.flying and not landing:
            tgt.pos[0] += ext[0] * dt      # an outside push displaces the target: it stays where pushed
            tgt.pos[1] += ext[1] * dt
        tv = tgt.vel
        if tv[0] or tv[1] or tv[2]:
            tgt.pos[0] += tv[0] * dt
            tgt.pos[1] += tv[1] * dt
            tgt.pos[2] = self._clamp_ground(tgt.pos[2] + tv[2] * dt) if not landing else tgt.pos[2] + tv[2] * dt
        if tgt.yaw_rate:
            tgt.yaw = wrap_pi(tgt.yaw + tgt.yaw_rate * dt)
        # Over the coming interval the reference's velocity ramps from vel_before to ref_vel at a
        # constant acceleration: the vehicle gets exactly that motion as feed-forward, so its own
        # reference and this one stay together.
        ff = 1.0 if vel_only else self.p["PSC_VEL_FF"]  # a velocity command is flown as asked
        rp, rv = self.ref_pos, self.ref_vel
        acc = [(rv[i] - vel_before[i]) / dt for i in range(3)]
        v.set_reference((rp[0], rp[1], rp[2]), (vel_before[0] * ff, vel_before[1] * ff, vel_before[2] * ff),
                        self.ref_yaw, (acc[0] * ff, acc[1] * ff, acc[2] * ff))
        for i in range(3):
            rp[i] += 0.5 * (vel_before[i] + rv[i]) * dt

    def _shape(self, dt: float, landing: bool) -> None:
        """Speed- and acceleration-limited pursuit of the (moving) target by the reference."""
        p = self.p
        vh = self._speed_h()
        a = p["WPNAV_ACCEL"] / 100.0
        az = p["WPNAV_ACCEL_Z"] / 100.0
        up = p["WPNAV_SPEED_UP"] / 100.0
        dn = p["WPNAV_SPEED_DN"] / 100.0
        tp, tv, rp, rv = self.tgt.pos, self.tgt.vel, self.ref_pos, self.ref_vel
        # horizontal
        ex, ey = tp[0] - rp[0], tp[1] - rp[1]
        d = math.hypot(ex, ey)
        wx, wy = tv[0], tv[1]
        ext = self.external_vel
        if ext[0] or ext[1] or ext[2]:
            if self.flying and not landing:
                wx += ext[0]
                wy += ext[1]
        if d > 1e-6:
            s = min(vh, math.sqrt(2.0 * a * d), d / dt)
            wx += ex / d * s
            wy += ey / d * s
        w = math.hypot(wx, wy)
        if w > vh:
            wx, wy = wx * vh / w, wy * vh / w
        dvx, dvy = wx - rv[0], wy - rv[1]
        dv = math.hypot(dvx, dvy)
        if dv > a * dt:
            dvx, dvy = dvx * a * dt / dv, dvy * a * dt / dv
        rv[0] += dvx
        rv[1] += dvy
        # vertical (NED: negative is up)
        ez = tp[2] - rp[2]
        wz = tv[2]
        if abs(ez) > 1e-6:
            lim = dn if ez > 0 else up
            s = min(lim, math.sqrt(2.0 * az * abs(ez)), abs(ez) / dt)
            wz += math.copysign(s, ez)
        # landing: the target already sinks at the landing speed, the reference must not outrun it
        wz = max(-up, min(dn if not landing else tv[2], wz))
        dvz = wz - rv[2]
        if abs(dvz) > az * dt:
            dvz = math.copysign(az * dt, dvz)
        rv[2] += dvz
        # snap when there (kills the last millimetre of chatter)
        if d < 1e-3 and abs(ez) < 1e-3 and not (tv[0] or tv[1] or tv[2]) and \
                abs(rv[0]) + abs(rv[1]) + abs(rv[2]) < a * dt:
            rp[0], rp[1], rp[2] = tp[0], tp[1], tp[2]
            rv[0] = rv[1] = rv[2] = 0.0
        # yaw
        slew = math.radians(p["ATC_SLEW_YAW"] / 100.0) * dt
        dyaw = wrap_pi(self.tgt.yaw - self.ref_yaw)
        self.ref_yaw = wrap_pi(self.ref_yaw + max(-slew, min(slew, dyaw)))

    def post(self) -> None:
        """Decisions from the state after the physics step."""
        v = self.v
        t = self.t
        if not v.armed:
            self.flying = False
            self.landed_state = LANDED_ON_GROUND
            self._check_gcs_failsafe()
            return
        landed = v.landed
        landing = self.mode == LAND or (self.mode == RTL and self._sub == "land") or \
            (self.mode == AUTO and self._item_state == "fly" and self._sub == "land")
        if self.flying:
            if self.landed_state == LANDED_TAKEOFF and not landing:
                if abs(self.tgt.pos[2] - v.pos_ned[2]) < 0.3 and self.ref_pos[2] == self.tgt.pos[2]:
                    self.landed_state = LANDED_IN_AIR
            elif self.landed_state == LANDED_LANDING and not landing:
                self.landed_state = LANDED_IN_AIR
            if landed and (landing or self.tgt.pos[2] >= v.ground_z - 0.05):
                # on the ground for 1 s while landing, or flown down onto it by a GUIDED/AUTO target
                if self._touch_t is None:
                    self._touch_t = t
                elif t - self._touch_t >= 1.0:
                    if landing:
                        self._touchdown()
                        return
                    self.flying = False           # DISARM_DELAY from now, as ArduCopter's land detector
                    self.landed_state = LANDED_ON_GROUND
                    self._touch_t = None
                    self._armed_ground_t = t
                    self.say("Landed", SEV_INFO)
                    return
            elif not landed:
                self._touch_t = None
            self._armed_ground_t = None
        else:
            if self._armed_ground_t is None:
                self._armed_ground_t = t
            delay = self.p["DISARM_DELAY"]
            if delay > 0 and t - self._armed_ground_t >= delay:
                self.disarm(reason="auto disarm")
                return
        if self.mode == AUTO:
            self._auto_post()
        self._check_gcs_failsafe()

    def _touchdown(self):
        seq = self.mission_current
        in_auto_land = self.mode == AUTO and self._item_state == "fly"
        self.say("Landed", SEV_INFO)
        self.disarm(reason="landed")
        if in_auto_land:
            self.events.append(("reached", seq))
            self._item_state = "done"
            self._mission_done = True
            self.say("Mission complete", SEV_INFO)


# ---------------------------------------------------------------- battery and the state snapshot
class Battery:
    """A 3S LiPo drained by the motors' electric power: open-circuit 12.6 V full, 10.5 V empty.

    The motors see a fixed supply (the vehicle clips voltage at QuadParams.battery_volts), so the
    battery is telemetry only: voltage, current, consumed mAh, remaining %. The thesis's motor
    constants draw several hundred watts in hover, so a small pack empties in minutes of sim time.
    """
    V_FULL, V_EMPTY, R_INTERNAL = 12.6, 10.5, 0.02

    def __init__(self, capacity_mah: float):
        self.capacity_mah = capacity_mah
        self.consumed_mah = 0.0
        self.energy_j = 0.0
        self.amps = 0.0
        self.volts = self.V_FULL

    @property
    def remaining(self) -> float:
        return max(0.0, 100.0 * (1.0 - self.consumed_mah / max(self.capacity_mah, 1.0)))

    def update(self, power_w: float, dt: float) -> None:
        soc = self.remaining / 100.0
        v_oc = self.V_EMPTY + (self.V_FULL - self.V_EMPTY) * soc
        amps = power_w / max(v_oc, 1.0)
        self.amps = amps
        self.volts = v_oc - self.R_INTERNAL * amps
        self.consumed_mah += amps * dt / 3.6
        self.energy_j += power_w * dt


class VehicleState:
    """The small snapshot every outward-facing piece reads (MAVLink telemetry now, zenoh later).

    Plain floats and tuples, rebuilt once per wake-up. NED positions in the swarm frame.
    """
    __slots__ = ("sysid", "t", "time_boot_ms", "pos_ned", "vel_ned", "euler", "rates_body", "armed", "mode",
                 "flying", "landed_state", "failsafe", "healthy", "gps_ok", "lat", "lon", "alt_amsl", "alt_rel",
                 "batt_volts", "batt_amps", "batt_consumed_mah", "batt_energy_hj", "batt_remaining",
                 "throttle_pct")

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__slots__}
