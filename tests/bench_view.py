"""Benchmark: the live view's server CPU with 250 vehicles (`python -m tests.bench_view`).

The view (gcs.view.LiveView) is driven in this process as the service drives it: a pass of the loop
every 5 ms wall (the service's pass_gap), each with a new synthetic FleetSnapshot of 250 vehicles
(a leader and 249 followers on a grid, moving) and the service's real Recorder ticking at 20 Hz of
sim time, so a frame holds everything a real one does (positions, slots, R_i, nearest d_ij, slot
errors, the closest pair). One SSE client, a separate process, reads every frame the server sends.

Measured over the window: the CPU of the view's threads (frame builder, HTTP server, the SSE
connection; read per thread from /proc, so neither the synthetic driver nor the client counts)
plus the time the loop spends in LiveView.tick, as a share of one core. Target <= 10 %.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np

from quadswarm.gcs.fleet import FleetIndex, FleetSnapshot
from quadswarm.gcs.plan import PathPlan, PlanConfig
from quadswarm.gcs.record import Recorder
from quadswarm.gcs.slots import Formation, ShapeConfig
from quadswarm.gcs.view.observer import VIEW_HZ, LiveView

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGET = 0.10           # issue 11: at most 10 % of a core
PASS_S = 0.005          # wall s between the service loop's passes
SPEEDUP = 1.0
GUIDED = 4

CLIENT = r"""
import sys, time, urllib.request
r = urllib.request.urlopen(sys.argv[1] + "events")
n = size = 0
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    line = r.readline()
    if not line:
        break
    if line.startswith(b"data:"):
        n += 1
        size += len(line)
print(n, size)
"""


class _Setpoints:
    def sp_pos_ned(self, sysid):
        return np.full(3, np.nan)


class SyntheticService:
    """What the view and the Recorder read of a FormationService: `count` vehicles, a leader flying a
    10 m leg and the others holding their slots of a grid behind it, each wobbling by up to 0.2 m."""

    def __init__(self, count: int):
        self.sysids = tuple(range(1, count + 1))
        self.index = FleetIndex(self.sysids)
        self.t0 = 0.0
        self.setpoints = _Setpoints()
        self.links = {s: SimpleNamespace(battery_remaining=80) for s in self.sysids}     # VehicleLink's
        self.recorder = Recorder(1 / 20, slot_errors=True)
        start = np.array([0.0, 0.0, -3.0])
        self.plan = PathPlan(PlanConfig(np.array([start, [10.0, 0.0, -3.0]])), 0.0, start, 0.0, log=lambda _: None)
        # each vehicle's place relative to the leader: its slot (the assignment is made on these places)
        shape = ShapeConfig("grid", 2.5)
        self.offset = np.vstack([np.zeros(3), shape.spec(count - 1).targets(np.zeros(3), 0.0)])
        self.formation = Formation.assign(shape, self.sysids[1:], 0.0, self.snapshot(0.0),
                                          self.plan.sample(0.0, self.snapshot(0.0)))
        self.recorder.start(self)

    def snapshot(self, t: float) -> FleetSnapshot:
        n = len(self.sysids)
        wobble = 0.2 * np.sin(t + np.arange(n))[:, None] * np.array([1.0, 1.0, 0.1])
        pos = self.plan.path.sample(t).pos_ned + self.offset + wobble
        return FleetSnapshot(t, 1, self.index, np.ones(n, bool), pos, np.zeros((n, 3)), np.zeros(n),
                             np.full(n, GUIDED), np.ones(n, bool), np.ones(n, bool), np.ones(n, bool), np.full(n, t))


def _thread_cpu(tids) -> float:
    """CPU s (user + system) of these threads of this process, from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:          # the thread ended
            continue
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def run(count: int = 250, seconds: float = 10.0) -> dict:
    svc = SyntheticService(count)
    view = LiveView(("127.0.0.1", 0), out=open(os.devnull, "w"))
    client = subprocess.Popen([sys.executable, "-c", CLIENT, view.server.url, str(seconds + 2.0)], cwd=REPO,
                              stdout=subprocess.PIPE, text=True)
    main_tid = threading.get_native_id()
    try:
        t_sim, wall0 = 0.0, time.monotonic()
        tick_s = 0.0
        cpu0 = None
        while time.monotonic() - wall0 < seconds + 1.0:
            if cpu0 is None and time.monotonic() - wall0 >= 1.0:    # the first second: the client connects
                tids = [int(t) for t in os.listdir("/proc/self/task") if int(t) != main_tid]
                cpu0, w0, tick_s, built0 = _thread_cpu(tids), time.monotonic(), 0.0, view.frames_built
            t_sim += PASS_S * SPEEDUP
            fleet = svc.snapshot(t_sim)
            svc.recorder.tick(t_sim, fleet, svc)
            c = time.perf_counter()
            view.tick(t_sim, fleet, svc)
            tick_s += time.perf_counter() - c
            time.sleep(PASS_S)
        # the threads' ids again: the SSE connection's thread was started after the first listing
        tids = [int(t) for t in os.listdir("/proc/self/task") if int(t) != main_tid]
        wall = time.monotonic() - w0
        cpu = _thread_cpu(tids) - cpu0
        built = view.frames_built - built0
    finally:
        view.finish(svc)
        out, _ = client.communicate(timeout=30)
    frames, size = (int(x) for x in out.split())
    return {"vehicles": count, "wall_s": wall, "share": (cpu + tick_s) / wall, "tick_us": 1e6 * tick_s / (wall / PASS_S),
            "built_hz": built / wall, "frames": frames, "kb_per_frame": size / max(frames, 1) / 1024}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tests.bench_view")
    ap.add_argument("--count", type=int, default=250)
    ap.add_argument("--seconds", type=float, default=10.0, help="wall s measured")
    a = ap.parse_args(argv)
    r = run(a.count, a.seconds)
    print(f"live view, {r['vehicles']} vehicles, frames at {VIEW_HZ:g} Hz, one SSE client, {r['wall_s']:.1f} s")
    print(f"  view CPU share of one core: {r['share'] * 100:5.1f} %   target <= 10 %   ratio {r['share'] / TARGET:.2f}")
    print(f"  frames built {r['built_hz']:.1f}/s, {r['frames']} sent to the client ({r['kb_per_frame']:.1f} kB each); "
          f"LiveView.tick {r['tick_us']:.2f} us a pass")
    return 0


if __name__ == "__main__":
    sys.exit(main())
