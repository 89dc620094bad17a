"""The Zenoh plane's pure parts: keys, cells, wire formats, the neighbour table and on-board avoidance."""
from __future__ import annotations

import json
import math
import random

import pytest

from quadswarm.sitl import avoidance as av
from quadswarm.sitl import neighbours as nb

pytestmark = pytest.mark.fast


def test_keys_match_the_observer_contract():
    assert nb.state_key("s1", 7) == "quadswarm/s1/agents/7/state"
    assert nb.all_states("s1") == "quadswarm/s1/agents/*/state"
    assert nb.token_key("s1", 7) == "quadswarm/s1/agents/7"
    assert nb.cell_key("s1", (-2, 3), "abc") == "quadswarm/s1/cells/-2/3/abc"
    assert nb.cell_expr("s1", (-2, 3)) == "quadswarm/s1/cells/-2/3/*"
    assert nb.sysid_of(nb.token_key("s1", 9)) == 9 and nb.sysid_of(nb.state_key("s1", 9)) == 9
    assert nb.sysid_of("quadswarm/s1/agents/999") is None and nb.sysid_of("quadswarm/s1/agents/x") is None
    for bad in ("", "a/b", "x*", "$", "a b"):
        with pytest.raises(ValueError):
            nb.check_swarm_name(bad)


def test_cells_cover_everything_within_range_wherever_the_agent_stands():
    rng = random.Random(1)
    d = 15.0
    for _ in range(300):
        here = (rng.uniform(-50, 50), rng.uniform(-50, 50), -2.0)
        # subscribed at `at`, now anywhere within the hysteresis h = d/4 of it
        at = (here[0] + rng.uniform(-d / 4, d / 4), here[1] + rng.uniform(-d / 4, d / 4), -2.0)
        cells = nb.cells_around(at, d + d / 4)
        ang, r = rng.uniform(0, 2 * math.pi), rng.uniform(0, d)
        other = (here[0] + r * math.cos(ang), here[1] + r * math.sin(ang), -2.0)
        assert nb.cell_of(other) in cells
    # and the region heard is bounded: at most 6 x 6 cells of D/2 at the default range, whatever the swarm
    assert max(len(nb.cells_around((x, x, 0), d * 1.25)) for x in (0.0, 0.3, 1.7, 7.49)) <= 36


def _state(sysid, n=1.0, e=-2.0, t=12.5, vel=(0.1, 0.2, -0.3)):
    return nb.NeighbourState(sysid, t, (n, e, -3.0), vel, 0.7, True)


def test_a_batch_round_trips_and_its_refusals_have_reasons():
    cell = nb.cell_of((1.0, -2.0))
    msg = nb.pack_batch([_state(5), _state(6, n=2.0)])
    assert len(msg) == nb.BATCH_HEADER.size + 2 * nb.RECORD.size == 108
    states, refused = nb.unpack_batch(msg, cell)
    assert refused == [] and [s.sysid for s in states] == [5, 6]
    s = states[0]
    assert s.t == 12.5 and s.pos_ned == (1.0, -2.0, -3.0) and s.armed
    assert s.vel_ned == pytest.approx((0.1, 0.2, -0.3), abs=1e-6)
    whole = {                                    # refused whole: one reason
        "size": [msg[:-1], msg + b"x", b"", b"\x02"],
        "version": [bytes([1]) + msg[1:], json.dumps({"sysid": 5}).encode()],
        "count": [nb.BATCH_HEADER.pack(2, 0, 0), nb.BATCH_HEADER.pack(2, 0, 251) + bytes(251 * 52)],
        "duplicate": [nb.pack_batch([_state(5), _state(5, n=3.0)])],
    }
    for reason, payloads in whole.items():
        for p in payloads:
            with pytest.raises(nb.BadMessage) as e:
                nb.unpack_batch(p, cell)
            assert str(e.value) == reason
    # refused record by record: the good ones in the same batch are taken
    bad = [_state(0), _state(251), _state(7, n=math.nan), _state(8, n=1e9), _state(9, t=-1.0),
           _state(10, vel=(math.inf, 0, 0)), _state(11, n=1.0 + nb.CELL_M)]
    states, refused = nb.unpack_batch(nb.pack_batch([_state(5), *bad]), cell)
    assert [s.sysid for s in states] == [5]
    assert refused == ["sysid", "sysid", "value", "value", "value", "value", "cell"]


def test_take_batch_binds_a_sysid_to_its_first_source_and_refuses_the_receivers_own():
    cell = nb.cell_of((1.0, -2.0))
    table = nb.NeighbourTable(own_sysid=1, stale_s=0.5)
    own = lambda sysid: sysid == 1  # noqa: E731
    batch = nb.pack_batch([_state(2), _state(3, n=2.0)])
    assert nb.take_batch(batch, cell, "zid-a", 0.0, table, own) == (2, [])
    assert nb.take_batch(batch, cell, None, 0.1, table, own) == (0, ["source"])
    assert nb.take_batch(batch, cell, "zid-b", 0.2, table, own) == (0, ["impostor", "impostor"])
    assert nb.take_batch(nb.pack_batch([_state(1)]), cell, "zid-a", 0.2, table, own) == (0, ["impostor"])
    assert nb.take_batch(b"junk", cell, "zid-a", 0.2, table, own) == (0, ["version"])
    assert nb.take_batch(batch, cell, "zid-b", 1.0, table, own) == (2, [])     # zid-a went stale: taken over


def test_state_json_has_the_design_fields():
    doc = json.loads(nb.state_json(3, 1.25, (1, 2, -3), (0, 0, 0.5), 0.1, False, "GUIDED"))
    assert set(doc) == {"v", "sysid", "t", "pos_ned", "vel_ned", "yaw", "armed", "mode"}
    assert doc["v"] == 1 and doc["sysid"] == 3 and doc["pos_ned"] == [1, 2, -3] and doc["mode"] == "GUIDED"


def test_table_ranges_staleness_and_removal():
    t = nb.NeighbourTable(own_sysid=1, stale_s=0.5)
    t.heard(nb.NeighbourState(1, 0.0, (0, 0, 0), (0, 0, 0), 0, True), 0.0)        # itself: ignored
    t.heard(nb.NeighbourState(2, 0.0, (3, 0, 0), (1, 0, 0), 0, True), 0.0)
    t.heard(nb.NeighbourState(3, 0.0, (20, 0, 0), (0, 0, 0), 0, True), 0.0)
    near = t.near((0, 0, 0), 5.0, 0.2)
    assert [n[0] for n in near] == [2] and near[0][1] == pytest.approx((3.2, 0, 0))   # brought forward
    assert len(t) == 2
    t.prune(0.6)
    assert len(t) == 0
    t.heard(nb.NeighbourState(2, 1.0, (3, 0, 0), (0, 0, 0), 0, True), 1.0)
    t.remove(2)
    assert t.near((0, 0, 0), 5.0, 1.0) == []


S = av.AvoidSettings(dist=1.0, k_rep=2.0, brake_accel=1.0, sidestep=1.0)


def test_repulsion_pushes_apart_and_matches_eqs_6_5_to_6_8():
    nbrs = [(2, (0.6, 0.0, 0.0), (0, 0, 0), 0.6)]
    off = av.repulsion((0.0, 0.0, 0.0), 1, nbrs, S)
    assert off == pytest.approx((-2.0 * 0.4, 0, 0))                # k_rep (d - r) u, u from j to i
    assert av.repulsion((0.0, 0.0, 0.0), 1, [(2, (1.2, 0, 0), (0, 0, 0), 1.2)], S) == (0, 0, 0)
    # coincident vehicles split deterministically, in opposite directions
    a = av.repulsion((0, 0, 0), 1, [(2, (0, 0, 0), (0, 0, 0), 0)], S)
    b = av.repulsion((0, 0, 0), 2, [(1, (0, 0, 0), (0, 0, 0), 0)], S)
    assert a[0] > 0 and b[0] < 0


def test_repulsion_never_attracts():
    rng = random.Random(2)
    for _ in range(500):
        own = tuple(rng.uniform(-3, 3) for _ in range(3))
        nbrs = [(k, tuple(rng.uniform(-3, 3) for _ in range(3)), (0, 0, 0), 0) for k in range(2, 6)]
        for n in nbrs:
            f = av.repulsion(own, 1, [n], S)
            away = tuple(o - q for o, q in zip(own, n[1]))
            assert sum(a * b for a, b in zip(f, away)) >= -1e-12    # each term points away from its neighbour
        assert all(math.isfinite(x) for x in av.repulsion(own, 1, nbrs, S))


def test_braking_holds_the_closing_speed_and_steps_right():
    # i at the origin flying north at 3 m/s toward j, 3 m ahead and still
    nbrs = [(2, (3.0, 0.0, 0.0), (0.0, 0.0, 0.0), 3.0)]
    vel, withheld = av.limit_velocity((0.0, 0.0, 0.0), 1, (3.0, 0.0, 0.0), nbrs, S)
    allowed = math.sqrt(2 * 1.0 * (3.0 - 1.0))
    assert vel[0] == pytest.approx(allowed) and withheld == pytest.approx(3.0 - allowed)
    assert vel[1] == pytest.approx(withheld)                       # north's right is east
    # j flying toward i is j's own business, and j steps to its right (west): they pass apart
    vel_j, _ = av.limit_velocity((3.0, 0.0, 0.0), 2, (-3.0, 0.0, 0.0), [(1, (0, 0, 0), (0, 0, 0), 3.0)], S)
    assert vel_j[1] < 0
    # side by side at the same velocity (a formation leg): no braking at all
    vel, withheld = av.limit_velocity((0, 0, 0), 1, (1.0, 0, 0), [(2, (1.5, 0, 0), (1.0, 0, 0), 1.5)], S)
    assert withheld == 0 and vel == (1.0, 0, 0)
