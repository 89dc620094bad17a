"""MAVProxy (the PyPI package, a real third-party GCS) drives an agent headless over stdin.

It must detect the vehicle, download every parameter over the plain PARAM protocol
(param_ftp off), switch to GUIDED, arm and take off; a pymavlink observer on the same agent
sees the altitude rise. MAVProxy forks helpers that can outlive it: all its descendants are
killed by PID afterwards.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time

import psutil
import pytest

from tests.agentproc import Gcs

MAVPROXY = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable))
pytestmark = pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed")


class Reader:
    def __init__(self, stream):
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._run, args=(stream,), daemon=True)
        self._t.start()

    def _run(self, stream):
        for line in stream:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, text: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for ln in list(self.lines):
                if text in ln:
                    return ln
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy never printed {text!r}; last lines: {self.lines[-15:]}")


def start_mavproxy(port: int, home) -> tuple[subprocess.Popen, Reader]:
    """MAVProxy on an agent's port as sysid 255, param FTP off, HOME in `home`; stdin takes commands."""
    env = dict(os.environ, HOME=str(home), MAVLINK20="1")
    mp = subprocess.Popen(
        [sys.executable, MAVPROXY, f"--master=udpout:127.0.0.1:{port}", "--no-state",
         f"--state-basedir={home}", "--source-system=255", "--cmd=set param_ftp false"],
        cwd=str(home), env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, bufsize=1)
    return mp, Reader(mp.stdout)


def _kill_tree(mp):
    """Stop MAVProxy and the child it forks (which can outlive it): found first, then killed."""
    procs = []
    try:
        procs = [psutil.Process(mp.pid)] + psutil.Process(mp.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        pass
    try:
        mp.stdin.write("exit\n")
        mp.stdin.flush()
    except (BrokenPipeError, OSError):
        pass
    for p in procs:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(procs, timeout=5)
    mp.wait(5)


@pytest.mark.swarm(count=1, speedup=5)
def test_mavproxy_default_ftp_attempt_falls_back_at_once(tmp_path, swarm):
    """With param_ftp left on, MAVProxy's FTP request is NAKed and it uses the PARAM protocol."""
    from quadswarm.sitl.autopilot import PARAM_DEFS
    env = dict(os.environ, HOME=str(tmp_path), MAVLINK20="1")
    mp = subprocess.Popen(
        [sys.executable, MAVPROXY, f"--master={swarm[1].url}", "--no-state",
         f"--state-basedir={tmp_path}"],
        cwd=str(tmp_path), env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, bufsize=1)
    out = Reader(mp.stdout)
    try:
        out.wait_for("Detected vehicle 1:1", 30)
        t0 = time.monotonic()
        line = out.wait_for("Received", 30)
        assert f"Received {len(PARAM_DEFS)} parameters" in line
        assert time.monotonic() - t0 < 8.0            # no FTP timeout on the way
        assert not any("timed out" in ln or "fence breach" in ln for ln in out.lines), out.lines
    finally:
        _kill_tree(mp)


@pytest.mark.swarm(count=1, speedup=10)
def test_mavproxy_detects_downloads_params_guided_arm_takeoff(tmp_path, swarm):
    from quadswarm.sitl.autopilot import PARAM_DEFS
    mp, out = start_mavproxy(swarm[1].port, tmp_path)
    obs = Gcs(swarm[1].port, source_system=254, heartbeat_hz=2)
    try:
        out.wait_for("Detected vehicle 1:1", 30)
        line = out.wait_for("Received", 60)
        assert f"Received {len(PARAM_DEFS)} parameters" in line and "ftp" not in line, line

        def cmd(text):
            mp.stdin.write(text + "\n")
            mp.stdin.flush()
        obs.wait_heartbeat()
        cmd("mode GUIDED")
        obs.wait_until(lambda g: g.mode() == 4, 20, "GUIDED")
        cmd("arm throttle")
        obs.wait_until(lambda g: g.armed(), 20, "armed")
        t0 = obs.sim_time
        cmd("takeoff 5")
        alts = []

        def rising(g):
            m = g.last.get("GLOBAL_POSITION_INT")
            if m is not None:
                alts.append(m.relative_alt / 1000.0)
            return bool(alts) and alts[-1] > 4.8
        obs.wait_until(rising, 60, "altitude above 4.8 m")
        assert alts[0] < 1.0 and max(alts) < 5.3
        assert obs.sim_time - t0 < 15
    finally:
        obs.close()
        _kill_tree(mp)
