"""Benchmark: the formation service flying 100 vehicles at 20 Hz (`python -m tests.bench_gcs`).

Measures, over the formation flight only (bring-up excluded), at real time:
  - the service's CPU share of one core (target < 25 %),
  - the age of the position each setpoint was computed from: wall time from the position's
    arrival to the setpoint leaving (target p99 < 20 ms).
The vehicles are the stand-in fleet (quadswarm.testing.fakefleet, one separate process, MAVLink over UDP
with the agent's default telemetry streams), so the numbers are the service's own cost; 100
real agents at real time would need more than this machine's two cores.
Prints each measurement with its ratio to the target (< 1 is within target).
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time

import numpy as np

from quadswarm.gcs.bringup import BringupConfig
from quadswarm.gcs.hub import LinkConfig
from quadswarm.gcs.law_avoid import AvoidConfig
from quadswarm.gcs.laws import LawConfig
from quadswarm.gcs.observer import Observer
from quadswarm.gcs.plan import PlanConfig
from quadswarm.gcs.service import Config, FormationService, RunConfig
from quadswarm.gcs.setpoints import OutputConfig
from quadswarm.gcs.slots import ShapeConfig
from quadswarm.ports import free_port_block

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class _Timer(Observer):
    """CPU and wall time of the formation flight alone (from the start to the end of the loop)."""

    cpu0 = None

    def start(self, svc):
        self.cpu0, self.wall0 = _cpu(), time.monotonic()
        self.ages0 = len(svc.setpoints.ages)

    def finish(self, svc):
        self.cpu1, self.wall1 = _cpu(), time.monotonic()


def _cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _start_fleet(count, base, speedup, real):
    if not real:
        return [subprocess.Popen([sys.executable, "-m", "quadswarm.testing.fakefleet", "--count", str(count), "--base-port",
                                  str(base), "--speedup", str(speedup), "--grid", "2.5"], cwd=REPO)]
    side = int(np.ceil(np.sqrt(count)))
    return [subprocess.Popen([sys.executable, "-m", "quadswarm", "agent", "--zenoh-connect", "none", "--sysid", str(k), "--base-port", str(base),
                              "--speedup", str(speedup), "--out", "none",
                              f"--start={2.5 * ((k - 1) // side)},{2.5 * ((k - 1) % side)},0"],
                             cwd=REPO, stdin=subprocess.DEVNULL) for k in range(1, count + 1)]


def run(count=100, rate=20.0, seconds=30.0, method="geometric", speedup=1.0, real=False):
    base = free_port_block(count)
    procs = _start_fleet(count, base, speedup, real)
    try:
        time.sleep(1.0)
        wps = np.array([[0, 0, -5], [10, 0, -5], [10, 10, -5]], float)
        cfg = Config(links=LinkConfig(count=count, base_port=base, speedup_hint=speedup),
                     bringup=BringupConfig(takeoff_alt=5.0, start_timeout=60), shape=ShapeConfig("grid", size=2.5),
                     law=LawConfig(method, avoid=AvoidConfig(d_safe=1.0)),
                     plan=PlanConfig(waypoints=wps, dwell=[5.0], max_speed=1.0), output=OutputConfig(rate),
                     run=RunConfig(duration=seconds, max_wall=seconds / speedup + 120, quiet=True))
        timer = _Timer()
        svc = FormationService(cfg, observers=[timer])
        res = svc.run()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)
    if timer.cpu0 is None:
        raise RuntimeError("the formation never started: " + "; ".join(res.events[-5:]))
    wall = timer.wall1 - timer.wall0
    share = (timer.cpu1 - timer.cpu0) / wall
    ages = np.array(res.setpoint_ages[timer.ages0:]) * 1000.0
    n_sp = sum(v.setpoints_sent for v in svc.links.values())
    return {"vehicles": len(svc.links), "followers": len(res.followers), "wall_s": wall,
            "cpu_share": share, "age_p50_ms": float(np.percentile(ages, 50)), "age_p99_ms": float(np.percentile(ages, 99)),
            "setpoints_per_s": n_sp / max(wall, 1e-9) if wall else 0.0, "msgs_in": svc.hub.msgs_in}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tests.bench_gcs")
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--seconds", type=float, default=30.0, help="sim seconds of formation flight measured")
    ap.add_argument("--method", choices=["geometric", "potential"], default="geometric")
    ap.add_argument("--real", action="store_true", help="fly real `quadswarm agent` processes (keep --count small)")
    a = ap.parse_args(argv)
    r = run(a.count, a.rate, a.seconds, a.method, real=a.real)
    print(f"formation service, {r['vehicles']} {'real agents' if a.real else 'stand-in vehicles'} "
          f"({r['followers']} followers, {a.method}), "
          f"{a.rate:g} Hz, {r['wall_s']:.1f} s of flight at real time")
    print(f"  CPU share of one core: {r['cpu_share'] * 100:6.1f} %   target < 25 %   ratio {r['cpu_share'] / 0.25:.2f}")
    print(f"  position age p99:      {r['age_p99_ms']:6.2f} ms  target < 20 ms  ratio {r['age_p99_ms'] / 20:.2f}"
          f"   (p50 {r['age_p50_ms']:.2f} ms)")
    print(f"  setpoints sent: {r['setpoints_per_s']:.0f}/s; telemetry messages parsed: {r['msgs_in']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
