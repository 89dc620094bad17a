"""The MAVLink services on their own: handler registration, addressing, typed results, the narrow interface.

A real agent (autopilot, physics, every service) runs in this process on an in-memory transport
(tests.agentproc.InProcessAgent): no sockets, no processes, sim time only.
"""
from __future__ import annotations

import math

import pytest

from quadswarm.dialect import mavlink as M
from quadswarm.sitl.autopilot import Outcome, Result
from quadswarm.sitl.mavlink.host import REQUESTS
from quadswarm.sitl.mavlink.registry import Registry, To
from quadswarm.sitl.mavlink.template import TemplateService
from tests.agentproc import InProcessAgent

pytestmark = pytest.mark.fast

ARM, TAKEOFF = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF


def acks(msgs, command=None):
    return [m for m in msgs if m.get_type() == "COMMAND_ACK" and (command is None or m.command == command)]


def only_ack(msgs, command):
    found = acks(msgs, command)
    assert len(found) == 1, msgs
    return found[0]


def flying(alt=3.0) -> InProcessAgent:
    a = InProcessAgent()
    assert only_ack(a.command(ARM, 1), ARM).result == Result.ACCEPTED
    assert only_ack(a.command(TAKEOFF, 0, 0, 0, 0, 0, 0, alt), TAKEOFF).result == Result.ACCEPTED
    assert a.run_until(lambda a: abs(a.ap.vehicle.pos_ned[2] + alt) < 0.05, 30)
    return a


# ---------------------------------------------------------------- addressing, written once
def _decoded(name, *args, src=255):
    class Sink:
        data = b""

        def write(self, b):
            Sink.data += b
    mav = M.MAVLink(Sink(), srcSystem=src, srcComponent=190)
    getattr(mav, name + "_send")(*args)
    return M.MAVLink(None).parse_buffer(Sink.data)[0]


@pytest.mark.parametrize("to, target, expected", [
    (To.COMPONENT, (7, 1), True), (To.COMPONENT, (0, 0), True), (To.COMPONENT, (7, 0), True),
    (To.COMPONENT, (8, 1), False), (To.COMPONENT, (7, 190), False),
    (To.SYSTEM, (7, 190), True), (To.SYSTEM, (0, 55), True), (To.SYSTEM, (8, 1), False),
    (To.ME, (7, 1), True), (To.ME, (0, 1), False), (To.ME, (7, 190), False),
    (To.ANYONE, (8, 190), True),
])
def test_the_registry_delivers_only_what_is_addressed_to_us(to, target, expected):
    got = []
    reg = Registry(7, on_error=got.append)
    reg.on_message("PARAM_REQUEST_LIST", got.append, to=to)
    msg = _decoded("param_request_list", *target)
    assert reg.dispatch(msg) is expected
    assert got == ([msg] if expected else [])


def test_a_handler_that_raises_is_contained_and_told():
    told = []
    reg = Registry(1, on_error=told.append)

    def broken(msg):
        raise KeyError("boom")
    reg.on_message("PARAM_REQUEST_LIST", broken)
    assert reg.dispatch(_decoded("param_request_list", 1, 1))
    assert told == ["PARAM_REQUEST_LIST handling failed: KeyError"]


def test_a_command_is_registered_once():
    reg = Registry(1, on_error=print)
    reg.on_command(ARM, lambda c: Outcome.accepted())
    with pytest.raises(ValueError):
        reg.on_command(ARM, lambda c: Outcome.accepted())


def test_commands_for_another_system_or_component_get_no_ack():
    a = InProcessAgent()
    assert acks(a.command(ARM, 1, target=(2, 1))) == []
    assert acks(a.command(ARM, 1, target=(1, 190))) == []
    assert not a.ap.armed
    assert only_ack(a.command(ARM, 1, target=(0, 0)), ARM).result == Result.ACCEPTED


# ---------------------------------------------------------------- typed results on the wire
def test_every_refusal_is_an_ack_with_its_result_and_a_reason():
    a = InProcessAgent()
    a.send("param_set", 1, 1, b"SIM_GPS_DISABLE", 1.0, M.MAV_PARAM_TYPE_REAL32)
    a.handle()
    msgs = a.command(ARM, 1)
    ack = only_ack(msgs, ARM)
    assert ack.result == Result.DENIED
    # the reason follows its ACK
    assert [m.get_type() for m in msgs][-1] == "STATUSTEXT" and msgs[-1].text == "PreArm: GPS: no 3D fix"
    assert only_ack(a.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1), M.MAV_CMD_DO_FLIGHTTERMINATION).result == \
        Result.UNSUPPORTED
    nan = only_ack(a.command(ARM, math.nan), ARM)
    assert nan.result == Result.DENIED and "Command 400 refused: arm flag out of range" in a.texts()
    assert only_ack(a.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 1e20, 1e6), 511).result == Result.DENIED
    assert not a.ap.armed


def test_takeoff_while_flying_fails_and_takeoff_before_arming_is_denied():
    a = InProcessAgent()
    assert only_ack(a.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 3), TAKEOFF).result == Result.DENIED
    assert "Takeoff: not armed" in a.texts()
    a = flying()
    assert only_ack(a.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 5), TAKEOFF).result == Result.FAILED
    assert "Takeoff: already flying" in a.texts()


def test_a_requested_message_follows_its_ack_and_shows_the_change_just_made():
    a = InProcessAgent()
    a.send("command_long", 1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
    a.send("command_long", 1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0)
    msgs = a.handle()
    kinds = [(m.get_type(), getattr(m, "command", None)) for m in msgs]
    i = kinds.index(("COMMAND_ACK", M.MAV_CMD_REQUEST_MESSAGE))
    hb = [m for m in msgs[i + 1:] if m.get_type() == "HEARTBEAT"]
    assert hb and hb[0].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_arming_is_announced_by_a_heartbeat_at_once():
    a = InProcessAgent()
    msgs = a.command(ARM, 1)
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert len(hb) == 1 and hb[0].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_setpoints_before_takeoff_are_rejected_quietly_and_bad_values_loudly():
    a = InProcessAgent()
    a.command(ARM, 1)
    mask = 0b0000_1111_1111_1000
    for _ in range(5):                  # a 20 Hz stream before takeoff: told once per sim second
        a.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 1, 1, -3, 0, 0, 0, 0, 0, 0, 0, 0)
        a.wake(1)
    assert a.texts().count("setpoint ignored: not flying (take off first)") == 1
    a = flying()
    for _ in range(2):
        a.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 1e9, 1, -3, 0, 0, 0, 0, 0, 0,
               0, 0)
        a.handle()
    assert a.texts().count("Setpoint refused: out of range") == 2
    assert abs(a.ap.core.target.pos_ned[0]) < 1e-9


def test_a_partial_setpoint_keeps_the_target_on_the_axes_it_leaves_out():
    a = flying()
    x_only = 0b0000_1111_1111_1110     # y and z ignored, velocities, accelerations and yaw ignored
    y_only = 0b0000_1111_1111_1101
    a.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, x_only, 4.0, 99, 99, 0, 0, 0, 0, 0, 0, 0, 0)
    a.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, y_only, 99, 2.0, 99, 0, 0, 0, 0, 0, 0, 0, 0)
    a.handle()
    assert a.ap.core.target.pos_ned == [4.0, 2.0, pytest.approx(-3.0)]


def test_a_mission_item_refusal_answers_with_its_own_mission_result():
    a = InProcessAgent()
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    for bad, result in (((rel, 183, 5.0), M.MAV_MISSION_UNSUPPORTED), ((11, 16, 5.0), M.MAV_MISSION_UNSUPPORTED_FRAME),
                        ((rel, 16, math.inf), M.MAV_MISSION_INVALID_PARAM7)):
        frame, command, alt = bad
        a.send("mission_count", 1, 1, 2, 0)
        a.handle()
        a.send("mission_item_int", 1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0.0, 0)
        a.handle()
        a.send("mission_item_int", 1, 1, 1, frame, command, 0, 1, 0, 0, 0, 0, 0, 0, alt, 0)
        ack = [m for m in a.handle() if m.get_type() == "MISSION_ACK"]
        assert [m.type for m in ack] == [result]
    assert a.ap.mission_items() == ()


# ---------------------------------------------------------------- the one narrow interface
def test_services_see_only_the_autopilots_requests():
    a = InProcessAgent()
    requests = a.agent.host.autopilot
    for name in REQUESTS:
        assert callable(getattr(requests, name))
    for internal in ("core", "mode", "mission", "params", "vehicle", "_messages"):
        with pytest.raises(AttributeError):
            getattr(requests, internal)


def test_the_service_template_registers_and_answers():
    a = InProcessAgent()
    TemplateService(a.agent.host).register(a.agent.registry)
    a.send("named_value_float", 0, b"x", 2.5)
    echo = [m for m in a.handle() if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert len(echo) == 1 and echo[0].value == 2.5
    assert only_ack(a.command(M.MAV_CMD_USER_1, 0.5), M.MAV_CMD_USER_1).result == Result.ACCEPTED
    assert only_ack(a.command(M.MAV_CMD_USER_1, 3.0), M.MAV_CMD_USER_1).result == Result.DENIED
