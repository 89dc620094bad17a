"""Mission protocol against a real agent: upload, download, clear, refusals, and a 4-waypoint AUTO flight;
missions as ground stations upload them (QGroundControl's MISSION_ITEM_INT sequence, NaN and INT32_MAX
fields, MAVSDK's mission plugin), the QGC-style upload also against a real ArduCopter SITL."""
from __future__ import annotations

import math
import time

import pytest

from quadswarm.geodesy import ARDUPILOT, DEFAULT_ORIGIN, Geodetic
from quadswarm.ports import free_port_block
from tests.agentproc import Gcs, InProcessAgent, M
from tests.arducopter import arducopter_or_skip, start_arducopters

ORIGIN = (DEFAULT_ORIGIN.lat, DEFAULT_ORIGIN.lon, DEFAULT_ORIGIN.alt)
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
pytestmark = pytest.mark.swarm(count=1, speedup=30)      # the `agent` fixture's vehicle


def _items(points, alt=5.0, takeoff=True, land=True):
    """QGC-style plan: home, takeoff, waypoints (n, e local m -> lat/lon), land."""
    items = [(M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, *ORIGIN[:2], ORIGIN[2])]
    if takeoff:
        items.append((REL, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0.0, 0.0, alt))
    for n, e in points:
        p = ARDUPILOT.to_geodetic((n, e, 0.0), DEFAULT_ORIGIN)
        lat, lon = p.lat, p.lon
        items.append((REL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, lat, lon, alt))
    if land:
        items.append((REL, M.MAV_CMD_NAV_LAND, 0, 0, 0.0, 0.0, 0.0))
    return items


def upload(g, items, mtype=M.MAV_MISSION_TYPE_MISSION):
    g.send("mission_count", 1, 1, len(items), mtype)
    while True:
        m = g.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), timeout=5)
        assert m is not None, "upload stalled"
        if m.get_type() == "MISSION_ACK":
            return m.type
        frame, cmd, p1, p2, lat, lon, alt = items[m.seq]
        g.send("mission_item_int", 1, 1, m.seq, frame, cmd, 0, 1, p1, p2, 0, 0,
               int(round(lat * 1e7)), int(round(lon * 1e7)), alt, mtype)


def download(g, mtype=M.MAV_MISSION_TYPE_MISSION):
    g.send("mission_request_list", 1, 1, mtype)
    mc = g.wait("MISSION_COUNT", timeout=5)
    out = []
    for seq in range(mc.count):
        g.send("mission_request_int", 1, 1, seq, mtype)
        out.append(g.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, timeout=5))
    g.send("mission_ack", 1, 1, M.MAV_MISSION_ACCEPTED, mtype)
    return out


@pytest.fixture
def agent(swarm):
    with Gcs(swarm[1].port) as g:
        g.wait_heartbeat()
        yield g


def test_four_waypoints_in_auto_each_reached(agent):
    g = agent
    pts = [(6.0, 0.0), (6.0, 6.0), (0.0, 6.0), (0.0, 0.0)]
    items = _items(pts)
    assert upload(g, items) == M.MAV_MISSION_ACCEPTED
    back = download(g)
    assert len(back) == len(items)
    assert [m.command for m in back[1:]] == [it[1] for it in items[1:]]
    assert abs(back[3].x - int(round(items[3][4] * 1e7))) <= 1
    reached = []
    positions = {}
    g.statustexts.clear()
    assert g.arm().result == M.MAV_RESULT_ACCEPTED
    assert g.set_mode("AUTO").result == M.MAV_RESULT_ACCEPTED

    def progress(g):
        m = g.last.pop("MISSION_ITEM_REACHED", None)
        if m is not None and m.seq not in reached:
            reached.append(m.seq)
            positions[m.seq] = g.position()
        return not g.armed() and 6 in reached
    g.wait_until(lambda g: g.armed(), 10, "armed")
    g.wait_until(progress, 120, "mission flown and landed")
    assert reached == [1, 2, 3, 4, 5, 6]
    for k, (n, e) in enumerate(pts, start=2):
        x, y, z = positions[k]
        assert abs(x - n) < 2.0 and abs(y - e) < 2.0 and abs(z + 5) < 0.5   # WPNAV_RADIUS 2 m
    x, y, z = g.position()
    assert abs(x) < 0.5 and abs(y) < 0.5 and abs(z) < 0.05
    mc = g.wait("MISSION_CURRENT", timeout=5)
    assert mc.seq == 6 and mc.total == len(items) and mc.mission_state == M.MISSION_STATE_COMPLETE
    assert any("Mission complete" in t for t in g.statustexts)


def test_clear_refusals_and_fence(agent):
    g = agent
    assert upload(g, _items([(3, 3)])) == M.MAV_MISSION_ACCEPTED
    g.send("mission_clear_all", 1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert g.wait("MISSION_ACK", timeout=5).type == M.MAV_MISSION_ACCEPTED
    g.send("mission_request_list", 1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert g.wait("MISSION_COUNT", timeout=5).count == 0
    # AUTO with no mission: denied
    assert g.set_mode("AUTO").result == M.MAV_RESULT_DENIED
    # an unsupported command refuses the whole upload; the previous (empty) mission stays
    bad = _items([(1, 1)]) + [(REL, M.MAV_CMD_DO_SET_SERVO, 0, 0, 0.0, 0.0, 0.0)]
    assert upload(g, bad) == M.MAV_MISSION_UNSUPPORTED
    # a takeoff without an altitude (NaN): invalid, and the ACK and the STATUSTEXT name the field
    nan_items = _items([(1, 1)])
    nan_items[1] = nan_items[1][:6] + (float("nan"),)
    g.statustexts.clear()
    assert upload(g, nan_items) == M.MAV_MISSION_INVALID_PARAM7
    g.wait_until(lambda g: any("item 1 z NaN (altitude)" in t for t in g.statustexts), 5, "why")
    g.send("mission_request_list", 1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert g.wait("MISSION_COUNT", timeout=5).count == 0
    # fence / rally: empty, uploads refused
    g.send("mission_request_list", 1, 1, M.MAV_MISSION_TYPE_FENCE)
    assert g.wait("MISSION_COUNT", timeout=5).count == 0
    g.send("mission_count", 1, 1, 3, M.MAV_MISSION_TYPE_RALLY)
    assert g.wait("MISSION_ACK", timeout=5).type == M.MAV_MISSION_UNSUPPORTED


def test_mission_item_float_and_local_frame_with_rtl(agent):
    """MISSION_ITEM (float) in LOCAL_NED, ending in RETURN_TO_LAUNCH."""
    g = agent
    assert g.param_set("RTL_ALT", 600).param_value == 600
    assert g.param_set("RTL_LOIT_TIME", 0).param_value == 0
    items = [(M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0),
             (M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, -4.0),
             (M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 1.0, 0, 5.0, -3.0, -4.0),
             (M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0)]
    g.send("mission_count", 1, 1, len(items), 0)
    while True:
        m = g.wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), timeout=5)
        if m.get_type() == "MISSION_ACK":
            assert m.type == M.MAV_MISSION_ACCEPTED
            break
        frame, cmd, p1, p2, x, y, z = items[m.seq]
        g.send("mission_item", 1, 1, m.seq, frame, cmd, 0, 1, p1, p2, 0, 0, x, y, z, 0)
    assert g.arm().result == 0
    assert g.command(M.MAV_CMD_MISSION_START).result == 0
    reached = []

    def progress(g):
        m = g.last.pop("MISSION_ITEM_REACHED", None)
        if m is not None and m.seq not in reached:
            reached.append(m.seq)
            if m.seq == 2:
                x, y, z = g.position()
                assert abs(x - 5) < 2 and abs(y + 3) < 2
        return 2 in reached and not g.armed()
    g.wait_until(lambda g: g.armed(), 10, "armed")
    g.wait_until(lambda g: g.position() is not None and g.position()[2] < -5.8 or progress(g), 120, "RTL climb")
    g.wait_until(progress, 120, "RTL landed")
    assert reached[:2] == [1, 2]
    x, y, z = g.position()
    assert abs(x) < 0.3 and abs(y) < 0.3 and abs(z) < 0.05


# ----------------------------------------------------------------------------- as ground stations upload them
NAN = float("nan")
INT32_MAX = 2**31 - 1


def qgc_plan(origin: Geodetic, points, alt=4.0):
    """The MISSION_ITEM_INT sequence QGroundControl sends an ArduPilot vehicle: a home placeholder at seq 0
    (the planned home, AMSL), then takeoff, waypoints and a landing, each with yaw (param4) NaN:
    (frame, command, p1, p2, p3, p4, x, y, z) with x/y in 1e-7 degrees."""
    def ll(n, e):
        p = ARDUPILOT.to_geodetic((n, e, 0.0), origin)
        return int(round(p.lat * 1e7)), int(round(p.lon * 1e7))
    home = ll(0.0, 0.0)
    items = [(M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, *home, origin.alt),
             (REL, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, *home, alt),
             (M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0, -1, 0, 0, 0, 0)]
    for n, e in points:
        items.append((REL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, *ll(n, e), alt))
    items.append((REL, M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, *ll(*points[-1]), 0.0))
    return items


def upload_int(send, wait, items, target=(1, 1)):
    """MISSION_COUNT, then each requested MISSION_ITEM_INT; returns the MISSION_ACK's type.
    send(name, *args), wait(types, timeout) -> message or None."""
    send("mission_count", *target, len(items), M.MAV_MISSION_TYPE_MISSION)
    while True:
        m = wait(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 10)
        assert m is not None, "upload stalled"
        if m.get_type() == "MISSION_ACK":
            return m.type
        frame, cmd, p1, p2, p3, p4, x, y, z = items[m.seq]
        send("mission_item_int", *target, m.seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z,
             M.MAV_MISSION_TYPE_MISSION)


def _fly_mission(g, n_items, timeout=150):
    """Arm, AUTO, until disarmed after the landing; returns (reached seqs, position at each)."""
    reached, where = [], {}

    def progress(g):
        m = g.last.pop("MISSION_ITEM_REACHED", None)
        if m is not None and m.seq not in reached:
            reached.append(m.seq)
            where[m.seq] = g.position()
        return not g.armed() and (n_items - 1) in reached
    assert g.arm().result == M.MAV_RESULT_ACCEPTED
    assert g.set_mode("AUTO").result == M.MAV_RESULT_ACCEPTED
    g.wait_until(lambda g: g.armed(), 10, "armed")
    g.wait_until(progress, timeout, "mission flown and landed")
    return reached, where


def test_qgc_style_upload_with_nan_yaw_is_accepted_and_flown(agent):
    g = agent
    pts = [(5.0, 0.0), (5.0, 5.0)]
    items = qgc_plan(DEFAULT_ORIGIN, pts)
    assert upload_int(g.send, lambda t, to: g.wait(t, timeout=to), items) == M.MAV_MISSION_ACCEPTED
    back = download(g)
    assert [m.command for m in back] == [it[1] for it in items]
    assert math.isnan(back[3].param4)                         # given back as uploaded
    reached, where = _fly_mission(g, len(items))
    assert reached == [1, 2, 3, 4, 5]
    for seq, (n, e) in zip((3, 4), pts):
        x, y, z = where[seq]
        assert abs(x - n) < 2.0 and abs(y - e) < 2.0 and abs(z + 4.0) < 0.5
    x, y, z = g.position()
    assert abs(x - 5) < 0.3 and abs(y - 5) < 0.3 and abs(z) < 0.05


def test_qgc_style_upload_is_accepted_by_arducopter_too():
    """The compatibility claim, checked against the real one: the same sequence, NaN yaws included, to an
    ArduCopter SITL (V4.7) is accepted, and it reads the mission back."""
    binary = arducopter_or_skip()
    port = free_port_block(1)
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="ardupilotmega")
    home = (-35.363261, 149.165230, 584.0)
    try:
        with start_arducopters(binary, [(*home, 0.0)], port, speedup=5):
            assert conn.wait_heartbeat(timeout=60) is not None
            texts = []

            def wait(types, timeout):
                deadline = time.monotonic() + timeout
                while time.monotonic() < deadline:
                    m = conn.recv_match(blocking=True, timeout=0.5)
                    if m is None:
                        continue
                    if m.get_type() == "STATUSTEXT":
                        texts.append(m.text)
                    if m.get_type() in types:
                        return m
                return None
            items = qgc_plan(Geodetic(*home), [(5.0, 0.0), (5.0, 5.0)])
            deadline = time.monotonic() + 60
            while True:
                result = upload_int(lambda name, *a: getattr(conn.mav, name + "_send")(*a), wait, items)
                # while it boots its mission store holds nothing yet: NO_SPACE and "Only 0 items are supported"
                if result != M.MAV_MISSION_NO_SPACE or time.monotonic() > deadline:
                    break
                wait(("STATUSTEXT",), 0.5)
            assert result == M.MAV_MISSION_ACCEPTED, (result, texts)
            conn.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
            mc = wait(("MISSION_COUNT",), 10)
            assert mc is not None and mc.count == len(items)
    finally:
        conn.close()


class _Link:
    """upload_int's send / wait on an InProcessAgent: every reply queued, taken in order."""

    def __init__(self, a: InProcessAgent):
        self.a, self.buf = a, []

    def send(self, name, *args):
        self.a.send(name, *args)
        self.buf += self.a.handle()

    def wait(self, types, timeout):
        while self.buf:
            m = self.buf.pop(0)
            if m.get_type() in types:
                return m
        return None


@pytest.mark.fast
def test_nan_and_int32_max_fields_take_their_defaults_in_process():
    """MISSION_ITEM_INT with x/y INT32_MAX (here), a NaN altitude (this altitude), NaN hold and acceptance
    radius (none, WPNAV_RADIUS), NaN in fields a command leaves empty (RTL; DO_CHANGE_SPEED's reserved z);
    DO_CHANGE_SPEED -2 goes back to the default speed; a download gives INT32_MAX back."""
    a = InProcessAgent()
    o = DEFAULT_ORIGIN
    east = ARDUPILOT.to_geodetic((0.0, 6.0, 0.0), o)
    items = [(M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0, 0, 0),
             (REL, M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, INT32_MAX, INT32_MAX, 3.0),
             (M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1, 0, 0, 0, NAN),
             (REL, M.MAV_CMD_NAV_WAYPOINT, NAN, NAN, NAN, NAN, INT32_MAX, int(round(east.lon * 1e7)), NAN),
             (M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 1, -2.0, -1, 0, 0, 0, NAN),
             (M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, NAN, NAN, NAN, NAN, INT32_MAX, INT32_MAX, NAN)]

    link = _Link(a)
    assert upload_int(link.send, link.wait, items) == M.MAV_MISSION_ACCEPTED, a.texts()
    it = a.ap.mission.items[3]
    assert math.isnan(it.x) and math.isnan(it.z)
    a.send("mission_request_int", 1, 1, 3, M.MAV_MISSION_TYPE_MISSION)
    back = [m for m in a.handle() if m.get_type() == "MISSION_ITEM_INT"][0]
    assert back.x == INT32_MAX and math.isnan(back.z) and math.isnan(back.param4)
    a.ap.params.set("RTL_ALT", 0)
    a.ap.params.set("RTL_LOIT_TIME", 0)
    assert [m.result for m in a.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) if m.get_type() == "COMMAND_ACK"] == [0]
    assert a.ap.set_mode(3).ok
    speeds = []
    assert a.run_until(lambda a: (a.ap.mission.current >= 4 and math.dist(a.ap.vehicle.pos_ned[:2], (0.0, 6.0)) < 0.3)
                       or speeds.append(a.ap.speed_h()), 60)
    assert 2.0 in speeds                                   # DO_CHANGE_SPEED 2 m/s while flying to item 3
    z = a.ap.vehicle.pos_ned[2]
    assert abs(z + 3.0) < 0.1                              # the NaN altitude kept the takeoff's 3 m
    assert a.run_until(lambda a: not a.ap.armed, 90)       # item 4 (-2: the default speed again), then RTL
    assert a.ap.speed_h() == 5.0
    assert math.dist(a.ap.vehicle.pos_ned[:2], (0.0, 0.0)) < 0.3


@pytest.mark.fast
@pytest.mark.parametrize("item, result, why", [
    ((REL, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, NAN), M.MAV_MISSION_INVALID_PARAM7, "item 1 z NaN (altitude)"),
    ((REL, M.MAV_CMD_NAV_LOITER_TIME, NAN, 0, 0, NAN, 0, 0, 5.0), M.MAV_MISSION_INVALID_PARAM1,
     "item 1 param1 NaN (loiter time)"),
    ((REL, M.MAV_CMD_NAV_WAYPOINT, float("inf"), 0, 0, NAN, 0, 0, 5.0), M.MAV_MISSION_INVALID_PARAM1,
     "item 1 param1 infinite (hold)"),
    ((M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 1, NAN, -1, 0, 0, 0, 0), M.MAV_MISSION_INVALID_PARAM2,
     "item 1 param2 NaN (speed)"),
    ((REL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 950_000_000, 0, 5.0), M.MAV_MISSION_INVALID_PARAM5_X,
     "item 1 x out of range (latitude)"),
])
def test_truly_invalid_fields_are_refused_by_name(item, result, why):
    a = InProcessAgent()
    items = [(M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0, 0, 0), item]

    link = _Link(a)
    assert upload_int(link.send, link.wait, items) == result
    assert f"Mission refused: {why}" in a.texts()
    assert a.ap.mission.items == []
