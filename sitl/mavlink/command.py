"""COMMAND_LONG / COMMAND_INT: one COMMAND_ACK for every command addressed to us.

Every float a command uses is checked (finite, in range) before it is turned into an int
or acted on; a bad value gets MAV_RESULT_DENIED and a STATUSTEXT, never an exception.
Supported (ArduCopter numbers): ARM_DISARM 400, NAV_TAKEOFF 22, NAV_LAND 21,
NAV_RETURN_TO_LAUNCH 20, DO_SET_MODE 176, SET_MESSAGE_INTERVAL 511, REQUEST_MESSAGE 512,
REQUEST_AUTOPILOT_CAPABILITIES 520, and as extras GET_HOME_POSITION 410, MISSION_START 300,
DO_CHANGE_SPEED 178, DO_REPOSITION 192, DO_SET_MISSION_CURRENT 224, CONDITION_YAW 115.
Anything else: MAV_RESULT_UNSUPPORTED.
"""
from __future__ import annotations

import math

from .. import autopilot as ap_mod
from quadswarm.dialect import mavlink as M

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = (
    M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_DENIED,
    M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_FAILED)


class BadParam(Exception):
    pass


def _num(x, lo=-math.inf, hi=math.inf, what="param"):
    """A finite float within [lo, hi], else BadParam."""
    if not isinstance(x, (int, float)) or not math.isfinite(x) or not lo <= x <= hi:
        raise BadParam(f"{what} out of range")
    return float(x)


def _int(x, lo, hi, what="param"):
    v = _num(x, lo, hi, what)
    if v != math.floor(v):
        raise BadParam(f"{what} not an integer")
    return int(v)


class Cmd:
    """A command with COMMAND_LONG's shape; COMMAND_INT's x/y become degrees (global frames)."""
    __slots__ = ("command", "p", "frame", "is_int", "src", "srccomp")

    def __init__(self, msg):
        self.command = msg.command
        self.src, self.srccomp = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.get_type() == "COMMAND_INT":
            self.is_int = True
            self.frame = msg.frame
            self.p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        else:
            self.is_int = False
            self.frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
            self.p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


class CommandService:
    def __init__(self, agent):
        self.a = agent
        self.handlers = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: self.land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.rtl,
            M.MAV_CMD_DO_SET_MODE: self.do_set_mode,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_capabilities,
            M.MAV_CMD_GET_HOME_POSITION: self.get_home,
            M.MAV_CMD_MISSION_START: self.mission_start,
            M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            M.MAV_CMD_DO_REPOSITION: self.reposition,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_mission_current,
            M.MAV_CMD_CONDITION_YAW: self.condition_yaw,
        }
        self.acks_sent = 0
        self._later = None

    def handle(self, msg) -> None:
        if msg.target_system not in (0, self.a.sysid) or msg.target_component not in (0, 1):
            return
        c = Cmd(msg)
        h = self.handlers.get(c.command)
        if h is None:
            result = UNSUPPORTED
        else:
            try:
                result = h(c)
            except BadParam as e:
                self.a.statustext(M.MAV_SEVERITY_WARNING, f"Command {c.command} refused: {e}")
                result = DENIED
        self.a.mav.command_ack_send(c.command, result, 0, 0, c.src, c.srccomp)
        self.acks_sent += 1
        later, self._later = self._later, None
        if later is not None:          # replies a command asked for go after its ACK (as ArduPilot)
            later()
        self.a.after_command()

    @staticmethod
    def _ok(res) -> int:
        return ACCEPTED if res[0] else DENIED

    # -- handlers: each returns a MAV_RESULT
    def arm_disarm(self, c: Cmd) -> int:
        arm = _int(c.p[0], 0, 1, "arm flag")
        magic = _num(c.p[1], what="force code")
        if arm:
            return self._ok(self.a.ap.arm(force=magic == ap_mod.FORCE_ARM_MAGIC))
        return self._ok(self.a.ap.disarm(force=magic == ap_mod.FORCE_DISARM_MAGIC))

    def takeoff(self, c: Cmd) -> int:
        alt = _num(c.p[6], 0.0, ap_mod.ALT_LIMIT_M, "altitude")
        res = self.a.ap.takeoff(alt)
        return ACCEPTED if res[0] else (FAILED if "flying" in res[1] else DENIED)

    def land(self, c: Cmd) -> int:
        return self._ok(self.a.ap.set_mode(ap_mod.LAND))

    def rtl(self, c: Cmd) -> int:
        return self._ok(self.a.ap.set_mode(ap_mod.RTL))

    def do_set_mode(self, c: Cmd) -> int:
        base = _int(c.p[0], 0, 255, "base mode")
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.a.statustext(M.MAV_SEVERITY_WARNING, "Mode change refused: custom mode flag not set")
            return DENIED
        mode = _int(c.p[1], 0, 2**32 - 1, "custom mode")
        return self._ok(self.a.ap.set_mode(mode))

    def set_message_interval(self, c: Cmd) -> int:
        msgid = _int(c.p[0], 0, 2**24 - 1, "message id")
        us = _num(c.p[1], -1, 1e10, "interval")
        if not self.a.telemetry.set_interval(msgid, -1.0 if us < 0 else us / 1e6):
            self.a.statustext(M.MAV_SEVERITY_WARNING, f"SET_MESSAGE_INTERVAL: {msgid} not streamable")
            return DENIED
        return ACCEPTED

    def request_message(self, c: Cmd) -> int:
        msgid = _int(c.p[0], 0, 2**24 - 1, "message id")
        b = self.a.telemetry.builders.get(msgid)
        if b is None:
            self.a.statustext(M.MAV_SEVERITY_WARNING, f"REQUEST_MESSAGE: {msgid} not available")
            return DENIED
        self._later = b
        return ACCEPTED

    def request_capabilities(self, c: Cmd) -> int:
        if _num(c.p[0], what="param1") >= 1:
            self._later = self.a.send_autopilot_version
        return ACCEPTED

    def get_home(self, c: Cmd) -> int:
        self._later = self.a.telemetry.home_position
        return ACCEPTED

    def mission_start(self, c: Cmd) -> int:
        ap = self.a.ap
        first = c.p[0]
        if math.isfinite(first) and first >= 1:
            ok = ap.set_mission_current(int(_num(first, 1, 65535, "first item")))
            if not ok[0]:
                return DENIED
        return self._ok(ap.set_mode(ap_mod.AUTO))

    def change_speed(self, c: Cmd) -> int:
        kind = _int(c.p[0], 0, 3, "speed type")
        speed = _num(c.p[1], -2, 50, "speed")
        if kind > 1:
            return DENIED
        if speed > 0:
            self.a.ap.speed_h_override = min(speed, 20.0)
        elif speed == -2:                     # -2: back to the default
            self.a.ap.speed_h_override = 0.0
        return ACCEPTED

    def reposition(self, c: Cmd) -> int:
        if not c.is_int:
            return UNSUPPORTED                 # ArduCopter takes DO_REPOSITION only as COMMAND_INT
        ap = self.a.ap
        lat = _num(c.p[4], -90, 90, "latitude")
        lon = _num(c.p[5], -180, 180, "longitude")
        alt = _num(c.p[6], -ap_mod.ALT_LIMIT_M, ap_mod.ALT_LIMIT_M, "altitude")
        flags = c.p[1]
        if ap.mode != ap_mod.GUIDED:
            if math.isfinite(flags) and int(flags) & 1:
                ap.set_mode(ap_mod.GUIDED)
            else:
                return DENIED
        n, e, d = self.a.global_to_ned_frame(lat, lon, alt, c.frame)
        if d is None:
            return DENIED
        return self._ok(ap.set_guided_target(pos=(n, e, d)))

    def set_mission_current(self, c: Cmd) -> int:
        seq = _int(c.p[0], 0, 65535, "mission item")
        ok = self.a.ap.set_mission_current(seq)
        if ok[0]:
            self._later = self.a.missions.send_current
        return self._ok(ok)

    def condition_yaw(self, c: Cmd) -> int:
        """GUIDED heading: param1 angle (deg), param3 direction (-1 ccw, 1 cw, 0 shortest), param4 1 = relative."""
        ap = self.a.ap
        angle = _num(c.p[0], -360, 360, "yaw angle")
        direction = _num(c.p[2], -1, 1, "direction")
        relative = _num(c.p[3], 0, 1, "relative flag") >= 0.5
        if ap.mode != ap_mod.GUIDED or not ap.flying:
            self.a.statustext(M.MAV_SEVERITY_WARNING, "CONDITION_YAW refused: GUIDED and flying only")
            return DENIED
        yaw = math.radians(angle)
        if relative:
            yaw = ap.tgt.yaw + (yaw if direction >= 0 else -yaw)
        ap.tgt.yaw = ap_mod.wrap_pi(yaw)
        ap.tgt.yaw_rate = 0.0
        return ACCEPTED
