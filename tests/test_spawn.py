"""`quadswarm spawn`: N forked agents, one --out listener sees them all, Ctrl-C leaves nothing."""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import time

import psutil
import pytest

from tests.agentproc import M, REPO, Gcs, agent_cmd, free_port_block, stop_process, udp_listener
from pymavlink.dialects.v20 import ardupilotmega as mv


def _listen(sock, want, timeout, on_msg=None):
    parser = mv.MAVLink(None)
    parser.robust_parsing = True
    seen = set()
    deadline = time.monotonic() + timeout
    sock.settimeout(0.2)
    while time.monotonic() < deadline:
        try:
            data, _ = sock.recvfrom(65536)
        except socket.timeout:
            continue
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                seen.add(m.get_srcSystem())
            if on_msg:
                on_msg(m)
        if want(seen):
            break
    return seen


def test_spawn_eight_fly_and_ctrl_c_leaves_nothing():
    sock, out_port = udp_listener()
    base = free_port_block(8)
    leaked, _ = udp_listener()            # an fd the spawn parent inherits: its children must close it
    proc = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--zenoh-connect", "none", "--count", "8", "--base-port", str(base), "--layout", "circle",
                                      "--spacing", "3", "--speedup", "20", "--out", f"udp:127.0.0.1:{out_port}"),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, pass_fds=[leaked.fileno()])
    kids = []
    try:
        seen = _listen(sock, lambda s: len(s) == 8, 20)
        assert seen == set(range(1, 9))
        kids = psutil.Process(proc.pid).children()
        assert len(kids) == 8
        # each child holds exactly one socket, its own UDP port (nothing inherited from the parent)
        ports = set()
        for k in kids:
            conns = k.net_connections(kind="all")
            assert len(conns) == 1 and conns[0].type == socket.SOCK_DGRAM, conns
            ports.add(conns[0].laddr.port)
        assert ports == {base + i for i in range(8)}
        assert any(c.laddr.port == leaked.getsockname()[1] for c in psutil.Process(proc.pid).net_connections("udp"))
        # each one flies: arm + take off over its own port, watch the altitude on the shared --out listener
        gcs = [Gcs(base + k - 1, k) for k in range(1, 9)]
        try:
            for g in gcs:
                g.wait_heartbeat()
                assert g.arm().result == M.MAV_RESULT_ACCEPTED
                assert g.takeoff(2.0 + 0.5 * g.target).result == M.MAV_RESULT_ACCEPTED
            alt = {}

            def note(m):
                if m.get_type() == "GLOBAL_POSITION_INT":
                    alt[m.get_srcSystem()] = m.relative_alt / 1000.0
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not (
                    len(alt) == 8 and all(abs(alt[k] - (2.0 + 0.5 * k)) < 0.2 for k in alt)):
                _listen(sock, lambda s: True, 0.3, note)
            assert len(alt) == 8 and all(abs(alt[k] - (2.0 + 0.5 * k)) < 0.2 for k in alt), alt
        finally:
            for g in gcs:
                g.close()
        os.killpg(proc.pid, signal.SIGINT)          # a terminal's Ctrl-C: the whole process group
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert "Traceback" not in err
        lines = out.splitlines()
        assert lines[0].split()[:3] == ["sysid", "port", "pid"]
        assert any(ln.split()[:2] == ["8", str(base + 7)] for ln in lines)
        gone = psutil.wait_procs(kids, timeout=5)[1]
        assert not gone, f"left behind: {gone}"
    finally:
        stop_process(proc, signal.SIGKILL)
        for k in kids:
            if k.is_running():
                k.kill()
        sock.close()
        leaked.close()


def _children(proc, n, timeout=20.0):
    """The spawn parent's n agent processes, once forked (by pid: fork order is sysid order)."""
    deadline = time.monotonic() + timeout
    kids = []
    while time.monotonic() < deadline and len(kids) < n:
        kids = psutil.Process(proc.pid).children()
        time.sleep(0.1)
    assert len(kids) == n
    return sorted(kids, key=lambda k: k.pid)


def _spawn(base, count, *extra):
    return subprocess.Popen(agent_cmd("spawn", "--router", "none", "--zenoh-connect", "none", "--count", str(count), "--base-port", str(base),
                                      "--out", "none", "--speedup", "5", "--quiet", *extra),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_spawn_names_the_agent_that_died_and_the_others_fly_on():
    base = free_port_block(3)
    proc = _spawn(base, 3)
    g = Gcs(base + 2, 3)
    try:
        kids = _children(proc, 3)
        g.wait_heartbeat()
        os.kill(kids[1].pid, signal.SIGKILL)                  # sysid 2
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(psutil.Process(proc.pid).children()) != 2:
            time.sleep(0.1)
        assert [k.pid for k in psutil.Process(proc.pid).children()] == [kids[0].pid, kids[2].pid]
        # sysid 3 still flies: 2 s of sim time pass on it after the death
        g.drain()
        t = g.sim_time
        g.wait_sim(2.0, timeout=10)
        assert g.sim_time >= t + 2.0
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 1                            # one died: the exit code says so
        assert f"agent sysid 2 (pid {kids[1].pid}, port {base + 1}) died: killed by SIGKILL; 2 fly on" in err, err
        assert "Traceback" not in err
        assert not psutil.wait_procs(kids, timeout=5)[1]
    finally:
        g.close()
        stop_process(proc, signal.SIGKILL)


def test_spawn_exit_on_death_stops_them_all():
    base = free_port_block(3)
    proc = _spawn(base, 3, "--exit-on-death")
    try:
        kids = _children(proc, 3)
        os.kill(kids[1].pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 1
        assert "sysid 2" in err and "SIGKILL" in err and "--exit-on-death" in err
        assert not psutil.wait_procs(kids, timeout=5)[1]
    finally:
        stop_process(proc, signal.SIGKILL)


def test_spawn_restart_same_sysid_and_port_on_the_ground(tmp_path):
    """A killed agent comes back on its port, disarmed on the ground where --restart-at puts it."""
    base = free_port_block(2)
    pads = tmp_path / "pads.txt"
    pads.write_text("5,5,0\n-3,4,0\n")
    proc = _spawn(base, 2, "--restart", "--restart-at", str(pads))
    g = Gcs(base + 1, 2)
    try:
        kids = _children(proc, 2)
        g.wait_heartbeat()
        assert g.arm().result == M.MAV_RESULT_ACCEPTED
        assert g.takeoff(2.0).result == M.MAV_RESULT_ACCEPTED
        g.wait_position(0, 2, -2, 0.2, timeout=30)             # the line layout: sysid 2 at E = 2 m
        os.kill(kids[1].pid, signal.SIGKILL)
        deadline = time.monotonic() + 20
        new = []
        while time.monotonic() < deadline and not new:
            new = [k for k in psutil.Process(proc.pid).children() if k.pid not in {kk.pid for kk in kids}]
            time.sleep(0.1)
        assert len(new) == 1
        # the same sysid on the same port, a new boot: disarmed, on its pad
        g.last.clear()
        g.wait_until(lambda g: g.position() is not None and g.last.get("HEARTBEAT") is not None
                     and abs(g.position()[2]) < 0.05, 20, "the restarted agent's telemetry")
        assert not g.armed()
        assert math.dist(g.position()[:2], (-3, 4)) < 0.05, g.position()
        assert g.arm().result == M.MAV_RESULT_ACCEPTED        # and it flies again
        assert psutil.Process(kids[0].pid).is_running()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 1
        assert "agent sysid 2" in err and "restarting it in 0.5 s" in err and "restarted: pid" in err, err
    finally:
        g.close()
        stop_process(proc, signal.SIGKILL)


@pytest.mark.fast
def test_restart_back_off_and_crash_loop_limit():
    from quadswarm.sitl.restart import RESTART_WINDOW_S, RestartPolicy
    p = RestartPolicy(3)
    assert [p.death(2, t) for t in (0.0, 1.0, 2.0)] == [0.5, 1.0, 2.0]
    assert p.death(2, 3.0) is None                             # a fourth death within the minute: given up
    assert p.death(5, 3.0) == 0.5                              # per agent
    assert p.death(2, 3.0 + RESTART_WINDOW_S + 0.1) == 0.5     # the window slid past the old deaths


def test_spawn_sigterm_and_port_clash():
    base = free_port_block(2)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", base + 1))                 # sysid 2's port is taken
    try:
        r = subprocess.run(agent_cmd("spawn", "--router", "none", "--zenoh-connect", "none", "--count", "2", "--base-port", str(base), "--out", "none", "--quiet"),
                           cwd=REPO, capture_output=True, text=True, timeout=30)
        assert r.returncode == 1 and "sysid 2" in r.stderr and "Traceback" not in r.stderr
    finally:
        blocker.close()
    proc = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--zenoh-connect", "none", "--count", "2", "--base-port", str(base), "--out", "none", "--quiet"),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    g = Gcs(base, 1)
    try:
        g.wait_heartbeat()
        kids = psutil.Process(proc.pid).children()
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=20)
        assert proc.returncode == 0
        assert not psutil.wait_procs(kids, timeout=5)[1]
    finally:
        g.close()
        stop_process(proc, signal.SIGKILL)


@pytest.mark.parametrize("args, needle", [
    (["--count", "0"], "--count"),
    (["--count", "251"], "--count"),
    (["--count", "3", "--layout", "/nonexistent/file"], "--layout"),
    (["--count", "3", "--spacing", "nan"], "--spacing"),
    (["--count", "3", "--speedup", "0"], "--speedup"),
    (["--layout", "line"], "--count"),
    (["--count", "2", "--restart", "--exit-on-death"], "exclude each other"),
    (["--count", "2", "--max-restarts", "0"], "--max-restarts"),
    (["--count", "2", "--restart-at", "/nonexistent/file"], "--restart-at"),
])
def test_spawn_bad_flags(args, needle):
    r = subprocess.run(agent_cmd("spawn", *args), cwd=REPO, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_layouts(tmp_path):
    from quadswarm.sitl.layouts import layout_positions
    import math
    c = layout_positions("circle", 6, 2.0)
    d = [math.dist(c[i], c[(i + 1) % 6]) for i in range(6)]
    assert all(abs(x - 2.0) < 1e-9 for x in d)
    g = layout_positions("grid", 5, 3.0)
    assert g[:4] == [(0.0, 0.0, 0.0), (0.0, 3.0, 0.0), (0.0, 6.0, 0.0), (3.0, 0.0, 0.0)]
    f = tmp_path / "pos.csv"
    f.write_text("# n,e,d\n1,2,0\n3 4\n")
    assert layout_positions(str(f), 2, 1.0) == [(1.0, 2.0, 0.0), (3.0, 4.0, 0.0)]
    with pytest.raises(ValueError):
        layout_positions(str(f), 3, 1.0)


def test_spawn_params_dir_saves_per_agent(tmp_path):
    base = free_port_block(2)
    (tmp_path / "agent2.parm").write_text("WPNAV_SPEED 420\n")
    proc = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--zenoh-connect", "none", "--count", "2", "--base-port", str(base), "--out", "none", "--quiet",
                                      "--speedup", "10", "--params-dir", str(tmp_path)),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    g = Gcs(base + 1, 2)
    try:
        g.wait_heartbeat()
        assert g.param_get("WPNAV_SPEED").param_value == 420
        assert g.param_get("SYSID_THISMAV").param_value == 2
        assert g.param_set("RTL_ALT", 3000).param_value == 3000
    finally:
        g.close()
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=20)
    assert "RTL_ALT 3000" in (tmp_path / "agent2.parm").read_text()
    assert not (tmp_path / "agent1.parm").exists()
