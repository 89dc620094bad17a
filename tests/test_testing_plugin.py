"""The pytest plugin: the marker-configured `swarm` fixture, `formation_service`, and the failure report.

The plugin loads through its pytest11 entry point: this very suite gets the fixtures without
importing anything, and so does the inner pytest session run on a temporary test file below.
"""
from __future__ import annotations

import math
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest


LAYOUT = pathlib.Path(__file__).with_name("data") / "line3_leader_middle.txt"


@pytest.mark.swarm(count=3, speedup=10, layout=str(LAYOUT))
def test_formation_service_flies_the_marked_swarm(swarm, formation_service):
    """`quadswarm gcs` in a line of 2 m from a line with the leader in the middle, leader to (1, 0, -2):
    the followers end 2 m from the leader (the shape's size, within the service's 5 cm settle band) by
    their own ground truth, the service's record says the same (R_i), and nobody crossed anybody."""
    assert len(swarm) == 3 and swarm.speedup == 10
    assert [v.start_ned for v in swarm] == [(0.0, 0.0, 0.0), (0.0, -2.0, 0.0), (0.0, 2.0, 0.0)]
    svc = formation_service("--shape", "line", "--size", "2", "--path", "0,0,-2;1,0,-2", "--dwell", "5")
    assert svc.wait(timeout=120) == 0, svc.stderr[-2000:]
    # each agent keeps its own clock (no lockstep): on a loaded machine one may trail the service's by
    # seconds of sim time, still flying its last setpoints (--on-exit hold), so wait on its own clock
    def in_line(s):
        pos = s.positions()
        return np.allclose(pos[1], (1.0, 0.0, -2.0), atol=0.05) and all(
            abs(math.dist(pos[k], pos[1]) - 2.0) < 0.05 and abs(pos[k][2] + 2.0) < 0.05 for k in (2, 3))
    swarm.wait_until(in_line, sim_s=10.0, what="leader at (1, 0, -2), followers 2 m from it at 2 m up")
    cols = svc.record()
    assert cols["R_2"][-1] == pytest.approx(2.0, abs=0.05) and cols["R_3"][-1] == pytest.approx(2.0, abs=0.05)
    assert swarm.min_separation() > 1.8


@pytest.mark.swarm(count=2, speedup=10, signing_key=bytes(range(32)))
def test_formation_service_signs_for_a_signed_swarm(swarm, formation_service):
    """A signed swarm's service gets the key (`--signing-key`), so the formation flies: the agents refuse an
    unsigned service's every command (tests/test_signing.py)."""
    svc = formation_service("--shape", "line", "--size", "2", "--path", "0,0,-2;0,0,-2", "--dwell", "2")
    assert "--signing-key" in svc.cmd and svc.wait(timeout=120) == 0, svc.stderr[-2000:]
    assert max(svc.record()["R_2"][-5:]) == pytest.approx(2.0, abs=0.05)


@pytest.mark.swarm(count=2, speedup=10, lockstep=True, service_lockstep=True)
def test_formation_service_steps_with_a_service_lockstep_swarm(swarm, formation_service):
    """The agents stand at sim 0 until the service joins their barrier (`--lockstep BOARD`, passed on by
    the fixture); then it flies, and the agents' sim time is the service's: it ends with the plan."""
    assert (swarm.board.slots["t"] == 0).all()
    svc = formation_service("--shape", "line", "--size", "2", "--path", "0,0,-2;0,0,-2", "--dwell", "2")
    assert svc.cmd[svc.cmd.index("--lockstep") + 1] == swarm.board.path
    assert svc.wait(timeout=120) == 0, svc.stderr[-2000:]
    assert max(svc.record()["R_2"][-5:]) == pytest.approx(2.0, abs=0.05)
    assert "lockstep: stepping with the swarm from sim 0.00 s" in svc.stdout + svc.stderr


INNER = '''
import os
os.environ["MAVLINK20"] = "1"
import pytest
from pymavlink import mavutil


def test_default_swarm_is_four(swarm):
    assert [v.sysid for v in swarm] == [1, 2, 3, 4]


@pytest.mark.swarm(count=2, speedup=20)
def test_fails_after_arming(swarm):
    link = mavutil.mavlink_connection(swarm[1].url, source_system=255, source_component=190)
    link.mav.heartbeat_send(6, 8, 0, 0, 0)
    assert link.wait_heartbeat(timeout=10) is not None
    link.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)          # arm: "Arming motors"
    swarm.wait_until(lambda s: s.states()[1]["armed"], 10.0, "armed")
    swarm.wait_sim(0.5)
    assert False, "deliberately"
'''


def test_failed_test_report_names_statustexts_and_the_recorded_csv(tmp_path):
    (tmp_path / "test_inner.py").write_text(INNER)
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_inner.py"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=180)
    out = run.stdout
    assert run.returncode == 1 and "1 failed, 1 passed" in out, out[-3000:] + run.stderr[-2000:]
    section = out[out.index("quadswarm"):]
    assert re.search(r"sysid 1 udpout:127\.0\.0\.1:\d+ pid \d+ running: t=[\d.]+ s .* armed", section), section
    assert "STATUSTEXT Arming motors" in section, section
    csv_path = re.search(r"recorded states: (\S+truth\.csv)", section).group(1)
    with open(csv_path) as f:
        rows = f.read().splitlines()
    assert rows[0].startswith("wall_s,sysid,t,") and len(rows) > 20      # 20 Hz of sim time, 2 vehicles
    assert "test_default_swarm_is_four" not in section                      # only the failed test reports


def test_plugin_is_registered_as_a_pytest11_entry_point():
    from importlib.metadata import entry_points
    (ep,) = [e for e in entry_points(group="pytest11") if e.name == "quadswarm"]
    assert ep.value == "quadswarm.testing.plugin"
