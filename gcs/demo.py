"""`quadswarm demo` (= `make demo`): the thesis's section 6.4 experiment, both methods.

For each method it starts a leader and three followers as `quadswarm agent` processes at
the thesis's initial positions (on the ground under them; each takes off to its own
altitude), flies the formation service in-process (circle R = 1.5 m; leader path
(1,0,2) -> (2,0,2) -> ... -> (5,0,2), altitude 2 m, with a dwell at each waypoint) faster
than real time, then stops the agents. It prints tables 6.1 and 6.2 side by side with the
thesis's values, both methods' convergence times and the followers' settle times, and
writes the run CSVs, the plots and the tables into --out-dir.

Positions are the thesis's (x, y, z) with z as altitude; in NED that is (x, y, -z).
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from quadswarm.ports import free_port_block

from . import tables
from .service import Config, FormationService

LEADER = (1.0, 0.0, 2.0)
FOLLOWERS = {
    "geometric": [(0.4, 1.3, 2.4), (0.4, -1.3, 2.4), (2.3, 0.0, 1.3)],
    "potential": [(0.5, -1.4, 2.0), (0.1, 1.2, 2.0), (2.5, 0.2, 2.0)],
}
# the thesis's 3-D potential-field case (section 5.4.2): followers start at different altitudes
FOLLOWERS_PF3D = [(2.2, 0.8, 1.8), (-0.3, 0.7, 2.1), (1.0, -1.5, 1.7)]
PITCH_DEG = {"geometric": -30.0, "potential": 0.0}
PATH_NED = np.array([(x, 0.0, -2.0) for x in (1, 2, 3, 4, 5)], dtype=float)


def start_agents(positions_alt, base_port: int, speedup: float, extra=()):
    """One `quadswarm agent` per position (x, y, altitude): sysid 1.. on base_port..; on the ground."""
    procs = []
    for k, (x, y, _alt) in enumerate(positions_alt, 1):
        cmd = [sys.executable, "-m", "quadswarm", "agent", "--sysid", str(k), "--base-port", str(base_port),
               f"--start={x},{y},0", "--speedup", f"{speedup:g}", "--out", "none", *extra]
        procs.append(subprocess.Popen(cmd, stdin=subprocess.DEVNULL))
    return procs


def stop_agents(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def initial_positions(method: str, pf_mode: str = "2d"):
    """Leader then followers, (x, y, altitude) as the thesis gives them."""
    if method == "potential" and pf_mode == "3d":
        return [LEADER] + FOLLOWERS_PF3D
    return [LEADER] + FOLLOWERS[method]


def scenario_config(method: str, base_port: int, speedup: float, dwell_first: float, dwell: float,
                    record: str | None, quiet: bool = True, pf_mode: str = "2d", **over) -> Config:
    pos = initial_positions(method, pf_mode)
    cfg = Config(count=len(pos), base_port=base_port, method=method, shape="circle", size=1.5,
                 pitch=math.radians(PITCH_DEG[method]), k_att=5.0, k_rep=30.0, k_damp=0.2,
                 d_safe=1.0, waypoints=PATH_NED.copy(), dwell=[dwell_first] + [dwell] * (len(PATH_NED) - 1),
                 max_speed=0.5, max_accel=0.5, max_jerk=1.0,
                 takeoff_alt={k: p[2] for k, p in enumerate(pos, 1)}, record=record, speedup_hint=speedup,
                 start_timeout=60.0, quiet=quiet, max_wall=300.0, converge_band=0.01, pf_mode=pf_mode)
    for k, v in over.items():
        setattr(cfg, k, v)
    return cfg


def fly(method: str, speedup: float, dwell_first: float, dwell: float, out_dir: str | None, base_port=None,
        quiet=True, log=print, pf_mode="2d", **over):
    """Spawn the agents, fly the scenario with `method`, stop them; returns the service Result."""
    base = base_port or free_port_block(4)
    pos = initial_positions(method, pf_mode)
    procs = start_agents(pos, base, speedup)
    rec = os.path.join(out_dir, f"run_{method}.csv") if out_dir else None
    try:
        cfg = scenario_config(method, base, speedup, dwell_first, dwell, rec, quiet, pf_mode, **over)
        t = time.monotonic()
        svc = FormationService(cfg)
        stop = threading.Event()

        def watchdog():   # an agent that dies ends the run at once (instead of waiting for it)
            while not stop.wait(0.2):
                dead = [k for k, p in enumerate(procs, 1) if p.poll() is not None]
                if dead:
                    svc.log(f"agent {dead[0]} exited with code {procs[dead[0] - 1].returncode}")
                    svc._stop = True
                    return

        th = threading.Thread(target=watchdog, daemon=True)
        th.start()
        try:
            res = svc.run()
        finally:
            stop.set()
        if any(p.poll() is not None for p in procs):
            raise RuntimeError(f"[{method}] an agent process died: " + "; ".join(res.events[-3:]))
        log(f"[{method}] flew {res.record.times()[-1] if res.record.ticks else 0:.1f} s of sim time in "
            f"{time.monotonic() - t:.1f} s wall (speedup {speedup:g})")
    finally:
        stop_agents(procs)
    return res


def main(argv=None) -> int:
    from quadswarm.cli import Parser, usage_error
    p = Parser(prog="quadswarm demo", description="The thesis's section 6.4 scenario with both formation methods.")
    p.add_argument("--out-dir", default="out", help="where the CSVs, plots and tables go (default out)")
    p.add_argument("--speedup", type=float, default=10.0, help="sim speed (default 10x real time)")
    p.add_argument("--dwell-first", type=float, default=15.0, help="s at the first waypoint (convergence)")
    p.add_argument("--dwell", type=float, default=12.0, help="s at each later waypoint")
    p.add_argument("--method", choices=["both", "geometric", "potential"], default="both")
    p.add_argument("--pf-mode", choices=["2d", "3d"], default="2d",
                   help="potential field at a common altitude (2d, the thesis's comparison) or in 3-D "
                        "(from the thesis's 3-D initial positions)")
    p.add_argument("--base-port", type=int, default=None, help="first agent port (default: a free block)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--verbose", action="store_true", help="print the service's log")
    try:
        a = p.parse_args(argv)
    except SystemExit as exc:          # --help (0) or a flag error already printed (2)
        return int(exc.code or 0)
    if not (math.isfinite(a.speedup) and 0.1 <= a.speedup <= 100):
        return usage_error(p.prog, "--speedup must be in 0.1..100")
    if not (a.dwell_first >= 2 and a.dwell >= 2 and math.isfinite(a.dwell_first + a.dwell)):
        return usage_error(p.prog, "dwell times must be at least 2 s")
    try:
        os.makedirs(a.out_dir, exist_ok=True)
    except OSError as exc:
        return usage_error(p.prog, f"cannot create {a.out_dir}: {exc}")
    t_start = time.monotonic()
    methods = ["geometric", "potential"] if a.method == "both" else [a.method]
    results = {}
    for m in methods:
        try:
            results[m] = fly(m, a.speedup, a.dwell_first, a.dwell, a.out_dir, a.base_port, quiet=not a.verbose,
                             pf_mode=a.pf_mode)
        except RuntimeError as exc:
            print(f"demo: {exc}", file=sys.stderr)
            return 1
        if not results[m].rows:
            print(f"demo: the {m} run reached no waypoint (see the log above; --verbose)", file=sys.stderr)
            return 1
    rows = {m: r.rows for m, r in results.items()}
    conv = {m: r.convergence for m, r in results.items()}
    text = [tables.format_comparison(rows, conv, "all R_i and d_ij within 1 cm of the shape")]
    for m, r in results.items():
        text.append(f"{m}: " + tables.format_settle(r.settle, 0.05,
                                                    "settle time to the slot" if m == "geometric"
                                                    else "settle time to the shape"))
    for m, r in results.items():
        worst = [max(st.values()) if st and all(math.isfinite(v) for v in st.values()) else math.nan
                 for st in r.leg_settle]
        text.append(f"{m}: shape back within 1 cm after each leg (slowest follower, s after the leader's "
                    "planned arrival): " + ", ".join("never" if not math.isfinite(w) else f"{w:.2f}" for w in worst))
    if len(results) == 2:
        g, q = conv["geometric"], conv["potential"]
        if math.isfinite(g) and math.isfinite(q):
            text.append(f"geometric converges {'faster' if g < q else 'SLOWER'} than the potential field "
                        f"({g:.2f} s vs {q:.2f} s), as the thesis claims" if g < q else
                        f"geometric did not converge faster ({g:.2f} s vs {q:.2f} s)")
    out = "\n".join(text) + "\n"
    print(out)
    with open(os.path.join(a.out_dir, "tables.txt"), "w", encoding="utf-8") as fh:
        fh.write(out)
    if not a.no_plots:
        from .plot import plot_compare, plot_run
        for m in methods:
            files = plot_run(os.path.join(a.out_dir, f"run_{m}.csv"), a.out_dir, f"{m} method:")
            print(f"plots ({m}): " + ", ".join(files))
        if len(methods) == 2:
            files = plot_compare({m: os.path.join(a.out_dir, f"run_{m}.csv") for m in methods}, a.out_dir)
            print("plots (figures 6.25-6.36, both methods): " + ", ".join(files))
    print(f"demo finished in {time.monotonic() - t_start:.1f} s wall")
    return 0
