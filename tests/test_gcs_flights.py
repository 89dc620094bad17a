"""Formation service flights with real agent processes over loopback (issue 4's list).

- six followers in a V behind a leader flying a square (shape turning with the heading);
- vehicles whose LOCAL_NED origins differ, plus a follower that joins late and gets a slot;
- the leader flying its own uploaded mission in AUTO while the followers keep the shape.
Assertions are on sim time; agents run faster than real time, and the tests wait on sim time.
The agents' on-board avoidance is off (AVD_ENABLE 0, or no neighbour plane): they fly the service's
setpoints alone, so what is measured is the service's.
"""
import math
import queue
import subprocess
import threading
import time

import numpy as np
import pytest

from quadswarm.gcs.bringup import BringupConfig
from quadswarm.gcs.frame_map import FrameMap
from quadswarm.gcs.hub import LinkConfig
from quadswarm.gcs.law_avoid import AvoidConfig
from quadswarm.gcs.laws import LawConfig
from quadswarm.gcs.plan import PlanConfig
from quadswarm.gcs.service import Config, FormationService, RunConfig
from quadswarm.gcs.slots import ShapeConfig
from quadswarm.geodesy import ARDUPILOT, Geodetic
from quadswarm.ports import free_port_block
from quadswarm.testing import Swarm
from tests.agentproc import REPO, agent_cmd, stop_process
from tests.separation import assert_separated
from tests.test_gcs_service import wait_until


ALONE = {"AVD_ENABLE": 0}


def _per_agent(starts, origins):
    """Each agent's --start and its own --origin: a Swarm's vehicles share one origin, so these run alone."""
    return {k: ["--start=" + ",".join(f"{v:.6f}" for v in s), f"--origin={o.lat:.9f},{o.lon:.9f},{o.alt:.4f}"]
            for k, (s, o) in enumerate(zip(starts, origins), 1)}


@pytest.mark.swarm(count=7, speedup=5, params=ALONE,
                   layout=[(0, 0, 0)] + [(-2.0 - 1.5 * (k // 3), -2.0 + 2.0 * (k % 3), 0) for k in range(6)])
def test_v_of_six_behind_a_leader_flying_a_square(swarm):
    speed = swarm.speedup
    side = 4.0
    square = np.array([[0, 0, -3], [side, 0, -3], [side, side, -3], [0, side, -3], [0, 0, -3]], float)
    cfg = Config(links=LinkConfig(count=7, base_port=swarm.base_port, speedup_hint=speed),
                 bringup=BringupConfig(takeoff_alt=3.0, start_timeout=60),
                 shape=ShapeConfig("wedge", size=1.5, wedge_angle=math.radians(35), heading_locked=True),
                 law=LawConfig("geometric", avoid=AvoidConfig(d_safe=1.0)),
                 plan=PlanConfig(waypoints=square, dwell=[8.0], path_yaw="follow", max_yaw_rate=math.radians(20),
                                 max_speed=0.5),
                 run=RunConfig(quiet=True, max_wall=200))
    res = FormationService(cfg).run()
    assert len(res.followers) == 6 and len(res.rows) == 5
    slots = res.formation.shape.offsets_body
    for row, wp in zip(res.rows, range(5)):
        # the shape's body offsets, every one behind the leader (x < 0): distances as designed
        want = np.array([np.linalg.norm(slots[res.slots[s]]) for s in res.followers])
        assert np.allclose(row["R"], want, atol=0.01), (wp, row["R"], want)
    # V behind the leader in its direction of travel at each corner, and nobody too close;
    # every corner must have been checked (no tick qualifying would otherwise pass unnoticed)
    checked = {}
    for k in res.record.ticks:
        if k.wp >= 1 and k.t > res.path.arrive[k.wp] + 5:
            yaw = res.path.sample(k.t).yaw
            rel = k.pos[1:] - k.pos[0]
            fwd = rel[:, 0] * math.cos(yaw) + rel[:, 1] * math.sin(yaw)
            assert len(fwd) == 6 and np.all(fwd < -0.5), (k.t, fwd)
            checked[k.wp] = checked.get(k.wp, 0) + 1
    assert sorted(checked) == [1, 2, 3, 4] and min(checked.values()) >= 20, checked
    dmin = min(np.min(k.d[np.triu_indices(len(k.followers), 1)]) for k in res.record.ticks if len(k.followers) > 1)
    assert dmin > 0.8 * cfg.law.avoid.d_safe, dmin
    assert_separated(res)


def test_different_origins_and_a_late_joiner():
    speed = 10
    swarm = Geodetic(47.397742, 8.545594, 488.0)
    origins = [swarm] + [ARDUPILOT.to_geodetic(p, swarm) for p in ([250.0, -120.0, 1.5], [-180.0, 300.0, -2.0],
                                                                   [90.0, 60.0, 0.5])]
    # the late joiner stands off the formation's path: one standing under it waits for its column to clear
    # (gcs.bringup), here for good (a follower's slot ends 0.5 m from (3, 0), where it stood before)
    want = [(0, 0, 0), (-1.5, 1.5, 0), (-1.5, -1.5, 0), (3.0, 2.5, 0)]
    starts = [FrameMap.between(o, swarm).to_local(np.array(w, float)) for o, w in zip(origins, want)]
    base = free_port_block(4)
    per = _per_agent(starts, origins)
    procs = {k: subprocess.Popen(agent_cmd("agent", "--zenoh-connect", "none", "--sysid", str(k), "--base-port", str(base), "--speedup",
                                           str(speed), "--out", "none", *per[k]), cwd=REPO, stdin=subprocess.DEVNULL)
             for k in (1, 2, 3)}
    try:
        cfg = Config(links=LinkConfig(count=4, base_port=base, speedup_hint=speed),
                     bringup=BringupConfig(start_timeout=4.0),
                     plan=PlanConfig(waypoints=np.array([[0, 0, -2], [2, 0, -2]], float), dwell=[8.0, 30.0]),
                     run=RunConfig(quiet=True, max_wall=200))
        svc = FormationService(cfg)
        out = {}
        th = threading.Thread(target=lambda: out.setdefault("res", svc.run()), daemon=True)
        th.start()
        wait_until(lambda: svc.started, time.monotonic() + 90, "the formation to start")
        assert len(svc.followers) == 2
        procs[4] = subprocess.Popen(agent_cmd("agent", "--zenoh-connect", "none", "--sysid", "4", "--base-port", str(base), "--speedup",
                                              str(speed), "--out", "none", *per[4]), cwd=REPO, stdin=subprocess.DEVNULL)
        th.join(150)
        assert not th.is_alive()
        res = out["res"]
    finally:
        for p in procs.values():
            stop_process(p)
    # the frames: each vehicle's origin offset in the swarm frame is known exactly
    for k, o in enumerate(origins, 1):
        fr = svc.links[k].frame
        assert np.allclose(fr.to_swarm([0, 0, 0]), FrameMap.between(o, swarm).offset, atol=0.02)
    assert any("joined [4]" in e for e in res.events), res.events
    assert res.followers == (2, 3, 4) and sorted(res.slots.values()) == [0, 1, 2]
    last = res.rows[-1]
    assert last["followers"] == (2, 3, 4)
    assert np.allclose(last["R"], 1.5, atol=0.005), last["R"]
    assert np.allclose(list(last["d"].values()), 1.5 * math.sqrt(3), atol=0.01), last["d"]
    assert_separated(res)          # the late joiner takes off and flies to its slot past the others


@pytest.mark.parametrize("fmt", ["ned", "qgc"])
def test_leader_flies_its_mission_in_auto(tmp_path, fmt):
    speed = 10
    mission = tmp_path / "mission.txt"
    if fmt == "ned":
        mission.write_text("# N E D HOLD\n3 0 -2 10\n3 3 -2 10\n")
    else:   # QGroundControl's plain-text mission, relative altitudes, around the agents' default origin
        o = Geodetic(47.397742, 8.545594, 488.0)
        a, b = ARDUPILOT.to_geodetic([3, 0, 0], o), ARDUPILOT.to_geodetic([3, 3, 0], o)
        mission.write_text("QGC WPL 110\n"
                           f"0\t1\t0\t16\t0\t0\t0\t0\t{o.lat:.8f}\t{o.lon:.8f}\t488.0\t1\n"
                           f"1\t0\t3\t16\t10\t0\t0\t0\t{a.lat:.8f}\t{a.lon:.8f}\t2.0\t1\n"
                           f"2\t0\t3\t16\t10\t0\t0\t0\t{b.lat:.8f}\t{b.lon:.8f}\t2.0\t1\n")
    starts = [(0, 0, 0), (-1.0, 1.3, 0), (-1.0, -1.3, 0), (1.5, 0, 0)]
    with Swarm(4, speedup=speed, layout=starts, params=ALONE, workdir=tmp_path / "quadswarm") as swarm:
        cfg = Config(links=LinkConfig(count=4, base_port=swarm.base_port, speedup_hint=speed),
                     bringup=BringupConfig(start_timeout=60), plan=PlanConfig(mission=str(mission), dwell=[8.0]),
                     run=RunConfig(quiet=True, max_wall=150))
        res = FormationService(cfg).run()
    assert any("uploaded" in e for e in res.events) and any("AUTO" in e for e in res.events)
    assert len(res.rows) >= 1
    lead = res.record.ticks[-1].pos[0]
    assert np.linalg.norm(lead[:2] - [3, 3]) < 0.3, lead
    assert [r["wp"] for r in res.rows] == [1, 2]
    for row, want in zip(res.rows, ([3, 0, -2], [3, 3, -2])):
        assert np.allclose(row["leader_plan"], want, atol=0.05), row["leader_plan"]
        assert np.allclose(row["R"], 1.5, atol=0.04), row["R"]
    assert_separated(res)


def test_command_line_listening_url_record_and_ctrl_c(tmp_path):
    """`quadswarm gcs --url udpin:...` on agents streaming to it (--out); Ctrl-C prints the tables."""
    import signal
    import sys
    speed = 10
    listen = free_port_block(1)
    swarm = Swarm(3, speedup=speed, layout=[(0, 0, 0), (-1, 1, 0), (-1, -1, 0)], params=ALONE,
                  out=[f"udp:127.0.0.1:{listen}"], workdir=tmp_path / "quadswarm").start()
    rec = tmp_path / "run.csv"
    gcs = subprocess.Popen([sys.executable, "-m", "quadswarm", "gcs", "--url", f"udpin:127.0.0.1:{listen}",
                            "--expect", "3", "--shape", "line", "--size", "2", "--path", "0,0,-2;2,0,-2",
                            "--dwell", "4", "--duration", "0", "--speedup-hint", str(speed), "--record", str(rec)],
                           cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in gcs.stdout], daemon=True)
    reader.start()
    seen = []
    try:
        deadline = time.monotonic() + 90
        # the service's sim clock passing the path's end (both waypoints flown), not a wall-clock sleep
        while not any("path flown" in line for line in seen):
            assert time.monotonic() < deadline, "".join(seen)
            try:
                seen.append(lines.get(timeout=0.5))
            except queue.Empty:
                assert gcs.poll() is None, gcs.stderr.read()[-2000:]
        gcs.send_signal(signal.SIGINT)
        gcs.wait(30)
        reader.join(10)
        err = gcs.stderr.read()
    finally:
        if gcs.poll() is None:
            gcs.kill()
        swarm.stop()
    while not lines.empty():
        seen.append(lines.get())
    text = "".join(seen)
    assert gcs.returncode == 0, err[-2000:]
    assert "interrupted" in text and "Table 6.1" in text and "Table 6.2" in text and "settle time" in text, text
    assert rec.exists() and rec.stat().st_size > 1000
    from quadswarm.gcs.record import read_csv
    cols = read_csv(str(rec))
    last = cols["t"] > cols["t"][-1] - 1.0
    assert np.allclose(cols["R_2"][last], 2.0, atol=0.02) and np.allclose(cols["R_3"][last], 2.0, atol=0.02)
    assert_separated(cols)
