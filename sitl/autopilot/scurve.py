"""Jerk-limited motion (S-curves): the laws the position-control core shapes every reference with.

A reference is a point with a velocity and an acceleration. Each wake-up the core picks one jerk
for the coming interval and integrates the reference exactly (constant jerk: a cubic in time),
so the acceleration, and the tilt that carries it, never steps: it ramps at the jerk limit.

Two laws, each the quickest the limits allow, written as state feedback (re-planned every
interval, so a target that moves or jumps is simply the next interval's problem):

- **to a point** (`jerk_to_point`, one axis): the highest jerk after which the reference can still
  stop on the point, by the quickest jerk-limited stop (`stop_distance`), and still level off at
  the speed limit. Far away that is the full jerk (the acceleration ramps up to its limit); at the
  braking point the jerk found keeps the reference on the braking curve, which ends exactly at
  the point with zero velocity and acceleration. No overshoot by construction, and near-minimum
  time: a rest-to-rest move is the textbook seven-phase S-curve.
- **to a velocity** (`jerk_to_velocity`, a vector): the acceleration whose jerk-limited release
  closes the velocity error exactly, sqrt(2 J |dv|) along the error (linear close to zero), and the
  jerk that moves toward it.

A moving target is pursued in its own frame: the caller passes position, velocity and
acceleration relative to it, so the reference ends on the target moving with it.

Pure float arithmetic, no allocation; `Shaper` limits are m/s, m/s^2, m/s^3.
"""
from __future__ import annotations

import math

_ROOT_ITERS = 8         # regula falsi steps on the braking boundary (each one stop_distance)


def stop_distance(v: float, a: float, accel: float, jerk: float) -> float:
    """Displacement (m, signed) of the quickest stop from velocity v (m/s) and acceleration a (m/s^2)
    to v = a = 0, with |acceleration| <= accel and |jerk| <= jerk.

    The stop: jerk toward the braking acceleration -ap, hold it, release at the jerk limit so that
    velocity and acceleration reach zero together (ap = accel, or less for a short stop)."""
    if v + a * abs(a) / (2.0 * jerk) < 0.0:      # releasing the acceleration alone would reverse: mirror
        v, a, sign = -v, -a, -1.0
    else:
        sign = 1.0
    ap2 = jerk * v + 0.5 * a * a
    ap = math.sqrt(ap2) if ap2 > 0.0 else 0.0
    t2 = 0.0
    if ap > accel:
        ap = accel
        t2 = max(0.0, (v + (0.5 * a * a - accel * accel) / jerk) / accel)
    t1 = (a + ap) / jerk
    t3 = ap / jerk
    x = t1 * (v + t1 * (0.5 * a - jerk * t1 / 6.0))
    v1 = v + t1 * (a - 0.5 * jerk * t1)
    x += t2 * (v1 - 0.5 * ap * t2)
    v2 = v1 - ap * t2
    x += t3 * (v2 + t3 * (jerk * t3 / 6.0 - 0.5 * ap))
    return sign * x


def stop_speed(d: float, accel: float, jerk: float) -> float:
    """The highest speed (m/s) from which a stop at zero acceleration fits in distance d (m):
    the inverse of stop_distance(v, 0)."""
    if d <= 0.0:
        return 0.0
    if d <= accel ** 3 / (jerk * jerk):           # the braking never reaches accel: v^1.5 / sqrt(J) = d
        return (d * d * jerk) ** (1.0 / 3.0)
    h = accel * accel / (2.0 * jerk)              # v^2 / 2A + v A / 2J = d
    return -h + math.sqrt(h * h + 2.0 * accel * d)


def jerk_to_point(x: float, v: float, a: float, v_fwd: float, v_back: float, accel: float, jerk: float,
                  dt: float) -> float:
    """The jerk (m/s^3) for the next dt s that brings a reference to a point x m ahead on one axis.

    v, a: the reference's velocity and acceleration relative to the point's own (the point moves);
    v_fwd / v_back: speed limits toward + / - for that relative velocity. The jerk is the largest
    (toward the point) after which the reference can still stop on it and level off at the speed
    limit; on the braking curve it is found by regula falsi. An unavoidable overshoot (the point
    jumped closer than a stop needs) gets the full braking jerk."""
    # Which way to go: toward the point from where the reference would stop now.
    if x - stop_distance(v, a, accel, jerk) < 0.0:
        x, v, a = -x, -v, -a
        v_fwd, v_back = v_back, v_fwd
        sign = -1.0
    else:
        sign = 1.0
    h2, h3 = 0.5 * dt * dt, dt * dt * dt / 6.0
    x0 = x - v * dt - a * h2          # x after dt, less j * h3
    v0 = v + a * dt                   # v after dt, plus j * h2

    def margin(j: float) -> float:
        """How much room is left after dt under jerk j (>= 0: it can still stop and keep the speed limit)."""
        a1 = a + j * dt
        v1 = v0 + j * h2
        peak = v1 + a1 * a1 / (2.0 * jerk) if a1 > 0.0 else v1
        return min(x0 - j * h3 - stop_distance(v1, a1, accel, jerk), (v_fwd - peak) * dt)

    hi = min(jerk, (accel - a) / dt)
    lo = max(-jerk, (-accel - a) / dt)
    m_hi = margin(hi)
    if m_hi >= 0.0:
        return sign * hi
    m_lo = margin(lo)
    if m_lo <= 0.0:
        return sign * lo
    side = 0
    for _ in range(_ROOT_ITERS):          # Illinois regula falsi: m is decreasing in j
        j = (lo * m_hi - hi * m_lo) / (m_hi - m_lo)
        m = margin(j)
        if m >= 0.0:
            lo, m_lo = j, m
            if side == 1:
                m_hi *= 0.5
            side = 1
        else:
            hi, m_hi = j, m
            if side == -1:
                m_lo *= 0.5
            side = -1
        if hi - lo < 1e-3 * jerk:
            break
    return sign * lo


def accel_for_velocity(dv: float, jerk: float, k: float) -> float:
    """The acceleration (magnitude, m/s^2) whose release at the jerk limit closes a velocity error
    dv >= 0 (m/s): sqrt(2 J dv), and k dv close to zero (a smooth end, no chatter; k in 1/s)."""
    lin = jerk / (k * k)
    if dv <= lin:
        return k * dv
    return math.sqrt(2.0 * jerk * (dv - 0.5 * lin))


def jerk_to_velocity(dvx: float, dvy: float, ax: float, ay: float, accel: float, jerk: float, dt: float):
    """The jerk vector (m/s^3) for the next dt s toward a velocity dvx, dvy (m/s) away from the
    reference's (relative to a target that may accelerate: ax, ay relative too). One axis: dvy = ay = 0."""
    k = 0.5 / dt
    e = math.hypot(dvx, dvy)
    if e > 1e-12:
        s = min(accel, accel_for_velocity(e, jerk, k)) / e
        wx, wy = dvx * s, dvy * s
    else:
        wx = wy = 0.0
    jx, jy = (wx - ax) / dt, (wy - ay) / dt
    n = math.hypot(jx, jy)
    if n > jerk:
        jx, jy = jx * jerk / n, jy * jerk / n
    return jx, jy


def advance(p: float, v: float, a: float, j: float, dt: float):
    """(p, v, a) after dt under constant jerk j: the exact cubic."""
    return (p + dt * (v + dt * (0.5 * a + j * dt / 6.0)), v + dt * (a + 0.5 * j * dt), a + j * dt)
