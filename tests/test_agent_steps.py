"""Issue 10: the GUIDED step response of the S-curve shaping, and the acceleration feed-forward of setpoints.

From a 3 m hover, one position setpoint (1 m N, 2 m E) or a velocity command of (1, 2) m/s, on sim
time from the first setpoint: settling into a 2 % band <= 3.0 s, overshoot <= 2 %, peak tilt <= 20 deg,
altitude deviation <= 5 cm (tests/step_response.py measures; tests/bench_peer.py puts ArduCopter beside it).
"""
from __future__ import annotations

import math

import pytest

from quadswarm.dialect import mavlink as M
from quadswarm.gcs.path import SCurve
from quadswarm.sitl.autopilot.modes import guided
from tests.agentproc import InProcessAgent
from tests.step_response import MavVehicle, fly_step_in_process

ARM, TAKEOFF = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF
POS_VEL_ACC = 0b0000_1100_0000_0000          # position, velocity and acceleration used; yaw and yaw rate not
POS_VEL = POS_VEL_ACC | 0b1_1100_0000        # ... the acceleration ignored
VEL_ACC = POS_VEL_ACC | 0b111                # ... the position ignored
ACC_ONLY = POS_VEL_ACC | 0b11_1111           # position and velocity ignored


@pytest.mark.fast
@pytest.mark.parametrize("kind", ["position", "velocity"])
@pytest.mark.parametrize("wake_s", [0.04, 0.02])
def test_guided_step_meets_the_targets_in_process(kind, wake_s):
    figures = fly_step_in_process(kind, dt=wake_s)
    assert figures.failures() == [], figures.row()


@pytest.mark.fast
def test_longer_steps_do_not_overshoot_and_psc_jerk_xy_takes_effect():
    """The reference stops exactly on the target whatever the distance (here 1.1 m and 6.7 m, the
    longer one at WPNAV_SPEED); PSC_JERK_XY (m/s^3) sets how fast the tilt may build."""
    for step in ((0.5, 1.0), (3.0, 6.0)):
        f = fly_step_in_process("position", step_ne=step, record_s=10.0)
        assert f.overshoot < 0.005 and f.tilt_deg < 15.0 and f.alt_dev_m < 0.02, (step, f.row())
    default = fly_step_in_process("position")
    gentle = fly_step_in_process("position", PSC_JERK_XY=2.0)
    assert gentle.tilt_deg < default.tilt_deg - 1.0
    assert gentle.settle_s > default.settle_s + 0.2


def _flying(alt=3.0) -> InProcessAgent:
    a = InProcessAgent()
    assert [m.result for m in a.command(ARM, 1) if m.get_type() == "COMMAND_ACK"] == [0]
    assert [m.result for m in a.command(TAKEOFF, 0, 0, 0, 0, 0, 0, alt) if m.get_type() == "COMMAND_ACK"] == [0]
    assert a.run_until(lambda a: abs(a.ap.vehicle.pos_ned[2] + alt) < 0.02, 30)
    a.run_until(lambda a: False, 3.0)
    return a


def _setpoint(a: InProcessAgent, mask: int, pos=(0, 0, 0), vel=(0, 0, 0), acc=(0, 0, 0), frame=M.MAV_FRAME_LOCAL_NED):
    a.send("set_position_target_local_ned", 0, 1, 1, frame, mask, *pos, *vel, *acc, 0, 0)
    a.handle()


def _fly_planned_path(mask: int) -> float:
    """A ground station streams a planned path at 20 Hz: 0.8 m/s^2 north for 2.5 s from the hover, then
    2 m/s on; returns the vehicle's largest distance from the plan (m) once under way."""
    a = _flying()
    p0 = a.ap.vehicle.pos_ned
    acc, t_acc = 0.8, 2.5
    t0, worst, next_sp = a.agent.vehicle.t, 0.0, 0.0
    while a.agent.vehicle.t - t0 < 6.0:
        t = a.agent.vehicle.t - t0
        if t >= next_sp - 1e-9:
            next_sp += 0.05
            if t < t_acc:
                x, v, ac = 0.5 * acc * t * t, acc * t, acc
            else:
                x, v, ac = 0.5 * acc * t_acc ** 2 + acc * t_acc * (t - t_acc), acc * t_acc, 0.0
            _setpoint(a, mask, (p0[0] + x, p0[1], p0[2]), (v, 0.0, 0.0), (ac, 0.0, 0.0))
        a.wake()
        t = a.agent.vehicle.t - t0
        plan = 0.5 * acc * t * t if t < t_acc else 0.5 * acc * t_acc ** 2 + acc * t_acc * (t - t_acc)
        if t > 0.5:
            worst = max(worst, math.dist(a.ap.vehicle.pos_ned, (p0[0] + plan, p0[1], p0[2])))
    return worst


@pytest.mark.fast
def test_setpoint_acceleration_is_flown_as_feed_forward():
    """SET_POSITION_TARGET_LOCAL_NED with afx/afy/afz used (type_mask): the target moves along the planned
    path between setpoints, so the vehicle stays on the plan; ignoring them it trails each change of speed."""
    with_acc = _fly_planned_path(POS_VEL_ACC)
    without = _fly_planned_path(POS_VEL)
    assert with_acc < 0.04, with_acc                 # measured 1.7 cm (6.3 cm without)
    assert with_acc < 0.6 * without, (with_acc, without)


def _glide_overshoot(jerk: float, length: float = 0.74) -> float:
    """A ground station streams a rest-to-rest S-curve glide (1 m/s, 2 m/s^2, `jerk` m/s^3; the service's
    approach onto a slot) at 20 Hz as position, velocity and acceleration; how far past its end (m) the
    vehicle flies."""
    a = _flying()
    p0 = a.ap.vehicle.pos_ned
    prof = SCurve(length, 1.0, 2.0, jerk)
    t0, worst, next_sp = a.agent.vehicle.t, 0.0, 0.0
    while a.agent.vehicle.t - t0 < 6.0:
        t = a.agent.vehicle.t - t0
        if t >= next_sp - 1e-9:
            next_sp += 0.05
            s, v, ac = prof(t) if t < prof.duration else (length, 0.0, 0.0)
            _setpoint(a, POS_VEL_ACC, (p0[0] + s, p0[1], p0[2]), (v, 0.0, 0.0), (ac, 0.0, 0.0))
        a.wake()
        worst = max(worst, a.ap.vehicle.pos_ned[0] - p0[0] - length)
    return worst


@pytest.mark.fast
def test_a_streamed_glide_beyond_the_jerk_limit_does_not_fly_past_its_end():
    """Each point's new acceleration is passed on to the reference (control.PositionControl.carry), not
    left as a kick for the pursuit to brake: a 0.74 m glide at PSC_JERK_XY (5 m/s^3) overshot 0.64 m, at
    twice it 1.5 m, and in a formation's assembly that flew followers through the leader's place."""
    assert _glide_overshoot(5.0) < 0.03                 # measured 2.1 cm (72 cm before)
    assert _glide_overshoot(10.0) < 0.06                # measured 4.1 cm (1.50 m before)
    assert _glide_overshoot(3.0) < 0.01                 # within the limit: on its end (measured 7 mm; 11 mm before)


@pytest.mark.fast
def test_acceleration_with_velocity_alone_body_frame_and_refusals():
    a = _flying()
    core = a.ap.core
    _setpoint(a, VEL_ACC, vel=(0.5, 0.0, 0.0), acc=(0.5, 0.0, 0.0))
    assert core.target.vel_only and core.target.acc_ned == [0.5, 0.0, 0.0]
    a.run_until(lambda a: False, 1.0)
    assert core.target.vel_ned[0] == pytest.approx(1.0, abs=0.03)         # the command ramps at 0.5 m/s^2
    # an acceleration alone ramps the velocity flown now; in BODY_NED it is turned by the heading
    a.ap.core.target.yaw = a.ap.vehicle.euler[2]
    _setpoint(a, ACC_ONLY, acc=(0.0, 0.4, 0.0), frame=M.MAV_FRAME_BODY_NED)
    yaw = a.ap.vehicle.euler[2]
    assert core.target.acc_ned[:2] == pytest.approx([-0.4 * math.sin(yaw), 0.4 * math.cos(yaw)], abs=1e-6)
    assert core.target.vel_only
    before = list(core.target.vel_ned)
    a.run_until(lambda a: False, 0.5)
    assert core.target.vel_ned[1] - before[1] == pytest.approx(0.2 * math.cos(yaw), abs=0.03)
    # a non-finite or absurd acceleration changes nothing and says why
    target = (list(core.target.pos_ned), list(core.target.vel_ned), list(core.target.acc_ned))
    for bad in ((float("nan"), 0.0, 0.0), (0.0, 1e6, 0.0)):
        _setpoint(a, VEL_ACC, vel=(0.5, 0.0, 0.0), acc=bad)
    assert core.target.acc_ned == target[2]
    assert any("finite" in t for t in a.texts()) and any("acceleration out of range" in t for t in a.texts())
    # the stream stops: GUID_TIMEOUT later the vehicle brakes and holds (velocity and acceleration gone)
    a.run_until(lambda a: False, 3.5)
    assert core.target.vel_ned == [0.0, 0.0, 0.0] and core.target.acc_ned == [0.0, 0.0, 0.0]
    assert not core.target.vel_only


@pytest.mark.swarm(count=1, speedup=10)
def test_guided_step_on_an_agent_process_over_mavlink(swarm):
    """The same steps flown by a real agent process, commanded and measured over MAVLink (pymavlink:
    LOCAL_POSITION_NED and ATTITUDE at 25 Hz, time_boot_ms)."""
    v = MavVehicle(swarm[1].url)
    try:
        v.hover_at()
        pos = v.fly_step("position")
        assert pos.failures() == [], pos.row()
        vel = v.fly_step("velocity")
        assert vel.failures() == [], vel.row()
    finally:
        v.close()


def test_a_stalled_stream_of_trajectory_points_does_not_carry_the_target_away():
    # a ground station stalls after a trajectory point (position, velocity 0.2 m/s, acceleration 1 m/s^2
    # north): the point moves on with the acceleration for POINT_ACCEL_S (1 s) only, then at its velocity
    # (1.2 m/s), and GUID_TIMEOUT (3 s) after the setpoint it brakes to its stopping point: 0.7 + 2.4 m and
    # about 0.8 m of braking. Integrated for the 3 s the point would have gone 5.1 m before braking (7.5 m after).
    a = _flying()
    core = a.ap.core
    start = list(core.target.pos_ned)
    _setpoint(a, POS_VEL_ACC, pos=start, vel=(0.2, 0.0, 0.0), acc=(1.0, 0.0, 0.0))
    a.run_until(lambda a: False, 5.0)
    moved = core.target.pos_ned[0] - start[0]
    assert guided.POINT_ACCEL_S == 1.0 and 3.0 < moved < 4.5, moved
    assert core.target.vel_ned == [0.0, 0.0, 0.0] and core.target.acc_ned == [0.0, 0.0, 0.0]
