"""The autopilot: ArduCopter's vehicle-level logic over one flight mode at a time.

Pure logic on sim time: no sockets, no wall clock. The agent calls, once per wake-up,

    ap.update(dt)        # the mode moves its target, the core shapes the reference, the vehicle gets it
    vehicle.advance(dt)  # physics
    ap.post()            # battery, takeoff / touchdown, auto-disarm, the mode's arrivals, failsafes

and, between wake-ups, the requests (arm, disarm, set_mode, takeoff, set_guided_target,
set_heading, change_speed, set_mission, set_mission_current, gcs_heartbeat, set_neighbours). Each request
returns an `Outcome` (results.py); a refusal's reason is the caller's to tell. What the autopilot
says on its own ("Arming motors", "Mode RTL", failsafes) waits in `pop_messages()`, mission
progress in `pop_mission_events()`.

Rooms: modes/ (one class per flight mode), control.py (the position-control core they all fly
through), mission_items.py, params.py, battery.py, failsafe.py. The vehicle is read through a narrow
interface (pos_ned, vel_ned, acc_ned, euler, landed, ground_z, t, power_w, arm/disarm/armed, set_reference).
"""
from __future__ import annotations

import math

from quadswarm.geodesy import DEFAULT_ORIGIN, Geodetic

from ..state import LandedState
from .battery import Battery
from .control import ALT_LIMIT_M, ARRIVED_M, MAX_SPEED_H, PositionControl
from .failsafe import GcsFailsafe
from .fence import Fence
from .mission_items import Mission, item_position_ned
from .modes import MODE_CLASSES, Auto, Guided
from .params import Params
from .results import ACCEPTED, Outcome, Severity

FORCE_DISARM_MAGIC = 21196   # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air
FORCE_ARM_MAGIC = 2989       # ... param2: arm, skipping the pre-arm checks (ArduPilot's value)
TOUCHDOWN_S = 1.0            # on the ground this long counts as landed


class Autopilot:
    def __init__(self, vehicle, params: Params | None = None, origin: Geodetic = DEFAULT_ORIGIN):
        self.vehicle = vehicle
        self.params = params or Params()
        self.origin = origin                        # the swarm's LOCAL_NED origin
        pos = vehicle.pos_ned
        self.home_ned = [pos[0], pos[1], vehicle.ground_z]   # launch point, NED (RTL returns above it)
        self.core = PositionControl(self.params, pos, vehicle.euler[2])
        self.mission = Mission()
        self.battery = Battery(self.params["BATT_CAPACITY"])
        self.gcs_failsafe = GcsFailsafe(self)
        self.fence = Fence(self)
        self.failsafes = [self.gcs_failsafe, self.fence]
        self.mode = MODE_CLASSES.get(int(self.params["INITIAL_MODE"]), Guided)(self)
        self.flying = False               # took off and not yet touched down
        self.landed_state = LandedState.ON_GROUND
        self.speed_h_override = 0.0       # m/s from DO_CHANGE_SPEED (0: the mode's limit)
        self._messages: list[tuple[int, str]] = []   # (severity, text) -> STATUSTEXT
        self._touch_t = None              # sim time the vehicle first sat on the ground while coming down
        self._armed_ground_t = None       # since when it has stood armed on the ground (DISARM_DELAY)
        self._dt = 0.0                    # the last update's dt (post() integrates the battery over it)
        self.sync_to_vehicle()

    # ------------------------------------------------------------ read-outs
    @property
    def t(self) -> float:
        return self.vehicle.t

    @property
    def armed(self) -> bool:
        return bool(self.vehicle.armed)

    @property
    def failsafe(self) -> bool:
        for fs in self.failsafes:
            if fs.active:
                return True
        return False


    def gps_ok(self) -> bool:
        return self.params["SIM_GPS_DISABLE"] < 1

    def prearm_problem(self) -> str:
        if not self.gps_ok():
            return "PreArm: GPS: no 3D fix"
        if self.battery.volts < self.params["BATT_ARM_VOLT"]:
            return "PreArm: Battery below minimum arming voltage"
        return ""

    def healthy(self) -> bool:
        return self.params["ARMING_CHECK"] < 1 or not self.prearm_problem()

    def speed_h(self) -> float:
        """Horizontal speed limit now, m/s."""
        return self.speed_h_override if self.speed_h_override > 0 else self.mode.speed_h()

    # ------------------------------------------------------------ what it says
    def say(self, text: str, severity: int = Severity.INFO) -> None:
        self._messages.append((int(severity), text[:50]))

    def pop_messages(self) -> list[tuple[int, str]]:
        msgs, self._messages = self._messages, []
        return msgs

    def pop_mission_events(self) -> list:
        ev, self.mission.events = self.mission.events, []
        return ev

    # ------------------------------------------------------------ helpers the modes use
    def sync_to_vehicle(self) -> None:
        """Reference and target where the vehicle is, at rest."""
        core, v = self.core, self.vehicle
        pos = v.pos_ned
        core.reset(pos, (0.0, 0.0, 0.0))
        core.ref_yaw = v.euler[2]
        core.hold_at(list(pos), core.ref_yaw)

    def hold_ground(self) -> None:
        """Reference and target on the ground below the vehicle."""
        core, v = self.core, self.vehicle
        p = v.pos_ned
        core.reset((p[0], p[1], v.ground_z), (0.0, 0.0, 0.0))
        core.hold_at(core.ref_pos_ned, core.ref_yaw)

    def begin_takeoff(self, alt: float) -> None:
        """Climb to alt m above the ground below."""
        v = self.vehicle
        p = v.pos_ned
        self.hold_ground()
        self.flying = True
        self.landed_state = LandedState.TAKEOFF
        self._touch_t = None
        self.core.target.pos_ned = [p[0], p[1], v.ground_z - alt]

    def forget_touchdown(self) -> None:
        """A new leg starts: ground contact so far does not count towards a landing."""
        self._touch_t = None

    # ------------------------------------------------------------ requests: arming
    def arm(self, force: bool = False) -> Outcome:
        if self.armed:
            return ACCEPTED
        mode = self.mode
        if not mode.armable:
            return Outcome.denied(f"Arm: Mode {mode.name} not armable")
        why = mode.refuse_arming()
        if why:
            return Outcome.denied(why)
        if not self.vehicle.landed:
            return Outcome.denied("Arm: not on the ground")
        if not force and self.params["ARMING_CHECK"] >= 1:
            why = self.prearm_problem()
            if why:
                return Outcome.denied(why)
        v = self.vehicle
        self.sync_to_vehicle()
        v.arm()
        self.flying = False
        self._armed_ground_t = self.t
        self.home_ned = [v.pos_ned[0], v.pos_ned[1], v.ground_z]
        self.say("Arming motors")
        mode.on_arm()
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> Outcome:
        if not self.armed:
            return ACCEPTED
        if self.flying and not self.vehicle.landed and not force:
            return Outcome.denied("Disarm: flying (force with 21196)")
        self.vehicle.disarm()
        self.flying = False
        self.landed_state = LandedState.ON_GROUND
        self._touch_t = None
        self.sync_to_vehicle()
        self.say(f"Disarming motors{': ' + reason if reason else ''}")
        return ACCEPTED

    # ------------------------------------------------------------ requests: modes and GUIDED
    def set_mode(self, number: int) -> Outcome:
        cls = MODE_CLASSES.get(number)
        if cls is None:
            return Outcome.denied(f"Mode {number} refused: not supported")
        new = cls(self)
        why = new.refuse_entry()
        if why:
            return Outcome.denied(why)
        if number == self.mode.number:
            return ACCEPTED
        self._touch_t = None
        self.speed_h_override = 0.0
        self.core.target.vel_only = False       # velocity control is GUIDED's alone
        self.mode = new
        new.enter()
        self.say(f"Mode {new.name}", Severity.NOTICE)
        return ACCEPTED

    def takeoff(self, alt: float) -> Outcome:
        """Climb to alt m above the ground (GUIDED, armed, on the ground)."""
        if not math.isfinite(alt) or not 0.1 <= alt <= ALT_LIMIT_M:
            return Outcome.denied("Takeoff: bad altitude")
        if not isinstance(self.mode, Guided):
            return Outcome.denied(f"Takeoff: not in GUIDED ({self.mode.name})")
        p = self.vehicle.pos_ned
        why = self.fence.refuse_target((p[0], p[1], self.vehicle.ground_z - alt), "Takeoff")
        return Outcome.denied(why) if why else self.mode.takeoff(alt)

    def set_guided_target(self, pos_ned=None, vel_ned=None, yaw=None, yaw_rate=None, acc_ned=None) -> Outcome:
        """GUIDED target, local NED (see Guided.set_target)."""
        if not isinstance(self.mode, Guided):
            return Outcome.rejected("setpoint ignored: not in GUIDED")
        return self.mode.set_target(pos_ned, vel_ned, yaw, yaw_rate, acc_ned)

    def set_heading(self, yaw: float, relative: bool = False, clockwise: bool = True) -> Outcome:
        """GUIDED heading, rad (CONDITION_YAW)."""
        if not isinstance(self.mode, Guided):
            return Outcome.denied("CONDITION_YAW refused: GUIDED and flying only")
        return self.mode.set_heading(yaw, relative, clockwise)

    def change_speed(self, speed: float | None) -> Outcome:
        """Horizontal speed limit until the next mode change, m/s (None: back to the parameter's)."""
        self.speed_h_override = 0.0 if speed is None else min(speed, MAX_SPEED_H)
        return ACCEPTED

    # ------------------------------------------------------------ requests: missions
    def set_mission(self, items) -> Outcome:
        """Replace the mission (item 0 is home); refused if a waypoint lies beyond the fence."""
        here = self.core.ref_pos_ned
        why = self.fence.refuse_mission(
            [(it.seq, item_position_ned(it, here, self.home_ned[2], self.origin)) for it in items[1:]])
        if why:
            return Outcome.denied(why)
        self.mission.replace(items)
        if isinstance(self.mode, Auto):
            self.mode.mission_replaced()
        else:
            self.mission.current = 0
        return ACCEPTED

    def mission_items(self) -> tuple:
        return tuple(self.mission.items)

    def set_mission_current(self, seq: int) -> Outcome:
        m = self.mission
        if not 0 <= seq < max(len(m.items), 1) or not m.items:
            return Outcome.denied("Mission: no such item")
        seq = max(seq, 1)
        if isinstance(self.mode, Auto) and self.armed:
            self.mode.start_item(seq)
        else:
            m.set_current(seq)
        return ACCEPTED

    # ------------------------------------------------------------ requests: the ground station
    def gcs_heartbeat(self) -> None:
        self.gcs_failsafe.heartbeat()

    # ------------------------------------------------------------ requests: the neighbour plane
    def set_neighbours(self, sysid: int, neighbours) -> None:
        """The neighbours within the sensing range, nearest first (an `avoidance.Neighbours`, or a list of
        (sysid, pos_ned, vel_ned, range m)): the position-control core keeps clear of them (AVD_* parameters)."""
        self.core.set_avoidance(sysid, neighbours)

    # ------------------------------------------------------------ the per-wake work
    def update(self, dt: float) -> None:
        """Move the target and the reference for the next dt seconds and set the vehicle's reference."""
        self._dt = dt
        v, core = self.vehicle, self.core
        if not v.armed:
            self.sync_to_vehicle()
            v.set_reference(tuple(core.ref_pos_ned), (0.0, 0.0, 0.0), core.ref_yaw)
            return
        landing = self.mode.landing      # as the wake-up began: a phase change lands from the next one
        self.mode.update(dt)
        if landing and self.flying:
            self.mode.descend()
            self.landed_state = LandedState.LANDING
        elif not self.flying:
            self.hold_ground()
        v.set_reference(*core.step(dt, self.speed_h(), v.ground_z, self.flying, landing))

    def post(self) -> None:
        """Decisions from the state after the physics step."""
        v = self.vehicle
        t = self.t
        self.battery.capacity_mah = self.params["BATT_CAPACITY"]
        self.battery.update(v.power_w if v.armed else 0.0, self._dt)
        if not v.armed:
            self.flying = False
            self.landed_state = LandedState.ON_GROUND
            self._check_failsafes()
            return
        landing = self.mode.landing
        if self.flying:
            if self._landed(landing):
                return
            self._armed_ground_t = None
        else:
            if self._armed_ground_t is None:
                self._armed_ground_t = t
            delay = self.params["DISARM_DELAY"]
            if delay > 0 and t - self._armed_ground_t >= delay:
                self.disarm(reason="auto disarm")
                return
        self.mode.post()
        self._check_failsafes()

    def _landed(self, landing: bool) -> bool:
        """Takeoff done, touchdown: the land detector. True once it has ended this flight."""
        v, tgt_z = self.vehicle, self.core.target.pos_ned[2]
        if self.landed_state == LandedState.TAKEOFF and not landing:
            if abs(tgt_z - v.pos_ned[2]) < 0.3 and abs(self.core.ref_pos_ned[2] - tgt_z) < ARRIVED_M:
                self.landed_state = LandedState.IN_AIR
        elif self.landed_state == LandedState.LANDING and not landing:
            self.landed_state = LandedState.IN_AIR
        if v.landed and (landing or tgt_z >= v.ground_z - 0.05):
            # on the ground for a second while landing, or flown down onto it by a GUIDED/AUTO target
            if self._touch_t is None:
                self._touch_t = self.t
            elif self.t - self._touch_t >= TOUCHDOWN_S:
                if landing:
                    self.say("Landed", Severity.INFO)
                    self.disarm(reason="landed")
                    self.mode.on_touchdown()
                    return True
                self.flying = False           # DISARM_DELAY from now, as ArduCopter's land detector
                self.landed_state = LandedState.ON_GROUND
                self._touch_t = None
                self._armed_ground_t = self.t
                self.say("Landed", Severity.INFO)
                return True
        elif not v.landed:
            self._touch_t = None
        return False

    def _check_failsafes(self) -> None:
        for fs in self.failsafes:
            fs.check()
