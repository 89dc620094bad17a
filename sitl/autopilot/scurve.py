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
- **to a velocity** (`jerk_to_velocity`, a vector): along the velocity error, the largest
  acceleration whose release at the jerk limit still lands exactly on the velocity (about
  sqrt(2 J |dv|)), and the jerk that moves toward it; any acceleration across the error is taken out.

A moving target is pursued in its own frame: the caller passes position, velocity and
acceleration relative to it, so the reference ends on the target moving with it.

Close to the end of either (a small step, a jittering setpoint) the laws are linear instead
(`linear_to_point`, `linear_to_velocity`, critically damped at LINEAR_RATE): a minimum-time law would
fly a millimetre at full jerk.

Pure float arithmetic, no allocation; limits are m/s, m/s^2, m/s^3.
"""
from __future__ import annotations

import math

_ROOT_ITERS = 8         # regula falsi steps on the braking boundary (each one stop_distance)
# An acceleration is built at the full jerk and released onto its end (a velocity, a stop) at this
# share of it. The thesis airframe's attitude trails a changing tilt by about 80 ms; released at
# the full jerk, a velocity step of (1, 2) m/s overshoots 2.1 % (0.5 m/s: 16 %), at half 0 % (3 %).
RELEASE = 0.5
# Close to its end (a small step, a setpoint that jitters by millimetres, a target moving by little)
# a minimum-time S-curve would still bang the jerk from limit to limit: a 1 mm change flown at full
# jerk tips the vehicle and moves it centimetres. There the laws are linear instead, critically damped
# at this rate (1/s): the reference's acceleration scales with the error, a millimetre stays a millimetre.
LINEAR_RATE = 6.0


def stop_distance(v: float, a: float, accel: float, jerk: float, release: float = 0.0) -> float:
    """Displacement (m, signed) of the quickest stop from velocity v (m/s) and acceleration a (m/s^2)
    to v = a = 0, with |acceleration| <= accel, |jerk| <= jerk, and the last release of the braking
    acceleration at `release` m/s^3 (<= jerk; 0: jerk).

    The stop: jerk toward the braking acceleration -ap, hold it, release it so that velocity and
    acceleration reach zero together (ap = accel, or less for a short stop). Already braking harder
    than that needs, the first phase eases the braking at the full jerk."""
    jr = release if 0.0 < release < jerk else jerk
    if v + a * abs(a) / (2.0 * jerk) < 0.0:      # releasing the acceleration alone would reverse: mirror
        v, a, sign = -v, -a, -1.0
    else:
        sign = 1.0
    kj, kr = 0.5 / jerk, 0.5 / jr
    ap2 = (v + a * a * kj) / (kj + kr)
    ap = math.sqrt(ap2) if ap2 > 0.0 else 0.0
    t2 = 0.0
    if ap >= -a:                                  # build the braking at the full jerk
        if ap > accel:
            ap = accel
            t2 = max(0.0, (v + (a * a - ap * ap) * kj - ap * ap * kr) / ap)
        j1 = -jerk
        t1 = (a + ap) / jerk
    else:                                         # braking too hard for a gentle release: ease it first
        ap2 = (v - a * a * kj) / (kr - kj)
        ap = math.sqrt(ap2) if ap2 > 0.0 else 0.0
        j1 = jerk
        t1 = (-a - ap) / jerk
    t3 = ap / jr
    x = t1 * (v + t1 * (0.5 * a + j1 * t1 / 6.0))
    v1 = v + t1 * (a + 0.5 * j1 * t1)
    x += t2 * (v1 - 0.5 * ap * t2)
    v2 = v1 - ap * t2
    x += t3 * (v2 + t3 * (jr * t3 / 6.0 - 0.5 * ap))
    return sign * x


def stop_speed(d: float, accel: float, jerk: float, release: float = 0.0) -> float:
    """The highest speed (m/s) from which a stop at zero acceleration fits in distance d (m):
    the inverse of stop_distance(v, 0) (bisection; it is only needed while avoiding)."""
    if d <= 0.0:
        return 0.0
    lo, hi = 0.0, math.sqrt(2.0 * accel * d) + 1e-9       # the jerk only lengthens a stop
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if stop_distance(mid, 0.0, accel, jerk, release) <= d:
            lo = mid
        else:
            hi = mid
    return lo


def jerk_to_point(x: float, v: float, a: float, v_fwd: float, v_back: float, accel: float, jerk: float,
                  dt: float, release: float = 0.0) -> float:
    """The jerk (m/s^3) for the next dt s that brings a reference to a point x m ahead on one axis.

    v, a: the reference's velocity and acceleration relative to the point's own (the point moves);
    v_fwd / v_back: speed limits toward + / - for that relative velocity; release: the jerk the
    plan releases an acceleration at (onto the point, onto the speed limit; 0: jerk). The jerk is
    the largest (toward the point) after which the reference can still stop on it and level off at
    the speed limit; on the braking curve it is found by regula falsi. An unavoidable overshoot (the
    point jumped closer than a stop needs) gets the full braking jerk."""
    jr = release if 0.0 < release < jerk else jerk
    # Which way to go: toward the point from where the reference would stop now.
    if x - stop_distance(v, a, accel, jerk, jr) < 0.0:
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
        peak = v1 + a1 * a1 / (2.0 * jr) if a1 > 0.0 else v1
        return min(x0 - j * h3 - stop_distance(v1, a1, accel, jerk, jr), (v_fwd - peak) * dt)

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


def _jerk_to_speed(e: float, a: float, accel: float, jerk: float, dt: float, release: float) -> float:
    """One axis: the jerk for the next dt that closes a velocity error e (m/s) from acceleration a
    (m/s^2) as fast as the limits allow without overshoot: the largest acceleration a1 at the end
    of the step from which a release at `release` m/s^3 still lands on the velocity,
    e - a dt/2 - a1 dt/2 >= a1^2 / 2 release. Past that (the acceleration is already too large for
    a gentle release) it releases at the full jerk."""
    if e - a * abs(a) / (2.0 * release) < 0.0:     # too much acceleration for the release: mirror
        return -_jerk_to_speed(-e, -a, accel, jerk, dt, release)
    rest = e - 0.5 * a * dt
    h = 0.5 * release * dt
    a1 = -h + math.sqrt(h * h + 2.0 * release * rest) if rest > 0.0 else 0.0
    a1 = min(a1, accel)
    return max(-jerk, min(jerk, (a1 - a) / dt))


def jerk_to_velocity(dvx: float, dvy: float, ax: float, ay: float, accel: float, jerk: float, dt: float,
                     release: float = 0.0):
    """The jerk vector (m/s^3) for the next dt s toward a velocity dvx, dvy (m/s) away from the
    reference's (ax, ay: its acceleration, relative to the target's own if that accelerates). Along
    the error the velocity S-curves onto the target (`_jerk_to_speed`); an acceleration across it
    is taken out. One axis: dvy = ay = 0."""
    e = math.hypot(dvx, dvy)
    if e > 1e-12:
        nx, ny = dvx / e, dvy / e
    else:
        s = math.hypot(ax, ay)
        if s == 0.0:
            return 0.0, 0.0
        nx, ny = -ax / s, -ay / s
    along = ax * nx + ay * ny
    ja = _jerk_to_speed(e, along, accel, jerk, dt, release if 0.0 < release < jerk else jerk)
    px, py = ax - along * nx, ay - along * ny          # across the error: back to zero
    jx, jy = -px / dt, -py / dt
    n = math.hypot(jx, jy)
    if n > jerk:
        jx, jy = jx * jerk / n, jy * jerk / n
    return ja * nx + jx, ja * ny + jy


def linear_to_point(e: float, u: float, b: float, rate: float = LINEAR_RATE) -> float:
    """The linear law near a point, one axis: the jerk that closes e (m to go) with the relative velocity u
    and acceleration b as a triple pole at -rate (no overshoot): rate^3 e - 3 rate^2 u - 3 rate b."""
    return rate * (rate * (rate * e - 3.0 * u) - 3.0 * b)


def linear_to_velocity(e: float, b: float, rate: float = LINEAR_RATE) -> float:
    """The linear law near a velocity, one axis: the jerk that closes the velocity error e (m/s) with
    the relative acceleration b as a double pole at -rate: rate^2 e - 2 rate b."""
    return rate * (rate * e - 2.0 * b)


def advance(p: float, v: float, a: float, j: float, dt: float):
    """(p, v, a) after dt under constant jerk j: the exact cubic."""
    return (p + dt * (v + dt * (0.5 * a + j * dt / 6.0)), v + dt * (a + 0.5 * j * dt), a + j * dt)
