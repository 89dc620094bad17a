"""The leader's path: waypoints with dwell times flown as a smooth, limited trajectory.

Each leg between two waypoints is a straight line flown rest-to-rest with a jerk-limited
("double S", seven-segment) speed profile bounded by max_speed, max_accel and max_jerk
(max_jerk=None gives the trapezoidal profile). The vehicle stops at every waypoint and
stays there for its dwell. The heading is either fixed or follows each leg's direction
("follow"); a heading change is flown on arrival at a waypoint with its own limited
profile, and the dwell starts when the turn ends.

Path.sample(t) gives position (NED m), velocity (NED m/s), acceleration (NED m/s^2), yaw (rad),
yaw rate (rad/s) and yaw acceleration (rad/s^2) at time t (s since the path started); before 0 it holds the first point, after the end
the last. Everything is a pure function of t so the service can evaluate it at sim time.
"""
from __future__ import annotations

import bisect
import enum
import math
from dataclasses import dataclass

import numpy as np


class SCurve:
    """Rest-to-rest 1-D motion over `distance` >= 0 with |v| <= vmax, |a| <= amax, |j| <= jmax.

    Segments of constant jerk (acceleration may jump when jmax is None). s(t), v(t), a(t)
    are exact piecewise polynomials.
    """

    def __init__(self, distance: float, vmax: float, amax: float, jmax: float | None = None):
        if not (vmax > 0 and amax > 0 and (jmax is None or jmax > 0)):
            raise ValueError("speed, acceleration and jerk limits must be > 0")
        if not math.isfinite(distance) or distance < 0:
            raise ValueError(f"distance must be finite and >= 0, got {distance!r}")
        self.distance = float(distance)
        segs: list[tuple[float, float, float]] = []  # (duration, accel at start, jerk)
        L = self.distance
        if L > 0:
            if jmax is None:
                ta = vmax / amax
                if L < vmax * ta:
                    ta = math.sqrt(L / amax)
                    tv = 0.0
                else:
                    tv = (L - vmax * ta) / vmax
                segs = [(ta, amax, 0.0), (tv, 0.0, 0.0), (ta, -amax, 0.0)]
            else:
                j = jmax
                if vmax * j >= amax * amax:
                    tj, ta = amax / j, amax / j + vmax / amax
                else:
                    tj = math.sqrt(vmax / j)
                    ta = 2.0 * tj
                tv = L / vmax - ta
                if tv < 0:
                    tv = 0.0
                    done = False
                    if vmax * j >= amax * amax:
                        tj = amax / j
                        ta = 0.5 * (tj + math.sqrt(tj * tj + 4.0 * L / amax))
                        done = ta >= 2.0 * tj
                    if not done:
                        tj = (L / (2.0 * j)) ** (1.0 / 3.0)
                        ta = 2.0 * tj
                ap = j * tj
                tc = max(0.0, ta - 2.0 * tj)
                segs = [(tj, 0.0, j), (tc, ap, 0.0), (tj, ap, -j), (tv, 0.0, 0.0),
                        (tj, 0.0, -j), (tc, -ap, 0.0), (tj, -ap, j)]
        self._segs = [s for s in segs if s[0] > 0]
        # state (t0, s0, v0) at each segment start
        self._t0, self._s0, self._v0 = [], [], []
        t = s = v = 0.0
        for dur, a, jk in self._segs:
            self._t0.append(t)
            self._s0.append(s)
            self._v0.append(v)
            s += v * dur + a * dur * dur / 2 + jk * dur ** 3 / 6
            v += a * dur + jk * dur * dur / 2
            t += dur
        self.duration = t
        # remove the rounding residue so s(T) == distance exactly
        self._scale = (self.distance / s) if s > 0 else 1.0

    def __call__(self, t: float) -> tuple[float, float, float]:
        """(s, v, a) at time t."""
        if not self._segs or t <= 0:
            return 0.0, 0.0, 0.0
        if t >= self.duration:
            return self.distance, 0.0, 0.0
        k = bisect.bisect_right(self._t0, t) - 1
        dur, a, jk = self._segs[k]
        tau = t - self._t0[k]
        s = self._s0[k] + self._v0[k] * tau + a * tau * tau / 2 + jk * tau ** 3 / 6
        v = self._v0[k] + a * tau + jk * tau * tau / 2
        return s * self._scale, v * self._scale, (a + jk * tau) * self._scale


@dataclass(frozen=True)
class PathSample:
    """The path at one instant: pos_ned (3,) m, vel_ned (3,) m/s, acc_ned (3,) m/s^2, swarm NED;
    yaw rad, yaw_rate rad/s and yaw_acc rad/s^2; the waypoint dwelt at (-1 on a leg) and the leg
    flown (from waypoint `leg` to `leg + 1`; -1 while dwelling)."""

    pos_ned: np.ndarray
    vel_ned: np.ndarray
    acc_ned: np.ndarray
    yaw: float
    yaw_rate: float
    waypoint: int
    leg: int
    yaw_acc: float = 0.0


class Heading(enum.StrEnum):
    """A heading the path works out itself, instead of a fixed one (rad)."""
    FOLLOW = "follow"          # along each leg's direction


class _Segment(enum.Enum):
    """A stretch of the path's timeline."""
    DWELL = enum.auto()
    LEG = enum.auto()


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class Path:
    """Waypoints (k, 3) NED m with dwell times (s) flown with limited speed/accel/jerk.

    yaw: a float (rad, fixed heading) or Heading.FOLLOW, or its value "follow" (point along each leg;
    yaw0 is the heading before the first leg). The timeline is dwell 0, leg 0, dwell 1, leg 1, ...,
    dwell k-1. arrive[i] / depart[i] are the times the path reaches / leaves waypoint i.
    """

    def __init__(self, waypoints_ned, dwell=5.0, max_speed=0.5, max_accel=0.5, max_jerk=1.0,
                 yaw=0.0, yaw0=0.0, max_yaw_rate=math.radians(45), max_yaw_accel=math.radians(90)):
        wp = np.asarray(waypoints_ned, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != 3 or wp.shape[0] < 1 or not np.all(np.isfinite(wp)):
            raise ValueError("path needs one or more finite N,E,D waypoints")
        k = wp.shape[0]
        dw = np.broadcast_to(np.asarray(dwell, dtype=float), (k,)).copy()
        if not np.all(np.isfinite(dw)) or np.any(dw < 0):
            raise ValueError("dwell times must be finite and >= 0")
        for name, v in (("max speed", max_speed), ("max accel", max_accel), ("max yaw rate", max_yaw_rate)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v!r}")
        if max_jerk is not None and not (math.isfinite(max_jerk) and max_jerk > 0):
            raise ValueError(f"max jerk must be > 0, got {max_jerk!r}")
        self.waypoints = wp
        self.max_speed, self.max_accel, self.max_jerk = float(max_speed), float(max_accel), max_jerk
        follow = isinstance(yaw, str)
        if follow and yaw != Heading.FOLLOW:
            raise ValueError(f"yaw must be a number (rad) or 'follow', got {yaw!r}")
        # heading held during each dwell (after its turn) and on each leg
        headings = []
        cur = float(yaw0) if follow else float(yaw)
        for i in range(k - 1):
            d = wp[i + 1] - wp[i]
            if follow and math.hypot(d[0], d[1]) > 1e-6:
                cur = cur + _wrap(math.atan2(d[1], d[0]) - cur)
            headings.append(cur)
        self._legs: list[tuple[float, np.ndarray, np.ndarray, SCurve]] = []
        self._dwells: list[tuple[float, float, float, SCurve | None]] = []  # (t0, yaw_from, yaw_to, turn)
        self.arrive, self.depart = [], []
        t = 0.0
        yaw_prev = float(yaw0) if follow else float(yaw)
        for i in range(k):
            yaw_next = headings[i] if i < k - 1 else yaw_prev
            turn = None
            if abs(yaw_next - yaw_prev) > 1e-9:
                turn = SCurve(abs(yaw_next - yaw_prev), max_yaw_rate, max_yaw_accel, None)
            self.arrive.append(t)
            self._dwells.append((t, yaw_prev, yaw_next, turn))
            t += dw[i] + (turn.duration if turn else 0.0)
            self.depart.append(t)
            if i < k - 1:
                a, b = wp[i], wp[i + 1]
                L = float(np.linalg.norm(b - a))
                u = (b - a) / L if L > 0 else np.zeros(3)
                prof = SCurve(L, max_speed, max_accel, max_jerk)
                self._legs.append((t, a, u, prof))
                t += prof.duration
            yaw_prev = yaw_next
        self.duration = t
        self._starts = []
        for i in range(k):
            self._starts.append((self.arrive[i], _Segment.DWELL, i))
            if i < k - 1:
                self._starts.append((self.depart[i], _Segment.LEG, i))
        self._start_t = [s[0] for s in self._starts]

    def sample(self, t: float) -> PathSample:
        t = min(max(float(t), 0.0), self.duration)
        idx = max(0, bisect.bisect_right(self._start_t, t) - 1)
        # zero-length segments share a start time; bisect_right picks the last, which is right
        _, kind, i = self._starts[idx]
        if kind is _Segment.LEG:
            t0, a, u, prof = self._legs[i]
            s, v, acc = prof(t - t0)
            yaw = self._dwells[i][2]
            return PathSample(a + s * u, v * u, acc * u, yaw, 0.0, -1, i)
        t0, y0, y1, turn = self._dwells[i]
        if turn is None:
            return PathSample(self.waypoints[i].copy(), np.zeros(3), np.zeros(3), y1, 0.0, i, -1)
        s, v, a = turn(t - t0)
        sign = 1.0 if y1 >= y0 else -1.0
        return PathSample(self.waypoints[i].copy(), np.zeros(3), np.zeros(3), y0 + sign * s, sign * v, i, -1,
                          sign * a)


def parse_waypoints(text: str) -> np.ndarray:
    """'N,E,D;N,E,D;...' (NED metres, D negative above ground) -> (k, 3) array; ValueError if malformed."""
    pts = []
    for chunk in text.replace("/", ";").split(";"):
        chunk = chunk.strip()
        if not chunk:
            continue
        vals = [v for v in chunk.replace(" ", ",").split(",") if v]
        if len(vals) != 3:
            raise ValueError(f"waypoint {chunk!r} is not N,E,D")
        try:
            p = [float(v) for v in vals]
        except ValueError:
            raise ValueError(f"waypoint {chunk!r} is not three numbers") from None
        if not all(math.isfinite(v) for v in p):
            raise ValueError(f"waypoint {chunk!r} is not finite")
        pts.append(p)
    if not pts:
        raise ValueError("no waypoints given")
    return np.array(pts, dtype=float)


def read_path_file(path: str) -> tuple[np.ndarray, list[float | None]]:
    """A path file: one 'N E D [DWELL]' per line (commas or spaces, NED m, dwell s), '#' comments.

    Returns the (k, 3) waypoints and a per-waypoint dwell (None where the line gives none).
    """
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.readlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read path file {path}: {exc}") from None
    pts, dwell = [], []
    for n, raw in enumerate(lines, 1):
        f = raw.split("#", 1)[0].replace(",", " ").split()
        if not f:
            continue
        if len(f) not in (3, 4):
            raise ValueError(f"{path}:{n}: expected 'N E D [DWELL]', got {raw.strip()!r}")
        try:
            vals = [float(v) for v in f]
        except ValueError:
            raise ValueError(f"{path}:{n}: not a number in {raw.strip()!r}") from None
        if not all(math.isfinite(v) for v in vals) or (len(vals) == 4 and vals[3] < 0):
            raise ValueError(f"{path}:{n}: bad value in {raw.strip()!r}")
        pts.append(vals[:3])
        dwell.append(vals[3] if len(vals) == 4 else None)
    if not pts:
        raise ValueError(f"{path}: no waypoints")
    return np.array(pts, dtype=float), dwell
