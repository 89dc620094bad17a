"""GUIDED (4): flown by a ground station's setpoints, takeoff and heading commands (offboard).

A position setpoint is held until the next one; a setpoint with a velocity, an acceleration (or a
yaw rate) lapses GUID_TIMEOUT s after the last one arrived: the vehicle brakes and holds, as
ArduCopter does when a stream stops. The acceleration is the target's own (feed-forward): the
target point, or the commanded velocity, moves with it until the next setpoint. On a position
setpoint (a trajectory point: position, velocity, acceleration) the acceleration is integrated for
POINT_ACCEL_S only, then the point moves on at its velocity: a ground station stalled for a few sim
seconds (a loaded machine at 10x) would otherwise have its last acceleration carry the target metres
away (measured: followers gliding onto slots flew 5-21 m sideways). Setpoints are refused unless
flying (take off first).
"""
from __future__ import annotations

import math

from quadswarm.dialect import COPTER_MODES

from ..control import ALT_LIMIT_M, POS_LIMIT_M, wrap_pi
from ..results import ACCEPTED, Outcome
from .base import Mode

VEL_LIMIT = 100.0        # m/s: anything faster is a bad value, not a command
ACC_LIMIT = 100.0        # m/s^2: likewise
YAW_LIMIT = 100.0        # rad and rad/s
POINT_ACCEL_S = 1.0      # sim s a position setpoint's acceleration is integrated (see the docstring)


class Guided(Mode):
    number = COPTER_MODES["GUIDED"]
    name = "GUIDED"
    armable = True

    def __init__(self, ap):
        super().__init__(ap)
        self.setpoint_t = 0.0       # sim time of the last setpoint (GUID_TIMEOUT counts from it)

    def enter(self) -> None:
        core = self.ap.core
        core.hold_at(core.stopping_point() if self.ap.flying else core.ref_pos_ned, core.ref_yaw)
        if not self.ap.flying:
            self.ap.hold_ground()

    def update(self, dt: float) -> None:
        ap = self.ap
        tgt = ap.core.target
        tv, ta = tgt.vel_ned, tgt.acc_ned
        if (ta[0] or ta[1] or ta[2]) and not tgt.vel_only and ap.t - self.setpoint_t > POINT_ACCEL_S:
            tgt.acc_ned = [0.0, 0.0, 0.0]
        if (tv[0] or tv[1] or tv[2] or ta[0] or ta[1] or ta[2] or tgt.yaw_rate) and \
                ap.t - self.setpoint_t > ap.params["GUID_TIMEOUT"]:
            tgt.vel_ned = [0.0, 0.0, 0.0]     # the setpoint stream stopped: brake and hold
            tgt.acc_ned = [0.0, 0.0, 0.0]
            tgt.vel_only = False
            tgt.yaw_rate = 0.0
            tgt.pos_ned = ap.core.stopping_point()
            tgt.pos_ned[2] = min(tgt.pos_ned[2], ap.vehicle.ground_z)

    def takeoff(self, alt: float) -> Outcome:
        ap = self.ap
        if not ap.armed:
            return Outcome.denied("Takeoff: not armed")
        if ap.flying:
            return Outcome.failed("Takeoff: already flying")
        ap.begin_takeoff(alt)
        ap.say(f"Takeoff to {alt:.1f} m")
        return ACCEPTED

    def set_target(self, pos_ned=None, vel_ned=None, yaw=None, yaw_rate=None, acc_ned=None) -> Outcome:
        """pos_ned (m): an axis given as None keeps the present target's; vel_ned (m/s); acc_ned (m/s^2);
        yaw (rad), yaw_rate (rad/s). None: not given. Local NED, swarm frame."""
        ap = self.ap
        if not ap.flying:
            return Outcome.rejected("setpoint ignored: not flying (take off first)")
        tgt = ap.core.target
        pos, vel = pos_ned, vel_ned
        if pos is not None:
            tp = tgt.pos_ned
            pos = tuple(tp[i] if pos[i] is None else pos[i] for i in range(3))
        acc = acc_ned
        for vec in (pos, vel, acc):
            if vec is not None and not all(math.isfinite(c) for c in vec):
                return Outcome.denied("Setpoint refused: not finite")
        if pos is not None and (max(abs(pos[0]), abs(pos[1])) > POS_LIMIT_M or abs(pos[2]) > ALT_LIMIT_M):
            return Outcome.denied("Setpoint refused: out of range")
        if vel is not None and max(abs(c) for c in vel) > VEL_LIMIT:
            return Outcome.denied("Setpoint refused: velocity out of range")
        if acc is not None and max(abs(c) for c in acc) > ACC_LIMIT:
            return Outcome.denied("Setpoint refused: acceleration out of range")
        for x in (yaw, yaw_rate):
            if x is not None and (not math.isfinite(x) or abs(x) > YAW_LIMIT):
                return Outcome.denied("Setpoint refused: bad yaw")
        why = ap.fence.refuse_target(pos) if pos is not None else ""
        if why:
            return Outcome.denied(why)
        if pos is not None:
            tgt.pos_ned = [pos[0], pos[1], min(pos[2], ap.vehicle.ground_z)]
        elif vel is not None or acc is not None:
            # velocity control: the target starts where the reference is and moves at vel
            tgt.pos_ned = list(ap.core.ref_pos_ned)
        if vel is not None:
            tgt.vel_ned = list(vel)
        elif pos is None and acc is not None:
            # an acceleration alone ramps the velocity flown now (the commanded one, if velocity-controlled)
            tgt.vel_ned = list(tgt.vel_ned if tgt.vel_only else ap.core.ref_vel_ned)
        else:
            tgt.vel_ned = [0.0, 0.0, 0.0]
        new_acc = list(acc) if acc is not None else [0.0, 0.0, 0.0]
        if pos is not None and not tgt.vel_only:
            ap.core.carry(new_acc)
        tgt.acc_ned = new_acc
        tgt.vel_only = pos is None and (vel is not None or acc is not None)
        self.setpoint_t = ap.t
        if yaw is not None:
            tgt.yaw = wrap_pi(yaw)
        tgt.yaw_rate = yaw_rate if yaw_rate is not None else 0.0
        return ACCEPTED

    def set_heading(self, yaw: float, relative: bool, clockwise: bool) -> Outcome:
        """Turn to yaw (rad); relative: by yaw from the present target heading, clockwise or not."""
        ap = self.ap
        if not ap.flying:
            return Outcome.denied("CONDITION_YAW refused: GUIDED and flying only")
        tgt = ap.core.target
        if relative:
            yaw = tgt.yaw + (yaw if clockwise else -yaw)
        tgt.yaw = wrap_pi(yaw)
        tgt.yaw_rate = 0.0
        return ACCEPTED
