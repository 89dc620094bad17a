"""The thesis's section 6.4 scenario flown by real agent processes over loopback (issue 4).

One flight per method (module fixture), faster than real time; every assertion is on sim time. The
fixture flies in lockstep (`demo --lockstep`, gcs.lockstep): paced, a stall of the loaded machine during a
leg once knocked a follower 0.28 m off and the potential field's slow mode (tau ~ 3 s) still showed 1.7 mm of
it at the next dwell; in lockstep the run is the same whatever else runs. The command-line test flies paced.
"""
import math
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from quadswarm.dialect import mavlink
from quadswarm.gcs import demo
from tests.agentproc import udp_listener
from tests.separation import assert_separated

SPEEDUP = 10            # the demo's own: lockstep follows it (agents paced, the service in the barrier)
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
D = 1.5 * math.sqrt(3)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("demo"))
    scenario = demo.Scenario.load()
    # The first dwell is longer than the demo's 15 s: the potential field's inter-follower mode decays with a time
    # constant of about 2.5 s (measured on run_potential.csv), so at 15 s d_ij is still 0.2-0.35 mm from the shape
    # (at the thesis band's edge); at 20 s it is below 0.05 mm.
    res = {m: demo.fly(scenario, m, out, log=lambda *_: None, speedup=SPEEDUP, dwell_first=20.0, dwell=12.0,
                       gcs_out="none", lockstep=True) for m in ("geometric", "potential")}
    return res, out


def test_geometric_tables_exact(runs):
    r = runs[0]["geometric"]
    assert len(r.rows) == 5
    for k, row in enumerate(r.rows):
        assert np.allclose(row["leader_plan"], [k + 1, 0, -2])
        assert np.all(np.abs(np.array(row["R"]) - 1.5) <= 0.001), row["R"]
        assert np.all(np.abs(np.array(list(row["d"].values())) - D) <= 0.002), row["d"]


def test_potential_within_thesis_band(runs):
    r = runs[0]["potential"]
    assert len(r.rows) == 5
    for row in r.rows:
        R = np.array(row["R"])
        d = np.array(list(row["d"].values()))
        # the thesis's band, or closer to the nominal value
        assert np.all((np.abs(R - 1.5) <= 0.0008) | ((R >= 1.4992) & (R <= 1.5024))), R
        assert np.all((np.abs(d - D) <= 0.0003) | ((d >= 2.5957) & (d <= 2.5984))), d


def test_both_methods_converge_within_their_bounds(runs):
    # The thesis (by figure) has the geometric method converging faster. With the S-curve shaping and full
    # feed-forward (issue 10) the two are close and their order varies from run to run (measured: geometric
    # 1.2-2.0 s, potential 1.05-3.9 s on a quiet machine; before the shaping 1.15-1.35 s and 1.9-2.05 s), so the
    # order is not asserted. Bounds: the GUIDED step's settling target (3.0 s) plus a wake-up's jitter for the
    # geometric method, which sends the slots themselves; 5 s for the potential field, whose reference is integrated.
    g, p = runs[0]["geometric"].convergence, runs[0]["potential"].convergence
    assert g <= 3.5 and p <= 5.0, (g, p)
    # and every follower settles within 5 cm of its slot during the first dwell
    assert all(math.isfinite(v) and v < 10 for v in runs[0]["geometric"].settle.values())


@pytest.mark.parametrize("method", ["geometric", "potential"])
def test_no_two_vehicles_come_closer_than_half_a_metre(runs, method):
    assert_separated(runs[0][method])


@pytest.mark.parametrize("method", ["geometric", "potential"])
def test_formation_holds_while_leader_moves(runs, method):
    rec = runs[0][method].record
    legs = np.array([k.leg for k in rec.ticks])
    assert set(legs[legs >= 0]) == {0, 1, 2, 3}
    for leg in range(4):
        R = np.array([rec.ticks[n].R for n in np.flatnonzero(legs == leg)])
        assert np.all(np.abs(R - 1.5) <= 0.1), (leg, R.min(), R.max())


def test_plots_from_the_demo_csv(runs):
    from quadswarm.gcs.plot import plot_run
    files = plot_run(os.path.join(runs[1], "run_geometric.csv"), runs[1], "geometric")
    assert len(files) == 4 and all(os.path.getsize(f) > 5000 for f in files)


def test_demo_command_line(tmp_path):
    """`quadswarm demo` end to end (short dwells to keep the suite quick): tables, plots, exit 0; every vehicle
    streams to --gcs-out as to QGroundControl (here a port of the test's own, not 14550), signed with the
    --signing-passphrase key, which the stand-in ground station, keyless, can still read."""
    sock, port = udp_listener()
    seen = {}                      # sysid -> message types heard by the stand-in ground station
    unsigned = []
    stop = threading.Event()

    def listen():
        mav = mavlink.MAVLink(None)
        mav.robust_parsing = True
        sock.settimeout(0.2)
        while not stop.is_set():
            try:
                data = sock.recv(65536)
            except OSError:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    seen.setdefault(m.get_srcSystem(), set()).add(m.get_type())
                    unsigned.append(not m.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED)  # no key: flag only

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    try:
        p = subprocess.run([sys.executable, "-m", "quadswarm", "demo", "--out-dir", str(tmp_path), "--dwell-first",
                            "6", "--dwell", "4", "--speedup", "15", "--method", "geometric",
                            "--gcs-out", f"udp:127.0.0.1:{port}", "--signing-passphrase", "demo"], cwd=REPO, capture_output=True, text=True,
                           timeout=240)
    finally:
        stop.set()
        th.join(2)
        sock.close()
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Table 6.1" in p.stdout and "Table 6.2" in p.stdout and "convergence time" in p.stdout
    assert f"streams to udp:127.0.0.1:{port}" in p.stdout
    names = set(os.listdir(tmp_path))
    assert {"run_geometric.csv", "tables.txt", "run_geometric_R.png", "run_geometric_d.png"} <= names
    assert sorted(seen) == [1, 2, 3, 4], seen
    assert len(unsigned) > 100 and not any(unsigned)
    from quadswarm.gcs.record import read_csv
    assert_separated(read_csv(str(tmp_path / "run_geometric.csv")))
    assert all({"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"} <= types for types in seen.values()), seen
    for argv in (["--speedup", "0"], ["--gcs-out", "tcp:1.2.3.4:5"], ["--gcs-out", "udp:127.0.0.1:0"]):
        p = subprocess.run([sys.executable, "-m", "quadswarm", "demo", *argv], cwd=REPO,
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and p.stderr.count("\n") == 1, (argv, p.stderr)


@pytest.mark.fast
def test_the_scenario_file_holds_the_thesis_setup():
    scn = demo.Scenario.load()
    assert scn.path.endswith("gcs/scenarios/thesis-6.4.toml") and os.path.exists(scn.path)
    assert (scn.speedup, scn.dwell_first, scn.leader_start) == (10.0, 15.0, (1.0, 0.0, 2.0))
    assert scn.starts(scn.run_for("geometric"))[1:] == [(0.4, 1.3, 2.4), (0.4, -1.3, 2.4), (2.3, 0.0, 1.3)]
    assert scn.starts(scn.run_for("potential", "3d"))[1] == (2.2, 0.8, 1.8)
    cfg = scn.gcs_config(scn.run_for("geometric"), 15000, None)
    assert cfg.law.method == "geometric" and cfg.shape.pitch == pytest.approx(math.radians(-30))
    assert cfg.plan.dwell == (15.0, 12.0, 12.0, 12.0, 12.0) and cfg.bringup.takeoff_alt == {1: 2, 2: 2.4, 3: 2.4, 4: 1.3}
    cfg = scn.gcs_config(scn.run_for("potential", "3d"), 15000, None)
    assert (cfg.law.method, cfg.law.potential.mode, cfg.shape.pitch) == ("potential", "3d", 0.0)


@pytest.mark.fast
@pytest.mark.parametrize("edit, why", [
    (("dwell-first = 15.0", "dwell-first = 15.0\nsped = 3"), "unknown [demo] setting 'sped'"),
    (("[0.4, 1.3, 2.4], ", "[0.4, 1.3], "), "[x, y, altitude]"),
    (("pitch = -30.0", "pitch = \"steep\""), "--pitch"),
    (("size = 1.5", "size = -1.5"), "--size must be > 0"),
])
def test_a_bad_scenario_is_one_line_and_exit_2(tmp_path, capsys, edit, why):
    f = tmp_path / "mine.toml"
    f.write_text(open(demo.SCENARIO, encoding="utf-8").read().replace(*edit))
    assert demo.main(["--scenario", str(f), "--out-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and why in err, err
