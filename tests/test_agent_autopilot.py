"""The autopilot's logic on sim time, driven in-process on the real vehicle model (no sockets)."""
from __future__ import annotations

import math

import pytest

from quadswarm.sitl.autopilot import (AUTO, BRAKE, GUIDED, LAND, LOITER, RTL, Autopilot, MissionItem, Outcome, Params,
                                      Result)
from quadswarm.sitl.autopilot import mission_items as AM
from quadswarm.sitl.autopilot.battery import Battery
from quadswarm.sitl.autopilot.mission_items import ItemProblem, Progress, check_mission_item
from quadswarm.sitl.state import LandedState
from quadswarm.sitl.vehicle import Vehicle

pytestmark = pytest.mark.fast  # pure functions: no processes, no sockets

DT = 0.02


class Sim:
    def __init__(self, start=(0.0, 0.0, 0.0), **params):
        self.v = Vehicle(pos_ned=start)
        self.p = Params()
        for k, val in params.items():
            assert self.p.set(k, val).ok, k
        self.ap = Autopilot(self.v, self.p)
        self.max_speed_h = self.max_up = self.max_down = self.max_tilt = 0.0
        self.said: list[str] = []

    def run(self, seconds, until=None):
        for _ in range(int(round(seconds / DT))):
            self.ap.update(DT)
            self.v.advance(DT)
            self.ap.post()
            self.said += [text for _, text in self.ap.pop_messages()]
            vn, ve, vd = self.v.vel_ned
            self.max_speed_h = max(self.max_speed_h, math.hypot(vn, ve))
            self.max_up = max(self.max_up, -vd)
            self.max_down = max(self.max_down, vd)
            self.max_tilt = max(self.max_tilt, self.v.tilt)
            if until is not None and until(self):
                return True
        return until is None

    def reset_stats(self):
        self.max_speed_h = self.max_up = self.max_down = self.max_tilt = 0.0

    def fly_to(self, alt=5.0):
        assert self.ap.arm().ok
        assert self.ap.takeoff(alt).ok
        assert self.run(30, lambda s: abs(s.v.pos_ned[2] + alt) < 0.05 and s.ap.landed_state == LandedState.IN_AIR)
        self.run(2)
        self.reset_stats()

    def texts(self):
        self.said += [text for _, text in self.ap.pop_messages()]
        return " | ".join(self.said)

    @property
    def target(self):
        return self.ap.core.target


def near(p, q, tol):
    return all(abs(a - b) <= tol for a, b in zip(p, q))


def test_takeoff_holds_within_tolerance_and_limits_climb():
    s = Sim()
    assert s.ap.arm().ok and s.ap.takeoff(5.0).ok
    s.run(12)
    assert near(s.v.pos_ned, (0, 0, -5), 0.1)
    assert s.max_up <= 2.5 * 1.1
    assert s.ap.landed_state == LandedState.IN_AIR


def test_a_20_m_jump_is_a_speed_limited_move_not_a_step():
    s = Sim()
    s.fly_to(5)
    assert s.ap.set_guided_target(pos_ned=(20.0, 0.0, -5.0)).ok
    s.run(4)
    assert 2.0 < s.v.pos_ned[0] < 18.0                 # still on its way after 4 s
    s.run(16)
    assert near(s.v.pos_ned, (20, 0, -5), 0.1)
    assert s.max_speed_h <= 5.0 * 1.05
    # WPNAV_ACCEL 200 tilts the reference 11.5 deg; where the jerk switches (PSC_JERK_XY 5 m/s^3) the
    # vehicle's attitude lags and overshoots that by about 2.4 deg
    assert math.degrees(s.max_tilt) < 15.0
    # no overshoot (the S-curve stops exactly on the target, the vehicle flies it with full feed-forward)
    s2 = Sim()
    s2.fly_to(5)
    s2.ap.set_guided_target(pos_ned=(20.0, 0.0, -5.0))
    far = 0.0
    for _ in range(1000):
        s2.run(DT)
        far = max(far, s2.v.pos_ned[0])
    assert far - 20.0 < 0.05, far


def test_descent_speed_limit_and_parameter_takes_effect():
    s = Sim(WPNAV_SPEED_DN=100)
    s.fly_to(10)
    s.ap.set_guided_target(pos_ned=(0.0, 0.0, -2.0))
    s.run(15)
    assert near(s.v.pos_ned, (0, 0, -2), 0.1)
    assert s.max_down <= 1.0 * 1.1


def test_land_disarms_on_touchdown():
    s = Sim()
    s.fly_to(3)
    assert s.ap.set_mode(LAND).ok
    assert s.run(30, lambda s: not s.v.armed)
    assert s.v.landed and abs(s.v.pos_ned[2]) < 0.02
    assert s.max_down <= 0.5 * 1.15                      # LAND_SPEED below LAND_ALT_LOW
    assert s.ap.landed_state == LandedState.ON_GROUND and s.ap.mode.number == LAND
    assert "Disarming" in s.texts()


def test_rtl_climbs_returns_above_start_and_lands():
    s = Sim(start=(3.0, 4.0, 0.0), RTL_ALT=800, RTL_LOIT_TIME=1000)
    s.fly_to(4)
    s.ap.set_guided_target(pos_ned=(15.0, 4.0, -4.0))
    s.run(8)
    assert s.ap.set_mode(RTL).ok
    top = 0.0
    for _ in range(3000):
        s.run(DT)
        top = max(top, -s.v.pos_ned[2])
        if not s.v.armed:
            break
    assert not s.v.armed
    assert 7.8 < top < 8.6          # the LQR dips/overshoots ~0.5 m in altitude at 5 m/s manoeuvres
    assert near(s.v.pos_ned, (3, 4, 0), 0.15)


def test_brake_and_loiter_hold():
    s = Sim()
    s.fly_to(5)
    s.ap.set_guided_target(pos_ned=(30.0, 0.0, -5.0))
    s.run(5)
    x0 = s.v.pos_ned[0]
    assert s.ap.set_mode(BRAKE).ok
    s.run(8)
    x1 = s.v.pos_ned[0]
    assert x1 - x0 < 5.0 ** 2 / (2 * 2.0) + 1.5      # v^2/2a plus the LQR's lag
    s.run(3)
    assert abs(s.v.pos_ned[0] - x1) < 0.1
    assert s.ap.set_mode(LOITER).ok
    s.run(3)
    assert abs(s.v.pos_ned[0] - x1) < 0.1


def test_arming_checks():
    s = Sim(SIM_GPS_DISABLE=1)
    r = s.ap.arm()
    assert r.result is Result.DENIED and r.reason == "PreArm: GPS: no 3D fix" and not s.v.armed
    s.p.set("ARMING_CHECK", 0)
    assert s.ap.arm().ok
    s.ap.disarm()
    s.p.set("ARMING_CHECK", 1)
    assert s.ap.arm(force=True).ok                  # 2989
    s.ap.disarm()
    s.p.set("SIM_GPS_DISABLE", 0)
    for mode in (RTL, LAND):
        assert s.ap.set_mode(mode).ok
        assert not s.ap.arm().ok
    assert s.ap.set_mode(GUIDED).ok
    assert not s.ap.set_mode(99).ok and s.ap.mode.number == GUIDED
    assert not s.ap.set_mode(AUTO).ok                # no mission
    assert not s.ap.takeoff(5).ok                   # not armed
    assert s.ap.arm().ok
    assert not s.ap.takeoff(float("nan")).ok


def test_disarm_in_air_needs_force():
    s = Sim()
    s.fly_to(3)
    r = s.ap.disarm()
    assert r.result is Result.DENIED and "force" in r.reason and s.v.armed
    assert s.ap.disarm(force=True).ok and not s.v.armed
    assert s.run(5, lambda s: s.v.landed)


def test_auto_disarm_on_the_ground_after_disarm_delay():
    s = Sim(DISARM_DELAY=3)
    assert s.ap.arm().ok
    s.run(2.9)
    assert s.v.armed
    s.run(0.3)
    assert not s.v.armed


@pytest.mark.parametrize("action, mode", [(1, RTL), (5, LAND), (7, BRAKE)])
def test_gcs_failsafe_actions(action, mode):
    s = Sim(FS_GCS_ENABLE=action, FS_GCS_TIMEOUT=3)
    s.ap.gcs_heartbeat()
    assert s.ap.arm().ok and s.ap.takeoff(4).ok
    for _ in range(20):                   # a heartbeat every 0.5 s of sim time: no failsafe
        s.run(0.5)
        s.ap.gcs_heartbeat()
    assert s.ap.mode.number == GUIDED and not s.ap.failsafe
    s.run(3.1)
    assert s.ap.failsafe and s.ap.mode.number == mode
    s.ap.gcs_heartbeat()
    assert not s.ap.failsafe and "Cleared" in s.texts()


def test_failsafe_needs_a_gcs_seen_first_and_is_off_by_default():
    s = Sim(FS_GCS_ENABLE=5, FS_GCS_TIMEOUT=2)
    s.fly_to(3)
    s.run(5)
    assert s.ap.mode.number == GUIDED
    s2 = Sim()
    s2.ap.gcs_heartbeat()
    s2.fly_to(3)
    s2.run(10)
    assert s2.ap.mode.number == GUIDED and not s2.ap.failsafe


def test_brake_then_land_after_hold():
    s = Sim(FS_GCS_TIMEOUT=2, FS_GCS_HOLD=4)
    s.fly_to(3)
    s.p.set("FS_GCS_ENABLE", 7)
    s.ap.gcs_heartbeat()
    s.run(2.1)
    assert s.ap.mode.number == BRAKE
    s.run(3.8)
    assert s.ap.mode.number == BRAKE
    s.run(0.4)
    assert s.ap.mode.number == LAND
    assert s.run(30, lambda s: not s.v.armed)


def test_setpoints_velocity_yaw_and_refusals():
    s = Sim()
    s.fly_to(3)
    assert s.p.set("GUID_TIMEOUT", 10).ok
    assert s.ap.set_guided_target(vel_ned=(0.0, 1.0, 0.0)).ok
    s.run(5)
    assert abs(s.v.vel_ned[1] - 1.0) < 0.05
    target_before = (list(s.target.pos_ned), list(s.target.vel_ned))
    r = s.ap.set_guided_target(pos_ned=(float("nan"), 0.0, -3.0))
    assert r.result is Result.DENIED and "finite" in r.reason
    assert (s.target.pos_ned, s.target.vel_ned) == target_before and s.target.vel_ned == [0.0, 1.0, 0.0]
    r = s.ap.set_guided_target(pos_ned=(1e9, 0.0, -3.0))
    assert r.result is Result.DENIED and "out of range" in r.reason
    assert (s.target.pos_ned, s.target.vel_ned) == target_before
    assert s.ap.set_guided_target(pos_ned=(0.0, 5.0, -3.0), yaw=math.pi / 2).ok
    s.run(0.5)
    # ATC_SLEW_YAW 60 deg/s: after 0.5 s the reference has turned at most 30 deg
    assert abs(s.ap.core.ref_yaw) <= math.radians(31)
    s.run(10)
    assert abs(s.v.euler[2] - math.pi / 2) < 0.03
    assert near(s.v.pos_ned, (0, 5, -3), 0.1)
    # a target under the ground is clamped to the ground
    assert s.ap.set_guided_target(pos_ned=(0.0, 5.0, 10.0)).ok
    assert s.target.pos_ned[2] == 0.0


def test_setpoints_ignored_outside_guided_or_on_the_ground():
    s = Sim()
    assert s.ap.arm().ok
    r = s.ap.set_guided_target(pos_ned=(5.0, 0.0, -3.0))
    assert r.result is Result.TEMPORARILY_REJECTED and "not flying" in r.reason
    s.ap.set_mode(LOITER)
    r = s.ap.set_guided_target(pos_ned=(5.0, 0.0, -3.0))
    assert r.result is Result.TEMPORARILY_REJECTED and "GUIDED" in r.reason


def test_local_mission_with_hold_time_and_speed_change():
    s = Sim()
    items = [MissionItem(0, 0, 16),
             MissionItem(1, 1, AM.NAV_TAKEOFF, z=-3.0),
             MissionItem(2, 2, AM.DO_CHANGE_SPEED, param2=2.0),
             MissionItem(3, 1, AM.NAV_WAYPOINT, param1=2.0, x=6.0, y=0.0, z=-3.0),
             MissionItem(4, 1, AM.NAV_WAYPOINT, x=6.0, y=4.0, z=-4.0),
             MissionItem(5, 2, AM.NAV_LAND)]
    for it in items[1:]:
        assert check_mission_item(it) is None
    s.ap.set_mission(items)
    assert s.ap.set_mode(AUTO).ok
    assert s.ap.arm().ok
    reached_t = {}
    for _ in range(4000):
        s.run(DT)
        for kind, seq in s.ap.pop_mission_events():
            if kind is Progress.REACHED and seq not in reached_t:
                reached_t[seq] = s.v.t
        if not s.v.armed:
            break
    assert sorted(reached_t) == [1, 2, 3, 4, 5]
    assert s.max_speed_h <= 2.0 * 1.1                   # DO_CHANGE_SPEED 2 m/s
    assert reached_t[4] - reached_t[3] >= 2.0           # param1 hold of 2 s at item 3
    assert near(s.v.pos_ned, (6, 4, 0), 0.2)


def test_mission_item_checks():
    for item, problem, why in ((MissionItem(1, 3, 183), ItemProblem.UNSUPPORTED_COMMAND, "unsupported command"),
                               (MissionItem(1, 11, 16), ItemProblem.UNSUPPORTED_FRAME, "frame"),
                               (MissionItem(1, 3, 16, z=float("inf")), ItemProblem.INVALID, "finite"),
                               (MissionItem(1, 3, 16, x=95.0), ItemProblem.INVALID, "latitude")):
        refusal = check_mission_item(item)
        assert refusal.problem is problem and why in refusal.reason


def test_params_ranges_files_and_readonly(tmp_path):
    p = Params()
    assert p.set("WPNAV_SPEED", 700) == Outcome(Result.ACCEPTED, "")
    for name, value in (("WPNAV_SPEED", 1e9), ("WPNAV_SPEED", float("inf")), ("SYSID_THISMAV", 3), ("NO_SUCH", 1)):
        assert p.set(name, value).result is Result.DENIED, name
    assert p["WPNAV_SPEED"] == 700 and p["SYSID_THISMAV"] == 1
    assert p.set("FS_GCS_ENABLE", 4.6).ok and p["FS_GCS_ENABLE"] == 5
    f = tmp_path / "x.parm"
    p.save(str(f))
    q = Params()
    assert q.load(str(f)) == []
    assert q["WPNAV_SPEED"] == 700 and q["FS_GCS_ENABLE"] == 5
    f.write_text("WPNAV_SPEED 9e9\nBOGUS 1\nLAND_SPEED\n")
    probs = Params().load(str(f))
    assert len(probs) == 3


def test_snapshot_battery():
    b = Battery(2000)
    b.update(300.0, 60.0)
    assert 0 < b.remaining < 100 and b.volts < Battery.V_FULL and b.amps > 20


def test_velocity_setpoint_lapses_after_guid_timeout():
    s = Sim()
    s.fly_to(3)
    assert s.ap.set_guided_target(vel_ned=(1.0, 0.0, 0.0)).ok
    s.run(2.9)
    assert abs(s.v.vel_ned[0] - 1.0) < 0.1
    s.run(4.0)
    assert abs(s.v.vel_ned[0]) < 0.05
    x = s.v.pos_ned[0]
    s.run(3)
    assert abs(s.v.pos_ned[0] - x) < 0.05


def test_flown_onto_the_ground_in_guided_counts_as_landed_then_auto_disarms():
    s = Sim(DISARM_DELAY=2)
    s.fly_to(2)
    s.ap.set_guided_target(pos_ned=(0.0, 0.0, 0.0))
    assert s.run(20, lambda s: not s.ap.flying)
    assert s.v.armed and s.ap.landed_state == LandedState.ON_GROUND
    assert s.run(2.5, lambda s: not s.v.armed)
    # and it can take off again after re-arming
    assert s.ap.arm().ok and s.ap.takeoff(2).ok
    assert s.run(10, lambda s: abs(s.v.pos_ned[2] + 2) < 0.1)


def test_failsafe_does_not_interrupt_a_landing():
    s = Sim(FS_GCS_TIMEOUT=2)
    s.fly_to(4)
    s.p.set("FS_GCS_ENABLE", 1)
    s.ap.gcs_heartbeat()
    s.ap.set_mode(LAND)
    s.run(3)
    assert s.ap.failsafe and s.ap.mode.number == LAND
