"""Flying the vehicle by command (MAVSDK's "action"): arm, take off, modes, land, RTL, speed, goto, yaw.

Commands (ArduCopter numbers): ARM_DISARM 400 (param2 21196 forces a disarm in the air, 2989 an
arm past the pre-arm checks), NAV_TAKEOFF 22 (param7 altitude m), NAV_LAND 21, NAV_RETURN_TO_LAUNCH
20, DO_SET_MODE 176, DO_CHANGE_SPEED 178, DO_REPOSITION 192 (COMMAND_INT only, as ArduCopter),
CONDITION_YAW 115; and the SET_MODE message, answered with a COMMAND_ACK for DO_SET_MODE.
"""
from __future__ import annotations

import math

from quadswarm.dialect import mavlink as M

from ..autopilot import FORCE_ARM_MAGIC, FORCE_DISARM_MAGIC, GUIDED, LAND, RTL, Outcome
from ..autopilot.control import ALT_LIMIT_M
from .command import Command, send_ack
from .global_frames import global_to_local
from .link_service import LinkService
from .registry import To

NO_CUSTOM_MODE = "Mode change refused: custom mode flag not set"


class ActionService(LinkService):
    def register(self, reg) -> None:
        for command, handler in ((M.MAV_CMD_COMPONENT_ARM_DISARM, self.arm_disarm),
                                 (M.MAV_CMD_NAV_TAKEOFF, self.takeoff),
                                 (M.MAV_CMD_NAV_LAND, self.land),
                                 (M.MAV_CMD_NAV_RETURN_TO_LAUNCH, self.rtl),
                                 (M.MAV_CMD_DO_SET_MODE, self.do_set_mode),
                                 (M.MAV_CMD_DO_CHANGE_SPEED, self.change_speed),
                                 (M.MAV_CMD_DO_REPOSITION, self.reposition),
                                 (M.MAV_CMD_CONDITION_YAW, self.condition_yaw)):
            reg.on_command(command, handler)
        reg.on_message("SET_MODE", self.on_set_mode, to=To.ME)   # ArduCopter ignores a broadcast SET_MODE

    def on_set_mode(self, msg) -> None:
        if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            outcome = self.host.autopilot.set_mode(msg.custom_mode)
        else:
            outcome = Outcome.denied(NO_CUSTOM_MODE)
        send_ack(self.host, M.MAV_CMD_DO_SET_MODE, outcome, msg.get_srcSystem(), msg.get_srcComponent())

    def arm_disarm(self, c: Command) -> Outcome:
        arm = c.integer(0, 0, 1, "arm flag")
        magic = c.number(1, what="force code")
        if arm:
            return self.host.autopilot.arm(force=magic == FORCE_ARM_MAGIC)
        return self.host.autopilot.disarm(force=magic == FORCE_DISARM_MAGIC)

    def takeoff(self, c: Command) -> Outcome:
        return self.host.autopilot.takeoff(c.number(6, 0.0, ALT_LIMIT_M, "altitude"))

    def land(self, c: Command) -> Outcome:
        return self.host.autopilot.set_mode(LAND)

    def rtl(self, c: Command) -> Outcome:
        return self.host.autopilot.set_mode(RTL)

    def do_set_mode(self, c: Command) -> Outcome:
        base = c.integer(0, 0, 255, "base mode")
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome.denied(NO_CUSTOM_MODE)
        return self.host.autopilot.set_mode(c.integer(1, 0, 2**32 - 1, "custom mode"))

    def change_speed(self, c: Command) -> Outcome:
        kind = c.integer(0, 0, 3, "speed type")
        speed = c.number(1, -2, 50, "speed")
        if kind > 1:
            return Outcome.denied("DO_CHANGE_SPEED: ground or air speed only")
        if speed > 0:
            return self.host.autopilot.change_speed(speed)
        if speed == -2:                       # -2: back to the default; -1 and 0: no change
            return self.host.autopilot.change_speed(None)
        return Outcome.accepted()

    def reposition(self, c: Command) -> Outcome:
        if not c.is_int:
            return Outcome.unsupported()
        lat = c.number(4, -90, 90, "latitude")
        lon = c.number(5, -180, 180, "longitude")
        alt = c.number(6, -ALT_LIMIT_M, ALT_LIMIT_M, "altitude")
        flags = c.p[1]
        autopilot, st = self.host.autopilot, self.host.state
        if st.mode != GUIDED:
            if not (math.isfinite(flags) and int(flags) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE):
                return Outcome.denied("Reposition refused: not in GUIDED")
            autopilot.set_mode(GUIDED)
        n, e, d = global_to_local(st, lat, lon, alt, c.frame)
        if d is None:
            return Outcome.denied(f"Reposition refused: frame {c.frame} unsupported")
        if not st.flying:
            return Outcome.denied("Reposition refused: not flying")
        return autopilot.set_guided_target(pos_ned=(n, e, d))

    def condition_yaw(self, c: Command) -> Outcome:
        """param1 angle (deg), param3 direction (-1 ccw, 1 cw, 0 shortest), param4 1 = relative."""
        angle = c.number(0, -360, 360, "yaw angle")
        direction = c.number(2, -1, 1, "direction")
        relative = c.number(3, 0, 1, "relative flag") >= 0.5
        return self.host.autopilot.set_heading(math.radians(angle), relative=relative, clockwise=direction >= 0)
