"""Offboard / GUIDED setpoints: SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT.

type_mask bits (POSITION_TARGET_TYPEMASK): 1/2/4 ignore x/y/z, 8/16/32 ignore vx/vy/vz,
64/128/256 ignore acceleration (acceleration and force are not used), 1024 ignore yaw,
2048 ignore yaw rate. Frames as ArduCopter interprets them:

- LOCAL_NED (1): position relative to the swarm origin, velocity NED;
- LOCAL_OFFSET_NED (7): position relative to the vehicle's current position, NED axes;
- BODY_NED (8) and BODY_OFFSET_NED (9): position offset from the current position and velocity
  in the heading frame (x forward, y right); BODY_OFFSET_NED also makes yaw relative to the heading.
- global: GLOBAL_INT (5) / GLOBAL (0) altitude AMSL, GLOBAL_RELATIVE_ALT(_INT) (6 / 3) above home.

A setpoint with any used field not finite or out of range is refused with a STATUSTEXT
and changes nothing. Outside GUIDED, or before takeoff, setpoints are ignored (ArduCopter
does the same); the refusal reason is sent as STATUSTEXT at most once per second of sim time.
"""
from __future__ import annotations

import math

from quadswarm.dialect import mavlink as M

IGNORE_POS = 0b111
IGNORE_VEL = 0b111000
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048

LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                M.MAV_FRAME_BODY_OFFSET_NED)
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


class SetpointService:
    def __init__(self, agent):
        self.a = agent
        self._last_note = -math.inf
        self.accepted = 0
        self.refused = 0

    def _note(self, text: str) -> None:
        t = self.a.vehicle.t
        if t - self._last_note >= 1.0:
            self._last_note = t
            self.a.statustext(M.MAV_SEVERITY_WARNING, text)

    def handle(self, msg) -> None:
        a = self.a
        if msg.target_system != a.sysid or msg.target_component not in (0, 1):
            return
        mask = msg.type_mask
        frame = msg.coordinate_frame
        is_global = msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
        use_pos = (mask & IGNORE_POS) != IGNORE_POS
        use_vel = (mask & IGNORE_VEL) != IGNORE_VEL
        use_yaw = not mask & IGNORE_YAW
        use_rate = not mask & IGNORE_YAW_RATE
        vals = []
        if use_pos:
            vals += [msg.alt] if is_global else [msg.x, msg.y, msg.z]
        if use_vel:
            vals += [msg.vx, msg.vy, msg.vz]
        if use_yaw:
            vals.append(msg.yaw)
        if use_rate:
            vals.append(msg.yaw_rate)
        if not all(math.isfinite(v) for v in vals):
            self.refused += 1
            a.statustext(M.MAV_SEVERITY_WARNING, "Setpoint refused: not finite")
            return
        if (is_global and frame not in GLOBAL_FRAMES) or (not is_global and frame not in LOCAL_FRAMES):
            self.refused += 1
            self._note(f"Setpoint refused: frame {frame} unsupported")
            return
        st = a.state
        cur = st.pos_ned
        yaw_now = st.euler[2]
        c, s = math.cos(yaw_now), math.sin(yaw_now)
        body = frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
        pos = vel = yaw = rate = None
        if use_pos:
            if is_global:
                lat, lon = msg.lat_int / 1e7, msg.lon_int / 1e7
                if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                    self.refused += 1
                    a.statustext(M.MAV_SEVERITY_WARNING, "Setpoint refused: lat/lon out of range")
                    return
                n, e, d = a.global_to_ned_frame(lat, lon, msg.alt, frame)
                pos = (n, e, d)
            else:
                x, y, z = msg.x, msg.y, msg.z
                if body:
                    x, y = c * x - s * y, s * x + c * y
                if frame != M.MAV_FRAME_LOCAL_NED:
                    x, y, z = x + cur[0], y + cur[1], z + cur[2]
                # an axis left out of a position setpoint keeps the current target on that axis
                tp = a.ap.tgt.pos
                pos = (x if not mask & 1 else tp[0], y if not mask & 2 else tp[1], z if not mask & 4 else tp[2])
        if use_vel:
            vx, vy, vz = msg.vx, msg.vy, msg.vz
            if body and not is_global:
                vx, vy = c * vx - s * vy, s * vx + c * vy
            vel = (vx if not mask & 8 else 0.0, vy if not mask & 16 else 0.0, vz if not mask & 32 else 0.0)
        if use_yaw:
            yaw = msg.yaw + (yaw_now if frame == M.MAV_FRAME_BODY_OFFSET_NED and not is_global else 0.0)
        if use_rate:
            rate = msg.yaw_rate
        ok, why = a.ap.set_guided_target(pos=pos, vel=vel, yaw=yaw, yaw_rate=rate)
        if ok:
            self.accepted += 1
        else:
            self.refused += 1
            if "refused" not in why:          # the autopilot already queued a STATUSTEXT for refusals
                self._note(why)
