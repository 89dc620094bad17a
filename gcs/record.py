"""In-memory run record and its CSV form (`quadswarm gcs --record run.csv`).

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

Vehicles absent at a tick (not yet joined, lost) have empty cells.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field

import numpy as np

MAX_PAIR_FOLLOWERS = 12


@dataclass
class Tick:
    t: float
    wp: int
    leg: int
    leader: int
    sysids: tuple            # every vehicle in the record at this tick (leader first)
    pos: np.ndarray          # (m, 3)
    sp: np.ndarray           # (m, 3), nan where no setpoint yet
    followers: tuple         # follower sysids, ascending
    err: np.ndarray          # (nf,) slot / shape error per follower
    shape_err: np.ndarray    # (nf,) shape error per follower
    R: np.ndarray            # (nf,)
    d: np.ndarray            # (nf, nf)


@dataclass
class Record:
    ticks: list = field(default_factory=list)

    def add(self, tick: Tick):
        self.ticks.append(tick)

    def times(self) -> np.ndarray:
        return np.array([k.t for k in self.ticks])

    def all_sysids(self) -> list:
        s = set()
        for k in self.ticks:
            s.update(k.sysids)
        return sorted(s)

    def all_followers(self) -> list:
        s = set()
        for k in self.ticks:
            s.update(k.followers)
        return sorted(s)

    def series(self, what: str, sysid: int) -> np.ndarray:
        """err / shape_err / R time series of one follower (nan where absent)."""
        out = np.full(len(self.ticks), np.nan)
        for n, k in enumerate(self.ticks):
            if sysid in k.followers:
                out[n] = getattr(k, what)[k.followers.index(sysid)]
        return out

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
        head += [f"v{s}_err" for s in fol] + [f"R_{s}" for s in fol] + [f"d_{a}_{b}" for a, b in pairs] + ["d_min"]

        def f(x):
            return "" if x is None or not math.isfinite(x) else f"{x:.6f}"

        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            for k in self.ticks:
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
                for a, b in pairs:
                    row.append(f(k.d[fidx[a], fidx[b]]) if a in fidx and b in fidx else "")
                nf = len(k.followers)
                dmin = np.min(k.d[np.triu_indices(nf, 1)]) if nf > 1 else float("nan")
                row.append(f(float(dmin)))
                w.writerow(row)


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
