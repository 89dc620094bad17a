"""Geodesy against the real ArduCopter SITL: it turns lat/lon into its LOCAL_NED on ArduPilot's sphere.

The service places every vehicle's LOCAL_NED in the swarm frame through latitude and longitude,
in the vehicle's own geodesy chosen by its HEARTBEAT autopilot (quadswarm.geodesy.for_autopilot):
ArduPilot's sphere for ArduPilot (3), WGS-84 for PX4 (12). Here ArduCopter itself is asked: its
home is moved 200 m north and 150 m east of its EKF origin (MAV_CMD_DO_SET_HOME, no flight), and
HOME_POSITION reports that home both as lat/lon and as a LOCAL_NED position, computed by its own
`Location` arithmetic. On the sphere the two agree to float precision; WGS-84 would put it 0.6 m
away. The service's own link (gcs.vehicle_link) is what listens, so its choice is checked too.
"""
import time

import numpy as np
import pytest

from quadswarm.dialect import mavlink
from quadswarm.gcs.hub import Hub, LinkConfig
from quadswarm.geodesy import ARDUPILOT, WGS84, for_autopilot
from quadswarm.ports import free_port_block
from tests.arducopter import arducopter_or_skip, start_arducopters

HOME = (-35.363261, 149.165230, 584.0, 0.0)      # ArduPilot's default SITL site (CMAC)


def _pump(hub, pred, wall_s, what):
    """Poll the hub until pred() holds (every wait here is on ArduCopter's own progress, bounded in wall s)."""
    deadline = time.monotonic() + wall_s
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        hub.poll(0.05)
    return pred()


def test_arducopter_home_position_is_on_ardupilots_sphere():
    binary = arducopter_or_skip()
    port = free_port_block(1)
    with start_arducopters(binary, [HOME], port, speedup=20) as procs:
        hub = Hub.connect(LinkConfig(urls=(f"udpin:127.0.0.1:{port}",)))
        try:
            link = _pump(hub, lambda: hub.vehicles.get(1), 30, "ArduCopter's heartbeat")
            assert link.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and link.geodesy is ARDUPILOT
            for msgid in (mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mavlink.MAVLINK_MSG_ID_HOME_POSITION):
                link.commands.set_message_interval(msgid, 2.0)
            # the EKF has an origin once GPS is locked (20-40 s of sim time at 20x: a few wall s)
            _pump(hub, lambda: link.origin_source == "GPS_GLOBAL_ORIGIN" and link.home is not None, 60,
                  "the EKF origin")
            origin = link.origin
            far = ARDUPILOT.to_geodetic((200.0, 150.0, 0.0), origin)
            lat, lon = round(far.lat * 1e7), round(far.lon * 1e7)
            link.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_DO_SET_HOME, 0, 0,
                                      0, 0, 0, 0, lat, lon, float(origin.alt))
            _pump(hub, lambda: mavlink.MAV_CMD_DO_SET_HOME in link.acks, 10, "the DO_SET_HOME ack")
            assert link.acks[mavlink.MAV_CMD_DO_SET_HOME] == mavlink.MAV_RESULT_ACCEPTED
            link.commands.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            _pump(hub, lambda: round(link.home.lat * 1e7) == lat, 10, "HOME_POSITION at the new home")
            assert procs[0].poll() is None
        finally:
            hub.close()
    home_local = link.home_local
    on_sphere = np.array(ARDUPILOT.to_ned(link.home, origin))
    on_wgs84 = np.array(WGS84.to_ned(link.home, origin))
    assert np.linalg.norm(home_local[:2] - on_sphere[:2]) < 0.002, (home_local, on_sphere)
    assert np.linalg.norm(home_local[:2] - on_wgs84[:2]) > 0.5, (home_local, on_wgs84)
    assert abs(home_local[0] - 200.0) < 0.02 and abs(home_local[1] - 150.0) < 0.02      # degE7 rounding
    # the service's fallback (origin = home minus its local position) gives back ArduCopter's origin
    back = link.geodesy.to_geodetic(-home_local, link.home)
    assert abs(back.lat - origin.lat) < 2e-7 and abs(back.lon - origin.lon) < 2e-7, (back, origin)


@pytest.mark.fast
def test_the_geodesy_follows_the_heartbeat_autopilot():
    """ArduPilot (3) and anything not PX4 (our agents announce 3): the sphere; PX4 (12): WGS-84."""
    assert for_autopilot(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) is ARDUPILOT
    assert for_autopilot(mavlink.MAV_AUTOPILOT_PX4) is WGS84
    assert for_autopilot(None) is ARDUPILOT
