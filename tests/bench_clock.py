"""Swarm clock benchmark (issue 19's targets 5 and 6): the skew between agents' sim clocks, paced and in
lockstep, and what lockstep costs flat out.

    python -m tests.bench_clock [--skew-count 30] [--skew-speedup 5] [--count 100] [--seconds 6]

Skew: max minus min of the live agents' sim times on the board at one instant (`Board.times`: two equal
copies), sampled for --seconds of wall time once every agent runs; printed as max, p99 and median, against
the target of two wake-ups (80 ms) for --skew-count agents paced at --skew-speedup with the plane on, as
spawn runs by default. Throughput: total sim seconds per wall second of --count agents at --speedup max,
lockstep against unsynchronised, in one run, with the plane on and with it off (an idle unsynchronised
agent nobody observes wakes every 100 ms, a lockstep one stays on the 40 ms grid); target >= 50 %. Numbers
are this machine's, under whatever else runs on it.
"""
from __future__ import annotations

import argparse
import tempfile
import time

from tests.bench_plane import pct
from tests.swarmboard import spawned


def _skews(board, seconds):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        out.append(board.skew())
        time.sleep(0.002)
    return [s for s in out if s == s]


def _rate(board, seconds):
    t0, w0 = board.times(), time.monotonic()
    time.sleep(seconds)
    return float((board.times() - t0).sum() / (time.monotonic() - w0))


def skew(count, speedup, seconds, plane=True, lockstep=False):
    with tempfile.TemporaryDirectory() as d, spawned(d, count, speedup, *(["--lockstep"] if lockstep else []),
                                                     timeout=120, plane=plane) as (_, board, _b):
        time.sleep(2.0)
        return _skews(board, seconds)


def rate(count, seconds, plane, lockstep):
    with tempfile.TemporaryDirectory() as d, spawned(d, count, "max", *(["--lockstep"] if lockstep else []),
                                                     timeout=120, plane=plane) as (_, board, _b):
        time.sleep(2.0)
        return _rate(board, seconds)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skew-count", type=int, default=30)
    ap.add_argument("--skew-speedup", default="5")
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=6.0)
    a = ap.parse_args(argv)
    n, sp = a.skew_count, a.skew_speedup
    for lockstep in (False, True):
        sk = skew(n, sp, a.seconds, lockstep=lockstep)
        print(f"skew, {n} agents at --speedup {sp}{' --lockstep' if lockstep else ''}, plane on: max {max(sk) * 1e3:.1f} "
              f"ms, p99 {pct(sk, 99) * 1e3:.1f} ms, median {pct(sk, 50) * 1e3:.1f} ms "
              f"({len(sk)} samples; target max <= 80 ms: ratio {0.080 / max(max(sk), 1e-9):.2f})", flush=True)
    for plane in (True, False):
        free = rate(a.count, a.seconds, plane, False)
        lock = rate(a.count, a.seconds, plane, True)
        print(f"flat out, {a.count} agents, plane {'on' if plane else 'off'}: lockstep {lock:.0f} sim-s/s in all, "
              f"unsynchronised {free:.0f}: {lock / free * 100:.0f} % (target >= 50 %: ratio {lock / free / 0.5:.2f})",
              flush=True)


if __name__ == "__main__":
    main()
