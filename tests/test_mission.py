"""Mission protocol against a real agent: upload, download, clear, refusals, and a 4-waypoint AUTO flight."""
from __future__ import annotations

import pytest

from quadswarm.geodesy import ARDUPILOT, DEFAULT_ORIGIN
from tests.agentproc import M, start_agents

ORIGIN = (DEFAULT_ORIGIN.lat, DEFAULT_ORIGIN.lon, DEFAULT_ORIGIN.alt)
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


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
def agent():
    with start_agents(1, speedup="30") as fleet:
        g = fleet.gcs(1)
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
    # a NaN altitude: invalid
    nan_items = _items([(1, 1)])
    nan_items[2] = nan_items[2][:6] + (float("nan"),)
    assert upload(g, nan_items) == M.MAV_MISSION_INVALID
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
