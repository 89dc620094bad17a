"""The end of a run: tables 6.1/6.2, settle and convergence times, the CSV, and the on-exit action.

Read from the run's Record (gcs.record), at the plan's waypoints (gcs.plan.TableWaypoints):
  - rows: R_i and d_ij, the mean over the last `table_window` s of each waypoint's dwell;
  - settle: each follower's time into `settle_band` of its slot (geometric) or shape, up to
    the end of the first dwell; convergence: the slowest follower's time until R_i and the
    nearest d_ij are within `converge_band` of the shape's;
  - leg_settle: after each later arrival, each follower's time until the shape is back in the band;
  - closest: the closest two vehicles (leader included) over the whole run, recorded every tick.
With more than LARGE_SWARM followers the tables give way to a summary per waypoint: the worst,
median and best R_i error and slot error, then the closest pair and the slowest settle.
At the end the vehicles hold their last setpoint in GUIDED, or get --on-exit land|rtl|brake.
"""
from __future__ import annotations

import enum
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from quadswarm.dialect import COPTER_MODES

from . import tables
from .choice import choice


class OnExit(enum.StrEnum):
    """--on-exit: what the vehicles are told when the service ends."""
    HOLD = "hold"             # nothing: they hold the last setpoint in GUIDED
    LAND = "land"
    RTL = "rtl"
    BRAKE = "brake"

    @property
    def mode(self) -> str | None:
        """The ArduCopter mode sent (a key of COPTER_MODES), None for HOLD."""
        return None if self is OnExit.HOLD else self.name

LARGE_SWARM = 8        # more followers than this: a summary instead of one column per follower
ACK_WAIT_S = 2.0       # wall


@dataclass(frozen=True)
class ReportConfig:
    """record : CSV path or None;  settle_band, converge_band : m;  table_window : s;
    on_exit : an OnExit;  tlog : telemetry log path (gcs.tlog) or None;
    record_keep : sim s of the record held in memory in a run with no end (gcs.record.Record.keep_s), 0: all."""

    record: str | None = None
    settle_band: float = 0.05
    converge_band: float = 0.01
    table_window: float = 1.0
    on_exit: OnExit = OnExit.HOLD
    tlog: str | None = None
    record_keep: float = 600.0

    def __post_init__(self):
        for flag, path in (("--record", self.record), ("--tlog", self.tlog)):
            if path is not None:
                _check_writable(flag, path)
        for name, v in (("--settle-band", self.settle_band), ("--converge-band", self.converge_band),
                        ("table window", self.table_window)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v:g}")
        if not (math.isfinite(self.record_keep) and self.record_keep >= 0):
            raise ValueError(f"--record-keep must be >= 0 s (0: hold all), got {self.record_keep:g}")
        object.__setattr__(self, "on_exit", choice(OnExit, self.on_exit, "--on-exit"))


def _check_writable(flag: str, path: str):
    """ValueError unless `path` names a file that can be written (its folder exists and is writable)."""
    folder = os.path.dirname(os.path.abspath(path))
    if not path or os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} is a folder, not a file")
    if not os.path.isdir(folder):
        raise ValueError(f"{flag} {path}: no folder {folder}")
    if not os.access(folder, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise ValueError(f"{flag} {path}: not writable")


@dataclass
class Summary:
    """rows : tables.waypoint_rows;  settle, settle_shape : {sysid: s};  convergence : s (nan: never);
    leg_settle : per later waypoint {sysid: s after the planned arrival};
    closest : (m, (sysid, sysid), s after the start) of the closest two vehicles over the run;
    held_from : s after the start of the first tick held when a bounded record (--record-keep) dropped the
    start, else nan: then only the dwells held are tabled, and no settle time is computed."""

    rows: list = field(default_factory=list)
    settle: dict = field(default_factory=dict)
    settle_shape: dict = field(default_factory=dict)
    convergence: float = math.nan
    leg_settle: list = field(default_factory=list)
    closest: tuple = (math.nan, (), math.nan)
    held_from: float = math.nan


def summarize(cfg: ReportConfig, record, plan) -> Summary:
    """The tables and settle times of a recorded run flown along `plan`."""
    if plan is None or not record.ticks:
        return Summary()
    wps = plan.table_waypoints(record)
    rows = tables.waypoint_rows(record, wps.points, wps.depart, cfg.table_window, wp_ids=wps.wp_ids)
    for r in rows:
        r["wp"] = wps.labels[r["wp"]]
    if record.dropped:          # the start is gone: settle times from it would be wrong, not merely short
        return Summary(rows, closest=record.closest_pair(), held_from=record.ticks[0].t)
    t_to = plan.first_dwell_end(record)
    settle = tables.settle_times(record, 0.0, t_to, cfg.settle_band, "err")
    settle_shape = tables.settle_times(record, 0.0, t_to, cfg.converge_band, "shape_err")
    vals = list(settle_shape.values())
    conv = max(vals) if vals and all(math.isfinite(v) for v in vals) else math.nan
    leg_settle = [tables.settle_times(record, a, d, cfg.converge_band, "shape_err") for a, d in plan.later_dwells()]
    return Summary(rows, settle, settle_shape, conv, leg_settle, record.closest_pair())


def format_summary(cfg: ReportConfig, s: Summary, method: str, slot_errors: bool) -> str:
    """The report's text: tables 6.1/6.2 and every follower's settle time, or for more than
    LARGE_SWARM followers the summary (worst / median / best, closest pair, slowest settle)."""
    large = max([len(s.settle)] + [len(r["followers"]) for r in s.rows]) > LARGE_SWARM
    settle_label = "settle time to the slot" if slot_errors else "settle time to the shape"
    fmt_settle = tables.format_slowest if large else tables.format_settle
    out = [tables.format_error_summary(s.rows, f" ({method})", slot_errors) if large
           else tables.format_tables(s.rows, f" ({method})")]
    if math.isfinite(s.held_from):
        out.append(f"(the record holds the run from {s.held_from:.1f} s, --record-keep: no settle times)")
        out.append(tables.format_closest(s.closest))
        return "\n".join(out)
    out += [fmt_settle(s.settle, cfg.settle_band, settle_label),
            f"convergence (every R_i and nearest d_ij within {cfg.converge_band * 100:g} cm of the shape): "
            + ("never" if not math.isfinite(s.convergence) else f"{s.convergence:.2f} s")]
    for k, st in enumerate(s.leg_settle, 1):
        out.append(f"  after leg {k}: " + fmt_settle(st, cfg.converge_band, "shape back"))
    out.append(tables.format_closest(s.closest))
    return "\n".join(out)


def format_ages(ages) -> str:
    a = np.array(ages) * 1000
    return (f"setpoints: {len(a)} from fresh positions, position age p50 {np.percentile(a, 50):.2f} ms, "
            f"p99 {np.percentile(a, 99):.2f} ms (wall)")


def on_exit(cfg: ReportConfig, hub, sysids, log):
    """Send the --on-exit mode to `sysids` and wait (wall) for their acks."""
    mode = cfg.on_exit.mode
    if mode is None:
        return
    for s in sysids:
        hub.vehicles[s].commands.set_mode(COPTER_MODES[mode])
    t_end = time.monotonic() + ACK_WAIT_S
    while time.monotonic() < t_end and any(v.commands.busy for v in hub.vehicles.values()):
        hub.poll(0.02)
    log(f"on exit: {mode} sent to {len(sysids)} vehicles")
