"""quadswarm beside a real ArduCopter SITL, in the same run: `python -m tests.bench_peer [--quick] [--repeat N]`.

Both vehicles are flown and measured the same way, over MAVLink with pymavlink (tests/step_response.py):

1. the GUIDED step of issue 10 from a 3 m hover: position (1 m N, 2 m E) and velocity (1, 2) m/s;
   settling into 2 % of the step, overshoot, peak tilt, altitude deviation, on the vehicle's sim
   clock (time_boot_ms) from the first setpoint; --repeat N flies the position step N times (there
   and back) and gives the median;
2. CPU per vehicle at real time (--speedup 1), idle on the ground (ready to arm) and hovering at 3 m:
   the process's CPU seconds over a wall window, each with one ground station connected (heartbeats,
   its default telemetry plus ATTITUDE and LOCAL_POSITION_NED at 25 Hz for the steps);
   and, over the hover window, how still it holds one position (the rms of its 1 s mean positions);
3. memory of that one process while hovering: RSS and USS (psutil);
4. flat out, one vehicle idle on the ground: sim seconds per wall second from time_boot_ms
   (quadswarm --speedup max; ArduCopter --speedup 1000, as fast as it can).

Every figure is printed for both and as the ratio quadswarm / ArduCopter. The ArduCopter binary is
$ARDUCOPTER_BIN or ../shared/peers/arducopter (tests/arducopter.py); without it the bench says so and
prints quadswarm's column alone. The machine is shared: the load average is printed with the table.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time

import numpy as np
import psutil

from quadswarm.ports import free_port_block
from tests.agentproc import REPO, agent_cmd, stop_process
from tests.arducopter import arducopter_binary, start_arducopters
from tests.step_response import TARGETS, MavVehicle

HOME = (-35.363261, 149.165230, 584.0, 0.0)      # ArduPilot's CMAC test field (sim_vehicle.py's default)


def cpu_percent(proc: psutil.Process, vehicle: MavVehicle, window: float) -> float:
    """% of one core the process used over `window` wall seconds (the ground station keeps receiving)."""
    t0 = proc.cpu_times()
    w0 = time.monotonic()
    while time.monotonic() - w0 < window:
        vehicle.pump(0.1)
    t1 = proc.cpu_times()
    return 100.0 * ((t1.user + t1.system) - (t0.user + t0.system)) / (time.monotonic() - w0)


def hover_wander_mm(track) -> float:
    """Horizontal wander of a vehicle holding one position, mm: the rms, about their mean, of the 1 s means of
    its reported position (what a dwell table averages), north and east combined. It bounds how still any
    ground station can hold a formation of such vehicles at rest."""
    a = np.array(track)
    if len(a) < 2:
        return math.nan
    sec = np.floor(a[:, 0] - a[0, 0]).astype(int)
    means = np.array([a[sec == k, 1:].mean(axis=0) for k in np.unique(sec)])
    return 1e3 * float(np.sqrt(((means - means.mean(axis=0)) ** 2).sum(axis=1).mean()))


def memory_mb(proc: psutil.Process) -> tuple[float, float]:
    full = proc.memory_full_info()
    return full.rss / 1e6, full.uss / 1e6


def fly(vehicle: MavVehicle, proc: psutil.Process, window: float, repeat: int) -> dict:
    """Idle CPU, hover, hover CPU and memory, then the steps."""
    out = {}
    vehicle.wait(lambda s: "HEARTBEAT" in s.last, 60, "heartbeat")
    vehicle.set_interval(vehicle.M.MAVLINK_MSG_ID_SYS_STATUS, 2.0)
    vehicle.wait(lambda s: s.armable(), 180, "pre-arm checks")
    out["cpu_idle"] = cpu_percent(proc, vehicle, window)
    vehicle.hover_at()
    track = []
    vehicle.on_message = lambda m: (track.append((m.time_boot_ms / 1e3, m.x, m.y))
                                    if m.get_type() == "LOCAL_POSITION_NED" else None)
    out["cpu_hover"] = cpu_percent(proc, vehicle, window)
    vehicle.on_message = None
    out["wander"] = hover_wander_mm(track)
    out["rss"], out["uss"] = memory_mb(proc)
    runs = []
    for k in range(repeat):
        runs.append(vehicle.fly_step("position", sign=1.0 if k % 2 == 0 else -1.0))
    out["position_runs"] = runs
    vehicle.wait_sim(2.0)
    out["velocity"] = vehicle.fly_step("velocity")
    return out


def median_figures(runs):
    from tests.step_response import StepFigures
    return StepFigures(*(statistics.median(getattr(r, f) for r in runs)
                         for f in ("settle_s", "overshoot", "tilt_deg", "alt_dev_m")))


def quadswarm_flight(window: float, repeat: int) -> dict:
    base = free_port_block(1)
    proc = subprocess.Popen(agent_cmd("agent", "--zenoh-connect", "none", "--speedup", "1", "--base-port", str(base),
                                      "--out", "none"), cwd=REPO, stdin=subprocess.DEVNULL)
    vehicle = MavVehicle(f"udpout:127.0.0.1:{base}")
    try:
        return fly(vehicle, psutil.Process(proc.pid), window, repeat)
    finally:
        vehicle.close()
        stop_process(proc)


def arducopter_flight(binary: str, window: float, repeat: int) -> dict:
    port = free_port_block(1)
    vehicle = MavVehicle(f"udpin:127.0.0.1:{port}")
    try:
        with start_arducopters(binary, [HOME], port, speedup=1) as procs:
            return fly(vehicle, psutil.Process(procs[0].pid), window, repeat)
    finally:
        vehicle.close()


def flat_out_rate(vehicle: MavVehicle, window: float) -> float:
    """Sim s per wall s over `window` wall seconds, from time_boot_ms."""
    vehicle.wait(lambda s: "HEARTBEAT" in s.last, 60, "heartbeat")
    vehicle.set_interval(vehicle.M.MAVLINK_MSG_ID_SYSTEM_TIME, 2.0)
    vehicle.wait(lambda s: s.t_boot > 1.0, 60, "sim time")
    vehicle.pump(0.5)
    s0, w0 = vehicle.t_boot, time.monotonic()
    while time.monotonic() - w0 < window:
        vehicle.pump(0.1)
    return (vehicle.t_boot - s0) / (time.monotonic() - w0)


def quadswarm_flat_out(window: float) -> float:
    base = free_port_block(1)
    proc = subprocess.Popen(agent_cmd("agent", "--zenoh-connect", "none", "--speedup", "max", "--base-port", str(base),
                                      "--out", "none"), cwd=REPO, stdin=subprocess.DEVNULL)
    vehicle = MavVehicle(f"udpout:127.0.0.1:{base}")
    try:
        return flat_out_rate(vehicle, window)
    finally:
        vehicle.close()
        stop_process(proc)


def arducopter_flat_out(binary: str, window: float) -> float:
    port = free_port_block(1)
    vehicle = MavVehicle(f"udpin:127.0.0.1:{port}")
    try:
        with start_arducopters(binary, [HOME], port, speedup=1000):
            return flat_out_rate(vehicle, window)
    finally:
        vehicle.close()


def _ratio(q: float, a: float | None) -> str:
    if a is None or not math.isfinite(q) or not math.isfinite(a):
        return "-"
    if a == 0.0:
        return "inf" if q else "1.00"
    return f"{q / a:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench_peer")
    ap.add_argument("--quick", action="store_true", help="shorter CPU and flat-out windows")
    ap.add_argument("--repeat", type=int, default=1, help="position steps per vehicle (median)")
    a = ap.parse_args(argv)
    window = 8.0 if a.quick else 20.0
    binary = arducopter_binary()
    print(f"== quadswarm beside ArduCopter SITL ({'quick' if a.quick else 'full'}, {a.repeat} position step(s) each; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores) ==", flush=True)
    q = quadswarm_flight(window, a.repeat)
    q["flat"] = quadswarm_flat_out(window)
    print("quadswarm measured", flush=True)
    ac = None
    if binary is None:
        print("no ArduCopter SITL binary (set ARDUCOPTER_BIN): quadswarm's column alone", flush=True)
    else:
        ac = arducopter_flight(binary, window, a.repeat)
        ac["flat"] = arducopter_flat_out(binary, window)
        print("ArduCopter measured", flush=True)

    rows = []

    def step_rows(label, qf, af):
        for name, key, fmt, scale in (("settling (2 %)", "settle_s", "{:.2f} s", 1.0),
                                      ("overshoot", "overshoot", "{:.2f} %", 100.0),
                                      ("peak tilt", "tilt_deg", "{:.1f} deg", 1.0),
                                      ("altitude deviation", "alt_dev_m", "{:.1f} cm", 100.0)):
            qv = getattr(qf, key)
            av = None if af is None else getattr(af, key)
            rows.append((f"{label}: {name}", fmt.format(scale * qv), "-" if av is None else fmt.format(scale * av),
                         _ratio(qv, av), fmt.format(scale * TARGETS[key])))
    step_rows("GUIDED (1, 2) m step", median_figures(q["position_runs"]),
              None if ac is None else median_figures(ac["position_runs"]))
    step_rows("GUIDED (1, 2) m/s step", q["velocity"], None if ac is None else ac["velocity"])
    for name, key, fmt in (("CPU per idle vehicle, real time", "cpu_idle", "{:.2f} % core"),
                           ("CPU per hovering vehicle, real time", "cpu_hover", "{:.2f} % core"),
                           ("hover wander, 1 s means, rms (horizontal)", "wander", "{:.2f} mm"),
                           ("memory RSS (one process, hovering)", "rss", "{:.1f} MB"),
                           ("memory USS (one process, hovering)", "uss", "{:.1f} MB"),
                           ("flat out, one vehicle (sim s / wall s)", "flat", "{:.0f}x")):
        rows.append((name, fmt.format(q[key]), "-" if ac is None else fmt.format(ac[key]),
                     _ratio(q[key], None if ac is None else ac[key]), ""))
    if a.repeat > 1:
        for who, res in (("quadswarm", q), ("ArduCopter", ac)):
            if res is not None:
                print(f"{who} position steps: " + "; ".join(r.row() for r in res["position_runs"]))
    print()
    w = max(len(r[0]) for r in rows)
    print(f"{'measure':<{w}}  {'quadswarm':>14}  {'ArduCopter':>14}  {'q / A':>6}  target (issue 10)")
    for r in rows:
        print(f"{r[0]:<{w}}  {r[1]:>14}  {r[2]:>14}  {r[3]:>6}  {r[4]}")
    print(f"(load average now {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
