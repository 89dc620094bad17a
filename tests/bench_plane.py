"""The neighbour plane at the machine's limit (issue 19): `python -m tests.bench_plane [--quick] [--counts 100,200,250]`.

Every figure is measured side by side in one run, on this machine, against the same flight without the plane,
each flight --repeat times (2), interleaved, the worst pass/fail figure and the median CPU reported:

1. Formation at real time, default settings: `quadswarm spawn --count N --speedup 1 --layout grid` (plane and
   on-board avoidance on, the host session and its router forked by spawn), then `quadswarm gcs --count N
   --shape grid` flies every vehicle up, into the grid and along a 10 m path. Reported per N: link losses
   (the service's "lost (sim" lines), backlog warnings ("telemetry queued faster than it is read"), each
   agent's real-time factor over the service's run (sim time advanced on the board per wall second), the
   closest pair of airborne vehicles (ground truth from the board, sampled every 50 ms wall, against
   0.9 x AVD_DIST), CPU per agent (psutil, agents' own processes), the host session's and the router's CPU,
   and USS per agent (memory_full_info). Targets: N = 100 and 200 with 0 losses, no warning, RTF >= 0.99,
   closest >= 0.9 m; 250 reported.
2. What the plane adds per agent: the same flight with the plane off (`--zenoh-connect none --router none`,
   AVD_ENABLE 0 from a --params-dir: no host session, no router, no avoidance; the agents still read the
   board, which costs what `board_query_us` prints), as (agents' CPU + host session + router) / N, on minus
   off. Target <= 0.1 % of a core. And its independence of the neighbours in range: the flight at grid
   spacing 1.5 m and at 5 m (ZN_RANGE 15 m: ~120 and ~28 neighbours in range) cost the agents the same
   within 10 %.
3. USS per agent under spawn with the plane on: <= 8 MB.
4. Neighbour age. On a host: what the agents saw when they read their neighbours, the wall time since a
   neighbour's slot was written (the slot field `nbr_age`: one neighbour per read, each in turn, sampled at
   random instants while every vehicle flies: on the ground an idle agent nobody observes wakes every
   100 ms): p99 <= one wake-up (40 ms) + 5 ms.
   Across two hosts (network namespaces, `--hosts`, root only): 25 agents per host, each host a spawn with
   its own router, routers linked; a probe in host A publishes a batch every 20 ms whose record's t is
   CLOCK_MONOTONIC at the put (one clock for every namespace of a machine); host B's session writes it into
   its board's remote slot, stamping the slot's wall at the write: wall - t is publish -> board, p99 <= 20 ms.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import random
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid

import numpy as np
import psutil

from quadswarm.board import REMOTE, Board
from tests.agentproc import REPO, agent_cmd, free_port_block, stop_process

AIRBORNE_M = 0.5
AVD_DIST = 1.0
WAKE_S = 0.040


def pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(round(q / 100.0 * (len(v) - 1))))] if v else float("nan")


class BoardWatch(threading.Thread):
    """Samples the board every 30-70 ms wall: the closest airborne pair, and the neighbour age each agent
    saw at its latest read (`nbr_age`: wall s since one neighbour's slot was written, taken in turn)."""

    def __init__(self, board: Board):
        super().__init__(daemon=True)
        self.board, self.closest, self.pair = board, np.inf, None
        self.ages: list[float] = []
        self.stop_event = threading.Event()

    def run(self):
        s = self.board.slots
        while not self.stop_event.wait(random.uniform(0.03, 0.07)):
            live = self.board.live(2.0) & (s["pid"] != 0)
            if (-s["pos_ned"][live, 2] > AIRBORNE_M).all():     # every agent flying: all on 40 ms wake-ups
                age = s["nbr_age"][live]
                self.ages.extend(age[age > 0].tolist())
            pos = s["pos_ned"][live]
            up = -pos[:, 2] > AIRBORNE_M
            if up.sum() >= 2:
                p = pos[up]
                d = np.linalg.norm(p[:, None] - p[None], axis=2)
                d[np.diag_indices_from(d)] = np.inf
                if d.min() < self.closest:
                    ids = np.flatnonzero(live)[up] + self.board.first
                    i, j = np.unravel_index(np.argmin(d), d.shape)
                    self.closest, self.pair = float(d[i, j]), (int(ids[i]), int(ids[j]))


def _cpu(procs: dict) -> dict:
    out = {}
    for key, p in procs.items():
        with contextlib.suppress(psutil.NoSuchProcess):
            t = p.cpu_times()
            out[key] = t.user + t.system
    return out


def fly(count: int, plane: bool, spacing: float, workdir: str, max_wall: float = 900.0) -> dict:
    """One spawn of `count` agents and one formation service flying them; the figures of item 1."""
    tag = f"N={count} plane {'on' if plane else 'off'} spacing {spacing:g}"
    board_path = os.path.join(workdir, f"b{uuid.uuid4().hex[:6]}.board")
    base = free_port_block(count)
    extra = ["--router", f"tcp/127.0.0.1:{free_port_block(1, socket.SOCK_STREAM)}", "--swarm", f"bp{uuid.uuid4().hex[:6]}"]
    if not plane:
        pdir = os.path.join(workdir, f"off{count}")
        os.makedirs(pdir, exist_ok=True)
        for k in range(1, count + 1):
            with open(os.path.join(pdir, f"agent{k}.parm"), "w", encoding="utf-8") as f:
                f.write("AVD_ENABLE 0\n")
        extra = ["--zenoh-connect", "none", "--router", "none", "--params-dir", pdir]
    swarm = subprocess.Popen(agent_cmd("spawn", f"--count={count}", "--speedup=1", "--layout=grid", f"--spacing={spacing:g}",
                                       f"--base-port={base}", "--out=none", f"--board={board_path}", "--quiet", *extra),
                             cwd=REPO, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    log = os.path.join(workdir, f"gcs-{count}-{int(plane)}-{spacing:g}.log")
    svc = watch = None
    try:
        board = _open_board(board_path, swarm, need_host=plane)
        watch = BoardWatch(board)
        watch.start()
        pids = {int(p): psutil.Process(int(p)) for p in board.slots["pid"]}
        helpers = {}
        if plane:
            helpers["host"] = psutil.Process(int(board.header["session_pid"][0]))
            helpers.update(("router", k) for k in psutil.Process(swarm.pid).children()
                           if k.pid not in pids and k.pid != helpers["host"].pid)
        t0 = board.times().copy()
        w0 = time.monotonic()
        c0, h0 = _cpu(pids), _cpu(helpers)
        with open(log, "w") as out:
            svc = subprocess.Popen(agent_cmd("gcs", f"--count={count}", f"--base-port={base}", "--shape=grid",
                                             f"--size={spacing:g}", "--path=0,0,-3;10,0,-3", "--dwell=8",
                                             "--takeoff-alt=3", "--start-timeout=60", f"--max-wall={max_wall:g}"),
                                   cwd=REPO, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT)
            code = svc.wait(max_wall + 120)
        w1 = time.monotonic()
        t1 = board.times().copy()
        c1, h1 = _cpu(pids), _cpu(helpers)
        uss = []
        for p in pids.values():
            with contextlib.suppress(psutil.NoSuchProcess):
                uss.append(p.memory_full_info().uss / 2**20)
        watch.stop_event.set()
        watch.join()
        text = open(log).read()
        rtf = (t1 - t0) / (w1 - w0)
        agents = [100.0 * (c1[k] - c0[k]) / (w1 - w0) for k in c0 if k in c1]
        res = dict(tag=tag, count=count, plane=plane, spacing=spacing, code=code, wall=w1 - w0,
                   losses=text.count("lost (sim"), backlog=text.count("telemetry queued faster"),
                   rtf_min=float(rtf.min()), rtf_median=float(np.median(rtf)), closest=watch.closest, pair=watch.pair,
                   cpu_agent=statistics.median(agents), cpu_agents_total=sum(agents),
                   helpers={k: 100.0 * (h1[k] - h0[k]) / (w1 - w0) for k in h0 if k in h1},
                   uss=statistics.median(uss) if uss else float("nan"), age_p99=pct(watch.ages, 99),
                   age_p50=pct(watch.ages, 50), tail=text.strip().splitlines()[-3:])
        board.close()
        return res
    finally:
        if watch is not None:
            watch.stop_event.set()
        if svc is not None:
            stop_process(svc)
        stop_process(swarm)


def _open_board(path, proc, need_host: bool, timeout=120.0) -> Board:
    """The spawn's board once every agent has written its slot (and the host session has started)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"spawn exited: {proc.stderr.read()[-500:]}")
        with contextlib.suppress(FileNotFoundError, ValueError):
            board = Board.open(path)
            if (board.slots["pid"] != 0).all() and (board.header["session_pid"][0] != 0 or not need_host):
                return board
            board.close()
        time.sleep(0.2)
    raise RuntimeError("the agents did not all start")


def board_query_us(n: int = 200, reps: int = 20000) -> float:
    """µs of one agent's neighbour query over a board of n local vehicles (the cost the plane-off run keeps)."""
    from quadswarm.board import SlotWriter
    from quadswarm.sitl.avoidance import Neighbours
    from quadswarm.sitl.board_link import query
    board = Board(n)
    for k in board.sysids:
        SlotWriter(board, k, WAKE_S).write(1.0, ((k % 15) * 1.5, (k // 15) * 1.5, -3.0), (0.0, 0.0, 0.0))
    out = Neighbours()
    query(board, 1, (0.0, 0.0, -3.0), 1.0, 15.0, 0.5, out)
    t = time.perf_counter()
    for _ in range(reps):
        query(board, 100, (7.5, 10.5, -3.0), 1.0, 15.0, 0.5, out)
    us = (time.perf_counter() - t) / reps * 1e6
    board.close()
    return us


def cross_host_latency(per_host: int = 25, seconds: float = 20.0) -> dict:
    """Item 4 across two network namespaces (see the module docstring)."""
    from tests import netns
    why = netns.skip_reason()
    if why is not None:
        return {"error": why}
    swarm = f"x{uuid.uuid4().hex[:6]}"
    with netns.Hosts(["h1", "h2"], links=[("h1", "h2")]) as net, tempfile.TemporaryDirectory() as d:
        a, b = net.addr("h1", "h2"), net.addr("h2", "h1")
        za, zb = f"tcp/{a}:7447", f"tcp/{b}:7447"
        for host, listen, connect in (("h1", za, []), ("h2", zb, [za])):
            p = net.popen(host, [sys.executable, "-m", "quadswarm", "router", "--listen", listen,
                                 *[x for c in connect for x in ("--connect", c)]], cwd=REPO, stdout=subprocess.PIPE, text=True)
            assert "listening on" in p.stdout.readline()
        path = os.path.join(d, "h2.board")
        common = ["--speedup", "1", "--out", "none", "--swarm", swarm, "--count", str(per_host), "--layout", "grid",
                  "--spacing", "2", "--quiet"]
        net.popen("h1", [sys.executable, "-m", "quadswarm", "spawn", "--zenoh-connect", za, "--bind", a, *common], cwd=REPO)
        net.popen("h2", [sys.executable, "-m", "quadswarm", "spawn", "--zenoh-connect", zb, "--bind", b, "--first-sysid",
                         str(per_host + 1), "--board", path, *common], cwd=REPO)
        probe = net.popen("h1", [sys.executable, "-m", "tests.bench_plane", "--probe", za, swarm, f"{seconds:g}"],
                          cwd=REPO, stdout=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        board = None
        while board is None and time.monotonic() < deadline:
            with contextlib.suppress(FileNotFoundError, ValueError):
                board = Board.open(path)
            time.sleep(0.2)
        lat, heard, seen = [], set(), 0
        end = time.monotonic() + seconds + 30
        while time.monotonic() < end and probe.poll() is None:
            r = board.remote
            mine = r[PROBE_SYSID - 1]
            if mine["state"] == REMOTE and mine["t"] > seen:
                seen = float(mine["t"])
                lat.append(float(mine["wall"]) - seen)
            heard |= set((np.flatnonzero(r["state"] == REMOTE) + 1).tolist())
            time.sleep(0.002)
        board.close()
        return {"lat": lat, "heard": len(heard - {PROBE_SYSID})}


PROBE_SYSID = 250


def probe_main(endpoint: str, swarm: str, seconds: float) -> int:
    """--probe: publish a batch of one (sysid 250, at the grid's corner) every 20 ms, t = CLOCK_MONOTONIC."""
    import json

    import zenoh

    from quadswarm.sitl import neighbours as nb
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    s = zenoh.open(conf)
    pos = (-1.0, -1.0, -5.0)
    pub = s.declare_publisher(nb.cell_key(swarm, nb.cell_of(pos), "probe"))
    end, n = time.monotonic() + seconds + 5, 0
    while time.monotonic() < end:
        n += 1
        t = time.monotonic()
        pub.put(nb.pack_batch([nb.NeighbourState(PROBE_SYSID, t, pos, (0.0, 0.0, 0.0), 0.0, False)]),
                source_info=zenoh.SourceInfo(pub.id, n))
        time.sleep(0.02)
    s.close()
    return 0


def describe(r: dict) -> str:
    h = ", ".join(f"{k} {v:.1f} %" for k, v in r["helpers"].items())
    return (f"{r['tag']}: exit {r['code']}, {r['wall']:.0f} s wall; link losses {r['losses']}, backlog warnings "
            f"{r['backlog']}; RTF min {r['rtf_min']:.4f} median {r['rtf_median']:.4f}; closest airborne "
            f"{r['closest']:.2f} m {r['pair']}; CPU/agent {r['cpu_agent']:.2f} % (all agents {r['cpu_agents_total']:.0f} %"
            + (f"; {h}" if h else "") + f"); USS/agent {r['uss']:.1f} MB; neighbour age p50 {1e3 * r['age_p50']:.1f} ms "
            f"p99 {1e3 * r['age_p99']:.1f} ms (publish to read)")


def per_agent_total(r: dict) -> float:
    return (r["cpu_agents_total"] + sum(r["helpers"].values())) / r["count"]


def merged(runs: list[dict]) -> dict:
    """Repeated runs of one configuration as one: the worst of each pass/fail figure, the median CPU and
    memory, the ages of every run."""
    r = dict(runs[0])
    r.update(losses=sum(x["losses"] for x in runs), backlog=sum(x["backlog"] for x in runs),
             rtf_min=min(x["rtf_min"] for x in runs), closest=min(x["closest"] for x in runs),
             cpu_agent=statistics.median(x["cpu_agent"] for x in runs),
             cpu_total=statistics.median(per_agent_total(x) for x in runs), uss=statistics.median(x["uss"] for x in runs),
             age_p50=statistics.median(x["age_p50"] for x in runs), age_p99=max(x["age_p99"] for x in runs),
             runs=len(runs))
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench_plane")
    ap.add_argument("--quick", action="store_true", help="N=50 on and off, spacing 1.5 vs 5 at N=50, no hosts, once")
    ap.add_argument("--counts", default=None, help="swarm sizes flown with the plane on and off (default 100,200)")
    ap.add_argument("--report", default=None, help="sizes flown with the plane on only (default 250)")
    ap.add_argument("--spacing-count", type=int, default=None, help="N of the 1.5 m vs 5 m comparison (default 100)")
    ap.add_argument("--repeat", type=int, default=None, help="every flight this many times, interleaved (default 2)")
    ap.add_argument("--hosts", action="store_true", help="also the two-namespace latency (root only)")
    ap.add_argument("--probe", nargs=3, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.probe:
        return probe_main(a.probe[0], a.probe[1], float(a.probe[2]))
    counts = [int(c) for c in (a.counts or ("50" if a.quick else "100,200")).split(",") if c]
    report = [int(c) for c in (a.report if a.report is not None else ("" if a.quick else "250")).split(",") if c]
    spacing_n = a.spacing_count or (50 if a.quick else 100)
    repeat = a.repeat or (1 if a.quick else 2)
    print(f"quadswarm neighbour-plane bench on {os.cpu_count()} cores; load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} before", flush=True)
    print(f"board query: {board_query_us():.2f} us per agent wake-up over 200 slots (ZN_RANGE 15 m)", flush=True)
    rows, runs = [], {}
    jobs = [(n, p, 2.0) for n in counts for p in (True, False)] + [(n, True, 2.0) for n in report]
    jobs += [(spacing_n, True, 1.5), (spacing_n, True, 5.0)]
    with tempfile.TemporaryDirectory(prefix="qs-bench-plane-") as d:
        for _ in range(repeat):
            for job in dict.fromkeys(jobs):
                n, plane, spacing = job
                try:
                    r = fly(n, plane, spacing, d)
                except Exception as e:    # noqa: BLE001 - a run that cannot be measured is reported, the others go on
                    print(f"N={n} plane {'on' if plane else 'off'} spacing {spacing:g}: not measured: {e}", flush=True)
                    continue
                runs.setdefault(job, []).append(r)
                print(describe(r), flush=True)
                if r["code"] != 0:
                    print("  service's last lines: " + " | ".join(r["tail"]), flush=True)
    results = {job: merged(rs) for job, rs in runs.items()}
    for (n, plane, spacing), r in sorted(results.items()):
        if not plane or spacing != 2.0:
            continue
        ok = r["losses"] == 0 and r["backlog"] == 0 and r["rtf_min"] >= 0.99 and r["closest"] >= 0.9 * AVD_DIST
        rows.append((f"formation at real time, N={n}", f"losses {r['losses']}, warnings {r['backlog']}, RTF min "
                     f"{r['rtf_min']:.4f}, closest {r['closest']:.2f} m", "0, 0, >= 0.99, >= 0.90 m",
                     "met" if ok else "missed"))
        off = results.get((n, False, spacing))
        if off:
            added = r["cpu_total"] - off["cpu_total"]
            rows.append((f"CPU the plane adds per agent, N={n} (median of {r['runs']}: {r['cpu_total']:.3f} on vs "
                         f"{off['cpu_total']:.3f} % off, host session and router included)",
                         f"{added:+.3f} % of a core", "<= 0.1 %", f"{0.1 / added:.2f}x" if added > 0 else "within noise"))
        rows.append((f"USS per agent with the plane, N={n}", f"{r['uss']:.2f} MB" + (f" (off {off['uss']:.2f})" if off else ""),
                     "<= 8 MB", f"{8.0 / r['uss']:.2f}x"))
        rows.append((f"neighbour age on a host, N={n} (slot written -> read by a neighbour)",
                     f"p50 {1e3 * r['age_p50']:.1f} ms, p99 {1e3 * r['age_p99']:.1f} ms", "p99 <= 45 ms",
                     f"{0.045 / r['age_p99']:.2f}x"))
    dense, sparse = results.get((spacing_n, True, 1.5)), results.get((spacing_n, True, 5.0))
    if dense and sparse:
        ratio = dense["cpu_agent"] / sparse["cpu_agent"]
        rows.append((f"agent CPU, grid 1.5 m / 5 m, N={spacing_n}", f"{dense['cpu_agent']:.3f} / {sparse['cpu_agent']:.3f} % "
                     f"= {ratio:.3f}", "within 10 %", "met" if abs(ratio - 1) <= 0.1 else "missed"))
    if a.hosts:
        x = cross_host_latency()
        if "error" in x:
            rows.append(("publish -> board across two hosts", f"not measured: {x['error']}", "p99 <= 20 ms", "-"))
        else:
            lat = x["lat"]
            rows.append((f"publish -> board across two hosts, 50 agents ({len(lat)} probe batches; host B's board held "
                         f"{x['heard']} of host A's 25)", f"p50 {1e3 * pct(lat, 50):.2f} ms, p99 {1e3 * pct(lat, 99):.2f} ms",
                         "p99 <= 20 ms", f"{0.020 / pct(lat, 99):.2f}x" if lat else "-"))
    print()
    w = max((len(r[0]) for r in rows), default=10)
    print(f"{'measure':<{w}}  {'result':<56}  {'target':<24}  ratio")
    for r in rows:
        print(f"{r[0]:<{w}}  {r[1]:<56}  {r[2]:<24}  {r[3]}")
    print(f"load average after: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
