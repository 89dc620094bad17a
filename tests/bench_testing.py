"""quadswarm.testing benchmarks against issue 12's targets: `python -m tests.bench_testing [--quick]`.

1. `with Swarm(count=N)` to every vehicle heartbeating (and its first Zenoh state heard), N = 1, 10, 50,
   at --speedup 1: target under 1 s for 10. The first Swarm of a process also starts the fork server (its warm-up
   imports and compiles the agent once): reported on its own as the cold start.
2. Tearing it down (every agent and the router stopped and reaped, sockets closed).
3. 100 create/destroy cycles (2 vehicles each): processes left behind (the fork server's children,
   any pid a cycle started still existing, zombies included), and the bench process's own threads and
   file descriptors before/after (a leaked Zenoh session or socket would show). Target: none.
Times are wall seconds on this machine as it is (load average printed: it is shared).
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import psutil

from quadswarm.testing import Swarm, launcher


def _up_and_down(count: int, speedup: float = 1) -> tuple[float, float]:
    """Wall s from `with Swarm` to all up, and of its teardown. Real time by default: the agents' first
    heartbeat and state go out at boot whatever the speedup, and 50 agents at --speedup 10 would take this
    2-core machine's CPU from the ones still starting."""
    t0 = time.perf_counter()
    with Swarm(count=count, speedup=speedup) as swarm:
        t_up = time.perf_counter() - t0
        assert all(swarm.monitor.heartbeats(v.sysid) > 0 for v in swarm)
        t1 = time.perf_counter()
    return t_up, time.perf_counter() - t1


def bench_cycles(n: int) -> tuple[int, int, int, int]:
    """(leftover processes, of which zombies, threads added, fds added) after n create/destroy cycles."""
    me = psutil.Process()
    _up_and_down(2)                              # the first cycle's imports and threads are not a leak
    threads0, fds0 = me.num_threads(), me.num_fds()
    pids = []
    for _ in range(n):
        with Swarm(count=2, speedup=20) as swarm:
            pids += [v.pid for v in swarm] + [swarm._router_pid]
    time.sleep(0.5)                              # let exiting threads finish before counting them
    server = psutil.Process(launcher.shared().proc.pid)
    left = {p.pid for p in server.children(recursive=True)} | {p for p in pids if psutil.pid_exists(p)}
    zombies = sum(1 for p in left if psutil.pid_exists(p) and psutil.Process(p).status() == psutil.STATUS_ZOMBIE)
    return len(left), zombies, me.num_threads() - threads0, me.num_fds() - fds0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench_testing")
    ap.add_argument("--quick", action="store_true", help="fewer repeats and cycles")
    a = ap.parse_args(argv)
    repeats, cycles = (2, 20) if a.quick else (5, 100)
    print(f"quadswarm.testing bench on {os.cpu_count()} cores, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())} ({'quick' if a.quick else 'full'})", flush=True)
    rows = []
    cold_up, cold_down = _up_and_down(1)
    rows.append(("cold start: first Swarm(count=1) of a process, fork server included", f"{cold_up:.2f} s",
                 "-", f"teardown {cold_down:.3f} s"))
    print(rows[-1], flush=True)
    for n in (1, 10, 50):
        runs = [_up_and_down(n) for _ in range(repeats if n < 50 else max(1, repeats // 2))]
        up = statistics.median(r[0] for r in runs)
        down = statistics.median(r[1] for r in runs)
        target = "< 1 s" if n == 10 else "-"
        ratio = f"{1.0 / up:.1f}x under" if up <= 1 else f"{up:.1f}x over"
        rows.append((f"Swarm(count={n}) to all heartbeating (median of {len(runs)}; max {max(r[0] for r in runs):.2f} s)",
                     f"{up:.2f} s", target, ratio if n == 10 else f"{up / n * 1000:.0f} ms per vehicle"))
        rows.append((f"  its teardown (median)", f"{down:.3f} s", "-", f"{down / n * 1000:.1f} ms per vehicle"))
        print(*rows[-2:], sep="\n", flush=True)
    left, zombies, threads, fds = bench_cycles(cycles)
    rows.append((f"processes left after {cycles} create/destroy cycles (2 vehicles)", f"{left} ({zombies} zombies)",
                 "0", "met" if left == 0 else "MISSED"))
    # one Zenoh shared-memory segment (an fd) and a runtime thread come and go: +-1 is not growth
    rows.append(("  bench process threads / fds added over those cycles", f"{threads:+d} / {fds:+d}", "0 / 0",
                 "met (+-1 is Zenoh's transient segment)" if threads <= 1 and fds <= 1 else "GROWS: a leak"))
    print(*rows[-2:], sep="\n", flush=True)
    width = max(len(r[0]) for r in rows)
    print()
    print(f"{'measure':<{width}}  {'value':>16}  {'target':>7}  ratio")
    for r in rows:
        print(f"{r[0]:<{width}}  {r[1]:>16}  {r[2]:>7}  {r[3]}")
    return 0


if __name__ == "__main__":
    main()
