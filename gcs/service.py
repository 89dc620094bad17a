"""`quadswarm gcs`: the formation service, a pipeline of stages on SIM time.

Each pass of the loop (`FormationService._loop`, one screen) runs the stages in order:

    hub.poll         MAVLink datagrams -> each vehicle's VehicleLink        (gcs.hub, gcs.vehicle_link)
    fleet view       the links -> a frozen FleetSnapshot; liveness here     (gcs.fleet)
    bring-up         new -> GUIDED -> armed -> TAKEOFF -> ready, per vehicle  (gcs.bringup)
    membership       who follows and leads, which slot each holds; a lost    (gcs.membership, gcs.slots)
                     leader: hold, then promote or land
    leader plan      the path or the mission -> one PlanSample               (gcs.plan, gcs.mission_plan)
    formation law    (t, snapshot, sample) -> Targets, a chain of laws       (gcs.laws, gcs.law_*)
    hold trim        each steered vehicle's hold offset removed, leader too  (gcs.law_trim)
    setpoint output  Targets -> SET_POSITION_TARGET_LOCAL_NED per vehicle    (gcs.setpoints)
    observers        the run record, a mission's progress                   (gcs.record, gcs.observer)

and at the end the report: tables 6.1/6.2, settle and convergence times, the CSV, the
on-exit action (gcs.report). Sim time is the leader's time_boot_ms as the hub's SimClock
reads it, so a swarm at --speedup 10 flies as at real time; only link matters (liveness,
command retries, the loop's pacing) run on the wall clock.
"""
from __future__ import annotations

import math
import signal
import sys
import threading
import time
from dataclasses import dataclass

from .bringup import Bringup, Phase
from .config import Config, RunConfig
from .fence import Fences
from .flags import config_from_argv
from .fleet import FleetView
from .hub import Hub
from .law import LawInput, run_chain
from .lockstep import BoardClock, ServiceBarrier
from .laws import Method, build_chain, build_trim
from .membership import Membership, SwarmState
from .mission_plan import MissionPlan
from .path import Path
from .plan import PathPlan
from .record import Record, Recorder
from .report import Summary, format_ages, format_summary, on_exit, summarize
from .setpoints import SetpointOutput
from .slots import Formation
from .view.observer import LiveView

__all__ = ["Config", "FormationService", "Result", "RunConfig", "main"]

NO_VEHICLE_S = 10.0       # wall s after --start-timeout with nobody heard: give up
# wall s of unbroken telemetry backlog (every poll ends on its drain budget) before the service warns
BACKLOG_WARN_S = 2.0


@dataclass
class Result:
    """What a run gives back: the record and the report (gcs.report.Summary's fields), the
    leader's path (None with a mission), the final slot assignment, the sim time of the start
    (s), the setpoints' position ages (wall s), the run's wall duration (s) and its events."""

    record: Record
    rows: list
    settle: dict
    settle_shape: dict
    convergence: float
    leg_settle: list
    path: Path | None
    formation: Formation
    t_start_sim: float
    setpoint_ages: list
    wall_elapsed: float
    events: list

    @property
    def followers(self) -> tuple:
        return self.formation.followers

    @property
    def slots(self) -> dict:
        return dict(self.formation.slot_of)


class FormationService:
    """Flies the vehicles of `cfg` in formation; `run()` until the plan ends, `stop()` from another thread.

    Public state, readable while it runs: `fleet` (the last FleetSnapshot), `formation`,
    `plan` (None until the start), `t0` (sim s of the start), `clock` / `now()` (sim time),
    `links` ({sysid: VehicleLink}), `setpoints`, `events`.
    """

    def __init__(self, cfg: Config, out=None, observers=()):
        self.cfg = cfg
        self.out = out if out is not None else sys.stdout
        self.events: list = []
        self.barrier = ServiceBarrier(cfg.run.lockstep) if cfg.run.lockstep else None
        self.hub = Hub.connect(cfg.links)
        if self.barrier is not None:
            self.hub.clock = BoardClock(cfg.links.speedup_hint)
        if cfg.report.tlog:
            self.hub.open_tlog(cfg.report.tlog)
        self.view = FleetView(self.hub, cfg.bringup.leader, cfg.bringup.link_timeout)
        self.bringup = Bringup(cfg.bringup, self.hub, cfg.bringup.expect or cfg.links.addressed, cfg.output.rate,
                               cfg.plan.mission is not None, self.log)
        self.fences = Fences(self.log)
        self.members = Membership(cfg.membership, cfg.shape, self.view, self.bringup, self.hub, self.log)
        self.hub.on_new_vehicle = self._new_vehicle
        self.laws = build_chain(cfg.law, 1.0 / cfg.output.rate)
        self.trim = build_trim(cfg.law)
        self.setpoints = SetpointOutput(cfg.output, self.hub)
        endless = cfg.run.duration == 0 and cfg.report.record_keep > 0
        self.recorder = Recorder(1.0 / cfg.output.rate, slot_errors=cfg.law.method == Method.GEOMETRIC,
                                 keep_s=cfg.report.record_keep if endless else None,
                                 spill=cfg.report.record is not None)
        self.observers = [self.recorder, *observers]
        self.fleet = None
        self.plan = None
        self.t0 = 0.0
        self._stop = threading.Event()
        self._plan_over = False
        self._last_pass = 0.0
        self._gap = cfg.run.pass_gap
        self._backlog_warned = False

    # ---- public ------------------------------------------------------------------
    @property
    def clock(self):
        return self.hub.clock

    def now(self) -> float:
        """Sim time, s."""
        return self.hub.clock.now()

    @property
    def started(self) -> bool:
        return self.plan is not None

    @property
    def formation(self):
        return self.members.formation

    @property
    def followers(self) -> tuple:
        return self.formation.followers

    @property
    def links(self) -> dict:
        return self.hub.vehicles

    def stop(self):
        """End the run at the next pass (thread-safe); run() then reports as usual."""
        self._stop.set()

    def log(self, text: str):
        self.events.append(text)
        if not self.cfg.run.quiet:
            print(text, file=self.out, flush=True)

    def run(self) -> Result:
        wall_start = time.monotonic()
        try:
            self._loop(wall_start)
        except KeyboardInterrupt:
            self.log("interrupted")
        finally:
            if self.barrier is not None:       # before the on-exit action, which waits on the vehicles
                self.barrier.leave()
        return self._finish(time.monotonic() - wall_start)

    # ---- the loop ------------------------------------------------------------------
    def _loop(self, wall_start):
        while not self._stop.is_set():
            wall = self._wait_for_traffic(wall_start)
            if wall is None:
                break
            self.fleet = fleet = self.view.snapshot(wall)
            self.bringup.step(fleet, wall, rejoin=self.members.state is not SwarmState.LANDING)
            if self.plan is None:
                if self.bringup.ready_to_start(fleet, wall):
                    self._start(fleet)
                elif not self.hub.vehicles and wall - wall_start > self.cfg.bringup.start_timeout + NO_VEHICLE_S:
                    self.log("no vehicle answered")
                    break
                continue
            t = fleet.t
            plan = self.plan.sample(t, fleet)
            state = self.members.step(fleet, self.plan, plan)
            if state is SwarmState.FLY and self.setpoints.due(fleet, self.followers, t, wall, self._gap):
                self._fly(t, fleet, plan)
            elif state is SwarmState.HOLD:
                hold = self.members.hold_targets()
                if self.setpoints.due(fleet, hold.sysids, t, wall, self._gap):
                    self.setpoints.send(t, fleet, plan, hold, False)
            for o in (self.plan, *self.observers):
                o.tick(t, fleet, self)
            if self._over(t) or self.members.landed(fleet):
                break

    def _wait_for_traffic(self, wall_start):
        """Pace the loop, then wait for datagrams; the wall time after, or None to stop (--max-wall)."""
        c = self.cfg.run
        wall = time.monotonic()
        if self.barrier is not None:
            return self._barrier_pass(wall_start, wall)
        # wake at most every pass_gap (and 4 times a setpoint period): datagrams that arrive meanwhile
        # are handled in one batch, since a wake-up costs more than a message
        self._gap = min(c.pass_gap, 0.25 / (self.cfg.output.rate * max(self.clock.rate, 1e-3)))
        if wall - self._last_pass < self._gap:
            time.sleep(self._gap - (wall - self._last_pass))
            wall = time.monotonic()
        self._last_pass = wall
        if c.max_wall is not None and wall - wall_start > c.max_wall:
            self.log(f"stopping: {c.max_wall:g} s wall limit")
            return None
        timeout = 0.05
        if self.plan is not None:
            timeout = min(timeout, max(0.0, self.clock.wall_at(self.recorder.next_tick, wall) - wall))
        self.hub.poll(timeout)
        wall = time.monotonic()
        self._watch_backlog(wall)
        return wall

    def _watch_backlog(self, wall):
        """Say once per episode when telemetry has queued up for BACKLOG_WARN_S of wall time: what the
        service reads is late, and a vehicle whose datagrams the full socket drops is soon taken for lost."""
        since = self.hub.backlog_since
        if since is None:
            if self._backlog_warned:
                self._backlog_warned = False
                self.log(f"telemetry caught up at sim {self.now():.2f} s")
            return
        if not self._backlog_warned and wall - since >= BACKLOG_WARN_S:
            self._backlog_warned = True
            text = (f"telemetry queued faster than it is read for {wall - since:.1f} s (sim {self.now():.2f} s): "
                    "this machine is too busy for the service; positions are late and links may time out")
            self.log(text)
            print(f"quadswarm gcs: warning: {text}", file=sys.stderr, flush=True)

    def _barrier_pass(self, wall_start, wall):
        """One wake-up of the swarm in lockstep (gcs.lockstep): release it, wait for it, read everything."""
        c, b = self.cfg.run, self.barrier
        self._gap = 0.0            # a pass per wake-up: each fresh position is used
        if c.max_wall is not None and wall - wall_start > c.max_wall:
            self.log(f"stopping: {c.max_wall:g} s wall limit")
            return None
        if b.release is None:
            try:
                t = b.join(self._stop)
            except ValueError as e:                # no board at that path
                self.log(str(e))
                print(f"quadswarm gcs: error: {e}", file=sys.stderr)
                return None
            if t is None:
                self.log(f"lockstep: no agent on the board {b.path}")
                return None
            self.log(f"lockstep: stepping with the swarm from sim {t:.2f} s")
        else:
            b.step()
        seen = len(b.changes)
        t = b.wait(self._stop)
        if t is None:
            return None
        for when, left, back in b.changes[seen:]:
            self.log(f"lockstep: sim {when:.2f} s: " + "; ".join(
                [f"vehicle(s) {left} out of the barrier (silent for {b.stall_s:g} wall s)"] * bool(left)
                + [f"vehicle(s) {back} back in it"] * bool(back)) + ": this run is not repeatable")
        self.hub.clock.set(t)
        self.hub.poll(0.0, budget=math.inf)
        return time.monotonic()

    def _start(self, fleet):
        c, lead = self.cfg, fleet.leader
        t0 = fleet.t
        if c.plan.mission:
            plan = MissionPlan(c.plan, t0, self.hub, self.hub.vehicles[lead], self.log)
            self.fleet = fleet = self.view.snapshot(time.monotonic())   # the upload took a while
        else:
            plan = PathPlan(c.plan, t0, fleet.leader_pos_ned, float(fleet.yaw[fleet.row(lead)]), self.log)
        self.t0, self.plan = t0, plan
        sample = plan.sample(fleet.t, fleet)
        self.members.assign([s for s in self.bringup.ready() if s != lead], fleet, sample, "start", turn=False)
        if why := self.fences.refuse(plan, self.formation, lead):
            self.log(f"path refused: {why}")
            print(f"quadswarm gcs: path refused: {why}", file=sys.stderr)      # --quiet or not: the run ends
            self.plan = None
            self.stop()
            return
        self.log(f"formation started at sim {t0:.2f} s: leader {lead}, method {c.law.method}, shape {c.shape.shape}, "
                 + plan.describe())
        for o in self.observers:
            o.start(self)
        t = self.now()
        self._fly(t, fleet, plan.sample(t, fleet), force=True)

    def _new_vehicle(self, link):
        self.bringup.add(link)
        self.fences.request(link)

    def _fly(self, t, fleet, plan, force=False):
        targets = run_chain(self.laws, LawInput.build(t, fleet, plan, self.formation, self.fences.ceilings()))
        lead_sp = plan.pos_ned
        if self.trim is not None:
            targets, lead_sp = self.trim(t, fleet, plan, targets)
        leader_ready = self.bringup.phase_of(fleet.leader) is Phase.READY
        self.setpoints.send(t, fleet, plan, targets, leader_ready, force, lead_sp)

    def _over(self, t) -> bool:
        """Has the run reached its end (the plan's, or --duration's)? Logs the plan's end once."""
        if not self._plan_over and t >= self.plan.end_time():
            self._plan_over = True
            self.log(f"{self.plan.name} flown at sim {t:.2f} s")
        d = self.cfg.run.duration
        if d is not None:
            return t >= (self.t0 + d if d > 0 else math.inf)
        return self._plan_over

    # ---- the end -------------------------------------------------------------------
    def _finish(self, wall_elapsed) -> Result:
        c = self.cfg
        for o in self.observers:
            o.finish(self)
        record = self.recorder.record
        summary = Summary()
        if self.plan is not None and record.ticks:
            summary = summarize(c.report, record, self.plan)
            if not c.run.quiet:
                print(format_summary(c.report, summary, c.law.method, c.law.method == Method.GEOMETRIC), file=self.out)
            if c.report.record:
                record.write_csv(c.report.record)
                self.log(f"recorded {len(record.ticks) + record.dropped} ticks to {c.report.record}")
        if self.setpoints.ages and not c.run.quiet:
            print(format_ages(self.setpoints.ages), file=self.out)
        on_exit(c.report, self.hub, self.bringup.ready(), self.log)
        self.hub.close()
        return Result(record, summary.rows, summary.settle, summary.settle_shape, summary.convergence,
                      summary.leg_settle, getattr(self.plan, "path", None), self.formation, self.t0,
                      self.setpoints.ages, wall_elapsed, self.events)


def main(argv=None) -> int:
    """`quadswarm gcs`: flags (or --config RUN.toml) -> a run; exit 2 on a user's mistake."""
    cfg = config_from_argv(argv)
    if isinstance(cfg, int):
        return cfg
    try:
        svc = FormationService(cfg, observers=[LiveView(cfg.run.view)] if cfg.run.view else [])
    except ValueError as exc:              # --lockstep: no such board
        print(f"quadswarm gcs: error: {exc}", file=sys.stderr)
        return 2
    # SIGTERM (a supervisor, `kill`) ends the run as Ctrl-C does: the report, --record and --on-exit still happen
    signal.signal(signal.SIGTERM, lambda *_: svc.stop())
    try:
        res = svc.run()
    except (RuntimeError, OSError) as exc:   # the vehicles refused (a mission upload), a log that cannot be written
        print(f"quadswarm gcs: {exc}", file=sys.stderr)
        return 1
    return 0 if res.record.ticks else 1
