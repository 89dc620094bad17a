"""Offboard / GUIDED setpoints: SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT.

type_mask bits (POSITION_TARGET_TYPEMASK): 1/2/4 ignore x/y/z, 8/16/32 ignore vx/vy/vz,
64/128/256 ignore afx/afy/afz, 1024 ignore yaw, 2048 ignore yaw rate (512, force, is not used).
The acceleration is the target's own, flown as feed-forward as ArduCopter does: a position with a
velocity and an acceleration is a point of the ground station's planned path, moving along it
until the next setpoint; a velocity with an acceleration ramps the commanded velocity; an
acceleration alone ramps the velocity from the one flown now. Frames as ArduCopter interprets them:

- LOCAL_NED (1): position relative to the swarm origin, velocity and acceleration NED;
- LOCAL_OFFSET_NED (7): position relative to the vehicle's current position, NED axes;
- BODY_NED (8) and BODY_OFFSET_NED (9): position offset from the current position, velocity and
  acceleration in the heading frame (x forward, y right); BODY_OFFSET_NED also makes yaw relative
  to the heading.
- global: GLOBAL_INT (5) / GLOBAL (0) altitude AMSL, GLOBAL_RELATIVE_ALT(_INT) (6 / 3) above home.

A setpoint with any used field not finite or out of range is refused with a STATUSTEXT
and changes nothing. Outside GUIDED, or before takeoff, setpoints are ignored (ArduCopter
does the same; the autopilot answers TEMPORARILY_REJECTED); the reason is sent as STATUSTEXT at
most once per second of sim time.
"""
from __future__ import annotations

import math

from quadswarm.dialect import mavlink as M

from ..autopilot import Result, Severity
from .global_frames import global_to_local
from .link_service import LinkService
from .registry import To

IGNORE_POS = 0b111
IGNORE_VEL = 0b111000
IGNORE_ACC = 0b111000000
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048

LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                M.MAV_FRAME_BODY_OFFSET_NED)
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


class SetpointService(LinkService):
    def __init__(self, host):
        super().__init__(host)
        self._last_note = -math.inf

    def register(self, reg) -> None:
        # ArduCopter takes setpoints addressed to it alone, never broadcast ones
        reg.on_message("SET_POSITION_TARGET_LOCAL_NED", self.on_setpoint, to=To.ME)
        reg.on_message("SET_POSITION_TARGET_GLOBAL_INT", self.on_setpoint, to=To.ME)

    def _refuse(self, text: str) -> None:
        self.host.statustext(Severity.WARNING, text)

    def _note(self, text: str) -> None:
        """A refusal that a stream repeats many times a second: told at most once per sim second."""
        t = self.host.state.t
        if t - self._last_note >= 1.0:
            self._last_note = t
            self.host.statustext(Severity.WARNING, text)

    def on_setpoint(self, msg) -> None:
        mask = msg.type_mask
        frame = msg.coordinate_frame
        is_global = msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
        use_pos = (mask & IGNORE_POS) != IGNORE_POS
        use_vel = (mask & IGNORE_VEL) != IGNORE_VEL
        use_acc = (mask & IGNORE_ACC) != IGNORE_ACC
        use_yaw = not mask & IGNORE_YAW
        use_rate = not mask & IGNORE_YAW_RATE
        vals = []
        if use_pos:
            vals += [msg.alt] if is_global else [msg.x, msg.y, msg.z]
        if use_vel:
            vals += [msg.vx, msg.vy, msg.vz]
        if use_acc:
            vals += [msg.afx, msg.afy, msg.afz]
        if use_yaw:
            vals.append(msg.yaw)
        if use_rate:
            vals.append(msg.yaw_rate)
        if not all(math.isfinite(v) for v in vals):
            self._refuse("Setpoint refused: not finite")
            return
        if (is_global and frame not in GLOBAL_FRAMES) or (not is_global and frame not in LOCAL_FRAMES):
            self._note(f"Setpoint refused: frame {frame} unsupported")
            return
        st = self.host.state
        cur_ned = st.pos_ned
        yaw_now = st.euler[2]
        c, s = math.cos(yaw_now), math.sin(yaw_now)
        body = frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
        pos_ned = vel_ned = acc_ned = yaw = rate = None
        if use_pos:
            if is_global:
                lat, lon = msg.lat_int / 1e7, msg.lon_int / 1e7
                if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                    self._refuse("Setpoint refused: lat/lon out of range")
                    return
                pos_ned = global_to_local(st, lat, lon, msg.alt, frame)
            else:
                x, y, z = msg.x, msg.y, msg.z
                if body:
                    x, y = c * x - s * y, s * x + c * y
                if frame != M.MAV_FRAME_LOCAL_NED:
                    x, y, z = x + cur_ned[0], y + cur_ned[1], z + cur_ned[2]
                # an axis left out of a position setpoint keeps the present target on that axis (None)
                pos_ned = (None if mask & 1 else x, None if mask & 2 else y, None if mask & 4 else z)
        if use_vel:
            vx, vy, vz = msg.vx, msg.vy, msg.vz
            if body and not is_global:
                vx, vy = c * vx - s * vy, s * vx + c * vy
            vel_ned = (vx if not mask & 8 else 0.0, vy if not mask & 16 else 0.0, vz if not mask & 32 else 0.0)
        if use_acc:
            ax, ay, az = (msg.afx if not mask & 64 else 0.0, msg.afy if not mask & 128 else 0.0,
                          msg.afz if not mask & 256 else 0.0)
            if body and not is_global:
                ax, ay = c * ax - s * ay, s * ax + c * ay
            acc_ned = (ax, ay, az)
        if use_yaw:
            yaw = msg.yaw + (yaw_now if frame == M.MAV_FRAME_BODY_OFFSET_NED and not is_global else 0.0)
        if use_rate:
            rate = msg.yaw_rate
        done = self.host.autopilot.set_guided_target(pos_ned=pos_ned, vel_ned=vel_ned, yaw=yaw, yaw_rate=rate,
                                                     acc_ned=acc_ned)
        if done.result is Result.TEMPORARILY_REJECTED:
            self._note(done.reason)
        elif not done.ok:
            self._refuse(done.reason)
