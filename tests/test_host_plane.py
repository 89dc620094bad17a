"""One Zenoh session per host: agents that meet at their host's board, the host session that carries them.

Real agent processes (`quadswarm.testing.Swarm`, the board and host session a spawn has), a real
router, real Zenoh clients as the other hosts and the hostile publishers, real pymavlink peers.
Every wait is on a condition with a deadline; assertions are on sim time, counts and distances.
"""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import threading
import time
import uuid

import numpy as np
import psutil
import pytest
import zenoh

from quadswarm.board import REASONS, REMOTE, Board, SlotWriter
from quadswarm.sitl import neighbours as nb
from quadswarm.sitl.host_session import HostSession, HostSettings
from quadswarm.testing import Swarm
from tests.agentproc import M, REPO, Gcs, agent_cmd, free_port_block, router, stop_process
from tests.test_zenoh_plane import client, param

SPEED = 10
ALT = 3.0
AVD_DIST = 1.0


def _up(swarm, sysids, alt=ALT) -> dict:
    gs = {k: Gcs(swarm[k].port, k) for k in sysids}
    for g in gs.values():
        g.wait_heartbeat()
        assert g.set_mode("GUIDED").result == M.MAV_RESULT_ACCEPTED
        assert g.arm().result == M.MAV_RESULT_ACCEPTED
        assert g.takeoff(alt).result == M.MAV_RESULT_ACCEPTED
    for g in gs.values():
        g.wait_until(lambda g: g.position() is not None and abs(g.position()[2] + alt) < 0.1, 60, "takeoff")
    return gs


def _close(gs):
    for g in gs.values():
        g.close()


def _wait(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def test_two_agents_on_one_board_hear_each_other_and_neither_opens_a_zenoh_session():
    with Swarm(2, speedup=SPEED) as swarm:
        gs = {k: Gcs(swarm[k].port, k) for k in (1, 2)}
        try:
            for g in gs.values():
                g.wait_heartbeat()
                g.wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 1, 30, "the other agent, from the board")
            # the agents' only sockets are their own MAVLink ports: no TCP, so no Zenoh session of their own
            for v in swarm:
                conns = psutil.Process(v.pid).net_connections(kind="inet")
                assert [c.type for c in conns] == [2] and conns[0].laddr.port == v.port, conns
            assert swarm.board.header["connected"][0] == 1
        finally:
            _close(gs)


@pytest.mark.parametrize("lockstep", [False, True], ids=["paced", "lockstep"])
def test_a_head_on_swap_on_one_board_passes_at_0_9_avd_dist(lockstep):
    """A plain pymavlink script sends each to the other's place: only the on-board avoidance, reading the
    other vehicle from the board, keeps them apart."""
    with Swarm(2, speedup=SPEED, spacing=8.0, lockstep=lockstep) as swarm:
        gs = _up(swarm, (1, 2))
        try:
            start = {k: tuple(swarm[k].start_ned) for k in (1, 2)}
            gs[1].goto_local(start[2][0], start[2][1], -ALT)
            gs[2].goto_local(start[1][0], start[1][1], -ALT)
            for k, other in ((1, 2), (2, 1)):
                gs[k].wait_position(start[other][0], start[other][1], -ALT, tol=0.1, timeout=90)
            closest = swarm.min_separation()
        finally:
            _close(gs)
    print(f"{'lockstep' if lockstep else 'paced'}: closest {closest:.3f} m")
    assert 0.9 * AVD_DIST <= closest < 8.0, closest


class Remote:
    """Another host of one vehicle, written with zenoh alone: its token and a batch every 50 ms wall."""

    def __init__(self, endpoint, swarm, sysid, pos_ned):
        self.session = client(endpoint)
        self.token = self.session.liveliness().declare_token(nb.token_key(swarm, sysid))
        self.pub = self.session.declare_publisher(nb.cell_key(swarm, nb.cell_of(pos_ned), "remote"))
        self.state = nb.NeighbourState(sysid, 1.0, pos_ned, (0.0, 0.0, 0.0), 0.0, True)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        n = 0
        while not self.stop.wait(0.05):
            n += 1
            self.pub.put(nb.pack_batch([self.state]), source_info=zenoh.SourceInfo(self.pub.id, n))

    def vanish(self):
        """The vehicle dies: its batches stop and its token goes."""
        self.stop.set()
        self.thread.join()
        self.token.undeclare()

    def close(self):
        self.stop.set()
        self.session.close()


def test_a_remote_vehicle_appears_through_the_host_session_and_leaves_when_its_token_goes():
    # ZN_STALE 10 s: a neighbour that left before that can only have gone with its token
    with Swarm(1, speedup=SPEED, params={"ZN_STALE": 10}) as swarm:
        g = Gcs(swarm[1].port, 1)
        remote = Remote(swarm.router, swarm.name, 42, (1.5, 0.5, 0.0))
        try:
            g.wait_heartbeat()
            g.wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 1, 30, "the remote vehicle, from the host session")
            slot = swarm.board.remote[41]
            assert slot["state"] == REMOTE and tuple(slot["pos_ned"]) == (1.5, 0.5, 0.0)
            assert param(g, "STAT_ZN_RX") > 0
            remote.vanish()
            t_gone = swarm.sim_time(1)
            g.wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 0, 30, "the remote vehicle gone with its token")
            assert swarm.sim_time(1) - t_gone < 5.0          # well inside ZN_STALE: the token did it
            assert swarm.board.remote[41]["state"] != REMOTE
        finally:
            remote.close()
            g.close()


def test_a_standalone_agent_and_a_spawns_vehicles_hear_each_other():
    with Swarm(2, speedup=SPEED) as swarm:
        port = free_port_block(1)
        lone = subprocess.Popen(agent_cmd("agent", "--sysid", "3", "--port", str(port), "--start", "2,1,0",
                                          "--speedup", str(SPEED), "--out", "none", "--zenoh-connect", swarm.router,
                                          "--swarm", swarm.name), cwd=REPO, stdin=subprocess.DEVNULL)
        gs = {k: Gcs(swarm[k].port, k) for k in (1, 2)}
        gs[3] = Gcs(port, 3)
        try:
            for k, g in gs.items():
                g.wait_heartbeat()
                g.wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 2, 30, f"sysid {k}: both others")
            _wait(lambda: set(swarm.states()) == {1, 2, 3}, 30, "the observer sees all three")
        finally:
            _close(gs)
            stop_process(lone)


def _cell_batch(*states) -> bytes:
    return nb.pack_batch(list(states))


def _rec(sysid, n, e, t=1.0, vel=(0.0, 0.0, 0.0)):
    return nb.NeighbourState(sysid, t, (n, e, -ALT), vel, 0.0, True)


def test_hostile_batches_are_refused_by_the_host_session_counted_by_reason_and_change_nothing():
    """Malformed batches, a record outside its batch's cell, a record naming a live local sysid (a second
    host claiming it), non-finite values, no source info, junk on a local vehicle's state key: each refused
    and counted once per refusal, by reason, in the board's header and in the agents' STAT_ZN_BAD; the owner
    of the claimed sysid says so; neither flight is disturbed."""
    with Swarm(2, speedup=SPEED) as swarm:
        gs = _up(swarm, (1, 2))
        fuzz = client(swarm.router)
        try:
            for k, g in gs.items():
                n, e, _ = swarm[k].start_ned
                g.wait_position(n, e, -ALT, tol=0.02, timeout=60, settle_s=3.0)    # the climb's last cm settled
                g.wait_until(lambda g: param(g, "STAT_ZN_NBRS") == 1, 30, "the other agent")
            pub = fuzz.declare_publisher(f"quadswarm/{swarm.name}/fuzz")
            key = nb.cell_key(swarm.name, (0, 0), "fuzz")
            h = swarm.board.header

            def warmed_up():          # until the router routes the host session's interest to us
                fuzz.put(key, b"", source_info=zenoh.SourceInfo(pub.id, 1))
                return h["dropped"][0] > 0
            _wait(warmed_up, 30, "a first refusal counted")
            time.sleep(0.2)
            before = h["dropped_by"][0].copy()
            here = {k: g.position() for k, g in gs.items()}
            bad_version = bytearray(_cell_batch(_rec(9, 0.3, 0.0)))
            bad_version[0] = 1
            samples = [  # (key, payload, with source info, {reason: refusals})
                (key, nb.BATCH_HEADER.pack(2, 0, 1) + os.urandom(51), True, {"size": 1}),
                (key, bytes(bad_version), True, {"version": 1}),
                (key, nb.BATCH_HEADER.pack(2, 0, 0), True, {"count": 1}),
                (key, _cell_batch(_rec(9, 0.3, 0.0), _rec(9, 0.6, 0.0)), True, {"duplicate": 1}),
                (key, _cell_batch(_rec(9, 0.3, nb.CELL_M + 1.0)), True, {"cell": 1}),
                (key, _cell_batch(_rec(9, math.nan, 0.0), _rec(8, 0.3, 0.0, vel=(math.inf, 0, 0))), True, {"value": 2}),
                (key, _cell_batch(_rec(1, 0.3, 0.0)), True, {"impostor": 1}),       # live local sysid 1
                (key, _cell_batch(_rec(9, 0.3, 0.0)), False, {"source": 1}),
                (nb.state_key(swarm.name, 2), b"{not json", False, {"json": 1}),
                (nb.state_key(swarm.name, 2), nb.state_json(2, 1.0, (0, 0, -3), (0, 0, 0), 0, True, "GUIDED"), False,
                 {"impostor": 1}),
            ]
            expect = np.zeros(len(REASONS), dtype=np.int64)
            for _ in range(10):
                for k, payload, sourced, counts in samples:
                    kw = {"source_info": zenoh.SourceInfo(pub.id, 1)} if sourced else {}
                    fuzz.put(k, payload, congestion_control=zenoh.CongestionControl.BLOCK, **kw)
                    for reason, n in counts.items():
                        expect[REASONS.index(reason)] += n
            _wait(lambda: (h["dropped_by"][0] - before).sum() >= expect.sum(), 30, f"{expect.sum()} refusals counted")
            swarm.wait_sim(2.0)                                   # nothing more trickles in
            got = h["dropped_by"][0] - before
            assert dict(zip(REASONS, got.tolist())) == dict(zip(REASONS, expect.tolist()))
            for k, g in gs.items():
                assert param(g, "STAT_ZN_BAD") == h["dropped"][0]
                assert param(g, "STAT_ZN_NBRS") == 1               # the real other agent only
                assert g.armed() and math.dist(g.position(), here[k]) < 0.03, (k, g.position(), here[k])
            swarm.wait_until(lambda s: any("another publisher uses sysid 1" in t for t in s.statustexts(1))
                             and any("another publisher uses sysid 2" in t for t in s.statustexts(2)), 10,
                             "both owners told")
        finally:
            fuzz.close()
            _close(gs)


def test_a_slot_that_is_not_finite_is_never_published_and_is_counted():
    """The host session reads slots as an agent wrote them; one that holds NaN is refused ('board')."""
    with router() as endpoint:
        swarm = f"t{uuid.uuid4().hex[:8]}"
        board = Board(2, first=5)
        writers = {k: SlotWriter(board, k, 0.04) for k in (5, 6)}
        obs = client(endpoint)
        seen = {}
        obs.declare_subscriber(nb.all_states(swarm), lambda s: seen.setdefault(nb.sysid_of(str(s.key_expr)), []).append(1))
        stop = threading.Event()
        session = HostSession(board, HostSettings(swarm, (endpoint,), None, 1.0), lambda text: None)
        th = threading.Thread(target=session.run, args=(stop,), daemon=True)
        th.start()
        try:
            for i in range(1, 200):
                writers[5].write(i * 0.04, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0))
                writers[6].write(i * 0.04, (math.nan, 0.0, -1.0), (0.0, 0.0, 0.0))
                time.sleep(0.02)
                if len(seen.get(5, ())) > 20:
                    break
            assert len(seen.get(5, ())) > 20 and 6 not in seen, seen.keys()
            assert board.header["dropped_by"][0][REASONS.index("board")] > 0
        finally:
            stop.set()
            th.join(10)
            obs.close()
            board.close()


def _spawn(*args, board=None):
    return subprocess.Popen(agent_cmd("spawn", "--count", "2", "--speedup", str(SPEED), "--out", "none", "--quiet",
                                      *args, *(["--board", board] if board else [])),
                            cwd=REPO, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _watch_stderr(proc) -> list[str]:
    lines = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")), daemon=True).start()
    return lines


def _states_seen(endpoint, swarm) -> dict:
    seen = {}
    s = client(endpoint)
    s.declare_subscriber(nb.all_states(swarm), lambda smp: seen.__setitem__(nb.sysid_of(str(smp.key_expr)), time.monotonic()))
    return s, seen


def _fresh(seen, sysids, within=1.0) -> bool:
    now = time.monotonic()
    return all(now - seen.get(k, -math.inf) < within for k in sysids)


def test_a_joined_router_that_goes_is_replaced_and_the_plane_comes_back():
    port = free_port_block(1, socket.SOCK_STREAM)
    endpoint, swarm = f"tcp/127.0.0.1:{port}", f"t{uuid.uuid4().hex[:8]}"
    theirs = subprocess.Popen(agent_cmd("router", "--listen", endpoint), cwd=REPO, stdout=subprocess.PIPE, text=True)
    assert "listening on" in theirs.stdout.readline()
    proc = _spawn("--router", endpoint, "--swarm", swarm)
    err = _watch_stderr(proc)
    obs, seen = _states_seen(endpoint, swarm)
    try:
        _wait(lambda: _fresh(seen, (1, 2)), 30, "both states through the joined router")
        assert any("joining the Zenoh router already listening" in line for line in err)
        stop_process(theirs)
        _wait(lambda: any("is gone; starting one there" in line for line in err), 15, "spawn noticing")
        time.sleep(0.6)                                           # what came through theirs is older than 0.5 s
        _wait(lambda: _fresh(seen, (1, 2), 0.5), 30, "both states through spawn's own router")
    finally:
        obs.close()
        stop_process(proc)
        stop_process(theirs)


def test_a_router_given_with_the_same_endpoint_to_connect_to_is_started():
    """--router E --zenoh-connect E: spawn runs the router itself (it used to start none and say nothing)."""
    endpoint, swarm = f"tcp/127.0.0.1:{free_port_block(1, socket.SOCK_STREAM)}", f"t{uuid.uuid4().hex[:8]}"
    proc = _spawn("--router", endpoint, "--zenoh-connect", endpoint, "--swarm", swarm)
    err = _watch_stderr(proc)
    obs = None
    try:
        _wait(lambda: any("listening on" in line for line in err), 30, "spawn's router")
        obs, seen = _states_seen(endpoint, swarm)
        _wait(lambda: _fresh(seen, (1, 2)), 30, "both states")
    finally:
        if obs is not None:
            obs.close()
        stop_process(proc)


def test_a_host_session_that_dies_is_started_again(tmp_path):
    endpoint, swarm = f"tcp/127.0.0.1:{free_port_block(1, socket.SOCK_STREAM)}", f"t{uuid.uuid4().hex[:8]}"
    path = str(tmp_path / "b.board")
    proc = _spawn("--router", endpoint, "--swarm", swarm, board=path)
    err = _watch_stderr(proc)
    obs = None
    try:
        _wait(lambda: os.path.exists(path), 30, "the board")
        board = Board.open(path)
        _wait(lambda: board.header["session_pid"][0] != 0, 30, "the host session")
        obs, seen = _states_seen(endpoint, swarm)
        _wait(lambda: _fresh(seen, (1, 2)), 30, "both states")
        first = int(board.header["session_pid"][0])
        os.kill(first, signal.SIGKILL)
        _wait(lambda: any("host's Zenoh session" in line and "starting it again" in line for line in err), 15,
              "spawn noticing")
        _wait(lambda: board.header["session_pid"][0] not in (0, first), 15, "a new host session")
        time.sleep(1.0)
        _wait(lambda: _fresh(seen, (1, 2), 0.5), 30, "both states again")
        board.close()
    finally:
        if obs is not None:
            obs.close()
        stop_process(proc)


def test_a_stalled_agent_loses_its_token_within_a_second_and_gets_it_back_when_it_writes_again():
    """SIGSTOP: the process lives, its slot stops moving; the host session withdraws its token once the slot
    is STALL_S (1 s of wall time) old, and declares it again when the agent runs."""
    with Swarm(2, speedup=SPEED) as swarm:
        obs = client(swarm.router)
        tokens = {}
        obs.liveliness().declare_subscriber(nb.all_tokens(swarm.name), lambda s: tokens.__setitem__(
            nb.sysid_of(str(s.key_expr)), (s.kind, time.monotonic())), history=True)
        try:
            _wait(lambda: {1, 2} <= set(tokens) and all(k == zenoh.SampleKind.PUT for k, _ in tokens.values()), 30,
                  "both tokens")
            wall = time.monotonic()
            swarm.pause(2)
            _wait(lambda: tokens[2][0] == zenoh.SampleKind.DELETE, 10, "token 2 withdrawn")
            assert tokens[2][1] - wall >= 0.9, tokens[2][1] - wall  # not before STALL_S (a loaded machine: later)
            assert tokens[1][0] == zenoh.SampleKind.PUT
            swarm.resume(2)
            _wait(lambda: tokens[2][0] == zenoh.SampleKind.PUT, 10, "token 2 back")
        finally:
            obs.close()
