"""On-board avoidance between vehicles that all avoid: the real vehicle model and autopilot, in this
process, each hearing the others as the Zenoh plane delivers them (sampled at ZN_RATE, 50 ms old)."""
from __future__ import annotations

import math

import pytest

from quadswarm.sitl.autopilot import Autopilot, Params
from quadswarm.sitl.neighbours import NeighbourState, NeighbourTable
from quadswarm.sitl.state import LandedState
from quadswarm.sitl.vehicle import Vehicle

pytestmark = pytest.mark.fast

DT = 0.02
ZN_PERIOD = 0.05


def fly(starts, goals, alt=3.0, seconds=40.0, **params):
    """Take off at starts, then GUIDED to goals; returns (closest pair distance, worst miss at the end)."""
    aps = []
    for k, (n, e) in enumerate(starts, 1):
        p = Params()
        for name, v in params.items():
            assert p.set(name, v).ok
        ap = Autopilot(Vehicle(pos_ned=(n, e, 0.0)), p)
        assert ap.arm().ok and ap.takeoff(alt).ok
        aps.append(ap)
    tables = [NeighbourTable(k, 0.5) for k in range(1, len(aps) + 1)]
    t, next_pub, closest, sent = 0.0, 0.0, math.inf, False
    while t < seconds:
        if t >= next_pub:                  # every vehicle publishes; every other one hears it
            next_pub += ZN_PERIOD
            states = [NeighbourState(k, t, ap.vehicle.pos_ned, ap.vehicle.vel_ned, 0.0, True)
                      for k, ap in enumerate(aps, 1)]
            for table in tables:
                for s in states:
                    table.heard(s, t)
        for k, (ap, table) in enumerate(zip(aps, tables), 1):
            ap.set_neighbours(k, table.near(ap.vehicle.pos_ned, ap.params["ZN_RANGE"], t))
            ap.update(DT)
            ap.vehicle.advance(DT)
            ap.post()
        t += DT
        if not sent and all(ap.landed_state == LandedState.IN_AIR for ap in aps):
            for ap, (n, e) in zip(aps, goals):
                assert ap.set_guided_target(pos_ned=(n, e, -alt)).ok
            sent = True
        if sent:
            for i in range(len(aps)):
                for j in range(i + 1, len(aps)):
                    closest = min(closest, math.dist(aps[i].vehicle.pos_ned, aps[j].vehicle.pos_ned))
    miss = max(math.dist(ap.vehicle.pos_ned[:2], g) for ap, g in zip(aps, goals))
    return closest, miss


@pytest.mark.parametrize("apart", [8.0, 40.0])
def test_two_vehicles_swapping_places_pass_each_other(apart):
    """40 m apart they meet at WPNAV_SPEED (5 m/s each): ZN_RANGE 15 m sees each other in time."""
    closest, miss = fly([(0.0, 0.0), (apart, 0.0)], [(apart, 0.0), (0.0, 0.0)])
    assert closest >= 0.9, closest            # AVD_DIST - 10 %
    assert miss < 0.1, miss


def test_without_avoidance_the_same_swap_collides():
    closest, _ = fly([(0.0, 0.0), (8.0, 0.0)], [(8.0, 0.0), (0.0, 0.0)], AVD_ENABLE=0)
    assert closest < 0.3, closest


@pytest.mark.parametrize("out", [6.0, 20.0])
def test_four_vehicles_crossing_one_point_keep_apart_and_arrive(out):
    starts = [(-out, 0.0), (out, 0.0), (0.0, -out), (0.0, out)]
    goals = [(out, 0.0), (-out, 0.0), (0.0, out), (0.0, -out)]
    closest, miss = fly(starts, goals, seconds=60.0)
    assert closest >= 0.9, closest
    assert miss < 0.1, miss


def test_two_vehicles_sent_to_one_point_hold_apart_without_circling():
    closest, miss = fly([(0.0, 0.0), (4.0, 0.0)], [(2.0, 0.0), (2.0, 0.0)])
    assert closest >= 0.9, closest
    assert miss < 0.75, miss                  # each stops about d / 2 short of the shared point


def press_from_above(alt_goal, gap=0.6, seconds=15.0, **params):
    """One vehicle hovering at 2 m, then sent to alt_goal m, with a neighbour that stays `gap` m straight above
    it (one that does not give way, pressing down); the vehicle's lowest altitude (m above its ground)."""
    p = Params()
    for name, v in params.items():
        assert p.set(name, v).ok
    ap = Autopilot(Vehicle(pos_ned=(0.0, 0.0, 0.0)), p)
    assert ap.arm().ok and ap.takeoff(2.0).ok
    t, lowest, pressing = 0.0, math.inf, False
    while t < seconds + 20.0:
        pos = ap.vehicle.pos_ned
        if not pressing and ap.landed_state == LandedState.IN_AIR and -pos[2] > 1.95:
            assert ap.set_guided_target(pos_ned=(0.0, 0.0, -alt_goal)).ok
            pressing, t_end = True, t + seconds
        if pressing:
            above = NeighbourState(2, t, (pos[0], pos[1], pos[2] - gap), ap.vehicle.vel_ned, 0.0, True)
            ap.set_neighbours(1, [(2, above.pos_ned, above.vel_ned, gap)])
            lowest = min(lowest, -pos[2])
            if t >= t_end:
                break
        ap.update(DT)
        ap.vehicle.advance(DT)
        ap.post()
        t += DT
    return lowest


def test_a_neighbour_pressing_from_above_does_not_push_a_vehicle_below_avd_alt_min():
    """The repulsion of a neighbour above points down; below AVD_ALT_MIN the avoidance adds no descent."""
    assert press_from_above(2.0) >= 0.95            # AVD_ALT_MIN 1 m, less 5 cm of the reference's lag
    assert press_from_above(2.0, AVD_ALT_MIN=1.5) >= 1.45
    # its own target below the floor is still flown to, pressed or not
    assert press_from_above(0.5) == pytest.approx(0.5, abs=0.05)
