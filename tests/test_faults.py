"""Faults in the swarm (issue 9), each provoked on real agent processes over loopback:

- a follower SIGKILLed in flight: noticed within 3 s of sim time, the rest re-formed in the n-1
  shape within 5 s of sim time after the notice; restarted, it takes off again and gets a slot;
- the leader SIGKILLed: the followers hold, then the lowest remaining sysid is promoted after
  --leader-timeout and flies the rest of the path (or, --on-leader-loss land, the swarm lands);
- the formation service SIGKILLed mid-leg: on-board avoidance keeps every pair beyond AVD_DIST
  minus 10 % while they drift to a stop, each agent's GCS failsafe brakes (and lands after
  FS_GCS_HOLD), and a service started again takes the flying ones over without a take-off.

Times are sim times (the service's clock, or each agent's own Zenoh `t`); wall time only bounds waits.
"""
from __future__ import annotations

import json
import math
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from quadswarm.gcs.bringup import BringupConfig
from quadswarm.gcs.hub import LinkConfig
from quadswarm.gcs.membership import MembershipConfig
from quadswarm.gcs.plan import PlanConfig
from quadswarm.gcs.service import Config, FormationService, RunConfig
from quadswarm.gcs.slots import ShapeConfig
from quadswarm.testing import Swarm
from tests.agentproc import REPO, Gcs, agent_cmd, stop_process
from tests.test_gcs_service import wait_sim, wait_until

# a busy 2-core machine stalls a process for a tenth of a second now and then: at 10x that is a second of
# sim time, at 3x a third of one, which the 3 s / 5 s bounds below can carry
SPEED = 3
NOTICE_S = 3.0          # issue 9: a dead follower is noticed within this much sim time
REFORM_S = 5.0          # ... and the rest settle in the n-1 shape within this much after the notice
SETTLE_BAND_M = 0.05    # "settled": every follower within this of its slot


# four agents, the leader in the middle of the other three, flying the service's setpoints alone (no
# on-board avoidance): what re-forms them is the service
RING = pytest.mark.swarm(count=4, speedup=SPEED, layout=[(0, 0, 0), (-2, 2, 0), (-2, -2, 0), (2, 0, 0)],
                         params={"AVD_ENABLE": 0})


def _ring_config(swarm, plan: PlanConfig, **stages) -> Config:
    """The service flying those four in a 1.5 m ring along `plan` (other stages' configs by keyword)."""
    return Config(links=LinkConfig(count=4, base_port=swarm.base_port, speedup_hint=SPEED),
                  bringup=BringupConfig(start_timeout=30), shape=ShapeConfig(size=1.5), plan=plan,
                  run=RunConfig(quiet=True, max_wall=150), **stages)


def _run_in_thread(svc):
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("res", svc.run()), daemon=True)
    th.start()
    return th, out


def _event_time(svc, kind, sysid):
    return next((t for k, t, s in svc.members.events if k == kind and s == sysid), None)


def _settled_at(record, followers, t_from, t_to, band=SETTLE_BAND_M):
    """First record time (s after the start) from which every one of `followers` stays within `band`
    of its slot until t_to; None if never."""
    since = None
    for k in record.ticks:
        if not t_from <= k.t <= t_to:
            continue
        if k.followers == followers and np.all(k.err <= band):
            since = k.t if since is None else since
        else:
            since = None
    return since


@RING
def test_follower_killed_is_noticed_reformed_and_rejoins_when_restarted(swarm):
    svc = FormationService(_ring_config(swarm, PlanConfig(waypoints=np.array([[0, 0, -2]], float), dwell=[600.0])))
    th, out = _run_in_thread(svc)
    try:
        deadline = time.monotonic() + 90
        wait_until(lambda: svc.started and len(svc.followers) == 3, deadline, "three followers")
        wait_sim(svc, 12.0, deadline)                     # formed: every follower on its slot
        t_kill = svc.now()
        swarm.kill(4)
        wait_until(lambda: _event_time(svc, "lost", 4) is not None, deadline, "the loss to be noticed")
        t_notice = _event_time(svc, "lost", 4)
        assert svc.followers == (2, 3)
        wait_sim(svc, REFORM_S + 3.0, deadline)
        t_restart = svc.now()
        swarm.restart(4)                                  # the same agent again, on the ground where it started
        wait_until(lambda: svc.followers == (2, 3, 4), deadline + 30, "the restarted follower to rejoin")
        wait_sim(svc, 10.0, deadline + 30)
        svc.stop()
        th.join(30)
        assert not th.is_alive()
    finally:
        svc.stop()
        th.join(10)
    res = out["res"]
    notice = t_notice - t_kill
    assert 0 < notice <= NOTICE_S, notice
    t0 = res.t_start_sim
    reformed = _settled_at(res.record, (2, 3), t_notice - t0, t_restart - t0)
    assert reformed is not None, "never settled in the n-1 shape"
    reform = reformed - (t_notice - t0)
    trace = [(round(k.t - (t_notice - t0), 2), np.round(k.err, 3).tolist()) for k in res.record.ticks
             if t_notice - t0 <= k.t <= reformed][::10]
    assert reform <= REFORM_S, (reform, trace, [e for e in res.events if "formation:" in e])
    print(f"\nfollower lost: noticed {notice:.2f} s after the kill, n-1 shape (within {SETTLE_BAND_M * 100:g} cm) "
          f"{reform:.2f} s after the notice (sim)")
    # the restarted one came back from the ground through a take-off, and holds its slot at the end
    assert any("vehicle 4: back" in e for e in res.events) and any("vehicle 4: GUIDED, armed, takeoff" in e
                                                                   for e in res.events[10:]), res.events
    assert sorted(res.slots.values()) == [0, 1, 2]
    last = res.record.ticks[-1]
    assert last.followers == (2, 3, 4) and np.all(last.err <= SETTLE_BAND_M), last.err
    assert np.allclose(last.R, 1.5, atol=SETTLE_BAND_M), last.R


@pytest.mark.parametrize("action", ["promote", "land"])
@RING
def test_leader_killed_followers_hold_then_promote_or_land(action, swarm):
    goal = np.array([8.0, 0.0, -2.0])
    timeout = MembershipConfig().leader_timeout
    svc = FormationService(_ring_config(swarm, PlanConfig(waypoints=np.array([[0, 0, -2], goal]), dwell=[3.0, 8.0]),
                                        membership=MembershipConfig(on_leader_loss=action)))
    th, out = _run_in_thread(svc)
    try:
        deadline = time.monotonic() + 120
        wait_until(lambda: svc.started and len(svc.followers) == 3, deadline, "three followers")
        depart = svc.plan.path.depart[0]
        wait_until(lambda: svc.plan.path_time(svc.now()) > depart + 5.0, deadline, "mid-leg")
        t_kill = svc.now()
        progress_at_kill = svc.plan.path_time(t_kill)
        swarm.kill(1)
        th.join(120)
        assert not th.is_alive()
    finally:
        svc.stop()
        th.join(10)
    res = out["res"]
    ev = {k: (t, s) for k, t, s in svc.members.events}
    t_lost, lost = ev["leader lost"]
    assert lost == 1 and 0 < t_lost - t_kill <= NOTICE_S
    hold = svc.members.hold_targets()
    assert hold.sysids == (2, 3, 4)
    t0 = res.t_start_sim
    kind = "promoted" if action == "promote" else "land"
    t_act, who = ev[kind]
    assert timeout <= t_act - t_lost <= timeout + 0.2, (t_act, t_lost)
    # the followers held where they were when the loss was noticed. Flying at v they trail their
    # reference by 0.65 s x v (gcs.plan) and brake at 2 m/s^2 (WPNAV_ACCEL) from it, so they stop up to
    # 0.65 v + v^2 / 4 beyond (v from their positions at the notice); back within 10 cm 2.5 s after it
    ticks = [k for k in res.record.ticks if t_lost - t0 <= k.t <= t_act - t0]
    # v over the 0.1 s before the notice: after it they already brake, and a speed taken there was low
    before = [k for k in res.record.ticks if t_lost - t0 - 0.1 - 1e-9 <= k.t <= t_lost - t0]
    v = np.linalg.norm(before[-1].pos[1:] - before[0].pos[1:], axis=1) / (before[-1].t - before[0].t)
    stop = 0.65 * v + v ** 2 / 4 + 0.05
    worst = 0.0
    for k in ticks:
        off = np.linalg.norm(k.pos[1:] - hold.pos_ned, axis=1)
        assert np.all(off < (stop if k.t < t_lost - t0 + 2.5 else 0.1)), (k.t, off, v)
        worst = max(worst, off.max())
    said = (f"\nleader lost: noticed {t_lost - t_kill:.2f} s after the kill, followers held (at most "
            f"{worst:.2f} m off) for {t_act - t_lost:.2f} s, then {kind}")
    if action == "promote":
        assert who == 2                                   # the lowest remaining sysid
        assert svc.view.leader == 2 and res.followers == (3, 4)
        # the path's progress was kept: the plan stood still from the loss to the promotion
        assert svc.plan.paused_s == pytest.approx(t_act - t_lost, abs=1e-6)
        assert progress_at_kill < t_lost - svc.plan.t0 < progress_at_kill + NOTICE_S
        # and flown to its end by the new leader, the two others in the n-2 shape around it
        last = res.record.ticks[-1]
        assert last.leader == 2 and np.linalg.norm(last.pos[0] - goal) < 0.1, last.pos[0]
        assert np.allclose(last.R, 1.5, atol=SETTLE_BAND_M), last.R
        formed = _settled_at(res.record, (3, 4), t_act - t0, math.inf)
        print(said + f" (vehicle 2); 3 and 4 on their new slots {formed - (t_act - t0):.2f} s later (sim)")
    else:
        assert any("landing the swarm" in e for e in res.events)
        # the run ended on its own once every vehicle still heard had landed and disarmed
        f = svc.fleet
        rows = f.rows((2, 3, 4))
        assert not f.armed[rows].any() and np.all(np.abs(f.pos_ned[rows, 2]) < 0.05), f.pos_ned[rows]
        print(said + f"; every vehicle landed and disarmed {f.t - t_act:.1f} s later (sim)")


@pytest.mark.fast
def test_gcs_failsafe_7_with_hold_0_brakes_for_good_as_arducopter():
    from quadswarm.sitl.autopilot import BRAKE
    from tests.test_agent_autopilot import Sim
    s = Sim(FS_GCS_TIMEOUT=2, FS_GCS_HOLD=0)
    s.fly_to(3)
    s.p.set("FS_GCS_ENABLE", 7)
    s.ap.gcs_heartbeat()
    s.run(2.1)                                  # sim seconds: the failsafe counts sim time
    assert s.ap.failsafe and s.ap.mode.number == BRAKE
    s.run(120)
    assert s.ap.mode.number == BRAKE and s.v.armed and s.v.pos_ned[2] == pytest.approx(-3, abs=0.05)
    assert "GCS Failsafe: BRAKE" in s.texts() and not any("LAND in" in t for t in s.texts())


# The service-death scenario: a ring of RING_M around a leader flying at 1 m/s, tight enough that the
# agents' failsafes, braking a few hundredths of a second apart, bring neighbours within AVD_DIST (1 m).
# A vehicle whose neighbour ahead brakes closes on it until its own avoidance braking (AVD_BRAKE_ACC)
# has stopped it: v^2 / 2a, so the spacing must be AVD_DIST + v^2 / 2a for AVD_DIST to hold. With the
# default 1 m/s^2 that is 0.5 m: at 1.2 m the leader came to 0.86 m of the follower ahead of it
# (measured), inside AVD_DIST - 10 %; at 3 m/s^2 it is 0.17 m.
RING_M = 1.2
AVD_BRAKE_CMSS = 300


def _gcs(base, speed, *args):
    """`quadswarm gcs` as a process of its own; its output lines gather in the returned list."""
    proc = subprocess.Popen(agent_cmd("gcs", "--count", "4", "--base-port", str(base), "--speedup-hint", str(speed),
                                      "--shape", "circle", "--size", str(RING_M), "--max-speed", "1", *args),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL)
    lines: list = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True).start()
    return proc, lines


def _watcher(conf, swarm, speed):
    """A StateObserver (tests.zobserver) that also keeps, per agent and from every sample its own sim
    time `t`: the first t of each mode (and of "disarmed") and the lowest point (largest D) since `arm()`."""
    from tests.zobserver import StateObserver

    class Watch(StateObserver):
        def arm(self):
            with self.lock:
                self.first, self.low_d, self.trace = {}, {}, []

        def _on(self, sample):
            super()._on(sample)
            d = json.loads(sample.payload.to_bytes())
            with self.lock:
                s = d["sysid"]
                self.first.setdefault((s, d["mode"] if d["armed"] else "disarmed"), d["t"])
                self.low_d[s] = max(self.low_d.get(s, -math.inf), d["pos_ned"][2])
                self.trace.append((s, time.monotonic(), d["t"], d["pos_ned"], d["armed"]))

        def until(self, pred, timeout, what):
            self.wait(lambda o: pred({s: d for s, (_, d) in o.latest.items()}), timeout, what)

    w = Watch(conf, swarm, speed)
    w.arm()
    return w


def _closest_aligned(trace, speed):
    """The closest approach of two armed agents over `trace` [(sysid, wall s received, sim t, pos_ned, armed)]:
    (m, (sysid, sysid)).

    The agents' sim clocks count from their own starts, so samples are put on one time base by when
    they were sent: each agent's t - speed x wall arrival is largest for its promptest deliveries,
    and that offset turns its t into a sending instant (a sample delayed on a busy machine then
    counts where it was, not where it arrived). Positions are interpolated on a grid of 0.01 sim s."""
    series = {}
    for s, w, t, pos, armed in trace:
        series.setdefault(s, []).append((t, w, pos, armed))
    sent = {}
    for s, rows in series.items():
        rows.sort()
        c = max(t - speed * w for t, w, _, _ in rows)
        sent[s] = (np.array([(t - c) / speed for t, *_ in rows]), np.array([r[2] for r in rows]),
                   np.array([r[3] for r in rows]))
    lo = max(v[0][0] for v in sent.values())
    hi = min(v[0][-1] for v in sent.values())
    grid = np.arange(lo, hi, 0.01 / speed)
    at = {}
    for s, (ts, pos, armed) in sent.items():
        p = np.stack([np.interp(grid, ts, pos[:, i]) for i in range(3)], axis=1)
        a = armed[np.clip(np.searchsorted(ts, grid, side="right") - 1, 0, len(ts) - 1)]
        at[s] = (p, a)
    best = (math.inf, ())
    ids = sorted(at)
    for i, s in enumerate(ids):
        for o in ids[i + 1:]:
            d = np.linalg.norm(at[s][0] - at[o][0], axis=1)
            d[~(at[s][1] & at[o][1])] = math.inf
            if len(d) and d.min() < best[0]:
                best = (float(d.min()), (s, o))
    return best


def test_service_killed_mid_leg_agents_keep_apart_brake_land_and_a_new_service_takes_over(tmp_path):
    from tests.zobserver import client_config
    speed = 5
    BRAKE, LAND = "BRAKE", "LAND"                               # the Zenoh state names the mode
    # ArduCopter's default FS_GCS_TIMEOUT: 1 s of wall time at 5x, more than a busy machine stalls a process
    fs_timeout, short_hold, avd_dist = 5.0, 3.0, 1.0
    starts = [(0, 0), (-1.5, 1.5), (-1.5, -1.5), (1.5, 1.5)]
    params = {"FS_GCS_ENABLE": 7, "FS_GCS_TIMEOUT": fs_timeout, "FS_GCS_HOLD": 600, "AVD_DIST": avd_dist,
              "AVD_BRAKE_ACC": AVD_BRAKE_CMSS}
    procs = []
    with Swarm(4, speedup=speed, layout=starts, params=params, workdir=tmp_path / "quadswarm") as swarm:
        with Gcs(swarm[4].port, 4) as g:      # sysid 4 lands after a short brake; the others brake and hold
            assert g.param_set("FS_GCS_HOLD", short_hold).param_value == short_hold
        watch = obs = _watcher(client_config(swarm.router), swarm.name, speed)
        try:
            gcs1, out1 = _gcs(swarm.base_port, speed, "--path", "0,0,-2;10,0,-2", "--dwell", "2")
            procs.append(gcs1)
            # mid-leg: the leader 4 m along it at 1 m/s
            watch.until(lambda d: 1 in d and d[1]["pos_ned"][0] > 4.0 and math.hypot(*d[1]["vel_ned"][:2]) > 0.8,
                        120, "the leader mid-leg")
            assert gcs1.poll() is None
            with obs.lock:
                t_kill = {s: d["t"] for s, (_, d) in obs.latest.items()}
            watch.arm()
            obs.reset_closest()
            gcs1.send_signal(signal.SIGKILL)
            gcs1.wait(10)
            # every agent brakes on its own; 4 lands after its short hold and disarms; the others stop
            watch.until(lambda d: len(d) == 4 and ((4, "disarmed") in watch.first) and all(
                (s, BRAKE) in watch.first and math.hypot(*d[s]["vel_ned"]) < 0.05 for s in (1, 2, 3)),
                60, "brake, land and stop")
            with obs.lock:
                closest, pair = _closest_aligned(obs.trace, speed)
            brake = {s: watch.first[(s, BRAKE)] - t_kill[s] for s in range(1, 5)}
            land = watch.first[(4, LAND)] - watch.first[(4, BRAKE)]
            # a new service: the three still braked in the air are taken over, the landed one takes off again
            watch.arm()
            gcs2, out2 = _gcs(swarm.base_port, speed, "--path", "8,0,-2", "--dwell", "8")
            procs.append(gcs2)
            watch.until(lambda d: gcs2.poll() is not None, 150, "the new service's run")
            assert gcs2.returncode == 0, "".join(out2)
            with obs.lock:
                final = {s: d for s, (_, d) in obs.latest.items()}
            low = dict(watch.low_d)
        finally:
            for p in procs:
                stop_process(p, signal.SIGKILL)
            obs.close()
    # the GCS failsafe: brake FS_GCS_TIMEOUT s after the last GCS heartbeat, on each agent's own sim clock
    # (on wall time it would be 25 s of sim here). The service heartbeats once a sim second, checked on
    # each pass of its loop (a busy machine delays a pass by up to 0.1 wall s, 0.5 sim s), so the last one
    # went out up to 1.5 s before the kill; the agents' times at the kill are the last states the
    # observer had, up to 0.5 sim s old. 4 lands FS_GCS_HOLD s after its brake.
    assert all(fs_timeout - 1.5 <= b <= fs_timeout + 0.5 for b in brake.values()), brake
    assert land == pytest.approx(short_hold, abs=0.1), land
    # nobody closer than AVD_DIST - 10 % while they drifted to a stop
    assert closest >= 0.9 * avd_dist, (closest, pair)
    text2 = "".join(out2)
    for s in (1, 2, 3):
        assert f"vehicle {s}: already flying in GUIDED" in text2 and f"vehicle {s}: GUIDED, armed, takeoff" not in text2
        assert low[s] < -1.5, low                         # never near the ground: no new take-off
    assert "vehicle 4: GUIDED, armed, takeoff" in text2
    # re-formed around the leader at the new waypoint
    lead = np.array(final[1]["pos_ned"])
    assert np.linalg.norm(lead - [8, 0, -2]) < 0.1, lead
    R = [math.dist(final[s]["pos_ned"], lead) for s in (2, 3, 4)]
    assert np.allclose(R, RING_M, atol=SETTLE_BAND_M), R
    assert all(final[s]["armed"] for s in range(1, 5))
    print(f"\nservice killed mid-leg: closest pair {closest:.2f} m {pair} while drifting to a stop "
          f"(AVD_DIST {avd_dist:g} m); BRAKE {min(brake.values()):.2f}-{max(brake.values()):.2f} s after the kill, "
          f"LAND {land:.2f} s after BRAKE (sim); a new service took 1-3 over in flight and re-formed, R = "
          f"{', '.join(f'{r:.3f}' for r in R)} m")


@pytest.mark.fast
def test_a_ring_of_survivors_turns_to_move_them_least():
    """Three followers on a 1.5 m ring, one gone: the n-1 ring is turned so the two move least, and
    neither crosses near the leader (the unturned ring sends one 120 degrees round, 0.75 m from it)."""
    from quadswarm.gcs.membership import Membership
    from tests.test_gcs_laws import LEADER, circle_fleet, plan, snapshot
    fleet = circle_fleet()
    two = snapshot(fleet.pos_ned[:3])                         # sysids 1 (leader), 2, 3: 4 is gone
    members = Membership(MembershipConfig(), ShapeConfig(), None, None, None, lambda text: None)
    members.assign((2, 3), two, plan(), "left [4]", turn=False)
    plain = members.formation.slots_assigned
    members.assign((2, 3), two, plan(), "left [4]")
    turned = members.formation.slots_assigned
    moves = [np.linalg.norm(s - two.pos_ned[1:], axis=1) for s in (plain, turned)]
    assert moves[1].sum() < moves[0].sum() - 1.0, moves       # 1.5 m of moves instead of 4.1 m
    assert np.allclose(np.linalg.norm(turned - LEADER, axis=1), 1.5)           # the same ring
    # the straight glides to the turned slots keep a ring's chord away from the leader
    for p, s in zip(two.pos_ned[1:], turned):
        u = np.clip(np.dot(LEADER - p, s - p) / max(np.dot(s - p, s - p), 1e-12), 0, 1)
        assert np.linalg.norm(p + u * (s - p) - LEADER) > 1.25


@pytest.mark.fast
def test_a_paused_path_goes_on_where_it_stood():
    from quadswarm.gcs.plan import PathPlan
    from tests.test_gcs_laws import snapshot
    cfg = PlanConfig(waypoints=np.array([[0, 0, -2], [4, 0, -2]], float), dwell=[1.0])
    p = PathPlan(cfg, 10.0, np.array([0, 0, -2.0]), 0.0, log=lambda text: None)
    fleet = snapshot(np.array([[0, 0, -2.0]]))
    at = p.sample(14.0, fleet).pos_ned
    p.pause(14.0)
    assert np.allclose(p.sample(17.0, fleet).pos_ned, at) and p.end_time() == math.inf
    p.resume(19.0)
    assert np.allclose(p.sample(19.0, fleet).pos_ned, at)
    assert p.path_time(25.0) == pytest.approx(25.0 - 10.0 - 5.0)
    assert p.end_time() == pytest.approx(10.0 + 5.0 + p.path.duration)


@pytest.mark.parametrize("argv, needle", [
    (["--count", "4", "--on-leader-loss", "pray"], "invalid choice"),
    (["--count", "4", "--leader-timeout", "nan"], "--leader-timeout"),
    (["--count", "4", "--link-timeout", "0"], "--link-timeout"),
])
def test_fault_flags_one_line_exit_2(argv, needle):
    r = subprocess.run(agent_cmd("gcs", *argv), cwd=REPO, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) <= 2, r.stderr
