"""Agent benchmarks against issue 3's targets: `python -m tests.bench_agent [--quick] [--counts 50,100,200]`.

1. CPU per agent at real time, default telemetry (spawn 20 agents --speedup 1, --out to a sink), hovering
   at 3 m and idle on the ground: target <= 1 % of one core.
2. One agent flat out (--speedup max, default telemetry to a sink): sim s / wall s; target >= 200x.
3. USS per agent (memory not shared with the other agents; psutil memory_full_info().uss): <= 20 MB.
4. spawn --count 100 until all 100 heartbeats are seen on the --out listener: < 10 s.
5. Agents at real time whose real-time factor stays >= 0.99 (N = 50/100/200 hovering at 3 m, each
   measured from its SYSTEM_TIME time_boot_ms over a ~15 s window): target >= 200.
The listener decodes only MAVLink 2 headers (sysid, msgid) and SYSTEM_TIME's time_boot_ms, so it
costs the machine little next to the agents it measures.
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import psutil

from tests.agentproc import REPO, agent_cmd, free_port_block

MSG_HEARTBEAT, MSG_SYSTEM_TIME = 0, 2


class Sink:
    """A UDP --out target that tallies heartbeats and SYSTEM_TIME per sysid on a thread."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.sock.settimeout(0.2)
        self.heartbeat_seen: dict[int, float] = {}
        self.boot: dict[int, list[tuple[float, int]]] = {}   # sysid -> [(wall, time_boot_ms)]
        self.datagrams = 0
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        sock = self.sock
        while not self._stop:
            try:
                data = sock.recv(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            now = time.monotonic()
            self.datagrams += 1
            i, n = 0, len(data)
            while i + 12 <= n and data[i] == 0xFD:
                plen = data[i + 1]
                signed = data[i + 2] & 1
                sysid = data[i + 5]
                msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
                if msgid == MSG_HEARTBEAT:
                    self.heartbeat_seen.setdefault(sysid, now)
                elif msgid == MSG_SYSTEM_TIME:
                    payload = bytes(data[i + 10:i + 10 + plen]) + bytes(12)
                    self.boot.setdefault(sysid, []).append((now, struct.unpack_from("<I", payload, 8)[0]))
                i += 12 + plen + (13 if signed else 0)

    def close(self):
        self._stop = True
        self._t.join(1)
        self.sock.close()

    def rtf(self, t_from: float, t_to: float) -> dict[int, float]:
        out = {}
        for sysid, pts in self.boot.items():
            w = [(t, b) for t, b in pts if t_from <= t <= t_to]
            if len(w) >= 2 and w[-1][0] > w[0][0]:
                out[sysid] = (w[-1][1] - w[0][1]) / 1000.0 / (w[-1][0] - w[0][0])
        return out


def spawn(count: int, speedup: str, sink: Sink, extra=(), with_base=False):
    base = free_port_block(count)
    p = subprocess.Popen(agent_cmd("spawn", "--router", "none", "--count", str(count), "--base-port", str(base), "--speedup",
                                   speedup, "--out", f"udp:127.0.0.1:{sink.port}", "--quiet", *extra),
                         cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return (p, base) if with_base else p


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def wait_heartbeats(sink: Sink, count: int, timeout: float) -> float | None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if len(sink.heartbeat_seen) >= count:
            return time.monotonic() - t0
        time.sleep(0.02)
    return None


def children(proc) -> list[psutil.Process]:
    try:
        return psutil.Process(proc.pid).children()
    except psutil.NoSuchProcess:
        return []


def cpu_seconds(procs) -> float:
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


def take_off_all(base: int, count: int, alt: float = 3.0) -> None:
    """Arm and take off every agent through its own port (pymavlink), then hang up."""
    from tests.agentproc import Gcs
    gcs = [Gcs(base + k - 1, k, heartbeat_hz=1) for k in range(1, count + 1)]
    try:
        for g in gcs:
            g.wait_heartbeat()
            assert g.arm().result == 0 and g.takeoff(alt).result == 0
    finally:
        for g in gcs:
            g.close()


def bench_cpu_and_uss(count: int, window: float, hover: bool = False):
    sink = Sink()
    proc, base = spawn(count, "1", sink, with_base=True)
    try:
        assert wait_heartbeats(sink, count, 30) is not None, "agents did not start"
        if hover:
            take_off_all(base, count)
            time.sleep(5.0)               # climb to 3 m and settle
        time.sleep(2.0)
        kids = children(proc)
        c0, t0 = cpu_seconds(kids), time.monotonic()
        time.sleep(window)
        c1, t1 = cpu_seconds(kids), time.monotonic()
        cpu_pct = 100.0 * (c1 - c0) / (t1 - t0) / len(kids)
        uss = sorted(k.memory_full_info().uss / 1e6 for k in kids)
        rss = sorted(k.memory_info().rss / 1e6 for k in kids)
        return cpu_pct, uss[len(uss) // 2], max(uss), rss[len(rss) // 2]
    finally:
        stop(proc)
        sink.close()


def bench_flat_out(sim_seconds: float):
    sink = Sink()
    base = free_port_block(1)
    try:
        def run(dur):
            t0 = time.monotonic()
            subprocess.run(agent_cmd("agent", "--zenoh-connect", "none", "--speedup", "max", "--duration", str(dur), "--base-port", str(base),
                                     "--out", f"udp:127.0.0.1:{sink.port}"), cwd=REPO, check=True)
            return time.monotonic() - t0
        startup = min(run(0.02) for _ in range(2))
        wall = run(sim_seconds)
        return sim_seconds / max(wall - startup, 1e-6), startup
    finally:
        sink.close()


def bench_spawn_100():
    sink = Sink()
    t0 = time.monotonic()
    proc = spawn(100, "1", sink)
    try:
        t = wait_heartbeats(sink, 100, 30)
        return None if t is None else time.monotonic() - t0
    finally:
        stop(proc)
        sink.close()


def bench_realtime(count: int, window: float, hover: bool = True):
    sink = Sink()
    proc, base = spawn(count, "1", sink, with_base=True)
    try:
        if wait_heartbeats(sink, count, 60) is None:
            return None
        if hover:
            take_off_all(base, count)
            time.sleep(2.0)
        time.sleep(3.0)
        psutil.cpu_percent(None)
        t0 = time.monotonic()
        time.sleep(window)
        t1 = time.monotonic()
        machine = psutil.cpu_percent(None)
        rtf = sink.rtf(t0, t1)
        good = sum(1 for v in rtf.values() if v >= 0.99)
        return good, len(rtf), min(rtf.values()) if rtf else 0.0, sorted(rtf.values())[len(rtf) // 2], machine
    finally:
        stop(proc)
        sink.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench_agent")
    ap.add_argument("--quick", action="store_true", help="shorter windows")
    ap.add_argument("--counts", default="50,100,200", help="agent counts for the real-time-factor sweep")
    a = ap.parse_args(argv)
    win = 6.0 if a.quick else 15.0
    counts = [int(c) for c in a.counts.split(",") if c]
    print(f"quadswarm agent bench on {os.cpu_count()} cores ({'quick' if a.quick else 'full'})", flush=True)

    rows = []
    hover_pct = bench_cpu_and_uss(20, win, hover=True)[0]
    rows.append(("CPU per agent at real time, 20 agents hovering", f"{hover_pct:.2f} % of a core",
                 "<= 1 %", f"{1.0 / max(hover_pct, 1e-9):.1f}x better" if hover_pct <= 1 else f"{hover_pct:.1f}x over"))
    print(rows[-1], flush=True)
    cpu_pct, uss_med, uss_max, rss_med = bench_cpu_and_uss(20, win)
    rows.append(("CPU per agent at real time, 20 agents idle on the ground", f"{cpu_pct:.2f} % of a core",
                 "<= 1 %", f"{1.0 / max(cpu_pct, 1e-9):.1f}x better" if cpu_pct <= 1 else f"{cpu_pct:.1f}x over"))
    rows.append(("USS per agent (spawned; median / max)", f"{uss_med:.1f} / {uss_max:.1f} MB (RSS {rss_med:.0f} MB)",
                 "<= 20 MB", f"{20.0 / uss_max:.1f}x under" if uss_max <= 20 else f"{uss_max / 20:.1f}x over"))
    print(*rows[-2:], sep="\n", flush=True)
    xrt, startup = bench_flat_out(300.0 if a.quick else 1200.0)
    rows.append(("one agent flat out (--speedup max, telemetry to a sink)", f"{xrt:.0f}x real time "
                 f"(startup {startup:.2f} s excluded)", ">= 200x", f"{xrt / 200:.1f}x the target"))
    print(rows[-1], flush=True)
    t100 = bench_spawn_100()
    rows.append(("spawn --count 100 to all heartbeating", "not all within 30 s" if t100 is None else f"{t100:.2f} s",
                 "< 10 s", "-" if t100 is None else f"{10.0 / t100:.1f}x faster"))
    print(rows[-1], flush=True)
    best = 0
    for n in counts:
        r = bench_realtime(n, win)
        if r is None:
            rows.append((f"real-time factor, {n} agents", "did not all start", ">= 0.99", "-"))
            continue
        good, seen, worst, median, machine = r
        if good == n:
            best = max(best, n)
        rows.append((f"real-time factor, {n} agents hovering at --speedup 1", f"{good}/{n} at >= 0.99 (worst {worst:.3f}, "
                     f"median {median:.3f}; machine CPU {machine:.0f} %)", ">= 0.99 each", ""))
        print(rows[-1], flush=True)
    rows.append(("agents at real time with RTF >= 0.99", f">= {best}" if best else "none measured",
                 ">= 200", f"{best / 200:.2f}x the target" if best else "-"))

    print()
    w = max(len(r[0]) for r in rows)
    print(f"{'measure':<{w}}  {'result':<60}  {'target':<12}  ratio")
    for r in rows:
        print(f"{r[0]:<{w}}  {r[1]:<60}  {r[2]:<12}  {r[3]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
