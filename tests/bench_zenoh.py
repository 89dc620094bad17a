"""Zenoh neighbour plane benchmark (issue 8): `python -m tests.bench_zenoh [--quick] [--counts 50,200]`.

Agents hover at 3 m at real time (`spawn --count N --speedup 1 --layout grid --spacing 3`, default telemetry
to a sink), every one with ZN_RANGE 5 m from a parameter file (`--params-dir`), publishing at 20 Hz through
one `quadswarm router` (on a free loopback port). Each N runs twice: with the plane and without it
(`--zenoh-connect none`), same flight, same telemetry.

1. CPU per agent (median over the agents of psutil's user+system time over the window, % of one core) with
   and without the plane; target: the plane adds <= 0.3 % of a core per agent. Also per sim second
   (CPU % / real-time factor), which is what the plane costs where the machine keeps up.
2. Neighbour messages heard per agent per sim second (STAT_ZN_RX deltas read over MAVLink, sim time from
   the agent's own time_boot_ms) on the agents with the fullest neighbourhood nearest the grid's centre,
   against what the cell scheme predicts (every agent whose cell meets the subscription square of half-width
   D + D/4); target: independent of N (ratio N=200 / N=50 = 1).
3. Publish-to-neighbour latency (after the CPU window, so it does not count in 1 and 2): a probe publisher
   and a probe subscriber in a process of their own (`--probe`), two Zenoh client
   sessions of the same router placed in one cell near the grid's centre (3 m below the hovering agents,
   so no agent avoids it), 50 Hz of packed cell messages whose t field is CLOCK_MONOTONIC at the put.
   "transport" is put -> the subscriber's callback (router hop included, the probe process's GIL and
   scheduling included);
   "as an agent sees it" drains a FIFO every 40 ms, as an agent's wake-up does, which adds up to one wake
   period of age that the transport does not. Target: transport p99 < 10 ms.
4. What one delivery costs: a bare subscriber process (no agent) at 480 msg/s from 25 publishers, spread
   evenly as agents publish, and in bursts of 25: the cost is per wake-up of Zenoh's receive thread, not
   per message, which is why the plane's cost per agent misses its target on this machine (README).
The router's CPU and the real-time factor (SYSTEM_TIME time_boot_ms against wall time, as bench_agent
measures it, relative to the --speedup asked) are printed for every run. Nothing is faked: a machine that
cannot hold N agents at real time shows it in the real-time factor, in how many agents joined the plane
(liveliness tokens, waited for up to 180 s before measuring) and in the message rates. The largest N also
runs in slow motion (`--slow 0.2`: --speedup 0.2, every rate per sim second), where a small machine can
carry it, so the per-agent figures can be compared across N. The router and the spawn each run in their
own session, so in their own scheduler autogroup (Linux): agents that oversubscribe the CPU share one
group's time rather than starving the router thread by thread.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid

import psutil
import zenoh

from quadswarm.sitl import neighbours as nb
from quadswarm.sitl.layouts import layout_positions
from tests.agentproc import REPO, Gcs, agent_cmd, free_port_block
from tests.bench_agent import Sink, children, stop, wait_heartbeats

SPACING = 3.0
RANGE_M = 5.0
RATE_HZ = 20.0
PROBE_SYSID = 250
PROBE_HZ = 50.0
AGENT_WAKE_S = 0.040


def client(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/timeout_ms", "30000")        # a loaded router may answer late
    return zenoh.open(conf)


def pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(round(q / 100.0 * (len(v) - 1))))] if v else math.nan


def expected_heard(starts, k) -> int:
    """Agents (other than k) whose cell meets agent k's subscription square: what it hears at 20 Hz each."""
    size = nb.cell_size(RANGE_M)
    cells = nb.cells_around(starts[k - 1], RANGE_M + 0.25 * RANGE_M, size)
    return sum(1 for j, p in enumerate(starts, 1) if j != k and nb.cell_of(p, size) in cells)


def sample_agents(starts, n=4) -> list[int]:
    """The n agents with the fullest neighbourhood nearest the grid's centre."""
    cn = statistics.fmean(p[0] for p in starts)
    ce = statistics.fmean(p[1] for p in starts)
    exp = {k: expected_heard(starts, k) for k in range(1, len(starts) + 1)}
    best = max(exp.values())
    full = [k for k in exp if exp[k] == best]
    full.sort(key=lambda k: math.dist(starts[k - 1][:2], (cn, ce)))
    return full[:n]


class Probe:
    """Probe publisher + subscriber (two sessions) in one cell; latencies in seconds."""

    def __init__(self, endpoint: str, swarm: str, pos_ned):
        self.cell = nb.cell_of(pos_ned, nb.cell_size(RANGE_M))
        self.pos = pos_ned
        self.pub_s, self.sub_s = client(endpoint), client(endpoint)
        self.transport, self.as_agent = [], []
        self.sent = 0
        self.recording = False
        key = nb.cell_key(swarm, self.cell, PROBE_SYSID)
        self.pub = self.pub_s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        expr = nb.cell_expr(swarm, self.cell)
        suffix = f"/{PROBE_SYSID}"
        self.sub = self.sub_s.declare_subscriber(expr, lambda s: self._on(s, suffix))
        self.fifo = self.sub_s.declare_subscriber(expr, handler=zenoh.handlers.FifoChannel(4096))
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._publish, daemon=True),
                         threading.Thread(target=self._drain, daemon=True)]
        for t in self._threads:
            t.start()

    def _on(self, sample, suffix):
        now = time.clock_gettime(time.CLOCK_MONOTONIC)
        if self.recording and str(sample.key_expr).endswith(suffix):
            self.transport.append(now - nb.CELL_FORMAT.unpack(sample.payload.to_bytes())[3])

    def _publish(self):
        period, nxt = 1.0 / PROBE_HZ, time.monotonic()
        while not self._stop.is_set():
            t = time.clock_gettime(time.CLOCK_MONOTONIC)
            # with its publisher's id, as an agent's: the agents take it as a neighbour, not as an anonymous sample
            self.pub.put(nb.pack_cell(PROBE_SYSID, t, self.pos, (0.0, 0.0, 0.0), 0.0, False),
                         source_info=zenoh.SourceInfo(self.pub.id, self.sent))
            self.sent += 1
            nxt += period
            self._stop.wait(max(0.0, nxt - time.monotonic()))

    def _drain(self):
        suffix = f"/{PROBE_SYSID}"
        while not self._stop.wait(AGENT_WAKE_S):
            now = time.clock_gettime(time.CLOCK_MONOTONIC)
            while (s := self.fifo.try_recv()) is not None:
                if self.recording and str(s.key_expr).endswith(suffix):
                    self.as_agent.append(now - nb.CELL_FORMAT.unpack(s.payload.to_bytes())[3])

    def close(self):
        self._stop.set()
        for t in self._threads:
            t.join(2)
        self.pub_s.close()
        self.sub_s.close()


def run_probe(endpoint: str, swarm: str, pos_ne, seconds: float) -> dict:
    """The probe in a process of its own, in its own session (scheduler autogroup), away from this
    process's MAVLink sink thread and its GIL: {"lat_transport": [s], "lat_agent": [s]} or {"probe_error"}."""
    out = subprocess.run([sys.executable, "-m", "tests.bench_zenoh", "--probe", endpoint, swarm,
                          f"{pos_ne[0]:.3f},{pos_ne[1]:.3f}", f"{seconds:g}"], cwd=REPO, capture_output=True,
                         text=True, timeout=seconds + 90, start_new_session=True)
    try:
        return json.loads(out.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return {"probe_error": (out.stderr.strip().splitlines() or ["no output"])[-1][:200]}


def probe_main(endpoint: str, swarm: str, pos: str, seconds: float) -> int:
    n, e = (float(v) for v in pos.split(","))
    try:
        probe = Probe(endpoint, swarm, (n, e, 0.0))
    except zenoh.ZError as exc:
        print(json.dumps({"probe_error": str(exc).split(" at ")[0]}))
        return 0
    try:
        time.sleep(1.0)                          # the subscriptions reach the router
        probe.recording = True
        time.sleep(seconds)
        probe.recording = False
        print(json.dumps({"lat_transport": probe.transport, "lat_agent": probe.as_agent, "probe_sent": probe.sent}))
    finally:
        probe.close()
    return 0


def delivery_child(role: str, endpoint: str, rate: float, seconds: float, burst: bool) -> int:
    """--delivery sub|pub: one bare client process. pub: 25 publishers of one cell, `rate` puts/s in
    all, spread evenly or in bursts of 25; sub: a FIFO subscriber drained every 40 ms (as an agent)."""
    s = client(endpoint)
    end = time.monotonic() + seconds
    if role == "sub":
        sub = s.declare_subscriber("qsbench/cells/0/0/*", handler=zenoh.handlers.FifoChannel(100_000))
        n = 0
        while time.monotonic() < end:
            time.sleep(AGENT_WAKE_S)
            while sub.try_recv() is not None:
                n += 1
        print(n)
    else:
        pubs = [s.declare_publisher(f"qsbench/cells/0/0/{k}") for k in range(1, 26)]
        payload, nxt, i = bytes(nb.CELL_FORMAT.size), time.monotonic(), 0
        while time.monotonic() < end:
            for q in (pubs if burst else (pubs[i % 25],)):
                q.put(payload)
            i += 1
            nxt += (25.0 if burst else 1.0) / rate
            time.sleep(max(0.0, nxt - time.monotonic()))
    s.close()
    return 0


def bench_delivery(rate: float = 480.0, seconds: float = 6.0) -> dict:
    """CPU of a bare subscriber process per message delivered, the messages spread evenly (as 24 agents
    publishing at their own instants) or arriving in bursts of 25 (which the router forwards batched)."""
    endpoint = f"tcp/127.0.0.1:{free_port_block(1, socket.SOCK_STREAM)}"
    router = subprocess.Popen(agent_cmd("router", "--listen", endpoint), cwd=REPO, stdout=subprocess.PIPE,
                              text=True, stdin=subprocess.DEVNULL)
    out = {}
    try:
        assert "listening on" in router.stdout.readline()
        for burst in (False, True):
            me = [sys.executable, "-m", "tests.bench_zenoh", "--delivery"]
            sub = subprocess.Popen(me + ["sub", endpoint, f"{rate:g}", f"{seconds + 4:g}", "0"], cwd=REPO,
                                   stdout=subprocess.PIPE, text=True)
            time.sleep(1.5)
            pub = subprocess.Popen(me + ["pub", endpoint, f"{rate:g}", f"{seconds + 2:g}", str(int(burst))], cwd=REPO)
            time.sleep(1.0)
            ps = psutil.Process(sub.pid)
            c0, t0 = sum(ps.cpu_times()[:2]), time.monotonic()
            time.sleep(seconds)
            c1, t1 = sum(ps.cpu_times()[:2]), time.monotonic()
            pub.wait(30)
            sub.communicate(timeout=30)
            out["burst" if burst else "spread"] = 1e6 * (c1 - c0) / (t1 - t0) / rate
    finally:
        stop(router)
    return out


def zenoh_thread_cpu(procs) -> float:
    """CPU seconds of every thread but the main one (the agent's own work is on its main thread;
    the others are Zenoh's runtime)."""
    total = 0.0
    for p in procs:
        try:
            total += sum(t.user_time + t.system_time for t in p.threads() if t.id != p.pid)
        except psutil.NoSuchProcess:
            pass
    return total


def read_rx(gs) -> dict[int, tuple[float, float]]:
    """{sysid: (STAT_ZN_RX, the agent's sim time then)}."""
    out = {}
    for g in gs:
        g.drain(0.3)
        m = g.param_get("STAT_ZN_RX", timeout=10)
        if m is not None:
            g.recv(0.2)
            out[g.target] = (m.param_value, g.sim_time)
    return out


def take_off_one(base: int, k: int, alt: float = 3.0, tries: int = 4) -> None:
    """Arm and take off agent k through its own port, retrying a command whose ACK a loaded machine
    delays; raises RuntimeError if it never accepts."""
    g = Gcs(base + k - 1, k, heartbeat_hz=1)
    try:
        g.wait_heartbeat(60)
        for what, send in (("arm", g.arm), ("takeoff", lambda: g.takeoff(alt))):
            timed_out = False
            for _ in range(tries):
                ack = send()
                # after a lost ACK the command may have taken effect: a refusal now means "already"
                if ack is not None and (ack.result == 0 or timed_out):
                    break
                timed_out = timed_out or ack is None
            else:
                raise RuntimeError(f"sysid {k} did not accept {what}")
    finally:
        g.close()


def take_off_all(base: int, count: int) -> None:
    with concurrent.futures.ThreadPoolExecutor(max_workers=16) as pool:
        for f in [pool.submit(take_off_one, base, k) for k in range(1, count + 1)]:
            f.result()


def spawn_agents(count: int, speedup: float, sink: Sink, extra) -> tuple[subprocess.Popen, int]:
    """`quadswarm spawn` in its own session (so its own scheduler autogroup: see the README's bench notes)."""
    base = free_port_block(count)
    p = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--count", str(count), "--base-port", str(base),
                                   "--speedup", f"{speedup:g}", "--out", f"udp:127.0.0.1:{sink.port}", "--quiet", *extra),
                         cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    return p, base


class Tokens:
    """Liveliness tokens of a swarm seen from a session of the router: which agents have joined the plane."""

    def __init__(self, endpoint: str, swarm: str):
        self.alive: set[int] = set()
        self.session = client(endpoint)
        self.sub = self.session.liveliness().declare_subscriber(nb.all_tokens(swarm), self._on, history=True)

    def _on(self, sample):
        sysid = nb.sysid_of(str(sample.key_expr))
        if sysid is not None:
            (self.alive.add if sample.kind == zenoh.SampleKind.PUT else self.alive.discard)(sysid)

    def wait(self, count: int, timeout: float) -> float | None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if len(self.alive) >= count:
                return time.monotonic() - t0
            time.sleep(0.1)
        return None

    def close(self):
        self.session.close()


def run(count: int, plane: bool, window: float, settle: float, params_dir: str, latency: float,
        speedup: float = 1.0) -> dict:
    """One spawn of `count` agents, hovering; CPU, real-time factor and message rates over `window` wall s,
    then (with the plane) `latency` wall s of probe messages."""
    starts = layout_positions("grid", count, SPACING)
    swarm = f"bench{uuid.uuid4().hex[:6]}"
    sink = Sink()
    router = tokens = None
    extra = ["--layout", "grid", "--spacing", str(SPACING), "--params-dir", params_dir, "--swarm", swarm]
    if plane:
        endpoint = f"tcp/127.0.0.1:{free_port_block(1, socket.SOCK_STREAM)}"
        router = subprocess.Popen(agent_cmd("router", "--listen", endpoint), cwd=REPO, stdout=subprocess.PIPE,
                                  text=True, stdin=subprocess.DEVNULL, start_new_session=True)
        assert "listening on" in router.stdout.readline()
        extra += ["--zenoh-connect", endpoint]
        tokens = Tokens(endpoint, swarm)
    else:
        extra += ["--zenoh-connect", "none"]
    t_start = time.monotonic()
    proc, base = spawn_agents(count, speedup, sink, extra)
    gs, res = [], {"count": count, "plane": plane, "speedup": speedup}
    try:
        if wait_heartbeats(sink, count, 180) is None:
            raise RuntimeError(f"{count} agents did not all start within 180 s")
        res["start_s"] = time.monotonic() - t_start
        if tokens is not None:
            joined = tokens.wait(count, 180)
            res["joined_s"] = None if joined is None else time.monotonic() - t_start
            res["joined"] = len(tokens.alive)
        take_off_all(base, count)
        time.sleep(settle / min(1.0, speedup))
        kids = children(proc)
        sampled = sample_agents(starts) if plane else []
        gs = [Gcs(base + k - 1, k, heartbeat_hz=0) for k in sampled]
        rx0 = read_rx(gs)
        rproc = psutil.Process(router.pid) if router else None
        c0 = {p.pid: sum(p.cpu_times()[:2]) for p in kids}
        z0 = zenoh_thread_cpu(kids)
        r0 = sum(rproc.cpu_times()[:2]) if rproc else 0.0
        psutil.cpu_percent(None)
        t0 = time.monotonic()
        time.sleep(window)
        t1 = time.monotonic()
        machine = psutil.cpu_percent(None)
        c1 = {p.pid: sum(p.cpu_times()[:2]) for p in kids}
        z1 = zenoh_thread_cpu(kids)
        r1 = sum(rproc.cpu_times()[:2]) if rproc else 0.0
        rx1 = read_rx(gs)
        per_agent = [100.0 * (c1[p] - c0[p]) / (t1 - t0) for p in c0 if p in c1]
        rtf = sink.rtf(t0, t1)
        res.update(cpu_median=statistics.median(per_agent),
                   zenoh_threads=100.0 * (z1 - z0) / (t1 - t0) / max(1, len(per_agent)), cpu_max=max(per_agent), agents=len(per_agent),
                   router_cpu=100.0 * (r1 - r0) / (t1 - t0) if rproc else None, machine=machine,
                   sim_rate=statistics.median(rtf.values()) if rtf else math.nan,      # sim s per wall s
                   rtf_median=statistics.median(rtf.values()) / speedup if rtf else math.nan,   # of what was asked
                   rtf_min=min(rtf.values()) / speedup if rtf else math.nan,
                   rtf_good=sum(1 for v in rtf.values() if v >= 0.99 * speedup))
        rates = {}
        for k in sampled:
            if k in rx0 and k in rx1 and rx1[k][1] > rx0[k][1]:
                rates[k] = (rx1[k][0] - rx0[k][0]) / (rx1[k][1] - rx0[k][1])
        res["rx"] = rates
        res["rx_expected"] = {k: RATE_HZ * expected_heard(starts, k) for k in sampled}
        if latency and plane:                    # after the CPU and message-rate window, so they do not count it
            cn = statistics.fmean(p[0] for p in starts)
            ce = statistics.fmean(p[1] for p in starts)
            size = nb.cell_size(RANGE_M)
            pos = ((math.floor(cn / size) + 0.1) * size, (math.floor(ce / size) + 0.1) * size)
            res.update(run_probe(endpoint, swarm, pos, latency))
        return res
    finally:
        for g in gs:
            g.close()
        if tokens is not None:
            tokens.close()
        stop(proc)
        if router is not None:
            stop(router)
        sink.close()


def ratio(value, target, lower_is_better=True) -> str:
    if value is None or not math.isfinite(value) or value <= 0:
        return "-"
    r = target / value if lower_is_better else value / target
    return f"{r:.2f}x " + ("better" if r >= 1 else "over")


def describe(r) -> str:
    n, plane = r["count"], r["plane"]
    text = (f"N={n:>3} plane {'on ' if plane else 'off'} --speedup {r['speedup']:g}: started in {r['start_s']:.0f} s"
            + (f", {r['joined']}/{n} on the plane" + (f" after {r['joined_s']:.0f} s" if r.get("joined_s") else "")
               if plane else "")
            + f"; CPU/agent median {r['cpu_median']:.2f} % (max {r['cpu_max']:.2f}), real-time factor median "
            f"{r['rtf_median']:.3f} min {r['rtf_min']:.3f} ({r['rtf_good']}/{n} >= 0.99 of --speedup), machine "
            f"{r['machine']:.0f} %")
    if plane:
        text += (f", router {r['router_cpu']:.1f} % of a core, heard/sim s "
                 + ", ".join(f"{k}: {v:.0f}" for k, v in r["rx"].items()))
    return text


def summary_rows(results) -> list[tuple[str, str, str, str]]:
    rows = []
    for (n, plane, sp), on in sorted(results.items(), key=lambda kv: (kv[0][2] != 1.0, kv[0][0])):
        if not plane:
            continue
        tag = f"N={n}" + ("" if sp == 1 else f" at --speedup {sp:g}")
        off = results.get((n, False, sp))
        if off:
            if sp == 1:
                added = on["cpu_median"] - off["cpu_median"]
                rows.append((f"CPU the plane adds per agent, {tag} (median {on['cpu_median']:.2f} vs "
                             f"{off['cpu_median']:.2f} %)", f"{added:+.2f} % of a core", "<= 0.3 %", ratio(added, 0.3)))
            per_sim = on["cpu_median"] / on["sim_rate"] - off["cpu_median"] / off["sim_rate"]
            rows.append((f"CPU the plane adds per agent per sim second, {tag} (CPU / sim rate; sim rate "
                         f"{on['sim_rate']:.3f} on, {off['sim_rate']:.3f} off)", f"{per_sim:+.2f} % of a core",
                         "<= 0.3 %", ratio(per_sim, 0.3)))
        rows.append((f"  of which Zenoh's threads, {tag} (mean per agent, per wall s)",
                     f"{on['zenoh_threads']:.2f} % of a core", "-", "-"))
        rows.append((f"router CPU, {tag}", f"{on['router_cpu']:.1f} % of a core", "-", "-"))
        rows.append((f"real-time factor with the plane, {tag}", f"median {on['rtf_median']:.3f}, min "
                     f"{on['rtf_min']:.3f}, {on['rtf_good']}/{n} >= 0.99 (machine {on['machine']:.0f} %)", ">= 0.99", "-"))
        if on["rx"]:
            got = statistics.fmean(on["rx"].values())
            want = statistics.fmean(on["rx_expected"].values())
            rows.append((f"heard per agent per sim s, {tag} (agents {sorted(on['rx'])})",
                         f"{got:.0f} msg/s (cell scheme predicts {want:.0f})", "-", f"{got / want:.2f}x predicted"))
        if on.get("probe_error"):
            rows.append((f"probe latency, {tag}", f"not measured: {on['probe_error']}", "p99 < 10 ms", "-"))
        for name, key in (("transport", "lat_transport"), ("as an agent sees it (40 ms wake)", "lat_agent")):
            lat = on.get(key) or []
            if lat:
                p50, p99 = 1e3 * pct(lat, 50), 1e3 * pct(lat, 99)
                rows.append((f"probe latency {name}, {tag} ({len(lat)} samples)",
                             f"p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {1e3 * max(lat):.1f} ms",
                             "p99 < 10 ms" if key == "lat_transport" else "-",
                             ratio(p99, 10.0) if key == "lat_transport" else "-"))
    rx = {(n, sp): statistics.fmean(r["rx"].values()) for (n, plane, sp), r in results.items() if plane and r["rx"]}
    if rx:
        ref = min(rx, key=lambda k: (k[1] != 1.0, k[0]))        # the smallest N at real time, if measured
        for key, v in sorted(rx.items()):
            if key != ref:
                rows.append((f"heard per agent, N={key[0]} --speedup {key[1]:g} / N={ref[0]} --speedup {ref[1]:g}",
                             f"{v:.0f} / {rx[ref]:.0f} msg/s", "independent of N",
                             f"{v / rx[ref]:.2f} (1.00 = independent)"))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench_zenoh")
    ap.add_argument("--quick", action="store_true", help="N=50 only (with and without the plane), 8 s windows")
    ap.add_argument("--counts", default=None, help="swarm sizes at real time (default 50,200; quick 50)")
    ap.add_argument("--slow", type=float, default=None,
                    help="also run the largest N at this --speedup below 1, where the machine can carry it "
                         "(default 0.2; quick: none; 0: none)")
    ap.add_argument("--speedup", type=float, default=1.0, help="--speedup of the runs at --counts (default 1: real time)")
    ap.add_argument("--window", type=float, default=None, help="measurement window, wall s (default 25, quick 8)")
    ap.add_argument("--delivery", nargs=5, metavar=("ROLE", "ENDPOINT", "RATE", "SECONDS", "BURST"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--probe", nargs=4, metavar=("ENDPOINT", "SWARM", "N,E", "SECONDS"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.delivery:
        role, endpoint, rate, seconds, burst = a.delivery
        return delivery_child(role, endpoint, float(rate), float(seconds), burst == "1")
    if a.probe:
        return probe_main(a.probe[0], a.probe[1], a.probe[2], float(a.probe[3]))
    window = a.window or (8.0 if a.quick else 25.0)
    settle = 3.0 if a.quick else 5.0
    counts = [int(c) for c in (a.counts or ("50" if a.quick else "50,200")).split(",") if c]
    slow = a.slow if a.slow is not None else (0.0 if a.quick else 0.2)
    jobs = [(n, plane, a.speedup) for n in counts for plane in (False, True)]
    if slow > 0:
        jobs += [(max(counts), plane, slow) for plane in (False, True)]
    print(f"quadswarm Zenoh plane bench on {os.cpu_count()} cores ({'quick' if a.quick else 'full'}): "
          f"runs {[(n, 'on' if p else 'off', sp) for n, p, sp in jobs]}, grid spacing {SPACING:g} m, ZN_RANGE "
          f"{RANGE_M:g} m, {RATE_HZ:g} Hz, hovering, {window:g} s windows; load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} before", flush=True)
    results = {}
    with tempfile.TemporaryDirectory(prefix="qs-bench-zenoh-") as params_dir:
        for k in range(1, max(counts) + 1):
            with open(os.path.join(params_dir, f"agent{k}.parm"), "w", encoding="utf-8") as f:
                f.write(f"ZN_RANGE {RANGE_M:g}\n")
        for n, plane, sp in jobs:
            try:
                r = run(n, plane, window, settle, params_dir, latency=max(8.0, window / 2), speedup=sp)
            except Exception as e:          # a run that cannot be measured is reported, the others go on
                print(f"N={n} plane {'on' if plane else 'off'} --speedup {sp:g}: not measured: {e}", flush=True)
                continue
            results[(n, plane, sp)] = r
            print(describe(r), flush=True)
    rows = summary_rows(results)
    try:
        cost = bench_delivery()
        rows.append(("Zenoh delivery to a bare FIFO subscriber, 480 msg/s spread evenly", f"{cost['spread']:.0f} us "
                     "of CPU per message (subscriber process)", "-", "-"))
        rows.append(("  the same 480 msg/s in bursts of 25 (the router batches them)", f"{cost['burst']:.0f} us of CPU "
                     "per message", "-", f"{cost['spread'] / max(cost['burst'], 1e-9):.1f}x cheaper"))
    except Exception as e:               # noqa: BLE001
        rows.append(("Zenoh delivery cost", f"not measured: {e}", "-", "-"))
    print()
    w = max(len(r[0]) for r in rows) if rows else 10
    print(f"{'measure':<{w}}  {'result':<58}  {'target':<17}  ratio")
    for r in rows:
        print(f"{r[0]:<{w}}  {r[1]:<58}  {r[2]:<17}  {r[3]}")
    print(f"load average after: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
