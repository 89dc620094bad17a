"""Link-level fuzz at volume: `python -m tests.bench_fuzz [--count 100000] [--speedup 10] [--seed 1]`.

One agent process takes off to 3 m and holds a GUIDED point; `tests/fuzz.py` sends it COUNT mixed hostile
datagrams (chunks of 100, each closed by a PING the agent answers, so none is lost to a full socket).
Prints the rate the agent digested them at (datagrams per wall second), how far the vehicle moved from its
point (target <= 0.5 m), whether STAT_BADPKT counted exactly the malformed ones, and that it still answers.
"""
from __future__ import annotations

import argparse
import math
import time

from tests.agentproc import M, start_agents
from tests.fuzz import Fuzzer, FuzzSender
from tests.test_fuzz import HOLD_NED, MAX_MOVE_M, Excursion, bad_packets, fly_to_hold


def run(count: int, speedup: float, seed: int) -> dict:
    with start_agents(1, speedup=str(speedup)) as fleet:
        g = fleet.gcs(1)
        fly_to_hold(g)
        before = bad_packets(g)
        fuzzer = Fuzzer(1, seed=seed, hover_ned=HOLD_NED)
        sender = FuzzSender(fuzzer, fleet.port(1))
        excursion = Excursion(g, g.position())     # from where it was when the fuzz began
        wall = time.perf_counter()
        try:
            sender.send(count, on_chunk=excursion.sample)
        finally:
            sender.close()
        wall = time.perf_counter() - wall
        g.wait_sim(1.0)
        excursion.sample()
        ack = g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return {"sent": sender.sent, "wall": wall, "worst": excursion.worst,
                "final": math.dist(g.position(), excursion.point), "counted": bad_packets(g) - before,
                "garbage": fuzzer.garbage, "answers": ack is not None and ack.result == M.MAV_RESULT_ACCEPTED,
                "alive": fleet.alive(), "kinds": dict(fuzzer.counts)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench_fuzz", description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=100_000, help="datagrams (default: %(default)s)")
    ap.add_argument("--speedup", type=float, default=10, help="agent --speedup (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="fuzz seed (default: %(default)s)")
    a = ap.parse_args(argv)
    print(f"== bench_fuzz: {a.count} hostile datagrams against a hovering agent (--speedup {a.speedup:g}) ==")
    r = run(a.count, a.speedup, a.seed)
    print(f"kinds: {r['kinds']}")
    print(f"rate: {r['sent'] / r['wall']:.0f} datagrams/s ({r['sent']} in {r['wall']:.1f} s wall)")
    print(f"moved: at most {r['worst'] * 1000:.1f} mm, {r['final'] * 1000:.1f} mm at the end "
          f"(target <= {MAX_MOVE_M * 1000:.0f} mm: ratio {r['worst'] / MAX_MOVE_M:.3f})")
    verdict = "exact" if r["counted"] == r["garbage"] else "MISMATCH"
    print(f"STAT_BADPKT: +{r['counted']} for {r['garbage']} malformed ({verdict})")
    print(f"after: alive {r['alive']}, answers a command {r['answers']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
