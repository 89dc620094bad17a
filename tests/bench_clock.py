"""Swarm clock benchmark: the skew between agents' sim clocks, paced and in lockstep, and what lockstep
costs flat out.

    python -m tests.bench_clock [--counts 100] [--seconds 4]

Skew: max minus min of the live agents' sim times on the board at one instant (`Board.skew`), sampled
for --seconds of wall time once every agent runs; printed as max and median, and as the ratio to the
issue's lockstep target of one physics step (2 ms). Throughput: total sim seconds per wall second of N
agents in lockstep at --speedup max against the same agents flat out unsynchronised (target >= 80 %).
Numbers are this machine's, under whatever else runs on it.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time

from tests.swarmboard import spawned

STEP_S = 0.002


def _skews(board, seconds):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        out.append(board.skew())
        time.sleep(0.002)
    return [s for s in out if s == s]


def _rate(board, seconds):
    t0, w0 = board.slots["t"].copy(), time.monotonic()
    time.sleep(seconds)
    return float((board.slots["t"] - t0).sum() / (time.monotonic() - w0))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default="100")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--wake-ms", type=float, default=40.0, help="the agents' --wake-ms (2: one physics step)")
    a = ap.parse_args(argv)
    for n in (int(c) for c in a.counts.split(",")):
        print(f"swarm clock, {n} agents (wake {a.wake_ms:g} ms = {a.wake_ms / 2:g} physics steps)")
        rates = {}
        for speedup in ("1", "10", "max"):
            for mode in ((), ("--lockstep",)):
                with tempfile.TemporaryDirectory() as d, spawned(d, n, speedup, f"--wake-ms={a.wake_ms:g}", *mode,
                                                                 timeout=120) as (_, board, _b):
                    time.sleep(1.0)
                    sk = _skews(board, a.seconds)
                    if speedup == "max":
                        rates[mode] = _rate(board, a.seconds)
                name = "lockstep" if mode else "paced" if speedup != "max" else "free"
                print(f"  speedup {speedup:>3} {name:<8}: skew max {max(sk) * 1e3:9.1f} ms, median "
                      f"{statistics.median(sk) * 1e3:8.1f} ms  ({max(sk) / STEP_S:7.1f}x one physics step)")
        free, lock = rates[()], rates[("--lockstep",)]
        print(f"  flat out: lockstep {lock:.0f} sim-s/s in all, unsynchronised {free:.0f}: "
              f"{lock / free * 100:.0f} % (target >= 80 %: ratio {lock / free / 0.8:.2f})")


if __name__ == "__main__":
    main()
