"""`quadswarm spawn`: N forked agents, one --out listener sees them all, Ctrl-C leaves nothing."""
from __future__ import annotations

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
    proc = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--count", "8", "--base-port", str(base), "--layout", "circle",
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


def test_spawn_names_the_agent_that_died():
    base = free_port_block(3)
    proc = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--count", "3", "--base-port", str(base), "--out", "none",
                                      "--speedup", "5", "--quiet"),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        kids = []
        while time.monotonic() < deadline and len(kids) < 3:
            kids = psutil.Process(proc.pid).children()
            time.sleep(0.1)
        assert len(kids) == 3
        victim = sorted(kids, key=lambda k: k.pid)[1]     # forked second: sysid 2
        os.kill(victim.pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 1
        assert "sysid 2" in err and "SIGKILL" in err
        assert not psutil.wait_procs(kids, timeout=5)[1]
    finally:
        stop_process(proc, signal.SIGKILL)


def test_spawn_sigterm_and_port_clash():
    base = free_port_block(2)
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", base + 1))                 # sysid 2's port is taken
    try:
        r = subprocess.run(agent_cmd("spawn", "--router", "none", "--count", "2", "--base-port", str(base), "--out", "none", "--quiet"),
                           cwd=REPO, capture_output=True, text=True, timeout=30)
        assert r.returncode == 1 and "sysid 2" in r.stderr and "Traceback" not in r.stderr
    finally:
        blocker.close()
    proc = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--count", "2", "--base-port", str(base), "--out", "none", "--quiet"),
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
])
def test_spawn_bad_flags(args, needle):
    r = subprocess.run(agent_cmd("spawn", *args), cwd=REPO, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_layouts(tmp_path):
    from quadswarm.sitl.spawn import layout_positions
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
    proc = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--count", "2", "--base-port", str(base), "--out", "none", "--quiet",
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
