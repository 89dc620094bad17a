"""Three hosts as network namespaces: one Zenoh router and one spawn per host, routers linked, the
formation service in a third host flying all six agents across them (design.md: "Hosts are tested
as Linux network namespaces").

    root namespace (host 3): the formation service (quadswarm gcs), a Zenoh observer, pymavlink
       |  veth 10.77.a.0/24                |  veth 10.77.b.0/24
    H1: router, spawn (sysids 1-3)         H2: router --connect H1, spawn --first-sysid 4 (sysids 4-6)
       \\___________ veth 10.77.c.0/24 (the routers' link) ___________/

Agents listen for MAVLink on their host's address facing the root namespace; each spawn's host
session joins its own host's router; H2's states reach the observer (on H1's router), and each
host's vehicles the other's board, only through the routers' link. Needs root and iproute2 (skipped
otherwise; CI runs as root).
"""
from __future__ import annotations

import csv
import math
import subprocess
import sys
import time
import uuid

import pytest
import zenoh

from tests import netns
from tests.agentproc import REPO, Gcs
from tests.zobserver import StateObserver, client_config

# 5x, not 10x: inside the whole suite the closest pair (leader and a follower during assembly) once came to
# 0.84 m against the 0.9 m bound at 10x, while alone it held in every run (agents a wake or two apart in sim time).
# At 5x it once read 0.87 m: the observer then compared samples by their arrival (wall) time; now the six agents
# share the spawn's swarm clock (--clock zenoh) and it compares them at their own sim time
SPEED = 5
PORT = 7447
BASE = 14560
AVD_DIST = 1.0
# swarm-frame starts (N, E): hosts interleaved, so cross-host neighbours are 2-3 m apart
STARTS = {1: (0.0, 0.0), 2: (-2.0, -1.5), 3: (2.0, 1.5), 4: (-2.0, 1.5), 5: (2.0, -1.5), 6: (0.0, -3.0)}
H1_SYSIDS, H2_SYSIDS = (1, 2, 3), (4, 5, 6)

pytestmark = pytest.mark.skipif(netns.skip_reason() is not None, reason=str(netns.skip_reason()))


def qs(*args: str) -> list[str]:
    return [sys.executable, "-m", "quadswarm", *args]


@pytest.fixture
def hosts():
    with netns.Hosts(["h1", "h2"], links=[("root", "h1"), ("root", "h2"), ("h1", "h2")]) as net:
        yield net
    assert net.leftovers() == [], net.leftovers()


def _router(net, host, listen, connect=()):
    args = [a for e in listen for a in ("--listen", e)] + [a for e in connect for a in ("--connect", e)]
    p = net.popen(host, qs("router", *args), cwd=REPO, stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert "listening on" in line, (host, line)
    return p


def _routers(net):
    """H1's router on its two veth addresses, H2's linked to it; [(host address, router endpoint)] for H1, H2."""
    h1, h2, link = net.addr("h1", "root"), net.addr("h2", "root"), f"tcp/{net.addr('h1', 'h2')}:{PORT}"
    z1, z2 = f"tcp/{h1}:{PORT}", f"tcp/{h2}:{PORT}"
    _router(net, "h1", [z1, link])
    _router(net, "h2", [z2], connect=[link])
    return (h1, z1), (h2, z2)


def _read_record(path):
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert rows, "empty record"
    return rows


def _wait_clock(endpoint, swarm, timeout=30.0):
    """Until the swarm clock H1's spawn serves answers (H2's spawn asks it once, for 3 s)."""
    session = zenoh.open(client_config(endpoint))
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(r.ok is not None for r in session.get(f"quadswarm/{swarm}/clock", timeout=1.0)):
                return
            time.sleep(0.1)
    finally:
        session.close()
    raise AssertionError("H1's swarm clock never answered")


def test_six_agents_on_two_hosts_see_each_other_keep_apart_and_fly_in_formation(hosts, tmp_path):
    net = hosts
    swarm = f"t{uuid.uuid4().hex[:8]}"
    (h1, z1), (h2, z2) = _routers(net)

    common = ["--speedup", str(SPEED), "--out", "none", "--swarm", swarm, "--base-port", str(BASE), "--clock", "zenoh",
              "--quiet"]
    for host, sysids, bind, zenoh_at in (("h1", H1_SYSIDS, h1, z1), ("h2", H2_SYSIDS, h2, z2)):
        layout = tmp_path / f"{host}.layout"
        layout.write_text("".join(f"{STARTS[k][0]},{STARTS[k][1]}\n" for k in sysids))
        # H2's spawn joins H1's swarm clock over the routers' link (H1's serves it): one epoch for all six
        net.popen(host, qs("spawn", "--count", "3", "--first-sysid", str(sysids[0]), "--layout", str(layout),
                           "--bind", bind, "--zenoh-connect", zenoh_at, *common), cwd=REPO)
        if host == "h1":
            _wait_clock(z1, swarm)
    where = {k: (h1 if k in H1_SYSIDS else h2) for k in STARTS}

    # on H1's router: H2 comes over the link
    obs = StateObserver(client_config(z1), swarm, SPEED, shared_clock=True)
    try:
        obs.wait(lambda o: len(o.counts) == 6 and min(o.counts.values()) > 20, 60, "all six states on H1's router")
        for k in STARTS:
            assert obs.latest[k][1]["pos_ned"][:2] == pytest.approx(STARTS[k], abs=1e-3)

        # (a) every agent's neighbour table holds the other five, three of them on the other host
        for k in (3, 4):
            g = Gcs(BASE + k - 1, k, host=where[k])
            try:
                g.wait_heartbeat()
                g.wait_until(lambda g: g.param_get("STAT_ZN_NBRS").param_value == 5, 30, f"sysid {k}: 5 neighbours")
            finally:
                g.close()

        # (b) the formation service in the root namespace flies all six across the namespaces
        record = tmp_path / "run.csv"
        urls = [a for k in STARTS for a in ("--url", f"udpout:{where[k]}:{BASE + k - 1}")]
        obs.reset_closest()
        gcs = subprocess.run(qs("gcs", *urls, "--method", "geometric", "--shape", "circle", "--size", "1.5",
                                "--path", "0,0,-2;3,0,-2", "--dwell", "6", "--takeoff-alt", "2",
                                "--speedup-hint", str(SPEED), "--start-timeout", "30", "--max-wall", "120",
                                "--quiet", "--record", str(record)),
                             cwd=REPO, capture_output=True, text=True, timeout=150)
        assert gcs.returncode == 0, gcs.stdout[-2000:] + gcs.stderr[-2000:]
        closest, pair = obs.closest, obs.closest_pair
    finally:
        obs.close()

    rows = _read_record(record)
    last = rows[-1]
    assert int(last["leader"]) == 1
    for k in STARTS:
        assert last[f"v{k}_n"] != "", f"sysid {k} missing from the record"
    errs = {k: float(last[f"v{k}_err"]) for k in (2, 3, 4, 5, 6)}
    assert all(e <= 0.05 for e in errs.values()), errs
    assert float(last["v1_n"]) == pytest.approx(3.0, abs=0.05)           # the leader at the path's end
    # the record's own closest follower pair, and the observer's closest pair of any two (leader included,
    # samples compared at their own sim time), against AVD_DIST - 10 % (AVD_DIST 1.0 m). Measured 1.44-1.47 m
    # over four runs; 0.77-1.27 m before GUIDED carried each setpoint's acceleration change into its
    # reference (the followers' glides past the hovering leader overshot)
    d_min = min(float(r["d_min"]) for r in rows if r["d_min"])
    print(f"closest follower pair {d_min:.3f} m; closest of any two {closest:.3f} m {pair}")
    assert d_min >= 0.9 * AVD_DIST
    assert math.isfinite(closest) and closest >= 0.9 * AVD_DIST, (closest, pair)


def test_two_agents_on_different_hosts_told_to_swap_places_keep_apart(hosts):
    """No formation service: a plain pymavlink script sends each to the other's place, so only the
    on-board avoidance, fed over the routers' link from one host's board to the other's, keeps them apart."""
    net = hosts
    swarm = f"t{uuid.uuid4().hex[:8]}"
    (h1, z1), (h2, z2) = _routers(net)
    common = ["--speedup", str(SPEED), "--out", "none", "--swarm", swarm, "--base-port", str(BASE), "--count", "1",
              "--quiet"]
    net.popen("h1", qs("spawn", "--bind", h1, "--zenoh-connect", z1, *common), cwd=REPO)
    net.popen("h2", qs("spawn", "--first-sysid", "4", "--offset", "8,0,0", "--bind", h2, "--zenoh-connect", z2,
                       *common), cwd=REPO)
    obs = StateObserver(client_config(z2), swarm, SPEED)      # this time on H2's router
    gs = [Gcs(BASE, 1, host=h1), Gcs(BASE + 3, 4, host=h2)]
    try:
        for g in gs:
            g.wait_heartbeat()
            assert g.set_mode("GUIDED").result == 0 and g.arm().result == 0 and g.takeoff(3.0).result == 0
        for g in gs:
            g.wait_until(lambda g: g.position() is not None and abs(g.position()[2] + 3.0) < 0.1, 60, "takeoff")
            g.wait_until(lambda g: g.param_get("STAT_ZN_NBRS").param_value == 1, 30, "the neighbour on the other host")
        assert gs[1].position()[0] == pytest.approx(8.0, abs=0.05)      # --offset: beside the first host's
        obs.reset_closest()
        gs[0].goto_local(8, 0, -3)
        gs[1].goto_local(0, 0, -3)
        for g, want in zip(gs, ((8, 0, -3), (0, 0, -3))):
            g.wait_position(*want, tol=0.1, timeout=90)
        closest = obs.closest
    finally:
        for g in gs:
            g.close()
        obs.close()
    assert math.isfinite(closest) and closest >= 0.9 * AVD_DIST, closest
