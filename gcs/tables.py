"""Tables 6.1 / 6.2 (R_i and d_ij at each leader waypoint) and settle times, from a Record.

A waypoint's values are the mean over the last `window` seconds of its dwell (sim time),
from measured positions: R_i = |p_i - p_leader|, d_ij = |p_i - p_j|; followers numbered
1..n in ascending sysid order.
"""
from __future__ import annotations

import math

import numpy as np

from quadswarm.formation import settle_time

from .laws import Method

# The thesis's tables (section 6.4), rows = leader positions (1,0,2) .. (5,0,2).
THESIS_R = {
    Method.POTENTIAL: [(1.5005, 1.5000, 1.5000), (1.4992, 1.4999, 1.4999), (1.5003, 1.5003, 1.5003),
                  (1.5015, 1.5014, 1.5015), (1.5024, 1.5022, 1.5022)],
    Method.GEOMETRIC: [(1.5000, 1.5000, 1.5000)] * 5,
}
THESIS_D = {
    Method.POTENTIAL: [(2.5984, 2.5984, 2.5983), (2.5970, 2.5970, 2.5983), (2.5978, 2.5978, 2.5979),
                  (2.5967, 2.5967, 2.5968), (2.5959, 2.5957, 2.5959)],
    Method.GEOMETRIC: [(2.5981, 2.5981, 2.5981)] * 5,
}
THESIS_LEADER = [(1, 0, 2), (2, 0, 2), (3, 0, 2), (4, 0, 2), (5, 0, 2)]


def waypoint_rows(record, waypoints, depart, window=1.0, wp_ids=None):
    """[{wp, leader_pos, followers, R: [..], d: {(a,b): ..}}] for every waypoint whose dwell was recorded.

    A tick counts for waypoint k when its `wp` is k (or wp_ids[k]) and it lies in the last
    `window` s before depart[k].
    """
    t = record.times()
    rows = []
    for k, (wp, td) in enumerate(zip(waypoints, depart)):
        want = k if wp_ids is None else wp_ids[k]
        sel = [n for n in np.flatnonzero((t > td - window - 1e-9) & (t <= td + 1e-9)) if record.ticks[n].wp == want]
        if not sel:
            continue
        fol = record.ticks[sel[-1]].followers
        sel = [n for n in sel if record.ticks[n].followers == fol]
        ticks = [record.ticks[n] for n in sel]
        R = np.mean([tk.R for tk in ticks], axis=0)
        D = np.mean([tk.d for tk in ticks], axis=0)
        lead = np.mean([tk.pos[0] for tk in ticks], axis=0)
        d = {(i, j): float(D[i, j]) for i in range(len(fol)) for j in range(i + 1, len(fol))}
        nan = np.full(len(fol), np.nan)
        R_err = np.mean([tk.R_err if tk.R_err is not None else nan for tk in ticks], axis=0)
        err = np.mean([tk.err for tk in ticks], axis=0)
        rows.append({"wp": k, "leader_plan": np.asarray(wp, float), "leader_pos": lead, "followers": fol,
                     "R": [float(x) for x in R], "d": d, "t": float(td),
                     "R_err": [float(x) for x in R_err], "err": [float(x) for x in err]})
    return rows


def settle_times(record, t_from, t_to, band=0.05, what="err"):
    """{follower sysid: settle time (s after t_from) into `band` m within [t_from, t_to]} (nan: never)."""
    t = record.times()
    sel = (t >= t_from - 1e-9) & (t <= t_to + 1e-9)
    out = {}
    for s in record.all_followers():
        e = record.series(what, s)[sel]
        ts = t[sel]
        ok = ~np.isnan(e)
        out[s] = max(0.0, settle_time(ts[ok], e[ok], band) - t_from) if ok.any() else float("nan")
    return out


def fmt_pos_alt(p_ned):
    """A NED position printed the thesis's way: (x, y, altitude)."""
    n, e, d = (float(v) for v in p_ned)
    return f"({n:g},{e:g},{-d:g})"


def format_tables(rows, title=""):
    """Text of tables 6.1 (R_i) and 6.2 (d_ij) for one run."""
    if not rows:
        return "(no waypoint reached: no table)\n"
    nf = max(len(r["followers"]) for r in rows)
    pairs = sorted({p for r in rows for p in r["d"]})
    out = []
    out.append(f"Table 6.1{title}: R_i, follower-to-leader distance (m) at each leader waypoint")
    out.append("leader waypoint   " + " ".join(f"{'R_' + str(i + 1):>8}" for i in range(nf)))
    for r in rows:
        out.append(f"{fmt_pos_alt(r['leader_plan']):<17} " + " ".join(f"{x:8.4f}" for x in r["R"]))
    out.append("")
    out.append(f"Table 6.2{title}: d_ij, follower-to-follower distance (m) at each leader waypoint")
    if len(pairs) > 15:
        out.append("leader waypoint      d_min    d_max")
        for r in rows:
            v = list(r["d"].values())
            out.append(f"{fmt_pos_alt(r['leader_plan']):<17} {min(v):8.4f} {max(v):8.4f}")
    else:
        out.append("leader waypoint   " + " ".join(f"{'d_%d,%d' % (a + 1, b + 1):>8}" for a, b in pairs))
        for r in rows:
            out.append(f"{fmt_pos_alt(r['leader_plan']):<17} "
                       + " ".join(f"{r['d'].get(p, math.nan):8.4f}" for p in pairs))
    return "\n".join(out) + "\n"


def format_settle(settle: dict, band: float, label="settle time"):
    parts = []
    for i, (s, v) in enumerate(sorted(settle.items())):
        txt = "never" if not math.isfinite(v) else ("0 s (in the band from the start)" if v == 0 else f"{v:.2f} s")
        parts.append(f"F{i + 1} (sysid {s}): " + txt)
    return f"{label} within {band * 100:g} cm: " + ", ".join(parts)


def format_error_summary(rows, title="", slot_errors=True):
    """For a large swarm: at each leader waypoint the worst, median and best follower by R_i error
    (|R_i - its slot's R|) and by slot error (distance to the slot; with slot_errors False, the shape
    error), m, each worst with its sysid."""
    if not rows:
        return "(no waypoint reached: no table)\n"
    nf = max(len(r["followers"]) for r in rows)
    what = "slot error" if slot_errors else "shape error"
    out = [f"Summary{title}: {nf} followers, errors at each leader waypoint (m; mean over the end of the dwell)",
           f"leader waypoint   {'R_i error: worst':>24} {'median':>8} {'best':>8} | {what + ': worst':>24} "
           f"{'median':>8} {'best':>8}"]
    for r in rows:
        line = f"{fmt_pos_alt(r['leader_plan']):<17} "
        for key in ("R_err", "err"):
            e = np.abs(np.array(r[key], float))
            if not np.isfinite(e).any():
                line += f"{'-':>24} {'-':>8} {'-':>8}"
            else:
                who = "(sysid %d) " % r["followers"][int(np.nanargmax(e))]
                line += f"{who:>15}{np.nanmax(e):9.4f} {np.nanmedian(e):8.4f} {np.nanmin(e):8.4f}"
            line += " | " if key == "R_err" else ""
        out.append(line)
    return "\n".join(out) + "\n"


def format_slowest(settle: dict, band: float, label="settle time"):
    """For a large swarm: the slowest follower's settle time (and how many settled)."""
    if not settle:
        return f"{label} within {band * 100:g} cm: no follower"
    done = {s: v for s, v in settle.items() if math.isfinite(v)}
    head = f"{label} within {band * 100:g} cm: {len(done)} of {len(settle)} followers"
    if len(done) < len(settle):
        never = sorted(s for s in settle if s not in done)
        return head + f"; never: sysids {never[:10]}" + (" ..." if len(never) > 10 else "")
    s = max(done, key=done.get)
    return head + f", slowest {done[s]:.2f} s (sysid {s}), median {np.median(list(done.values())):.2f} s"


def format_closest(closest) -> str:
    """The closest two vehicles over the run: (m, (sysid, sysid), s after the start)."""
    d, pair, t = closest
    if not pair:
        return "closest pair of vehicles over the run: (fewer than two vehicles)"
    return f"closest pair of vehicles over the run: {d:.3f} m (sysids {pair[0]} and {pair[1]}, at {t:.2f} s)"


def format_comparison(rows_by_method: dict, conv: dict, band_text: str) -> str:
    """Both methods' tables side by side with the thesis's values (3 followers, 5 waypoints)."""
    methods = [m for m in (Method.POTENTIAL, Method.GEOMETRIC) if m in rows_by_method]
    out = []
    for name, key, thesis, labels in (
            ("Table 6.1: R_i (m)", "R", THESIS_R, ["R_1", "R_2", "R_3"]),
            ("Table 6.2: d_ij (m)", "d", THESIS_D, ["d_1,2", "d_1,3", "d_2,3"])):
        out.append(name + " at each leader position — ours (measured) vs thesis")
        hdr = f"{'leader':<10}"
        for m in methods:
            hdr += f"| {m + ' ours':<26}| {m + ' thesis':<26}"
        out.append(hdr)
        sub = f"{'':<10}"
        for _ in methods:
            sub += "| " + " ".join(f"{x:>8}" for x in labels) + " " + "| " + " ".join(f"{x:>8}" for x in labels) + " "
        out.append(sub)
        nrows = max(len(rows_by_method[m]) for m in methods)
        for k in range(nrows):
            lp = THESIS_LEADER[k] if k < len(THESIS_LEADER) else None
            line = f"{str(lp).replace(' ', '') if lp else '':<10}"
            for m in methods:
                rows = rows_by_method[m]
                if k < len(rows):
                    vals = rows[k]["R"] if key == "R" else [rows[k]["d"].get(p, math.nan) for p in ((0, 1), (0, 2), (1, 2))]
                else:
                    vals = [math.nan] * 3
                vals = (list(vals) + [math.nan] * 3)[:3]
                th = thesis[m][k] if k < len(thesis[m]) else [math.nan] * 3
                line += "| " + " ".join(f"{v:8.4f}" for v in vals) + " | " + " ".join(f"{v:8.4f}" for v in th) + " "
            out.append(line)
        out.append("")
    out.append("ours: measured positions, mean over the last 1 s of the dwell at each waypoint; "
               "followers F1..F3 = sysids 2..4 at the thesis's initial positions")
    out.append(f"convergence time ({band_text}), from the formation start:")
    for m in methods:
        c = conv.get(m, math.nan)
        out.append(f"  {m:<10} {'never' if not math.isfinite(c) else f'{c:.2f} s'}")
    return "\n".join(out) + "\n"
