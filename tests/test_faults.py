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
from tests.agentproc import REPO, agent_cmd, start_agents, stop_process
from tests.test_gcs_service import wait_sim, wait_until

# a busy 2-core machine stalls a process for a tenth of a second now and then: at 10x that is a second of
# sim time, at 3x a third of one, which the 3 s / 5 s bounds below can carry
SPEED = 3
NOTICE_S = 3.0          # issue 9: a dead follower is noticed within this much sim time
REFORM_S = 5.0          # ... and the rest settle in the n-1 shape within this much after the notice
SETTLE_BAND_M = 0.05    # "settled": every follower within this of its slot


def _per_agent(starts):
    return {k: ["--start=" + ",".join(f"{v:g}" for v in s)] for k, s in starts.items()}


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


def test_follower_killed_is_noticed_reformed_and_rejoins_when_restarted():
    starts = {1: (0, 0, 0), 2: (-2, 2, 0), 3: (-2, -2, 0), 4: (2, 0, 0)}
    with start_agents(count=4, speedup=SPEED, per_agent_args=_per_agent(starts)) as fleet:
        cfg = Config(links=LinkConfig(count=4, base_port=fleet.base_port, speedup_hint=SPEED),
                     bringup=BringupConfig(start_timeout=30), shape=ShapeConfig(size=1.5),
                     plan=PlanConfig(waypoints=np.array([[0, 0, -2]], float), dwell=[600.0]),
                     run=RunConfig(quiet=True, max_wall=150))
        svc = FormationService(cfg)
        th, out = _run_in_thread(svc)
        try:
            deadline = time.monotonic() + 90
            wait_until(lambda: svc.started and len(svc.followers) == 3, deadline, "three followers")
            wait_sim(svc, 12.0, deadline)                     # formed: every follower on its slot
            t_kill = svc.now()
            fleet.procs[4].send_signal(signal.SIGKILL)
            fleet.procs[4].wait(5)
            wait_until(lambda: _event_time(svc, "lost", 4) is not None, deadline, "the loss to be noticed")
            t_notice = _event_time(svc, "lost", 4)
            assert svc.followers == (2, 3)
            wait_sim(svc, REFORM_S + 3.0, deadline)
            t_restart = svc.now()
            # the same agent again, on the ground where it started
            fleet.procs[4] = subprocess.Popen(
                agent_cmd("agent", "--sysid", "4", "--base-port", str(fleet.base_port), "--speedup", str(SPEED),
                          "--out", "none", "--zenoh-connect", "none", *_per_agent(starts)[4]),
                cwd=REPO, stdin=subprocess.DEVNULL)
            # an agent process starts in 2-6 s of wall time on a busy machine: 20-60 s of this sim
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
