"""The Zenoh neighbour plane with real agent processes, a real router and independent Zenoh sessions.

The observer here is written with zenoh alone (none of the project's helpers): it is what a
third-party logger or ground station would write against design.md's contract.
"""
from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import threading
import time
import uuid

import psutil
import pytest
import zenoh

from tests.agentproc import M, REPO, agent_cmd, free_port_block, router, start_agents, stop_process

SPEED = 10


def client(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


class Observer:
    """Every agent's state as published, and the closest approach of any two so far.

    Samples of different agents arrive at different instants: each new one is compared with the
    others brought to the same wall instant along their velocity (sim s = wall s x speedup)."""

    def __init__(self, endpoint: str, swarm: str, speed: float):
        self.speed = speed
        self.latest: dict[int, tuple[float, dict]] = {}
        self.counts: dict[int, list] = {}
        self.closest = math.inf
        self.lock = threading.Lock()
        self.session = client(endpoint)
        self.sub = self.session.declare_subscriber(f"quadswarm/{swarm}/agents/*/state", self._on)
        self.tokens: dict[int, str] = {}
        self.lsub = self.session.liveliness().declare_subscriber(f"quadswarm/{swarm}/agents/*", self._on_token,
                                                                 history=True)

    def _on(self, sample) -> None:
        wall = time.monotonic()
        doc = json.loads(sample.payload.to_bytes())
        with self.lock:
            sysid = doc["sysid"]
            self.counts.setdefault(sysid, []).append(doc["t"])
            if doc["armed"]:
                for other, (w, d) in self.latest.items():
                    if other != sysid and d["armed"]:
                        dt = (wall - w) * self.speed
                        p = [d["pos_ned"][i] + d["vel_ned"][i] * dt for i in range(3)]
                        self.closest = min(self.closest, math.dist(p, doc["pos_ned"]))
            self.latest[sysid] = (wall, doc)

    def _on_token(self, sample) -> None:
        sysid = int(str(sample.key_expr).rsplit("/", 1)[1])
        self.tokens[sysid] = str(sample.kind)

    def pos(self, sysid):
        with self.lock:
            return self.latest[sysid][1]["pos_ned"]

    def wait(self, pred, timeout=60.0, what="condition"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if pred(self):
                    return
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}")

    def close(self):
        self.session.close()


@pytest.fixture
def plane():
    with router() as endpoint:
        swarm = f"t{uuid.uuid4().hex[:8]}"
        obs = Observer(endpoint, swarm, SPEED)
        try:
            yield endpoint, swarm, obs
        finally:
            obs.close()


def test_an_observer_sees_every_agent_of_a_spawn_at_20_hz(plane):
    endpoint, swarm, obs = plane
    base = free_port_block(6)
    proc = subprocess.Popen(agent_cmd("spawn", "--count", "6", "--base-port", str(base), "--speedup", str(SPEED),
                                      "--out", "none", "--zenoh-connect", endpoint, "--swarm", swarm, "--quiet"),
                            cwd=REPO, stdin=subprocess.DEVNULL)
    try:
        obs.wait(lambda o: len(o.counts) == 6 and all(len(v) > 300 for v in o.counts.values()), 60, "six agents")
    finally:
        stop_process(proc)
    for sysid, ts in obs.counts.items():
        # messages per second of sim time; each publish falls on the first 40 ms wake-up at or after its
        # due time, so the span from the first to the last may run up to one wake-up long. A host session
        # that a loaded machine keeps from its tick for longer than a period (5 wall ms at speedup 10)
        # skips what it missed, since an observer wants the newest state and not an old one it was owed:
        # with four busy loops on this machine's two cores, 19.94-19.97 Hz over 580 s of sim time. Below
        # 19.8 over 15 s it lost more than three; above 20.2 it sent more than one per period.
        rate = (len(ts) - 1) / (ts[-1] - ts[0] - 0.04)
        assert 19.8 <= rate <= 20.2, (sysid, rate, len(ts), ts[-1] - ts[0])
    doc = obs.latest[3][1]
    assert set(doc) == {"v", "sysid", "t", "pos_ned", "vel_ned", "yaw", "armed", "mode"}
    assert doc["v"] == 1 and doc["sysid"] == 3 and doc["mode"] == "GUIDED" and doc["armed"] is False
    assert len(doc["pos_ned"]) == 3 and len(doc["vel_ned"]) == 3 and isinstance(doc["t"], float)
    assert doc["pos_ned"] == pytest.approx([0.0, 4.0, 0.0], abs=1e-3)      # line layout, 2 m apart


def param(g, name):
    return g.param_get(name).param_value


def _fly_up(fleet, alt=3.0):
    gs = [fleet.gcs(k) for k in range(1, fleet.count + 1)]
    for g in gs:
        g.wait_heartbeat()
    for g in gs:
        assert g.set_mode("GUIDED").result == M.MAV_RESULT_ACCEPTED
        assert g.arm().result == M.MAV_RESULT_ACCEPTED
        assert g.takeoff(alt).result == M.MAV_RESULT_ACCEPTED
    for g in gs:
        g.wait_until(lambda g: g.position() is not None and abs(g.position()[2] + alt) < 0.1, 60, "takeoff")
    return gs


def test_a_killed_agent_vanishes_from_the_plane_and_its_neighbours_tables(plane):
    endpoint, swarm, obs = plane
    with start_agents(3, speedup=SPEED, zenoh=endpoint, swarm=swarm) as fleet:
        g1 = fleet.gcs(1)
        g1.wait_heartbeat()
        obs.wait(lambda o: sorted(o.tokens) == [1, 2, 3], 30, "three tokens")
        g1.wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 2, 30, "two neighbours")
        t_kill = time.monotonic()
        fleet.procs[2].send_signal(signal.SIGKILL)
        obs.wait(lambda o: o.tokens[2] == "SampleKind.DELETE", 5, "token 2 gone")
        gone_sim = (time.monotonic() - t_kill) * SPEED
        assert gone_sim < 1.0, gone_sim
        g1.wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 1, 10, "agent 1 drops agent 2")
        assert obs.tokens[1] == obs.tokens[3] == "SampleKind.PUT"


@pytest.mark.parametrize("avoid", [1, 0])
def test_two_agents_told_to_swap_places_keep_apart_only_with_avoidance(plane, avoid):
    """A plain pymavlink script sends each to the other's place, no formation service."""
    endpoint, swarm, obs = plane
    starts = {1: "0,0,0", 2: "8,0,0"}
    with start_agents(2, speedup=SPEED, zenoh=endpoint, swarm=swarm,
                      per_agent_args={k: [f"--start={v}"] for k, v in starts.items()}) as fleet:
        gs = _fly_up(fleet)
        for g in gs:
            assert g.param_set("AVD_ENABLE", avoid).param_value == avoid
        obs.closest = math.inf
        gs[0].goto_local(8, 0, -3)
        gs[1].goto_local(0, 0, -3)
        for g, want in zip(gs, ((8, 0, -3), (0, 0, -3))):
            g.wait_position(*want, tol=0.1, timeout=90)
    if avoid:
        assert obs.closest >= 0.9, obs.closest          # AVD_DIST - 10 %
    else:
        assert obs.closest < 0.3, obs.closest


def test_four_agents_crossing_one_point_keep_apart_and_arrive(plane):
    endpoint, swarm, obs = plane
    starts = {1: (-6, 0), 2: (6, 0), 3: (0, -6), 4: (0, 6)}
    with start_agents(4, speedup=SPEED, zenoh=endpoint, swarm=swarm,
                      per_agent_args={k: [f"--start={n},{e},0"] for k, (n, e) in starts.items()}) as fleet:
        gs = _fly_up(fleet)
        obs.closest = math.inf
        for g, (n, e) in zip(gs, starts.values()):
            g.goto_local(-n, -e, -3)
        for g, (n, e) in zip(gs, starts.values()):
            g.wait_position(-n, -e, -3, tol=0.1, timeout=120)
    assert obs.closest >= 0.9, obs.closest


def test_agents_fly_on_without_their_router_and_rejoin_when_it_is_back():
    """The agents start before their router (order must not matter), lose it in flight, get it back."""
    port = free_port_block(1, socket.SOCK_STREAM)
    endpoint, swarm = f"tcp/127.0.0.1:{port}", f"t{uuid.uuid4().hex[:8]}"
    with start_agents(2, speedup=SPEED, zenoh=endpoint, swarm=swarm, per_agent_args={2: ["--start=0,3,0"]}) as fleet:
        gs = _fly_up(fleet)
        with router(port):
            gs[0].wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 1, 30, "a neighbour, once the router is up")
            here = gs[0].position()
        gs[0].wait_sim(5)                              # the router is gone: both fly on where they were
        assert gs[0].armed() and math.dist(gs[0].position(), here) < 0.05
        gs[0].wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 0, 30, "the neighbour dropped")
        with router(port):
            obs = Observer(endpoint, swarm, SPEED)
            try:
                obs.wait(lambda o: {1, 2} <= set(o.counts), 30, "both publishing again")
                gs[0].wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 1, 30, "the neighbour heard again")
            finally:
                obs.close()
        assert fleet.alive()


def test_garbage_on_the_plane_is_dropped_counted_and_changes_nothing(plane):
    endpoint, swarm, obs = plane
    with start_agents(1, speedup=SPEED, zenoh=endpoint, swarm=swarm) as fleet:
        (g,) = _fly_up(fleet)
        g.wait_sim(5)                       # settled at its takeoff altitude
        here = g.position()
        fuzz = client(endpoint)
        try:
            from quadswarm.sitl import neighbours as nb
            pub = fuzz.declare_publisher(f"quadswarm/{swarm}/fuzz")

            def batch(sysid, n, e):
                return nb.pack_batch([nb.NeighbourState(sysid, 1.0, (n, e, -3.0), (0, 0, 0), 0.0, True)])
            payloads = [b"", b"{not json", json.dumps({"sysid": 7, "pos_ned": "x"}).encode(), os.urandom(51),
                        os.urandom(5000), b"\x00" * 1_000_000, batch(7, math.nan, 0.0),
                        batch(7, 0.5, nb.CELL_M + 1.0),          # well-formed, but outside the key's cell
                        batch(1, 0.5, 0.0)]                      # the agent's own sysid: an impostor
            def burst(g):                   # until the router has routed the agent's interest to us
                for p in payloads:
                    for key in (f"quadswarm/{swarm}/cells/0/0/9", f"quadswarm/{swarm}/cells/0/0/xyz"):
                        fuzz.put(key, p, source_info=zenoh.SourceInfo(pub.id, 1))
                        fuzz.put(key, p)                         # no source info
                return param(g, "STAT_ZN_BAD") >= 200
            g.wait_until(burst, 60, "the garbage counted")
        finally:
            fuzz.close()
        g.wait_sim(2)
        assert param(g, "STAT_ZN_NBRS") == 0                    # the impostor never got in
        assert g.armed() and math.dist(g.position(), here) < 0.05
        assert psutil.Process(fleet.procs[1].pid).is_running()


def test_an_agent_flies_on_while_its_router_endpoint_accepts_but_never_answers():
    """A port that takes the TCP connection but never finishes Zenoh's handshake (an overloaded router,
    another service) holds zenoh.open for Zenoh's open timeout (10 s): the agent must not wait for it."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    held = []

    def accept():
        while True:
            try:
                held.append(srv.accept()[0])
            except OSError:
                return
    threading.Thread(target=accept, daemon=True).start()
    endpoint = f"tcp/127.0.0.1:{srv.getsockname()[1]}"
    try:
        with start_agents(1, speedup=SPEED, zenoh=endpoint, swarm="mute") as fleet:
            (g,) = _fly_up(fleet)                          # heartbeats, commands and the climb go on
            wall = time.monotonic()
            g.wait_sim(5.0)
            assert time.monotonic() - wall < 3.0           # 5 sim s at 10x, not stalled by an open
            assert held, "the agent never tried the endpoint"
            assert param(g, "STAT_ZN_NBRS") == 0
    finally:
        srv.close()
        for c in held:
            c.close()
