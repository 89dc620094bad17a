"""The flight-mode classes on their own: the fixed interface, explicit phases, a fresh state per entry.

Each runs on the real vehicle model in this process (no sockets), on sim time.
"""
from __future__ import annotations

import math

import pytest

from quadswarm.dialect import COPTER_MODES
from quadswarm.sitl.autopilot import AUTO, BRAKE, GUIDED, LAND, LOITER, RTL, Autopilot, MissionItem, Params, Result
from quadswarm.sitl.autopilot import mission_items as AM
from quadswarm.sitl.autopilot.modes import MODE_CLASSES, Auto, Brake, Guided, Land, Loiter, Rtl
from quadswarm.sitl.autopilot.modes.auto import ItemPhase, LandPhase
from quadswarm.sitl.autopilot.modes.base import Mode
from quadswarm.sitl.autopilot.modes.rtl import RtlPhase
from quadswarm.sitl.autopilot.modes.template import Template
from quadswarm.sitl.autopilot.scurve import stop_distance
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
    # the quickest jerk-limited stop from its own velocity and acceleration (WPNAV_ACCEL 2 m/s^2, PSC_JERK_XY
    # 5 m/s^3, released at half of it): v^2 / 2a, plus the ramps of the braking acceleration
    assert stop == pytest.approx(v.pos_ned[0] + stop_distance(speed, v.acc_ned[0], 2.0, 5.0, 2.5))
    assert speed * speed / 4.0 < stop - v.pos_ned[0] < speed * speed / 4.0 + speed * 2.0 / 5.0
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


def test_a_neighbour_inside_avd_dist_is_backed_off_from_in_every_mode():
    """A still neighbour 0.5 m east at the vehicle's height (AVD_DIST 1 m): each mode backs off to d,
    and none moves its own target, so the vehicle returns to it once the neighbour is gone."""
    for number in (GUIDED, LOITER, BRAKE, LAND):
        ap = airborne(3.0)
        assert ap.set_mode(number).ok
        here = ap.vehicle.pos_ned
        target_before = list(ap.core.target.pos_ned)
        for _ in range(int(4.0 / DT)):
            other = (here[0], here[1] + 0.5, ap.core.ref_pos_ned[2])
            ap.set_neighbours(1, [(2, other, (0.0, 0.0, 0.0), math.dist(ap.vehicle.pos_ned, other))])
            step(ap, DT)
        gap = math.dist(ap.vehicle.pos_ned[:2], other[:2])
        assert gap > 0.9, (number, gap)
        assert ap.core.target.pos_ned[1] == pytest.approx(target_before[1], abs=1e-9), number
        ap.set_neighbours(1, [])
        if number != LAND:
            step(ap, 6)
            assert abs(ap.vehicle.pos_ned[1] - target_before[1]) < 0.05, number


def _auto_to(ap, n):
    items = [MissionItem(0, 0, 16), MissionItem(1, 1, AM.NAV_WAYPOINT, x=n, y=0.0, z=-3.0)]
    assert ap.set_mission(items).ok
    return ap.set_mode(AUTO)


@pytest.mark.parametrize("how", ["guided", "auto", "rtl"])
def test_a_hovering_neighbour_on_the_way_is_passed_not_hit(how):
    """Flying 10 m north with a neighbour hovering half-way on the line: it brakes, steps right (east),
    passes at no less than AVD_DIST - 10 %, and arrives."""
    ap = airborne(3.0, RTL_ALT=0)
    if how == "rtl":                       # fly out first, then come home past the neighbour
        assert ap.set_guided_target(pos_ned=(10.0, 0.0, -3.0)).ok
        assert step(ap, 30, lambda ap: math.dist(ap.vehicle.pos_ned, (10.0, 0.0, -3.0)) < 0.05)
        goal = (0.0, 0.0, -3.0)
        assert ap.set_mode(RTL).ok
    else:
        goal = (10.0, 0.0, -3.0)
        assert (ap.set_guided_target(pos_ned=goal) if how == "guided" else _auto_to(ap, 10.0)).ok
    other = (5.0, 0.0, -3.0)
    closest, east = math.inf, 0.0
    for _ in range(int(30.0 / DT)):
        ap.set_neighbours(1, [(2, other, (0.0, 0.0, 0.0), math.dist(ap.vehicle.pos_ned, other))])
        step(ap, DT)
        closest = min(closest, math.dist(ap.vehicle.pos_ned, other))
        east = max(east, ap.vehicle.pos_ned[1]) if how != "rtl" else min(east, ap.vehicle.pos_ned[1])
        if math.dist(ap.vehicle.pos_ned[:2], goal[:2]) < 0.3:
            break
    assert closest >= 0.9, closest
    assert math.dist(ap.vehicle.pos_ned[:2], goal[:2]) < 0.3, ap.vehicle.pos_ned
    assert (east > 0.5) if how != "rtl" else (east < -0.5)      # north's right is east, south's is west


def test_avoidance_off_leaves_the_flight_untouched():
    ap = airborne(3.0, AVD_ENABLE=0)
    here = ap.vehicle.pos_ned
    ap.set_neighbours(1, [(2, (here[0], here[1] + 0.3, here[2]), (0, 0, 0), 0.3)])
    step(ap, 2)
    assert math.dist(ap.vehicle.pos_ned, here) < 0.01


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
