"""quadswarm.testing.Swarm: real agents on free ports, per-vehicle control, ground truth, nothing left behind."""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import psutil
import pytest

from quadswarm.testing import Swarm, SwarmError, launcher
from tests.agentproc import M, REPO, Gcs, udp_listener


def _gone(pids, timeout=10.0) -> bool:
    """Every pid has ended (and been reaped: a zombie counts as left behind)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(psutil.pid_exists(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def _server_children() -> list:
    return psutil.Process(launcher.shared().proc.pid).children(recursive=True)


def _port_free(port: int, kind=socket.SOCK_DGRAM) -> bool:
    """Nothing listens on it (a TCP port's closed connections may linger in TIME_WAIT: SO_REUSEADDR)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _heartbeats_on(sock, want: set, timeout: float = 10.0) -> set:
    """The sysids whose HEARTBEAT reaches this socket (an `out` target) within timeout wall s."""
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    seen = set()
    sock.settimeout(0.2)
    deadline = time.monotonic() + timeout
    while seen != want and time.monotonic() < deadline:
        try:
            data = sock.recv(65536)
        except socket.timeout:
            continue
        seen |= {m.get_srcSystem() for m in parser.parse_buffer(data) or [] if m.get_type() == "HEARTBEAT"}
    return seen


def test_swarm_heartbeats_on_its_ports_publishes_truth_and_stops_everything():
    listener, listen_port = udp_listener()             # a ground station that listens (udpin) for them all
    with Swarm(count=3, speedup=20, layout="line", spacing=3.0, out=[f"udp:127.0.0.1:{listen_port}"]) as swarm:
        assert _heartbeats_on(listener, {1, 2, 3}) == {1, 2, 3}
        assert [v.sysid for v in swarm] == [1, 2, 3]
        assert len({v.port for v in swarm}) == 3 and swarm[3].port == swarm[1].port + 2
        for v in swarm:
            assert v.url == f"udpout:127.0.0.1:{v.port}" and v.mavsdk_url == f"udpout://127.0.0.1:{v.port}"
            assert v.zenoh_key == f"quadswarm/{swarm.name}/agents/{v.sysid}/state"
            assert v.alive and psutil.Process(v.pid).status() != psutil.STATUS_ZOMBIE
            gcs = Gcs(v.port, v.sysid, heartbeat_hz=0)        # a ground station of the user's, on v.url
            try:
                hb = gcs.wait_heartbeat()
                assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
            finally:
                gcs.close()
        # ground truth: the line layout, 3 m apart east, standing on the ground
        for k, p in swarm.positions().items():
            assert np.allclose(p, (0.0, 3.0 * (k - 1), 0.0), atol=1e-3), (k, p)
        t0 = swarm.sim_time(1)
        swarm.wait_sim(2.0)
        assert swarm.sim_time(1) >= t0 + 2.0
        assert swarm.min_separation() == pytest.approx(3.0, abs=1e-3)
        pids = [v.pid for v in swarm] + [swarm._router_pid]
        ports = [v.port for v in swarm]
        router_port = int(swarm.router.rsplit(":", 1)[1])
        workdir = swarm.workdir
    assert _gone(pids), [p for p in pids if psutil.pid_exists(p)]
    assert all(_port_free(p) for p in ports) and _port_free(router_port, socket.SOCK_STREAM)
    assert not os.path.exists(workdir)                       # a temporary workdir goes on a clean exit
    assert _server_children() == []
    listener.close()


def test_pause_resume_kill_restart_one_vehicle():
    with Swarm(count=2, speedup=20, layout=[(1, 1), (-2, 3, 0)]) as swarm:      # the starts given as such
        assert [v.start_ned for v in swarm] == [(1.0, 1.0, 0.0), (-2.0, 3.0, 0.0)]
        assert np.allclose(swarm.positions()[1], (1.0, 1.0, 0.0), atol=1e-3)
        swarm.pause(2)
        swarm.wait_sim(0.5)                                  # what 2 sent before it froze has landed
        t2 = swarm.sim_time(2)
        hb2 = swarm.monitor.heartbeats(2)
        swarm.wait_sim(2.0)                                  # only vehicle 1 runs: it alone is waited on
        assert swarm.sim_time(2) == t2 and swarm.monitor.heartbeats(2) == hb2
        assert psutil.Process(swarm[2].pid).status() == psutil.STATUS_STOPPED
        swarm.resume(2)
        swarm.wait_sim(1.0, sysids=[2])
        assert swarm.sim_time(2) >= t2 + 1.0
        old = swarm[2].pid
        assert swarm.kill(2) == "killed by SIGKILL"
        assert not swarm[2].alive and 2 not in swarm.positions()
        with pytest.raises(SwarmError, match="not running"):
            swarm.pause(2)
        swarm.restart(2)
        assert swarm[2].alive and swarm[2].pid != old and not psutil.pid_exists(old)
        # a fresh boot on the swarm's clock: it starts at the swarm's time (the epoch), not at 0
        assert abs(swarm.sim_time(2) - swarm.sim_time(1)) < 1.0, (swarm.sim_time(2), swarm.sim_time(1))
        assert np.allclose(swarm.positions()[2], swarm[2].start_ned, atol=1e-3)
        # a paused vehicle is stopped too (SIGCONT before SIGTERM)
        swarm.pause(1)
        pids = [v.pid for v in swarm]
    assert _gone(pids)


def test_params_reach_every_vehicle_and_min_separation_is_the_closest_approach():
    """Vehicle 2 flies from 2 m east of vehicle 1 to 1.2 m north-east of it (avoidance off): the closest
    approach is the 1.2 m it ends at (3-D; both hover at 2 m)."""
    with Swarm(count=2, speedup=20, params={"AVD_ENABLE": 0, "WPNAV_SPEED": 200}) as swarm:
        links = [Gcs(v.port, v.sysid) for v in swarm]
        try:
            for g in links:
                assert g.param_get("AVD_ENABLE").param_value == 0
                assert g.param_get("WPNAV_SPEED").param_value == 200
                assert g.set_mode("GUIDED").result == M.MAV_RESULT_ACCEPTED
                assert g.arm().result == M.MAV_RESULT_ACCEPTED
                assert g.takeoff(2.0).result == M.MAV_RESULT_ACCEPTED
            swarm.wait_until(lambda s: all(abs(p[2] + 2.0) < 0.05 for p in s.positions().values()), 20.0, "at 2 m")
            assert swarm.min_separation() == pytest.approx(2.0, abs=0.02)
            target = (1.2 / np.sqrt(2), 1.2 / np.sqrt(2), -2.0)
            links[1].goto_local(*target)
            swarm.wait_until(lambda s: np.allclose(s.positions()[2], target, atol=0.02), 20.0, "vehicle 2 there")
            swarm.wait_sim(1.0)
        finally:
            for g in links:
                g.close()
        assert swarm.min_separation() == pytest.approx(1.2, abs=0.03)
        assert swarm.closest_pair == (1, 2)
        rec = swarm.record()
        assert set(rec["sysid"]) == {1.0, 2.0} and len(rec["t"]) > 100
        # a restarted vehicle boots with the parameters it saved, as a power-cycled one does
        g = Gcs(swarm[2].port, 2)
        try:
            assert g.param_set("WPNAV_SPEED", 300).param_value == 300
        finally:
            g.close()
        swarm.restart(2)
        g = Gcs(swarm[2].port, 2)
        try:
            assert g.param_get("WPNAV_SPEED").param_value == 300 and g.param_get("AVD_ENABLE").param_value == 0
        finally:
            g.close()


def test_an_error_in_the_with_keeps_the_workdir_and_says_where():
    with pytest.raises(ZeroDivisionError) as info:
        with Swarm(count=1, speedup=20) as swarm:
            swarm.wait_sim(0.5)
            1 / 0
    assert os.path.exists(swarm.record_path) and os.path.exists(swarm.path("agent1.log"))
    assert any(swarm.workdir in note for note in info.value.__notes__)
    assert not swarm[1].alive
    shutil.rmtree(swarm.workdir)


def test_a_lockstep_swarm_keeps_its_vehicles_within_one_wake_and_a_killed_one_frees_it():
    with Swarm(count=3, speedup="max", lockstep=True) as swarm:
        t0 = float(swarm.board.slots["t"].min())
        skews = []
        while float(swarm.board.slots["t"].min()) < t0 + 10.0:
            skews.append(swarm.board.skew())
        assert max(skews) <= swarm.wake_ms / 1000 + 1e-9, max(skews)      # none passes the slowest
        swarm.kill(3)
        t_dead = float(swarm.board.slots["t"][2])
        swarm.wait_sim(5.0)                   # the others fly on at once: the kill freed the barrier
        assert float(swarm.board.slots["t"][:2].min()) >= t_dead + 5.0 - 1e-9
        v = swarm.restart(3)                  # it joins at the swarm's time, and the barrier holds again
        assert v.alive and float(swarm.board.slots["t"][2]) >= t_dead
        skews = [swarm.board.skew() for _ in range(300)]
        assert max(skews[-100:]) <= swarm.wake_ms / 1000 + 1e-9, max(skews[-100:])


def test_bad_arguments_are_clear_errors_and_leave_nothing():
    before = set(os.listdir(tempfile.gettempdir()))
    with pytest.raises(ValueError, match="count"):
        Swarm(count=0)
    with pytest.raises(ValueError, match="speedup"):
        Swarm(speedup=-1)
    with pytest.raises(ValueError, match="service_lockstep=True. needs lockstep=True"):
        Swarm(service_lockstep=True)
    with pytest.raises(ValueError, match="NO_SUCH_PARAM"):
        Swarm(count=1, params={"NO_SUCH_PARAM": 1}).start()
    with pytest.raises(ValueError, match="out: .*udp:HOST:PORT"):
        Swarm(count=1, out=["nowhere"]).start()
    with pytest.raises(ValueError, match="layout"):
        Swarm(count=1, layout="/nonexistent/layout.txt").start()
    for starts in ([(0, 0)], [(0, 0), (1, float("nan"))], [(0, 0), (1,)], [(0, 0), "ab"], 3):
        with pytest.raises(ValueError, match="layout"):
            Swarm(count=2, layout=starts)
    assert _server_children() == []
    assert not [d for d in os.listdir(tempfile.gettempdir()) if d.startswith("quadswarm-") and d not in before]


SCRIPT = """
import sys, time
from quadswarm.testing import Swarm, launcher
with Swarm(count=2, speedup=10) as s:
    pids = [v.pid for v in s] + [s._router_pid, launcher.shared().proc.pid]
    s.pause(2)
    print(s.workdir, " ".join(map(str, pids)), flush=True)
    time.sleep(120)
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_ctrl_c_or_a_killed_test_process_leaves_no_process(sig):
    """Ctrl-C unwinds the `with` (every process stopped, a paused one too); a SIGKILLed test process
    closes the fork server's stdin, and the server kills what it forked."""
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    workdir = None
    try:
        words = proc.stdout.readline().split()
        assert len(words) == 5, proc.stderr.read()
        workdir, pids = words[0], [int(p) for p in words[1:]]
        proc.send_signal(sig)
        proc.wait(30)
        assert _gone(pids), [p for p in pids if psutil.pid_exists(p)]
        if sig == signal.SIGINT:
            assert "KeyboardInterrupt" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if workdir:                   # kept: the run ended in an exception, or never got to clean up
            shutil.rmtree(workdir, ignore_errors=True)


def test_a_signed_swarm_flies_for_the_key_holder_only():
    key = bytes(range(32))
    with Swarm(count=1, speedup=10, signing_key=key) as swarm:
        assert os.stat(swarm.signing_key_file).st_mode & 0o777 == 0o600
        stranger = Gcs(swarm[1].port, 1, heartbeat_hz=0)
        owner = Gcs(swarm[1].port, 1, signing_key=key, source_system=254, heartbeat_hz=2)
        try:
            stranger.send("command_long", 1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 2989, 0, 0, 0, 0, 0)  # forced
            owner.wait_heartbeat()
            swarm.wait_sim(1.0)
            assert not swarm.states()[1]["armed"]
            bad = owner.param_get("STAT_SIGN_BAD", timeout=2.0)
            assert bad is not None and bad.param_value >= 1
            assert owner.set_mode("GUIDED").result == M.MAV_RESULT_ACCEPTED
            assert owner.arm().result == M.MAV_RESULT_ACCEPTED
            swarm.wait_until(lambda s: s.states()[1]["armed"], 2.0, "armed by the key holder")
        finally:
            stranger.close()
            owner.close()
    with pytest.raises(ValueError, match="32 bytes"):
        Swarm(signing_key=b"too short")
