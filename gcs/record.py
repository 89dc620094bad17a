"""The run record: a `Recorder` observes every pass and keeps one `Tick` per record period;
its CSV form is `quadswarm gcs --record run.csv`.

One row per record tick (the setpoint rate, sim time). Columns:

  t                 s since the formation started (sim time)
  wp, leg           waypoint being dwelt at / leg being flown (-1 when not)
  leader            sysid of the leader
  v{K}_n/_e/_d      vehicle K's position, swarm NED frame, m
  v{K}_sp_n/_e/_d   the setpoint last sent to vehicle K, swarm NED frame, m
  v{K}_err          follower K's error: distance to its slot (geometric) or shape error (potential), m
  R_{K}             follower K's distance to the leader, m
  d_{K}_{L}         distance between followers K < L, m (all pairs up to 12 followers)
  d_min             the smallest follower-follower distance, m
  sep_min           the smallest distance between any two live vehicles, m: leader included, and
                    vehicles outside the formation too (taking off, joining)

Vehicles absent at a tick (not yet joined, lost) have empty cells.
"""
from __future__ import annotations

import csv
import math
import pickle
import tempfile
from dataclasses import dataclass

import numpy as np

from quadswarm import formation as fm

from .observer import Observer

MAX_PAIR_FOLLOWERS = 12
# positions are brought to the tick time along their velocity, by at most this much sim time
MAX_EXTRAPOLATION_S = 0.2
# a record that fell this many periods behind (a pause) restarts at the present instead of replaying
MAX_BEHIND_PERIODS = 5
# a bounded record (Record.keep_s) drops its oldest ticks once they are this share over the bound
DROP_BATCH = 0.1


@dataclass
class Tick:
    """One record row: t s after the start (sim), the plan's waypoint/leg, and, swarm NED m:
    pos (m, 3) of every vehicle at t (leader first, then `followers`), sp (m, 3) the setpoint
    last sent to each (nan before the first), and per follower err (its slot error, geometric;
    shape error, potential), shape_err (R_i and nearest d_ij against the shape's, whichever is
    worse), R (n,) distances to the leader, R_err (n,) R minus the slot's distance to the anchor,
    d (n, n) between followers, and sep the closest pair of all live vehicles (leader included, and
    any outside the formation): its distance (m) and its two sysids."""

    t: float
    wp: int
    leg: int
    leader: int
    sysids: tuple
    pos: np.ndarray
    sp: np.ndarray
    followers: tuple
    err: np.ndarray
    shape_err: np.ndarray
    R: np.ndarray
    R_err: np.ndarray | None = None
    sep: float = math.nan
    sep_pair: tuple = ()

    @property
    def d(self) -> np.ndarray:
        """(n, n) m between followers, from `pos` when asked: kept per tick, n x n floats made a 50-vehicle
        record 25 kB a tick (1.8 GB per sim hour at 20 Hz); without them 5.7 kB."""
        return fm.pair_distances(self.pos[1:])


class Record:
    """The run's ticks, oldest first. `keep_s` (sim s, None: all) bounds what is held in memory, for a run
    with no end (--duration 0, --record-keep): older ticks are dropped, or with `spill` kept in a temporary
    file for write_csv, so a service that runs for hours does not grow (at 50 vehicles and 20 Hz a record
    grows 0.39 GB per sim hour, by tracemalloc). `ticks` and the series are the ticks held; the vehicles
    seen, the closest pair and write_csv cover the whole run."""

    def __init__(self, keep_s: float | None = None, spill: bool = False):
        self.ticks: list = []
        self.keep_s, self.spill = keep_s, spill
        self.dropped = 0                    # ticks no longer held in memory
        self._sysids, self._followers = set(), set()
        self._closest = (math.nan, (), math.nan)
        self._file = None                   # the spilled ticks, pickled in order

    def add(self, tick: Tick):
        self.ticks.append(tick)
        self._sysids.update(tick.sysids)
        self._followers.update(tick.followers)
        if tick.sep_pair and not (tick.sep >= self._closest[0]):
            self._closest = (tick.sep, tick.sep_pair, tick.t)
        # dropped in batches, so the list (indexed by the tables) is trimmed rarely
        if self.keep_s is not None and tick.t - self.ticks[0].t > self.keep_s * (1 + DROP_BATCH):
            n = next(i for i, k in enumerate(self.ticks) if tick.t - k.t <= self.keep_s)
            if self.spill:
                if self._file is None:
                    self._file = tempfile.TemporaryFile(prefix="quadswarm-record-")
                for k in self.ticks[:n]:
                    pickle.dump(k, self._file, protocol=pickle.HIGHEST_PROTOCOL)
            del self.ticks[:n]
            self.dropped += n

    def all_ticks(self):
        """Every tick of the run, oldest first: the spilled ones read back, then those held."""
        if self._file is not None:
            self._file.seek(0)
            while True:
                try:
                    yield pickle.load(self._file)
                except EOFError:
                    break
            self._file.seek(0, 2)
        yield from self.ticks

    def times(self) -> np.ndarray:
        return np.array([k.t for k in self.ticks])

    def all_sysids(self) -> list:
        return sorted(self._sysids)

    def all_followers(self) -> list:
        return sorted(self._followers)

    def series(self, what: str, sysid: int) -> np.ndarray:
        """err / shape_err / R time series of one follower (nan where absent)."""
        out = np.full(len(self.ticks), np.nan)
        for n, k in enumerate(self.ticks):
            if sysid in k.followers:
                out[n] = getattr(k, what)[k.followers.index(sysid)]
        return out

    def closest_pair(self) -> tuple:
        """(distance m, (sysid, sysid), t s) of the closest two vehicles over the run; (nan, (), nan) if none."""
        return self._closest

    def pair_series(self, a: int, b: int) -> np.ndarray:
        out = np.full(len(self.ticks), np.nan)
        for n, k in enumerate(self.ticks):
            if a in k.followers and b in k.followers:
                out[n] = k.d[k.followers.index(a), k.followers.index(b)]
        return out

    def write_csv(self, path: str):
        sysids = self.all_sysids()
        fol = self.all_followers()
        pairs = [(a, b) for i, a in enumerate(fol) for b in fol[i + 1:]] if len(fol) <= MAX_PAIR_FOLLOWERS else []
        head = ["t", "wp", "leg", "leader"]
        for s in sysids:
            head += [f"v{s}_n", f"v{s}_e", f"v{s}_d", f"v{s}_sp_n", f"v{s}_sp_e", f"v{s}_sp_d"]
        head += ([f"v{s}_err" for s in fol] + [f"R_{s}" for s in fol] + [f"d_{a}_{b}" for a, b in pairs]
                 + ["d_min", "sep_min"])

        def f(x):
            return "" if x is None or not math.isfinite(x) else f"{x:.6f}"

        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            for k in self.all_ticks():
                row = [f"{k.t:.4f}", k.wp, k.leg, k.leader]
                idx = {s: i for i, s in enumerate(k.sysids)}
                for s in sysids:
                    if s in idx:
                        i = idx[s]
                        row += [f(v) for v in k.pos[i]] + [f(v) for v in k.sp[i]]
                    else:
                        row += [""] * 6
                fidx = {s: i for i, s in enumerate(k.followers)}
                row += [f(k.err[fidx[s]]) if s in fidx else "" for s in fol]
                row += [f(k.R[fidx[s]]) if s in fidx else "" for s in fol]
                d = k.d                      # computed from the positions: once per tick
                for a, b in pairs:
                    row.append(f(d[fidx[a], fidx[b]]) if a in fidx and b in fidx else "")
                nf = len(k.followers)
                dmin = np.min(d[np.triu_indices(nf, 1)]) if nf > 1 else float("nan")
                row += [f(float(dmin)), f(k.sep)]
                w.writerow(row)


class Recorder(Observer):
    """Observer of every pass: a Tick at each record period (1 / rate s of sim time) from the start."""

    def __init__(self, period: float, slot_errors: bool, keep_s: float | None = None, spill: bool = False):
        self.period = period
        self.slot_errors = slot_errors      # err = distance to the slot (geometric) or the shape error
        self.record = Record(keep_s=keep_s, spill=spill)
        self._next = None

    @property
    def next_tick(self) -> float:
        """Sim time of the next record tick, s."""
        return self._next

    def start(self, svc):
        self._next = svc.t0

    def tick(self, t: float, fleet, svc):
        # ticks stay on the period's grid, in order, once each: a late pass records the grid times it passed
        # (positions brought to each), and a pass after a pause skips to the last grid time before t
        if t - self._next > MAX_BEHIND_PERIODS * self.period:
            self._next += math.floor((t - self._next) / self.period) * self.period
        while t >= self._next:
            self._add(self._next, fleet, svc)
            self._next += self.period

    def _add(self, t: float, fleet, svc):
        lead = fleet.leader
        if fleet.leader_pos_ned is None:
            return
        fol = fleet.with_pos(svc.formation.followers)
        sysids = (lead,) + fol
        rows = fleet.rows(sysids)
        pos = _positions_at(t, fleet, rows)
        sp = np.array([svc.setpoints.sp_pos_ned(s) for s in sysids])
        lp, fp = pos[0], pos[1:]
        R = np.linalg.norm(fp - lp, axis=1) if fol else np.zeros(0)
        d = fm.pair_distances(fp) if fol else np.zeros((0, 0))
        err = np.full(len(fol), np.nan)
        shape_err = np.full(len(fol), np.nan)
        R_err = np.full(len(fol), np.nan)
        plan = svc.plan.sample(t, fleet)
        if fol:
            anchor = plan.pos_ned if plan.steer_leader else lp
            slots = svc.formation.shape.targets(anchor, plan.yaw)[[svc.formation.slot_of[s] for s in fol]]
            R_err = R - np.linalg.norm(slots - anchor, axis=1)
            shape_err = _shape_error(slots, anchor, R, d)
            err = np.linalg.norm(fp - slots, axis=1) if self.slot_errors else shape_err
        sep, pair = self._closest(t, fleet, sysids, pos, d)
        self.record.add(Tick(t - svc.t0, plan.waypoint, plan.leg, lead, sysids, pos, sp, fol, err, shape_err, R,
                             R_err, sep, pair))

    @staticmethod
    def _closest(t, fleet, sysids, pos, d) -> tuple:
        """The closest pair of every live vehicle with a position: the formation's (rows `pos`), and
        those outside it (taking off, joining, not yet given a slot), which can collide as well."""
        inside = set(sysids)
        out = tuple(s for s in fleet.with_pos(fleet.sysids) if s not in inside and fleet.alive[fleet.row(s)])
        if not out:
            return closest_pair(pos, sysids, d)
        return closest_pair(np.vstack([pos, _positions_at(t, fleet, fleet.rows(out))]), sysids + out)


def _positions_at(t, fleet, rows) -> np.ndarray:
    """Swarm NED positions (m) of fleet `rows` at sim time t: each vehicle's latest sample was taken at
    its own moment (streams are not in phase), so each is brought to t along its velocity, and R_i and
    d_ij compare simultaneous positions (at 0.5 m/s a 50 ms skew would read as 2.5 cm)."""
    dt = np.clip(t - fleet.t_pos[rows], -MAX_EXTRAPOLATION_S, MAX_EXTRAPOLATION_S)
    return fleet.pos_ned[rows] + fleet.vel_ned[rows] * dt[:, None]


def closest_pair(pos, sysids, d_followers=None) -> tuple:
    """The closest two of the vehicles at `pos` (m, 3), rows as `sysids`: (distance m, (sysid, sysid)).

    `d_followers`, the followers' distance matrix (rows 1.. of pos) when already computed, is reused."""
    n = len(pos)
    if n < 2:
        return math.nan, ()
    if n > 64:        # a k-d tree: each vehicle's nearest neighbour, O(n log n)
        from scipy.spatial import cKDTree
        dist, idx = cKDTree(pos).query(pos, k=2)
        i = int(np.argmin(dist[:, 1]))
        j = int(idx[i, 1])
    else:
        dd = fm.pair_distances(pos) if d_followers is None or len(d_followers) != n - 1 else None
        if dd is None:
            dd = np.empty((n, n))
            dd[1:, 1:] = d_followers
            dd[0, :] = dd[:, 0] = np.linalg.norm(pos - pos[0], axis=1)
        dd = dd + np.diag(np.full(n, np.inf))
        i, j = np.unravel_index(int(np.argmin(dd)), dd.shape)
    a, b = sorted((sysids[i], sysids[j]))
    return float(np.linalg.norm(pos[i] - pos[j])), (a, b)


def _shape_error(slots, anchor, R, d):
    """Per follower: |R_i - the slot's R| or |nearest d_ij - the slot's nearest|, whichever is larger, m."""
    n = len(slots)
    Rn = np.linalg.norm(slots - anchor, axis=1)
    if n > 1:
        dn = fm.pair_distances(slots)
        np.fill_diagonal(dn, np.inf)
        dd = d + np.diag(np.full(n, np.inf))
        nn = np.abs(dd.min(axis=1) - dn.min(axis=1))
    else:
        nn = np.zeros(n)
    return np.maximum(np.abs(R - Rn), nn)


def read_csv(path: str) -> dict:
    """The CSV as {column: float array} (empty cells -> nan)."""
    with open(path, newline="", encoding="utf-8") as fh:
        r = csv.reader(fh)
        head = next(r)
        rows = list(r)
    cols = {}
    for j, h in enumerate(head):
        cols[h] = np.array([float(row[j]) if j < len(row) and row[j] != "" else np.nan for row in rows])
    return cols
