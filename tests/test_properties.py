"""Property-based tests (hypothesis): what must hold for every finite input, not just the ones we thought of.

- setpoint decoding (sitl/mavlink/setpoints.py, on a real in-process agent): finite fields never put a
  NaN into the target or the reference; a LOCAL_NED position inside the limits lands exactly;
- frame conversion (quadswarm/geodesy.py, gcs/frame_map.py): finite out, and there and back again;
- the formation math (formation/, gcs/slots.py): shapes and targets finite and rigid, potential-field
  commands finite, slot assignment a permutation;
- the repulsion (formation/avoidance.py, the potential field's, sitl/avoidance.py): it never attracts,
  and on-board braking never lets the closing speed exceed what it allows.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadswarm import formation as fm
from quadswarm.dialect import mavlink as M
from quadswarm.gcs.frame_map import FrameMap
from quadswarm.gcs.slots import Formation, ShapeConfig
from quadswarm.geodesy import ARDUPILOT, WGS84, Geodetic
from quadswarm.sitl import avoidance as onboard
from quadswarm.sitl.autopilot.control import POS_LIMIT_M
from quadswarm.sitl.mavlink.global_frames import global_to_local
from tests.agentproc import InProcessAgent

pytestmark = pytest.mark.fast
FAST = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def finite(lo=-1e6, hi=1e6, width=64):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, width=width)


def vec3(lo=-1e3, hi=1e3):
    return st.tuples(finite(lo, hi), finite(lo, hi), finite(lo, hi))


def all_finite(*xs) -> bool:
    return all(np.isfinite(np.asarray(x, dtype=float)).all() for x in xs)


# ---------------------------------------------------------------- setpoint decoding
_AGENT = None


def flying_agent() -> InProcessAgent:
    """One agent for every example (building one costs more than a thousand setpoints); it only
    ever gets setpoints, so whatever state they leave it in is a state a ground station could."""
    global _AGENT
    if _AGENT is None:
        a = InProcessAgent()
        a.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        a.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
        assert a.run_until(lambda a: abs(a.ap.vehicle.pos_ned[2] + 3.0) < 0.05, 30)
        _AGENT = a
    return _AGENT


def target_and_reference_finite(a: InProcessAgent) -> bool:
    core = a.ap.core
    tgt = core.target
    return all_finite(*tgt.pos_ned, *tgt.vel_ned, *tgt.acc_ned, tgt.yaw, tgt.yaw_rate,
                      *core.ref_pos_ned, *core.ref_vel_ned, *a.ap.vehicle.pos_ned)


MASKS = st.sampled_from([0b0000_1111_1111_1000, 0b0000_1001_1111_1000, 0b0000_1111_1100_0111,
                         0b0000_1111_1100_0000, 0b0000_1110_0000_0000, 0b0000_1110_0011_1111,
                         0b0000_0111_1111_1111, 0b0000_1111_1111_1110])
F32 = finite(-1e6, 1e6, width=32)


@FAST
@given(frame=st.sampled_from([M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                              M.MAV_FRAME_BODY_OFFSET_NED]), mask=MASKS, fields=st.lists(F32, min_size=11, max_size=11))
def test_a_local_setpoint_of_finite_fields_never_puts_a_nan_into_the_flight(frame, mask, fields):
    a = flying_agent()
    a.send("set_position_target_local_ned", 0, 1, 1, frame, mask, *fields)
    a.handle()
    a.wake()
    assert target_and_reference_finite(a)


@FAST
@given(x=finite(-POS_LIMIT_M / 2, POS_LIMIT_M / 2, 32), y=finite(-POS_LIMIT_M / 2, POS_LIMIT_M / 2, 32),
       z=finite(-9000, 0, 32))
def test_a_local_ned_position_setpoint_inside_the_limits_is_the_target_exactly(x, y, z):
    a = flying_agent()
    a.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000, x, y, z,
           0, 0, 0, 0, 0, 0, 0, 0)
    a.handle()
    assert a.ap.core.target.pos_ned == [float(np.float32(x)), float(np.float32(y)),
                                        min(float(np.float32(z)), a.ap.vehicle.ground_z)]


@FAST
@given(frame=st.sampled_from([M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL]),
       mask=MASKS, lat=st.integers(-2**31, 2**31 - 1), lon=st.integers(-2**31, 2**31 - 1),
       rest=st.lists(F32, min_size=9, max_size=9))
def test_a_global_setpoint_of_finite_fields_never_puts_a_nan_into_the_flight(frame, mask, lat, lon, rest):
    a = flying_agent()
    a.send("set_position_target_global_int", 0, 1, 1, frame, mask, lat, lon, *rest)
    a.handle()
    a.wake()
    assert target_and_reference_finite(a)


# ---------------------------------------------------------------- frame conversion
ORIGINS = st.builds(Geodetic, finite(-80, 80), finite(-180, 180), finite(-400, 8000))


@FAST
@given(model=st.sampled_from([ARDUPILOT, WGS84]), origin=ORIGINS, ned=vec3(-2e4, 2e4))
def test_ned_to_lat_lon_and_back_is_finite_and_lands_within_a_millimetre(model, origin, ned):
    geo = model.to_geodetic(ned, origin)
    assert all_finite(geo.lat, geo.lon, geo.alt)
    back = model.to_ned(geo, origin)
    assert all_finite(*back)
    assert math.dist(back, ned) < 1e-3


@FAST
@given(model=st.sampled_from([ARDUPILOT, WGS84]), vehicle=ORIGINS, d_n=finite(-2e3, 2e3),
       d_e=finite(-2e3, 2e3), d_alt=finite(-50, 50), pos=vec3(-500, 500), vel=vec3(-50, 50), yaw=finite(-4, 4))
def test_a_vehicle_frame_and_the_swarm_frame_convert_there_and_back(model, vehicle, d_n, d_e, d_alt, pos, vel, yaw):
    swarm = model.to_geodetic((d_n, d_e, -d_alt), vehicle)
    fr = FrameMap.between(vehicle, swarm, model)
    p = fr.to_swarm(pos)
    assert all_finite(p, fr.vec_to_swarm(vel), fr.yaw_to_swarm(yaw))
    assert np.allclose(fr.to_local(p), pos, atol=1e-3)
    assert np.allclose(fr.vec_to_local(fr.vec_to_swarm(vel)), vel, atol=1e-9)
    assert math.isclose(fr.yaw_to_local(fr.yaw_to_swarm(yaw)), yaw, abs_tol=1e-12)
    # a rotation: speeds are kept
    assert math.isclose(np.linalg.norm(fr.vec_to_swarm(vel)), np.linalg.norm(vel), rel_tol=1e-9, abs_tol=1e-9)


@FAST
@given(frame=st.sampled_from([M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                              M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT]), lat=finite(-89, 89), lon=finite(-180, 180),
       alt=finite(-1e4, 1e4))
def test_the_agents_global_to_local_is_finite_and_takes_altitude_as_its_frame_says(frame, lat, lon, alt):
    st_ = flying_agent().agent.state
    n, e, d = global_to_local(st_, lat, lon, alt, frame)
    assert all_finite(n, e, d)
    assert (n, e) == ARDUPILOT.to_ned(Geodetic(lat, lon, alt), st_.origin)[:2]
    relative = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert math.isclose(d, st_.home_ned[2] - alt if relative else st_.origin.alt - alt, abs_tol=1e-6)


# ---------------------------------------------------------------- formation math
SHAPES = st.sampled_from(fm.ShapeKind)


@FAST
@given(kind=SHAPES, n=st.integers(1, 30), size=finite(0.1, 50), angles=vec3(-math.pi, math.pi),
       locked=st.booleans(), leader=vec3(), leader_yaw=finite(-10, 10))
def test_shape_targets_are_finite_and_rigid(kind, n, size, angles, locked, leader, leader_yaw):
    if kind == "polygon" and n < 2:
        n = 2
    off = fm.make_shape(kind, n, size)
    spec = fm.ShapeSpec(off, *angles, heading_locked=locked)
    tg = spec.targets(leader, leader_yaw)
    assert tg.shape == (n, 3) and all_finite(tg)
    # a rotation moves no slot closer to or farther from the leader, nor from another slot
    assert np.allclose(np.linalg.norm(tg - np.asarray(leader), axis=1), np.linalg.norm(off, axis=1), atol=1e-6)
    assert np.allclose(np.linalg.norm(tg[:, None] - tg[None], axis=2), np.linalg.norm(off[:, None] - off[None], axis=2),
                       atol=1e-6)


@FAST
@given(n=st.integers(1, 12), data=st.data(), mode=st.sampled_from(fm.FieldMode))
def test_the_potential_field_command_is_finite_for_finite_states(n, data, mode):
    pos = np.array(data.draw(st.lists(vec3(-100, 100), min_size=n, max_size=n)))
    vel = np.array(data.draw(st.lists(vec3(-10, 10), min_size=n, max_size=n)))
    leader, leader_vel = data.draw(vec3(-100, 100)), data.draw(vec3(-10, 10))
    params = fm.PotentialParams(mode=mode)
    yaw = np.array(data.draw(st.lists(finite(-4, 4), min_size=n, max_size=n))) if mode == "3d_yaw" else None
    v = fm.potential_velocity(pos, vel, leader, leader_vel, params, yaw=yaw, leader_yaw=0.3)
    assert v.shape == (n, 3) and all_finite(v)
    # on top of the leader's velocity, the field's part is clipped to max_speed (in 2d: the horizontal
    # part, and the altitude hold on its own)
    rel = v - np.asarray(leader_vel)
    spatial = 2 if mode == "2d" else 3
    assert np.all(np.linalg.norm(rel[:, :spatial], axis=1) <= params.max_speed * (1 + 1e-9))
    assert np.all(np.abs(rel[:, 2]) <= params.max_speed * (1 + 1e-9))


@FAST
@given(n=st.integers(1, 15), extra=st.integers(0, 5), data=st.data())
def test_slot_assignment_is_a_permutation(n, extra, data):
    pos = data.draw(st.lists(vec3(-50, 50), min_size=n, max_size=n))
    slots = data.draw(st.lists(vec3(-50, 50), min_size=n + extra, max_size=n + extra))
    a = fm.assign_slots(pos, slots)
    assert len(set(a.tolist())) == n and all(0 <= s < n + extra for s in a)


class _Plan:
    def __init__(self, anchor, yaw):
        self.anchor_ned, self.yaw = np.asarray(anchor, float), yaw


class _Fleet:
    """What Formation.assign reads of a fleet snapshot: positions by row."""

    def __init__(self, sysids, pos):
        self.pos_ned = np.asarray(pos, float)
        self._row = {s: i for i, s in enumerate(sysids)}

    def rows(self, sysids):
        return [self._row[s] for s in sysids]


@FAST
@given(kind=st.sampled_from(["circle", "line", "wedge", "grid"]), n=st.integers(1, 12), data=st.data())
def test_the_service_gives_every_follower_its_own_slot(kind, n, data):
    sysids = data.draw(st.lists(st.integers(2, 250), min_size=n, max_size=n, unique=True))
    pos = data.draw(st.lists(vec3(-30, 30), min_size=n, max_size=n))
    f = Formation.assign(ShapeConfig(kind, 1.5), sysids, 0.0, _Fleet(sysids, pos),
                         _Plan(data.draw(vec3(-30, 30)), data.draw(finite(-4, 4))))
    assert sorted(f.slot_of.values()) == list(range(n)) and set(f.slot_of) == set(sysids)


# ---------------------------------------------------------------- repulsion never attracts
@FAST
@given(n=st.integers(2, 10), data=st.data(), d_safe=finite(0.1, 10), k=finite(0, 20))
def test_the_formation_repulsion_only_ever_pushes_apart(n, data, d_safe, k):
    pos = np.array(data.draw(st.lists(vec3(-5, 5), min_size=n, max_size=n)))
    pairs, f_on_i = fm.pair_repulsion(pos, d_safe, k)
    for (i, j), f in zip(pairs, f_on_i):
        away = pos[i] - pos[j]
        assert np.dot(f, away) >= -1e-12
        assert np.linalg.norm(f) <= k * d_safe + 1e-9
    total = fm.repulsion(pos, d_safe, k)
    assert all_finite(total)
    assert np.allclose(total.sum(axis=0), 0.0, atol=1e-9 * max(1.0, k * d_safe * n))   # action = reaction
    fp = fm.repulsive_force(pos, d_safe, k)
    assert all_finite(fp) and np.allclose(fp, total, atol=1e-9)


@FAST
@given(own=vec3(-5, 5), other=vec3(-5, 5), d=finite(0.1, 10), k=finite(0, 20))
def test_one_neighbour_is_only_ever_pushed_away_from(own, other, d, k):
    rep = fm.repulsion_from(own, [other], d, k)
    s = onboard.AvoidSettings(dist=d, k_rep=k)
    rep_onboard = onboard.repulsion(own, 1, [(2, other, (0, 0, 0), 0.0)], s)
    away = np.subtract(own, other)
    r = float(np.linalg.norm(away))
    for v in (rep, np.array(rep_onboard)):
        assert all_finite(v)
        if r > 1e-9:
            assert np.dot(v, away) >= -1e-12
            assert math.isclose(np.linalg.norm(v), k * max(d - r, 0.0), rel_tol=1e-9, abs_tol=1e-9)


@FAST
@given(own=vec3(-20, 20), other=vec3(-20, 20), vel=vec3(-10, 10), other_vel=vec3(-10, 10),
       s=st.builds(onboard.AvoidSettings, finite(0.1, 5), finite(0, 10), finite(0.1, 5), finite(0, 3)),
       goal=st.none() | vec3(-20, 20))
def test_onboard_braking_holds_the_closing_speed_to_what_stops_in_time(own, other, vel, other_vel, s, goal):
    (vx, vy, vz), withheld = onboard.limit_velocity(own, 1, vel, [(2, other, other_vel, 0.0)], s, goal)
    assert all_finite(vx, vy, vz, withheld) and withheld >= 0
    away = np.subtract(own, other)
    r = float(np.linalg.norm(away))
    if r < 1e-9:
        return
    u = away / r

    def closing(v):
        return -float(np.dot(np.subtract(v, other_vel), u))
    # the brake takes out exactly the excess along the line of centres; the sidestep is across it
    allowed = math.sqrt(2 * s.brake_accel * max(r - s.dist, 0.0))
    assert math.isclose(closing((vx, vy, vz)), min(closing(vel), allowed), abs_tol=1e-9 * (1 + s.sidestep) * 40)
