"""Soak: a swarm in formation for a long sim time, with shape changes, followers killed and restarted,
and the formation service killed and started again. `make bench` runs a short version; the issue's run:

    python -m tests.bench_soak --agents 50 --sim-minutes 30 --speedup 1

(paced at real time, the agents at the service's priority, not in lockstep; `--lockstep` and `--nice N` are
there for a machine too small for the swarm.)

What it does, on one sim clock (the spawn's board, `spawn --board FILE`): `spawn --restart` flies the
agents; a `quadswarm gcs` holds them in a shape; every --phase-minutes the service is stopped and a new
one started with the next shape (it takes the flying swarm over, no new take-off), once by SIGKILL; every
shape has its neighbours SPACING_M apart;
every --kill-minutes a follower is SIGKILLed (spawn restarts it on the ground, the service gives it a
slot again). It reports: crashes (agent deaths it did not cause, service deaths it did not cause), the
link losses the services logged other than those of a killed follower within LOSS_AFTER_KILL_S of its kill,
resident memory of the agents (mean, from /proc) and of the service at the start and at the end, the
minimum separation over the run (ground truth from the board, between airborne vehicles; with the pair and
the event it followed) and the longest
re-form time: sim seconds from each event until the swarm, having moved, has every airborne vehicle slower
than 5 cm/s for 1 s (an event after which nothing moves within 30 s counts as 30 s). A re-form covers
the whole cycle: after a kill, the n - 1 shape, spawn's restart, the take-off and the rejoin. Events are at
least EVENT_GAP_S apart; one that has not settled when the next comes is named, with the fastest vehicle.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import psutil

from quadswarm.board import Board
from tests.agentproc import REPO, agent_cmd, free_port_block, stop_process

SHAPES = ("circle", "grid", "v", "polygon", "line", "wedge")
STILL_MPS, STILL_S, AIRBORNE_M = 0.05, 1.0, 0.5
# sim s at least between two events, so each re-form is seen to its end (a kill due with a shape change waits)
EVENT_GAP_S = 45.0
# wall s a SIGTERMed service has to finish (its report and CSV: a 50-vehicle one on a loaded machine takes >10 s)
SERVICE_STOP_S = 120.0
LOSS_AFTER_KILL_S = 30.0   # sim s after a kill in which that follower's loss is the kill's, not a fault
SPACING_M = 1.5     # neighbour spacing of every shape: AVD_DIST (1 m) + room, and CAPT's 2 sqrt(2) x 0.5 m


def shape_size(shape: str, followers: int) -> float:
    """--size that puts neighbouring slots SPACING_M apart: a radius for the circle, a spacing for the rest
    (make_shape's meaning of size). One size for all shapes would make a 49-follower line 9.5 m apart."""
    if shape == "circle":
        return max(2.0, SPACING_M * followers / (2 * np.pi))
    return SPACING_M


def rss_mb(pid: int) -> float:
    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except psutil.NoSuchProcess:
        return float("nan")


def service(count, base, shape, speedup, log_path, record=False):
    """A `quadswarm gcs` holding `shape`, its log in log_path; with `record` its CSV beside it."""
    rec = [f"--record={log_path[:-4]}.csv"] if record else []
    with open(log_path, "w") as log:
        return subprocess.Popen(agent_cmd("gcs", f"--count={count}", f"--base-port={base}", f"--shape={shape}",
                                          f"--size={shape_size(shape, count - 1):g}", "--duration=0",
                                          "--on-exit=hold", f"--speedup-hint={speedup}", *rec),
                                cwd=REPO, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.PIPE, text=True)


def spurious_losses(logs, kills) -> list[str]:
    """The services' "vehicle K: lost (sim T s" lines but those of a follower killed LOSS_AFTER_KILL_S before."""
    out = []
    for path in logs:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                m = re.search(r"vehicle (\d+): lost \(sim ([\d.]+) s", line)
                if m and not any(k == int(m[1]) and 0 <= float(m[2]) - t <= LOSS_AFTER_KILL_S for t, k in kills):
                    out.append(f"{os.path.basename(path)}: {line.strip()}")
    return out


class Watch:
    """Ground truth from the board: minimum separation between airborne vehicles, and stillness."""

    def __init__(self, board: Board, trace: bool = False):
        self.board = board
        self.min_sep = np.inf
        self.closest = ""           # the pair that came within min_sep
        self.closest_t = 0.0
        self.still_since = None
        self.moved = False          # something moved since the last event (a re-form has begun)
        self.fastest = None         # (sysid, m/s) of the fastest airborne vehicle at the last sample
        self.trace = [] if trace else None     # (t, pos_ned (count, 3) m, live (count,)) per sample

    def sample(self) -> float:
        s = self.board.slots
        live = self.board.live(2.0)
        t = float(s["t"][live].max()) if live.any() else 0.0
        pos, vel = s["pos_ned"][live], s["vel_ned"][live]
        if self.trace is not None:
            self.trace.append((t, s["pos_ned"].copy(), live))
        up = -pos[:, 2] > AIRBORNE_M
        ids = np.flatnonzero(live)[up] + 1
        if up.sum() >= 2:
            p = pos[up]
            d = np.linalg.norm(p[:, None] - p[None], axis=2)
            d[np.diag_indices_from(d)] = np.inf
            if d.min() < self.min_sep:
                i, j = np.unravel_index(np.argmin(d), d.shape)
                self.min_sep = float(d[i, j])
                self.closest, self.closest_t = f"sysids {ids[i]} and {ids[j]}", t
        speed = np.linalg.norm(vel[up], axis=1)
        moving = speed.max() if up.any() else 0.0
        self.fastest = (int(ids[speed.argmax()]), float(moving)) if up.any() else None
        if moving >= STILL_MPS:
            self.still_since, self.moved = None, True
        elif self.still_since is None:
            self.still_since = t
        return t

    def event(self) -> None:
        self.still_since, self.moved = None, False

    def settled(self, t: float, since: float) -> bool:
        """Moved since the event and still again for STILL_S (or never moved within 30 s sim)."""
        if not self.moved:
            return t - since > 30.0
        return self.still_since is not None and t - self.still_since >= STILL_S


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=12)
    ap.add_argument("--sim-minutes", type=float, default=6.0)
    ap.add_argument("--phase-minutes", type=float, default=2.0)
    ap.add_argument("--kill-minutes", type=float, default=1.5)
    ap.add_argument("--speedup", type=float, default=3.0)
    ap.add_argument("--lockstep", action="store_true",
                    help="spawn --lockstep: no agent runs past the slowest (a machine too small for the swarm slows it "
                         "down instead of starving some agents into silence)")
    ap.add_argument("--trace", help="npz of the board at every sample (t, pos_ned, live) and the events, to replay "
                                    "a close pair")
    ap.add_argument("--record-dir", help="each service's --record CSV and log there, phase<k>.csv / .log "
                                         "(the SIGKILLed one's CSV is never written)")
    ap.add_argument("--nice", type=int, default=0, help="run the agents at this nice value (0: the service's priority)")
    a = ap.parse_args(argv)
    logs = []

    def log_path(k):
        logs.append(os.path.join(a.record_dir or d, f"phase{k}.log"))
        return logs[-1]

    n = a.agents
    base = free_port_block(n)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "soak.board")
        cmd = agent_cmd("spawn", f"--count={n}", f"--base-port={base}", f"--speedup={a.speedup:g}", "--layout=grid",
                        "--spacing=3", "--restart", "--max-restarts=100", *(["--lockstep"] if a.lockstep else []),
                        "--quiet", f"--board={path}", "--out=none",
                        f"--router=tcp/127.0.0.1:{free_port_block(1, socket.SOCK_STREAM)}")
        swarm = subprocess.Popen(["nice", "-n", str(a.nice), *cmd],
                                 cwd=REPO, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        svc = None
        try:
            deadline = time.monotonic() + 60
            while not os.path.exists(path) and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(1.0)
            board = Board.open(path)
            watch = Watch(board, trace=bool(a.trace))
            svc = service(n, base, SHAPES[0], a.speedup, log_path(0), bool(a.record_dir))
            rss0, svc_rss0 = None, None
            phase, kills, events, killed = 0, 0, [], []
            t_end = a.sim_minutes * 60.0
            t = watch.sample()
            t_start = t
            next_phase, next_kill = t + a.phase_minutes * 60, t + a.kill_minutes * 60
            reform, pending, timeline, unsettled = [], None, [(t, "take-off")], []
            while t - t_start < t_end:
                time.sleep(0.05)
                t = watch.sample()
                if svc.poll() is not None:
                    events.append(f"service died unasked at sim {t:.0f} s: {svc.stderr.read()[-300:]}")
                    svc = service(n, base, SHAPES[phase % len(SHAPES)], a.speedup, log_path(f"{phase}b"),
                                  bool(a.record_dir))
                if rss0 is None and t - t_start > 60:
                    rss0 = np.nanmean([rss_mb(int(p)) for p in board.slots["pid"] if p])
                    svc_rss0 = rss_mb(svc.pid)
                if pending is not None and watch.settled(t, pending[1]):
                    reform.append((pending[0], t - pending[1] - STILL_S))
                    pending = None
                if pending is not None and (t >= next_phase or t >= next_kill):
                    fast = watch.fastest
                    unsettled.append(pending[0] + (f" (sysid {fast[0]} at {fast[1]:.2f} m/s)" if fast else ""))
                if t >= next_phase:
                    phase += 1
                    sig = signal.SIGKILL if phase == 2 else signal.SIGTERM
                    stop_process(svc, sig, SERVICE_STOP_S)
                    svc = service(n, base, SHAPES[phase % len(SHAPES)], a.speedup, log_path(phase), bool(a.record_dir))
                    pending, next_phase = (f"shape {SHAPES[phase % len(SHAPES)]}"
                                           + (" after a SIGKILLed service" if sig == signal.SIGKILL else ""), t), \
                        t + a.phase_minutes * 60
                    watch.event()
                    timeline.append((t, pending[0]))
                    next_kill = max(next_kill, t + EVENT_GAP_S)
                elif t >= next_kill:
                    k = 2 + kills % (n - 1)
                    pid = int(board.slots["pid"][k - 1])
                    os.kill(pid, signal.SIGKILL)
                    killed.append((t, k))
                    kills += 1
                    pending, next_kill = (f"follower {k} killed", t), t + a.kill_minutes * 60
                    watch.event()
                    timeline.append((t, pending[0]))
                    next_phase = max(next_phase, t + EVENT_GAP_S)
            rss1 = np.nanmean([rss_mb(int(p)) for p in board.slots["pid"] if p])
            svc_rss1 = rss_mb(svc.pid)
        finally:
            if svc is not None:
                stop_process(svc, timeout=SERVICE_STOP_S)
            stop_process(swarm)
        lost = spurious_losses(logs, killed)
        log = swarm.stderr.read()
        deaths = [line for line in log.splitlines() if " died" in line]
        restarts = sum("restarted:" in line for line in log.splitlines())
        unasked = [line for line in deaths if "SIGKILL" not in line]
    if a.trace:
        ts, pos, live = zip(*watch.trace)
        np.savez_compressed(a.trace, t=np.array(ts), pos_ned=np.array(pos), live=np.array(live),
                            event_t=np.array([e[0] for e in timeline]), event=np.array([e[1] for e in timeline]))
    print(f"soak: {n} agents, {a.sim_minutes:g} sim min at {a.speedup:g}x, {phase} service restarts (one SIGKILL), "
          f"{kills} followers killed and {restarts} restarted by spawn")
    print(f"  crashes: {len(unasked)} agent deaths not caused by the soak, {sum('unasked' in e for e in events)} "
          "service deaths" + ("".join("\n    " + x for x in unasked + events)))
    print(f"  link losses but the killed followers': {len(lost)}" + "".join("\n    " + x for x in lost[:10]))
    print(f"  memory: agents {rss0:.1f} -> {rss1:.1f} MB RSS each (mean); service {svc_rss0:.1f} -> {svc_rss1:.1f} MB")
    before = max((e for e in timeline if e[0] <= watch.closest_t), default=timeline[0])
    print(f"  minimum separation between airborne vehicles: {watch.min_sep:.2f} m (floor 0.5 m: ratio "
          f"{watch.min_sep / 0.5:.2f}), {watch.closest}, {watch.closest_t - before[0]:.1f} s sim after {before[1]}")
    worst = max(reform, key=lambda r: r[1]) if reform else ("none settled", float("nan"))
    print(f"  re-form (still within {STILL_MPS * 100:.0f} cm/s): {len(reform)} of {phase + kills} events settled; "
          f"longest {worst[1]:.1f} s sim ({worst[0]})"
          + (f"; not settled before the next event: {', '.join(unsettled)}" if unsettled else ""))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
