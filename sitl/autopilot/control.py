"""The position-control core every flight mode flies through: jerk-limited reference shaping toward a target.

The LQR under it is a position controller: a step in its reference tips the vehicle over. So
no mode ever steps the reference. A mode sets a *target* (a point, which may itself move at a
velocity and an acceleration); each wake-up the core moves a *reference* (position, velocity,
acceleration) toward it along an S-curve (`scurve.py`): the jerk is limited (PSC_JERK_XY,
PSC_JERK_Z, m/s^3), the acceleration (WPNAV_ACCEL, WPNAV_ACCEL_Z) and the speed (WPNAV_SPEED,
WPNAV_SPEED_UP, WPNAV_SPEED_DN, ArduCopter's cm units), and the reference stops exactly on the
target, moving with it if it moves. The vehicle gets the reference with its velocity,
acceleration and jerk as feed-forward (times PSC_VEL_FF, 1 by default): the acceleration never
steps, so the tilt that carries it is flown, not chased, and the vehicle stays on its reference.

Horizontally the reference closes the distance along the line to the target (`jerk_to_point`
in the target's frame) and damps any velocity across that line (`jerk_to_velocity`); the vertical
axis is its own (climb and descent speeds differ). A velocity-only target (GUIDED velocity
control) is flown by `jerk_to_velocity` alone: the reference's velocity S-curves to the command.
A stream of trajectory points (GUIDED position + velocity + acceleration) changes the target's
acceleration point by point; each change is passed on to the reference as extra jerk (`carry`), so a
stream is flown as sent instead of being chased in the target's frame.

On-board neighbour avoidance lives here, so it acts on whatever target any mode flies: with
`neighbours` set (from the host's board or a standalone agent's Zenoh table, `set_avoidance`) and AVD_ENABLE on, each step the
velocity the reference wants (toward the target: the speed from which it can still stop there)
gets the repulsion of eqs 6.5-6.8 and is braked and sidestepped (`sitl.avoidance`); when that
changes it, the reference S-curves to the avoiding velocity instead of the target. The mode's own
target is never moved, so the vehicle returns to it when the neighbour has gone. The geometry is
the reference's: it is what the core steers, and a vehicle trails its reference, so references
kept apart keep their vehicles at least as far apart while they close. While landing only the
horizontal terms act (a neighbour never holds a landing vehicle up).

Frames: NED, swarm frame, m, m/s, m/s^2, m/s^3; yaw in rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .. import avoidance
from .scurve import (LINEAR_RATE, RELEASE, advance, jerk_to_point, jerk_to_velocity, linear_to_point, linear_to_velocity,
                     stop_distance, stop_speed)

POS_LIMIT_M = 100_000.0       # a target farther than this from the origin is refused
# The reference takes the target's motion exactly once within this of it (m, m/s, m/s^2): the last
# micrometres of the linear law's approach (a jump the vehicle can not feel)
SNAP = (1e-5, 1e-4, 1e-3)
ARRIVED_M = 0.01              # the reference counts as arrived (reached()) this close to the target
ALT_LIMIT_M = 10_000.0
# A trajectory point's change of acceleration is passed on to the reference at up to this multiple of the
# jerk limits (PositionControl.carry): a glide streamed at twice PSC_JERK_XY then ends 4 cm past its end
# (at 1x: 27 cm), one at PSC_JERK_XY 2 cm (3 cm)
CARRY_K = 2.0
MAX_SPEED_H = 20.0            # m/s: the most a speed change (DO_CHANGE_SPEED) may ask for


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _clamp2(x: float, y: float, limit: float):
    n = math.hypot(x, y)
    return (x * limit / n, y * limit / n) if n > limit else (x, y)


@dataclass
class Target:
    """Where the reference is steered: a point that may itself move at vel_ned and accelerate at acc_ned."""
    pos_ned: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel_ned: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw: float = 0.0
    yaw_rate: float = 0.0       # rad/s, turns yaw
    vel_only: bool = False      # velocity control: no position of its own, it rides with the reference
    acc_ned: list = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass(frozen=True)
class Limits:
    """The shaping limits for one step (SI units): horizontal speed, acceleration, jerk; climb and
    descent speed; vertical acceleration and jerk."""
    speed_h: float
    accel_h: float
    jerk_h: float
    speed_up: float
    speed_dn: float
    accel_z: float
    jerk_z: float

    @property
    def release_h(self) -> float:
        return RELEASE * self.jerk_h

    @property
    def release_z(self) -> float:
        return RELEASE * self.jerk_z


class PositionControl:
    """The reference (ref_pos_ned, ref_vel_ned, ref_acc_ned, ref_yaw) and the target it pursues."""

    def __init__(self, params, pos_ned, yaw: float):
        self.p = params
        self.ref_pos_ned = list(pos_ned)
        self.ref_vel_ned = [0.0, 0.0, 0.0]
        self.ref_acc_ned = [0.0, 0.0, 0.0]
        self.ref_jerk_ned = [0.0, 0.0, 0.0]     # over the last step
        self.ref_yaw = yaw
        self.target = Target(list(pos_ned), [0.0, 0.0, 0.0], yaw, 0.0)
        self.neighbours = avoidance.Neighbours(1)   # nearest first, swarm frame
        self.sysid = 0
        self.avoiding = False               # the last step was changed by a neighbour
        self._linear = [False, False]       # horizontal, vertical: on the linear law (close to the target)
        self._carry = [0.0, 0.0, 0.0]       # the target's acceleration change not yet passed on (see carry)

    def set_avoidance(self, sysid: int, neighbours) -> None:
        """The neighbours to keep clear of: an `avoidance.Neighbours`, or a list of (sysid, pos_ned,
        vel_ned, range m) as `NeighbourTable.near` gives it."""
        self.sysid = sysid
        self.neighbours = avoidance.Neighbours.of(neighbours)

    def limits(self, speed_h: float | None = None) -> Limits:
        p = self.p
        return Limits(p["WPNAV_SPEED"] / 100.0 if speed_h is None else speed_h, p["WPNAV_ACCEL"] / 100.0,
                      p["PSC_JERK_XY"], p["WPNAV_SPEED_UP"] / 100.0, p["WPNAV_SPEED_DN"] / 100.0,
                      p["WPNAV_ACCEL_Z"] / 100.0, p["PSC_JERK_Z"])

    def hold_at(self, pos_ned, yaw=None) -> None:
        """A fixed target at pos_ned (and yaw, if given): the reference glides there and stops."""
        tgt = self.target
        tgt.pos_ned = [float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2])]
        tgt.vel_ned = [0.0, 0.0, 0.0]
        tgt.acc_ned = [0.0, 0.0, 0.0]
        tgt.vel_only = False
        tgt.yaw_rate = 0.0
        self._carry = [0.0, 0.0, 0.0]
        if yaw is not None:
            tgt.yaw = yaw

    def carry(self, acc_ned) -> None:
        """A new trajectory point's acceleration (m/s^2, NED) replaces the target's: the change is passed
        on to the reference too, as extra jerk of up to CARRY_K times the jerk limits (never a step).

        The reference pursues the target in the target's frame, extrapolating it at constant acceleration
        between points. A point stream's acceleration changes point by point (the sender's jerk), and each
        change is a kick in that frame which the pursuit, within its own jerk limit, can not take out
        before it has turned into speed: streamed at 20 Hz, a 0.74 m glide at 5 m/s^3 overshot its end by
        0.72 m, at 10 m/s^3 by 1.5 m (tests/test_agent_steps.py). Carried, the kick is the reference's own
        motion, not an error: ArduCopter too feeds a command's acceleration forward past its shaping.
        What is still to be carried is bounded (twice the acceleration limits), so a stream of absurd
        accelerations queues no more than one reversal."""
        ta, c = self.target.acc_ned, self._carry
        lim = self.limits()
        cx, cy = _clamp2(c[0] + acc_ned[0] - ta[0], c[1] + acc_ned[1] - ta[1], 2.0 * lim.accel_h)
        cz = max(-2.0 * lim.accel_z, min(2.0 * lim.accel_z, c[2] + acc_ned[2] - ta[2]))
        self._carry = [cx, cy, cz]

    def reset(self, pos_ned, vel_ned, acc_ned=(0.0, 0.0, 0.0)) -> None:
        """Put the reference where the vehicle is and moves, so a brake starts from the real motion."""
        self.ref_pos_ned = [float(x) for x in pos_ned]
        self.ref_vel_ned = [float(x) for x in vel_ned]
        self.ref_acc_ned = [float(x) for x in acc_ned]

    def stopping_point(self) -> list:
        """Where the reference comes to rest if it brakes now at the acceleration and jerk limits
        (horizontally along its velocity, vertically on its own)."""
        lim = self.limits()
        vx, vy, vz = self.ref_vel_ned
        ax, ay, az = self.ref_acc_ned
        rp = self.ref_pos_ned
        s = math.hypot(vx, vy)
        if s > 1e-9:
            d = stop_distance(s, (ax * vx + ay * vy) / s, lim.accel_h, lim.jerk_h, lim.release_h)
            n, e = rp[0] + d * vx / s, rp[1] + d * vy / s
        else:
            n = rp[0] + stop_distance(0.0, ax, lim.accel_h, lim.jerk_h, lim.release_h)
            e = rp[1] + stop_distance(0.0, ay, lim.accel_h, lim.jerk_h, lim.release_h)
        return [n, e, rp[2] + stop_distance(vz, az, lim.accel_z, lim.jerk_z, lim.release_z)]

    def reached(self, radius: float, pos_ned) -> bool:
        """The reference has arrived at the target and pos_ned (the vehicle) is within radius of it."""
        tp, rp = self.target.pos_ned, self.ref_pos_ned
        if math.dist(tp, rp) > ARRIVED_M:
            return False
        dx, dy, dz = pos_ned[0] - tp[0], pos_ned[1] - tp[1], pos_ned[2] - tp[2]
        return dx * dx + dy * dy + dz * dz <= radius * radius

    def descend(self, speed: float, ground_z: float) -> None:
        """Landing: the target sinks at speed (m/s), just ahead of the reference, never far below the ground."""
        tgt = self.target
        tgt.vel_ned = [0.0, 0.0, speed]
        tgt.acc_ned = [0.0, 0.0, 0.0]
        tgt.pos_ned[2] = min(max(tgt.pos_ned[2], self.ref_pos_ned[2]), ground_z + 0.3)

    def step(self, dt: float, speed_h: float, ground_z: float, flying: bool, landing: bool):
        """Advance target and reference by dt; returns the vehicle's reference for the interval.

        speed_h: horizontal speed limit (m/s); landing: the target sinks and the reference may follow
        it below the ground's clamp. Returns (pos_ned, vel_ned, yaw, acc_ned, jerk_ned) for
        Vehicle.set_reference: the reference at the start of the interval and the constant jerk
        that carries it to the end, exactly as this core integrates it.
        """
        tgt = self.target
        if tgt.vel_only:
            # velocity control shapes the velocity alone: the target rides with the reference, so
            # the lag its own acceleration builds is not chased back at a higher speed
            tgt.pos_ned = list(self.ref_pos_ned)
        lim = self.limits(speed_h)
        jerk = self._shape(dt, lim, flying, landing, ground_z)
        if any(self._carry):
            if self.avoiding or tgt.vel_only:
                self._carry = [0.0, 0.0, 0.0]
            else:
                jerk = self._carried(jerk, dt, lim)
        self.ref_jerk_ned = list(jerk)
        ff = self.p["PSC_VEL_FF"]
        rp, rv, ra = self.ref_pos_ned, self.ref_vel_ned, self.ref_acc_ned
        reference = ((rp[0], rp[1], rp[2]), (rv[0] * ff, rv[1] * ff, rv[2] * ff), self.ref_yaw,
                     (ra[0] * ff, ra[1] * ff, ra[2] * ff), (jerk[0] * ff, jerk[1] * ff, jerk[2] * ff))
        for i in range(3):
            rp[i], rv[i], ra[i] = advance(rp[i], rv[i], ra[i], jerk[i], dt)
        # the target moves along its own velocity and acceleration (target and reference both at t + dt)
        tp, tv, ta = tgt.pos_ned, tgt.vel_ned, tgt.acc_ned
        if tv[0] or tv[1] or tv[2] or ta[0] or ta[1] or ta[2]:
            for i in range(3):
                tp[i] += dt * (tv[i] + 0.5 * ta[i] * dt)
                tv[i] += ta[i] * dt
            if not landing:
                tp[2] = min(tp[2], ground_z)
        if tgt.yaw_rate:
            tgt.yaw = wrap_pi(tgt.yaw + tgt.yaw_rate * dt)
        self._snap(dt, lim)
        slew = math.radians(self.p["ATC_SLEW_YAW"] / 100.0) * dt
        dyaw = wrap_pi(tgt.yaw - self.ref_yaw)
        self.ref_yaw = wrap_pi(self.ref_yaw + max(-slew, min(slew, dyaw)))
        return reference

    def _carried(self, jerk, dt: float, lim: Limits):
        """The law's jerk plus what passes the carried acceleration on over dt (at most CARRY_K x the jerk limits)."""
        c = self._carry
        jx, jy = _clamp2(c[0] / dt, c[1] / dt, CARRY_K * lim.jerk_h)
        jz = max(-CARRY_K * lim.jerk_z, min(CARRY_K * lim.jerk_z, c[2] / dt))
        self._carry = [c[0] - jx * dt, c[1] - jy * dt, c[2] - jz * dt]
        return jerk[0] + jx, jerk[1] + jy, jerk[2] + jz

    def _snap(self, dt: float, lim: Limits) -> None:
        """The end of the approach: within SNAP of the target's motion, the reference takes it exactly."""
        tgt = self.target
        rp, rv, ra = self.ref_pos_ned, self.ref_vel_ned, self.ref_acc_ned
        tp, tv, ta = tgt.pos_ned, tgt.vel_ned, tgt.acc_ned
        if self.avoiding:
            return
        sp, sv, sa = SNAP
        if tgt.vel_only:
            if (abs(rv[0] - tv[0]) + abs(rv[1] - tv[1]) <= sv and abs(ra[0] - ta[0]) + abs(ra[1] - ta[1]) <= sa
                    and math.hypot(tv[0], tv[1]) <= lim.speed_h):
                rv[0], rv[1], ra[0], ra[1] = tv[0], tv[1], ta[0], ta[1]
            if abs(rv[2] - tv[2]) <= sv and abs(ra[2] - ta[2]) <= sa and -lim.speed_up <= tv[2] <= lim.speed_dn:
                rv[2], ra[2] = tv[2], ta[2]
            return
        if (abs(rp[0] - tp[0]) + abs(rp[1] - tp[1]) <= sp and abs(rv[0] - tv[0]) + abs(rv[1] - tv[1]) <= sv
                and abs(ra[0] - ta[0]) + abs(ra[1] - ta[1]) <= sa):
            rp[0], rp[1], rv[0], rv[1], ra[0], ra[1] = tp[0], tp[1], tv[0], tv[1], ta[0], ta[1]
        if abs(rp[2] - tp[2]) <= sp and abs(rv[2] - tv[2]) <= sv and abs(ra[2] - ta[2]) <= sa:
            rp[2], rv[2], ra[2] = tp[2], tv[2], ta[2]

    def _near(self, axis: int, r: float, j: float, jerk: float) -> bool:
        """Is the linear law in charge of this axis group (0 horizontal, 1 vertical)? Close to the target
        (r m, the linear law's jerk j within the limit), with a margin of 2 to stay once there."""
        k = 2.0 if self._linear[axis] else 1.0
        near = r <= k * jerk / LINEAR_RATE ** 3 and j <= k * jerk
        self._linear[axis] = near
        return near

    def _avoid_settings(self):
        p = self.p
        if not self.neighbours or p["AVD_ENABLE"] < 1:
            return None
        return avoidance.AvoidSettings(p["AVD_DIST"], p["AVD_K_REP"], p["AVD_BRAKE_ACC"] / 100.0, p["AVD_SIDESTEP"])

    def _shape(self, dt: float, lim: Limits, flying: bool, landing: bool, ground_z: float):
        """The jerk (NED, m/s^3) for the next dt: S-curves to the target, or to the avoiding velocity;
        ground_z: the ground's z (NED, m), which the avoidance keeps AVD_ALT_MIN above."""
        tgt = self.target
        tp, tv, ta = tgt.pos_ned, tgt.vel_ned, tgt.acc_ned
        rp, rv, ra = self.ref_pos_ned, self.ref_vel_ned, self.ref_acc_ned
        vh, ah, jh = lim.speed_h, lim.accel_h, lim.jerk_h
        # landing: the target already sinks at the landing speed, the reference must not outrun it
        dn = lim.speed_dn if not landing else tv[2]
        if tgt.vel_only:
            wx, wy, wz = tv
            w = math.hypot(wx, wy)
            if w > vh:
                wx, wy = wx * vh / w, wy * vh / w
            wz = max(-lim.speed_up, min(dn, wz))
            capped = w > vh                       # a command beyond the speed limit: held at the limit
            bx, by = ra[0] - (0.0 if capped else ta[0]), ra[1] - (0.0 if capped else ta[1])
            ex, ey = wx - rv[0], wy - rv[1]
            lx, ly = linear_to_velocity(ex, bx), linear_to_velocity(ey, by)
            if self._near(0, math.hypot(ex, ey) * LINEAR_RATE, math.hypot(lx, ly), jh):
                jx, jy = _clamp2(lx, ly, jh)
            else:
                jx, jy = jerk_to_velocity(ex, ey, bx, by, ah, jh, dt, lim.release_h)
            ez, bz = wz - rv[2], ra[2] - ta[2]
            lz = linear_to_velocity(ez, bz)
            if self._near(1, abs(ez) * LINEAR_RATE, abs(lz), lim.jerk_z):
                jz = max(-lim.jerk_z, min(lim.jerk_z, lz))
            else:
                jz = jerk_to_velocity(ez, 0.0, bz, 0.0, lim.accel_z, lim.jerk_z, dt, lim.release_z)[0]
        else:
            jx, jy = self._to_point_h(dt, lim)
            jz = self._to_point_z(dt, lim, dn)
        self.avoiding = False
        avd = self._avoid_settings() if flying else None
        if avd is None:
            return jx, jy, jz
        # avoidance acts on the velocity the reference wants (toward the target, or the command)
        if tgt.vel_only:
            want = (wx, wy, wz)
        else:
            want = self._wanted_velocity(lim, dn)
        (wx, wy, wz_avd), withheld = avoidance.limit_velocity(rp, self.sysid, want, self.neighbours, avd, tp)
        rep = avoidance.repulsion(rp, self.sysid, self.neighbours, avd)
        if withheld <= 0.0 and rep == (0.0, 0.0, 0.0):
            return jx, jy, jz
        # The avoiding velocity is flown at the acceleration limit with no jerk limit: it depends on
        # where the reference is (braking ~ sqrt(r - d), repulsion ~ d - r), and the lag of a
        # jerk-limited velocity would turn that loop into a limit cycle. The acceleration is
        # constant over the step (the reference's acceleration state jumps to it; zero jerk).
        self.avoiding = True
        wx, wy, wz_avd = wx + rep[0], wy + rep[1], wz_avd + rep[2]
        w = math.hypot(wx, wy)
        if w > vh:
            wx, wy = wx * vh / w, wy * vh / w
        bx, by = (wx - rv[0]) / dt, (wy - rv[1]) / dt
        b = math.hypot(bx, by)
        if b > ah:
            bx, by = bx * ah / b, by * ah / b
        ra[0], ra[1] = bx, by
        jz_out = jz
        if not landing:
            wz = max(-lim.speed_up, min(dn, wz_avd, self._floor_speed(rp[2], want[2], ground_z, avd)))
            ra[2] = max(-lim.accel_z, min(lim.accel_z, (wz - rv[2]) / dt))
            jz_out = 0.0
        return 0.0, 0.0, jz_out

    def _floor_speed(self, z: float, want_z: float, ground_z: float, avd) -> float:
        """The fastest descent (m/s, down +) the avoidance may add at height z (NED, m): one that still stops
        at AVD_ALT_MIN above the ground at the braking deceleration, or the vehicle's own wanted descent
        want_z if faster (a target below the floor is still flown to). Neighbours above push down, and a
        formation at 2 m has little room: a 50-vehicle swarm pushed vehicles into the ground unchecked."""
        room = ground_z - self.p["AVD_ALT_MIN"] - z
        return max(want_z, math.sqrt(2.0 * avd.brake_accel * room) if room > 0.0 else 0.0)

    def _to_point_h(self, dt: float, lim: Limits):
        """Horizontal jerk toward the (moving) target: along the line to it, the S-curve to the point;
        across it, the relative velocity damped to zero."""
        tgt = self.target
        tp, tv, ta = tgt.pos_ned, tgt.vel_ned, tgt.acc_ned
        rp, rv, ra = self.ref_pos_ned, self.ref_vel_ned, self.ref_acc_ned
        ex, ey = tp[0] - rp[0], tp[1] - rp[1]
        ux, uy = rv[0] - tv[0], rv[1] - tv[1]          # velocity and acceleration relative to the target
        c = self._carry                                 # (less what is still being carried: not an error)
        bx, by = ra[0] - ta[0] + c[0], ra[1] - ta[1] + c[1]
        if ex == 0.0 and ey == 0.0 and ux == 0.0 and uy == 0.0 and bx == 0.0 and by == 0.0:
            return 0.0, 0.0
        d = math.hypot(ex, ey)
        lx, ly = linear_to_point(ex, ux, bx), linear_to_point(ey, uy, by)
        if self._near(0, d, math.hypot(lx, ly), lim.jerk_h):
            return _clamp2(lx, ly, lim.jerk_h)
        if d > 1e-9:
            nx, ny = ex / d, ey / d
        elif ux or uy:                                 # on the target but moving: brake along the motion
            s = math.hypot(ux, uy)
            nx, ny = -ux / s, -uy / s
        elif bx or by:
            s = math.hypot(bx, by)
            nx, ny = -bx / s, -by / s
        else:
            nx, ny = (ex / d, ey / d) if d > 0.0 else (1.0, 0.0)
        c, ca = ux * nx + uy * ny, bx * nx + by * ny              # along the line (closing)
        q, qa = uy * nx - ux * ny, by * nx - bx * ny              # across it (to the left)
        tva = tv[0] * nx + tv[1] * ny
        ja = jerk_to_point(d, c, ca, lim.speed_h - tva, lim.speed_h + tva, lim.accel_h, lim.jerk_h, dt, lim.release_h)
        jq = jerk_to_velocity(-q, 0.0, qa, 0.0, lim.accel_h, lim.jerk_h, dt, lim.release_h)[0] if (q or qa) else 0.0
        return ja * nx - jq * ny, ja * ny + jq * nx

    def _to_point_z(self, dt: float, lim: Limits, dn: float) -> float:
        tgt = self.target
        ez = tgt.pos_ned[2] - self.ref_pos_ned[2]
        uz = self.ref_vel_ned[2] - tgt.vel_ned[2]
        bz = self.ref_acc_ned[2] - tgt.acc_ned[2] + self._carry[2]
        if ez == 0.0 and uz == 0.0 and bz == 0.0:
            return 0.0
        lz = linear_to_point(ez, uz, bz)
        if self._near(1, abs(ez), abs(lz), lim.jerk_z):
            return max(-lim.jerk_z, min(lim.jerk_z, lz))
        tvz = tgt.vel_ned[2]
        return jerk_to_point(ez, uz, bz, dn - tvz, lim.speed_up + tvz, lim.accel_z, lim.jerk_z, dt, lim.release_z)

    def _wanted_velocity(self, lim: Limits, dn: float):
        """The velocity the reference would like now: the target's, plus the speed toward it from which
        it can still stop there (what the avoidance terms brake and turn)."""
        tgt = self.target
        tp, tv = tgt.pos_ned, tgt.vel_ned
        rp = self.ref_pos_ned
        ex, ey = tp[0] - rp[0], tp[1] - rp[1]
        d = math.hypot(ex, ey)
        wx, wy = tv[0], tv[1]
        if d > 1e-6:
            s = min(lim.speed_h, stop_speed(d, lim.accel_h, lim.jerk_h, lim.release_h))
            wx += ex / d * s
            wy += ey / d * s
        w = math.hypot(wx, wy)
        if w > lim.speed_h:
            wx, wy = wx * lim.speed_h / w, wy * lim.speed_h / w
        ez = tp[2] - rp[2]
        wz = tv[2]
        if abs(ez) > 1e-6:
            wz += math.copysign(min(dn if ez > 0 else lim.speed_up, stop_speed(abs(ez), lim.accel_z, lim.jerk_z, lim.release_z)), ez)
        return wx, wy, max(-lim.speed_up, min(dn, wz))
