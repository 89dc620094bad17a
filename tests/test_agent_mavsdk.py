"""MAVSDK (pip `mavsdk`, the native binding) flies an agent: health, arm, takeoff, offboard, hold, land.

Skipped where mavsdk is not installed (it is not a declared test dependency). MAVSDK's own
timers run on wall time, so the agent runs at a modest speedup here.
"""
from __future__ import annotations

import threading
import time

import pytest

from tests.agentproc import start_agents

mavsdk = pytest.importorskip("mavsdk")


def _until(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out: {what}")


def test_mavsdk_health_takeoff_offboard_hold_land():
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action.action import Action
    from mavsdk.plugins.offboard.offboard import Offboard, PositionNedYaw
    from mavsdk.plugins.param.param import Param
    from mavsdk.plugins.telemetry.telemetry import Telemetry
    with start_agents(1, speedup="3", extra_args=["--start", "1,1,0"]) as fleet:
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            m.add_any_connection(f"udpout://127.0.0.1:{fleet.port(1)}")
            system = m.first_autopilot(15.0)
            assert system is not None
            tel, act = Telemetry(system), Action(system)
            _until(lambda: (lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable)(
                tel.health()), 15, "MAVSDK health ok")
            assert Param(system).get_param_float("WPNAV_SPEED") == 500.0
            act.set_takeoff_altitude(4.0)
            act.arm()
            act.takeoff()
            _until(lambda: tel.position().relative_altitude_m > 3.85, 20, "takeoff to 4 m")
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
                _until(lambda: (lambda p: abs(p.north_m - 3) < 0.1 and abs(p.east_m - 2) < 0.1)(
                    tel.position_velocity_ned().position), 20, "offboard setpoint reached")
            finally:
                stop.set()
                th.join(2)
            off.stop()
            act.hold()
            act.land()
            _until(lambda: not tel.armed(), 40, "landed and disarmed")
            p = tel.position_velocity_ned().position
            assert abs(p.down_m) < 0.05
        finally:
            m.destroy()
