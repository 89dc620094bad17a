"""The ground side's micro-services (gcs.link) on their own: what each sends, what it keeps, when it resends.

A real VehicleLink on a hub without sockets: what it sends is caught by a stand-in socket and decoded,
the vehicle's messages are encoded here and handed to it, and wall time is passed in.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from quadswarm.dialect import mavlink
from quadswarm.gcs.hub import Hub
from quadswarm.gcs.link import mission_client, param_client, template
from quadswarm.gcs.link.client import LinkClient, Registry, overrides
from quadswarm.gcs.link.command_client import NO_ACK, Awaits, PendingKey
from quadswarm.gcs.link.mission_client import MissionState
from quadswarm.gcs.link.origin_finder import FIX_AFTER_S, OriginSource
from quadswarm.gcs.link.template import TemplateClient
from quadswarm.gcs.vehicle_link import GCS_SYSID, VehicleLink
from quadswarm.geodesy import ARDUPILOT, DEFAULT_ORIGIN, Geodetic
from quadswarm.ports import BASE_PORT

pytestmark = pytest.mark.fast

SMI = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL


class Sock:
    """A socket that keeps what is sent; `sent()` decodes and forgets it."""

    def __init__(self):
        self.bufs = []
        self.parser = mavlink.MAVLink(None)

    def sendto(self, buf, addr):
        self.bufs.append(bytes(buf))

    def sent(self, msg_type: str | None = None) -> list:
        msgs = [m for b in self.bufs for m in self.parser.parse_buffer(b) or ()]
        self.bufs.clear()
        return [m for m in msgs if msg_type is None or m.get_type() == msg_type]


@pytest.fixture
def link():
    sock = Sock()
    v = VehicleLink(Hub(), 1, 1, sock, ("127.0.0.1", BASE_PORT))
    v.sock = sock
    return v


VEHICLE = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def msg(name: str, *fields):
    """A message from the vehicle, as the hub hands it to the link."""
    return getattr(VEHICLE, name + "_encode")(*fields)


def later(s: float) -> float:
    """The wall time s seconds from now (the clients stamp their sends with time.monotonic)."""
    return time.monotonic() + s


# ---------------------------------------------------------------- the interface
def test_the_registry_hands_each_type_to_its_handlers_in_order():
    reg, seen = Registry(), []
    reg.on_message("PING", lambda m, wall: seen.append(("a", wall)))
    reg.on_message("PING", lambda m, wall: seen.append(("b", wall)))
    assert reg.dispatch(msg("ping", 0, 1, 0, 0), 5.0) and seen == [("a", 5.0), ("b", 5.0)]
    assert not reg.dispatch(msg("vfr_hud", 0, 0, 0, 0, 0, 0), 6.0) and len(seen) == 2


def test_the_base_client_waits_for_nothing(link):
    c = LinkClient(link)
    c.register(Registry())
    c.tick(0.0)
    assert not c.busy and not overrides(c, "tick") and overrides(link.commands, "tick")
    assert not overrides(link.telemetry, "tick") and not overrides(link.origin_finder, "tick")


# ---------------------------------------------------------------- telemetry
def test_telemetry_writes_the_fleet_table_row_in_the_swarm_frame(link):
    armed = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    link.handle(msg("heartbeat", 2, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, armed, 4, 4), 10.0)
    assert link.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and link.custom_mode == 4 and link.armed
    assert link.last_heartbeat == 10.0 and link.geodesy is ARDUPILOT
    link.handle(msg("local_position_ned", 2500, 1.0, 2.0, -3.0, 0.5, 0.0, 0.0), 10.5)
    tm = link.telemetry
    assert tm.pos_local.tolist() == [1.0, 2.0, -3.0] and tm.t_boot == 2.5 and link.pos_wall == 10.5 and link.fresh
    assert link.pos_ned is None                      # no frame yet: not in the swarm frame
    assert link.hub.clock_sysid == 1                 # the first position feeds the sim clock
    # a vehicle 10 m north of the swarm's origin: its positions move by that in the swarm frame
    link.origin_finder.origin = ARDUPILOT.to_geodetic((10.0, 0.0, 0.0), DEFAULT_ORIGIN)
    link.set_frame(DEFAULT_ORIGIN)
    assert np.allclose(link.pos_ned, [11.0, 2.0, -3.0], atol=1e-6) and np.allclose(link.vel_ned, [0.5, 0, 0])
    link.handle(msg("attitude", 0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0), 11.0)
    assert link.yaw == pytest.approx(0.3)


def test_telemetry_prearm_check_and_battery_from_sys_status(link):
    bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert link.telemetry.prearm_ok() and link.battery_remaining == -1      # not reported: no objection

    def sys_status(present, healthy, battery):
        return msg("sys_status", present, present, healthy, 0, 12000, -1, battery, 0, 0, 0, 0, 0, 0)
    link.handle(sys_status(bit, 0, 80), 1.0)
    assert not link.telemetry.prearm_ok() and link.battery_remaining == 80
    link.handle(sys_status(bit, bit, 79), 2.0)
    assert link.telemetry.prearm_ok()
    link.handle(sys_status(0, 0, 79), 3.0)
    assert link.telemetry.prearm_ok()                # the bit not present: not checked


# ---------------------------------------------------------------- commands
def test_a_command_is_resent_until_acked_and_its_ack_kept(link):
    c = link.commands.set_mode(4)
    (sent,) = link.sock.sent("COMMAND_LONG")
    assert (sent.command, sent.confirmation, sent.param2) == (mavlink.MAV_CMD_DO_SET_MODE, 0, 4.0)
    assert link.busy and list(link.commands.pending) == [PendingKey(Awaits.ITS_ACK, mavlink.MAV_CMD_DO_SET_MODE)]
    link.tick(later(0.1))
    assert link.sock.sent() == []                    # not due yet
    link.tick(later(c.interval))
    (again,) = link.sock.sent("COMMAND_LONG")
    assert again.confirmation == 1 and c.tries == 2
    link.handle(msg("command_ack", mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED), later(0))
    assert c.result == mavlink.MAV_RESULT_ACCEPTED and not link.commands.pending and not link.busy
    assert link.acks == {mavlink.MAV_CMD_DO_SET_MODE: mavlink.MAV_RESULT_ACCEPTED}


def test_a_command_never_acked_is_given_up_after_its_tries(link):
    c = link.commands.takeoff(2.0)
    (sent,) = link.sock.sent("COMMAND_LONG")
    assert sent.param7 == 2.0 and c.max_tries == 5
    for k in range(1, 6):
        link.tick(later(k * c.interval))
    assert c.result == NO_ACK and c.tries == 5 and not link.busy
    assert len(link.sock.sent("COMMAND_LONG")) == 4 and mavlink.MAV_CMD_NAV_TAKEOFF not in link.acks


def test_an_interval_ack_clears_the_oldest_interval_request(link):
    cc = link.commands
    first = cc.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 10.0)
    second = cc.set_message_interval(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0)
    cc.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION)      # sent once, awaits no ack
    sent = link.sock.sent("COMMAND_LONG")
    assert [(m.command, m.param1, m.param2) for m in sent] == [
        (SMI, mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e5), (SMI, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1e6),
        (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0.0)]
    assert set(cc.pending) == {PendingKey(Awaits.INTERVAL_ACK, mavlink.MAVLINK_MSG_ID_ATTITUDE),
                               PendingKey(Awaits.INTERVAL_ACK, mavlink.MAVLINK_MSG_ID_SYS_STATUS)}
    link.handle(msg("command_ack", SMI, mavlink.MAV_RESULT_ACCEPTED), later(0))
    assert first.result == mavlink.MAV_RESULT_ACCEPTED and second.result is None
    assert list(cc.pending) == [PendingKey(Awaits.INTERVAL_ACK, mavlink.MAVLINK_MSG_ID_SYS_STATUS)]
    # a DO_SET_MODE ack does not answer an interval request
    link.handle(msg("command_ack", mavlink.MAV_CMD_DO_SET_MODE, 0), later(0))
    assert len(cc.pending) == 1


# ---------------------------------------------------------------- parameters
def test_parameters_are_asked_for_again_until_heard(link):
    link.params.request(["FENCE_ENABLE", "FENCE_RADIUS"])
    assert [m.param_id for m in link.sock.sent("PARAM_REQUEST_READ")] == ["FENCE_ENABLE", "FENCE_RADIUS"]
    link.tick(later(0.1))
    assert link.sock.sent() == []
    link.handle(msg("param_value", b"FENCE_ENABLE", 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 2, 0), later(0))
    assert link.params.values == {"FENCE_ENABLE": 1.0}
    link.tick(later(param_client.RESEND_S))
    assert [m.param_id for m in link.sock.sent("PARAM_REQUEST_READ")] == ["FENCE_RADIUS"]
    assert list(link.params.wanted) == ["FENCE_RADIUS"] and link.params.wanted["FENCE_RADIUS"].tries == 2
    for k in range(2, param_client.MAX_TRIES + 2):
        link.tick(later(k * param_client.RESEND_S))
    assert not link.params.wanted and not link.busy           # given up on
    assert len(link.sock.sent("PARAM_REQUEST_READ")) == param_client.MAX_TRIES - 2


# ---------------------------------------------------------------- mission upload and progress
def _items(link, n):
    mk = link.mav.mission_item_int_encode
    return [mk(1, 1, i, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0, 0, 2.0, 0)
            for i in range(n)]


def test_a_mission_upload_answers_each_request_and_ends_on_the_ack(link):
    mc = link.mission
    assert mc.state is None and not mc.busy
    mc.upload(_items(link, 3))
    (count,) = link.sock.sent("MISSION_COUNT")
    assert count.count == 3 and mc.state is MissionState.UPLOADING and link.busy
    link.handle(msg("mission_request_int", 255, 190, 1, 0), later(0))
    link.handle(msg("mission_request", 255, 190, 7, 0), later(0))            # no such item: ignored
    assert [m.seq for m in link.sock.sent("MISSION_ITEM_INT")] == [1]
    link.tick(later(mission_client.RESEND_S + 0.1))                         # the vehicle went quiet
    assert len(link.sock.sent("MISSION_COUNT")) == 1
    link.handle(msg("mission_ack", 255, 190, mavlink.MAV_MISSION_ACCEPTED, 0), later(0))
    assert mc.state is MissionState.DONE and mc.state == "done" and not link.busy
    link.handle(msg("mission_ack", 255, 190, mavlink.MAV_MISSION_ERROR, 0), later(0))
    assert mc.state is MissionState.DONE                                    # not uploading: ignored
    link.handle(msg("mission_current", 2), later(0))
    link.handle(msg("mission_item_reached", 1), later(0))
    assert (mc.current, mc.reached) == (2, 1)


def test_a_refused_mission_fails_with_the_vehicles_reason(link):
    link.mission.upload(_items(link, 2))
    link.handle(msg("mission_ack", 255, 190, mavlink.MAV_MISSION_NO_SPACE, 0), later(0))
    assert link.mission.state is MissionState.FAILED and link.mission.result == mavlink.MAV_MISSION_NO_SPACE


# ---------------------------------------------------------------- origin discovery
def _e7(g: Geodetic):
    return round(g.lat * 1e7), round(g.lon * 1e7), round(g.alt * 1e3)


def home_msg(home: Geodetic, local):
    """HOME_POSITION: home, and where it is in the vehicle's LOCAL_NED (m)."""
    return msg("home_position", *_e7(home), *local, [1, 0, 0, 0], 0, 0, 0)


def test_the_origin_from_gps_global_origin_places_the_vehicle(link):
    hub = link.hub
    hub.set_swarm_origin(DEFAULT_ORIGIN)
    assert link.frame is None                               # its own origin is not known yet
    here = ARDUPILOT.to_geodetic((0.0, 30.0, 0.0), DEFAULT_ORIGIN)
    link.handle(msg("gps_global_origin", *_e7(here), 0), 1.0)
    assert link.origin_source is OriginSource.GPS_GLOBAL_ORIGIN and link.origin_source == "GPS_GLOBAL_ORIGIN"
    assert np.allclose(link.frame.offset, (0.0, 30.0, 0.0), atol=0.02)     # the hub placed it at once
    home = ARDUPILOT.to_geodetic((1.0, 30.0, 0.0), DEFAULT_ORIGIN)
    link.handle(home_msg(home, (1.0, 0.0, 0.0)), 2.0)
    assert link.origin_source is OriginSource.GPS_GLOBAL_ORIGIN          # the origin itself outranks home
    assert link.home_local.tolist() == [1.0, 0.0, 0.0] and link.home == Geodetic.from_mavlink(*_e7(home))


def test_the_origin_from_home_position_is_home_less_its_local_position(link):
    home = ARDUPILOT.to_geodetic((0.0, 0.0, 0.0), DEFAULT_ORIGIN)
    link.handle(home_msg(home, (2.0, -1.0, 0.0)), 1.0)
    assert link.origin_source is OriginSource.HOME_POSITION
    # home minus its local position: the origin is 2 m south and 1 m east of home
    assert np.allclose(ARDUPILOT.to_ned(link.origin, home), (-2.0, 1.0, 0.0), atol=0.02)


def test_the_fix_is_the_last_resort_and_only_with_a_position_of_the_same_instant(link):
    t0 = link.first_seen
    link.handle(msg("local_position_ned", 5000, 3.0, 4.0, -2.0, 0.0, 0.0, 0.0), t0)
    fix = ARDUPILOT.to_geodetic((3.0, 4.0, -2.0), DEFAULT_ORIGIN)
    lat, lon, alt = _e7(fix)
    link.handle(msg("global_position_int", 5000, lat, lon, alt, 2000, 0, 0, 0, 0), t0 + FIX_AFTER_S / 2)
    assert link.origin is None and link.global_pos is not None          # too early: an origin may be on its way
    link.handle(msg("global_position_int", 6000, lat, lon, alt, 2000, 0, 0, 0, 0), t0 + FIX_AFTER_S + 1)
    assert link.origin is None                                          # not the position's instant
    link.handle(msg("global_position_int", 5000, lat, lon, alt, 2000, 0, 0, 0, 0), t0 + FIX_AFTER_S + 1)
    assert link.origin_source is OriginSource.GLOBAL_POSITION_INT
    assert np.allclose(ARDUPILOT.to_ned(link.origin, DEFAULT_ORIGIN), (0, 0, 0), atol=0.02)   # 1e-7 degree steps
    home = ARDUPILOT.to_geodetic((1.0, 0.0, 0.0), DEFAULT_ORIGIN)
    link.handle(home_msg(home, (1.0, 0.0, 0.0)), t0 + 5)
    assert link.origin_source is OriginSource.HOME_POSITION             # home outranks the fix


# ---------------------------------------------------------------- the template
def test_the_template_client_registers_keeps_values_and_retries_its_ping(link):
    reg, c = Registry(), TemplateClient(link)
    c.register(reg)
    reg.dispatch(msg("named_value_float", 0, b"wind", 3.5), 1.0)
    assert c.values == {"wind": 3.5} and not c.busy
    c.ping(100.0)
    (p,) = link.sock.sent("PING")
    assert (p.seq, p.target_system) == (1, 1) and c.busy
    c.tick(100.0 + template.RESEND_S)
    assert len(link.sock.sent("PING")) == 1 and c.waiting.tries == 2
    reg.dispatch(msg("ping", 0, 1, 99, 190), 101.5)                        # not for us
    assert c.busy
    reg.dispatch(msg("ping", 0, 1, GCS_SYSID, 190), 101.5)
    assert not c.busy and c.rtt == pytest.approx(0.5)
    c.ping(200.0)
    for k in range(1, template.MAX_TRIES + 1):
        c.tick(200.0 + k * template.RESEND_S)
    assert not c.busy and c.rtt == pytest.approx(0.5)                      # given up on


def test_the_link_hands_each_message_to_the_client_that_registered_it(link):
    link.handle(msg("command_ack", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0), 0.0)
    link.handle(msg("param_value", b"SYSID_THISMAV", 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0), 0.0)
    link.handle(msg("mission_current", 3), 0.0)
    assert link.acks == {mavlink.MAV_CMD_COMPONENT_ARM_DISARM: 0} and link.params.values == {"SYSID_THISMAV": 1.0}
    assert link.mission.current == 3 and not link.registry.dispatch(msg("vfr_hud", 0, 0, 0, 0, 0, 0), 0.0)
