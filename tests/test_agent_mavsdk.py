"""MAVSDK (pip `mavsdk`, the native binding) flies an agent: health, arm, takeoff, offboard, hold, land; a mission.

Skipped where mavsdk is not installed (it is not a declared test dependency). MAVSDK's own
timers run on wall time, so the agent runs at a modest speedup here.
"""
from __future__ import annotations

import threading

import pytest

from tests.agentproc import until

mavsdk = pytest.importorskip("mavsdk")


@pytest.mark.swarm(count=1, speedup=3, layout=[(1, 1, 0)])
def test_mavsdk_health_takeoff_offboard_hold_land(swarm):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action.action import Action
    from mavsdk.plugins.offboard.offboard import Offboard, PositionNedYaw
    from mavsdk.plugins.param.param import Param
    from mavsdk.plugins.telemetry.telemetry import Telemetry
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(swarm[1].mavsdk_url)
        system = m.first_autopilot(15.0)
        assert system is not None
        tel, act = Telemetry(system), Action(system)
        until(lambda: (lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable)(
            tel.health()), 15, "MAVSDK health ok")
        assert Param(system).get_param_float("WPNAV_SPEED") == 500.0
        act.set_takeoff_altitude(4.0)
        act.arm()
        act.takeoff()
        until(lambda: tel.position().relative_altitude_m > 3.85, 20, "takeoff to 4 m")
        assert tel.in_air()
        off = Offboard(system)
        target = PositionNedYaw(3.0, 2.0, -4.0, 0.0)
        off.set_position_ned(target)
        off.start()
        stop = threading.Event()

        def stream():
            while not stop.wait(0.05):          # MAVSDK's 20 Hz setpoint stream
                off.set_position_ned(target)
        th = threading.Thread(target=stream, daemon=True)
        th.start()
        try:
            until(lambda: (lambda p: abs(p.north_m - 3) < 0.1 and abs(p.east_m - 2) < 0.1)(
                tel.position_velocity_ned().position), 20, "offboard setpoint reached")
        finally:
            stop.set()
            th.join(2)
        off.stop()
        act.hold()
        act.land()
        until(lambda: not tel.armed(), 40, "landed and disarmed")
        p = tel.position_velocity_ned().position
        assert abs(p.down_m) < 0.05
    finally:
        m.destroy()


@pytest.mark.swarm(count=1, speedup=5)
def test_mavsdk_mission_plugin_upload_is_accepted_and_flown(swarm):
    """MAVSDK's mission plugin sends NaN wherever its MissionItem leaves a field unset (yaw, the landing's
    abort altitude and mode, DO_CHANGE_SPEED's reserved z): the agent accepts the upload, flies it in
    AUTO from MAVSDK's start_mission, reports progress, and lands at the end. The plugin sends its first
    item as seq 0, which ArduPilot (and this agent) keeps for home: the plan starts at the launch point."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action.action import Action
    from mavsdk.plugins.mission.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.telemetry.telemetry import Telemetry

    from quadswarm.geodesy import ARDUPILOT, DEFAULT_ORIGIN
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(swarm[1].mavsdk_url)
        system = m.first_autopilot(15.0)
        assert system is not None
        mission, act, tel = Mission(system), Action(system), Telemetry(system)
        items = []
        for n, e, action in ((0.0, 0.0, None), (5.0, 0.0, None), (5.0, 5.0, MissionItem.VehicleAction.LAND)):
            p = ARDUPILOT.to_geodetic((n, e, 0.0), DEFAULT_ORIGIN)
            items.append(MissionItem(latitude_deg=p.lat, longitude_deg=p.lon, relative_altitude_m=4.0,
                                     is_fly_through=False, speed_m_s=3.0, vehicle_action=action))
        mission.upload_mission(MissionPlan(items))          # raises MissionError unless accepted
        until(lambda: tel.health().is_armable, 15, "armable")
        act.set_takeoff_altitude(4.0)
        act.arm()
        act.takeoff()
        until(lambda: tel.position().relative_altitude_m > 3.8, 20, "takeoff to 4 m")
        mission.start_mission()
        until(lambda: not tel.armed(), 60, "mission flown, landed and disarmed")
        until(mission.is_mission_finished, 10, "MAVSDK: mission finished")
        progress = mission.mission_progress()
        assert progress.current == progress.total == 3
        p = tel.position_velocity_ned().position
        assert abs(p.north_m - 5.0) < 0.3 and abs(p.east_m - 5.0) < 0.3 and abs(p.down_m) < 0.05
    finally:
        m.destroy()
