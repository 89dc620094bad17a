"""The flight-mode classes on their own: the fixed interface, explicit phases, a fresh state per entry.

Each runs on the real vehicle model in this process (no sockets), on sim time.
"""
from __future__ import annotations

import math

import pytest

from quadswarm.dialect import COPTER_MODES
from quadswarm.sitl.autopilot import AUTO, BRAKE, GUIDED, LAND, LOITER, RTL, Autopilot, MissionItem, Params, Result
from quadswarm.sitl.autopilot import mission as AM
from quadswarm.sitl.autopilot.modes import MODE_CLASSES, Auto, Brake, Guided, Land, Loiter, Rtl
from quadswarm.sitl.autopilot.modes.auto import ItemPhase, LandPhase
from quadswarm.sitl.autopilot.modes.base import Mode
from quadswarm.sitl.autopilot.modes.rtl import RtlPhase
from quadswarm.sitl.autopilot.modes.template import Template
from quadswarm.sitl.state import LandedState
from quadswarm.sitl.vehicle import Vehicle

pytestmark = pytest.mark.fast

DT = 0.02


def autopilot(start=(0.0, 0.0, 0.0), **params):
    p = Params()
    for k, v in params.items():
        assert p.set(k, v).ok, k
    return Autopilot(Vehicle(pos_ned=start), p)


def step(ap, seconds, until=None):
    for _ in range(int(round(seconds / DT))):
        ap.update(DT)
        ap.vehicle.advance(DT)
        ap.post()
        if until is not None and until(ap):
            return True
    return until is None


def airborne(alt=4.0, **params):
    ap = autopilot(**params)
    assert ap.arm().ok and ap.takeoff(alt).ok
    assert step(ap, 30, lambda ap: ap.landed_state == LandedState.IN_AIR and abs(ap.vehicle.pos_ned[2] + alt) < 0.05)
    step(ap, 1)
    return ap


def test_one_class_per_arducopter_mode():
    assert {n: c.name for n, c in MODE_CLASSES.items()} == {v: k for k, v in COPTER_MODES.items()}
    assert {c for c in MODE_CLASSES.values() if c.armable} == {Guided, Loiter, Brake, Auto}
    assert all(issubclass(c, Mode) for c in MODE_CLASSES.values())


def test_a_mode_switch_builds_a_fresh_mode_and_refusals_are_typed():
    ap = autopilot()
    guided = ap.mode
    assert isinstance(guided, Guided) and ap.set_mode(GUIDED).ok and ap.mode is guided   # same mode: no switch
    assert ap.set_mode(LOITER).ok and isinstance(ap.mode, Loiter)
    assert ap.set_mode(GUIDED).ok and ap.mode is not guided
    r = ap.set_mode(99)
    assert r.result is Result.DENIED and r.reason == "Mode 99 refused: not supported"
    r = ap.set_mode(AUTO)
    assert r.result is Result.DENIED and r.reason == "Mode AUTO refused: no mission" and isinstance(ap.mode, Guided)
    assert ap.set_mode(RTL).ok
    r = ap.arm()
    assert r.result is Result.DENIED and r.reason == "Arm: Mode RTL not armable" and not ap.armed


def test_guided_a_velocity_setpoint_lapses_after_guid_timeout():
    ap = airborne(GUID_TIMEOUT=1)
    assert ap.set_guided_target(vel_ned=(1.0, 0.0, 0.0)).ok
    assert ap.core.target.vel_only
    step(ap, 0.9)
    assert ap.core.target.vel_ned == [1.0, 0.0, 0.0]
    step(ap, 0.2)
    assert ap.core.target.vel_ned == [0.0, 0.0, 0.0]
    step(ap, 5)                                                   # it brakes and holds
    x = ap.vehicle.pos_ned[0]
    step(ap, 2)
    assert abs(ap.vehicle.pos_ned[0] - x) < 0.02 and abs(ap.vehicle.vel_ned[0]) < 0.02


def test_guided_heading_relative_and_absolute():
    ap = airborne()
    assert ap.set_heading(math.radians(30), relative=True, clockwise=True).ok
    assert ap.core.target.yaw == pytest.approx(math.radians(30))
    assert ap.set_heading(math.radians(10), relative=True, clockwise=False).ok
    assert ap.core.target.yaw == pytest.approx(math.radians(20))
    assert ap.set_heading(math.radians(-90)).ok and ap.core.target.yaw == pytest.approx(math.radians(-90))
    assert ap.set_mode(LOITER).ok
    r = ap.set_heading(0.0)
    assert r.result is Result.DENIED and "GUIDED" in r.reason


@pytest.mark.parametrize("number, cls", [(LOITER, Loiter), (BRAKE, Brake)])
def test_loiter_and_brake_stop_from_the_vehicles_own_motion(number, cls):
    ap = airborne()
    assert ap.set_guided_target(pos_ned=(30.0, 0.0, -4.0)).ok
    step(ap, 5)
    v = ap.vehicle
    speed = v.vel_ned[0]
    assert speed > 3.0
    assert ap.set_mode(number).ok and isinstance(ap.mode, cls)
    assert ap.core.ref_pos_ned == list(v.pos_ned)                      # the brake starts where it is
    stop = ap.core.target.pos_ned[0]
    assert stop == pytest.approx(v.pos_ned[0] + speed * speed / 4.0)   # v^2 / 2a at WPNAV_ACCEL 2 m/s^2
    step(ap, 10)
    assert abs(v.pos_ned[0] - stop) < 0.1 and abs(v.vel_ned[0]) < 0.05


def test_land_descends_and_its_touchdown_disarms():
    ap = airborne(3.0)
    assert ap.set_mode(LAND).ok and isinstance(ap.mode, Land) and ap.mode.landing
    step(ap, 0.1)
    assert ap.landed_state == LandedState.LANDING and ap.core.target.vel_ned == [0.0, 0.0, 0.5]
    assert step(ap, 30, lambda ap: not ap.armed)
    assert ap.landed_state == LandedState.ON_GROUND and abs(ap.vehicle.pos_ned[2]) < 0.02


def test_rtl_phases_in_order_then_fresh_on_reentry():
    ap = airborne(4.0, RTL_ALT=600, RTL_LOIT_TIME=500)
    assert ap.set_guided_target(pos_ned=(8.0, 0.0, -4.0)).ok
    step(ap, 8)
    assert ap.set_mode(RTL).ok and isinstance(ap.mode, Rtl)
    phases = [ap.mode.sequence.phase]
    while ap.armed and ap.vehicle.t < 120:
        step(ap, DT)
        if ap.armed and ap.mode.sequence.phase is not phases[-1]:
            phases.append(ap.mode.sequence.phase)
    assert phases == [RtlPhase.START, RtlPhase.CLIMB, RtlPhase.RETURN, RtlPhase.LOITER, RtlPhase.LAND]
    assert not ap.armed and abs(ap.vehicle.pos_ned[0]) < 0.15
    assert ap.set_mode(GUIDED).ok and ap.set_mode(RTL).ok
    assert ap.mode.sequence.phase is RtlPhase.START


def test_rtl_speed_is_rtls_own():
    ap = autopilot(RTL_SPEED=300, WPNAV_SPEED=500)
    assert ap.speed_h() == 5.0
    assert ap.set_mode(RTL).ok and ap.speed_h() == 3.0
    assert ap.change_speed(2.0).ok and ap.speed_h() == 2.0       # DO_CHANGE_SPEED wins until the next mode


def test_auto_item_phases_and_a_located_landing():
    ap = autopilot()
    items = [MissionItem(0, 0, 16), MissionItem(1, 1, AM.NAV_TAKEOFF, z=-3.0),
             MissionItem(2, 1, AM.NAV_WAYPOINT, param1=1.0, x=3.0, y=0.0, z=-3.0),
             MissionItem(3, 1, AM.NAV_LAND, x=3.0, y=3.0, z=0.0)]
    assert ap.set_mission(items).ok and ap.set_mode(AUTO).ok
    auto = ap.mode
    assert isinstance(auto, Auto) and auto.phase is ItemPhase.IDLE
    assert ap.arm().ok and auto.phase is ItemPhase.FLY and auto.item is items[1]
    seen = []
    land_phases = []
    while ap.armed and ap.vehicle.t < 90:
        step(ap, DT)
        if (auto.item.seq, auto.phase) not in seen:
            seen.append((auto.item.seq, auto.phase))
        if auto.leg is not None and auto.leg.phase not in land_phases:
            land_phases.append(auto.leg.phase)
    assert seen == [(1, ItemPhase.FLY), (2, ItemPhase.FLY), (2, ItemPhase.HOLD), (3, ItemPhase.FLY),
                    (3, ItemPhase.DONE)]
    assert land_phases == [LandPhase.APPROACH, LandPhase.DESCEND]
    assert ap.mission.done and abs(ap.vehicle.pos_ned[1] - 3.0) < 2.0
    events = [(k.value, s) for k, s in ap.pop_mission_events()]
    assert [s for k, s in events if k == "reached"] == [1, 2, 3]


def test_auto_keeps_flying_the_item_in_progress_when_the_mission_is_replaced():
    ap = autopilot()
    wp = MissionItem(2, 1, AM.NAV_WAYPOINT, x=6.0, y=0.0, z=-3.0)
    items = [MissionItem(0, 0, 16), MissionItem(1, 1, AM.NAV_TAKEOFF, z=-3.0), wp]
    assert ap.set_mission(items).ok and ap.set_mode(AUTO).ok and ap.arm().ok
    assert step(ap, 20, lambda ap: ap.mode.item is wp)
    other = MissionItem(2, 1, AM.NAV_LOITER_UNLIM, x=0.0, y=6.0, z=-3.0)
    assert ap.set_mission(items[:2] + [other, MissionItem(3, 1, AM.NAV_WAYPOINT, x=0.0, y=-6.0, z=-3.0)]).ok
    assert ap.mode.item is wp and ap.core.target.pos_ned[:2] == [6.0, 0.0]
    assert step(ap, 30, lambda ap: ap.mission.current == 3)
    assert ap.core.target.pos_ned[:2] == [0.0, -6.0]


def test_auto_without_flyable_items_is_refused():
    ap = autopilot()
    assert ap.set_mission([MissionItem(0, 0, 16), MissionItem(1, 2, AM.DO_CHANGE_SPEED, param2=3.0)]).ok
    r = ap.set_mode(AUTO)
    assert r.result is Result.DENIED and r.reason == "Mode AUTO refused: no mission"


def test_the_external_velocity_pushes_whatever_target_a_mode_flies():
    for number in (GUIDED, LOITER, BRAKE):
        ap = airborne(3.0)
        assert ap.set_mode(number).ok
        before = list(ap.core.target.pos_ned)
        ap.external_vel_ned = (0.0, 0.5, 0.0)
        step(ap, 2)
        assert ap.core.target.pos_ned[1] - before[1] == pytest.approx(1.0, abs=1e-6), number
    ap = airborne(3.0)
    assert ap.set_mode(LAND).ok
    ap.external_vel_ned = (0.0, 0.5, 0.0)
    step(ap, 2)
    assert abs(ap.core.target.pos_ned[1]) < 1e-6                 # never while landing


def test_a_mode_from_the_template_plugs_in(monkeypatch):
    monkeypatch.setitem(MODE_CLASSES, Template.number, Template)
    ap = airborne(3.0)
    assert ap.set_guided_target(pos_ned=(5.0, 0.0, -3.0)).ok
    step(ap, 2)
    assert ap.set_mode(Template.number).ok and isinstance(ap.mode, Template)
    assert ap.pop_messages()[-1] == (5, "Mode TEMPLATE")
    hold = list(ap.core.target.pos_ned)
    step(ap, 8)
    assert abs(ap.vehicle.vel_ned[0]) < 0.05 and abs(ap.vehicle.pos_ned[0] - hold[0]) < 0.1
