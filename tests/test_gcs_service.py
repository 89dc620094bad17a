"""The formation service's flags, tables, record/plot, and its loop against the stand-in fleet.

The stand-in fleet (gcs.fakefleet) speaks MAVLink over real UDP sockets, so the service runs
the same code path as with real agents, only against point-mass vehicles (fast, cheap).
"""
import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from quadswarm.gcs import service, tables
from quadswarm.gcs.fakefleet import FakeFleet
from quadswarm.geodesy import ARDUPILOT, Geodetic
from quadswarm.gcs.record import read_csv
from quadswarm.gcs.service import Config, FormationService

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _free_base(n):
    from quadswarm.ports import free_port_block
    return free_port_block(n)


@pytest.mark.parametrize("argv, needle", [
    (["--count", "4", "--method", "bogus"], "invalid choice"),
    (["--count", "4", "--shape", "star"], "invalid choice"),
    (["--count", "4", "--size", "-1"], "--size must be > 0"),
    (["--count", "4", "--d-safe", "2"], "impossible shape"),
    (["--count", "4", "--shape", "line", "--size", "0.5"], "impossible shape"),
    (["--count", "4", "--path", "1,2"], "not N,E,D"),
    (["--count", "4", "--rate", "0"], "--rate must be > 0"),
    (["--count", "4", "--k-damp", "1.5"], "--k-damp"),
    ([], "give --count N or at least one --url"),
    (["--url", "tcp:1.2.3.4"], "bad MAVLink URL"),
    (["--count", "4", "--takeoff-alt", "0"], "--takeoff-alt"),
    (["--count", "4", "--nope"], "unrecognized arguments"),
])
def test_bad_flags_one_line_exit_2(argv, needle, capsys):
    rc = service.main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and needle in err, err


def test_bad_flags_through_dispatcher():
    p = subprocess.run([sys.executable, "-m", "quadswarm", "gcs", "--count", "3", "--d-safe", "9"],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "impossible shape" in p.stderr
    p = subprocess.run([sys.executable, "-m", "quadswarm", "plot", "/nonexistent.csv"],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1


def test_impossible_offsets_file(tmp_path, capsys):
    f = tmp_path / "off.txt"
    f.write_text("1 0 0\n1 0 0\n0 2 0\n")
    assert service.main(["--count", "4", "--offsets", str(f)]) == 2
    assert "coincide" in capsys.readouterr().err


def _run_fake(cfg, fleet_kw, late=None):
    fleet = FakeFleet(**fleet_kw)
    th = threading.Thread(target=fleet.run, kwargs={"duration": 400}, daemon=True)
    th.start()
    try:
        svc = FormationService(cfg)
        res = svc.run()
    finally:
        fleet.stop = True
        th.join(5)
        for s in fleet.socks:
            s.close()
    svc.fleet = fleet
    return svc, res


def test_fake_fleet_geometric_grid_exact_and_recorded(tmp_path):
    base = _free_base(10)
    starts = [(3.0 * (k % 4), 3.0 * (k // 4), 0.0) for k in range(10)]
    rec = tmp_path / "run.csv"
    cfg = Config(count=10, base_port=base, method="geometric", shape="grid", size=2.0, d_safe=1.0,
                 waypoints=np.array([[0, 0, -3], [4, 0, -3]], float), dwell=[10.0], speedup_hint=10,
                 record=str(rec), quiet=True, start_timeout=20, on_exit="land", approach="step")
    svc, res = _run_fake(cfg, dict(count=10, base_port=base, speedup=10, starts=starts))
    assert len(res.followers) == 9 and len(res.rows) == 2
    assert list(svc.fleet.mode) == [9] * 10          # --on-exit land
    want = np.linalg.norm(svc.shape.offsets_body, axis=1)
    for row in res.rows:
        got = np.array([row["R"][res.followers.index(s)] for s in res.followers])
        exp = np.array([want[res.slots[s]] for s in res.followers])
        assert np.allclose(got, exp, atol=5e-3)
    cols = read_csv(str(rec))
    assert {"t", "wp", "leg", "v1_n", "v2_sp_d", "R_2", "d_2_3", "d_min"} <= set(cols)
    assert np.nanmin(cols["d_min"][cols["t"] > 3]) > 0.9 * cfg.d_safe
    from quadswarm.gcs.plot import plot_run
    files = plot_run(str(rec), str(tmp_path))
    assert len(files) == 4 and all(os.path.getsize(f) > 5000 for f in files)


def test_fake_fleet_different_origins_swarm_frame():
    """Vehicles with their own LOCAL_NED origins: the service converts both ways."""
    base = _free_base(4)
    swarm = Geodetic(47.397742, 8.545594, 488.0)
    # origins as a vehicle can report them: whole degE7 and millimetres
    origins = [swarm] + [Geodetic(round(g.lat, 7), round(g.lon, 7), round(g.alt, 3)) for g in (
        ARDUPILOT.to_geodetic(p, swarm) for p in ([300.0, -200.0, 2.0], [-150.0, 400.0, -1.0], [50.0, 50.0, 0.0]))]
    want = [(0, 0, 0), (-2, 1, 0), (-2, -1, 0), (1, 3, 0)]
    from quadswarm.gcs.frames import FrameMap
    starts = [FrameMap.between(o, swarm).to_local(np.array(w, float)) for o, w in zip(origins, want)]
    cfg = Config(count=4, base_port=base, method="geometric", shape="circle", size=1.5,
                 waypoints=np.array([[0, 0, -2], [2, 1, -2]], float), dwell=[10.0], speedup_hint=10, quiet=True)
    svc, res = _run_fake(cfg, dict(count=4, base_port=base, speedup=10, starts=starts, origins=origins))
    off = svc.members[2].v.frame.offset
    assert np.allclose(off, [300.0, -200.0, 2.0], atol=0.01)                        # degE7 rounding
    assert np.allclose(off, ARDUPILOT.to_ned(origins[1], swarm), atol=1e-6)          # exactly its origin
    for row in res.rows:
        assert np.allclose(row["R"], 1.5, atol=3e-3)
        assert np.allclose(list(row["d"].values()), 1.5 * math.sqrt(3), atol=5e-3)


def test_tables_text_and_settle():
    rows = [{"wp": 0, "leader_plan": np.array([1, 0, -2.0]), "leader_pos": np.zeros(3), "followers": (2, 3, 4),
             "R": [1.5, 1.5, 1.5], "d": {(0, 1): 2.5981, (0, 2): 2.5981, (1, 2): 2.5981}, "t": 5.0}]
    text = tables.format_tables(rows)
    assert "Table 6.1" in text and "(1,0,2)" in text and "2.5981" in text
    cmp = tables.format_comparison({"geometric": rows, "potential": rows}, {"geometric": 1.0, "potential": 2.0}, "x")
    assert "1.5005" in cmp and "2.5984" in cmp and "geometric" in cmp


def test_fake_fleet_lost_follower_reshapes_and_returns():
    """A follower whose link goes silent leaves the shape (reassigned), and rejoins when it is back."""
    base = _free_base(5)
    starts = [(0, 0, 0), (-2, 2, 0), (-2, -2, 0), (2, 2, 0), (2, -2, 0)]
    fleet = FakeFleet(count=5, base_port=base, speedup=10, starts=starts)
    th = threading.Thread(target=fleet.run, kwargs={"duration": 400}, daemon=True)
    th.start()
    cfg = Config(count=5, base_port=base, method="geometric", shape="circle", size=2.0, d_safe=1.0,
                 waypoints=np.array([[0, 0, -2]], float), dwell=[60.0], speedup_hint=10, quiet=True)
    svc = FormationService(cfg)
    out = {}
    run = threading.Thread(target=lambda: out.setdefault("res", svc.run()), daemon=True)
    try:
        run.start()
        t_end = time.monotonic() + 30
        while not (svc.started and len(svc.followers) == 4) and time.monotonic() < t_end:
            time.sleep(0.05)
        time.sleep(0.5)
        fleet.silent.add(4)                      # sysid 5
        while len(svc.followers) != 3 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert svc.followers == (2, 3, 4)
        time.sleep(1.5)                          # 15 s of sim: the three re-form
        R = [np.linalg.norm(svc.members[s].v.pos_ned - svc.members[1].v.pos_ned) for s in (2, 3, 4)]
        assert np.allclose(R, 2.0, atol=0.01)
        fleet.silent.clear()
        while len(svc.followers) != 4 and time.monotonic() < t_end + 10:
            time.sleep(0.05)
        assert svc.followers == (2, 3, 4, 5)
        run.join(30)
    finally:
        svc._stop = True
        fleet.stop = True
        th.join(5)
        for s in fleet.socks:
            s.close()
    ev = out["res"].events
    assert any("left [5]" in e for e in ev) and any("joined [5]" in e for e in ev)
    assert any("vehicle 5: already flying" in e for e in ev), ev
