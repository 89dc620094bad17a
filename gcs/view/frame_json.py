"""A frame: one update of the page, the whole swarm in one JSON object (columns, not one object per vehicle).

    t          s since the formation started (sim time) of the positions
    leader     the leader's sysid
    ids        sysids of every vehicle shown, the order of the per-vehicle columns
    pos, tgt   flat [n0, e0, d0, n1, ...]: position and target, swarm NED m (null where unknown); the
               target is a follower's slot, the leader's planned position (live) or the setpoint last
               sent (replay: the record has no slots)
    mode       HEARTBEAT custom_mode (ArduCopter numbers; null in a replay)
    armed, alive   1 / 0 (alive: heard within the link timeout; null armed in a replay)
    batt       battery remaining, % (-1 unknown)
    mt         s since the start of the record tick the metrics below come from (the service's Recorder)
    fol        followers' sysids, the order of R and err
    R, err     each follower's distance to the leader and its slot (or shape) error, m
    dk, dv     d_ij: pair labels "a-b" and distances, m (all pairs up to 12 followers; beyond, each
               follower's nearest other follower, labelled by its sysid; replay beyond: "min")
    sep        the smallest distance between any two vehicles, leader included, m;  sep_pair  its two sysids
    path       the leader's waypoints [[n, e, d], ...] (null: none, as with a mission)

Numbers are rounded to the millimetre (times to 0.1 ms, as the CSV writes them): the page draws
metres, and it keeps the message small.
"""
from __future__ import annotations

import math
import re

import numpy as np

from ..record import MAX_PAIR_FOLLOWERS

DIGITS = 3
T_DIGITS = 4
# a replay is sent to the browser at once: every row of a short run, evenly spaced rows of a long one
MAX_REPLAY_FRAMES = 6000
MAX_REPLAY_BYTES = 25e6
BYTES_PER_VEHICLE = 80         # of a frame's JSON (measured: 20 kB for 250 vehicles)


def numbers(a) -> list:
    """A float array as a flat JSON-ready list, rounded to DIGITS, NaN -> None."""
    a = np.round(np.asarray(a, dtype=float).ravel(), DIGITS)
    out = a.tolist()
    if not np.isfinite(a).all():
        out = [x if math.isfinite(x) else None for x in out]
    return out


def _number(x, digits=DIGITS) -> float | None:
    return round(float(x), digits) if x is not None and math.isfinite(x) else None


def live_frame(fleet, svc) -> dict:
    """The frame of a pass of the service: `fleet` its snapshot, `svc` the FormationService (started).

    The service's loop may replace its Formation meanwhile (another thread): it is read once."""
    ids = fleet.sysids
    tgt = np.full((len(ids), 3), np.nan)
    plan, formation, links = svc.plan, svc.formation, svc.links
    sample = plan.sample(fleet.t, fleet)
    if fleet.leader in fleet:
        tgt[fleet.row(fleet.leader)] = sample.pos_ned
    fol_now = fleet.with_pos(formation.followers)
    if fol_now:
        tgt[fleet.rows(fol_now)] = formation.slots_ned(fol_now, sample)
    frame = {"t": _number(fleet.t - svc.t0, T_DIGITS), "leader": fleet.leader, "ids": list(ids),
             "pos": numbers(fleet.pos_ned), "tgt": numbers(tgt), "mode": fleet.mode.tolist(),
             "armed": fleet.armed.astype(int).tolist(), "alive": fleet.alive.astype(int).tolist(),
             "batt": [int(links[s].battery_remaining) for s in ids],
             "path": numbers(plan.path.waypoints) if hasattr(plan, "path") else None}
    ticks = svc.recorder.record.ticks
    frame.update(_metrics(ticks[-1]) if ticks else {"mt": None, "fol": [], "R": [], "err": [], "dk": [], "dv": [],
                                                    "sep": None, "sep_pair": []})
    return frame


def _metrics(tick) -> dict:
    """The service's own numbers of one record tick (gcs.record.Tick)."""
    fol, nf = tick.followers, len(tick.followers)
    if nf <= MAX_PAIR_FOLLOWERS:
        iu = np.triu_indices(nf, 1)
        dk = [f"{fol[i]}-{fol[j]}" for i, j in zip(*iu)]
        dv = tick.d[iu]
    else:
        dk = [str(s) for s in fol]
        dv = (tick.d + np.diag(np.full(nf, np.inf))).min(axis=1)
    return {"mt": _number(tick.t, T_DIGITS), "fol": list(fol), "R": numbers(tick.R), "err": numbers(tick.err), "dk": dk,
            "dv": numbers(dv), "sep": _number(tick.sep), "sep_pair": list(tick.sep_pair)}


def replay_frames(cols: dict, max_frames: int = MAX_REPLAY_FRAMES, max_bytes: float = MAX_REPLAY_BYTES) -> list:
    """The frames of a recorded run: `cols` is gcs.record.read_csv's {column: array}; at most
    `max_frames`, and about `max_bytes` of JSON, evenly spaced. ValueError if the columns are not a
    --record CSV's."""
    sysids = sorted(int(m.group(1)) for c in cols if (m := re.fullmatch(r"v(\d+)_n", c)))
    if "t" not in cols or "leader" not in cols or not sysids:
        raise ValueError("not a `quadswarm gcs --record` CSV (it needs the columns t, leader and v{K}_n)")
    fols = sorted(int(m.group(1)) for c in cols if (m := re.fullmatch(r"R_(\d+)", c)))
    pairs = [(int(m.group(1)), int(m.group(2))) for c in cols if (m := re.fullmatch(r"d_(\d+)_(\d+)", c))]
    n_rows = len(cols["t"])
    if n_rows == 0:
        raise ValueError("the record has no rows")
    max_frames = max(2, min(max_frames, int(max_bytes / (BYTES_PER_VEHICLE * len(sysids)))))
    rnd = {k: np.round(v, DIGITS) for k, v in cols.items()}
    pos = np.stack([np.stack([rnd[f"v{s}_{a}"] for a in "ned"], axis=1) for s in sysids], axis=1)   # (rows, n, 3)
    sp = np.stack([np.stack([rnd.get(f"v{s}_sp_{a}", np.full(n_rows, np.nan)) for a in "ned"], axis=1)
                   for s in sysids], axis=1)
    frames = []
    for i in np.unique(np.linspace(0, n_rows - 1, min(n_rows, max_frames)).round().astype(int)):
        present = np.isfinite(pos[i, :, 0])
        ids = [s for s, p in zip(sysids, present) if p]
        fol = [s for s in fols if math.isfinite(cols[f"R_{s}"][i])]
        have = [(a, b) for a, b in pairs if math.isfinite(cols[f"d_{a}_{b}"][i])]
        dk, dv = ([f"{a}-{b}" for a, b in have], [rnd[f"d_{a}_{b}"][i] for a, b in have]) if pairs else \
            (["min"], [rnd["d_min"][i]] if "d_min" in cols else [math.nan])
        t = _number(cols["t"][i], T_DIGITS)
        leader = cols["leader"][i]
        frames.append({"t": t, "leader": int(leader) if math.isfinite(leader) else None, "ids": ids,
                       "pos": numbers(pos[i, present]), "tgt": numbers(sp[i, present]), "mode": [None] * len(ids),
                       "armed": [None] * len(ids), "alive": [1] * len(ids), "batt": [-1] * len(ids), "path": None,
                       "mt": t, "fol": fol, "R": numbers([rnd[f"R_{s}"][i] for s in fol]),
                       "err": numbers([rnd[f"v{s}_err"][i] if f"v{s}_err" in cols else math.nan for s in fol]),
                       "dk": dk, "dv": numbers(dv),
                       "sep": _number(cols["sep_min"][i]) if "sep_min" in cols else None, "sep_pair": []})
    return frames
