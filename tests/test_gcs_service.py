"""The formation service's flags, tables, record/plot, and its loop against the stand-in fleet.

The stand-in fleet (quadswarm.testing.fakefleet) speaks MAVLink over real UDP sockets, so the service runs
the same code path as with real agents, only against point-mass vehicles (fast, cheap).
Waits are on the service's sim clock, with a wall deadline.
"""
import contextlib
import io
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from quadswarm.gcs import flags, service, tables
from quadswarm.gcs.bringup import BringupConfig
from quadswarm.gcs.hub import LinkConfig
from quadswarm.gcs.law_approach import ApproachConfig
from quadswarm.gcs.laws import LawConfig
from quadswarm.gcs.plan import PlanConfig
from quadswarm.gcs.record import read_csv
from quadswarm.gcs.report import ReportConfig
from quadswarm.gcs.service import Config, FormationService, RunConfig
from quadswarm.gcs.slots import ShapeConfig
from quadswarm.geodesy import ARDUPILOT, Geodetic
from quadswarm.testing.fakefleet import FakeFleet
from tests.separation import MIN_SEPARATION_M, assert_separated

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _free_base(n):
    from quadswarm.ports import free_port_block
    return free_port_block(n)


def wait_until(pred, deadline, what):
    """Poll `pred` until it holds; fail naming `what` once the wall `deadline` (monotonic s) passes."""
    while not pred():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.02)


def wait_sim(svc, seconds, deadline):
    """Wait until `seconds` of the service's sim time have passed."""
    t_end = svc.now() + seconds
    wait_until(lambda: svc.now() >= t_end, deadline, f"{seconds:g} s of sim time")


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
    (["--count", "4", "--anchor-slack", "-1"], "--anchor-slack"),
    (["--count", "4", "--takeoff-alt", "1:x"], "--takeoff-alt"),
    (["--count", "4", "--tlog", "/nonexistent-folder/run.tlog"], "--tlog"),
    (["--count", "4", "--tlog", "/tmp"], "--tlog"),
    (["--count", "4", "--hold-damping", "-1"], "--hold-damping"),
    (["--count", "4", "--anchor-lag", "-1"], "--anchor-lag"),
    (["--count", "4", "--record-keep", "-1"], "--record-keep"),
])
@pytest.mark.fast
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


@pytest.mark.fast
def test_impossible_offsets_file(tmp_path, capsys):
    f = tmp_path / "off.txt"
    f.write_text("1 0 0\n1 0 0\n0 2 0\n")
    assert service.main(["--count", "4", "--offsets", str(f)]) == 2
    assert "coincide" in capsys.readouterr().err


@pytest.mark.fast
def test_help_shows_every_default_and_groups(capsys):
    assert service.main(["--help"]) == 0
    text = capsys.readouterr().out
    for group in ("vehicles:", "shape:", "formation law:", "potential field", "leader path:", "run and report:"):
        assert group in text, group
    for flag, default in (("--count", "0"), ("--rate", "20.0"), ("--pitch", "0"), ("--trim-gain", "0.5"),
                          ("--path-yaw", "0"), ("--on-exit", "hold")):
        help_of = text.split(f"\n  {flag} ", 1)[1].split("\n  --", 1)[0]
        assert f"(default: {default})" in " ".join(help_of.split()), (flag, help_of)
    assert "default default" not in text and "(default " not in text


@pytest.mark.fast
def test_config_file_and_command_line_override(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('[vehicles]\ncount = 5\n[shape]\nshape = "line"\nsize = 2.0\npitch = -30\n'
                 '[leader-path]\npath = "0,0,-2; 1,0,-2"\n[run]\nquiet = true\n')
    cfg = flags.config_from_argv(["--config", str(f), "--size", "3"])
    assert cfg.links.count == 5 and cfg.shape.shape == "line" and cfg.shape.size == 3.0
    assert cfg.shape.pitch == pytest.approx(math.radians(-30)) and cfg.run.quiet
    assert cfg.plan.waypoints.tolist() == [[0, 0, -2], [1, 0, -2]]


@pytest.mark.fast
def test_the_demo_scenario_is_a_gcs_config_file(tmp_path, capsys):
    from quadswarm.gcs.demo import SCENARIO
    cfg = flags.config_from_argv(["--config", SCENARIO, "--count", "4"])
    assert (cfg.shape.shape, cfg.shape.size, cfg.law.potential.k_rep, cfg.run.max_wall) == ("circle", 1.5, 30.0, 300.0)
    assert cfg.plan.waypoints[:, 0].tolist() == [1, 2, 3, 4, 5] and cfg.plan.dwell == (12.0,)
    bad = tmp_path / "bad.toml"
    bad.write_text(open(SCENARIO, encoding="utf-8").read().replace("size = 1.5", "sise = 1.5"))
    assert service.main(["--config", str(bad), "--count", "4"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--config {bad}: unknown setting 'gcs.shape.sise'" in err, err


def _fake_fleet(duration=400, **fleet_kw):
    """A FakeFleet flying in its own thread for `duration` sim s; a context manager that closes it."""
    return FakeFleet(**fleet_kw).start(duration)


def _run_fake(cfg, fleet_kw, out=None):
    with _fake_fleet(**fleet_kw) as fleet:
        svc = FormationService(cfg, out=out)
        res = svc.run()
    return svc, res, fleet


def test_a_service_with_no_end_holds_a_bounded_record_and_writes_all_of_it(tmp_path):
    """--duration 0 with --record-keep: memory holds the last keep s; the CSV still has the whole run."""
    base = _free_base(4)
    rec = tmp_path / "run.csv"
    out = io.StringIO()
    cfg = Config(links=LinkConfig(count=4, base_port=base, speedup_hint=10), shape=ShapeConfig("circle", 1.5),
                 plan=PlanConfig(waypoints=np.array([[0, 0, -3], [2, 0, -3]], float), dwell=[3.0]),
                 report=ReportConfig(record=str(rec), record_keep=5.0), run=RunConfig(duration=0, max_wall=6.0))
    svc, res, _ = _run_fake(cfg, dict(count=4, base_port=base, speedup=10), out=out)
    r = res.record
    assert r.dropped > 0, "the run was shorter than the bound"
    assert r.ticks[-1].t - r.ticks[0].t <= 5.0 * 1.1 + 1e-9
    cols = read_csv(str(rec))
    t = cols["t"]          # the whole run: from before what memory holds to its end, in order
    assert len(t) == len(r.ticks) + r.dropped and np.all(np.diff(t) >= 0)
    assert t[0] < r.ticks[0].t - 5.0 and t[-1] == pytest.approx(r.ticks[-1].t, abs=1e-4)
    assert f"holds the run from {r.ticks[0].t:.1f} s" in out.getvalue()
    assert res.settle == {}


@pytest.mark.fast
def test_the_hub_knows_when_telemetry_queues_faster_than_it_reads():
    """A poll that ends on its drain budget with datagrams left marks a backlog; one that drains clears it."""
    from quadswarm.dialect import mavlink
    from quadswarm.gcs.hub import Hub
    hub = Hub(speedup_hint=1.0)
    sock = hub.add_ports("127.0.0.1", [_free_base(1)])
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
        hb = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0).pack(mav)
        for _ in range(3000):
            tx.sendto(hb, sock.getsockname())
        hub.poll(0.5, budget=1e-4)
        assert hub.backlog_since is not None
        hub.poll(0.0, budget=math.inf)
        assert hub.backlog_since is None and 7 in hub.vehicles
    finally:
        tx.close()
        hub.close()


def test_sigterm_ends_a_run_like_ctrl_c_report_record_and_on_exit(tmp_path):
    """A supervisor's SIGTERM to `quadswarm gcs`: exit 0, the CSV written, the fleet told --on-exit."""
    base = _free_base(3)
    rec = tmp_path / "run.csv"
    with _fake_fleet(120, count=3, base_port=base, speedup=10, starts=[(3.0 * k, 0.0, 0.0) for k in range(3)]) as fleet:
        proc = subprocess.Popen([sys.executable, "-m", "quadswarm", "gcs", "--count=3", f"--base-port={base}",
                                 "--speedup-hint=10", "--duration=0", "--on-exit=land", f"--record={rec}"],
                                cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
        try:
            try:
                wait_until(lambda: fleet.flying.all(), time.monotonic() + 30, "every vehicle flying")
            except pytest.fail.Exception:
                proc.kill()
                pytest.fail(f"no flight; the service said: {proc.communicate()[0][-2000:]}")
            t0 = fleet.t_sim
            wait_until(lambda: fleet.t_sim > t0 + 5.0, time.monotonic() + 30, "5 s of sim time in flight")
            proc.send_signal(signal.SIGTERM)
            out = proc.communicate(timeout=20)[0]
            assert proc.returncode == 0, out
            assert f"ticks to {rec}" in out and len(read_csv(str(rec))["t"]) > 10
            wait_until(lambda: list(fleet.mode) == [9] * 3, time.monotonic() + 10, "every vehicle in LAND")
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()


def test_fake_fleet_geometric_grid_exact_and_recorded(tmp_path):
    base = _free_base(10)
    starts = [(3.0 * (k % 4), 3.0 * (k // 4), 0.0) for k in range(10)]
    rec = tmp_path / "run.csv"
    cfg = Config(links=LinkConfig(count=10, base_port=base, speedup_hint=10),
                 shape=ShapeConfig("grid", size=2.0), law=LawConfig(approach=ApproachConfig("step")),
                 plan=PlanConfig(waypoints=np.array([[0, 0, -3], [4, 0, -3]], float), dwell=[10.0]),
                 report=ReportConfig(record=str(rec), on_exit="land"), run=RunConfig(quiet=True))
    svc, res, fleet = _run_fake(cfg, dict(count=10, base_port=base, speedup=10, starts=starts))
    assert len(res.followers) == 9 and len(res.rows) == 2
    assert list(fleet.mode) == [9] * 10          # --on-exit land
    want = np.linalg.norm(res.formation.shape.offsets_body, axis=1)
    for row in res.rows:
        got = np.array([row["R"][res.followers.index(s)] for s in res.followers])
        exp = np.array([want[res.slots[s]] for s in res.followers])
        assert np.allclose(got, exp, atol=5e-3)
    cols = read_csv(str(rec))
    assert {"t", "wp", "leg", "v1_n", "v2_sp_d", "R_2", "d_2_3", "d_min"} <= set(cols)
    assert np.nanmin(cols["d_min"][cols["t"] > 3]) > 0.9 * cfg.law.avoid.d_safe
    assert_separated(cols)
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
    from quadswarm.gcs.frame_map import FrameMap
    starts = [FrameMap.between(o, swarm).to_local(np.array(w, float)) for o, w in zip(origins, want)]
    cfg = Config(links=LinkConfig(count=4, base_port=base, speedup_hint=10),
                 plan=PlanConfig(waypoints=np.array([[0, 0, -2], [2, 1, -2]], float), dwell=[10.0]),
                 run=RunConfig(quiet=True))
    svc, res, _ = _run_fake(cfg, dict(count=4, base_port=base, speedup=10, starts=starts, origins=origins))
    off = svc.links[2].frame.offset
    assert np.allclose(off, [300.0, -200.0, 2.0], atol=0.01)                        # degE7 rounding
    assert np.allclose(off, ARDUPILOT.to_ned(origins[1], swarm), atol=1e-6)          # exactly its origin
    for row in res.rows:
        assert np.allclose(row["R"], 1.5, atol=3e-3)
        assert np.allclose(list(row["d"].values()), 1.5 * math.sqrt(3), atol=5e-3)
    assert_separated(res)


def test_px4_vehicles_are_placed_on_wgs84():
    """Vehicles announcing PX4 (HEARTBEAT autopilot 12) convert lat/lon on WGS-84 (the stand-in fleet's
    GLOBAL_POSITION_INT then does too): with origins hundreds of metres apart, the formation is right in
    lat/lon, where ArduPilot's sphere would misplace them by about a metre."""
    from quadswarm.geodesy import WGS84
    base = _free_base(4)
    swarm = Geodetic(47.397742, 8.545594, 488.0)
    origins = [swarm] + [Geodetic(round(g.lat, 7), round(g.lon, 7), round(g.alt, 3)) for g in (
        WGS84.to_geodetic(p, swarm) for p in ([300.0, -200.0, 2.0], [-150.0, 400.0, -1.0], [250.0, 250.0, 0.0]))]
    want = [(0, 0, 0), (-2, 1, 0), (-2, -1, 0), (1, 3, 0)]
    from quadswarm.gcs.frame_map import FrameMap
    starts = [FrameMap.between(o, swarm, WGS84).to_local(np.array(w, float)) for o, w in zip(origins, want)]
    cfg = Config(links=LinkConfig(count=4, base_port=base, speedup_hint=10),
                 plan=PlanConfig(waypoints=np.array([[0, 0, -2]], float), dwell=[12.0]), run=RunConfig(quiet=True))
    svc, res, fleet = _run_fake(cfg, dict(count=4, base_port=base, speedup=10, starts=starts, origins=origins,
                                          autopilot=12))
    assert all(svc.links[k].geodesy is WGS84 for k in (1, 2, 3, 4)), res.events
    assert res.rows and np.allclose(res.rows[-1]["R"], 1.5, atol=3e-3), res.events
    # where the vehicles are, from their own lat/lon (what a map shows)
    g = [WGS84.to_ned(WGS84.to_geodetic(fleet.pos[k], origins[k]), swarm) for k in range(4)]
    R = [np.linalg.norm(np.subtract(g[k], g[0])) for k in (1, 2, 3)]
    assert np.allclose(R, 1.5, atol=3e-3), R
    assert_separated(res)
    # the choice matters: on ArduPilot's sphere the followers' frames would sit about a metre off
    assert min(np.linalg.norm(FrameMap.between(o, swarm, ARDUPILOT).offset - svc.links[k].frame.offset)
               for k, o in zip((2, 3, 4), origins[1:])) > 0.5


def test_tlog_holds_every_packet_seen_and_sent(tmp_path):
    """--tlog: the MAVProxy/QGroundControl telemetry log, read back with pymavlink as MAVExplorer reads it."""
    from pymavlink import mavutil
    base = _free_base(3)
    tlog = tmp_path / "run.tlog"
    wall0 = time.time()
    cfg = flags.config_from_argv(["--count", "3", "--base-port", str(base), "--speedup-hint", "10", "--shape", "line",
                                  "--size", "2", "--path", "0,0,-2", "--dwell", "4", "--quiet", "--tlog", str(tlog)])
    svc, res, _ = _run_fake(cfg, dict(count=3, base_port=base, speedup=10, starts=[(0, 0, 0), (-2, 1, 0), (-2, -1, 0)]))
    wall1 = time.time()
    assert res.rows and svc.hub.tlog.packets > 500
    log = mavutil.mavlink_connection(str(tlog))
    seen, stamps, masks, targets, n = {}, [], set(), set(), 0
    while (m := log.recv_match()) is not None:
        n += 1
        seen.setdefault(m.get_srcSystem(), set()).add(m.get_type())
        stamps.append(m._timestamp)
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            masks.add(m.type_mask)
            targets.add(m.target_system)
    assert n == svc.hub.tlog.packets                         # every packet written is read back, none torn
    assert sorted(seen) == [1, 2, 3, 255], seen
    for k in (1, 2, 3):
        assert {"HEARTBEAT", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "COMMAND_ACK"} <= seen[k], seen[k]
    assert {"HEARTBEAT", "COMMAND_LONG", "SET_POSITION_TARGET_LOCAL_NED"} <= seen[255], seen[255]
    assert targets == {1, 2, 3} and masks == {2048}             # position, velocity, acceleration and yaw
    assert wall0 - 1 <= stamps[0] and stamps[-1] <= wall1 + 1 and np.all(np.diff(stamps) >= 0)


def test_a_large_swarm_reports_a_summary():
    """More than 8 followers: worst / median / best R_i and slot errors, the closest pair of the run
    (recorded every tick, leader included) and the slowest settle, instead of a column per follower."""
    import io
    n = 21
    base = _free_base(n)
    side = 5
    starts = [(2.5 * (k // side), 2.5 * (k % side), 0.0) for k in range(n)]
    cfg = Config(links=LinkConfig(count=n, base_port=base, speedup_hint=5),
                 bringup=BringupConfig(start_timeout=30), shape=ShapeConfig("grid", size=2.0),
                 plan=PlanConfig(waypoints=np.array([[4, 4, -3], [6, 4, -3]], float), dwell=[10.0]),
                 run=RunConfig(quiet=False))
    buf = io.StringIO()
    # speedup 5: one process hosts all 21 stand-ins, and must keep up on a shared machine
    svc, res, _ = _run_fake(cfg, dict(count=n, base_port=base, speedup=5, starts=starts), out=buf)
    text = buf.getvalue()
    assert len(res.followers) == 20 and len(res.rows) == 2, res.events
    assert "Summary (geometric): 20 followers" in text and "Table 6.1" not in text
    assert "settle time to the slot within 5 cm: 20 of 20 followers, slowest" in text, text
    # the closest pair: every tick, every vehicle (the leader too), equal to a brute-force search
    dmin, pair, t_min = res.record.closest_pair()
    brute = min((np.linalg.norm(k.pos[i] - k.pos[j]), k.t) for k in res.record.ticks
                for i in range(len(k.pos)) for j in range(i + 1, len(k.pos)))
    assert dmin == pytest.approx(brute[0]) and t_min == pytest.approx(brute[1])
    assert 0.2 < dmin < 2.0          # the closest approach of the glides from the start grid onto the slots
    assert f"closest pair of vehicles over the run: {dmin:.3f} m (sysids {pair[0]} and {pair[1]}" in text
    # each waypoint's line: worst, median and best of |R_i - R_slot| and of the slot error, as the rows hold them
    for row in res.rows:
        e = np.abs(row["R_err"])
        line = next(ln for ln in text.splitlines() if ln.startswith(tables.fmt_pos_alt(row["leader_plan"])))
        nums = [float(x) for x in re.findall(r"\d+\.\d{4}", line)]
        who = [int(x) for x in re.findall(r"sysid (\d+)", line)]
        assert len(nums) == 6 and who[0] == row["followers"][int(np.argmax(e))], line
        assert nums[:3] == pytest.approx([e.max(), np.median(e), e.min()], abs=1e-4), line
        assert nums[3:] == pytest.approx([max(row["err"]), np.median(row["err"]), min(row["err"])], abs=1e-4)
        assert e.max() < 0.01
    # twenty glides from the 2.5 m start grid onto 2 m slots: assigned by the sum of distances and each at its
    # own pace they crossed, and the repulsion let two within 0.32-0.47 m; by squared distances, all on one
    # profile (CAPT), 0.69-0.70 m, the closest pair a follower and the leader
    assert dmin >= MIN_SEPARATION_M, (dmin, pair)


@pytest.mark.fast
def test_closest_pair_matches_brute_force():
    from quadswarm.gcs.record import closest_pair
    rng = np.random.default_rng(3)
    for n in (2, 10, 65, 200):          # the numpy path and the k-d tree path
        pos = rng.uniform(-20, 20, (n, 3))
        sysids = tuple(range(7, 7 + n))
        d, pair = closest_pair(pos, sysids)
        dd = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(n) * 1e9
        i, j = np.unravel_index(np.argmin(dd), dd.shape)
        assert d == pytest.approx(dd[i, j]) and pair == tuple(sorted((sysids[i], sysids[j])))
    assert closest_pair(np.zeros((1, 3)), (1,))[1] == ()


@pytest.mark.fast
def test_tables_text_and_settle():
    rows = [{"wp": 0, "leader_plan": np.array([1, 0, -2.0]), "leader_pos": np.zeros(3), "followers": (2, 3, 4),
             "R": [1.5, 1.5, 1.5], "d": {(0, 1): 2.5981, (0, 2): 2.5981, (1, 2): 2.5981}, "t": 5.0}]
    text = tables.format_tables(rows)
    assert "Table 6.1" in text and "(1,0,2)" in text and "2.5981" in text
    cmp = tables.format_comparison({"geometric": rows, "potential": rows}, {"geometric": 1.0, "potential": 2.0}, "x")
    assert "1.5005" in cmp and "2.5984" in cmp and "geometric" in cmp


FIVE_STARTS = [(0, 0, 0), (-2, 2, 0), (-2, -2, 0), (2, 2, 0), (2, -2, 0)]


@contextlib.contextmanager
def _five_in_formation():
    """The stand-in fleet's five vehicles (FIVE_STARTS) under a service holding a 2 m circle at one waypoint for
    60 s: yields (fleet, svc, out, deadline) once four follow and 5 s of sim time have passed; `out["res"]` is
    the run's Result after the run ends (the test waits for it), and everything is stopped on the way out."""
    base = _free_base(5)
    cfg = Config(links=LinkConfig(count=5, base_port=base, speedup_hint=10), shape=ShapeConfig(size=2.0),
                 plan=PlanConfig(waypoints=np.array([[0, 0, -2]], float), dwell=[60.0]), run=RunConfig(quiet=True))
    with _fake_fleet(count=5, base_port=base, speedup=10, starts=FIVE_STARTS) as fleet:
        svc = FormationService(cfg)
        out = {}
        run = threading.Thread(target=lambda: out.setdefault("res", svc.run()), daemon=True)
        try:
            run.start()
            deadline = time.monotonic() + 40
            wait_until(lambda: svc.started and len(svc.followers) == 4, deadline, "four followers")
            wait_sim(svc, 5.0, deadline)
            yield fleet, svc, out, deadline
            run.join(30)
            assert not run.is_alive()
        finally:
            svc.stop()


def test_fake_fleet_lost_follower_reshapes_and_returns():
    """A follower whose link goes silent leaves the shape (reassigned), and rejoins when it is back."""
    with _five_in_formation() as (fleet, svc, out, deadline):
        fleet.silent.add(4)                      # sysid 5
        wait_until(lambda: len(svc.followers) == 3, deadline, "sysid 5 to leave")
        assert svc.followers == (2, 3, 4)
        wait_sim(svc, 15.0, deadline)            # the three re-form
        R = [np.linalg.norm(svc.fleet.pos_of(s) - svc.fleet.pos_of(1)) for s in (2, 3, 4)]
        assert np.allclose(R, 2.0, atol=0.01)
        fleet.silent.clear()
        wait_until(lambda: len(svc.followers) == 4, deadline + 10, "sysid 5 to rejoin")
        assert svc.followers == (2, 3, 4, 5)
    ev = out["res"].events
    assert any("left [5]" in e for e in ev) and any("joined [5]" in e for e in ev)
    assert any("vehicle 5: already flying" in e for e in ev), ev


def _reboot(fleet, k, mode):
    """Stand-in vehicle k (index) back on its start point, disarmed, in `mode`, heard all along."""
    fleet.mode[k] = mode
    fleet.armed[k], fleet.flying[k] = False, False
    fleet.pos[k] = fleet.sp_pos[k] = FIVE_STARTS[k]
    fleet.vel[k] = 0.0


def test_fake_fleet_follower_restarted_within_the_link_timeout_is_brought_up_again():
    """A follower that reboots faster than --link-timeout (heard all along, now disarmed on its ground) leaves its
    slot, takes off again and rejoins, instead of holding a slot it cannot fly to; one an operator lands (LAND)
    leaves and stays down."""
    with _five_in_formation() as (fleet, svc, out, deadline):
        _reboot(fleet, 4, 0)                     # sysid 5 restarts: in STABILIZE
        wait_until(lambda: svc.followers == (2, 3, 4), deadline, "sysid 5 to leave")
        wait_until(lambda: len(svc.followers) == 4, deadline + 10, "sysid 5 to rejoin")
        assert fleet.armed[4] and -fleet.pos[4, 2] > 1.5
        _reboot(fleet, 3, 9)                     # sysid 4 landed by an operator (LAND, then disarmed)
        wait_until(lambda: svc.followers == (2, 3, 5), deadline + 20, "sysid 4 to leave")
        wait_sim(svc, 10.0, deadline + 30)
        assert svc.followers == (2, 3, 5) and not fleet.armed[3]
    ev = out["res"].events
    assert any(e.startswith("vehicle 5: disarmed in flight") for e in ev), ev
    assert any("left [5]" in e for e in ev) and any("joined [5]" in e for e in ev)
    assert sum(e.startswith("vehicle 5: GUIDED, armed, takeoff") for e in ev) == 2
    assert not any(e.startswith("vehicle 5: lost") for e in ev)
    assert any(e.startswith("vehicle 4: landed in LAND") for e in ev), ev
