"""`Swarm`: N real quadswarm agents on loopback for a test, started in one line and stopped on exit.

    from quadswarm.testing import Swarm

    with Swarm(count=4, speedup=10) as swarm:
        v = swarm[1]                    # v.url 'udpout:127.0.0.1:P' (pymavlink), v.mavsdk_url, v.pid
        ...                             # the code under test talks MAVLink to v.url
        swarm.wait_sim(5.0)             # five simulated seconds pass (never a wall-clock sleep)
        swarm.positions()[1]            # ground truth, swarm-frame NED (m), from the agent itself
        swarm.min_separation()          # closest approach of any two vehicles so far (m)

Every vehicle is a real agent process (`quadswarm agent`'s code, forked by `launcher`), on free
UDP ports (sysid K on base + K - 1), on a board of its swarm's (as a spawn's agents: they meet
there), whose host session publishes them in a Zenoh key space of their own (``--swarm`` unique per
Swarm) through a router of their own on a free TCP port, so swarms in parallel test workers never meet.
The agents also stream to the swarm's `Monitor` (an extra ``--out``), which is how the swarm
knows they heartbeat, and a `Truth` observer records their Zenoh states to ``truth.csv``.

Times: ``timeout`` arguments are wall seconds and only bound a wait that should end by itself;
what a test waits for is sim time (`wait_sim`, `wait_until`'s ``sim_s``), the agents' own clocks.
"""
from __future__ import annotations

import csv
import itertools
import math
import os
import secrets
import shutil
import signal
import socket
import tempfile
import threading
import time
from dataclasses import dataclass, field

import numpy as np    # the board (quadswarm.board) needs it anyway

from quadswarm.cli import parse_speedup
from quadswarm.ports import free_port_block
from quadswarm.signing import write_key_file
from quadswarm.board import Board
from quadswarm.sitl.neighbours import state_key
from quadswarm.sitl.epoch import SwarmEpoch

from . import launcher as _launcher
from .forkserver import STOP_GRACE_S
from .monitor import Monitor
from .truth import Truth

DEFAULT_WAKE_MS = 40.0       # as `quadswarm agent --wake-ms`
ZN_RATE_DEFAULT = 20.0       # Hz of sim time, the ZN_RATE parameter's default
LOG_TAIL_CHARS = 1500
_counter = itertools.count(1)


def _starts(layout, count: int) -> list[tuple[float, float, float]]:
    """Swarm(layout=[(N, E[, D]), ...]): one finite start per vehicle, D 0 when not given."""
    try:
        starts = [tuple(float(v) for v in s) for s in layout]
    except (TypeError, ValueError):
        raise ValueError(f"Swarm(layout=...) must be line, circle, grid, a file or (N, E[, D]) starts, "
                         f"got {layout!r}") from None
    if len(starts) != count or not all(len(s) in (2, 3) and all(map(math.isfinite, s)) for s in starts):
        raise ValueError(f"Swarm(layout=...) needs {count} finite (N, E[, D]) starts, got {layout!r}")
    return [s if len(s) == 3 else (*s, 0.0) for s in starts]


class SwarmError(RuntimeError):
    """A swarm could not start, or a vehicle did not come back (the message says which and why)."""


@dataclass
class Vehicle:
    """One vehicle of a Swarm. ``pid`` changes on `Swarm.restart`."""
    sysid: int
    port: int
    start_ned: tuple              # swarm frame, m
    zenoh_key: str                # quadswarm/<swarm>/agents/<sysid>/state
    pid: int = 0
    paused: bool = False
    _exits: dict = field(default_factory=dict, repr=False)

    @property
    def url(self) -> str:
        """pymavlink's form: ``mavutil.mavlink_connection(v.url)`` (it sends first; the agent answers)."""
        return f"udpout:127.0.0.1:{self.port}"

    @property
    def mavsdk_url(self) -> str:
        """MAVSDK's form: ``Mavsdk.add_any_connection(v.mavsdk_url)``."""
        return f"udpout://127.0.0.1:{self.port}"

    @property
    def exit(self) -> str | None:
        """How the current process ended ('killed by SIGKILL', 'exit code 1'), None while it runs."""
        return self._exits.get(self.pid)

    @property
    def alive(self) -> bool:
        return self.pid != 0 and self.exit is None


class Swarm:
    """A context manager over N agents; see the module docstring.

    count: vehicles, sysids 1..count. speedup: sim s per wall s (a number, or 'max'). layout: 'line'
    (east), 'circle', 'grid' or a file of 'N,E[,D]' lines, `spacing` m apart (as `quadswarm spawn`); or
    the starts themselves, one (N, E[, D]) per vehicle in sysid order (swarm NED, m).
    params: {NAME: value} loaded by every agent at boot (checked first: a bad one is a ValueError).
    lockstep: no agent advances past the slowest (`spawn --lockstep`'s shared-memory barrier); either way
    the swarm's agents share one epoch, so their sim times agree. service_lockstep (with lockstep): the
    agents stand at sim 0 until a formation service steps with them on `board.path` (`quadswarm gcs
    --lockstep`, or `RunConfig(lockstep=...)`; `formation_service` passes it on), up to 60 wall s, so a
    run's sim-time course does not depend on how loaded the machine is. out: extra --out targets
    ('udp:127.0.0.1:P') every agent streams to, for a ground station that listens (udpin) rather than
    sends first. workdir: where logs, parameter files and truth.csv go (default: a temporary directory,
    removed on a clean exit, kept after an error, which gets a note saying where).
    start_timeout: wall s to wait for every vehicle's first heartbeat and Zenoh state.
    signing_key: 32 bytes: every agent signs with it and refuses what is not signed with it (MAVLink 2
    signing); `signing_key_file` (in the workdir, 0600) holds it, and `formation_service` passes it on.
    """

    def __init__(self, count: int = 4, speedup: float | str = 10, layout: str = "line", params: dict | None = None,
                 lockstep: bool = False, *, spacing: float = 2.0, out=(), workdir: str | os.PathLike | None = None,
                 start_timeout: float = 30.0, wake_ms: float = DEFAULT_WAKE_MS, signing_key: bytes | None = None,
                 service_lockstep: bool = False):
        if not isinstance(count, int) or not 1 <= count <= 250:
            raise ValueError(f"Swarm(count=...) must be 1..250, got {count!r}")
        self.count = count
        try:
            self.speedup = parse_speedup(str(speedup))
        except ValueError:
            raise ValueError(f"Swarm(speedup=...) must be a positive number or 'max', got {speedup!r}") from None
        if not (math.isfinite(spacing) and 0.1 <= spacing <= 1000):
            raise ValueError(f"Swarm(spacing=...) must be 0.1..1000 m, got {spacing!r}")
        self.spacing = float(spacing)
        if isinstance(layout, (str, os.PathLike)):
            self.layout, self.starts = os.fspath(layout), None
        else:
            self.layout, self.starts = "line", _starts(layout, count)      # the plan still checks the rest
        if not (math.isfinite(wake_ms) and 2 <= wake_ms <= 1000):
            raise ValueError(f"Swarm(wake_ms=...) must be 2..1000 sim ms, got {wake_ms!r}")
        self.params = dict(params or {})
        if signing_key is not None and not (isinstance(signing_key, bytes) and len(signing_key) == 32):
            raise ValueError("Swarm(signing_key=...) must be 32 bytes (MAVLink 2 signing)")
        self.signing_key = signing_key
        self.signing_key_file: str | None = None    # in the workdir, 0600, given to every agent (and the service)
        self.lockstep = bool(lockstep)
        if service_lockstep and not self.lockstep:
            raise ValueError("Swarm(service_lockstep=True) needs lockstep=True (the service joins the agents' barrier)")
        self.service_lockstep = bool(service_lockstep)
        self.board: Board | None = None     # the agents' shared board (sim time, truth, liveness)
        self._epoch = None
        self.out = list(out)
        self.wake_ms = wake_ms
        self.start_timeout = start_timeout
        self.name = f"t{os.getpid()}-{next(_counter)}-{secrets.token_hex(3)}"
        self._workdir_arg = workdir
        self.workdir: str | None = None
        self.vehicles: list[Vehicle] = []
        self.router = ""                 # the swarm's Zenoh router endpoint, tcp/127.0.0.1:PORT
        self.base_port = 0
        self.monitor: Monitor | None = None
        self.truth: Truth | None = None
        self._launcher: _launcher.Launcher | None = None
        self._router_pid = self._host_pid = 0
        self._lock = threading.RLock()
        self._stopped = False

    # ------------------------------------------------------------------ start and stop
    def __enter__(self) -> Swarm:
        self.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.stop(keep_workdir=exc is not None)
        if exc is not None and self._workdir_arg is None:
            exc.add_note(f"quadswarm: the swarm's logs and truth.csv are kept in {self.workdir}")

    def start(self) -> Swarm:
        try:
            self._start()
        except BaseException:
            # a mistake found before anything ran leaves nothing worth keeping; an agent that died does
            self.stop(keep_workdir=self._router_pid != 0)
            raise
        return self

    def _start(self) -> None:
        self._launcher = launch = _launcher.shared()
        if self._workdir_arg is None:
            self.workdir = tempfile.mkdtemp(prefix=f"quadswarm-{self.name}-")
        else:
            self.workdir = os.fspath(self._workdir_arg)
            os.makedirs(self.workdir, exist_ok=True)
        positions = launch.request("plan", layout=self.layout, count=self.count, spacing=self.spacing,
                                   params=self.params, outs=self.out)["positions"]
        positions = self.starts or positions
        self.base_port = free_port_block(self.count)
        self.vehicles = [Vehicle(k, self.base_port + k - 1, tuple(positions[k - 1]), state_key(self.name, k),
                                 _exits=launch.exits) for k in range(1, self.count + 1)]
        router_port = free_port_block(1, socket.SOCK_STREAM)
        self.router = f"tcp/127.0.0.1:{router_port}"
        self.monitor = Monitor()
        self._router_pid = launch.request("router", endpoint=self.router, log=self.path("router.log"))["pid"]
        self._wait_router(router_port)
        rate = float(self.params.get("ZN_RATE", ZN_RATE_DEFAULT))
        self.truth = Truth(self.router, self.name, self.speedup, self.path("truth.csv"), 1.0 / rate)
        self.board = Board(self.count, self.path("swarm.board"))
        if self.service_lockstep:
            self.board.expect_service()
        self._host_pid = launch.request("host", board=self.board.path, swarm=self.name, connect=[self.router],
                                        speedup=self.speedup, log=self.path("host.log"))["pid"]
        self._epoch = SwarmEpoch.now(self.speedup)
        for v in self.vehicles:
            self.board.expect(v.sysid)
        self._fork(self.vehicles)
        self._wait_up(self.vehicles, {v.sysid: 0 for v in self.vehicles}, self.start_timeout, self.service_lockstep)

    def _wait_router(self, port: int) -> None:
        deadline = time.monotonic() + self.start_timeout
        while True:
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    return
            if self._launcher.exits.get(self._router_pid) or time.monotonic() > deadline:
                raise SwarmError(f"the swarm's Zenoh router on {self.router} did not start:\n"
                                 f"{self._tail('router.log')}")
            time.sleep(0.005)

    def _fork(self, vehicles: list[Vehicle]) -> None:
        agents = []
        for v in vehicles:
            params_file = None
            if self.params:           # the agent saves its PARAM_SETs there, one file per vehicle, and a
                params_file = self.path(f"agent{v.sysid}.parm")     # restarted one boots with what it saved
                if not os.path.exists(params_file):
                    with open(params_file, "w", encoding="utf-8") as f:
                        f.writelines(f"{name} {value}\n" for name, value in self.params.items())
            cfg = {"sysid": v.sysid, "port": v.port, "base_port": self.base_port, "signing_key_file": self._key_file(),
                   "outs": [self.monitor.endpoint, *self.out], "start_ned": list(v.start_ned), "speedup": self.speedup,
                   "params_file": params_file, "wake_ms": self.wake_ms, "swarm": self.name,
                   "zenoh_connect": [self.router], "lockstep": self.lockstep,
                   "epoch": {"unix_us": self._epoch.unix_us, "speedup": self._epoch.speedup}}
            agents.append({"cfg": cfg, "log": self.path(f"agent{v.sysid}.log")})
        pids = self._launcher.request("agents", agents=agents, board=self.board.path)["pids"]
        for v, pid in zip(vehicles, pids):
            v.pid, v.paused = pid, False

    def _key_file(self) -> str | None:
        if self.signing_key is None:
            return None
        if self.signing_key_file is None:
            self.signing_key_file = self.path("signing.key")
            write_key_file(self.signing_key_file, self.signing_key)
        return self.signing_key_file

    def _wait_up(self, vehicles: list[Vehicle], heartbeats_before: dict[int, int], timeout: float,
                 at_sim_0: bool = False) -> None:
        """Until each vehicle has sent a heartbeat and a Zenoh state since it was (re)started; `at_sim_0`
        (waiting for a lockstep service, before which nothing is sent): until each has written its slot."""
        samples_before = {v.sysid: self.truth.samples.get(v.sysid, 0) for v in vehicles}
        deadline = time.monotonic() + timeout

        def missing():
            if at_sim_0:
                return [v for v in vehicles if self.board.slot(v.sysid)["pid"][0] == 0]
            return [v for v in vehicles if self.monitor.heartbeats(v.sysid) <= heartbeats_before[v.sysid]
                    or self.truth.samples.get(v.sysid, 0) <= samples_before[v.sysid]]
        while (late := missing()):
            dead = [v for v in late if v.exit]
            if dead or time.monotonic() > deadline:
                v = (dead or late)[0]
                why = f"died ({v.exit})" if v.exit else f"not up within {timeout:g} s"
                raise SwarmError(f"vehicle sysid {v.sysid} (port {v.port}, pid {v.pid}) {why}; "
                                 f"{len(late)} of {len(vehicles)} not up. Its log:\n{self._tail(f'agent{v.sysid}.log')}")
            with self.monitor.cond:
                self.monitor.cond.wait(0.02)

    def stop(self, keep_workdir: bool = False) -> None:
        """Stop every process of the swarm (paused ones too) and close its sockets; idempotent."""
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        launch = self._launcher
        if launch is not None and launch.alive():
            pids = [v.pid for v in self.vehicles if v.pid] + [p for p in (self._host_pid, self._router_pid) if p]
            if pids:
                launch.request("stop", pids=pids, timeout=STOP_GRACE_S + 20)
        if self.truth is not None:
            self.truth.close()
        if self.monitor is not None:
            self.monitor.close()
        if self.board is not None:
            self.board.close()
        if self.workdir and self._workdir_arg is None and not keep_workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)

    # ------------------------------------------------------------------ vehicles
    def __getitem__(self, sysid: int) -> Vehicle:
        if not 1 <= sysid <= len(self.vehicles):
            raise KeyError(f"no vehicle sysid {sysid} in a swarm of {len(self.vehicles)}")
        return self.vehicles[sysid - 1]

    def __iter__(self):
        return iter(self.vehicles)

    def __len__(self) -> int:
        return len(self.vehicles)

    def path(self, name: str) -> str:
        """A file in the swarm's workdir (agent<K>.log, router.log, truth.csv, agent<K>.parm)."""
        return os.path.join(self.workdir, name)

    @property
    def record_path(self) -> str:
        """The CSV of every Zenoh state sample: wall_s,sysid,t,n,e,d,vn,ve,vd,yaw,armed,mode."""
        return self.path("truth.csv")

    def record(self) -> dict:
        """truth.csv so far as columns: name -> numpy array (``mode`` strings, the rest numbers)."""
        self.truth.flush()
        with open(self.record_path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
        cols = dict(zip(rows[0], zip(*rows[1:]))) if len(rows) > 1 else {name: () for name in rows[0]}
        return {k: np.array(v) if k == "mode" else np.array(v, dtype=float) for k, v in cols.items()}

    def _signal(self, v: Vehicle, sig: int) -> None:
        if not v.alive:
            raise SwarmError(f"vehicle sysid {v.sysid} is not running ({v.exit})")
        self._launcher.request("signal", pids=[v.pid], sig=int(sig))

    def kill(self, sysid: int, sig: int = signal.SIGKILL) -> str:
        """End vehicle sysid's process with sig (SIGKILL: a vehicle lost at once); returns how it ended."""
        v = self[sysid]
        self._signal(v, sig)
        if v.paused and sig != signal.SIGKILL:
            self._launcher.request("signal", pids=[v.pid], sig=int(signal.SIGCONT))
        how = self._launcher.wait_exit(v.pid, 20.0)
        if self.board is not None:
            self.board.clear(sysid)             # a lockstep barrier stops waiting for it at once
        if how is None:
            raise SwarmError(f"vehicle sysid {sysid} (pid {v.pid}) did not end on {signal.Signals(sig).name}")
        self.truth.forget(sysid)
        return how

    def restart(self, sysid: int) -> Vehicle:
        """A new process for vehicle sysid (killed first if it runs): same sysid and port, booted on the
        ground at its start position with the parameters it saved, as a real vehicle power-cycled.
        Returns once it heartbeats."""
        v = self[sysid]
        if v.alive:
            self.kill(sysid)
        before = {sysid: self.monitor.heartbeats(sysid)}
        self.truth.expect(sysid)
        self._fork([v])
        self._wait_up([v], before, self.start_timeout)
        return v

    def pause(self, sysid: int) -> None:
        """SIGSTOP: a frozen vehicle (no physics, no telemetry, no Zenoh) until `resume`."""
        v = self[sysid]
        self._signal(v, signal.SIGSTOP)
        v.paused = True

    def resume(self, sysid: int) -> None:
        v = self[sysid]
        self._signal(v, signal.SIGCONT)
        v.paused = False

    # ------------------------------------------------------------------ what happened
    def sim_time(self, sysid: int) -> float:
        """Vehicle sysid's sim time (s on the swarm clock) at its latest wake-up, read from the shared
        board: Zenoh states arrive late by a delivery, which at speedup max is seconds of sim time."""
        self[sysid]                 # KeyError: no such vehicle
        if self.board is None or self.board.slots["pid"][sysid - 1] == 0:
            raise SwarmError(f"vehicle sysid {sysid} has not run a step yet")
        return float(self.board.slots["t"][sysid - 1])

    def states(self) -> dict[int, dict]:
        """Each running vehicle's latest Zenoh state (design.md's JSON: t, pos_ned, vel_ned, yaw, armed, mode)."""
        with self.truth.cond:
            return {k: dict(doc) for k, (_, doc) in sorted(self.truth.latest.items())}

    def positions(self):
        """{sysid: numpy array (n, e, d)}: ground truth, swarm-frame NED (m), from the agents' Zenoh states."""
        return {k: np.array(doc["pos_ned"]) for k, doc in self.states().items()}

    def min_separation(self) -> float:
        """The closest any two vehicles have been so far (m, 3-D; inf with fewer than two heard)."""
        with self.truth.cond:
            return self.truth.closest

    @property
    def closest_pair(self) -> tuple[int, int] | None:
        """The two sysids of `min_separation`."""
        with self.truth.cond:
            return self.truth.closest_pair

    def statustexts(self, sysid: int) -> list[str]:
        """The last STATUSTEXTs vehicle sysid sent (oldest first)."""
        return [text for _, text in self.monitor.statustexts(sysid)]

    def wait_until(self, pred, sim_s: float, what: str = "condition", sysids=None, timeout: float | None = None) -> float:
        """Until pred(swarm) holds (judged on every new state), for at most sim_s seconds of the running
        vehicles' sim time (or those in sysids); raises TimeoutError when that passes first. Returns the
        sim time it took."""
        waited = self._wait(pred, sim_s, what, sysids, timeout)
        if waited is None:
            raise TimeoutError(f"{what}: not within {sim_s:g} s of sim time")
        return waited

    def wait_sim(self, seconds: float, sysids=None, timeout: float | None = None) -> None:
        """Until every running (not paused, not killed) vehicle, or those in sysids, has flown `seconds`
        more of sim time."""
        self._wait(lambda s: False, seconds, f"wait_sim({seconds:g})", sysids, timeout)

    def _wait(self, pred, sim_s, what, sysids, timeout) -> float | None:
        """Sim s until pred held, None if sim_s passed first; SwarmError if a vehicle died, TimeoutError
        if sim time stalled for the wall timeout (default: generous for the speedup)."""
        chosen = self.vehicles if sysids is None else [self[k] for k in sysids]
        running = [v for v in chosen if v.alive and not v.paused]
        if not running:
            raise SwarmError(f"{what}: no running vehicle to wait on")
        t0 = {v.sysid: self._sim_or_zero(v.sysid) for v in running}
        rate = self.speedup if math.isfinite(self.speedup) else 50.0
        wall = timeout if timeout is not None else 30.0 + 5.0 * sim_s / rate
        deadline = time.monotonic() + wall
        with self.truth.cond:
            while True:
                waited = min(self._sim_or_zero(k) - t for k, t in t0.items())
                if pred(self):
                    return max(waited, 0.0)
                if waited >= sim_s:
                    return None
                gone = [v.sysid for v in running if not v.alive]
                if gone:
                    raise SwarmError(f"{what}: vehicle(s) {gone} died while waiting")
                if time.monotonic() > deadline:
                    raise TimeoutError(f"{what}: sim time stalled ({waited:.2f} of {sim_s:g} s in {wall:g} wall s)")
                self.truth.cond.wait(0.1)

    def _sim_or_zero(self, sysid: int) -> float:
        try:
            return self.sim_time(sysid)
        except SwarmError:
            return 0.0

    # ------------------------------------------------------------------ failure report
    def _tail(self, name: str) -> str:
        try:
            with open(self.path(name), encoding="utf-8", errors="replace") as f:
                text = f.read()
        except OSError:
            return "(no log)"
        return text[-LOG_TAIL_CHARS:] or "(empty)"

    def report(self) -> str:
        """What a failed test's report shows: each vehicle's process, sim time, position, last STATUSTEXTs,
        and where the recorded CSV and the logs are."""
        if self.truth is not None:
            self.truth.flush()
        lines = [f"swarm {self.name!r}: {len(self.vehicles)} vehicles at speedup {self.speedup:g}, "
                 f"ports {self.base_port}..{self.base_port + len(self.vehicles) - 1}, Zenoh router {self.router}",
                 f"recorded states: {self.record_path}", f"logs: {self.workdir}/agent<K>.log",
                 f"closest approach so far: {self.min_separation():.3f} m between {self.closest_pair}"]
        states = self.states() if self.truth is not None else {}
        for v in self.vehicles:
            status = "paused" if v.paused and v.alive else ("running" if v.alive else v.exit or "not started")
            doc = states.get(v.sysid)
            where = (f"t={doc['t']:.2f} s pos_ned=({doc['pos_ned'][0]:.2f}, {doc['pos_ned'][1]:.2f}, "
                     f"{doc['pos_ned'][2]:.2f}) {'armed' if doc['armed'] else 'disarmed'} {doc['mode']}"
                     if doc else "no state heard")
            lines.append(f"  sysid {v.sysid} {v.url} pid {v.pid} {status}: {where}")
            texts = self.statustexts(v.sysid) if self.monitor is not None else []
            lines += [f"      STATUSTEXT {t}" for t in texts[-5:]] or ["      (no STATUSTEXT)"]
        return "\n".join(lines)
