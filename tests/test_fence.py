"""The geofence (FENCE_ENABLE, FENCE_RADIUS, FENCE_ALT_MAX, FENCE_ACTION), on the agent and in the service.

Agent side: a real agent in this process (tests.agentproc.InProcessAgent), sim time only. Targets beyond
the fence are refused with a STATUSTEXT (and a COMMAND_ACK for commands, a MISSION_ACK for missions);
a vehicle pushed out by a velocity setpoint breaches and FENCE_ACTION takes over.
Service side: gcs/fence.py reads each vehicle's FENCE_* parameters over the PARAM protocol and refuses
a path that would take any vehicle out of its fence.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadswarm.dialect import COPTER_MODES
from quadswarm.dialect import mavlink as M
from quadswarm.sitl.autopilot import Result
from tests.agentproc import InProcessAgent

ARM, TAKEOFF, REPOSITION = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_DO_REPOSITION
POS_MASK = 0b0000_1111_1111_1000
VEL_MASK = 0b0000_1111_1100_0111
RADIUS, ALT_MAX = 20.0, 10.0


def param_set(a: InProcessAgent, name: str, value: float) -> float:
    a.send("param_set", 1, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
    (pv,) = [m for m in a.handle() if m.get_type() == "PARAM_VALUE"]
    return pv.param_value


def fenced(action: int = 1, alt: float = 3.0) -> InProcessAgent:
    """Flying at alt m over home (the origin) with a 20 m circle and a 10 m ceiling."""
    a = InProcessAgent()
    for name, value in (("FENCE_ENABLE", 1), ("FENCE_RADIUS", RADIUS), ("FENCE_ALT_MAX", ALT_MAX),
                        ("FENCE_ACTION", action)):
        assert param_set(a, name, value) == value
    assert ack(a.command(ARM, 1), ARM).result == Result.ACCEPTED
    assert ack(a.command(TAKEOFF, 0, 0, 0, 0, 0, 0, alt), TAKEOFF).result == Result.ACCEPTED
    assert a.run_until(lambda a: abs(a.ap.vehicle.pos_ned[2] + alt) < 0.05, 30)
    a.wake(25)
    return a


def ack(msgs, command):
    (found,) = [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == command]
    return found


def texts(msgs) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def goto(a: InProcessAgent, n, e, d) -> list:
    a.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_MASK, n, e, d, 0, 0, 0, 0, 0, 0, 0, 0)
    return a.handle()


def fly_velocity(a: InProcessAgent, vel_ned) -> list:
    """A velocity setpoint that does not lapse (GUID_TIMEOUT 60 s) for the length of these tests."""
    assert param_set(a, "GUID_TIMEOUT", 60) == 60
    a.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_MASK, 0, 0, 0, *vel_ned,
           0, 0, 0, 0, 0)
    return a.handle()


# ---------------------------------------------------------------- parameters
@pytest.mark.fast
def test_fence_action_takes_rtl_or_land_and_refuses_the_rest_by_name():
    a = InProcessAgent()
    assert param_set(a, "FENCE_ACTION", 2) == 2
    for bad in (0, 3, 4, 5, 1.5):
        assert param_set(a, "FENCE_ACTION", bad) == 2
    assert "PARAM_SET refused: FENCE_ACTION: 1 RTL/2 LAND only" in a.texts()
    assert param_set(a, "FENCE_RADIUS", 1e6) == 300 and param_set(a, "FENCE_ENABLE", 2) == 0


# ---------------------------------------------------------------- refusals
@pytest.mark.fast
def test_targets_beyond_the_fence_are_refused_and_change_nothing():
    a = fenced()
    core = a.ap.core
    before = list(core.target.pos_ned)
    assert "Target beyond fence (circle, 5.0 m)" in texts(goto(a, 25, 0, -3))
    assert "Target beyond fence (altitude, 2.0 m)" in texts(goto(a, 0, 0, -12))
    assert core.target.pos_ned == before
    # DO_REPOSITION (COMMAND_INT, global): 30 m north of home is outside; the ACK says DENIED, a STATUSTEXT why
    lat = a.agent.state.origin.lat + 30 / 111_318.8
    a.send("command_int", 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, REPOSITION, 0, 0, -1, 0, 0, math.nan,
           int(lat * 1e7), int(a.agent.state.origin.lon * 1e7), 3.0)
    replies = a.handle()
    assert ack(replies, REPOSITION).result == Result.DENIED
    assert any(t.startswith("Target beyond fence (circle, 10.") for t in texts(replies))
    assert core.target.pos_ned == before
    # inside: flown there, and no breach on the way
    goto(a, 19, 0, -9)
    assert a.run_until(lambda a: math.dist(a.ap.vehicle.pos_ned, (19, 0, -9)) < 0.05, 30)
    assert a.ap.mode.number == COPTER_MODES["GUIDED"] and not a.ap.fence.active


@pytest.mark.fast
def test_a_takeoff_above_the_ceiling_is_refused():
    a = InProcessAgent()
    assert param_set(a, "FENCE_ENABLE", 1) == 1 and param_set(a, "FENCE_ALT_MAX", ALT_MAX) == ALT_MAX
    assert ack(a.command(ARM, 1), ARM).result == Result.ACCEPTED
    replies = a.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 12)
    assert ack(replies, TAKEOFF).result == Result.DENIED
    assert "Takeoff beyond fence (altitude, 2.0 m)" in texts(replies)


@pytest.mark.fast
def test_a_mission_with_a_waypoint_beyond_the_fence_is_refused_and_the_old_one_stays():
    a = fenced()
    items = [(0, 0, 0, 0), (1, 5, 0, -3), (2, 5, 25, -3)]      # seq, north, east, down (local NED)

    def upload(items):
        a.send("mission_count", 1, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
        replies = a.handle()
        for seq, n, e, d in items:
            a.send("mission_item_int", 1, 1, seq, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                   0, 0, 0, math.nan, int(n * 1e4), int(e * 1e4), d, M.MAV_MISSION_TYPE_MISSION)
            replies += a.handle()
        return replies
    replies = upload(items[:2])
    assert [m.type for m in replies if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_ACCEPTED]
    replies = upload(items)
    assert [m.type for m in replies if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_DENIED]
    assert "Mission refused: item 2 beyond fence (circle)" in texts(replies)
    assert len(a.ap.mission_items()) == 2


# ---------------------------------------------------------------- breaches
@pytest.mark.fast
def test_pushed_out_by_a_velocity_setpoint_it_breaches_and_returns_home_under_the_ceiling():
    a = fenced(action=1)
    fly_velocity(a, (3.0, 0.0, 0.0))
    assert a.run_until(lambda a: a.ap.fence.active, 30)
    assert "Fence breach: circle, RTL" in a.texts()
    assert a.ap.mode.number == COPTER_MODES["RTL"]
    # the brake out of 3 m/s at WPNAV_ACCEL 2 m/s^2 (v^2/2a = 2.25 m, plus the jerk ramps): within 4 m
    far, top = 0.0, 0.0

    def back_on_the_ground(a):
        nonlocal far, top
        p = a.ap.vehicle.pos_ned
        far, top = max(far, math.hypot(p[0], p[1])), max(top, -p[2])
        return not a.ap.armed
    assert a.run_until(back_on_the_ground, 120)
    assert RADIUS < far < RADIUS + 4.0, far
    # RTL_ALT is 15 m; the fence caps the return at FENCE_ALT_MAX - FENCE_MARGIN = 8 m
    assert 7.8 < top < 8.2, top
    assert math.hypot(*a.ap.vehicle.pos_ned[:2]) < 0.2
    assert "Fence breach cleared" in a.texts()


@pytest.mark.fast
def test_a_climb_through_the_ceiling_lands_with_fence_action_2():
    a = fenced(action=2)
    fly_velocity(a, (0.0, 0.0, -1.5))
    assert a.run_until(lambda a: a.ap.fence.active, 30)
    assert "Fence breach: altitude, LAND" in a.texts()
    assert a.ap.mode.number == COPTER_MODES["LAND"]
    top = 0.0

    def landed(a):
        nonlocal top
        top = max(top, -a.ap.vehicle.pos_ned[2])
        return not a.ap.armed
    assert a.run_until(landed, 60)
    # braking 1.5 m/s at WPNAV_ACCEL_Z 1 m/s^2 and PSC_JERK_Z 5 m/s^3: v^2/2a + v a/2j = 1.28 m, and the lag
    assert ALT_MAX < top < ALT_MAX + 1.5, top
    assert a.ap.vehicle.landed


@pytest.mark.fast
def test_flown_back_by_hand_after_a_breach_it_is_left_alone():
    a = fenced(action=2)
    fly_velocity(a, (3.0, 0.0, 0.0))
    assert a.run_until(lambda a: a.ap.fence.active, 30)
    assert a.ap.mode.number == COPTER_MODES["LAND"]
    a.wake(75)                                      # 3 s: LAND has braked the outward motion
    a.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_MODES["GUIDED"])
    assert a.ap.mode.number == COPTER_MODES["GUIDED"]
    assert not [t for t in texts(goto(a, 10, 0, -3)) if "fence" in t]     # back inside: a target it may fly
    assert a.run_until(lambda a: not a.ap.fence.active, 30)
    assert a.ap.mode.number == COPTER_MODES["GUIDED"]
    assert a.texts().count("Fence breach: circle, LAND") == 1


# ---------------------------------------------------------------- the formation service
def service_config(base_port: int, path, speed: int):
    from quadswarm.gcs.bringup import BringupConfig
    from quadswarm.gcs.hub import LinkConfig
    from quadswarm.gcs.plan import PlanConfig
    from quadswarm.gcs.service import Config, RunConfig
    from quadswarm.gcs.slots import ShapeConfig
    return Config(links=LinkConfig(count=3, base_port=base_port, speedup_hint=speed),
                  bringup=BringupConfig(takeoff_alt=2.0, start_timeout=60), shape=ShapeConfig("circle", size=1.5),
                  plan=PlanConfig(waypoints=np.array(path, float), dwell=[1.0], max_speed=2.0, max_accel=1.0),
                  run=RunConfig(quiet=True, duration=2.0, max_wall=90))


def test_the_service_reads_every_fence_and_refuses_a_path_that_takes_a_follower_out_of_its_own(tmp_path, capsys):
    """Three agents, 1 leading; 3's fence is a 6 m circle around its home (0, -2): the leader's path to
    (9, 0) puts 3's slot, whichever it gets (1.5 m from the leader), at least 7.5 m from it, so `quadswarm gcs` refuses the plan before anyone leaves the
    takeoff point (one line on stderr, exit 1). The same path with 3's fence at 30 m is flown."""
    from quadswarm.gcs import service
    from quadswarm.gcs.service import FormationService
    from quadswarm.testing import Swarm
    from tests.agentproc import Gcs
    speed = 20
    params = {"FENCE_ENABLE": 1, "FENCE_RADIUS": 30, "FENCE_ALT_MAX": 10, "AVD_ENABLE": 0}
    path = [[0, 0, -2], [9, 0, -2]]
    with Swarm(3, speedup=speed, layout=[(0, 0), (0, 2), (0, -2)], params=params, workdir=tmp_path / "quadswarm") as swarm:
        with Gcs(swarm[3].port, 3) as g:
            assert g.param_set("FENCE_RADIUS", 6).param_value == 6
        rc = service.main(["--count", "3", "--base-port", str(swarm.base_port), "--speedup-hint", str(speed),
                           "--takeoff-alt", "2", "--start-timeout", "60", "--shape", "circle", "--size", "1.5",
                           "--path", "0,0,-2;9,0,-2", "--dwell", "1", "--max-speed", "2", "--max-accel", "1",
                           "--duration", "2", "--max-wall", "90", "--quiet"])
        err = capsys.readouterr().err
        refused = [line for line in err.splitlines() if "path refused" in line]
        assert rc == 1 and len(refused) == 1, (rc, err[-2000:])
        assert refused[0].startswith("quadswarm gcs: path refused: vehicle 3 would fly to"), refused
        assert "FENCE_RADIUS 6 m from home [0.0, -2.0, 0.0]" in refused[0]
        with Gcs(swarm[3].port, 3) as g:
            assert g.param_set("FENCE_RADIUS", 30).param_value == 30
        svc = FormationService(service_config(swarm.base_port, path, speed))
        res = svc.run()
        assert not [e for e in res.events if e.startswith("path refused")], res.events
        # every ceiling known, in the swarm frame, CEILING_MARGIN_M under FENCE_ALT_MAX 10 m (the lift's limit)
        assert svc.fences.ceilings() == {k: pytest.approx(-9.5, abs=0.05) for k in (1, 2, 3)}
        assert res.record.ticks
        assert all(v.alive for v in swarm)
