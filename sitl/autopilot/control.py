"""The position-control core every flight mode flies through: reference shaping toward a target.

The LQR under it is a position controller: a step in its reference tips the vehicle over. So
no mode ever steps the reference. A mode sets a *target* (a point, which may itself move at a
velocity); each wake-up the core moves a *reference* point toward it at limited horizontal,
climb and descent speeds and accelerations (WPNAV_* parameters, ArduCopter's cm units) and
hands the vehicle that reference with its velocity and acceleration as feed-forward, scaled by
PSC_VEL_FF (a velocity-only target is flown with the full feed-forward).

On-board neighbour avoidance lives here, so it acts on whatever target any mode flies: with
`neighbours` set (the Zenoh neighbour table, `set_avoidance`) and AVD_ENABLE on, each step the
velocity the reference wants gets the repulsion of eqs 6.5-6.8 and is braked and sidestepped
(`sitl.avoidance`), before the speed and acceleration limits. The mode's own target is never
moved, so the vehicle returns to it when the neighbour has gone. The geometry is the reference's:
it is what the core steers, and a vehicle trails its reference, so references kept apart keep
their vehicles at least as far apart while they close. While landing only the horizontal terms
act (a neighbour never holds a landing vehicle up).

Frames: NED, swarm frame, m, m/s, m/s^2; yaw in rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .. import avoidance

POS_LIMIT_M = 100_000.0       # a target farther than this from the origin is refused
ALT_LIMIT_M = 10_000.0
MAX_SPEED_H = 20.0            # m/s: the most a speed change (DO_CHANGE_SPEED) may ask for


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Target:
    """Where the reference is steered: a point that may itself move at vel_ned (feed-forward)."""
    pos_ned: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel_ned: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw: float = 0.0
    yaw_rate: float = 0.0       # rad/s, turns yaw
    vel_only: bool = False      # velocity control: no position of its own, it rides with the reference


class PositionControl:
    """The reference (ref_pos_ned, ref_vel_ned, ref_yaw) and the target it pursues."""

    def __init__(self, params, pos_ned, yaw: float):
        self.p = params
        self.ref_pos_ned = list(pos_ned)
        self.ref_vel_ned = [0.0, 0.0, 0.0]
        self.ref_yaw = yaw
        self.target = Target(list(pos_ned), [0.0, 0.0, 0.0], yaw, 0.0)
        self.neighbours: list = []          # [(sysid, pos_ned, vel_ned, range)], swarm frame
        self.sysid = 0
        self.avoiding = False               # the last step was changed by a neighbour

    def set_avoidance(self, sysid: int, neighbours: list) -> None:
        """The neighbours to keep clear of, as `NeighbourTable.near` lists them."""
        self.sysid = sysid
        self.neighbours = neighbours

    def hold_at(self, pos_ned, yaw=None) -> None:
        """A fixed target at pos_ned (and yaw, if given): the reference glides there and stops."""
        tgt = self.target
        tgt.pos_ned = [float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2])]
        tgt.vel_ned = [0.0, 0.0, 0.0]
        tgt.vel_only = False
        tgt.yaw_rate = 0.0
        if yaw is not None:
            tgt.yaw = yaw

    def reset(self, pos_ned, vel_ned) -> None:
        """Put the reference where the vehicle is and moves, so a brake starts from the real motion."""
        self.ref_pos_ned = list(pos_ned)
        self.ref_vel_ned = list(vel_ned)

    def stopping_point(self) -> list:
        """Where the reference comes to rest if it brakes now at the acceleration limits."""
        a = self.p["WPNAV_ACCEL"] / 100.0
        az = self.p["WPNAV_ACCEL_Z"] / 100.0
        vx, vy, vz = self.ref_vel_ned
        rp = self.ref_pos_ned
        return [rp[0] + vx * abs(vx) / (2 * a), rp[1] + vy * abs(vy) / (2 * a), rp[2] + vz * abs(vz) / (2 * az)]

    def reached(self, radius: float, pos_ned) -> bool:
        """The reference has arrived at the target and pos_ned (the vehicle) is within radius of it."""
        tp, rp = self.target.pos_ned, self.ref_pos_ned
        if abs(tp[0] - rp[0]) + abs(tp[1] - rp[1]) + abs(tp[2] - rp[2]) > 1e-3:
            return False
        dx, dy, dz = pos_ned[0] - tp[0], pos_ned[1] - tp[1], pos_ned[2] - tp[2]
        return dx * dx + dy * dy + dz * dz <= radius * radius

    def descend(self, speed: float, ground_z: float) -> None:
        """Landing: the target sinks at speed (m/s), just ahead of the reference, never far below the ground."""
        tgt = self.target
        tgt.vel_ned = [0.0, 0.0, speed]
        tgt.pos_ned[2] = min(max(tgt.pos_ned[2], self.ref_pos_ned[2]), ground_z + 0.3)

    def step(self, dt: float, speed_h: float, ground_z: float, flying: bool, landing: bool):
        """Advance target and reference by dt; returns the vehicle's reference for the interval.

        speed_h: horizontal speed limit (m/s); landing: the target sinks and the reference may follow
        it below the ground's clamp. Returns (pos_ned, vel_ned, yaw, acc_ned) for Vehicle.set_reference.
        """
        tgt = self.target
        vel_only = tgt.vel_only
        if vel_only:
            # velocity control shapes the velocity alone: the target rides with the reference, so
            # the lag its own acceleration builds is not chased back at a higher speed
            tgt.pos_ned = list(self.ref_pos_ned)
        vel_before = tuple(self.ref_vel_ned)
        self._shape(dt, speed_h, flying, landing)
        # the target moves along its own velocity (target and reference both at t + dt next)
        tp = tgt.pos_ned
        tv = tgt.vel_ned
        if tv[0] or tv[1] or tv[2]:
            tp[0] += tv[0] * dt
            tp[1] += tv[1] * dt
            tp[2] = min(tp[2] + tv[2] * dt, ground_z) if not landing else tp[2] + tv[2] * dt
        if tgt.yaw_rate:
            tgt.yaw = wrap_pi(tgt.yaw + tgt.yaw_rate * dt)
        # Over the coming interval the reference's velocity ramps from vel_before to ref_vel at a
        # constant acceleration: the vehicle gets exactly that motion as feed-forward, so its own
        # reference and this one stay together.
        ff = 1.0 if vel_only else self.p["PSC_VEL_FF"]   # a velocity command is flown as asked
        rp, rv = self.ref_pos_ned, self.ref_vel_ned
        acc = [(rv[i] - vel_before[i]) / dt for i in range(3)]
        reference = ((rp[0], rp[1], rp[2]), (vel_before[0] * ff, vel_before[1] * ff, vel_before[2] * ff),
                     self.ref_yaw, (acc[0] * ff, acc[1] * ff, acc[2] * ff))
        for i in range(3):
            rp[i] += 0.5 * (vel_before[i] + rv[i]) * dt
        return reference

    def _avoid_settings(self):
        p = self.p
        if not self.neighbours or p["AVD_ENABLE"] < 1:
            return None
        return avoidance.AvoidSettings(p["AVD_DIST"], p["AVD_K_REP"], p["AVD_BRAKE_ACC"] / 100.0, p["AVD_SIDESTEP"])

    def _shape(self, dt: float, vh: float, flying: bool, landing: bool) -> None:
        """Speed- and acceleration-limited pursuit of the (moving) target by the reference."""
        p = self.p
        a = p["WPNAV_ACCEL"] / 100.0
        az = p["WPNAV_ACCEL_Z"] / 100.0
        up = p["WPNAV_SPEED_UP"] / 100.0
        dn = p["WPNAV_SPEED_DN"] / 100.0
        tgt = self.target
        tp, tv, rp, rv = tgt.pos_ned, tgt.vel_ned, self.ref_pos_ned, self.ref_vel_ned
        avd = self._avoid_settings() if flying else None
        self.avoiding = False
        # horizontal
        ex, ey = tp[0] - rp[0], tp[1] - rp[1]
        d = math.hypot(ex, ey)
        wx, wy = tv[0], tv[1]
        if d > 1e-6:
            s = min(vh, math.sqrt(2.0 * a * d), d / dt)
            wx += ex / d * s
            wy += ey / d * s
        w = math.hypot(wx, wy)
        if w > vh:
            wx, wy = wx * vh / w, wy * vh / w
        # vertical (NED: negative is up)
        ez = tp[2] - rp[2]
        wz = tv[2]
        if abs(ez) > 1e-6:
            lim = dn if ez > 0 else up
            s = min(lim, math.sqrt(2.0 * az * abs(ez)), abs(ez) / dt)
            wz += math.copysign(s, ez)
        # landing: the target already sinks at the landing speed, the reference must not outrun it
        wz_max = dn if not landing else tv[2]
        wz = max(-up, min(wz_max, wz))
        if avd is not None:
            (wx, wy, wz_avd), withheld = avoidance.limit_velocity(
                rp, self.sysid, (wx, wy, wz), self.neighbours, avd, tp)
            rep = avoidance.repulsion(rp, self.sysid, self.neighbours, avd)
            wx, wy, wz_avd = wx + rep[0], wy + rep[1], wz_avd + rep[2]
            if withheld > 0.0 or rep != (0.0, 0.0, 0.0):
                self.avoiding = True
                w = math.hypot(wx, wy)
                if w > vh:
                    wx, wy = wx * vh / w, wy * vh / w
                if not landing:
                    wz = max(-up, min(wz_max, wz_avd))
        dvx, dvy = wx - rv[0], wy - rv[1]
        dv = math.hypot(dvx, dvy)
        if dv > a * dt:
            dvx, dvy = dvx * a * dt / dv, dvy * a * dt / dv
        rv[0] += dvx
        rv[1] += dvy
        dvz = wz - rv[2]
        if abs(dvz) > az * dt:
            dvz = math.copysign(az * dt, dvz)
        rv[2] += dvz
        # snap when there (kills the last millimetre of chatter)
        if d < 1e-3 and abs(ez) < 1e-3 and not (tv[0] or tv[1] or tv[2]) and \
                abs(rv[0]) + abs(rv[1]) + abs(rv[2]) < a * dt:
            rp[0], rp[1], rp[2] = tp[0], tp[1], tp[2]
            rv[0] = rv[1] = rv[2] = 0.0
        slew = math.radians(p["ATC_SLEW_YAW"] / 100.0) * dt
        dyaw = wrap_pi(tgt.yaw - self.ref_yaw)
        self.ref_yaw = wrap_pi(self.ref_yaw + max(-slew, min(slew, dyaw)))
