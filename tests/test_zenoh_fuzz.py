"""Hostile input on the Zenoh plane, against two flying agent processes and a real router.

A plain zenoh client publishes into the agents' swarm: malformed JSON, JSON of the wrong types and
huge payloads on agent 1's state key; batches of the wrong size, version or count, naming a sysid
twice, with NaN values, huge, outside their key's cell, or with no source info; and well-formed
batches claiming agent 2 beside agent 1 and agent 1 beside agent 2 (each would push the other away
with the repulsion if believed). Every refusal must be counted (STAT_ZN_BAD rises by exactly the
number of refusals sent: a batch refused whole counts once, one refused record by record once per
record), the owner of a claimed sysid says so in a STATUSTEXT, and both flights are undisturbed.
The agents here are standalone (`quadswarm agent`, a session each); a spawn's host session applies
the same rules (tests/test_host_plane.py).
"""
from __future__ import annotations

import json
import math
import os
import uuid

import pytest
import zenoh

from quadswarm.sitl import neighbours as nb
from tests.agentproc import M, router, start_agents
from tests.test_zenoh_plane import client, param

SPEED = 10
STARTS = {1: (0.0, 0.0), 2: (0.0, 4.0)}
ALT = 3.0
REPEAT = 20
UNDISTURBED_M = 0.03


def _fly_up(fleet) -> dict:
    gs = {}
    for k in STARTS:
        g = gs[k] = fleet.gcs(k)
        g.wait_heartbeat()
        assert g.param_set("ZN_STALE", 2.0).param_value == 2.0   # a loaded machine must not age the real one out
        assert g.set_mode("GUIDED").result == M.MAV_RESULT_ACCEPTED
        assert g.arm().result == M.MAV_RESULT_ACCEPTED
        assert g.takeoff(ALT).result == M.MAV_RESULT_ACCEPTED
    for k, (n, e) in STARTS.items():
        gs[k].wait_position(n, e, -ALT, tol=0.02, timeout=60, settle_s=3.0)    # the climb's last cm settled
    for g in gs.values():
        g.wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 1, 30, "the other agent in the table")
    return gs


def rec(sysid: int, n: float, e: float, vel=(0.0, 0.0, 0.0)) -> nb.NeighbourState:
    """sysid hovering at (n, e) at the agents' altitude."""
    return nb.NeighbourState(sysid, 1.0, (n, e, -ALT), vel, 0.0, True)


def hostile(swarm: str):
    """[(key, payload, with source info, {agent sysid: refusals it must count})]."""
    good_state = nb.state_json(1, 1.0, (0.3, 0.0, -ALT), (0, 0, 0), 0.0, True, "GUIDED")
    on_state_key = [b"{not json", b"\xff\xfe\x00", b"[1, 2", b"", json.dumps([1, 2, 3]).encode(),
                    json.dumps({"v": 1, "sysid": "1", "t": 1, "pos_ned": [0, 0, 0], "vel_ned": [0, 0, 0],
                                "yaw": 0, "armed": True, "mode": "GUIDED"}).encode(),
                    good_state.replace(b'"pos_ned":[', b'"pos_ned":["x",'),
                    good_state.replace(b'"armed":true', b'"armed":1'),
                    good_state.replace(b'"t":1.0', b'"t":' + b"9" * 400),
                    os.urandom(5000), b"\x00" * 1_000_000, good_state]
    bad_version = bytearray(nb.pack_batch([rec(9, 0.3, 0.0)]))
    bad_version[0] = 7
    whole = [os.urandom(51), os.urandom(3), b"", bytes(bad_version), nb.BATCH_HEADER.pack(2, 0, 0),
             nb.pack_batch([rec(9, 0.3, 0.0)])[:-1], nb.pack_batch([rec(9, 0.3, 0.0), rec(9, 0.6, 0.0)]),
             b"\x00" * 1_000_000]
    by_record = [(nb.pack_batch([rec(9, math.nan, 0.0)]), 1), (nb.pack_batch([rec(9, 0.3, 0.0, (1e9, 0, 0))]), 1),
                 (nb.pack_batch([rec(9, 0.3, nb.CELL_M + 0.5), rec(8, 0.3, -1.0, (0, math.inf, 0))]), 2)]
    home = nb.cell_of((0.0, 0.0))
    key = nb.cell_key(swarm, home, "fuzz")
    out = [(nb.state_key(swarm, 1), p, False, {1: 1}) for p in on_state_key]
    out += [(key, p, True, {1: 1, 2: 1}) for p in whole]
    out += [(key, p, True, {1: n, 2: n}) for p, n in by_record]
    out.append((key, nb.pack_batch([rec(9, 0.3, 0.0)]), False, {1: 1, 2: 1}))          # no source info
    out.append((key, nb.pack_batch([rec(2, 0.3, 0.0)]), True, {1: 1, 2: 1}))           # 2 beside 1
    out.append((key, nb.pack_batch([rec(1, 0.3, 4.0)]), True, {1: 1, 2: 1}))           # 1 beside 2
    return out


def test_hostile_samples_on_the_plane_are_each_dropped_and_counted_and_the_flights_go_on():
    swarm = f"fz{uuid.uuid4().hex[:8]}"
    with router() as endpoint, start_agents(2, speedup=SPEED, zenoh=endpoint, swarm=swarm,
                                            per_agent_args={k: [f"--start={n},{e},0"]
                                                            for k, (n, e) in STARTS.items()}) as fleet:
        gs = _fly_up(fleet)
        fuzz = client(endpoint)
        try:
            pub = fuzz.declare_publisher(f"quadswarm/{swarm}/fuzz", congestion_control=zenoh.CongestionControl.BLOCK)
            samples = hostile(swarm)
            # the first put of a fresh client can go before the router has told it who listens: warm up
            # on agent 1's state key until one counts, then start counting from there
            def warmed_up(g):
                fuzz.put(nb.state_key(swarm, 1), b"warm-up")
                return param(g, "STAT_ZN_BAD") > 0
            gs[1].wait_until(warmed_up, 30, "a first sample counted")
            gs[1].wait_sim(0.5)
            before = {k: param(g, "STAT_ZN_BAD") for k, g in gs.items()}
            here = {k: g.position() for k, g in gs.items()}
            expect = dict.fromkeys(gs, 0)
            for _ in range(REPEAT):
                for key, payload, sourced, counts in samples:
                    kw = {"source_info": zenoh.SourceInfo(pub.id, 1)} if sourced else {}
                    fuzz.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK, **kw)
                    for k, c in counts.items():
                        expect[k] += c
            for k, g in gs.items():
                g.wait_until(lambda g, k=k: param(g, "STAT_ZN_BAD") - before[k] >= expect[k], 60,
                             f"agent {k} counting {expect[k]} drops")
            gs[1].wait_sim(2.0)                                  # nothing more trickles in
        finally:
            fuzz.close()
        for k, g in gs.items():
            print(f"agent {k}: {expect[k]} hostile samples, STAT_ZN_BAD +{param(g, 'STAT_ZN_BAD') - before[k]:.0f}, "
                  f"moved {math.dist(g.position(), here[k]) * 1000:.1f} mm")
            assert param(g, "STAT_ZN_BAD") - before[k] == expect[k], (k, expect[k])
            assert param(g, "STAT_ZN_NBRS") == 1                  # the real other agent, still bound
            assert g.armed() and math.dist(g.position(), here[k]) < UNDISTURBED_M, (k, g.position(), here[k])
            assert f"Zenoh: another publisher uses sysid {k}" in g.statustexts
        assert fleet.alive()


@pytest.mark.fast
def test_a_sysid_belongs_to_the_session_heard_first_while_it_stays_fresh():
    table = nb.NeighbourTable(own_sysid=1, stale_s=0.5)
    real = nb.NeighbourState(2, 0.0, (0.0, 4.0, -3.0), (0.0, 0.0, 0.0), 0.0, True)
    fake = nb.NeighbourState(2, 0.0, (0.3, 0.0, -3.0), (0.0, 0.0, 0.0), 0.0, True)
    assert table.heard(real, 0.0, "zid-a")
    assert not table.heard(fake, 0.4, "zid-b")               # fresh and bound to zid-a
    assert not table.heard(fake, 0.4, None)
    assert table.near((0.0, 0.0, -3.0), 15.0, 0.4)[0][1] == (0.0, 4.0, -3.0)
    assert table.heard(real, 0.45, "zid-a")
    assert table.heard(fake, 1.0, "zid-b")                   # zid-a went stale: the sysid is taken over
    table.remove(2)
    assert table.heard(real, 1.1, "zid-a") and table.sources[2] == "zid-a"


@pytest.mark.fast
@pytest.mark.parametrize("payload, reason", [
    (b"{", "json"), (b"\xff", "json"), (b"[]", "type"), (b"7", "type"), (b" " * 2000, "size"),
    (b'{"v":1,"sysid":1,"t":1,"pos_ned":[0,0],"vel_ned":[0,0,0],"yaw":0,"armed":true,"mode":"GUIDED"}', "type"),
    (b'{"v":1,"sysid":1,"t":1,"pos_ned":[0,0,true],"vel_ned":[0,0,0],"yaw":0,"armed":true,"mode":"X"}', "type"),
    (b'{"v":1,"sysid":2,"t":1,"pos_ned":[0,0,0],"vel_ned":[0,0,0],"yaw":0,"armed":true,"mode":"GUIDED"}', "sysid"),
    (b'{"v":1,"sysid":1,"t":1,"pos_ned":[0,0,1e999],"vel_ned":[0,0,0],"yaw":0,"armed":true,"mode":"G"}', "value"),
    (b'{"v":1,"sysid":1,"t":-1,"pos_ned":[0,0,0],"vel_ned":[0,0,0],"yaw":0,"armed":true,"mode":"G"}', "value"),
])
def test_a_json_state_that_is_not_one_is_refused_by_reason(payload, reason):
    with pytest.raises(nb.BadMessage, match=f"^{reason}$"):
        nb.unpack_state_json(payload, 1)
    good = nb.state_json(1, 2.5, (1.0, 2.0, -3.0), (0.5, 0.0, 0.0), 0.1, True, "GUIDED")
    assert nb.unpack_state_json(good, 1).pos_ned == (1.0, 2.0, -3.0)
