"""One agent process (a `Swarm` of one), pymavlink as the ground station, real UDP sockets on loopback;
and the `quadswarm agent` command line itself (its --params file, its bad flags).

Agents run at --speedup 10 (or more); every assertion about time is on the agent's sim clock
(time_boot_ms), waits are bounded by deadlines.
"""
from __future__ import annotations

import math
import os
import socket
import subprocess

import pytest

from quadswarm.testing import Swarm
from tests.agentproc import REPO, Gcs, M, agent_cmd, start_agents

pytestmark = pytest.mark.swarm(count=1, speedup=25)      # the `agent` fixture's vehicle


@pytest.fixture
def agent(swarm):
    with Gcs(swarm[1].port) as g:
        g.wait_heartbeat()
        yield swarm[1], g


def test_identity_params_mission_and_a_flight(agent):
    vehicle, g = agent
    hb = g.wait_heartbeat()
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 4 and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

    # AUTOPILOT_VERSION on REQUEST_MESSAGE: ACK first, then the message
    ack = g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    av = g.wait("AUTOPILOT_VERSION", timeout=5)
    assert av is not None
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST):
        assert av.capabilities & cap
    assert av.uid != 0

    # the full parameter list: consistent count, every index once
    g.send("param_request_list", 1, 1)
    seen = {}
    count = None
    while True:
        m = g.wait("PARAM_VALUE", timeout=5)
        assert m is not None, f"param list stalled at {len(seen)}/{count}"
        count = m.param_count if count is None else count
        assert m.param_count == count
        seen[m.param_index] = (m.param_id, m.param_value)
        if len(seen) == count:
            break
    assert sorted(seen) == list(range(count))
    names = {n: v for n, v in seen.values()}
    assert names["SYSID_THISMAV"] == 1
    for n in ("WPNAV_SPEED", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "RTL_ALT", "LAND_SPEED", "AVD_DIST"):
        assert n in names

    # PARAM_SET echoed, takes effect (re-read), a refused one echoes the old value
    m = g.param_set("WPNAV_SPEED", 300)
    assert m is not None and m.param_value == 300
    assert g.param_get("WPNAV_SPEED").param_value == 300
    m = g.param_set("WPNAV_SPEED", float("nan"))
    assert m.param_value == 300
    m = g.param_set("SYSID_THISMAV", 7)
    assert m.param_value == 1

    # an empty mission
    g.send("mission_request_list", 1, 1, M.MAV_MISSION_TYPE_MISSION)
    mc = g.wait("MISSION_COUNT", timeout=5)
    assert mc is not None and mc.count == 0

    # arm, take off to 5 m, hold
    assert g.arm().result == M.MAV_RESULT_ACCEPTED
    assert g.takeoff(5.0).result == M.MAV_RESULT_ACCEPTED
    t0 = g.sim_time
    g.wait_until(lambda g: g.armed(), 10, "armed heartbeat")
    g.wait_position(0, 0, -5, 0.2, timeout=60)
    climb_s = g.sim_time - t0
    assert 1.5 < climb_s < 10, climb_s          # 5 m at <= 2.5 m/s with acceleration limits
    g.wait_sim(3)
    x, y, z = g.position()
    assert abs(z + 5) < 0.1 and math.hypot(x, y) < 0.1
    es = g.wait("EXTENDED_SYS_STATE", timeout=5)
    assert es.landed_state == M.MAV_LANDED_STATE_IN_AIR

    # a GUIDED setpoint: 6 m north-east and 1 m up; WPNAV_SPEED 3 m/s shapes it
    g.goto_local(4, 3, -6)
    t0 = g.sim_time
    g.wait_position(4, 3, -6, 0.2, timeout=60)
    assert g.sim_time - t0 > 5 / 3.0           # no faster than the speed limit
    g.wait_sim(3)
    x, y, z = g.position()
    assert abs(x - 4) < 0.1 and abs(y - 3) < 0.1 and abs(z + 6) < 0.1
    att = g.wait("ATTITUDE", timeout=5)
    assert abs(att.roll) < 0.05 and abs(att.pitch) < 0.05
    gp = g.wait("GLOBAL_POSITION_INT", timeout=5)
    assert abs(gp.relative_alt - 6000) < 150

    # LAND: descends, disarms on touchdown, stays on the ground
    assert g.set_mode("LAND").result == M.MAV_RESULT_ACCEPTED
    g.wait_until(lambda g: not g.armed() and g.mode() == 9, 90, "disarmed after LAND")
    x, y, z = g.position()
    assert abs(z) < 0.05 and abs(x - 4) < 0.3 and abs(y - 3) < 0.3
    es = g.wait("EXTENDED_SYS_STATE", timeout=5)
    assert es.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert any("Disarming" in t for t in g.statustexts)
    assert vehicle.alive


def test_refusals_leave_the_vehicle_where_it_is(agent):
    _, g = agent
    # arm while not healthy: GPS lost
    assert g.param_set("SIM_GPS_DISABLE", 1).param_value == 1
    g.wait_until(lambda g: "SYS_STATUS" in g.last and
                 not g.last["SYS_STATUS"].onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS, 10, "GPS bad")
    assert not g.last["SYS_STATUS"].onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    ack = g.arm()
    assert ack.result == M.MAV_RESULT_DENIED
    g.wait_until(lambda g: any("GPS" in t for t in g.statustexts), 5, "PreArm STATUSTEXT")
    g.wait_sim(1.5)
    assert not g.armed()
    assert g.param_set("SIM_GPS_DISABLE", 0).param_value == 0

    # unknown mode
    ack = g.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99)
    assert ack.result == M.MAV_RESULT_DENIED
    g.wait_sim(1.5)
    assert g.mode() == 4
    # an unsupported command still gets its ACK
    ack = g.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    # out-of-int32 and NaN command params: refused, the agent lives on
    ack = g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 1e20, 1e6)
    assert ack.result == M.MAV_RESULT_DENIED
    ack = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, float("nan"))
    assert ack.result == M.MAV_RESULT_DENIED
    ack = g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float("inf"))
    assert ack.result == M.MAV_RESULT_DENIED

    # fly to 3 m, then a NaN setpoint: refused, the vehicle holds
    assert g.arm().result == M.MAV_RESULT_ACCEPTED
    assert g.takeoff(3).result == M.MAV_RESULT_ACCEPTED
    g.wait_position(0, 0, -3, 0.1, timeout=60, settle_s=2)
    g.statustexts.clear()
    nan = float("nan")
    g.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000,
           nan, 5.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0)
    g.send("set_position_target_global_int", 0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b0000_1111_1111_1000,
           0, 0, float("inf"), 0, 0, 0, 0, 0, 0, 0, 0)
    g.wait_until(lambda g: sum("not finite" in t for t in g.statustexts) >= 2, 5, "setpoint refusals")
    g.wait_sim(3)
    x, y, z = g.position()
    assert abs(x) < 0.1 and abs(y) < 0.1 and abs(z + 3) < 0.1

    # disarm in the air: refused without the force code
    ack = g.disarm()
    assert ack.result == M.MAV_RESULT_DENIED
    g.wait_sim(1.5)
    assert g.armed()
    # a takeoff while flying fails
    assert g.takeoff(5).result in (M.MAV_RESULT_FAILED, M.MAV_RESULT_DENIED)
    # force disarm: motors off, it falls
    ack = g.disarm(force=True)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    g.wait_until(lambda g: not g.armed(), 5, "force-disarmed")
    g.wait_until(lambda g: g.position()[2] > -0.05, 30, "fell to the ground")


def test_garbage_counted_and_agent_still_answers(agent):
    vehicle, g = agent
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    # random bytes, a truncated frame, a frame with a bad CRC
    hb = g.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(g.mav)
    bad_crc = hb[:-1] + bytes([hb[-1] ^ 0xFF])
    for data in (os.urandom(200), b"\xfd\x09\x00", bad_crc, b"", b"\x00" * 1000):
        s.sendto(data, ("127.0.0.1", vehicle.port))
    s.close()
    g.wait_sim(1.0)
    g.wait_until(lambda g: (g.param_get("STAT_BADPKT") or g.last["PARAM_VALUE"]).param_value >= 3, 10,
                 "STAT_BADPKT counting the garbage")
    st = g.wait("SYS_STATUS", timeout=5)
    assert st.errors_comm >= 3
    # still answers PING and TIMESYNC (sim-time based)
    g.send("ping", 123456, 7, 0, 0)
    p = g.wait("PING", lambda m: m.seq == 7, timeout=5)
    assert p is not None and p.time_usec == 123456 and p.target_system == 255
    g.send("timesync", 0, 999)
    ts = g.wait("TIMESYNC", lambda m: m.ts1 == 999, timeout=5)
    assert ts is not None and abs(ts.tc1 / 1e9 - g.sim_time) < 2.0


def test_message_intervals_and_data_streams(agent):
    _, g = agent
    # ATTITUDE at 25 Hz sim (one per 40 ms wake, the default --wake-ms); faster requests are capped there
    for us, hz in ((40000, 25.0), (5000, 25.0), (200000, 5.0)):
        ack = g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, us)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        g.wait_sim(0.5)
        stamps = []
        while len(stamps) < 2 * hz:
            m = g.wait("ATTITUDE", timeout=5)
            stamps.append(m.time_boot_ms)
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000.0)
        assert abs(rate - hz) < 0.05 * hz, (us, rate)
    # switch off LOCAL_POSITION_NED, then REQUEST_DATA_STREAM POSITION at 2 Hz brings it back
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1).result == 0
    g.wait_sim(0.5)
    g.last.pop("LOCAL_POSITION_NED", None)
    g.wait_sim(3)
    assert "LOCAL_POSITION_NED" not in g.last
    g.send("request_data_stream", 1, 1, M.MAV_DATA_STREAM_POSITION, 2, 1)
    first = g.wait("LOCAL_POSITION_NED", timeout=5)
    second = g.wait("LOCAL_POSITION_NED", timeout=5)
    assert abs((second.time_boot_ms - first.time_boot_ms) - 500) <= 25
    # unknown message for an interval: denied
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5).result == M.MAV_RESULT_DENIED
    # home and origin on request
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == 0
    home = g.wait("HOME_POSITION", timeout=5)
    assert home is not None and home.x == 0 and home.altitude == 488000
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN).result == 0
    org = g.wait("GPS_GLOBAL_ORIGIN", timeout=5)
    assert org.latitude == 473977420 and org.longitude == 85455940
    st = g.wait("SYS_STATUS", timeout=5)
    need = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK
    for field in ("onboard_control_sensors_present", "onboard_control_sensors_enabled",
                  "onboard_control_sensors_health"):
        assert getattr(st, field) & need == need
    gps = g.wait("GPS_RAW_INT", timeout=5)
    assert gps.fix_type == 3
    stime = g.wait("SYSTEM_TIME", timeout=5)
    assert stime.time_boot_ms > 0 and stime.time_unix_usec > 1.6e15


@pytest.mark.swarm(count=1, speedup=30, layout=[(2, -1, 0)])
def test_global_setpoint_offset_frames_and_rtl(swarm):
    with Gcs(swarm[1].port) as g:
        g.wait_heartbeat()
        for name, v in (("RTL_ALT", 800), ("RTL_LOIT_TIME", 1000)):
            assert g.param_set(name, v).param_value == v
        assert g.arm().result == 0 and g.takeoff(4).result == 0
        # Offsets are taken from where the vehicle is when they arrive: let it settle first.
        g.wait_position(2, -1, -4, 0.15, timeout=60, settle_s=5)
        # LOCAL_OFFSET_NED: 3 m north of where it is
        g.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, 0b0000_1111_1111_1000,
               3.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
        g.wait_position(5, -1, -4, 0.15, timeout=60, settle_s=5)
        # BODY_OFFSET_NED with a yaw of +90 deg (set by CONDITION_YAW): forward becomes east
        assert g.command(M.MAV_CMD_CONDITION_YAW, 90, 0, 1, 0).result == M.MAV_RESULT_ACCEPTED
        g.wait_until(lambda g: "ATTITUDE" in g.last and abs(g.last["ATTITUDE"].yaw - math.pi / 2) < 0.03, 30, "yaw")
        g.wait_sim(1)
        g.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_BODY_OFFSET_NED, 0b0000_1111_1111_1000,
               2.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
        g.wait_position(5, 1, -4, 0.15, timeout=60)
        # GLOBAL_RELATIVE_ALT_INT: the point 10 m north of the origin at 6 m above home
        from quadswarm.geodesy import ARDUPILOT, DEFAULT_ORIGIN
        p = ARDUPILOT.to_geodetic((10.0, 0.0, 0.0), DEFAULT_ORIGIN)
        lat, lon = p.lat, p.lon
        g.send("set_position_target_global_int", 0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
               0b0000_1111_1111_1000, int(round(lat * 1e7)), int(round(lon * 1e7)), 6.0, 0, 0, 0, 0, 0, 0, 0, 0)
        g.wait_position(10, 0, -6, 0.15, timeout=60)
        # velocity setpoint: 1 m/s east; when the stream stops, GUID_TIMEOUT (3 s) later it brakes and holds
        g.send("set_position_target_local_ned", 0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1111_1100_0111,
               0, 0, 0, 0.0, 1.0, 0.0, 0, 0, 0, 0, 0)
        g.wait_sim(2.2)
        vel = g.wait("LOCAL_POSITION_NED", timeout=5)
        assert abs(vel.vy - 1.0) < 0.1 and abs(vel.vx) < 0.1
        g.wait_sim(6)
        vel = g.wait("LOCAL_POSITION_NED", timeout=5)
        assert abs(vel.vy) < 0.05 and 2.5 < vel.y < 4.5
        # RTL: climbs to 8 m, returns above its start (2, -1), lands and disarms
        assert g.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == 0
        g.wait_until(lambda g: g.position()[2] < -7.8, 60, "RTL climb")
        g.wait_until(lambda g: not g.armed(), 120, "RTL landed + disarmed")
        x, y, z = g.position()
        assert abs(x - 2) < 0.3 and abs(y + 1) < 0.3 and abs(z) < 0.05
        assert g.mode() == 6


@pytest.mark.swarm(count=1, speedup=10)
def test_gcs_failsafe_brakes_then_lands(swarm):
    # heartbeats come on wall time: at --speedup 10 and 50 Hz they are 0.2 s of sim time apart
    with Gcs(swarm[1].port, heartbeat_hz=50) as g:
        g.wait_heartbeat()
        for name, v in (("FS_GCS_ENABLE", 7), ("FS_GCS_TIMEOUT", 3), ("FS_GCS_HOLD", 4)):
            assert g.param_set(name, v).param_value == v
        assert g.arm().result == 0 and g.takeoff(3).result == 0
        g.wait_position(0, 0, -3, 0.2, timeout=60)
        g.stop_heartbeats()                            # the GCS goes silent (telemetry still received)
        g.wait_until(lambda g: g.mode() == 17, 30, "BRAKE on GCS loss")
        t_brake = g.sim_time
        g.wait_until(lambda g: g.mode() == 9, 30, "LAND after hold")
        assert 3.5 <= g.sim_time - t_brake <= 5.0
        g.wait_until(lambda g: not g.armed(), 60, "landed + disarmed")
        assert any("GCS Failsafe" in t for t in g.statustexts)


def test_params_file_loaded_and_saved(tmp_path):
    pf = tmp_path / "agent.parm"
    pf.write_text("WPNAV_SPEED 350\nRTL_ALT,2500\n# comment\n")
    with start_agents(1, speedup="20", extra_args=["--params", str(pf)]) as fleet:
        g = fleet.gcs(1)
        g.wait_heartbeat()
        assert g.param_get("WPNAV_SPEED").param_value == 350
        assert g.param_get("RTL_ALT").param_value == 2500
        assert g.param_set("LAND_SPEED", 70).param_value == 70
    text = pf.read_text()
    assert "LAND_SPEED 70" in text and "WPNAV_SPEED 350" in text


@pytest.mark.parametrize("args, needle", [
    (["--sysid", "0"], "--sysid"),
    (["--speedup", "-3"], "--speedup"),
    (["--speedup", "nan"], "--speedup"),
    (["--start", "1,2"], "--start"),
    (["--origin", "95,0,0"], "--origin"),
    (["--out", "udp:localhost"], "udp:HOST:PORT"),
    (["--port", "70000"], "port"),
    (["--out", "udp:no-such-host.invalid:14550"], "cannot resolve"),
    (["--bogus"], "unrecognized"),
])
def test_bad_flags_one_line_exit_2(args, needle):
    r = subprocess.run(agent_cmd("agent", *args), cwd=REPO, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) <= 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_port_in_use_names_the_agent():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        r = subprocess.run(agent_cmd("agent", "--sysid", "5", "--port", str(port), "--out", "none"), cwd=REPO,
                           capture_output=True, text=True, timeout=30)
    finally:
        s.close()
    assert r.returncode == 1 and "sysid 5" in r.stderr and "Traceback" not in r.stderr


def _climb_profile(speedup: str):
    """Sim seconds from the takeoff ACK's time to 1, 2 and 2.9 m, as seen in 25 Hz LOCAL_POSITION_NED."""
    with Swarm(1, speedup=speedup) as swarm, Gcs(swarm[1].port) as g:
        g.wait_heartbeat()
        assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 40000).result == 0
        assert g.arm().result == 0
        assert g.takeoff(3.0).result == 0
        start = g.wait("LOCAL_POSITION_NED", timeout=5).time_boot_ms
        marks, out = [1.0, 2.0, 2.9], []
        while marks:
            m = g.wait("LOCAL_POSITION_NED", timeout=10)
            assert m is not None
            if -m.z >= marks[0]:
                out.append((m.time_boot_ms - start) / 1000.0)
                marks.pop(0)
        return out


def test_sim_time_behaviour_does_not_depend_on_speedup():
    slow = _climb_profile("2")
    fast = _climb_profile("50")
    # the same climb in sim time; the slack is one wake-up on each side plus one telemetry period
    assert all(abs(a - b) <= 0.12 for a, b in zip(slow, fast)), (slow, fast)


def test_ftp_requests_are_refused_at_once(agent):
    import struct
    _, g = agent
    path = b"@PARAM/param.pck"
    req = struct.pack("<HBBBBBBI", 41, 0, 4, len(path), 0, 0, 0, 0) + path
    g.send("file_transfer_protocol", 0, 1, 1, list(req.ljust(251, b"\x00")))
    m = g.wait("FILE_TRANSFER_PROTOCOL", timeout=5)
    assert m is not None
    seq, _sess, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(m.payload))
    assert (seq, opcode, size, req_opcode, m.payload[12]) == (42, 129, 1, 4, 10)   # NAK FileNotFound
