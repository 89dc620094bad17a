"""Head-on orders from the service (issue 9): two followers pinned to each other's slots (--slots) fly
straight at each other; the service's own avoidance (gcs.law_avoid, --d-safe) keeps them at least
d_safe - 10 % apart, and they still end on their slots.

- the law alone, on synthetic snapshots of point masses that track their setpoints (fast);
- real agent processes (a `Swarm`) with their on-board avoidance off (AVD_ENABLE 0), so what
  keeps them apart is the service's, over MAVLink on loopback; assertions on sim time.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadswarm import formation as fm
from quadswarm.gcs.bringup import BringupConfig
from quadswarm.gcs.fleet import FleetSnapshot
from quadswarm.gcs.hub import LinkConfig
from quadswarm.gcs.law import LawInput, run_chain
from quadswarm.gcs.law_avoid import AvoidConfig
from quadswarm.gcs.laws import LawConfig, build_chain
from quadswarm.gcs.plan import PlanConfig, PlanSample
from quadswarm.gcs.service import Config, FormationService, RunConfig
from quadswarm.gcs.slots import Formation, ShapeConfig
from quadswarm.testing import Swarm
from tests.agentproc import Gcs
from tests.separation import assert_separated

D_SAFE = 1.0
ALT = 2.0
# two slots 3 m apart abreast, 2.5 m behind the leader: the swap's line passes 2 m from the leader
SLOTS_BODY = "-2 -1.5 0\n-2 1.5 0\n"
SWAP = ((2, 1), (3, 0))           # follower 2 stands under slot 0 and is sent to slot 1, 3 the other way


def _snapshot(pos, vel, t):
    n = len(pos)
    return FleetSnapshot(t, 1, tuple(range(1, n + 1)), np.ones(n, bool), pos.copy(), vel.copy(), np.zeros(n),
                         np.full(n, 4), np.ones(n, bool), np.ones(n, bool), np.ones(n, bool), np.full(n, t))


def _fly_points(shape, starts, avoid, seconds=25.0, dt=0.05, wn=2.0, thesis_only=False):
    """Leader (row 0, still) and followers as point masses whose acceleration tracks each setpoint
    (position, velocity and acceleration feed-forward) as a critically damped loop (wn 1/s), the
    measured state one setpoint period old; the chain is the service's (geometric, glide, avoidance),
    or with `thesis_only` its avoidance is the thesis's repulsion alone (formation.avoid).
    Returns (closest pair distance over the run, m; final positions; the Formation)."""
    pos = np.array(starts, float)
    vel = np.zeros_like(pos)
    anchor = pos[0]
    sample = PlanSample(anchor, np.zeros(3), np.zeros(3), anchor, 0.0, 0.0, 0, -1, True, True)
    chain = build_chain(LawConfig("geometric", avoid=avoid), dt)
    if thesis_only:
        chain[-1] = lambda inp, tg: tg.replace(pos_ned=fm.avoid(tg.pos_ned, inp.pos_ned, avoid.d_safe, avoid.k_avoid,
                                                                inp.leader_pos_ned.reshape(1, 3)))
    followers = tuple(range(2, len(pos) + 1))
    formation = Formation.assign(shape, followers, 0.0, _snapshot(pos, vel, 0.0), sample)
    closest = math.inf
    seen = (pos.copy(), vel.copy())
    for k in range(int(seconds / dt)):
        t = k * dt
        tg = run_chain(chain, LawInput.build(t, _snapshot(*seen, t), sample, formation))
        seen = (pos.copy(), vel.copy())
        acc = tg.acc_ned + 2 * wn * (tg.vel_ned - vel[1:]) + wn ** 2 * (tg.pos_ned - pos[1:])
        vel[1:] += acc * dt
        pos[1:] += vel[1:] * dt
        closest = min(closest, min(np.linalg.norm(pos[i] - pos[j]) for i in range(len(pos))
                                   for j in range(i + 1, len(pos))))
    return closest, pos, formation


@pytest.mark.fast
@pytest.mark.parametrize("offset", [0.0, 0.05])
def test_law_keeps_a_head_on_swap_apart_and_both_arrive(tmp_path, offset):
    """Exactly head-on (offset 0: nothing but the sidestep rule breaks the tie), and nearly. What the
    guard adds: with the thesis's repulsion alone (k_avoid 1) the same swap comes within 0.7 d_safe."""
    off = tmp_path / "slots.txt"
    off.write_text(SLOTS_BODY)
    shape = ShapeConfig(offsets_file=str(off), fixed_slots=SWAP)
    starts = [(0, 0, -ALT), (-2, -1.5, -ALT), (-2 + offset, 1.5, -ALT)]
    closest, pos, formation = _fly_points(shape, starts, AvoidConfig(d_safe=D_SAFE))
    assert formation.slot_of == {2: 1, 3: 0}
    assert closest >= 0.9 * D_SAFE, closest
    slots = formation.shape.targets(pos[0], 0.0)
    assert np.linalg.norm(pos[1] - slots[1]) < 0.02 and np.linalg.norm(pos[2] - slots[0]) < 0.02, pos
    bare, _, _ = _fly_points(shape, starts, AvoidConfig(d_safe=D_SAFE), thesis_only=True)
    assert bare < 0.7 * D_SAFE, bare


@pytest.mark.fast
def test_only_pairs_sent_head_on_are_guarded():
    """The guard watches pairs whose slots lie the other way round along the line between them; pairs
    that pass beside each other, or that the minimum-distance assignment gives slots in order, are not."""
    from types import SimpleNamespace
    from quadswarm.gcs.law_avoid import head_on_pairs
    pos = np.array([[0, 0, 0], [0, 3, 0], [3, 0, 0], [6, 0, 0]], float)
    slots = np.array([[0, 3, 0], [0, 0, 0], [0, 2.5, 0], [7, 0, 0]], float)
    f = SimpleNamespace(followers=(2, 3, 4, 5), pos_assigned=pos, slots_assigned=slots)
    # 2 and 3 swap straight along their line; 4 passes beside 2 (2.5 m off the line) to the far side
    assert head_on_pairs(f, 1.0) == [(2, 3)]


def test_agents_swapping_slots_keep_d_safe_with_onboard_avoidance_off(tmp_path):
    """The service steps with the agents (lockstep): its guard acts once per setpoint pass, 20 Hz of sim
    time, whatever loads the machine. Paced, a loaded two-core machine spaced the passes up to a second
    of sim time apart at speedup 3, and the pair's swing past each other once came within 0.48 m of the
    leader (0.80 m in lockstep before the guard kept clear of third vehicles)."""
    speed = 3
    off = tmp_path / "slots.txt"
    off.write_text(SLOTS_BODY)
    starts = [(0, 0, 0), (-2, -1.5, 0), (-2, 1.5, 0)]
    with Swarm(3, speedup=speed, layout=starts, params={"AVD_ENABLE": 0}, workdir=tmp_path / "quadswarm",
               lockstep=True, service_lockstep=True) as swarm:
        cfg = Config(links=LinkConfig(count=3, base_port=swarm.base_port, speedup_hint=speed),
                     bringup=BringupConfig(takeoff_alt=ALT, start_timeout=60),
                     shape=ShapeConfig(offsets_file=str(off), fixed_slots=SWAP),
                     law=LawConfig("geometric", avoid=AvoidConfig(d_safe=D_SAFE)),
                     plan=PlanConfig(waypoints=np.array([[0, 0, -ALT]], float), dwell=[15.0]),
                     run=RunConfig(quiet=True, max_wall=120, lockstep=swarm.board.path))
        svc = FormationService(cfg)
        res = svc.run()
        onboard = []
        for k in (2, 3):
            with Gcs(swarm[k].port, k) as g:
                onboard.append(g.param_get("AVD_ENABLE"))
    assert all(m is not None and m.param_value == 0 for m in onboard), onboard
    assert res.slots == {2: 1, 3: 0}, res.events
    rec = res.record
    d23 = rec.pair_series(2, 3)
    assert np.nanmin(d23) >= 0.9 * D_SAFE, np.nanmin(d23)
    # and from the leader, which only repels (thesis eqs 6.5-6.8): the pair swings round each other, one
    # of them towards it, and the guard keeps what it adds out of the leader's d_safe
    leader = min(np.nanmin(rec.series("R", s)) for s in (2, 3))
    assert leader >= 0.9 * D_SAFE, leader
    assert_separated(res)
    # they did swap: each ends on the other's side, the shape exact within the table's band
    row = res.rows[-1]
    assert np.allclose(row["R"], math.hypot(2, 1.5), atol=0.01), row["R"]
    last = rec.ticks[-1]
    assert last.pos[last.sysids.index(2)][1] > 1.4 and last.pos[last.sysids.index(3)][1] < -1.4, last.pos
    print(f"head-on swap on agents: closest {np.nanmin(d23):.3f} m (d_safe {D_SAFE} m), closest to the leader "
          f"{leader:.3f} m, "
          f"shape back within 1 cm {max(res.settle_shape.values()):.1f} s after the start")
