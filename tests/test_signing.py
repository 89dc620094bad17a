"""MAVLink 2 signing (issue 9, Security): real agents, real UDP, real pymavlink peers, MAVProxy, the service.

- The checks pymavlink lacks (quadswarm.signing): signature before timestamp, the one-minute window.
- Flags: a bad key file or both flags is one line and exit code 2 (agent, spawn, gcs).
- A signed agent: unsigned and wrong-key clients cannot arm or move it (refused and counted in
  STAT_SIGN_BAD, answered with nothing); all it sends is signed; a key holder flies it.
- A captured signed datagram sent again is refused (STAT_SIGN_RPL), and so is a correctly signed
  frame starting a stream more than a minute old.
- SETUP_SIGNING over an unsigned link turns signing on and the key survives a restart.
- MAVProxy with the key (`signing key`) flies it and rotates the key (`signing setup`).
- A signed formation service flies a signed swarm.
- Only loopback is bound by default (agent and service); --listen-all binds every interface.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import pathlib
import socket
import subprocess
import time

import numpy as np
import psutil
import pytest

from quadswarm.dialect import mavlink
from quadswarm.signing import (NEW_STREAM_WINDOW, REFUSED, MAVLink, SigningState, clock_timestamp,
                               key_from_passphrase, load_streams, save_streams, share)
from quadswarm.testing import Swarm
from tests.agentproc import (REPO, Gcs, M, agent_cmd, free_port_block, mavutil, start_agents, stop_process, udp_listener,
                             until)

KEY = key_from_passphrase("quadswarm test key")
WRONG = key_from_passphrase("not the key")


def _frame(key, stamp, link_id=0, src=(255, 190), msg=None) -> bytes:
    """One signed frame (a HEARTBEAT unless msg) from a fresh pymavlink encoder with this timestamp."""
    enc = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    enc.signing.secret_key, enc.signing.sign_outgoing = key, True
    enc.signing.link_id, enc.signing.timestamp = link_id, stamp
    msg = msg or enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return bytes(msg.pack(enc))


def _parser(cls, key):
    p = cls(None)
    if cls is MAVLink:
        share(SigningState(), p)
    p.robust_parsing = True
    p.signing.secret_key = key
    p.signing.timestamp = clock_timestamp()
    return p


def _accepted(parser, data) -> bool:
    msgs = parser.parse_buffer(data) or []
    return len(msgs) == 1 and msgs[0].get_type() != "BAD_DATA"


# ---------------------------------------------------------------- the checks, no sockets
@pytest.mark.fast
@pytest.mark.parametrize("cls, poisoned", [(mavlink.MAVLink, True), (MAVLink, False)])
def test_a_forged_far_future_frame_cannot_block_a_genuine_stream(cls, poisoned):
    """pymavlink records a stream's timestamp before checking the signature, so a wrong-key frame
    with a far-future timestamp locks the genuine sender out; quadswarm's parser checks the signature
    first, as the spec's C library does. (If pymavlink's row ever fails, its fix made ours redundant.)"""
    p = _parser(cls, KEY)
    now = clock_timestamp()
    assert _accepted(p, _frame(KEY, now))
    assert not _accepted(p, _frame(WRONG, 2**48 - 100))          # the forgery itself is always refused
    assert _accepted(p, _frame(KEY, now + 10)) is not poisoned


@pytest.mark.fast
def test_timestamp_rules_per_stream_and_the_one_minute_window():
    p = _parser(MAVLink, KEY)
    now = p.signing.timestamp
    assert _accepted(p, _frame(KEY, now))
    assert not _accepted(p, _frame(KEY, now))                     # the same timestamp again: a replay
    assert not _accepted(p, _frame(KEY, now - 5))                 # older
    assert _accepted(p, _frame(KEY, now + 1))
    # a stream of its own (another link id or sender) has its own last timestamp
    assert _accepted(p, _frame(KEY, now - 5, link_id=3))
    assert _accepted(p, _frame(KEY, now - 5, src=(254, 190)))
    # a new stream may start up to one minute behind our timestamp, not more
    assert _accepted(p, _frame(KEY, now - NEW_STREAM_WINDOW + 100, link_id=4))
    assert not _accepted(p, _frame(KEY, now - NEW_STREAM_WINDOW - 100, link_id=5))
    assert p.signing.replays == 3
    # unsigned and wrongly signed frames are refused with pymavlink's reason
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    msgs = p.parse_buffer(bytes(enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc)))
    assert [m.reason for m in msgs] == [REFUSED]


@pytest.mark.fast
def test_kept_streams_round_trip_only_rise_and_refuse_a_damaged_record(tmp_path):
    kept = SigningState()
    kept.stream_timestamps.update({(0, 255, 190): 500, (3, 254, 1): 7})
    path = str(tmp_path / "agent1.streams")
    save_streams(path, kept)
    assert os.stat(path).st_mode & 0o777 == 0o600
    fresh = SigningState()
    fresh.stream_timestamps[(0, 255, 190)] = 900                   # heard since: newer than the record
    assert load_streams(path, fresh) == 2
    assert fresh.stream_timestamps == {(0, 255, 190): 900, (3, 254, 1): 7}
    assert load_streams(str(tmp_path / "none"), SigningState()) == 0
    for text in ("{", '{"streams": [[0, 1, 2]]}', '{"streams": [[0, 1, 2, -5]]}', '{"streams": [[0, 1, 2, 1.5]]}', "[]"):
        (tmp_path / "bad").write_text(text)
        with pytest.raises(ValueError, match="signing streams"):
            load_streams(str(tmp_path / "bad"), SigningState())


@pytest.mark.fast
def test_passphrase_key_is_mavproxys():
    mp = pytest.importorskip("MAVProxy.modules.mavproxy_signing")
    assert key_from_passphrase("swarm pass") == mp.SigningModule.passphrase_to_key(None, "swarm pass")


@pytest.mark.fast
@pytest.mark.parametrize("command", ["agent", "spawn", "gcs"])
@pytest.mark.parametrize("flags, needle", [
    (["--signing-key", "{short}"], "exactly 32 raw bytes (it has 10)"),
    (["--signing-key", "{missing}"], "No such file"),
    (["--signing-key", "{good}", "--signing-passphrase", "x"], "not both"),
    (["--signing-passphrase", ""], "must not be empty"),
])
def test_bad_signing_flags_one_line_exit_2(tmp_path, command, flags, needle, capsys):
    from quadswarm import __main__ as dispatcher
    (tmp_path / "short").write_bytes(b"0123456789")
    (tmp_path / "good").write_bytes(KEY)
    names = {"short": tmp_path / "short", "missing": tmp_path / "missing", "good": tmp_path / "good"}
    argv = [command] + [f.format(**names) for f in flags] + (["--count", "2"] if command != "agent" else [])
    assert dispatcher.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and needle in err, err


@pytest.mark.fast
def test_spawn_gives_every_agent_the_key(tmp_path):
    from quadswarm.cli import parse_args_with_config
    from quadswarm.sitl import spawn
    (tmp_path / "swarm.key").write_bytes(KEY)
    a = parse_args_with_config(spawn.build_parser(), ["--count", "3", "--signing-key", str(tmp_path / "swarm.key")])
    configs, _ = spawn.configs_from_args(a)
    assert [c.signing_key_file for c in configs] == [str(tmp_path / "swarm.key")] * 3
    a = parse_args_with_config(spawn.build_parser(), ["--count", "2", "--signing-passphrase", "pw"])
    configs, _ = spawn.configs_from_args(a)
    assert [c.signing_passphrase for c in configs] == ["pw", "pw"] and "pw" not in repr(configs[0])


# ---------------------------------------------------------------- a signed agent and its peers
def _stat(g, name) -> int:
    """A parameter's value, asked up to three times as a ground station does (a peer that was not reading
    may have a full socket buffer that drops the answer)."""
    for _ in range(3):
        m = g.param_get(name, timeout=2.0)
        if m is not None:
            return int(m.param_value)
    raise AssertionError(f"no {name}")


def _heard(strangers, owner, wall: float = 1.0) -> list:
    """Everything the strangers hear in `wall` seconds, while the owner keeps reading its telemetry."""
    heard, deadline = [], time.monotonic() + wall
    while time.monotonic() < deadline:
        owner.recv(0.02)
        for g in strangers:
            m = g.conn.recv_match(blocking=False)
            if m is not None:
                heard.append(m)
    return heard


def _attack(g, target=1) -> int:
    """Arm, take off, switch mode, move, set a parameter and replace the key; returns the frames sent."""
    g.send("command_long", target, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 2989, 0, 0, 0, 0, 0)
    g.send("command_long", target, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 5, 0, 0, 0, 0, 0)
    g.send("command_long", target, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 5)
    for _ in range(5):
        g.goto_local(4.0, 4.0, -3.0)
    g.send("param_set", target, 1, b"WPNAV_SPEED", 1500.0, M.MAV_PARAM_TYPE_REAL32)
    g.send("setup_signing", target, 1, list(WRONG), clock_timestamp())
    return 10


def test_unsigned_and_wrong_key_clients_cannot_arm_or_move_a_signed_agent(tmp_path):
    tap, tap_port = udp_listener()
    tap.settimeout(0.5)
    with Swarm(1, speedup=20, signing_key=KEY, out=[f"udp:127.0.0.1:{tap_port}"],
               workdir=tmp_path / "quadswarm") as swarm, contextlib.ExitStack() as links:
        owner = links.enter_context(Gcs(swarm[1].port, signing_key=KEY, source_system=254, heartbeat_hz=2))
        owner.wait_heartbeat()
        owner.wait_sim(1.0)
        owner.wait_until(lambda g: g.position() is not None, 10, "the owner's first position")
        start = owner.position()
        unsigned = links.enter_context(Gcs(swarm[1].port, heartbeat_hz=0))
        sent = 1 + _attack(unsigned)                              # its first HEARTBEAT, then the attack
        wrong = links.enter_context(Gcs(swarm[1].port, signing_key=WRONG, heartbeat_hz=0))
        # the wrong key also forges the owner's stream far into the future (pymavlink's own parser would
        # then refuse the owner from now on)
        wrong.conn.mav.signing.timestamp = 2**48 - 1000
        wrong.conn.mav.srcSystem = 254
        sent += 1 + _attack(wrong)
        assert _heard([unsigned, wrong], owner) == []               # not even telemetry for strangers
        owner.wait_sim(2.0)
        assert not owner.armed() and _stat(owner, "WPNAV_SPEED") == 500
        assert math.dist(owner.position(), start) < 0.01
        assert _stat(owner, "STAT_SIGN_BAD") == sent and _stat(owner, "STAT_SIGN_RPL") == 0
        assert _stat(owner, "STAT_BADPKT") == 0                  # refused, not malformed
        # the key holder flies it: its stream was not poisoned, the key was not replaced
        assert owner.set_mode("GUIDED").result == M.MAV_RESULT_ACCEPTED
        assert owner.arm().result == M.MAV_RESULT_ACCEPTED
        assert owner.takeoff(2.0).result == M.MAV_RESULT_ACCEPTED
        owner.wait_position(start[0], start[1], -2.0, tol=0.15, timeout=30)
        with open(swarm.signing_key_file, "rb") as f:
            assert f.read() == KEY
        # everything the agent sent to its --out target was signed with the key
        check = _parser(MAVLink, KEY)
        check.signing.timestamp = 0
        frames, deadline = [], time.monotonic() + 5
        while len(frames) < 300 and time.monotonic() < deadline:
            with contextlib.suppress(socket.timeout):
                frames += check.parse_buffer(tap.recv(65536)) or []
        tap.close()
    assert len(frames) > 200 and all(m.get_type() != "BAD_DATA" and m.get_signed() for m in frames), \
        [m for m in frames if m.get_type() == "BAD_DATA"][:3]


@pytest.mark.swarm(count=1, speedup=20, signing_key=KEY)
def test_a_replayed_signed_datagram_is_refused_and_counted(swarm):
    with Gcs(swarm[1].port, signing_key=KEY, source_system=254, heartbeat_hz=2) as owner:
        agent = ("127.0.0.1", swarm[1].port)
        owner.wait_heartbeat()
        # a real signed pymavlink sender; its datagrams captured on their way (through this socket)
        capture, capture_port = udp_listener()
        capture.settimeout(5)
        sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{capture_port}", source_system=255,
                                            source_component=190)
        sender.setup_signing(KEY, sign_outgoing=True, link_id=0)
        sender.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        arm_datagram, _ = capture.recvfrom(65536)
        sender.close()
        capture.close()
        relay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        relay.sendto(arm_datagram, agent)                            # delivered once: it arms
        owner.wait_until(lambda g: g.armed(), 15, "armed by the captured command")
        assert owner.disarm(force=True).result == M.MAV_RESULT_ACCEPTED
        owner.wait_until(lambda g: not g.armed(), 15, "disarmed")
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        attacker.sendto(arm_datagram, agent)                        # the same bytes again, from elsewhere
        relay.sendto(arm_datagram, agent)                            # and from where they first came
        # a correctly signed ARM starting a stream two minutes old (a capture replayed long after)
        old = _frame(KEY, clock_timestamp() - 2 * NEW_STREAM_WINDOW, link_id=9,
                     msg=mavlink.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0,
                                                               0, 0, 0))
        attacker.sendto(old, agent)
        owner.wait_sim(2.0)
        assert not owner.armed()
        assert _stat(owner, "STAT_SIGN_RPL") == 3 and _stat(owner, "STAT_SIGN_BAD") == 3
        relay.close()
        attacker.close()


def _kept_stamp(streams: pathlib.Path, sysid: int) -> int:
    """The newest timestamp the agent's streams file keeps for `sysid`'s streams (0: none, or no file yet)."""
    try:
        rows = json.loads(streams.read_bytes())["streams"]
    except FileNotFoundError:
        return 0
    return max((stamp for _link, sid, _comp, stamp in rows if sid == sysid), default=0)


@pytest.mark.parametrize("how", ["sigterm", "sigkill"])
def test_a_frame_captured_before_a_restart_is_refused_after_it(tmp_path, how):
    """The spec lets a stream not seen before start a minute behind: an agent that forgot its streams
    would take a capture from just before its restart once more. It keeps them (beside --params), so
    the capture is a replay, and the genuine stream goes on."""
    key_file = tmp_path / "swarm.key"
    key_file.write_bytes(KEY)
    base = free_port_block(1)
    args = agent_cmd("agent", "--sysid", "1", "--base-port", str(base), "--speedup", "20", "--out", "none",
                     "--zenoh-connect", "none", "--params", str(tmp_path / "agent1.parm"),
                     "--signing-key", str(key_file))
    arm = mavlink.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    proc = subprocess.Popen(args, cwd=REPO, stdin=subprocess.DEVNULL)
    owner = None
    try:
        owner = Gcs(base, signing_key=KEY, source_system=254, heartbeat_hz=2)
        owner.wait_heartbeat()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        agent = ("127.0.0.1", base)
        now = clock_timestamp()
        sock.sendto(_frame(KEY, now, src=(253, 190)), agent)          # the stream starts, accepted
        captured = _frame(KEY, now + 1000, src=(253, 190), msg=arm)   # 10 ms later: sent once, captured
        sock.sendto(captured, agent)
        owner.wait_until(lambda g: g.armed(), 15, "armed by the stream's ARM")
        assert owner.disarm(force=True).result == M.MAV_RESULT_ACCEPTED
        owner.wait_until(lambda g: not g.armed(), 15, "disarmed")
        streams = tmp_path / "agent1.streams"
        deadline = time.monotonic() + 10
        # until the capture's own timestamp is kept: a first save may hold only the stream's first frame,
        # and a SIGKILL loses what came after the last save (STREAMS_SAVE_S, the module's stated window)
        while _kept_stamp(streams, 253) < now + 1000:
            assert time.monotonic() < deadline, f"the agent never kept its streams: {_kept_stamp(streams, 253)}"
            time.sleep(0.05)
        assert os.stat(streams).st_mode & 0o777 == 0o600
        if how == "sigkill":
            proc.kill()
            proc.wait(10)
        stop_process(proc)
        proc = subprocess.Popen(args, cwd=REPO, stdin=subprocess.DEVNULL)
        # the old process is gone, so an answer is the new one's (a heartbeat may still be queued from the old)
        until(lambda: owner.param_get("STAT_SIGN_RPL", timeout=1.0) is not None, 30, "the restarted agent answers")
        sock.sendto(captured, agent)                                  # the capture, after the restart
        owner.wait_sim(2.0)
        assert not owner.armed()
        assert _stat(owner, "STAT_SIGN_RPL") == 1
        # the sender itself goes on, its timestamps rising: accepted
        sock.sendto(_frame(KEY, clock_timestamp(), src=(253, 190), msg=arm), agent)
        owner.wait_until(lambda g: g.armed(), 15, "armed by the same stream after the restart")
        sock.close()
    finally:
        if owner is not None:
            owner.close()
        stop_process(proc)


def test_setup_signing_over_an_unsigned_link_turns_signing_on_and_survives_a_restart(tmp_path):
    params = tmp_path / "agent1.parm"
    base = free_port_block(1)
    args = agent_cmd("agent", "--sysid", "1", "--base-port", str(base), "--speedup", "20", "--out", "none",
                     "--zenoh-connect", "none", "--params", str(params))
    proc = subprocess.Popen(args, cwd=REPO, stdin=subprocess.DEVNULL)
    peers = []
    try:
        plain = Gcs(base, heartbeat_hz=2)
        peers.append(plain)

        def plain_arm():
            return plain.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989, timeout=1.5)
        plain.wait_heartbeat()
        plain.send("setup_signing", 1, 1, list(KEY), clock_timestamp())
        m = plain.wait("STATUSTEXT", lambda m: "signing" in m.text, 10)
        assert m is not None and m.text == "signing key set"
        assert (tmp_path / "agent1.key").read_bytes() == KEY
        assert plain_arm() is None                                    # unsigned now: no answer
        stop_process(proc)
        proc = subprocess.Popen(args, cwd=REPO, stdin=subprocess.DEVNULL)
        owner = Gcs(base, signing_key=KEY, source_system=254, heartbeat_hz=2)
        peers.append(owner)
        owner.wait_heartbeat()                                       # its parser takes only frames signed with KEY
        assert plain_arm() is None
        assert _stat(owner, "STAT_SIGN_BAD") >= 2                      # the ARM and the unsigned heartbeats
        assert not owner.armed()
        # a key holder may switch it off again (all zero key, timestamp 0)
        owner.send("setup_signing", 1, 1, [0] * 32, 0)
        deadline = time.monotonic() + 10
        while (tmp_path / "agent1.key").read_bytes() != bytes(32):
            assert time.monotonic() < deadline, "signing never switched off"
            time.sleep(0.05)
        ack = plain_arm()
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    finally:
        for g in peers:
            g.close()
        stop_process(proc)


# ---------------------------------------------------------------- MAVProxy
def test_mavproxy_with_the_key_flies_a_signed_agent_and_rotates_the_key(tmp_path):
    from tests.test_mavproxy import MAVPROXY, _kill_tree, start_mavproxy
    if MAVPROXY is None:
        pytest.skip("MAVProxy not installed")
    with Swarm(1, speedup=10, signing_key=key_from_passphrase("alpha"), workdir=tmp_path / "quadswarm") as swarm:
        key_file = pathlib.Path(swarm.signing_key_file)
        mp, out = start_mavproxy(swarm[1].port, tmp_path)
        obs = Gcs(swarm[1].port, signing_key=key_from_passphrase("alpha"), source_system=254, heartbeat_hz=2)

        def cmd(text):
            mp.stdin.write(text + "\n")
            mp.stdin.flush()
        try:
            cmd("signing key alpha")
            out.wait_for("Setup signing key", 30)
            out.wait_for("Detected vehicle 1:1", 30)
            obs.wait_heartbeat()
            cmd("mode GUIDED")
            obs.wait_until(lambda g: g.mode() == 4, 20, "GUIDED")
            cmd("arm throttle")
            obs.wait_until(lambda g: g.armed(), 20, "armed")
            cmd("takeoff 3")
            obs.wait_until(lambda g: (g.position() or (0, 0, 0))[2] < -2.8, 60, "3 m up")
            # a new key over the signed link: the agent keeps it in its key file and MAVProxy flies on
            cmd("signing setup beta")
            deadline = time.monotonic() + 20
            while key_file.read_bytes() != key_from_passphrase("beta"):
                assert time.monotonic() < deadline, "the key file was never rewritten"
                time.sleep(0.05)
            obs.set_mode("LOITER", timeout=0.5)                      # with the old key: refused
            obs.conn.setup_signing(key_from_passphrase("beta"), sign_outgoing=True, link_id=1)
            obs.last.pop("HEARTBEAT", None)
            obs.wait_heartbeat()
            assert obs.mode() == 4 and _stat(obs, "STAT_SIGN_BAD") >= 1
            cmd("mode LAND")
            obs.wait_until(lambda g: g.mode() == 9, 20, "LAND with the new key")
        finally:
            obs.close()
            _kill_tree(mp)


# ---------------------------------------------------------------- the formation service
def test_a_signed_service_flies_a_signed_formation():
    from quadswarm.gcs.bringup import BringupConfig
    from quadswarm.gcs.hub import LinkConfig
    from quadswarm.gcs.plan import PlanConfig
    from quadswarm.gcs.service import Config, FormationService, RunConfig
    from quadswarm.gcs.slots import ShapeConfig
    speed = 10
    # on their slots (a follower's glide onto its slot is not what this tests: under a loaded machine's stalls
    # its acceleration feed-forward carries it metres astray for a while, signed or not)
    starts = {1: ["--start=0,0,0"], 2: ["--start=-1.5,0,0"], 3: ["--start=1.5,0,0"]}
    with start_agents(3, speedup=speed, per_agent_args=starts,
                      extra_args=["--signing-passphrase", "quadswarm test key"]) as fleet:
        cfg = Config(links=LinkConfig(count=3, base_port=fleet.base_port, speedup_hint=speed, signing_key=KEY),
                     bringup=BringupConfig(start_timeout=30),
                     shape=ShapeConfig("circle", size=1.5),
                     plan=PlanConfig(waypoints=np.array([[0, 0, -2], [1.5, 0, -2]], float), dwell=[3.0, 5.0]),
                     run=RunConfig(quiet=True, max_wall=120))
        svc = FormationService(cfg)
        res = svc.run()
        refused = svc.hub.sign_refused
        obs = fleet.gcs(2, signing_key=KEY, source_system=254, heartbeat_hz=0)
        agent_refused = _stat(obs, "STAT_SIGN_BAD")
    assert refused == 0 and agent_refused == 0
    # the formation held its shape at the first waypoint's dwell and has carried it to the second
    assert res.followers == (2, 3) and res.rows and res.rows[0]["wp"] == 0, res.events
    assert np.allclose(res.rows[0]["R"], 1.5, atol=0.01), (res.rows[0]["R"], res.events)
    last = res.record.ticks[-1]                  # all three moved 1.5 m north on signed setpoints
    assert np.allclose(last.pos, [(1.5, 0, -2), (0, 0, -2), (3, 0, -2)], atol=0.05), last.pos


# ---------------------------------------------------------------- binding
def _udp_addresses(proc, deadline) -> set:
    while time.monotonic() < deadline:
        found = {c.laddr.ip for c in psutil.Process(proc.pid).net_connections(kind="udp")}
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError("the agent never opened its UDP socket")


def test_only_loopback_is_bound_unless_listen_all():
    from quadswarm.gcs.hub import Hub, LinkConfig
    base = free_port_block(2)
    common = ["--base-port", str(base), "--out", "none", "--zenoh-connect", "none"]
    procs = [subprocess.Popen(agent_cmd("agent", "--sysid", "1", *common), cwd=REPO, stdin=subprocess.DEVNULL),
             subprocess.Popen(agent_cmd("agent", "--sysid", "2", "--listen-all", *common), cwd=REPO,
                              stdin=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 30
        assert _udp_addresses(procs[0], deadline) == {"127.0.0.1"}
        assert _udp_addresses(procs[1], deadline) == {"0.0.0.0"}
    finally:
        for p in procs:
            stop_process(p)
    hub = Hub.connect(LinkConfig(count=2, base_port=base))     # the service, for vehicles on loopback
    try:
        assert [s.getsockname()[0] for s in hub.socks] == ["127.0.0.1"]
    finally:
        hub.close()
