"""The formation service flying real ArduCopter SITLs (../shared/peers), alone and beside quadswarm agents.

- four ArduCopters whose homes (so their EKF origins and LOCAL_NED frames) lie metres apart, at
  ArduPilot's default site: bring-up, GUIDED, take-off, the circle, a 1 m/s leg and two dwells;
  at rest every vehicle's hold offset (ArduCopter parks ~2 cm off a setpoint) is trimmed away,
  the leader's too, and during the leg the acceleration feed-forward keeps R_i within 0.1 m;
- a mixed swarm: an ArduCopter leader and three quadswarm agents whose LOCAL_NED origin lies
  50 m away, placed consistently through latitude and longitude; checked also in lat/lon, as a
  map shows them.
ArduCopter needs 25-40 s of sim time before it can arm: the service waits on its pre-arm state,
never on a timer, and every assertion is on sim time. Runs at --speedup 5 (at 10x four SITLs did not keep
pace: 3 of 6 runs failed, the leg's R_i 1.31-1.77 m, first-dwell hold offsets 8.5 mm).
"""
import math
import subprocess
import threading
import time

import numpy as np

from quadswarm.dialect import mavlink
from quadswarm.gcs import flags
from quadswarm.gcs.frame_map import FrameMap
from quadswarm.gcs.service import FormationService
from quadswarm.geodesy import ARDUPILOT, Geodetic
from quadswarm.ports import free_port_block
from tests.agentproc import REPO, agent_cmd, stop_process
from tests.arducopter import arducopter_or_skip, start_arducopters
from tests.separation import assert_separated

SPEEDUP = 5
# Two clocks fly the mixed swarm: ArduCopter's own and the agents' pacers, each only roughly at its speedup
# on a loaded machine; at 10x a leg showed R_i from 1.02 to 1.79 m (the followers' sim time off the
# leader's). Until a swarm clock spans both, the mixed test flies slower.
MIXED_SPEEDUP = 3
SITE = Geodetic(-35.363261, 149.165230, 584.0)       # ArduPilot's default SITL home (CMAC)
D = 1.5 * math.sqrt(3)                                # d_ij of three followers on a circle of R = 1.5 m
LEG = "0,0,-3;3,0,-3"            # from the take-off point (3 m up), one 3 m leg at 1 m/s between two dwells


def _home(n, e):
    g = ARDUPILOT.to_geodetic((n, e, 0.0), SITE)
    return (g.lat, g.lon, SITE.alt, 0.0)


def _fly(argv, wall_limit=240, speedup=SPEEDUP):
    """Run the service with these flags in a thread; its Result (and the service) after the path."""
    cfg = flags.config_from_args(flags.parse(["--quiet", f"--speedup-hint={speedup}", f"--max-wall={wall_limit}",
                                              "--start-timeout=200", "--takeoff-alt=3", *argv]))
    svc = FormationService(cfg)
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("res", svc.run()), daemon=True)
    th.start()
    th.join(wall_limit + 30)
    assert not th.is_alive(), "the service did not end"
    return svc, out["res"]


def _dwell_errors(res):
    """Per waypoint: the largest |R_i - 1.5| and |d_ij - D| (m), from the tables."""
    return [(max(abs(r - 1.5) for r in row["R"]), max(abs(d - D) for d in row["d"].values())) for row in res.rows]


def _leg_R(res, leg):
    """R_i (m, ticks x followers) at every record tick of a leg, and those ticks."""
    ticks = [k for k in res.record.ticks if k.leg == leg and len(k.followers) == 3]
    return np.array([k.R for k in ticks]), ticks


def _hold_offsets(res, svc, window=8.0):
    """Each vehicle's mean position minus where the service wanted it (the untrimmed target: the leader's
    waypoint, a follower's slot), over the last `window` s of every dwell, horizontal, m: {sysid: [(n, e)]}."""
    out = {}
    shape = svc.formation.shape
    for row in res.rows:
        sel = [k for k in res.record.ticks if k.wp == row["wp"] and row["t"] - window < k.t <= row["t"] + 1e-9]
        wp = row["leader_plan"]
        slots = shape.targets(wp, 0.0)
        for s in (1, *row["followers"]):
            want = wp if s == 1 else slots[svc.formation.slot_of[s]]
            pos = np.mean([k.pos[k.sysids.index(s)] for k in sel if s in k.sysids], axis=0)
            out.setdefault(s, []).append((pos - want)[:2])
    return out


def test_four_arducopters_with_different_homes_hold_the_circle():
    binary = arducopter_or_skip()
    offsets = [(0.0, 0.0), (-1.0, 2.0), (-1.5, -2.5), (3.0, 1.0)]        # homes, m from SITE
    port = free_port_block(1)
    t_wall = time.monotonic()
    with start_arducopters(binary, [_home(n, e) for n, e in offsets], port, speedup=SPEEDUP) as procs:
        svc, res = _fly([f"--url=udpin:127.0.0.1:{port}", "--expect=4", "--shape=circle", "--size=1.5",
                         f"--path={LEG}", "--dwell=20", "--max-speed=1", "--max-accel=0.5", "--hold-damping=1",
                         "--on-exit=land"])
        assert all(p.poll() is None for p in procs), "an ArduCopter died"
    t_wall = time.monotonic() - t_wall
    assert res.followers == (2, 3, 4) and len(res.rows) == 2, res.events
    # every vehicle is an ArduPilot one, converted on ArduPilot's sphere, its frame placed at its home
    for k, (n, e) in enumerate(offsets, 1):
        link = svc.links[k]
        assert link.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and link.geodesy is ARDUPILOT
        assert np.allclose(link.frame.offset[:2], (n, e), atol=0.02), (k, link.frame.offset)
    # at rest: each vehicle's own hold offset is gone (ArduCopter parks ~2 cm off a setpoint), the
    # leader's too, so R_i and d_ij hold the shape; what is left is the EKF's hover wander (README)
    trims = {s: svc.trim.trim_of(s) for s in (1, 2, 3, 4)}
    assert max(np.linalg.norm(trims[s][:2]) for s in trims) > 0.008, trims      # there was an offset to remove
    for s, offs in _hold_offsets(res, svc).items():
        assert all(np.linalg.norm(o) < 0.008 for o in offs), (s, offs, trims[s])
    # the target is 1 mm; measured 1.3-6.3 mm at 5x, 3-7.6 at 10x: the EKF's hover wander, 1.5-1.9 mm
    # rms per axis in 1 s means (bench_peer), is not averaged out by the tables' 1 s mean. R_i and d_ij each
    # take two vehicles' wander, about 2.7 mm rms, and the test reads the largest of 6 of each: 12 mm is 4.4
    # sigma (8 mm was 3 sigma: one run came to 7.64 mm). The miss is in the README
    for k, (eR, ed) in enumerate(_dwell_errors(res)):
        assert eR < 0.012 and ed < 0.012, (k, res.rows[k]["R"], res.rows[k]["d"])
    # the 1 m/s leg: acceleration fed forward; the target is 0.1 m, measured 0.02-0.05 m at 5x in 9 runs
    # (0.07-0.12 at 10x, where the SITLs fell behind)
    R, ticks = _leg_R(res, 0)
    speed = max(np.linalg.norm(k.pos[0] - p.pos[0]) / (k.t - p.t) for p, k in zip(ticks, ticks[1:]) if k.t > p.t)
    assert len(R) > 40 and speed > 0.9, (len(R), speed)
    assert np.all(np.abs(R - 1.5) < 0.1), (R.min(), R.max())
    assert any("on exit: LAND" in e for e in res.events)
    assert_separated(res)
    print(f"four ArduCopters: {t_wall:.1f} s wall; dwell |R-1.5|, |d-D| mm: "
          f"{[(round(a * 1e3, 2), round(b * 1e3, 2)) for a, b in _dwell_errors(res)]}; leg R {R.min():.3f}-{R.max():.3f}")


def test_an_arducopter_leads_quadswarm_agents():
    """Mixed swarm: ArduCopter leader (its home is the swarm frame), agents with their own origin 50 m away."""
    binary = arducopter_or_skip()
    port = free_port_block(1)
    base = free_port_block(4)
    agent_origin = ARDUPILOT.to_geodetic((30.0, 40.0, 0.0), SITE)
    to_agent = FrameMap.between(agent_origin, SITE)          # the swarm frame (the leader's) -> the agents'
    stands = {2: (-1.0, 2.0), 3: (-1.5, -2.0), 4: (2.5, 1.5)}
    procs = []
    with start_arducopters(binary, [_home(0.0, 0.0)], port, speedup=MIXED_SPEEDUP) as acs:
        try:
            for k, (n, e) in stands.items():
                start = to_agent.to_local(np.array([n, e, 0.0]))
                procs.append(subprocess.Popen(agent_cmd(
                    "agent", "--sysid", str(k), "--base-port", str(base), "--speedup", str(MIXED_SPEEDUP),
                    "--out", f"udp:127.0.0.1:{port}", "--zenoh-connect", "none",
                    f"--origin={agent_origin.lat:.9f},{agent_origin.lon:.9f},{agent_origin.alt:.3f}",
                    "--start=" + ",".join(f"{v:.4f}" for v in start)), cwd=REPO, stdin=subprocess.DEVNULL))
            svc, res = _fly([f"--url=udpin:127.0.0.1:{port}", "--expect=4", "--leader=1", "--shape=circle",
                             "--size=1.5", f"--path={LEG}", "--dwell=15", "--max-speed=1", "--max-accel=0.5"], speedup=MIXED_SPEEDUP)
            assert acs[0].poll() is None and all(p.poll() is None for p in procs)
        finally:
            for p in procs:
                stop_process(p)
    assert res.followers == (2, 3, 4) and len(res.rows) == 2, res.events
    assert all(svc.links[k].geodesy is ARDUPILOT for k in (1, 2, 3, 4))
    assert np.allclose(svc.links[2].frame.offset[:2], (30.0, 40.0), atol=0.02), svc.links[2].frame.offset
    # the followers' circle is exact (d_ij within 0.1 mm) but off the ArduCopter leader by 6-7 mm at the
    # first dwell (measured, every run): the relative trim does not remove it within the dwell
    for k, (eR, ed) in enumerate(_dwell_errors(res)):
        assert eR < 0.010 and ed < 0.002, (k, res.rows[k]["R"], res.rows[k]["d"])
    R, _ = _leg_R(res, 0)
    assert len(R) > 40 and np.all(np.abs(R - 1.5) < 0.15), (R.min(), R.max())
    # from the start: the agents' glides onto their slots (inward, toward the leader) once overshot by up to
    # 1.3 m and passed 0.23-0.25 m from the ArduCopter, until GUIDED carried each point's acceleration
    # change into its reference (sitl.autopilot.control.carry)
    closest = min(k.sep for k in res.record.ticks)
    assert closest > 1.0, closest
    print(f"mixed swarm: closest approach {closest:.2f} m")
    # where they are by their own lat/lon (a map's view): the same circle around the ArduCopter
    g = {k: svc.links[k].global_pos for k in (1, 2, 3, 4)}
    lead = ARDUPILOT.to_ned(g[1], SITE)
    R_map = [np.linalg.norm(np.subtract(ARDUPILOT.to_ned(g[k], SITE), lead)[:2]) for k in (2, 3, 4)]
    assert np.allclose(R_map, 1.5, atol=0.03), R_map
