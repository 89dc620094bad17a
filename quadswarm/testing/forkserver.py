"""The fork server for test swarms: one warmed-up process that forks agents (and routers) on request.

Started as ``python -m quadswarm.testing.forkserver`` by `launcher.Launcher`, it imports and JIT-compiles
everything an agent touches once (`sitl.warmup`), then forks each agent or Zenoh router it is
asked for (and the host session of their board), so a vehicle costs milliseconds instead of an interpreter start (about 1 s of CPU:
ten agents as separate processes would take seconds on two cores). The forked children are
plain agents (`sitl.agent.run_config`) and routers (`sitl.router.serve`); the server opens no
socket and no Zenoh session itself, so they inherit nothing but their log file.

Protocol: JSON lines. The client writes requests ``{"id": n, "op": ...}`` to the server's stdin;
the server answers ``{"id": n, ...}`` (``"error"`` set on failure) and announces every child
that ends as ``{"event": "exit", "pid": p, "how": "killed by SIGKILL"}`` on its stdout.

Nothing outlives the test process: the server runs in a session of its own (so a terminal's
Ctrl-C reaches only the test process, which stops its swarms), and it kills and reaps every child
when its stdin closes (the test process exited or died: the kernel closes the pipe). Every child
asks for SIGKILL if the server itself dies (PR_SET_PDEATHSIG), which, unlike SIGTERM, also ends an
agent a test left paused (SIGSTOP); the server does not ask that of its parent, so that it is the
one to reap them (an orphan's zombie waits for PID 1, which in a container may never come).
"""
from __future__ import annotations

import json
import os
import select
import signal
import sys
import time

from quadswarm.sitl.forking import STOP_GRACE_S, child_setup, describe


def _as_child(log_path: str, parent_pid: int) -> None:
    """In a freshly forked child: stdio to its log file, die with the server (SIGKILL: a paused,
    SIGSTOPped agent dies too)."""
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    os.close(null)
    child_setup(parent_pid, signal.SIGKILL)


class Server:
    def __init__(self, out):
        self.out = out
        self.children: set[int] = set()

    def say(self, doc: dict) -> None:
        self.out.write(json.dumps(doc) + "\n")
        self.out.flush()

    def fork(self, log_path: str, body) -> int:
        sys.stdout.flush()
        sys.stderr.flush()
        me = os.getpid()
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                _as_child(log_path, me)
                code = body()
            except BaseException as e:  # noqa: BLE001 - report in the log, never unwind into the server
                print(f"quadswarm.testing: {type(e).__name__}: {e}", file=sys.stderr)
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        self.children.add(pid)
        return pid

    # -- requests
    def op_plan(self, req) -> dict:
        """Start positions for the layout; the params checked against the parameter table, the extra
        --out targets parsed (a mistake is refused here, before anything starts)."""
        from quadswarm.sitl.autopilot import Params
        from quadswarm.sitl.config import parse_outs
        from quadswarm.sitl.layouts import layout_positions
        try:
            parse_outs(req["outs"] or ["none"], resolve=True)
        except ValueError as e:
            raise ValueError(f"out: {e}") from None
        positions = layout_positions(req["layout"], req["count"], req["spacing"])
        table = Params()
        for name, value in req["params"].items():
            done = table.set(name, value)
            if not done.ok:
                raise ValueError(f"params: {name} = {value!r}: {done.reason}")
        return {"positions": positions}

    def op_agents(self, req) -> dict:
        """Fork one agent per {"cfg": AgentConfig fields, "log": path}, all in one request (a round trip
        per agent would cost more than its fork)."""
        from quadswarm.sitl.agent import run_config
        from quadswarm.board import Board
        from quadswarm.sitl.config import AgentConfig
        from quadswarm.sitl.epoch import SwarmEpoch
        cfgs = [(AgentConfig(**{**a["cfg"], "epoch": SwarmEpoch(**a["cfg"]["epoch"])}), a["log"]) for a in req["agents"]]
        path = req["board"]
        return {"pids": [self.fork(log, lambda cfg=cfg: run_config(cfg, board=Board.open(path))) for cfg, log in cfgs]}

    def op_host(self, req) -> dict:
        """The host session of a swarm's board (every agent of a test swarm meets there)."""
        from quadswarm.board import Board
        from quadswarm.sitl.host_session import HostSettings, serve
        settings = HostSettings(req["swarm"], tuple(req["connect"]), None, float(req["speedup"]))
        path = req["board"]
        return {"pid": self.fork(req["log"], lambda: serve(Board.open(path), settings,
                                                           lambda text: print(text, flush=True)))}

    def op_router(self, req) -> dict:
        from quadswarm.sitl.router import serve
        endpoint = req["endpoint"]
        return {"pid": self.fork(req["log"], lambda: serve([endpoint], [], None,
                                                           lambda text: print(text, flush=True)))}

    def op_signal(self, req) -> dict:
        """Signal children of ours only: a pid not reaped yet cannot have been reused by another process."""
        pids = [p for p in req["pids"] if p in self.children]
        for p in pids:
            os.kill(p, req["sig"])
        return {"signalled": pids}

    def op_stop(self, req) -> dict:
        """SIGCONT (a paused agent must run to handle SIGTERM), SIGTERM, then SIGKILL after the grace."""
        pids = [p for p in req["pids"] if p in self.children]
        for sig in (signal.SIGCONT, signal.SIGTERM):
            for p in pids:
                os.kill(p, sig)
        deadline = time.monotonic() + req.get("grace", STOP_GRACE_S)
        while any(p in self.children for p in pids) and time.monotonic() < deadline:
            time.sleep(0.01)
            self.reap()
        for p in pids:
            if p in self.children:
                os.kill(p, signal.SIGKILL)
                self.reap(block_for=p)
        return {"stopped": pids}

    def reap(self, block_for: int | None = None) -> None:
        """Announce each child that ended ("killed by SIGKILL", "exit code 1": as spawn describes them)."""
        if block_for is not None:
            _, status = os.waitpid(block_for, 0)
            self.children.discard(block_for)
            self.say({"event": "exit", "pid": block_for, "how": describe(status)})
        while self.children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                self.children.clear()
                return
            if pid == 0:
                return
            self.children.discard(pid)
            self.say({"event": "exit", "pid": pid, "how": describe(status)})

    def handle(self, line: str) -> None:
        req = json.loads(line)
        try:
            reply = getattr(self, "op_" + req["op"])(req)
        except (ValueError, OSError, KeyError, TypeError) as e:
            reply = {"error": str(e)}
        self.say({"id": req["id"], **reply})

    def kill_all(self) -> None:
        for p in list(self.children):
            os.kill(p, signal.SIGKILL)
        for p in list(self.children):
            os.waitpid(p, 0)
        self.children.clear()


def serve_stdio() -> int:
    from quadswarm.sitl.agent import single_threaded_numerics
    single_threaded_numerics()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import gc

    from quadswarm.sitl.warmup import warm_up
    warm_up()
    gc.collect()
    gc.freeze()                                  # children share the warmed pages copy-on-write
    server = Server(sys.stdout)
    server.say({"event": "ready", "pid": os.getpid()})
    fd = sys.stdin.fileno()
    pending = b""
    try:
        while True:
            readable, _, _ = select.select([fd], [], [], 0.05)
            if readable:
                chunk = os.read(fd, 65536)
                if not chunk:                    # the test process closed us or died
                    return 0
                pending += chunk
                *lines, pending = pending.split(b"\n")
                for line in lines:
                    if line.strip():
                        server.handle(line.decode())
            server.reap()
    finally:
        server.kill_all()


if __name__ == "__main__":
    sys.exit(serve_stdio())
